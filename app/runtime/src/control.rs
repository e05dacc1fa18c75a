//! The control loop: on its own named thread at 100 Hz by default, it reads the backend,
//! runs chunk execution and the safety gate, and sends commands.
//!
//! It never waits on the GUI, inference, cameras or disk, and a steady Running tick
//! allocates nothing. Everything reaches it through a bounded channel (deadman samples,
//! operator requests, teleoperation goals), a latest-value slot it only `try_take`s (chunks),
//! a failure queue nothing overwrites, or atomics (camera times); everything leaves through
//! a snapshot slot it publishes into without waiting, a latest-value slot it only
//! `try_put`s (query requests), a lock-free anchor history, or a bounded channel it never
//! blocks on (events, for the session log). [`ControlLoop::tick`] is the whole loop body,
//! driven by an injected time, so every rule is testable with a manual clock; [`spawn`]
//! runs it against a real one, and stopping it always tells the arms to hold.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::time::Duration;

use srt_core::backend::{ArmCommand, RobotBackend, RobotCommand, RobotState};
use srt_core::camera::CameraId;
use srt_core::execution::{
    ChunkExecutor, ExecutedTarget, ExecutionError, ExecutionMode, TimedChunk,
};
use srt_core::frames::{ArmId, BimanualTarget};
use srt_core::safety::{
    DeadmanSample, DeadmanSource, GateCommand, GateState, Request, ResumeRamp, SafetyConfig,
    SafetyEvent, SafetyGate, TickInput,
};
use srt_core::time::{Clock, Timestamp};
use thiserror::Error;

use crate::bus::{
    AnchorHistory, AnchorWriter, CAMERA_COUNT, CameraTimes, FailureQueue, Latest, SnapshotReader,
    SnapshotSlot, StoppableThread,
};
use crate::messages::{
    ControlMessage, ControlSnapshot, LATENESS_SAMPLES, NotListening, QueryPurpose, QueryRequest,
    SentCommand, TeleopGoal, TickStats,
};
use crate::record::{
    RecordHeader, RecordSink, RecordedChunk, RecordedMessage, SentRecord, TickKind,
};
use crate::tap::{ControlTapEvent, Tap};

/// Settings of the control loop (written into every control record's header).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControlConfig {
    /// Tick period, seconds.
    pub period_s: f64,
    /// The safety gate's limits.
    pub safety: SafetyConfig,
    /// How chunks are executed.
    pub execution: ExecutionMode,
    /// After a (re)start, targets blend from the measured pose into the chunk over this long,
    /// seconds, so the first command is the current pose and the robot never jumps to where
    /// the chunk already is.
    pub resume_ramp_s: f64,
    /// While Armed or Holding, how often a preview chunk is asked for, seconds (0: never).
    pub preview_period_s: f64,
    /// Capacity of the message channel.
    pub message_capacity: usize,
    /// Capacity of the event channel to the session log.
    pub event_capacity: usize,
    /// Robot states kept for finding the pose measured when frames were captured.
    pub history_len: usize,
    /// Run the loop's thread at real-time (FIFO) priority, where the OS allows it, so the
    /// GUI, inference and rendering cannot delay a tick.
    pub realtime: bool,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            period_s: 0.01,
            safety: SafetyConfig::default(),
            execution: ExecutionMode::default(),
            resume_ramp_s: 0.3,
            preview_period_s: 0.25,
            message_capacity: 1024,
            event_capacity: 4096,
            history_len: 200,
            realtime: true,
        }
    }
}

/// A control configuration that cannot run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ControlConfigError {
    /// The safety limits are invalid.
    #[error(transparent)]
    Safety(#[from] srt_core::safety::ConfigError),
    /// The execution mode is invalid.
    #[error(transparent)]
    Execution(#[from] ExecutionError),
    /// A setting out of range.
    #[error("control setting `{field}` is {value}: {expected}")]
    Field {
        /// Which.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
}

/// Chunks a snapshot holds without growing (the executor keeps at most 256).
const MAX_SNAPSHOT_CHUNKS: usize = 256;

/// The ends of the control loop's channels that other threads hold.
#[derive(Debug, Clone)]
pub struct ControlHandles {
    /// Deadman samples and operator requests go in here (bounded; never block on it: use
    /// [`ControlHandles::send`]).
    pub messages: SyncSender<ControlMessage>,
    /// Inference puts chunks here (the newest replaces an unread one).
    pub chunks: Arc<Latest<TimedChunk>>,
    /// Inference reports policy failures here: nothing overwrites them, every one faults.
    pub failures: Arc<FailureQueue>,
    /// The camera thread records frame times here.
    pub camera_times: Arc<CameraTimes>,
    /// The newest snapshot for the GUI.
    pub snapshot: SnapshotReader<ControlSnapshot>,
    /// Recent measured poses per arm, for anchoring chunks (written lock-free by the loop).
    pub history: Arc<AnchorHistory>,
    /// The newest query request, for inference.
    pub queries: Arc<Latest<QueryRequest>>,
    /// Robot states and commands, for recorders (never slowing the loop).
    pub tap: Arc<Tap<ControlTapEvent>>,
}

impl ControlHandles {
    /// Sends without blocking.
    pub fn send(&self, message: ControlMessage) -> Result<(), NotListening> {
        self.messages.try_send(message).map_err(|e| match e {
            TrySendError::Full(_) => NotListening("its queue is full"),
            TrySendError::Disconnected(_) => NotListening("it has stopped"),
        })
    }

    /// The newest snapshot.
    pub fn snapshot(&self) -> Arc<ControlSnapshot> {
        self.snapshot.latest()
    }
}

/// The control loop's state; [`ControlLoop::tick`] is one iteration.
pub struct ControlLoop {
    config: ControlConfig,
    backend: Box<dyn RobotBackend>,
    gate: SafetyGate,
    executor: ChunkExecutor,
    messages: Receiver<ControlMessage>,
    events: SyncSender<SafetyEvent>,
    handles: ControlHandles,
    /// The only writer of `handles.history`.
    anchors: AnchorWriter,
    /// The only writer of `handles.snapshot`.
    snapshot: SnapshotSlot<ControlSnapshot>,
    robot: Option<RobotState>,
    backend_error: Option<String>,
    ramp: Option<ResumeRamp>,
    /// Motion (re)started: the blend begins at the first candidate, from the pose measured
    /// then.
    ramp_pending: bool,
    /// The last scheduled Running tick had no candidate (a gap in the chunks).
    gap: bool,
    /// A chunk of another policy was dropped in this episode and that was logged.
    other_policy_logged: bool,
    /// The backend refused last tick's motion command.
    motion_refused: bool,
    /// The last policy target sent in this Running episode, and when.
    last_servo: Option<(BimanualTarget, Timestamp)>,
    running_time_s: f64,
    last_tick_at: Option<Timestamp>,
    last_preview_at: Option<Timestamp>,
    query_restart: bool,
    /// A query request not yet handed over (the slot was busy): retried next tick.
    query_pending: Option<QueryRequest>,
    teleop: Option<TeleopGoal>,
    /// A teleop goal was refused (not Idle) and that was logged.
    teleop_refusal_logged: bool,
    /// The hold sent last tick was refused by the backend.
    hold_refused: bool,
    stats: TickStats,
    servo_commands: u64,
    hold_commands: u64,
    dropped_events: Arc<AtomicU64>,
    stopped: bool,
    // Reused per tick.
    deadman: Vec<DeadmanSample>,
    requests: Vec<Request>,
    approved: Vec<RobotCommand>,
    camera_frames: [(CameraId, Timestamp); CAMERA_COUNT],
    /// Messages received between ticks (by the thread's early wake-up), handled next tick.
    pending: Vec<ControlMessage>,
    /// The control record's writer, if recording.
    record: Option<RecordSink>,
}

fn validate(config: &ControlConfig) -> Result<(), ControlConfigError> {
    let positive = |field: &'static str, value: f64| {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(ControlConfigError::Field {
                field,
                value,
                expected: "a positive number of seconds",
            })
        }
    };
    positive("period_s", config.period_s)?;
    for (field, value) in [
        ("resume_ramp_s", config.resume_ramp_s),
        ("preview_period_s", config.preview_period_s),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(ControlConfigError::Field {
                field,
                value,
                expected: "zero or a positive number of seconds",
            });
        }
    }
    // Allocated up front (a corrupt record header must not ask for terabytes).
    for (field, value, max) in [
        ("message_capacity", config.message_capacity, 1 << 16),
        ("event_capacity", config.event_capacity, 1 << 20),
        ("history_len", config.history_len, 1 << 20),
    ] {
        if value == 0 || value > max {
            return Err(ControlConfigError::Field {
                field,
                value: value as f64,
                expected: "a capacity from 1 to 65536 (messages) or 1048576 (events, history)",
            });
        }
    }
    if (config.period_s - config.safety.control_period_s).abs() > 1e-9 {
        return Err(ControlConfigError::Field {
            field: "period_s",
            value: config.period_s,
            expected: "equal to the safety limits' control_period_s (at most one motion command per period)",
        });
    }
    Ok(())
}

impl ControlLoop {
    /// A loop over `backend`; events go to `events` (the session log), dropped if it is full.
    pub fn new(
        backend: Box<dyn RobotBackend>,
        config: ControlConfig,
        events: SyncSender<SafetyEvent>,
    ) -> Result<(ControlLoop, ControlHandles), ControlConfigError> {
        validate(&config)?;
        let gate = SafetyGate::new(config.safety.clone())?;
        let mut executor = ChunkExecutor::new(config.execution)?;
        // An ensemble never leans on a chunk the gate would refuse as too old.
        executor.set_max_age_s(config.safety.max_chunk_age_s);
        let (tx, rx) = mpsc::sync_channel(config.message_capacity.max(16));
        let snapshot = ControlSnapshot {
            at: Timestamp::ZERO,
            gate: gate.snapshot(Timestamp::ZERO),
            robot: None,
            backend: backend.name().to_owned(),
            backend_error: None,
            executing: None,
            chunks: Vec::with_capacity(64),
            running_time_s: 0.0,
            execution: config.execution,
            last_sent: SentCommand::Nothing,
            servo_commands: 0,
            hold_commands: 0,
            teleop_active: false,
            stats: TickStats::default(),
            dropped_events: 0,
        };
        let anchors = AnchorWriter::new(config.history_len);
        let mut snapshot = SnapshotSlot::new(snapshot);
        // Every buffer of the pool gets its capacity now, so that no later tick grows one
        // (each is a clone of the first, and a clone has no spare capacity).
        snapshot.prepare_all(|s| {
            s.chunks.reserve(MAX_SNAPSHOT_CHUNKS);
            s.gate.deadman_sources.reserve(DeadmanSource::ALL.len());
            s.gate.awaiting_release.reserve(DeadmanSource::ALL.len());
            s.stats.recent_lateness_s.reserve(LATENESS_SAMPLES);
        });
        let handles = ControlHandles {
            messages: tx,
            chunks: Arc::new(Latest::new()),
            failures: Arc::new(FailureQueue::new(64)),
            camera_times: Arc::new(CameraTimes::default()),
            snapshot: snapshot.reader(),
            history: anchors.history(),
            queries: Arc::new(Latest::new()),
            tap: Arc::new(Tap::new()),
        };
        let control = ControlLoop {
            backend,
            gate,
            executor,
            messages: rx,
            events,
            handles: handles.clone(),
            anchors,
            snapshot,
            robot: None,
            backend_error: None,
            ramp: None,
            ramp_pending: false,
            gap: false,
            other_policy_logged: false,
            motion_refused: false,
            last_servo: None,
            running_time_s: 0.0,
            last_tick_at: None,
            last_preview_at: None,
            query_restart: true,
            query_pending: None,
            teleop: None,
            teleop_refusal_logged: false,
            hold_refused: false,
            stats: TickStats::default(),
            servo_commands: 0,
            hold_commands: 0,
            dropped_events: Arc::new(AtomicU64::new(0)),
            stopped: false,
            deadman: Vec::with_capacity(64),
            requests: Vec::with_capacity(16),
            approved: Vec::with_capacity(8),
            camera_frames: [(CameraId::EndoscopeLeft, Timestamp::ZERO); CAMERA_COUNT],
            pending: Vec::with_capacity(64),
            record: None,
            config,
        };
        Ok((control, handles))
    }

    /// The gate's state.
    pub fn state(&self) -> GateState {
        self.gate.state()
    }

    /// What a control record of this loop starts with: everything needed to rebuild it.
    pub fn record_header(&self) -> RecordHeader {
        RecordHeader::new(self.backend.name(), self.config.clone())
    }

    /// Records every tick from now on into `sink` (from [`crate::record::Recorder`]).
    pub fn record_into(&mut self, sink: RecordSink) {
        self.record = Some(sink);
    }

    /// The entry of the tick being recorded, if any.
    fn recording(&mut self) -> Option<&mut crate::record::TickRecord> {
        self.record.as_mut().and_then(RecordSink::current)
    }

    fn emit(&mut self, event: SafetyEvent) {
        if self.events.try_send(event).is_err() {
            // The log is behind; the loop must not wait for it. Counted and shown.
            self.dropped_events.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn note(&mut self, now: Timestamp, request: &str, reason: String) {
        self.emit(SafetyEvent {
            at: now,
            kind: srt_core::safety::EventKind::RequestIgnored {
                request: request.to_owned(),
                reason,
            },
        });
    }

    /// Sends one command; `false` if the backend refused it (reported once per change).
    fn send_one(&mut self, now: Timestamp, command: RobotCommand) -> bool {
        let result = self.backend.send(command);
        if let Some(entry) = self.recording() {
            entry.sent.push(SentRecord {
                command,
                refused: result.as_ref().err().map(ToString::to_string),
            });
        }
        if self.handles.tap.is_listened() {
            self.handles.tap.publish(&ControlTapEvent::Command {
                at: now,
                command,
                accepted: result.is_ok(),
            });
        }
        match result {
            Ok(()) => true,
            Err(e) => {
                // The gate faults on what the backend then reports (or retries a hold).
                let text = e.to_string();
                if self.backend_error.as_deref() != Some(text.as_str()) {
                    self.note(now, command.command.name(), text.clone());
                    self.backend_error = Some(text);
                }
                false
            }
        }
    }

    fn send_all(&mut self, now: Timestamp, command: impl Fn(ArmId) -> ArmCommand) -> bool {
        let mut all = true;
        for arm in ArmId::ALL {
            all &= self.send_one(
                now,
                RobotCommand {
                    arm,
                    command: command(arm),
                },
            );
        }
        all
    }

    fn handle_message(&mut self, now: Timestamp, message: ControlMessage) {
        if let Some(entry) = self.recording() {
            // A copy, except an arm request's policy info (not a steady tick's message).
            entry.messages.push(RecordedMessage(message.clone()));
        }
        match message {
            ControlMessage::Deadman(sample) => self.deadman.push(sample),
            ControlMessage::Gate(request) => self.requests.push(request),
            ControlMessage::Arm { arm, command } => {
                self.requests.push(Request::ArmCommand { arm, command });
            }
            ControlMessage::SetExecution(mode) => {
                if !matches!(self.gate.state(), GateState::Idle | GateState::Disconnected) {
                    self.note(
                        now,
                        "set execution",
                        format!(
                            "the execution mode changes only in Idle; the state is {}",
                            self.gate.state()
                        ),
                    );
                } else {
                    match ChunkExecutor::new(mode) {
                        Ok(mut executor) => {
                            executor.set_max_age_s(self.config.safety.max_chunk_age_s);
                            self.executor = executor;
                            self.config.execution = mode;
                        }
                        Err(e) => self.note(now, "set execution", e.to_string()),
                    }
                }
            }
            ControlMessage::Teleop(goal) => {
                // Refused, not kept: a goal made while a policy was engaged must not move the
                // arm once it is disarmed (the clutch re-sends fresh goals every frame).
                if matches!(self.gate.state(), GateState::Idle | GateState::Teleop) {
                    self.teleop = Some(goal);
                    self.teleop_refusal_logged = false;
                } else {
                    self.teleop = None;
                    if !self.teleop_refusal_logged {
                        self.teleop_refusal_logged = true;
                        let reason = format!(
                            "teleoperation only from Idle; the state is {}",
                            self.gate.state()
                        );
                        self.note(now, "teleop", reason);
                    }
                }
            }
        }
    }

    /// Whether `message` must be acted on at once: a release of a configured deadman source,
    /// or a stop.
    fn is_urgent(&self, message: &ControlMessage) -> bool {
        match message {
            // A release matters at once only while the policy streams.
            ControlMessage::Deadman(DeadmanSample {
                held: false,
                source,
                ..
            }) => {
                self.gate.state() == GateState::Running
                    && self.config.safety.deadman_sources.contains(source)
            }
            ControlMessage::Gate(Request::EmergencyStop) => true,
            // The clutch released: teleoperation stops at once, not when its goal goes stale.
            ControlMessage::Teleop(goal) => {
                goal.psm1.is_none() && goal.psm2.is_none() && self.gate.state() == GateState::Teleop
            }
            _ => false,
        }
    }

    /// Takes one message if one is waiting (used by the thread to wake early on a release).
    fn receive_between_ticks(&mut self, timeout: Duration) -> Option<bool> {
        match self.messages.recv_timeout(timeout) {
            Ok(message) => {
                let urgent = self.is_urgent(&message);
                self.pending.push(message);
                Some(urgent)
            }
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => None,
        }
    }

    /// One scheduled iteration at `now`: read, decide, send, publish.
    pub fn tick(&mut self, now: Timestamp) -> GateState {
        self.tick_as(now, true)
    }

    /// One iteration at `now`; `scheduled` is false for a tick run early on an urgent
    /// message, which may hold but never streams motion.
    pub fn tick_as(&mut self, now: Timestamp, scheduled: bool) -> GateState {
        if let Some(record) = self.record.as_mut() {
            let kind = if scheduled {
                TickKind::Scheduled
            } else {
                TickKind::Early
            };
            record.begin(now, kind);
        }
        let state = self.tick_inner(now, scheduled);
        if let Some(record) = self.record.as_mut() {
            record.finish(state);
        }
        state
    }

    fn tick_inner(&mut self, now: Timestamp, scheduled: bool) -> GateState {
        // 1. The robot.
        match self.backend.latest_state() {
            Ok(Some(state)) => {
                if let Some(entry) = self.recording() {
                    // Its error and warning lists are empty on a healthy robot: no allocation.
                    entry.state = Some(state.clone());
                }
                if self.handles.tap.is_listened() {
                    self.handles.tap.publish(&ControlTapEvent::State {
                        at: now,
                        state: state.clone(),
                    });
                }
                self.anchors.push(&state);
                match self.robot.as_mut() {
                    Some(robot) => robot.clone_from(&state),
                    None => self.robot = Some(state),
                }
                self.backend_error = None;
            }
            Ok(None) => {}
            Err(e) => {
                let text = e.to_string();
                if let Some(entry) = self.recording() {
                    entry.state_error = Some(text.clone());
                }
                if self.backend_error.as_deref() != Some(text.as_str()) {
                    self.note(now, "read state", text.clone());
                    self.backend_error = Some(text);
                }
            }
        }

        // 2. Messages.
        self.deadman.clear();
        self.requests.clear();
        let mut pending = std::mem::take(&mut self.pending);
        for message in pending.drain(..) {
            self.handle_message(now, message);
        }
        self.pending = pending;
        while let Ok(message) = self.messages.try_recv() {
            self.handle_message(now, message);
        }

        // 3. From inference: a failure (never overwritten) and the newest chunk, executed
        // only while Running and only if the armed policy made it (others were previews).
        let policy_error = self.handles.failures.try_pop();
        let chunk = self.handles.chunks.try_take();
        if let Some(entry) = self.recording() {
            entry.failure.clone_from(&policy_error);
            // The targets are shared, not copied.
            entry.chunk = chunk.clone().map(RecordedChunk);
        }
        if let Some(chunk) = chunk {
            let armed = self.gate.policy().map(|p| p.id);
            if self.gate.state() == GateState::Running {
                if Some(chunk.policy) != armed {
                    // Logged once per episode: formatting every chunk would allocate.
                    if !self.other_policy_logged {
                        self.other_policy_logged = true;
                        let text = format!(
                            "chunk {} was made by policy {}, not the armed one",
                            chunk.sequence, chunk.policy
                        );
                        self.note(now, "execute chunk", text);
                    }
                } else if let Err(e) = self.executor.push(chunk)
                    && !matches!(e, ExecutionError::ObservedBeforeReset { .. })
                {
                    self.note(now, "execute chunk", e.to_string());
                }
            }
        }

        // 4. The candidate, and the blend into it after a (re)start. The gate gets both:
        // the policy's own target is checked for finiteness, deviation and workspace, the
        // blended one (what is sent) for everything, speed included.
        let candidate = if self.gate.state() == GateState::Running {
            self.executor.target_at(now)
        } else {
            None
        };
        if candidate.is_some() && self.ramp.is_none() {
            if self.ramp_pending {
                // From the pose measured now: the arm may have settled since the press.
                self.ramp_pending = false;
                self.ramp = self
                    .robot
                    .as_ref()
                    .map(|r| ResumeRamp::new(r.measured_targets(), self.config.resume_ramp_s));
            } else if self.gap
                && let Some((last, _)) = self.last_servo
            {
                // A target back after a gap (inference was slow and every contributor
                // expired) blends in from the last command sent: the policy's plan moved on
                // while the arm held still, and jumping to it would trip the step limit.
                self.ramp = Some(ResumeRamp::new(last, self.config.resume_ramp_s));
            }
        }
        let mut shaped = None;
        if let (Some(c), Some(ramp)) = (candidate.as_ref(), self.ramp.as_mut()) {
            let (blended, done) = ramp.apply(now, &c.target, &self.config.safety);
            shaped = Some(blended);
            if done {
                self.ramp = None;
            }
        }
        if scheduled && self.gate.state() == GateState::Running {
            self.gap = candidate.is_none();
        }

        // 5. The gate.
        let frames = self.handles.camera_times.fill(&mut self.camera_frames);
        let camera_frames = self.camera_frames;
        if let Some(entry) = self.recording() {
            entry
                .camera_frames
                .extend_from_slice(&camera_frames[..frames]);
        }
        let requests = std::mem::take(&mut self.requests);
        let output = self.gate.tick(&TickInput {
            now,
            robot: self.robot.as_ref(),
            deadman: &self.deadman,
            camera_frames: &self.camera_frames[..frames],
            candidate: candidate.as_ref(),
            policy_error: policy_error.as_deref(),
            requests: &requests,
            teleop: self.teleop.as_ref(),
            scheduled,
            hold_refused: self.hold_refused,
            motion_refused: self.motion_refused,
            shaped: shaped.as_ref(),
        });
        self.requests = requests;
        if output.reset_execution {
            self.executor.reset_since(now);
            self.ramp = None;
            self.ramp_pending = true;
            self.gap = false;
            self.other_policy_logged = false;
            self.query_restart = true;
        }
        if output.state != GateState::Running {
            // A resume blends from the measured pose, not from before the stop.
            self.last_servo = None;
            self.gap = false;
        }
        if !output.state.policy_engaged() {
            self.running_time_s = 0.0;
            self.ramp = None;
            if self.executor.queued_chunks() > 0 {
                self.executor.reset();
            }
        }

        // 6. Send: the arm commands the gate approved, then its motion decision.
        self.approved.clear();
        self.approved
            .extend_from_slice(self.gate.approved_commands());
        for i in 0..self.approved.len() {
            let command = self.approved[i];
            self.send_one(now, command);
        }
        let mut teleop_active = false;
        self.hold_refused = false;
        self.motion_refused = false;
        let (sent, executing) = match output.command {
            GateCommand::Servo(target) => {
                self.motion_refused = !self.send_all(now, |arm| ArmCommand::ServoCp {
                    camera_from_tool: target.get(arm).camera_from_tool,
                    jaw_rad: target.get(arm).jaw_rad,
                });
                self.servo_commands += 1;
                self.last_servo = Some((target, now));
                let executing = candidate.map(|c| ExecutedTarget { target, ..c });
                (SentCommand::Servo(target), executing)
            }
            GateCommand::Teleop(targets) => {
                for arm in ArmId::ALL {
                    if let Some(t) = targets.get(arm) {
                        let accepted = self.send_one(
                            now,
                            RobotCommand {
                                arm,
                                command: ArmCommand::ServoCp {
                                    camera_from_tool: t.camera_from_tool,
                                    jaw_rad: t.jaw_rad,
                                },
                            },
                        );
                        self.motion_refused |= !accepted;
                    }
                }
                (SentCommand::Teleop, None)
            }
            GateCommand::Hold(_) => {
                self.hold_refused = !self.send_all(now, |_| ArmCommand::Hold);
                self.hold_commands += 1;
                (SentCommand::Hold, None)
            }
            GateCommand::None => (SentCommand::Nothing, None),
        };

        // Teleoperation is a state of its own: active until its goals go stale.
        teleop_active |= output.state == GateState::Teleop;

        // 7. Time and queries.
        if let Some(last) = self.last_tick_at
            && output.state == GateState::Running
        {
            self.running_time_s += now.seconds_since(last).max(0.0);
        }
        self.last_tick_at = Some(now);
        match output.state {
            GateState::Running if self.executor.wants_query(now) => {
                self.request_query(now, QueryPurpose::Execute);
            }
            GateState::Armed | GateState::Holding if self.config.preview_period_s > 0.0 => {
                let due = self
                    .last_preview_at
                    .is_none_or(|t| now.seconds_since(t) >= self.config.preview_period_s);
                if due {
                    self.last_preview_at = Some(now);
                    self.request_query(now, QueryPurpose::Preview);
                }
            }
            _ => {}
        }
        if let Some(query) = self.query_pending.take()
            && let Err(query) = self.handles.queries.try_put(query)
        {
            self.query_pending = Some(query);
        }

        // 8. Events and the snapshot.
        self.emit_gate_events();
        self.publish(now, sent, executing, teleop_active);
        output.state
    }

    fn emit_gate_events(&mut self) {
        let events = &self.events;
        let dropped = &self.dropped_events;
        for event in self.gate.drain_events() {
            if events.try_send(event).is_err() {
                dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Stops: the gate logs it and the arms are told to hold, whatever the state. Called
    /// when the thread stops (a task switch, shutdown); ticking after it does nothing.
    pub fn shutdown(&mut self, now: Timestamp) {
        if self.stopped {
            return;
        }
        self.stopped = true;
        if let Some(record) = self.record.as_mut() {
            record.begin(now, TickKind::Shutdown);
        }
        let _hold = self.gate.shutdown(now, self.robot.as_ref());
        self.send_all(now, |_| ArmCommand::Hold);
        self.hold_commands += 1;
        self.emit_gate_events();
        self.publish(now, SentCommand::Hold, None, false);
        let state = self.gate.state();
        if let Some(record) = self.record.as_mut() {
            record.finish(state);
        }
    }

    fn request_query(&mut self, now: Timestamp, purpose: QueryPurpose) {
        // Replaces a request still waiting for the slot: only the newest matters.
        self.query_pending = Some(QueryRequest {
            requested_at: now,
            running_time_s: self.running_time_s,
            purpose,
            restart: std::mem::take(&mut self.query_restart)
                || self.query_pending.is_some_and(|q| q.restart),
        });
    }

    fn publish(
        &mut self,
        now: Timestamp,
        sent: SentCommand,
        executing: Option<ExecutedTarget>,
        teleop_active: bool,
    ) {
        let gate = &self.gate;
        let backend = self.backend.name();
        let robot = &self.robot;
        let backend_error = &self.backend_error;
        let executor = &self.executor;
        let stats = &self.stats;
        let execution = self.config.execution;
        let (running_time_s, servo_commands, hold_commands) =
            (self.running_time_s, self.servo_commands, self.hold_commands);
        let dropped_events = self.dropped_events.load(Ordering::Relaxed);
        // In place, into a buffer no reader holds: no allocation, never waiting on a reader.
        // A swap deferred last tick (a reader held the slot's lock) goes out first.
        self.snapshot.flush();
        self.snapshot.publish(|s| {
            // `s` holds an older snapshot: every field is overwritten.
            s.at = now;
            gate.write_snapshot(now, &mut s.gate);
            if s.backend != backend {
                backend.clone_into(&mut s.backend);
            }
            if let (Some(to), Some(from)) = (s.robot.as_mut(), robot.as_ref()) {
                to.clone_from(from);
            } else {
                s.robot.clone_from(robot);
            }
            if &s.backend_error != backend_error {
                s.backend_error.clone_from(backend_error);
            }
            s.executing = executing;
            s.chunks.clear();
            s.chunks.extend(executor.chunks().cloned());
            s.running_time_s = running_time_s;
            s.execution = execution;
            s.last_sent = sent;
            s.servo_commands = servo_commands;
            s.hold_commands = hold_commands;
            s.teleop_active = teleop_active;
            s.stats.assign(stats);
            s.dropped_events = dropped_events;
        });
    }
}

/// The running control thread (`stop` stops the loop, which holds the arms and drops the
/// backend, and waits).
pub type ControlThread = StoppableThread;

/// Puts the calling thread on the FIFO real-time policy (priority 60 of 1–99: above every
/// normal thread, below the kernel's own), or says why the OS refused.
fn raise_to_realtime() -> Result<(), String> {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    };
    let value = ThreadPriorityValue::try_from(60_u8).map_err(|e| e.to_string())?;
    thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| format!("real-time priority refused ({e:?}); running at normal priority"))
}

/// Runs `control` on the thread `srt-control`, ticking every period of `clock`. Between
/// ticks it waits on its message channel, so a deadman release (or a stop) is acted on at
/// once — with a hold, never with motion — instead of at the next tick. When stopped, it
/// tells the arms to hold and logs it.
pub fn spawn(control: ControlLoop, clock: Arc<dyn Clock>) -> std::io::Result<ControlThread> {
    StoppableThread::spawn("srt-control", move |thread_stop| {
        // Holds the arms however the loop ends, a panic included (dropped while unwinding).
        let mut guard = HoldOnExit {
            control,
            clock: Arc::clone(&clock),
        };
        let control = &mut guard.control;
        if control.config.realtime {
            control.stats.realtime = raise_to_realtime();
        }
        let period_s = control.config.period_s;
        let mut next = clock.now();
        while !thread_stop.load(Ordering::Relaxed) {
            let now = clock.now();
            let remaining_s = next.seconds_since(now);
            if remaining_s > 0.0 {
                // Wait for the deadline or an urgent message, whichever is first.
                let wait = Duration::from_secs_f64(remaining_s.min(0.005));
                if control.receive_between_ticks(wait) == Some(true) {
                    let started = clock.now();
                    control.tick_as(started, false);
                    control.stats.early_ticks += 1;
                    control.stats.last_duration_s = clock.now().seconds_since(started);
                }
                continue;
            }
            let lateness_s = -remaining_s;
            control.tick_as(now, true);
            let stats = &mut control.stats;
            stats.ticks += 1;
            stats.last_duration_s = clock.now().seconds_since(now);
            if stats.recent_lateness_s.len() >= LATENESS_SAMPLES {
                stats.recent_lateness_s.pop_front();
            }
            stats.recent_lateness_s.push_back(lateness_s);
            next = next.add_secs_f64(period_s);
            if lateness_s > period_s {
                // Far behind (the machine stalled): restart the schedule rather than
                // running a burst of ticks to catch up.
                stats.overruns += 1;
                next = now.add_secs_f64(period_s);
            }
        }
    })
}

/// Owns the loop on its thread; dropping it (the loop stopped, or panicked) holds the arms
/// and logs the stop.
struct HoldOnExit {
    control: ControlLoop,
    clock: Arc<dyn Clock>,
}

impl Drop for HoldOnExit {
    fn drop(&mut self) {
        self.control.shutdown(self.clock.now());
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;
    use crate::bus::lock;
    use srt_core::backend::{ArmState, BackendError};
    use srt_core::execution::PolicyId;
    use srt_core::frames::ArmTarget;
    use srt_core::frames::{Bimanual, Pose};
    use srt_core::representation::ActionRepresentation;
    use srt_core::safety::{DeadmanSource, PolicyInfo};
    use std::sync::Mutex;

    const TEST_POLICY: PolicyId = PolicyId(0x7E57);

    /// A robot whose tools sit where the last servo goal put them, measured at every poll.
    #[derive(Clone, Default)]
    struct Fake {
        sent: Arc<Mutex<Vec<RobotCommand>>>,
        pose: Arc<Mutex<Option<Bimanual<Pose>>>>,
        now: Arc<Mutex<Timestamp>>,
        /// A real clock for the thread tests; `None`: the time in `now`.
        clock: Option<Arc<dyn Clock>>,
        /// When each servo command arrived, on `clock` (or `now`), with its arm.
        servo_at: Arc<Mutex<Vec<(ArmId, Timestamp)>>>,
        /// Refuse PSM2's servo commands (a backend that drops them).
        refuse_servo: Arc<std::sync::atomic::AtomicBool>,
    }

    impl Fake {
        fn time(&self) -> Timestamp {
            self.clock
                .as_ref()
                .map_or_else(|| *lock(&self.now), |c| c.now())
        }
        /// Where the tools are.
        fn measured(&self) -> Bimanual<Pose> {
            lock(&self.pose).unwrap_or_else(|| {
                Bimanual::new(
                    Pose::translation(0.01, 0.0, 0.1),
                    Pose::translation(-0.01, 0.0, 0.1),
                )
            })
        }
    }

    impl RobotBackend for Fake {
        fn name(&self) -> &str {
            "fake"
        }
        fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
            let now = self.time();
            let pose = self.measured();
            Ok(Some(RobotState {
                arms: pose.map(|_, p| ArmState::ready(p, 0.3, now)),
                received_at: now,
                operator_present: None,
            }))
        }
        fn send(&mut self, command: RobotCommand) -> Result<(), BackendError> {
            if matches!(command.command, ArmCommand::ServoCp { .. })
                && command.arm == ArmId::Psm2
                && self.refuse_servo.load(Ordering::Relaxed)
            {
                return Err(BackendError::Refused {
                    arm: command.arm,
                    command: "servo_cp",
                    reason: "test backend refuses".to_owned(),
                });
            }
            if let ArmCommand::ServoCp {
                camera_from_tool, ..
            } = command.command
            {
                let mut pose = lock(&self.pose);
                let mut p = pose.unwrap_or_else(|| {
                    Bimanual::new(
                        Pose::translation(0.01, 0.0, 0.1),
                        Pose::translation(-0.01, 0.0, 0.1),
                    )
                });
                *p.get_mut(command.arm) = camera_from_tool;
                *pose = Some(p);
                drop(pose);
                let at = self.time();
                lock(&self.servo_at).push((command.arm, at));
            }
            lock(&self.sent).push(command);
            Ok(())
        }
    }

    /// The real control thread over `fake`, once it has run `ticks` ticks.
    fn spawn_ticking(
        fake: &Fake,
        config: ControlConfig,
        ticks: u64,
    ) -> (ControlThread, ControlHandles, Receiver<SafetyEvent>) {
        let (tx, rx) = mpsc::sync_channel(1000);
        let (control, handles) = ControlLoop::new(Box::new(fake.clone()), config, tx).unwrap();
        let clock: Arc<dyn Clock> = Arc::new(srt_core::time::MonotonicClock::new());
        let thread = spawn(control, clock).unwrap();
        let start = std::time::Instant::now();
        while handles.snapshot().stats.ticks < ticks {
            assert!(start.elapsed().as_secs() < 10, "the loop does not tick");
            std::thread::sleep(Duration::from_millis(2));
        }
        (thread, handles, rx)
    }

    struct Rig {
        control: ControlLoop,
        handles: ControlHandles,
        fake: Fake,
        t: Timestamp,
        _events: Receiver<SafetyEvent>,
    }

    impl Rig {
        fn new() -> Rig {
            let fake = Fake::default();
            let (tx, rx) = mpsc::sync_channel(10_000);
            let (control, handles) =
                ControlLoop::new(Box::new(fake.clone()), ControlConfig::default(), tx).unwrap();
            Rig {
                control,
                handles,
                fake,
                t: Timestamp::from_secs_f64(1.0),
                _events: rx,
            }
        }
        /// One period later: cameras fresh, the deadman sampled, one tick.
        fn tick(&mut self, held: Option<bool>) -> GateState {
            self.t = self.t.add_secs_f64(0.01);
            *lock(&self.fake.now) = self.t;
            for c in CameraId::ALL {
                self.handles.camera_times.record(c, self.t);
            }
            if let Some(held) = held {
                self.send(ControlMessage::Deadman(DeadmanSample {
                    source: DeadmanSource::Keyboard,
                    held,
                    sampled_at: self.t,
                }));
            }
            self.control.tick(self.t)
        }
        fn send(&self, m: ControlMessage) {
            self.handles.send(m).unwrap();
        }
        /// A chunk observed now whose targets move +x by `step_m` per step from the
        /// measured pose.
        fn chunk(&self, step_m: f64) {
            let measured = lock(&self.fake.pose).unwrap_or_else(|| {
                Bimanual::new(
                    Pose::translation(0.01, 0.0, 0.1),
                    Pose::translation(-0.01, 0.0, 0.1),
                )
            });
            let targets: Vec<BimanualTarget> = (0..50)
                .map(|j| {
                    measured.map(|_, p| {
                        ArmTarget::new(Pose::translation(step_m * f64::from(j), 0.0, 0.0) * p, 0.3)
                    })
                })
                .collect();
            self.handles.chunks.put(TimedChunk {
                targets: targets.into(),
                observed_at: self.t,
                anchor_measured_at: Bimanual::new(self.t, self.t),
                frames_span_s: 0.0,
                policy: TEST_POLICY,
                inferred_at: self.t,
                step_s: 0.01,
                sequence: 0,
            });
        }
        fn servos(&self) -> usize {
            lock(&self.fake.sent)
                .iter()
                .filter(|c| matches!(c.command, ArmCommand::ServoCp { .. }))
                .count()
        }
        fn last(&self) -> Option<ArmCommand> {
            lock(&self.fake.sent).last().map(|c| c.command)
        }
        /// A fresh teleop goal 5 mm off the path of [`Rig::chunk`] (+y; chunks move along
        /// +x at y = 0) for both arms.
        fn teleop_goal_off_path(&self) -> TeleopGoal {
            let measured = self.fake.measured();
            let off = |p: &Pose| ArmTarget::new(Pose::translation(0.0, 0.005, 0.0) * p, 0.3);
            TeleopGoal {
                psm1: Some(off(&measured.psm1)),
                psm2: Some(off(&measured.psm2)),
                sampled_at: self.t.add_secs_f64(0.01),
            }
        }
        /// Servo commands sent from index `since` on that left y = 0, with their y.
        fn servos_off_path(&self, since: usize) -> Vec<(ArmId, f64)> {
            lock(&self.fake.sent)[since..]
                .iter()
                .filter_map(|c| match c.command {
                    ArmCommand::ServoCp {
                        camera_from_tool, ..
                    } => Some((c.arm, camera_from_tool.translation.vector.y)),
                    _ => None,
                })
                .filter(|(_, y)| y.abs() > 1e-9)
                .collect()
        }
        fn arm(&mut self) {
            self.tick(Some(false));
            self.send(ControlMessage::Gate(Request::Arm(PolicyInfo {
                name: "test".to_owned(),
                id: TEST_POLICY,
                representation: ActionRepresentation::HybridRelative,
                cameras: CameraId::ALL.to_vec(),
            })));
            assert_eq!(self.tick(Some(false)), GateState::Armed);
        }
        fn run(&mut self) {
            self.arm();
            assert_eq!(self.tick(Some(true)), GateState::Running);
            for _ in 0..40 {
                self.chunk(0.0003);
                self.tick(Some(true));
            }
            assert!(self.servos() > 30);
        }
    }

    #[test]
    fn a_release_sends_a_hold_on_the_very_next_tick_and_nothing_moves_after() {
        let mut rig = Rig::new();
        rig.run();
        let servos = rig.servos();
        assert_eq!(rig.tick(Some(false)), GateState::Holding);
        assert_eq!(rig.last(), Some(ArmCommand::Hold));
        for _ in 0..50 {
            rig.chunk(0.0003);
            rig.tick(Some(false));
        }
        assert_eq!(rig.servos(), servos, "no motion command while holding");
    }

    #[test]
    fn a_silent_deadman_holds_by_itself() {
        let mut rig = Rig::new();
        rig.run();
        // No samples at all (a frozen GUI): held for at most the heartbeat timeout.
        let mut ticks = 0;
        while rig.tick(None) == GateState::Running {
            rig.chunk(0.0003);
            ticks += 1;
            assert!(ticks <= 11, "still running 110 ms after the last heartbeat");
        }
        assert_eq!(rig.last(), Some(ArmCommand::Hold));
    }

    #[test]
    fn resuming_starts_at_the_measured_pose_and_blends_into_the_chunk() {
        let mut rig = Rig::new();
        rig.run();
        rig.tick(Some(false));
        for _ in 0..10 {
            rig.tick(Some(false));
        }
        assert_eq!(rig.tick(Some(true)), GateState::Running);
        let measured = lock(&rig.fake.pose).unwrap();
        // A chunk already 3 mm ahead of the robot (inference latency while it moved).
        let ahead: Vec<BimanualTarget> = (0..50)
            .map(|j| {
                measured.map(|_, p| {
                    ArmTarget::new(
                        Pose::translation(0.003 + 0.0003 * f64::from(j), 0.0, 0.0) * p,
                        0.3,
                    )
                })
            })
            .collect();
        rig.handles.chunks.put(TimedChunk {
            targets: ahead.into(),
            observed_at: rig.t,
            anchor_measured_at: Bimanual::new(rig.t, rig.t),
            frames_span_s: 0.0,
            policy: TEST_POLICY,
            inferred_at: rig.t,
            step_s: 0.01,
            sequence: 9,
        });
        let before = rig.servos();
        rig.tick(Some(true));
        assert_eq!(rig.servos(), before + 2, "both arms commanded");
        let Some(ArmCommand::ServoCp {
            camera_from_tool, ..
        }) = rig.last()
        else {
            panic!("no servo after resuming");
        };
        let d =
            srt_core::frames::translation_distance_m(&camera_from_tool, measured.get(ArmId::Psm2));
        assert!(
            d < 1e-6,
            "the first command after resuming is {d} m from the measured pose"
        );
        // Then it blends in without a step-limit fault.
        for _ in 0..40 {
            assert_eq!(rig.tick(Some(true)), GateState::Running);
        }
    }

    /// Slow inference: every contributor expired, the arm held its last goal, and the next
    /// chunk starts where the policy's plan has moved on to. It blends in; no jump, no fault.
    #[test]
    fn a_target_returning_after_a_gap_blends_in_from_the_last_command() {
        let mut rig = Rig::new();
        rig.run();
        let put = |rig: &Rig, ahead_m: f64, steps: u32| {
            let measured = rig.fake.measured();
            let targets: Vec<BimanualTarget> = (0..steps)
                .map(|j| {
                    measured.map(|_, p| {
                        ArmTarget::new(
                            Pose::translation(ahead_m + 0.0003 * f64::from(j), 0.0, 0.0) * p,
                            0.3,
                        )
                    })
                })
                .collect();
            rig.handles.chunks.put(TimedChunk {
                targets: targets.into(),
                observed_at: rig.t,
                anchor_measured_at: Bimanual::new(rig.t, rig.t),
                frames_span_s: 0.0,
                policy: TEST_POLICY,
                inferred_at: rig.t,
                step_s: 0.01,
                sequence: 99,
            });
        };
        // Chunks stop coming; the queued ones run out (0.5 s of steps at most).
        let mut ticks_without = 0;
        while rig.handles.snapshot().last_sent != SentCommand::Nothing || ticks_without == 0 {
            rig.tick(Some(true));
            ticks_without += 1;
            assert!(ticks_without < 60, "the queued chunks never ran out");
        }
        for _ in 0..15 {
            assert_eq!(rig.tick(Some(true)), GateState::Running);
        }
        let before = rig.fake.measured();
        // The plan moved on by 4 mm meanwhile.
        put(&rig, 0.004, 50);
        let mut previous = before;
        for _ in 0..40 {
            assert_eq!(
                rig.tick(Some(true)),
                GateState::Running,
                "{:?}",
                rig.handles.snapshot().gate
            );
            let now = rig.fake.measured();
            let step = srt_core::frames::translation_distance_m(&now.psm1, &previous.psm1);
            assert!(step <= 0.001, "stepped {step} m after the gap");
            previous = now;
        }
        let moved = srt_core::frames::translation_distance_m(&previous.psm1, &before.psm1);
        assert!(
            moved > 0.004,
            "it caught up with the chunk: moved {moved} m"
        );
    }

    /// Defect 10 in the loop: stopping (a task switch, closing the window) holds both arms
    /// and logs it, on the thread and when called directly.
    #[test]
    fn stopping_the_loop_holds_both_arms_and_logs_it() {
        let mut rig = Rig::new();
        rig.run();
        let sent = lock(&rig.fake.sent).len();
        rig.control.shutdown(rig.t);
        let after: Vec<RobotCommand> = lock(&rig.fake.sent)[sent..].to_vec();
        assert_eq!(
            after,
            vec![
                RobotCommand {
                    arm: ArmId::Psm1,
                    command: ArmCommand::Hold
                },
                RobotCommand {
                    arm: ArmId::Psm2,
                    command: ArmCommand::Hold
                },
            ]
        );
        let events: Vec<_> = rig._events.try_iter().map(|e| e.kind).collect();
        assert!(
            events
                .iter()
                .any(|e| matches!(e, srt_core::safety::EventKind::Stopped)),
            "{events:?}"
        );
        // A tick after the stop sends nothing.
        rig.chunk(0.0003);
        rig.tick(Some(true));
        assert_eq!(lock(&rig.fake.sent).len(), sent + 2);

        // The thread: stopping it (or dropping it) holds.
        let fake = Fake::default();
        let config = ControlConfig {
            realtime: false,
            ..ControlConfig::default()
        };
        let (mut thread, _handles, _events) = spawn_ticking(&fake, config, 3);
        thread.stop();
        let last: Vec<ArmCommand> = lock(&fake.sent)
            .iter()
            .rev()
            .take(2)
            .map(|c| c.command)
            .collect();
        assert_eq!(last, vec![ArmCommand::Hold, ArmCommand::Hold]);
    }

    /// Review finding: the blend must never turn a far policy target into motion. A chunk
    /// 30 mm from the tool after a press faults at once, as it would without the blend.
    #[test]
    fn a_far_chunk_after_a_press_faults_instead_of_being_blended_in() {
        let mut rig = Rig::new();
        rig.arm();
        assert_eq!(rig.tick(Some(true)), GateState::Running);
        let before = rig.fake.measured();
        let measured = before;
        let far: Vec<BimanualTarget> = (0..50)
            .map(|_| {
                measured.map(|_, p| ArmTarget::new(Pose::translation(0.03, 0.0, 0.0) * p, 0.3))
            })
            .collect();
        rig.handles.chunks.put(TimedChunk {
            targets: far.into(),
            observed_at: rig.t,
            anchor_measured_at: Bimanual::new(rig.t, rig.t),
            frames_span_s: 0.0,
            policy: TEST_POLICY,
            inferred_at: rig.t,
            step_s: 0.01,
            sequence: 5,
        });
        for _ in 0..5 {
            rig.tick(Some(true));
        }
        assert_eq!(rig.handles.snapshot().gate.state, GateState::Fault);
        assert!(matches!(
            rig.handles.snapshot().gate.fault,
            Some(srt_core::safety::FaultReason::TargetFarFromMeasured { .. })
        ));
        let moved =
            srt_core::frames::translation_distance_m(&rig.fake.measured().psm1, &before.psm1);
        assert!(moved < 1e-9, "moved {moved} m toward a far target");
    }

    /// Review finding: a servo the backend refuses is reported to the gate, which holds (its
    /// step reference is no longer where the arm was told to go).
    #[test]
    fn a_refused_servo_command_holds() {
        let mut rig = Rig::new();
        rig.run();
        rig.fake.refuse_servo.store(true, Ordering::Relaxed);
        rig.chunk(0.0003);
        rig.tick(Some(true));
        rig.chunk(0.0003);
        assert_eq!(rig.tick(Some(true)), GateState::Holding);
        assert_eq!(
            rig.handles.snapshot().gate.hold_reason,
            Some(srt_core::safety::HoldReason::CommandRefused)
        );
        assert_eq!(rig.last(), Some(ArmCommand::Hold));
    }

    #[test]
    fn a_policy_failure_faults_with_its_reason() {
        let mut rig = Rig::new();
        rig.run();
        rig.handles
            .failures
            .push("output step 3 entry 7 is NaN".to_owned());
        assert_eq!(rig.tick(Some(true)), GateState::Fault);
        let s = rig.handles.snapshot();
        assert!(
            s.gate
                .fault
                .as_ref()
                .unwrap()
                .to_string()
                .contains("entry 7 is NaN")
        );
        assert_eq!(rig.last(), Some(ArmCommand::Hold));
    }

    #[test]
    fn arm_commands_and_teleop_are_refused_while_a_policy_is_engaged() {
        let mut rig = Rig::new();
        rig.run();
        let sent = lock(&rig.fake.sent).len();
        rig.send(ControlMessage::Arm {
            arm: ArmId::Psm1,
            command: ArmCommand::Home,
        });
        rig.chunk(0.0003);
        rig.tick(Some(true));
        assert!(
            !lock(&rig.fake.sent)[sent..]
                .iter()
                .any(|c| c.command == ArmCommand::Home),
            "homing reached the robot while running"
        );
        // A teleop goal 5 mm off the chunk's path: while Running, only the chunk's targets
        // reach the robot.
        let sent = lock(&rig.fake.sent).len();
        for _ in 0..5 {
            rig.send(ControlMessage::Teleop(rig.teleop_goal_off_path()));
            rig.chunk(0.0003);
            assert_eq!(rig.tick(Some(true)), GateState::Running);
        }
        let off = rig.servos_off_path(sent);
        assert!(
            off.is_empty(),
            "servo commands toward the teleop goal while Running (arm, y m): {off:?}"
        );
        // Holding: no motion command at all, teleop goals included.
        assert_eq!(rig.tick(Some(false)), GateState::Holding);
        let servos = rig.servos();
        for _ in 0..5 {
            rig.send(ControlMessage::Teleop(rig.teleop_goal_off_path()));
            rig.chunk(0.0003);
            assert_eq!(rig.tick(Some(false)), GateState::Holding);
        }
        assert_eq!(
            rig.servos(),
            servos,
            "servo commands reached the robot while Holding"
        );
    }

    #[test]
    fn a_teleop_goal_sent_while_engaged_does_not_move_the_arm_after_disarming() {
        let mut rig = Rig::new();
        rig.run();
        assert_eq!(rig.tick(Some(false)), GateState::Holding);
        // A goal that arrives while Holding is refused, not kept: disarming right after it
        // (within the teleop timeout) must not let it move the arm.
        let sent = lock(&rig.fake.sent).len();
        rig.send(ControlMessage::Teleop(rig.teleop_goal_off_path()));
        rig.send(ControlMessage::Gate(Request::Disarm));
        assert_eq!(rig.tick(Some(false)), GateState::Idle);
        for _ in 0..5 {
            rig.tick(Some(false));
        }
        let off = rig.servos_off_path(sent);
        assert!(
            off.is_empty(),
            "a teleop goal sent while Holding moved the arm after disarming (arm, y m): {off:?}"
        );
    }

    #[test]
    fn teleop_moves_only_in_idle_and_only_one_step_limit_per_tick() {
        let mut rig = Rig::new();
        rig.tick(Some(false));
        let start = lock(&rig.fake.pose).unwrap_or_else(|| {
            Bimanual::new(
                Pose::translation(0.01, 0.0, 0.1),
                Pose::translation(-0.01, 0.0, 0.1),
            )
        });
        let far = ArmTarget::new(Pose::translation(0.02, 0.0, 0.0) * start.psm1, 0.3);
        rig.send(ControlMessage::Teleop(TeleopGoal {
            psm1: Some(far),
            psm2: None,
            sampled_at: rig.t.add_secs_f64(0.01),
        }));
        rig.tick(Some(false));
        let moved = lock(&rig.fake.pose).unwrap().psm1;
        let d = srt_core::frames::translation_distance_m(&moved, &start.psm1);
        assert!(
            (d - 0.001).abs() < 1e-9,
            "teleop stepped {d} m, the limit is 1 mm"
        );
        // The goal counts for the teleop timeout (100 ms), then moves nothing.
        for _ in 0..12 {
            rig.tick(Some(false));
        }
        let servos = rig.servos();
        assert!(
            servos <= 11,
            "{servos} teleop commands from one 100 ms goal"
        );
        for _ in 0..20 {
            rig.tick(Some(false));
        }
        assert_eq!(rig.servos(), servos, "a stale teleop goal moved the arm");
    }

    #[test]
    fn the_thread_reports_whether_it_got_real_time_priority() {
        let (mut thread, handles, _events) =
            spawn_ticking(&Fake::default(), ControlConfig::default(), 5);
        thread.stop();
        match &handles.snapshot().stats.realtime {
            Ok(()) => {}
            Err(e) => assert!(e.contains("real-time priority refused"), "{e}"),
        }
    }

    #[test]
    fn armed_asks_for_previews_and_running_for_executed_chunks() {
        let mut rig = Rig::new();
        rig.arm();
        let q = rig.handles.queries.take().unwrap();
        assert_eq!(q.purpose, QueryPurpose::Preview);
        assert!(q.restart);
        // A preview chunk is never executed.
        rig.chunk(0.0003);
        rig.tick(Some(false));
        assert_eq!(rig.servos(), 0);
        assert_eq!(rig.tick(Some(true)), GateState::Running);
        let q = rig.handles.queries.take().unwrap();
        assert_eq!(q.purpose, QueryPurpose::Execute);
        assert!(q.restart, "a (re)start tells inference to start over");
    }

    #[test]
    fn a_policy_failure_is_never_overwritten_by_a_chunk() {
        let mut rig = Rig::new();
        rig.run();
        // Inference reports a failure, then (before the next tick) a good chunk lands in the
        // same latest-value slot.
        rig.handles.failures.push("NaN".to_owned());
        rig.chunk(0.0003);
        let state = rig.tick(Some(true));
        assert_eq!(
            state,
            GateState::Fault,
            "a policy failure followed by a chunk before the tick left the gate {state:?}"
        );
    }

    #[test]
    fn arm_commands_are_refused_while_a_fault_is_latched() {
        let mut rig = Rig::new();
        rig.run();
        rig.send(ControlMessage::Gate(Request::EmergencyStop));
        assert_eq!(rig.tick(Some(true)), GateState::Fault);
        let sent = lock(&rig.fake.sent).len();
        for command in [ArmCommand::Home, ArmCommand::Enable, ArmCommand::Disable] {
            rig.send(ControlMessage::Arm {
                arm: ArmId::Psm1,
                command,
            });
        }
        assert_eq!(rig.tick(Some(false)), GateState::Fault);
        let after: Vec<ArmCommand> = lock(&rig.fake.sent)[sent..]
            .iter()
            .map(|c| c.command)
            .filter(|c| {
                matches!(
                    c,
                    ArmCommand::Home | ArmCommand::Enable | ArmCommand::Disable
                )
            })
            .collect();
        assert!(
            after.is_empty(),
            "arm commands reached the robot while a fault was latched: {after:?}"
        );
    }

    /// The real control thread at 100 Hz with every deadman source the GUI and the gamepad
    /// send: the configured keyboard held, the unconfigured on-screen button and gamepad
    /// released. The servo stream must stay at (at most) one command per arm per period.
    #[test]
    fn servo_commands_never_exceed_one_per_control_period() {
        use std::sync::atomic::AtomicBool;

        let clock: Arc<dyn Clock> = Arc::new(srt_core::time::MonotonicClock::new());
        let fake = Fake {
            clock: Some(clock.clone()),
            ..Fake::default()
        };
        let (tx, _rx) = mpsc::sync_channel(100_000);
        let config = ControlConfig {
            realtime: false,
            ..ControlConfig::default()
        };
        let period_s = config.period_s;
        let (control, handles) = ControlLoop::new(Box::new(fake.clone()), config, tx).unwrap();
        let mut thread = spawn(control, clock.clone()).unwrap();

        let stop = Arc::new(AtomicBool::new(false));
        let held = Arc::new(AtomicBool::new(false));
        let mut helpers = Vec::new();
        // The keyboard (configured), every 10 ms.
        let sender = |source: DeadmanSource, every_ms: u64, held: Option<Arc<AtomicBool>>| {
            let (handles, clock, stop) = (handles.clone(), clock.clone(), Arc::clone(&stop));
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let _ = handles.send(ControlMessage::Deadman(DeadmanSample {
                        source,
                        held: held.as_ref().is_some_and(|h| h.load(Ordering::Relaxed)),
                        sampled_at: clock.now(),
                    }));
                    std::thread::sleep(Duration::from_millis(every_ms));
                }
            })
        };
        helpers.push(sender(DeadmanSource::Keyboard, 10, Some(Arc::clone(&held))));
        // The GUI's on-screen button (~60 fps) and the gamepad (100 Hz), neither configured,
        // both released.
        helpers.push(sender(DeadmanSource::OnScreen, 16, None));
        helpers.push(sender(DeadmanSource::Gamepad, 10, None));
        // Cameras every ms; a fresh chunk for every query, moving 0.3 mm per 10 ms step
        // from the measured pose.
        {
            let (handles, clock, stop, fake) = (
                handles.clone(),
                clock.clone(),
                Arc::clone(&stop),
                fake.clone(),
            );
            helpers.push(std::thread::spawn(move || {
                let mut sequence = 0;
                while !stop.load(Ordering::Relaxed) {
                    let now = clock.now();
                    for c in CameraId::ALL {
                        handles.camera_times.record(c, now);
                    }
                    if handles.queries.take().is_some() {
                        let measured = fake.measured();
                        let targets: Vec<BimanualTarget> = (0..50)
                            .map(|j| {
                                measured.map(|_, p| {
                                    ArmTarget::new(
                                        Pose::translation(0.0003 * f64::from(j), 0.0, 0.0) * p,
                                        0.3,
                                    )
                                })
                            })
                            .collect();
                        sequence += 1;
                        handles.chunks.put(TimedChunk {
                            targets: targets.into(),
                            observed_at: now,
                            anchor_measured_at: Bimanual::new(now, now),
                            frames_span_s: 0.0,
                            policy: TEST_POLICY,
                            inferred_at: now,
                            step_s: 0.01,
                            sequence,
                        });
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
            }));
        }
        let wait_for = |state: GateState| {
            let start = std::time::Instant::now();
            while handles.snapshot().gate.state != state {
                assert!(
                    start.elapsed().as_secs() < 10,
                    "never {state:?}: {:?}",
                    handles.snapshot().gate
                );
                std::thread::sleep(Duration::from_millis(2));
            }
        };
        wait_for(GateState::Idle);
        handles
            .send(ControlMessage::Gate(Request::Arm(PolicyInfo {
                name: "test".to_owned(),
                id: TEST_POLICY,
                representation: ActionRepresentation::HybridRelative,
                cameras: CameraId::ALL.to_vec(),
            })))
            .unwrap();
        wait_for(GateState::Armed);
        held.store(true, Ordering::Relaxed);
        wait_for(GateState::Running);
        let from = clock.now();
        std::thread::sleep(Duration::from_secs(2));
        let to = clock.now();
        let end_state = handles.snapshot().gate.clone();
        stop.store(true, Ordering::Relaxed);
        for h in helpers {
            h.join().unwrap();
        }
        thread.stop();

        let servo_at = lock(&fake.servo_at).clone();
        let window_s = to.seconds_since(from);
        let in_window = |arm: ArmId| -> Vec<Timestamp> {
            servo_at
                .iter()
                .filter(|(a, t)| *a == arm && *t >= from && *t <= to)
                .map(|(_, t)| *t)
                .collect()
        };
        let psm1 = in_window(ArmId::Psm1);
        let psm2 = in_window(ArmId::Psm2);
        let per_arm_per_s = (psm1.len() + psm2.len()) as f64 / 2.0 / window_s;
        let ratio = per_arm_per_s * period_s;
        let min_interval_s = psm1
            .windows(2)
            .map(|w| w[1].seconds_since(w[0]))
            .fold(f64::INFINITY, f64::min);
        eprintln!(
            "servo rate: {} PSM1 and {} PSM2 commands in {window_s:.3} s = {per_arm_per_s:.1} per arm per s, \
             {ratio:.3} x the control rate ({:.0} Hz); min PSM1 interval {:.3} ms (period {:.1} ms); \
             gate at the end: {:?}",
            psm1.len(),
            psm2.len(),
            1.0 / period_s,
            min_interval_s * 1e3,
            period_s * 1e3,
            end_state.state,
        );
        assert_eq!(end_state.state, GateState::Running, "{end_state:?}");
        assert!(
            psm1.len() > 100,
            "only {} PSM1 servo commands in {window_s} s",
            psm1.len()
        );
        assert!(
            ratio <= 1.05,
            "{per_arm_per_s:.1} servo commands per arm per second: {ratio:.3} x the control rate"
        );
        assert!(
            min_interval_s >= 0.5 * period_s,
            "two PSM1 servo commands {:.3} ms apart (period {:.1} ms)",
            min_interval_s * 1e3,
            period_s * 1e3
        );
    }
}
