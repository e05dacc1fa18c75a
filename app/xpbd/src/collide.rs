//! Kinematic collision shapes and the particle-against-shape projection with friction.
//!
//! Colliders are driven from outside (rapier bodies, the instrument jaws); the solvers only
//! push particles out of them. A collider's fields give its pose at the END of the step
//! passed to `step`; its linear velocity sweeps it back over the step, so a moving tool
//! pushes the particles gradually over the substeps instead of jumping on the first one.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::XpbdError;

/// How a collider's surface moves and how rough it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    /// Linear velocity of the collider, m/s (world frame).
    pub velocity_m_s: Vector3<f64>,
    /// Angular velocity about the collider's reference point (sphere centre, capsule
    /// midpoint, box origin, the plane's point nearest the world origin), rad/s. It only
    /// enters friction; the shape is not rotated over the step.
    pub angular_velocity_rad_s: Vector3<f64>,
    /// Coulomb friction coefficient (static and kinetic alike), >= 0.
    pub friction: f64,
}

impl Default for Surface {
    fn default() -> Self {
        Self {
            velocity_m_s: Vector3::zeros(),
            angular_velocity_rad_s: Vector3::zeros(),
            friction: 0.3,
        }
    }
}

/// A kinematic shape particles cannot enter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Collider {
    /// The half-space `normal · x >= offset_m` is free; `normal` need not be unit length.
    Plane {
        /// Outward normal (the free side).
        normal: Vector3<f64>,
        /// Offset along the unit normal, m.
        offset_m: f64,
        /// Motion and friction.
        surface: Surface,
    },
    /// A solid ball.
    Sphere {
        /// Centre, world frame.
        center: Point3<f64>,
        /// Radius, m (>= 0).
        radius_m: f64,
        /// Motion and friction.
        surface: Surface,
    },
    /// The points within `radius_m` of the segment `a`–`b` (an instrument jaw or shaft).
    Capsule {
        /// One end of the axis.
        a: Point3<f64>,
        /// The other end of the axis.
        b: Point3<f64>,
        /// Radius, m (>= 0).
        radius_m: f64,
        /// Motion and friction.
        surface: Surface,
    },
    /// An oriented box.
    Box {
        /// Pose of the box centre.
        world_from_box: Isometry3<f64>,
        /// Half extents along the box axes, m (>= 0).
        half_extents_m: Vector3<f64>,
        /// Motion and friction.
        surface: Surface,
    },
}

/// A particle's contact with a collider: how deep and which way out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Penetration depth of the particle's sphere, m (> 0).
    pub depth_m: f64,
    /// Unit normal pointing out of the collider.
    pub normal: Vector3<f64>,
}

impl Collider {
    /// A static plane `normal · x >= offset_m` with default friction.
    pub fn plane(normal: Vector3<f64>, offset_m: f64) -> Self {
        Self::Plane {
            normal,
            offset_m,
            surface: Surface::default(),
        }
    }

    /// A static sphere with default friction.
    pub fn sphere(center: Point3<f64>, radius_m: f64) -> Self {
        Self::Sphere {
            center,
            radius_m,
            surface: Surface::default(),
        }
    }

    /// A static capsule with default friction.
    pub fn capsule(a: Point3<f64>, b: Point3<f64>, radius_m: f64) -> Self {
        Self::Capsule {
            a,
            b,
            radius_m,
            surface: Surface::default(),
        }
    }

    /// A static box with default friction.
    pub fn cuboid(world_from_box: Isometry3<f64>, half_extents_m: Vector3<f64>) -> Self {
        Self::Box {
            world_from_box,
            half_extents_m,
            surface: Surface::default(),
        }
    }

    /// The same collider moving at `velocity_m_s`.
    #[must_use]
    pub fn with_velocity(mut self, velocity_m_s: Vector3<f64>) -> Self {
        self.surface_mut().velocity_m_s = velocity_m_s;
        self
    }

    /// The same collider spinning at `angular_velocity_rad_s` about its reference point.
    #[must_use]
    pub fn with_angular_velocity(mut self, angular_velocity_rad_s: Vector3<f64>) -> Self {
        self.surface_mut().angular_velocity_rad_s = angular_velocity_rad_s;
        self
    }

    /// The same collider with friction coefficient `friction`.
    #[must_use]
    pub fn with_friction(mut self, friction: f64) -> Self {
        self.surface_mut().friction = friction;
        self
    }

    /// Its surface (motion and friction).
    pub fn surface(&self) -> &Surface {
        match self {
            Self::Plane { surface, .. }
            | Self::Sphere { surface, .. }
            | Self::Capsule { surface, .. }
            | Self::Box { surface, .. } => surface,
        }
    }

    fn surface_mut(&mut self) -> &mut Surface {
        match self {
            Self::Plane { surface, .. }
            | Self::Sphere { surface, .. }
            | Self::Capsule { surface, .. }
            | Self::Box { surface, .. } => surface,
        }
    }

    /// Checks every field is finite and in range; `index` names it in the error.
    pub fn validate(&self, index: usize) -> Result<(), XpbdError> {
        let bad = |reason: String| Err(XpbdError::InvalidCollider { index, reason });
        let s = self.surface();
        if !finite_v(&s.velocity_m_s) || !finite_v(&s.angular_velocity_rad_s) {
            return bad("non-finite velocity".into());
        }
        if !(s.friction >= 0.0 && s.friction.is_finite()) {
            return bad(format!(
                "friction must be finite and >= 0, got {}",
                s.friction
            ));
        }
        match self {
            Self::Plane {
                normal, offset_m, ..
            } => {
                let n = normal.norm();
                if !(n > 1e-12 && n.is_finite()) {
                    return bad(format!(
                        "plane normal must be finite and non-zero, got {normal:?}"
                    ));
                }
                if !offset_m.is_finite() {
                    return bad(format!("plane offset_m must be finite, got {offset_m}"));
                }
            }
            Self::Sphere {
                center, radius_m, ..
            } => {
                if !finite_v(&center.coords) {
                    return bad("non-finite sphere center".into());
                }
                check_radius(*radius_m).or_else(bad)?;
            }
            Self::Capsule { a, b, radius_m, .. } => {
                if !finite_v(&a.coords) || !finite_v(&b.coords) {
                    return bad("non-finite capsule end".into());
                }
                check_radius(*radius_m).or_else(bad)?;
            }
            Self::Box {
                world_from_box,
                half_extents_m,
                ..
            } => {
                if !finite_v(&world_from_box.translation.vector)
                    || !world_from_box.rotation.coords.iter().all(|c| c.is_finite())
                {
                    return bad("non-finite box pose".into());
                }
                if !half_extents_m.iter().all(|h| *h >= 0.0 && h.is_finite()) {
                    return bad(format!(
                        "box half_extents_m must be finite and >= 0, got {half_extents_m:?}"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Signed distance from `p` to the surface (negative inside) and the outward unit
    /// normal at the nearest surface point.
    pub fn signed_distance(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        match self {
            Self::Plane {
                normal, offset_m, ..
            } => {
                let n = normal / normal.norm();
                (n.dot(&p.coords) - offset_m, n)
            }
            Self::Sphere {
                center, radius_m, ..
            } => point_distance(p, center, *radius_m),
            Self::Capsule { a, b, radius_m, .. } => {
                let q = closest_on_segment(p, a, b);
                point_distance(p, &q, *radius_m)
            }
            Self::Box {
                world_from_box,
                half_extents_m,
                ..
            } => {
                let q = world_from_box.inverse_transform_point(p);
                let (d, n_local) = box_distance(&q.coords, half_extents_m);
                (d, world_from_box.rotation * n_local)
            }
        }
    }

    /// The contact of a sphere of radius `radius_m` centred at `p`, if it penetrates.
    pub fn contact(&self, p: &Point3<f64>, radius_m: f64) -> Option<Contact> {
        let (d, normal) = self.signed_distance(p);
        let depth_m = radius_m - d;
        (depth_m > 0.0).then_some(Contact { depth_m, normal })
    }

    /// The reference point angular velocity is taken about.
    pub(crate) fn reference_point(&self) -> Point3<f64> {
        match self {
            Self::Plane {
                normal, offset_m, ..
            } => Point3::from(normal / normal.norm() * *offset_m),
            Self::Sphere { center, .. } => *center,
            Self::Capsule { a, b, .. } => nalgebra::center(a, b),
            Self::Box { world_from_box, .. } => world_from_box.translation.vector.into(),
        }
    }

    /// Velocity of the collider's surface at world point `p` (its pose at the end of the step).
    pub fn surface_velocity(&self, p: &Point3<f64>) -> Vector3<f64> {
        let s = self.surface();
        s.velocity_m_s
            + s.angular_velocity_rad_s
                .cross(&(p - self.reference_point()))
    }
}

fn finite_v(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

fn check_radius(r: f64) -> Result<(), String> {
    if r >= 0.0 && r.is_finite() {
        Ok(())
    } else {
        Err(format!("radius_m must be finite and >= 0, got {r}"))
    }
}

/// Distance from `p` to a ball around `c`; at the centre the normal is +z (any is valid).
fn point_distance(p: &Point3<f64>, c: &Point3<f64>, r: f64) -> (f64, Vector3<f64>) {
    let d = p - c;
    let len = d.norm();
    if len > 1e-15 {
        (len - r, d / len)
    } else {
        (-r, Vector3::z())
    }
}

/// Closest point to `p` on the segment `a`–`b`.
pub(crate) fn closest_on_segment(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> Point3<f64> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 <= 0.0 {
        return *a;
    }
    let t = ((p - a).dot(&ab) / len2).clamp(0.0, 1.0);
    a + ab * t
}

/// Signed distance and outward normal of a box centred at the origin, local frame.
fn box_distance(q: &Vector3<f64>, h: &Vector3<f64>) -> (f64, Vector3<f64>) {
    let clamped = Vector3::new(
        q.x.clamp(-h.x, h.x),
        q.y.clamp(-h.y, h.y),
        q.z.clamp(-h.z, h.z),
    );
    let out = q - clamped;
    let out_len = out.norm();
    if out_len > 1e-15 {
        return (out_len, out / out_len);
    }
    // Inside (or on the surface): the nearest face wins; ties go to the lowest axis.
    let mut best_axis = 0;
    let mut best = f64::INFINITY;
    for axis in 0..3 {
        let gap = h[axis] - q[axis].abs();
        if gap < best {
            best = gap;
            best_axis = axis;
        }
    }
    let mut n = Vector3::zeros();
    n[best_axis] = if q[best_axis] < 0.0 { -1.0 } else { 1.0 };
    (-best, n)
}

/// A collider readied for many queries in one step: unit normals, capsule axes and the
/// reference point computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Prepared {
    shape: PreparedShape,
    velocity_m_s: Vector3<f64>,
    angular_velocity_rad_s: Vector3<f64>,
    reference: Point3<f64>,
    friction: f64,
    spinning: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum PreparedShape {
    Plane {
        normal: Vector3<f64>,
        offset_m: f64,
    },
    Ball {
        center: Point3<f64>,
        radius_m: f64,
    },
    Capsule {
        a: Point3<f64>,
        ab: Vector3<f64>,
        inv_len2: f64,
        radius_m: f64,
    },
    Box {
        world_from_box: Isometry3<f64>,
        half_extents_m: Vector3<f64>,
    },
}

impl Prepared {
    /// Readies a validated collider.
    pub fn new(c: &Collider) -> Self {
        let shape = match *c {
            Collider::Plane {
                normal, offset_m, ..
            } => PreparedShape::Plane {
                normal: normal / normal.norm(),
                offset_m,
            },
            Collider::Sphere {
                center, radius_m, ..
            } => PreparedShape::Ball { center, radius_m },
            Collider::Capsule { a, b, radius_m, .. } => {
                let ab = b - a;
                let len2 = ab.norm_squared();
                if len2 > 0.0 {
                    PreparedShape::Capsule {
                        a,
                        ab,
                        inv_len2: 1.0 / len2,
                        radius_m,
                    }
                } else {
                    PreparedShape::Ball {
                        center: a,
                        radius_m,
                    }
                }
            }
            Collider::Box {
                world_from_box,
                half_extents_m,
                ..
            } => PreparedShape::Box {
                world_from_box,
                half_extents_m,
            },
        };
        let s = c.surface();
        Self {
            shape,
            velocity_m_s: s.velocity_m_s,
            angular_velocity_rad_s: s.angular_velocity_rad_s,
            reference: c.reference_point(),
            friction: s.friction,
            spinning: s.angular_velocity_rad_s.norm_squared() > 0.0,
        }
    }

    /// Penetration depth of a sphere of radius `radius_m` at `p` and the outward normal.
    #[inline]
    fn contact(&self, p: &Point3<f64>, radius_m: f64) -> Option<(f64, Vector3<f64>)> {
        let (d, n) = match &self.shape {
            PreparedShape::Plane { normal, offset_m } => {
                let d = normal.dot(&p.coords) - offset_m;
                if d >= radius_m {
                    return None;
                }
                (d, *normal)
            }
            PreparedShape::Ball {
                center,
                radius_m: r,
            } => {
                let v = p - center;
                let reach = r + radius_m;
                if v.norm_squared() >= reach * reach {
                    return None;
                }
                point_distance(p, center, *r)
            }
            PreparedShape::Capsule {
                a,
                ab,
                inv_len2,
                radius_m: r,
            } => {
                let t = ((p - a).dot(ab) * inv_len2).clamp(0.0, 1.0);
                let q = a + ab * t;
                let reach = r + radius_m;
                if (p - q).norm_squared() >= reach * reach {
                    return None;
                }
                point_distance(p, &q, *r)
            }
            PreparedShape::Box {
                world_from_box,
                half_extents_m,
            } => {
                let q = world_from_box.inverse_transform_point(p);
                let (d, n_local) = box_distance(&q.coords, half_extents_m);
                (d, world_from_box.rotation * n_local)
            }
        };
        let depth = radius_m - d;
        (depth > 0.0).then_some((depth, n))
    }

    /// Pushes particle `x` (radius `radius_m`, start-of-substep position `x_prev`) out and
    /// applies Coulomb friction to its motion relative to the surface.
    ///
    /// `sweep_s` is how long before the end of the step this substep ends: the shape is
    /// moved back by `velocity · sweep_s`. `h_s` is the substep. Returns whether it touched.
    #[inline]
    pub fn project(
        &self,
        x: &mut Point3<f64>,
        x_prev: &Point3<f64>,
        radius_m: f64,
        sweep_s: f64,
        h_s: f64,
    ) -> bool {
        // Querying the swept-back shape at p is querying the end-of-step shape at p + v·sweep.
        let q = *x + self.velocity_m_s * sweep_s;
        let Some((depth, n)) = self.contact(&q, radius_m) else {
            return false;
        };
        *x += n * depth;
        if self.friction > 0.0 {
            // Motion over the substep relative to the surface, tangential part.
            let mut surface_v = self.velocity_m_s;
            if self.spinning {
                surface_v += self.angular_velocity_rad_s.cross(&(q - self.reference));
            }
            let rel = (*x - x_prev) - surface_v * h_s;
            let tangential = rel - n * n.dot(&rel);
            let t2 = tangential.norm_squared();
            let limit = self.friction * depth;
            if t2 > 0.0 {
                // Static friction cancels the slip; kinetic removes what the cone allows.
                if t2 <= limit * limit {
                    *x -= tangential;
                } else {
                    *x -= tangential * (limit / t2.sqrt());
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_distance_inside_and_outside() {
        let h = Vector3::new(1.0, 2.0, 3.0);
        let (d, n) = box_distance(&Vector3::new(2.0, 0.0, 0.0), &h);
        assert!((d - 1.0).abs() < 1e-12 && (n - Vector3::x()).norm() < 1e-12);
        let (d, n) = box_distance(&Vector3::new(0.0, -1.5, 0.0), &h);
        assert!((d + 0.5).abs() < 1e-12 && (n + Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn capsule_distance_and_velocity() {
        let c = Collider::capsule(Point3::origin(), Point3::new(1.0, 0.0, 0.0), 0.1)
            .with_angular_velocity(Vector3::z());
        let (d, n) = c.signed_distance(&Point3::new(0.5, 0.3, 0.0));
        assert!((d - 0.2).abs() < 1e-12 && (n - Vector3::y()).norm() < 1e-12);
        // Spinning about +z through (0.5,0,0): at (1,0,0) the surface moves along +y.
        let v = c.surface_velocity(&Point3::new(1.0, 0.0, 0.0));
        assert!((v - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn friction_holds_a_resting_particle() {
        let plane = Collider::plane(Vector3::z(), 0.0).with_friction(1.0);
        let prev = Point3::new(0.0, 0.0, 0.0009);
        let mut x = Point3::new(1e-6, 0.0, 0.0008);
        assert!(Prepared::new(&plane).project(&mut x, &prev, 0.001, 0.0, 1e-4));
        assert!((x.z - 0.001).abs() < 1e-15);
        assert!(
            x.x.abs() < 1e-15,
            "static friction should cancel slip, x = {x}"
        );
    }

    #[test]
    fn prepared_contacts_match_signed_distance() {
        let shapes = [
            Collider::plane(Vector3::new(0.0, 0.0, 2.0), 0.1),
            Collider::sphere(Point3::new(0.1, 0.0, 0.0), 0.05),
            Collider::capsule(Point3::origin(), Point3::new(0.0, 0.1, 0.0), 0.02),
            Collider::capsule(Point3::origin(), Point3::origin(), 0.02),
            Collider::cuboid(
                Isometry3::new(Vector3::new(0.0, 0.0, 0.1), Vector3::new(0.3, 0.2, 0.1)),
                Vector3::new(0.05, 0.02, 0.03),
            ),
        ];
        for c in &shapes {
            let prepared = Prepared::new(c);
            for k in 0..200 {
                let f = f64::from(k);
                let p = Point3::new(
                    (f * 0.37).sin() * 0.15,
                    (f * 0.91).cos() * 0.15,
                    (f * 0.13).sin() * 0.15,
                );
                let (d, n) = c.signed_distance(&p);
                match prepared.contact(&p, 0.01) {
                    Some((depth, m)) => {
                        assert!((depth - (0.01 - d)).abs() < 1e-12 && (m - n).norm() < 1e-12);
                    }
                    None => assert!(d >= 0.01 - 1e-12, "{c:?} at {p}: {d}"),
                }
            }
        }
    }

    #[test]
    fn invalid_colliders_are_named() {
        let c = Collider::sphere(Point3::origin(), -1.0);
        let e = c.validate(2).unwrap_err();
        assert!(e.to_string().contains("collider 2"), "{e}");
        assert!(Collider::plane(Vector3::zeros(), 0.0).validate(0).is_err());
        assert!(
            Collider::plane(Vector3::z(), 0.0)
                .with_friction(f64::NAN)
                .validate(0)
                .is_err()
        );
    }
}
