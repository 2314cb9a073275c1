//! The interface of [`refine`](super::refine): its parameters ([`RefineParams`]), inputs
//! ([`RefineInput`]) and output ([`Refined`]), and [`validate_input`].

use crate::track::Track3d;
use crate::TriError;
use ipet_core::{Camera, Skeleton};
use ndarray::ArrayView3;

/// Parameters of [`refine`](super::refine). The defaults need no tuning for 60 fps capture with 2D keypoints of
/// about 2 px noise; all weights are relative to `w_reproj` (the energy's unit is px²).
#[derive(Debug, Clone, PartialEq)]
pub struct RefineParams {
    /// Weight of the reprojection term (1/px² per unit score). Default: 1.
    pub w_reproj: f64,
    /// Huber threshold of the reprojection residual (px); residuals above it count linearly.
    /// Non-positive or non-finite means plain least squares. Default: 5 px (2.5 σ of 2 px
    /// keypoint noise).
    pub huber_px: f64,
    /// Weight of the temporal smoothness term `Σ ‖a‖² dt` (px² s³ / m², with `a` the
    /// acceleration in m/s²). Default: 10, the white-acceleration prior `σ²/q` with σ = 2 px
    /// keypoint noise and `q` = 0.4 m²/s³ *per view*: with ~10 views per point the data term
    /// is ~10x stronger, so the effective prior is `q` ≈ 4 m²/s³. Chosen on synthetic sessions
    /// (`ipet synth`, 60 fps, all categories): 0.2 (the single-view white-noise value) left
    /// MPJPE at the robust stage's level, 5-20 gave the lowest error (mean 4.5-5.6 mm against
    /// 5.7-5.9 mm after RTS alone), 100 over-smoothed gallops.
    pub w_smooth: f64,
    /// Weight of the bone-length term (px²/m² per bone and frame). Default: 1e5, i.e. a bone
    /// 6 mm off its clip length costs as much as a 2 px residual in one view (2e5 and 4e4 gave
    /// MPJPE within 0.2 mm of it on the synthetic sessions).
    pub w_bone: f64,
    /// Weight of the per-frame left/right bone-length difference (px²/m²). Default: 2e4, i.e. a
    /// 1.4 cm left/right difference costs as much as a 2 px residual in one view.
    pub w_sym: f64,
    /// Levenberg–Marquardt iterations per chunk (each: one preconditioned conjugate-gradient
    /// solve, more if a step is rejected; at most `2 · iterations + 2` solves).
    /// Default: 3 (starting from the polished init, the first iteration does nearly all of the
    /// work: on the synthetic dog MPJPE is within 0.05 mm of its converged value after it).
    pub iterations: usize,
    /// Frames per chunk. Default: 120 (2 s at 60 fps); 0 means the whole clip in one chunk.
    pub chunk: usize,
    /// Frames shared by consecutive chunks, blended linearly. Default: 20. Clamped to
    /// `chunk / 2`.
    pub overlap: usize,
    /// Polish every point of `init` on its reprojection error before the solve (and estimate
    /// the bone lengths from the polished points). Default true; the pipeline turns it off
    /// when `init` comes from the RTS smoother, whose points are already good starting values
    /// (the polish would only undo the smoothing and cost time).
    pub polish_init: bool,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            w_reproj: 1.0,
            huber_px: 5.0,
            w_smooth: 10.0,
            w_bone: 1.0e5,
            w_sym: 2.0e4,
            iterations: 3,
            chunk: 120,
            overlap: 20,
            polish_init: true,
        }
    }
}

/// Inputs of [`refine`](super::refine).
#[derive(Debug, Clone, Copy)]
pub struct RefineInput<'a> {
    /// The calibrated cameras.
    pub cameras: &'a [Camera],
    /// Per camera an (F, J, ≥3) array of `x, y, score` (pixels, detector score), NaN where
    /// missing; observations with a non-finite or non-positive score are ignored. Arrays whose
    /// shape does not match `init` are ignored (see [`validate_input`]).
    pub observations: &'a [ArrayView3<'a, f32>],
    /// The skeleton of the J joints.
    pub skeleton: &'a Skeleton,
    /// The triangulated (and possibly smoothed) track to refine; its `used` marks the inlier
    /// views per point.
    pub init: &'a Track3d,
    /// Frame rate (frames per second).
    pub fps: f64,
}

/// Output of [`refine`](super::refine).
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    /// Refined points (NaN where not initialisable, see the module documentation); `error` is
    /// the mean reprojection error (px) after refinement over the views the reprojection term
    /// used (the `used` views, or all finite observations for a point with none marked used;
    /// NaN for points without any view); `n_views`, `score`, `used` and `variance` are copied
    /// from `init` (so filled points keep `n_views` 0).
    pub track: Track3d,
    /// Per joint the length (m) of the bone joint → parent estimated from the refined track by
    /// [`estimate_bone_lengths`](super::estimate_bone_lengths): 0 for roots, NaN where never observed.
    pub bone_lengths: Vec<f32>,
}

/// Check that `input` is consistent: one observation array per camera, each of shape
/// (F, J, ≥3) like `init`, a skeleton of J joints, a finite positive `fps`. [`refine`](super::refine) skips
/// inconsistent observation arrays and bones instead of failing; call this first to report them.
pub fn validate_input(input: &RefineInput) -> Result<(), TriError> {
    let (f, j) = (input.init.frames(), input.init.joints());
    if input.observations.len() != input.cameras.len() {
        return Err(TriError::Invalid(format!(
            "{} observation arrays for {} cameras",
            input.observations.len(),
            input.cameras.len()
        )));
    }
    for (c, o) in input.observations.iter().enumerate() {
        let s = o.shape();
        if s[0] != f || s[1] != j || s[2] < 3 {
            return Err(TriError::Invalid(format!(
                "observations of camera {c} ({}) have shape {s:?}, expected [{f}, {j}, 3]",
                input.cameras[c].name
            )));
        }
    }
    if input.skeleton.len() != j {
        return Err(TriError::Invalid(format!(
            "skeleton `{}` has {} joints, the track {j}",
            input.skeleton.name,
            input.skeleton.len()
        )));
    }
    if !(input.fps.is_finite() && input.fps > 0.0) {
        return Err(TriError::Invalid(format!(
            "fps must be positive, got {}",
            input.fps
        )));
    }
    Ok(())
}
