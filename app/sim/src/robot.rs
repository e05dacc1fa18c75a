//! The simulated dVRK: set-up joints, ECM, two PSMs; TRUE joints that move things and
//! REPORTED joints that produce `measured_cp`; commands interpreted through the reported
//! kinematics, as the real controller does.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use srt_core::backend::{ArmCommand, ArmState, BackendError, RobotCommand, RobotState};
use srt_core::frames::{ArmId, Bimanual, Pose, pose_is_finite};
use srt_core::time::Timestamp;

use crate::arm::SimPsm;
use crate::error_model::{ErrorModelConfig, ErrorPreset, RobotErrors, SujArm};
use crate::kinematics::IkSolution;
use crate::model::RobotModel;

/// How the simulated robot is set up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Joint measurement errors.
    pub errors: ErrorModelConfig,
    /// Seed of every random draw (errors, noise).
    pub seed: u64,
    /// ECM joints (yaw, pitch rad; insertion m; roll rad), held still.
    pub ecm_q: [f64; 4],
    /// PSM home configurations in reported joints (yaw, pitch, insertion, roll, wrist
    /// pitch, wrist yaw, jaw).
    pub psm_home_q: Bimanual<[f64; 7]>,
    /// Fixed simulation step, seconds.
    pub step_s: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            errors: ErrorPreset::Realistic.config(),
            seed: 1,
            ecm_q: [0.0, 0.0, 0.10, 0.0],
            // Tool tips 11 cm in front of the camera, 3 cm either side of its axis, wrists
            // straight, jaws a little open.
            psm_home_q: Bimanual::new(
                [0.6542, 0.2434, 0.1842, 0.0, 0.0, 0.0, 0.3],
                [-0.3364, 0.3271, 0.1953, 0.0, 0.0, 0.0, 0.3],
            ),
            step_s: 0.001,
        }
    }
}

impl RobotConfig {
    /// The default configuration with the errors of `preset`.
    pub fn with_preset(preset: ErrorPreset, seed: u64) -> RobotConfig {
        RobotConfig {
            errors: preset.config(),
            seed,
            ..RobotConfig::default()
        }
    }
}

/// Set-up joint values of all three arms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SujJoints {
    /// The ECM's.
    pub ecm: [f64; 6],
    /// The PSMs'.
    pub psm: Bimanual<[f64; 6]>,
}

impl SujJoints {
    fn get_mut(&mut self, arm: SujArm) -> &mut [f64; 6] {
        match arm {
            SujArm::Ecm => &mut self.ecm,
            SujArm::Psm(a) => self.psm.get_mut(a),
        }
    }
}

/// Something the simulated robot said, for the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotMessage {
    /// The arm.
    pub arm: ArmId,
    /// Error (unhealthy) or warning.
    pub is_error: bool,
    /// Text, prefixed with the arm's name as the dVRK does.
    pub text: String,
}

/// The simulated dVRK.
#[derive(Debug, Clone)]
pub struct SimRobot {
    model: RobotModel,
    config: RobotConfig,
    errors: RobotErrors,
    suj_true: SujJoints,
    suj_reported: SujJoints,
    psms: Bimanual<SimPsm>,
    time_s: f64,
    /// The table, fixed in the world where the reference set-up's camera looked.
    world_from_workspace: Pose,
}

/// The workspace seen by `world_from_camera`: see [`SimRobot::world_from_workspace`]. The
/// table top is 2 cm below the view centre, so the home tool tips hover about 3 cm above it.
fn workspace_in_view(world_from_camera: &Pose) -> Pose {
    let centre = world_from_camera * Point3::new(0.0, 0.0, WORKSPACE_DEPTH_M);
    let x = world_from_camera.rotation * nalgebra::Vector3::x();
    let x = nalgebra::Vector3::new(x.x, x.y, 0.0).normalize();
    let z = nalgebra::Vector3::z();
    let y = z.cross(&x);
    let rotation = nalgebra::UnitQuaternion::from_rotation_matrix(
        &nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]),
    );
    Pose::from_parts(
        nalgebra::Translation3::new(centre.x, centre.y, centre.z - TABLE_BELOW_CENTRE_M),
        rotation,
    )
}

/// Depth of the workspace centre along the optical axis, metres.
pub const WORKSPACE_DEPTH_M: f64 = 0.12;
/// Height of the workspace centre above the table top, metres.
pub const TABLE_BELOW_CENTRE_M: f64 = 0.02;

/// Largest jaw command accepted at all (beyond it the command is nonsense, not a clip), rad.
const JAW_COMMAND_RANGE_RAD: f64 = std::f64::consts::PI;

/// What the simulated robot refused: a configuration, a set-up joint move or a placement.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// A configuration field is out of range.
    #[error("{field} {reason}")]
    Config {
        /// The dotted field (`errors.suj_noise_std_m`, `ecm_q[2]`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A set-up joint value is not finite.
    #[error("set-up joint {joint} is not finite")]
    NonFiniteSuj {
        /// Which set of set-up joints.
        arm: SujArm,
        /// The joint's index.
        joint: usize,
    },
    /// Inverse kinematics cannot put the tool where asked.
    #[error(
        "{arm}: cannot place the tool there ({:.2} mm, {rotation_short_rad:.3} rad short)",
        position_short_m * 1e3
    )]
    Unreachable {
        /// The arm.
        arm: ArmId,
        /// How far the best solution's position is from the target, metres.
        position_short_m: f64,
        /// How far its orientation is, radians.
        rotation_short_rad: f64,
    },
}

impl SimRobot {
    /// A robot in the reference set-up, arms disabled and unhomed, resting at home.
    pub fn new(model: RobotModel, config: RobotConfig) -> Result<SimRobot, RobotError> {
        let invalid = |field: String, reason: String| RobotError::Config { field, reason };
        config.errors.validate().map_err(|e| {
            let (field, reason) = crate::config::split("errors", &e);
            invalid(field, reason)
        })?;
        if !(config.step_s > 0.0) || config.step_s > 0.01 {
            return Err(invalid(
                "step_s".to_owned(),
                format!("must be in (0, 0.01] s, got {}", config.step_s),
            ));
        }
        for (i, link) in model.ecm.links.iter().enumerate() {
            if !link.within_limits(config.ecm_q[i]) {
                return Err(invalid(
                    format!("ecm_q[{i}]"),
                    format!(
                        "= {} is outside the ECM {} limits {:?}",
                        config.ecm_q[i], link.name, link.limits
                    ),
                ));
            }
        }
        for (arm, home) in config.psm_home_q.iter() {
            for (i, link) in model.psm.chain.links.iter().enumerate() {
                let q = home[i];
                if !link.within_limits(q) {
                    return Err(invalid(
                        format!("psm_home_q.{}[{i}]", arm.key()),
                        format!(
                            "= {q} is outside the PSM {} limits {:?}",
                            link.name, link.limits
                        ),
                    ));
                }
            }
        }
        let mut errors = RobotErrors::draw(config.errors, config.seed);
        let suj_true = SujJoints {
            ecm: model.suj_ecm.reference_q,
            psm: model.suj_psm.as_ref().map(|_, s| s.reference_q),
        };
        let suj_reported = SujJoints {
            ecm: errors.read_suj(SujArm::Ecm, &suj_true.ecm),
            psm: Bimanual::new(
                errors.read_suj(SujArm::Psm(ArmId::Psm1), &suj_true.psm.psm1),
                errors.read_suj(SujArm::Psm(ArmId::Psm2), &suj_true.psm.psm2),
            ),
        };
        let backlash = errors.psm_backlash();
        let psms = Bimanual::new(ArmId::Psm1, ArmId::Psm2).map(|_, arm| {
            let home = *config.psm_home_q.get(arm);
            let offsets = errors.psm_offsets(arm);
            // At rest the motors read home, so the true joints sit an offset away.
            let q_true = std::array::from_fn(|i| home[i] - offsets[i]);
            SimPsm::new(q_true, offsets, backlash, home)
        });
        let world_from_workspace =
            workspace_in_view(&model.world_from_left_camera(&suj_true.ecm, &config.ecm_q));
        Ok(SimRobot {
            model,
            config,
            errors,
            suj_true,
            suj_reported,
            psms,
            time_s: 0.0,
            world_from_workspace,
        })
    }

    /// The geometry.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// Simulated time, seconds since start.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// One PSM.
    pub fn psm(&self, arm: ArmId) -> &SimPsm {
        self.psms.get(arm)
    }

    /// Advances one fixed step.
    pub fn step(&mut self) {
        let dt = self.config.step_s;
        for arm in ArmId::ALL {
            self.psms.get_mut(arm).step(dt);
        }
        self.time_s += dt;
    }

    /// Enables and homes both arms and runs until they are ready (a convenience for
    /// headless runs and tests).
    pub fn enable_and_home(&mut self) {
        for arm in ArmId::ALL {
            let psm = self.psms.get_mut(arm);
            psm.enable();
            // Enabled arms always accept `home`.
            let _ = psm.home();
        }
        while ArmId::ALL.iter().any(|a| self.psms.get(*a).is_busy()) {
            self.step();
        }
    }

    /// Set-up joint values, TRUE.
    pub fn suj_true(&self) -> &SujJoints {
        &self.suj_true
    }

    /// Set-up joint values as the potentiometers read them.
    pub fn suj_reported(&self) -> &SujJoints {
        &self.suj_reported
    }

    /// Moves a set of set-up joints to TRUE values `q` (the operator releases the brakes,
    /// moves the arm and re-engages them), and re-reads its potentiometers.
    pub fn move_suj(&mut self, arm: SujArm, q: [f64; 6]) -> Result<(), RobotError> {
        if let Some(joint) = q.iter().position(|x| !x.is_finite()) {
            return Err(RobotError::NonFiniteSuj { arm, joint });
        }
        *self.suj_true.get_mut(arm) = q;
        *self.suj_reported.get_mut(arm) = self.errors.read_suj(arm, &q);
        Ok(())
    }

    /// The TRUE left camera frame in the world.
    pub fn true_world_from_camera(&self) -> Pose {
        self.model
            .world_from_left_camera(&self.suj_true.ecm, &self.config.ecm_q)
    }

    /// The left camera frame in the world as the robot believes it.
    pub fn reported_world_from_camera(&self) -> Pose {
        self.model
            .world_from_left_camera(&self.suj_reported.ecm, &self.config.ecm_q)
    }

    /// The task workspace in the world: origin on the table top straight below the point
    /// 12 cm along the reference set-up's TRUE optical axis, z up, x along the camera's x
    /// projected onto the table. Scenes are built in this frame. The table stays put when
    /// set-up joints move, as a real one does.
    pub fn world_from_workspace(&self) -> Pose {
        self.world_from_workspace
    }

    /// The TRUE tool frame in the world.
    pub fn true_world_from_tool(&self, arm: ArmId) -> Pose {
        let q = self.psms.get(arm).true_q();
        self.model
            .world_from_tool(arm, self.suj_true.psm.get(arm), &six(&q))
    }

    /// The TRUE shaft frame in the world: z along the shaft toward the tool, origin where the
    /// shaft ends at the wrist; it turns with the instrument's roll (wrist cameras are
    /// mounted on it).
    pub fn true_world_from_shaft(&self, arm: ArmId) -> Pose {
        let q = self.psms.get(arm).true_q();
        self.model
            .suj_psm
            .get(arm)
            .world_from_rcm(self.suj_true.psm.get(arm))
            * self.model.psm.chain.frames(&six(&q))[3]
    }

    /// The shaft frame in the camera frame as the robot believes it (REPORTED joints).
    pub fn measured_camera_from_shaft(&self, arm: ArmId) -> Pose {
        let q = self.psms.get(arm).measured_q();
        let world_from_shaft = self
            .model
            .suj_psm
            .get(arm)
            .world_from_rcm(self.suj_reported.psm.get(arm))
            * self.model.psm.chain.frames(&six(&q))[3];
        self.reported_world_from_camera().inverse() * world_from_shaft
    }

    /// The TRUE tool frame in the TRUE left camera frame (what the images show).
    pub fn true_camera_from_tool(&self, arm: ArmId) -> Pose {
        self.true_world_from_camera().inverse() * self.true_world_from_tool(arm)
    }

    /// The TRUE jaw angle, radians.
    pub fn true_jaw_rad(&self, arm: ArmId) -> f64 {
        self.psms.get(arm).true_q()[6]
    }

    /// `measured_cp`: the tool in the camera frame from REPORTED joints.
    pub fn measured_camera_from_tool(&self, arm: ArmId) -> Pose {
        let q = self.psms.get(arm).measured_q();
        let world_from_tool =
            self.model
                .world_from_tool(arm, self.suj_reported.psm.get(arm), &six(&q));
        self.reported_world_from_camera().inverse() * world_from_tool
    }

    /// The TRUE position of the tool tip in the true camera frame, metres.
    pub fn true_tip_in_camera(&self, arm: ArmId) -> Point3<f64> {
        Point3::from(self.true_camera_from_tool(arm).translation.vector)
    }

    /// Ground truth placement: puts the tool's TRUE pose at `camera_from_tool` in the TRUE
    /// camera frame (as a person placing the instrument by hand before an experiment).
    pub fn place_tool_true(
        &mut self,
        arm: ArmId,
        camera_from_tool: &Pose,
    ) -> Result<(), RobotError> {
        let rcm_from_tool = self
            .model
            .suj_psm
            .get(arm)
            .world_from_rcm(self.suj_true.psm.get(arm))
            .inverse()
            * self.true_world_from_camera()
            * camera_from_tool;
        let psm = self.psms.get_mut(arm);
        let seed = six(&psm.true_q());
        let solution = self.model.psm.inverse(&rcm_from_tool, &seed);
        if !solution.reached(1e-7, 1e-6) {
            return Err(RobotError::Unreachable {
                arm,
                position_short_m: solution.position_error_m,
                rotation_short_rad: solution.rotation_error_rad,
            });
        }
        for (i, q) in solution.q.iter().enumerate() {
            psm.joints[i].place_output(*q);
        }
        psm.setpoint = None;
        Ok(())
    }

    /// The state as a backend reports it, stamped `measured_at`; drains the arms' messages.
    pub fn state(&mut self, measured_at: Timestamp) -> RobotState {
        let arms = Bimanual::new(ArmId::Psm1, ArmId::Psm2).map(|_, arm| {
            let measured_camera_from_tool = self.measured_camera_from_tool(arm);
            let psm = self.psms.get_mut(arm);
            ArmState {
                measured_camera_from_tool,
                measured_jaw_rad: psm.measured_q()[6],
                setpoint_camera_from_tool: psm.setpoint,
                operating_state: psm.operating_state(),
                is_homed: psm.homed,
                is_busy: psm.is_busy(),
                measured_at,
                errors: std::mem::take(&mut psm.errors),
                warnings: std::mem::take(&mut psm.warnings),
            }
        });
        RobotState {
            arms,
            received_at: measured_at,
            operator_present: None,
        }
    }

    /// Tells the arm that its jaws are closed on an object and cannot close past
    /// `block_rad` (TRUE jaw angle), or that nothing is in the way (`None`).
    pub fn set_jaw_block(&mut self, arm: ArmId, block_rad: Option<f64>) {
        self.psms.get_mut(arm).jaw_block_rad = block_rad;
    }

    /// Raises a fault on an arm (as a motor or encoder fault would).
    pub fn inject_fault(&mut self, arm: ArmId, reason: &str) {
        self.psms
            .get_mut(arm)
            .fault(format!("{}: {reason}", arm.dvrk_name()));
    }

    /// Executes one command. A refusal is returned AND reported on the arm's error list, so
    /// whoever polls the state sees it too.
    pub fn command(&mut self, command: RobotCommand) -> Result<(), BackendError> {
        let arm = command.arm;
        let result = match command.command {
            ArmCommand::Enable => {
                self.psms.get_mut(arm).enable();
                Ok(())
            }
            ArmCommand::Disable => {
                self.psms.get_mut(arm).disable();
                Ok(())
            }
            ArmCommand::Home => self.psms.get_mut(arm).home(),
            ArmCommand::Hold => match self.psms.get(arm).accepts_motion() {
                Ok(()) => {
                    self.psms.get_mut(arm).hold();
                    Ok(())
                }
                Err(e) => Err(e),
            },
            ArmCommand::ServoCp {
                camera_from_tool,
                jaw_rad,
            } => self.servo_cp(arm, &camera_from_tool, jaw_rad),
        };
        result.map_err(|reason| {
            let psm = self.psms.get_mut(arm);
            psm.errors.push(format!(
                "{}: {} refused: {reason}",
                arm.dvrk_name(),
                command.command.name()
            ));
            BackendError::Refused {
                arm,
                command: command.command.name(),
                reason,
            }
        })
    }

    fn servo_cp(
        &mut self,
        arm: ArmId,
        camera_from_tool: &Pose,
        jaw_rad: f64,
    ) -> Result<(), String> {
        self.psms.get(arm).accepts_motion()?;
        if !pose_is_finite(camera_from_tool) {
            return Err("goal pose is not finite".to_owned());
        }
        if !jaw_rad.is_finite() || jaw_rad.abs() > JAW_COMMAND_RANGE_RAD {
            return Err(format!(
                "jaw goal {jaw_rad} rad is out of range (|jaw| ≤ π)"
            ));
        }
        // Interpreted through the REPORTED kinematics, as the real controller does.
        let world_from_rcm = self
            .model
            .suj_psm
            .get(arm)
            .world_from_rcm(self.suj_reported.psm.get(arm));
        let rcm_from_tool =
            world_from_rcm.inverse() * self.reported_world_from_camera() * camera_from_tool;
        let psm = self.psms.get(arm);
        let seed: [f64; 6] = std::array::from_fn(|i| psm.joints[i].goal + psm.offsets[i]);
        let solution = self.model.psm.inverse(&rcm_from_tool, &seed);
        let (jaw_lo, jaw_hi) = self.model.jaw_limits_rad;
        let jaw = jaw_rad.clamp(jaw_lo, jaw_hi);
        let mut warnings = Vec::new();
        if !solution.limited_joints.is_empty() {
            warnings.push(self.limit_warning(arm, &solution));
        }
        if !(jaw_lo..=jaw_hi).contains(&jaw_rad) {
            warnings.push(format!(
                "{}: jaw goal {jaw_rad:.3} rad clipped to its limit {jaw:.3} rad",
                arm.dvrk_name()
            ));
        }
        let psm = self.psms.get_mut(arm);
        let mut goal = [0.0; 7];
        goal[..6].copy_from_slice(&solution.q);
        goal[6] = jaw;
        psm.set_goal_reported(&goal);
        psm.setpoint = Some(*camera_from_tool);
        psm.warnings.extend(warnings);
        Ok(())
    }

    fn limit_warning(&self, arm: ArmId, solution: &IkSolution) -> String {
        let names: Vec<&str> = solution
            .limited_joints
            .iter()
            .map(|i| self.model.psm.chain.links[*i].name.as_str())
            .collect();
        format!(
            "{}: servo_cp clipped at the {} limit; goal missed by {:.1} mm, {:.1}°",
            arm.dvrk_name(),
            names.join(", "),
            solution.position_error_m * 1e3,
            solution.rotation_error_rad.to_degrees()
        )
    }
}

fn six(q: &[f64; 7]) -> [f64; 6] {
    std::array::from_fn(|i| q[i])
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // determinism is asserted bit for bit
mod tests {
    use super::*;
    use crate::dvrk_data::DvrkData;
    use srt_core::frames::translation_distance_m;

    fn robot(preset: ErrorPreset) -> SimRobot {
        let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
        SimRobot::new(model, RobotConfig::with_preset(preset, 3)).unwrap()
    }

    #[test]
    fn bad_configurations_are_refused_naming_the_field() {
        let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
        let mut config = RobotConfig::with_preset(ErrorPreset::Realistic, 3);
        config.step_s = 0.5;
        let e = SimRobot::new(model.clone(), config).err().unwrap();
        assert!(
            matches!(&e, RobotError::Config { field, .. } if field == "step_s"),
            "{e}"
        );
        assert_eq!(e.to_string(), "step_s must be in (0, 0.01] s, got 0.5");
        let mut config = RobotConfig::with_preset(ErrorPreset::Realistic, 3);
        config.errors.suj_noise_std_m = -1.0;
        let e = SimRobot::new(model, config).err().unwrap();
        assert!(
            matches!(&e, RobotError::Config { field, .. } if field == "errors.suj_noise_std_m"),
            "{e}"
        );
        assert!(
            e.to_string().starts_with("errors.suj_noise_std_m must be"),
            "{e}"
        );
    }

    fn run(robot: &mut SimRobot, seconds: f64) {
        for _ in 0..(seconds / robot.config().step_s).round() as usize {
            robot.step();
        }
    }

    fn servo(robot: &mut SimRobot, arm: ArmId, target: Pose) -> Result<(), BackendError> {
        robot.command(RobotCommand {
            arm,
            command: ArmCommand::ServoCp {
                camera_from_tool: target,
                jaw_rad: 0.2,
            },
        })
    }

    #[test]
    fn ideal_robot_reports_the_truth_and_lands_on_target() {
        let mut r = robot(ErrorPreset::Ideal);
        r.enable_and_home();
        let start = r.measured_camera_from_tool(ArmId::Psm1);
        assert!(translation_distance_m(&start, &r.true_camera_from_tool(ArmId::Psm1)) < 1e-12);
        let target = Pose::translation(0.01, -0.005, 0.008) * start;
        servo(&mut r, ArmId::Psm1, target).unwrap();
        run(&mut r, 0.5);
        assert!(translation_distance_m(&target, &r.true_camera_from_tool(ArmId::Psm1)) < 1e-9);
    }

    #[test]
    fn realistic_robot_is_wrong_in_absolute_terms_but_right_in_relative_ones() {
        // Backlash off, to see the set-up joint errors alone.
        let mut config = RobotConfig::with_preset(ErrorPreset::Realistic, 3);
        config.errors.backlash_yaw_pitch_rad = 0.0;
        config.errors.backlash_insertion_m = 0.0;
        config.errors.backlash_wrist_rad = 0.0;
        let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
        let mut r = SimRobot::new(model, config).unwrap();
        r.enable_and_home();
        let arm = ArmId::Psm2;
        let absolute_error = translation_distance_m(
            &r.measured_camera_from_tool(arm),
            &r.true_camera_from_tool(arm),
        );
        assert!(absolute_error > 1e-3, "absolute error {absolute_error} m");
        // A 2 cm relative move lands 2 cm away, within the small rotation and scale error.
        let true_before = r.true_tip_in_camera(arm);
        let target = Pose::translation(0.02, 0.0, 0.0) * r.measured_camera_from_tool(arm);
        servo(&mut r, arm, target).unwrap();
        run(&mut r, 0.5);
        let moved = r.true_tip_in_camera(arm) - true_before;
        let relative_error = (moved - nalgebra::Vector3::new(0.02, 0.0, 0.0)).norm();
        // The set-up joint errors tilt the frame by about a degree, so a 2 cm move is off
        // by a few tenths of a millimetre, far below the absolute error.
        assert!(relative_error < 1e-3, "{moved}");
        assert!(
            relative_error < absolute_error / 3.0,
            "{relative_error} vs {absolute_error}"
        );
    }

    #[test]
    fn commands_to_unready_arms_and_nan_goals_are_refused_visibly() {
        let mut r = robot(ErrorPreset::Realistic);
        let pose = r.measured_camera_from_tool(ArmId::Psm1);
        let e = servo(&mut r, ArmId::Psm1, pose).unwrap_err();
        assert!(e.to_string().contains("disabled"), "{e}");
        let state = r.state(Timestamp::from_nanos(0));
        assert_eq!(state.arms.psm1.errors.len(), 1);
        assert!(state.arms.psm1.errors[0].starts_with("PSM1: servo_cp refused: arm is disabled"));
        // Drained on poll.
        assert!(
            r.state(Timestamp::from_nanos(1))
                .arms
                .psm1
                .errors
                .is_empty()
        );

        r.enable_and_home();
        let mut nan = pose;
        nan.translation.vector.x = f64::NAN;
        let e = servo(&mut r, ArmId::Psm1, nan).unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
        let e = r
            .command(RobotCommand {
                arm: ArmId::Psm2,
                command: ArmCommand::ServoCp {
                    camera_from_tool: pose,
                    jaw_rad: 7.0,
                },
            })
            .unwrap_err();
        assert!(e.to_string().contains("out of range"), "{e}");
    }

    #[test]
    fn goals_beyond_the_insertion_limit_are_clipped_with_a_warning() {
        let mut r = robot(ErrorPreset::Realistic);
        r.enable_and_home();
        let arm = ArmId::Psm1;
        let start = r.measured_camera_from_tool(arm);
        // 15 cm further down the shaft: beyond the 0.24 m insertion limit.
        let shaft = start.rotation * nalgebra::Vector3::z();
        let mut goal = start;
        goal.translation.vector += shaft * 0.15;
        servo(&mut r, arm, goal).unwrap();
        run(&mut r, 1.0);
        let warnings = r.state(Timestamp::from_nanos(0)).arms.psm1.warnings;
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].contains("insertion limit"), "{warnings:?}");
        assert!(r.psm(arm).measured_q()[2] <= 0.24 + 1e-12);
    }

    #[test]
    fn moving_the_set_up_joints_redraws_the_readings() {
        let mut r = robot(ErrorPreset::Realistic);
        let arm = SujArm::Psm(ArmId::Psm1);
        let q = r.suj_true().psm.psm1;
        let before = r.suj_reported().psm.psm1;
        r.move_suj(arm, q).unwrap();
        let after = r.suj_reported().psm.psm1;
        assert_ne!(before, after, "same joints, new noise draw");
        let diff = before
            .iter()
            .zip(&after)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(diff < 0.2f64.to_radians(), "noise only: {diff}");
        let mut q = [0.0; 6];
        q[3] = f64::NAN;
        let e = r.move_suj(arm, q).unwrap_err();
        assert_eq!(e, RobotError::NonFiniteSuj { arm, joint: 3 });
        assert_eq!(e.to_string(), "set-up joint 3 is not finite");
    }

    #[test]
    fn home_tools_hover_over_the_workspace_table() {
        let mut r = robot(ErrorPreset::Ideal);
        r.enable_and_home();
        let workspace_from_world = r.world_from_workspace().inverse();
        for arm in ArmId::ALL {
            let tip =
                workspace_from_world * Point3::from(r.true_world_from_tool(arm).translation.vector);
            assert!(tip.z > 0.015 && tip.z < 0.045, "{arm} tip height {}", tip.z);
            assert!(
                tip.x.abs() < 0.05 && tip.y.abs() < 0.05,
                "{arm} tip at {tip}"
            );
        }
    }

    #[test]
    fn stepping_is_deterministic() {
        let go = || {
            let mut r = robot(ErrorPreset::Realistic);
            r.enable_and_home();
            let target =
                Pose::translation(0.0, 0.01, 0.0) * r.measured_camera_from_tool(ArmId::Psm1);
            servo(&mut r, ArmId::Psm1, target).unwrap();
            run(&mut r, 0.3);
            r.true_camera_from_tool(ArmId::Psm1)
        };
        assert_eq!(go(), go());
    }
}
