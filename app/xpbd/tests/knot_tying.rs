//! The solver and the knot check together: a simulated rope is tied into an overhand knot by
//! attachments and pulled tight; with self-collision the knot holds (determinant 3), without
//! it the rope slips through itself and comes out straight (determinant 1).
//!
//! How it is tied. The rope (20 cm, radius 1 mm, 111 particles, no gravity) starts straight
//! on the x-axis. Its end leads it along a fixed path, the way a needle draws suture through
//! a channel: on along the x-axis, once round a loop (a helical turn of radius 8 mm about the
//! x-axis), then down and back under the rope, up beside it (+y) behind the loop, and forward
//! through the loop along its axis. Every 8th particle is attached to the point of the path it
//! should have reached, so the rope between the guides moves freely (and collides). Then every
//! attachment but the two ends' is released and the ends are pulled apart at 4 cm/s each,
//! pausing whenever a segment is stretched by more than 2%, until the knot jams.
//!
//! Fewer guides were tried: every 12th particle still ties the knot; with every 20th the free
//! spans cut the corners of the path, catch on the loop and the end never passes through.
//! Driving only the end (one grasp) cannot work in zero gravity: the trailing rope cuts
//! straight across to it instead of following its path.
// Test helpers outside #[test] functions unwrap and print too.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use nalgebra::{Point3, Vector3};
use srt_xpbd::{AttachmentId, Rope, RopeParams, knot_report};

const RADIUS_M: f64 = 0.001;
const ROPE_M: f64 = 0.2;
const DT_S: f64 = 0.002;

/// A polyline evaluated by arc length.
struct Path {
    points: Vec<Point3<f64>>,
    arc: Vec<f64>,
}

impl Path {
    fn new(points: Vec<Point3<f64>>) -> Self {
        let mut arc = vec![0.0];
        for w in points.windows(2) {
            arc.push(arc.last().unwrap() + (w[1] - w[0]).norm());
        }
        Self { points, arc }
    }

    fn at(&self, s: f64) -> Point3<f64> {
        let s = s.clamp(0.0, *self.arc.last().unwrap());
        let i = self
            .arc
            .partition_point(|&a| a <= s)
            .clamp(1, self.arc.len() - 1)
            - 1;
        let len = self.arc[i + 1] - self.arc[i];
        let t = if len > 0.0 {
            (s - self.arc[i]) / len
        } else {
            0.0
        };
        self.points[i] + (self.points[i + 1] - self.points[i]) * t
    }
}

/// Chaikin corner cutting: rounds the waypoints' corners.
fn rounded(points: &[Point3<f64>], iterations: usize) -> Vec<Point3<f64>> {
    let mut p = points.to_vec();
    for _ in 0..iterations {
        let mut q = vec![p[0]];
        for w in p.windows(2) {
            q.push(w[0] + (w[1] - w[0]) * 0.25);
            q.push(w[0] + (w[1] - w[0]) * 0.75);
        }
        q.push(*p.last().unwrap());
        p = q;
    }
    p
}

/// The path the rope's end leads it along; the rope starts on its first 20 cm.
fn tying_path() -> Path {
    let (xc, half_pitch, loop_r, side) = (0.03, 0.003, 0.008, 0.006);
    let mut way = vec![
        Point3::new(-ROPE_M - 0.01, 0.0, 0.0),
        Point3::new(xc - half_pitch, 0.0, 0.0),
    ];
    // The loop: one helical turn about the x-axis, 6 mm from entry to exit.
    for k in 1..=48 {
        let th = std::f64::consts::TAU * f64::from(k) / 48.0;
        way.push(Point3::new(
            xc - half_pitch + 2.0 * half_pitch * th / std::f64::consts::TAU,
            loop_r * th.sin(),
            loop_r * (1.0 - th.cos()),
        ));
    }
    // Down and back under the rope, up beside it behind the loop, forward through the loop.
    for (x, y, z) in [
        (xc + 0.012, 0.0, 0.0),
        (xc + 0.015, side, -0.006),
        (xc - 0.015, side, -0.006),
        (xc - 0.018, side, loop_r),
        (xc - 0.012, 0.0, loop_r),
        (xc + 0.015, 0.0, loop_r),
        (xc + 0.3, 0.0, loop_r),
    ] {
        way.push(Point3::new(x, y, z));
    }
    Path::new(rounded(&way, 5))
}

fn max_strain(rope: &Rope) -> f64 {
    let l = rope.segment_length_m();
    rope.positions()
        .windows(2)
        .map(|w| ((w[1] - w[0]).norm() - l) / l)
        .fold(0.0, f64::max)
}

struct Tied {
    threaded_determinant: u64,
    rope: Rope,
    /// Distance between the pulled ends at the end, m.
    span_m: f64,
}

/// Ties the knot, then pulls it tight with self-collision `on` or off.
fn tie(self_collision_while_pulling: bool) -> Tied {
    let path = tying_path();
    let start = 0.01; // arc length of the rope's first particle: the rope lies on [-20 cm, 0]
    let pts: Vec<Point3<f64>> = (0..=100)
        .map(|i| path.at(start + ROPE_M * f64::from(i) / 100.0))
        .collect();
    let params = RopeParams {
        damping: 5.0,
        ..RopeParams::default()
    };
    let mut rope = Rope::new(&pts, RADIUS_M, params).unwrap();
    let n = rope.particle_count();
    assert!((100..120).contains(&n), "{n} particles");
    assert!(!knot_report(rope.positions()).unwrap().knotted);
    let seg = rope.segment_length_m();
    let id = |i: usize| AttachmentId(u32::try_from(i).unwrap());
    let mut guided: Vec<usize> = (0..n).step_by(8).collect();
    if guided.last() != Some(&(n - 1)) {
        guided.push(n - 1);
    }
    for &i in &guided {
        rope.attach(id(i), i, rope.positions()[i]).unwrap();
    }

    // Thread: 20 cm along the path at 20 cm/s.
    let steps = 500;
    for k in 1..=steps {
        let advance = ROPE_M * f64::from(k) / f64::from(steps);
        for &i in &guided {
            let target = path.at(start + advance + seg * i as f64);
            rope.move_attachment(id(i), target).unwrap();
        }
        rope.step(DT_S, Vector3::zeros(), &[]).unwrap();
    }
    let threaded_determinant = knot_report(rope.positions()).unwrap().determinant;

    // Pull tight by the ends.
    for &i in &guided[1..guided.len() - 1] {
        assert!(rope.detach(id(i)));
    }
    rope.set_self_collision(self_collision_while_pulling);
    let mut tail = rope.positions()[0];
    let mut head = rope.positions()[n - 1];
    let pull = 0.04 * DT_S;
    for _ in 0..1000 {
        if max_strain(&rope) < 0.02 {
            tail.x -= pull;
            head.x += pull;
        }
        rope.move_attachment(id(0), tail).unwrap();
        rope.move_attachment(id(n - 1), head).unwrap();
        rope.step(DT_S, Vector3::zeros(), &[]).unwrap();
        assert!(
            rope.positions()
                .iter()
                .all(|p| p.coords.iter().all(|c| c.is_finite()))
        );
    }
    Tied {
        threaded_determinant,
        span_m: (head - tail).norm(),
        rope,
    }
}

#[test]
fn tied_overhand_knot_holds_when_pulled_tight() {
    let tied = tie(true);
    assert_eq!(
        tied.threaded_determinant, 3,
        "threading made the loose overhand knot"
    );
    let report = knot_report(tied.rope.positions()).unwrap();
    let (closest, i, j) = tied.rope.closest_self_approach().unwrap();
    println!(
        "tight: {report:?}, closest {:.3} r ({i}, {j}), span {:.4} m, strain {:.4}",
        closest / RADIUS_M,
        tied.span_m,
        max_strain(&tied.rope)
    );
    assert_eq!(report.determinant, 3, "{report:?}");
    assert!(report.knotted);
    assert_eq!(report.directions_agreeing, report.directions_tried);
    assert!(
        closest > 1.8 * RADIUS_M,
        "segments {i} and {j} are {closest} m apart"
    );
    // It jammed: the knot holds a couple of centimetres of rope.
    assert!(
        tied.span_m < tied.rope.rest_length_m() - 0.01,
        "span {} of {}",
        tied.span_m,
        tied.rope.rest_length_m()
    );
    assert!(tied.span_m > 0.15, "pulled tight: span {}", tied.span_m);
}

#[test]
fn without_self_collision_the_knot_pulls_out() {
    let tied = tie(false);
    assert_eq!(tied.threaded_determinant, 3);
    let report = knot_report(tied.rope.positions()).unwrap();
    println!("ghost: {report:?}, span {:.4}", tied.span_m);
    assert_eq!(report.determinant, 1, "{report:?}");
    assert!(
        tied.span_m > tied.rope.rest_length_m() - 0.005,
        "pulled straight: {}",
        tied.span_m
    );
}
