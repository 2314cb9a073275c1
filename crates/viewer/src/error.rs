//! Errors of the viewer crate: one line each, naming the file and what to do.

use std::path::PathBuf;

/// Errors raised while loading layers or rendering.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// A shared-format error from `ipet-core` (already names the file).
    #[error(transparent)]
    Core(#[from] ipet_core::CoreError),
    /// An input path does not exist.
    #[error(
        "{0}: no such file or folder; pass a session folder, a dataset folder, an .npz or a .glb"
    )]
    Missing(PathBuf),
    /// An input exists but is not something the viewer can show.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// No GPU adapter (not even a software one) could be created.
    #[error("no GPU adapter found (tried Vulkan and GL/EGL): {0}; install Mesa's software drivers: apt-get install mesa-vulkan-drivers libvulkan1 libegl1 libegl-mesa0 libgl1-mesa-dri (or run `make setup-system`)")]
    NoAdapter(String),
    /// The GPU device failed (out of memory, lost device, shader error).
    #[error("GPU error: {0}")]
    Gpu(String),
    /// Bad command-line style option value.
    #[error("{0}")]
    Usage(String),
    /// Writing an output failed.
    #[error("{path}: {message}")]
    Output { path: PathBuf, message: String },
}

impl ViewerError {
    pub(crate) fn input(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Input {
            path: path.into(),
            message: message.into(),
        }
    }
}

/// Result alias for the viewer crate.
pub type Result<T, E = ViewerError> = std::result::Result<T, E>;
