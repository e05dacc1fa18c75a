//! Knot tying: a thread comes out of a small mound on the pad (as where a stitch leaves the
//! tissue) and lies on the pad in a U. One arm (the wrapper) picks up its free end; the other
//! (the peg) holds its closed jaws down beside the thread. The wrapper winds the thread once
//! round the peg's jaws (a loop), then lays the end down past the peg so the thread runs under
//! the peg's tips, below the loop. The peg opens, reaches down, grips the thread there (through
//! the loop); the wrapper lets go; the peg rises out of the loop, carrying the thread through
//! it, and pulls the overhand knot tight against the anchor.
//!
//! Success: the thread's knot determinant (closing its ends at infinity) is at least the
//! threshold, 3 for a trefoil (an overhand knot).
//!
//! Status: the expert does not tie the knot yet (0 of 10 seeds). The simulated thread stretches
//! a few per cent under the wrapper's pull (the XPBD chain does not converge to inextensible),
//! so the wrapped thread sags onto the pad and slides under the peg's tips instead of winding
//! round its jaws. The scene, the sequence and the detector are in place; the detector is
//! tested on constructed shapes.

use std::f64::consts::{PI, TAU};

use nalgebra::{Point3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use srt_core::frames::{ArmId, ArmTarget, Bimanual, Pose};
use srt_xpbd::knot_report;

use super::motion::{ArmPlan, Speeds, downward, jitter, pinch_rotation, pose, uniform};
use super::{
    Expert, ExpertObservation, SuccessReport, TaskSpec, other_arm, plan_targets, plans_from,
};
use crate::scene::{ObjectKind, Scene, SceneError};

/// Lays the thread on the pad in a U: from the anchor (uniform in the start box) along the
/// heading (uniform in the yaw range), round a bend, and back beside itself.
pub(crate) fn populate(
    spec: &TaskSpec,
    scene: &mut Scene,
    rng: &mut ChaCha8Rng,
) -> Result<(), SceneError> {
    let Some(thread) = &spec.thread else {
        return Err(SceneError::Build("knot_tying needs a thread".into()));
    };
    let s = &spec.start;
    let x = uniform(
        rng,
        s.center_m[0] - s.half_extents_m[0],
        s.center_m[0] + s.half_extents_m[0],
    );
    let y = uniform(
        rng,
        s.center_m[1] - s.half_extents_m[1],
        s.center_m[1] + s.half_extents_m[1],
    );
    let yaw = uniform(rng, s.yaw_rad[0], s.yaw_rad[1]);
    let z = scene.pad_top_m() + thread.radius_m;
    let u = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    // The thread comes out of the top of a small mound and falls to the pad.
    let top = Point3::new(x, y, z + thread.anchor_height_m);
    // The U bends toward +y of the heading (toward the far side for a heading along +x).
    let n = Vector3::z().cross(&u);
    let anchor = Point3::new(x, y, z);
    let bend_radius = uniform(rng, 0.007, 0.009);
    let leg = uniform(rng, 0.50, 0.56) * (thread.length_m - PI * bend_radius);
    let mut points = vec![top];
    let steps = 40;
    for k in 0..=steps {
        let p = anchor + u * (leg * f64::from(k) / f64::from(steps));
        // Off the mound first.
        if (p - anchor).norm() > 1.5 * thread.anchor_radius_m + thread.radius_m {
            points.push(p);
        }
    }
    let centre = anchor + u * leg + n * bend_radius;
    for k in 1..=steps {
        let a = -PI / 2.0 + PI * f64::from(k) / f64::from(steps);
        points.push(centre + (u * a.cos() + n * a.sin()) * bend_radius);
    }
    let back = thread.length_m - leg - PI * bend_radius;
    let start = anchor + u * leg + n * (2.0 * bend_radius);
    for k in 1..=steps {
        points.push(start - u * (back * f64::from(k) / f64::from(steps)));
    }
    let pad = &spec.scene.pad;
    for p in &points {
        for axis in 0..2 {
            let lo = pad.center_m[axis] - 0.5 * pad.size_m[axis];
            let hi = pad.center_m[axis] + 0.5 * pad.size_m[axis];
            if p[axis] < lo || p[axis] > hi {
                return Err(SceneError::Build(format!(
                    "the thread at ({:.3}, {:.3}) m leaves the pad; shrink the start box or the thread",
                    p.x, p.y
                )));
            }
        }
    }
    scene.add_thread(thread, &points)
}

/// The knot determinant of the thread, ends closed at infinity.
pub(crate) fn success(spec: &TaskSpec, scene: &Scene) -> SuccessReport {
    let Some(rope) = scene.thread() else {
        return SuccessReport::fail("no thread in the scene".into());
    };
    match knot_report(rope.positions()) {
        Ok(r) => SuccessReport {
            success: r.knotted && r.determinant >= spec.success.min_determinant,
            detail: format!(
                "knot determinant {} ({} of {} projections agree, {} crossings)",
                r.determinant,
                r.directions_agreeing,
                r.directions_tried - r.directions_degenerate,
                r.crossings
            ),
        },
        Err(e) => SuccessReport::fail(format!("knot check failed: {e}")),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Start,
    ReachEnd,
    DescendEnd,
    GripEnd,
    Lift,
    Wrap,
    Sweep,
    PegOpen,
    PegDescend,
    PegGrip,
    Release,
    Rise,
    Tighten,
    Done,
}

impl Phase {
    const fn name(self) -> &'static str {
        match self {
            Phase::Start => "start",
            Phase::ReachEnd => "wrapper reaches the end",
            Phase::DescendEnd => "wrapper descends",
            Phase::GripEnd => "wrapper grips the end",
            Phase::Lift => "wrapper lifts, peg takes its post",
            Phase::Wrap => "wrap round the peg",
            Phase::Sweep => "lay the end past the peg",
            Phase::PegOpen => "peg opens",
            Phase::PegDescend => "peg reaches under the loop",
            Phase::PegGrip => "peg grips through the loop",
            Phase::Release => "wrapper lets go",
            Phase::Rise => "peg rises out of the loop",
            Phase::Tighten => "pull tight",
            Phase::Done => "done",
        }
    }
}

/// Per-demonstration choices.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Choices {
    /// The peg's post: distance from the anchor, m.
    post_distance_m: f64,
    /// Its offset beside the taut thread, m.
    post_offset_m: f64,
    /// Height of the peg's jaw tips above the pad, m.
    post_tip_height_m: f64,
    /// Turns of the wrap.
    turns: f64,
    /// Radius the wrap ends at, m.
    end_radius_m: f64,
    /// Slack kept in the wrapped thread, m.
    slack_m: f64,
    /// Height of the loop above the peg's tips, m.
    loop_above_tips_m: f64,
    /// Radius of the sweep past the peg, m.
    sweep_radius_m: f64,
    /// Angle of the sweep, rad.
    sweep_rad: f64,
    /// Pickup approach tilt, rad.
    tilt_rad: f64,
    /// Pickup grasp distance from the jaw tips, m.
    tip_inset_m: f64,
    /// How far the peg rises out of the loop, m.
    rise_m: f64,
    /// How far the peg pulls to tighten, m.
    pull_m: f64,
}

/// The scripted expert of the knot.
#[derive(Debug, Clone)]
pub struct KnotTyingExpert {
    spec: TaskSpec,
    rng: ChaCha8Rng,
    speeds: Speeds,
    choices: Choices,
    plans: Option<Bimanual<ArmPlan>>,
    phase: Phase,
    phase_start_s: f64,
    wrapper: Option<ArmId>,
    /// Particle the wrapper grips.
    end: usize,
    /// The thread's length from the anchor to the wrapper's grip, m.
    wrapped_length_m: f64,
    /// Direction the thread is pulled out along from the anchor.
    pull_dir: Vector3<f64>,
    /// +1: the wrap turns counter-clockwise seen from above.
    sense: f64,
    post: Point3<f64>,
    attempts: u32,
    /// Whether the wrap is skipped (a near miss: the end is laid past the peg with no loop).
    skip_wrap: bool,
    done: bool,
}

/// Radius of the closed jaws as the thread wraps them, m (half-diagonal plus the thread).
const JAW_WRAP_RADIUS_M: f64 = 0.0023;

impl KnotTyingExpert {
    /// The expert for `spec`, its demonstration varied by `seed`.
    pub fn new(spec: &TaskSpec, seed: u64) -> KnotTyingExpert {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4e07_0000_0000_0004);
        let speeds = Speeds::draw(&spec.expert, &mut rng);
        let choices = Choices {
            post_distance_m: uniform(&mut rng, 0.024, 0.028),
            post_offset_m: uniform(&mut rng, 0.0025, 0.0035),
            post_tip_height_m: uniform(&mut rng, 0.0028, 0.0035),
            turns: uniform(&mut rng, 1.05, 1.2),
            end_radius_m: uniform(&mut rng, 0.009, 0.011),
            slack_m: uniform(&mut rng, 0.0, 0.001),
            loop_above_tips_m: uniform(&mut rng, 0.004, 0.0055),
            sweep_radius_m: uniform(&mut rng, 0.011, 0.013),
            sweep_rad: uniform(&mut rng, 2.6, 3.0),
            tilt_rad: uniform(&mut rng, 0.05, 0.2),
            tip_inset_m: uniform(&mut rng, 0.0006, 0.0009),
            rise_m: uniform(&mut rng, 0.022, 0.028),
            pull_m: uniform(&mut rng, 0.012, 0.016),
        };
        KnotTyingExpert {
            spec: spec.clone(),
            rng,
            speeds,
            choices,
            plans: None,
            phase: Phase::Start,
            phase_start_s: 0.0,
            wrapper: None,
            end: 0,
            wrapped_length_m: 0.0,
            pull_dir: Vector3::x(),
            sense: 1.0,
            post: Point3::origin(),
            attempts: 0,
            skip_wrap: false,
            done: false,
        }
    }

    /// The same expert, except that it never wraps (a near miss: no loop, no knot).
    #[must_use]
    pub fn without_wrap(mut self) -> KnotTyingExpert {
        self.skip_wrap = true;
        self
    }

    fn enter(&mut self, phase: Phase, now_s: f64) {
        self.phase = phase;
        self.phase_start_s = now_s;
    }

    /// A pinch of the thread at particle `i` approached along `approach`: grasp pose and the
    /// pose `back_m` before it along the approach (or above it).
    fn pinch(
        &mut self,
        obs: &ExpertObservation<'_>,
        arm: ArmId,
        i: usize,
        approach: Option<Vector3<f64>>,
    ) -> Option<(Pose, Pose)> {
        let rope = obs.scene.thread()?;
        let p = rope.positions();
        let g = p[i];
        let t = (p[(i + 1).min(p.len() - 1)] - p[i.saturating_sub(1)]).normalize();
        let current = obs.workspace_from_tool(arm);
        let natural = current.rotation * Vector3::z();
        let along = if t.dot(&natural) >= 0.0 { t } else { -t };
        let approach = approach.unwrap_or_else(|| downward(&along, self.choices.tilt_rad));
        let rotation = pinch_rotation(&t, &approach, &current.rotation);
        let ins = &obs.scene.instrument().spec;
        let depth = ins.jaw_length_m - self.choices.tip_inset_m;
        let origin = g - approach * depth;
        let hover = origin
            + Vector3::z() * self.spec.expert.hover_m
            + jitter(&mut self.rng, self.spec.expert.waypoint_jitter_m);
        Some((pose(&origin, rotation), pose(&hover, rotation)))
    }

    /// Plans the wrap: the gripped particle, the pull direction, the post and the sense.
    fn plan_wrap(&mut self, obs: &ExpertObservation<'_>) -> Option<()> {
        let rope = obs.scene.thread()?;
        let anchor = obs.scene.thread_anchor()?;
        let c = self.choices;
        let count = rope.particle_count();
        let p = rope.positions();
        self.end = count.saturating_sub(5);
        self.wrapped_length_m = self.end as f64 * rope.segment_length_m();
        // Pulled out along the thread's first leg.
        let seg = rope.segment_length_m();
        let ahead = p[((c.post_distance_m / seg).round() as usize).min(count - 1)];
        self.pull_dir = Vector3::new(ahead.x - anchor.x, ahead.y - anchor.y, 0.0)
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::x);
        // The peg stands on the side the thread bends to (where the end lies).
        let end = p[count - 1];
        let side = self
            .pull_dir
            .cross(&Vector3::new(end.x - anchor.x, end.y - anchor.y, 0.0))
            .z;
        self.sense = if side < 0.0 { -1.0 } else { 1.0 };
        let n = Vector3::z().cross(&self.pull_dir) * self.sense;
        let post = anchor + self.pull_dir * c.post_distance_m + n * c.post_offset_m;
        self.post = Point3::new(post.x, post.y, obs.scene.pad_top_m());
        Some(())
    }

    /// The peg at its post: jaws closed and down, hinge axis across the pull direction, tips
    /// at the post height.
    fn post_pose(&self, obs: &ExpertObservation<'_>, peg: ArmId) -> Pose {
        let current = obs.workspace_from_tool(peg);
        let ins = &obs.scene.instrument().spec;
        let natural = current.rotation * Vector3::z();
        let z = downward(&natural, 0.08);
        let rotation = pinch_rotation(&self.pull_dir, &z, &current.rotation);
        let tips = Point3::new(
            self.post.x,
            self.post.y,
            obs.scene.pad_top_m() + self.choices.post_tip_height_m,
        );
        pose(&(tips - z * ins.jaw_length_m), rotation)
    }

    /// The wrap's geometry.
    fn geometry(&self, obs: &ExpertObservation<'_>) -> Option<WrapGeometry> {
        let anchor = obs.scene.thread_anchor()?;
        let e1 = self.pull_dir;
        let e2 = Vector3::z().cross(&e1) * self.sense;
        let to_anchor = anchor - self.post;
        let a2 = Vector2::new(to_anchor.dot(&e1), to_anchor.dot(&e2));
        let r = JAW_WRAP_RADIUS_M;
        let d = a2.norm();
        Some(WrapGeometry {
            a2,
            d,
            r,
            alpha_in: a2.y.atan2(a2.x) + (r / d).clamp(-1.0, 1.0).acos(),
            ring_height_m: self.choices.post_tip_height_m + self.choices.loop_above_tips_m
                - (anchor.z - obs.scene.pad_top_m()),
            e1,
            e2,
        })
    }

    /// The wrapper's tool path round the peg: a spiral that keeps the thread from the anchor
    /// just straight as the loop takes it up, then down to the pad and round past the peg so
    /// the thread from the loop runs under the peg's tips.
    fn wrap_path(
        &self,
        obs: &ExpertObservation<'_>,
        wrapper: ArmId,
    ) -> Option<(Vec<Pose>, Vec<Pose>)> {
        let anchor = obs.scene.thread_anchor()?;
        let g = self.geometry(obs)?;
        let c = self.choices;
        let length = self.wrapped_length_m - c.slack_m;
        let rotation = obs.workspace_from_tool(wrapper).rotation;
        let ins = &obs.scene.instrument().spec;
        let z = rotation * Vector3::z();
        let depth = ins.jaw_length_m - c.tip_inset_m;
        let at = |theta: f64, rho: f64, height: f64| {
            let p = self.post + (g.e1 * theta.cos() + g.e2 * theta.sin()) * rho;
            pose(&(Point3::new(p.x, p.y, height) - z * depth), rotation)
        };
        let theta1 = TAU * c.turns;
        let n = (72.0 * c.turns).ceil() as usize;
        let mut wrap = Vec::with_capacity(n + 1);
        let mut last_rho = c.end_radius_m;
        let mut last_h = 0.0;
        for k in 0..=n {
            let theta = theta1 * k as f64 / n as f64;
            let rho = g.radius_for(theta, length).max(c.end_radius_m);
            let (_, h) = g.unwrapped(theta, rho);
            last_rho = rho;
            last_h = anchor.z + h;
            wrap.push(at(theta, rho, last_h));
        }
        // Down to the pad and round past the peg, below its tips.
        let pad = obs.scene.pad_top_m();
        let low = pad
            + ins.jaw_length_m.min(0.0)
            + obs.scene.thread().map_or(0.0006, |t| t.radius_m())
            + 0.0003;
        let m = 24;
        let mut sweep = Vec::with_capacity(m + 2);
        for k in 0..=m {
            let f = k as f64 / m as f64;
            let theta = theta1 + c.sweep_rad * f;
            let rho = last_rho + (c.sweep_radius_m - last_rho) * f.min(0.3) / 0.3;
            let height = last_h + (low - last_h) * (f / 0.3).min(1.0);
            sweep.push(at(theta, rho, height));
        }
        let out = theta1 + c.sweep_rad;
        sweep.push(at(out, c.sweep_radius_m + 0.004, low));
        Some((wrap, sweep))
    }

    /// The thread particle nearest below the peg's tips, under the loop.
    fn under_tips(&self, obs: &ExpertObservation<'_>, peg: ArmId) -> Option<usize> {
        let rope = obs.scene.thread()?;
        let ins = &obs.scene.instrument().spec;
        let tool = obs.workspace_from_tool(peg);
        let tips = tool * Point3::new(0.0, 0.0, ins.jaw_length_m);
        let p = rope.positions();
        let (lo, hi) = (2, self.end.saturating_sub(1));
        (lo..hi).filter(|i| p[*i].z < tips.z).min_by(|a, b| {
            let da = Vector2::new(p[*a].x - tips.x, p[*a].y - tips.y).norm();
            let db = Vector2::new(p[*b].x - tips.x, p[*b].y - tips.y).norm();
            da.total_cmp(&db)
        })
    }
}

/// The thread's path from the anchor round the peg's jaws (a vertical cylinder) to the
/// wrapper, in the post's frame (e1 along the pull direction, e2 so that the wrap turns from
/// e1 toward e2).
#[derive(Debug, Clone, Copy)]
struct WrapGeometry {
    /// The anchor, post frame (horizontal), m.
    a2: Vector2<f64>,
    /// Its distance from the post's axis, m.
    d: f64,
    /// The jaws' radius as the thread wraps them, m.
    r: f64,
    /// Angle where the thread from the anchor meets the jaws, rad.
    alpha_in: f64,
    /// Height of the loop above the anchor, m.
    ring_height_m: f64,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
}

impl WrapGeometry {
    /// The thread length from the anchor to a point at radius `rho`, angle `theta`, and the
    /// height above the anchor that point must be at for the loop to sit at `ring_height_m`
    /// with the thread straight.
    fn unwrapped(&self, theta: f64, rho: f64) -> (f64, f64) {
        let r = self.r;
        let alpha_out = theta - (r / rho).clamp(-1.0, 1.0).acos();
        let wrap = alpha_out - self.alpha_in;
        let straight = if wrap > 0.0 {
            (self.d * self.d - r * r).max(0.0).sqrt() + (rho * rho - r * r).max(0.0).sqrt()
        } else {
            (Vector2::new(rho * theta.cos(), rho * theta.sin()) - self.a2).norm()
        };
        let to_post = (self.d * self.d - r * r).max(1e-12).sqrt();
        let h = (self.ring_height_m * straight / to_post).min(0.03);
        ((straight * straight + h * h).sqrt() + r * wrap.max(0.0), h)
    }

    /// The radius at angle `theta` where the thread of `length` is just straight.
    fn radius_for(&self, theta: f64, length: f64) -> f64 {
        let (mut lo, mut hi) = (self.r + 0.0005, 0.05);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if self.unwrapped(theta, mid).0 > length {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        lo
    }
}

impl Expert for KnotTyingExpert {
    fn act(&mut self, obs: &ExpertObservation<'_>) -> Bimanual<ArmTarget> {
        let now = obs.time_s;
        let mut plans = self.plans.take().unwrap_or_else(|| plans_from(obs));
        let e = self.spec.expert.clone();
        let wrapper = match self.wrapper {
            Some(a) => a,
            None => {
                // The arm on the side of the thread's free end picks it up.
                let x = obs
                    .scene
                    .thread()
                    .and_then(|r| r.positions().last().copied())
                    .map_or(0.0, |p| p.x);
                let arm = if x >= 0.0 { ArmId::Psm1 } else { ArmId::Psm2 };
                self.wrapper = Some(arm);
                arm
            }
        };
        let peg = other_arm(wrapper);
        let sp = self.speeds;
        let elapsed = now - self.phase_start_s;
        let end = self.end;
        match self.phase {
            Phase::Start => {
                if self.plan_wrap(obs).is_some() {
                    if let Some((_, hover)) = self.pinch(obs, wrapper, self.end, None) {
                        plans.get_mut(wrapper).move_to(hover, e.open_jaw_rad, &sp);
                    }
                    self.enter(Phase::ReachEnd, now);
                }
            }
            Phase::ReachEnd => {
                if plans.get(wrapper).idle() {
                    if let Some((grasp, _)) = self.pinch(obs, wrapper, end, None) {
                        plans
                            .get_mut(wrapper)
                            .move_to(grasp, e.open_jaw_rad, &sp.scaled(0.5));
                        plans.get_mut(wrapper).wait(e.pause_s);
                    }
                    self.enter(Phase::DescendEnd, now);
                }
            }
            Phase::DescendEnd => {
                if plans.get(wrapper).idle() {
                    let p = plans.get(wrapper).end_pose();
                    plans.get_mut(wrapper).move_to(p, e.grip_jaw_rad, &sp);
                    self.enter(Phase::GripEnd, now);
                }
            }
            Phase::GripEnd => {
                if obs.scene.held_by(wrapper) == Some(ObjectKind::Thread)
                    && plans.get(wrapper).idle()
                {
                    let p = plans.get(wrapper).end_pose();
                    let up = pose(
                        &Point3::from(p.translation.vector + Vector3::z() * 0.01),
                        p.rotation,
                    );
                    plans.get_mut(wrapper).move_to(up, e.grip_jaw_rad, &sp);
                    if let Some((wrap, _)) = self.wrap_path(obs, wrapper)
                        && let Some(first) = wrap.first()
                    {
                        plans.get_mut(wrapper).move_to(*first, e.grip_jaw_rad, &sp);
                    }
                    let post = self.post_pose(obs, peg);
                    let above = pose(
                        &Point3::from(post.translation.vector + Vector3::z() * 0.01),
                        post.rotation,
                    );
                    plans.get_mut(peg).move_to(above, 0.0, &sp);
                    plans.get_mut(peg).move_to(post, 0.0, &sp.scaled(0.6));
                    self.enter(Phase::Lift, now);
                } else if plans.get(wrapper).idle() && elapsed > e.grasp_timeout_s {
                    self.attempts += 1;
                    let p = plans.get(wrapper).end_pose();
                    plans.get_mut(wrapper).move_to(p, e.open_jaw_rad, &sp);
                    self.enter(
                        if self.attempts > 3 {
                            Phase::Done
                        } else {
                            Phase::ReachEnd
                        },
                        now,
                    );
                }
            }
            Phase::Lift => {
                if plans.get(wrapper).idle() && plans.get(peg).idle() {
                    if let Some((wrap, sweep)) = self.wrap_path(obs, wrapper) {
                        if !self.skip_wrap {
                            plans
                                .get_mut(wrapper)
                                .follow(&wrap, e.grip_jaw_rad, &sp.scaled(0.8));
                        }
                        plans
                            .get_mut(wrapper)
                            .follow(&sweep, e.grip_jaw_rad, &sp.scaled(0.6));
                    }
                    self.enter(Phase::Wrap, now);
                }
            }
            Phase::Wrap => {
                if plans.get(wrapper).idle() {
                    self.enter(Phase::Sweep, now);
                }
            }
            Phase::Sweep => {
                let p = plans.get(peg).end_pose();
                plans.get_mut(peg).move_to(p, e.open_jaw_rad, &sp);
                self.enter(Phase::PegOpen, now);
            }
            Phase::PegOpen => {
                if plans.get(peg).idle() {
                    if let Some(i) = self.under_tips(obs, peg) {
                        let z = plans.get(peg).end_pose().rotation * Vector3::z();
                        if let Some((grasp, _)) = self.pinch(obs, peg, i, Some(z)) {
                            plans
                                .get_mut(peg)
                                .move_to(grasp, e.open_jaw_rad, &sp.scaled(0.4));
                            plans.get_mut(peg).wait(e.pause_s);
                        }
                    }
                    self.enter(Phase::PegDescend, now);
                }
            }
            Phase::PegDescend => {
                if plans.get(peg).idle() {
                    let p = plans.get(peg).end_pose();
                    plans.get_mut(peg).move_to(p, e.grip_jaw_rad, &sp);
                    self.enter(Phase::PegGrip, now);
                }
            }
            Phase::PegGrip => {
                if obs.scene.held_by(peg) == Some(ObjectKind::Thread) && plans.get(peg).idle() {
                    let p = plans.get(wrapper).end_pose();
                    plans.get_mut(wrapper).move_to(p, e.open_jaw_rad, &sp);
                    let back = pose(
                        &Point3::from(p.translation.vector + Vector3::z() * 0.015),
                        p.rotation,
                    );
                    plans.get_mut(wrapper).move_to(back, e.open_jaw_rad, &sp);
                    self.enter(Phase::Release, now);
                } else if plans.get(peg).idle() && elapsed > e.grasp_timeout_s {
                    self.attempts += 1;
                    let p = plans.get(peg).end_pose();
                    plans.get_mut(peg).move_to(p, e.open_jaw_rad, &sp);
                    self.enter(
                        if self.attempts > 3 {
                            Phase::Done
                        } else {
                            Phase::PegOpen
                        },
                        now,
                    );
                }
            }
            Phase::Release => {
                if plans.get(wrapper).idle() {
                    let q = plans.get(peg).end_pose();
                    let up = pose(
                        &Point3::from(q.translation.vector + Vector3::z() * self.choices.rise_m),
                        q.rotation,
                    );
                    plans
                        .get_mut(peg)
                        .move_to(up, e.grip_jaw_rad, &sp.scaled(0.6));
                    self.enter(Phase::Rise, now);
                }
            }
            Phase::Rise => {
                if plans.get(peg).idle() {
                    let q = plans.get(peg).end_pose();
                    let away = self.pull_dir * self.choices.pull_m
                        + Vector3::z() * (0.3 * self.choices.pull_m);
                    plans.get_mut(peg).move_to(
                        pose(&Point3::from(q.translation.vector + away), q.rotation),
                        e.grip_jaw_rad,
                        &sp.scaled(0.4),
                    );
                    plans.get_mut(peg).wait(e.pause_s + 0.3);
                    self.enter(Phase::Tighten, now);
                }
            }
            Phase::Tighten => {
                if plans.get(peg).idle() {
                    self.enter(Phase::Done, now);
                }
            }
            Phase::Done => {
                if plans.get(peg).idle() && plans.get(wrapper).idle() {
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
