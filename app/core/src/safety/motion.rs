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

/// After a (re)start, targets blend from the pose measured when the first chunk arrives
/// into the chunk's over `duration_s` (smoothstep: zero velocity at both ends), so the first
/// command is the current pose and the robot never jumps to where the chunk already is.
/// Each blended target is also stepped from the previous one within the speed and step
/// limits, so a chunk that starts a few millimetres away makes the blend slower, never a
/// step fault of the blend's own making. It never gives up: a policy faster than the limits
/// is followed at the limits while its own targets run away from the tool, until the gate's
/// deviation check on the policy's own target faults (the gate checks that target
/// separately: shaping never turns a far target into motion).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResumeRamp {
    from: BimanualTarget,
    /// Set by the first candidate after the (re)start.
    started_at: Option<Timestamp>,
    duration_s: f64,
    last: Option<(BimanualTarget, Timestamp)>,
}

impl ResumeRamp {
    /// A blend from `from` (the measured pose) over `duration_s` (0: no blend beyond the
    /// speed limits).
    pub fn new(from: BimanualTarget, duration_s: f64) -> ResumeRamp {
        ResumeRamp {
            from,
            started_at: None,
            duration_s: if duration_s.is_finite() {
                duration_s.max(0.0)
            } else {
                0.0
            },
            last: None,
        }
    }

    /// The blended target at `now` for the chunk's `target`; `true` once the blend has
    /// caught up with the chunk (from then on the chunk's own targets are sent).
    pub fn apply(
        &mut self,
        now: Timestamp,
        target: &BimanualTarget,
        config: &SafetyConfig,
    ) -> (BimanualTarget, bool) {
        if !target.is_finite() {
            // Passed on untouched for the gate to fault on; the blend's own state stays
            // finite, so a later good chunk is blended as before.
            return (*target, false);
        }
        let started = *self.started_at.get_or_insert(now);
        let alpha = if self.duration_s > 0.0 {
            (now.seconds_since(started) / self.duration_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let s = alpha * alpha * (3.0 - 2.0 * alpha);
        let blended = self.from.interpolate(target, s);
        let limited = match self.last {
            None => self.from,
            Some((previous, at)) => {
                let interval_s = now.seconds_since(at);
                previous
                    .as_ref()
                    .map(|arm, p| limit_step(p, blended.get(arm), config, interval_s))
            }
        };
        self.last = Some((limited, now));
        let caught_up = target.iter().all(|(arm, t)| {
            let l = limited.get(arm);
            translation_distance_m(&l.camera_from_tool, &t.camera_from_tool) < 1e-7
                && rotation_distance_rad(&l.camera_from_tool, &t.camera_from_tool) < 1e-6
                && (l.jaw_rad - t.jaw_rad).abs() < 1e-6
        });
        let done = alpha >= 1.0 && caught_up;
        (if done { *target } else { limited }, done)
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
        let c = SafetyConfig::default();
        let from = Bimanual::new(at(0.0, 0.3), at(0.0, 0.3));
        let chunk = Bimanual::new(at(0.004, 0.3), at(-0.004, 0.3));
        let mut ramp = ResumeRamp::new(from, 0.3);
        let t0 = Timestamp::from_secs_f64(1.0);
        let (first, done) = ramp.apply(t0, &chunk, &c);
        assert!(!done);
        assert!(first.psm1.camera_from_tool.translation.x.abs() < 1e-15);
        let mut t = t0;
        let mut previous = first;
        let mut done = false;
        let mut ticks = 0;
        while !done {
            t = t.add_secs_f64(0.01);
            let (out, d) = ramp.apply(t, &chunk, &c);
            let step =
                translation_distance_m(&out.psm1.camera_from_tool, &previous.psm1.camera_from_tool);
            assert!(step <= 0.001 + 1e-12, "{step}");
            if ticks == 14 {
                // Half way through the smoothstep, half way there.
                assert!((out.psm1.camera_from_tool.translation.x - 0.002).abs() < 1e-9);
            }
            previous = out;
            done = d;
            ticks += 1;
        }
        assert_eq!(ticks, 30);
        assert!((previous.psm2.camera_from_tool.translation.x + 0.004).abs() < 1e-15);
    }

    #[test]
    fn a_policy_faster_than_the_limits_is_followed_at_the_limits_and_never_caught() {
        let c = SafetyConfig::default();
        let from = Bimanual::new(at(0.0, 0.3), at(0.0, 0.3));
        let mut ramp = ResumeRamp::new(from, 0.3);
        let mut t = Timestamp::from_secs_f64(1.0);
        let (mut previous, _) = ramp.apply(t, &from, &c);
        for i in 1..100 {
            t = t.add_secs_f64(0.01);
            // The chunk moves 2 mm per 10 ms: twice the speed limit.
            let chunk = Bimanual::new(at(0.002 * f64::from(i), 0.3), at(0.0, 0.3));
            let (out, done) = ramp.apply(t, &chunk, &c);
            assert!(
                !done,
                "tick {i}: a blend never catches a policy faster than the limits"
            );
            let step =
                translation_distance_m(&out.psm1.camera_from_tool, &previous.psm1.camera_from_tool);
            assert!(step <= c.allowed_step(0.01).translation_m + 1e-12, "{step}");
            previous = out;
        }
    }

    #[test]
    fn a_chunk_far_from_the_measured_pose_slows_the_ramp_instead_of_faulting() {
        let c = SafetyConfig::default();
        let from = Bimanual::new(at(0.0, 0.3), at(0.0, 0.3));
        // 9 mm away: a 0.3 s smoothstep would need 4.5 mm per tick at its steepest.
        let chunk = Bimanual::new(at(0.009, 0.3), at(0.0, 0.3));
        let mut ramp = ResumeRamp::new(from, 0.3);
        let mut t = Timestamp::from_secs_f64(1.0);
        let (mut previous, _) = ramp.apply(t, &chunk, &c);
        for _ in 0..200 {
            t = t.add_secs_f64(0.01);
            let (out, done) = ramp.apply(t, &chunk, &c);
            let step =
                translation_distance_m(&out.psm1.camera_from_tool, &previous.psm1.camera_from_tool);
            assert!(step <= c.allowed_step(0.01).translation_m, "{step}");
            previous = out;
            if done {
                break;
            }
        }
        assert!(
            (previous.psm1.camera_from_tool.translation.x - 0.009).abs() < 1e-12,
            "caught up"
        );
    }
}
