//! `ipet triangulate`: multi-view 2D keypoints to 3D (paper §4.1-4.2).
//!
//! Stages, each usable on its own:
//! - [`dlt`]: undistortion and confidence-weighted, normalised DLT with Gauss-Newton polish.
//! - [`robust`]: outlier-view rejection (pair hypotheses + inlier refit), fast at 12-24+ views;
//!   its inlier threshold and two-view score minimum come from the clip ([`estimate`]).
//! - [`rts`]: Rauch-Tung-Striebel smoothing per joint with per-frame measurement covariance.
//! - [`refine`]: sparse Levenberg-Marquardt over robust reprojection + temporal smoothness +
//!   bone-length constancy + left/right symmetry.
//! - [`bundle`]: bundle adjustment of a calibration from multi-view correspondences.
//!
//! The readers of other tools' files (DeepLabCut, MMPose, OpenPose, Pose2Sim, EasyMocap) are the
//! `ipet-import` crate.

mod banded;
pub mod bundle;
pub mod dlt;
pub mod estimate;
pub mod pipeline;
pub mod refine;
pub mod robust;
pub mod rts;
pub mod track;
pub mod trc;

pub use track::Track3d;

/// Errors of the triangulation crate.
#[derive(Debug, thiserror::Error)]
pub enum TriError {
    #[error(transparent)]
    Core(#[from] ipet_core::CoreError),
    #[error("{path}: {message}")]
    Input {
        path: std::path::PathBuf,
        message: String,
    },
    #[error("{0}")]
    Invalid(String),
}
