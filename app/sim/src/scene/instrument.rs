//! Instrument geometry in the tool frame: two jaws hinged on the tool x axis, the wrist and the
//! shaft.
//!
//! Tool frame: origin on the jaw hinge, z along the closed jaws away from the shaft, x the
//! hinge axis. Jaw A turns by `+jaw/2` about x (toward −y), jaw B by `−jaw/2` (toward +y).
//! Each jaw's frame has its origin on the hinge and z along the jaw; the jaw is a box whose
//! gripping face is that frame's y = 0 plane (facing +y on jaw A, −y on jaw B), so closed jaws
//! (`jaw = 0`) meet face to face.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use srt_core::frames::Pose;

use super::spec::InstrumentSpec;

/// One of the two jaws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Jaw {
    /// Turned by `+jaw/2` about the hinge, on the tool's −y side.
    A,
    /// Turned by `−jaw/2` about the hinge, on the tool's +y side.
    B,
}

impl Jaw {
    /// Both jaws.
    pub const BOTH: [Jaw; 2] = [Jaw::A, Jaw::B];

    /// Index (A = 0).
    pub const fn index(self) -> usize {
        match self {
            Jaw::A => 0,
            Jaw::B => 1,
        }
    }

    /// +1 for A, −1 for B: the side of the gripping face's normal along the jaw frame's y.
    pub const fn face_sign(self) -> f64 {
        match self {
            Jaw::A => 1.0,
            Jaw::B => -1.0,
        }
    }
}

/// Where every part of one instrument is, in the workspace frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstrumentPose {
    /// The tool frame.
    pub workspace_from_tool: Pose,
    /// Each jaw's hinge frame (A, B).
    pub workspace_from_jaw: [Pose; 2],
    /// Each jaw's box centre (A, B).
    pub workspace_from_jaw_box: [Pose; 2],
    /// The wrist capsule's axis, shaft end to hinge side.
    pub wrist: (Point3<f64>, Point3<f64>),
    /// The shaft capsule's axis, proximal end to the wrist.
    pub shaft: (Point3<f64>, Point3<f64>),
    /// The jaw angle the parts are drawn at, rad.
    pub jaw_rad: f64,
}

impl InstrumentPose {
    /// A pose at the midpoint of segment `a`–`b` with z along it (for capsules and cylinders).
    pub fn segment_pose(a: &Point3<f64>, b: &Point3<f64>) -> (Pose, f64) {
        let d = b - a;
        let len = d.norm();
        let rotation = if len > 1e-12 {
            UnitQuaternion::rotation_between(&Vector3::z(), &(d / len)).unwrap_or_else(|| {
                // Antiparallel: any half turn about a perpendicular axis.
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            })
        } else {
            UnitQuaternion::identity()
        };
        let mid = nalgebra::center(a, b);
        (
            Pose::from_parts(Translation3::from(mid.coords), rotation),
            0.5 * len,
        )
    }
}

/// The instrument's dimensions and the poses of its parts.
#[derive(Debug, Clone, PartialEq)]
pub struct InstrumentGeometry {
    /// The dimensions.
    pub spec: InstrumentSpec,
}

impl InstrumentGeometry {
    /// From the scene's instrument spec.
    pub fn new(spec: &InstrumentSpec) -> InstrumentGeometry {
        InstrumentGeometry { spec: spec.clone() }
    }

    /// A jaw's hinge frame in the tool frame at jaw angle `jaw_rad`.
    pub fn tool_from_jaw(&self, jaw: Jaw, jaw_rad: f64) -> Pose {
        let half = 0.5 * jaw_rad * jaw.face_sign();
        Pose::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), half),
        )
    }

    /// A jaw's box centre in its hinge frame.
    pub fn jaw_from_box(&self, jaw: Jaw) -> Pose {
        let s = &self.spec;
        Pose::translation(
            0.0,
            -0.5 * s.jaw_thickness_m * jaw.face_sign(),
            0.5 * s.jaw_length_m,
        )
    }

    /// Half extents of a jaw box, m.
    pub fn jaw_half_extents_m(&self) -> Vector3<f64> {
        let s = &self.spec;
        Vector3::new(
            0.5 * s.jaw_width_m,
            0.5 * s.jaw_thickness_m,
            0.5 * s.jaw_length_m,
        )
    }

    /// Every part for the tool at `workspace_from_tool`, the shaft at `workspace_from_shaft`
    /// (origin at the shaft's end, z along it toward the tool) and jaw angle `jaw_rad`.
    pub fn pose(
        &self,
        workspace_from_tool: &Pose,
        workspace_from_shaft: &Pose,
        jaw_rad: f64,
    ) -> InstrumentPose {
        let jaws = Jaw::BOTH.map(|j| workspace_from_tool * self.tool_from_jaw(j, jaw_rad));
        let boxes = [
            jaws[0] * self.jaw_from_box(Jaw::A),
            jaws[1] * self.jaw_from_box(Jaw::B),
        ];
        let shaft_end = Point3::from(workspace_from_shaft.translation.vector);
        let shaft_axis = workspace_from_shaft.rotation * Vector3::z();
        let hinge = Point3::from(workspace_from_tool.translation.vector);
        // The wrist ends a radius short of the hinge so that its rounded end reaches the hinge
        // but not the jaws' gripping length.
        let to_hinge = hinge - shaft_end;
        let wrist_end = if to_hinge.norm() > self.spec.wrist_radius_m {
            hinge - to_hinge.normalize() * self.spec.wrist_radius_m
        } else {
            shaft_end
        };
        InstrumentPose {
            workspace_from_tool: *workspace_from_tool,
            workspace_from_jaw: jaws,
            workspace_from_jaw_box: boxes,
            wrist: (shaft_end, wrist_end),
            shaft: (shaft_end - shaft_axis * self.spec.shaft_length_m, shaft_end),
            jaw_rad,
        }
    }

    /// Where `p` (workspace) is relative to jaw `jaw`'s gripping face: `(height above the face
    /// on its gripping side, along the jaw from the hinge, across the jaw from its midline)`.
    pub fn face_coordinates(
        &self,
        pose: &InstrumentPose,
        jaw: Jaw,
        p: &Point3<f64>,
    ) -> (f64, f64, f64) {
        let local = pose.workspace_from_jaw[jaw.index()].inverse_transform_point(p);
        (local.y * jaw.face_sign(), local.z, local.x)
    }

    /// Whether a sphere of radius `radius_m` at `p` touches jaw `jaw`'s gripping face (within
    /// `tolerance_m`) from the gripping side.
    pub fn touches_face(
        &self,
        pose: &InstrumentPose,
        jaw: Jaw,
        p: &Point3<f64>,
        radius_m: f64,
        tolerance_m: f64,
    ) -> bool {
        let (height, along, across) = self.face_coordinates(pose, jaw, p);
        height >= -0.5 * radius_m
            && height <= radius_m + tolerance_m
            && (0.0..=self.spec.jaw_length_m).contains(&along)
            && across.abs() <= 0.5 * self.spec.jaw_width_m + 0.5 * radius_m
    }

    /// Whether `p` lies between the two gripping faces, within the jaws' length and width
    /// (widened by `radius_m`).
    pub fn between_faces(&self, pose: &InstrumentPose, p: &Point3<f64>, radius_m: f64) -> bool {
        Jaw::BOTH.iter().all(|j| {
            let (height, along, across) = self.face_coordinates(pose, *j, p);
            height >= -0.5 * radius_m
                && (0.0..=self.spec.jaw_length_m).contains(&along)
                && across.abs() <= 0.5 * self.spec.jaw_width_m + radius_m
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_jaws_meet_face_to_face_and_open_symmetrically() {
        let g = InstrumentGeometry::new(&InstrumentSpec::default());
        let tip = |jaw, angle| {
            (g.tool_from_jaw(jaw, angle) * Point3::new(0.0, 0.0, g.spec.jaw_length_m)).coords
        };
        assert!((tip(Jaw::A, 0.0) - tip(Jaw::B, 0.0)).norm() < 1e-15);
        let (a, b) = (tip(Jaw::A, 0.6), tip(Jaw::B, 0.6));
        assert!(a.y < 0.0 && b.y > 0.0 && (a.y + b.y).abs() < 1e-15);
        let gap = b.y - a.y;
        assert!((gap - 2.0 * g.spec.jaw_length_m * 0.3_f64.sin()).abs() < 1e-12);
        // The boxes lie outside the gap: their centres are beyond the faces.
        let tool = Pose::identity();
        let shaft = Pose::translation(0.0, 0.0, -0.009);
        let pose = g.pose(&tool, &shaft, 0.6);
        let centre_a = Point3::from(pose.workspace_from_jaw_box[0].translation.vector);
        assert!(g.face_coordinates(&pose, Jaw::A, &centre_a).0 < 0.0);
        let mid = Point3::new(0.0, 0.0, 0.005);
        assert!(g.between_faces(&pose, &mid, 0.0005));
        assert!(!g.touches_face(&pose, Jaw::A, &mid, 0.0005, 1e-4));
    }
}
