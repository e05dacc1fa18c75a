//! CPU mesh generators. Everything is in metres, in the mesh's own frame, with outward
//! normals and counter-clockwise (right-hand rule) triangles.

use std::f32::consts::{PI, TAU};

use crate::{Mesh, RenderError};

type V3 = [f32; 3];

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn length(a: V3) -> f32 {
    dot(a, a).sqrt()
}
/// `a` normalised, or `None` when it is (nearly) zero.
fn normalized(a: V3) -> Option<V3> {
    let l = length(a);
    (l > 1e-12).then(|| scale(a, 1.0 / l))
}
/// Some unit vector perpendicular to unit `t`.
fn any_perpendicular(t: V3) -> V3 {
    // Cross with the axis least aligned with t, so the result is well conditioned.
    let axis = if t[0].abs() <= t[1].abs() && t[0].abs() <= t[2].abs() {
        [1.0, 0.0, 0.0]
    } else if t[1].abs() <= t[2].abs() {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    normalized(cross(t, axis)).unwrap_or([1.0, 0.0, 0.0])
}

/// An axis-aligned box centred on the origin, with flat faces. UVs span 0..1 per face.
pub fn box_mesh(half_extents: [f32; 3]) -> Mesh {
    let h = half_extents;
    // (normal, u, v) with u × v = normal, so the quad (−u−v, +u−v, +u+v, −u+v) is CCW outside.
    let faces: [(V3, V3, V3); 6] = [
        ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
        ([-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
        ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        ([0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]),
    ];
    let mut m = Mesh::default();
    let mul = |a: V3| [a[0] * h[0], a[1] * h[1], a[2] * h[2]];
    for (n, u, v) in faces {
        let base = m.positions.len() as u32;
        for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            m.positions
                .push(mul(add(n, add(scale(u, su), scale(v, sv)))));
            m.normals.push(n);
            m.uvs.push([(su + 1.0) * 0.5, (sv + 1.0) * 0.5]);
        }
        m.indices
            .extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
    }
    m
}

/// One point of a surface-of-revolution profile: height `z`, radius `r`, and the outward
/// normal's (z, radial) components.
#[derive(Clone, Copy)]
struct ProfilePoint {
    z: f32,
    r: f32,
    nz: f32,
    nr: f32,
}

/// Revolves each strip of profile points about +z. Each strip must run so that
/// (along the strip) × (counter-clockwise about +z) points outward, e.g. from the top pole
/// down. UV: u around (0..1), v along the profile's arc length over all strips (0..1).
fn lathe(strips: &[&[ProfilePoint]], segments: u32) -> Mesh {
    let segments = segments.max(3);
    let total: f32 = strips
        .iter()
        .map(|s| {
            s.windows(2)
                .map(|w| (w[1].z - w[0].z).hypot(w[1].r - w[0].r))
                .sum::<f32>()
        })
        .sum::<f32>()
        .max(1e-12);
    let mut m = Mesh::default();
    let mut travelled = 0.0;
    let ring = segments + 1;
    for strip in strips {
        let base = m.positions.len() as u32;
        for (k, p) in strip.iter().enumerate() {
            if k > 0 {
                let q = strip[k - 1];
                travelled += (p.z - q.z).hypot(p.r - q.r);
            }
            for s in 0..=segments {
                let phi = TAU * s as f32 / segments as f32;
                let (sin, cos) = phi.sin_cos();
                m.positions.push([p.r * cos, p.r * sin, p.z]);
                m.normals
                    .push(normalized([p.nr * cos, p.nr * sin, p.nz]).unwrap_or([0.0, 0.0, 1.0]));
                m.uvs.push([s as f32 / segments as f32, travelled / total]);
            }
        }
        for k in 0..strip.len().saturating_sub(1) as u32 {
            let upper_is_point = strip[k as usize].r.abs() < 1e-9;
            let lower_is_point = strip[k as usize + 1].r.abs() < 1e-9;
            for s in 0..segments {
                let a = base + k * ring + s;
                let b = a + ring;
                // Skip the triangles that collapse at a pole.
                if !upper_is_point {
                    m.indices.extend_from_slice(&[a, b, a + 1]);
                }
                if !lower_is_point {
                    m.indices.extend_from_slice(&[a + 1, b, b + 1]);
                }
            }
        }
    }
    m
}

/// A sphere of `radius` centred on the origin, `segments` around (at least 3) and
/// `segments / 2` from pole to pole.
pub fn uv_sphere(radius: f32, segments: u32) -> Mesh {
    let rings = (segments / 2).max(2);
    let profile: Vec<ProfilePoint> = (0..=rings)
        .map(|i| {
            let theta = PI * i as f32 / rings as f32;
            let (sin, cos) = theta.sin_cos();
            ProfilePoint {
                z: radius * cos,
                r: if i == 0 || i == rings {
                    0.0
                } else {
                    radius * sin
                },
                nz: cos,
                nr: sin,
            }
        })
        .collect();
    lathe(&[&profile], segments)
}

/// A closed cylinder along +z from z = 0 to z = `length`, with flat caps.
pub fn cylinder(radius: f32, length: f32, segments: u32) -> Mesh {
    let p = |z, r, nz, nr| ProfilePoint { z, r, nz, nr };
    lathe(
        &[
            &[p(length, 0.0, 1.0, 0.0), p(length, radius, 1.0, 0.0)],
            &[p(length, radius, 0.0, 1.0), p(0.0, radius, 0.0, 1.0)],
            &[p(0.0, radius, -1.0, 0.0), p(0.0, 0.0, -1.0, 0.0)],
        ],
        segments,
    )
}

/// A capsule along +z spanning z = 0 to z = `length` overall (hemispherical ends of
/// `radius`; `length` below 2·radius gives a sphere-like blob).
pub fn capsule(radius: f32, length: f32, segments: u32) -> Mesh {
    let hemi = (segments / 4).max(2);
    let z_top = (length - radius).max(radius);
    let z_bottom = radius.min(z_top);
    let mut profile = Vec::new();
    for (top, centre, from, to) in [
        (true, z_top, 0.0, PI / 2.0),
        (false, z_bottom, PI / 2.0, PI),
    ] {
        for i in 0..=hemi {
            let theta = from + (to - from) * i as f32 / hemi as f32;
            let (sin, cos) = theta.sin_cos();
            let pole = if top { i == 0 } else { i == hemi };
            profile.push(ProfilePoint {
                z: centre + radius * cos,
                r: if pole { 0.0 } else { radius * sin },
                nz: cos,
                nr: sin,
            });
        }
    }
    lathe(&[&profile], segments)
}

/// A flat rectangle in the xy plane at z = 0, normal +z, spanning ±`half_x_m`, ±`half_y_m`.
/// UVs run 0..`uv_repeat` so a texture tiles `uv_repeat` times across it.
pub fn plane(half_x_m: f32, half_y_m: f32, uv_repeat: f32) -> Mesh {
    Mesh {
        positions: vec![
            [-half_x_m, -half_y_m, 0.0],
            [half_x_m, -half_y_m, 0.0],
            [half_x_m, half_y_m, 0.0],
            [-half_x_m, half_y_m, 0.0],
        ],
        normals: vec![[0.0, 0.0, 1.0]; 4],
        uvs: vec![
            [0.0, 0.0],
            [uv_repeat, 0.0],
            [uv_repeat, uv_repeat],
            [0.0, uv_repeat],
        ],
        indices: vec![0, 1, 2, 0, 2, 3],
    }
}

/// Shared ring-sweep: `centres[i]` with unit frame (`n[i]`, `b[i]`) where b = t × n, and
/// ring radius `radii[i]`. Rings have `sides + 1` vertices (the seam is duplicated for UVs).
fn sweep(centres: &[V3], ns: &[V3], bs: &[V3], radii: &[f32], sides: u32, v_scale: f32) -> Mesh {
    let sides = sides.max(3);
    let ring = sides + 1;
    let mut m = Mesh::default();
    let mut along = 0.0;
    for (i, &c) in centres.iter().enumerate() {
        if i > 0 {
            along += length(sub(c, centres[i - 1]));
        }
        for j in 0..=sides {
            let psi = TAU * j as f32 / sides as f32;
            let (sin, cos) = psi.sin_cos();
            let dir = add(scale(ns[i], cos), scale(bs[i], sin));
            m.positions.push(add(c, scale(dir, radii[i])));
            m.normals.push(dir);
            m.uvs.push([j as f32 / sides as f32, along * v_scale]);
        }
    }
    for i in 0..centres.len().saturating_sub(1) as u32 {
        for j in 0..sides {
            let a = i * ring + j;
            let b = a + ring;
            m.indices.extend_from_slice(&[a, a + 1, b, a + 1, b + 1, b]);
        }
    }
    // Flat caps: ψ runs counter-clockwise about t, so (centre, j, j+1) faces +t.
    let last = centres.len().saturating_sub(1);
    for (k, facing_forward) in [(0, false), (last, true)] {
        if centres.is_empty() || radii[k] <= 0.0 {
            continue;
        }
        let t = cross(ns[k], bs[k]);
        let normal = if facing_forward { t } else { scale(t, -1.0) };
        let centre = m.positions.len() as u32;
        m.positions.push(centres[k]);
        m.normals.push(normal);
        m.uvs.push([0.5, 0.5]);
        for j in 0..=sides {
            let psi = TAU * j as f32 / sides as f32;
            let (sin, cos) = psi.sin_cos();
            let dir = add(scale(ns[k], cos), scale(bs[k], sin));
            m.positions.push(add(centres[k], scale(dir, radii[k])));
            m.normals.push(normal);
            m.uvs.push([0.5 + 0.5 * cos, 0.5 + 0.5 * sin]);
        }
        for j in 0..sides {
            let (p, q) = (centre + 1 + j, centre + 2 + j);
            if facing_forward {
                m.indices.extend_from_slice(&[centre, p, q]);
            } else {
                m.indices.extend_from_slice(&[centre, q, p]);
            }
        }
    }
    m
}

/// A circular arc of a torus: the tube of `minor_radius` around the arc of `major_radius`
/// about +z in the xy plane, from angle 0 (on +x) to `arc_rad` counter-clockwise, with flat
/// end caps. A curved suture needle is `torus_arc(0.008, 0.0004, 0.75 * TAU, 24)`.
pub fn torus_arc(major_radius: f32, minor_radius: f32, arc_rad: f32, segments: u32) -> Mesh {
    arc_sweep(major_radius, arc_rad, segments, |_| minor_radius)
}

/// Like [`torus_arc`], but the last `tip_fraction` of the arc tapers to a point, as a
/// suture needle's tip does.
pub fn needle(
    major_radius: f32,
    wire_radius: f32,
    arc_rad: f32,
    segments: u32,
    tip_fraction: f32,
) -> Mesh {
    let tip = tip_fraction.clamp(0.0, 1.0);
    arc_sweep(major_radius, arc_rad, segments, |s| {
        if tip > 0.0 && s > 1.0 - tip {
            wire_radius * ((1.0 - s) / tip).max(0.0)
        } else {
            wire_radius
        }
    })
}

fn arc_sweep(
    major_radius: f32,
    arc_rad: f32,
    segments: u32,
    radius_at: impl Fn(f32) -> f32,
) -> Mesh {
    let segments = segments.max(1);
    let n = segments as usize + 1;
    let (mut centres, mut ns, mut bs, mut radii) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for i in 0..n {
        let s = i as f32 / segments as f32;
        let (sin, cos) = (arc_rad * s).sin_cos();
        let radial = [cos, sin, 0.0];
        centres.push(scale(radial, major_radius));
        // Tangent t = (−sin, cos, 0); with n = radial, b = t × n = (0, 0, −1).
        ns.push(radial);
        bs.push([0.0, 0.0, -1.0]);
        radii.push(radius_at(s));
    }
    // A reversed arc (negative angle) flips t; flip b to keep the frame right-handed.
    if arc_rad < 0.0 {
        bs.fill([0.0, 0.0, 1.0]);
    }
    let v_scale = 1.0 / (TAU * radius_at(0.0)).max(1e-9);
    sweep(&centres, &ns, &bs, &radii, 12, v_scale)
}

/// A rope of `radius` along `polyline` (mesh-frame points, metres) with `sides` around and
/// flat end caps; frames are parallel-transported so the rope does not twist. The vertex
/// count depends only on `polyline.len()` and `sides`, so per-frame updates reuse buffers.
/// Fewer than two points give an empty mesh.
pub fn tube(polyline: &[[f32; 3]], radius: f32, sides: u32) -> Mesh {
    let n = polyline.len();
    if n < 2 {
        return Mesh::default();
    }
    let raw: Vec<Option<V3>> = (0..n)
        .map(|i| {
            normalized(sub(
                polyline[(i + 1).min(n - 1)],
                polyline[i.saturating_sub(1)],
            ))
        })
        .collect();
    // Coincident points keep the previous tangent (or the first defined one), so the vertex
    // count never depends on the rope's shape.
    let first = raw
        .iter()
        .flatten()
        .next()
        .copied()
        .unwrap_or([0.0, 0.0, 1.0]);
    let mut tangents = Vec::with_capacity(n);
    let mut previous = first;
    for t in raw {
        previous = t.unwrap_or(previous);
        tangents.push(previous);
    }
    let mut ns = Vec::with_capacity(n);
    let mut bs = Vec::with_capacity(n);
    let mut normal = any_perpendicular(tangents[0]);
    for &t in &tangents {
        normal = normalized(sub(normal, scale(t, dot(t, normal))))
            .unwrap_or_else(|| any_perpendicular(t));
        ns.push(normal);
        bs.push(cross(t, normal));
    }
    let radii = vec![radius; n];
    sweep(
        polyline,
        &ns,
        &bs,
        &radii,
        sides,
        1.0 / (TAU * radius).max(1e-9),
    )
}

/// A deformable sheet: `nx × ny` vertices at `positions` (row-major, index `j * nx + i`),
/// with smooth area-weighted normals recomputed from the positions. Normals point along
/// ∂p/∂i × ∂p/∂j (+z for i along +x and j along +y). UVs run 0..1 over the grid.
pub fn grid_surface(nx: usize, ny: usize, positions: &[[f32; 3]]) -> Result<Mesh, RenderError> {
    let mut mesh = Mesh::default();
    grid_surface_into(&mut mesh, nx, ny, positions)?;
    Ok(mesh)
}

/// [`grid_surface`] into an existing mesh, reusing its allocations (for per-frame updates).
pub fn grid_surface_into(
    mesh: &mut Mesh,
    nx: usize,
    ny: usize,
    positions: &[[f32; 3]],
) -> Result<(), RenderError> {
    if nx < 2 || ny < 2 {
        return Err(RenderError::InvalidMesh(format!(
            "grid surface needs at least 2 × 2 vertices, got {nx} × {ny}"
        )));
    }
    if positions.len() != nx * ny {
        return Err(RenderError::InvalidMesh(format!(
            "grid surface of {nx} × {ny} needs {} positions, got {}",
            nx * ny,
            positions.len()
        )));
    }
    let (nxu, nyu) = (nx as u32, ny as u32);
    let topology_matches = mesh.positions.len() == nx * ny
        && mesh.indices.len() == (nx - 1) * (ny - 1) * 6
        && mesh.uvs.len() == nx * ny;
    mesh.positions.clear();
    mesh.positions.extend_from_slice(positions);
    if !topology_matches {
        mesh.uvs.clear();
        mesh.indices.clear();
        for j in 0..nyu {
            for i in 0..nxu {
                mesh.uvs
                    .push([i as f32 / (nxu - 1) as f32, j as f32 / (nyu - 1) as f32]);
            }
        }
        for j in 0..nyu - 1 {
            for i in 0..nxu - 1 {
                let a = j * nxu + i;
                let (b, c, d) = (a + 1, a + nxu, a + nxu + 1);
                mesh.indices.extend_from_slice(&[a, b, c, b, d, c]);
            }
        }
    }
    mesh.normals.clear();
    mesh.normals.resize(nx * ny, [0.0; 3]);
    for tri in mesh.indices.chunks_exact(3) {
        let [a, b, c] = [tri[0] as usize, tri[1] as usize, tri[2] as usize];
        // Unnormalised cross product: larger triangles weigh more.
        let face = cross(
            sub(positions[b], positions[a]),
            sub(positions[c], positions[a]),
        );
        for k in [a, b, c] {
            mesh.normals[k] = add(mesh.normals[k], face);
        }
    }
    for nrm in &mut mesh.normals {
        *nrm = normalized(*nrm).unwrap_or([0.0, 0.0, 1.0]);
    }
    Ok(())
}

/// Positions of a flat `nx × ny` grid spanning ±`half_x_m`, ±`half_y_m` in the z = 0 plane,
/// in [`grid_surface`]'s order.
pub fn flat_grid_positions(nx: usize, ny: usize, half_x_m: f32, half_y_m: f32) -> Vec<[f32; 3]> {
    let mut out = Vec::with_capacity(nx * ny);
    let step = |k: usize, count: usize| k as f32 / (count.max(2) - 1) as f32;
    for j in 0..ny {
        for i in 0..nx {
            out.push([
                (2.0 * step(i, nx) - 1.0) * half_x_m,
                (2.0 * step(j, ny) - 1.0) * half_y_m,
                0.0,
            ]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every triangle's geometric normal agrees with its vertices' normals (outward, CCW).
    fn assert_consistent(m: &Mesh, what: &str) {
        m.validate().unwrap();
        assert!(!m.indices.is_empty(), "{what}: no triangles");
        for tri in m.indices.chunks_exact(3) {
            let p: Vec<V3> = tri.iter().map(|&i| m.positions[i as usize]).collect();
            let face = cross(sub(p[1], p[0]), sub(p[2], p[0]));
            if length(face) < 1e-14 {
                continue;
            }
            let avg = tri
                .iter()
                .fold([0.0; 3], |acc, &i| add(acc, m.normals[i as usize]));
            assert!(
                dot(face, avg) > 0.0,
                "{what}: triangle {tri:?} winds inward"
            );
        }
        for n in &m.normals {
            assert!(
                (length(*n) - 1.0).abs() < 1e-4,
                "{what}: normal {n:?} not unit"
            );
        }
    }

    #[test]
    fn generators_wind_outward() {
        assert_consistent(&box_mesh([0.01, 0.02, 0.03]), "box");
        assert_consistent(&uv_sphere(0.01, 16), "sphere");
        assert_consistent(&cylinder(0.004, 0.1, 12), "cylinder");
        assert_consistent(&capsule(0.002, 0.01, 12), "capsule");
        assert_consistent(&torus_arc(0.008, 0.0004, 4.0, 24), "torus arc");
        assert_consistent(&torus_arc(0.008, 0.0004, -4.0, 24), "reversed torus arc");
        assert_consistent(&needle(0.008, 0.0004, 4.0, 24, 0.2), "needle");
        assert_consistent(&plane(0.1, 0.1, 4.0), "plane");
        let rope: Vec<V3> = (0..20)
            .map(|i| {
                let s = i as f32 * 0.1;
                [s.cos() * 0.02, s.sin() * 0.02, s * 0.01]
            })
            .collect();
        assert_consistent(&tube(&rope, 0.0005, 8), "tube");
        let grid = flat_grid_positions(5, 4, 0.05, 0.03);
        let g = grid_surface(5, 4, &grid).unwrap();
        assert_consistent(&g, "grid");
        assert!(g.normals.iter().all(|n| n[2] > 0.999));
    }

    #[test]
    fn sphere_points_lie_on_the_sphere() {
        let m = uv_sphere(0.02, 20);
        for p in &m.positions {
            assert!((length(*p) - 0.02).abs() < 1e-6);
        }
    }

    #[test]
    fn cylinder_and_capsule_span_zero_to_length() {
        for m in [cylinder(0.004, 0.1, 12), capsule(0.004, 0.1, 12)] {
            let zmin = m.positions.iter().map(|p| p[2]).fold(f32::MAX, f32::min);
            let zmax = m.positions.iter().map(|p| p[2]).fold(f32::MIN, f32::max);
            assert!(
                zmin.abs() < 1e-6 && (zmax - 0.1).abs() < 1e-6,
                "{zmin} {zmax}"
            );
        }
    }

    #[test]
    fn tube_vertex_count_is_stable_with_coincident_points() {
        let a = tube(&[[0.0; 3], [0.0, 0.0, 0.01], [0.0, 0.01, 0.01]], 0.001, 6);
        let b = tube(&[[0.0; 3], [0.0; 3], [0.0; 3]], 0.001, 6);
        assert_eq!(a.positions.len(), b.positions.len());
        b.validate().unwrap();
        assert!(tube(&[[0.0; 3]], 0.001, 6).indices.is_empty());
    }

    #[test]
    fn grid_normals_follow_a_bump() {
        let mut pos = flat_grid_positions(9, 9, 0.04, 0.04);
        for p in &mut pos {
            p[2] = 0.01 * (-(p[0] * p[0] + p[1] * p[1]) / 0.0004).exp();
        }
        let m = grid_surface(9, 9, &pos).unwrap();
        // On the +x flank of the bump the normal leans toward +x.
        let k = 4 * 9 + 6;
        assert!(m.normals[k][0] > 0.1, "{:?}", m.normals[k]);
        assert!(grid_surface(9, 8, &pos).is_err());
        assert!(grid_surface(1, 81, &pos).is_err());
    }
}
