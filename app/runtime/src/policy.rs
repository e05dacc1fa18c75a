//! Policies behind one trait. Inference (`srt-inference`) loads one and asks it for chunks;
//! what it is does not matter there: a trained bundle on ONNX Runtime ([`BundlePolicy`],
//! here), or a backend's own expert (the simulator's scripted expert, which the binary wires
//! in through [`crate::factory::ExpertSource`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use srt_core::camera::{CameraFrame, CameraId};
use srt_core::execution::TimingError;
use srt_core::execution::{ExecutionMode, PolicyId, TimedChunk};
use srt_core::frames::BimanualTarget;
use srt_core::safety::PolicyInfo;
use srt_core::time::{Clock, Timestamp};
use srt_policy::preprocess::Preprocessor;
use srt_policy::runtime::RuntimeOptions;
use srt_policy::{BundleError, InferenceError, PolicyBundle};

use crate::bus::AnchorHistory;
use crate::cameras::Feeds;
use crate::factory::TaskReport;
use crate::messages::QueryRequest;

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

/// What a policy reads to answer one query.
pub struct QueryInput<'a> {
    /// The control loop's request.
    pub request: &'a QueryRequest,
    /// The cameras' newest frames.
    pub feeds: &'a Feeds,
    /// Each arm's measured poses, for decoding against the pose at capture time.
    pub history: &'a AnchorHistory,
    /// The control clock.
    pub clock: &'a dyn Clock,
    /// A query whose frames were captured further apart than this waits, seconds.
    pub max_frame_skew_s: f64,
    /// This chunk's sequence number.
    pub sequence: u64,
}

/// What an expert says about its chunk, beside it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExpertNotes {
    /// Its phase (`reach`, `grasp`…).
    pub phase: String,
    /// The task's detector at the end of the rollout the chunk came from: what executing it
    /// is predicted to achieve.
    pub predicted: TaskReport,
}

/// Why a policy could not be loaded or could not answer a query.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The bundle would not load: its manifest, its graph, its engine or its parity check
    /// on load.
    #[error(transparent)]
    Bundle(#[from] BundleError),
    /// The bundle reads a camera the console does not have.
    #[error("{}: camera feature `{feature}` is not one of the console's four feeds", dir.display())]
    UnknownCamera {
        /// The bundle.
        dir: PathBuf,
        /// The manifest's feature name.
        feature: String,
    },
    /// A bundle file could not be read to compute its identity.
    #[error("{}: cannot read the bundle: {source}", path.display())]
    Read {
        /// The file or directory.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The network ran but its chunk is unusable (non-finite, the wrong size), or decoding
    /// it failed.
    #[error(transparent)]
    Inference(#[from] InferenceError),
    /// The backend has no expert to load.
    #[error(
        "this backend has no expert policy (the scripted expert needs the built-in simulator: it reads the true scene)"
    )]
    NoExpert,
    /// The backend's expert failed (to build, or to plan a chunk).
    #[error("the expert: {0}")]
    Expert(Box<dyn std::error::Error + Send + Sync>),
    /// Its chunks could not be executed within the gate's chunk age limit.
    #[error("`{name}` cannot be armed: {reason}")]
    NotExecutable {
        /// The policy.
        name: String,
        /// The timing check's verdict.
        reason: TimingError,
    },
    /// The loader thread could not be started.
    #[error("cannot start the policy loader: {0}")]
    Thread(std::io::Error),
    /// The loader panicked (a bug, or a library that aborts): nothing was loaded.
    #[error("the policy loader crashed: {0}")]
    LoaderPanicked(String),
}

/// A query's outcome.
#[derive(Debug)]
pub enum Outcome {
    /// A chunk, and an expert's notes about it.
    Chunk(TimedChunk, Option<ExpertNotes>),
    /// Not the policy's fault (frames or a snapshot missing): try again later.
    Waiting(String),
    /// The policy failed: the gate faults with this.
    Failed(PolicyError),
}

/// A loaded policy.
pub trait Policy: Send {
    /// What it is; its `info.id` is what its chunks carry.
    fn description(&self) -> &PolicyDescription;
    /// One chunk for `input`.
    fn query(&mut self, input: &QueryInput<'_>) -> Outcome;
}

/// A trained bundle on ONNX Runtime: the newest frame of each camera it reads is
/// preprocessed, the network run, and each arm's chunk decoded against that arm's own pose
/// measured nearest the frames' capture.
pub struct BundlePolicy {
    description: PolicyDescription,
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

impl BundlePolicy {
    /// Loads the bundle in `dir` on `runtime`; `ddim_steps` > 0 overrides a diffusion
    /// bundle's own; `seed` seeds its noise.
    pub fn load(
        dir: &Path,
        runtime: &RuntimeOptions,
        ddim_steps: u32,
        seed: u64,
    ) -> Result<BundlePolicy, PolicyError> {
        let mut bundle = PolicyBundle::load(dir, runtime)?;
        if ddim_steps > 0 {
            bundle.set_ddim_steps(ddim_steps);
        }
        let m = bundle.manifest().clone();
        let mut cameras = Vec::new();
        for input in &m.cameras {
            cameras.push(input.camera().ok_or_else(|| PolicyError::UnknownCamera {
                dir: dir.to_path_buf(),
                feature: input.feature.clone(),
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
        // The engine and its reason, and the check on load: the policy card shows both.
        let parity = bundle.parity().map_or_else(
            || "not checked: the bundle stores no parity outputs (parity/parity.json)".to_owned(),
            srt_policy::parity::ParityReport::describe,
        );
        let mut provenance = vec![
            ("engine".to_owned(), bundle.engine().describe()),
            ("parity".to_owned(), parity),
        ];
        for (label, value) in [
            ("dataset", p.dataset.clone()),
            ("commit", p.commit.clone()),
            ("date", p.date.clone()),
            ("steps", p.training_steps.to_string()),
            ("notes", p.notes.clone()),
            ("derived from", p.derived_from.clone()),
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
        Ok(BundlePolicy {
            description,
            // The policy's threads are idle while a query is prepared.
            preprocessor: Preprocessor::with_threads(&m.cameras, runtime.intra_threads),
            bundle,
            cameras,
            images,
            noise,
            normalized: Vec::new(),
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            targets: Vec::new(),
        })
    }
}

impl Policy for BundlePolicy {
    fn description(&self) -> &PolicyDescription {
        &self.description
    }

    fn query(&mut self, input: &QueryInput<'_>) -> Outcome {
        let frames: Vec<Option<CameraFrame>> =
            self.cameras.iter().map(|c| input.feeds.frame(*c)).collect();
        if let Some(i) = frames.iter().position(Option::is_none) {
            return Outcome::Waiting(format!("no frame yet from {}", self.cameras[i].label()));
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
        if frames_span_s > input.max_frame_skew_s {
            return Outcome::Waiting(format!(
                "the newest frames were captured {:.0} ms apart (limit {:.0} ms)",
                frames_span_s * 1e3,
                input.max_frame_skew_s * 1e3
            ));
        }
        // Each arm against its OWN state measured nearest the capture time.
        let Some(anchor) = input.history.nearest_both(observed_at) else {
            return Outcome::Waiting("no robot state yet".to_owned());
        };
        let refs: Vec<Option<&CameraFrame>> = frames.iter().map(Some).collect();
        if let Err(e) = self.preprocessor.fill(&refs, &mut self.images) {
            return Outcome::Waiting(e.to_string());
        }
        for n in &mut self.noise {
            *n = StandardNormal.sample(&mut self.rng);
        }
        if let Err(e) =
            self.bundle
                .infer_normalized_into(&self.images, &self.noise, &mut self.normalized)
        {
            return Outcome::Failed(e.into());
        }
        let poses = anchor.map(|_, a| a.camera_from_tool);
        if let Err(e) = self
            .bundle
            .decode(&self.normalized, &poses, &mut self.targets)
        {
            return Outcome::Failed(e.into());
        }
        Outcome::Chunk(
            TimedChunk {
                targets: Arc::from(self.targets.as_slice()),
                observed_at,
                anchor_measured_at: anchor.map(|_, a| a.measured_at),
                frames_span_s,
                policy: self.description.info.id,
                inferred_at: input.clock.now(),
                step_s: 1.0 / self.bundle.manifest().action.fps,
                sequence: input.sequence,
            },
            None,
        )
    }
}

/// A bundle's identity: the hash of every file under its directory, subdirectories
/// included (a graph may live in `sub/`, with external data beside it), each with its path
/// relative to the bundle, in path order, so a retrained or edited bundle is another policy.
pub fn bundle_id(dir: &Path) -> Result<PolicyId, PolicyError> {
    let cannot = |p: &Path, source: std::io::Error| PolicyError::Read {
        path: p.to_path_buf(),
        source,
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

/// Bundle directories under the configured places: every subdirectory with a
/// `manifest.toml`, sorted by path.
pub fn find_bundles(dirs: &[PathBuf]) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for dir in dirs {
        if dir.join(srt_policy::manifest::MANIFEST_FILE).is_file() {
            found.push(dir.clone());
            continue;
        }
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.join(srt_policy::manifest::MANIFEST_FILE).is_file() {
                found.push(path);
            }
        }
    }
    found.sort();
    found.dedup();
    found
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
