//! The control record: every input one control-loop tick consumed and every command it sent,
//! written as JSON lines by the thread `srt-control-record` (format: `RECORD_FORMAT.md`).
//!
//! The loop fills a pooled [`TickRecord`] as it ticks and hands it over with `try_send`
//! only: it never waits on the writer and, once the pool is warm, allocates nothing. When
//! the writer falls behind (the pool is empty or the channel full) the tick is not
//! recorded, the drop is counted, and the record's last line says it is incomplete.
//! [`crate::replay`] rebuilds the loop from a record and replays it bit for bit.

use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use srt_core::backend::{ArmCommand, RobotCommand, RobotState};
use srt_core::camera::CameraId;
use srt_core::execution::{ExecutionMode, PolicyId, TimedChunk};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, pose_is_finite};
use srt_core::safety::{DeadmanSample, DeadmanSource, GateState, Request, TeleopGoal};
use srt_core::time::Timestamp;
use thiserror::Error;

use crate::control::ControlConfig;
use crate::messages::ControlMessage;

/// The header's `format`.
pub const FORMAT: &str = "srt-control-record";
/// The version this build writes and reads.
pub const VERSION: u32 = 1;
/// Ticks the writer may be behind before ticks are dropped (2.56 s at 100 Hz).
pub const DEFAULT_CAPACITY: usize = 256;

/// The first line: what the loop was built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordHeader {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`VERSION`] when written by this build.
    pub version: u32,
    /// The backend's name.
    pub backend: String,
    /// The task, where the pipeline knew it.
    #[serde(default)]
    pub task: Option<String>,
    /// The control loop's settings, as it was built.
    pub control: ControlConfig,
}

impl RecordHeader {
    /// A header of this version.
    pub fn new(backend: &str, control: ControlConfig) -> RecordHeader {
        RecordHeader {
            format: FORMAT.to_owned(),
            version: VERSION,
            backend: backend.to_owned(),
            task: None,
            control,
        }
    }
}

/// Which kind of iteration a tick was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TickKind {
    /// `tick_as(at, true)`.
    Scheduled,
    /// `tick_as(at, false)`: run early on an urgent message.
    Early,
    /// `shutdown(at)`: the loop stopped and held the arms.
    Shutdown,
}

/// One command the loop sent, and whether the backend took it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SentRecord {
    /// The command.
    pub command: RobotCommand,
    /// The backend's refusal, if it refused (the loop reacts to refusals next tick).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
}

/// A control message as the loop drained it.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage(pub ControlMessage);

/// A chunk as the loop took it.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedChunk(pub TimedChunk);

/// Everything one tick consumed and sent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    /// Index of the tick since the loop was built (a gap means dropped ticks).
    pub tick: u64,
    /// The tick's time on the control clock.
    pub at: Timestamp,
    /// Scheduled, early or the shutdown.
    pub kind: TickKind,
    /// The state the backend returned (`None`: nothing new, or an error).
    pub state: Option<RobotState>,
    /// The backend's error reading the state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_error: Option<String>,
    /// Every message handled, in order.
    pub messages: Vec<RecordedMessage>,
    /// The policy failure taken.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// The chunk taken.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chunk: Option<RecordedChunk>,
    /// The camera capture times read.
    pub camera_frames: Vec<(CameraId, Timestamp)>,
    /// Every command sent, in order.
    pub sent: Vec<SentRecord>,
    /// The gate's state after the tick.
    pub gate: GateState,
    /// The entry holds a NaN or an infinity, which JSON cannot carry (written as `null`):
    /// it cannot be read back.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub non_finite: bool,
}

/// Messages a pooled entry holds without growing.
const MESSAGES_RESERVED: usize = 64;
/// Commands a pooled entry holds without growing.
const SENT_RESERVED: usize = 16;

impl TickRecord {
    fn empty() -> TickRecord {
        TickRecord {
            tick: 0,
            at: Timestamp::ZERO,
            kind: TickKind::Scheduled,
            state: None,
            state_error: None,
            messages: Vec::with_capacity(MESSAGES_RESERVED),
            failure: None,
            chunk: None,
            camera_frames: Vec::with_capacity(CameraId::ALL.len()),
            sent: Vec::with_capacity(SENT_RESERVED),
            gate: GateState::Idle,
            non_finite: false,
        }
    }

    /// Clears it for reuse, keeping its buffers.
    fn reset(&mut self, tick: u64, at: Timestamp, kind: TickKind) {
        self.tick = tick;
        self.at = at;
        self.kind = kind;
        self.state = None;
        self.state_error = None;
        self.messages.clear();
        self.failure = None;
        self.chunk = None;
        self.camera_frames.clear();
        self.sent.clear();
        self.gate = GateState::Idle;
        self.non_finite = false;
    }

    /// Whether any number in it is NaN or infinite (checked by the writer, not the loop).
    fn has_non_finite(&self) -> bool {
        let state = self.state.as_ref().is_some_and(|s| {
            s.arms.iter().any(|(_, a)| {
                !pose_is_finite(&a.measured_camera_from_tool)
                    || !a.measured_jaw_rad.is_finite()
                    || a.setpoint_camera_from_tool
                        .is_some_and(|p| !pose_is_finite(&p))
            })
        });
        let messages = self.messages.iter().any(|m| match &m.0 {
            ControlMessage::Teleop(goal) => [goal.psm1, goal.psm2]
                .iter()
                .flatten()
                .any(|t| !t.is_finite()),
            ControlMessage::SetExecution(ExecutionMode::TemporalEnsembling { k }) => !k.is_finite(),
            _ => false,
        });
        let chunk = self.chunk.as_ref().is_some_and(|c| {
            !c.0.frames_span_s.is_finite()
                || !c.0.step_s.is_finite()
                || c.0.targets.iter().any(|t| !t.is_finite())
        });
        let sent = self.sent.iter().any(|s| match s.command.command {
            ArmCommand::ServoCp {
                camera_from_tool,
                jaw_rad,
            } => !ArmTarget::new(camera_from_tool, jaw_rad).is_finite(),
            _ => false,
        });
        state || messages || chunk || sent
    }
}

/// How a message is written (`"message"` names the kind).
#[derive(Serialize, Deserialize)]
#[serde(tag = "message", rename_all = "snake_case")]
enum MessageLine {
    Deadman {
        source: DeadmanSource,
        held: bool,
        sampled_at: Timestamp,
    },
    Gate {
        request: Request,
    },
    Arm {
        arm: ArmId,
        command: ArmCommand,
    },
    SetExecution {
        execution: ExecutionMode,
    },
    Teleop {
        psm1: Option<ArmTarget>,
        psm2: Option<ArmTarget>,
        sampled_at: Timestamp,
    },
}

impl Serialize for RecordedMessage {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let line = match &self.0 {
            ControlMessage::Deadman(s) => MessageLine::Deadman {
                source: s.source,
                held: s.held,
                sampled_at: s.sampled_at,
            },
            ControlMessage::Gate(request) => MessageLine::Gate {
                request: request.clone(),
            },
            ControlMessage::Arm { arm, command } => MessageLine::Arm {
                arm: *arm,
                command: *command,
            },
            ControlMessage::SetExecution(execution) => MessageLine::SetExecution {
                execution: *execution,
            },
            ControlMessage::Teleop(goal) => MessageLine::Teleop {
                psm1: goal.psm1,
                psm2: goal.psm2,
                sampled_at: goal.sampled_at,
            },
        };
        line.serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for RecordedMessage {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        Ok(RecordedMessage(
            match MessageLine::deserialize(deserializer)? {
                MessageLine::Deadman {
                    source,
                    held,
                    sampled_at,
                } => ControlMessage::Deadman(DeadmanSample {
                    source,
                    held,
                    sampled_at,
                }),
                MessageLine::Gate { request } => ControlMessage::Gate(request),
                MessageLine::Arm { arm, command } => ControlMessage::Arm { arm, command },
                MessageLine::SetExecution { execution } => ControlMessage::SetExecution(execution),
                MessageLine::Teleop {
                    psm1,
                    psm2,
                    sampled_at,
                } => ControlMessage::Teleop(TeleopGoal {
                    psm1,
                    psm2,
                    sampled_at,
                }),
            },
        ))
    }
}

/// How a chunk is written.
#[derive(Serialize)]
struct ChunkRef<'a> {
    targets: &'a [BimanualTarget],
    observed_at: Timestamp,
    anchor_measured_at: Bimanual<Timestamp>,
    frames_span_s: f64,
    policy: PolicyId,
    inferred_at: Timestamp,
    step_s: f64,
    sequence: u64,
}

/// How a chunk is read.
#[derive(Deserialize)]
struct ChunkLine {
    targets: Vec<BimanualTarget>,
    observed_at: Timestamp,
    anchor_measured_at: Bimanual<Timestamp>,
    frames_span_s: f64,
    policy: PolicyId,
    inferred_at: Timestamp,
    step_s: f64,
    sequence: u64,
}

impl Serialize for RecordedChunk {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let c = &self.0;
        ChunkRef {
            targets: &c.targets,
            observed_at: c.observed_at,
            anchor_measured_at: c.anchor_measured_at,
            frames_span_s: c.frames_span_s,
            policy: c.policy,
            inferred_at: c.inferred_at,
            step_s: c.step_s,
            sequence: c.sequence,
        }
        .serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for RecordedChunk {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let c = ChunkLine::deserialize(deserializer)?;
        Ok(RecordedChunk(TimedChunk {
            targets: c.targets.into(),
            observed_at: c.observed_at,
            anchor_measured_at: c.anchor_measured_at,
            frames_span_s: c.frames_span_s,
            policy: c.policy,
            inferred_at: c.inferred_at,
            step_s: c.step_s,
            sequence: c.sequence,
        }))
    }
}

/// The last line, written when the loop is gone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordEnd {
    /// Ticks written.
    pub ticks: u64,
    /// Ticks the loop could not hand over (the writer was behind): not in the file.
    pub dropped: u64,
    /// Entries with a number JSON cannot carry.
    pub non_finite: u64,
}

#[derive(Serialize, Deserialize)]
struct EndLine {
    end: RecordEnd,
}

/// A record that could not be written or read.
#[derive(Debug, Error)]
pub enum RecordError {
    /// The file could not be created, written or read.
    #[error("control record {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The writer thread did not start.
    #[error("cannot start the control record's writer thread: {0}")]
    Thread(std::io::Error),
    /// A line is not what the format says.
    #[error("control record {path}, line {line}: {reason}")]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// The header names another format or version.
    #[error("control record {path}: {found}, but this build reads {FORMAT} version {VERSION}")]
    Version {
        /// The file.
        path: PathBuf,
        /// What the header says.
        found: String,
    },
}

/// The loop's end of a recorder (see [`crate::control::ControlLoop::record_into`]).
pub struct RecordSink {
    entries: SyncSender<Box<TickRecord>>,
    pool: Receiver<Box<TickRecord>>,
    /// An entry that could not be handed over, reused next tick.
    spare: Option<Box<TickRecord>>,
    /// The tick being filled (`None`: this tick is not recorded).
    current: Option<Box<TickRecord>>,
    next_tick: u64,
    dropped: Arc<AtomicU64>,
}

impl RecordSink {
    /// Starts an entry for a tick at `at`.
    pub(crate) fn begin(&mut self, at: Timestamp, kind: TickKind) {
        let tick = self.next_tick;
        self.next_tick += 1;
        let entry = self.spare.take().or_else(|| self.pool.try_recv().ok());
        match entry {
            Some(mut entry) => {
                entry.reset(tick, at, kind);
                self.current = Some(entry);
            }
            None => {
                // The writer holds every entry: this tick goes unrecorded, and says so.
                self.dropped.fetch_add(1, Ordering::Relaxed);
                self.current = None;
            }
        }
    }

    /// The entry being filled, if this tick is recorded.
    pub(crate) fn current(&mut self) -> Option<&mut TickRecord> {
        self.current.as_deref_mut()
    }

    /// Hands the entry over, never waiting.
    pub(crate) fn finish(&mut self, gate: GateState) {
        let Some(mut entry) = self.current.take() else {
            return;
        };
        entry.gate = gate;
        match self.entries.try_send(entry) {
            Ok(()) => {}
            Err(TrySendError::Full(entry) | TrySendError::Disconnected(entry)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                self.spare = Some(entry);
            }
        }
    }
}

/// What the writer wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordSummary {
    /// The file, if it wrote to one.
    pub path: Option<PathBuf>,
    /// The last line.
    pub end: RecordEnd,
}

/// The writer thread of one record. It ends when the loop (its [`RecordSink`]) is gone.
pub struct Recorder {
    path: Option<PathBuf>,
    dropped: Arc<AtomicU64>,
    /// The writer's first failure (only the writer and the screen touch it, never the loop).
    error: Arc<Mutex<Option<String>>>,
    thread: Option<JoinHandle<Result<RecordEnd, std::io::Error>>>,
}

impl Recorder {
    /// Creates `path` (and its directory) and writes `header` into it.
    pub fn create(
        path: &Path,
        header: &RecordHeader,
        capacity: usize,
    ) -> Result<(Recorder, RecordSink), RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let (mut recorder, sink) =
            Recorder::to_writer(Box::new(file), header, capacity).map_err(|e| match e {
                RecordError::Io { source, .. } => io(source),
                other => other,
            })?;
        recorder.path = Some(path.to_path_buf());
        Ok((recorder, sink))
    }

    /// Writes to `writer`, header first.
    pub fn to_writer(
        writer: Box<dyn Write + Send>,
        header: &RecordHeader,
        capacity: usize,
    ) -> Result<(Recorder, RecordSink), RecordError> {
        let io = |source| RecordError::Io {
            path: PathBuf::new(),
            source,
        };
        let mut out = BufWriter::new(writer);
        serde_json::to_writer(&mut out, header).map_err(|e| io(e.into()))?;
        out.write_all(b"\n").map_err(io)?;
        out.flush().map_err(io)?;
        let capacity = capacity.max(2);
        let (entries_tx, entries_rx) = mpsc::sync_channel(capacity);
        // Every entry exists now, with its buffers: the loop only ever reuses them.
        let (pool_tx, pool_rx) = mpsc::sync_channel(capacity);
        for _ in 0..capacity {
            let _ = pool_tx.try_send(Box::new(TickRecord::empty()));
        }
        let dropped = Arc::new(AtomicU64::new(0));
        let writer_dropped = Arc::clone(&dropped);
        let error = Arc::new(Mutex::new(None));
        let writer_error = Arc::clone(&error);
        let thread = std::thread::Builder::new()
            .name("srt-control-record".to_owned())
            .spawn(move || write_loop(out, &entries_rx, &pool_tx, &writer_dropped, &writer_error))
            .map_err(RecordError::Thread)?;
        Ok((
            Recorder {
                path: None,
                dropped: Arc::clone(&dropped),
                error,
                thread: Some(thread),
            },
            RecordSink {
                entries: entries_tx,
                pool: pool_rx,
                spare: None,
                current: None,
                next_tick: 0,
                dropped,
            },
        ))
    }

    /// The file being written.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Ticks dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// How the record is going: its file, ticks dropped, and the writer's failure (after
    /// which nothing more is written), for the screen to show.
    pub fn health(&self) -> RecordHealth {
        RecordHealth {
            path: self.path.clone(),
            dropped: self.dropped(),
            error: self.error.lock().ok().and_then(|e| e.clone()),
        }
    }

    /// Waits for the loop to be gone and the writer to write the last line.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        let path = self.path.clone();
        let io = |source| RecordError::Io {
            path: path.clone().unwrap_or_default(),
            source,
        };
        let end = match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result.map_err(io)?,
            Some(Err(_)) => return Err(io(std::io::Error::other("the writer panicked"))),
            None => return Err(io(std::io::Error::other("already finished"))),
        };
        Ok(RecordSummary { path, end })
    }
}

fn write_loop(
    mut out: BufWriter<Box<dyn Write + Send>>,
    entries: &Receiver<Box<TickRecord>>,
    pool: &SyncSender<Box<TickRecord>>,
    dropped: &AtomicU64,
    error: &Mutex<Option<String>>,
) -> Result<RecordEnd, std::io::Error> {
    let mut end = RecordEnd {
        ticks: 0,
        dropped: 0,
        non_finite: 0,
    };
    let mut failed: Option<std::io::Error> = None;
    let mut unflushed = 0_u32;
    // Each tick is serialized whole, then written at once: the file only ever receives whole
    // lines, so a killed console leaves a record that reads up to its last tick.
    let mut line: Vec<u8> = Vec::with_capacity(16 * 1024);
    loop {
        // Polled, never parked on: the control thread's try_send then never takes a lock.
        let mut entry = match crate::bus::poll_recv(entries, Duration::from_millis(100)) {
            Ok(entry) => entry,
            Err(RecvTimeoutError::Timeout) => {
                // The loop is quiet: what was written reaches the file.
                if failed.is_none()
                    && unflushed > 0
                    && let Err(e) = out.flush()
                {
                    if let Ok(mut slot) = error.lock() {
                        *slot = Some(e.to_string());
                    }
                    failed = Some(e);
                }
                unflushed = 0;
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        };
        entry.non_finite = entry.has_non_finite();
        end.non_finite += u64::from(entry.non_finite);
        if failed.is_none() {
            line.clear();
            let result = serde_json::to_writer(&mut line, &*entry)
                .map_err(std::io::Error::from)
                .and_then(|()| {
                    line.push(b'\n');
                    out.write_all(&line)
                });
            match result {
                Ok(()) => end.ticks += 1,
                Err(e) => {
                    if let Ok(mut slot) = error.lock() {
                        *slot = Some(e.to_string());
                    }
                    failed = Some(e);
                }
            }
        }
        // Back to the loop; the pool holds every entry, so this never finds it full.
        let _ = pool.try_send(entry);
        unflushed += 1;
        // At most a tenth of a second (10 ticks) is lost if the console is killed.
        if failed.is_none() && unflushed >= 10 {
            unflushed = 0;
            if let Err(e) = out.flush() {
                if let Ok(mut slot) = error.lock() {
                    *slot = Some(e.to_string());
                }
                failed = Some(e);
            }
        }
    }
    if let Some(e) = failed {
        return Err(e);
    }
    end.dropped = dropped.load(Ordering::Relaxed);
    serde_json::to_writer(&mut out, &EndLine { end })?;
    out.write_all(b"\n")?;
    out.flush()?;
    Ok(end)
}

/// How a control record is going while it is written.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RecordHealth {
    /// Its file.
    pub path: Option<PathBuf>,
    /// Ticks dropped (the writer was behind).
    pub dropped: u64,
    /// The writer's failure (a full disk, say): recording has stopped.
    pub error: Option<String>,
}

/// A record read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// The first line.
    pub header: RecordHeader,
    /// Every tick, in order.
    pub ticks: Vec<TickRecord>,
    /// The last line (`None`: the writer did not finish, e.g. the console was killed).
    pub end: Option<RecordEnd>,
    /// Where the readable ticks stop before the end of the file, and why: a partial last
    /// line (the console was killed mid-write), or a tick with numbers JSON cannot carry.
    /// The ticks before it still replay.
    pub cut: Option<RecordCut>,
}

/// Where and why a record's readable ticks stop early.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordCut {
    /// 1-based line number of the first tick not read.
    pub line: usize,
    /// Why.
    pub reason: CutReason,
}

/// Why a record's ticks stop early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CutReason {
    /// The last line is incomplete and there is no end line: the console was killed.
    Truncated,
    /// The tick holds NaN or an infinity (written as null): the loop saw it, and the gate
    /// faulted on it, but it cannot be read back.
    NonFinite,
}

impl fmt::Display for RecordCut {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.reason {
            CutReason::Truncated => write!(
                f,
                "line {} is incomplete (the console was killed while writing it)",
                self.line
            ),
            CutReason::NonFinite => write!(
                f,
                "line {} holds NaN or an infinity, which JSON cannot carry (written as null)",
                self.line
            ),
        }
    }
}

impl Record {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<Record, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let mut lines = Vec::new();
        for line in BufReader::new(file).lines() {
            lines.push(line.map_err(io)?);
        }
        Record::parse(path, lines.iter().map(String::as_str))
    }

    /// Parses the lines of a record; `path` names it in errors.
    pub fn parse<'a>(
        path: &Path,
        lines: impl IntoIterator<Item = &'a str>,
    ) -> Result<Record, RecordError> {
        let line_error = |line: usize, reason: String| RecordError::Line {
            path: path.to_path_buf(),
            line,
            reason,
        };
        let mut lines = lines.into_iter().enumerate().map(|(i, l)| (i + 1, l));
        let (n, first) = lines
            .next()
            .ok_or_else(|| line_error(1, "empty: no header".to_owned()))?;
        let probe: serde_json::Value = serde_json::from_str(first)
            .map_err(|e| line_error(n, format!("the header is not JSON: {e}")))?;
        let format = probe.get("format").and_then(|f| f.as_str());
        let version = probe.get("version").and_then(serde_json::Value::as_u64);
        if format != Some(FORMAT) || version != Some(u64::from(VERSION)) {
            return Err(RecordError::Version {
                path: path.to_path_buf(),
                found: format!(
                    "its header says format {}, version {}",
                    format.unwrap_or("(none)"),
                    version.map_or_else(|| "(none)".to_owned(), |v| v.to_string())
                ),
            });
        }
        let header: RecordHeader =
            serde_json::from_str(first).map_err(|e| line_error(n, format!("the header: {e}")))?;
        let mut ticks = Vec::new();
        let mut end = None;
        let mut cut = None;
        let mut lines = lines.peekable();
        while let Some((n, line)) = lines.next() {
            if line.trim().is_empty() {
                continue;
            }
            if cut.is_some() {
                return Err(line_error(n, "a line after an unreadable tick".to_owned()));
            }
            if end.is_some() {
                return Err(line_error(n, "a line after the end line".to_owned()));
            }
            if line.starts_with("{\"end\"") {
                let e: EndLine =
                    serde_json::from_str(line).map_err(|e| line_error(n, e.to_string()))?;
                end = Some(e.end);
                continue;
            }
            match serde_json::from_str::<TickRecord>(line) {
                Ok(tick) => ticks.push(tick),
                // What comes after it (the end line, or nothing) is still checked.
                Err(_) if line.contains("\"non_finite\":true") => {
                    cut = Some(RecordCut {
                        line: n,
                        reason: CutReason::NonFinite,
                    });
                    // Later ticks cannot be replayed without this one's state: skip to
                    // the end line.
                    for (m, rest) in lines.by_ref() {
                        if rest.starts_with("{\"end\"") {
                            let e: EndLine = serde_json::from_str(rest)
                                .map_err(|e| line_error(m, e.to_string()))?;
                            end = Some(e.end);
                        }
                    }
                }
                Err(e) if e.is_eof() && lines.peek().is_none_or(|(_, l)| l.trim().is_empty()) => {
                    cut = Some(RecordCut {
                        line: n,
                        reason: CutReason::Truncated,
                    });
                }
                Err(e) => return Err(line_error(n, format!("a tick: {e}"))),
            }
        }
        Ok(Record {
            header,
            ticks,
            end,
            cut,
        })
    }

    /// Writes it back out (the same lines the writer writes).
    pub fn write(&self, path: &Path) -> Result<(), RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut out = BufWriter::new(File::create(path).map_err(io)?);
        let json = |e: serde_json::Error| io(e.into());
        serde_json::to_writer(&mut out, &self.header).map_err(json)?;
        out.write_all(b"\n").map_err(io)?;
        for tick in &self.ticks {
            serde_json::to_writer(&mut out, tick).map_err(json)?;
            out.write_all(b"\n").map_err(io)?;
        }
        if let Some(end) = self.end {
            serde_json::to_writer(&mut out, &EndLine { end }).map_err(json)?;
            out.write_all(b"\n").map_err(io)?;
        }
        out.flush().map_err(io)
    }

    /// Ticks missing: dropped by the loop, or a gap in the indices.
    pub fn missing_ticks(&self) -> u64 {
        let gaps: u64 = self
            .ticks
            .windows(2)
            .map(|w| w[1].tick.saturating_sub(w[0].tick + 1))
            .sum::<u64>()
            + self.ticks.first().map_or(0, |t| t.tick);
        gaps.max(self.end.map_or(0, |e| e.dropped))
    }
}
