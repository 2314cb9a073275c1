//! The InterPet-like synthetic capture generator (`ipet synth`).
//!
//! Deterministic from a seed. See `ARCHITECTURE.md` and `docs/FORMATS.md`.

pub mod audio;
pub mod crowd;
pub mod dog;
pub mod generate;
pub mod geom;
pub mod human;
pub mod observe;
pub mod pack;
pub mod plan;
pub mod population;
pub mod rig;
pub mod script;
pub mod video;

/// Errors of the generator.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(transparent)]
    Core(#[from] ipet_core::CoreError),
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Tool(String),
    #[error("{0}")]
    Invalid(String),
}
