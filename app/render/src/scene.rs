//! What to draw and from where.

use nalgebra::Point3;
use srt_core::camera::PinholeIntrinsics;
use srt_core::frames::Pose;

use crate::TextureKind;

/// A mesh uploaded to a [`crate::Renderer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MeshHandle(pub(crate) u32);

/// A material uploaded to a [`crate::Renderer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MaterialHandle(pub(crate) u32);

/// Surface appearance (Blinn-Phong).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// sRGB colour 0..1 (as a colour picker gives it), multiplied with the texture.
    pub base_color: [f32; 3],
    /// Procedural texture, sampled with the mesh's UVs.
    pub texture: TextureKind,
    /// Specular strength 0..(about 1); white highlights, as on metal and wet tissue.
    pub specular: f32,
    /// Blinn-Phong exponent s (≥ 1); larger is a tighter highlight. The lobe is evaluated
    /// as exp(s·(n·h − 1)), which matches (n·h)^s near the highlight.
    pub shininess: f32,
    /// Draw back faces too (lit as seen from behind), e.g. for open sheets; otherwise back
    /// faces are culled.
    pub double_sided: bool,
}

impl Default for Material {
    fn default() -> Self {
        Material::matte([0.8, 0.8, 0.8])
    }
}

impl Material {
    /// A dull surface of sRGB colour `base_color`.
    pub fn matte(base_color: [f32; 3]) -> Material {
        Material {
            base_color,
            texture: TextureKind::None,
            specular: 0.05,
            shininess: 8.0,
            double_sided: false,
        }
    }

    /// A shiny metal of sRGB colour `base_color` with strong, tight highlights.
    pub fn metal(base_color: [f32; 3]) -> Material {
        Material {
            base_color,
            texture: TextureKind::None,
            specular: 0.9,
            shininess: 60.0,
            double_sided: false,
        }
    }

    /// This material with `texture`.
    pub fn with_texture(mut self, texture: TextureKind) -> Material {
        self.texture = texture;
        self
    }

    /// This material drawn double-sided.
    pub fn double_sided(mut self) -> Material {
        self.double_sided = true;
        self
    }
}

/// One placed copy of a mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Instance {
    /// The mesh.
    pub mesh: MeshHandle,
    /// Its material.
    pub material: MaterialHandle,
    /// Pose of the mesh frame in the world.
    pub world_from_mesh: Pose,
    /// Scale along the mesh frame's axes, applied before `world_from_mesh` (all > 0).
    pub scale: [f32; 3],
}

impl Instance {
    /// `mesh` with `material` at `world_from_mesh`, unscaled.
    pub fn new(mesh: MeshHandle, material: MaterialHandle, world_from_mesh: Pose) -> Instance {
        Instance {
            mesh,
            material,
            world_from_mesh,
            scale: [1.0; 3],
        }
    }
}

/// A point light. At distance d (metres) it contributes `color · intensity / d²`, windowed
/// smoothly to zero at `range_m`; so intensity 0.01 lights a surface 10 cm away at about 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Position, world frame, metres.
    pub position_world: Point3<f64>,
    /// Linear colour 0..1.
    pub color: [f32; 3],
    /// Strength, in units of (1 at 1 m).
    pub intensity: f32,
    /// Distance at which the light's contribution reaches zero, metres.
    pub range_m: f32,
}

/// Everything drawn in one [`crate::Renderer::render`] call.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    /// What to draw.
    pub instances: Vec<Instance>,
    /// Point lights (at most [`crate::MAX_LIGHTS`]); an endoscope carries its own at its tip.
    pub lights: Vec<Light>,
    /// Linear ambient light 0..1, multiplied with each surface's colour.
    pub ambient: [f32; 3],
    /// sRGB colour 0..1 of pixels no surface covers.
    pub background: [f32; 3],
}

/// One camera to render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Pose of the camera in the world; the camera frame is OpenCV's (x right, y down,
    /// z forward).
    pub world_from_camera: Pose,
    /// Pinhole intrinsics; the image is `width_px × height_px`.
    pub intrinsics: PinholeIntrinsics,
    /// Near clipping distance along z, metres (> 0).
    pub near_m: f32,
    /// Far clipping distance along z, metres (> `near_m`).
    pub far_m: f32,
    /// Lens vignetting k: brightness is scaled by (1 − k·r²)², with r = 1 at the image
    /// corners (measured from the principal point). 0 disables it; 0.4 is endoscope-like.
    pub vignette: f32,
}

impl View {
    /// A view with near 5 mm, far 1 m and no vignetting.
    pub fn new(world_from_camera: Pose, intrinsics: PinholeIntrinsics) -> View {
        View {
            world_from_camera,
            intrinsics,
            near_m: 0.005,
            far_m: 1.0,
            vignette: 0.0,
        }
    }
}

/// A rendered image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// RGB8, row-major, no padding (`width_px · height_px · 3` bytes).
    pub rgb: Vec<u8>,
}

impl Image {
    /// The RGB of pixel (x, y), or `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width_px || y >= self.height_px {
            return None;
        }
        let at = ((y as usize) * (self.width_px as usize) + x as usize) * 3;
        Some([self.rgb[at], self.rgb[at + 1], self.rgb[at + 2]])
    }
}
