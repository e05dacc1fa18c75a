//! Smooth motions for the scripted experts: queued minimum-jerk moves of one arm's TRUE tool
//! pose (workspace frame) and jaw, the grasp orientations, and the relative kinematic
//! correction that turns a desired TRUE pose into a `servo_cp` goal.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use srt_core::frames::{ArmTarget, Pose, interpolate_pose};

use super::spec::ExpertSpec;

/// Minimum-jerk time scaling: 0 at 0, 1 at 1, zero velocity and acceleration at both ends.
pub fn min_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// One queued move: straight to `to`, or through `via` (then `to`), with one minimum-jerk
/// time scaling over the whole path's length.
#[derive(Debug, Clone, PartialEq)]
struct Move {
    to: Pose,
    via: Vec<Pose>,
    jaw_to: f64,
    duration_s: f64,
    /// Time the path by waypoint index (each waypoint an equal share) instead of length, so
    /// two arms' paths sampled at the same parameters stay in step.
    by_index: bool,
}

/// The move in progress.
#[derive(Debug, Clone, PartialEq)]
struct Active {
    from: Pose,
    jaw_from: f64,
    start_s: f64,
    m: Move,
    /// Waypoints from `from` to `m.to` and their cumulative lengths.
    points: Vec<Pose>,
    lengths: Vec<f64>,
}

impl Active {
    fn new(from: Pose, jaw_from: f64, start_s: f64, m: Move) -> Active {
        let mut points = Vec::with_capacity(m.via.len() + 2);
        points.push(from);
        points.extend(m.via.iter().copied());
        points.push(m.to);
        let mut lengths = vec![0.0];
        for (k, w) in points.windows(2).enumerate() {
            if m.by_index {
                lengths.push((k + 1) as f64);
                continue;
            }
            // Rotation counts as length too (1 rad ~ 1 cm), so pure turns still progress.
            let d = (w[1].translation.vector - w[0].translation.vector).norm()
                + 0.01 * w[0].rotation.angle_to(&w[1].rotation);
            let last = lengths.last().copied().unwrap_or(0.0);
            lengths.push(last + d);
        }
        Active {
            from,
            jaw_from,
            start_s,
            m,
            points,
            lengths,
        }
    }

    /// The pose a fraction `s` of the way along the path.
    fn at(&self, s: f64) -> Pose {
        let total = self.lengths.last().copied().unwrap_or(0.0);
        if total <= 0.0 || self.points.len() < 2 {
            return interpolate_pose(&self.from, &self.m.to, s);
        }
        let target = s.clamp(0.0, 1.0) * total;
        let k = self
            .lengths
            .partition_point(|l| *l < target)
            .clamp(1, self.points.len() - 1);
        let (l0, l1) = (self.lengths[k - 1], self.lengths[k]);
        let f = if l1 > l0 {
            (target - l0) / (l1 - l0)
        } else {
            1.0
        };
        interpolate_pose(&self.points[k - 1], &self.points[k], f)
    }
}

/// One arm's plan: where its TRUE tool should be, and the moves still to make.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPlan {
    pose: Pose,
    jaw_rad: f64,
    active: Option<Active>,
    queue: VecDeque<Move>,
    /// The pose and jaw at the end of everything queued.
    end_pose: Pose,
    end_jaw_rad: f64,
}

impl ArmPlan {
    /// A plan resting at `pose` (workspace) with the jaw at `jaw_rad`.
    pub fn new(pose: Pose, jaw_rad: f64) -> ArmPlan {
        ArmPlan {
            pose,
            jaw_rad,
            active: None,
            queue: VecDeque::new(),
            end_pose: pose,
            end_jaw_rad: jaw_rad,
        }
    }

    /// Where the plan ends.
    pub fn end_pose(&self) -> Pose {
        self.end_pose
    }

    /// The jaw where the plan ends.
    pub fn end_jaw_rad(&self) -> f64 {
        self.end_jaw_rad
    }

    /// Queues a move to `to` with the jaw going to `jaw_rad`, lasting `duration_s`.
    pub fn push(&mut self, to: Pose, jaw_rad: f64, duration_s: f64) {
        self.queue.push_back(Move {
            to,
            via: Vec::new(),
            jaw_to: jaw_rad,
            duration_s: duration_s.max(1e-3),
            by_index: false,
        });
        self.end_pose = to;
        self.end_jaw_rad = jaw_rad;
    }

    /// Queues a move through `path` (its last pose is the end), its duration following from
    /// the path's length and `speeds`.
    pub fn follow(&mut self, path: &[Pose], jaw_rad: f64, speeds: &Speeds) {
        let Some((last, via)) = path.split_last() else {
            return;
        };
        let duration = self.path_duration_s(path, jaw_rad, speeds);
        self.queue.push_back(Move {
            to: *last,
            via: via.to_vec(),
            jaw_to: jaw_rad,
            duration_s: duration,
            by_index: false,
        });
        self.end_pose = *last;
        self.end_jaw_rad = jaw_rad;
    }

    /// How long [`ArmPlan::follow`] takes over `path` from where the plan ends, s.
    pub fn path_duration_s(&self, path: &[Pose], jaw_rad: f64, speeds: &Speeds) -> f64 {
        let mut length = 0.0;
        let mut turn: f64 = 0.0;
        let mut prev = self.end_pose;
        for p in path {
            length += (p.translation.vector - prev.translation.vector).norm();
            turn += prev.rotation.angle_to(&p.rotation);
            prev = *p;
        }
        (length / speeds.linear_m_s)
            .max(turn / speeds.angular_rad_s)
            .max((jaw_rad - self.end_jaw_rad).abs() / speeds.jaw_rad_s)
            .max(speeds.min_duration_s)
    }

    /// Queues a move through `path` lasting `duration_s`, each waypoint taking an equal share
    /// of the (minimum-jerk) progress: two arms given paths sampled at the same parameters
    /// and the same duration move in step.
    pub fn follow_in_step(&mut self, path: &[Pose], jaw_rad: f64, duration_s: f64) {
        let Some((last, via)) = path.split_last() else {
            return;
        };
        self.queue.push_back(Move {
            to: *last,
            via: via.to_vec(),
            jaw_to: jaw_rad,
            duration_s: duration_s.max(1e-3),
            by_index: true,
        });
        self.end_pose = *last;
        self.end_jaw_rad = jaw_rad;
    }

    /// Queues a move whose duration follows from the distances and `speeds`.
    pub fn move_to(&mut self, to: Pose, jaw_rad: f64, speeds: &Speeds) {
        let d = speeds.duration_s(&self.end_pose, &to, self.end_jaw_rad, jaw_rad);
        self.push(to, jaw_rad, d);
    }

    /// Queues the last stretch of a grasp: to `grasp` at half speed with the jaw open, then a
    /// pause.
    pub fn approach_grasp(&mut self, grasp: Pose, expert: &ExpertSpec, speeds: &Speeds) {
        self.move_to(grasp, expert.open_jaw_rad, &speeds.scaled(0.5));
        self.wait(expert.pause_s);
    }

    /// Queues closing the jaw on what lies between it, where the plan ends.
    pub fn close_jaw(&mut self, expert: &ExpertSpec, speeds: &Speeds) {
        let at = self.end_pose;
        self.move_to(at, expert.grip_jaw_rad, speeds);
    }

    /// Queues opening the jaw where the plan ends (letting go, or backing off a miss).
    pub fn open_jaw(&mut self, expert: &ExpertSpec, speeds: &Speeds) {
        let at = self.end_pose;
        self.move_to(at, expert.open_jaw_rad, speeds);
    }

    /// Queues a straight rise of `height_m` from where the plan ends, the jaw going to
    /// `jaw_rad`.
    pub fn rise(&mut self, height_m: f64, jaw_rad: f64, speeds: &Speeds) {
        let at = self.end_pose;
        let up = pose(
            &Point3::from(at.translation.vector + Vector3::z() * height_m),
            at.rotation,
        );
        self.move_to(up, jaw_rad, speeds);
    }

    /// Queues a pause.
    pub fn wait(&mut self, duration_s: f64) {
        let (to, jaw) = (self.end_pose, self.end_jaw_rad);
        self.push(to, jaw, duration_s);
    }

    /// Drops every queued move and stays where the plan is now.
    pub fn stop(&mut self) {
        self.active = None;
        self.queue.clear();
        self.end_pose = self.pose;
        self.end_jaw_rad = self.jaw_rad;
    }

    /// Whether every queued move is done.
    pub fn idle(&self) -> bool {
        self.active.is_none() && self.queue.is_empty()
    }

    /// Advances to time `now_s`; returns the pose and jaw to be at.
    pub fn update(&mut self, now_s: f64) -> (Pose, f64) {
        loop {
            if self.active.is_none() {
                let Some(m) = self.queue.pop_front() else {
                    break;
                };
                self.active = Some(Active::new(self.pose, self.jaw_rad, now_s, m));
            }
            let Some(a) = &self.active else {
                break;
            };
            let t = (now_s - a.start_s) / a.m.duration_s;
            let s = min_jerk(t);
            self.pose = a.at(s);
            self.jaw_rad = a.jaw_from + (a.m.jaw_to - a.jaw_from) * s;
            if t >= 1.0 {
                self.pose = a.m.to;
                self.jaw_rad = a.m.jaw_to;
                self.active = None;
                // A finished move hands over to the next at once.
                continue;
            }
            break;
        }
        (self.pose, self.jaw_rad)
    }

    /// The pose the plan is at now.
    pub fn pose(&self) -> Pose {
        self.pose
    }
}

/// Mean speeds of one demonstration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Speeds {
    /// Translation, m/s.
    pub linear_m_s: f64,
    /// Rotation, rad/s.
    pub angular_rad_s: f64,
    /// Jaw, rad/s.
    pub jaw_rad_s: f64,
    /// Shortest move, s.
    pub min_duration_s: f64,
}

impl Speeds {
    /// The spec's speeds scaled by one random factor per demonstration.
    pub fn draw(spec: &ExpertSpec, rng: &mut ChaCha8Rng) -> Speeds {
        let k = 1.0 + spec.speed_jitter * rng.random_range(-1.0..=1.0);
        Speeds {
            linear_m_s: spec.speed_m_s * k,
            angular_rad_s: spec.angular_speed_rad_s * k,
            jaw_rad_s: spec.jaw_speed_rad_s * k,
            min_duration_s: 0.3,
        }
    }

    /// These speeds scaled by `k`.
    #[must_use]
    pub fn scaled(&self, k: f64) -> Speeds {
        Speeds {
            linear_m_s: self.linear_m_s * k,
            angular_rad_s: self.angular_rad_s * k,
            jaw_rad_s: self.jaw_rad_s * k,
            min_duration_s: self.min_duration_s,
        }
    }

    /// How long a move from `a` to `b` takes.
    pub fn duration_s(&self, a: &Pose, b: &Pose, jaw_a: f64, jaw_b: f64) -> f64 {
        let d = (a.translation.vector - b.translation.vector).norm() / self.linear_m_s;
        let r = a.rotation.angle_to(&b.rotation) / self.angular_rad_s;
        let j = (jaw_a - jaw_b).abs() / self.jaw_rad_s;
        d.max(r).max(j).max(self.min_duration_s)
    }
}

/// The `servo_cp` goal that puts the TRUE tool at `camera_from_tool_desired`: the measured
/// pose moved by the TRUE pose's remaining relative motion, `measured · true⁻¹ · desired`
/// (a relative correction, as visual servoing would make; re-computed every tick).
pub fn corrected_goal(
    measured_camera_from_tool: &Pose,
    true_camera_from_tool: &Pose,
    camera_from_tool_desired: &Pose,
    jaw_rad: f64,
) -> ArmTarget {
    let relative = true_camera_from_tool.inverse() * camera_from_tool_desired;
    ArmTarget::new(measured_camera_from_tool * relative, jaw_rad)
}

/// A tool rotation for pinching a wire of direction `tangent` while approaching along
/// `approach` (the tool's z): tool y is perpendicular to both, so the wire lies parallel to
/// the gripping faces. Of the two such rotations (half a turn about z apart; the jaws are
/// symmetric) the one nearer `reference` is returned.
pub fn pinch_rotation(
    tangent: &Vector3<f64>,
    approach: &Vector3<f64>,
    reference: &UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    let z = approach
        .try_normalize(1e-12)
        .unwrap_or_else(|| -Vector3::z());
    let y = tangent
        .cross(&z)
        .try_normalize(1e-9)
        .unwrap_or_else(|| (reference * Vector3::y()).normalize());
    let x = y.cross(&z);
    let a = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
        Matrix3::from_columns(&[x, y, z]),
    ));
    let b = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
        Matrix3::from_columns(&[-x, -y, z]),
    ));
    if a.angle_to(reference) <= b.angle_to(reference) {
        a
    } else {
        b
    }
}

/// A direction tilted `tilt_rad` from straight down toward horizontal `toward`.
pub fn downward(toward: &Vector3<f64>, tilt_rad: f64) -> Vector3<f64> {
    let h = Vector3::new(toward.x, toward.y, 0.0)
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::x);
    (-Vector3::z() * tilt_rad.cos() + h * tilt_rad.sin()).normalize()
}

/// A pose with origin `p` and rotation `r`.
pub fn pose(p: &Point3<f64>, r: UnitQuaternion<f64>) -> Pose {
    Pose::from_parts(nalgebra::Translation3::from(p.coords), r)
}

/// A uniform draw in `±half` per axis.
pub fn jitter(rng: &mut ChaCha8Rng, half_m: f64) -> Vector3<f64> {
    if half_m <= 0.0 {
        return Vector3::zeros();
    }
    Vector3::new(
        rng.random_range(-half_m..=half_m),
        rng.random_range(-half_m..=half_m),
        rng.random_range(-half_m..=half_m),
    )
}

/// A uniform draw in `[lo, hi]`.
pub fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_is_smooth_at_the_ends() {
        assert!(min_jerk(0.0).abs() < 1e-15 && (min_jerk(1.0) - 1.0).abs() < 1e-15);
        let h = 1e-5;
        assert!((min_jerk(h) - min_jerk(0.0)) / h < 1e-6);
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn plans_run_their_moves_in_order() {
        let mut plan = ArmPlan::new(Pose::identity(), 0.0);
        plan.push(Pose::translation(0.01, 0.0, 0.0), 0.5, 1.0);
        plan.push(Pose::translation(0.01, 0.01, 0.0), 0.5, 1.0);
        let (p, j) = plan.update(0.0);
        assert!(p.translation.vector.norm() < 1e-12 && j.abs() < 1e-12);
        let (p, _) = plan.update(0.5);
        assert!((p.translation.x - 0.005).abs() < 1e-12);
        let (p, j) = plan.update(1.0);
        assert!((p.translation.x - 0.01).abs() < 1e-12 && (j - 0.5).abs() < 1e-12);
        let (p, _) = plan.update(2.5);
        assert!((p.translation.y - 0.01).abs() < 1e-12);
        assert!(plan.idle());
    }

    #[test]
    fn pinch_rotation_puts_the_wire_along_the_faces() {
        let t = Vector3::new(1.0, 1.0, 0.0).normalize();
        let a = downward(&t, 0.3);
        let r = pinch_rotation(&t, &a, &UnitQuaternion::identity());
        let y = r * Vector3::y();
        assert!(y.dot(&t).abs() < 1e-12);
        assert!((r * Vector3::z() - a).norm() < 1e-12);
        assert!(
            y.z.abs() < 1e-12,
            "tilting along the wire keeps the jaws level"
        );
    }
}
