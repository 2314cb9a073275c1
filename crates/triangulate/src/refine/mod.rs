//! Skeletal refinement of a triangulated track (paper §4.1: "we minimize an energy function that
//! incorporates body symmetry, temporal smoothness, and temporal bone-length constraints").
//!
//! ## The energy
//! The variables are the 3D points `x[f, j]` (metres) of a chunk of frames. With `dt = 1/fps`
//! and `a[f, j] = (x[f+1, j] - 2 x[f, j] + x[f-1, j]) / dt²` the finite-difference acceleration
//! (m/s²), the energy (in px², the unit of the reprojection term) is
//!
//! ```text
//! E = Σ_{f,j,c}   w_reproj · s[f,j,c] · huber(‖π_c(x[f,j]) − o[f,j,c]‖, huber_px)
//!   + Σ_{f,j}     w_smooth · ‖a[f,j]‖² · dt                       (≈ w_smooth ∫‖a‖² dt)
//!   + Σ_{f,b}     w_bone · (‖x[f,c_b] − x[f,p_b]‖ − L_b)²
//!   + Σ_{f,(l,r)} w_sym  · (‖x[f,l] − x[f,p_l]‖ − ‖x[f,r] − x[f,p_r]‖)²
//! ```
//!
//! - reprojection: `π_c` is [`Camera::project`](ipet_core::Camera::project) (with
//!   distortion), `o` the 2D observation (pixels) and `s` its detector score. Only the views the
//!   robust stage kept
//!   (`init.used[f, j, c] == 1`) count; where no view is marked used for a point (e.g. it was not
//!   triangulated), all finite observations count. `huber(r, δ) = r²` for `r <= δ`,
//!   `2δr − δ²` beyond; it is minimised by iteratively reweighted least squares (the Huber
//!   weights of a point are those of its current reprojection model, see the solver).
//! - temporal smoothness: the acceleration is in physical units (the second difference times
//!   `fps²`) and weighted by `dt`, so the term approximates `w_smooth ∫‖a‖² dt` and means the
//!   same at any frame rate: it is the negative log-likelihood of a white-acceleration motion
//!   model with spectral density `q = σ²/w_smooth` (m²/s³) when the pixel noise has standard
//!   deviation `σ` (px) and `w_reproj = 1`.
//! - bone-length constancy: `b` runs over the skeleton's bones `(child c_b, parent p_b)`, with
//!   `L_b` from [`estimate_bone_lengths`] (which averages left/right bones, so the lengths are
//!   symmetric), fixed during the solve.
//! - symmetry: `(l, r)` runs over
//!   [`Skeleton::symmetric_bones`](ipet_core::Skeleton::symmetric_bones): every frame's left
//!   and right bones are pulled to the same length, on top of both being pulled to the common
//!   `L_b`.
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
//! Before the solve, every point of `init` with at least two selected views is polished by a
//! few Gauss–Newton steps on its reprojection term alone; the bone lengths are estimated from
//! the polished track (the raw init's noise biases lengths upward). With `G` =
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
//! | `params.rs` | [`RefineParams`], [`RefineInput`], [`Refined`], [`validate_input`] |
//! | `views.rs` | which 2D observations of a point count ([`UNMARKED_GATE_PX`]), and the reprojection error of the result |
//! | `init.rs` | initialisation: per-point polish, filling of missing points ([`MAX_FILL_GAP_S`]) |
//! | `setup.rs` | problem set-up: bone lengths ([`estimate_bone_lengths`]), the bone and symmetry terms, the normal matrix' block pattern |
//! | `data_model.rs` | the reprojection term of a point as its Gauss–Newton model (Huber IRLS) |
//! | `problem.rs` | one chunk's problem: its energy, normal equations and model refresh |
//! | `lm.rs` | the Levenberg–Marquardt loop of a chunk (solves through `crate::banded`) |
//! | `chunks.rs` | the chunks of a clip ([`chunk_ranges`]) and their stitching |

mod chunks;
mod data_model;
mod init;
mod lm;
mod params;
mod problem;
mod setup;
#[cfg(test)]
mod tests;
mod views;

pub use chunks::chunk_ranges;
pub use init::MAX_FILL_GAP_S;
pub use params::{validate_input, RefineInput, RefineParams, Refined};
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

    // Initialisation (init.rs) and the terms of the energy (setup.rs).
    let (start, lengths) = start_points(input, params, &views, delta);
    let ctx = Ctx::new(input, params, views, delta, &lengths);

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
    }
}
