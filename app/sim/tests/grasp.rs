//! Grasping from jaw geometry and contact: the scene alone, the instruments driven directly.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::print_stdout,
    clippy::float_cmp,
    missing_docs
)]

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use srt_core::frames::{ArmId, Bimanual, Pose};
use srt_sim::error_model::ErrorPreset;
use srt_sim::robot::RobotConfig;
use srt_sim::scene::{NeedleSpec, ObjectKind, Scene, SceneSpec, ToolState};
use srt_sim::simulator::Simulator;
use srt_sim::tasks::{Task, TaskSpec, expert_for};

const DT: f64 = 0.001;

/// A tool pointing straight down, hinge axis along `hinge`, hinge at `origin`.
fn tool_down(origin: Point3<f64>, hinge: Vector3<f64>, jaw_rad: f64) -> ToolState {
    let z = -Vector3::z();
    let x = hinge.normalize();
    let y = z.cross(&x);
    let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
        Matrix3::from_columns(&[x, y, z]),
    ));
    ToolState {
        workspace_from_tool: Pose::from_parts(Translation3::from(origin.coords), r),
        workspace_from_shaft: Pose::from_parts(Translation3::from(origin.coords - z * 0.0091), r),
        jaw_rad,
    }
}

/// The other instrument, parked out of the way.
fn parked() -> ToolState {
    tool_down(Point3::new(-0.03, -0.04, 0.05), Vector3::x(), 0.3)
}

struct Rig {
    scene: Scene,
    needle: NeedleSpec,
    /// The wire point at arc angle π/2, where the tests grasp (the wire runs along −x there).
    grasp: Point3<f64>,
}

impl Rig {
    fn new() -> Rig {
        let spec = SceneSpec::default();
        let mut scene = Scene::new(&spec);
        let needle = NeedleSpec::default();
        let z = spec.pad.top_m() + needle.wire_radius_m;
        scene.add_needle(&needle, &Pose::translation(0.0, 0.0, z));
        let grasp = Point3::new(0.0, needle.radius_m, z);
        Rig {
            scene,
            needle,
            grasp,
        }
    }

    /// The hinge for a grasp this far from the jaw tips, shifted by `offset`.
    fn origin(&self, offset: Vector3<f64>) -> Point3<f64> {
        self.grasp + Vector3::z() * (0.009 - 0.0007) + offset
    }

    fn step(&mut self, psm1: ToolState, seconds: f64) {
        for _ in 0..(seconds / DT).round() as usize {
            self.scene.step(DT, &Bimanual::new(psm1, parked()));
        }
    }

    /// Closes from `from` to `to` at 1.5 rad/s at `origin`.
    fn close(&mut self, origin: Point3<f64>, from: f64, to: f64) {
        let mut jaw = from;
        while jaw > to {
            jaw = (jaw - 1.5 * DT).max(to);
            self.step(tool_down(origin, -Vector3::x(), jaw), DT);
        }
        self.step(tool_down(origin, -Vector3::x(), to), 0.1);
    }

    fn needle_centre(&self) -> Vector3<f64> {
        self.scene.needle().unwrap().1.translation.vector
    }
}

#[test]
fn an_object_between_open_jaws_is_not_held() {
    let mut rig = Rig::new();
    let origin = rig.origin(Vector3::zeros());
    rig.step(tool_down(origin, -Vector3::x(), 0.8), 0.5);
    assert_eq!(rig.scene.held_by(ArmId::Psm1), None);
    assert_eq!(rig.scene.jaw_blocked_rad(ArmId::Psm1), None);
    assert!(rig.scene.grasp_events().is_empty());
}

#[test]
fn closing_on_the_needle_holds_it_and_it_follows_the_tool() {
    let mut rig = Rig::new();
    let origin = rig.origin(Vector3::zeros());
    rig.step(tool_down(origin, -Vector3::x(), 0.8), 0.2);
    rig.close(origin, 0.8, -0.3);
    assert_eq!(rig.scene.held_by(ArmId::Psm1), Some(ObjectKind::Needle));
    // The jaw stopped on the wire (about 2·asin(r/s) for wire radius r at s from the hinge),
    // not at the commanded −0.3 rad.
    let blocked = rig.scene.jaw_blocked_rad(ArmId::Psm1).unwrap();
    let expected = 2.0 * (rig.needle.wire_radius_m / (0.009 - 0.0007)).asin();
    assert!((blocked - expected).abs() < 0.06, "{blocked} vs {expected}");
    assert_eq!(rig.scene.jaw_rad(ArmId::Psm1), Some(blocked));
    // Lift 2 cm in a second: the needle comes along.
    let before = rig.needle_centre();
    for k in 1..=1000 {
        let lift = Vector3::z() * (0.02 * f64::from(k) / 1000.0);
        rig.step(tool_down(origin + lift, -Vector3::x(), -0.3), DT);
    }
    rig.step(
        tool_down(origin + Vector3::z() * 0.02, -Vector3::x(), -0.3),
        0.2,
    );
    let raised = rig.needle_centre() - before;
    assert!((raised.z - 0.02).abs() < 0.001, "raised {raised}");
    assert!(raised.xy().norm() < 0.001, "drifted {raised}");
    assert_eq!(rig.scene.held_by(ArmId::Psm1), Some(ObjectKind::Needle));
}

#[test]
fn one_jaw_touching_is_not_a_grasp() {
    let mut rig = Rig::new();
    // Jaw A (on the tool's −y side, here world −y) rests against the wire; closing part-way
    // pushes the needle but jaw B never reaches it.
    let origin = rig.origin(Vector3::y() * 0.0028);
    rig.step(tool_down(origin, -Vector3::x(), 0.8), 0.2);
    let pose = *rig.scene.instrument_pose(ArmId::Psm1).unwrap();
    let faces = rig.scene.needle_face_distances(&pose);
    assert!(
        faces[0].is_some_and(|d| d < 0.0003) && faces[1].is_none(),
        "{faces:?}"
    );
    rig.close(origin, 0.8, 0.5);
    assert_eq!(rig.scene.held_by(ArmId::Psm1), None);
    let pose = *rig.scene.instrument_pose(ArmId::Psm1).unwrap();
    let faces = rig.scene.needle_face_distances(&pose);
    assert!(faces[1].is_none(), "jaw B should not touch: {faces:?}");
}

#[test]
fn opening_releases_the_needle_and_it_falls_to_the_pad() {
    let mut rig = Rig::new();
    let origin = rig.origin(Vector3::zeros());
    rig.step(tool_down(origin, -Vector3::x(), 0.8), 0.2);
    rig.close(origin, 0.8, -0.3);
    let up = origin + Vector3::z() * 0.015;
    for k in 1..=600 {
        let lift = Vector3::z() * (0.015 * f64::from(k) / 600.0);
        rig.step(tool_down(origin + lift, -Vector3::x(), -0.3), DT);
    }
    assert_eq!(rig.scene.held_by(ArmId::Psm1), Some(ObjectKind::Needle));
    let held_z = rig.needle_centre().z;
    // Open: the jaw passes the blocked angle plus the margin, the grasp ends.
    let mut jaw = -0.3;
    while jaw < 0.8 {
        jaw += 3.0 * DT;
        rig.step(tool_down(up, -Vector3::x(), jaw), DT);
    }
    assert_eq!(rig.scene.held_by(ArmId::Psm1), None);
    rig.step(tool_down(up, -Vector3::x(), 0.8), 0.6);
    let rest = rig.scene.pad_top_m() + rig.needle.wire_radius_m;
    let z = rig.needle_centre().z;
    assert!(held_z > rest + 0.012, "was held at {held_z}");
    assert!((z - rest).abs() < 0.0008, "fell to {z}, pad rest {rest}");
    let events = rig.scene.grasp_events();
    assert_eq!(events.len(), 2, "{events:?}");
}

#[test]
fn a_jaw_closing_on_nothing_closes_fully() {
    let mut rig = Rig::new();
    let origin = Point3::new(0.02, -0.02, 0.03);
    rig.step(tool_down(origin, Vector3::x(), 0.8), 0.1);
    rig.close(origin, 0.8, -0.3);
    assert_eq!(rig.scene.held_by(ArmId::Psm1), None);
    assert_eq!(rig.scene.jaw_blocked_rad(ArmId::Psm1), None);
    assert_eq!(rig.scene.jaw_rad(ArmId::Psm1), Some(-0.3));
}

/// The needle's pose every 10 ms of 6 s of the expert's demonstration (it picks the needle up
/// in that time).
fn needle_trajectory(seed: u64) -> Vec<[u64; 7]> {
    let spec = TaskSpec::default_for(Task::NeedleHandover).unwrap();
    let mut sim = Simulator::new(
        RobotConfig::with_preset(ErrorPreset::Realistic, seed),
        &spec,
        seed,
    )
    .unwrap();
    let mut expert = expert_for(&spec, seed);
    let mut out = Vec::new();
    for _ in 0..600 {
        let targets = expert.act(&sim.observation());
        for (arm, t) in targets.iter() {
            sim.robot_mut()
                .command(srt_core::backend::RobotCommand {
                    arm,
                    command: srt_core::backend::ArmCommand::ServoCp {
                        camera_from_tool: t.camera_from_tool,
                        jaw_rad: t.jaw_rad,
                    },
                })
                .unwrap();
        }
        for _ in 0..10 {
            sim.step();
        }
        let p = sim.scene().needle().unwrap().1;
        let t = p.translation.vector;
        let q = p.rotation.coords;
        out.push([
            t.x.to_bits(),
            t.y.to_bits(),
            t.z.to_bits(),
            q.x.to_bits(),
            q.y.to_bits(),
            q.z.to_bits(),
            q.w.to_bits(),
        ]);
    }
    out
}

#[test]
fn the_same_seed_gives_the_same_trajectory_bit_for_bit() {
    let a = needle_trajectory(5);
    let b = needle_trajectory(5);
    assert_eq!(a, b);
    let c = needle_trajectory(6);
    assert_ne!(a, c, "another seed starts elsewhere");
    // It did move: the expert picked it up.
    let z0 = f64::from_bits(a[0][2]);
    let z1 = f64::from_bits(a[a.len() - 1][2]);
    assert!(z1 > z0 + 0.005, "{z0} -> {z1}");
}
