//! Why a bundle was refused. Every error names the file, and where it is about one, the
//! field and what was expected.

use std::path::PathBuf;

use srt_core::toml_file::TomlFileError;
use thiserror::Error;

/// A bundle that cannot be used.
#[derive(Debug, Error)]
pub enum BundleError {
    /// A file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The manifest is not valid TOML, or a field has the wrong type, is missing or unknown
    /// (the message names the key and the line).
    #[error("{}: {message}", path.display())]
    Parse {
        /// The manifest.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A field has a value the console cannot use.
    #[error("{}: field `{field}`: expected {expected}, found {found}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// The field, as a TOML path (`cameras[1].width`).
        field: String,
        /// What it must be.
        expected: String,
        /// What it is.
        found: String,
    },
    /// ONNX Runtime could not load or run a graph.
    #[error("{}: ONNX Runtime: {message}", path.display())]
    Graph {
        /// The graph file.
        path: PathBuf,
        /// ONNX Runtime's message.
        message: String,
    },
    /// ONNX Runtime itself is not available.
    #[error(transparent)]
    Runtime(#[from] crate::runtime::RuntimeError),
}

impl From<TomlFileError> for BundleError {
    fn from(e: TomlFileError) -> Self {
        match e {
            TomlFileError::Io { file, source } => BundleError::Io { path: file, source },
            TomlFileError::Parse { file, message } => BundleError::Parse {
                path: file,
                message,
            },
        }
    }
}

impl BundleError {
    pub(crate) fn field(
        path: &std::path::Path,
        field: impl Into<String>,
        expected: impl Into<String>,
        found: impl std::fmt::Display,
    ) -> BundleError {
        BundleError::Field {
            path: path.to_path_buf(),
            field: field.into(),
            expected: expected.into(),
            found: found.to_string(),
        }
    }
}
