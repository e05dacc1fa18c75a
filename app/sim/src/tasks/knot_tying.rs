//! Knot tying: a thread comes out of a small mound on the pad (as where a stitch leaves the
//! tissue) and lies on the pad in a U. One arm (the peg) picks up the free end and holds it
//! beside the thread's first leg, its jaws tilted down and away from the anchor (so the
//! thread from the anchor pulls a loop up the jaws, not off their tips). The other (the
//! wrapper) grips the thread part way along and winds it round the peg's jaws on a spiral
//! that keeps the thread from the anchor just straight (a loop that climbs toward the
//! wrapper's grip), while the peg rolls its jaws a little against the wrap; then it pulls the
//! loop along the jaws toward their tips; the peg draws back along its jaws out of the loop,
//! carrying the end through it, and pulls the end away: an overhand knot. (Passing the end through a loop that climbs from the standing part toward
//! the grip gives a trefoil; checked on constructed polylines while designing.)
//!
//! Success: the thread's knot determinant (closing its ends at infinity) is at least the
//! threshold, 3 for a trefoil (an overhand knot).
//!
//! Before it wraps, the expert rehearses: it runs the rest of the demonstration on a copy of
//! the simulator (which steps exactly as the original, see [`super::rehearse`]) with each
//! wrap of [`WRAPS`] in turn (the peg's roll and the loop's height), and makes the first one
//! that ties. Which wrap ties differs from start to start, and nothing measured so far tells
//! beforehand (below). Without a simulator to rehearse on, it makes [`DRAWN_WRAP`].
//!
//! Success rates (realistic preset): with rehearsal 60 of seeds 0-59 (the list was chosen on
//! seeds 0-19; 40 of 40 on 20-59), 10 of 10 uncalibrated; without it 12 of 20, 38 of 60.
//!
//! Why a wrap ties or not (measured over the second to fifth sessions; diagnostics on the
//! branch `knot-instrument-tie-wip`):
//! - Every wrap loops the thread round the jaws (1.4-1.6 turns). What decides the knot is the
//!   piece of thread between the wrapper's grip and the peg's grip on the end: the end is held
//!   on the jaw axis and the wrapper orbits it, so that piece winds round the jaws with the
//!   loop (240-360 degrees), slack, in the loop's stretch of the jaws. Which of the two lies on
//!   the wrist side where they cross decides the knot; seeds 1 and 2 differ only in that.
//! - The outcome is set when the loop closes: the strip, the draw-back and the pull do not
//!   change it. The knot determinant with the end continued back along the peg's axis, read
//!   at the end of the wrap (seeds 0-39, one wrap each), is 3 or more in 18 seeds, 16 of
//!   which tie, and 1 in 21, 7 of which tie too: a hint, not a predictor.
//! - On constructed coils (a helix round the jaws, the end drawn back along the axis), a loop
//!   ties only if its turns advance from the tips toward the wrist and it has at least 1.25
//!   turns; the sense of the wrap does not matter.
//! - The peg rolling its jaws against the wrap, 0.25 rad per radian of the orbit, ties 38 of
//!   60 against 18 of 60 without; the optimum is sharp and not understood. Raising the loop
//!   1 mm ties 14 of 20 against 12 of 20. The other single changes tried lost or did not
//!   help: tilt 0.6-1.0 rad, draw-back 15-30 mm, ±0.1-0.2 turns, other spiral starts, ±2 mm
//!   of slack, a larger end radius (3-9 mm more, with the grip moved to match), a sphere-like
//!   orbit, rolls after the wrap, a deeper grip of the end, the opposite sense, 32 rope
//!   substeps, redoing the wrap after a failed pull (1 of 8 rescued).
//! - An instrument tie with a handover (the peg's jaws empty during the wrap, then taking the
//!   end from the wrapper) tied 3-4 of 20: a loop let go springs off the tips, and bringing
//!   the end to the tips from the wrist side costs about 10 mm of thread.

use std::f64::consts::{PI, TAU};

use nalgebra::{Point3, Unit, UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use srt_core::frames::{ArmId, ArmTarget, Bimanual, Pose};
use srt_xpbd::knot_report;

use super::motion::{ArmPlan, Speeds, downward, jitter, pinch_rotation, pose, uniform};
use super::{
    Expert, ExpertObservation, SuccessReport, TaskSpec, after_miss, other_arm, plan_targets,
    plans_from, rehearse,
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
    let (x, y, yaw) = spec.start.sample(rng);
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
    Post,
    ReachMiddle,
    DescendMiddle,
    GripMiddle,
    Lift,
    Wrap,
    Strip,
    Pull,
    Done,
}

impl Phase {
    const fn name(self) -> &'static str {
        match self {
            Phase::Start => "start",
            Phase::ReachEnd => "peg reaches the end",
            Phase::DescendEnd => "peg descends",
            Phase::GripEnd => "peg grips the end",
            Phase::Post => "peg lifts the end to its post",
            Phase::ReachMiddle => "wrapper reaches the thread",
            Phase::DescendMiddle => "wrapper descends",
            Phase::GripMiddle => "wrapper grips the thread",
            Phase::Lift => "wrapper lifts the thread",
            Phase::Wrap => "wrap round the peg",
            Phase::Strip => "strip the loop off over the end",
            Phase::Pull => "pull tight",
            Phase::Done => "done",
        }
    }
}

/// Per-demonstration choices.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Choices {
    /// The peg's post: distance from the anchor along the thread's heading, m.
    post_distance_m: f64,
    /// Its offset across the heading, toward the end's side, m.
    post_offset_m: f64,
    /// Height of the peg's jaw tips above the pad at the post, m.
    post_tip_height_m: f64,
    /// Slack kept in the thread from the anchor to the wrapper's grip, m.
    slack_m: f64,
    /// Radius the wrapper's spiral round the peg's axis ends at, m.
    end_radius_m: f64,
    /// Height of the loop above the peg's tips, m.
    loop_above_tips_m: f64,
    /// Turns of the wrap.
    turns: f64,
    /// How far out the wrapper pulls to strip the loop, m (radius from the post).
    strip_radius_m: f64,
    /// How far below the tips it pulls, m.
    strip_below_tips_m: f64,
    /// Pickup approach tilt, rad.
    tilt_rad: f64,
    /// Pickup grasp distance from the jaw tips, m.
    tip_inset_m: f64,
    /// How far the peg pulls the knot tight, m.
    pull_m: f64,
}

/// Radius of the closed jaws as the thread wraps them, m (half-diagonal plus the thread).
const JAW_WRAP_RADIUS_M: f64 = 0.0023;

/// Angle the wrapper's spiral starts at (from the heading, against the wrap's sense), rad:
/// the thread from the anchor then passes beside the peg's jaws, not over them.
const SPIRAL_START_RAD: f64 = -0.6;

/// Tilt of the peg's jaws from straight down, toward the heading (away from the anchor), rad:
/// the thread from the anchor then pulls the loop up the jaws, not off their tips.
const PEG_TILT_RAD: f64 = 0.8;

/// One way to make the wrap.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Wrap {
    /// How far the peg rolls its jaws about their axis per radian the wrapper goes round, rad
    /// (negative: against the wrap).
    roll_per_rad: f64,
    /// Added to the drawn height of the loop above the peg's tips, m.
    raise_m: f64,
}

impl Wrap {
    const fn new(roll_per_rad: f64, raise_m: f64) -> Wrap {
        Wrap {
            roll_per_rad,
            raise_m,
        }
    }
}

/// The wrap made without rehearsal, and the one planned up to the wrap: the roll that ties
/// most often alone, at the drawn height (12 of seeds 0-19, 38 of 0-59).
const DRAWN_WRAP: Wrap = Wrap::new(-0.25, 0.0);

/// The wraps the expert rehearses, in order; it makes the first that ties. Measured, not
/// derived (realistic preset): the first alone ties 14 of seeds 0-19; which wrap ties differs
/// from start to start, because it depends on how the piece of thread between the grips
/// winds with the loop (see the module docs). The order is a greedy cover of seeds 0-19 over
/// 36 combinations of 6 rolls and 6 heights, then the combinations that tied most often.
const WRAPS: [Wrap; 10] = [
    Wrap::new(-0.25, 0.001),
    Wrap::new(-0.25, 0.0),
    Wrap::new(-0.2, 0.001),
    Wrap::new(-0.3, 0.001),
    Wrap::new(-0.3, 0.003),
    Wrap::new(-0.3, 0.0),
    Wrap::new(-0.3, 0.002),
    Wrap::new(0.0, 0.0),
    Wrap::new(-0.15, 0.0),
    Wrap::new(-0.15, 0.001),
];

/// How far the peg draws back along its jaws out of the loop, m.
const RETRACT_M: f64 = 0.02;

/// Largest radius of the wrapper's spiral, m.
const MAX_RADIUS_M: f64 = 0.02;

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
    peg: Option<ArmId>,
    /// Particle the peg grips (near the free end).
    end: usize,
    /// Particle the wrapper grips.
    middle: usize,
    /// The thread's heading from the anchor.
    pull_dir: Vector3<f64>,
    /// +1: the wrap turns counter-clockwise seen from above.
    sense: f64,
    /// The post (on the pad, below the peg's tips).
    post: Point3<f64>,
    attempts: u32,
    /// Whether the wrap is skipped (a near miss: the loop is never made).
    skip_wrap: bool,
    /// The wrap it makes (see [`WRAPS`]).
    wrap: Wrap,
    /// Whether the wraps are still to be rehearsed.
    rehearse: bool,
    /// When it last acted, s (to learn the driver's control period).
    last_act_s: Option<f64>,
    /// The driver's control period, s.
    control_period_s: f64,
    done: bool,
}

impl KnotTyingExpert {
    /// The expert for `spec`, its demonstration varied by `seed`.
    pub fn new(spec: &TaskSpec, seed: u64) -> KnotTyingExpert {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4e07_0000_0000_0004);
        let speeds = Speeds::draw(&spec.expert, &mut rng);
        let choices = Choices {
            post_distance_m: uniform(&mut rng, 0.013, 0.017),
            post_offset_m: uniform(&mut rng, 0.004, 0.006),
            post_tip_height_m: uniform(&mut rng, 0.004, 0.005),
            slack_m: uniform(&mut rng, -0.0005, 0.0),
            end_radius_m: uniform(&mut rng, 0.008, 0.009),
            loop_above_tips_m: uniform(&mut rng, 0.004, 0.006),
            turns: uniform(&mut rng, 1.05, 1.15),
            strip_radius_m: uniform(&mut rng, 0.016, 0.019),
            strip_below_tips_m: uniform(&mut rng, 0.002, 0.003),
            tilt_rad: uniform(&mut rng, 0.05, 0.2),
            tip_inset_m: uniform(&mut rng, 0.0006, 0.0009),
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
            peg: None,
            end: 0,
            middle: 0,
            pull_dir: Vector3::x(),
            sense: 1.0,
            post: Point3::origin(),
            attempts: 0,
            skip_wrap: false,
            wrap: DRAWN_WRAP,
            rehearse: true,
            last_act_s: None,
            control_period_s: 0.01,
            done: false,
        }
    }

    /// The same expert, except that it never wraps (a near miss: no loop, no knot).
    #[must_use]
    pub fn without_wrap(mut self) -> KnotTyingExpert {
        self.skip_wrap = true;
        self
    }

    /// The same expert, except that it makes its first wrap without rehearsing it.
    #[must_use]
    pub fn without_rehearsal(mut self) -> KnotTyingExpert {
        self.rehearse = false;
        self
    }

    /// Rehearses each wrap of [`WRAPS`] in turn on a copy of the simulator, and keeps the
    /// first that ties (or [`DRAWN_WRAP`], if none does).
    fn choose_wrap(&mut self, obs: &ExpertObservation<'_>) {
        self.rehearse = false;
        let Some(sim) = obs.simulator else {
            return;
        };
        let left_s = self.spec.max_duration_s - obs.time_s;
        for wrap in WRAPS {
            let mut trial = self.clone();
            trial.wrap = wrap;
            if rehearse(sim, &mut trial, self.control_period_s, left_s).success {
                self.wrap = wrap;
                return;
            }
        }
        self.wrap = DRAWN_WRAP;
    }

    /// Height of the loop above the peg's tips, m: as drawn, raised as the wrap asks.
    fn loop_above_tips_m(&self) -> f64 {
        self.choices.loop_above_tips_m + self.wrap.raise_m
    }

    fn enter(&mut self, phase: Phase, now_s: f64) {
        self.phase = phase;
        self.phase_start_s = now_s;
    }

    /// A pinch of the thread at particle `i` approached along `approach`: grasp pose and the
    /// pose above it.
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

    /// Plans the tie: the particles gripped, the heading, the post and the sense.
    fn plan(&mut self, obs: &ExpertObservation<'_>) -> Option<()> {
        let rope = obs.scene.thread()?;
        let anchor = obs.scene.thread_anchor()?;
        let c = self.choices;
        let count = rope.particle_count();
        let p = rope.positions();
        let seg = rope.segment_length_m();
        self.end = count.saturating_sub(3);
        let ahead = p[((c.post_distance_m / seg).round() as usize).min(count - 1)];
        self.pull_dir = Vector3::new(ahead.x - anchor.x, ahead.y - anchor.y, 0.0)
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::x);
        let end = p[count - 1];
        let side = self
            .pull_dir
            .cross(&Vector3::new(end.x - anchor.x, end.y - anchor.y, 0.0))
            .z;
        self.sense = if side < 0.0 { -1.0 } else { 1.0 };
        let n = Vector3::z().cross(&self.pull_dir) * self.sense;
        let post = anchor + self.pull_dir * c.post_distance_m + n * c.post_offset_m;
        self.post = Point3::new(post.x, post.y, obs.scene.pad_top_m());
        let g = self.geometry(obs)?;
        let length = g.unwrapped(TAU * c.turns, c.end_radius_m).0 + c.slack_m;
        self.middle = ((length / seg).round() as usize).clamp(2, count.saturating_sub(8));
        Some(())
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
            ring_height_m: self.choices.post_tip_height_m + self.loop_above_tips_m()
                - (anchor.z - obs.scene.pad_top_m()),
        })
    }

    /// The wrapper's path: a spiral round the peg that keeps the thread from the anchor just
    /// straight as the loop takes it up (angle from the heading, radius, height above the
    /// peg's tips).
    fn spiral(&self, obs: &ExpertObservation<'_>, from_rad: f64) -> Option<Vec<(f64, f64, f64)>> {
        let anchor = obs.scene.thread_anchor()?;
        let rope = obs.scene.thread()?;
        let g = self.geometry(obs)?;
        let c = self.choices;
        let length = self.middle as f64 * rope.segment_length_m() - c.slack_m;
        let tips_z = obs.scene.pad_top_m() + c.post_tip_height_m;
        let theta1 = TAU * c.turns;
        let n = (72.0 * c.turns).ceil() as usize;
        let mut out = Vec::with_capacity(n + 1);
        for k in 0..=n {
            let theta = from_rad + (theta1 - from_rad) * k as f64 / n as f64;
            let rho = g
                .radius_for(theta, length)
                .clamp(c.end_radius_m, MAX_RADIUS_M);
            let (_, h) = g.unwrapped(theta, rho);
            out.push((
                theta,
                rho,
                (anchor.z + h - tips_z).min(self.loop_above_tips_m() + 0.004),
            ));
        }
        Some(out)
    }

    /// The peg at its post: jaws down, tips at the post height.
    fn post_pose(&self, obs: &ExpertObservation<'_>, peg: ArmId) -> Pose {
        let current = obs.workspace_from_tool(peg);
        let ins = &obs.scene.instrument().spec;
        let z = self.jaw_axis();
        let rotation = pinch_rotation(&self.pull_dir, &z, &current.rotation);
        let tips = Point3::new(
            self.post.x,
            self.post.y,
            obs.scene.pad_top_m() + self.choices.post_tip_height_m,
        );
        pose(
            &(tips - z * (ins.jaw_length_m - self.choices.tip_inset_m)),
            rotation,
        )
    }

    /// The wrapper's tool pose with its grip at angle `theta` (from the heading, in the
    /// wrap's sense), radius `rho` from the post's axis, `height` above the peg's tips.
    fn jaw_axis(&self) -> Vector3<f64> {
        (self.pull_dir * PEG_TILT_RAD.sin() - Vector3::z() * PEG_TILT_RAD.cos()).normalize()
    }

    fn around(
        &self,
        obs: &ExpertObservation<'_>,
        wrapper: ArmId,
        theta: f64,
        rho: f64,
        height: f64,
    ) -> Pose {
        let rotation = self
            .plans
            .as_ref()
            .map_or(obs.workspace_from_tool(wrapper).rotation, |p| {
                p.get(wrapper).end_pose().rotation
            });
        let ins = &obs.scene.instrument().spec;
        let z = rotation * Vector3::z();
        let depth = ins.jaw_length_m - self.choices.tip_inset_m;
        let a = self.jaw_axis();
        let e1 = self.pull_dir;
        let b1 = (e1 - a * e1.dot(&a)).normalize();
        let b2 = -a.cross(&b1) * self.sense;
        let tips = Point3::new(
            self.post.x,
            self.post.y,
            obs.scene.pad_top_m() + self.choices.post_tip_height_m,
        );
        let mut p = tips - a * height + (b1 * theta.cos() + b2 * theta.sin()) * rho;
        p.z = p.z.max(obs.scene.pad_top_m() + 0.002);
        pose(&(p - z * depth), rotation)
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
        if let Some(last) = self.last_act_s.replace(now)
            && now > last
        {
            self.control_period_s = now - last;
        }
        let wrap_next = self.phase == Phase::Lift
            && self
                .plans
                .as_ref()
                .zip(self.peg)
                .is_some_and(|(p, peg)| p.get(other_arm(peg)).idle());
        if wrap_next && self.rehearse && !self.skip_wrap {
            // Before this tick changes anything, so that each trial starts where the real
            // run stands.
            self.choose_wrap(obs);
        }
        let mut plans = self.plans.take().unwrap_or_else(|| plans_from(obs));
        let e = self.spec.expert.clone();
        let peg = match self.peg {
            Some(a) => a,
            None => {
                // The arm on the side of the thread's free end picks it up.
                let x = obs
                    .scene
                    .thread()
                    .and_then(|r| r.positions().last().copied())
                    .map_or(0.0, |p| p.x);
                let arm = if x >= 0.0 { ArmId::Psm1 } else { ArmId::Psm2 };
                self.peg = Some(arm);
                arm
            }
        };
        let wrapper = other_arm(peg);
        let sp = self.speeds;
        let elapsed = now - self.phase_start_s;
        let c = self.choices;
        match self.phase {
            Phase::Start => {
                if self.plan(obs).is_some() {
                    if let Some((_, hover)) = self.pinch(obs, peg, self.end, None) {
                        plans.get_mut(peg).move_to(hover, e.open_jaw_rad, &sp);
                    }
                    self.enter(Phase::ReachEnd, now);
                }
            }
            Phase::ReachEnd => {
                if plans.get(peg).idle() {
                    if let Some((grasp, _)) = self.pinch(obs, peg, self.end, None) {
                        plans.get_mut(peg).approach_grasp(grasp, &e, &sp);
                    }
                    self.enter(Phase::DescendEnd, now);
                }
            }
            Phase::DescendEnd => {
                if plans.get(peg).idle() {
                    plans.get_mut(peg).close_jaw(&e, &sp);
                    self.enter(Phase::GripEnd, now);
                }
            }
            Phase::GripEnd => {
                if obs.scene.held_by(peg) == Some(ObjectKind::Thread) && plans.get(peg).idle() {
                    plans.get_mut(peg).rise(0.012, e.grip_jaw_rad, &sp);
                    let post = self.post_pose(obs, peg);
                    plans
                        .get_mut(peg)
                        .move_to(post, e.grip_jaw_rad, &sp.scaled(0.6));
                    plans.get_mut(peg).wait(e.pause_s);
                    self.enter(Phase::Post, now);
                } else if plans.get(peg).idle() && elapsed > e.grasp_timeout_s {
                    self.attempts += 1;
                    plans.get_mut(peg).open_jaw(&e, &sp);
                    self.enter(after_miss(self.attempts, Phase::ReachEnd, Phase::Done), now);
                }
            }
            Phase::Post => {
                if plans.get(peg).idle() {
                    if let Some((_, hover)) = self.pinch(obs, wrapper, self.middle, None) {
                        plans.get_mut(wrapper).move_to(hover, e.open_jaw_rad, &sp);
                    }
                    self.enter(Phase::ReachMiddle, now);
                }
            }
            Phase::ReachMiddle => {
                if plans.get(wrapper).idle() {
                    if let Some((grasp, _)) = self.pinch(obs, wrapper, self.middle, None) {
                        plans.get_mut(wrapper).approach_grasp(grasp, &e, &sp);
                    }
                    self.enter(Phase::DescendMiddle, now);
                }
            }
            Phase::DescendMiddle => {
                if plans.get(wrapper).idle() {
                    plans.get_mut(wrapper).close_jaw(&e, &sp);
                    self.enter(Phase::GripMiddle, now);
                }
            }
            Phase::GripMiddle => {
                if obs.scene.held_by(wrapper) == Some(ObjectKind::Thread)
                    && plans.get(wrapper).idle()
                {
                    plans.get_mut(wrapper).rise(0.012, e.grip_jaw_rad, &sp);
                    self.plans = Some(plans);
                    let start = self
                        .spiral(obs, SPIRAL_START_RAD)
                        .and_then(|s| s.first().copied())
                        .map(|(t, r, h)| self.around(obs, wrapper, t, r, h));
                    plans = self.plans.take().unwrap_or_else(|| plans_from(obs));
                    if let Some(start) = start {
                        plans
                            .get_mut(wrapper)
                            .move_to(start, e.grip_jaw_rad, &sp.scaled(0.6));
                    }
                    self.enter(Phase::Lift, now);
                } else if plans.get(wrapper).idle() && elapsed > e.grasp_timeout_s {
                    self.attempts += 1;
                    plans.get_mut(wrapper).open_jaw(&e, &sp);
                    self.enter(
                        after_miss(self.attempts, Phase::ReachMiddle, Phase::Done),
                        now,
                    );
                }
            }
            Phase::Lift => {
                if plans.get(wrapper).idle() {
                    self.plans = Some(plans);
                    let spiral = self.spiral(obs, SPIRAL_START_RAD).unwrap_or_default();
                    let path: Vec<Pose> = if self.skip_wrap {
                        Vec::new()
                    } else {
                        spiral
                            .iter()
                            .map(|(t, r, h)| self.around(obs, wrapper, *t, *r, *h))
                            .collect()
                    };
                    let (last, rho, _) =
                        spiral.last().copied().unwrap_or((0.0, c.end_radius_m, 0.0));
                    let strip = [
                        self.around(obs, wrapper, last + 0.15, rho, 0.0),
                        self.around(obs, wrapper, last + 0.3, 0.4 * rho, -0.01),
                    ];
                    plans = self.plans.take().unwrap_or_else(|| plans_from(obs));
                    if !path.is_empty() {
                        // The peg rolls its jaws about their axis as the wrapper goes round,
                        // against the wrap, in step with it (both paths by waypoint).
                        let duration_s = plans.get(wrapper).path_duration_s(
                            &path,
                            e.grip_jaw_rad,
                            &sp.scaled(0.6),
                        );
                        let q = plans.get(peg).end_pose();
                        let axis = Unit::new_normalize(-self.jaw_axis() * self.sense);
                        let theta0 = spiral.first().map_or(0.0, |s| s.0);
                        let rolled: Vec<Pose> = spiral
                            .iter()
                            .map(|(t, _, _)| {
                                let roll = UnitQuaternion::from_axis_angle(
                                    &axis,
                                    self.wrap.roll_per_rad * (t - theta0),
                                );
                                Pose::from_parts(q.translation, roll * q.rotation)
                            })
                            .collect();
                        plans
                            .get_mut(wrapper)
                            .follow_in_step(&path, e.grip_jaw_rad, duration_s);
                        plans
                            .get_mut(peg)
                            .follow_in_step(&rolled, e.grip_jaw_rad, duration_s);
                    }
                    plans
                        .get_mut(wrapper)
                        .follow(&strip, e.grip_jaw_rad, &sp.scaled(0.4));
                    self.enter(Phase::Wrap, now);
                }
            }
            Phase::Wrap => {
                if plans.get(wrapper).idle() {
                    self.enter(Phase::Strip, now);
                }
            }
            Phase::Strip => {
                // The peg draws back along its jaws out of the loop, carrying the end through
                // it, then pulls the end away.
                let q = plans.get(peg).end_pose();
                let back = q.translation.vector - self.jaw_axis() * RETRACT_M;
                plans.get_mut(peg).move_to(
                    pose(&Point3::from(back), q.rotation),
                    e.grip_jaw_rad,
                    &sp.scaled(0.4),
                );
                let away = back + Vector3::z() * 0.005 + self.pull_dir * c.pull_m;
                plans.get_mut(peg).move_to(
                    pose(&Point3::from(away), q.rotation),
                    e.grip_jaw_rad,
                    &sp.scaled(0.4),
                );
                plans.get_mut(peg).wait(e.pause_s + 0.3);
                self.enter(Phase::Pull, now);
            }
            Phase::Pull => {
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
