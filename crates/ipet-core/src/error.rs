//! Error type shared by every ipet library crate.
//!
//! Every variant that concerns user data carries the file path, so that the CLI can print a
//! single line that names the file, what is wrong and what to do.

use std::path::PathBuf;

/// Errors raised while reading or validating ipet data.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{path}: malformed TOML: {message}")]
    Toml { path: PathBuf, message: String },
    /// A field is missing, has the wrong type or an invalid value.
    #[error("{path}: field `{field}`: {message}")]
    Field {
        path: PathBuf,
        field: String,
        message: String,
    },
    /// An npz archive is unreadable, lacks a key or holds an array of the wrong shape/dtype.
    #[error("{path}: array `{key}`: {message}")]
    Array {
        path: PathBuf,
        key: String,
        message: String,
    },
    /// An input file is wrong in a way the other variants do not name (the message says what
    /// to do).
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// The operation is not supported for this input.
    #[error("{path}: {message}")]
    Unsupported { path: PathBuf, message: String },
    /// Anything else that is wrong with an input, with a hint.
    #[error("{0}")]
    Invalid(String),
}

impl CoreError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
    pub(crate) fn field(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::Field {
            path: path.into(),
            field: field.into(),
            message: message.into(),
        }
    }
    pub(crate) fn array(
        path: impl Into<PathBuf>,
        key: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::Array {
            path: path.into(),
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Result alias for ipet-core.
pub type Result<T, E = CoreError> = std::result::Result<T, E>;

/// Collapse a multi-line message (a parser's, with its source excerpt and caret) into one
/// line: the error contract is one line per failure.
pub fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}
