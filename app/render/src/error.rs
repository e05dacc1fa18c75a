//! The renderer's error type.

use thiserror::Error;

/// Everything that can go wrong while setting up or using the renderer.
#[derive(Debug, Error)]
pub enum RenderError {
    /// No wgpu adapter could be created on any backend that was tried.
    #[error(
        "no wgpu adapter found (tried: {tried}); install mesa-vulkan-drivers and libvulkan1 \
         (Vulkan, lavapipe) or libegl1, libegl-mesa0 and libgl1-mesa-dri (GL, llvmpipe); \
         WGPU_BACKEND=gl or WGPU_BACKEND=vulkan picks one"
    )]
    NoAdapter {
        /// Each backend tried and why it failed, e.g. "vulkan: no suitable adapter".
        tried: String,
    },
    /// The adapter was found but refused to create a device.
    #[error("could not create a wgpu device on {adapter}: {reason}")]
    Device {
        /// The adapter's description.
        adapter: String,
        /// wgpu's message.
        reason: String,
    },
    /// `RendererOptions` are out of range.
    #[error("invalid renderer options: {0}")]
    InvalidOptions(String),
    /// A mesh is malformed (mismatched attribute lengths, index out of range, ...).
    #[error("invalid mesh: {0}")]
    InvalidMesh(String),
    /// A material is malformed (non-finite colour, negative shininess, ...).
    #[error("invalid material: {0}")]
    InvalidMaterial(String),
    /// A mesh handle does not belong to this renderer.
    #[error("unknown mesh handle {0} (this renderer has {1} meshes)")]
    UnknownMesh(u32, usize),
    /// A material handle does not belong to this renderer.
    #[error("unknown material handle {0} (this renderer has {1} materials)")]
    UnknownMaterial(u32, usize),
    /// A scene is malformed (non-finite pose, zero scale, too many lights, ...).
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    /// A view is malformed (zero size, near ≥ far, non-finite intrinsics, ...).
    #[error("invalid view {index}: {reason}")]
    InvalidView {
        /// Index of the view in the `views` slice.
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// Mapping the readback buffer failed.
    #[error("GPU readback failed: {0}")]
    Readback(String),
    /// wgpu reported a validation or out-of-memory error.
    #[error("wgpu error during {during}: {message}")]
    Wgpu {
        /// The operation that was running.
        during: &'static str,
        /// wgpu's message.
        message: String,
    },
}
