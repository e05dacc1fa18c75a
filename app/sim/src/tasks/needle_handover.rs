//! Needle pickup and handover: one arm picks the curved needle off the pad, lifts and turns
//! it, the other arm grasps its far end, the first lets go.
//!
//! Success: exactly one arm holds the needle, it is not the arm that first picked it up (so
//! the first has released it), and the needle is clear of the pad.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use srt_core::frames::{ArmId, ArmTarget, Bimanual, Pose};

use super::motion::{ArmPlan, Speeds, downward, jitter, pinch_rotation, pose, uniform};
use super::{
    Expert, ExpertObservation, SuccessReport, TaskSpec, after_miss, other_arm, plan_targets,
    plans_from,
};
use crate::scene::{ObjectKind, Scene, SceneError};

/// Places the needle flat on the pad, its arc centre uniformly in the start box, its heading
/// uniformly in the yaw range.
pub(crate) fn populate(
    spec: &TaskSpec,
    scene: &mut Scene,
    rng: &mut ChaCha8Rng,
) -> Result<(), SceneError> {
    let Some(needle) = &spec.needle else {
        return Err(SceneError::Build("needle_handover needs a needle".into()));
    };
    let (x, y, yaw) = spec.start.sample(rng);
    let z = scene.pad_top_m() + needle.wire_radius_m;
    let workspace_from_needle = pose(
        &Point3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    scene.add_needle(needle, &workspace_from_needle);
    Ok(())
}

/// Held by exactly one arm, which is not the one that first grasped it, clear of the pad.
pub(crate) fn success(spec: &TaskSpec, scene: &Scene) -> SuccessReport {
    let Some((geometry, workspace_from_needle)) = scene.needle() else {
        return SuccessReport::fail("no needle in the scene".into());
    };
    let holders: Vec<ArmId> = ArmId::ALL
        .into_iter()
        .filter(|a| scene.held_by(*a) == Some(ObjectKind::Needle))
        .collect();
    let first = scene.first_holder(ObjectKind::Needle);
    let lowest = (0..=32)
        .map(|k| {
            let phi = geometry.arc_rad * f64::from(k) / 32.0;
            geometry.workspace_point(&workspace_from_needle, phi).z - geometry.wire_radius_m
        })
        .fold(f64::INFINITY, f64::min);
    let clearance = lowest - scene.pad_top_m();
    let detail = format!(
        "held by {holders:?}, first grasped by {first:?}, clearance above the pad {:.1} mm",
        clearance * 1e3
    );
    let success = holders.len() == 1
        && first.is_some_and(|f| f != holders[0])
        && clearance >= spec.success.needle_clearance_m;
    SuccessReport { success, detail }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Start,
    Reach,
    Descend,
    Grip,
    Lift,
    Offer,
    Insert,
    Grip2,
    Release,
    Retract,
    Done,
}

impl Phase {
    const fn name(self) -> &'static str {
        match self {
            Phase::Start => "start",
            Phase::Reach => "reach the needle",
            Phase::Descend => "descend",
            Phase::Grip => "grip",
            Phase::Lift => "lift and turn",
            Phase::Offer => "second arm approaches",
            Phase::Insert => "second arm reaches the wire",
            Phase::Grip2 => "second arm grips",
            Phase::Release => "first arm releases",
            Phase::Retract => "first arm retracts",
            Phase::Done => "done",
        }
    }
}

/// Per-demonstration choices.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Choices {
    /// Where along the arc each arm grasps, as a fraction of the arc.
    first_fraction: f64,
    second_fraction: f64,
    /// Tilt of the pickup approach from vertical, rad.
    pickup_tilt_rad: f64,
    /// How far the pickup grasp is from the jaw tips, m.
    tip_inset_m: f64,
    /// Turn of the needle about the vertical after lifting, rad.
    turn_rad: f64,
    /// Lift height, m.
    lift_m: f64,
    /// Hover height, m.
    hover_m: f64,
    /// Second arm's approach: how much it leans toward straight down (0 = its own axis).
    second_down: f64,
    /// Second arm's grasp depth in the jaws, as a fraction of the jaw length.
    second_depth: f64,
    /// Stand-off of the second approach, m.
    standoff_m: f64,
}

/// The scripted expert of the needle handover.
#[derive(Debug, Clone)]
pub struct NeedleHandoverExpert {
    spec: TaskSpec,
    rng: ChaCha8Rng,
    speeds: Speeds,
    choices: Choices,
    plans: Option<Bimanual<ArmPlan>>,
    phase: Phase,
    phase_start_s: f64,
    first: Option<ArmId>,
    attempts: u32,
    release: bool,
    done: bool,
}

impl NeedleHandoverExpert {
    /// The expert for `spec`, its demonstration varied by `seed`.
    pub fn new(spec: &TaskSpec, seed: u64) -> NeedleHandoverExpert {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xe4e7_0000_0000_0002);
        let speeds = Speeds::draw(&spec.expert, &mut rng);
        let e = &spec.expert;
        let choices = Choices {
            first_fraction: uniform(&mut rng, 0.15, 0.3),
            second_fraction: uniform(&mut rng, 0.7, 0.85),
            pickup_tilt_rad: uniform(&mut rng, 0.05, 0.2),
            tip_inset_m: uniform(&mut rng, 0.0006, 0.0009),
            turn_rad: uniform(&mut rng, -0.5, 0.5),
            lift_m: e.lift_m * uniform(&mut rng, 0.85, 1.15),
            hover_m: e.hover_m * uniform(&mut rng, 0.8, 1.2),
            second_down: uniform(&mut rng, 0.3, 0.7),
            second_depth: uniform(&mut rng, 0.5, 0.65),
            standoff_m: uniform(&mut rng, 0.008, 0.012),
        };
        NeedleHandoverExpert {
            spec: spec.clone(),
            rng,
            speeds,
            choices,
            plans: None,
            phase: Phase::Start,
            phase_start_s: 0.0,
            first: spec.expert.first_arm,
            attempts: 0,
            release: true,
            done: false,
        }
    }

    /// The same expert, except that the first arm never lets go (a near miss: both hold).
    #[must_use]
    pub fn without_release(mut self) -> NeedleHandoverExpert {
        self.release = false;
        self
    }

    fn enter(&mut self, phase: Phase, now_s: f64) {
        self.phase = phase;
        self.phase_start_s = now_s;
    }

    /// The pickup grasp: pose and hover pose of the first arm.
    fn pickup(&mut self, obs: &ExpertObservation<'_>, first: ArmId) -> Option<(Pose, Pose)> {
        let (geometry, workspace_from_needle) = obs.scene.needle()?;
        let phi = geometry.arc_rad * self.choices.first_fraction;
        let g = geometry.workspace_point(&workspace_from_needle, phi);
        let t = workspace_from_needle.rotation * geometry.tangent(phi);
        let current = obs.workspace_from_tool(first);
        let natural = current.rotation * Vector3::z();
        let along = if t.dot(&natural) >= 0.0 { t } else { -t };
        let tilt = self.choices.pickup_tilt_rad;
        let approach = downward(&along, tilt);
        let rotation = pinch_rotation(&t, &approach, &current.rotation);
        let ins = &obs.scene.instrument().spec;
        // The closed jaws' tips press a little into the soft pad around the wire.
        let depth = ins.jaw_length_m - self.choices.tip_inset_m;
        let origin = g - approach * depth;
        let grasp = pose(&origin, rotation);
        let hover_origin = origin
            + Vector3::z() * self.choices.hover_m
            + jitter(&mut self.rng, self.spec.expert.waypoint_jitter_m);
        Some((grasp, pose(&hover_origin, rotation)))
    }

    /// The second grasp on the lifted needle: pose and stand-off pose of the receiving arm.
    fn offer(&mut self, obs: &ExpertObservation<'_>, second: ArmId) -> Option<(Pose, Pose)> {
        let (geometry, workspace_from_needle) = obs.scene.needle()?;
        let phi = geometry.arc_rad * self.choices.second_fraction;
        let g = geometry.workspace_point(&workspace_from_needle, phi);
        let t = workspace_from_needle.rotation * geometry.tangent(phi);
        let current = obs.workspace_from_tool(second);
        let own = current.rotation * Vector3::z();
        let mut approach = (own * (1.0 - self.choices.second_down)
            - Vector3::z() * self.choices.second_down)
            .normalize();
        // Not along the wire: the faces must straddle it.
        approach -= t * (0.7 * approach.dot(&t));
        let approach = approach.normalize();
        let rotation = pinch_rotation(&t, &approach, &current.rotation);
        let ins = &obs.scene.instrument().spec;
        let origin = g - approach * (ins.jaw_length_m * self.choices.second_depth);
        let standoff = origin - approach * self.choices.standoff_m
            + jitter(&mut self.rng, self.spec.expert.waypoint_jitter_m);
        Some((pose(&origin, rotation), pose(&standoff, rotation)))
    }
}

impl Expert for NeedleHandoverExpert {
    fn act(&mut self, obs: &ExpertObservation<'_>) -> Bimanual<ArmTarget> {
        let now = obs.time_s;
        let mut plans = self.plans.take().unwrap_or_else(|| plans_from(obs));
        let e = self.spec.expert.clone();
        let first = match self.first {
            Some(a) => a,
            None => {
                // The arm on the needle's side picks it up.
                let x = obs.scene.needle().map_or(0.0, |(_, p)| p.translation.x);
                let arm = if x >= 0.0 { ArmId::Psm1 } else { ArmId::Psm2 };
                self.first = Some(arm);
                arm
            }
        };
        let second = other_arm(first);
        let sp = self.speeds;
        let elapsed = now - self.phase_start_s;
        match self.phase {
            Phase::Start => {
                if let Some((_, hover)) = self.pickup(obs, first) {
                    plans.get_mut(first).move_to(hover, e.open_jaw_rad, &sp);
                    self.enter(Phase::Reach, now);
                }
            }
            Phase::Reach => {
                if plans.get(first).idle() {
                    if let Some((grasp, _)) = self.pickup(obs, first) {
                        plans.get_mut(first).approach_grasp(grasp, &e, &sp);
                    }
                    self.enter(Phase::Descend, now);
                }
            }
            Phase::Descend => {
                if plans.get(first).idle() {
                    plans.get_mut(first).close_jaw(&e, &sp);
                    self.enter(Phase::Grip, now);
                }
            }
            Phase::Grip => {
                if obs.scene.held_by(first) == Some(ObjectKind::Needle) && plans.get(first).idle() {
                    let p = plans.get(first).end_pose();
                    let up = p.translation.vector + Vector3::z() * self.choices.lift_m;
                    let turn =
                        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.choices.turn_rad);
                    let lifted = pose(&Point3::from(up), turn * p.rotation);
                    plans.get_mut(first).wait(e.pause_s);
                    plans.get_mut(first).move_to(lifted, e.grip_jaw_rad, &sp);
                    self.enter(Phase::Lift, now);
                } else if plans.get(first).idle() && elapsed > e.grasp_timeout_s {
                    // Missed: open, back up and try again from the needle's new pose.
                    self.attempts += 1;
                    plans.get_mut(first).open_jaw(&e, &sp);
                    plans
                        .get_mut(first)
                        .rise(self.choices.hover_m, e.open_jaw_rad, &sp);
                    self.choices.tip_inset_m = uniform(&mut self.rng, 0.0006, 0.0009);
                    self.enter(after_miss(self.attempts, Phase::Reach, Phase::Done), now);
                }
            }
            Phase::Lift => {
                if plans.get(first).idle() {
                    if let Some((_, standoff)) = self.offer(obs, second) {
                        plans.get_mut(second).move_to(standoff, e.open_jaw_rad, &sp);
                    }
                    self.enter(Phase::Offer, now);
                }
            }
            Phase::Offer => {
                if plans.get(second).idle() {
                    if let Some((grasp, _)) = self.offer(obs, second) {
                        plans.get_mut(second).approach_grasp(grasp, &e, &sp);
                    }
                    self.enter(Phase::Insert, now);
                }
            }
            Phase::Insert => {
                if plans.get(second).idle() {
                    plans.get_mut(second).close_jaw(&e, &sp);
                    self.enter(Phase::Grip2, now);
                }
            }
            Phase::Grip2 => {
                if obs.scene.held_by(second) == Some(ObjectKind::Needle) && plans.get(second).idle()
                {
                    plans.get_mut(first).wait(e.pause_s);
                    if self.release {
                        plans.get_mut(first).open_jaw(&e, &sp);
                    }
                    self.enter(Phase::Release, now);
                } else if plans.get(second).idle() && elapsed > e.grasp_timeout_s {
                    self.attempts += 1;
                    if let Some((_, standoff)) = self.offer(obs, second) {
                        plans.get_mut(second).open_jaw(&e, &sp);
                        plans.get_mut(second).move_to(standoff, e.open_jaw_rad, &sp);
                    }
                    self.enter(after_miss(self.attempts, Phase::Offer, Phase::Done), now);
                }
            }
            Phase::Release => {
                let released = obs.scene.held_by(first) != Some(ObjectKind::Needle);
                if plans.get(first).idle() && !self.release {
                    // The near miss keeps both grips: nothing more to do.
                    self.enter(Phase::Done, now);
                } else if plans.get(first).idle() && released {
                    let p = plans.get(first).end_pose();
                    let z = p.rotation * Vector3::z();
                    let back = p.translation.vector - z * 0.012 + Vector3::z() * 0.008;
                    let jaw = plans.get(first).end_jaw_rad();
                    plans
                        .get_mut(first)
                        .move_to(pose(&Point3::from(back), p.rotation), jaw, &sp);
                    let q = plans.get(second).end_pose();
                    let up = q.translation.vector + Vector3::z() * 0.005;
                    plans.get_mut(second).move_to(
                        pose(&Point3::from(up), q.rotation),
                        e.grip_jaw_rad,
                        &sp,
                    );
                    self.enter(Phase::Retract, now);
                }
            }
            Phase::Retract => {
                if plans.get(first).idle() && plans.get(second).idle() {
                    plans.get_mut(first).wait(e.pause_s);
                    self.enter(Phase::Done, now);
                }
            }
            Phase::Done => {
                if plans.get(first).idle() && plans.get(second).idle() {
                    self.done = true;
                }
            }
        }
        let targets = plan_targets(&mut plans, obs);
        self.plans = Some(plans);
        targets
    }

    fn phase(&self) -> &'static str {
        self.phase.name()
    }

    fn finished(&self) -> bool {
        self.done
    }
}
