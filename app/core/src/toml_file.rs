//! The one load/parse/validate shape of the project's TOML files (console and simulator
//! configuration, task files, bundle manifests): read the file, parse it (unknown fields are
//! each type's `deny_unknown_fields`), then check ranges, every error naming the file.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// Reading or parsing a TOML file failed; each file type turns this into its own error.
#[derive(Debug, thiserror::Error)]
pub enum TomlFileError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The text is not valid TOML, or a field is missing, unknown or of the wrong type.
    #[error("{}: {message}", file.display())]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message, trailing white space trimmed.
        message: String,
    },
}

/// A type read from a TOML file: deserialized, then validated.
pub trait TomlFile: DeserializeOwned {
    /// The type's own error, which a read or parse failure converts into.
    type Error: From<TomlFileError>;

    /// Range checks after parsing; `path` names the file in errors.
    fn validate(&self, path: &Path) -> Result<(), Self::Error>;
}

/// Reads, parses and validates `path`.
pub fn load<T: TomlFile>(path: &Path) -> Result<T, T::Error> {
    let text = std::fs::read_to_string(path).map_err(|source| TomlFileError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    parse(path, &text)
}

/// Parses and validates `text`; `path` only names it in errors.
pub fn parse<T: TomlFile>(path: &Path, text: &str) -> Result<T, T::Error> {
    let value: T = toml::from_str(text).map_err(|e| TomlFileError::Parse {
        file: path.to_path_buf(),
        message: e.to_string().trim_end().to_owned(),
    })?;
    value.validate(path)?;
    Ok(value)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]

    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Limits {
        speed_m_per_s: f64,
    }

    #[derive(Debug, thiserror::Error)]
    enum LimitsError {
        #[error(transparent)]
        File(#[from] TomlFileError),
        #[error("{}: {field}: {reason}", file.display())]
        Invalid {
            file: PathBuf,
            field: String,
            reason: String,
        },
    }

    impl TomlFile for Limits {
        type Error = LimitsError;

        fn validate(&self, path: &Path) -> Result<(), LimitsError> {
            if self.speed_m_per_s > 0.0 {
                Ok(())
            } else {
                Err(LimitsError::Invalid {
                    file: path.to_path_buf(),
                    field: "speed_m_per_s".into(),
                    reason: format!("must be positive, got {}", self.speed_m_per_s),
                })
            }
        }
    }

    #[test]
    fn a_valid_file_loads() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("limits.toml");
        std::fs::write(&path, "speed_m_per_s = 0.05\n").unwrap();
        let limits: Limits = load(&path).unwrap();
        assert!((limits.speed_m_per_s - 0.05).abs() < 1e-12);
    }

    #[test]
    fn a_missing_file_is_an_io_error_naming_it() {
        let path = Path::new("/nonexistent/limits.toml");
        let err = load::<Limits>(path).unwrap_err();
        assert!(
            matches!(&err, LimitsError::File(TomlFileError::Io { file, .. }) if file == path),
            "{err}"
        );
        assert!(
            err.to_string().contains("/nonexistent/limits.toml"),
            "{err}"
        );
    }

    #[test]
    fn an_unknown_field_is_a_parse_error_naming_the_file_and_field() {
        let err = parse::<Limits>(Path::new("l.toml"), "speed = 1.0\n").unwrap_err();
        let LimitsError::File(TomlFileError::Parse { file, message }) = &err else {
            panic!("expected a parse error, got {err}");
        };
        assert_eq!(file, Path::new("l.toml"));
        assert!(message.contains("speed"), "{message}");
        assert_eq!(
            message.trim_end(),
            message,
            "trailing white space is trimmed"
        );
    }

    #[test]
    fn validation_runs_after_parsing_and_names_the_field() {
        let err = parse::<Limits>(Path::new("l.toml"), "speed_m_per_s = -1.0\n").unwrap_err();
        assert!(
            matches!(&err, LimitsError::Invalid { field, .. } if field == "speed_m_per_s"),
            "{err}"
        );
        assert!(err.to_string().starts_with("l.toml: "), "{err}");
    }
}
