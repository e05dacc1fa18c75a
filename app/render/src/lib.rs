//! Headless wgpu renderer for the simulator's cameras: the stereo endoscope and the two
//! instrument wrist cameras, rendered from true simulated poses.
//!
//! Runs without a GPU or display on Mesa's software rasterisers (lavapipe Vulkan by
//! default, llvmpipe GL with `WGPU_BACKEND=gl`). Output is deterministic on a given
//! machine. Cameras follow OpenCV (x right, y down, z forward) and
//! [`srt_core::camera::PinholeIntrinsics`] exactly: a camera-frame point projected with
//! `PinholeIntrinsics::project` is drawn at that pixel (pixel centres at integers, as in
//! OpenCV).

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
