//! `ipet sync`: multi-GoPro timecode alignment and egocentric clap alignment.
//!
//! - [`probe`]: frame rate, frame count, start timecode and audio of a recording (ffprobe).
//! - [`timecode`]: SMPTE timecodes, drop-frame included, to frame numbers and seconds.
//! - [`plan`]: offsets relative to the latest-starting camera, trims to the common overlap,
//!   the glasses offset; builds the `sync.toml` manifest ([`ipet_core::sync`]).
//! - [`audio`]: ffmpeg audio decoding, clap detection, GCC-PHAT with sub-sample peaks and
//!   peak-to-sidelobe ratio.
//! - [`apply`]: frame-accurate trimmed copies (frame-index selection + re-encode).
//! - [`resample`]: trim and resample per-frame npz files by the manifest (60 → 30 fps).

pub mod apply;
pub mod audio;
pub mod error;
pub mod plan;
pub mod probe;
pub mod resample;
pub mod timecode;

pub use error::{Result, SyncError};
pub use plan::{find_recordings, sync_recordings, CameraFile, EgoMethod, SyncOptions, SyncReport};
