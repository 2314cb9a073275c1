//! Errors of `capture-sync`: one line each, naming the file, what is wrong and what to do.

use std::path::PathBuf;

/// The install hint printed when ffmpeg or ffprobe cannot be run.
pub const INSTALL_HINT: &str =
    "install it with `sudo apt-get install ffmpeg` (Debian/Ubuntu) or `brew install ffmpeg`";

/// Errors raised while probing, aligning, trimming or resampling.
#[derive(Debug, thiserror::Error)]
pub enum SyncError {
    /// `ffprobe` / `ffmpeg` is not installed or does not run.
    #[error("{tool} not found or not runnable; {INSTALL_HINT}")]
    ToolMissing { tool: &'static str },
    /// The external tool failed on a file (unreadable, truncated, not a media file...).
    #[error("{path}: {tool} failed: {message}")]
    Tool {
        path: PathBuf,
        tool: &'static str,
        message: String,
    },
    /// A file lacks what sync needs (timecode, frame rate, audio...) or is inconsistent.
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    /// The alignment is ambiguous or impossible.
    #[error("{message}")]
    Align { message: String },
    /// A file-system error (printed on one line: the cause is part of the message).
    #[error("{path}: {err}; check the path and permissions")]
    Io { path: PathBuf, err: std::io::Error },
    /// An error from ipet-core (manifest, npz).
    #[error(transparent)]
    Core(#[from] ipet_core::CoreError),
}

impl SyncError {
    pub(crate) fn input(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Input {
            path: path.into(),
            message: message.into(),
        }
    }
}

/// Result alias.
pub type Result<T, E = SyncError> = std::result::Result<T, E>;
