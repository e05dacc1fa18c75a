//! The simulator's configuration file (TOML): the robot's error preset and seed, its set-up,
//! the camera rig and the stepping. Every error names the file and the field.
//!
//! ```toml
//! [robot]
//! preset = "realistic"   # ideal | realistic | uncalibrated
//! seed = 1
//! step_s = 0.001
//! ecm_q = [0.0, 0.0, 0.10, 0.0]
//!
//! [robot.errors]         # optional: override single parameters of the preset
//! backlash_jaw_rad = 0.05
//!
//! [cameras]
//! endoscope_px = [1280, 1024]
//! wrist_px = [640, 480]
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use srt_core::assets::{AssetRootError, asset_path};
use srt_core::frames::Bimanual;
use srt_core::toml_file::{self, TomlFile, TomlFileError};
use thiserror::Error;

use crate::cameras::CameraRigConfig;
use crate::error_model::{ErrorModelConfig, ErrorPreset};
use crate::robot::RobotConfig;

/// A configuration file that could not be used.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        reason: String,
    },
    /// Not valid TOML, or a field of the wrong type or name.
    #[error("{file}: {reason}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message: the field, line and column.
        reason: String,
    },
    /// A value out of range.
    #[error("{file}: {field}: {reason}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Dotted path of the field.
        field: String,
        /// What was expected.
        reason: String,
    },
    /// The project's asset directory (holding the default file) was not found.
    #[error(transparent)]
    Assets(#[from] AssetRootError),
}

/// Partial overrides of an error preset: every field optional.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorOverrides {
    /// See [`ErrorModelConfig::suj_offset_std_rad`].
    pub suj_offset_std_rad: Option<f64>,
    /// See [`ErrorModelConfig::suj_offset_std_m`].
    pub suj_offset_std_m: Option<f64>,
    /// See [`ErrorModelConfig::suj_scale_std`].
    pub suj_scale_std: Option<f64>,
    /// See [`ErrorModelConfig::suj_ripple_max_rad`].
    pub suj_ripple_max_rad: Option<f64>,
    /// See [`ErrorModelConfig::suj_ripple_max_m`].
    pub suj_ripple_max_m: Option<f64>,
    /// See [`ErrorModelConfig::suj_noise_std_rad`].
    pub suj_noise_std_rad: Option<f64>,
    /// See [`ErrorModelConfig::suj_noise_std_m`].
    pub suj_noise_std_m: Option<f64>,
    /// See [`ErrorModelConfig::insertion_offset_std_m`].
    pub insertion_offset_std_m: Option<f64>,
    /// See [`ErrorModelConfig::insertion_offset_bias_m`].
    pub insertion_offset_bias_m: Option<f64>,
    /// See [`ErrorModelConfig::yaw_pitch_offset_std_rad`].
    pub yaw_pitch_offset_std_rad: Option<f64>,
    /// See [`ErrorModelConfig::backlash_yaw_pitch_rad`].
    pub backlash_yaw_pitch_rad: Option<f64>,
    /// See [`ErrorModelConfig::backlash_insertion_m`].
    pub backlash_insertion_m: Option<f64>,
    /// See [`ErrorModelConfig::backlash_wrist_rad`].
    pub backlash_wrist_rad: Option<f64>,
    /// See [`ErrorModelConfig::backlash_jaw_rad`].
    pub backlash_jaw_rad: Option<f64>,
}

impl ErrorOverrides {
    fn apply(&self, mut c: ErrorModelConfig) -> ErrorModelConfig {
        let pairs: [(Option<f64>, &mut f64); 14] = [
            (self.suj_offset_std_rad, &mut c.suj_offset_std_rad),
            (self.suj_offset_std_m, &mut c.suj_offset_std_m),
            (self.suj_scale_std, &mut c.suj_scale_std),
            (self.suj_ripple_max_rad, &mut c.suj_ripple_max_rad),
            (self.suj_ripple_max_m, &mut c.suj_ripple_max_m),
            (self.suj_noise_std_rad, &mut c.suj_noise_std_rad),
            (self.suj_noise_std_m, &mut c.suj_noise_std_m),
            (self.insertion_offset_std_m, &mut c.insertion_offset_std_m),
            (self.insertion_offset_bias_m, &mut c.insertion_offset_bias_m),
            (
                self.yaw_pitch_offset_std_rad,
                &mut c.yaw_pitch_offset_std_rad,
            ),
            (self.backlash_yaw_pitch_rad, &mut c.backlash_yaw_pitch_rad),
            (self.backlash_insertion_m, &mut c.backlash_insertion_m),
            (self.backlash_wrist_rad, &mut c.backlash_wrist_rad),
            (self.backlash_jaw_rad, &mut c.backlash_jaw_rad),
        ];
        for (value, slot) in pairs {
            if let Some(v) = value {
                *slot = v;
            }
        }
        c
    }
}

/// The `[robot]` table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSection {
    /// Error preset.
    pub preset: ErrorPreset,
    /// Overrides of single preset parameters.
    pub errors: ErrorOverrides,
    /// Seed of the robot's errors.
    pub seed: u64,
    /// Fixed step, seconds.
    pub step_s: f64,
    /// ECM joints.
    pub ecm_q: [f64; 4],
    /// PSM home joints (reported), per arm.
    pub psm_home_q: Bimanual<[f64; 7]>,
}

impl Default for RobotSection {
    fn default() -> Self {
        let d = RobotConfig::default();
        RobotSection {
            preset: ErrorPreset::Realistic,
            errors: ErrorOverrides::default(),
            seed: d.seed,
            step_s: d.step_s,
            ecm_q: d.ecm_q,
            psm_home_q: d.psm_home_q,
        }
    }
}

impl RobotSection {
    /// The robot configuration this section describes.
    pub fn robot_config(&self) -> RobotConfig {
        RobotConfig {
            errors: self.errors.apply(self.preset.config()),
            seed: self.seed,
            ecm_q: self.ecm_q,
            psm_home_q: self.psm_home_q,
            step_s: self.step_s,
        }
    }
}

/// The whole file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// The robot.
    pub robot: RobotSection,
    /// The cameras.
    pub cameras: CameraRigConfig,
}

/// The project's default simulator configuration file (`config/simulator.toml` under the
/// asset root).
pub fn default_config_path() -> Result<PathBuf, AssetRootError> {
    asset_path("config/simulator.toml")
}

impl From<TomlFileError> for ConfigError {
    fn from(e: TomlFileError) -> Self {
        match e {
            TomlFileError::Io { file, source } => ConfigError::Io {
                file,
                reason: source.to_string(),
            },
            TomlFileError::Parse { file, message } => ConfigError::Parse {
                file,
                reason: message,
            },
        }
    }
}

impl TomlFile for SimConfig {
    type Error = ConfigError;

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        SimConfig::validate(self).map_err(|(field, reason)| ConfigError::Invalid {
            file: path.to_path_buf(),
            field,
            reason,
        })
    }
}

impl SimConfig {
    /// Reads and validates a configuration file.
    pub fn load(path: &Path) -> Result<SimConfig, ConfigError> {
        toml_file::load(path)
    }

    /// Parses and validates `text` (named `path` in errors).
    pub fn parse(path: &Path, text: &str) -> Result<SimConfig, ConfigError> {
        toml_file::parse(path, text)
    }

    /// Checks ranges; on failure returns the dotted field and the reason.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let robot = self.robot.robot_config();
        robot
            .errors
            .validate()
            .map_err(|e| split("robot.errors", &e))?;
        if !(robot.step_s > 0.0 && robot.step_s <= 0.01) {
            return Err((
                "robot.step_s".to_owned(),
                format!("must be in (0, 0.01] s, got {}", robot.step_s),
            ));
        }
        self.cameras.validate().map_err(|e| split("cameras", &e))?;
        Ok(())
    }
}

/// `"name must …"` → (`prefix.name`, `"must …"`).
pub(crate) fn split(prefix: &str, message: &str) -> (String, String) {
    match message.split_once(' ') {
        Some((field, rest)) => (format!("{prefix}.{field}"), rest.to_owned()),
        None => (prefix.to_owned(), message.to_owned()),
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // overrides must come through exactly
mod tests {
    use super::*;

    #[test]
    fn the_project_default_file_loads_and_matches_the_built_in_defaults() {
        let config = SimConfig::load(&default_config_path().unwrap()).unwrap();
        assert_eq!(config, SimConfig::default());
    }

    #[test]
    fn overrides_change_only_what_they_name() {
        let text = "[robot]\npreset = \"uncalibrated\"\n[robot.errors]\nbacklash_jaw_rad = 0.0\n";
        let config = SimConfig::parse(Path::new("sim.toml"), text).unwrap();
        let robot = config.robot.robot_config();
        assert_eq!(robot.errors.backlash_jaw_rad, 0.0);
        assert_eq!(
            robot.errors.insertion_offset_bias_m,
            ErrorPreset::Uncalibrated.config().insertion_offset_bias_m
        );
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let path = Path::new("sim.toml");
        let e = SimConfig::parse(path, "[robot]\nseed = \"one\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("sim.toml: ") && e.contains("seed"), "{e}");
        let e = SimConfig::parse(path, "[robot]\npreset = \"perfect\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("preset") || e.contains("perfect"), "{e}");
        let e = SimConfig::parse(path, "[robot]\nsede = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sede"), "{e}");
        let e = SimConfig::parse(path, "[robot.errors]\nbacklash_wrist_rad = -1.0\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("sim.toml: robot.errors.backlash_wrist_rad: must be"),
            "{e}"
        );
        let e = SimConfig::parse(path, "[cameras]\nwrist_px = [0, 480]\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("sim.toml: cameras.wrist_px: must be"), "{e}");
        let e = SimConfig::parse(path, "[robot]\nstep_s = 0.5\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("sim.toml: robot.step_s: must be in"), "{e}");
        let e = SimConfig::load(Path::new("/nonexistent/sim.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/nonexistent/sim.toml: cannot read"), "{e}");
    }
}
