//! The tissue pad: a sheet of particles on a grid with XPBD membrane and bending constraints.
//!
//! The grid lies in the pad's local xy plane (local +z is the upper side), centred on the
//! pad's origin. Particle `(i, j)` (i along local x, j along local y) has index `j·nx + i`.
//! Constraints: structural distances between grid neighbours, shear distances along both
//! diagonals of every cell, and bending as the discrete curvature along every grid row and
//! column (a flat rest shape). The sheet collides as spheres of half the pad's thickness.

use nalgebra::{Isometry3, Point3, Vector2, Vector3};

use crate::XpbdError;
use crate::attach::AttachmentId;
use crate::collide::{Collider, Prepared};
use crate::solver::{Particles, check_step, non_negative, positive};

/// The most particles a pad may have.
pub const MAX_PAD_PARTICLES: usize = 40_000;

/// An edge of the pad, in its local frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PadEdge {
    /// The row `i = 0` (local x = −size/2).
    MinX,
    /// The row `i = nx − 1`.
    MaxX,
    /// The row `j = 0` (local y = −size/2).
    MinY,
    /// The row `j = ny − 1`.
    MaxY,
}

/// Geometry, material and solver settings of a pad.
///
/// Compliances are material properties (approximately resolution independent on a square
/// grid): each structural spring gets XPBD compliance `stretch_compliance`, each shear spring
/// `shear_compliance`, each bending constraint `L² · bend_compliance` for grid spacing `L`.
#[derive(Debug, Clone, PartialEq)]
pub struct TissueParams {
    /// Pose of the pad's centre; the sheet is its local xy plane.
    pub world_from_pad: Isometry3<f64>,
    /// Side lengths along local x and y, m.
    pub size_m: Vector2<f64>,
    /// Particles along local x and y (each >= 2).
    pub grid: (usize, usize),
    /// Thickness, m; particles collide as spheres of half of it.
    pub thickness_m: f64,
    /// Density, kg/m³ (soft tissue is about 1000).
    pub density_kg_m3: f64,
    /// Membrane compliance `1/(E·t)`, m/N (E ≈ 50 kPa, t = 2.5 mm give 8e-3).
    pub stretch_compliance: f64,
    /// Compliance of the diagonal springs, m/N. Crossed diagonals also resist folds along a
    /// diagonal, so they are kept softer than the membrane.
    pub shear_compliance: f64,
    /// Inverse plate bending stiffness `1/D` with `D = E t³/12`, 1/(N·m).
    pub bend_compliance: f64,
    /// Velocity damping rate, 1/s.
    pub damping: f64,
    /// Substeps per step (>= 1).
    pub substeps: u32,
    /// Edges glued in place (for example the far edge glued to the table).
    pub pinned_edges: Vec<PadEdge>,
    /// Compliance of grasp attachments, m/N.
    pub attachment_compliance: f64,
}

impl Default for TissueParams {
    fn default() -> Self {
        Self {
            world_from_pad: Isometry3::identity(),
            size_m: Vector2::new(0.04, 0.04),
            grid: (16, 16),
            thickness_m: 0.0025,
            density_kg_m3: 1000.0,
            stretch_compliance: 8e-3,
            shear_compliance: 4e-2,
            bend_compliance: 1.5e4,
            damping: 2.0,
            substeps: 16,
            pinned_edges: vec![PadEdge::MaxY],
            attachment_compliance: 1e-6,
        }
    }
}

impl TissueParams {
    /// Checks every field is in range.
    pub fn validate(&self) -> Result<(), XpbdError> {
        let (nx, ny) = self.grid;
        if nx < 2 || ny < 2 {
            return Err(XpbdError::GridTooSmall { nx, ny });
        }
        let count = nx.saturating_mul(ny);
        if count > MAX_PAD_PARTICLES {
            return Err(XpbdError::TooManyParticles {
                what: "tissue pad",
                count,
                limit: MAX_PAD_PARTICLES,
            });
        }
        let pose = &self.world_from_pad;
        if !pose.translation.vector.iter().all(|c| c.is_finite())
            || !pose.rotation.coords.iter().all(|c| c.is_finite())
        {
            return Err(XpbdError::NonFinite("world_from_pad"));
        }
        positive("size_m.x", self.size_m.x)?;
        positive("size_m.y", self.size_m.y)?;
        positive("thickness_m", self.thickness_m)?;
        positive("density_kg_m3", self.density_kg_m3)?;
        non_negative("stretch_compliance (m/N)", self.stretch_compliance)?;
        non_negative("shear_compliance (m/N)", self.shear_compliance)?;
        non_negative("bend_compliance (1/(N m))", self.bend_compliance)?;
        non_negative("damping (1/s)", self.damping)?;
        non_negative("attachment_compliance (m/N)", self.attachment_compliance)?;
        if self.substeps == 0 {
            return Err(XpbdError::InvalidParameter {
                name: "substeps",
                requirement: ">= 1",
                value: 0.0,
            });
        }
        Ok(())
    }
}

/// One distance constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Link {
    i: usize,
    j: usize,
    rest_m: f64,
    shear: bool,
}

/// A deformable tissue pad.
#[derive(Debug, Clone, PartialEq)]
pub struct TissuePad {
    p: Particles,
    params: TissueParams,
    links: Vec<Link>,
    /// Bending triples `(a, b, c)` along rows and columns.
    bends: Vec<(usize, usize, usize)>,
    spacing_m: f64,
    /// The step's colliders, readied (kept to reuse the allocation).
    prepared: Vec<Prepared>,
}

impl TissuePad {
    /// A flat pad at rest at `params.world_from_pad`.
    pub fn new(params: TissueParams) -> Result<Self, XpbdError> {
        params.validate()?;
        let (nx, ny) = params.grid;
        let dx = params.size_m.x / (nx - 1) as f64;
        let dy = params.size_m.y / (ny - 1) as f64;
        let idx = |i: usize, j: usize| j * nx + i;
        let mut x = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let local = Point3::new(
                    -0.5 * params.size_m.x + i as f64 * dx,
                    -0.5 * params.size_m.y + j as f64 * dy,
                    0.0,
                );
                x.push(params.world_from_pad * local);
            }
        }
        // Lumped mass: each particle carries its share of the cells around it.
        let cell_mass = params.density_kg_m3 * dx * dy * params.thickness_m;
        let mut mass = vec![0.0; nx * ny];
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                for k in [idx(i, j), idx(i + 1, j), idx(i, j + 1), idx(i + 1, j + 1)] {
                    mass[k] += 0.25 * cell_mass;
                }
            }
        }
        // Constraints are grouped so that none in a group shares a particle with another of
        // the same group (a graph colouring of the grid): the processor can then overlap them,
        // and the Gauss–Seidel order is fixed and symmetric.
        let mut links: Vec<(usize, Link)> = Vec::new();
        let diag = dx.hypot(dy);
        for j in 0..ny {
            for i in 0..nx {
                if i + 1 < nx {
                    let link = Link {
                        i: idx(i, j),
                        j: idx(i + 1, j),
                        rest_m: dx,
                        shear: false,
                    };
                    links.push((i % 2, link));
                }
                if j + 1 < ny {
                    let link = Link {
                        i: idx(i, j),
                        j: idx(i, j + 1),
                        rest_m: dy,
                        shear: false,
                    };
                    links.push((2 + j % 2, link));
                }
                if i + 1 < nx && j + 1 < ny {
                    // Both diagonals of a cell are disjoint; cells of equal parity share nothing.
                    let colour = 4 + i % 2 + 2 * (j % 2);
                    for (a, b) in [
                        (idx(i, j), idx(i + 1, j + 1)),
                        (idx(i + 1, j), idx(i, j + 1)),
                    ] {
                        let link = Link {
                            i: a,
                            j: b,
                            rest_m: diag,
                            shear: true,
                        };
                        links.push((colour, link));
                    }
                }
            }
        }
        links.sort_by_key(|(colour, _)| *colour);
        let links: Vec<Link> = links.into_iter().map(|(_, l)| l).collect();
        let mut bends: Vec<(usize, (usize, usize, usize))> = Vec::new();
        for j in 0..ny {
            for i in 1..nx - 1 {
                bends.push((i % 3, (idx(i - 1, j), idx(i, j), idx(i + 1, j))));
            }
        }
        for j in 1..ny - 1 {
            for i in 0..nx {
                bends.push((3 + j % 3, (idx(i, j - 1), idx(i, j), idx(i, j + 1))));
            }
        }
        bends.sort_by_key(|(colour, _)| *colour);
        let bends: Vec<(usize, usize, usize)> = bends.into_iter().map(|(_, b)| b).collect();
        let mut p = Particles::new(x, &mass);
        for edge in &params.pinned_edges {
            let members: Vec<usize> = match edge {
                PadEdge::MinX => (0..ny).map(|j| idx(0, j)).collect(),
                PadEdge::MaxX => (0..ny).map(|j| idx(nx - 1, j)).collect(),
                PadEdge::MinY => (0..nx).map(|i| idx(i, 0)).collect(),
                PadEdge::MaxY => (0..nx).map(|i| idx(i, ny - 1)).collect(),
            };
            for k in members {
                let at = p.x[k];
                p.set_anchor(k, Some(at))?;
            }
        }
        Ok(Self {
            p,
            spacing_m: dx.max(dy),
            prepared: Vec::new(),
            params,
            links,
            bends,
        })
    }

    /// Advances by `dt_s` under `gravity`, colliding with `colliders` (poses at the end of the
    /// step).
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
        let stretch_at = self.params.stretch_compliance / h2;
        let shear_at = self.params.shear_compliance / h2;
        let bend_at = self.spacing_m * self.spacing_m * self.params.bend_compliance / h2;
        let attach_at = self.params.attachment_compliance / h2;
        let radius = 0.5 * self.params.thickness_m;
        for k in 0..n {
            self.p.predict(h, &gravity, self.params.damping, k, n);
            // Contacts before and after the internal constraints (see the rope for why).
            self.p.solve_colliders(&colliders, radius, dt_s, k, n);
            for l in &self.links {
                let at = if l.shear { shear_at } else { stretch_at };
                self.p.distance(l.i, l.j, l.rest_m, at);
            }
            for &(a, b, c) in &self.bends {
                self.p.curvature(a, b, c, bend_at);
            }
            self.p.solve_attachments(attach_at, k, n);
            self.p.solve_colliders(&colliders, radius, dt_s, k, n);
            self.p.update_velocities(h);
        }
        self.p.end_step();
        self.prepared = colliders;
        Ok(())
    }

    /// Particle positions, index `j·nx + i`.
    pub fn positions(&self) -> &[Point3<f64>] {
        &self.p.x
    }

    /// Particle velocities, m/s.
    pub fn velocities(&self) -> &[Vector3<f64>] {
        &self.p.v
    }

    /// Particles along local x and y.
    pub fn grid_dims(&self) -> (usize, usize) {
        self.params.grid
    }

    /// Index of grid particle `(i, j)`, or `None` past the grid.
    pub fn index(&self, i: usize, j: usize) -> Option<usize> {
        let (nx, ny) = self.params.grid;
        (i < nx && j < ny).then_some(j * nx + i)
    }

    /// The corners `(0,0)`, `(nx−1,0)`, `(nx−1,ny−1)`, `(0,ny−1)`, counter-clockwise seen from
    /// local +z.
    pub fn corner_indices(&self) -> [usize; 4] {
        let (nx, ny) = self.params.grid;
        [0, nx - 1, ny * nx - 1, (ny - 1) * nx]
    }

    /// The settings.
    pub fn params(&self) -> &TissueParams {
        &self.params
    }

    /// Rest spacing of the grid along local x and y, m.
    pub fn spacing_m(&self) -> (f64, f64) {
        let (nx, ny) = self.params.grid;
        (
            self.params.size_m.x / (nx - 1) as f64,
            self.params.size_m.y / (ny - 1) as f64,
        )
    }

    /// Whether `particle` is pinned (a glued edge or an anchor).
    pub fn is_pinned(&self, particle: usize) -> bool {
        self.p.anchors.get(particle).is_some_and(Option::is_some)
    }

    particle_body_methods!();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_layout_and_errors() {
        let pad = TissuePad::new(TissueParams {
            grid: (4, 3),
            ..TissueParams::default()
        })
        .unwrap();
        assert_eq!(pad.corner_indices(), [0, 3, 11, 8]);
        assert_eq!(pad.index(3, 2), Some(11));
        assert_eq!(pad.index(4, 0), None);
        let c = pad.positions();
        assert!((c[3].x - c[0].x - 0.04).abs() < 1e-12);
        assert!(pad.is_pinned(8) && !pad.is_pinned(0));
        let e = TissuePad::new(TissueParams {
            grid: (1, 5),
            ..TissueParams::default()
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "grid 1x5 too small (needs at least 2x2)");
        let e = TissuePad::new(TissueParams {
            thickness_m: -1.0,
            ..TissueParams::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("thickness_m"), "{e}");
    }
}
