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

/// Every limit the gate enforces. `SAFETY.md` at the project root lists each with the test
/// that checks it. A TOML table may give any subset; the rest take their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Nominal control period, seconds: at most one motion command is streamed per period,
    /// whatever arrives in between.
    pub control_period_s: f64,
    /// A deadman "held" sample counts only this long.
    pub deadman_timeout_s: f64,
    /// Which sources count as the deadman. Every one of them must be freshly held: any
    /// configured source released means released (`SAFETY.md`).
    pub deadman_sources: Vec<DeadmanSource>,
    /// Largest translation between two consecutive commands, metres, however long apart.
    pub max_step_translation_m: f64,
    /// Largest rotation between two consecutive commands, radians, however long apart.
    pub max_step_rotation_rad: f64,
    /// Largest jaw change between two consecutive commands, radians, however long apart.
    pub max_step_jaw_rad: f64,
    /// Tool-tip speed limit, metres per second: a command may move at most this times the
    /// time since the last command sent (and never more than `max_step_translation_m`).
    pub max_speed_translation_m_per_s: f64,
    /// Tool angular speed limit, radians per second (same rule).
    pub max_speed_rotation_rad_per_s: f64,
    /// Jaw speed limit, radians per second (same rule).
    pub max_speed_jaw_rad_per_s: f64,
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
    /// The frames of one query must be captured within this of each other, seconds.
    pub max_frame_skew_s: f64,
    /// No chunk whose observation is older than this is executed, seconds.
    pub max_chunk_age_s: f64,
    /// Robot state updates, and each arm's own measurement, must be newer than this, seconds.
    pub max_state_age_s: f64,
    /// Teleoperation goals older than this move nothing (the clutch is a heartbeat too),
    /// seconds.
    pub teleop_timeout_s: f64,
    /// After a hold is accepted, the arms have this long to stop, seconds.
    pub hold_settle_s: f64,
    /// Once settled, a holding arm whose measured tool moves farther than this is a fault
    /// ("did not hold"), metres.
    pub hold_drift_m: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            control_period_s: 0.01,
            deadman_timeout_s: 0.1,
            deadman_sources: vec![DeadmanSource::Keyboard],
            // 0.1 m/s (1 mm per 10 ms); 200 °/s (2° per 10 ms: the scripted experts turn the
            // wrist at up to ~120 °/s, and a margin above that); jaw 5 rad/s.
            max_step_translation_m: 0.001,
            max_step_rotation_rad: 0.035,
            max_step_jaw_rad: 0.05,
            max_speed_translation_m_per_s: 0.1,
            max_speed_rotation_rad_per_s: 3.5,
            max_speed_jaw_rad_per_s: 5.0,
            max_deviation_translation_m: 0.01,
            max_deviation_rotation_rad: 0.35,
            workspace: Workspace::Box {
                min_m: [-0.10, -0.08, 0.02],
                max_m: [0.10, 0.08, 0.25],
            },
            jaw_range_rad: [-0.698, 1.396],
            max_frame_age_s: 0.2,
            max_anchor_skew_s: 0.02,
            // Four cameras at 30 fps: one frame period, plus a margin for capture jitter.
            max_frame_skew_s: 0.05,
            max_chunk_age_s: 0.5,
            max_state_age_s: 0.1,
            teleop_timeout_s: 0.1,
            hold_settle_s: 0.25,
            hold_drift_m: 0.002,
        }
    }
}

/// What one command may change, given the time since the last one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepAllowance {
    /// Metres.
    pub translation_m: f64,
    /// Radians.
    pub rotation_rad: f64,
    /// Radians.
    pub jaw_rad: f64,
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
    /// The most each quantity may change in one command sent `interval_s` after the last:
    /// the speed limit times the interval, capped by the per-step limit. Translation metres,
    /// rotation and jaw radians.
    pub fn allowed_step(&self, interval_s: f64) -> StepAllowance {
        let dt = if interval_s.is_finite() {
            interval_s.max(0.0)
        } else {
            0.0
        };
        StepAllowance {
            translation_m: (self.max_speed_translation_m_per_s * dt)
                .min(self.max_step_translation_m),
            rotation_rad: (self.max_speed_rotation_rad_per_s * dt).min(self.max_step_rotation_rad),
            jaw_rad: (self.max_speed_jaw_rad_per_s * dt).min(self.max_step_jaw_rad),
        }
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
                "max_speed_translation_m_per_s",
                self.max_speed_translation_m_per_s,
            ),
            (
                "max_speed_rotation_rad_per_s",
                self.max_speed_rotation_rad_per_s,
            ),
            ("max_speed_jaw_rad_per_s", self.max_speed_jaw_rad_per_s),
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
            ("max_frame_skew_s", self.max_frame_skew_s),
            ("max_chunk_age_s", self.max_chunk_age_s),
            ("max_state_age_s", self.max_state_age_s),
            ("teleop_timeout_s", self.teleop_timeout_s),
            ("hold_settle_s", self.hold_settle_s),
            ("hold_drift_m", self.hold_drift_m),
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
        if self.deadman_timeout_s < self.control_period_s {
            return Err(ConfigError {
                field: "deadman_timeout_s",
                value: self.deadman_timeout_s.to_string(),
                expected: "at least one control period (control_period_s), or every tick would see the heartbeat lost",
            });
        }
        // Limits that only make sense against the control period or each other.
        let relations: [(&'static str, f64, bool, &'static str); 5] = [
            (
                "max_state_age_s",
                self.max_state_age_s,
                self.max_state_age_s >= 2.0 * self.control_period_s,
                "at least two control periods, or every tick between two robot states would see them stale",
            ),
            (
                "max_chunk_age_s",
                self.max_chunk_age_s,
                self.max_chunk_age_s >= 2.0 * self.control_period_s,
                "at least two control periods, or no chunk could ever be executed",
            ),
            (
                "hold_settle_s",
                self.hold_settle_s,
                self.hold_settle_s >= 2.0 * self.control_period_s,
                "at least two control periods, or a decelerating arm would count as not holding",
            ),
            (
                "max_frame_skew_s",
                self.max_frame_skew_s,
                self.max_frame_skew_s <= self.max_frame_age_s,
                "at most max_frame_age_s: frames further apart than that are stale anyway",
            ),
            (
                "teleop_timeout_s",
                self.teleop_timeout_s,
                self.teleop_timeout_s >= self.control_period_s,
                "at least one control period",
            ),
        ];
        for (field, value, holds, expected) in relations {
            if !holds {
                return Err(ConfigError {
                    field,
                    value: value.to_string(),
                    expected,
                });
            }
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
    fn default_config_is_valid_and_steps_scale_with_time() {
        let c = SafetyConfig::default();
        c.validate().unwrap();
        // One period at the default 100 Hz: the old per-tick limits.
        let a = c.allowed_step(0.01);
        assert!((a.translation_m - 0.001).abs() < 1e-12);
        assert!((a.rotation_rad - 0.035).abs() < 1e-12);
        assert!((a.jaw_rad - 0.05).abs() < 1e-12);
        // A command 1 ms after the last (a 1 kHz loop, or an early tick) may move a tenth.
        let a = c.allowed_step(0.001);
        assert!((a.translation_m - 0.0001).abs() < 1e-12);
        // A long gap never allows more than one step.
        let a = c.allowed_step(5.0);
        assert!((a.translation_m - 0.001).abs() < 1e-12);
        // Zero or nonsense time allows nothing.
        assert!(c.allowed_step(0.0).translation_m.abs() < 1e-15);
        assert!(c.allowed_step(f64::NAN).translation_m.abs() < 1e-15);
    }

    #[test]
    fn limits_that_defeat_the_period_are_refused_with_the_reason() {
        for (c, field) in [
            (
                SafetyConfig {
                    max_chunk_age_s: 0.001,
                    ..SafetyConfig::default()
                },
                "max_chunk_age_s",
            ),
            (
                SafetyConfig {
                    max_frame_skew_s: 10.0,
                    ..SafetyConfig::default()
                },
                "max_frame_skew_s",
            ),
            (
                SafetyConfig {
                    control_period_s: 0.1,
                    ..SafetyConfig::default()
                },
                "max_state_age_s",
            ),
            (
                SafetyConfig {
                    hold_settle_s: 0.001,
                    ..SafetyConfig::default()
                },
                "hold_settle_s",
            ),
        ] {
            let e = c.validate().unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert!(e.to_string().contains(field), "{e}");
        }
    }

    #[test]
    fn a_partial_table_takes_the_defaults_for_the_rest() {
        let c: SafetyConfig = toml::from_str("max_speed_translation_m_per_s = 0.05").unwrap();
        assert!((c.max_speed_translation_m_per_s - 0.05).abs() < 1e-15);
        assert!((c.max_step_translation_m - 0.001).abs() < 1e-15);
        assert!(toml::from_str::<SafetyConfig>("max_speed = 1.0").is_err());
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
