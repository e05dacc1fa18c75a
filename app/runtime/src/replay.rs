//! Replay of a control record: the loop rebuilt from the record's header over a backend
//! that returns the recorded states (and refusals) and captures the commands, fed each
//! tick's recorded messages, chunk, failure and camera times, ticked at the recorded time.
//! The commands must match the record bit for bit; [`replay`] reports the first tick where
//! they do not. Also [`ReplayFactory`]: `backend = "replay"`, a record's robot states
//! played back in real time so the screen can show a recorded session.

use std::fmt;
use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};

use srt_core::backend::{ArmCommand, BackendError, RobotBackend, RobotCommand, RobotState};
use srt_core::camera::CameraSource;
use srt_core::frames::Pose;
use srt_core::safety::GateState;
use srt_core::time::{Clock, Timestamp};
use thiserror::Error;

use crate::bus::lock;
use crate::control::{ControlConfig, ControlConfigError, ControlLoop};
use crate::factory::{
    BackendFactory, BackendKind, BackendRequest, FactoryError, StartedBackend, TaskId, TaskInfo,
};
use crate::record::{Record, RecordError, SentRecord, TickKind, TickRecord};

/// Why a record could not be replayed at all (a divergence is a result, not an error).
#[derive(Debug, Error)]
pub enum ReplayError {
    /// The record's control settings do not build a loop.
    #[error("the record's control settings: {0}")]
    Config(#[from] ControlConfigError),
    /// Ticks are missing, so the loop's inputs are not all known.
    #[error(
        "the record is incomplete: {0} ticks were dropped while recording (the writer was \
         behind), so it cannot be replayed exactly"
    )]
    Incomplete(u64),
    /// A tick handled more messages than the loop's channel holds.
    #[error("tick {tick}: {count} messages do not fit the loop's message channel")]
    TooManyMessages {
        /// The tick index.
        tick: u64,
        /// Messages in it.
        count: usize,
    },
    /// The record could not be read.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Where a replay first differed from the record.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    /// The tick's index in the record.
    pub tick: u64,
    /// Its time.
    pub at: Timestamp,
    /// Its kind.
    pub kind: TickKind,
    /// Which command of the tick (0-based), or the count when one side sent fewer.
    pub command_index: usize,
    /// What the record says was sent (`None`: nothing at this index).
    pub expected: Option<RobotCommand>,
    /// What the replay sent.
    pub actual: Option<RobotCommand>,
    /// The gate's state after the tick, recorded.
    pub expected_gate: GateState,
    /// The gate's state after the tick, replayed.
    pub actual_gate: GateState,
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let show =
            |c: &Option<RobotCommand>| c.as_ref().map_or_else(|| "nothing".to_owned(), describe);
        write!(
            f,
            "diverges at tick {} ({:?}, t = {} ns = {:.6} s), command {}: expected {}, got {}; \
             gate after the tick: recorded {}, replayed {}",
            self.tick,
            self.kind,
            self.at.as_nanos(),
            self.at.as_secs_f64(),
            self.command_index,
            show(&self.expected),
            show(&self.actual),
            self.expected_gate,
            self.actual_gate,
        )
    }
}

/// A command in words, every number exact (shortest round-trip form).
fn describe(command: &RobotCommand) -> String {
    match command.command {
        ArmCommand::ServoCp {
            camera_from_tool,
            jaw_rad,
        } => {
            let t = camera_from_tool.translation.vector;
            let q = camera_from_tool.rotation.coords;
            format!(
                "{} servo_cp translation_m [{:?}, {:?}, {:?}] rotation_ijkw [{:?}, {:?}, {:?}, {:?}] jaw_rad {:?}",
                command.arm, t.x, t.y, t.z, q.x, q.y, q.z, q.w, jaw_rad
            )
        }
        other => format!("{} {}", command.arm, other.name()),
    }
}

/// Every number of a pose, as bits.
fn pose_bits(pose: &Pose) -> [u64; 7] {
    let t = pose.translation.vector;
    let q = pose.rotation.coords;
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w].map(f64::to_bits)
}

/// Whether two commands are the same, bit for bit (NaN payloads and signed zeros included).
pub fn same_bits(a: &RobotCommand, b: &RobotCommand) -> bool {
    if a.arm != b.arm {
        return false;
    }
    match (a.command, b.command) {
        (
            ArmCommand::ServoCp {
                camera_from_tool: pa,
                jaw_rad: ja,
            },
            ArmCommand::ServoCp {
                camera_from_tool: pb,
                jaw_rad: jb,
            },
        ) => pose_bits(&pa) == pose_bits(&pb) && ja.to_bits() == jb.to_bits(),
        (x, y) => std::mem::discriminant(&x) == std::mem::discriminant(&y),
    }
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayReport {
    /// Ticks replayed (up to and including a divergence).
    pub ticks: u64,
    /// Commands compared and equal.
    pub commands: u64,
    /// The first difference, if any.
    pub divergence: Option<Divergence>,
    /// Whether the record had its end line (a killed console leaves none; what is there
    /// still replays).
    pub ended: bool,
    /// Where the readable ticks stopped early, if they did.
    pub cut: Option<crate::record::RecordCut>,
}

impl ReplayReport {
    /// Whether the whole session was replayed: the end line is there and no tick was cut.
    pub fn complete(&self) -> bool {
        self.ended && self.cut.is_none()
    }
}

impl fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.divergence {
            None => {
                write!(
                    f,
                    "identical: {} ticks, {} commands",
                    self.ticks, self.commands
                )?;
                if let Some(cut) = &self.cut {
                    write!(f, "; INCOMPLETE: the record stops there: {cut}")?;
                }
                if !self.ended {
                    write!(
                        f,
                        "; INCOMPLETE: the record has no end line (the console was killed, or its writer failed)"
                    )?;
                }
                Ok(())
            }
            Some(d) => write!(f, "{d}"),
        }
    }
}

/// What the replay backend returns next and what it was sent.
#[derive(Default)]
struct Script {
    state: Option<RobotState>,
    state_error: Option<String>,
    /// The recorded outcome of each send this tick, in order.
    outcomes: Vec<Option<String>>,
    next_outcome: usize,
    sent: Vec<RobotCommand>,
}

/// A backend that returns what the script says and captures what it is sent.
struct ScriptedBackend {
    name: String,
    script: Arc<Mutex<Script>>,
}

impl RobotBackend for ScriptedBackend {
    fn name(&self) -> &str {
        &self.name
    }

    fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
        let mut script = lock(&self.script);
        if let Some(reason) = script.state_error.take() {
            return Err(BackendError::Disconnected {
                backend: self.name.clone(),
                reason,
            });
        }
        Ok(script.state.take())
    }

    fn send(&mut self, command: RobotCommand) -> Result<(), BackendError> {
        let mut script = lock(&self.script);
        script.sent.push(command);
        let i = script.next_outcome;
        script.next_outcome += 1;
        // A command the record does not have is accepted: the divergence is reported anyway.
        match script.outcomes.get(i).cloned().flatten() {
            None => Ok(()),
            Some(reason) => Err(BackendError::Malformed {
                topic: "replay".to_owned(),
                reason,
            }),
        }
    }
}

/// Replays `record` with the settings it was recorded with.
pub fn replay(record: &Record) -> Result<ReplayReport, ReplayError> {
    replay_with(record, record.header.control.clone())
}

/// Replays `record` with other control settings (e.g. a changed safety limit, to see where
/// it would have acted differently).
pub fn replay_with(record: &Record, config: ControlConfig) -> Result<ReplayReport, ReplayError> {
    let missing = record.missing_ticks();
    if missing > 0 {
        return Err(ReplayError::Incomplete(missing));
    }
    let script = Arc::new(Mutex::new(Script::default()));
    let (events, _events_rx) = mpsc::sync_channel(1);
    let (mut control, handles) = ControlLoop::new(
        Box::new(ScriptedBackend {
            name: record.header.backend.clone(),
            script: Arc::clone(&script),
        }),
        config,
        events,
    )?;
    let mut report = ReplayReport {
        ticks: 0,
        commands: 0,
        divergence: None,
        ended: record.end.is_some(),
        cut: record.cut.clone(),
    };
    for tick in &record.ticks {
        {
            let mut s = lock(&script);
            s.state.clone_from(&tick.state);
            s.state_error.clone_from(&tick.state_error);
            s.outcomes.clear();
            s.outcomes
                .extend(tick.sent.iter().map(|r: &SentRecord| r.refused.clone()));
            s.next_outcome = 0;
            s.sent.clear();
        }
        for message in &tick.messages {
            if handles.send(message.0.clone()).is_err() {
                return Err(ReplayError::TooManyMessages {
                    tick: tick.tick,
                    count: tick.messages.len(),
                });
            }
        }
        if let Some(failure) = &tick.failure {
            handles.failures.push(failure.clone());
        }
        if let Some(chunk) = &tick.chunk {
            handles.chunks.put(chunk.0.clone());
        }
        for &(camera, at) in &tick.camera_frames {
            handles.camera_times.record(camera, at);
        }
        let gate = match tick.kind {
            TickKind::Scheduled => control.tick_as(tick.at, true),
            TickKind::Early => control.tick_as(tick.at, false),
            TickKind::Shutdown => {
                control.shutdown(tick.at);
                control.state()
            }
        };
        report.ticks += 1;
        let sent = std::mem::take(&mut lock(&script).sent);
        if let Some(divergence) = compare(tick, &sent, gate, &mut report.commands) {
            report.divergence = Some(divergence);
            break;
        }
    }
    Ok(report)
}

fn compare(
    tick: &TickRecord,
    sent: &[RobotCommand],
    gate: GateState,
    equal: &mut u64,
) -> Option<Divergence> {
    let diverge = |i: usize| Divergence {
        tick: tick.tick,
        at: tick.at,
        kind: tick.kind,
        command_index: i,
        expected: tick.sent.get(i).map(|r| r.command),
        actual: sent.get(i).copied(),
        expected_gate: tick.gate,
        actual_gate: gate,
    };
    for i in 0..tick.sent.len().max(sent.len()) {
        match (tick.sent.get(i), sent.get(i)) {
            (Some(expected), Some(actual)) if same_bits(&expected.command, actual) => {
                *equal += 1;
            }
            _ => return Some(diverge(i)),
        }
    }
    (gate != tick.gate).then(|| diverge(sent.len()))
}

/// `[replay]`: which record `backend = "replay"` plays.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplaySection {
    /// The control record (`sessions/control-….jsonl`).
    pub record: PathBuf,
}

/// A record's robot states played back in real time from when it starts, re-stamped onto
/// the console's clock; commands are accepted and ignored. After the last state it reports
/// itself disconnected.
pub struct PlaybackBackend {
    /// Recorded states, in order, with their offset from the first tick, nanoseconds.
    states: Vec<(u64, RobotState)>,
    clock: Arc<dyn Clock>,
    started_at: Timestamp,
    /// The record's first tick time, nanoseconds.
    first_nanos: u64,
    next: usize,
}

/// The name a playback backend reports: commands go nowhere.
pub const PLAYBACK_NAME: &str = "REPLAY, no robot (commands ignored)";

fn shift(t: Timestamp, by_nanos: i128) -> Timestamp {
    let nanos = i128::from(t.as_nanos()) + by_nanos;
    Timestamp::from_nanos(u64::try_from(nanos.max(0)).unwrap_or(u64::MAX))
}

impl PlaybackBackend {
    /// Plays `record`'s states from now on `clock`.
    pub fn new(record: &Record, clock: Arc<dyn Clock>) -> PlaybackBackend {
        let first = record.ticks.first().map_or(Timestamp::ZERO, |t| t.at);
        let states = record
            .ticks
            .iter()
            .filter_map(|t| {
                let state = t.state.clone()?;
                Some((t.at.as_nanos().saturating_sub(first.as_nanos()), state))
            })
            .collect();
        let started_at = clock.now();
        PlaybackBackend {
            states,
            clock,
            started_at,
            first_nanos: first.as_nanos(),
            next: 0,
        }
    }
}

impl RobotBackend for PlaybackBackend {
    fn name(&self) -> &str {
        PLAYBACK_NAME
    }

    fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
        let now = self.clock.now();
        let elapsed = now.as_nanos().saturating_sub(self.started_at.as_nanos());
        let mut newest = None;
        while let Some((offset, _)) = self.states.get(self.next)
            && *offset <= elapsed
        {
            newest = Some(self.next);
            self.next += 1;
        }
        match newest {
            Some(i) => {
                let (offset, state) = &self.states[i];
                // The recorded times, moved so that the recorded tick lands now: the gate
                // judges freshness on this clock.
                let by =
                    i128::from(now.as_nanos()) - i128::from(self.first_nanos) - i128::from(*offset);
                let mut s = state.clone();
                s.received_at = shift(s.received_at, by);
                for arm in [&mut s.arms.psm1, &mut s.arms.psm2] {
                    arm.measured_at = shift(arm.measured_at, by);
                }
                // The recorded operator's presence never counts as someone here now.
                s.operator_present = None;
                Ok(Some(s))
            }
            None if self.next >= self.states.len() => Err(BackendError::Disconnected {
                backend: PLAYBACK_NAME.to_owned(),
                reason: "the record has ended".to_owned(),
            }),
            None => Ok(None),
        }
    }

    fn send(&mut self, _command: RobotCommand) -> Result<(), BackendError> {
        Ok(())
    }
}

/// `backend = "replay"`: plays the record `[replay] record` names.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReplayFactory;

/// The one task a replay offers: whatever the record holds.
pub const REPLAY_TASK: &str = "recorded";

impl BackendFactory for ReplayFactory {
    fn kind(&self) -> BackendKind {
        BackendKind::Replay
    }

    fn tasks(&self) -> Vec<TaskInfo> {
        vec![TaskInfo {
            id: TaskId::from(REPLAY_TASK),
            label: "Recorded session".to_owned(),
        }]
    }

    /// Any task: the record plays whatever task it was recorded on.
    fn check_task(&self, _task: &TaskId) -> Result<(), FactoryError> {
        Ok(())
    }

    fn start(&self, request: &BackendRequest<'_>) -> Result<StartedBackend, FactoryError> {
        let path = &request.config.replay.record;
        let start = |source: Box<dyn std::error::Error + Send + Sync>| FactoryError::Start {
            kind: BackendKind::Replay,
            source,
        };
        if path.as_os_str().is_empty() {
            return Err(start(
                "no record to play: set `[replay] record = \"sessions/control-….jsonl\"`".into(),
            ));
        }
        let record = Record::read(path).map_err(|e| start(Box::new(e)))?;
        let cameras: Vec<Box<dyn CameraSource>> = Vec::new();
        Ok(StartedBackend {
            backend: Box::new(PlaybackBackend::new(&record, Arc::clone(&request.clock))),
            cameras,
            expert: None,
            scene: None,
        })
    }
}
