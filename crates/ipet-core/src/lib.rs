//! Shared types and file formats of ipet.
//!
//! - [`audio`]: WAV read/write and the Slaney log-mel front end (shared with python-train).
//! - [`skeleton`]: the dog (Table 7), SMPL body and MANO hand skeletons, and user TOML skeletons.
//! - [`camera`]: pinhole + OpenCV distortion, projection, undistortion, Jacobians.
//! - [`calibration`]: anipose `calibration.toml` read/write.
//! - [`npz`]: numpy-compatible arrays on disk with shape checks.
//! - [`session`]: `dataset.toml`, `session.toml` and the session folder layout.
//! - [`fsutil`]: atomic writes.
//! - [`mask_png`]: human masks as one binary PNG per frame (real recordings).
//! - [`sync`]: the `sync.toml` manifest of `ipet sync` (per-camera trims, ego offset).
//!
//! Axis conventions: world z up, metres, seconds; cameras follow OpenCV (x right, y down,
//! z forward).

pub mod audio;
pub mod calibration;
pub mod camera;
pub mod check;
pub mod error;
pub mod fsutil;
pub mod mask_npz;
pub mod mask_png;
pub mod npz;
pub mod rotation;
pub mod session;
pub mod skeleton;
pub mod stats;
pub mod sync;

pub use calibration::Calibration;
pub use camera::Camera;
pub use error::{CoreError, Result};
pub use skeleton::Skeleton;
