//! The dVRK's joint measurement error (`shared/spec/dvrk-kinematics.md`), seeded and
//! reproducible.
//!
//! - Set-up joints are read by potentiometers only:
//!   `reported = true + o + s·q + a·sin(2q + φ) + noise`. The bias terms are drawn once per
//!   simulated robot; the noise is drawn when the joint is moved and then held, because the
//!   brakes hold the joint and the reading only changes after a move.
//! - Active joints have encoders on the motors: `measured = true + homing offset +
//!   backlash` (the backlash lives in [`crate::arm`]'s joint servos).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

const DEG: f64 = std::f64::consts::PI / 180.0;
const MM: f64 = 1e-3;

/// Named error levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ErrorPreset {
    /// No error at all: reported equals true.
    Ideal,
    /// The spec's starting model, tuned against the paper's Table 1.
    #[default]
    Realistic,
    /// As realistic, plus the 5 mm insertion homing offset of an uncalibrated tool.
    Uncalibrated,
}

impl ErrorPreset {
    /// All presets.
    pub const ALL: [ErrorPreset; 3] = [
        ErrorPreset::Ideal,
        ErrorPreset::Realistic,
        ErrorPreset::Uncalibrated,
    ];

    /// Stable name, as in configs.
    pub const fn id(self) -> &'static str {
        match self {
            ErrorPreset::Ideal => "ideal",
            ErrorPreset::Realistic => "realistic",
            ErrorPreset::Uncalibrated => "uncalibrated",
        }
    }

    /// The parameters of this preset.
    pub fn config(self) -> ErrorModelConfig {
        let realistic = ErrorModelConfig {
            suj_offset_std_rad: 0.3 * DEG,
            suj_offset_std_m: 2.0 * MM,
            suj_scale_std: 0.003,
            suj_ripple_max_rad: 0.1 * DEG,
            suj_ripple_max_m: 0.2 * MM,
            suj_noise_std_rad: 0.03 * DEG,
            suj_noise_std_m: 0.05 * MM,
            insertion_offset_std_m: 0.3 * MM,
            insertion_offset_bias_m: 0.0,
            yaw_pitch_offset_std_rad: 0.1 * DEG,
            backlash_yaw_pitch_rad: 0.2 * DEG,
            backlash_insertion_m: 0.3 * MM,
            backlash_wrist_rad: 1.0 * DEG,
            backlash_jaw_rad: 3.0 * DEG,
        };
        match self {
            ErrorPreset::Ideal => ErrorModelConfig::zero(),
            ErrorPreset::Realistic => realistic,
            ErrorPreset::Uncalibrated => ErrorModelConfig {
                insertion_offset_bias_m: 5.0 * MM,
                ..realistic
            },
        }
    }
}

impl std::str::FromStr for ErrorPreset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        ErrorPreset::ALL
            .into_iter()
            .find(|p| p.id() == s)
            .ok_or_else(|| {
                format!("unknown error preset {s:?}; expected ideal, realistic or uncalibrated")
            })
    }
}

/// Every parameter of the error model, with units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorModelConfig {
    /// Set-up joint potentiometer offset `o`, std, revolute joints, radians.
    pub suj_offset_std_rad: f64,
    /// Set-up joint potentiometer offset `o`, std, the prismatic column, metres.
    pub suj_offset_std_m: f64,
    /// Set-up joint potentiometer scale error `s`, std (0.003 = 0.3 %).
    pub suj_scale_std: f64,
    /// Set-up joint non-linearity amplitude `a` ~ U(0, max), revolute, radians.
    pub suj_ripple_max_rad: f64,
    /// Set-up joint non-linearity amplitude ~ U(0, max), prismatic, metres.
    pub suj_ripple_max_m: f64,
    /// Set-up joint reading noise (held while braked), revolute, radians.
    pub suj_noise_std_rad: f64,
    /// Set-up joint reading noise (held while braked), prismatic, metres.
    pub suj_noise_std_m: f64,
    /// Insertion homing offset std, metres.
    pub insertion_offset_std_m: f64,
    /// Insertion homing offset magnitude added with a random sign, metres (uncalibrated tool).
    pub insertion_offset_bias_m: f64,
    /// Yaw and pitch homing offset std, radians.
    pub yaw_pitch_offset_std_rad: f64,
    /// Backlash half-width of yaw and pitch, radians.
    pub backlash_yaw_pitch_rad: f64,
    /// Backlash half-width of insertion, metres.
    pub backlash_insertion_m: f64,
    /// Backlash half-width of the wrist joints, radians.
    pub backlash_wrist_rad: f64,
    /// Backlash half-width of the jaw, radians.
    pub backlash_jaw_rad: f64,
}

impl ErrorModelConfig {
    /// No error.
    pub fn zero() -> ErrorModelConfig {
        ErrorModelConfig {
            suj_offset_std_rad: 0.0,
            suj_offset_std_m: 0.0,
            suj_scale_std: 0.0,
            suj_ripple_max_rad: 0.0,
            suj_ripple_max_m: 0.0,
            suj_noise_std_rad: 0.0,
            suj_noise_std_m: 0.0,
            insertion_offset_std_m: 0.0,
            insertion_offset_bias_m: 0.0,
            yaw_pitch_offset_std_rad: 0.0,
            backlash_yaw_pitch_rad: 0.0,
            backlash_insertion_m: 0.0,
            backlash_wrist_rad: 0.0,
            backlash_jaw_rad: 0.0,
        }
    }

    /// Checks every field is finite and non-negative, naming the first that is not.
    pub fn validate(&self) -> Result<(), String> {
        let fields = [
            ("suj_offset_std_rad", self.suj_offset_std_rad),
            ("suj_offset_std_m", self.suj_offset_std_m),
            ("suj_scale_std", self.suj_scale_std),
            ("suj_ripple_max_rad", self.suj_ripple_max_rad),
            ("suj_ripple_max_m", self.suj_ripple_max_m),
            ("suj_noise_std_rad", self.suj_noise_std_rad),
            ("suj_noise_std_m", self.suj_noise_std_m),
            ("insertion_offset_std_m", self.insertion_offset_std_m),
            ("insertion_offset_bias_m", self.insertion_offset_bias_m),
            ("yaw_pitch_offset_std_rad", self.yaw_pitch_offset_std_rad),
            ("backlash_yaw_pitch_rad", self.backlash_yaw_pitch_rad),
            ("backlash_insertion_m", self.backlash_insertion_m),
            ("backlash_wrist_rad", self.backlash_wrist_rad),
            ("backlash_jaw_rad", self.backlash_jaw_rad),
        ];
        for (name, value) in fields {
            if !(value >= 0.0) || !value.is_finite() {
                return Err(format!("{name} must be a finite value ≥ 0, got {value}"));
            }
        }
        Ok(())
    }
}

/// One set-up joint's potentiometer bias `b(q) = o + s·q + a·sin(ω·q + φ)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PotentiometerBias {
    /// Constant offset, joint unit.
    pub offset: f64,
    /// Scale error (dimensionless).
    pub scale: f64,
    /// Non-linearity amplitude, joint unit.
    pub ripple: f64,
    /// Non-linearity phase, radians.
    pub phase_rad: f64,
    /// Non-linearity frequency per joint unit (2 per radian for revolute joints).
    pub frequency: f64,
}

impl PotentiometerBias {
    /// The bias at true joint value `q`.
    pub fn at(&self, q: f64) -> f64 {
        self.offset + self.scale * q + self.ripple * (self.frequency * q + self.phase_rad).sin()
    }
}

/// Errors drawn for one robot.
#[derive(Debug, Clone)]
pub struct RobotErrors {
    config: ErrorModelConfig,
    rng: ChaCha8Rng,
    /// Set-up joint biases: index 0 = ECM, 1 = PSM1, 2 = PSM2.
    suj_bias: [[PotentiometerBias; 6]; 3],
    /// Active joint homing offsets of PSM1 and PSM2 (six joints + jaw).
    psm_offsets: [[f64; 7]; 2],
}

/// Which set of set-up joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SujArm {
    /// The endoscope's.
    Ecm,
    /// A PSM's.
    Psm(srt_core::frames::ArmId),
}

impl SujArm {
    fn index(self) -> usize {
        match self {
            SujArm::Ecm => 0,
            SujArm::Psm(arm) => 1 + arm.index(),
        }
    }
}

impl RobotErrors {
    /// Draws a robot's errors from `config` with `seed`.
    pub fn draw(config: ErrorModelConfig, seed: u64) -> RobotErrors {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let suj_bias = std::array::from_fn(|_| {
            std::array::from_fn(|joint| {
                // Joint 0 of every set-up arm is the prismatic column.
                let prismatic = joint == 0;
                let (offset_std, ripple_max, frequency) = if prismatic {
                    // Ripple over a 5 cm period: a multi-turn pot on a lead screw.
                    (
                        config.suj_offset_std_m,
                        config.suj_ripple_max_m,
                        std::f64::consts::TAU / 0.05,
                    )
                } else {
                    (config.suj_offset_std_rad, config.suj_ripple_max_rad, 2.0)
                };
                PotentiometerBias {
                    offset: gaussian(&mut rng, offset_std),
                    scale: gaussian(&mut rng, config.suj_scale_std),
                    ripple: rng.random::<f64>() * ripple_max,
                    phase_rad: rng.random::<f64>() * std::f64::consts::TAU,
                    frequency,
                }
            })
        });
        let psm_offsets = std::array::from_fn(|_| {
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            [
                gaussian(&mut rng, config.yaw_pitch_offset_std_rad),
                gaussian(&mut rng, config.yaw_pitch_offset_std_rad),
                gaussian(&mut rng, config.insertion_offset_std_m)
                    + sign * config.insertion_offset_bias_m,
                0.0,
                0.0,
                0.0,
                0.0,
            ]
        });
        RobotErrors {
            config,
            rng,
            suj_bias,
            psm_offsets,
        }
    }

    /// The parameters these errors were drawn from.
    pub fn config(&self) -> &ErrorModelConfig {
        &self.config
    }

    /// The potentiometer biases of one set of set-up joints.
    pub fn suj_bias(&self, arm: SujArm) -> &[PotentiometerBias; 6] {
        &self.suj_bias[arm.index()]
    }

    /// A fresh reading of set-up joints at true values `q_true`: bias plus newly drawn noise
    /// (called when the joints have been moved and the brakes re-engage).
    pub fn read_suj(&mut self, arm: SujArm, q_true: &[f64; 6]) -> [f64; 6] {
        let bias = self.suj_bias[arm.index()];
        let config = self.config;
        std::array::from_fn(|j| {
            let noise_std = if j == 0 {
                config.suj_noise_std_m
            } else {
                config.suj_noise_std_rad
            };
            q_true[j] + bias[j].at(q_true[j]) + gaussian(&mut self.rng, noise_std)
        })
    }

    /// Homing offsets of a PSM's six joints and jaw (`measured = motor + offset`).
    pub fn psm_offsets(&self, arm: srt_core::frames::ArmId) -> [f64; 7] {
        self.psm_offsets[arm.index()]
    }

    /// Backlash half-widths of a PSM's six joints and jaw.
    pub fn psm_backlash(&self) -> [f64; 7] {
        let c = &self.config;
        [
            c.backlash_yaw_pitch_rad,
            c.backlash_yaw_pitch_rad,
            c.backlash_insertion_m,
            c.backlash_wrist_rad,
            c.backlash_wrist_rad,
            c.backlash_wrist_rad,
            c.backlash_jaw_rad,
        ]
    }
}

fn gaussian(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    match Normal::new(0.0, std) {
        Ok(normal) if std > 0.0 => normal.sample(rng),
        _ => 0.0,
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // reproducibility is asserted bit for bit
mod tests {
    use super::*;
    use srt_core::frames::ArmId;

    #[test]
    fn ideal_reads_true_and_draws_are_reproducible() {
        let q = [0.1, 0.2, -0.3, 0.4, 0.5, -0.6];
        let mut ideal = RobotErrors::draw(ErrorPreset::Ideal.config(), 7);
        assert_eq!(ideal.read_suj(SujArm::Ecm, &q), q);
        let mut a = RobotErrors::draw(ErrorPreset::Realistic.config(), 7);
        let mut b = RobotErrors::draw(ErrorPreset::Realistic.config(), 7);
        let mut c = RobotErrors::draw(ErrorPreset::Realistic.config(), 8);
        let arm = SujArm::Psm(ArmId::Psm2);
        assert_eq!(a.read_suj(arm, &q), b.read_suj(arm, &q));
        assert_ne!(a.read_suj(arm, &q), c.read_suj(arm, &q));
    }

    #[test]
    fn realistic_magnitudes_follow_the_spec() {
        // Over many robots, the offset std is 0.3° and the held noise std 0.03°.
        let n = 4000;
        let (mut offsets, mut noise) = (Vec::new(), Vec::new());
        for seed in 0..n {
            let mut e = RobotErrors::draw(ErrorPreset::Realistic.config(), seed);
            offsets.push(e.suj_bias(SujArm::Ecm)[2].offset);
            let q = [0.0; 6];
            let r1 = e.read_suj(SujArm::Ecm, &q)[2];
            let r2 = e.read_suj(SujArm::Ecm, &q)[2];
            noise.push((r1 - r2) / 2f64.sqrt());
        }
        let std = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!(
            (std(&offsets) / (0.3 * DEG) - 1.0).abs() < 0.05,
            "{}",
            std(&offsets) / DEG
        );
        assert!(
            (std(&noise) / (0.03 * DEG) - 1.0).abs() < 0.05,
            "{}",
            std(&noise) / DEG
        );
    }

    #[test]
    fn uncalibrated_adds_five_millimetres_of_insertion_offset() {
        for seed in 0..20 {
            let e = RobotErrors::draw(ErrorPreset::Uncalibrated.config(), seed);
            let insertion = e.psm_offsets(ArmId::Psm1)[2].abs();
            assert!((insertion - 0.005).abs() < 0.0015, "{insertion}");
        }
    }

    #[test]
    fn bad_configs_name_the_field() {
        let mut c = ErrorPreset::Realistic.config();
        c.backlash_jaw_rad = f64::NAN;
        assert!(c.validate().unwrap_err().starts_with("backlash_jaw_rad"));
        assert_eq!(
            "fancy".parse::<ErrorPreset>().unwrap_err(),
            "unknown error preset \"fancy\"; expected ideal, realistic or uncalibrated"
        );
    }
}
