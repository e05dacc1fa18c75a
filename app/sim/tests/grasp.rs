//! Grasping from jaw geometry and contact: the scene alone, tools driven directly.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::print_stdout,
    clippy::float_cmp,
    missing_docs
)]

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use srt_core::frames::{ArmId, Bimanual, Pose};
use srt_sim::scene::{NeedleSpec, ObjectKind, Scene, SceneSpec, ToolState};

const DT: f64 = 0.001;

/// A tool pointing straight down with its hinge axis along `hinge`, origin at `origin`.
fn tool_down(origin: Point3<f64>, hinge: Vector3<f64>, jaw_rad: f64) -> ToolState {
    let z = -Vector3::z();
    let x = hinge.normalize();
    let y = z.cross(&x);
    let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
        Matrix3::from_columns(&[x, y, z]),
    ));
    let tool = Pose::from_parts(Translation3::from(origin.coords), r);
    let shaft = Pose::from_parts(Translation3::from(origin.coords - z * 0.0091), r);
    ToolState {
        workspace_from_tool: tool,
        workspace_from_shaft: shaft,
        jaw_rad,
    }
}

/// Parked far away, jaws half open.
fn parked(x: f64) -> ToolState {
    tool_down(Point3::new(x, -0.04, 0.05), Vector3::x(), 0.3)
}

fn needle_scene() -> (Scene, NeedleSpec) {
    let spec = SceneSpec::default();
    let mut scene = Scene::new(&spec);
    let needle = NeedleSpec::default();
    let z = spec.pad.top_m() + needle.wire_radius_m;
    scene.add_needle(&needle, &Pose::translation(0.0, 0.0, z));
    (scene, needle)
}

#[test]
#[ignore]
fn trace_needle_close() {
    let (mut scene, needle) = needle_scene();
    // Grasp at φ = π/2: wire at (0, R), tangent −x.
    let g = Point3::new(
        0.0,
        needle.radius_m,
        scene.pad_top_m() + needle.wire_radius_m,
    );
    let depth = 0.009 - 0.0007;
    let origin = g + Vector3::z() * depth;
    let mut jaw = 0.8;
    for k in 0..1500 {
        if k > 200 {
            jaw = (jaw - 1.5 * DT).max(-0.3);
        }
        let tools = Bimanual::new(tool_down(origin, -Vector3::x(), jaw), parked(-0.03));
        scene.step(DT, &tools);
        if k % 50 == 0 {
            let pose = scene.instrument_pose(ArmId::Psm1).unwrap();
            let faces = scene.needle_face_distances(pose);
            let (_, n) = scene.needle().unwrap();
            println!(
                "{k} jaw {:.3} eff {:.3} faces {:?} held {:?} needle {:?}",
                jaw,
                pose.jaw_rad,
                faces,
                scene.held_by(ArmId::Psm1),
                (n.translation.vector * 1e3).as_slice()
            );
        }
    }
}
