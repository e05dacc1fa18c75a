//! The safety gate's limits. Every limit is explicit, named with its unit, and validated.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A source of "the surgeon is holding the deadman".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeadmanSource {
    /// A held key (the space bar by default).
    Keyboard,
    /// A press-and-hold control on screen.
    OnScreen,
    /// A gamepad button.
    Gamepad,
    /// A foot pedal (USB or the dVRK's own pedal topic).
    FootPedal,
    /// The dVRK console's operator-present sensor.
    OperatorPresent,
}

impl DeadmanSource {
    /// Every source.
    pub const ALL: [DeadmanSource; 5] = [
        DeadmanSource::Keyboard,
        DeadmanSource::OnScreen,
        DeadmanSource::Gamepad,
        DeadmanSource::FootPedal,
        DeadmanSource::OperatorPresent,
    ];

    /// A human-readable name.
    pub const fn label(self) -> &'static str {
        match self {
            DeadmanSource::Keyboard => "keyboard",
            DeadmanSource::OnScreen => "on-screen button",
            DeadmanSource::Gamepad => "gamepad",
            DeadmanSource::FootPedal => "foot pedal",
            DeadmanSource::OperatorPresent => "operator present",
        }
    }
}

/// Where targets may go, in the camera frame (metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Workspace {
    /// An axis-aligned box.
    Box {
        /// Minimum corner, metres.
        min_m: [f64; 3],
        /// Maximum corner, metres.
        max_m: [f64; 3],
    },
    /// A ball.
    Sphere {
        /// Centre, metres.
        center_m: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
    },
}

impl Workspace {
    /// Whether a point (camera frame, metres) lies inside. Non-finite points are outside.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        match self {
            Workspace::Box { min_m, max_m } => (0..3).all(|i| p[i] >= min_m[i] && p[i] <= max_m[i]),
            Workspace::Sphere { center_m, radius_m } => {
                let c = Point3::new(center_m[0], center_m[1], center_m[2]);
                (p - c).norm() <= *radius_m
            }
        }
    }
}

/// Every limit the gate enforces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Nominal control period, seconds (the per-step limits are per period).
    pub control_period_s: f64,
    /// A deadman "held" sample counts only this long.
    pub deadman_timeout_s: f64,
    /// Which sources count as the deadman. Every one of them must be freshly held: any
    /// configured source released means released (`shared/spec/safety.md`).
    pub deadman_sources: Vec<DeadmanSource>,
    /// Largest translation between consecutive commands, metres per control period.
    pub max_step_translation_m: f64,
    /// Largest rotation between consecutive commands, radians per control period.
    pub max_step_rotation_rad: f64,
    /// Largest jaw change between consecutive commands, radians per control period.
    pub max_step_jaw_rad: f64,
    /// A target farther than this from the measured tool position is a fault, metres.
    pub max_deviation_translation_m: f64,
    /// A target rotated more than this from the measured tool is a fault, radians.
    pub max_deviation_rotation_rad: f64,
    /// Where targets may go.
    pub workspace: Workspace,
    /// Allowed jaw range, radians `[min, max]`; targets outside are clipped.
    pub jaw_range_rad: [f64; 2],
    /// Every camera the policy uses must have a frame newer than this, seconds.
    pub max_frame_age_s: f64,
    /// The anchor pose must be measured within this of the frames' capture, seconds.
    pub max_anchor_skew_s: f64,
    /// No chunk whose observation is older than this is executed, seconds.
    pub max_chunk_age_s: f64,
    /// Robot state updates must be newer than this, seconds.
    pub max_state_age_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            control_period_s: 0.01,
            deadman_timeout_s: 0.1,
            deadman_sources: vec![DeadmanSource::Keyboard],
            // 1 mm per 10 ms = 0.1 m/s; 0.02 rad per 10 ms ≈ 115 °/s; jaw 0.05 rad per tick.
            max_step_translation_m: 0.001,
            max_step_rotation_rad: 0.02,
            max_step_jaw_rad: 0.05,
            max_deviation_translation_m: 0.01,
            max_deviation_rotation_rad: 0.35,
            workspace: Workspace::Box {
                min_m: [-0.10, -0.08, 0.02],
                max_m: [0.10, 0.08, 0.25],
            },
            jaw_range_rad: [-0.698, 1.396],
            max_frame_age_s: 0.2,
            max_anchor_skew_s: 0.02,
            max_chunk_age_s: 0.5,
            max_state_age_s: 0.1,
        }
    }
}

/// A limit that makes no sense.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("safety config field `{field}` is {value}: {expected}")]
pub struct ConfigError {
    /// The offending field.
    pub field: &'static str,
    /// Its value, as text.
    pub value: String,
    /// What was expected.
    pub expected: &'static str,
}

impl SafetyConfig {
    /// Speed limit implied by the per-step translation limit, metres per second.
    pub fn max_speed_m_per_s(&self) -> f64 {
        self.max_step_translation_m / self.control_period_s
    }

    /// Angular speed limit implied by the per-step rotation limit, radians per second.
    pub fn max_angular_speed_rad_per_s(&self) -> f64 {
        self.max_step_rotation_rad / self.control_period_s
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("control_period_s", self.control_period_s),
            ("deadman_timeout_s", self.deadman_timeout_s),
            ("max_step_translation_m", self.max_step_translation_m),
            ("max_step_rotation_rad", self.max_step_rotation_rad),
            ("max_step_jaw_rad", self.max_step_jaw_rad),
            (
                "max_deviation_translation_m",
                self.max_deviation_translation_m,
            ),
            (
                "max_deviation_rotation_rad",
                self.max_deviation_rotation_rad,
            ),
            ("max_frame_age_s", self.max_frame_age_s),
            ("max_anchor_skew_s", self.max_anchor_skew_s),
            ("max_chunk_age_s", self.max_chunk_age_s),
            ("max_state_age_s", self.max_state_age_s),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError {
                    field,
                    value: value.to_string(),
                    expected: "a positive finite number",
                });
            }
        }
        if self.deadman_sources.is_empty() {
            return Err(ConfigError {
                field: "deadman_sources",
                value: "[]".into(),
                expected: "at least one deadman source",
            });
        }
        let [lo, hi] = self.jaw_range_rad;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(ConfigError {
                field: "jaw_range_rad",
                value: format!("[{lo}, {hi}]"),
                expected: "finite [min, max] with min < max",
            });
        }
        match self.workspace {
            Workspace::Box { min_m, max_m } => {
                if !(0..3)
                    .all(|i| min_m[i].is_finite() && max_m[i].is_finite() && min_m[i] < max_m[i])
                {
                    return Err(ConfigError {
                        field: "workspace",
                        value: format!("box {min_m:?}..{max_m:?}"),
                        expected: "finite corners with min < max on every axis",
                    });
                }
            }
            Workspace::Sphere { center_m, radius_m } => {
                if !(center_m.iter().all(|c| c.is_finite())
                    && radius_m.is_finite()
                    && radius_m > 0.0)
                {
                    return Err(ConfigError {
                        field: "workspace",
                        value: format!("sphere {center_m:?} r {radius_m}"),
                        expected: "a finite centre and a positive radius",
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_valid_and_derives_speeds() {
        let c = SafetyConfig::default();
        c.validate().unwrap();
        assert!((c.max_speed_m_per_s() - 0.1).abs() < 1e-12);
        assert!((c.max_angular_speed_rad_per_s() - 2.0).abs() < 1e-12);
    }

    #[test]
    fn invalid_fields_are_named() {
        let c = SafetyConfig {
            max_chunk_age_s: f64::NAN,
            ..SafetyConfig::default()
        };
        let err = c.validate().unwrap_err();
        assert_eq!(err.field, "max_chunk_age_s");
        let c = SafetyConfig {
            jaw_range_rad: [1.0, 0.0],
            ..SafetyConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "jaw_range_rad");
        let c = SafetyConfig {
            deadman_sources: vec![],
            ..SafetyConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "deadman_sources");
        let c = SafetyConfig {
            workspace: Workspace::Sphere {
                center_m: [0.0; 3],
                radius_m: -1.0,
            },
            ..SafetyConfig::default()
        };
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("`workspace`")
        );
    }

    #[test]
    fn workspace_membership() {
        let b = Workspace::Box {
            min_m: [-1.0, -1.0, 0.0],
            max_m: [1.0, 1.0, 1.0],
        };
        assert!(b.contains(&Point3::new(0.0, 0.5, 0.5)));
        assert!(!b.contains(&Point3::new(0.0, 0.5, -0.1)));
        assert!(!b.contains(&Point3::new(f64::NAN, 0.0, 0.5)));
        let s = Workspace::Sphere {
            center_m: [0.0, 0.0, 0.1],
            radius_m: 0.05,
        };
        assert!(s.contains(&Point3::new(0.0, 0.03, 0.1)));
        assert!(!s.contains(&Point3::new(0.0, 0.06, 0.1)));
        assert!(!s.contains(&Point3::new(0.0, f64::NAN, 0.1)));
    }
}
