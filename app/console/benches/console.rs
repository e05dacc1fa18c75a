//! Console timing benchmarks (`cargo bench -p srt-console --bench console`):
//!
//! 1. deadman release → first hold command, on the real control loop over a fake backend;
//! 2. control-loop period jitter at 100 Hz while the GUI renders and inference runs;
//! 3. GUI frame time with four native-resolution feeds at 30 fps, overlays on.
//!
//! Machines are noisy, so every figure is a median or a percentile.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use srt_core::backend::{
    ArmCommand, ArmState, BackendError, RobotBackend, RobotCommand, RobotState,
};
use srt_core::camera::CameraId;
use srt_core::execution::{PolicyId, TimedChunk};
use srt_core::frames::{ArmTarget, Bimanual, BimanualTarget, Pose};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{DeadmanSample, DeadmanSource, GateState, PolicyInfo, Request};
use srt_core::time::{Clock, MonotonicClock, Timestamp};
use srt_runtime::config::ConsoleConfig;
use srt_runtime::control::{self, ControlConfig, ControlHandles, ControlLoop};
use srt_runtime::factory::TaskId;
use srt_runtime::messages::{ControlMessage, ControlSnapshot};
use srt_runtime::pipeline::Pipeline;
use srt_screen::ConsoleApp;

const PERIOD_MS: f64 = 10.0;

/// The `q`-quantile (0..=1) of `values` (nearest rank on a sorted copy).
fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = (q * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

fn max(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::NAN, f64::max)
}

// ---------------------------------------------------------------------------------------
// Part 1: deadman release → first hold command.

fn poses() -> Bimanual<Pose> {
    let pose =
        |x: f64| Isometry3::from_parts(Translation3::new(x, 0.0, 0.12), UnitQuaternion::identity());
    Bimanual::new(pose(-0.03), pose(0.03))
}

const JAW_RAD: f64 = 0.3;
/// The fake policy's identity: the control loop executes only the armed policy's chunks.
const BENCH_POLICY: PolicyId = PolicyId(0xBE4C);

/// The first hold command at or after a time, lock-free. The control thread runs at
/// real-time priority: a lock shared with the normal-priority bench thread could make it
/// wait on that thread (priority inversion) and charge the bench's scheduling to the loop.
#[derive(Default)]
struct HoldProbe {
    /// Holds before this time (seconds, f64 bits) are not the ones watched for.
    after_s: AtomicU64,
    /// The first hold at or after `after_s`; an earlier value is a stale one.
    first_s: AtomicU64,
}

impl HoldProbe {
    /// Watches for the first hold at or after `t0`.
    fn watch_from(&self, t0: Timestamp) {
        self.after_s
            .store(t0.as_secs_f64().to_bits(), Ordering::Release);
    }

    /// Called by the backend, on the control thread, for every hold.
    fn record(&self, now: Timestamp) {
        let after_s = f64::from_bits(self.after_s.load(Ordering::Acquire));
        let now_s = now.as_secs_f64();
        if now_s < after_s {
            return;
        }
        // Only fails when a hold since `after_s` is already there: the first one stays.
        let _ = self
            .first_s
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |current| {
                (f64::from_bits(current) < after_s).then_some(now_s.to_bits())
            });
    }

    /// The first hold at or after `t0`, once it has arrived.
    fn first_since(&self, t0: Timestamp) -> Option<Timestamp> {
        let first_s = f64::from_bits(self.first_s.load(Ordering::Acquire));
        (first_s >= t0.as_secs_f64()).then(|| Timestamp::from_secs_f64(first_s))
    }
}

/// Always ready, always at the same pose; records when each hold arrives.
struct FakeBackend {
    clock: Arc<dyn Clock>,
    holds: Arc<HoldProbe>,
    servos: Arc<AtomicU64>,
}

impl RobotBackend for FakeBackend {
    fn name(&self) -> &str {
        "bench fake"
    }

    fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
        let now = self.clock.now();
        let p = poses();
        Ok(Some(RobotState {
            arms: Bimanual::new(
                ArmState::ready(p.psm1, JAW_RAD, now),
                ArmState::ready(p.psm2, JAW_RAD, now),
            ),
            received_at: now,
            operator_present: None,
        }))
    }

    fn send(&mut self, command: RobotCommand) -> Result<(), BackendError> {
        match command.command {
            ArmCommand::Hold => self.holds.record(self.clock.now()),
            ArmCommand::ServoCp { .. } => {
                self.servos.fetch_add(1, Ordering::Relaxed);
            }
            _ => {}
        }
        Ok(())
    }
}

fn heartbeat(handles: &ControlHandles, clock: &dyn Clock, held: bool) {
    handles
        .send(ControlMessage::Deadman(DeadmanSample {
            source: DeadmanSource::Keyboard,
            held,
            sampled_at: clock.now(),
        }))
        .expect("control loop not listening");
}

/// Sleeps `duration` while sending a held heartbeat every ~5 ms.
fn hold_for(handles: &ControlHandles, clock: &dyn Clock, duration: Duration) {
    let until = Instant::now() + duration;
    loop {
        heartbeat(handles, clock, true);
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return;
        }
        std::thread::sleep(left.min(Duration::from_millis(5)));
    }
}

struct ReleaseResult {
    latencies_ms: Vec<f64>,
    /// Per trial: whether the hypervisor took a CPU from this machine during it.
    stolen: Vec<bool>,
    failures: usize,
    early_ticks: u64,
}

/// CPU time the hypervisor took from this virtual machine since boot (the "steal" column of
/// /proc/stat, in clock ticks), or None where it is not reported. A vCPU taken away for
/// milliseconds stalls even a real-time thread, and nothing inside the machine can stop it.
fn steal_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let cpu = stat.lines().next()?.strip_prefix("cpu ")?;
    cpu.split_whitespace().nth(7)?.parse().ok()
}

fn bench_release(trials: usize) -> ReleaseResult {
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let holds = Arc::new(HoldProbe::default());
    let servos = Arc::new(AtomicU64::new(0));
    let backend = FakeBackend {
        clock: Arc::clone(&clock),
        holds: Arc::clone(&holds),
        servos: Arc::clone(&servos),
    };
    let (events, event_rx) = std::sync::mpsc::sync_channel(4096);
    let (control_loop, handles) =
        ControlLoop::new(Box::new(backend), ControlConfig::default(), events)
            .expect("control config");
    let mut thread = control::spawn(control_loop, Arc::clone(&clock)).expect("control thread");

    // The feeder: fresh frames and a fresh chunk every 10 ms; drains the events.
    let stop = Arc::new(AtomicBool::new(false));
    let feeder = {
        let stop = Arc::clone(&stop);
        let clock = Arc::clone(&clock);
        let handles = handles.clone();
        std::thread::spawn(move || {
            let p = poses();
            let target: BimanualTarget = Bimanual::new(
                ArmTarget::new(p.psm1, JAW_RAD),
                ArmTarget::new(p.psm2, JAW_RAD),
            );
            let targets: Arc<[BimanualTarget]> = vec![target; 50].into();
            let mut sequence = 0;
            while !stop.load(Ordering::Relaxed) {
                let now = clock.now();
                for camera in CameraId::ALL {
                    handles.camera_times.record(camera, now);
                }
                handles.chunks.put(TimedChunk {
                    targets: Arc::clone(&targets),
                    observed_at: now,
                    anchor_measured_at: Bimanual::new(now, now),
                    frames_span_s: 0.0,
                    policy: BENCH_POLICY,
                    inferred_at: now,
                    step_s: 0.01,
                    sequence,
                });
                sequence += 1;
                while event_rx.try_recv().is_ok() {}
                std::thread::sleep(Duration::from_millis(10));
            }
        })
    };

    let snapshot = |h: &ControlHandles| -> Arc<ControlSnapshot> { h.snapshot() };
    let wait_for = |what: &str, timeout_s: f64, done: &dyn Fn(&ControlSnapshot) -> bool| {
        let start = Instant::now();
        loop {
            let s = snapshot(&handles);
            if done(&s) {
                return true;
            }
            if start.elapsed().as_secs_f64() > timeout_s {
                println!(
                    "  timed out waiting for {what}: state {:?}, hold {:?}, fault {:?}",
                    s.gate.state, s.gate.hold_reason, s.gate.fault
                );
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    };

    std::thread::sleep(Duration::from_millis(50));
    handles
        .send(ControlMessage::Gate(Request::Arm(PolicyInfo {
            name: "bench".to_owned(),
            id: BENCH_POLICY,
            representation: ActionRepresentation::ToolCentric,
            cameras: CameraId::ALL.to_vec(),
        })))
        .expect("arm");
    assert!(
        wait_for("Armed", 2.0, &|s| s.gate.state == GateState::Armed),
        "the fake console did not arm"
    );

    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut latencies_ms = Vec::with_capacity(trials);
    let mut stolen = Vec::with_capacity(trials);
    let mut failures = 0;
    for _ in 0..trials {
        // Press until Running and a servo command has gone out since this press.
        let servos_before = servos.load(Ordering::Relaxed);
        let start = Instant::now();
        let mut running = false;
        while start.elapsed() < Duration::from_secs(2) {
            heartbeat(&handles, clock.as_ref(), true);
            std::thread::sleep(Duration::from_millis(5));
            if snapshot(&handles).gate.state == GateState::Running
                && servos.load(Ordering::Relaxed) > servos_before
            {
                running = true;
                break;
            }
        }
        if !running {
            let s = snapshot(&handles);
            println!(
                "  trial did not reach Running: state {:?}, hold {:?}, fault {:?}",
                s.gate.state, s.gate.hold_reason, s.gate.fault
            );
            failures += 1;
            if s.gate.state == GateState::Fault {
                break;
            }
            heartbeat(&handles, clock.as_ref(), false);
            std::thread::sleep(Duration::from_millis(30));
            continue;
        }
        hold_for(
            &handles,
            clock.as_ref(),
            Duration::from_secs_f64(rng.random_range(0.005..0.025)),
        );
        let steal_before = steal_ticks();
        let t0 = clock.now();
        holds.watch_from(t0);
        heartbeat(&handles, clock.as_ref(), false);
        let mut t1 = None;
        let wait_start = Instant::now();
        while wait_start.elapsed() < Duration::from_millis(500) {
            if let Some(t) = holds.first_since(t0) {
                t1 = Some(t);
                break;
            }
            // t1 is stamped by the backend, so polling slowly costs no accuracy and leaves
            // the control thread a core.
            std::thread::sleep(Duration::from_micros(200));
        }
        match t1 {
            Some(t1) => {
                latencies_ms.push(t1.seconds_since(t0) * 1e3);
                stolen.push(matches!((steal_before, steal_ticks()), (Some(a), Some(b)) if b > a));
            }
            None => failures += 1,
        }
        // Released for a moment (still heartbeating), so the next press is a new press.
        for _ in 0..2 {
            heartbeat(&handles, clock.as_ref(), false);
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    let early_ticks = snapshot(&handles).stats.early_ticks;
    stop.store(true, Ordering::Relaxed);
    feeder.join().expect("feeder thread");
    thread.stop();
    ReleaseResult {
        latencies_ms,
        stolen,
        failures,
        early_ticks,
    }
}

// ---------------------------------------------------------------------------------------
// Parts 2 and 3: the real console, headless.

fn pipeline_of<'a>(harness: &'a Harness<'_, ConsoleApp>) -> &'a Pipeline {
    harness
        .state()
        .pipeline()
        .expect("the console has no pipeline")
}

fn snap(harness: &Harness<'_, ConsoleApp>) -> Arc<ControlSnapshot> {
    pipeline_of(harness).control.snapshot()
}

fn step_until(
    harness: &mut Harness<'_, ConsoleApp>,
    what: &str,
    timeout_s: f64,
    mut done: impl FnMut(&Harness<'_, ConsoleApp>) -> bool,
) -> bool {
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < timeout_s {
        harness.step();
        if done(harness) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let s = snap(harness);
    println!(
        "    timed out after {timeout_s} s waiting for {what}; state {:?}, hold {:?}, fault {:?}",
        s.gate.state, s.gate.hold_reason, s.gate.fault
    );
    false
}

/// A running console on the simulator, armed through the GUI with the space bar held.
/// A simulated foot pedal, held on its own thread at 50 Hz: the GUI's own heartbeats then
/// depend on its frame rate no longer, so the loop stays Running however slowly it draws.
struct Pedal {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Pedal {
    fn hold(handles: ControlHandles, clock: Arc<dyn Clock>) -> Pedal {
        let stop = Arc::new(AtomicBool::new(false));
        let thread_stop = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("bench-pedal".to_owned())
            .spawn(move || {
                while !thread_stop.load(Ordering::Relaxed) {
                    let _ = handles.send(ControlMessage::Deadman(DeadmanSample {
                        source: DeadmanSource::FootPedal,
                        held: true,
                        sampled_at: clock.now(),
                    }));
                    std::thread::sleep(Duration::from_millis(20));
                }
            })
            .expect("pedal thread");
        Pedal {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Pedal {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A console on the simulator, armed through the GUI and Running on the pedal.
fn running_console(scale: f64, realtime: bool) -> (Harness<'static, ConsoleApp>, Pedal) {
    let mut config = ConsoleConfig::default();
    config.console.task = TaskId::from("tissue_lift");
    config.cameras.scale = scale;
    config.control.realtime = realtime;
    config.deadman.sources = vec![DeadmanSource::FootPedal];
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let app = ConsoleApp::launch(
        config,
        clock,
        Arc::new(srt_console::sim::SimFactory),
        None,
        &[],
    )
    .expect("session log");
    let mut harness = Harness::builder()
        .with_size(egui::vec2(1600.0, 1000.0))
        .build_ui_state(|ui, app: &mut ConsoleApp| app.ui(ui), app);
    assert!(
        step_until(&mut harness, "the policy and all four feeds", 90.0, |h| {
            let p = pipeline_of(h);
            snap(h).gate.state == GateState::Idle
                && p.inference.status().loaded.is_some()
                && p.control.camera_times.all().len() == 4
        }),
        "the console did not come up"
    );
    harness.get_by_label("ARM").click();
    step_until(&mut harness, "Armed", 10.0, |h| {
        snap(h).gate.state == GateState::Armed
    });
    // The pedal samples on the console's own clock.
    let pedal = Pedal::hold(
        pipeline_of(&harness).control.clone(),
        Arc::clone(harness.state().clock()),
    );
    step_until(&mut harness, "Running", 10.0, |h| {
        snap(h).gate.state == GateState::Running
    });
    (harness, pedal)
}

struct JitterResult {
    lateness_ms: Vec<f64>,
    overruns: u64,
    ticks: u64,
    frames: usize,
    left_running: Vec<String>,
    /// GUI frames (samples) during which the loop was Running.
    running_frames: usize,
    final_state: GateState,
    realtime: Result<(), String>,
}

fn bench_jitter(duration_s: f64, realtime: bool) -> JitterResult {
    let (mut harness, pedal) = running_console(0.5, realtime);
    let realtime_status = snap(&harness).stats.realtime.clone();
    let overruns_before = snap(&harness).stats.overruns;
    let start = Instant::now();
    let mut frames = 0;
    let mut left_running = Vec::new();
    let mut was_running = true;
    let mut running_frames = 0;
    while start.elapsed().as_secs_f64() < duration_s {
        harness.step();
        harness.render().expect("render");
        frames += 1;
        let s = snap(&harness);
        let running = s.gate.state == GateState::Running;
        running_frames += usize::from(running);
        if was_running && !running {
            left_running.push(format!(
                "at {:.1} s: {:?} (hold {:?}, fault {:?})",
                start.elapsed().as_secs_f64(),
                s.gate.state,
                s.gate.hold_reason,
                s.gate.fault
            ));
        }
        was_running = running;
    }
    let s = snap(&harness);
    let result = JitterResult {
        lateness_ms: s.stats.recent_lateness_s.iter().map(|l| l * 1e3).collect(),
        overruns: s.stats.overruns - overruns_before,
        ticks: s.stats.ticks,
        frames,
        left_running,
        running_frames,
        final_state: s.gate.state,
        realtime: realtime_status,
    };
    drop(pedal);
    harness.step();
    result
}

struct FrameResult {
    step_ms: Vec<f64>,
    frame_ms: Vec<f64>,
    fps: Vec<(CameraId, f64, (u32, u32))>,
    running_frames: usize,
    final_state: String,
}

fn bench_frames(frames: usize) -> FrameResult {
    let (mut harness, pedal) = running_console(1.0, true);
    // A few frames to let textures of the native size be created.
    for _ in 0..5 {
        harness.step();
        harness.render().expect("render");
    }
    let mut step_ms = Vec::with_capacity(frames);
    let mut frame_ms = Vec::with_capacity(frames);
    let mut running_frames = 0;
    let start = Instant::now();
    for _ in 0..frames {
        // Keep the whole run within a few minutes on a slow software rasteriser.
        if start.elapsed() > Duration::from_secs(60) {
            break;
        }
        let t = Instant::now();
        harness.step();
        let stepped = t.elapsed();
        harness.render().expect("render");
        let total = t.elapsed();
        step_ms.push(stepped.as_secs_f64() * 1e3);
        frame_ms.push(total.as_secs_f64() * 1e3);
        if snap(&harness).gate.state == GateState::Running {
            running_frames += 1;
        }
    }
    let feeds = &pipeline_of(&harness).feeds;
    let fps = CameraId::ALL
        .iter()
        .map(|c| {
            let feed = feeds.get(*c);
            let size = feed
                .frame
                .as_ref()
                .map_or((0, 0), |f| (f.width_px, f.height_px));
            (*c, feed.fps, size)
        })
        .collect();
    let s = snap(&harness);
    let final_state = format!(
        "{:?} (hold {:?}, fault {:?})",
        s.gate.state, s.gate.hold_reason, s.gate.fault
    );
    drop(pedal);
    harness.step();
    FrameResult {
        final_state,
        step_ms,
        frame_ms,
        fps,
        running_frames,
    }
}

struct WindowResult {
    frame_p50_ms: f64,
    frame_p95_ms: f64,
    ui_p50_ms: f64,
    ui_p95_ms: f64,
}

/// The real binary in a real window: a private Xvfb display, `srt-console --frames 150`,
/// which prints its frame intervals.
fn bench_window() -> Result<WindowResult, String> {
    use std::process::{Command, Stdio};
    let display = format!(":{}", 90 + std::process::id() % 100);
    let mut xvfb = Command::new("Xvfb")
        .args([
            display.as_str(),
            "-screen",
            "0",
            "1920x1080x24",
            "-nolisten",
            "tcp",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| format!("no Xvfb ({e}); install the xvfb package"))?;
    std::thread::sleep(Duration::from_secs(2));
    // Private (0700), as XDG_RUNTIME_DIR must be, and removed when the run ends.
    let runtime = tempfile::Builder::new()
        .prefix("srt-xdg-")
        .tempdir()
        .map_err(|e| format!("no temporary directory: {e}"))?;
    let out = Command::new(env!("CARGO_BIN_EXE_srt-console"))
        .args(["--frames", "150", "--camera-scale", "1.0", "--log-dir"])
        .arg(runtime.path().join("sessions"))
        .env("DISPLAY", &display)
        .env("XDG_RUNTIME_DIR", runtime.path())
        .output();
    let _ = xvfb.kill();
    let _ = xvfb.wait();
    let out = out.map_err(|e| format!("cannot run srt-console: {e}"))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .ok_or_else(|| {
            format!(
                "no frame report (exit {:?}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            )
        })?;
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let get = |k: &str| {
        v[k].as_f64()
            .ok_or_else(|| format!("report lacks {k}: {line}"))
    };
    Ok(WindowResult {
        frame_p50_ms: get("frame_p50_ms")?,
        frame_p95_ms: get("frame_p95_ms")?,
        ui_p50_ms: get("ui_p50_ms")?,
        ui_p95_ms: get("ui_p95_ms")?,
    })
}

fn main() {
    let all = Instant::now();
    println!("SRT Console benchmarks (machines are noisy: medians and percentiles)\n");

    println!(
        "[1] Deadman release -> first hold command (goal: never more than one period, {PERIOD_MS} ms)"
    );
    let release = bench_release(1000);
    let l = &release.latencies_ms;
    let over = l.iter().filter(|v| **v > PERIOD_MS).count();
    println!(
        "    trials {}  failures {}  median {:.3} ms  p99 {:.3} ms  max {:.3} ms  > {PERIOD_MS} ms: {}  (early ticks {})",
        l.len(),
        release.failures,
        quantile(l, 0.5),
        quantile(l, 0.99),
        max(l),
        over,
        release.early_ticks
    );
    // The trials during which the hypervisor took a CPU away, told apart: such a stall is
    // the host's, not the control loop's.
    let unstolen: Vec<f64> = l
        .iter()
        .zip(&release.stolen)
        .filter(|(_, stolen)| !**stolen)
        .map(|(v, _)| *v)
        .collect();
    let over_stolen = l
        .iter()
        .zip(&release.stolen)
        .filter(|(v, stolen)| **stolen && **v > PERIOD_MS)
        .count();
    if steal_ticks().is_some() {
        println!(
            "    hypervisor steal (/proc/stat) during {} trials, {over_stolen} of the {over} over {PERIOD_MS} ms; the {} trials without: p99 {:.3} ms  max {:.3} ms\n",
            l.len() - unstolen.len(),
            unstolen.len(),
            quantile(&unstolen, 0.99),
            max(&unstolen)
        );
    } else {
        println!("    (this machine reports no hypervisor steal: every trial counts as without)\n");
    }

    println!(
        "[2] Control-loop lateness at 100 Hz, GUI rendering + inference running, scale 0.5 (goal: p99 < 1 ms)"
    );
    // The same console at normal priority first (the baseline), then at real-time priority.
    let normal = bench_jitter(15.0, false);
    let jitter = bench_jitter(15.0, true);
    for (name, r) in [
        ("normal priority", &normal),
        ("real-time priority", &jitter),
    ] {
        let j = &r.lateness_ms;
        println!(
            "    {name}: ticks {} (last {} kept)  GUI frames {} (Running in {})  p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms  overruns {}  final state {:?}  ({})",
            r.ticks,
            j.len(),
            r.frames,
            r.running_frames,
            quantile(j, 0.5),
            quantile(j, 0.99),
            max(j),
            r.overruns,
            r.final_state,
            match &r.realtime {
                Ok(()) => "real-time granted".to_owned(),
                Err(e) => e.clone(),
            }
        );
        for left in &r.left_running {
            println!("    left Running {left}");
        }
    }
    println!(
        "    p99 ratio real-time / normal: {:.3}\n",
        quantile(&jitter.lateness_ms, 0.99) / quantile(&normal.lateness_ms, 0.99)
    );
    let j = &jitter.lateness_ms;

    println!(
        "[3] GUI frame time, four native-resolution feeds at 30 fps, overlays on (goal: p95 < 16 ms)"
    );
    let frames = bench_frames(200);
    println!(
        "    frames {} (Running in {})  step p50 {:.2} ms  p95 {:.2} ms  |  step+render p50 {:.2} ms  p95 {:.2} ms",
        frames.frame_ms.len(),
        frames.running_frames,
        quantile(&frames.step_ms, 0.5),
        quantile(&frames.step_ms, 0.95),
        quantile(&frames.frame_ms, 0.5),
        quantile(&frames.frame_ms, 0.95)
    );
    println!("    final state {}", frames.final_state);
    for (camera, fps, (w, h)) in &frames.fps {
        println!("    feed {camera:?}: {w}x{h} at {fps:.1} fps as the GUI sees it");
    }
    println!();

    println!(
        "[4] The real window (eframe, wgpu on Mesa lavapipe) under Xvfb, 1600x1000, native-resolution feeds: frame interval over 150 frames"
    );
    let window = bench_window();
    match &window {
        Ok(w) => println!(
            "    frame p50 {:.1} ms  p95 {:.1} ms  (ui alone p50 {:.2} ms, p95 {:.2} ms)\n",
            w.frame_p50_ms, w.frame_p95_ms, w.ui_p50_ms, w.ui_p95_ms
        ),
        Err(e) => println!("    skipped: {e}\n"),
    }

    let verdict = |ok: bool| if ok { "met" } else { "NOT met" };
    // A case measured while the loop was not Running the whole time measured something else
    // (a Holding loop sends nothing): it says so instead of met or not.
    let share = |running: usize, of: usize| {
        if of == 0 {
            0.0
        } else {
            running as f64 / of as f64
        }
    };
    let judged = |running_share: f64, ok: bool| {
        if running_share < 1.0 {
            format!(
                "not measured (Running {:.0} % of it)",
                running_share * 100.0
            )
        } else {
            verdict(ok).to_owned()
        }
    };
    let lateness_share = share(jitter.running_frames, jitter.frames);
    let frames_share = share(frames.running_frames, frames.frame_ms.len());
    println!("Summary");
    println!(
        "| benchmark                         | goal          | p50        | tail                 | max        | result  |"
    );
    println!(
        "|-----------------------------------|---------------|------------|----------------------|------------|---------|"
    );
    println!(
        "| deadman release -> hold ({} trials) | <= 10 ms all  | {:>7.3} ms | p99 {:>9.3} ms     | {:>7.3} ms | {} |",
        l.len(),
        quantile(l, 0.5),
        quantile(l, 0.99),
        max(l),
        verdict(over == 0 && release.failures == 0 && !l.is_empty())
    );
    println!(
        "| the same, trials without steal ({}) | <= 10 ms all  | {:>7.3} ms | p99 {:>9.3} ms     | {:>7.3} ms | {} |",
        unstolen.len(),
        quantile(&unstolen, 0.5),
        quantile(&unstolen, 0.99),
        max(&unstolen),
        verdict(
            !unstolen.is_empty()
                && release.failures == 0
                && unstolen.iter().all(|v| *v <= PERIOD_MS)
        )
    );
    println!(
        "| control lateness, 100 Hz, GUI on  | p99 < 1 ms    | {:>7.3} ms | p99 {:>9.3} ms     | {:>7.3} ms | {} |",
        quantile(j, 0.5),
        quantile(j, 0.99),
        max(j),
        judged(lateness_share, quantile(j, 0.99) < 1.0)
    );
    println!(
        "| GUI step (ui + tessellation)      | -             | {:>7.2} ms | p95 {:>9.2} ms     | {:>7.2} ms | -       |",
        quantile(&frames.step_ms, 0.5),
        quantile(&frames.step_ms, 0.95),
        max(&frames.step_ms)
    );
    println!(
        "| GUI step + render (lavapipe)      | p95 < 16 ms   | {:>7.2} ms | p95 {:>9.2} ms     | {:>7.2} ms | {} |",
        quantile(&frames.frame_ms, 0.5),
        quantile(&frames.frame_ms, 0.95),
        max(&frames.frame_ms),
        judged(frames_share, quantile(&frames.frame_ms, 0.95) < 16.0)
    );
    if let Ok(w) = &window {
        println!(
            "| real window frame (Xvfb)          | p95 < 16 ms   | {:>7.2} ms | p95 {:>9.2} ms     |          - | {} |",
            w.frame_p50_ms,
            w.frame_p95_ms,
            verdict(w.frame_p95_ms < 16.0)
        );
    }
    println!("\ntotal {:.1} s", all.elapsed().as_secs_f64());
}
