//! The curved needle's geometry in its own frame: an arc of the needle's radius in the local
//! xy plane, centred on the origin, from angle 0 (the swaged end, where the thread would be)
//! to `arc_rad` (the point), turning about +z.

use nalgebra::{Point3, Vector3};
use rapier3d::prelude::SharedShape;
use srt_core::frames::Pose;

use super::convert::{len, to_rapier};
use super::spec::NeedleSpec;

/// Where the needle's wire is.
#[derive(Debug, Clone, PartialEq)]
pub struct NeedleGeometry {
    /// Arc radius, m.
    pub radius_m: f64,
    /// Arc angle, rad.
    pub arc_rad: f64,
    /// Wire radius, m.
    pub wire_radius_m: f64,
}

impl NeedleGeometry {
    /// From the spec.
    pub fn new(spec: &NeedleSpec) -> NeedleGeometry {
        NeedleGeometry {
            radius_m: spec.radius_m,
            arc_rad: spec.arc_rad,
            wire_radius_m: spec.wire_radius_m,
        }
    }

    /// The wire's centre line at arc angle `phi_rad`, needle frame.
    pub fn point(&self, phi_rad: f64) -> Point3<f64> {
        Point3::new(
            self.radius_m * phi_rad.cos(),
            self.radius_m * phi_rad.sin(),
            0.0,
        )
    }

    /// The unit tangent at `phi_rad` (toward the point), needle frame.
    pub fn tangent(&self, phi_rad: f64) -> Vector3<f64> {
        Vector3::new(-phi_rad.sin(), phi_rad.cos(), 0.0)
    }

    /// The arc angle of the wire point nearest `p` (needle frame), clamped to the arc.
    pub fn nearest_phi(&self, p: &Point3<f64>) -> f64 {
        let phi = p.y.atan2(p.x);
        let phi = if phi < -0.5 * (std::f64::consts::TAU - self.arc_rad) {
            phi + std::f64::consts::TAU
        } else {
            phi
        };
        phi.clamp(0.0, self.arc_rad)
    }

    /// Distance from `p` (needle frame) to the wire's centre line, m.
    pub fn distance_to_wire(&self, p: &Point3<f64>) -> f64 {
        (p - self.point(self.nearest_phi(p))).norm()
    }

    /// Capsules along the arc, as one compound shape for rapier.
    pub fn shape(&self, segments: usize) -> SharedShape {
        let n = segments.max(2);
        let parts = (0..n)
            .map(|k| {
                let a = self.point(self.arc_rad * k as f64 / n as f64);
                let b = self.point(self.arc_rad * (k + 1) as f64 / n as f64);
                let (pose, half) = super::instrument::InstrumentPose::segment_pose(&a, &b);
                (
                    to_rapier(&pose),
                    SharedShape::capsule_z(len(half), len(self.wire_radius_m)),
                )
            })
            .collect();
        SharedShape::compound(parts)
    }

    /// The wire point at `phi_rad` in the workspace, for a needle at `workspace_from_needle`.
    pub fn workspace_point(&self, workspace_from_needle: &Pose, phi_rad: f64) -> Point3<f64> {
        workspace_from_needle * self.point(phi_rad)
    }
}
