//! Modified-DH chains (the dVRK's convention, as cisst applies it), forward kinematics, the
//! geometric Jacobian, and the PSM's inverse kinematics.
//!
//! Each link is `T = RotX(alpha) · TransX(A) · RotZ(theta) · TransZ(D)`; a revolute joint adds
//! `offset + q` to `theta`, a prismatic one adds `offset + q` to `D`. Joint `i` moves about
//! (or along) the z axis of frame `i`.

use nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use srt_core::frames::Pose;

/// How a joint moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    /// Rotation about the link's z axis, radians.
    Revolute,
    /// Translation along the link's z axis, metres.
    Prismatic,
}

/// One modified-DH link.
#[derive(Debug, Clone, PartialEq)]
pub struct DhLink {
    /// Joint name from the file (`yaw`, `insertion`, …).
    pub name: String,
    /// Twist about the previous x axis, radians.
    pub alpha_rad: f64,
    /// Length along the previous x axis, metres.
    pub a_m: f64,
    /// Constant rotation about z, radians.
    pub theta_rad: f64,
    /// Constant offset along z, metres.
    pub d_m: f64,
    /// Joint offset (radians for revolute, metres for prismatic) added to `q`.
    pub offset: f64,
    /// Revolute or prismatic.
    pub joint_type: JointType,
    /// Joint limits `(min, max)` in the joint's unit, where the file gives them.
    pub limits: Option<(f64, f64)>,
}

impl DhLink {
    /// This link's transform for joint value `q`.
    pub fn transform(&self, q: f64) -> Pose {
        let (theta, d) = match self.joint_type {
            JointType::Revolute => (self.theta_rad + self.offset + q, self.d_m),
            JointType::Prismatic => (self.theta_rad, self.d_m + self.offset + q),
        };
        let twist = Pose::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha_rad),
        );
        let along_x = Pose::translation(self.a_m, 0.0, 0.0);
        let turn = Pose::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
        );
        let along_z = Pose::translation(0.0, 0.0, d);
        twist * along_x * turn * along_z
    }

    /// Whether `q` is finite and within this joint's limits.
    pub fn within_limits(&self, q: f64) -> bool {
        q.is_finite() && self.limits.is_none_or(|(lo, hi)| (lo..=hi).contains(&q))
    }

    /// `q` clamped into this joint's limits (unchanged where there are none).
    pub fn clamp(&self, q: f64) -> f64 {
        match self.limits {
            Some((lo, hi)) => q.clamp(lo, hi),
            None => q,
        }
    }
}

/// A serial chain of modified-DH links.
#[derive(Debug, Clone, PartialEq)]
pub struct DhChain {
    /// Links from the base outwards.
    pub links: Vec<DhLink>,
}

impl DhChain {
    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.links.len()
    }

    /// `base_from_end` for joint values `q` (extra values are ignored; missing ones are 0).
    pub fn forward(&self, q: &[f64]) -> Pose {
        self.links
            .iter()
            .enumerate()
            .fold(Pose::identity(), |acc, (i, link)| {
                acc * link.transform(q.get(i).copied().unwrap_or(0.0))
            })
    }

    /// `base_from_frame_i` for every link (frame `i` moves with joint `i`).
    pub fn frames(&self, q: &[f64]) -> Vec<Pose> {
        let mut acc = Pose::identity();
        self.links
            .iter()
            .enumerate()
            .map(|(i, link)| {
                acc *= link.transform(q.get(i).copied().unwrap_or(0.0));
                acc
            })
            .collect()
    }
}

/// The PSM chain with its tool-tip offset: `rcm_from_tool(q)`.
#[derive(Debug, Clone)]
pub struct PsmKinematics {
    /// Six joints: yaw, pitch, insertion, roll, wrist pitch, wrist yaw.
    pub chain: DhChain,
    /// Last wrist frame to the reported tool frame.
    pub wrist_from_tooltip: Pose,
}

/// What inverse kinematics achieved.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Joint values, within the limits.
    pub q: [f64; 6],
    /// Remaining position error, metres.
    pub position_error_m: f64,
    /// Remaining rotation error, radians.
    pub rotation_error_rad: f64,
    /// Joints that sit at a limit in the solution while the target asked for more.
    pub limited_joints: Vec<usize>,
}

impl IkSolution {
    /// Whether the solution reaches the target within `position_m` and `rotation_rad`.
    pub fn reached(&self, position_m: f64, rotation_rad: f64) -> bool {
        self.position_error_m <= position_m && self.rotation_error_rad <= rotation_rad
    }
}

/// Position within which IK counts as converged, metres.
const IK_TOLERANCE_M: f64 = 1e-9;
/// Rotation within which IK counts as converged, radians.
const IK_TOLERANCE_RAD: f64 = 1e-9;

impl PsmKinematics {
    /// `rcm_from_tool` for joint values `q`.
    pub fn forward(&self, q: &[f64; 6]) -> Pose {
        self.chain.forward(q) * self.wrist_from_tooltip
    }

    /// Geometric Jacobian in the RCM frame (rows: linear velocity, angular velocity) of the
    /// tool frame's origin.
    pub fn jacobian(&self, q: &[f64; 6]) -> Matrix6<f64> {
        let frames = self.chain.frames(q);
        let tip = (frames[5] * self.wrist_from_tooltip).translation.vector;
        let mut j = Matrix6::zeros();
        for (i, frame) in frames.iter().enumerate() {
            let z = frame.rotation * Vector3::z();
            let column = match self.chain.links[i].joint_type {
                JointType::Revolute => {
                    let lever = tip - frame.translation.vector;
                    let linear = z.cross(&lever);
                    Vector6::new(linear.x, linear.y, linear.z, z.x, z.y, z.z)
                }
                JointType::Prismatic => Vector6::new(z.x, z.y, z.z, 0.0, 0.0, 0.0),
            };
            j.set_column(i, &column);
        }
        j
    }

    /// Joint values reaching `rcm_from_tool` (or the nearest the limits allow), starting from
    /// `seed`. Damped least squares with the limits projected after every step; the remote
    /// centre of motion holds by construction, since the first three joints pivot about it.
    pub fn inverse(&self, rcm_from_tool: &Pose, seed: &[f64; 6]) -> IkSolution {
        const MAX_ITERATIONS: usize = 60;
        // Damping keeps steps finite near singular configurations (tool close to the RCM).
        const DAMPING: f64 = 1e-4;
        let mut q = *seed;
        for (i, link) in self.chain.links.iter().enumerate() {
            q[i] = link.clamp(q[i]);
        }
        let mut best = (f64::INFINITY, q);
        for _ in 0..MAX_ITERATIONS {
            let error = pose_error(rcm_from_tool, &self.forward(&q));
            let cost = error.fixed_rows::<3>(0).norm() + 0.01 * error.fixed_rows::<3>(3).norm();
            if cost < best.0 {
                best = (cost, q);
            }
            if error.fixed_rows::<3>(0).norm() < IK_TOLERANCE_M
                && error.fixed_rows::<3>(3).norm() < IK_TOLERANCE_RAD
            {
                break;
            }
            let j = self.jacobian(&q);
            let jjt = j * j.transpose() + Matrix6::identity() * DAMPING * DAMPING;
            let Some(step) = jjt.lu().solve(&error).map(|y| j.transpose() * y) else {
                break;
            };
            // Long steps from a cold seed overshoot; cap them so the iteration stays local.
            let scale = (0.5 / step.amax()).min(1.0);
            for (i, link) in self.chain.links.iter().enumerate() {
                q[i] = link.clamp(q[i] + scale * step[i]);
            }
        }
        let q = best.1;
        let error = pose_error(rcm_from_tool, &self.forward(&q));
        let position_error_m = error.fixed_rows::<3>(0).norm();
        let rotation_error_rad = error.fixed_rows::<3>(3).norm();
        let limited_joints = if position_error_m > 1e-6 || rotation_error_rad > 1e-5 {
            self.chain
                .links
                .iter()
                .enumerate()
                .filter(|(i, link)| {
                    link.limits
                        .is_some_and(|(lo, hi)| q[*i] <= lo + 1e-9 || q[*i] >= hi - 1e-9)
                })
                .map(|(i, _)| i)
                .collect()
        } else {
            Vec::new()
        };
        IkSolution {
            q,
            position_error_m,
            rotation_error_rad,
            limited_joints,
        }
    }
}

/// `[position error; rotation error as a rotation vector]` taking `current` to `target`, both
/// expressed in the base frame.
pub fn pose_error(target: &Pose, current: &Pose) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dvrk_data::DvrkData;
    use proptest::prelude::*;

    fn psm() -> PsmKinematics {
        let data = DvrkData::load_default().unwrap();
        PsmKinematics {
            chain: data.psm.chain,
            wrist_from_tooltip: data.psm.wrist_from_tooltip,
        }
    }

    #[test]
    fn the_tool_moves_along_the_shaft_with_insertion_and_pivots_about_the_rcm() {
        let psm = psm();
        let q0 = [0.1, -0.2, 0.10, 0.3, 0.0, 0.0];
        let mut q1 = q0;
        q1[2] += 0.05;
        let p0 = psm.forward(&q0).translation.vector;
        let p1 = psm.forward(&q1).translation.vector;
        assert!(((p1 - p0).norm() - 0.05).abs() < 1e-12);
        // The shaft line goes through the RCM (origin): p0 and p1 are collinear with it.
        assert!(p0.cross(&p1).norm() < 1e-12);
        // Insertion 0.1 m puts the wrist 0.1 − 0.4318 + 0.4162 m from the RCM; the tool tip
        // is 9.1 mm further at most (the pitch-to-yaw link).
        let wrist = psm.chain.frames(&q0)[4].translation.vector.norm();
        assert!((wrist - (0.1 - 0.4318 + 0.4162)).abs() < 1e-12, "{wrist}");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let psm = psm();
        let q = [0.2, -0.3, 0.12, 0.5, 0.4, -0.3];
        let j = psm.jacobian(&q);
        let h = 1e-7;
        for i in 0..6 {
            let mut qp = q;
            qp[i] += h;
            let d = pose_error(&psm.forward(&qp), &psm.forward(&q)) / h;
            assert!(
                (j.column(i) - d).norm() < 1e-5,
                "column {i}: {} vs {}",
                j.column(i),
                d
            );
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn inverse_recovers_reachable_poses(
            q1 in -1.2f64..1.2, q2 in -0.8f64..0.8, q3 in 0.06f64..0.22,
            q4 in -2.0f64..2.0, q5 in -1.2f64..1.2, q6 in -1.2f64..1.2,
            d in prop::array::uniform6(-0.05f64..0.05),
        ) {
            let psm = psm();
            let q = [q1, q2, q3, q4, q5, q6];
            let target = psm.forward(&q);
            let seed: [f64; 6] = std::array::from_fn(|i| q[i] + d[i]);
            let s = psm.inverse(&target, &seed);
            prop_assert!(s.reached(1e-7, 1e-6), "{s:?}");
            prop_assert!(s.limited_joints.is_empty());
        }
    }

    #[test]
    fn targets_beyond_the_insertion_limit_are_clipped_and_reported() {
        let psm = psm();
        let q = [0.1, 0.1, 0.23, 0.0, 0.0, 0.0];
        let reach = psm.forward(&q);
        // 3 cm further along the shaft than the 0.24 m insertion limit allows.
        let shaft = reach.translation.vector.normalize();
        let mut beyond = reach;
        beyond.translation.vector += shaft * 0.04;
        let s = psm.inverse(&beyond, &q);
        assert!((s.q[2] - 0.24).abs() < 1e-9, "{:?}", s.q);
        assert_eq!(s.limited_joints, vec![2]);
        assert!(
            (s.position_error_m - 0.03).abs() < 1e-3,
            "{}",
            s.position_error_m
        );
    }
}
