//! The policy runtime of SRT Console.
//!
//! A trained policy travels as a bundle: a directory with a versioned manifest
//! (`manifest.toml`, see [`manifest`]) and ONNX graphs. This crate validates a bundle
//! against its manifest and its graphs, runs it on ONNX Runtime, and hands decoded chunks to
//! [`srt_core::execution`]. The contract is `shared/spec/policy-bundle.md`.

pub mod bundle;
pub mod ddim;
pub mod error;
pub mod manifest;
pub mod parity;
pub mod preprocess;
pub mod runtime;
pub mod session;

pub use bundle::{InferenceError, PolicyBundle};
pub use error::BundleError;
pub use manifest::{Manifest, PolicyKind};
