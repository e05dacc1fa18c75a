//! The bundle manifest (`manifest.toml`), format version 1.
//!
//! Everything the console needs to feed a network and to turn its output into robot targets
//! is here; nothing is guessed from file names or hard-coded per task.
//!
//! ```toml
//! format_version = 1
//! name = "act_knot_tying"
//! kind = "act"                      # or "diffusion"
//! task = "knot_tying"
//!
//! [provenance]                      # free text, shown to the user
//! dataset = "local/knot_tying_sim"
//! commit = "d602cf6"
//! date = "2026-12-15"
//! training_steps = 0
//! notes = "random weights (tiny reference)"
//!
//! [action]
//! representation = "hybrid_relative"
//! arms = ["psm1", "psm2"]           # order in the action vector
//! layout = "xyz_rot6d_jaw"          # per arm: position 3, 6D rotation (two columns), jaw
//! chunk_size = 100
//! fps = 30.0                        # one action step is 1/fps s
//!
//! [[cameras]]                       # in the order the network takes them
//! feature = "observation.images.endoscope.left"
//! width = 224
//! height = 224
//! resize = "stretch"                # or "center_crop": crop to the aspect, then scale
//! mean = [0.485, 0.456, 0.406]      # pixel normalisation of RGB in [0, 1]
//! std = [0.229, 0.224, 0.225]
//!
//! [stats]                           # on encoded actions, 20 entries each
//! mean = [...]
//! std = [...]
//! normalized = [...]                # which entries are z-scored
//!
//! [graphs.act]                      # ACT: one graph
//! file = "act.onnx"
//! inputs = [{ name = "images", shape = [1, 4, 3, 224, 224], dtype = "float32" }]
//! outputs = [{ name = "actions", shape = [1, 100, 20], dtype = "float32" }]
//!
//! [execution]
//! temporal_ensemble_k = 0.01        # or receding_horizon = 8
//!
//! [runtime]                         # optional: the engine a bundle was made for
//! provider = "openvino_bf16"        # cpu, cuda, tensor_rt, openvino_fp32, openvino_bf16
//!
//! [parity]                          # optional: the check on load (these are the defaults)
//! max_position_mm = 0.5             # decoded targets vs the stored outputs, worst target
//! max_rotation_deg = 0.5
//! max_jaw_deg = 0.5
//! ```
//!
//! `[provenance] derived_from` names the fp32 reference a derived bundle (an int8 one) was
//! made from. A bundle's `parity/` directory (`parity.json` and little-endian f32 files, as
//! `policies/tools/export.py` writes them) holds PyTorch's fp32 outputs for the fixed
//! parity input ([`crate::parity::parity_input`]); on load the bundle runs that input on the
//! engine it will use and is refused beyond `[parity]` (see [`crate::parity`]). A bundle
//! with no `parity/` loads unchecked, and says so, only where nothing is in doubt: an fp32
//! bundle (no `derived_from`, no `[runtime]` provider) on the CPU provider; anything else
//! without parity data is refused.
//!
//! A Diffusion Policy bundle has `[graphs.encoder]` (images → `global_cond` `[1, D]`),
//! `[graphs.noise_predictor]` (`sample` `[1, chunk, 20]`, `timestep` `[1]` int64,
//! `global_cond` `[1, D]` → `noise` `[1, chunk, 20]`) and a `[scheduler]` table.

use std::collections::BTreeSet;
use std::path::Path;

use serde::{Deserialize, Serialize};
use srt_core::camera::CameraId;
use srt_core::normalization::ActionStats;
use srt_core::representation::{ACTION_DIM, ActionRepresentation};
use srt_core::toml_file::{self, TomlFile};

use crate::error::BundleError;

/// The manifest format this console reads.
pub const FORMAT_VERSION: u32 = 1;

/// The manifest's file name inside a bundle.
pub const MANIFEST_FILE: &str = "manifest.toml";

/// The only per-arm action layout (see `shared/spec/action-representations.md`).
pub const LAYOUT_XYZ_ROT6D_JAW: &str = "xyz_rot6d_jaw";

/// Largest chunk a bundle may declare.
pub const MAX_CHUNK: usize = 1000;

/// Largest camera input side, pixels.
pub const MAX_INPUT_SIDE_PX: u32 = 4096;

/// The policy family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyKind {
    /// Action Chunking with Transformers: one graph, images in, normalised chunk out.
    Act,
    /// Diffusion Policy: an observation encoder and a noise predictor, denoised by DDIM in
    /// the console.
    Diffusion,
}

impl PolicyKind {
    /// Stable name, as in manifests.
    pub const fn id(self) -> &'static str {
        match self {
            PolicyKind::Act => "act",
            PolicyKind::Diffusion => "diffusion",
        }
    }
}

/// Free-text provenance, shown to the user.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// The dataset it was trained on.
    #[serde(default)]
    pub dataset: String,
    /// The code's commit.
    #[serde(default)]
    pub commit: String,
    /// When it was trained or exported.
    #[serde(default)]
    pub date: String,
    /// Optimiser steps.
    #[serde(default)]
    pub training_steps: u64,
    /// Anything else.
    #[serde(default)]
    pub notes: String,
    /// The fp32 reference bundle this one was derived from (by name; `quantize.py` writes
    /// it), which a refusal for deviating names as the one to use instead.
    #[serde(default)]
    pub derived_from: String,
}

/// What the actions mean.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// The representation the chunk is encoded in; fixed by training.
    pub representation: ActionRepresentation,
    /// The arms, in their order in the action vector.
    pub arms: Vec<String>,
    /// The per-arm layout; only [`LAYOUT_XYZ_ROT6D_JAW`].
    pub layout: String,
    /// Steps per chunk.
    pub chunk_size: usize,
    /// Action steps per second.
    pub fps: f64,
}

/// How a native camera frame becomes the network's input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResizeRule {
    /// Scale to the input size, ignoring the aspect ratio.
    Stretch,
    /// Crop the centre to the input's aspect ratio, then scale.
    CenterCrop,
}

/// One camera input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraInput {
    /// The dataset feature name (`observation.images.endoscope.left`, …).
    pub feature: String,
    /// Input width, pixels.
    pub width: u32,
    /// Input height, pixels.
    pub height: u32,
    /// How the native frame is brought to the input size.
    pub resize: ResizeRule,
    /// Per-channel mean of RGB in `[0, 1]`, subtracted.
    pub mean: [f32; 3],
    /// Per-channel standard deviation, divided by.
    pub std: [f32; 3],
}

impl CameraInput {
    /// The camera this input reads (valid after [`Manifest::validate`]).
    pub fn camera(&self) -> Option<CameraId> {
        CameraId::from_feature_name(&self.feature)
    }
}

/// Action normalisation statistics as the manifest writes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatsSpec {
    /// Per-entry mean of encoded actions.
    pub mean: Vec<f64>,
    /// Per-entry standard deviation.
    pub std: Vec<f64>,
    /// Which entries are z-scored.
    pub normalized: Vec<bool>,
}

/// Element types of graph inputs and outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DType {
    /// 32-bit float.
    Float32,
    /// 64-bit signed integer.
    Int64,
}

impl DType {
    /// Stable name, as in manifests.
    pub const fn id(self) -> &'static str {
        match self {
            DType::Float32 => "float32",
            DType::Int64 => "int64",
        }
    }
}

/// One graph input or output.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TensorSpec {
    /// Its name in the graph.
    pub name: String,
    /// Its shape (all dimensions fixed).
    pub shape: Vec<i64>,
    /// Its element type.
    pub dtype: DType,
}

/// One ONNX graph and the inputs and outputs the manifest promises.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphSpec {
    /// The file, relative to the bundle directory.
    pub file: String,
    /// Inputs, by name.
    pub inputs: Vec<TensorSpec>,
    /// Outputs, by name.
    pub outputs: Vec<TensorSpec>,
}

impl GraphSpec {
    /// The input called `name`.
    pub fn input(&self, name: &str) -> Option<&TensorSpec> {
        self.inputs.iter().find(|t| t.name == name)
    }

    /// The output called `name`.
    pub fn output(&self, name: &str) -> Option<&TensorSpec> {
        self.outputs.iter().find(|t| t.name == name)
    }
}

/// The graphs of a bundle.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Graphs {
    /// ACT's one graph.
    #[serde(default)]
    pub act: Option<GraphSpec>,
    /// Diffusion Policy's observation encoder.
    #[serde(default)]
    pub encoder: Option<GraphSpec>,
    /// Diffusion Policy's noise predictor.
    #[serde(default)]
    pub noise_predictor: Option<GraphSpec>,
}

/// The noise schedule's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BetaSchedule {
    /// Betas linear from `beta_start` to `beta_end`.
    Linear,
    /// The cosine schedule of Nichol and Dhariwal (diffusers' `squaredcos_cap_v2`).
    SquaredcosCapV2,
}

/// What the noise predictor predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The noise (ε).
    Epsilon,
    /// The clean sample.
    Sample,
}

/// Diffusion Policy's DDIM scheduler.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SchedulerSpec {
    /// Diffusion steps in training.
    pub train_steps: u32,
    /// DDIM steps at inference (the paper: 100; fewer is allowed).
    pub inference_steps: u32,
    /// The beta schedule.
    pub beta_schedule: BetaSchedule,
    /// First beta (linear schedule).
    #[serde(default = "default_beta_start")]
    pub beta_start: f64,
    /// Last beta (linear schedule).
    #[serde(default = "default_beta_end")]
    pub beta_end: f64,
    /// What the network predicts.
    pub prediction: Prediction,
    /// Whether the predicted clean sample is clipped to `[-clip_range, clip_range]`.
    #[serde(default = "default_true")]
    pub clip_sample: bool,
    /// The clip range.
    #[serde(default = "default_one")]
    pub clip_range: f64,
    /// Whether the final step's `ᾱ` is 1 (diffusers' `set_alpha_to_one`).
    #[serde(default = "default_true")]
    pub set_alpha_to_one: bool,
}

fn default_beta_start() -> f64 {
    1e-4
}
fn default_beta_end() -> f64 {
    0.02
}
fn default_true() -> bool {
    true
}
fn default_one() -> f64 {
    1.0
}

/// How chunks are executed by default.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExecutionDefaults {
    /// Temporal ensembling with weights `exp(-k i)`.
    #[serde(default)]
    pub temporal_ensemble_k: Option<f64>,
    /// Receding horizon: execute this many steps of each chunk, then query again.
    #[serde(default)]
    pub receding_horizon: Option<usize>,
}

/// What the bundle was made to run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuntimeSpec {
    /// The execution provider it is meant for (a quantized bundle names the engine it was
    /// made for); the console's choice otherwise.
    #[serde(default)]
    pub provider: Option<crate::runtime::Provider>,
}

/// Default [`ParitySpec::max_position_mm`]: the project's accuracy goal for its fastest
/// path against fp32 (README, the policy bench).
pub const DEFAULT_PARITY_POSITION_MM: f64 = 0.5;

/// Default [`ParitySpec::max_rotation_deg`], as [`DEFAULT_PARITY_POSITION_MM`].
pub const DEFAULT_PARITY_ROTATION_DEG: f64 = 0.5;

/// Default [`ParitySpec::max_jaw_deg`], as [`DEFAULT_PARITY_ROTATION_DEG`].
pub const DEFAULT_PARITY_JAW_DEG: f64 = 0.5;

fn default_parity_jaw_deg() -> f64 {
    DEFAULT_PARITY_JAW_DEG
}

fn default_parity_position_mm() -> f64 {
    DEFAULT_PARITY_POSITION_MM
}

fn default_parity_rotation_deg() -> f64 {
    DEFAULT_PARITY_ROTATION_DEG
}

/// How close the engine a bundle runs on must come, on load, to the outputs the bundle
/// stores for its parity input (`parity/`, PyTorch's fp32 outputs): both decoded against
/// the identity pose for each arm, the largest difference of any target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParitySpec {
    /// Largest position difference, mm ([`DEFAULT_PARITY_POSITION_MM`] if absent).
    #[serde(default = "default_parity_position_mm")]
    pub max_position_mm: f64,
    /// Largest rotation difference, degrees ([`DEFAULT_PARITY_ROTATION_DEG`] if absent).
    #[serde(default = "default_parity_rotation_deg")]
    pub max_rotation_deg: f64,
    /// Largest jaw angle difference, degrees ([`DEFAULT_PARITY_JAW_DEG`] if absent).
    #[serde(default = "default_parity_jaw_deg")]
    pub max_jaw_deg: f64,
}

impl Default for ParitySpec {
    fn default() -> Self {
        ParitySpec {
            max_position_mm: DEFAULT_PARITY_POSITION_MM,
            max_rotation_deg: DEFAULT_PARITY_ROTATION_DEG,
            max_jaw_deg: DEFAULT_PARITY_JAW_DEG,
        }
    }
}

/// A bundle's manifest, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The manifest format; [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The policy's name.
    pub name: String,
    /// ACT or Diffusion Policy.
    pub kind: PolicyKind,
    /// The task it was trained for (`tissue_lift`, `needle_handover`, `knot_tying`).
    pub task: String,
    /// Where it came from.
    #[serde(default)]
    pub provenance: Provenance,
    /// What its actions mean.
    pub action: ActionSpec,
    /// Its camera inputs, in order.
    pub cameras: Vec<CameraInput>,
    /// Whether it takes the robot's state as an input (the paper's policies do not).
    #[serde(default)]
    pub proprioception: bool,
    /// Action normalisation statistics.
    pub stats: StatsSpec,
    /// Its graphs.
    pub graphs: Graphs,
    /// Diffusion Policy's scheduler.
    #[serde(default)]
    pub scheduler: Option<SchedulerSpec>,
    /// How its chunks are executed by default.
    #[serde(default)]
    pub execution: ExecutionDefaults,
    /// What it was made to run on.
    #[serde(default)]
    pub runtime: RuntimeSpec,
    /// The tolerance of its check on load.
    #[serde(default)]
    pub parity: ParitySpec,
}

/// A shape as written in manifests, `[1, 4, 3, 224, 224]`; a dynamic (negative) dimension
/// of a graph shows as `?`.
pub(crate) fn shape_text(shape: &[i64]) -> String {
    let dims: Vec<String> = shape
        .iter()
        .map(|d| {
            if *d < 0 {
                "?".to_owned()
            } else {
                d.to_string()
            }
        })
        .collect();
    format!("[{}]", dims.join(", "))
}

impl TomlFile for Manifest {
    type Error = BundleError;

    fn validate(&self, path: &Path) -> Result<(), BundleError> {
        Manifest::validate(self, path)
    }
}

impl Manifest {
    /// Parses `text` (read from `path`, which only labels errors) and validates it.
    pub fn parse(text: &str, path: &Path) -> Result<Manifest, BundleError> {
        toml_file::parse(path, text)
    }

    /// Reads and validates `dir/manifest.toml`.
    pub fn load(dir: &Path) -> Result<Manifest, BundleError> {
        toml_file::load(&dir.join(MANIFEST_FILE))
    }

    /// The statistics, typed (valid after [`Manifest::validate`]).
    pub fn action_stats(&self) -> Option<ActionStats> {
        Some(ActionStats {
            mean: self.stats.mean.as_slice().try_into().ok()?,
            std: self.stats.std.as_slice().try_into().ok()?,
            normalized: self.stats.normalized.as_slice().try_into().ok()?,
        })
    }

    /// Checks everything the manifest can say about itself; `path` labels errors. The graphs
    /// are checked against it when they are loaded.
    pub fn validate(&self, path: &Path) -> Result<(), BundleError> {
        let err = |field: &str, expected: &str, found: &dyn std::fmt::Display| {
            BundleError::field(path, field, expected, found)
        };
        if self.format_version != FORMAT_VERSION {
            return Err(err(
                "format_version",
                &format!("{FORMAT_VERSION} (the format this console reads)"),
                &self.format_version,
            ));
        }
        if self.name.trim().is_empty() {
            return Err(err("name", "a non-empty name", &"\"\""));
        }
        if self.task.trim().is_empty() {
            return Err(err("task", "the task it was trained for", &"\"\""));
        }
        self.validate_action(path)?;
        self.validate_cameras(path)?;
        if self.proprioception {
            return Err(err(
                "proprioception",
                "false (the console feeds policies images only, as in the paper)",
                &true,
            ));
        }
        self.validate_stats(path)?;
        self.validate_graphs(path)?;
        self.validate_execution(path)?;
        self.validate_parity(path)
    }

    fn validate_parity(&self, path: &Path) -> Result<(), BundleError> {
        for (field, v) in [
            ("parity.max_position_mm", self.parity.max_position_mm),
            ("parity.max_rotation_deg", self.parity.max_rotation_deg),
            ("parity.max_jaw_deg", self.parity.max_jaw_deg),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(BundleError::field(path, field, "a finite number > 0", v));
            }
        }
        Ok(())
    }

    fn validate_action(&self, path: &Path) -> Result<(), BundleError> {
        let a = &self.action;
        if a.arms != ["psm1", "psm2"] {
            return Err(BundleError::field(
                path,
                "action.arms",
                "[\"psm1\", \"psm2\"] (the 20-number layout: PSM1 then PSM2)",
                format!("{:?}", a.arms),
            ));
        }
        if a.layout != LAYOUT_XYZ_ROT6D_JAW {
            return Err(BundleError::field(
                path,
                "action.layout",
                format!("\"{LAYOUT_XYZ_ROT6D_JAW}\""),
                format!("{:?}", a.layout),
            ));
        }
        if a.chunk_size == 0 || a.chunk_size > MAX_CHUNK {
            return Err(BundleError::field(
                path,
                "action.chunk_size",
                format!("1 to {MAX_CHUNK}"),
                a.chunk_size,
            ));
        }
        if !(a.fps > 0.0 && a.fps <= 1000.0) {
            return Err(BundleError::field(
                path,
                "action.fps",
                "a rate in (0, 1000] steps per second",
                a.fps,
            ));
        }
        Ok(())
    }

    fn validate_cameras(&self, path: &Path) -> Result<(), BundleError> {
        if self.cameras.is_empty() || self.cameras.len() > CameraId::ALL.len() {
            return Err(BundleError::field(
                path,
                "cameras",
                "1 to 4 camera inputs",
                self.cameras.len(),
            ));
        }
        let mut seen = BTreeSet::new();
        for (i, c) in self.cameras.iter().enumerate() {
            let field = |name: &str| format!("cameras[{i}].{name}");
            if c.camera().is_none() {
                let known: Vec<&str> = CameraId::ALL.iter().map(|c| c.feature_name()).collect();
                return Err(BundleError::field(
                    path,
                    field("feature"),
                    format!("one of {}", known.join(", ")),
                    format!("{:?}", c.feature),
                ));
            }
            if !seen.insert(c.feature.as_str()) {
                return Err(BundleError::field(
                    path,
                    field("feature"),
                    "each camera once",
                    format!("{:?} a second time", c.feature),
                ));
            }
            for (name, side) in [("width", c.width), ("height", c.height)] {
                if !(8..=MAX_INPUT_SIDE_PX).contains(&side) {
                    return Err(BundleError::field(
                        path,
                        field(name),
                        format!("8 to {MAX_INPUT_SIDE_PX} pixels"),
                        side,
                    ));
                }
            }
            if let Some(v) = c.mean.iter().find(|v| !v.is_finite()) {
                return Err(BundleError::field(path, field("mean"), "finite numbers", v));
            }
            if let Some(v) = c.std.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(BundleError::field(
                    path,
                    field("std"),
                    "positive finite numbers",
                    v,
                ));
            }
        }
        Ok(())
    }

    fn validate_stats(&self, path: &Path) -> Result<(), BundleError> {
        let s = &self.stats;
        for (name, len) in [
            ("stats.mean", s.mean.len()),
            ("stats.std", s.std.len()),
            ("stats.normalized", s.normalized.len()),
        ] {
            if len != ACTION_DIM {
                return Err(BundleError::field(
                    path,
                    name,
                    format!("{ACTION_DIM} entries (10 per arm)"),
                    format!("{len} entries"),
                ));
            }
        }
        for (name, values) in [("stats.mean", &s.mean), ("stats.std", &s.std)] {
            if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(BundleError::field(
                    path,
                    format!("{name}[{i}]"),
                    "a finite number",
                    v,
                ));
            }
        }
        if let Some(i) = (0..ACTION_DIM).find(|&i| s.normalized[i] && s.std[i] <= 0.0) {
            return Err(BundleError::field(
                path,
                format!("stats.std[{i}]"),
                "a positive number (the entry is normalised)",
                s.std[i],
            ));
        }
        Ok(())
    }

    fn validate_graphs(&self, path: &Path) -> Result<(), BundleError> {
        let g = &self.graphs;
        let chunk = self.action.chunk_size as i64;
        let n = self.cameras.len() as i64;
        let (h, w) = (
            i64::from(self.cameras[0].height),
            i64::from(self.cameras[0].width),
        );
        if self
            .cameras
            .iter()
            .any(|c| i64::from(c.height) != h || i64::from(c.width) != w)
        {
            return Err(BundleError::field(
                path,
                "cameras",
                "one input size for every camera (the images are stacked into one tensor)",
                "different sizes",
            ));
        }
        let images = [1, n, 3, h, w];
        let chunk_shape = [1, chunk, ACTION_DIM as i64];
        match self.kind {
            PolicyKind::Act => {
                let Some(act) = &g.act else {
                    return Err(BundleError::field(
                        path,
                        "graphs.act",
                        "a graph table (kind = \"act\")",
                        "none",
                    ));
                };
                for (name, present) in [
                    ("graphs.encoder", g.encoder.is_some()),
                    ("graphs.noise_predictor", g.noise_predictor.is_some()),
                    ("scheduler", self.scheduler.is_some()),
                ] {
                    if present {
                        return Err(BundleError::field(
                            path,
                            name,
                            "nothing (it belongs to kind = \"diffusion\")",
                            "a table",
                        ));
                    }
                }
                check_io(
                    path,
                    "graphs.act",
                    act,
                    &[("images", &images, DType::Float32)],
                    &[("actions", &chunk_shape, DType::Float32)],
                )?;
            }
            PolicyKind::Diffusion => {
                if g.act.is_some() {
                    return Err(BundleError::field(
                        path,
                        "graphs.act",
                        "nothing (it belongs to kind = \"act\")",
                        "a table",
                    ));
                }
                let (Some(encoder), Some(noise)) = (&g.encoder, &g.noise_predictor) else {
                    return Err(BundleError::field(
                        path,
                        if g.encoder.is_none() {
                            "graphs.encoder"
                        } else {
                            "graphs.noise_predictor"
                        },
                        "a graph table (kind = \"diffusion\")",
                        "none",
                    ));
                };
                let cond = encoder
                    .output("global_cond")
                    .map(|t| t.shape.clone())
                    .unwrap_or_default();
                if cond.len() != 2 || cond[0] != 1 || cond[1] < 1 {
                    return Err(BundleError::field(
                        path,
                        "graphs.encoder.outputs",
                        "an output `global_cond` of shape [1, D]",
                        if cond.is_empty() {
                            "none".to_owned()
                        } else {
                            shape_text(&cond)
                        },
                    ));
                }
                check_io(
                    path,
                    "graphs.encoder",
                    encoder,
                    &[("images", &images, DType::Float32)],
                    &[("global_cond", &cond, DType::Float32)],
                )?;
                check_io(
                    path,
                    "graphs.noise_predictor",
                    noise,
                    &[
                        ("sample", &chunk_shape, DType::Float32),
                        ("timestep", &[1], DType::Int64),
                        ("global_cond", &cond, DType::Float32),
                    ],
                    &[("noise", &chunk_shape, DType::Float32)],
                )?;
                let Some(s) = &self.scheduler else {
                    return Err(BundleError::field(
                        path,
                        "scheduler",
                        "a [scheduler] table (kind = \"diffusion\")",
                        "none",
                    ));
                };
                self.validate_scheduler(path, s)?;
            }
        }
        Ok(())
    }

    fn validate_scheduler(&self, path: &Path, s: &SchedulerSpec) -> Result<(), BundleError> {
        if s.train_steps == 0 || s.train_steps > 10_000 {
            return Err(BundleError::field(
                path,
                "scheduler.train_steps",
                "1 to 10000",
                s.train_steps,
            ));
        }
        if s.inference_steps == 0 || s.inference_steps > s.train_steps {
            return Err(BundleError::field(
                path,
                "scheduler.inference_steps",
                format!("1 to train_steps ({})", s.train_steps),
                s.inference_steps,
            ));
        }
        if !(s.beta_start > 0.0 && s.beta_start < s.beta_end && s.beta_end < 1.0) {
            return Err(BundleError::field(
                path,
                "scheduler.beta_start",
                "0 < beta_start < beta_end < 1",
                format!("beta_start {}, beta_end {}", s.beta_start, s.beta_end),
            ));
        }
        if !(s.clip_range > 0.0 && s.clip_range.is_finite()) {
            return Err(BundleError::field(
                path,
                "scheduler.clip_range",
                "a positive finite number",
                s.clip_range,
            ));
        }
        Ok(())
    }

    fn validate_execution(&self, path: &Path) -> Result<(), BundleError> {
        let e = &self.execution;
        match (e.temporal_ensemble_k, e.receding_horizon) {
            (Some(_), Some(_)) => Err(BundleError::field(
                path,
                "execution",
                "one of temporal_ensemble_k and receding_horizon",
                "both",
            )),
            (Some(k), None) if !(k >= 0.0 && k.is_finite()) => Err(BundleError::field(
                path,
                "execution.temporal_ensemble_k",
                "a finite number ≥ 0",
                k,
            )),
            (None, Some(h)) if h == 0 || h > self.action.chunk_size => Err(BundleError::field(
                path,
                "execution.receding_horizon",
                format!("1 to chunk_size ({})", self.action.chunk_size),
                h,
            )),
            (None, None) => Err(BundleError::field(
                path,
                "execution",
                "temporal_ensemble_k or receding_horizon",
                "neither",
            )),
            _ => Ok(()),
        }
    }
}

/// Checks that a graph table promises exactly the inputs and outputs the kind needs.
fn check_io(
    path: &Path,
    table: &str,
    graph: &GraphSpec,
    inputs: &[(&str, &[i64], DType)],
    outputs: &[(&str, &[i64], DType)],
) -> Result<(), BundleError> {
    if graph.file.trim().is_empty()
        || graph.file.contains("..")
        || Path::new(&graph.file).is_absolute()
    {
        return Err(BundleError::field(
            path,
            format!("{table}.file"),
            "a file name inside the bundle",
            format!("{:?}", graph.file),
        ));
    }
    for (side, declared, wanted) in [
        ("inputs", &graph.inputs, inputs),
        ("outputs", &graph.outputs, outputs),
    ] {
        let names: Vec<&str> = wanted.iter().map(|w| w.0).collect();
        let found: Vec<&str> = declared.iter().map(|t| t.name.as_str()).collect();
        let mut a = names.clone();
        let mut b = found.clone();
        a.sort_unstable();
        b.sort_unstable();
        if a != b {
            return Err(BundleError::field(
                path,
                format!("{table}.{side}"),
                format!("exactly {}", names.join(", ")),
                if found.is_empty() {
                    "none".to_owned()
                } else {
                    found.join(", ")
                },
            ));
        }
        for (name, shape, dtype) in wanted {
            let Some(t) = declared.iter().find(|t| t.name == *name) else {
                continue;
            };
            if t.shape.as_slice() != *shape {
                return Err(BundleError::field(
                    path,
                    format!("{table}.{side}.{name}.shape"),
                    shape_text(shape),
                    shape_text(&t.shape),
                ));
            }
            if t.dtype != *dtype {
                return Err(BundleError::field(
                    path,
                    format!("{table}.{side}.{name}.dtype"),
                    dtype.id(),
                    t.dtype.id(),
                ));
            }
        }
    }
    Ok(())
}
