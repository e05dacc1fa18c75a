//! Tissue pad behaviour: size under gravity, lifting a corner, resting on the table.
// Test helpers outside #[test] functions unwrap and print too.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use srt_xpbd::{AttachmentId, Collider, PadEdge, TissuePad, TissueParams};

const DT_S: f64 = 0.002;

fn gravity() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -9.81)
}

fn table() -> Collider {
    Collider::plane(Vector3::z(), 0.0).with_friction(0.5)
}

fn run(pad: &mut TissuePad, seconds: f64, colliders: &[Collider]) {
    for _ in 0..(seconds / DT_S).round() as usize {
        pad.step(DT_S, gravity(), colliders).unwrap();
        assert!(
            pad.positions()
                .iter()
                .all(|p| p.coords.iter().all(|c| c.is_finite())),
            "non-finite state"
        );
    }
}

/// Largest relative change of a grid-neighbour distance.
fn worst_strain(pad: &TissuePad) -> f64 {
    worst_strain_except(pad, usize::MAX)
}

/// Largest relative change of a grid-neighbour distance, ignoring links to `skip`.
fn worst_strain_except(pad: &TissuePad, skip: usize) -> f64 {
    let (nx, ny) = pad.grid_dims();
    let (dx, dy) = pad.spacing_m();
    let p = pad.positions();
    let mut worst = 0.0_f64;
    for j in 0..ny {
        for i in 0..nx {
            let k = pad.index(i, j).unwrap();
            if k == skip {
                continue;
            }
            if let Some(r) = pad.index(i + 1, j).filter(|r| *r != skip) {
                worst = worst.max(((p[r] - p[k]).norm() - dx).abs() / dx);
            }
            if let Some(u) = pad.index(i, j + 1).filter(|u| *u != skip) {
                worst = worst.max(((p[u] - p[k]).norm() - dy).abs() / dy);
            }
        }
    }
    worst
}

fn on_table(pinned_edges: Vec<PadEdge>) -> TissuePad {
    let params = TissueParams {
        world_from_pad: Isometry3::translation(0.0, 0.0, 0.00125),
        pinned_edges,
        ..TissueParams::default()
    };
    TissuePad::new(params).unwrap()
}

#[test]
fn pad_hanging_from_its_far_edge_keeps_its_size() {
    // Held vertically by its top edge, no table: the whole weight hangs on the membrane.
    let pose = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.1),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
    );
    let mut pad = TissuePad::new(TissueParams {
        world_from_pad: pose,
        pinned_edges: vec![PadEdge::MaxY],
        ..TissueParams::default()
    })
    .unwrap();
    let before = pad.positions().to_vec();
    run(&mut pad, 2.0, &[]);
    let (nx, ny) = pad.grid_dims();
    let p = pad.positions();
    let strain = worst_strain(&pad);
    let bottom = pad.corner_indices()[0];
    let top = pad.index(0, ny - 1).unwrap();
    let height = (p[top] - p[bottom]).norm();
    let width = (p[pad.corner_indices()[1]] - p[bottom]).norm();
    println!("hanging pad: strain {strain:.4}, height {height:.5}, width {width:.5}");
    assert!(strain < 0.03, "grid strain {strain}");
    assert!((height - 0.04).abs() < 0.04 * 0.03, "height {height}");
    assert!((width - 0.04).abs() < 0.04 * 0.03, "width {width}");
    for i in 0..nx {
        let k = pad.index(i, ny - 1).unwrap();
        assert!(p[k] == before[k], "the pinned edge moved");
    }
}

#[test]
fn lifting_a_corner_raises_it_and_its_neighbours() {
    let mut pad = on_table(vec![PadEdge::MaxY]);
    let rest = pad.positions().to_vec();
    let corner = pad.corner_indices()[0];
    let grip = AttachmentId(7);
    pad.attach(grip, corner, rest[corner]).unwrap();
    let steps: u32 = 250; // lift 2 cm over 0.5 s
    for s in 1..=steps {
        let target = rest[corner] + Vector3::new(0.0, 0.0, 0.02 * f64::from(s) / f64::from(steps));
        pad.move_attachment(grip, target).unwrap();
        pad.step(DT_S, gravity(), &[table()]).unwrap();
    }
    run(&mut pad, 0.5, &[table()]);
    let p = pad.positions();
    let (nx, ny) = pad.grid_dims();
    let lift = |i: usize, j: usize| {
        let k = pad.index(i, j).unwrap();
        p[k].z - rest[k].z
    };
    println!(
        "lift: corner {:.4}, neighbours {:.4} {:.4}, diagonal {:.4}, far {:.5}, strain {:.4}",
        lift(0, 0),
        lift(1, 0),
        lift(0, 1),
        lift(1, 1),
        lift(nx / 2, ny - 2),
        worst_strain_except(&pad, corner)
    );
    assert!(
        (lift(0, 0) - 0.02).abs() < 1e-3,
        "corner raised {}",
        lift(0, 0)
    );
    for (i, j) in [(1, 0), (0, 1), (1, 1), (2, 0), (0, 2)] {
        assert!(
            lift(i, j) > 0.01,
            "neighbour ({i},{j}) raised only {}",
            lift(i, j)
        );
    }
    // The glued edge stays put and the far side stays on the table.
    for i in 0..nx {
        let k = pad.index(i, ny - 1).unwrap();
        assert!(p[k] == rest[k], "pinned particle {k} moved");
    }
    assert!(
        lift(nx - 1, ny - 2).abs() < 1e-3,
        "far corner lifted {}",
        lift(nx - 1, ny - 2)
    );
    assert!(
        p.iter().all(|q| q.z > 0.00125 * 0.95),
        "a particle sank into the table"
    );
    // With the far edge glued 4 cm away, a corner lifted 2 cm straight up is at least
    // √(4² + 2²) = 4.47 cm from it: the sheet must stretch some 12% along that side. A point
    // grasp adds a concentration at the grasped particle itself.
    let strain = worst_strain_except(&pad, corner);
    assert!(strain < 0.3, "strain away from the grasp {strain}");
    assert!(pad.detach(grip));
}

#[test]
fn pad_dropped_on_the_table_rests_on_it() {
    let mut pad = TissuePad::new(TissueParams {
        world_from_pad: Isometry3::translation(0.01, 0.0, 0.01),
        pinned_edges: vec![],
        ..TissueParams::default()
    })
    .unwrap();
    run(&mut pad, 1.0, &[table()]);
    let half = 0.5 * pad.params().thickness_m;
    let lowest = pad
        .positions()
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    let highest = pad
        .positions()
        .iter()
        .map(|p| p.z)
        .fold(f64::NEG_INFINITY, f64::max);
    let speed = pad
        .velocities()
        .iter()
        .map(|v| v.norm())
        .fold(0.0, f64::max);
    println!("resting pad: lowest {lowest}, highest {highest}, speed {speed}");
    assert!(lowest > 0.95 * half, "penetrates: lowest centre {lowest}");
    assert!(
        highest < 1.2 * half,
        "not flat on the table: highest {highest}"
    );
    assert!(worst_strain(&pad) < 0.03);
    assert!(speed < 1e-3, "still moving at {speed}");
}

#[test]
fn pad_draped_over_a_sphere_does_not_penetrate_it() {
    let ball = Collider::sphere(Point3::new(0.0, 0.0, 0.0), 0.01);
    let mut pad = TissuePad::new(TissueParams {
        world_from_pad: Isometry3::translation(0.0, 0.0, 0.015),
        pinned_edges: vec![],
        ..TissueParams::default()
    })
    .unwrap();
    run(&mut pad, 1.0, &[ball, table()]);
    let half = 0.5 * pad.params().thickness_m;
    let clearance = pad
        .positions()
        .iter()
        .map(|p| ball.signed_distance(p).0)
        .fold(f64::INFINITY, f64::min);
    let centre = pad.positions()[pad.index(8, 8).unwrap()];
    println!("draped: clearance {clearance}, centre {centre}");
    assert!(clearance > 0.95 * half, "inside the ball: {clearance}");
    assert!(
        centre.z > 0.01,
        "the centre rests on top of the ball: {centre}"
    );
    let corner = pad.positions()[pad.corner_indices()[2]];
    println!("draped corner {corner}");
    // Membrane stiffness keeps a flat sheet from wrapping a sphere, but it does sag.
    assert!(
        corner.z < centre.z - 3e-4,
        "the corners hang lower: {corner}"
    );
}

#[test]
fn tissue_steps_are_deterministic() {
    let go = || {
        let mut pad = on_table(vec![PadEdge::MaxY]);
        pad.attach(AttachmentId(0), 5, Point3::new(-0.01, -0.02, 0.01))
            .unwrap();
        run(
            &mut pad,
            0.2,
            &[table(), Collider::sphere(Point3::new(0.0, 0.0, 0.0), 0.005)],
        );
        pad.positions()
            .iter()
            .flat_map(|p| p.coords.iter().map(|c| c.to_bits()).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    };
    assert_eq!(go(), go());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn pad_never_goes_nan(
        grid in (2..9_usize, 2..9_usize),
        pull in prop::array::uniform3(-0.05..0.05_f64),
        ball in prop::array::uniform3(-0.03..0.03_f64),
        radius in 0.0..0.02_f64,
        stretch in 0.0..1.0_f64,
        bend in 0.0..1e8_f64,
        edges in prop::collection::vec(
            prop_oneof![Just(PadEdge::MinX), Just(PadEdge::MaxX), Just(PadEdge::MinY), Just(PadEdge::MaxY)],
            0..3,
        ),
    ) {
        let mut pad = TissuePad::new(TissueParams {
            grid,
            stretch_compliance: stretch,
            shear_compliance: stretch,
            bend_compliance: bend,
            pinned_edges: edges,
            substeps: 4,
            ..TissueParams::default()
        })
        .unwrap();
        pad.attach(AttachmentId(1), 0, Point3::from(Vector3::from(pull))).unwrap();
        let sphere = Collider::sphere(Point3::from(Vector3::from(ball)), radius)
            .with_velocity(Vector3::new(0.1, 0.0, 0.0));
        for _ in 0..50 {
            pad.step(DT_S, gravity(), &[table(), sphere]).unwrap();
        }
        prop_assert!(pad.positions().iter().all(|p| p.coords.iter().all(|c| c.is_finite())));
    }
}
