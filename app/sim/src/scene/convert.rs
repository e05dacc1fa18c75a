//! Conversions between srt-core's `f64` nalgebra poses in metres and rapier's `f32` glam
//! types in MILLIMETRES.
//!
//! rapier runs in millimetres because parry's contact queries use absolute tolerances tuned
//! for shapes of about unit size: with millimetre-sized jaws and needle wire expressed in
//! metres (`f32`), cuboid–capsule contacts come out with wrong distances and normals. In
//! millimetres the instruments and objects are unit-sized, as parry expects.

use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose as RPose, Rotation as RRotation, Vector as RVector};
use srt_core::frames::Pose;

/// rapier length units per metre.
pub const UNITS_PER_M: f64 = 1000.0;

/// A length in metres as rapier's.
pub fn len(m: f64) -> f32 {
    (m * UNITS_PER_M) as f32
}

/// A position or displacement in metres as rapier's.
pub fn vec3(x_m: f64, y_m: f64, z_m: f64) -> RVector {
    RVector::new(len(x_m), len(y_m), len(z_m))
}

/// A workspace pose as rapier's.
pub fn to_rapier(pose: &Pose) -> RPose {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    RPose::from_parts(
        vec3(t.x, t.y, t.z),
        RRotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// A rapier pose as srt-core's.
pub fn from_rapier(pose: &RPose) -> Pose {
    let t = pose.translation;
    let q = pose.rotation;
    Pose::from_parts(
        Translation3::new(
            f64::from(t.x) / UNITS_PER_M,
            f64::from(t.y) / UNITS_PER_M,
            f64::from(t.z) / UNITS_PER_M,
        ),
        UnitQuaternion::from_quaternion(Quaternion::new(
            f64::from(q.w),
            f64::from(q.x),
            f64::from(q.y),
            f64::from(q.z),
        )),
    )
}

/// A rapier position or velocity as metres (per second).
pub fn vec_from_rapier(v: RVector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z)) / UNITS_PER_M
}

/// A rapier direction (unit vector, no scaling).
pub fn dir_from_rapier(v: RVector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_the_pose_to_f32_precision() {
        let pose = Pose::from_parts(
            Translation3::new(0.03, -0.01, 0.02),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        );
        let back = from_rapier(&to_rapier(&pose));
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-8);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-6);
    }
}
