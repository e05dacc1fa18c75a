//! Teleoperation in the simulator, for demonstrations without a robot's master console: the
//! keyboard, the mouse or a gamepad moves one PSM in the camera frame and opens and closes
//! its jaw, while a clutch is held.
//!
//! This module turns operator input into goals; the control loop obeys them only while no
//! policy is engaged, and moves at most one step limit per tick toward them. Engaging the
//! clutch starts the goal at the measured pose, so the tool never jumps; releasing it stops
//! the goals, and a stale goal moves nothing. The goal belongs to the arm it was engaged
//! on: selecting the other arm with the clutch held drops it and engages the newly selected
//! arm at that arm's own measured pose, so one arm never steps toward the other's tool.

use nalgebra::Vector3;
use srt_core::backend::RobotState;
use srt_core::frames::{ArmId, ArmTarget};
use srt_core::time::Timestamp;

use crate::messages::TeleopGoal;

/// Speeds of teleoperated motion (a drag moves the tool in the camera axes, not exactly under
/// the pointer: the image scale depends on depth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopSpeeds {
    /// Tool-tip speed at full input, metres per second.
    pub translation_m_per_s: f64,
    /// Jaw speed at full input, radians per second.
    pub jaw_rad_per_s: f64,
    /// Mouse drag: metres per point dragged.
    pub drag_m_per_point: f64,
}

impl Default for TeleopSpeeds {
    fn default() -> Self {
        TeleopSpeeds {
            translation_m_per_s: 0.02,
            jaw_rad_per_s: 1.0,
            drag_m_per_point: 0.0001,
        }
    }
}

/// How far a teleoperation goal may lead the measured tool, metres.
pub const MAX_LEAD_M: f64 = 0.005;
/// How far the jaw goal may lead the measured jaw, radians.
pub const MAX_JAW_LEAD_RAD: f64 = 0.2;

/// One frame of operator input.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TeleopInput {
    /// The clutch is held: input moves the tool.
    pub clutch: bool,
    /// Velocity command in the camera frame (x right, y down, z forward), each in [-1, 1].
    pub velocity: [f64; 3],
    /// A displacement to add at once, camera frame, metres (a mouse drag).
    pub displacement_m: [f64; 3],
    /// Jaw command: +1 opens, -1 closes.
    pub jaw: f64,
}

/// The goal being built for the selected arm.
#[derive(Debug, Clone, Default)]
pub struct Teleop {
    /// The engaged arm and its goal, which started at that arm's measured pose.
    goal: Option<(ArmId, ArmTarget)>,
    last_at: Option<Timestamp>,
}

impl Teleop {
    /// Folds in one frame of input for `arm` at `now`; returns the goal to send, if the
    /// clutch is held and the arm's state is known. If the clutch was engaged on the other
    /// arm, that arm's goal is dropped and `arm` is engaged at its own measured pose.
    pub fn update(
        &mut self,
        arm: ArmId,
        input: &TeleopInput,
        speeds: &TeleopSpeeds,
        robot: Option<&RobotState>,
        now: Timestamp,
    ) -> Option<TeleopGoal> {
        let Some(state) = robot.map(|r| r.arms.get(arm)) else {
            return self.stop(now);
        };
        if !input.clutch {
            return self.stop(now);
        }
        if self.goal.is_some_and(|(engaged, _)| engaged != arm) {
            // The selection changed with the clutch held: the old arm's goal means nothing
            // for this one (it began at the other tool), so engage afresh.
            self.release();
        }
        let dt_s = self
            .last_at
            .map_or(0.0, |t| now.seconds_since(t).clamp(0.0, 0.1));
        self.last_at = Some(now);
        // Engaging starts at the measured pose.
        let (_, goal) = self.goal.get_or_insert((
            arm,
            ArmTarget::new(state.measured_camera_from_tool, state.measured_jaw_rad),
        ));
        let clamp = |v: f64| {
            if v.is_finite() {
                v.clamp(-1.0, 1.0)
            } else {
                0.0
            }
        };
        let velocity = Vector3::new(
            clamp(input.velocity[0]),
            clamp(input.velocity[1]),
            clamp(input.velocity[2]),
        );
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        let displacement = Vector3::new(
            finite(input.displacement_m[0]),
            finite(input.displacement_m[1]),
            finite(input.displacement_m[2]),
        );
        goal.camera_from_tool.translation.vector +=
            velocity * speeds.translation_m_per_s * dt_s + displacement;
        goal.jaw_rad += clamp(input.jaw) * speeds.jaw_rad_per_s * dt_s;
        // The goal never runs far ahead of the tool (a fast drag): when input stops, the
        // tool stops within a few steps of where it is.
        let measured = state.measured_camera_from_tool.translation.vector;
        let lead = goal.camera_from_tool.translation.vector - measured;
        if lead.norm() > MAX_LEAD_M {
            goal.camera_from_tool.translation.vector = measured + lead * (MAX_LEAD_M / lead.norm());
        }
        goal.jaw_rad = goal.jaw_rad.clamp(
            state.measured_jaw_rad - MAX_JAW_LEAD_RAD,
            state.measured_jaw_rad + MAX_JAW_LEAD_RAD,
        );
        let mut out = TeleopGoal {
            psm1: None,
            psm2: None,
            sampled_at: now,
        };
        match arm {
            ArmId::Psm1 => out.psm1 = Some(*goal),
            ArmId::Psm2 => out.psm2 = Some(*goal),
        }
        Some(out)
    }

    /// Releases the clutch: if it was engaged, the goal to send once, with no arm, which the
    /// gate takes as "stop now" (a hold) instead of stepping on toward the last goal.
    fn stop(&mut self, now: Timestamp) -> Option<TeleopGoal> {
        let was_engaged = self.engaged();
        self.release();
        was_engaged.then_some(TeleopGoal {
            psm1: None,
            psm2: None,
            sampled_at: now,
        })
    }

    /// Drops the goal (the clutch was released).
    pub fn release(&mut self) {
        self.goal = None;
        self.last_at = None;
    }

    /// Whether the clutch is engaged.
    pub fn engaged(&self) -> bool {
        self.goal.is_some()
    }

    /// The arm the clutch is engaged on, if it is.
    pub fn engaged_arm(&self) -> Option<ArmId> {
        self.goal.map(|(arm, _)| arm)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use srt_core::backend::ArmState;
    use srt_core::frames::{Bimanual, Pose, translation_distance_m};

    fn robot(at: Timestamp) -> RobotState {
        RobotState {
            arms: Bimanual::new(
                ArmState::ready(Pose::translation(0.01, 0.0, 0.1), 0.3, at),
                ArmState::ready(Pose::translation(-0.01, 0.0, 0.1), 0.3, at),
            ),
            received_at: at,
            operator_present: None,
        }
    }

    #[test]
    fn engaging_starts_at_the_measured_pose_then_integrates_in_the_camera_frame() {
        let mut t = Teleop::default();
        let speeds = TeleopSpeeds::default();
        let t0 = Timestamp::from_secs_f64(1.0);
        let r = robot(t0);
        let input = TeleopInput {
            clutch: true,
            velocity: [1.0, 0.0, -1.0],
            jaw: 1.0,
            ..TeleopInput::default()
        };
        let first = t
            .update(ArmId::Psm2, &input, &speeds, Some(&r), t0)
            .unwrap();
        assert!(first.psm1.is_none());
        let g = first.psm2.unwrap();
        assert!(
            translation_distance_m(&g.camera_from_tool, &Pose::translation(-0.01, 0.0, 0.1))
                < 1e-12
        );
        let later = t
            .update(
                ArmId::Psm2,
                &input,
                &speeds,
                Some(&r),
                t0.add_secs_f64(0.05),
            )
            .unwrap()
            .psm2
            .unwrap();
        let p = later.camera_from_tool.translation.vector;
        assert!((p.x - (-0.01 + 0.001)).abs() < 1e-9, "{p}");
        assert!((p.z - (0.1 - 0.001)).abs() < 1e-9, "{p}");
        assert!((later.jaw_rad - 0.35).abs() < 1e-9);
    }

    #[test]
    fn releasing_the_clutch_stops_the_goals_and_re_engaging_restarts_at_the_measured_pose() {
        let mut t = Teleop::default();
        let speeds = TeleopSpeeds::default();
        let t0 = Timestamp::from_secs_f64(1.0);
        let r = robot(t0);
        let held = TeleopInput {
            clutch: true,
            velocity: [0.0, 1.0, 0.0],
            ..TeleopInput::default()
        };
        t.update(ArmId::Psm1, &held, &speeds, Some(&r), t0);
        t.update(ArmId::Psm1, &held, &speeds, Some(&r), t0.add_secs_f64(0.1));
        let released = TeleopInput::default();
        // Releasing sends one goal with no arm ("stop now"), then nothing.
        let stop = t
            .update(
                ArmId::Psm1,
                &released,
                &speeds,
                Some(&r),
                t0.add_secs_f64(0.2),
            )
            .unwrap();
        assert!(stop.psm1.is_none() && stop.psm2.is_none());
        assert!(!t.engaged());
        assert!(
            t.update(
                ArmId::Psm1,
                &released,
                &speeds,
                Some(&r),
                t0.add_secs_f64(0.21)
            )
            .is_none()
        );
        let again = t
            .update(ArmId::Psm1, &held, &speeds, Some(&r), t0.add_secs_f64(5.0))
            .unwrap()
            .psm1
            .unwrap();
        assert!(
            translation_distance_m(&again.camera_from_tool, &Pose::translation(0.01, 0.0, 0.1))
                < 1e-12
        );
    }

    #[test]
    fn bad_input_and_a_long_gap_move_nothing_wild() {
        let mut t = Teleop::default();
        let speeds = TeleopSpeeds::default();
        let t0 = Timestamp::from_secs_f64(1.0);
        let r = robot(t0);
        let input = TeleopInput {
            clutch: true,
            velocity: [f64::NAN, 50.0, 0.0],
            displacement_m: [f64::INFINITY, 0.0, 0.0],
            jaw: f64::NAN,
        };
        t.update(ArmId::Psm1, &input, &speeds, Some(&r), t0);
        // A frozen GUI for 10 s counts as 0.1 s of input at most.
        let g = t
            .update(
                ArmId::Psm1,
                &input,
                &speeds,
                Some(&r),
                t0.add_secs_f64(10.0),
            )
            .unwrap()
            .psm1
            .unwrap();
        assert!(g.is_finite());
        let p = g.camera_from_tool.translation.vector;
        assert!((p.y - 0.002).abs() < 1e-9, "{p}");
        assert!((p.x - 0.01).abs() < 1e-12, "{p}");
        let stop = t.update(ArmId::Psm1, &input, &speeds, None, t0).unwrap();
        assert!(stop.psm1.is_none() && stop.psm2.is_none(), "no robot: stop");
        assert!(t.update(ArmId::Psm1, &input, &speeds, None, t0).is_none());
    }

    #[test]
    fn the_goal_never_leads_the_tool_by_more_than_a_few_millimetres() {
        let mut t = Teleop::default();
        let speeds = TeleopSpeeds::default();
        let t0 = Timestamp::from_secs_f64(1.0);
        let r = robot(t0);
        // A fast drag: 10 cm in one frame.
        let drag = TeleopInput {
            clutch: true,
            displacement_m: [0.1, 0.0, 0.0],
            jaw: 1.0,
            ..TeleopInput::default()
        };
        t.update(ArmId::Psm1, &drag, &speeds, Some(&r), t0);
        let mut g = None;
        for i in 1..6 {
            g = t
                .update(
                    ArmId::Psm1,
                    &drag,
                    &speeds,
                    Some(&r),
                    t0.add_secs_f64(f64::from(i)),
                )
                .and_then(|goal| goal.psm1);
        }
        let g = g.unwrap();
        let lead = translation_distance_m(&g.camera_from_tool, &Pose::translation(0.01, 0.0, 0.1));
        assert!((lead - MAX_LEAD_M).abs() < 1e-12, "{lead}");
        assert!((g.jaw_rad - (0.3 + MAX_JAW_LEAD_RAD)).abs() < 1e-12);
    }

    #[test]
    fn switching_the_arm_engages_the_new_arm_from_its_own_pose() {
        let mut t = Teleop::default();
        let speeds = TeleopSpeeds::default();
        let t0 = Timestamp::from_secs_f64(1.0);
        let r = robot(t0);
        let held = TeleopInput {
            clutch: true,
            velocity: [1.0, 0.0, 0.0],
            ..TeleopInput::default()
        };
        // The clutch held on PSM1 for a few frames, moving it +x.
        for k in 0..5 {
            let g = t
                .update(
                    ArmId::Psm1,
                    &held,
                    &speeds,
                    Some(&r),
                    t0.add_secs_f64(0.02 * f64::from(k)),
                )
                .unwrap();
            assert!(g.psm2.is_none());
        }
        // Pressing 2 (or the picker) with the clutch still held.
        let switched = t
            .update(ArmId::Psm2, &held, &speeds, Some(&r), t0.add_secs_f64(0.1))
            .unwrap();
        assert!(switched.psm1.is_none(), "{switched:?}");
        let g = switched.psm2.unwrap();
        let psm2_measured = Pose::translation(-0.01, 0.0, 0.1);
        let d = translation_distance_m(&g.camera_from_tool, &psm2_measured);
        assert!(
            d < 1e-12,
            "PSM2's first goal is {d} m from PSM2's measured pose: {:?}",
            g.camera_from_tool.translation.vector
        );
        assert_eq!(t.engaged_arm(), Some(ArmId::Psm2));
        // Back to PSM1: PSM1's old goal was dropped, it re-engages at its measured pose.
        let back = t
            .update(ArmId::Psm1, &held, &speeds, Some(&r), t0.add_secs_f64(0.12))
            .unwrap();
        assert!(back.psm2.is_none());
        let d = translation_distance_m(
            &back.psm1.unwrap().camera_from_tool,
            &Pose::translation(0.01, 0.0, 0.1),
        );
        assert!(d < 1e-12, "PSM1 re-engaged {d} m from its measured pose");
    }
}
