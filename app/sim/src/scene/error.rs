//! The scene and task loaders' one error type: every message names the file and the field.

use std::path::PathBuf;

use srt_core::assets::AssetRootError;
use srt_core::toml_file::TomlFileError;
use thiserror::Error;

/// What was wrong with a scene or task file (or with a scene built from one).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{}: cannot read: {reason}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// The file is not valid TOML for a task spec (syntax, a wrong type, an unknown or missing
    /// field). The parser's message gives the line, the column and the field.
    #[error("{}: {message}", file.display())]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A field parsed but is out of range or inconsistent with another.
    #[error("{}: {field}: {reason}", file.display())]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The field's dotted path (`needle.radius_m`).
        field: String,
        /// What it must be, and what it was.
        reason: String,
    },
    /// Building the scene's deformables failed (the spec passed validation, so this is a bug
    /// in the limits checked here).
    #[error("building the scene: {0}")]
    Build(String),
    /// The project's asset directory (holding the default files) was not found.
    #[error(transparent)]
    Assets(#[from] AssetRootError),
}

impl From<TomlFileError> for SceneError {
    fn from(e: TomlFileError) -> Self {
        match e {
            TomlFileError::Io { file, source } => SceneError::Io {
                file,
                reason: source.to_string(),
            },
            TomlFileError::Parse { file, message } => SceneError::Parse { file, message },
        }
    }
}
