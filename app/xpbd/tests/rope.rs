//! Rope behaviour: stretch under gravity, contact, self-collision, tools, grasps, determinism.
// Test helpers outside #[test] functions unwrap and print too.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use srt_xpbd::{AttachmentId, Collider, Rope, RopeParams};

const DT_S: f64 = 0.002;
const RADIUS_M: f64 = 0.0005;

fn gravity() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -9.81)
}

fn table() -> Collider {
    Collider::plane(Vector3::z(), 0.0).with_friction(0.5)
}

/// A straight rope from `a` to `b`.
fn straight(a: Point3<f64>, b: Point3<f64>, params: RopeParams) -> Rope {
    Rope::new(&[a, b], RADIUS_M, params).unwrap()
}

fn segment_strain(rope: &Rope) -> f64 {
    let l = rope.segment_length_m();
    rope.positions()
        .windows(2)
        .map(|w| ((w[1] - w[0]).norm() - l).abs() / l)
        .fold(0.0, f64::max)
}

fn all_finite(rope: &Rope) -> bool {
    rope.positions()
        .iter()
        .chain(std::iter::empty())
        .all(|p| p.coords.iter().all(|c| c.is_finite()))
        && rope
            .velocities()
            .iter()
            .all(|v| v.iter().all(|c| c.is_finite()))
}

fn run(rope: &mut Rope, seconds: f64, colliders: &[Collider]) {
    let steps = (seconds / DT_S).round() as usize;
    for _ in 0..steps {
        rope.step(DT_S, gravity(), colliders).unwrap();
        assert!(all_finite(rope), "non-finite state");
    }
}

#[test]
fn hanging_rope_keeps_its_length() {
    // 12 cm, released horizontally from an anchored end: it swings down and hangs.
    let params = RopeParams {
        damping: 4.0,
        ..RopeParams::default()
    };
    let top = Point3::new(0.0, 0.0, 0.3);
    let mut rope = straight(top, Point3::new(0.12, 0.0, 0.3), params);
    rope.set_anchor(0, Some(top)).unwrap();
    let n = rope.particle_count();
    assert!((100..200).contains(&n), "{n} particles");
    run(&mut rope, 3.0, &[]);
    let strain = segment_strain(&rope);
    let tip = rope.positions()[n - 1];
    let speed = rope
        .velocities()
        .iter()
        .map(|v| v.norm())
        .fold(0.0, f64::max);
    println!("hanging: strain {strain:.5}, tip {tip}, max speed {speed:.4}");
    assert!(strain < 0.015, "segment strain {strain}");
    assert!(rope.positions()[0] == top, "the anchor holds exactly");
    // Hanging straight down, its full length below the anchor.
    assert!(
        (top.z - tip.z - rope.rest_length_m()).abs() < 0.02 * rope.rest_length_m(),
        "tip {tip}"
    );
    assert!(tip.x.abs() < 0.01, "tip {tip}");
    assert!(speed < 0.02, "still moving at {speed} m/s");
}

#[test]
fn rope_dropped_on_a_plane_rests_on_it() {
    let mut rope = straight(
        Point3::new(0.0, 0.0, 0.01),
        Point3::new(0.1, 0.02, 0.015),
        RopeParams::default(),
    );
    run(&mut rope, 1.0, &[table()]);
    let lowest = rope
        .positions()
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    let highest = rope
        .positions()
        .iter()
        .map(|p| p.z)
        .fold(f64::NEG_INFINITY, f64::max);
    println!("dropped: lowest {lowest}, highest {highest}");
    assert!(
        lowest > RADIUS_M * 0.95,
        "penetrates the plane: lowest centre {lowest}"
    );
    assert!(
        highest < RADIUS_M * 1.1,
        "not resting on the plane: highest {highest}"
    );
    assert!(segment_strain(&rope) < 0.01);
}

/// A flat curl (prolate cycloid, loop radius about 1 cm) whose second passage over the
/// crossing is 4 radii higher than the first, so the upper strand drops onto the lower one at
/// about 75°.
fn curl(params: RopeParams) -> (Rope, Point3<f64>) {
    let unit = 0.008;
    let crossing_t = 2.2789_f64; // t = 3 sin t
    let gap = 4.0 * RADIUS_M;
    let pts: Vec<Point3<f64>> = (0..=200)
        .map(|i| {
            let t = -4.0 + 8.0 * f64::from(i) / 200.0;
            let rise = ((t + crossing_t) / (2.0 * crossing_t)).clamp(0.0, 1.0);
            Point3::new(
                unit * (t - 3.0 * t.sin()),
                -unit * 3.0 * t.cos(),
                RADIUS_M + gap * rise,
            )
        })
        .collect();
    let crossing = Point3::new(0.0, -unit * 3.0 * crossing_t.cos(), RADIUS_M);
    (Rope::new(&pts, RADIUS_M, params).unwrap(), crossing)
}

/// Height of the upper strand (second half) where it passes over `crossing`.
fn crossing_height(rope: &Rope, crossing: &Point3<f64>) -> f64 {
    let p = rope.positions();
    let flat = |q: &Point3<f64>| (q.x - crossing.x).hypot(q.y - crossing.y);
    let i = (p.len() / 2..p.len())
        .min_by(|a, b| flat(&p[*a]).total_cmp(&flat(&p[*b])))
        .unwrap();
    p[i].z
}

#[test]
fn rope_dropped_on_itself_stays_on_top() {
    let (mut rope, crossing) = curl(RopeParams::default());
    run(&mut rope, 1.0, &[table()]);
    let (d, i, j) = rope.closest_self_approach().unwrap();
    let lowest = rope
        .positions()
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    let over = crossing_height(&rope, &crossing);
    println!(
        "stacked: closest {:.3} r (segments {i}, {j}), lowest {lowest}, over {over}",
        d / RADIUS_M
    );
    assert!(d > 1.8 * RADIUS_M, "segments {i} and {j} are {d} m apart");
    assert!(lowest > 0.95 * RADIUS_M);
    // The upper strand rests on the lower one, a diameter higher.
    assert!(over > 2.7 * RADIUS_M, "upper strand at z = {over}");

    // The same drop without self-collision passes through: the check can fail.
    let (mut ghost, _) = curl(RopeParams {
        self_collision: false,
        ..RopeParams::default()
    });
    run(&mut ghost, 1.0, &[table()]);
    let (d, _, _) = ghost.closest_self_approach().unwrap();
    let over = crossing_height(&ghost, &crossing);
    assert!(
        d < 0.5 * RADIUS_M && over < 1.5 * RADIUS_M,
        "without self-collision: {d}, {over}"
    );
}

#[test]
fn rope_dragged_across_itself_does_not_pass_through() {
    // A U on the table: two parallel strands 1 cm apart. The free end of one is dragged
    // along the table across the other strand and beyond.
    let z = RADIUS_M;
    let pts = [
        Point3::new(0.06, 0.0, z),
        Point3::new(0.0, 0.0, z),
        Point3::new(0.0, 0.01, z),
        Point3::new(0.06, 0.01, z),
    ];
    let mut rope = Rope::new(&pts, RADIUS_M, RopeParams::default()).unwrap();
    let end = rope.particle_count() - 1;
    let grip = AttachmentId(1);
    let start = rope.positions()[end];
    rope.attach(grip, end, start).unwrap();
    let mut worst = f64::INFINITY;
    let steps: u32 = 750; // 1.5 s: 2 cm across at 1.33 cm/s
    for s in 1..=steps {
        let f = f64::from(s) / f64::from(steps);
        let target = start + Vector3::new(-0.02, -0.02, 0.0) * f;
        rope.move_attachment(grip, target).unwrap();
        rope.step(DT_S, gravity(), &[table()]).unwrap();
        worst = worst.min(rope.closest_self_approach().unwrap().0);
    }
    run(&mut rope, 0.3, &[table()]);
    let tip = rope.positions()[end];
    println!("dragged: worst {:.3} r, tip {tip}", worst / RADIUS_M);
    assert!(
        tip.y < -0.005,
        "the dragged end crossed the other strand: {tip}"
    );
    assert!(worst > 1.8 * RADIUS_M, "closest approach {worst}");
    assert!(rope.positions().iter().all(|p| p.z > 0.95 * RADIUS_M));
}

#[test]
fn moving_capsule_pushes_the_rope() {
    let mut rope = straight(
        Point3::new(0.0, 0.0, RADIUS_M),
        Point3::new(0.08, 0.0, RADIUS_M),
        RopeParams::default(),
    );
    let tool_radius = 0.0015;
    let speed = 0.02; // m/s along +y
    let steps: u32 = 500; // 1 s
    let mut tool = Collider::capsule(Point3::origin(), Point3::origin(), tool_radius);
    for s in 1..=steps {
        let y = -0.01 + speed * f64::from(s) * DT_S;
        tool = Collider::Capsule {
            a: Point3::new(0.04, y, 0.0),
            b: Point3::new(0.04, y, 0.01),
            radius_m: tool_radius,
            surface: srt_xpbd::Surface {
                velocity_m_s: Vector3::new(0.0, speed, 0.0),
                friction: 0.2,
                ..Default::default()
            },
        };
        rope.step(DT_S, gravity(), &[table(), tool]).unwrap();
    }
    let mid = rope.nearest_particle(Point3::new(0.04, 0.01, RADIUS_M)).0;
    let pushed = rope.positions()[mid];
    let inside = rope
        .positions()
        .iter()
        .map(|p| tool.signed_distance(p).0)
        .fold(f64::INFINITY, f64::min);
    println!("pushed: {pushed}, clearance {inside}");
    assert!(
        pushed.y > 0.01 - 1e-3,
        "the tool pushed the middle to y = {}",
        pushed.y
    );
    assert!(
        inside > RADIUS_M * 0.9,
        "a particle is inside the tool: {inside}"
    );
    assert!(segment_strain(&rope) < 0.02);
    // The ends, far from the tool, lag behind the middle.
    assert!(rope.positions()[0].y < pushed.y - 0.003);
}

#[test]
fn attachment_drags_a_particle_and_the_rope_follows() {
    let mut rope = straight(
        Point3::new(0.0, 0.0, RADIUS_M),
        Point3::new(0.06, 0.0, RADIUS_M),
        RopeParams::default(),
    );
    let grip = AttachmentId(3);
    let n = rope.particle_count();
    let start = rope.positions()[n - 1];
    rope.attach(grip, n - 1, start).unwrap();
    // Lift 1 cm and pull 4 cm along +x over 1 s.
    let steps: u32 = 500;
    let mut worst_lag = 0.0_f64;
    for s in 1..=steps {
        let f = f64::from(s) / f64::from(steps);
        let target = start + Vector3::new(0.04 * f, 0.0, 0.01 * f);
        rope.move_attachment(grip, target).unwrap();
        rope.step(DT_S, gravity(), &[table()]).unwrap();
        worst_lag = worst_lag.max((rope.positions()[n - 1] - target).norm());
    }
    let p = rope.positions();
    println!(
        "dragged: lag {worst_lag}, first {}, strain {}",
        p[0],
        segment_strain(&rope)
    );
    assert!(
        worst_lag < 2e-4,
        "the grasped particle lags its target by {worst_lag} m"
    );
    assert!(p[0].x > 0.035, "the far end followed: {}", p[0]);
    assert!(segment_strain(&rope) < 0.02);
    assert!(rope.detach(grip) && !rope.detach(grip));
}

#[test]
fn rope_draped_over_a_tilted_box_stays_outside_it() {
    let block = Collider::cuboid(
        nalgebra::Isometry3::new(Vector3::new(0.04, 0.0, 0.01), Vector3::new(0.3, 0.2, 0.0)),
        Vector3::new(0.01, 0.02, 0.01),
    );
    let mut rope = straight(
        Point3::new(0.0, 0.005, 0.03),
        Point3::new(0.08, -0.005, 0.03),
        RopeParams::default(),
    );
    run(&mut rope, 1.0, &[table(), block]);
    let inside = rope
        .positions()
        .iter()
        .map(|p| block.signed_distance(p).0)
        .fold(f64::INFINITY, f64::min);
    let top = rope.positions()[rope.particle_count() / 2];
    println!("box: clearance {inside}, middle {top}");
    assert!(
        inside > 0.95 * RADIUS_M,
        "a particle is inside the box: {inside}"
    );
    assert!(top.z > 0.015, "the middle rests on the box: {top}");
    assert!(rope.positions().iter().all(|p| p.z > 0.95 * RADIUS_M));
    let fewer = rope.positions()[1..].to_vec();
    let resized = rope.set_positions(&fewer);
    assert_eq!(
        resized.unwrap_err().to_string(),
        format!(
            "set_positions needs {} values, got {}",
            rope.particle_count(),
            rope.particle_count() - 1
        )
    );
}

fn scene(self_collision: bool) -> Vec<Point3<f64>> {
    let (mut rope, _) = curl(RopeParams {
        self_collision,
        ..RopeParams::default()
    });
    rope.attach(AttachmentId(0), 0, Point3::new(0.0, 0.0, 0.01))
        .unwrap();
    let ball = Collider::sphere(Point3::new(0.03, 0.0, 0.0), 0.004);
    for s in 0..200_u32 {
        let t = Point3::new(0.0, 0.01 * (f64::from(s) * 0.05).sin(), 0.01);
        rope.move_attachment(AttachmentId(0), t).unwrap();
        rope.step(DT_S, gravity(), &[table(), ball]).unwrap();
    }
    rope.positions().to_vec()
}

#[test]
fn steps_are_deterministic() {
    let bits = |v: &[Point3<f64>]| -> Vec<u64> {
        v.iter()
            .flat_map(|p| p.coords.iter().map(|c| c.to_bits()).collect::<Vec<_>>())
            .collect()
    };
    assert_eq!(bits(&scene(true)), bits(&scene(true)));
    assert_ne!(bits(&scene(true)), bits(&scene(false)));
}

#[test]
fn anchor_moves_kinematically() {
    let mut rope = straight(
        Point3::origin(),
        Point3::new(0.05, 0.0, 0.0),
        RopeParams::default(),
    );
    rope.set_anchor(0, Some(Point3::new(0.0, 0.0, 0.01)))
        .unwrap();
    rope.step(DT_S, gravity(), &[]).unwrap();
    assert!((rope.positions()[0] - Point3::new(0.0, 0.0, 0.01)).norm() < 1e-15);
    // Held still for a while, so it has no velocity when freed.
    run(&mut rope, 0.02, &[]);
    rope.set_anchor(0, None).unwrap();
    rope.step(DT_S, gravity(), &[]).unwrap();
    assert!(rope.positions()[0].z < 0.01, "freed, it falls");
    assert!(rope.set_anchor(999, None).is_err());
    assert!(
        rope.set_anchor(0, Some(Point3::new(f64::NAN, 0.0, 0.0)))
            .is_err()
    );
}

fn collider() -> impl Strategy<Value = Collider> {
    let p = || prop::array::uniform3(-0.05..0.05_f64).prop_map(|a| Point3::from(Vector3::from(a)));
    let v = || prop::array::uniform3(-0.5..0.5_f64).prop_map(Vector3::from);
    prop_oneof![
        (prop::array::uniform3(-1.0..1.0_f64), -0.05..0.05_f64)
            .prop_filter("normal", |(n, _)| Vector3::from(*n).norm() > 0.1)
            .prop_map(|(n, o)| Collider::plane(Vector3::from(n), o)),
        (p(), 0.0..0.02_f64, v()).prop_map(|(c, r, v)| Collider::sphere(c, r).with_velocity(v)),
        (p(), p(), 0.0..0.01_f64, 0.0..2.0_f64)
            .prop_map(|(a, b, r, mu)| Collider::capsule(a, b, r).with_friction(mu)),
        (p(), prop::array::uniform3(0.0..0.02_f64), v()).prop_map(|(c, h, w)| {
            Collider::cuboid(nalgebra::Isometry3::new(c.coords, w), Vector3::from(h))
                .with_angular_velocity(w * 10.0)
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn never_nan(
        pts in prop::collection::vec(prop::array::uniform3(-0.04..0.04_f64), 2..8),
        colliders in prop::collection::vec(collider(), 0..4),
        stretch in 0.0..1.0_f64,
        bend in 0.0..1e9_f64,
        radius in 0.0005..0.002_f64,
        pull in prop::array::uniform3(-0.05..0.05_f64),
    ) {
        let pts: Vec<Point3<f64>> = pts.into_iter().map(|a| Point3::from(Vector3::from(a))).collect();
        let params = RopeParams { stretch_compliance: stretch, bend_compliance: bend, substeps: 8, ..RopeParams::default() };
        let Ok(mut rope) = Rope::new(&pts, radius, params) else { return Ok(()); };
        let n = rope.particle_count();
        rope.attach(AttachmentId(0), n / 2, Point3::from(Vector3::from(pull))).unwrap();
        for _ in 0..60 {
            rope.step(DT_S, gravity(), &colliders).unwrap();
        }
        prop_assert!(all_finite(&rope));
    }
}

/// A light thread (the knot task's: 6.5 cm, 1e-4 kg/m, 16 substeps of 4 ms) anchored at one
/// end and pulled past its length by a grasp at the other: the chain alone stretches, the
/// tethers keep every particle within its rest arc length of the anchor.
#[test]
fn tethers_keep_a_pulled_thread_inextensible() {
    let pulled = |tethers: bool| {
        let params = RopeParams {
            substeps: 16,
            mass_per_m: 1e-4,
            damping: 2.0,
            tethers,
            ..RopeParams::default()
        };
        let a = Point3::new(0.0, 0.0, 0.01);
        let mut rope = Rope::new(&[a, Point3::new(0.065, 0.0, 0.01)], 0.0006, params).unwrap();
        rope.set_anchor(0, Some(a)).unwrap();
        let n = rope.particle_count();
        let id = AttachmentId(1);
        rope.attach(id, n - 1, rope.positions()[n - 1]).unwrap();
        for k in 1..=250 {
            let x = 0.065 + 0.005 * f64::from(k) / 250.0;
            rope.move_attachment(id, Point3::new(x, 0.0, 0.01)).unwrap();
            rope.step(0.004, gravity(), &[]).unwrap();
            assert!(all_finite(&rope));
        }
        let seg = rope.segment_length_m();
        let worst = rope
            .positions()
            .iter()
            .enumerate()
            .skip(1)
            .map(|(i, p)| (p - a).norm() / (seg * i as f64) - 1.0)
            .fold(f64::MIN, f64::max);
        (worst, n)
    };
    let (free, n) = pulled(false);
    let (tethered, _) = pulled(true);
    println!("{n} particles: beyond the arc length {free:.4} without tethers, {tethered:.6} with");
    assert!(free > 0.01, "the chain alone stretches: {free}");
    assert!(tethered < 1e-6, "tethered: {tethered}");
}
