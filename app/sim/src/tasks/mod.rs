//! The three tasks: their randomized start states, honest success detectors and scripted
//! experts.
//!
//! - [`Task::TissueLift`]: grasp the free corner of a tissue flap and lift it.
//! - [`Task::NeedleHandover`]: pick a curved needle off the pad, turn it, hand it to the other
//!   arm.
//! - [`Task::KnotTying`]: wrap the thread around the other instrument, which grasps it and
//!   pulls it through the loop: an overhand knot.
//!
//! Detectors read the physical state only (particle positions, the grasp constraints the
//! physics holds, the rope's knot determinant), never an expert's bookkeeping. Experts know
//! the TRUE state but command through the REPORTED kinematics, as a policy would, correcting
//! each tick with the relative motion still to make ([`motion::corrected_goal`]). An expert
//! may also [`rehearse`] on a copy of the simulator before it moves: the knot expert does, to
//! pick a wrap that ties.

pub mod knot_tying;
pub mod motion;
pub mod needle_handover;
pub mod spec;
pub mod tissue_lift;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, Pose};

use crate::scene::Scene;
use motion::{ArmPlan, corrected_goal};
pub use spec::{ExpertSpec, StartSpec, SuccessSpec, TaskSpec, default_scene_dir};

/// The built-in tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Grasp a tissue corner and lift it.
    TissueLift,
    /// Pick up a needle and hand it to the other arm.
    NeedleHandover,
    /// Tie an overhand knot in an anchored thread.
    KnotTying,
}

impl Task {
    /// Every task.
    pub const ALL: [Task; 3] = [Task::TissueLift, Task::NeedleHandover, Task::KnotTying];

    /// Stable name, as in files and datasets.
    pub const fn id(self) -> &'static str {
        match self {
            Task::TissueLift => "tissue_lift",
            Task::NeedleHandover => "needle_handover",
            Task::KnotTying => "knot_tying",
        }
    }

    /// Human-readable name.
    pub const fn label(self) -> &'static str {
        match self {
            Task::TissueLift => "Tissue lift",
            Task::NeedleHandover => "Needle pickup and handover",
            Task::KnotTying => "Knot tying",
        }
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.id())
    }
}

impl std::str::FromStr for Task {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Task::ALL.into_iter().find(|t| t.id() == s).ok_or_else(|| {
            format!("unknown task {s:?}; expected tissue_lift, needle_handover or knot_tying")
        })
    }
}

/// A success detector's verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct SuccessReport {
    /// Whether the task is done.
    pub success: bool,
    /// What the detector measured.
    pub detail: String,
}

impl SuccessReport {
    fn fail(detail: String) -> SuccessReport {
        SuccessReport {
            success: false,
            detail,
        }
    }
}

/// Builds the task's scene with its randomized start state; the same seed gives the same
/// scene. A spec that passed [`TaskSpec::validate`] always builds; otherwise the scene is
/// returned without its object and reports the problem through [`success`].
pub fn build_scene(spec: &TaskSpec, seed: u64) -> Scene {
    match try_build_scene(spec, seed) {
        Ok(scene) => scene,
        Err(e) => {
            let mut scene = Scene::new(&spec.scene);
            scene.set_problem(e.to_string());
            scene
        }
    }
}

/// [`build_scene`], with the failure as an error.
pub fn try_build_scene(spec: &TaskSpec, seed: u64) -> Result<Scene, crate::scene::SceneError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5ce7_e000_0000_0001);
    let mut scene = Scene::new(&spec.scene);
    match spec.task {
        Task::TissueLift => tissue_lift::populate(spec, &mut scene, &mut rng)?,
        Task::NeedleHandover => needle_handover::populate(spec, &mut scene, &mut rng)?,
        Task::KnotTying => knot_tying::populate(spec, &mut scene, &mut rng)?,
    }
    Ok(scene)
}

/// The task's success detector, from the physical state of `scene`.
pub fn success(spec: &TaskSpec, scene: &Scene) -> SuccessReport {
    if let Some(problem) = scene.problem() {
        return SuccessReport::fail(format!("scene problem: {problem}"));
    }
    match spec.task {
        Task::TissueLift => tissue_lift::success(spec, scene),
        Task::NeedleHandover => needle_handover::success(spec, scene),
        Task::KnotTying => knot_tying::success(spec, scene),
    }
}

impl TaskSpec {
    /// This task's success detector on `scene`.
    pub fn success(&self, scene: &Scene) -> SuccessReport {
        success(self, scene)
    }
}

/// What an expert sees each control tick.
#[derive(Debug, Clone, Copy)]
pub struct ExpertObservation<'a> {
    /// Time since the episode started, s.
    pub time_s: f64,
    /// `measured_cp` of each arm (REPORTED kinematics).
    pub measured_camera_from_tool: Bimanual<Pose>,
    /// Measured jaw angles, rad.
    pub measured_jaw_rad: Bimanual<f64>,
    /// TRUE tool poses in the TRUE camera frame (ground truth).
    pub true_camera_from_tool: Bimanual<Pose>,
    /// TRUE jaw angles, rad.
    pub true_jaw_rad: Bimanual<f64>,
    /// The workspace in the TRUE camera frame.
    pub camera_from_workspace: Pose,
    /// The scene (ground truth).
    pub scene: &'a Scene,
    /// The whole simulator, when the expert runs on one: an expert may rehearse a move on a
    /// copy of it (a copy steps exactly as the original, see [`rehearse`]) and then make the
    /// move that worked. `None` where only the scene is at hand.
    pub simulator: Option<&'a crate::simulator::Simulator>,
}

impl ExpertObservation<'_> {
    /// The TRUE tool pose of `arm` in the workspace.
    pub fn workspace_from_tool(&self, arm: ArmId) -> Pose {
        self.camera_from_workspace.inverse() * self.true_camera_from_tool.get(arm)
    }
}

/// A scripted demonstrator.
pub trait Expert: Send {
    /// The next `servo_cp` goals (camera frame, REPORTED kinematics) and jaw angles.
    fn act(&mut self, obs: &ExpertObservation<'_>) -> Bimanual<ArmTarget>;
    /// The phase it is in, for logs.
    fn phase(&self) -> &'static str;
    /// Whether it has nothing left to do.
    fn finished(&self) -> bool;
}

/// The task's scripted expert, its demonstration varied by `seed` (approach, speeds,
/// waypoints, grasp points).
pub fn expert_for(spec: &TaskSpec, seed: u64) -> Box<dyn Expert> {
    match spec.task {
        Task::TissueLift => Box::new(tissue_lift::TissueLiftExpert::new(spec, seed)),
        Task::NeedleHandover => Box::new(needle_handover::NeedleHandoverExpert::new(spec, seed)),
        Task::KnotTying => Box::new(knot_tying::KnotTyingExpert::new(spec, seed)),
    }
}

/// What `expert`, in its current state, would do from the simulator's current state: a copy
/// of the simulator runs it headless at `control_period_s` until it is done or
/// `max_duration_s` passes. The copy steps exactly as the original does, so the outcome is
/// the one the real run will have if the expert is then driven at the same period.
pub fn rehearse(
    simulator: &crate::simulator::Simulator,
    expert: &mut dyn Expert,
    control_period_s: f64,
    max_duration_s: f64,
) -> crate::simulator::EpisodeOutcome {
    let mut copy = simulator.clone();
    crate::simulator::run_episode(&mut copy, expert, control_period_s, max_duration_s)
}

/// Both arms' plans turned into corrected `servo_cp` goals at `obs.time_s`.
pub fn plan_targets(
    plans: &mut Bimanual<ArmPlan>,
    obs: &ExpertObservation<'_>,
) -> Bimanual<ArmTarget> {
    Bimanual::new(ArmId::Psm1, ArmId::Psm2).map(|_, arm| {
        let (workspace_from_tool, jaw) = plans.get_mut(arm).update(obs.time_s);
        corrected_goal(
            obs.measured_camera_from_tool.get(arm),
            obs.true_camera_from_tool.get(arm),
            &(obs.camera_from_workspace * workspace_from_tool),
            jaw,
        )
    })
}

/// Plans resting where the TRUE tools are now.
pub fn plans_from(obs: &ExpertObservation<'_>) -> Bimanual<ArmPlan> {
    Bimanual::new(ArmId::Psm1, ArmId::Psm2)
        .map(|_, arm| ArmPlan::new(obs.workspace_from_tool(arm), *obs.true_jaw_rad.get(arm)))
}

/// Missed grasps an expert retries before it gives up.
const MAX_GRASP_ATTEMPTS: u32 = 3;

/// The phase after a missed grasp, the `attempts`-th: `retry` while attempts are left, else
/// `give_up`.
pub(crate) fn after_miss<P>(attempts: u32, retry: P, give_up: P) -> P {
    if attempts > MAX_GRASP_ATTEMPTS {
        give_up
    } else {
        retry
    }
}

/// An expert that holds both tools where they are (for testing that detectors are honest).
#[derive(Debug, Clone)]
pub struct HoldStill {
    duration_s: f64,
    plans: Option<Bimanual<ArmPlan>>,
    done: bool,
}

impl HoldStill {
    /// Holds still for `duration_s`.
    pub fn new(duration_s: f64) -> HoldStill {
        HoldStill {
            duration_s,
            plans: None,
            done: false,
        }
    }
}

impl Expert for HoldStill {
    fn act(&mut self, obs: &ExpertObservation<'_>) -> Bimanual<ArmTarget> {
        let plans = self.plans.get_or_insert_with(|| plans_from(obs));
        self.done = obs.time_s >= self.duration_s;
        plan_targets(plans, obs)
    }

    fn phase(&self) -> &'static str {
        "hold still"
    }

    fn finished(&self) -> bool {
        self.done
    }
}

/// The other arm.
pub const fn other_arm(arm: ArmId) -> ArmId {
    match arm {
        ArmId::Psm1 => ArmId::Psm2,
        ArmId::Psm2 => ArmId::Psm1,
    }
}
