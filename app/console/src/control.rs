//! The control loop: on its own named thread at 100 Hz by default, it reads the backend,
//! runs chunk execution and the safety gate, and sends commands.
//!
//! It never waits on the GUI, inference, cameras or disk. Everything reaches it through a
//! bounded channel (deadman samples and operator requests) or a latest-value slot (chunks,
//! camera times); everything leaves through latest-value slots (the snapshot the GUI draws,
//! query requests for inference) or a bounded channel it never blocks on (events, for the
//! session log). [`ControlLoop::tick`] is the whole loop body, driven by an injected time, so
//! every rule is testable with a manual clock; [`spawn`] runs it against a real one.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use srt_core::backend::{ArmCommand, RobotBackend, RobotCommand, RobotState};
use srt_core::execution::{
    ChunkExecutor, ExecutedTarget, ExecutionError, ExecutionMode, TimedChunk,
};
use srt_core::frames::{ArmId, ArmTarget, BimanualTarget};
use srt_core::safety::{
    DeadmanSample, GateCommand, GateSnapshot, GateState, Request, SafetyConfig, SafetyEvent,
    SafetyGate, TickInput,
};
use srt_core::time::{Clock, Timestamp};
use thiserror::Error;

use crate::bus::{CameraTimes, Latest, StoppableThread, lock};

/// What the operator (through the GUI) or an input device sends the control loop.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlMessage {
    /// A reading of one deadman source (a heartbeat: send it at least every 50 ms while held).
    Deadman(DeadmanSample),
    /// A safety request: arm, disarm, acknowledge, stop.
    Gate(Request),
    /// Enable or home an arm; refused while a policy is engaged.
    Arm {
        /// The arm.
        arm: ArmId,
        /// [`ArmCommand::Enable`], [`ArmCommand::Home`] or [`ArmCommand::Disable`].
        command: ArmCommand,
    },
    /// How chunks are executed from now on; refused while a policy is engaged.
    SetExecution(ExecutionMode),
    /// Operator teleoperation goals (the simulator's stand-in for the master arms); obeyed
    /// only while no policy is engaged.
    Teleop(TeleopGoal),
}

/// Where teleoperation wants the tools, sampled by the GUI; stale goals are ignored, so a
/// released clutch or a frozen GUI stops teleoperated motion by itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopGoal {
    /// The goal of each arm, absolute in the camera frame; `None` leaves the arm alone.
    pub psm1: Option<ArmTarget>,
    /// See `psm1`.
    pub psm2: Option<ArmTarget>,
    /// When it was sampled, on the control clock.
    pub sampled_at: Timestamp,
}

/// A chunk from inference, or why there is none.
#[derive(Debug, Clone, PartialEq)]
pub enum ChunkMessage {
    /// A decoded chunk.
    Chunk(TimedChunk),
    /// The policy pipeline failed (NaN output, decode error): the gate faults with this text.
    Failed(String),
}

/// Why inference is being asked for a chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueryPurpose {
    /// The chunk will be executed.
    Execute,
    /// Armed or holding: the chunk is only shown, so the surgeon sees what the policy would do.
    Preview,
}

/// A request for one policy query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QueryRequest {
    /// When the control loop asked.
    pub requested_at: Timestamp,
    /// Time spent Running since the policy was armed, seconds: a scripted policy's clock,
    /// which does not advance while the robot holds.
    pub running_time_s: f64,
    /// Executed or only shown.
    pub purpose: QueryPurpose,
    /// Motion (re)started since the last request: discard anything computed before.
    pub restart: bool,
}

/// Settings of the control loop.
#[derive(Debug, Clone, PartialEq)]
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
    /// Teleoperation goals older than this are ignored, seconds.
    pub teleop_timeout_s: f64,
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
            teleop_timeout_s: 0.1,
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

/// Recent robot states, newest last, so inference can decode a chunk against the pose
/// measured when its frames were captured.
#[derive(Debug)]
pub struct StateHistory {
    states: Mutex<VecDeque<RobotState>>,
    capacity: usize,
}

impl StateHistory {
    /// Keeps at most `capacity` states.
    pub fn new(capacity: usize) -> Self {
        StateHistory {
            states: Mutex::new(VecDeque::with_capacity(capacity)),
            capacity: capacity.max(1),
        }
    }

    fn push(&self, state: RobotState) {
        let mut states = lock(&self.states);
        if states.len() >= self.capacity {
            states.pop_front();
        }
        states.push_back(state);
    }

    /// The state whose arms were measured closest to `at` (both arms are measured together
    /// by every backend here, so PSM1's time stands for the state).
    pub fn nearest(&self, at: Timestamp) -> Option<RobotState> {
        let states = lock(&self.states);
        states
            .iter()
            .min_by(|a, b| {
                let da = a.arms.psm1.measured_at.seconds_since(at).abs();
                let db = b.arms.psm1.measured_at.seconds_since(at).abs();
                da.total_cmp(&db)
            })
            .cloned()
    }

    /// The newest state.
    pub fn newest(&self) -> Option<RobotState> {
        lock(&self.states).back().cloned()
    }
}

/// Timing of the loop itself, for the GUI and the benchmarks.
#[derive(Debug, Clone, PartialEq)]
pub struct TickStats {
    /// Scheduled ticks run.
    pub ticks: u64,
    /// Extra ticks run at once because a deadman source reported a release.
    pub early_ticks: u64,
    /// Ticks that started more than a period late (the schedule skipped ahead).
    pub overruns: u64,
    /// Lateness of recent scheduled ticks, seconds (up to 1000, oldest first).
    pub recent_lateness_s: VecDeque<f64>,
    /// The last tick's own duration, seconds.
    pub last_duration_s: f64,
    /// Whether the thread runs at real-time priority, or why not.
    pub realtime: Result<(), String>,
}

impl Default for TickStats {
    fn default() -> Self {
        TickStats {
            ticks: 0,
            early_ticks: 0,
            overruns: 0,
            recent_lateness_s: VecDeque::new(),
            last_duration_s: 0.0,
            realtime: Err("not requested".to_owned()),
        }
    }
}

impl TickStats {
    /// The `q` quantile of the recent lateness, seconds.
    pub fn lateness_quantile_s(&self, q: f64) -> f64 {
        crate::bus::quantile(self.recent_lateness_s.iter().copied(), q)
    }
}

/// What was sent this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SentCommand {
    /// Nothing: the arms keep their last goal.
    Nothing,
    /// Policy targets.
    Servo(BimanualTarget),
    /// A hold of both arms.
    Hold,
    /// Teleoperation goals.
    Teleop,
}

/// What the GUI draws; replaced every tick.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlSnapshot {
    /// When it was taken.
    pub at: Timestamp,
    /// The gate.
    pub gate: GateSnapshot,
    /// The newest robot state.
    pub robot: Option<RobotState>,
    /// The backend's name.
    pub backend: String,
    /// Why the backend is failing, if it is.
    pub backend_error: Option<String>,
    /// The target sent this tick, if one was.
    pub executing: Option<ExecutedTarget>,
    /// The chunks execution holds, oldest first.
    pub chunks: Vec<TimedChunk>,
    /// Time spent Running since arming, seconds.
    pub running_time_s: f64,
    /// The execution mode.
    pub execution: ExecutionMode,
    /// What was sent the last tick.
    pub last_sent: SentCommand,
    /// Servo commands sent since start.
    pub servo_commands: u64,
    /// Hold commands sent since start.
    pub hold_commands: u64,
    /// Whether teleoperation moved the arms this tick.
    pub teleop_active: bool,
    /// Loop timing.
    pub stats: TickStats,
    /// Messages dropped because a channel was full.
    pub dropped_events: u64,
}

/// The ends of the control loop's channels that other threads hold.
#[derive(Debug, Clone)]
pub struct ControlHandles {
    /// Deadman samples and operator requests go in here (bounded; never block on it: use
    /// [`ControlHandles::send`]).
    pub messages: SyncSender<ControlMessage>,
    /// Inference puts chunks here.
    pub chunks: Arc<Latest<ChunkMessage>>,
    /// The camera thread records frame times here.
    pub camera_times: Arc<CameraTimes>,
    /// The newest snapshot for the GUI.
    pub snapshot: Arc<Mutex<Arc<ControlSnapshot>>>,
    /// Recent robot states, for anchoring chunks.
    pub history: Arc<StateHistory>,
    /// The newest query request, for inference.
    pub queries: Arc<Latest<QueryRequest>>,
}

/// The control loop's channel is full or gone: the loop is not keeping up or has stopped.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("the control loop is not taking messages ({0})")]
pub struct NotListening(&'static str);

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
        Arc::clone(&lock(&self.snapshot))
    }
}

/// Where a blended (re)start is.
#[derive(Debug, Clone, Copy)]
struct Ramp {
    from: BimanualTarget,
    /// Set by the first candidate after the (re)start.
    started_at: Option<Timestamp>,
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
    robot: Option<RobotState>,
    backend_error: Option<String>,
    ramp: Option<Ramp>,
    running_time_s: f64,
    last_tick_at: Option<Timestamp>,
    last_preview_at: Option<Timestamp>,
    query_restart: bool,
    teleop: Option<TeleopGoal>,
    stats: TickStats,
    servo_commands: u64,
    hold_commands: u64,
    dropped_events: Arc<AtomicU64>,
    // Reused per tick.
    deadman: Vec<DeadmanSample>,
    requests: Vec<Request>,
    /// Messages received between ticks (by the thread's early wake-up), handled next tick.
    pending: Vec<ControlMessage>,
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
    positive("teleop_timeout_s", config.teleop_timeout_s)?;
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
    if (config.period_s - config.safety.control_period_s).abs() > 1e-9 {
        return Err(ControlConfigError::Field {
            field: "period_s",
            value: config.period_s,
            expected: "equal to the safety limits' control_period_s (the per-step limits are per period)",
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
        let executor = ChunkExecutor::new(config.execution)?;
        let (tx, rx) = mpsc::sync_channel(config.message_capacity.max(16));
        let snapshot = ControlSnapshot {
            at: Timestamp::ZERO,
            gate: gate.snapshot(Timestamp::ZERO),
            robot: None,
            backend: backend.name().to_owned(),
            backend_error: None,
            executing: None,
            chunks: Vec::new(),
            running_time_s: 0.0,
            execution: config.execution,
            last_sent: SentCommand::Nothing,
            servo_commands: 0,
            hold_commands: 0,
            teleop_active: false,
            stats: TickStats::default(),
            dropped_events: 0,
        };
        let handles = ControlHandles {
            messages: tx,
            chunks: Arc::new(Latest::new()),
            camera_times: Arc::new(CameraTimes::default()),
            snapshot: Arc::new(Mutex::new(Arc::new(snapshot))),
            history: Arc::new(StateHistory::new(config.history_len)),
            queries: Arc::new(Latest::new()),
        };
        let control = ControlLoop {
            backend,
            gate,
            executor,
            messages: rx,
            events,
            handles: handles.clone(),
            robot: None,
            backend_error: None,
            ramp: None,
            running_time_s: 0.0,
            last_tick_at: None,
            last_preview_at: None,
            query_restart: true,
            teleop: None,
            stats: TickStats::default(),
            servo_commands: 0,
            hold_commands: 0,
            dropped_events: Arc::new(AtomicU64::new(0)),
            deadman: Vec::new(),
            requests: Vec::new(),
            pending: Vec::new(),
            config,
        };
        Ok((control, handles))
    }

    /// The gate's state.
    pub fn state(&self) -> GateState {
        self.gate.state()
    }

    fn engaged(&self) -> bool {
        matches!(
            self.gate.state(),
            GateState::Armed | GateState::Running | GateState::Holding
        )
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

    fn send_all(&mut self, now: Timestamp, command: impl Fn(ArmId) -> ArmCommand) {
        for arm in ArmId::ALL {
            if let Err(e) = self.backend.send(RobotCommand {
                arm,
                command: command(arm),
            }) {
                // Reported once per change; the gate faults on what the backend then reports.
                let text = e.to_string();
                if self.backend_error.as_deref() != Some(text.as_str()) {
                    self.note(now, "send", text.clone());
                    self.backend_error = Some(text);
                }
            }
        }
    }

    fn handle_message(&mut self, now: Timestamp, message: ControlMessage) {
        match message {
            ControlMessage::Deadman(sample) => self.deadman.push(sample),
            ControlMessage::Gate(request) => self.requests.push(request),
            ControlMessage::Arm { arm, command } => {
                if self.engaged() {
                    self.note(
                        now,
                        command.name(),
                        format!(
                            "{arm} cannot be commanded while a policy is {}; disarm first",
                            self.gate.state()
                        ),
                    );
                } else if matches!(command, ArmCommand::ServoCp { .. } | ArmCommand::Hold) {
                    self.note(
                        now,
                        command.name(),
                        "motion goes through the gate".to_owned(),
                    );
                } else if let Err(e) = self.backend.send(RobotCommand { arm, command }) {
                    self.note(now, command.name(), e.to_string());
                }
            }
            ControlMessage::SetExecution(mode) => {
                if self.engaged() {
                    self.note(
                        now,
                        "set execution",
                        "the execution mode is fixed while a policy is engaged".to_owned(),
                    );
                } else {
                    match ChunkExecutor::new(mode) {
                        Ok(executor) => {
                            self.executor = executor;
                            self.config.execution = mode;
                        }
                        Err(e) => self.note(now, "set execution", e.to_string()),
                    }
                }
            }
            ControlMessage::Teleop(goal) => self.teleop = Some(goal),
        }
    }

    /// Takes one message if one is waiting (used by the thread to wake early on a release).
    fn receive_between_ticks(&mut self, timeout: Duration) -> Option<bool> {
        match self.messages.recv_timeout(timeout) {
            Ok(message) => {
                let urgent = matches!(
                    &message,
                    ControlMessage::Deadman(DeadmanSample { held: false, .. })
                        | ControlMessage::Gate(Request::EmergencyStop)
                );
                self.pending.push(message);
                Some(urgent)
            }
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => None,
        }
    }

    /// One iteration at `now`: read, decide, send, publish.
    pub fn tick(&mut self, now: Timestamp) -> GateState {
        // 1. The robot.
        match self.backend.latest_state() {
            Ok(Some(state)) => {
                self.handles.history.push(state.clone());
                self.robot = Some(state);
                self.backend_error = None;
            }
            Ok(None) => {}
            Err(e) => {
                let text = e.to_string();
                if self.backend_error.as_deref() != Some(text.as_str()) {
                    self.note(now, "read state", text.clone());
                    self.backend_error = Some(text);
                }
            }
        }

        // 2. Messages.
        self.deadman.clear();
        self.requests.clear();
        let pending = std::mem::take(&mut self.pending);
        for message in pending {
            self.handle_message(now, message);
        }
        while let Ok(message) = self.messages.try_recv() {
            self.handle_message(now, message);
        }

        // 3. Chunks from inference: executed only while Running (others were previews).
        let mut policy_error = None;
        match self.handles.chunks.take() {
            Some(ChunkMessage::Chunk(chunk)) => {
                if self.gate.state() == GateState::Running
                    && let Err(e) = self.executor.push(chunk)
                    && !matches!(e, ExecutionError::ObservedBeforeReset { .. })
                {
                    self.note(now, "execute chunk", e.to_string());
                }
            }
            Some(ChunkMessage::Failed(detail)) => policy_error = Some(detail),
            None => {}
        }

        // 4. The candidate, blended in after a (re)start.
        let mut candidate = if self.gate.state() == GateState::Running {
            self.executor.target_at(now)
        } else {
            None
        };
        if let (Some(c), Some(ramp)) = (candidate.as_mut(), self.ramp.as_mut()) {
            let started = *ramp.started_at.get_or_insert(now);
            let alpha = if self.config.resume_ramp_s > 0.0 {
                (now.seconds_since(started) / self.config.resume_ramp_s).clamp(0.0, 1.0)
            } else {
                1.0
            };
            // Smoothstep: zero velocity at both ends of the blend.
            let s = alpha * alpha * (3.0 - 2.0 * alpha);
            c.target = ramp.from.interpolate(&c.target, s);
            if alpha >= 1.0 {
                self.ramp = None;
            }
        }

        // 5. The gate.
        let camera_frames = self.handles.camera_times.all();
        let robot = self.robot.clone();
        let requests = std::mem::take(&mut self.requests);
        let output = self.gate.tick(&TickInput {
            now,
            robot: robot.as_ref(),
            deadman: &self.deadman,
            camera_frames: &camera_frames,
            candidate: candidate.as_ref(),
            policy_error: policy_error.as_deref(),
            requests: &requests,
        });
        self.requests = requests;
        if output.reset_execution {
            self.executor.reset_since(now);
            self.ramp = robot.as_ref().map(|r| Ramp {
                from: r
                    .arms
                    .as_ref()
                    .map(|_, a| ArmTarget::new(a.measured_camera_from_tool, a.measured_jaw_rad)),
                started_at: None,
            });
            self.query_restart = true;
        }
        if matches!(
            output.state,
            GateState::Idle | GateState::Disconnected | GateState::Fault
        ) {
            self.running_time_s = 0.0;
            self.ramp = None;
            if self.executor.queued_chunks() > 0 {
                self.executor.reset();
            }
        }

        // 6. Send.
        let mut teleop_active = false;
        let (sent, executing) = match output.command {
            GateCommand::Servo(target) => {
                self.send_all(now, |arm| ArmCommand::ServoCp {
                    camera_from_tool: target.get(arm).camera_from_tool,
                    jaw_rad: target.get(arm).jaw_rad,
                });
                self.servo_commands += 1;
                (SentCommand::Servo(target), candidate)
            }
            GateCommand::Hold(_) => {
                self.send_all(now, |_| ArmCommand::Hold);
                self.hold_commands += 1;
                (SentCommand::Hold, None)
            }
            GateCommand::None => {
                if output.state == GateState::Idle {
                    teleop_active = self.teleoperate(now);
                }
                let sent = if teleop_active {
                    SentCommand::Teleop
                } else {
                    SentCommand::Nothing
                };
                (sent, None)
            }
        };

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

        // 8. Events and the snapshot.
        let events: Vec<SafetyEvent> = self.gate.drain_events().collect();
        for event in events {
            self.emit(event);
        }
        self.publish(now, sent, executing, teleop_active);
        output.state
    }

    fn request_query(&mut self, now: Timestamp, purpose: QueryPurpose) {
        self.handles.queries.put(QueryRequest {
            requested_at: now,
            running_time_s: self.running_time_s,
            purpose,
            restart: std::mem::take(&mut self.query_restart),
        });
    }

    /// Streams fresh teleoperation goals, each step limited to the gate's per-step limits.
    fn teleoperate(&mut self, now: Timestamp) -> bool {
        let Some(goal) = self.teleop else {
            return false;
        };
        let age_s = now.seconds_since(goal.sampled_at);
        if !(age_s >= -0.002 && age_s <= self.config.teleop_timeout_s) {
            return false;
        }
        let Some(robot) = self.robot.as_ref() else {
            return false;
        };
        let safety = &self.config.safety;
        let mut commands = Vec::with_capacity(2);
        for (arm, wanted) in [(ArmId::Psm1, goal.psm1), (ArmId::Psm2, goal.psm2)] {
            let Some(wanted) = wanted else { continue };
            let state = robot.arms.get(arm);
            if !state.is_ready() || !wanted.is_finite() {
                continue;
            }
            let from = ArmTarget::new(
                state
                    .setpoint_camera_from_tool
                    .unwrap_or(state.measured_camera_from_tool),
                state.measured_jaw_rad,
            );
            let limited = limit_step(&from, &wanted, safety);
            if safety
                .workspace
                .contains(&limited.camera_from_tool.translation.vector.into())
            {
                commands.push((arm, limited));
            }
        }
        let moved = !commands.is_empty();
        for (arm, target) in commands {
            if let Err(e) = self.backend.send(RobotCommand {
                arm,
                command: ArmCommand::ServoCp {
                    camera_from_tool: target.camera_from_tool,
                    jaw_rad: target.jaw_rad,
                },
            }) {
                self.note(now, "teleop", e.to_string());
            }
        }
        moved
    }

    fn publish(
        &mut self,
        now: Timestamp,
        sent: SentCommand,
        executing: Option<ExecutedTarget>,
        teleop_active: bool,
    ) {
        let snapshot = ControlSnapshot {
            at: now,
            gate: self.gate.snapshot(now),
            robot: self.robot.clone(),
            backend: self.backend.name().to_owned(),
            backend_error: self.backend_error.clone(),
            executing,
            chunks: self.executor.chunks().cloned().collect(),
            running_time_s: self.running_time_s,
            execution: self.config.execution,
            last_sent: sent,
            servo_commands: self.servo_commands,
            hold_commands: self.hold_commands,
            teleop_active,
            stats: self.stats.clone(),
            dropped_events: self.dropped_events.load(Ordering::Relaxed),
        };
        *lock(&self.handles.snapshot) = Arc::new(snapshot);
    }
}

/// `wanted`, moved toward from `from` by at most one control period's limits.
fn limit_step(from: &ArmTarget, wanted: &ArmTarget, safety: &SafetyConfig) -> ArmTarget {
    let translation =
        srt_core::frames::translation_distance_m(&from.camera_from_tool, &wanted.camera_from_tool);
    let rotation =
        srt_core::frames::rotation_distance_rad(&from.camera_from_tool, &wanted.camera_from_tool);
    let jaw = (wanted.jaw_rad - from.jaw_rad).abs();
    let mut alpha: f64 = 1.0;
    if translation > safety.max_step_translation_m {
        alpha = alpha.min(safety.max_step_translation_m / translation);
    }
    if rotation > safety.max_step_rotation_rad {
        alpha = alpha.min(safety.max_step_rotation_rad / rotation);
    }
    let mut target = from.interpolate(wanted, alpha);
    if jaw > safety.max_step_jaw_rad {
        target.jaw_rad =
            from.jaw_rad + (wanted.jaw_rad - from.jaw_rad).signum() * safety.max_step_jaw_rad;
    }
    let [lo, hi] = safety.jaw_range_rad;
    target.jaw_rad = target.jaw_rad.clamp(lo, hi);
    target
}

/// The running control thread (`stop` stops the loop, which drops the backend, and waits).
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
/// once instead of at the next tick.
pub fn spawn(mut control: ControlLoop, clock: Arc<dyn Clock>) -> std::io::Result<ControlThread> {
    StoppableThread::spawn("srt-control", move |thread_stop| {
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
                    control.tick(started);
                    control.stats.early_ticks += 1;
                    control.stats.last_duration_s = clock.now().seconds_since(started);
                }
                continue;
            }
            let lateness_s = -remaining_s;
            control.tick(now);
            let stats = &mut control.stats;
            stats.ticks += 1;
            stats.last_duration_s = clock.now().seconds_since(now);
            if stats.recent_lateness_s.len() >= 1000 {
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;
    use srt_core::backend::{ArmState, BackendError};
    use srt_core::camera::CameraId;
    use srt_core::frames::{Bimanual, Pose};
    use srt_core::representation::ActionRepresentation;
    use srt_core::safety::{DeadmanSource, PolicyInfo};

    /// A robot whose tools sit where the last servo goal put them, measured at every poll.
    #[derive(Clone, Default)]
    struct Fake {
        sent: Arc<Mutex<Vec<RobotCommand>>>,
        pose: Arc<Mutex<Option<Bimanual<Pose>>>>,
        now: Arc<Mutex<Timestamp>>,
    }

    impl RobotBackend for Fake {
        fn name(&self) -> &str {
            "fake"
        }
        fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
            let now = *lock(&self.now);
            let pose = lock(&self.pose).unwrap_or_else(|| {
                Bimanual::new(
                    Pose::translation(0.01, 0.0, 0.1),
                    Pose::translation(-0.01, 0.0, 0.1),
                )
            });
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
                let mut pose = lock(&self.pose);
                let mut p = pose.unwrap_or_else(|| {
                    Bimanual::new(
                        Pose::translation(0.01, 0.0, 0.1),
                        Pose::translation(-0.01, 0.0, 0.1),
                    )
                });
                *p.get_mut(command.arm) = camera_from_tool;
                *pose = Some(p);
            }
            lock(&self.sent).push(command);
            Ok(())
        }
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
            self.handles.chunks.put(ChunkMessage::Chunk(TimedChunk {
                targets: targets.into(),
                observed_at: self.t,
                anchor_measured_at: self.t,
                inferred_at: self.t,
                step_s: 0.01,
                sequence: 0,
            }));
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
        fn arm(&mut self) {
            self.tick(Some(false));
            self.send(ControlMessage::Gate(Request::Arm(PolicyInfo {
                name: "test".to_owned(),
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
        rig.handles.chunks.put(ChunkMessage::Chunk(TimedChunk {
            targets: ahead.into(),
            observed_at: rig.t,
            anchor_measured_at: rig.t,
            inferred_at: rig.t,
            step_s: 0.01,
            sequence: 9,
        }));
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

    #[test]
    fn a_policy_failure_faults_with_its_reason() {
        let mut rig = Rig::new();
        rig.run();
        rig.handles.chunks.put(ChunkMessage::Failed(
            "output step 3 entry 7 is NaN".to_owned(),
        ));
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
        let fake = Fake::default();
        let (tx, _rx) = mpsc::sync_channel(1000);
        let (control, handles) =
            ControlLoop::new(Box::new(fake), ControlConfig::default(), tx).unwrap();
        let clock: Arc<dyn Clock> = Arc::new(srt_core::time::MonotonicClock::new());
        let mut thread = spawn(control, clock).unwrap();
        let start = std::time::Instant::now();
        while handles.snapshot().stats.ticks < 5 {
            assert!(start.elapsed().as_secs() < 10, "the loop does not tick");
            std::thread::sleep(Duration::from_millis(5));
        }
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
}
