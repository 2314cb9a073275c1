//! Errors of `ipet generate`; every message about user data is one line naming the file.

use std::path::PathBuf;

/// Errors raised while loading a bundle, reading inputs or generating.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// ONNX Runtime could not be found or loaded.
    #[error("{0}")]
    Runtime(String),
    /// The bundle (manifest or ONNX files) is unusable.
    #[error("{path}: {message}")]
    Bundle { path: PathBuf, message: String },
    /// An input file (human motion, audio) is unusable.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// A model failed while running.
    #[error("{model}: inference failed: {message}")]
    Inference { model: String, message: String },
    /// Errors from ipet-core readers (npz, TOML).
    #[error(transparent)]
    Core(#[from] ipet_core::error::CoreError),
    /// Anything else, with a hint.
    #[error("{0}")]
    Invalid(String),
}

impl GenError {
    pub(crate) fn bundle(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        GenError::Bundle {
            path: path.into(),
            message: message.into(),
        }
    }
    pub(crate) fn input(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        GenError::Input {
            path: path.into(),
            message: message.into(),
        }
    }
    pub(crate) fn infer(model: &str, e: impl std::fmt::Display) -> Self {
        GenError::Inference {
            model: model.to_string(),
            message: e.to_string(),
        }
    }
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, GenError>;
