//! The knot check on parametric curves with known knot types.
// Test helpers outside #[test] functions unwrap and print too.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use srt_xpbd::knot::{DIRECTIONS, knot_projection, knot_report};

/// Samples `f` on `[t0, t1]` with `n` points.
fn sample(f: impl Fn(f64) -> Point3<f64>, t0: f64, t1: f64, n: usize) -> Vec<Point3<f64>> {
    (0..n)
        .map(|i| f(t0 + (t1 - t0) * i as f64 / (n - 1) as f64))
        .collect()
}

fn trefoil(t: f64) -> Point3<f64> {
    Point3::new(
        t.sin() + 2.0 * (2.0 * t).sin(),
        t.cos() - 2.0 * (2.0 * t).cos(),
        -(3.0 * t).sin(),
    )
}

fn figure_eight(t: f64) -> Point3<f64> {
    let r = 2.0 + (2.0 * t).cos();
    Point3::new(r * (3.0 * t).cos(), r * (3.0 * t).sin(), (4.0 * t).sin())
}

/// The (p, q) torus knot.
fn torus(p: f64, q: f64) -> impl Fn(f64) -> Point3<f64> {
    move |t| {
        let r = (q * t).cos() + 2.0;
        Point3::new(r * (p * t).cos(), r * (p * t).sin(), -(q * t).sin())
    }
}

/// A closed curve opened by cutting a small gap (0.02 rad of parameter) at `cut`.
fn opened(f: impl Fn(f64) -> Point3<f64>, cut: f64) -> Vec<Point3<f64>> {
    sample(f, cut + 0.01, cut + TAU - 0.01, 600)
}

/// Parameter where `key` is largest over a period.
fn argmax(f: &impl Fn(f64) -> Point3<f64>, key: impl Fn(&Point3<f64>) -> f64) -> f64 {
    (0..20_000)
        .map(|i| TAU * f64::from(i) / 20_000.0)
        .max_by(|a, b| key(&f(*a)).total_cmp(&key(&f(*b))))
        .unwrap()
}

/// The connected sum of two closed curves: `a` cut at its rightmost point, `b` (shifted far
/// to +x) cut at its leftmost, joined by two bridges, then opened by a small gap at the
/// first cut. The bridges touch each knot only at the cut, so this is `a # b`.
fn open_connected_sum(
    a: impl Fn(f64) -> Point3<f64>,
    b: impl Fn(f64) -> Point3<f64>,
) -> Vec<Point3<f64>> {
    let shift = Vector3::new(9.0, 0.0, 0.0);
    let ta = argmax(&a, |p| p.x);
    let tb = argmax(&b, |p| -p.x);
    let delta = 0.05;
    let mut pts = sample(&a, ta + delta, ta + TAU - delta, 500);
    pts.extend(sample(|t| b(t) + shift, tb + delta, tb + TAU - delta, 500));
    // Back to just short of the start: the gap is the last bridge's final tenth.
    let start = pts[0];
    let end = *pts.last().unwrap();
    pts.extend(
        sample(|s| end + (start - end) * s, 0.0, 0.9, 20)
            .into_iter()
            .skip(1),
    );
    pts
}

fn det(points: &[Point3<f64>]) -> u64 {
    let r = knot_report(points).unwrap();
    assert!(
        r.directions_agreeing * 2 > r.directions_tried - r.directions_degenerate,
        "no clear majority: {r:?}"
    );
    r.determinant
}

#[test]
fn straight_line_is_unknotted() {
    let line = sample(|t| Point3::new(t, 0.5 * t, -0.2 * t), 0.0, 1.0, 50);
    let r = knot_report(&line).unwrap();
    assert_eq!(r.determinant, 1);
    assert!(!r.knotted);
    assert_eq!(r.crossings, 0);
    assert_eq!(r.directions_agreeing, DIRECTIONS);
}

#[test]
fn planar_spiral_is_unknotted() {
    let spiral = sample(
        |t| Point3::new((0.2 + 0.1 * t) * t.cos(), (0.2 + 0.1 * t) * t.sin(), 0.0),
        0.0,
        6.0 * PI,
        400,
    );
    let r = knot_report(&spiral).unwrap();
    assert_eq!(r.determinant, 1, "{r:?}");
    assert!(
        r.crossings > 0,
        "the closure crosses the spiral's arms: {r:?}"
    );
}

#[test]
fn coil_without_the_end_pulled_through_is_unknotted() {
    // A helix of five turns: loops, but nothing passes through them.
    let coil = sample(
        |t| Point3::new(t.cos(), t.sin(), 0.15 * t),
        0.0,
        5.0 * TAU,
        500,
    );
    assert_eq!(det(&coil), 1);
    // A flat curl (prolate cycloid) crossing over itself three times, rising slowly.
    let curls = sample(
        |t| Point3::new(t - 2.0 * t.sin(), -2.0 * t.cos(), 0.05 * t),
        -PI,
        5.0 * PI,
        500,
    );
    assert_eq!(det(&curls), 1);
}

#[test]
fn opened_trefoil_has_determinant_3() {
    for cut in [0.0, 1.0, 2.5, 4.0] {
        let r = knot_report(&opened(trefoil, cut)).unwrap();
        assert_eq!(r.determinant, 3, "cut at {cut}: {r:?}");
        assert!(r.knotted);
        assert!(r.crossings >= 3);
        assert_eq!(r.writhe.abs() % 2, 1, "three crossings of one sign: {r:?}");
    }
    // The mirror image has the same determinant.
    let mirror: Vec<_> = opened(trefoil, 0.3)
        .into_iter()
        .map(|p| Point3::new(p.x, p.y, -p.z))
        .collect();
    assert_eq!(det(&mirror), 3);
}

#[test]
fn opened_figure_eight_has_determinant_5() {
    for cut in [0.0, 0.7, 3.0] {
        assert_eq!(det(&opened(figure_eight, cut)), 5, "cut at {cut}");
    }
}

#[test]
fn opened_torus_knots() {
    assert_eq!(
        det(&opened(torus(2.0, 3.0), 0.2)),
        3,
        "T(2,3) is the trefoil"
    );
    assert_eq!(
        det(&opened(torus(2.0, 5.0), 0.2)),
        5,
        "T(2,5) is the cinquefoil"
    );
    assert_eq!(det(&opened(torus(2.0, 7.0), 0.2)), 7, "T(2,7)");
    assert_eq!(det(&opened(torus(3.0, 4.0), 0.2)), 3, "T(3,4) = 8_19");
    // The documented limit: T(3,5) is knotted but its determinant is 1.
    assert_eq!(det(&opened(torus(3.0, 5.0), 0.2)), 1, "T(3,5) = 10_124");
}

#[test]
fn granny_and_square_knots_have_determinant_9() {
    let granny = open_connected_sum(trefoil, trefoil);
    assert_eq!(det(&granny), 9);
    let mirrored = |t: f64| {
        let p = trefoil(t);
        Point3::new(p.x, p.y, -p.z)
    };
    let square = open_connected_sum(trefoil, mirrored);
    assert_eq!(det(&square), 9);
    let trefoil_and_eight = open_connected_sum(trefoil, figure_eight);
    assert_eq!(det(&trefoil_and_eight), 15);
}

#[test]
fn one_direction_at_a_time() {
    let p = knot_projection(&opened(trefoil, 0.0), &Vector3::new(0.1, 0.2, 1.0))
        .unwrap()
        .unwrap();
    assert_eq!(p.determinant, 3);
    assert_eq!(
        p.crossings, 3,
        "viewed from above the standard trefoil has 3 crossings"
    );
    assert!(knot_projection(&opened(trefoil, 0.0), &Vector3::zeros()).is_err());
}

fn rigid() -> impl Strategy<Value = (Isometry3<f64>, f64)> {
    (
        prop::array::uniform3(-1.0..1.0_f64),
        0.0..PI,
        prop::array::uniform3(-100.0..100.0_f64),
        0.001..1000.0_f64,
    )
        .prop_filter_map("axis", |(axis, angle, t, scale)| {
            let axis = nalgebra::Unit::try_new(Vector3::from(axis), 1e-3)?;
            let rot = UnitQuaternion::from_axis_angle(&axis, angle);
            Some((
                Isometry3::from_parts(Translation3::from(Vector3::from(t)), rot),
                scale,
            ))
        })
}

fn moved(points: &[Point3<f64>], (iso, scale): &(Isometry3<f64>, f64)) -> Vec<Point3<f64>> {
    points
        .iter()
        .map(|p| iso * Point3::from(p.coords * *scale))
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn determinant_survives_rigid_motion_and_scale(m in rigid()) {
        prop_assert_eq!(det(&moved(&opened(trefoil, 0.5), &m)), 3);
        prop_assert_eq!(det(&moved(&opened(figure_eight, 0.5), &m)), 5);
        prop_assert_eq!(det(&moved(&opened(torus(2.0, 5.0), 0.5), &m)), 5);
        let spiral = sample(
            |t| Point3::new((0.2 + 0.1 * t) * t.cos(), (0.2 + 0.1 * t) * t.sin(), 0.0),
            0.0,
            6.0 * PI,
            300,
        );
        prop_assert_eq!(det(&moved(&spiral, &m)), 1);
    }
}
