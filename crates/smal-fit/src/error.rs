//! Errors of the fitting crate. Every message about user data names the file (or the model)
//! and says what to do.

use std::path::PathBuf;

/// Errors raised while loading body models, fitting or exporting.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// A file error from ipet-core (npz, TOML, atomic writes).
    #[error(transparent)]
    Core(#[from] ipet_core::CoreError),
    /// A body model is inconsistent (shapes, weights, parents, keypoint map).
    #[error("{origin}: {message}")]
    Model { origin: String, message: String },
    /// The keypoints to fit are unusable.
    #[error("{origin}: {message}")]
    Input { origin: String, message: String },
    /// A request that cannot be carried out, with what to do (the message names the file or
    /// flag).
    #[error("{0}")]
    Invalid(String),
    /// A glTF file could not be read or is not a usable skin.
    #[error("{path}: {message}")]
    Gltf { path: PathBuf, message: String },
}

impl FitError {
    pub(crate) fn model(origin: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Model {
            origin: origin.into(),
            message: message.into(),
        }
    }
    pub(crate) fn input(origin: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Input {
            origin: origin.into(),
            message: message.into(),
        }
    }
}

/// Result alias.
pub type Result<T, E = FitError> = std::result::Result<T, E>;
