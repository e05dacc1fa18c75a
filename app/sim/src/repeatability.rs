//! The paper's repeatability experiment (its Table 1) on the simulated robot.
//!
//! 1. In the reference set-up, an infinity-sign trajectory is driven and recorded as the
//!    robot measures it (`measured_cp`), as a teleoperated demonstration would be; the TRUE
//!    tool-tip positions are the reference.
//! 2. For the reference set-up and each shifted one (the set-up joints moved, which re-reads
//!    their potentiometers), the tool is placed at the same TRUE initial pose and the
//!    recording is replayed in each representation:
//!    - camera-centric: the recorded absolute poses are commanded as they are;
//!    - tool-centric and hybrid-relative: the recording is cut into chunks; each chunk is
//!      encoded against the recorded pose at its start and decoded against the pose
//!      measured when it starts executing, as a policy's chunk would be.
//! 3. The tracking RMSE of the TRUE tool tips against the reference, in mm.

use std::f64::consts::{PI, TAU};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use srt_core::backend::{ArmCommand, BackendError, RobotCommand};
use srt_core::frames::{ArmId, ArmTarget, Pose};
use srt_core::representation::{ActionErrorKind, ActionRepresentation, decode_arm, encode_arm};

use crate::error_model::{ErrorPreset, SujArm};
use crate::model::RobotModel;
use crate::robot::{RobotConfig, RobotError, SimRobot};

/// The experiment's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RepeatabilityConfig {
    /// Error preset of the simulated robot.
    pub preset: ErrorPreset,
    /// Seed of the first robot's errors; robot `i` uses `seed + i`.
    pub seed: u64,
    /// How many simulated robots (independent error draws) to average over.
    pub robots: usize,
    /// Width of the infinity sign (camera x), mm.
    pub width_mm: f64,
    /// Height of the infinity sign (camera y), mm.
    pub height_mm: f64,
    /// Wrist roll amplitude along the path, degrees (so the representations differ).
    pub roll_amplitude_deg: f64,
    /// Time for one infinity sign, seconds.
    pub duration_s: f64,
    /// Command period, seconds (the console's control rate).
    pub command_period_s: f64,
    /// Steps per chunk for the relative replays.
    pub chunk_steps: usize,
    /// The shifted set-ups: per-joint changes of both PSMs' set-up joints (column in mm,
    /// the rest in degrees), mirrored for PSM2 so the workspace shifts sideways.
    pub shifts: Vec<SujShift>,
}

/// One shifted set-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SujShift {
    /// A name for the table.
    pub name: String,
    /// Change of the six set-up joints: column mm, then five joints in degrees.
    pub delta: [f64; 6],
}

impl SujShift {
    /// `arm`'s set-up joints moved by this shift from `reference`. PSM2 mirrors PSM1 (its
    /// revolute joints turn the other way), so both arms move the same way across the table,
    /// as when the whole workspace is shifted left or right.
    pub fn applied_to(&self, arm: ArmId, reference: &[f64; 6]) -> [f64; 6] {
        let mirror = if arm == ArmId::Psm2 { -1.0 } else { 1.0 };
        std::array::from_fn(|j| {
            if j == 0 {
                reference[0] + 1e-3 * self.delta[0]
            } else {
                reference[j] + mirror * self.delta[j].to_radians()
            }
        })
    }
}

impl Default for RepeatabilityConfig {
    fn default() -> Self {
        RepeatabilityConfig {
            preset: ErrorPreset::Realistic,
            seed: 1,
            robots: 10,
            width_mm: 40.0,
            height_mm: 16.0,
            roll_amplitude_deg: 20.0,
            duration_s: 8.0,
            command_period_s: 0.01,
            chunk_steps: 100,
            shifts: vec![
                SujShift {
                    name: "Eval config 1 (shift left)".to_owned(),
                    delta: [5.0, 3.0, -4.0, 3.0, 2.0, -2.0],
                },
                SujShift {
                    name: "Eval config 2 (shift right)".to_owned(),
                    delta: [-20.0, 10.0, -15.0, 8.0, 5.0, -4.0],
                },
            ],
        }
    }
}

/// One set-up's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigResult {
    /// Name of the set-up.
    pub name: String,
    /// How far each PSM's remote centre of motion moved, mm (PSM1, PSM2).
    pub rcm_shift_mm: [f64; 2],
    /// Tracking RMSE per representation, mm, in the order camera-centric, tool-centric,
    /// hybrid-relative: the RMS over both arms, all steps and all robots.
    pub rmse_mm: [f64; 3],
    /// The smallest and largest single robot's RMSE per representation, mm.
    pub rmse_range_mm: [[f64; 2]; 3],
    /// Worst tracking error per representation over all robots, mm.
    pub max_error_mm: [f64; 3],
}

/// The experiment's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RepeatabilityReport {
    /// What was run.
    pub config: RepeatabilityConfig,
    /// Mean absolute `measured_cp` error of the PSMs in the reference set-up over the
    /// robots, mm.
    pub mean_absolute_error_mm: f64,
    /// Steps in the trajectory.
    pub steps: usize,
    /// Representations, in the order of the results' columns.
    pub representations: [ActionRepresentation; 3],
    /// Reference set-up first, then the shifts.
    pub results: Vec<ConfigResult>,
    /// The paper's Table 1, same layout, mm.
    pub paper_rmse_mm: [[f64; 3]; 3],
}

/// The paper's Table 1: rows are set-ups, columns camera-centric, tool-centric, hybrid.
pub const PAPER_RMSE_MM: [[f64; 3]; 3] = [[0.6, 0.9, 0.9], [1.9, 0.9, 0.8], [2.8, 0.7, 0.8]];

const REPRESENTATIONS: [ActionRepresentation; 3] = [
    ActionRepresentation::CameraCentric,
    ActionRepresentation::ToolCentric,
    ActionRepresentation::HybridRelative,
];

impl RepeatabilityConfig {
    fn validate(&self) -> Result<(), RepeatabilityError> {
        let invalid = |field: String, reason: &str| RepeatabilityError::Config {
            field,
            reason: reason.to_owned(),
        };
        let positive = [
            ("width_mm", self.width_mm),
            ("height_mm", self.height_mm),
            ("duration_s", self.duration_s),
            ("command_period_s", self.command_period_s),
        ];
        for (name, v) in positive {
            if !(v > 0.0) || !v.is_finite() {
                return Err(invalid(
                    name.to_owned(),
                    &format!("must be positive and finite, got {v}"),
                ));
            }
        }
        if !self.roll_amplitude_deg.is_finite() {
            return Err(invalid("roll_amplitude_deg".to_owned(), "is not finite"));
        }
        if self.robots == 0 {
            return Err(invalid("robots".to_owned(), "must be at least 1"));
        }
        if self.chunk_steps == 0 {
            return Err(invalid("chunk_steps".to_owned(), "must be at least 1"));
        }
        for (i, shift) in self.shifts.iter().enumerate() {
            if shift.delta.iter().any(|d| !d.is_finite()) {
                return Err(invalid(format!("shifts[{i}].delta"), "is not finite"));
            }
        }
        Ok(())
    }
}

/// The infinity sign (a lemniscate of Gerono) relative to the start, in the camera frame,
/// with a wrist roll along the path: the offset at phase `t` in [0, 1].
fn infinity_offset(config: &RepeatabilityConfig, t: f64) -> (Vector3<f64>, f64) {
    let a = TAU * t;
    // Starts at the crossing point, so the offset at t = 0 is zero.
    let x = 0.5e-3 * config.width_mm * a.sin();
    let y = 0.5e-3 * config.height_mm * (2.0 * a).sin();
    let roll = config.roll_amplitude_deg.to_radians() * (PI * t).sin();
    (Vector3::new(x, y, 0.0), roll)
}

fn command_all(robot: &mut SimRobot, targets: &[Pose; 2]) -> Result<(), BackendError> {
    for (arm, target) in ArmId::ALL.into_iter().zip(targets) {
        robot.command(RobotCommand {
            arm,
            command: ArmCommand::ServoCp {
                camera_from_tool: *target,
                jaw_rad: 0.3,
            },
        })?;
    }
    Ok(())
}

fn run_for(robot: &mut SimRobot, duration_s: f64) {
    let steps = (duration_s / robot.config().step_s).round() as usize;
    for _ in 0..steps {
        robot.step();
    }
}

/// One set-up on one robot.
struct SetupOutcome {
    name: String,
    rcm_shift_mm: [f64; 2],
    /// Mean squared error per representation, m².
    mse: [f64; 3],
    /// Worst error per representation, m.
    worst_m: [f64; 3],
}

/// One robot's outcome.
struct RobotOutcome {
    setups: Vec<SetupOutcome>,
    absolute_error_mm: [f64; 2],
    steps: usize,
}

/// Why the experiment could not run.
#[derive(Debug, Clone, thiserror::Error)]
pub enum RepeatabilityError {
    /// A configuration field is out of range.
    #[error("{field} {reason}")]
    Config {
        /// The field (`width_mm`, `shifts[1].delta`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A robot refused its configuration, a set-up joint move or a placement.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// A replayed action did not decode.
    #[error("step {step}: {kind:?}")]
    Decode {
        /// The replay step.
        step: usize,
        /// What was wrong.
        kind: ActionErrorKind,
    },
    /// A robot refused a motion command.
    #[error(transparent)]
    Command(#[from] BackendError),
}

/// Runs the experiment on `config.robots` robots built from `model`.
pub fn run(
    model: &RobotModel,
    config: &RepeatabilityConfig,
) -> Result<RepeatabilityReport, RepeatabilityError> {
    config.validate()?;
    let outcomes = (0..config.robots as u64)
        .map(|i| run_one(model, config, config.seed.wrapping_add(i)))
        .collect::<Result<Vec<_>, RepeatabilityError>>()?;
    let n = outcomes.len() as f64;
    let mut results = Vec::new();
    for (c, first) in outcomes[0].setups.iter().enumerate() {
        let mut rmse_mm = [0.0; 3];
        let mut rmse_range_mm = [[f64::INFINITY, 0.0]; 3];
        let mut max_error_mm = [0.0f64; 3];
        for outcome in &outcomes {
            let setup = &outcome.setups[c];
            for r in 0..3 {
                rmse_mm[r] += setup.mse[r] / n;
                let one = 1e3 * setup.mse[r].sqrt();
                rmse_range_mm[r] = [rmse_range_mm[r][0].min(one), rmse_range_mm[r][1].max(one)];
                max_error_mm[r] = max_error_mm[r].max(1e3 * setup.worst_m[r]);
            }
        }
        results.push(ConfigResult {
            name: first.name.clone(),
            rcm_shift_mm: first.rcm_shift_mm,
            rmse_mm: rmse_mm.map(|mse| 1e3 * mse.sqrt()),
            rmse_range_mm,
            max_error_mm,
        });
    }
    Ok(RepeatabilityReport {
        config: config.clone(),
        mean_absolute_error_mm: outcomes
            .iter()
            .map(|o| (o.absolute_error_mm[0] + o.absolute_error_mm[1]) / (2.0 * n))
            .sum(),
        steps: outcomes[0].steps,
        representations: REPRESENTATIONS,
        results,
        paper_rmse_mm: PAPER_RMSE_MM,
    })
}

fn run_one(
    model: &RobotModel,
    config: &RepeatabilityConfig,
    seed: u64,
) -> Result<RobotOutcome, RepeatabilityError> {
    let mut robot = SimRobot::new(model.clone(), RobotConfig::with_preset(config.preset, seed))?;
    robot.enable_and_home();
    let absolute_error_mm = ArmId::ALL.map(|arm| {
        1e3 * (robot.measured_camera_from_tool(arm).translation.vector
            - robot.true_camera_from_tool(arm).translation.vector)
            .norm()
    });

    // 1. The reference recording, in the reference set-up.
    let steps = (config.duration_s / config.command_period_s).round() as usize;
    let start_measured = ArmId::ALL.map(|arm| robot.measured_camera_from_tool(arm));
    let start_true = ArmId::ALL.map(|arm| robot.true_camera_from_tool(arm));
    let mut recorded: Vec<[Pose; 2]> = Vec::with_capacity(steps);
    let mut reference_tips: Vec<[Vector3<f64>; 2]> = Vec::with_capacity(steps);
    for k in 1..=steps {
        let (offset, roll) = infinity_offset(config, k as f64 / steps as f64);
        let targets = start_measured.map(|start| {
            let mut target = start * Pose::rotation(Vector3::z() * roll);
            target.translation.vector += offset;
            target
        });
        command_all(&mut robot, &targets)?;
        run_for(&mut robot, config.command_period_s);
        recorded.push(ArmId::ALL.map(|arm| robot.measured_camera_from_tool(arm)));
        reference_tips
            .push(ArmId::ALL.map(|arm| robot.true_camera_from_tool(arm).translation.vector));
    }

    // 2. Replays.
    let reference_suj = *robot.suj_true();
    let mut setups: Vec<(String, Option<&SujShift>)> = vec![("Ref config".to_owned(), None)];
    setups.extend(config.shifts.iter().map(|s| (s.name.clone(), Some(s))));
    let mut results = Vec::new();
    for (name, shift) in setups {
        let mut rcm_shift_mm = [0.0; 2];
        if let Some(shift) = shift {
            for arm in ArmId::ALL {
                let base = *reference_suj.psm.get(arm);
                let q = shift.applied_to(arm, &base);
                let suj = &model.suj_psm.get(arm);
                rcm_shift_mm[arm.index()] = 1e3
                    * (suj.world_from_rcm(&q).translation.vector
                        - suj.world_from_rcm(&base).translation.vector)
                        .norm();
                robot.move_suj(SujArm::Psm(arm), q)?;
            }
        }
        let mut mse = [0.0; 3];
        let mut max_error = [0.0; 3];
        for (r, representation) in REPRESENTATIONS.into_iter().enumerate() {
            for arm in ArmId::ALL {
                robot.place_tool_true(arm, &start_true[arm.index()])?;
            }
            let here = ArmId::ALL.map(|arm| robot.measured_camera_from_tool(arm));
            command_all(&mut robot, &here)?;
            run_for(&mut robot, 0.2);
            let mut sum_sq = 0.0;
            let mut worst: f64 = 0.0;
            let mut anchors = [Pose::identity(); 2];
            let mut recorded_anchors = [Pose::identity(); 2];
            for (k, recorded_step) in recorded.iter().enumerate() {
                if k % config.chunk_steps == 0 {
                    for arm in ArmId::ALL {
                        let i = arm.index();
                        anchors[i] = robot.measured_camera_from_tool(arm);
                        recorded_anchors[i] = if k == 0 {
                            start_measured[i]
                        } else {
                            recorded[k - 1][i]
                        };
                    }
                }
                let mut targets = [Pose::identity(); 2];
                for i in 0..2 {
                    let encoded = encode_arm(
                        representation,
                        &recorded_anchors[i],
                        &ArmTarget::new(recorded_step[i], 0.3),
                    );
                    targets[i] = decode_arm(representation, &anchors[i], &encoded)
                        .map_err(|kind| RepeatabilityError::Decode { step: k, kind })?
                        .camera_from_tool;
                }
                command_all(&mut robot, &targets)?;
                run_for(&mut robot, config.command_period_s);
                for arm in ArmId::ALL {
                    let error = (robot.true_camera_from_tool(arm).translation.vector
                        - reference_tips[k][arm.index()])
                    .norm();
                    sum_sq += error * error;
                    worst = worst.max(error);
                }
            }
            mse[r] = sum_sq / (2 * recorded.len()) as f64;
            max_error[r] = worst;
        }
        results.push(SetupOutcome {
            name,
            rcm_shift_mm,
            mse,
            worst_m: max_error,
        });
    }
    Ok(RobotOutcome {
        setups: results,
        absolute_error_mm,
        steps,
    })
}

impl RepeatabilityReport {
    /// The table, as the command prints it.
    pub fn table(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!(
            "Trajectory tracking RMSE (mm), true tool tips vs. the reference; {} steps, \
             preset {}, {} robots from seed {}\n",
            self.steps,
            self.config.preset.id(),
            self.config.robots,
            self.config.seed
        ));
        out.push_str(&format!("{:<18}", ""));
        for result in &self.results {
            out.push_str(&format!("{:>30}", result.name));
        }
        out.push('\n');
        for (r, representation) in self.representations.iter().enumerate() {
            out.push_str(&format!("{:<18}", representation.label()));
            for (c, result) in self.results.iter().enumerate() {
                let paper = self
                    .paper_rmse_mm
                    .get(c)
                    .map_or_else(String::new, |row| format!(" (paper {:.1})", row[r]));
                out.push_str(&format!(
                    "{:>30}",
                    format!("{:.2}{paper}", result.rmse_mm[r])
                ));
            }
            out.push('\n');
        }
        out.push_str(&format!("{:<18}", "RCM moved (mm)"));
        for result in &self.results {
            out.push_str(&format!(
                "{:>30}",
                format!(
                    "{:.0} / {:.0}",
                    result.rcm_shift_mm[0], result.rcm_shift_mm[1]
                )
            ));
        }
        out.push('\n');
        out.push_str(&format!(
            "mean absolute measured_cp error in the reference set-up: {:.1} mm\n",
            self.mean_absolute_error_mm
        ));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dvrk_data::DvrkData;

    #[test]
    fn table_names_every_cell() {
        let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
        let config = RepeatabilityConfig {
            robots: 1,
            duration_s: 1.0,
            ..RepeatabilityConfig::default()
        };
        let report = run(&model, &config).unwrap();
        let table = report.table();
        for needle in [
            "Ref config",
            "camera-centric",
            "hybrid-relative",
            "(paper 2.8)",
            "RCM moved",
        ] {
            assert!(table.contains(needle), "{needle} missing from\n{table}");
        }
        assert_eq!(report.results.len(), 3);
    }
}
