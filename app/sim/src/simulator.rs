//! The whole simulation: the robot (TRUE and REPORTED kinematics) driving the instruments in
//! a task's physical scene, and headless episodes of an expert.

use srt_core::backend::{ArmCommand, RobotCommand};
use srt_core::frames::{ArmId, Bimanual, Pose};
use srt_core::time::Timestamp;
use thiserror::Error;

use crate::dvrk_data::DvrkData;
use crate::model::RobotModel;
use crate::robot::{RobotConfig, RobotError, SimRobot};
use crate::scene::{Scene, SceneError, ToolState};
use crate::tasks::{Expert, ExpertObservation, SuccessReport, TaskSpec, try_build_scene};

/// Why a simulator could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimulatorError {
    /// The kinematic data did not load.
    #[error("kinematic data: {0}")]
    Data(String),
    /// The robot configuration was refused.
    #[error("robot configuration: {0}")]
    Robot(RobotError),
    /// The scene could not be built.
    #[error(transparent)]
    Scene(#[from] SceneError),
}

/// The robot and the scene, stepped together at the robot's fixed step. A clone steps exactly
/// as the original would (the stepping is deterministic), which is what lets an expert
/// rehearse a move before making it.
#[derive(Debug, Clone)]
pub struct Simulator {
    robot: SimRobot,
    scene: Scene,
    spec: TaskSpec,
    seed: u64,
    /// Scene steps since the last reset.
    steps: u64,
}

impl Simulator {
    /// A robot with the project's kinematic data and `robot_config`, enabled and homed, over
    /// the task's scene randomized by `seed`.
    pub fn new(
        robot_config: RobotConfig,
        spec: &TaskSpec,
        seed: u64,
    ) -> Result<Simulator, SimulatorError> {
        let data = DvrkData::load_default().map_err(|e| SimulatorError::Data(e.to_string()))?;
        Simulator::with_model(RobotModel::from_data(&data), robot_config, spec, seed)
    }

    /// As [`Simulator::new`], with a given robot model.
    pub fn with_model(
        model: RobotModel,
        robot_config: RobotConfig,
        spec: &TaskSpec,
        seed: u64,
    ) -> Result<Simulator, SimulatorError> {
        let mut robot = SimRobot::new(model, robot_config).map_err(SimulatorError::Robot)?;
        robot.enable_and_home();
        let scene = try_build_scene(spec, seed)?;
        let mut sim = Simulator {
            robot,
            scene,
            spec: spec.clone(),
            seed,
            steps: 0,
        };
        sim.settle();
        Ok(sim)
    }

    /// Lets the scene come to rest around the homed tools before anything moves (objects
    /// were laid down, not dropped, so this is short).
    fn settle(&mut self) {
        let tools = self.tool_states();
        let dt = self.robot.config().step_s;
        let n = (0.2 / dt).ceil() as usize;
        for _ in 0..n {
            self.scene.step(dt, &tools);
        }
        self.scene.restart_clock();
        self.steps = 0;
    }

    /// Re-randomizes the scene with `seed` and re-homes the robot.
    pub fn reset(&mut self, seed: u64) -> Result<(), SimulatorError> {
        self.robot.enable_and_home();
        self.scene = try_build_scene(&self.spec, seed)?;
        self.seed = seed;
        self.settle();
        Ok(())
    }

    /// One fixed step: the robot, then the scene with the TRUE instrument states.
    pub fn step(&mut self) {
        self.robot.step();
        let tools = self.tool_states();
        self.scene.step(self.robot.config().step_s, &tools);
        // A held object stops the jaw; the robot's measured jaw angle shows it.
        for arm in ArmId::ALL {
            let block = self.scene.jaw_blocked_rad(arm);
            self.robot.set_jaw_block(arm, block);
        }
        self.steps += 1;
    }

    /// The TRUE instrument states in the workspace frame.
    pub fn tool_states(&self) -> Bimanual<ToolState> {
        let workspace_from_world = self.robot.world_from_workspace().inverse();
        Bimanual::new(ArmId::Psm1, ArmId::Psm2).map(|_, arm| ToolState {
            workspace_from_tool: workspace_from_world * self.robot.true_world_from_tool(arm),
            workspace_from_shaft: workspace_from_world * self.robot.true_world_from_shaft(arm),
            jaw_rad: self.robot.true_jaw_rad(arm),
        })
    }

    /// The workspace in the TRUE camera frame.
    pub fn camera_from_workspace(&self) -> Pose {
        self.robot.true_world_from_camera().inverse() * self.robot.world_from_workspace()
    }

    /// What an expert sees now.
    pub fn observation(&self) -> ExpertObservation<'_> {
        let r = &self.robot;
        ExpertObservation {
            time_s: self.scene.time_s(),
            measured_camera_from_tool: Bimanual::new(ArmId::Psm1, ArmId::Psm2)
                .map(|_, a| r.measured_camera_from_tool(a)),
            measured_jaw_rad: Bimanual::new(ArmId::Psm1, ArmId::Psm2)
                .map(|_, a| r.psm(a).measured_q()[6]),
            true_camera_from_tool: Bimanual::new(ArmId::Psm1, ArmId::Psm2)
                .map(|_, a| r.true_camera_from_tool(a)),
            true_jaw_rad: Bimanual::new(ArmId::Psm1, ArmId::Psm2).map(|_, a| r.true_jaw_rad(a)),
            camera_from_workspace: self.camera_from_workspace(),
            scene: &self.scene,
            simulator: Some(self),
        }
    }

    /// The robot.
    pub fn robot(&self) -> &SimRobot {
        &self.robot
    }

    /// The robot, to command.
    pub fn robot_mut(&mut self) -> &mut SimRobot {
        &mut self.robot
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The scene, mutably (for tests that set up states).
    pub fn scene_mut(&mut self) -> &mut Scene {
        &mut self.scene
    }

    /// The task.
    pub fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    /// The seed of the current scene.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Time since the last reset, s.
    pub fn time_s(&self) -> f64 {
        self.scene.time_s()
    }

    /// Steps since the last reset.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The task's success detector on the current state.
    pub fn success(&self) -> SuccessReport {
        self.spec.success(&self.scene)
    }
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeOutcome {
    /// The detector's verdict at the end.
    pub success: bool,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Simulation steps.
    pub steps: u64,
    /// The detector's detail at the end.
    pub final_detail: String,
    /// The expert's phase at the end.
    pub final_phase: &'static str,
    /// Whether the expert said it was done (else the time ran out).
    pub expert_finished: bool,
    /// Warnings and errors the robot raised (joint limits, refused commands).
    pub robot_messages: Vec<String>,
}

/// Runs `expert` from the current state until it is done or `max_duration_s` passes: its
/// targets go to the robot as `servo_cp` every `control_period_s`, the simulation steps in
/// between, headless and as fast as it can.
pub fn run_episode(
    sim: &mut Simulator,
    expert: &mut dyn Expert,
    control_period_s: f64,
    max_duration_s: f64,
) -> EpisodeOutcome {
    let step_s = sim.robot().config().step_s;
    let per_tick = ((control_period_s / step_s).round() as u64).max(1);
    let start_s = sim.time_s();
    let mut messages = Vec::new();
    let mut finished = false;
    while sim.time_s() - start_s < max_duration_s {
        if expert.finished() {
            finished = true;
            break;
        }
        let targets = expert.act(&sim.observation());
        for (arm, target) in targets.iter() {
            let command = RobotCommand {
                arm,
                command: ArmCommand::ServoCp {
                    camera_from_tool: target.camera_from_tool,
                    jaw_rad: target.jaw_rad,
                },
            };
            // A refusal is also on the arm's error list, collected below.
            let _ = sim.robot_mut().command(command);
        }
        for _ in 0..per_tick {
            sim.step();
        }
        let state = sim.robot_mut().state(Timestamp::from_nanos(0));
        for (_, arm) in state.arms.iter() {
            messages.extend(arm.errors.iter().cloned());
            messages.extend(arm.warnings.iter().cloned());
        }
    }
    let report = sim.success();
    EpisodeOutcome {
        success: report.success,
        duration_s: sim.time_s() - start_s,
        steps: sim.steps(),
        final_detail: report.detail,
        final_phase: expert.phase(),
        expert_finished: finished || expert.finished(),
        robot_messages: messages,
    }
}
