//! Every message type that crosses between the console's threads, in one place: what the
//! operator's screen and input devices send the control loop, what the control loop asks of
//! inference and publishes for the screen, and what inference publishes about its policy.
//! The hand-off primitives they travel through are in [`crate::bus`].

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;

use srt_core::backend::{ArmCommand, RobotState};
use srt_core::execution::{ExecutedTarget, ExecutionMode, TimedChunk};
use srt_core::frames::{ArmId, BimanualTarget};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{DeadmanSample, GateSnapshot, Request};
use srt_core::time::Timestamp;
use thiserror::Error;

pub use srt_core::safety::TeleopGoal;

use crate::factory::TaskReport;
use crate::policy::PolicyDescription;

/// What the operator (through the GUI) or an input device sends the control loop.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlMessage {
    /// A reading of one deadman source (a heartbeat: send it at least every 50 ms while held).
    Deadman(DeadmanSample),
    /// A safety request: arm, disarm, acknowledge, stop, an arm command.
    Gate(Request),
    /// Enable, disable or home an arm: passed to the gate as [`Request::ArmCommand`], which
    /// refuses it unless Idle (so never while a policy is engaged or a fault is latched).
    Arm {
        /// The arm.
        arm: ArmId,
        /// [`ArmCommand::Enable`], [`ArmCommand::Home`] or [`ArmCommand::Disable`].
        command: ArmCommand,
    },
    /// How chunks are executed from now on; refused unless Idle.
    SetExecution(ExecutionMode),
    /// Operator teleoperation goals (the simulator's stand-in for the master arms); the
    /// gate streams them, step-limited and checked, only from Idle.
    Teleop(TeleopGoal),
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

/// Recent lateness samples kept in [`TickStats`].
pub(crate) const LATENESS_SAMPLES: usize = 1000;

/// Timing of the loop itself, for the GUI and the benchmarks.
#[derive(Debug, Clone, PartialEq)]
pub struct TickStats {
    /// Scheduled ticks run.
    pub ticks: u64,
    /// Extra ticks run at once because a configured deadman source reported a release (or
    /// a stop was asked); they may hold but never stream motion.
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
            recent_lateness_s: VecDeque::with_capacity(LATENESS_SAMPLES),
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

    /// Copies `other` into `self`, reusing `self`'s buffers.
    pub(crate) fn assign(&mut self, other: &TickStats) {
        self.ticks = other.ticks;
        self.early_ticks = other.early_ticks;
        self.overruns = other.overruns;
        self.recent_lateness_s.clear();
        self.recent_lateness_s
            .extend(other.recent_lateness_s.iter().copied());
        self.last_duration_s = other.last_duration_s;
        if self.realtime != other.realtime {
            self.realtime.clone_from(&other.realtime);
        }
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
    /// Teleoperation targets (the arms without one are left alone).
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
    /// Whether the gate is teleoperating (fresh clutch goals stream through it).
    pub teleop_active: bool,
    /// Loop timing.
    pub stats: TickStats,
    /// Messages dropped because a channel was full.
    pub dropped_events: u64,
}

/// The control loop's channel is full or gone: the loop is not keeping up or has stopped.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("the control loop is not taking messages ({0})")]
pub struct NotListening(pub(crate) &'static str);

/// Which policy to load.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicySource {
    /// The simulator's scripted expert for the current task.
    Scripted {
        /// Its representation (any of the three).
        representation: ActionRepresentation,
    },
    /// A trained bundle.
    Bundle {
        /// Its directory.
        dir: PathBuf,
    },
}

impl PolicySource {
    /// What the operator is told is loading.
    pub fn label(&self) -> String {
        match self {
            PolicySource::Scripted { representation } => {
                format!("scripted expert ({representation})")
            }
            PolicySource::Bundle { dir } => dir.display().to_string(),
        }
    }
}

/// A chunk as the overlays draw it.
#[derive(Debug, Clone, PartialEq)]
pub struct DisplayChunk {
    /// Absolute targets in the camera frame.
    pub targets: Arc<[BimanualTarget]>,
    /// When its observation was taken.
    pub observed_at: Timestamp,
    /// Executed or preview.
    pub purpose: QueryPurpose,
}

/// Query latency.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Latency {
    /// Median of recent queries, milliseconds.
    pub median_ms: f64,
    /// 95th percentile of recent queries, milliseconds.
    pub p95_ms: f64,
    /// The last query, milliseconds.
    pub last_ms: f64,
    /// Queries answered.
    pub queries: u64,
}

/// Everything the GUI reads about inference.
#[derive(Debug, Clone, Default)]
pub struct InferenceStatus {
    /// The loaded policy: the one that serves queries (a load in progress or one that
    /// failed leaves it in place).
    pub loaded: Option<PolicyDescription>,
    /// Where the loaded policy came from.
    pub loaded_source: Option<PolicySource>,
    /// What is being loaded.
    pub loading: Option<String>,
    /// The last load that failed, and why: that policy cannot be armed (the loaded one, if
    /// any, still serves).
    pub rejected: Option<(PolicySource, String)>,
    /// The last query's problem that was not a policy failure (missing frames, no snapshot).
    pub waiting_for: Option<String>,
    /// Latency.
    pub latency: Latency,
    /// The newest chunk.
    pub latest: Option<DisplayChunk>,
    /// Older chunks, newest first (up to 6), for the fading ghosts.
    pub ghosts: VecDeque<DisplayChunk>,
    /// The scripted expert's phase, where there is one.
    pub phase: Option<String>,
    /// The task's success detector at the end of the scripted expert's newest rollout (what
    /// executing that chunk is predicted to achieve), where there is one.
    pub task_report: Option<TaskReport>,
}
