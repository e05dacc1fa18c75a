//! The console's settings: a TOML file (`assets/config/console.toml` by default) with a
//! default for every field, then command-line flags on top. Errors name the file and field.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use srt_core::assets::{AssetRootError, asset_path};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{DeadmanSource, SafetyConfig};
use srt_core::toml_file::{self, TomlFile, TomlFileError};

use crate::factory::{BackendKind, TaskId};
use thiserror::Error;

/// A configuration file that could not be used.
#[derive(Debug, Error)]
pub enum ConsoleConfigError {
    /// It could not be read.
    #[error("cannot read the console config {file}: {reason}")]
    Io {
        /// The file.
        file: PathBuf,
        /// Why.
        reason: String,
    },
    /// It is not valid TOML for this schema.
    #[error("console config {file}: {reason}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// What the parser said (it names the field).
        reason: String,
    },
    /// A value out of range.
    #[error("console config {file}: `{field}` {reason}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The dotted field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The project's asset directory (holding the default file) was not found.
    #[error(transparent)]
    Assets(#[from] AssetRootError),
}

impl From<TomlFileError> for ConsoleConfigError {
    fn from(e: TomlFileError) -> Self {
        match e {
            TomlFileError::Io { file, source } => ConsoleConfigError::Io {
                file,
                reason: source.to_string(),
            },
            TomlFileError::Parse { file, message } => ConsoleConfigError::Parse {
                file,
                reason: message,
            },
        }
    }
}

/// `[console]`: what runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsoleSection {
    /// Which backend the robot comes from: `sim` (the built-in simulator), `dvrk` (the real
    /// robot over ROS 2) or `replay` (a recorded session log).
    pub backend: BackendKind,
    /// The task (scene, default policy, recording labels); which exist is the backend's to
    /// say.
    pub task: TaskId,
    /// Seed of the scene's randomized start.
    pub seed: u64,
    /// The representation a scripted policy runs in.
    pub representation: ActionRepresentation,
    /// Where session logs go (relative to the working directory); empty: no file.
    pub log_dir: PathBuf,
    /// The simulator's own configuration file; empty: the project's default.
    pub simulator_config: PathBuf,
    /// Record the control loop (`<log_dir>/control-<unix time>.jsonl`, next to the session
    /// log): its inputs and commands, for replay.
    pub record: bool,
}

impl Default for ConsoleSection {
    fn default() -> Self {
        ConsoleSection {
            backend: BackendKind::Sim,
            task: TaskId::from("needle_handover"),
            seed: 1,
            representation: ActionRepresentation::HybridRelative,
            log_dir: PathBuf::from("sessions"),
            simulator_config: PathBuf::new(),
            record: true,
        }
    }
}

/// `[control]`: the control loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSection {
    /// Control rate, hertz.
    pub rate_hz: f64,
    /// Blend from the measured pose into a chunk after each (re)start, seconds.
    pub resume_ramp_s: f64,
    /// Preview queries while Armed or Holding, seconds between them (0: none).
    pub preview_period_s: f64,
    /// Run the control loop at real-time (FIFO) priority where the OS allows it.
    pub realtime: bool,
    /// Steps of each scripted chunk executed before the next takes over (receding horizon);
    /// 0: temporal ensembling over every chunk.
    pub scripted_execute_steps: usize,
}

impl Default for ControlSection {
    fn default() -> Self {
        ControlSection {
            rate_hz: 100.0,
            resume_ramp_s: 0.3,
            preview_period_s: 0.25,
            realtime: true,
            scripted_execute_steps: 0,
        }
    }
}

/// `[deadman]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeadmanSection {
    /// The sources that count; every one must be held.
    pub sources: Vec<DeadmanSource>,
    /// The gamepad button that is the deadman (gilrs' name, e.g. `RightTrigger2`).
    pub gamepad_button: String,
}

impl Default for DeadmanSection {
    fn default() -> Self {
        DeadmanSection {
            sources: vec![DeadmanSource::Keyboard],
            gamepad_button: "RightTrigger2".to_owned(),
        }
    }
}

/// `[policies]`: where bundles are and how they run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoliciesSection {
    /// Directories searched for bundles (each subdirectory with a `manifest.toml`).
    pub dirs: Vec<PathBuf>,
    /// ONNX Runtime's library, if not found on its own.
    pub onnxruntime: Option<PathBuf>,
    /// Execution provider id (`cpu`, `cuda`, `tensor_rt`, `openvino_fp32`, `openvino_bf16`).
    pub provider: String,
    /// Honour a bundle's own `[runtime] provider` where the library has it (false: every
    /// bundle runs on `provider`).
    pub bundle_provider: bool,
    /// Threads per inference session.
    pub threads: usize,
    /// Diffusion Policy's DDIM steps per query (0: the bundle's own).
    pub ddim_steps: u32,
}

impl Default for PoliciesSection {
    fn default() -> Self {
        PoliciesSection {
            dirs: vec![PathBuf::from("policies/bundles")],
            onnxruntime: None,
            provider: "cpu".to_owned(),
            bundle_provider: true,
            threads: 2,
            ddim_steps: 0,
        }
    }
}

/// `[cameras]`: how the simulator's cameras render in the console.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CamerasSection {
    /// Frame rate, frames per second.
    pub fps: f64,
    /// Scale of every camera's resolution (1: the simulator config's, the paper's); software
    /// rendering on a small machine wants 0.5.
    pub scale: f64,
}

impl Default for CamerasSection {
    fn default() -> Self {
        CamerasSection {
            fps: 30.0,
            scale: 0.5,
        }
    }
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsoleConfig {
    /// What runs.
    pub console: ConsoleSection,
    /// The control loop.
    pub control: ControlSection,
    /// The deadman.
    pub deadman: DeadmanSection,
    /// The safety limits (any subset of the table; missing fields take their defaults).
    pub safety: Option<SafetyConfig>,
    /// Policies.
    pub policies: PoliciesSection,
    /// Cameras.
    pub cameras: CamerasSection,
    /// What `backend = "replay"` plays.
    pub replay: crate::replay::ReplaySection,
}

/// The project's default console configuration file (`config/console.toml` under the asset
/// root).
pub fn default_config_path() -> Result<PathBuf, AssetRootError> {
    asset_path("config/console.toml")
}

impl TomlFile for ConsoleConfig {
    type Error = ConsoleConfigError;

    fn validate(&self, path: &Path) -> Result<(), ConsoleConfigError> {
        ConsoleConfig::validate(self, path)
    }
}

impl ConsoleConfig {
    /// Reads and checks a file.
    pub fn load(path: &Path) -> Result<ConsoleConfig, ConsoleConfigError> {
        toml_file::load(path)
    }

    /// Parses and checks `text` (named `path` in errors).
    pub fn parse(path: &Path, text: &str) -> Result<ConsoleConfig, ConsoleConfigError> {
        toml_file::parse(path, text)
    }

    /// Checks ranges.
    pub fn validate(&self, path: &Path) -> Result<(), ConsoleConfigError> {
        let invalid = |field: &str, reason: String| ConsoleConfigError::Invalid {
            file: path.to_path_buf(),
            field: field.to_owned(),
            reason,
        };
        let c = &self.control;
        if !(c.rate_hz >= 10.0 && c.rate_hz <= 1000.0) {
            return Err(invalid(
                "control.rate_hz",
                format!("must be in [10, 1000] Hz, got {}", c.rate_hz),
            ));
        }
        if !(c.resume_ramp_s >= 0.0 && c.resume_ramp_s <= 5.0) {
            return Err(invalid(
                "control.resume_ramp_s",
                format!("must be in [0, 5] s, got {}", c.resume_ramp_s),
            ));
        }
        if !(c.preview_period_s >= 0.0 && c.preview_period_s.is_finite()) {
            return Err(invalid(
                "control.preview_period_s",
                format!("must be 0 or more seconds, got {}", c.preview_period_s),
            ));
        }
        if c.scripted_execute_steps > 50 {
            return Err(invalid(
                "control.scripted_execute_steps",
                format!(
                    "must be at most the chunk's 50 steps, got {}",
                    c.scripted_execute_steps
                ),
            ));
        }
        if self.deadman.sources.is_empty() {
            return Err(invalid(
                "deadman.sources",
                "must name at least one source (keyboard, on_screen, gamepad, foot_pedal, operator_present)"
                    .to_owned(),
            ));
        }
        if srt_policy::runtime::Provider::from_id(&self.policies.provider).is_none() {
            return Err(invalid(
                "policies.provider",
                format!(
                    "is {:?}; expected cpu, cuda, tensor_rt, openvino_fp32 or openvino_bf16",
                    self.policies.provider
                ),
            ));
        }
        if !(1..=64).contains(&self.policies.threads) {
            return Err(invalid(
                "policies.threads",
                format!("must be in [1, 64], got {}", self.policies.threads),
            ));
        }
        let cams = &self.cameras;
        if !(cams.fps > 0.0 && cams.fps <= 120.0) {
            return Err(invalid(
                "cameras.fps",
                format!("must be in (0, 120], got {}", cams.fps),
            ));
        }
        if !(cams.scale >= 0.1 && cams.scale <= 1.0) {
            return Err(invalid(
                "cameras.scale",
                format!("must be in [0.1, 1], got {}", cams.scale),
            ));
        }
        let safety = self.safety_config();
        safety
            .validate()
            .map_err(|e| invalid("safety", e.to_string()))?;
        // The core checks that the limits make sense together; an operator's console also
        // refuses limits that would defeat the rules they stand for.
        let bounds: [(&str, f64, f64, &str); 12] = [
            (
                "safety.deadman_timeout_s",
                safety.deadman_timeout_s,
                0.5,
                "s: a frozen input must stop motion within half a second",
            ),
            (
                "safety.teleop_timeout_s",
                safety.teleop_timeout_s,
                0.5,
                "s: a released clutch must stop teleoperation within half a second",
            ),
            (
                "safety.max_step_translation_m",
                safety.max_step_translation_m,
                0.005,
                "m: one command may not move the tool more than 5 mm",
            ),
            (
                "safety.max_step_rotation_rad",
                safety.max_step_rotation_rad,
                0.1,
                "rad per command",
            ),
            (
                "safety.max_step_jaw_rad",
                safety.max_step_jaw_rad,
                0.2,
                "rad per command",
            ),
            (
                "safety.max_speed_translation_m_per_s",
                safety.max_speed_translation_m_per_s,
                0.5,
                "m/s",
            ),
            (
                "safety.max_deviation_translation_m",
                safety.max_deviation_translation_m,
                0.03,
                "m",
            ),
            ("safety.max_frame_age_s", safety.max_frame_age_s, 1.0, "s"),
            ("safety.max_chunk_age_s", safety.max_chunk_age_s, 2.0, "s"),
            ("safety.max_state_age_s", safety.max_state_age_s, 0.5, "s"),
            (
                "safety.hold_settle_s",
                safety.hold_settle_s,
                2.0,
                "s: a hold not proven within 2 s is no hold",
            ),
            ("safety.hold_drift_m", safety.hold_drift_m, 0.01, "m"),
        ];
        for (field, value, max, unit) in bounds {
            if value > max {
                return Err(invalid(field, format!("is {value}; at most {max} {unit}")));
            }
        }
        Ok(())
    }

    /// The safety limits in force: the file's table (or the defaults), with the control
    /// period and the deadman sources from their own sections.
    pub fn safety_config(&self) -> SafetyConfig {
        let mut safety = self.safety.clone().unwrap_or_default();
        safety.control_period_s = 1.0 / self.control.rate_hz;
        safety.deadman_sources = self.deadman.sources.clone();
        safety
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_project_default_file_parses_and_matches_the_built_in_defaults() {
        let path = default_config_path().unwrap();
        let config = ConsoleConfig::load(&path).unwrap();
        assert_eq!(config, ConsoleConfig::default());
    }

    #[test]
    fn mistakes_name_the_file_and_field() {
        let path = Path::new("console.toml");
        let e = ConsoleConfig::parse(path, "[control]\nrate_hz = 5\n").unwrap_err();
        assert!(e.to_string().contains("control.rate_hz"), "{e}");
        let e = ConsoleConfig::parse(path, "[console]\nbackend = \"juggling\"\n").unwrap_err();
        assert!(e.to_string().contains("juggling"), "{e}");
        let e = ConsoleConfig::parse(path, "[deadman]\nsources = []\n").unwrap_err();
        assert!(e.to_string().contains("deadman.sources"), "{e}");
        // Limits that would defeat their rule: a 30 s heartbeat, a 5 cm command.
        let e = ConsoleConfig::parse(path, "[safety]\ndeadman_timeout_s = 30.0\n").unwrap_err();
        assert!(e.to_string().contains("safety.deadman_timeout_s"), "{e}");
        let e =
            ConsoleConfig::parse(path, "[safety]\nmax_step_translation_m = 0.05\n").unwrap_err();
        assert!(
            e.to_string().contains("safety.max_step_translation_m"),
            "{e}"
        );
        let e = ConsoleConfig::parse(path, "[policies]\nprovider = \"tpu\"\n").unwrap_err();
        assert!(e.to_string().contains("policies.provider"), "{e}");
        let e = ConsoleConfig::parse(path, "[cameras]\nframerate = 30\n").unwrap_err();
        assert!(e.to_string().contains("framerate"), "{e}");
        assert!(e.to_string().contains("console.toml"), "{e}");
    }
}
