//! Tissue lift: a tissue flap lies on the pad, its far edge glued down; one arm pinches its
//! free corner and lifts it.
//!
//! Success: an arm holds the sheet within reach of the corner, and the corner is raised by
//! the threshold above where it lay.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use srt_core::frames::{ArmId, ArmTarget, Bimanual, Pose};

use super::motion::{ArmPlan, Speeds, downward, jitter, pinch_rotation, pose, uniform};
use super::{
    Expert, ExpertObservation, SuccessReport, TaskSpec, after_miss, plan_targets, plans_from,
};
use crate::scene::{ObjectKind, PadSpec, Scene, SceneError, TissueSpec};

/// Checks that every start the spec allows keeps the flap on the pad (the corners of the
/// start box at both ends of the yaw range).
pub(crate) fn check_fits(spec: &TaskSpec) -> Result<(), String> {
    let Some(tissue) = &spec.tissue else {
        return Ok(());
    };
    let s = &spec.start;
    let pad = &spec.scene.pad;
    for (dx, dy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        for yaw in [s.yaw_rad[0], s.yaw_rad[1]] {
            let corner = Point3::new(
                s.center_m[0] + dx * s.half_extents_m[0],
                s.center_m[1] + dy * s.half_extents_m[1],
                0.0,
            );
            if let Some(c) = off_pad(tissue, pad, &corner, yaw) {
                return Err(format!(
                    "a flap with its corner at ({:.3}, {:.3}) m and heading {yaw} rad reaches ({:.3}, {:.3}) m, off the pad",
                    corner.x, corner.y, c.x, c.y
                ));
            }
        }
    }
    Ok(())
}

/// The flap's centre for its grasp corner at `corner` and heading `yaw`.
fn flap_centre(
    tissue: &TissueSpec,
    corner: &Point3<f64>,
    yaw: f64,
) -> (Point3<f64>, UnitQuaternion<f64>) {
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let half = Vector3::new(0.5 * tissue.size_m[0], 0.5 * tissue.size_m[1], 0.0);
    (corner + rotation * half, rotation)
}

/// A corner of the flap that lies off the pad, if any.
fn off_pad(
    tissue: &TissueSpec,
    pad: &PadSpec,
    corner: &Point3<f64>,
    yaw: f64,
) -> Option<Point3<f64>> {
    let (centre, rotation) = flap_centre(tissue, corner, yaw);
    let half = Vector3::new(0.5 * tissue.size_m[0], 0.5 * tissue.size_m[1], 0.0);
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .into_iter()
        .map(|(sx, sy)| centre + rotation * Vector3::new(sx * half.x, sy * half.y, 0.0))
        .find(|c| {
            (0..2).any(|axis| {
                let lo = pad.center_m[axis] - 0.5 * pad.size_m[axis];
                let hi = pad.center_m[axis] + 0.5 * pad.size_m[axis];
                c[axis] < lo - 1e-9 || c[axis] > hi + 1e-9
            })
        })
}

/// Lays the flap on the pad with its free corner uniformly in the start box and its heading
/// uniformly in the yaw range.
pub(crate) fn populate(
    spec: &TaskSpec,
    scene: &mut Scene,
    rng: &mut ChaCha8Rng,
) -> Result<(), SceneError> {
    let Some(tissue) = &spec.tissue else {
        return Err(SceneError::Build("tissue_lift needs a tissue".into()));
    };
    let (x, y, yaw) = spec.start.sample(rng);
    let corner = Point3::new(x, y, scene.pad_top_m() + 0.5 * tissue.thickness_m);
    if let Some(c) = off_pad(tissue, &spec.scene.pad, &corner, yaw) {
        return Err(SceneError::Build(format!(
            "the tissue's corner at ({:.3}, {:.3}) m leaves the pad; shrink start.half_extents_m or the tissue",
            c.x, c.y
        )));
    }
    let (centre, rotation) = flap_centre(tissue, &corner, yaw);
    scene.add_tissue(tissue, &pose(&centre, rotation))
}

/// Held near the corner, and the corner raised by the threshold.
pub(crate) fn success(spec: &TaskSpec, scene: &Scene) -> SuccessReport {
    let (Some(pad), Some((corner, rest))) = (scene.tissue(), scene.tissue_corner()) else {
        return SuccessReport::fail("no tissue in the scene".into());
    };
    let p = pad.positions();
    let now = p[corner];
    let raised = now.z - rest.z;
    let holder = scene.holder_of(ObjectKind::Tissue);
    let reach = holder.map(|arm| {
        scene
            .held_particles(arm)
            .iter()
            .map(|i| (p[*i] - now).norm())
            .fold(f64::INFINITY, f64::min)
    });
    let held_at_corner = reach.is_some_and(|d| d <= spec.success.corner_reach_m);
    let detail = format!(
        "corner raised {:.1} mm (threshold {:.1}), held by {holder:?}{}",
        raised * 1e3,
        spec.success.lift_threshold_m * 1e3,
        reach.map_or(String::new(), |d| format!(
            " {:.1} mm from the corner",
            d * 1e3
        ))
    );
    SuccessReport {
        success: held_at_corner && raised >= spec.success.lift_threshold_m,
        detail,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Start,
    Reach,
    Descend,
    Grip,
    Lift,
    Done,
}

impl Phase {
    const fn name(self) -> &'static str {
        match self {
            Phase::Start => "start",
            Phase::Reach => "reach the corner",
            Phase::Descend => "descend",
            Phase::Grip => "grip",
            Phase::Lift => "lift",
            Phase::Done => "done",
        }
    }
}

/// The scripted expert of the tissue lift.
#[derive(Debug, Clone)]
pub struct TissueLiftExpert {
    spec: TaskSpec,
    rng: ChaCha8Rng,
    speeds: Speeds,
    plans: Option<Bimanual<ArmPlan>>,
    phase: Phase,
    phase_start_s: f64,
    arm: Option<ArmId>,
    tilt_rad: f64,
    inset_m: f64,
    clearance_m: f64,
    lift_m: f64,
    pull_m: f64,
    hover_m: f64,
    attempts: u32,
    done: bool,
}

impl TissueLiftExpert {
    /// The expert for `spec`, its demonstration varied by `seed`.
    pub fn new(spec: &TaskSpec, seed: u64) -> TissueLiftExpert {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7155_0000_0000_0003);
        let speeds = Speeds::draw(&spec.expert, &mut rng);
        let e = &spec.expert;
        TissueLiftExpert {
            tilt_rad: uniform(&mut rng, 0.1, 0.3),
            inset_m: uniform(&mut rng, 0.0, 0.001),
            clearance_m: uniform(&mut rng, 0.0003, 0.0006),
            lift_m: e.lift_m * uniform(&mut rng, 0.95, 1.2),
            pull_m: uniform(&mut rng, 0.0, 0.006),
            hover_m: e.hover_m * uniform(&mut rng, 0.8, 1.2),
            spec: spec.clone(),
            rng,
            speeds,
            plans: None,
            phase: Phase::Start,
            phase_start_s: 0.0,
            arm: None,
            attempts: 0,
            done: false,
        }
    }

    /// The same expert lifting only `lift_m` (for near misses below the threshold).
    #[must_use]
    pub fn with_lift(mut self, lift_m: f64) -> TissueLiftExpert {
        self.lift_m = lift_m;
        self
    }

    fn enter(&mut self, phase: Phase, now_s: f64) {
        self.phase = phase;
        self.phase_start_s = now_s;
    }

    /// The pinch pose at the corner and the hover pose above it.
    fn pinch(&mut self, obs: &ExpertObservation<'_>, arm: ArmId) -> Option<(Pose, Pose)> {
        let pad = obs.scene.tissue()?;
        let (corner, _) = obs.scene.tissue_corner()?;
        let p = pad.positions();
        let g = p[corner];
        let (nx, ny) = pad.grid_dims();
        let centre = p[(ny / 2) * nx + nx / 2];
        let inward = Vector3::new(centre.x - g.x, centre.y - g.y, 0.0).normalize();
        let current = obs.workspace_from_tool(arm);
        let natural = current.rotation * Vector3::z();
        let along = if inward.dot(&natural) >= 0.0 {
            inward
        } else {
            -inward
        };
        let approach = downward(&along, self.tilt_rad);
        let rotation = pinch_rotation(&inward, &approach, &current.rotation);
        let ins = &obs.scene.instrument().spec;
        let pad_top = obs.scene.pad_top_m();
        // The tips just clear the pad beside the corner.
        let above = g.z - pad_top - self.clearance_m - 0.5 * ins.jaw_width_m * self.tilt_rad.sin();
        let depth = ins.jaw_length_m - above.max(0.0) / self.tilt_rad.cos();
        let target = g + inward * self.inset_m;
        let origin = target - approach * depth;
        let hover = origin
            + Vector3::z() * self.hover_m
            + jitter(&mut self.rng, self.spec.expert.waypoint_jitter_m);
        Some((pose(&origin, rotation), pose(&hover, rotation)))
    }
}

impl Expert for TissueLiftExpert {
    fn act(&mut self, obs: &ExpertObservation<'_>) -> Bimanual<ArmTarget> {
        let now = obs.time_s;
        let mut plans = self.plans.take().unwrap_or_else(|| plans_from(obs));
        let e = self.spec.expert.clone();
        let arm = match self.arm {
            Some(a) => a,
            None => {
                let x = obs.scene.tissue_corner().map_or(0.0, |(_, p)| p.x);
                let a = if x >= 0.0 { ArmId::Psm1 } else { ArmId::Psm2 };
                self.arm = Some(a);
                a
            }
        };
        let sp = self.speeds;
        let elapsed = now - self.phase_start_s;
        match self.phase {
            Phase::Start => {
                if let Some((_, hover)) = self.pinch(obs, arm) {
                    plans.get_mut(arm).move_to(hover, e.open_jaw_rad, &sp);
                    self.enter(Phase::Reach, now);
                }
            }
            Phase::Reach => {
                if plans.get(arm).idle() {
                    if let Some((grasp, _)) = self.pinch(obs, arm) {
                        plans.get_mut(arm).approach_grasp(grasp, &e, &sp);
                    }
                    self.enter(Phase::Descend, now);
                }
            }
            Phase::Descend => {
                if plans.get(arm).idle() {
                    plans.get_mut(arm).close_jaw(&e, &sp);
                    self.enter(Phase::Grip, now);
                }
            }
            Phase::Grip => {
                if obs.scene.held_by(arm) == Some(ObjectKind::Tissue) && plans.get(arm).idle() {
                    let p = plans.get(arm).end_pose();
                    let away = {
                        let z = p.rotation * Vector3::z();
                        -Vector3::new(z.x, z.y, 0.0)
                            .try_normalize(1e-9)
                            .unwrap_or_else(Vector3::zeros)
                    };
                    let up = p.translation.vector + Vector3::z() * self.lift_m + away * self.pull_m;
                    plans.get_mut(arm).wait(e.pause_s);
                    plans.get_mut(arm).move_to(
                        pose(&Point3::from(up), p.rotation),
                        e.grip_jaw_rad,
                        &sp.scaled(0.7),
                    );
                    plans.get_mut(arm).wait(e.pause_s + 0.3);
                    self.enter(Phase::Lift, now);
                } else if plans.get(arm).idle() && elapsed > e.grasp_timeout_s {
                    self.attempts += 1;
                    plans.get_mut(arm).open_jaw(&e, &sp);
                    plans.get_mut(arm).rise(self.hover_m, e.open_jaw_rad, &sp);
                    self.inset_m = uniform(&mut self.rng, 0.0, 0.001);
                    self.enter(after_miss(self.attempts, Phase::Reach, Phase::Done), now);
                }
            }
            Phase::Lift => {
                if plans.get(arm).idle() {
                    self.enter(Phase::Done, now);
                }
            }
            Phase::Done => {
                if plans.get(arm).idle() {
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
