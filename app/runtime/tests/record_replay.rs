//! Record and replay of the control loop: a recorded session replays to the same commands,
//! bit for bit; a changed limit or a changed recorded value is reported at the first tick
//! that differs; the taps never slow the loop.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use srt_core::backend::{
    ArmCommand, ArmState, BackendError, RobotBackend, RobotCommand, RobotState,
};
use srt_core::camera::CameraId;
use srt_core::execution::{PolicyId, TimedChunk};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, Pose};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{
    DeadmanSample, DeadmanSource, GateState, PolicyInfo, Request, SafetyEvent, TeleopGoal,
};
use srt_core::time::{Clock, MonotonicClock, Timestamp};
use srt_runtime::control::{self, ControlConfig, ControlHandles, ControlLoop};
use srt_runtime::messages::ControlMessage;
use srt_runtime::record::{Record, Recorder, TickKind};
use srt_runtime::replay::{replay, replay_with};
use srt_runtime::tap::ControlTapEvent;

const POLICY: PolicyId = PolicyId(0x5E55);

/// A robot whose tools sit where the last servo goal put them; it can be made to fail.
#[derive(Clone)]
struct Fake {
    pose: Arc<Mutex<Bimanual<Pose>>>,
    now: Arc<Mutex<Timestamp>>,
    clock: Option<Arc<dyn Clock>>,
    disconnected: Arc<AtomicBool>,
}

impl Fake {
    fn new(clock: Option<Arc<dyn Clock>>) -> Fake {
        Fake {
            pose: Arc::new(Mutex::new(Bimanual::new(
                Pose::translation(0.01, 0.0, 0.1),
                Pose::translation(-0.01, 0.0, 0.1),
            ))),
            now: Arc::new(Mutex::new(Timestamp::ZERO)),
            clock,
            disconnected: Arc::new(AtomicBool::new(false)),
        }
    }
    fn time(&self) -> Timestamp {
        self.clock
            .as_ref()
            .map_or_else(|| *self.now.lock().unwrap(), |c| c.now())
    }
}

impl RobotBackend for Fake {
    fn name(&self) -> &str {
        "fake"
    }
    fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
        if self.disconnected.load(Ordering::Relaxed) {
            return Err(BackendError::Disconnected {
                backend: "fake".to_owned(),
                reason: "unplugged".to_owned(),
            });
        }
        let now = self.time();
        let pose = *self.pose.lock().unwrap();
        Ok(Some(RobotState {
            arms: pose.map(|_, p| ArmState::ready(p, 0.3, now)),
            received_at: now,
            operator_present: None,
        }))
    }
    fn send(&mut self, command: RobotCommand) -> Result<(), BackendError> {
        if let ArmCommand::ServoCp {
            camera_from_tool, ..
        } = command.command
        {
            *self.pose.lock().unwrap().get_mut(command.arm) = camera_from_tool;
        }
        Ok(())
    }
}

fn policy_info() -> PolicyInfo {
    PolicyInfo {
        name: "recorded".to_owned(),
        id: POLICY,
        representation: ActionRepresentation::HybridRelative,
        cameras: CameraId::ALL.to_vec(),
    }
}

/// A chunk observed at `at` moving +x by 0.1 mm per 10 ms step from `from`.
fn chunk(at: Timestamp, from: Bimanual<Pose>, sequence: u64) -> TimedChunk {
    let targets: Vec<BimanualTarget> = (0..50)
        .map(|j| {
            from.map(|_, p| {
                ArmTarget::new(
                    Pose::translation(0.0001 * f64::from(j), 0.0, 0.0) * p,
                    0.3 + 0.001 * f64::from(j),
                )
            })
        })
        .collect();
    TimedChunk {
        targets: targets.into(),
        observed_at: at,
        anchor_measured_at: Bimanual::new(at, at),
        frames_span_s: 0.0,
        policy: POLICY,
        inferred_at: at,
        step_s: 0.01,
        sequence,
    }
}

/// A control loop (normal priority) over `fake`, and the receiver of its events (kept by
/// the caller for as long as the loop runs).
fn fake_loop(fake: &Fake) -> (ControlLoop, ControlHandles, mpsc::Receiver<SafetyEvent>) {
    let (events, events_rx) = mpsc::sync_channel(100_000);
    let (control, handles) = ControlLoop::new(
        Box::new(fake.clone()),
        ControlConfig {
            realtime: false,
            ..ControlConfig::default()
        },
        events,
    )
    .unwrap();
    (control, handles, events_rx)
}

struct Session {
    control: ControlLoop,
    handles: ControlHandles,
    fake: Fake,
    t: Timestamp,
    sequence: u64,
}

impl Session {
    fn tick(&mut self, held: Option<bool>, with_chunk: bool) -> GateState {
        // A period plus an odd number of nanoseconds, so times are not round.
        self.t = Timestamp::from_nanos(self.t.as_nanos() + 10_000_037);
        *self.fake.now.lock().unwrap() = self.t;
        for c in CameraId::ALL {
            self.handles.camera_times.record(c, self.t);
        }
        if let Some(held) = held {
            self.handles
                .send(ControlMessage::Deadman(DeadmanSample {
                    source: DeadmanSource::Keyboard,
                    held,
                    sampled_at: self.t,
                }))
                .unwrap();
        }
        if with_chunk {
            let from = *self.fake.pose.lock().unwrap();
            self.handles.chunks.put(chunk(self.t, from, self.sequence));
            self.sequence += 1;
        }
        self.control.tick(self.t)
    }
}

/// A session with teleoperation, arming, presses and releases, chunks, a stop, a policy
/// failure and a lost backend, recorded; returns the record's path and the commands sent.
fn record_session(dir: &std::path::Path) -> std::path::PathBuf {
    let fake = Fake::new(None);
    let (events, _events_rx) = mpsc::sync_channel(100_000);
    let config = ControlConfig {
        realtime: false,
        ..ControlConfig::default()
    };
    let (mut control, handles) = ControlLoop::new(Box::new(fake.clone()), config, events).unwrap();
    let path = dir.join("control.jsonl");
    let (recorder, sink) = Recorder::create(&path, &control.record_header(), 4096).unwrap();
    control.record_into(sink);
    let mut s = Session {
        control,
        handles,
        fake,
        t: Timestamp::from_secs_f64(1.0),
        sequence: 0,
    };
    for _ in 0..5 {
        s.tick(None, false);
    }
    // Teleoperation from Idle: a goal 1 mm off, then the clutch released.
    for _ in 0..10 {
        let pose = *s.fake.pose.lock().unwrap();
        let goal = TeleopGoal {
            psm1: Some(ArmTarget::new(
                Pose::translation(0.0002, 0.0, 0.0) * pose.psm1,
                0.31,
            )),
            psm2: None,
            sampled_at: Timestamp::from_nanos(s.t.as_nanos() + 10_000_037),
        };
        s.handles.send(ControlMessage::Teleop(goal)).unwrap();
        s.tick(None, false);
    }
    s.handles
        .send(ControlMessage::Teleop(TeleopGoal {
            psm1: None,
            psm2: None,
            sampled_at: s.t,
        }))
        .unwrap();
    for _ in 0..3 {
        s.tick(None, false);
    }
    assert_eq!(s.control.state(), GateState::Idle);
    s.handles
        .send(ControlMessage::Gate(Request::Arm(policy_info())))
        .unwrap();
    assert_eq!(s.tick(Some(false), false), GateState::Armed);
    let mut running = 0;
    for i in 0..80 {
        running += u32::from(s.tick(Some(true), i % 2 == 0) == GateState::Running);
    }
    assert!(running > 70, "it ran: {running} ticks");
    // A release (holds), then a new press (runs again).
    for _ in 0..5 {
        assert_eq!(s.tick(Some(false), false), GateState::Holding);
    }
    for i in 0..40 {
        s.tick(Some(true), i % 2 == 0);
    }
    assert_eq!(s.control.state(), GateState::Running);
    // An early tick on a release.
    s.handles
        .send(ControlMessage::Deadman(DeadmanSample {
            source: DeadmanSource::Keyboard,
            held: false,
            sampled_at: s.t,
        }))
        .unwrap();
    s.t = Timestamp::from_nanos(s.t.as_nanos() + 1_000_001);
    s.control.tick_as(s.t, false);
    for i in 0..20 {
        s.tick(Some(true), i % 2 == 0);
    }
    // A policy failure faults; acknowledged.
    s.handles
        .failures
        .push("the policy returned NaN".to_owned());
    for _ in 0..3 {
        s.tick(Some(true), false);
    }
    assert_eq!(s.control.state(), GateState::Fault);
    s.handles
        .send(ControlMessage::Gate(Request::AcknowledgeFault))
        .unwrap();
    s.tick(Some(false), false);
    // Arm again, run, then the robot is unplugged mid-run.
    s.handles
        .send(ControlMessage::Gate(Request::Arm(policy_info())))
        .unwrap();
    s.tick(Some(false), false);
    for i in 0..30 {
        s.tick(Some(true), i % 2 == 0);
    }
    s.fake.disconnected.store(true, Ordering::Relaxed);
    for _ in 0..20 {
        s.tick(Some(true), false);
    }
    assert_ne!(s.control.state(), GateState::Running);
    s.fake.disconnected.store(false, Ordering::Relaxed);
    for _ in 0..5 {
        s.tick(Some(false), false);
    }
    s.control.shutdown(s.t.add_secs_f64(0.005));
    drop(s);
    let summary = recorder.finish().unwrap();
    assert_eq!(summary.end.dropped, 0);
    path
}

#[test]
fn a_recorded_session_replays_to_the_same_commands_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let path = record_session(dir.path());
    let record = Record::read(&path).unwrap();
    let end = record.end.unwrap();
    assert_eq!(end.ticks, record.ticks.len() as u64);
    assert_eq!(record.missing_ticks(), 0);
    let kinds = |k: TickKind| record.ticks.iter().filter(|t| t.kind == k).count();
    assert_eq!(kinds(TickKind::Early), 1);
    assert_eq!(kinds(TickKind::Shutdown), 1);
    let sent: usize = record.ticks.iter().map(|t| t.sent.len()).sum();
    let servos = record
        .ticks
        .iter()
        .flat_map(|t| &t.sent)
        .filter(|s| matches!(s.command.command, ArmCommand::ServoCp { .. }))
        .count();
    assert!(servos > 200, "servo commands recorded: {servos}");
    assert!(record.ticks.iter().any(|t| t.chunk.is_some()));
    assert!(record.ticks.iter().any(|t| t.failure.is_some()));
    assert!(record.ticks.iter().any(|t| t.state_error.is_some()));
    let gates: Vec<GateState> = record.ticks.iter().map(|t| t.gate).collect();
    for state in [
        GateState::Teleop,
        GateState::Armed,
        GateState::Running,
        GateState::Holding,
        GateState::Fault,
    ] {
        assert!(gates.contains(&state), "{state} never recorded");
    }

    let report = replay(&record).unwrap();
    assert_eq!(report.divergence, None, "{report}");
    assert_eq!(report.ticks, record.ticks.len() as u64);
    assert_eq!(report.commands, sent as u64);
    assert_eq!(
        report.to_string(),
        format!("identical: {} ticks, {sent} commands", record.ticks.len())
    );
}

#[test]
fn a_changed_recorded_command_is_reported_at_its_tick() {
    let dir = tempfile::tempdir().unwrap();
    let mut record = Record::read(&record_session(dir.path())).unwrap();
    // The 100th servo command's jaw, one bit off.
    let (tick, index) = record
        .ticks
        .iter()
        .enumerate()
        .flat_map(|(i, t)| {
            t.sent
                .iter()
                .enumerate()
                .filter(|(_, s)| matches!(s.command.command, ArmCommand::ServoCp { .. }))
                .map(move |(j, _)| (i, j))
        })
        .nth(100)
        .unwrap();
    let original = record.ticks[tick].sent[index].command;
    if let ArmCommand::ServoCp { jaw_rad, .. } = &mut record.ticks[tick].sent[index].command.command
    {
        *jaw_rad = f64::from_bits(jaw_rad.to_bits() ^ 1);
    }
    // Written and read back: the file carries the change exactly.
    let changed = dir.path().join("changed.jsonl");
    record.write(&changed).unwrap();
    let record = Record::read(&changed).unwrap();
    let report = replay(&record).unwrap();
    let d = report.divergence.clone().expect("the changed bit is found");
    assert_eq!(d.tick, record.ticks[tick].tick);
    assert_eq!(d.command_index, index);
    assert_eq!(d.actual, Some(original));
    assert_eq!(d.expected, Some(record.ticks[tick].sent[index].command));
    assert_eq!(d.expected_gate, d.actual_gate);
    assert!(
        report.to_string().contains(&format!("tick {}", d.tick)),
        "{report}"
    );
}

#[test]
fn a_tighter_step_limit_diverges_at_the_first_step_it_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let record = Record::read(&record_session(dir.path())).unwrap();
    let mut config = record.header.control.clone();
    // Teleoperation's goals are step-limited to 0.2 mm a tick; 0.05 mm changes the first.
    config.safety.max_step_translation_m = 0.000_05;
    let report = replay_with(&record, config).unwrap();
    let d = report
        .divergence
        .clone()
        .expect("a tighter limit acts differently");
    let first_teleop = record
        .ticks
        .iter()
        .position(|t| t.gate == GateState::Teleop)
        .unwrap();
    assert_eq!(d.tick, record.ticks[first_teleop].tick, "{report}");
    assert_eq!(
        report.ticks,
        first_teleop as u64 + 1,
        "the ticks before it matched"
    );
}

#[test]
fn numbers_round_trip_exactly_through_the_record() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut values: Vec<f64> = (0..20_000)
        .map(|_| f64::from_bits(rng.random::<u64>()))
        .filter(|v| v.is_finite())
        .collect();
    values.extend([
        0.1 + 0.2,
        -0.0,
        f64::MIN_POSITIVE,
        f64::MIN_POSITIVE / 3.0,
        f64::MAX,
        1.0 / 3.0,
        9_007_199_254_740_993.0,
    ]);
    for v in values {
        let text = serde_json::to_string(&v).unwrap();
        let back: f64 = serde_json::from_str(&text).unwrap();
        assert_eq!(back.to_bits(), v.to_bits(), "{v:e} written as {text}");
    }
}

#[test]
fn a_record_of_the_real_control_thread_replays_identically() {
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let fake = Fake::new(Some(Arc::clone(&clock)));
    let (mut control, handles, _events_rx) = fake_loop(&fake);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("thread.jsonl");
    let (recorder, sink) = Recorder::create(&path, &control.record_header(), 4096).unwrap();
    control.record_into(sink);
    let mut thread = control::spawn(control, Arc::clone(&clock)).unwrap();
    let deadman = |held: bool| {
        handles
            .send(ControlMessage::Deadman(DeadmanSample {
                source: DeadmanSource::Keyboard,
                held,
                sampled_at: clock.now(),
            }))
            .unwrap();
    };
    let cameras = || {
        for c in CameraId::ALL {
            handles.camera_times.record(c, clock.now());
        }
    };
    cameras();
    // Idle first (the first tick has no robot state yet, and arming is refused then).
    let idle = std::time::Instant::now();
    while handles.snapshot().gate.state != GateState::Idle {
        assert!(idle.elapsed() < Duration::from_secs(5), "never idle");
        std::thread::sleep(Duration::from_millis(2));
    }
    handles
        .send(ControlMessage::Gate(Request::Arm(policy_info())))
        .unwrap();
    // Armed, released: the press that follows starts it.
    let armed = std::time::Instant::now();
    while handles.snapshot().gate.state != GateState::Armed {
        assert!(armed.elapsed() < Duration::from_secs(5), "never armed");
        cameras();
        deadman(false);
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut sequence = 0;
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_millis(600) {
        cameras();
        let held = !(300..350).contains(&start.elapsed().as_millis());
        deadman(held);
        let from = *fake.pose.lock().unwrap();
        handles.chunks.put(chunk(clock.now(), from, sequence));
        sequence += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    let servos = handles.snapshot().servo_commands;
    thread.stop();
    let summary = recorder.finish().unwrap();
    assert!(servos > 10, "it streamed: {servos} servo commands");
    let record = Record::read(&path).unwrap();
    assert_eq!(summary.end.ticks, record.ticks.len() as u64);
    assert!(record.ticks.len() > 40, "{} ticks", record.ticks.len());
    let report = replay(&record).unwrap();
    assert_eq!(report.divergence, None, "{report}");
    assert!(report.commands > 20, "{report}");
}

#[test]
fn a_slow_tap_subscriber_loses_values_and_a_fast_one_gets_every_one_in_order() {
    let fake = Fake::new(None);
    let (control, handles, _events_rx) = fake_loop(&fake);
    let slow = handles.tap.subscribe(4);
    let fast = handles.tap.subscribe(100_000);
    let mut s = Session {
        control,
        handles,
        fake,
        t: Timestamp::from_secs_f64(1.0),
        sequence: 0,
    };
    s.handles
        .send(ControlMessage::Gate(Request::Arm(policy_info())))
        .unwrap();
    s.tick(Some(false), false);
    let started = std::time::Instant::now();
    for i in 0..300 {
        s.tick(Some(true), i % 2 == 0);
    }
    // Nobody reads the slow one: ticking never waited for it.
    assert!(started.elapsed() < Duration::from_secs(5));
    let received: Vec<ControlTapEvent> = fast.try_iter().collect();
    let states = received
        .iter()
        .filter(|e| matches!(e, ControlTapEvent::State { .. }))
        .count();
    let commands: Vec<RobotCommand> = received
        .iter()
        .filter_map(|e| match e {
            ControlTapEvent::Command { command, .. } => Some(*command),
            ControlTapEvent::State { .. } => None,
        })
        .collect();
    assert_eq!(states, 301, "one state per tick");
    assert_eq!(fast.dropped(), 0);
    // In order: each tick's state, then its commands; times never go back.
    let times: Vec<Timestamp> = received
        .iter()
        .map(|e| match e {
            ControlTapEvent::State { at, .. } | ControlTapEvent::Command { at, .. } => *at,
        })
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
    let servos = commands
        .iter()
        .filter(|c| matches!(c.command, ArmCommand::ServoCp { .. }))
        .count() as u64;
    assert_eq!(servos, 2 * s.handles.snapshot().servo_commands);
    assert!(
        commands.iter().all(|c| ArmId::ALL.contains(&c.arm)),
        "commands name their arm"
    );
    assert_eq!(slow.try_iter().count(), 4);
    assert_eq!(slow.dropped(), received.len() as u64 - 4);
}

#[test]
fn a_pipeline_on_the_replay_backend_shows_the_recorded_states() {
    use srt_runtime::config::ConsoleConfig;
    use srt_runtime::factory::TaskId;
    use srt_runtime::pipeline::{Pipeline, PipelineSettings};
    use srt_runtime::replay::{PLAYBACK_NAME, ReplayFactory};

    let dir = tempfile::tempdir().unwrap();
    let path = record_session(dir.path());
    let record = Record::read(&path).unwrap();
    let recorded: Vec<Pose> = record
        .ticks
        .iter()
        .filter_map(|t| {
            t.state
                .as_ref()
                .map(|s| s.arms.psm1.measured_camera_from_tool)
        })
        .collect();
    let mut config = ConsoleConfig::default();
    config.console.log_dir = std::path::PathBuf::new();
    config.control.realtime = false;
    config.replay.record = path;
    let (events, _events_rx) = mpsc::sync_channel(100_000);
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let settings = PipelineSettings {
        config,
        clock,
        events,
        factory: Arc::new(ReplayFactory),
    };
    let mut pipeline = Pipeline::start(&settings, &TaskId::from("recorded")).unwrap();
    assert_eq!(pipeline.record_path(), None, "no log dir: no record");
    let mut seen: Vec<Pose> = Vec::new();
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_millis(1500) {
        let snapshot = pipeline.control.snapshot();
        assert_eq!(snapshot.backend, PLAYBACK_NAME);
        if let Some(robot) = snapshot.robot.as_ref() {
            let pose = robot.arms.psm1.measured_camera_from_tool;
            if seen.last() != Some(&pose) {
                seen.push(pose);
            }
        }
        std::thread::sleep(Duration::from_millis(3));
    }
    pipeline.stop();
    assert!(seen.len() > 10, "{} distinct states shown", seen.len());
    // Every pose shown is one recorded, in the recorded order.
    let mut from = 0;
    for pose in &seen {
        let at = recorded[from..]
            .iter()
            .position(|p| p == pose)
            .unwrap_or_else(|| panic!("{pose:?} was not recorded (after state {from})"));
        from += at;
    }
}

/// A file that takes `left` bytes and then fails, as a full disk does.
struct FillsUp {
    left: Arc<Mutex<usize>>,
}

impl std::io::Write for FillsUp {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut left = self.left.lock().unwrap();
        if *left < buf.len() {
            return Err(std::io::Error::other("No space left on device"));
        }
        *left -= buf.len();
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_writer_that_fails_says_so_while_the_loop_keeps_running() {
    let fake = Fake::new(None);
    let (events, _events_rx) = mpsc::sync_channel(100_000);
    let config = ControlConfig {
        realtime: false,
        ..ControlConfig::default()
    };
    let (control, handles) = ControlLoop::new(Box::new(fake.clone()), config, events).unwrap();
    let header = control.record_header();
    let header_bytes = serde_json::to_vec(&header).unwrap().len() + 1;
    let (recorder, sink) = Recorder::to_writer(
        Box::new(FillsUp {
            left: Arc::new(Mutex::new(header_bytes + 20_000)),
        }),
        &header,
        64,
    )
    .unwrap();
    let mut control = control;
    control.record_into(sink);
    let mut s = Session {
        control,
        handles,
        fake,
        t: Timestamp::from_secs_f64(1.0),
        sequence: 0,
    };
    assert_eq!(recorder.health().error, None);
    let started = std::time::Instant::now();
    while recorder.health().error.is_none() {
        s.tick(None, false);
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "the writer's failure never showed"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let health = recorder.health();
    assert!(
        health
            .error
            .as_deref()
            .unwrap()
            .contains("No space left on device"),
        "{health:?}"
    );
    // The loop is unaffected.
    assert_eq!(s.tick(None, false), GateState::Idle);
    s.control.shutdown(s.t);
    drop(s);
    assert!(
        recorder.finish().is_err(),
        "a failed record does not finish cleanly"
    );
}
