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
    /// On the engine it would run on, the bundle's parity input decodes further from its
    /// stored outputs than its `[parity]` tolerance: on this machine it is another policy.
    #[error(transparent)]
    Deviates(Box<Deviation>),
    /// The bundle stores no parity outputs, but it is one that must prove itself: derived
    /// (quantized), made for an engine, or run on an engine other than ONNX Runtime's fp32
    /// CPU reference.
    #[error(
        "{}: refused: it stores no parity outputs (parity/parity.json), so it cannot show that \
on {engine} it is the policy it was trained as ({why}); re-export it with \
policies/tools/export.py (or quantize.py), which store them",
        dir.display()
    )]
    Unproven {
        /// The bundle.
        dir: PathBuf,
        /// The engine it would run on.
        engine: String,
        /// Why it must prove itself.
        why: String,
    },
    /// The bundle's parity input did not give a decodable chunk on its engine.
    #[error("{}: refused: on {engine} its parity input {message}; {instead}", dir.display())]
    ParityFailed {
        /// The bundle.
        dir: PathBuf,
        /// The engine it ran on.
        engine: String,
        /// What went wrong.
        message: String,
        /// What to load instead.
        instead: String,
    },
    /// ONNX Runtime itself is not available.
    #[error(transparent)]
    Runtime(#[from] crate::runtime::RuntimeError),
}

/// A bundle whose parity input decodes too far from its stored outputs on its engine.
#[derive(Debug, Error)]
#[error(
    "{}: refused: on {engine} ({machine}) its parity input decodes {} mm and {}° (jaw {}°) \
from its stored fp32 outputs ({relative_pct:.1} % of their RMS), beyond the bundle's tolerance \
of {max_position_mm} mm and {max_rotation_deg}° (jaw {max_jaw_deg}°) (manifest.toml [parity]); \
{instead}",
    dir.display(),
    measured(*position_mm),
    measured(*rotation_deg),
    measured(*jaw_deg)
    )]
pub struct Deviation {
    /// The bundle.
    pub dir: PathBuf,
    /// The engine it ran on.
    pub engine: String,
    /// The processor it ran on.
    pub machine: String,
    /// Largest position difference of a decoded target, mm.
    pub position_mm: f64,
    /// Largest rotation difference of a decoded target, degrees.
    pub rotation_deg: f64,
    /// Largest jaw angle difference of a decoded target, degrees.
    pub jaw_deg: f64,
    /// Largest output difference over the stored outputs' RMS, percent.
    pub relative_pct: f64,
    /// The tolerance, mm.
    pub max_position_mm: f64,
    /// The tolerance, degrees.
    pub max_rotation_deg: f64,
    /// The jaw's tolerance, degrees.
    pub max_jaw_deg: f64,
    /// What to load instead.
    pub instead: String,
}

/// A measured difference: three decimals, or three significant digits below 0.001.
fn measured(v: f64) -> String {
    if v != 0.0 && v.abs() < 1e-3 {
        format!("{v:.2e}")
    } else {
        format!("{v:.3}")
    }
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
