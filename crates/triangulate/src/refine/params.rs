//! The interface of [`refine`](super::refine): its parameters ([`RefineParams`]), inputs
//! ([`RefineInput`]) and output ([`Refined`]), and [`validate_input`].

use crate::track::Track3d;
use crate::TriError;
use ipet_core::{Camera, Skeleton};
use ndarray::ArrayView3;

/// Parameters of [`refine`](super::refine). All weights are relative to `w_reproj` (the
/// energy's unit is px², module documentation "The energy"). By default the three priors
/// (smoothness, bone lengths, symmetry) take their weights and targets from the clip itself
/// (module documentation, "Priors from the clip"): with `σ` the clip's pixel noise (px),
///
/// ```text
/// w_smooth[f, j] = smooth_scale   · σ² / q[f, j]                        (px² s³ / m²)
/// w_b            = rigidity_scale · σ² / (σ_nat,b² + σ_noise,b²)       (px² / m²)
/// ```
///
/// with `q` the spectral density (m²/s³) of the joint's acceleration around frame `f`, and
/// `σ_nat,b`, `σ_noise,b` (m) the natural and the measurement spread of bone `b`'s length over
/// the clip. A finite `w_smooth`, `w_bone` or `w_sym` replaces that term's clip weights by one
/// constant for every joint, bone or pair ([`RefineParams::fixed`]: the priors of earlier
/// versions).
#[derive(Debug, Clone, PartialEq)]
pub struct RefineParams {
    /// Weight of the reprojection term (1/px² per unit score). Default: 1.
    pub w_reproj: f64,
    /// Huber threshold of the reprojection residual (px); residuals above it count linearly.
    /// Non-positive or non-finite means plain least squares. Default: 5 px; the pipeline
    /// replaces it by [`crate::pipeline::HUBER_SIGMAS`] times the clip's estimated detector
    /// noise (`PipelineParams::auto_huber`, `ipet triangulate --huber-px auto`).
    pub huber_px: f64,
    /// Weight of the temporal smoothness term `Σ ‖a‖² dt` (px² s³ / m², with `a` the
    /// acceleration in m/s²). Non-finite (the default, NaN): per frame and joint from the clip,
    /// `smooth_scale · σ² / q[f, j]`. A finite value (negative acts as 0) is used for every
    /// frame and joint; 10 was the fixed default of earlier versions (on `ipet synth` dogs it
    /// over-smooths swinging paws: the 95th percentile error rose above the RTS input's).
    pub w_smooth: f64,
    /// Weight of the bone-length term (px²/m² per bone and frame). Non-finite (the default,
    /// NaN): per bone from the clip, `rigidity_scale · σ² / (σ_nat,b² + σ_noise,b²)`, each bone
    /// pulled to its own clip median length with a Huber loss (`prior_huber`). A finite value
    /// (negative acts as 0) gives every bone that weight, a quadratic loss and the symmetric
    /// clip lengths of [`estimate_bone_lengths`](super::estimate_bone_lengths) as targets; 1e5
    /// was the fixed default of earlier versions (a bone 6 mm off its length costs as much as a
    /// 2 px residual in one view).
    pub w_bone: f64,
    /// Weight of the per-frame left − right bone-length difference (px²/m²). Non-finite (the
    /// default, NaN): per symmetric pair from the clip, as `w_bone`, pulled to the clip's median
    /// difference. A finite value (negative acts as 0): that weight for every pair, quadratic,
    /// pulled to 0; 2e4 was the fixed default of earlier versions.
    pub w_sym: f64,
    /// Multiplier (dimensionless) of the clip-estimated smoothness weights. Default: 1 (the
    /// white-acceleration prior with the clip's own `q`, which makes the energy `2σ²` times the
    /// negative log posterior).
    pub smooth_scale: f64,
    /// Multiplier (dimensionless) of the clip-estimated bone and symmetry weights. Default: 1.
    pub rigidity_scale: f64,
    /// Huber threshold of the clip-estimated bone and symmetry terms, in units of each term's
    /// standard deviation `sqrt(σ_nat² + σ_noise²)` (dimensionless). Non-positive or non-finite
    /// means quadratic. Default: 2.
    pub prior_huber: f64,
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
    /// the fixed prior's bone lengths from the polished points). Default true; the pipeline
    /// turns it off when `init` comes from the RTS smoother, whose points are already good
    /// starting values (the polish would only undo the smoothing and cost time). The clip
    /// estimates use their own per-frame least-squares copies of the points either way.
    pub polish_init: bool,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            w_reproj: 1.0,
            huber_px: 5.0,
            w_smooth: f64::NAN,
            w_bone: f64::NAN,
            w_sym: f64::NAN,
            smooth_scale: 1.0,
            rigidity_scale: 1.0,
            prior_huber: 2.0,
            iterations: 3,
            chunk: 120,
            overlap: 20,
            polish_init: true,
        }
    }
}

impl RefineParams {
    /// The fixed priors of earlier versions (before the clip estimates): `w_smooth` 10,
    /// `w_bone` 1e5, `w_sym` 2e4 for every joint, bone and pair.
    pub fn fixed() -> Self {
        Self {
            w_smooth: 10.0,
            w_bone: 1.0e5,
            w_sym: 2.0e4,
            ..Self::default()
        }
    }
}

/// What [`refine`](super::refine) estimated from the clip and used as its priors (module
/// documentation, "Priors from the clip").
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ClipPriors {
    /// The pixel noise `σ` (px per axis, for a detection of score 1) the weights are relative
    /// to; NaN when no point had three views.
    pub noise_px: f64,
    /// Per joint the median over the frames of the spectral density `q_j` (m²/s³) of its
    /// acceleration; NaN with a fixed `w_smooth`.
    pub motion_q: Vec<f64>,
    /// Per joint the lag (frames) of the second differences `q_j` was read at; 0 with a fixed
    /// `w_smooth` or too few frames.
    pub motion_lag: Vec<usize>,
    /// Per joint the median over the frames of the smoothness weight used (px² s³ / m²).
    pub w_smooth: Vec<f64>,
    /// The bone terms used.
    pub bones: Vec<LengthPrior>,
    /// The symmetry terms used (`child` / `parent`: the left bone's, `mirror_child` /
    /// `mirror_parent`: the right bone's).
    pub pairs: Vec<LengthPrior>,
}

/// One bone-length or symmetry term of the energy: `weight · ρ(ℓ − target)`, with `ℓ` the
/// bone's length (or the left minus the right bone's length) in metres and `ρ` the Huber loss
/// with threshold `huber` (m; infinite for a quadratic term).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LengthPrior {
    /// The (left) bone's child joint.
    pub child: usize,
    /// The (left) bone's parent joint.
    pub parent: usize,
    /// The right bone's child joint (symmetry terms; `child` for bone terms).
    pub mirror_child: usize,
    /// The right bone's parent joint (symmetry terms; `parent` for bone terms).
    pub mirror_parent: usize,
    /// Target length or left − right difference (m).
    pub target: f64,
    /// Natural spread `σ_nat` (m) the clip shows beyond its measurement noise; NaN for fixed
    /// weights.
    pub sigma_natural: f64,
    /// Measurement noise `σ_noise` (m) of one frame's length (difference); NaN for fixed weights.
    pub sigma_noise: f64,
    /// Frames the estimate is from (0 for fixed weights).
    pub frames: usize,
    /// Weight (px²/m²).
    pub weight: f64,
    /// Huber threshold (m), infinite for quadratic.
    pub huber: f64,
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
    /// The priors the energy used (estimated from the clip or fixed).
    pub priors: ClipPriors,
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
