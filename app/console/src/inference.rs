//! The inference thread `srt-inference`: loads the chosen policy, answers the control
//! loop's query requests with decoded chunks, and keeps what the GUI shows about it (its
//! summary, live latency, the newest chunks for the overlays).
//!
//! Two kinds of policy run here:
//! - the simulator's scripted expert ([`srt_sim::scripted_policy`]), which rolls out on a
//!   snapshot of the simulator and may take a while (the knot expert rehearses for seconds):
//!   this thread may wait, the control loop never does;
//! - a trained bundle ([`srt_policy::PolicyBundle`], ONNX Runtime): the newest frame of each
//!   camera it reads is preprocessed here, and its chunk is decoded against the pose measured
//!   when those frames were captured.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use srt_core::camera::{CameraFrame, CameraId};
use srt_core::execution::{ExecutionMode, PolicyId, TimedChunk, check_timing};
use srt_core::frames::{Bimanual, BimanualTarget};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::PolicyInfo;
use srt_core::time::{Clock, Timestamp};
use srt_policy::PolicyBundle;
use srt_policy::preprocess::Preprocessor;
use srt_policy::runtime::RuntimeOptions;
use srt_sim::backend::SnapshotHandle;
use srt_sim::scripted_policy::{ScriptedPolicy, ScriptedPolicyConfig};
use srt_sim::tasks::{Task, TaskSpec};

use crate::bus::{Latest, StoppableThread, lock, quantile};
use crate::cameras::Feeds;
use crate::control::{ControlHandles, QueryPurpose, QueryRequest};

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

/// What the GUI shows about a loaded policy.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyDescription {
    /// What the gate is told when it is armed.
    pub info: PolicyInfo,
    /// `scripted expert`, `act` or `diffusion`.
    pub kind: String,
    /// The task it is for.
    pub task: String,
    /// Whether its representation is fixed (a trained bundle's is).
    pub representation_fixed: bool,
    /// Targets per chunk.
    pub chunk_len: usize,
    /// Chunk steps per second.
    pub fps: f64,
    /// Where it came from, as label/value pairs.
    pub provenance: Vec<(String, String)>,
    /// How its chunks are executed.
    pub execution: ExecutionMode,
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
    /// The loaded policy.
    pub loaded: Option<PolicyDescription>,
    /// What is being loaded.
    pub loading: Option<String>,
    /// Why the last load failed: such a policy cannot be armed.
    pub rejected: Option<String>,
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
    pub task_report: Option<srt_sim::tasks::SuccessReport>,
}

/// What the thread is told.
#[derive(Debug)]
enum Command {
    Load(PolicySource),
    Unload,
}

/// The thread's handles.
pub struct InferenceThread {
    /// First, so that dropping stops the thread before its command channel closes.
    thread: StoppableThread,
    commands: SyncSender<Command>,
    status: Arc<Mutex<InferenceStatus>>,
}

/// What inference reads.
pub struct InferenceContext {
    /// The control loop's handles (queries in, chunks out, state history).
    pub control: ControlHandles,
    /// The cameras' newest frames.
    pub feeds: Arc<Feeds>,
    /// The simulator's snapshots, when the backend is the simulator.
    pub snapshots: Option<SnapshotHandle>,
    /// The scene's task.
    pub task: Task,
    /// Seed of the scripted expert's demonstration.
    pub seed: u64,
    /// Steps of a scripted chunk executed before the next.
    pub scripted_execute_steps: usize,
    /// How sessions are made.
    pub runtime: RuntimeOptions,
    /// DDIM steps (0: the bundle's own).
    pub ddim_steps: u32,
    /// The control clock.
    pub clock: Arc<dyn Clock>,
    /// A query whose frames were captured further apart than this is refused, seconds
    /// (the gate's `max_frame_skew_s`).
    pub max_frame_skew_s: f64,
    /// The gate's chunk age limit, seconds: a policy whose chunks cannot be executed
    /// within it is refused at load, with the reason.
    pub max_chunk_age_s: f64,
}

enum Runner {
    Scripted(Box<ScriptedPolicy>),
    Bundle(Box<BundleRunner>),
}

struct BundleRunner {
    bundle: PolicyBundle,
    preprocessor: Preprocessor,
    cameras: Vec<CameraId>,
    images: Vec<f32>,
    noise: Vec<f32>,
    /// The normalised chunk of the latest query (reused).
    normalized: Vec<f32>,
    rng: rand_chacha::ChaCha8Rng,
    targets: Vec<BimanualTarget>,
}

/// A query's outcome.
enum Outcome {
    Chunk(TimedChunk, Option<(String, srt_sim::tasks::SuccessReport)>),
    /// Not the policy's fault (frames or snapshot missing): try again later.
    Waiting(String),
    /// The policy failed: the gate faults with this.
    Failed(String),
}

impl InferenceThread {
    /// Starts `srt-inference`.
    pub fn spawn(context: InferenceContext) -> std::io::Result<InferenceThread> {
        let (commands, rx) = mpsc::sync_channel(16);
        let status = Arc::new(Mutex::new(InferenceStatus::default()));
        let thread_status = Arc::clone(&status);
        let thread = StoppableThread::spawn("srt-inference", move |stop| {
            run(&context, &rx, &thread_status, stop);
        })?;
        Ok(InferenceThread {
            thread,
            commands,
            status,
        })
    }

    /// Loads a policy (replacing the current one); the result shows in the status.
    pub fn load(&self, source: PolicySource) {
        lock(&self.status).loading = Some(match &source {
            PolicySource::Scripted { representation } => {
                format!("scripted expert ({representation})")
            }
            PolicySource::Bundle { dir } => dir.display().to_string(),
        });
        let _ = self.commands.try_send(Command::Load(source));
    }

    /// Unloads the policy.
    pub fn unload(&self) {
        let _ = self.commands.try_send(Command::Unload);
    }

    /// A copy of the status.
    pub fn status(&self) -> InferenceStatus {
        lock(&self.status).clone()
    }

    /// Stops the thread (after its current query) and waits for it.
    pub fn stop(&mut self) {
        self.thread.stop();
    }
}

fn run(
    context: &InferenceContext,
    commands: &Receiver<Command>,
    status: &Mutex<InferenceStatus>,
    stop: &AtomicBool,
) {
    let mut runner: Option<(Runner, PolicyId)> = None;
    let mut sequence = 0_u64;
    let mut durations_ms: VecDeque<f64> = VecDeque::new();
    let queries: &Latest<QueryRequest> = &context.control.queries;
    while !stop.load(Ordering::Relaxed) {
        match commands.try_recv() {
            Ok(Command::Load(source)) => {
                runner = None;
                let loaded = load(context, &source)
                    .and_then(|(r, d)| check_executable(context, &d).map(|()| (r, d)));
                let mut s = lock(status);
                s.loading = None;
                s.latest = None;
                s.ghosts.clear();
                s.phase = None;
                durations_ms.clear();
                s.latency = Latency::default();
                match loaded {
                    Ok((r, description)) => {
                        runner = Some((r, description.info.id));
                        s.loaded = Some(description);
                        s.rejected = None;
                    }
                    Err(reason) => {
                        s.loaded = None;
                        s.rejected = Some(reason);
                    }
                }
                continue;
            }
            Ok(Command::Unload) => {
                runner = None;
                let mut s = lock(status);
                s.loaded = None;
                s.latest = None;
                s.ghosts.clear();
                continue;
            }
            Err(TryRecvError::Empty | TryRecvError::Disconnected) => {}
        }
        let Some(request) = queries.take() else {
            std::thread::sleep(Duration::from_millis(2));
            continue;
        };
        let Some((r, id)) = runner.as_mut() else {
            continue;
        };
        let started = context.clock.now();
        let outcome = query(context, r, *id, &request, sequence);
        let finished = context.clock.now();
        match outcome {
            Outcome::Chunk(chunk, phase) => {
                sequence += 1;
                let ms = finished.seconds_since(started) * 1e3;
                if durations_ms.len() >= 200 {
                    durations_ms.pop_front();
                }
                durations_ms.push_back(ms);
                let display = DisplayChunk {
                    targets: Arc::clone(&chunk.targets),
                    observed_at: chunk.observed_at,
                    purpose: request.purpose,
                };
                context.control.chunks.put(chunk);
                let mut s = lock(status);
                s.latency = Latency {
                    median_ms: quantile(durations_ms.iter().copied(), 0.5),
                    p95_ms: quantile(durations_ms.iter().copied(), 0.95),
                    last_ms: ms,
                    queries: s.latency.queries + 1,
                };
                if let Some(old) = s.latest.replace(display) {
                    s.ghosts.push_front(old);
                    s.ghosts.truncate(6);
                }
                s.waiting_for = None;
                if let Some((phase, report)) = phase {
                    s.phase = Some(phase);
                    s.task_report = Some(report);
                }
            }
            Outcome::Waiting(why) => {
                lock(status).waiting_for = Some(why);
                std::thread::sleep(Duration::from_millis(5));
            }
            Outcome::Failed(why) => {
                // Its own queue: a good chunk after it can never replace it.
                context.control.failures.push(why.clone());
                lock(status).waiting_for = Some(why);
            }
        }
    }
}

fn load(
    context: &InferenceContext,
    source: &PolicySource,
) -> Result<(Runner, PolicyDescription), String> {
    match source {
        PolicySource::Scripted { representation } => {
            if context.snapshots.is_none() {
                return Err(
                    "the scripted expert needs the built-in simulator (it reads the true scene)"
                        .to_owned(),
                );
            }
            let spec = TaskSpec::default_for(context.task).map_err(|e| e.to_string())?;
            let config = ScriptedPolicyConfig::default();
            let policy = ScriptedPolicy::new(&spec, context.seed, *representation, config)
                .map_err(|e| e.to_string())?;
            let id = PolicyId::of(&[
                b"scripted expert",
                context.task.id().as_bytes(),
                &context.seed.to_le_bytes(),
                representation.to_string().as_bytes(),
            ]);
            let description = PolicyDescription {
                info: PolicyInfo {
                    name: format!("scripted {} expert", context.task.id()),
                    id,
                    representation: *representation,
                    cameras: CameraId::ALL.to_vec(),
                },
                kind: "scripted expert".to_owned(),
                task: context.task.id().to_owned(),
                representation_fixed: false,
                chunk_len: policy.chunk_len(),
                fps: 1.0 / policy.step_s(),
                provenance: vec![
                    ("source".to_owned(), "srt-sim scripted expert".to_owned()),
                    ("seed".to_owned(), context.seed.to_string()),
                    (
                        "sees".to_owned(),
                        "the TRUE scene; decodes against the measured pose".to_owned(),
                    ),
                ],
                // Ensembling smooths the hand-over between chunks decoded against different
                // anchors (backlash moves the reported pose against the true one).
                execution: if context.scripted_execute_steps > 0 {
                    ExecutionMode::RecedingHorizon {
                        execute_steps: context.scripted_execute_steps,
                    }
                } else {
                    ExecutionMode::default()
                },
            };
            Ok((Runner::Scripted(Box::new(policy)), description))
        }
        PolicySource::Bundle { dir } => {
            let mut bundle =
                PolicyBundle::load(dir, &context.runtime).map_err(|e| e.to_string())?;
            if context.ddim_steps > 0 {
                bundle.set_ddim_steps(context.ddim_steps);
            }
            let m = bundle.manifest().clone();
            let mut cameras = Vec::new();
            for input in &m.cameras {
                cameras.push(input.camera().ok_or_else(|| {
                    format!(
                        "{}: camera feature `{}` is not one of the console's four feeds",
                        dir.display(),
                        input.feature
                    )
                })?);
            }
            let execution = match (
                m.execution.temporal_ensemble_k,
                m.execution.receding_horizon,
            ) {
                (_, Some(n)) => ExecutionMode::RecedingHorizon { execute_steps: n },
                (Some(k), None) => ExecutionMode::TemporalEnsembling { k },
                (None, None) => ExecutionMode::default(),
            };
            let p = &m.provenance;
            let mut provenance = vec![("provider".to_owned(), format!("{:?}", bundle.provider()))];
            for (label, value) in [
                ("dataset", p.dataset.clone()),
                ("commit", p.commit.clone()),
                ("date", p.date.clone()),
                ("steps", p.training_steps.to_string()),
                ("notes", p.notes.clone()),
            ] {
                if !value.is_empty() && value != "0" {
                    provenance.push((label.to_owned(), value));
                }
            }
            let id = bundle_id(dir)?;
            provenance.push(("id".to_owned(), id.to_string()));
            let description = PolicyDescription {
                info: PolicyInfo {
                    name: m.name.clone(),
                    id,
                    representation: m.action.representation,
                    cameras: cameras.clone(),
                },
                kind: m.kind.id().to_owned(),
                task: m.task.clone(),
                representation_fixed: true,
                chunk_len: m.action.chunk_size,
                fps: m.action.fps,
                provenance,
                execution,
            };
            let images = vec![0.0; bundle.image_len()];
            let noise = vec![0.0; m.action.chunk_size * srt_core::representation::ACTION_DIM];
            Ok((
                Runner::Bundle(Box::new(BundleRunner {
                    // The policy's threads are idle while a query is prepared.
                    preprocessor: Preprocessor::with_threads(
                        &m.cameras,
                        context.runtime.intra_threads,
                    ),
                    bundle,
                    cameras,
                    images,
                    noise,
                    normalized: Vec::new(),
                    rng: rand_chacha::ChaCha8Rng::seed_from_u64(context.seed),
                    targets: Vec::new(),
                })),
                description,
            ))
        }
    }
}

/// A bundle's identity: the hash of every file under its directory, subdirectories
/// included (a graph may live in `sub/`, with external data beside it), each with its path
/// relative to the bundle, in path order, so a retrained or edited bundle is another policy.
fn bundle_id(dir: &std::path::Path) -> Result<PolicyId, String> {
    let cannot = |p: &std::path::Path, e: std::io::Error| {
        format!("{}: cannot read the bundle: {e}", p.display())
    };
    let mut files: Vec<PathBuf> = Vec::new();
    let mut pending = vec![dir.to_path_buf()];
    while let Some(d) = pending.pop() {
        for entry in std::fs::read_dir(&d).map_err(|e| cannot(&d, e))? {
            let path = entry.map_err(|e| cannot(&d, e))?.path();
            if path.is_dir() {
                pending.push(path);
            } else if path.is_file() {
                files.push(path);
            }
        }
    }
    files.sort();
    let mut parts: Vec<Vec<u8>> = Vec::with_capacity(files.len() * 2);
    for file in &files {
        let relative = file.strip_prefix(dir).unwrap_or(file);
        parts.push(relative.to_string_lossy().into_owned().into_bytes());
        parts.push(std::fs::read(file).map_err(|e| cannot(file, e))?);
    }
    let refs: Vec<&[u8]> = parts.iter().map(Vec::as_slice).collect();
    Ok(PolicyId::of(&refs))
}

/// Refuses a policy whose chunks the gate could not execute within its chunk age limit.
fn check_executable(context: &InferenceContext, d: &PolicyDescription) -> Result<(), String> {
    // A typical query on this console: the scripted expert's rollout or a tiny bundle.
    let expected_latency_s = 0.05;
    check_timing(
        d.execution,
        1.0 / d.fps,
        d.chunk_len,
        context.max_chunk_age_s,
        expected_latency_s,
    )
    .map(|_| ())
    .map_err(|e| format!("`{}` cannot be armed: {e}", d.info.name))
}

fn query(
    context: &InferenceContext,
    runner: &mut Runner,
    id: PolicyId,
    request: &QueryRequest,
    sequence: u64,
) -> Outcome {
    match runner {
        Runner::Scripted(policy) => {
            let Some(snapshots) = &context.snapshots else {
                return Outcome::Failed("no simulator to take a snapshot of".to_owned());
            };
            if request.restart && request.running_time_s <= 0.0 {
                policy.reset();
            }
            snapshots.request();
            let mut snapshot = None;
            for _ in 0..200 {
                if let Some(s) = snapshots.take() {
                    snapshot = Some(s);
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            let Some((sim, measured_at)) = snapshot else {
                return Outcome::Waiting("the simulator sent no snapshot within 200 ms".to_owned());
            };
            match policy.query(&sim, request.running_time_s) {
                Ok(chunk) => Outcome::Chunk(
                    TimedChunk {
                        targets: chunk.targets.into(),
                        observed_at: measured_at,
                        anchor_measured_at: Bimanual::new(measured_at, measured_at),
                        // One snapshot of the simulator: no frames to be apart.
                        frames_span_s: 0.0,
                        policy: id,
                        inferred_at: context.clock.now(),
                        step_s: policy.step_s(),
                        sequence,
                    },
                    Some((chunk.phase.to_owned(), chunk.success)),
                ),
                Err(e) => Outcome::Failed(e.to_string()),
            }
        }
        Runner::Bundle(b) => {
            let frames: Vec<Option<CameraFrame>> =
                b.cameras.iter().map(|c| context.feeds.frame(*c)).collect();
            if let Some(i) = frames.iter().position(Option::is_none) {
                return Outcome::Waiting(format!("no frame yet from {}", b.cameras[i].label()));
            }
            let frames: Vec<CameraFrame> = frames.into_iter().flatten().collect();
            let observed_at = frames
                .iter()
                .map(|f| f.captured_at)
                .min()
                .unwrap_or(Timestamp::ZERO);
            let newest = frames
                .iter()
                .map(|f| f.captured_at)
                .max()
                .unwrap_or(Timestamp::ZERO);
            let frames_span_s = newest.seconds_since(observed_at);
            if frames_span_s > context.max_frame_skew_s {
                return Outcome::Waiting(format!(
                    "the newest frames were captured {:.0} ms apart (limit {:.0} ms)",
                    frames_span_s * 1e3,
                    context.max_frame_skew_s * 1e3
                ));
            }
            // Each arm against its OWN state measured nearest the capture time.
            let Some(anchor) = context.control.history.nearest_both(observed_at) else {
                return Outcome::Waiting("no robot state yet".to_owned());
            };
            let refs: Vec<Option<&CameraFrame>> = frames.iter().map(Some).collect();
            if let Err(e) = b.preprocessor.fill(&refs, &mut b.images) {
                return Outcome::Waiting(e.to_string());
            }
            for n in &mut b.noise {
                *n = StandardNormal.sample(&mut b.rng);
            }
            if let Err(e) = b
                .bundle
                .infer_normalized_into(&b.images, &b.noise, &mut b.normalized)
            {
                return Outcome::Failed(e.to_string());
            }
            let poses = anchor.map(|_, a| a.camera_from_tool);
            if let Err(e) = b.bundle.decode(&b.normalized, &poses, &mut b.targets) {
                return Outcome::Failed(e.to_string());
            }
            Outcome::Chunk(
                TimedChunk {
                    targets: b.targets.clone().into(),
                    observed_at,
                    anchor_measured_at: anchor.map(|_, a| a.measured_at),
                    frames_span_s,
                    policy: id,
                    inferred_at: context.clock.now(),
                    step_s: 1.0 / b.bundle.manifest().action.fps,
                    sequence,
                },
                None,
            )
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_bundle_s_id_changes_with_any_file_in_it_subdirectories_included() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        std::fs::write(dir.join("manifest.toml"), "name = 'x'").unwrap();
        std::fs::create_dir(dir.join("sub")).unwrap();
        std::fs::write(dir.join("sub").join("act.onnx"), [1u8, 2, 3]).unwrap();
        let a = bundle_id(dir).unwrap();
        assert_eq!(bundle_id(dir).unwrap(), a, "stable");
        std::fs::write(dir.join("sub").join("act.onnx"), [1u8, 2, 4]).unwrap();
        let b = bundle_id(dir).unwrap();
        assert_ne!(
            a, b,
            "a retrained graph in a subdirectory is another policy"
        );
        std::fs::rename(
            dir.join("sub").join("act.onnx"),
            dir.join("sub").join("dp.onnx"),
        )
        .unwrap();
        assert_ne!(
            bundle_id(dir).unwrap(),
            b,
            "a renamed file is another bundle"
        );
    }
}
