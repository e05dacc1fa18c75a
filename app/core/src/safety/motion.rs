//! Motion shaping beside the gate: stepping toward a goal within the speed and step limits
//! (teleoperation), and the blend from the measured pose into a chunk after a (re)start.
//! Both only shape targets; the gate still checks every one.

use crate::frames::{ArmTarget, BimanualTarget, rotation_distance_rad, translation_distance_m};
use crate::safety::config::SafetyConfig;
use crate::time::Timestamp;

/// `wanted`, moved toward from `from` by at most what the limits allow `interval_s` after
/// the last command, and with the jaw inside its range.
pub fn limit_step(
    from: &ArmTarget,
    wanted: &ArmTarget,
    config: &SafetyConfig,
    interval_s: f64,
) -> ArmTarget {
    let allowed = config.allowed_step(interval_s);
    let translation_m = translation_distance_m(&from.camera_from_tool, &wanted.camera_from_tool);
    let rotation_rad = rotation_distance_rad(&from.camera_from_tool, &wanted.camera_from_tool);
    let mut alpha: f64 = 1.0;
    if translation_m > allowed.translation_m {
        alpha = alpha.min(allowed.translation_m / translation_m);
    }
    if rotation_rad > allowed.rotation_rad {
        alpha = alpha.min(allowed.rotation_rad / rotation_rad);
    }
    // A hair inside the limit, so rounding in the gate's own distance never trips it.
    if alpha < 1.0 {
        alpha *= 1.0 - 1e-9;
    }
    let mut target = from.interpolate(wanted, alpha.max(0.0));
    let jaw_change = wanted.jaw_rad - from.jaw_rad;
    let jaw_allowed = allowed.jaw_rad * (1.0 - 1e-9);
    target.jaw_rad = from.jaw_rad + jaw_change.clamp(-jaw_allowed, jaw_allowed);
    let [lo, hi] = config.jaw_range_rad;
    target.jaw_rad = target.jaw_rad.clamp(lo, hi);
    target
}

/// After a (re)start, targets blend from the pose measured at the start into the chunk's
/// over `duration_s` (smoothstep: zero velocity at both ends), so the first command is the
/// current pose and the robot never jumps to where the chunk already is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResumeRamp {
    from: BimanualTarget,
    /// Set by the first candidate after the (re)start.
    started_at: Option<Timestamp>,
    duration_s: f64,
}

impl ResumeRamp {
    /// A blend from `from` (the measured pose) over `duration_s` (0: no blend).
    pub fn new(from: BimanualTarget, duration_s: f64) -> ResumeRamp {
        ResumeRamp {
            from,
            started_at: None,
            duration_s: if duration_s.is_finite() {
                duration_s.max(0.0)
            } else {
                0.0
            },
        }
    }

    /// The blended target at `now` for the chunk's `target`; `true` once the blend is over.
    pub fn apply(&mut self, now: Timestamp, target: &BimanualTarget) -> (BimanualTarget, bool) {
        let started = *self.started_at.get_or_insert(now);
        let alpha = if self.duration_s > 0.0 {
            (now.seconds_since(started) / self.duration_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let s = alpha * alpha * (3.0 - 2.0 * alpha);
        (self.from.interpolate(target, s), alpha >= 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{Bimanual, Pose};

    fn at(x: f64, jaw: f64) -> ArmTarget {
        ArmTarget::new(Pose::translation(x, 0.0, 0.1), jaw)
    }

    #[test]
    fn steps_scale_with_the_time_since_the_last_command() {
        let c = SafetyConfig::default();
        let from = at(0.0, 0.3);
        let wanted = at(0.05, 1.3);
        let one_period = limit_step(&from, &wanted, &c, 0.01);
        let d = translation_distance_m(&from.camera_from_tool, &one_period.camera_from_tool);
        assert!((d - 0.001).abs() < 1e-9, "{d}");
        assert!((one_period.jaw_rad - 0.35).abs() < 1e-9);
        let early = limit_step(&from, &wanted, &c, 0.002);
        let d = translation_distance_m(&from.camera_from_tool, &early.camera_from_tool);
        assert!((d - 0.0002).abs() < 1e-9, "{d}");
        let none = limit_step(&from, &wanted, &c, 0.0);
        assert!(translation_distance_m(&from.camera_from_tool, &none.camera_from_tool) < 1e-15);
        let near = at(0.0004, 0.31);
        assert_eq!(limit_step(&from, &near, &c, 0.01), near);
    }

    #[test]
    fn the_ramp_starts_at_the_measured_pose_and_ends_on_the_chunk() {
        let from = Bimanual::new(at(0.0, 0.3), at(0.0, 0.3));
        let chunk = Bimanual::new(at(0.01, 0.3), at(-0.01, 0.3));
        let mut ramp = ResumeRamp::new(from, 0.3);
        let t0 = Timestamp::from_secs_f64(1.0);
        let (first, done) = ramp.apply(t0, &chunk);
        assert!(!done);
        assert!(first.psm1.camera_from_tool.translation.x.abs() < 1e-15);
        let (mid, _) = ramp.apply(t0.add_secs_f64(0.15), &chunk);
        assert!((mid.psm1.camera_from_tool.translation.x - 0.005).abs() < 1e-12);
        let (end, done) = ramp.apply(t0.add_secs_f64(0.3), &chunk);
        assert!(done);
        assert!((end.psm2.camera_from_tool.translation.x + 0.01).abs() < 1e-15);
    }
}
