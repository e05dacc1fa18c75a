//! Procedural textures, generated on the CPU deterministically (integer hashing only, no
//! platform-dependent randomness), as sRGB RGBA8 with a full mip chain.

/// A procedural surface texture. Its colours are multiplied by the material's base colour,
/// so use a white base colour to get the texture as designed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum TextureKind {
    /// Plain base colour.
    #[default]
    None,
    /// Pink tissue with darker mottling and red vessels (512², tiles seamlessly).
    Tissue {
        /// Pattern seed.
        seed: u64,
    },
    /// A light/dark checkerboard of `cells × cells` over the UV square (for tests).
    Checker {
        /// Cells along each side.
        cells: u32,
    },
    /// Blue-green woven surgical drape.
    Cloth {
        /// Pattern seed.
        seed: u64,
    },
    /// Grey metal brushed along v (the length of a shaft from [`crate::shapes::cylinder`]).
    BrushedMetal {
        /// Pattern seed.
        seed: u64,
    },
}

/// An sRGB RGBA8 image and its mip chain, level 0 first.
pub(crate) struct TextureData {
    pub size_px: u32,
    pub levels: Vec<Vec<u8>>,
}

/// `SplitMix64` finaliser: a good 64-bit mix, identical on every platform.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Lattice value in 0..1 at integer (x, y), wrapping with `period` so the noise tiles.
fn lattice(x: i64, y: i64, period: i64, seed: u64) -> f32 {
    let xw = x.rem_euclid(period) as u64;
    let yw = y.rem_euclid(period) as u64;
    let h = mix64(seed ^ mix64(xw.wrapping_mul(0x1000_0000_01B3) ^ (yw << 32)));
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Tileable value noise in 0..1; `u`, `v` in texture units, `period` lattice cells per unit.
fn value_noise(u: f32, v: f32, period: u32, seed: u64) -> f32 {
    let x = u * period as f32;
    let y = v * period as f32;
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    // Quintic fade: continuous second derivative, no grid artefacts in shading.
    let fade = |t: f32| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (sx, sy) = (fade(fx), fade(fy));
    let (ix, iy, p) = (x0 as i64, y0 as i64, i64::from(period));
    let a = lattice(ix, iy, p, seed);
    let b = lattice(ix + 1, iy, p, seed);
    let c = lattice(ix, iy + 1, p, seed);
    let d = lattice(ix + 1, iy + 1, p, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Fractal sum of `octaves` of tileable noise, normalised to 0..1.
fn fbm(u: f32, v: f32, period: u32, octaves: u32, seed: u64) -> f32 {
    let (mut sum, mut norm, mut amplitude, mut p) = (0.0, 0.0, 1.0, period);
    for o in 0..octaves {
        sum += amplitude * value_noise(u, v, p, seed.wrapping_add(u64::from(o) * 7919));
        norm += amplitude;
        amplitude *= 0.5;
        p *= 2;
    }
    sum / norm
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// sRGB-encoded 0..1 to linear.
pub(crate) fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear 0..1 to sRGB-encoded 0..1.
pub(crate) fn linear_to_srgb(c: f32) -> f32 {
    if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

fn to_byte(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

/// The sRGB colour (0..1) of `kind` at texture coordinates (u, v) in 0..1.
fn texel(kind: TextureKind, u: f32, v: f32) -> [f32; 3] {
    match kind {
        TextureKind::None => [1.0; 3],
        TextureKind::Checker { cells } => {
            let cells = cells.max(1) as f32;
            let odd = ((u * cells).floor() as i64 + (v * cells).floor() as i64) & 1 == 1;
            if odd { [0.15; 3] } else { [0.9; 3] }
        }
        TextureKind::Tissue { seed } => {
            let mottle = fbm(u, v, 4, 5, seed);
            let deep = [0.76, 0.36, 0.38];
            let light = [0.96, 0.66, 0.64];
            let mut c = lerp3(deep, light, smoothstep(0.25, 0.75, mottle));
            let fine = fbm(u, v, 32, 3, seed ^ 0x51);
            for ch in &mut c {
                *ch *= 0.9 + 0.17 * fine;
            }
            // Vessels: ridges of domain-warped noise (thin where the noise crosses 0.5).
            let wu = u + 0.12 * (fbm(u, v, 4, 3, seed ^ 0xA1) - 0.5);
            let wv = v + 0.12 * (fbm(u, v, 4, 3, seed ^ 0xB2) - 0.5);
            let ridge_big = 1.0 - (2.0 * fbm(wu, wv, 3, 4, seed ^ 0xC3) - 1.0).abs();
            let ridge_small = 1.0 - (2.0 * fbm(wu, wv, 10, 3, seed ^ 0xD4) - 1.0).abs();
            let vessel =
                smoothstep(0.955, 0.99, ridge_big).max(0.6 * smoothstep(0.965, 0.993, ridge_small));
            lerp3(c, [0.52, 0.1, 0.16], 0.85 * vessel)
        }
        TextureKind::Cloth { seed } => {
            let threads = 48.0;
            let weave_u = (std::f32::consts::TAU * threads * u).sin();
            let weave_v = (std::f32::consts::TAU * threads * v).sin();
            // Over-under: alternate which direction's thread is on top per cell.
            let over = ((u * threads).floor() as i64 + (v * threads).floor() as i64) & 1 == 0;
            let weave = if over { weave_u.abs() } else { weave_v.abs() };
            let n = fbm(u, v, 8, 3, seed);
            let k = 0.78 + 0.17 * weave + 0.12 * (n - 0.5);
            [0.2 * k, 0.42 * k, 0.47 * k]
        }
        TextureKind::BrushedMetal { seed } => {
            // Streaks: fine along u (around the shaft), slow along v (along it).
            let streak = value_noise(u * 64.0, v, 4, seed) * 0.5
                + value_noise(u * 128.0, v * 2.0, 4, seed ^ 0x77) * 0.5;
            let g = 0.8 + 0.2 * (streak - 0.5);
            [g, g, g * 1.01]
        }
    }
}

/// Generates `kind` with its mip chain (box-filtered in linear light).
pub(crate) fn generate(kind: TextureKind) -> TextureData {
    let size_px: u32 = match kind {
        TextureKind::None => 1,
        TextureKind::Tissue { .. } => 512,
        _ => 256,
    };
    let mut linear = Vec::with_capacity((size_px * size_px * 3) as usize);
    for y in 0..size_px {
        for x in 0..size_px {
            // Sample at texel centres so the pattern tiles exactly.
            let u = (x as f32 + 0.5) / size_px as f32;
            let v = (y as f32 + 0.5) / size_px as f32;
            let c = texel(kind, u, v);
            linear.extend(c.iter().map(|&ch| srgb_to_linear(ch.clamp(0.0, 1.0))));
        }
    }
    let encode = |lin: &[f32]| -> Vec<u8> {
        lin.chunks_exact(3)
            .flat_map(|c| {
                [
                    to_byte(linear_to_srgb(c[0])),
                    to_byte(linear_to_srgb(c[1])),
                    to_byte(linear_to_srgb(c[2])),
                    255,
                ]
            })
            .collect()
    };
    let mut levels = vec![encode(&linear)];
    let mut size = size_px;
    while size > 1 {
        let half = size / 2;
        let mut next = Vec::with_capacity((half * half * 3) as usize);
        for y in 0..half {
            for x in 0..half {
                for ch in 0..3 {
                    let at = |xx: u32, yy: u32| linear[((yy * size + xx) * 3 + ch) as usize];
                    let sum = at(2 * x, 2 * y)
                        + at(2 * x + 1, 2 * y)
                        + at(2 * x, 2 * y + 1)
                        + at(2 * x + 1, 2 * y + 1);
                    next.push(sum * 0.25);
                }
            }
        }
        levels.push(encode(&next));
        linear = next;
        size = half;
    }
    TextureData { size_px, levels }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_are_deterministic_and_have_full_mips() {
        let a = generate(TextureKind::Tissue { seed: 3 });
        let b = generate(TextureKind::Tissue { seed: 3 });
        assert_eq!(a.levels, b.levels);
        assert_eq!(a.levels.len(), 10);
        assert_eq!(a.levels.last().unwrap().len(), 4);
        let c = generate(TextureKind::Tissue { seed: 4 });
        assert_ne!(a.levels[0], c.levels[0]);
    }

    #[test]
    fn tissue_is_pink() {
        let t = generate(TextureKind::Tissue { seed: 1 });
        let last = t.levels.last().unwrap();
        let (r, g, b) = (last[0], last[1], last[2]);
        assert!(
            r > 180 && g > 70 && g < 170 && b < 170 && b > 60,
            "{r} {g} {b}"
        );
    }

    #[test]
    fn noise_tiles() {
        for seed in 0..4 {
            let a = fbm(0.0, 0.3, 4, 5, seed);
            let b = fbm(1.0, 0.3, 4, 5, seed);
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn srgb_round_trips() {
        for i in 0..=255u8 {
            let c = f32::from(i) / 255.0;
            assert_eq!(to_byte(linear_to_srgb(srgb_to_linear(c))), i);
        }
    }
}
