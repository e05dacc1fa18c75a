//! Helpers shared by the end-to-end tests: where the workspace and its files are.

use std::path::PathBuf;

/// The workspace root (the directory holding the top-level `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    // This crate lives at `<root>/tests`.
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    here.parent().map(PathBuf::from).unwrap_or(here)
}

/// A path relative to the workspace root.
pub fn workspace_path(relative: &str) -> PathBuf {
    workspace_root().join(relative)
}
