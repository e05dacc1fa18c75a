//! The suture thread: a chain of particles with XPBD stretch, bending and self-collision.
//!
//! Per substep: explicit prediction, then one Gauss–Seidel pass over stretch (consecutive
//! distances), bending (the discrete curvature `xᵢ₋₁ − 2xᵢ + xᵢ₊₁` toward zero, a straight rest
//! shape), grasp attachments, self-collision (capsule against capsule, every pair of
//! segments far enough apart along the rope that they are not neighbours) and the colliders,
//! in that order, so contacts have the last word. Colliders are also solved right after the
//! prediction, so the internal constraints start from a contact-free state.
//!
//! Self-collision candidates come from a uniform grid over the segments' boxes, inflated by a
//! slack of one radius; they are reused, substep after substep, until some particle has moved
//! half the slack (a common translation aside), so a resting or slowly moving rope rebuilds
//! them rarely.
//!
//! Collisions with colliders are particle spheres of the rope's radius. Segments are at most
//! two radii long, so neighbouring spheres touch or overlap and nothing slips between them; a
//! collider as thick as the rope sinks about 0.2 r into the groove between two spheres
//! (default spacing 1.8 r), a thinner one deeper, but never through.

use nalgebra::{Point3, Vector3};

use crate::XpbdError;
use crate::attach::{AttachmentId, check_point};
use crate::collide::{Collider, Prepared};
use crate::solver::{Particles, check_step, non_negative, positive};

/// The most particles a rope may have.
pub const MAX_ROPE_PARTICLES: usize = 10_000;

/// Material and solver settings of a rope.
///
/// The compliances are material properties, not per-constraint values, so a rope behaves
/// the same whatever its resolution: the stretch constraint of a segment of length `L` gets
/// the XPBD compliance `L · stretch_compliance`, the bending constraint `L³ · bend_compliance`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RopeParams {
    /// Inverse axial stiffness `1/(EA)`, 1/N. Zero is inextensible (as far as the substeps
    /// converge).
    pub stretch_compliance: f64,
    /// Inverse bending stiffness `1/(EI)`, 1/(N·m²). The default, `EI = 1e-8 N·m²`, is a
    /// supple braided thread; nylon 3-0 monofilament (`EI ≈ 5e-7`) springs back hard from
    /// every loop, and the rest shape is straight, so stiff threads whip about when released
    /// from a curved pose.
    pub bend_compliance: f64,
    /// Velocity damping rate, 1/s (velocity is scaled by `1 − damping·h` each substep).
    pub damping: f64,
    /// Substeps per step (>= 1), one constraint iteration each. The residual stretch of an
    /// inextensible rope scales with the square of the substep: a 12 cm rope hanging from
    /// one end stretches about 0.6% at a 62.5 µs substep (2 ms / 32).
    pub substeps: u32,
    /// Whether segments collide with each other (a knot must not pass through itself).
    pub self_collision: bool,
    /// Coulomb friction between touching segments of the rope (colliders carry their own).
    pub friction: f64,
    /// Linear density, kg/m.
    pub mass_per_m: f64,
    /// Segment length as a multiple of the radius, in [1, 2]; the polyline is resampled to
    /// equal segments of about this length.
    pub segment_per_radius: f64,
    /// Compliance of grasp attachments, m/N (small: a stiff spring, not a teleport).
    pub attachment_compliance: f64,
    /// Inextensibility aids for long chains under tension (a few per cent of stretch
    /// otherwise): after the attachments, a second stretch sweep from the far end back, and
    /// long-range tethers that keep every particle no farther from each anchored particle
    /// than its rest arc length. Off by default.
    pub tethers: bool,
}

impl Default for RopeParams {
    fn default() -> Self {
        Self {
            stretch_compliance: 0.0,
            bend_compliance: 1e8,
            damping: 1.0,
            substeps: 32,
            self_collision: true,
            friction: 0.1,
            mass_per_m: 1e-3,
            segment_per_radius: 1.8,
            attachment_compliance: 1e-6,
            tethers: false,
        }
    }
}

impl RopeParams {
    /// Checks every field is in range.
    pub fn validate(&self) -> Result<(), XpbdError> {
        non_negative("stretch_compliance (1/N)", self.stretch_compliance)?;
        non_negative("bend_compliance (1/(N m^2))", self.bend_compliance)?;
        non_negative("damping (1/s)", self.damping)?;
        non_negative("friction", self.friction)?;
        positive("mass_per_m (kg/m)", self.mass_per_m)?;
        non_negative("attachment_compliance (m/N)", self.attachment_compliance)?;
        if self.substeps == 0 {
            return Err(XpbdError::InvalidParameter {
                name: "substeps",
                requirement: ">= 1",
                value: 0.0,
            });
        }
        if !(1.0..=2.0).contains(&self.segment_per_radius) {
            return Err(XpbdError::InvalidParameter {
                name: "segment_per_radius",
                requirement: "in [1, 2]",
                value: self.segment_per_radius,
            });
        }
        Ok(())
    }
}

/// A suture thread.
#[derive(Debug, Clone, PartialEq)]
pub struct Rope {
    p: Particles,
    params: RopeParams,
    radius_m: f64,
    segment_m: f64,
    /// Segments `i` and `j` collide only when `|i − j| >= skip`.
    skip: usize,
    // Self-collision broad phase: reused buffers, the candidate pairs and the positions they
    // were found at (`None`: find them again).
    cells: Vec<(i64, i64, i64, u32)>,
    pairs: Vec<(u32, u32)>,
    broad_x: Option<Vec<Point3<f64>>>,
    /// The step's colliders, readied (kept to reuse the allocation).
    prepared: Vec<Prepared>,
}

impl Rope {
    /// A rope along the polyline `points`, resampled into equal segments of about
    /// `params.segment_per_radius · radius_m`, at rest.
    pub fn new(
        points: &[Point3<f64>],
        radius_m: f64,
        params: RopeParams,
    ) -> Result<Self, XpbdError> {
        if points.len() < 2 {
            return Err(XpbdError::TooFewPoints {
                what: "rope",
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
        positive("radius_m", radius_m)?;
        params.validate()?;

        let mut cumulative = Vec::with_capacity(points.len());
        let mut total = 0.0;
        cumulative.push(0.0);
        for w in points.windows(2) {
            total += (w[1] - w[0]).norm();
            cumulative.push(total);
        }
        if !(total > 0.0) {
            return Err(XpbdError::ZeroLength);
        }
        let wanted = total / (params.segment_per_radius * radius_m);
        if !(wanted < (MAX_ROPE_PARTICLES - 1) as f64) {
            return Err(XpbdError::TooManyParticles {
                what: "rope",
                count: if wanted.is_finite() {
                    wanted as usize + 1
                } else {
                    usize::MAX
                },
                limit: MAX_ROPE_PARTICLES,
            });
        }
        // Round up so segments never exceed the requested length.
        let segments = (wanted.ceil() as usize).max(1);
        let segment_m = total / segments as f64;

        let mut x = Vec::with_capacity(segments + 1);
        let mut span = 0;
        for k in 0..=segments {
            let s = if k == segments {
                total
            } else {
                k as f64 * segment_m
            };
            while span + 2 < cumulative.len() && cumulative[span + 1] < s {
                span += 1;
            }
            let len = cumulative[span + 1] - cumulative[span];
            let t = if len > 0.0 {
                ((s - cumulative[span]) / len).clamp(0.0, 1.0)
            } else {
                0.0
            };
            x.push(points[span] + (points[span + 1] - points[span]) * t);
        }
        let mut mass = vec![params.mass_per_m * segment_m; x.len()];
        // Each end particle carries half a segment.
        mass[0] *= 0.5;
        mass[segments] *= 0.5;

        // Straight, segments i and i+m are (m−1)·L apart; they may only collide when that
        // exceeds the contact distance 2r, or a straight rope would be in contact with itself.
        let skip = (2.0 * radius_m / segment_m).floor() as usize + 2;
        Ok(Self {
            p: Particles::new(x, &mass),
            params,
            radius_m,
            segment_m,
            skip,
            cells: Vec::new(),
            pairs: Vec::new(),
            broad_x: None,
            prepared: Vec::new(),
        })
    }

    /// Advances by `dt_s` under `gravity` (m/s²), colliding with `colliders` (their poses at
    /// the end of the step).
    pub fn step(
        &mut self,
        dt_s: f64,
        gravity: Vector3<f64>,
        colliders: &[Collider],
    ) -> Result<(), XpbdError> {
        check_step(dt_s, &gravity, colliders, &mut self.prepared)?;
        // Taken out for the step (and put back after) so `self` stays borrowable.
        let colliders = std::mem::take(&mut self.prepared);
        let n = self.params.substeps;
        let h = dt_s / f64::from(n);
        let h2 = h * h;
        let stretch_at = self.segment_m * self.params.stretch_compliance / h2;
        let bend_at = self.segment_m.powi(3) * self.params.bend_compliance / h2;
        let attach_at = self.params.attachment_compliance / h2;
        let count = self.p.len();
        for k in 0..n {
            self.p.predict(h, &gravity, self.params.damping, k, n);
            // Contacts first as well as last: solved only after the internal constraints,
            // a contact would keep the downward half of each (momentum-conserving) bending
            // correction and undo the upward half, pumping energy into a rope on a table.
            self.p
                .solve_colliders(&colliders, self.radius_m, dt_s, k, n);
            // Stretch in order along the rope: it converges best that way. Bending in three
            // interleaved passes: triples three apart share no particle, so the processor can
            // overlap them instead of waiting on each one's result.
            for i in 0..count - 1 {
                self.p.distance(i, i + 1, self.segment_m, stretch_at);
            }
            for first in 1..4 {
                for i in (first..count - 1).step_by(3) {
                    self.p.curvature(i - 1, i, i + 1, bend_at);
                }
            }
            self.p.solve_attachments(attach_at, k, n);
            if self.params.tethers {
                for i in (0..count - 1).rev() {
                    self.p.distance(i, i + 1, self.segment_m, stretch_at);
                }
                self.solve_tethers();
            }
            if self.params.self_collision {
                self.self_collide();
            }
            self.p
                .solve_colliders(&colliders, self.radius_m, dt_s, k, n);
            self.p.update_velocities(h);
        }
        self.p.end_step();
        self.prepared = colliders;
        Ok(())
    }

    /// Long-range tethers: each free particle is pulled back onto the sphere of its rest arc
    /// length about every anchored particle it lies beyond.
    fn solve_tethers(&mut self) {
        let seg = self.segment_m;
        let p = &mut self.p;
        for a in 0..p.x.len() {
            if p.anchors[a].is_none() {
                continue;
            }
            let centre = p.x[a];
            for i in 0..p.x.len() {
                if p.w[i] <= 0.0 {
                    continue;
                }
                let arc = seg * a.abs_diff(i) as f64;
                let d = p.x[i] - centre;
                let dist = d.norm();
                if dist > arc && dist > 0.0 {
                    p.x[i] = centre + d * (arc / dist);
                }
            }
        }
    }

    /// Slack of the broad phase, m: pairs are found with boxes inflated by `r + slack/2`, and
    /// stay valid until some particle has moved `slack/2` from where they were found.
    fn broad_slack_m(&self) -> f64 {
        self.radius_m
    }

    /// Whether the candidate pairs still cover every pair that can touch: apart from a common
    /// translation no particle has moved more than half the slack since they were found (so no
    /// two segments can have closed in by more than the slack).
    fn broad_phase_valid(&self) -> bool {
        let Some(then) = &self.broad_x else {
            return false;
        };
        // A common translation moves no pair closer, so it is taken out first.
        let n = self.p.x.len() as f64;
        let shift = self
            .p
            .x
            .iter()
            .zip(then)
            .fold(Vector3::zeros(), |acc, (now, then)| acc + (now - then))
            / n;
        let limit = 0.25 * self.broad_slack_m() * self.broad_slack_m();
        self.p
            .x
            .iter()
            .zip(then)
            .all(|(now, then)| (now - then - shift).norm_squared() < limit)
    }

    /// Finds segment pairs whose capsules, inflated by half the slack, may touch, through a
    /// uniform grid with cells as large as the largest segment box, so each segment lands in
    /// at most eight cells. Sorting keeps the pair order, and so the result, deterministic.
    fn broad_phase(&mut self) {
        let x = &self.p.x;
        let reach = self.radius_m + 0.5 * self.broad_slack_m();
        let mut cell = 0.0_f64;
        for s in x.windows(2) {
            let d = s[1] - s[0];
            cell = cell.max(d.x.abs().max(d.y.abs()).max(d.z.abs()));
        }
        let cell = cell + 2.0 * reach;
        let inv = 1.0 / cell;
        self.cells.clear();
        for (i, s) in x.windows(2).enumerate() {
            let lo = s[0].coords.inf(&s[1].coords).add_scalar(-reach) * inv;
            let hi = s[0].coords.sup(&s[1].coords).add_scalar(reach) * inv;
            // `as` saturates, so even absurd coordinates give a bounded loop.
            let (x0, x1) = (lo.x.floor() as i64, hi.x.floor() as i64);
            let (y0, y1) = (lo.y.floor() as i64, hi.y.floor() as i64);
            let (z0, z1) = (lo.z.floor() as i64, hi.z.floor() as i64);
            for cx in x0..=x1.min(x0.saturating_add(1)) {
                for cy in y0..=y1.min(y0.saturating_add(1)) {
                    for cz in z0..=z1.min(z0.saturating_add(1)) {
                        self.cells.push((cx, cy, cz, i as u32));
                    }
                }
            }
        }
        self.cells.sort_unstable();
        self.pairs.clear();
        let mut start = 0;
        while start < self.cells.len() {
            let key = &self.cells[start];
            let mut end = start + 1;
            while end < self.cells.len()
                && self.cells[end].0 == key.0
                && self.cells[end].1 == key.1
                && self.cells[end].2 == key.2
            {
                end += 1;
            }
            for a in start..end {
                for b in a + 1..end {
                    let (i, j) = (self.cells[a].3, self.cells[b].3);
                    if (j - i) as usize >= self.skip
                        && boxes_overlap(x, i as usize, j as usize, reach)
                    {
                        self.pairs.push((i, j));
                    }
                }
            }
            start = end;
        }
        self.pairs.sort_unstable();
        self.pairs.dedup();
        match &mut self.broad_x {
            Some(then) => then.copy_from_slice(x),
            None => self.broad_x = Some(x.clone()),
        }
    }

    /// One pass of capsule–capsule contacts (hard constraints) with friction.
    fn self_collide(&mut self) {
        if !self.broad_phase_valid() {
            self.broad_phase();
        }
        let contact = 2.0 * self.radius_m;
        let mu = self.params.friction;
        let p = &mut self.p;
        for &(i, j) in &self.pairs {
            let (a, b, c, d) = (i as usize, i as usize + 1, j as usize, j as usize + 1);
            // Bounding spheres first: most candidates are not touching.
            let reach = 0.5 * ((p.x[b] - p.x[a]).norm() + (p.x[d] - p.x[c]).norm()) + contact;
            let mid = (p.x[a].coords + p.x[b].coords - p.x[c].coords - p.x[d].coords) * 0.5;
            if mid.norm_squared() >= reach * reach {
                continue;
            }
            let (s, t) = closest_segment_params(&p.x[a], &p.x[b], &p.x[c], &p.x[d]);
            let pa = p.x[a] + (p.x[b] - p.x[a]) * s;
            let pc = p.x[c] + (p.x[d] - p.x[c]) * t;
            let diff = pa - pc;
            let dist = diff.norm();
            if dist >= contact {
                continue;
            }
            let (ga, gb, gc, gd) = (1.0 - s, s, 1.0 - t, t);
            let wsum = p.w[a] * ga * ga + p.w[b] * gb * gb + p.w[c] * gc * gc + p.w[d] * gd * gd;
            if wsum <= 0.0 {
                continue;
            }
            let n = if dist > 1e-12 * contact {
                diff / dist
            } else {
                fallback_normal(p, a, b, c, d)
            };
            let depth = contact - dist;
            let push = |p: &mut Particles, dir: Vector3<f64>, amount: f64| {
                let l = amount / wsum;
                p.x[a] += dir * (p.w[a] * ga * l);
                p.x[b] += dir * (p.w[b] * gb * l);
                p.x[c] -= dir * (p.w[c] * gc * l);
                p.x[d] -= dir * (p.w[d] * gd * l);
            };
            push(p, n, depth);
            if mu > 0.0 {
                // Relative slip of the two contact points over the substep.
                let mp = |p: &Particles, u: usize, v: usize, f: f64| {
                    (p.x[u] - p.x_prev[u]) * (1.0 - f) + (p.x[v] - p.x_prev[v]) * f
                };
                let rel = mp(p, a, b, s) - mp(p, c, d, t);
                let tangential = rel - n * n.dot(&rel);
                let t_len = tangential.norm();
                if t_len > 0.0 {
                    let cancel = t_len.min(mu * depth);
                    push(p, -tangential / t_len, cancel);
                }
            }
        }
    }

    /// Particle positions, end to end.
    pub fn positions(&self) -> &[Point3<f64>] {
        &self.p.x
    }

    /// Particle velocities, m/s.
    pub fn velocities(&self) -> &[Vector3<f64>] {
        &self.p.v
    }

    /// Number of particles (segments + 1).
    pub fn particle_count(&self) -> usize {
        self.p.len()
    }

    /// The rope's radius, m.
    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }

    /// Rest length of every segment, m.
    pub fn segment_length_m(&self) -> f64 {
        self.segment_m
    }

    /// Rest length of the whole rope, m.
    pub fn rest_length_m(&self) -> f64 {
        self.segment_m * (self.p.len() - 1) as f64
    }

    /// Segments `i` and `j` may touch (and are checked) only when `|i − j| >=` this.
    pub fn self_collision_skip(&self) -> usize {
        self.skip
    }

    /// The settings.
    pub fn params(&self) -> &RopeParams {
        &self.params
    }

    /// Turns self-collision on or off.
    pub fn set_self_collision(&mut self, on: bool) {
        self.params.self_collision = on;
        self.broad_x = None;
    }

    particle_body_methods!();

    /// Sets every particle's position (velocities zeroed), for resets; the count must match.
    pub fn set_positions(&mut self, points: &[Point3<f64>]) -> Result<(), XpbdError> {
        if points.len() != self.p.len() {
            return Err(XpbdError::WrongCount {
                what: "set_positions",
                expected: self.p.len(),
                got: points.len(),
            });
        }
        for (i, q) in points.iter().enumerate() {
            check_point(q, "position").map_err(|_| XpbdError::NonFinitePoint(i))?;
        }
        self.p.x.copy_from_slice(points);
        self.p.x_prev.copy_from_slice(points);
        self.broad_x = None;
        self.p.v.fill(Vector3::zeros());
        Ok(())
    }

    /// The closest pair of segments that self-collision checks (`|i − j| >= skip`): their
    /// distance between axes, m, and indices. `None` if the rope is too short to have one.
    /// Brute force, for diagnostics and tests.
    pub fn closest_self_approach(&self) -> Option<(f64, usize, usize)> {
        let x = &self.p.x;
        let segs = x.len() - 1;
        let mut best: Option<(f64, usize, usize)> = None;
        for i in 0..segs {
            for j in i + self.skip..segs {
                let (s, t) = closest_segment_params(&x[i], &x[i + 1], &x[j], &x[j + 1]);
                let d = ((x[i] + (x[i + 1] - x[i]) * s) - (x[j] + (x[j + 1] - x[j]) * t)).norm();
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, i, j));
                }
            }
        }
        best
    }
}

fn boxes_overlap(x: &[Point3<f64>], i: usize, j: usize, reach: f64) -> bool {
    let lo_i = x[i].coords.inf(&x[i + 1].coords);
    let hi_i = x[i].coords.sup(&x[i + 1].coords);
    let lo_j = x[j].coords.inf(&x[j + 1].coords);
    let hi_j = x[j].coords.sup(&x[j + 1].coords);
    (0..3).all(|k| lo_i[k] - reach <= hi_j[k] + reach && lo_j[k] - reach <= hi_i[k] + reach)
}

/// A separating direction when two axes intersect exactly: from where they were at the start
/// of the substep, else perpendicular to both, else +z.
fn fallback_normal(p: &Particles, a: usize, b: usize, c: usize, d: usize) -> Vector3<f64> {
    let (s, t) = closest_segment_params(&p.x_prev[a], &p.x_prev[b], &p.x_prev[c], &p.x_prev[d]);
    let before = (p.x_prev[a] + (p.x_prev[b] - p.x_prev[a]) * s)
        - (p.x_prev[c] + (p.x_prev[d] - p.x_prev[c]) * t);
    if let Some(n) = before.try_normalize(1e-15) {
        return n;
    }
    let cross = (p.x[b] - p.x[a]).cross(&(p.x[d] - p.x[c]));
    cross.try_normalize(1e-15).unwrap_or_else(Vector3::z)
}

/// Parameters `(s, t)` in [0, 1] of the closest points of segments `p1`–`q1` and `p2`–`q2`
/// (Ericson, Real-Time Collision Detection, 5.1.9).
pub(crate) fn closest_segment_params(
    p1: &Point3<f64>,
    q1: &Point3<f64>,
    p2: &Point3<f64>,
    q2: &Point3<f64>,
) -> (f64, f64) {
    const EPS: f64 = 1e-30;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    if a <= EPS && e <= EPS {
        return (0.0, 0.0);
    }
    if a <= EPS {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = d1.dot(&r);
    if e <= EPS {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    // Parallel axes: any s works; 0.5 keeps the contact central.
    let mut s = if denom > 1e-12 * a * e {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.5
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_params_of_crossing_segments() {
        let (s, t) = closest_segment_params(
            &Point3::new(-1.0, 0.0, 0.0),
            &Point3::new(1.0, 0.0, 0.0),
            &Point3::new(0.5, -1.0, 1.0),
            &Point3::new(0.5, 1.0, 1.0),
        );
        assert!(
            (s - 0.75).abs() < 1e-12 && (t - 0.5).abs() < 1e-12,
            "{s} {t}"
        );
    }

    #[test]
    fn resampling_gives_equal_segments() {
        let pts = [
            Point3::origin(),
            Point3::new(0.01, 0.0, 0.0),
            Point3::new(0.01, 0.02, 0.0),
        ];
        let rope = Rope::new(&pts, 0.0005, RopeParams::default()).unwrap();
        let l = rope.segment_length_m();
        assert!(l <= 0.0009 + 1e-15 && l > 0.0008, "{l}");
        assert!((rope.rest_length_m() - 0.03).abs() < 1e-12);
        let last = rope.positions()[rope.particle_count() - 1];
        assert!((last - pts[2]).norm() < 1e-12);
        assert_eq!(rope.self_collision_skip(), 3);
    }

    #[test]
    fn errors_name_the_problem() {
        let one = [Point3::origin()];
        let e = Rope::new(&one, 0.001, RopeParams::default()).unwrap_err();
        assert_eq!(e.to_string(), "rope needs at least 2 points, got 1");
        let bad = [
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(f64::NAN, 0.0, 0.0),
        ];
        let e = Rope::new(&bad, 0.001, RopeParams::default()).unwrap_err();
        assert_eq!(e.to_string(), "non-finite point at index 3");
        let same = [Point3::origin(), Point3::origin()];
        assert_eq!(
            Rope::new(&same, 0.001, RopeParams::default()).unwrap_err(),
            XpbdError::ZeroLength
        );
        let line = [Point3::origin(), Point3::new(1.0, 0.0, 0.0)];
        assert!(matches!(
            Rope::new(&line, 1e-6, RopeParams::default()),
            Err(XpbdError::TooManyParticles { .. })
        ));
        let params = RopeParams {
            substeps: 0,
            ..RopeParams::default()
        };
        assert!(Rope::new(&line, 0.01, params).is_err());
        let mut rope = Rope::new(&line, 0.01, RopeParams::default()).unwrap();
        assert!(rope.step(0.0, Vector3::zeros(), &[]).is_err());
        assert!(
            rope.attach(AttachmentId(0), 1000, Point3::origin())
                .is_err()
        );
        assert!(
            rope.move_attachment(AttachmentId(7), Point3::origin())
                .is_err()
        );
    }
}
