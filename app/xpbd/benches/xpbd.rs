//! Cost of one simulator step (2 ms) of each deformable, and of one knot check.
//!
//! - rope: 100 particles (radius 0.5 mm), default 32 substeps, self-collision on, lying in
//!   a coil on the table so its turns touch, one grasp attachment;
//! - tissue: the default 16×16 pad (16 substeps) on the table, a corner grasped, a sphere
//!   pressing on it;
//! - knot check: the same 100-particle rope.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point3, Vector3};
use srt_xpbd::{AttachmentId, Collider, Rope, RopeParams, TissuePad, TissueParams, knot_report};

const DT_S: f64 = 0.002;

fn gravity() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -9.81)
}

fn table() -> Collider {
    Collider::plane(Vector3::z(), 0.0).with_friction(0.5)
}

/// A flat spiral of two and a half turns, 2.2 mm between turns (1.2 mm between surfaces):
/// every turn is within the broad phase's reach of the next, so the narrow phase has work.
fn coiled_rope() -> Rope {
    let r = 0.0005;
    let pts: Vec<Point3<f64>> = (0..=400)
        .map(|i| {
            let t = 5.0 * std::f64::consts::PI * f64::from(i) / 400.0;
            let rad = 0.003 + 0.0011 * t / std::f64::consts::PI;
            Point3::new(rad * t.cos(), rad * t.sin(), r)
        })
        .collect();
    let mut rope = Rope::new(&pts, r, RopeParams::default()).unwrap();
    let n = rope.particle_count();
    let end = rope.positions()[n - 1];
    rope.attach(AttachmentId(0), n - 1, end + Vector3::new(0.0, 0.0, 0.005))
        .unwrap();
    // Let it settle so the bench measures a resting, touching coil.
    for _ in 0..100 {
        rope.step(DT_S, gravity(), &[table()]).unwrap();
    }
    rope
}

fn bench(c: &mut Criterion) {
    let mut rope = coiled_rope();
    assert!(
        (95..=110).contains(&rope.particle_count()),
        "{}",
        rope.particle_count()
    );
    c.bench_function("rope_100_step_2ms_self_collision", |b| {
        b.iter(|| rope.step(black_box(DT_S), gravity(), &[table()]).unwrap());
    });

    let mut pad = TissuePad::new(TissueParams {
        world_from_pad: Isometry3::translation(0.0, 0.0, 0.00125),
        ..TissueParams::default()
    })
    .unwrap();
    let corner = pad.corner_indices()[0];
    let grip = pad.positions()[corner] + Vector3::new(0.0, 0.0, 0.01);
    pad.attach(AttachmentId(0), corner, grip).unwrap();
    let ball = Collider::sphere(Point3::new(0.005, 0.005, 0.006), 0.005);
    c.bench_function("tissue_16x16_step_2ms", |b| {
        b.iter(|| {
            pad.step(black_box(DT_S), gravity(), &[table(), ball])
                .unwrap();
        });
    });

    let points = rope.positions().to_vec();
    c.bench_function("knot_report_100", |b| {
        b.iter(|| knot_report(black_box(&points)).unwrap());
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
