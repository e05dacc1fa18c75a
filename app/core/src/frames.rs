//! Poses named by their frames, arm targets and the two-arm container.
//!
//! A pose is an [`Isometry3<f64>`] named `a_from_b`: it maps coordinates in frame `b` into frame
//! `a`. The method's one frame of reference is the endoscope tip (the camera frame `c`), so the
//! pose the robot reports and the one a policy targets are both `camera_from_tool`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A rigid transform `a_from_b` in metres and radians.
pub type Pose = Isometry3<f64>;

/// One of the two patient-side manipulators the policies drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArmId {
    /// PSM1 (on most dVRK set-ups the right hand).
    Psm1,
    /// PSM2 (on most dVRK set-ups the left hand).
    Psm2,
}

impl ArmId {
    /// Both arms in action-vector order: `psm1` first, then `psm2`.
    pub const ALL: [ArmId; 2] = [ArmId::Psm1, ArmId::Psm2];

    /// The arm's index in the action vector.
    pub const fn index(self) -> usize {
        match self {
            ArmId::Psm1 => 0,
            ArmId::Psm2 => 1,
        }
    }

    /// The dVRK's name for the arm (`PSM1`, `PSM2`), as used in its ROS topics.
    pub const fn dvrk_name(self) -> &'static str {
        match self {
            ArmId::Psm1 => "PSM1",
            ArmId::Psm2 => "PSM2",
        }
    }

    /// The lower-case name used in datasets and bundles (`psm1`, `psm2`).
    pub const fn key(self) -> &'static str {
        match self {
            ArmId::Psm1 => "psm1",
            ArmId::Psm2 => "psm2",
        }
    }
}

impl std::fmt::Display for ArmId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.dvrk_name())
    }
}

/// One value per arm, `psm1` and `psm2`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Bimanual<T> {
    /// PSM1's value.
    pub psm1: T,
    /// PSM2's value.
    pub psm2: T,
}

impl<T> Bimanual<T> {
    /// Both arms' values.
    pub const fn new(psm1: T, psm2: T) -> Self {
        Self { psm1, psm2 }
    }

    /// The value of `arm`.
    pub fn get(&self, arm: ArmId) -> &T {
        match arm {
            ArmId::Psm1 => &self.psm1,
            ArmId::Psm2 => &self.psm2,
        }
    }

    /// The value of `arm`, mutably.
    pub fn get_mut(&mut self, arm: ArmId) -> &mut T {
        match arm {
            ArmId::Psm1 => &mut self.psm1,
            ArmId::Psm2 => &mut self.psm2,
        }
    }

    /// Applies `f` to each arm's value.
    pub fn map<U>(self, mut f: impl FnMut(ArmId, T) -> U) -> Bimanual<U> {
        Bimanual {
            psm1: f(ArmId::Psm1, self.psm1),
            psm2: f(ArmId::Psm2, self.psm2),
        }
    }

    /// Both values by reference.
    pub fn as_ref(&self) -> Bimanual<&T> {
        Bimanual {
            psm1: &self.psm1,
            psm2: &self.psm2,
        }
    }

    /// `(arm, value)` pairs in action-vector order.
    pub fn iter(&self) -> impl Iterator<Item = (ArmId, &T)> {
        [(ArmId::Psm1, &self.psm1), (ArmId::Psm2, &self.psm2)].into_iter()
    }
}

impl<T, E> Bimanual<Result<T, E>> {
    /// The arms' values if both are `Ok`, else the first error in action-vector order.
    pub fn transpose(self) -> Result<Bimanual<T>, E> {
        Ok(Bimanual {
            psm1: self.psm1?,
            psm2: self.psm2?,
        })
    }
}

/// What one arm is told to reach: a tool pose in the camera frame and a jaw angle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArmTarget {
    /// Tool-tip pose in the endoscope (camera) frame.
    pub camera_from_tool: Pose,
    /// Jaw opening, radians (absolute in every representation).
    pub jaw_rad: f64,
}

impl ArmTarget {
    /// A target from a pose and a jaw angle.
    pub const fn new(camera_from_tool: Pose, jaw_rad: f64) -> Self {
        Self {
            camera_from_tool,
            jaw_rad,
        }
    }

    /// Whether every number in the target is finite.
    pub fn is_finite(&self) -> bool {
        pose_is_finite(&self.camera_from_tool) && self.jaw_rad.is_finite()
    }

    /// Linear interpolation in position and jaw, spherical in rotation; `alpha = 0` gives
    /// `self`, `alpha = 1` gives `other`.
    pub fn interpolate(&self, other: &ArmTarget, alpha: f64) -> ArmTarget {
        ArmTarget {
            camera_from_tool: interpolate_pose(
                &self.camera_from_tool,
                &other.camera_from_tool,
                alpha,
            ),
            jaw_rad: self.jaw_rad + (other.jaw_rad - self.jaw_rad) * alpha,
        }
    }
}

/// A target for both arms.
pub type BimanualTarget = Bimanual<ArmTarget>;

impl BimanualTarget {
    /// Whether every number in both targets is finite.
    pub fn is_finite(&self) -> bool {
        self.psm1.is_finite() && self.psm2.is_finite()
    }

    /// Arm-wise [`ArmTarget::interpolate`].
    pub fn interpolate(&self, other: &BimanualTarget, alpha: f64) -> BimanualTarget {
        Bimanual {
            psm1: self.psm1.interpolate(&other.psm1, alpha),
            psm2: self.psm2.interpolate(&other.psm2, alpha),
        }
    }
}

/// Whether every component of a pose is finite.
pub fn pose_is_finite(pose: &Pose) -> bool {
    pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite())
}

/// A pose from a translation in metres and a rotation.
pub fn pose_from_parts(translation_m: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Pose {
    Isometry3::from_parts(Translation3::from(translation_m), rotation)
}

/// Distance between the origins of two poses, metres.
pub fn translation_distance_m(a: &Pose, b: &Pose) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

/// Angle of the rotation between two poses, radians in `[0, π]`.
pub fn rotation_distance_rad(a: &Pose, b: &Pose) -> f64 {
    a.rotation.angle_to(&b.rotation)
}

/// Linear in translation, slerp in rotation (shortest arc).
pub fn interpolate_pose(a: &Pose, b: &Pose, alpha: f64) -> Pose {
    let translation = a.translation.vector.lerp(&b.translation.vector, alpha);
    // `try_slerp` fails only for antipodal rotations (angle π), where any arc is shortest:
    // fall back to the nearer endpoint rather than invent a direction.
    let rotation = a
        .rotation
        .try_slerp(&b.rotation, alpha, 1e-12)
        .unwrap_or(if alpha < 0.5 { a.rotation } else { b.rotation });
    pose_from_parts(translation, rotation)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn interpolation_is_linear_in_position_and_slerp_in_rotation() {
        let a = ArmTarget::new(Pose::identity(), 0.0);
        let b = ArmTarget::new(
            pose_from_parts(
                Vector3::new(0.02, -0.04, 0.1),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2),
            ),
            1.0,
        );
        let mid = a.interpolate(&b, 0.25);
        assert!(
            (mid.camera_from_tool.translation.vector - Vector3::new(0.005, -0.01, 0.025)).norm()
                < 1e-12
        );
        assert!((mid.camera_from_tool.rotation.angle() - FRAC_PI_2 * 0.25).abs() < 1e-12);
        assert!((mid.jaw_rad - 0.25).abs() < 1e-12);
        assert_eq!(a.interpolate(&b, 0.0), a);
        let end = a.interpolate(&b, 1.0);
        assert!(rotation_distance_rad(&end.camera_from_tool, &b.camera_from_tool) < 1e-12);
    }

    #[test]
    fn non_finite_targets_are_detected() {
        let mut t = ArmTarget::new(Pose::identity(), 0.2);
        assert!(t.is_finite());
        t.jaw_rad = f64::NAN;
        assert!(!t.is_finite());
        let mut p = Pose::identity();
        p.translation.vector.x = f64::INFINITY;
        assert!(!ArmTarget::new(p, 0.0).is_finite());
    }

    #[test]
    fn bimanual_accessors_follow_action_vector_order() {
        let mut b = Bimanual::new(1, 2);
        assert_eq!(*b.get(ArmId::Psm1), 1);
        *b.get_mut(ArmId::Psm2) = 5;
        let order: Vec<_> = b.iter().map(|(arm, v)| (arm.index(), *v)).collect();
        assert_eq!(order, vec![(0, 1), (1, 5)]);
        assert_eq!(b.map(|_, v| v * 2), Bimanual::new(2, 10));
        let r: Result<Bimanual<i32>, &str> = Bimanual::new(Ok(1), Err("psm2")).transpose();
        assert_eq!(r, Err("psm2"));
    }
}
