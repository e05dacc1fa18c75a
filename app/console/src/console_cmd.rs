//! The console itself: the window (default) or the same pipeline headless.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use srt_console::config::{ConsoleConfig, default_config_path};
use srt_console::control::ControlMessage;
use srt_console::gui::ConsoleApp;
use srt_console::inference::PolicySource;
use srt_console::pipeline::{Pipeline, PipelineSettings, find_bundles};
use srt_console::session_log::SessionLog;
use srt_core::frames::{ArmId, translation_distance_m};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{DeadmanSample, DeadmanSource, GateState, Request};
use srt_core::time::{Clock, MonotonicClock};
use srt_sim::tasks::Task;

/// Options of the console (no subcommand).
#[derive(Debug, Args)]
pub struct ConsoleArgs {
    /// Console configuration file (default: assets/config/console.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Task: `tissue_lift`, `needle_handover` or `knot_tying`.
    #[arg(long)]
    task: Option<Task>,
    /// Seed of the scene's randomized start.
    #[arg(long)]
    seed: Option<u64>,
    /// Representation of the scripted policy: `camera_centric`, `tool_centric`, `hybrid_relative`.
    #[arg(long)]
    representation: Option<ActionRepresentation>,
    /// Policy to select: `scripted`, or a bundle directory.
    #[arg(long)]
    policy: Option<String>,
    /// More directories to list bundles from (repeatable); headless, `--policy NAME` picks
    /// a bundle directory called NAME among them.
    #[arg(long = "policy-dir")]
    policy_dirs: Vec<PathBuf>,
    /// Deadman sources, comma-separated: keyboard, `on_screen`, gamepad, `foot_pedal`,
    /// `operator_present`. Every one listed must be held.
    #[arg(long, value_delimiter = ',', value_parser = parse_source)]
    deadman: Option<Vec<DeadmanSource>>,
    /// Session log directory (empty: no file).
    #[arg(long)]
    log_dir: Option<PathBuf>,
    /// Scale of the simulated cameras' resolution (1: the paper's).
    #[arg(long)]
    camera_scale: Option<f64>,
    /// Control-loop rate, hertz.
    #[arg(long)]
    rate_hz: Option<f64>,
    /// ONNX Runtime's shared library.
    #[arg(long)]
    onnxruntime: Option<PathBuf>,
    /// Run without a window: load the policy, arm it, hold a simulated deadman, report.
    #[arg(long)]
    headless: bool,
    /// Headless: how long to run, seconds.
    #[arg(long, default_value_t = 10.0)]
    duration_s: f64,
    /// Headless: how long the simulated deadman is held after arming, seconds.
    #[arg(long, default_value_t = 5.0)]
    hold_s: f64,
    /// Window: close after this many frames and print their frame times (JSON), for smoke
    /// tests, screenshots and measuring the real window.
    #[arg(long)]
    frames: Option<u64>,
}

fn parse_source(text: &str) -> Result<DeadmanSource, String> {
    serde_json::from_value(serde_json::Value::String(text.to_owned())).map_err(|_| {
        format!(
            "unknown deadman source {text:?}; expected keyboard, on_screen, gamepad, foot_pedal or operator_present"
        )
    })
}

/// Project-relative defaults resolve against the project root when the working directory
/// is elsewhere.
fn resolve(path: &Path) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_path_buf();
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let candidate = root.join(path);
    if candidate.exists() {
        candidate
    } else {
        path.to_path_buf()
    }
}

fn load_config(args: &ConsoleArgs) -> Result<ConsoleConfig> {
    let path = args.config.clone().unwrap_or_else(default_config_path);
    let mut config = ConsoleConfig::load(&path)?;
    let c = &mut config;
    if let Some(t) = args.task {
        c.console.task = t;
    }
    if let Some(s) = args.seed {
        c.console.seed = s;
    }
    if let Some(r) = args.representation {
        c.console.representation = r;
    }
    if let Some(d) = &args.deadman {
        c.deadman.sources.clone_from(d);
    }
    if let Some(d) = &args.log_dir {
        c.console.log_dir.clone_from(d);
    }
    if let Some(s) = args.camera_scale {
        c.cameras.scale = s;
    }
    if let Some(r) = args.rate_hz {
        c.control.rate_hz = r;
    }
    if let Some(o) = &args.onnxruntime {
        c.policies.onnxruntime = Some(o.clone());
    }
    c.policies.dirs = c.policies.dirs.iter().map(|d| resolve(d)).collect();
    config
        .validate(Path::new("command-line flags"))
        .context("checking the settings")?;
    Ok(config)
}

/// Runs the console.
pub fn run(args: &ConsoleArgs) -> Result<()> {
    let config = load_config(args)?;
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let log_dir =
        (!config.console.log_dir.as_os_str().is_empty()).then(|| config.console.log_dir.clone());
    let settings_text = serde_json::to_string(&config).unwrap_or_default();
    if args.headless {
        let log = SessionLog::start(log_dir.as_deref(), Arc::clone(&clock))?;
        log.note(format!("settings: {settings_text}"));
        let settings = PipelineSettings {
            config: config.clone(),
            clock: Arc::clone(&clock),
            events: log.event_sender(),
        };
        return headless(args, &settings, &log, config.console.task);
    }
    let mut app = ConsoleApp::launch(config, clock, log_dir.as_deref(), &args.policy_dirs)?;
    app.log().note(format!("settings: {settings_text}"));
    if let Some(p) = &args.policy
        && p != "scripted"
        && !app.select_policy(p)
    {
        bail!("no policy matching {p:?} among the bundles found");
    }
    let frames_left = args.frames;
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("SRT Console")
            .with_inner_size([1600.0, 1000.0]),
        ..Default::default()
    };
    eframe::run_native(
        "SRT Console",
        options,
        Box::new(move |_cc| {
            Ok(Box::new(FrameLimited {
                app,
                frames_left,
                starts: Vec::new(),
            }))
        }),
    )
    .map_err(|e| anyhow::anyhow!("the window failed: {e}"))?;
    Ok(())
}

/// The app, closing itself after a number of frames when asked to.
struct FrameLimited {
    app: ConsoleApp,
    frames_left: Option<u64>,
    /// When each frame started: the real frame time (ui, tessellation, rendering,
    /// presentation) is the interval between them.
    starts: Vec<Instant>,
}

impl eframe::App for FrameLimited {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.starts.push(Instant::now());
        self.app.ui(ui);
        if let Some(n) = self.frames_left.as_mut() {
            if *n == 0 {
                self.report_frames();
                self.frames_left = None;
                ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
            } else {
                *n -= 1;
            }
        }
    }
}

impl FrameLimited {
    /// Prints the frame times of a `--frames` run (the first 10 frames warm up).
    fn report_frames(&self) {
        use srt_console::bus::quantile;
        let intervals_ms: Vec<f64> = self
            .starts
            .windows(2)
            .skip(10)
            .map(|w| (w[1] - w[0]).as_secs_f64() * 1e3)
            .collect();
        let ui_ms: Vec<f64> = self
            .app
            .frame_times
            .recent_s
            .iter()
            .map(|s| s * 1e3)
            .collect();
        let report = serde_json::json!({
            "frames": intervals_ms.len(),
            "frame_p50_ms": quantile(intervals_ms.iter().copied(), 0.5),
            "frame_p95_ms": quantile(intervals_ms.iter().copied(), 0.95),
            "ui_p50_ms": quantile(ui_ms.iter().copied(), 0.5),
            "ui_p95_ms": quantile(ui_ms.iter().copied(), 0.95),
        });
        #[allow(clippy::print_stdout)] // the run's report
        {
            println!("{report}");
        }
    }
}

#[derive(Serialize)]
struct HeadlessReport {
    task: String,
    policy: String,
    representation: String,
    states: Vec<String>,
    reached_running: bool,
    fault: Option<String>,
    servo_commands: u64,
    hold_commands: u64,
    psm1_moved_mm: f64,
    psm2_moved_mm: f64,
    inference_median_ms: f64,
    inference_p95_ms: f64,
    queries: u64,
    control_ticks: u64,
    control_p99_lateness_ms: f64,
    /// The scripted expert's newest rollout, through the task's detector: a prediction of
    /// what executing its newest chunk (often a preview) would achieve, not the live scene.
    task_detail: Option<String>,
    task_done: Option<bool>,
    /// The task's detector on the live simulator's scene at the end of the run (a snapshot
    /// taken after inference stopped); `None`: the simulator sent no snapshot.
    live_task_success: Option<bool>,
    live_task_detail: Option<String>,
    session_log: Option<String>,
}

/// The task's detector on the live simulation, now: stops inference (so it takes no
/// snapshot meant for this), then asks the simulator for a copy of itself.
fn live_task_success(pipeline: &mut Pipeline) -> Option<srt_sim::tasks::SuccessReport> {
    pipeline.inference.stop();
    let snapshots = pipeline.snapshots.as_ref()?;
    // One requested before inference stopped may be waiting: take it, then ask anew.
    let _ = snapshots.take();
    snapshots.request();
    wait_for(Duration::from_secs(1), || snapshots.take()).map(|(sim, _)| sim.success())
}

fn wait_for<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// The gate's states in order, from the state changes in the session log's recent events
/// (starting from the first change's `from`).
fn logged_states(log: &SessionLog) -> Vec<GateState> {
    let recent = log.recent();
    let recent = srt_console::bus::lock(&recent);
    let mut states = Vec::new();
    for e in &recent.events {
        if let srt_core::safety::EventKind::StateChanged { from, to } = &e.kind {
            if states.is_empty() {
                states.push(*from);
            }
            states.push(*to);
        }
    }
    states
}

fn headless(
    args: &ConsoleArgs,
    settings: &PipelineSettings,
    log: &SessionLog,
    task: Task,
) -> Result<()> {
    if !(args.duration_s > 0.0 && args.duration_s < 3600.0) {
        bail!(
            "--duration-s must be in (0, 3600) s, got {}",
            args.duration_s
        );
    }
    let mut pipeline = Pipeline::start_simulator(settings, task)?;
    let source = match args.policy.as_deref() {
        None | Some("scripted") => PolicySource::Scripted {
            representation: settings.config.console.representation,
        },
        Some(dir) => {
            let dir = resolve(Path::new(dir));
            // The configured places and every `--policy-dir`, as the window lists them.
            let mut dirs = settings.config.policies.dirs.clone();
            dirs.extend(args.policy_dirs.iter().cloned());
            let known = find_bundles(&dirs);
            PolicySource::Bundle {
                dir: known
                    .into_iter()
                    .find(|d| d.ends_with(&dir) || d.file_name() == dir.file_name())
                    .unwrap_or(dir),
            }
        }
    };
    pipeline.inference.load(source);
    let loaded = wait_for(Duration::from_secs(60), || {
        let s = pipeline.inference.status();
        if s.loading.is_some() {
            return None;
        }
        Some(s.loaded.ok_or_else(|| s.rejected.unwrap_or_default()))
    })
    .context("the policy did not load within 60 s")?
    .map_err(|reason| anyhow::anyhow!("the policy was rejected: {reason}"))?;
    wait_for(Duration::from_secs(10), || {
        (pipeline.control.snapshot().gate.state == GateState::Idle).then_some(())
    })
    .context("the robot did not come up (no Idle within 10 s)")?;
    wait_for(Duration::from_secs(30), || {
        let times = pipeline.control.camera_times.all();
        loaded
            .info
            .cameras
            .iter()
            .all(|c| times.iter().any(|(t, _)| t == c))
            .then_some(())
    })
    .context("the cameras delivered no frames within 30 s")?;
    let start_poses = pipeline
        .control
        .snapshot()
        .robot
        .as_ref()
        .map(srt_core::backend::RobotState::measured_poses);
    let send = |m: ControlMessage| pipeline.control.send(m).map_err(anyhow::Error::from);
    send(ControlMessage::SetExecution(loaded.execution))?;
    send(ControlMessage::Gate(Request::Arm(loaded.info.clone())))?;
    let mut states = vec![];
    let started = Instant::now();
    let sources = settings.config.deadman.sources.clone();
    let mut reached_running = false;
    while started.elapsed().as_secs_f64() < args.duration_s {
        let s = pipeline.control.snapshot();
        let state = s.gate.state;
        if states.last() != Some(&state) {
            states.push(state);
        }
        reached_running |= state == GateState::Running;
        if state == GateState::Fault {
            break;
        }
        // The simulated deadman: held from arming for `hold_s`, every configured source.
        // A hold for any other reason (a stale frame under load) needs a release and a new
        // press, as an operator would give.
        // So does a heartbeat this thread failed to keep (starved for 100 ms): the gate
        // waits for the release and the new press it would need from a surgeon.
        let repress = (state == GateState::Holding
            && !matches!(
                s.gate.hold_reason,
                Some(srt_core::safety::HoldReason::DeadmanReleased)
            )
            && s.gate.deadman_held)
            || !s.gate.awaiting_release.is_empty();
        let held =
            state != GateState::Idle && started.elapsed().as_secs_f64() < args.hold_s && !repress;
        let now = settings.clock.now();
        for source in &sources {
            send(ControlMessage::Deadman(DeadmanSample {
                source: *source,
                held,
                sampled_at: now,
            }))?;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let s = pipeline.control.snapshot();
    // The gate's own record of its states: sampling every 20 ms misses a state that lasts a
    // tick (a chunk that faults within 10 ms of Running). Its events reach the log's
    // thread through a channel, so wait for the final state to arrive there.
    let logged = wait_for(Duration::from_millis(500), || {
        let logged = logged_states(log);
        (logged.last() == Some(&s.gate.state)).then_some(logged)
    })
    .unwrap_or_else(|| logged_states(log));
    if logged.len() > 1 {
        states = logged;
    }
    reached_running |= states.contains(&GateState::Running);
    let status = pipeline.inference.status();
    let moved = |arm: ArmId| -> f64 {
        match (&start_poses, &s.robot) {
            (Some(a), Some(b)) => {
                translation_distance_m(a.get(arm), &b.arms.get(arm).measured_camera_from_tool) * 1e3
            }
            _ => 0.0,
        }
    };
    let p99 = s.stats.lateness_quantile_s(0.99);
    let live = live_task_success(&mut pipeline);
    let report = HeadlessReport {
        task: task.id().to_owned(),
        policy: loaded.info.name.clone(),
        representation: loaded.info.representation.id().to_owned(),
        states: states.iter().map(|s| s.label().to_owned()).collect(),
        reached_running,
        fault: s.gate.fault.as_ref().map(ToString::to_string),
        servo_commands: s.servo_commands,
        hold_commands: s.hold_commands,
        psm1_moved_mm: moved(ArmId::Psm1),
        psm2_moved_mm: moved(ArmId::Psm2),
        inference_median_ms: status.latency.median_ms,
        inference_p95_ms: status.latency.p95_ms,
        queries: status.latency.queries,
        control_ticks: s.stats.ticks,
        control_p99_lateness_ms: p99 * 1e3,
        task_detail: status.task_report.as_ref().map(|r| r.detail.clone()),
        task_done: status.task_report.as_ref().map(|r| r.success),
        live_task_success: live.as_ref().map(|r| r.success),
        live_task_detail: live.map(|r| r.detail),
        session_log: log.path().map(|p| p.display().to_string()),
    };
    drop(pipeline);
    #[allow(clippy::print_stdout)] // the command's report
    {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    if let Some(fault) = &report.fault {
        bail!("the run ended in a fault: {fault}");
    }
    if !report.reached_running {
        bail!("the policy never ran (states: {:?})", report.states);
    }
    Ok(())
}
