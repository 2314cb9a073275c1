//! Skeletal refinement of a triangulated track (paper §4.1: "we minimize an energy function that
//! incorporates body symmetry, temporal smoothness, and temporal bone-length constraints"),
//! with priors that come from the clip itself, so that a landmark the clip shows to be soft is
//! not forced to be rigid.
//!
//! ## The energy
//! The variables are the 3D points `x[f, j]` (metres) of a chunk of frames. With `dt = 1/fps`
//! (s) and `d[f, j] = x[f+1, j] − 2 x[f, j] + x[f−1, j]` (m) the second difference
//! (`a = d / dt²` the acceleration, m/s²), the energy (in px², the unit of the reprojection
//! term) is
//!
//! ```text
//! E = Σ_{f,j,c}   w_reproj · s[f,j,c] · huber(‖π_c(x[f,j]) − o[f,j,c]‖, huber_px)
//!   + Σ_{f,j}     w_smooth[f,j] · ‖d[f,j]‖² / dt³             (≈ ∫ w_smooth ‖a‖² dt)
//!   + Σ_{f,b}     w_b · ρ_b(‖x[f,c_b] − x[f,p_b]‖ − L_b)
//!   + Σ_{f,(l,r)} w_lr · ρ_lr(‖x[f,l] − x[f,p_l]‖ − ‖x[f,r] − x[f,p_r]‖ − D_lr)
//! ```
//!
//! - reprojection: `π_c` is [`Camera::project`](ipet_core::Camera::project) (with
//!   distortion), `o` the 2D observation (pixels) and `s` its detector score. Only the views the
//!   robust stage kept
//!   (`init.used[f, j, c] == 1`) count; where no view is marked used for a point (e.g. it was not
//!   triangulated), all finite observations count. `huber(r, δ) = r²` for `r <= δ`,
//!   `2δr − δ²` beyond; it is minimised by iteratively reweighted least squares (the Huber
//!   weights of a point are those of its current reprojection model, see the solver).
//! - temporal smoothness: in physical units, so it means the same at any frame rate. With
//!   pixel noise of standard deviation `σ` (px per axis at score 1) the reprojection term is
//!   `2σ²` times a negative log-likelihood, and `w_smooth[f,j] = σ² / q[f,j]` makes the
//!   smoothness term the same multiple of the negative log-prior of a white-acceleration motion
//!   with spectral density `q[f,j]` (m²/s³): the energy is then `2σ²` times the negative log
//!   posterior, and its minimum the MAP track.
//! - bone lengths: `b` runs over the skeleton's bones `(child c_b, parent p_b)`; `ρ_b` is a
//!   Huber loss (`ρ(r) = r²` for `|r| <= δ_b`, `2 δ_b |r| − δ_b²` beyond; `δ_b` in m), so the
//!   term is `2σ²` times the negative log of a (Huber-tailed) prior `ℓ ~ N(L_b, σ_b²)` on the
//!   bone's length `ℓ` (m) when `w_b = σ² / σ_b²` (px²/m²).
//! - symmetry: `(l, r)` runs over
//!   [`Skeleton::symmetric_bones`](ipet_core::Skeleton::symmetric_bones): every frame's left
//!   minus right bone length (m) is pulled to `D_lr`, the same kind of prior.
//!
//! ## Priors from the clip
//! By default ([`RefineParams::default`]: `w_smooth`, `w_bone`, `w_sym` NaN) every weight and
//! target above is estimated from the clip (`priors.rs`, reported in [`Refined::priors`]); a
//! finite `w_smooth`, `w_bone` or `w_sym` replaces that term by the fixed prior of earlier
//! versions ([`RefineParams::fixed`]: one weight for every joint, bone or pair, quadratic
//! `ρ`, `L_b` from [`estimate_bone_lengths`], `D_lr = 0`). The estimates are read from *raw*
//! points: every point of `init` with at least two selected views moved by one Gauss–Newton
//! step onto its per-frame least-squares position, with its per-axis variance `σ² h[f,j]`
//! (`h` = trace of `(Σ s JᵀJ)⁻¹` / 3, m²/px², from the 2 x 3 projection Jacobians `J`). A raw
//! point carries only its own frame's detection errors, not the smoother's lag and blur; the
//! estimates below treat those errors as independent from frame to frame. Where a detector's
//! errors persist over frames (as `ipet synth`'s do, over ~12 frames), part of them cancels in
//! the second differences, so `q` comes out somewhat low (more smoothing) at joints whose
//! motion is near the noise; the bone spreads are not affected (they use one frame at a time).
//!
//! 1. **Pixel noise** `σ` (px): the scaled squared residuals `s r² / (1 − 3/(2n))` of the views
//!    of raw points with `n >= 3` views are `σ² χ²₂`; `σ²` is their lower quartile over
//!    `−2 ln(3/4)` ([`NOISE_QUANTILE`]; [`FALLBACK_NOISE_PX`] with fewer than 60 residuals).
//! 2. **Motion** `q[f,j]` (m²/s³): for a white-acceleration motion the lag-`k` second
//!    difference `D_k[f] = x[f+k] − 2 x[f] + x[f−k]` of the raw points has per-axis variance
//!    `(2/3) q (k dt)³ + v[f−k] + 4 v[f] + v[f+k]` (`v = σ² h`, m²). For each joint the lag `k`
//!    is the first of [`MOTION_LAGS`] whose clip-wide signal (median of `‖D_k‖²/3` over the
//!    median of `χ²₃/3`, minus the median noise) reaches the noise: the scale at which the
//!    smoother's decision is made. Then, in a window of ±[`MOTION_WINDOW_S`] around every
//!    frame, `q[f,j] = 3/2 · (mean(‖D_k‖²/3) − mean noise) / (k dt)³`, the squared differences
//!    clipped at [`MOTION_CLIP`] times the window's median (gross errors, swaps), at least
//!    [`MIN_MOTION_Q`]; a frame without 8 differences in its window takes the joint's median,
//!    a joint with fewer than [`MIN_PRIOR_FRAMES`] differences [`FALLBACK_MOTION_Q`]. So a
//!    paw in a gallop gets a weak prior while it swings and the withers a strong one, and
//!    `w_smooth[f,j] = smooth_scale · σ² / q[f,j]`.
//! 3. **Rigidity** of every bone `b` (m): over the frames with both raw ends, the lengths
//!    `ℓ_f` and their noise variances `n_f = v_c + v_p` (m²); `L_b` = median `ℓ_f`, the spread
//!    `s_b` = 1.4826 · MAD of `ℓ_f`, the measurement noise `σ_noise,b² = median n_f`, the
//!    natural spread `σ_nat,b² = max(0, s_b² − σ_noise,b²)` (how much the landmark distance
//!    really varies), and
//!
//!    ```text
//!    w_b = rigidity_scale · σ² / (σ_nat,b² + σ_noise,b²)      (px²/m²)
//!    δ_b = prior_huber · sqrt(σ_nat,b² + σ_noise,b²)          (m)
//!    ```
//!
//!    A rigid bone (a distal limb segment) is held to its clip length as firmly as one frame's
//!    own measurement of it; a soft one (Throat–Withers on a flexing neck) is held only as
//!    firmly as its natural spread says, and beyond `δ_b` linearly, so a posture the clip
//!    rarely shows is not pulled to the median. Bones seen in fewer than [`MIN_PRIOR_FRAMES`]
//!    frames get no term.
//! 4. **Symmetry**: the same for every symmetric pair with `ℓ_f = ℓ_l − ℓ_r`, `n_f` the sum of
//!    the four ends' variances and `D_lr` the median difference.
//!
//! ## Solver
//! Levenberg–Marquardt on the Gauss–Newton normal equations, with variables ordered frame-major
//! (`3J` per frame). The smoothness term couples frames `f−1, f, f+1`, so the normal matrix is
//! symmetric block-banded with two off-diagonal block bands, whose blocks are diagonal, and
//! each frame's diagonal block is sparse (3 x 3 blocks of the joints the bone and symmetry
//! terms couple). Each step is solved to a relative residual of 1e-3 by conjugate gradients
//! preconditioned with the exact per-joint temporal band (`crate::banded`; `O(F · J)` per
//! iteration, a few to ~30 iterations), falling back to a block-banded Cholesky
//! (`O(F · (3J)³)`) if CG does not converge in 60 iterations. The reprojection term of every
//! point enters as its Gauss–Newton model (a 3 x 3 normal matrix and a gradient with the Huber
//! weights, `DataModel` in `data_model.rs`) built once at the point's start value: the
//! projections are linear to a few thousandths of a pixel over the millimetres a point moves,
//! so the energy and normal equations of a trial need no projections. After each accepted
//! step (but the last) the models of the points that moved more than 2 cm (`DATA_REFRESH_M`)
//! are rebuilt where they are now. Iterations also stop once a step lowers the energy by less
//! than 0.1 %. Long clips are
//! cut into chunks of [`RefineParams::chunk`] frames overlapping by [`RefineParams::overlap`]
//! ([`chunk_ranges`]), solved in parallel and stitched: every chunk's solution is weighted by a
//! ramp that rises linearly over its first `overlap + 1` frames and falls over its last
//! `overlap + 1` (not at the clip's ends), and the weighted solutions are averaged.
//!
//! ## Initialisation and missing points
//! Before the solve (with [`RefineParams::polish_init`]), every point of `init` with at least
//! two selected views is polished by a few Gauss–Newton steps on its reprojection term alone;
//! the fixed prior's bone lengths are estimated from the polished track (the raw init's noise
//! biases lengths upward). With `G` =
//! [`MAX_FILL_GAP_S`] · fps frames, points missing in `init` are then initialised
//! (a) inside a gap of at most `G` frames of their joint, by linear interpolation between the
//! gap's ends, or else (b) from a skeleton neighbour (parent first, then children) present or
//! already initialised at that frame, plus the joint's offset from it at the nearest frame, at
//! most `G` frames away, where both exist in `init`. Such points are optimised with the priors
//! and whatever 2D views they have. Points that cannot be initialised (for example frames with
//! no data at all, further than `G` frames from any data) are not variables and stay NaN in the
//! output; so do points of frames that no chunk covers (none: the chunks cover the clip).
//!
//! A view in which a point falls behind the camera drops out of the reprojection term.
//!
//! ## Code layout
//! One file per phase of [`refine`]:
//!
//! | file | phase |
//! |---|---|
//! | `params.rs` | [`RefineParams`], [`RefineInput`], [`Refined`] (with [`ClipPriors`], [`LengthPrior`]), [`validate_input`] |
//! | `views.rs` | which 2D observations of a point count ([`UNMARKED_GATE_PX`]), and the reprojection error of the result |
//! | `init.rs` | initialisation: per-point polish, filling of missing points ([`MAX_FILL_GAP_S`]) |
//! | `priors.rs` | the priors from the clip: raw points, pixel noise, motion, rigidity, the weights |
//! | `setup.rs` | problem set-up: bone lengths ([`estimate_bone_lengths`]), the bone and symmetry terms of the skeleton, the normal matrix' block pattern |
//! | `data_model.rs` | the reprojection term of a point as its Gauss–Newton model (Huber IRLS) |
//! | `problem.rs` | one chunk's problem: its energy, normal equations and model refresh |
//! | `lm.rs` | the Levenberg–Marquardt loop of a chunk (solves through `crate::banded`) |
//! | `chunks.rs` | the chunks of a clip ([`chunk_ranges`]) and their stitching |

mod chunks;
mod data_model;
mod init;
mod lm;
mod params;
mod priors;
mod problem;
mod setup;
#[cfg(test)]
mod tests;
mod views;

pub use chunks::chunk_ranges;
pub use init::MAX_FILL_GAP_S;
pub use params::{validate_input, ClipPriors, LengthPrior, RefineInput, RefineParams, Refined};
pub use priors::{
    FALLBACK_MOTION_Q, FALLBACK_NOISE_PX, MIN_MOTION_Q, MIN_PRIOR_FRAMES, MOTION_CLIP, MOTION_LAGS,
    MOTION_WINDOW_S, NOISE_QUANTILE,
};
pub use setup::estimate_bone_lengths;
pub use views::UNMARKED_GATE_PX;

use crate::track::Track3d;
use chunks::stitch;
use init::start_points;
use nalgebra::Vector3;
use problem::ChunkProblem;
use rayon::prelude::*;
use setup::Ctx;
use std::ops::Range;
use views::Views;

/// The point (f, j) of `track` if all three coordinates are finite.
fn point_of(track: &Track3d, f: usize, j: usize) -> Option<Vector3<f64>> {
    let p = Vector3::new(
        track.points[[f, j, 0]] as f64,
        track.points[[f, j, 1]] as f64,
        track.points[[f, j, 2]] as f64,
    );
    (p.x.is_finite() && p.y.is_finite() && p.z.is_finite()).then_some(p)
}

/// Refine `input.init` by minimising the energy of the module documentation, chunk by chunk in
/// parallel. See the module documentation for the energy, the solver, the stitching of chunks
/// and which missing points get filled.
///
/// Observation arrays whose shape does not match `init` are skipped, and bones or symmetric
/// pairs referring to joints beyond the track are ignored ([`validate_input`] reports both).
///
/// # Panics
/// If `input.fps` is not a finite positive number.
pub fn refine(input: &RefineInput, params: &RefineParams) -> Refined {
    assert!(
        input.fps.is_finite() && input.fps > 0.0,
        "refine: fps must be finite and positive, got {}",
        input.fps
    );
    let init = input.init;
    let (frames, joints) = (init.frames(), init.joints());
    let views = Views::new(input);
    let delta = if params.huber_px.is_finite() && params.huber_px > 0.0 {
        params.huber_px
    } else {
        f64::INFINITY
    };

    // Initialisation (init.rs), the priors from the clip (priors.rs) and the terms of the
    // energy (setup.rs).
    let (start, lengths) = start_points(input, params, &views, delta);
    let (bones, pairs) = setup::terms(input.skeleton, joints);
    let mut raw = priors::needs_raw(params).then(|| priors::raw_points(input, &views, delta));
    let (priors, w_smooth) =
        priors::clip_priors(input, params, raw.as_mut(), &lengths, &bones, &pairs);
    drop(raw);
    let ctx = Ctx::new(input, params, views, delta, &priors, &w_smooth);

    // One Levenberg–Marquardt solve per chunk (problem.rs, lm.rs), in parallel.
    let ranges = chunk_ranges(frames, params.chunk, params.overlap);
    let solved: Vec<(Range<usize>, Vec<f64>, Vec<bool>)> = ranges
        .par_iter()
        .map(|r| {
            let mut x = Vec::with_capacity(r.len() * joints * 3);
            let mut sup = Vec::with_capacity(r.len() * joints);
            for f in r.clone() {
                for j in 0..joints {
                    let ok = start[[f, j, 0]].is_finite();
                    sup.push(ok);
                    for a in 0..3 {
                        x.push(if ok { start[[f, j, a]] } else { 0.0 });
                    }
                }
            }
            let mut problem = ChunkProblem::new(&ctx, r.clone(), sup, &x);
            problem.solve(&mut x);
            (r.clone(), x, problem.sup)
        })
        .collect();

    // Stitching (chunks.rs) and the reprojection error of the result (views.rs).
    let mut track = stitch(init, &solved, params);
    track.mark_sources_after(init);
    ctx.views.reprojection_errors(&mut track);
    let bone_lengths = estimate_bone_lengths(&track, input.skeleton);
    Refined {
        track,
        bone_lengths,
        priors,
    }
}
