//! Headless wgpu renderer for the simulator's cameras: the stereo endoscope and the two
//! instrument wrist cameras, rendered from true simulated poses.
//!
//! - Runs without a GPU or display on Mesa's software rasterisers: lavapipe (Vulkan, Debian
//!   packages `mesa-vulkan-drivers` and `libvulkan1`; the default) or llvmpipe (GL via EGL,
//!   `libegl1`, `libegl-mesa0`, `libgl1-mesa-dri`; the fallback, or `WGPU_BACKEND=gl`). A
//!   real GPU is used when there is one.
//! - Cameras follow OpenCV (x right, y down, z forward) and
//!   [`srt_core::camera::PinholeIntrinsics`] exactly: a camera-frame point projected with
//!   `PinholeIntrinsics::project` is drawn at that pixel (pixel centres at integer
//!   coordinates, as in OpenCV); see [`projection::clip_from_camera`].
//! - Output is deterministic: the same inputs give byte-identical images on the same
//!   machine and driver.
//! - One [`Renderer::render`] call draws every view in one submission with one readback.
//!
//! ```no_run
//! use srt_render::{Instance, Light, Material, Renderer, RendererOptions, Scene, View, shapes};
//! # fn main() -> Result<(), srt_render::RenderError> {
//! # let (world_from_camera, intrinsics) = (srt_core::frames::Pose::identity(),
//! #     srt_core::camera::PinholeIntrinsics { fx_px: 500.0, fy_px: 500.0, cx_px: 320.0,
//! #     cy_px: 240.0, width_px: 640, height_px: 480 });
//! let mut renderer = Renderer::new(RendererOptions::default())?;
//! let needle = renderer.create_mesh(&shapes::torus_arc(0.008, 0.0004, 4.0, 48))?;
//! let silver = renderer.create_material(&Material::metal([0.8, 0.8, 0.82]))?;
//! let scene = Scene {
//!     instances: vec![Instance::new(needle, silver, srt_core::frames::Pose::identity())],
//!     lights: vec![Light {
//!         position_world: nalgebra::Point3::from(world_from_camera.translation.vector),
//!         color: [1.0, 0.9, 0.8],
//!         intensity: 0.01,
//!         range_m: 0.5,
//!     }],
//!     ambient: [0.03; 3],
//!     background: [0.0; 3],
//! };
//! let images = renderer.render(&scene, &[View::new(world_from_camera, intrinsics)])?;
//! assert_eq!(images[0].rgb.len(), 640 * 480 * 3);
//! # Ok(())
//! # }
//! ```
//!
//! Speed on a 2-core CPU without a GPU is dominated by llvmpipe's per-pixel shading (about
//! 45 ns of CPU per pixel for the lit, textured shader) and per-triangle setup; see the
//! `render` bench and `examples/render_timing.rs`. With lavapipe, Mesa's device-select
//! layer prints "`XDG_RUNTIME_DIR` is invalid" once per renderer when there is no display;
//! it is harmless (`NODEVICE_SELECT=1` silences it).

pub mod demo;
mod error;
mod mesh;
pub mod projection;
mod renderer;
mod scene;
pub mod shapes;
mod texture;

pub use error::RenderError;
pub use mesh::Mesh;
pub use renderer::{BackendChoice, MAX_LIGHTS, Renderer, RendererOptions};
pub use scene::{Image, Instance, Light, Material, MaterialHandle, MeshHandle, Scene, View};
pub use texture::TextureKind;
/// The wgpu this crate is built on (pinned to 30, shared with the GUI's egui-wgpu).
pub use wgpu;
