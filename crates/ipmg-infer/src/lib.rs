//! `ipet generate`: dog motion from human motion and audio through ONNX Runtime, or libtorch
//! (TorchScript) with the cargo feature `tch`.
//!
//! Paper §5.4 inference on the ONNX bundle python-train exports: human motion is resampled to
//! the model rate, canonicalised and tokenised per 300-frame window, audio becomes log-mel
//! features, translation and pet tokens are sampled autoregressively with a KV cache (top-k,
//! temperature, seeded ChaCha8, N samples in one batch), decoded and mapped back to world
//! coordinates at the input frame rate. Long inputs run as windows overlapping by half their
//! tokens, the previous window's tokens forced as context.
//!
//! Without ground truth, a session's human comes from its capture ([`capture`]: the body fit
//! and the triangulated hands, finger rotations by [`hand_ik`]).
//!
//! After sampling, [`dog_size`] fits the generated dog to a target dog's bone lengths and
//! [`contact`] measures (and pushes out of) the dog keypoints inside the human's body capsules.
//! Every model file is checked against the manifest's SHA-256 before use ([`verify`]).

pub mod audio;
pub mod backend;
pub mod bvh;
pub mod capture;
pub mod contact;
pub mod dog_size;
pub mod error;
pub mod features;
pub mod hand_ik;
pub mod human;
pub mod manifest;
pub mod ort_backend;
pub mod ort_cache;
pub mod output;
pub mod pipeline;
pub mod runtime;
pub mod sample;
#[cfg(feature = "tch")]
pub mod tch_backend;
pub mod verify;

pub use error::{GenError, Result};
pub use manifest::Manifest;
pub use ort_backend::{OrtBackend, OrtOptions};
pub use pipeline::{generate, GenerateOptions, Generation};
pub use sample::SampleOptions;
#[cfg(feature = "tch")]
pub use tch_backend::{TchBackend, TchOptions};
