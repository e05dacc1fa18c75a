//! The particle state and constraint projections the rope and the pad share.
//!
//! One XPBD iteration per substep, so the Lagrange multipliers start at zero every substep
//! and need not be stored: `Δλ = −C / (Σ wᵢ|∇ᵢC|² + α/h²)`.

use nalgebra::{Point3, Vector3};

use crate::XpbdError;
use crate::attach::{Attachments, check_point};
use crate::collide::{Collider, Prepared};

/// A kinematic pin: the particle moves from `from` to `to` over the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Anchor {
    pub from: Point3<f64>,
    pub to: Point3<f64>,
}

/// Positions, velocities and masses of a particle body.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Particles {
    pub x: Vec<Point3<f64>>,
    /// Positions at the start of the current substep.
    pub x_prev: Vec<Point3<f64>>,
    pub v: Vec<Vector3<f64>>,
    /// Inverse mass as solved: zero while anchored.
    pub w: Vec<f64>,
    /// Inverse mass when free.
    pub w_free: Vec<f64>,
    pub anchors: Vec<Option<Anchor>>,
    pub attachments: Attachments,
}

impl Particles {
    pub fn new(x: Vec<Point3<f64>>, mass_kg: &[f64]) -> Self {
        let n = x.len();
        let w_free: Vec<f64> = mass_kg.iter().map(|m| 1.0 / m).collect();
        Self {
            x_prev: x.clone(),
            x,
            v: vec![Vector3::zeros(); n],
            w: w_free.clone(),
            w_free,
            anchors: vec![None; n],
            attachments: Attachments::default(),
        }
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn check_index(&self, index: usize) -> Result<(), XpbdError> {
        if index < self.len() {
            Ok(())
        } else {
            Err(XpbdError::ParticleOutOfRange {
                index,
                count: self.len(),
            })
        }
    }

    /// Pins `particle` to `world` (moving there over the next step) or frees it.
    pub fn set_anchor(
        &mut self,
        particle: usize,
        world: Option<Point3<f64>>,
    ) -> Result<(), XpbdError> {
        self.check_index(particle)?;
        match world {
            Some(p) => {
                check_point(&p, "anchor point")?;
                let from = self.anchors[particle].map_or(self.x[particle], |a| a.to);
                self.anchors[particle] = Some(Anchor { from, to: p });
                self.w[particle] = 0.0;
            }
            None => {
                self.anchors[particle] = None;
                self.w[particle] = self.w_free[particle];
            }
        }
        Ok(())
    }

    /// Start of substep `k` of `n`: explicit prediction for free particles, kinematic motion
    /// for anchored ones.
    pub fn predict(&mut self, h_s: f64, gravity: &Vector3<f64>, damping: f64, k: u32, n: u32) {
        let keep = (1.0 - damping * h_s).max(0.0);
        let frac = f64::from(k + 1) / f64::from(n);
        for i in 0..self.x.len() {
            self.x_prev[i] = self.x[i];
            if let Some(a) = self.anchors[i] {
                self.x[i] = a.from + (a.to - a.from) * frac;
            } else {
                self.v[i] = (self.v[i] + gravity * h_s) * keep;
                self.x[i] += self.v[i] * h_s;
            }
        }
    }

    /// End of a substep: velocities from the positional change.
    pub fn update_velocities(&mut self, h_s: f64) {
        let inv_h = 1.0 / h_s;
        for i in 0..self.x.len() {
            self.v[i] = (self.x[i] - self.x_prev[i]) * inv_h;
        }
    }

    /// End of a step: kinematic targets of the next step start where these ended.
    pub fn end_step(&mut self) {
        for a in self.anchors.iter_mut().flatten() {
            a.from = a.to;
        }
        self.attachments.end_step();
    }

    /// `|xᵢ − xⱼ| = rest`.
    #[inline]
    pub fn distance(&mut self, i: usize, j: usize, rest_m: f64, alpha_tilde: f64) {
        let wsum = self.w[i] + self.w[j];
        if wsum <= 0.0 {
            return;
        }
        let d = self.x[i] - self.x[j];
        let len = d.norm();
        if len < 1e-15 {
            return;
        }
        let n = d / len;
        let dl = -(len - rest_m) / (wsum + alpha_tilde);
        self.x[i] += n * (self.w[i] * dl);
        self.x[j] -= n * (self.w[j] * dl);
    }

    /// `xₐ − 2x_b + x_c = 0` across the chord as a vector constraint: the discrete curvature at
    /// `b` of a straight rest shape. With the chord direction frozen it is linear, so it needs
    /// no normalisation and never divides by zero.
    #[inline]
    pub fn curvature(&mut self, a: usize, b: usize, c: usize, alpha_tilde: f64) {
        let wsum = self.w[a] + 4.0 * self.w[b] + self.w[c];
        if wsum <= 0.0 {
            return;
        }
        let mut d = (self.x[a] - self.x[b]) + (self.x[c] - self.x[b]);
        // Only the part across the chord a–c bends; the part along it is uneven spacing,
        // which is the distance constraints' business (fighting them makes a stiff rope jitter).
        let chord = self.x[c] - self.x[a];
        let len2 = chord.norm_squared();
        if len2 > 0.0 {
            d -= chord * (chord.dot(&d) / len2);
        }
        let dl = d * (-1.0 / (wsum + alpha_tilde));
        self.x[a] += dl * self.w[a];
        self.x[b] -= dl * (2.0 * self.w[b]);
        self.x[c] += dl * self.w[c];
    }

    /// Every attachment, its target interpolated to substep `k` of `n`.
    pub fn solve_attachments(&mut self, alpha_tilde: f64, k: u32, n: u32) {
        let frac = f64::from(k + 1) / f64::from(n);
        for a in &self.attachments.list {
            let i = a.particle;
            let w = self.w[i];
            if w <= 0.0 {
                continue;
            }
            let target = a.from + (a.to - a.from) * frac;
            let c = self.x[i] - target;
            self.x[i] -= c * (w / (w + alpha_tilde));
        }
    }

    /// Every free particle against every collider; the shapes swept back to substep `k` of `n`.
    pub fn solve_colliders(
        &mut self,
        colliders: &[Prepared],
        radius_m: f64,
        dt_s: f64,
        k: u32,
        n: u32,
    ) {
        if colliders.is_empty() {
            return;
        }
        let h = dt_s / f64::from(n);
        let sweep = dt_s - h * f64::from(k + 1);
        for i in 0..self.x.len() {
            if self.w[i] <= 0.0 {
                continue;
            }
            for c in colliders {
                c.project(&mut self.x[i], &self.x_prev[i], radius_m, sweep, h);
            }
        }
    }

    /// Index of the particle nearest `p` and its distance.
    pub fn nearest(&self, p: &Point3<f64>) -> (usize, f64) {
        let mut best = (0, f64::INFINITY);
        for (i, x) in self.x.iter().enumerate() {
            let d = (x - p).norm();
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    }
}

/// Checks a step's arguments and readies the colliders into `prepared`.
pub(crate) fn check_step(
    dt_s: f64,
    gravity: &Vector3<f64>,
    colliders: &[Collider],
    prepared: &mut Vec<Prepared>,
) -> Result<(), XpbdError> {
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(XpbdError::InvalidParameter {
            name: "dt_s",
            requirement: "finite and > 0",
            value: dt_s,
        });
    }
    if !gravity.iter().all(|g| g.is_finite()) {
        return Err(XpbdError::NonFinite("gravity"));
    }
    for (i, c) in colliders.iter().enumerate() {
        c.validate(i)?;
    }
    prepared.clear();
    prepared.extend(colliders.iter().map(Prepared::new));
    Ok(())
}

/// `value` must be finite and >= 0.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<(), XpbdError> {
    if value >= 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(XpbdError::InvalidParameter {
            name,
            requirement: "finite and >= 0",
            value,
        })
    }
}

/// `value` must be finite and > 0.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<(), XpbdError> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(XpbdError::InvalidParameter {
            name,
            requirement: "finite and > 0",
            value,
        })
    }
}
