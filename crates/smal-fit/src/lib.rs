//! `ipet fit`: linear-blend-skinning body models and model fitting to 3D keypoints.
//!
//! - [`model::LbsModel`]: one LBS model type (template, faces, sparse regressor, weights,
//!   parents, shape and pose blend shapes, keypoint map) with forward skinning and analytic
//!   Jacobians with respect to pose, translation and shape.
//! - Sources: [`npzmodel`] (SMAL/SMPL key schema), [`gltf`] (glTF skins, shape = per-bone
//!   scale), [`builtin`] (procedural dog, the default, and a procedural SMPL-tree human).
//! - [`fit::fit_keypoints`]: shape from a canonical frame, then per-frame Levenberg-Marquardt
//!   with a robust confidence-weighted keypoint loss, pose prior, temporal term, optional 2D
//!   reprojection term; chunks of frames in parallel (rayon).
//! - Export: [`gltf::write_glb`] (skinned mesh + animation), [`bvh::write_bvh`], and the
//!   parameter npz written by `ipet fit`.
//! - [`pipeline`]: the session driver behind `ipet fit` (inputs from the session layout,
//!   outputs and the report against ground truth).

// Index loops over joints/vertices/axes read clearer than iterator chains in this numeric code.
#![allow(clippy::needless_range_loop)]

pub mod builtin;
pub mod bvh;
pub mod error;
pub mod fit;
pub mod gltf;
pub mod keymap;
pub mod model;
pub mod npzmodel;
pub mod output;
pub mod pipeline;
pub mod rot;

pub use error::{FitError, Result};
pub use fit::{fit_keypoints, FitOptions, FitResult};
pub use model::{KeypointSource, LbsModel};
