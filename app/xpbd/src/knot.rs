//! A topological knot check for an open rope: closure at infinity and the knot determinant.
//!
//! An open chain is always unknotted; "is there a knot in this rope" means "is the curve
//! knotted once its ends are joined far away without passing through it". For a viewing
//! direction `d` the chain is closed by running both ends off to infinity along `d` (toward the
//! viewer) and joining them there. Projected along `d` the closure is a path from the last
//! point back to the first that passes OVER everything. The diagram's crossings give the Fox colouring matrix (`2·over − in − out` per crossing, which is the
//! Alexander matrix at `t = −1`); any first minor's absolute value is the knot determinant
//! `|Δ(−1)|`: unknot 1, trefoil (a pulled overhand knot) 3, figure-eight 5, cinquefoil 5,
//! granny and square knots 9. It is computed exactly (Gaussian elimination modulo the prime
//! `2⁶¹ − 1`, exact below 2⁶⁰), not in floating point.
//!
//! Different directions close the chain differently; for a knot with ends leading away from
//! it nearly all agree. [`knot_report`] tries [`DIRECTIONS`] fixed, spread-out directions,
//! skips degenerate ones (a crossing at a vertex, strands touching in 3D) and takes the
//! majority. If every direction is degenerate the check fails with
//! [`XpbdError::DegenerateProjection`] rather than guess.
//!
//! Determinant 1 does not prove a curve unknotted in general (the torus knot T(3,5) and the
//! Conway knot have determinant 1), but every knot a rope-tying task produces (overhand,
//! figure-eight, granny, square and surgeon's knots, and stacks of them) has determinant > 1,
//! so `knotted = determinant != 1` is what a tying task needs.

use nalgebra::{Point2, Point3, Vector3};

use crate::XpbdError;

/// How many closure/projection directions [`knot_report`] tries.
pub const DIRECTIONS: usize = 12;

/// The result of the knot check.
#[derive(Debug, Clone, PartialEq)]
pub struct KnotReport {
    /// Crossings in the diagram of the direction reported (`direction`).
    pub crossings: usize,
    /// Sum of crossing signs in that diagram (right-handed +1).
    pub writhe: i64,
    /// The knot determinant the majority of directions found.
    pub determinant: u64,
    /// `determinant != 1`.
    pub knotted: bool,
    /// Directions tried.
    pub directions_tried: usize,
    /// Directions skipped as degenerate.
    pub directions_degenerate: usize,
    /// Directions that found `determinant`.
    pub directions_agreeing: usize,
    /// The first agreeing direction (viewing direction, ends closed toward it).
    pub direction: Vector3<f64>,
}

/// The diagram of one closure/projection direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Projection {
    /// Crossings in the diagram.
    pub crossings: usize,
    /// Sum of crossing signs.
    pub writhe: i64,
    /// `|Δ(−1)|` of the closed curve.
    pub determinant: u64,
}

/// One crossing of the diagram: positions along the closed curve (edge index + fraction).
#[derive(Debug, Clone, Copy)]
struct Crossing {
    over_pos: f64,
    under_pos: f64,
    sign: i64,
}

/// The knot check over [`DIRECTIONS`] directions, majority vote (a tie goes to the smaller
/// determinant). Needs at least 2 finite points; consecutive duplicates are ignored.
pub fn knot_report(points: &[Point3<f64>]) -> Result<KnotReport, XpbdError> {
    let pts = clean(points)?;
    let mut found: Vec<(Vector3<f64>, Projection)> = Vec::new();
    for k in 0..DIRECTIONS {
        let d = direction(k);
        if let Some(p) = diagram(&pts, &d) {
            found.push((d, p));
        }
    }
    if found.is_empty() {
        return Err(XpbdError::DegenerateProjection(DIRECTIONS));
    }
    let mut best: Option<(u64, usize)> = None;
    for (_, p) in &found {
        let votes = found
            .iter()
            .filter(|(_, q)| q.determinant == p.determinant)
            .count();
        let better = match best {
            None => true,
            Some((det, v)) => votes > v || (votes == v && p.determinant < det),
        };
        if better {
            best = Some((p.determinant, votes));
        }
    }
    let (determinant, agreeing) = best.unwrap_or((1, 0));
    let (dir, first) = found
        .iter()
        .find(|(_, p)| p.determinant == determinant)
        .copied()
        .unwrap_or((
            Vector3::z(),
            Projection {
                crossings: 0,
                writhe: 0,
                determinant,
            },
        ));
    Ok(KnotReport {
        crossings: first.crossings,
        writhe: first.writhe,
        determinant,
        knotted: determinant != 1,
        directions_tried: DIRECTIONS,
        directions_degenerate: DIRECTIONS - found.len(),
        directions_agreeing: agreeing,
        direction: dir,
    })
}

/// The diagram of one direction: the chain closed at infinity toward `direction` and
/// projected along it. `Ok(None)` when that projection is degenerate.
pub fn knot_projection(
    points: &[Point3<f64>],
    direction: &Vector3<f64>,
) -> Result<Option<Projection>, XpbdError> {
    let pts = clean(points)?;
    let Some(d) = direction.try_normalize(1e-300) else {
        return Err(XpbdError::NonFinite("projection direction"));
    };
    if !d.iter().all(|c| c.is_finite()) {
        return Err(XpbdError::NonFinite("projection direction"));
    }
    Ok(diagram(&pts, &d))
}

/// The `k`-th of [`DIRECTIONS`] directions: a Fibonacci spiral over the whole sphere (both
/// senses close differently), with an offset so none lies in a coordinate plane.
fn direction(k: usize) -> Vector3<f64> {
    let golden = std::f64::consts::PI * (3.0 - 5.0_f64.sqrt());
    let z = 1.0 - (2.0 * k as f64 + 1.0) / DIRECTIONS as f64;
    let r = (1.0 - z * z).sqrt();
    let phi = golden * k as f64 + 0.3;
    Vector3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Validates and drops consecutive duplicates.
fn clean(points: &[Point3<f64>]) -> Result<Vec<Point3<f64>>, XpbdError> {
    if points.len() < 2 {
        return Err(XpbdError::TooFewPoints {
            what: "knot check",
            min: 2,
            got: points.len(),
        });
    }
    if let Some(i) = points
        .iter()
        .position(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(XpbdError::NonFinitePoint(i));
    }
    let scale = extent(points);
    let mut out: Vec<Point3<f64>> = Vec::with_capacity(points.len());
    for p in points {
        if out.last().is_none_or(|q| (p - q).norm() > 1e-12 * scale) {
            out.push(*p);
        }
    }
    if out.len() < 2 {
        return Err(XpbdError::ZeroLength);
    }
    Ok(out)
}

fn extent(points: &[Point3<f64>]) -> f64 {
    let c = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.coords)
        / points.len() as f64;
    points
        .iter()
        .map(|p| (p.coords - c).norm())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE)
}

fn cross2(a: &nalgebra::Vector2<f64>, b: &nalgebra::Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Builds the diagram along unit `d` and evaluates the determinant; `None` if degenerate.
fn diagram(pts: &[Point3<f64>], d: &Vector3<f64>) -> Option<Projection> {
    // Right-handed (e1, e2, d), so "over" is the larger coordinate along d (toward the viewer).
    let helper = if d.x.abs() < 0.6 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = helper.cross(d).normalize();
    let e2 = d.cross(&e1);
    let n = pts.len();
    let mut q: Vec<Point2<f64>> = pts
        .iter()
        .map(|p| Point2::new(p.coords.dot(&e1), p.coords.dot(&e2)))
        .collect();
    let h: Vec<f64> = pts.iter().map(|p| p.coords.dot(d)).collect();
    let scale = extent(pts);
    const PARAM_TOL: f64 = 1e-9;
    let height_tol = 1e-9 * scale;
    // The closure passes over everything, so in the diagram any path from the last point to
    // the first will do; two edges via an apex off to one side keep it off the chain's own
    // line (a straight chain would otherwise overlap its closure), and an apex near the
    // ends adds few crossings.
    let (first, last) = (q[0], q[n - 1]);
    let span = first - last;
    let side = if span.norm() > 1e-9 * scale {
        nalgebra::Vector2::new(-span.y, span.x).normalize()
    } else {
        nalgebra::Vector2::new(0.6, 0.8)
    };
    let lift = 0.618_034 * span.norm() + 1e-3 * scale;
    q.push(nalgebra::center(&first, &last) + side * lift + span * 0.141_421);
    // Edge k runs from vertex k to vertex k+1 (mod n+1); edges n−1 and n are the closure.
    let m = n + 1;
    let is_closure = |e: usize| e >= n - 1;
    let edge = |k: usize| (q[k], q[(k + 1) % m]);
    for k in 0..m {
        let (a, b) = edge(k);
        if (b - a).norm() <= 1e-12 * scale {
            return None;
        }
    }
    // Axis-aligned boxes first: most pairs are far apart.
    let boxes: Vec<(Point2<f64>, Point2<f64>)> = (0..m)
        .map(|k| {
            let (a, b) = edge(k);
            (a.inf(&b), a.sup(&b))
        })
        .collect();
    let slack = 1e-9 * scale;
    let mut crossings = Vec::new();
    for k in 0..m {
        for l in k + 2..m {
            if k == 0 && l == m - 1 {
                continue; // adjacent through vertex 0
            }
            let (bk, bl) = (&boxes[k], &boxes[l]);
            if bk.0.x > bl.1.x + slack
                || bl.0.x > bk.1.x + slack
                || bk.0.y > bl.1.y + slack
                || bl.0.y > bk.1.y + slack
            {
                continue;
            }
            let (a0, a1) = edge(k);
            let (b0, b1) = edge(l);
            let ra = a1 - a0;
            let rb = b1 - b0;
            let denom = cross2(&ra, &rb);
            let w = b0 - a0;
            if denom.abs() <= 1e-12 * ra.norm() * rb.norm() {
                // Parallel in projection: degenerate only if they overlap on one line.
                if cross2(&ra, &w).abs() <= 1e-9 * scale * ra.norm() {
                    return None;
                }
                continue;
            }
            let s = cross2(&w, &rb) / denom;
            let t = cross2(&w, &ra) / denom;
            let near = |u: f64| u.abs() <= PARAM_TOL || (u - 1.0).abs() <= PARAM_TOL;
            let inside = |u: f64| u > -PARAM_TOL && u < 1.0 + PARAM_TOL;
            if inside(s) && inside(t) && (near(s) || near(t)) {
                return None; // through a vertex: ambiguous
            }
            if !(s > 0.0 && s < 1.0 && t > 0.0 && t < 1.0) {
                continue;
            }
            let height = |e: usize, u: f64| {
                if is_closure(e) {
                    f64::INFINITY
                } else {
                    h[e] + (h[e + 1] - h[e]) * u
                }
            };
            let (hk, hl) = (height(k, s), height(l, t));
            if (hk - hl).abs() <= height_tol {
                return None; // the strands touch in 3D
            }
            let (over_pos, under_pos, o, u) = if hk > hl {
                (k as f64 + s, l as f64 + t, ra, rb)
            } else {
                (l as f64 + t, k as f64 + s, rb, ra)
            };
            let sign = if cross2(&o, &u) > 0.0 { 1 } else { -1 };
            crossings.push(Crossing {
                over_pos,
                under_pos,
                sign,
            });
        }
    }
    let writhe = crossings.iter().map(|c| c.sign).sum();
    let determinant = determinant_of(&mut crossings)?;
    Some(Projection {
        crossings: crossings.len(),
        writhe,
        determinant,
    })
}

/// `|det|` of a first minor of the colouring matrix; `None` if two under-passages coincide.
fn determinant_of(crossings: &mut [Crossing]) -> Option<u64> {
    let m = crossings.len();
    if m <= 1 {
        return Some(1);
    }
    crossings.sort_by(|a, b| a.under_pos.total_cmp(&b.under_pos));
    let unders: Vec<f64> = crossings.iter().map(|c| c.under_pos).collect();
    if unders.windows(2).any(|w| w[1] - w[0] <= 1e-12) {
        return None;
    }
    // Arc i runs from under-passage i to under-passage i+1 (the last wraps to the first).
    let arc_of = |pos: f64| {
        let before = unders.partition_point(|&u| u < pos);
        if before == 0 { m - 1 } else { before - 1 }
    };
    let size = m - 1;
    let mut matrix = vec![0_i64; size * size];
    for (i, c) in crossings.iter().enumerate().take(size) {
        let over = arc_of(c.over_pos);
        let incoming = (i + m - 1) % m;
        let outgoing = i;
        for (col, v) in [(over, 2), (incoming, -1), (outgoing, -1)] {
            if col < size {
                matrix[i * size + col] += v;
            }
        }
    }
    Some(abs_det_mod_m61(&matrix, size))
}

const M61: u64 = (1 << 61) - 1;

fn mul_mod(a: u64, b: u64) -> u64 {
    let p = u128::from(a) * u128::from(b);
    // 2⁶¹ ≡ 1 (mod M61): fold the high bits onto the low ones.
    let folded = (p & u128::from(M61)) + (p >> 61);
    let mut r = u64::try_from(folded).unwrap_or(u64::MAX);
    while r >= M61 {
        r -= M61;
    }
    r
}

fn pow_mod(mut base: u64, mut exp: u64) -> u64 {
    let mut acc = 1;
    while exp > 0 {
        if exp & 1 == 1 {
            acc = mul_mod(acc, base);
        }
        base = mul_mod(base, base);
        exp >>= 1;
    }
    acc
}

/// `|det|` of an integer matrix, exact while it is below 2⁶⁰ (knot determinants of diagrams a
/// rope produces are far smaller).
fn abs_det_mod_m61(matrix: &[i64], size: usize) -> u64 {
    let to_mod = |v: i64| {
        if v >= 0 {
            v.unsigned_abs() % M61
        } else {
            (M61 - v.unsigned_abs() % M61) % M61
        }
    };
    let mut a: Vec<u64> = matrix.iter().map(|&v| to_mod(v)).collect();
    let mut det = 1_u64;
    for col in 0..size {
        let Some(pivot_row) = (col..size).find(|&r| a[r * size + col] != 0) else {
            return 0;
        };
        if pivot_row != col {
            for j in 0..size {
                a.swap(col * size + j, pivot_row * size + j);
            }
            det = (M61 - det) % M61;
        }
        let pivot = a[col * size + col];
        det = mul_mod(det, pivot);
        let inv = pow_mod(pivot, M61 - 2);
        for r in col + 1..size {
            let f = mul_mod(a[r * size + col], inv);
            if f == 0 {
                continue;
            }
            for j in col..size {
                let sub = mul_mod(f, a[col * size + j]);
                let cur = a[r * size + j];
                a[r * size + j] = if cur >= sub {
                    cur - sub
                } else {
                    cur + M61 - sub
                };
            }
        }
    }
    // Symmetric residue: the determinant's sign is irrelevant.
    det.min(M61 - det)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modular_determinant_matches_small_cases() {
        assert_eq!(abs_det_mod_m61(&[2, -1, -1, 2], 2), 3);
        assert_eq!(abs_det_mod_m61(&[0, 1, 1, 0], 2), 1);
        assert_eq!(abs_det_mod_m61(&[-7], 1), 7);
        assert_eq!(abs_det_mod_m61(&[1, 2, 2, 4], 2), 0);
    }

    #[test]
    fn directions_are_unit_and_distinct() {
        for k in 0..DIRECTIONS {
            let d = direction(k);
            assert!((d.norm() - 1.0).abs() < 1e-12);
            assert!(d.iter().all(|c| c.abs() > 1e-3), "{d:?}");
            for j in 0..k {
                assert!((direction(j) - d).norm() > 0.3);
            }
        }
    }

    #[test]
    fn errors() {
        assert!(knot_report(&[Point3::origin()]).is_err());
        assert!(knot_report(&[Point3::origin(), Point3::new(f64::NAN, 0.0, 0.0)]).is_err());
        assert_eq!(
            knot_report(&[Point3::origin(), Point3::origin()]).unwrap_err(),
            XpbdError::ZeroLength
        );
    }
}
