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
//! - reprojection: `π_c` is [`Camera::project`] (with distortion), `o` the 2D observation
//!   (pixels) and `s` its detector score. Only the views the robust stage kept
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
//! - symmetry: `(l, r)` runs over [`Skeleton::symmetric_bones`]: every frame's left and right
//!   bones are pulled to the same length, on top of both being pulled to the common `L_b`.
//!
//! ## Solver
//! Levenberg–Marquardt on the Gauss–Newton normal equations, with variables ordered frame-major
//! (`3J` per frame). The smoothness term couples frames `f−1, f, f+1`, so the normal matrix is
//! symmetric block-banded with two off-diagonal block bands, whose blocks are diagonal, and
//! each frame's diagonal block is sparse (3 x 3 blocks of the joints the bone and symmetry
//! terms couple). Each step is solved to a relative residual of 1e-3 by conjugate gradients
//! preconditioned with the exact per-joint temporal band ([`crate::band_pcg`]; `O(F · J)` per
//! iteration, a few to ~30 iterations), falling back to a block-banded Cholesky
//! (`O(F · (3J)³)`) if CG does not converge in 60 iterations. The reprojection term of every
//! point enters as its Gauss–Newton model (a 3 x 3 normal matrix and a gradient with the Huber
//! weights, [`DataModel`]) built once at the point's start value: the projections are linear to
//! a few thousandths of a pixel over the millimetres a point moves, so the energy and normal
//! equations of a trial need no projections. After each accepted step (but the last) the
//! models of the points that moved more than [`DATA_REFRESH_M`] are rebuilt where they are now.
//! Iterations also stop once a step lowers the energy by less than 0.1 %. Long clips are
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

use crate::band_pcg::{pcg, BandSystem, BlockPattern, JointBandPreconditioner};
use crate::track::Track3d;
use crate::TriError;
use ipet_core::{Camera, Skeleton};
use nalgebra::{Matrix3, Vector2, Vector3};
use ndarray::linalg::{general_mat_mul, general_mat_vec_mul};
use ndarray::{s, Array1, Array2, Array3, ArrayView1, ArrayView2, ArrayView3, ArrayViewMut2, Axis};
use rayon::prelude::*;
use std::ops::Range;

/// How far (seconds) from a frame where a joint exists (or, for a skeleton neighbour, where both
/// exist) a missing point is initialised and refined; further points stay NaN.
pub const MAX_FILL_GAP_S: f64 = 0.5;

/// Gauss–Newton iterations of the per-point reprojection polish before the joint solve.
const POLISH_ITERATIONS: usize = 3;

/// A polished point that moved further than this (m) from `init` is discarded (divergence).
const POLISH_MAX_MOVE: f64 = 0.5;

/// Initial Levenberg–Marquardt damping (relative to the normal matrix' diagonal).
const LM_LAMBDA0: f64 = 1e-4;

/// Smallest Levenberg–Marquardt damping.
const LM_LAMBDA_MIN: f64 = 1e-7;

/// Relative residual to which each Levenberg–Marquardt step is solved by preconditioned
/// conjugate gradients ([`crate::band_pcg`]).
const PCG_TOLERANCE: f64 = 1e-3;

/// Conjugate-gradient iterations after which a step falls back to the exact banded Cholesky.
const PCG_MAX_ITERATIONS: usize = 60;

/// After every accepted Levenberg–Marquardt step but the last, the reprojection model
/// ([`DataModel`]) of each point that moved at least this far (m) from where its model was built
/// is rebuilt there. Such points (filled across gaps, or smoothed through fast motion) start
/// centimetres away, where the Huber weights and Jacobians of the start are wrong; rebuilding
/// them keeps MPJPE within 0.03 mm of re-linearising every point at every step (synthetic dog
/// session, 12 cameras), while about 1 % of the points are rebuilt.
const DATA_REFRESH_M: f64 = 0.02;

/// A point with a view whose residual at its model's start was above this fraction of the
/// Huber threshold has Huber weights that change as it moves; its model is rebuilt after a
/// move of [`DATA_REFRESH_HUBER_M`] already.
const HUBER_REFRESH_FRACTION: f64 = 0.5;

/// See [`HUBER_REFRESH_FRACTION`].
const DATA_REFRESH_HUBER_M: f64 = 0.002;

/// Iterations stop when the relative decrease of the energy falls below this.
const LM_REL_TOL: f64 = 1e-3;

/// Parameters of [`refine`]. The defaults need no tuning for 60 fps capture with 2D keypoints of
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

/// Inputs of [`refine`].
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

/// Output of [`refine`].
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    /// Refined points (NaN where not initialisable, see the module documentation); `error` is
    /// the mean reprojection error (px) after refinement over the views the reprojection term
    /// used (the `used` views, or all finite observations for a point with none marked used;
    /// NaN for points without any view); `n_views`, `score`, `used` and `variance` are copied
    /// from `init` (so filled points keep `n_views` 0).
    pub track: Track3d,
    /// Per joint the length (m) of the bone joint → parent estimated from the refined track by
    /// [`estimate_bone_lengths`]: 0 for roots, NaN where never observed.
    pub bone_lengths: Vec<f32>,
}

/// Check that `input` is consistent: one observation array per camera, each of shape
/// (F, J, ≥3) like `init`, a skeleton of J joints, a finite positive `fps`. [`refine`] skips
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

/// The point (f, j) of `track` if all three coordinates are finite.
fn point_of(track: &Track3d, f: usize, j: usize) -> Option<Vector3<f64>> {
    let p = Vector3::new(
        track.points[[f, j, 0]] as f64,
        track.points[[f, j, 1]] as f64,
        track.points[[f, j, 2]] as f64,
    );
    (p.x.is_finite() && p.y.is_finite() && p.z.is_finite()).then_some(p)
}

/// Median of a non-empty slice (mean of the two middle values for even lengths).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Robust per-clip bone lengths (m), per joint the bone joint → parent: the median over the
/// frames where both ends exist; then the two bones of every pair of
/// [`Skeleton::symmetric_bones`] both get the average of their medians weighted by their frame
/// counts (so a bone never seen takes its mirror's length). Roots get 0; bones never observed
/// (and whose mirror is never observed either), and joints beyond the skeleton, NaN.
pub fn estimate_bone_lengths(track: &Track3d, skeleton: &Skeleton) -> Vec<f32> {
    let joints = track.joints();
    let mut length = vec![f64::NAN; joints];
    let mut count = vec![0usize; joints];
    for (l, parent) in length.iter_mut().zip(&skeleton.parents) {
        if parent.is_none() {
            *l = 0.0;
        }
    }
    let mut buf = Vec::with_capacity(track.frames());
    for (c, p) in skeleton.bones() {
        if c >= joints || p >= joints {
            continue;
        }
        buf.clear();
        for f in 0..track.frames() {
            if let (Some(a), Some(b)) = (point_of(track, f, c), point_of(track, f, p)) {
                buf.push((a - b).norm());
            }
        }
        if !buf.is_empty() {
            length[c] = median(&mut buf);
            count[c] = buf.len();
        }
    }
    for (l, r) in skeleton.symmetric_bones() {
        if l >= joints || r >= joints {
            continue;
        }
        let n = count[l] + count[r];
        if n == 0 {
            continue;
        }
        let mut sum = 0.0;
        if count[l] > 0 {
            sum += count[l] as f64 * length[l];
        }
        if count[r] > 0 {
            sum += count[r] as f64 * length[r];
        }
        let avg = sum / n as f64;
        length[l] = avg;
        length[r] = avg;
    }
    length.iter().map(|&v| v as f32).collect()
}

/// The chunks (frame ranges) [`refine`] solves for a clip of `frames` frames: `chunk` frames
/// each (the whole clip when `chunk` is 0 or at least `frames`), consecutive chunks overlapping
/// by at least `overlap` frames (clamped to `chunk / 2`), the last one ending at the clip's end.
pub fn chunk_ranges(frames: usize, chunk: usize, overlap: usize) -> Vec<Range<usize>> {
    if frames == 0 {
        return Vec::new();
    }
    if chunk == 0 || chunk >= frames {
        return std::iter::once(0..frames).collect();
    }
    let overlap = overlap.min(chunk / 2);
    let step = (chunk - overlap).max(1);
    let mut out = Vec::new();
    let mut s = 0;
    while s + chunk < frames {
        out.push(s..s + chunk);
        s += step;
    }
    out.push(frames - chunk..frames);
    out
}

/// One selected 2D observation.
#[derive(Debug, Clone, Copy)]
struct Sel {
    cam: usize,
    uv: Vector2<f64>,
    score: f64,
}

/// The usable observation arrays and the inlier marks.
struct Views<'a> {
    /// (camera index, observations) for the arrays whose shape matches the track.
    list: Vec<(usize, ArrayView3<'a, f32>)>,
    used: &'a Array3<u8>,
    /// The init carries inlier marks (it came from the robust stage): a point with no view
    /// marked was rejected there (or filled by the smoother), so its observations are not
    /// trusted and only the priors place it.
    marked: bool,
    cams: &'a [Camera],
}

/// Gate (px) for the observations of a point the robust stage did not mark: only views within
/// this distance of the point's starting estimate (interpolated or smoothed) are used.
pub const UNMARKED_GATE_PX: f64 = 15.0;

impl<'a> Views<'a> {
    fn new(input: &RefineInput<'a>) -> Self {
        let (f, j) = (input.init.frames(), input.init.joints());
        let list = input
            .observations
            .iter()
            .enumerate()
            .take(input.cameras.len())
            .filter(|(_, o)| {
                let s = o.shape();
                s[0] == f && s[1] == j && s[2] >= 3
            })
            .map(|(c, o)| (c, o.view()))
            .collect();
        Self {
            list,
            used: &input.init.used,
            marked: input.init.used.iter().any(|&u| u == 1),
            cams: input.cameras,
        }
    }

    /// The views of point (f, j): the finite observations with a positive score marked used in
    /// `init`; when `init` carries no marks at all (a track from elsewhere), all finite ones;
    /// for a point without marks in a marked track (rejected by the robust stage, or filled
    /// by the smoother), the views within [`UNMARKED_GATE_PX`] of its estimate `x` (none
    /// without an estimate).
    fn select(&self, f: usize, j: usize, x: Option<&Vector3<f64>>, out: &mut Vec<Sel>) {
        out.clear();
        let ncu = self.used.shape()[2];
        let mut any_used = false;
        for (cam, o) in &self.list {
            let cam = *cam;
            let (u, v, s) = (o[[f, j, 0]], o[[f, j, 1]], o[[f, j, 2]]);
            if !(u.is_finite() && v.is_finite() && s.is_finite() && s > 0.0) {
                continue;
            }
            if cam < ncu && self.used[[f, j, cam]] == 1 {
                any_used = true;
            }
            out.push(Sel {
                cam,
                uv: Vector2::new(u as f64, v as f64),
                score: s as f64,
            });
        }
        if any_used {
            out.retain(|s| s.cam < ncu && self.used[[f, j, s.cam]] == 1);
        } else if self.marked {
            match x {
                Some(x) => out.retain(|s| {
                    self.cams
                        .get(s.cam)
                        .and_then(|c| c.project(x))
                        .map(|p| (p - s.uv).norm() < UNMARKED_GATE_PX)
                        .unwrap_or(false)
                }),
                None => out.clear(),
            }
        }
    }
}

/// Huber cost `r²` (r <= delta) or `2 delta r − delta²`, and the IRLS weight.
fn huber(r: f64, delta: f64) -> (f64, f64) {
    if r <= delta {
        (r * r, 1.0)
    } else {
        (2.0 * delta * r - delta * delta, delta / r)
    }
}

/// A few IRLS Gauss–Newton steps on one point's reprojection term.
fn polish_point(
    cams: &[Camera],
    sel: &[Sel],
    x0: Vector3<f64>,
    delta: f64,
) -> Option<Vector3<f64>> {
    if sel.len() < 2 {
        return None;
    }
    let mut x = x0;
    for _ in 0..POLISH_ITERATIONS {
        let mut h = Matrix3::<f64>::zeros();
        let mut g = Vector3::<f64>::zeros();
        for s in sel {
            if let Some((p, jac)) = cams[s.cam].project_with_jacobian(&x) {
                let r = p - s.uv;
                let w = s.score * huber(r.norm(), delta).1;
                h += jac.transpose() * jac * w;
                g += jac.transpose() * r * w;
            }
        }
        let step = h.cholesky()?.solve(&g);
        x -= step;
        if !(x.x.is_finite() && x.y.is_finite() && x.z.is_finite()) {
            return None;
        }
    }
    ((x - x0).norm() <= POLISH_MAX_MOVE).then_some(x)
}

/// Fill missing points (NaN) of `pts` (F, J, 3, metres) in place following the module's rules
/// (a) and (b), with gaps and offset searches of at most `max_gap` frames.
fn fill_missing(pts: &mut Array3<f64>, skeleton: &Skeleton, max_gap: usize) {
    let (frames, joints) = (pts.shape()[0], pts.shape()[1]);
    let orig: Vec<bool> = (0..frames * joints)
        .map(|i| pts[[i / joints, i % joints, 0]].is_finite())
        .collect();
    let has = |f: usize, j: usize| orig[f * joints + j];
    // (a) Linear interpolation across short inner gaps.
    for j in 0..joints {
        let mut last: Option<usize> = None;
        for f in 0..frames {
            if !has(f, j) {
                continue;
            }
            if let Some(p) = last {
                let gap = f - p - 1;
                if gap > 0 && gap <= max_gap {
                    for g in p + 1..f {
                        let t = (g - p) as f64 / (f - p) as f64;
                        for a in 0..3 {
                            pts[[g, j, a]] = (1.0 - t) * pts[[p, j, a]] + t * pts[[f, j, a]];
                        }
                    }
                }
            }
            last = Some(f);
        }
    }
    // (b) Offsets from skeleton neighbours, repeated while points get filled.
    let sk_joints = skeleton.len().min(joints);
    let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); joints];
    for (j, parent) in skeleton.parents.iter().enumerate().take(sk_joints) {
        if let Some(p) = *parent {
            if p < joints {
                neighbours[j].push(p);
            }
        }
    }
    for (c, p) in skeleton.bones() {
        if c < joints && p < joints {
            neighbours[p].push(c);
        }
    }
    let order = skeleton.topological_order();
    for _ in 0..joints.max(1) {
        let mut changed = false;
        for &j in order.iter().filter(|&&j| j < joints) {
            for f in 0..frames {
                if pts[[f, j, 0]].is_finite() {
                    continue;
                }
                'nb: for &nb in &neighbours[j] {
                    if !pts[[f, nb, 0]].is_finite() {
                        continue;
                    }
                    for d in 0..=max_gap {
                        for g in [f.checked_sub(d), f.checked_add(d)].into_iter().flatten() {
                            if g < frames && has(g, j) && has(g, nb) {
                                for a in 0..3 {
                                    pts[[f, j, a]] =
                                        pts[[f, nb, a]] + pts[[g, j, a]] - pts[[g, nb, a]];
                                }
                                changed = true;
                                break 'nb;
                            }
                        }
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
}

/// Shared, read-only context of the chunk solves.
struct Ctx<'a> {
    cams: &'a [Camera],
    views: Views<'a>,
    joints: usize,
    /// (child, parent, length m) for bones with a finite positive length.
    bones: Vec<(usize, usize, f64)>,
    /// (left child, left parent, right child, right parent) of symmetric bones.
    sym: Vec<(usize, usize, usize, usize)>,
    params: RefineParams,
    /// Huber threshold (px), infinite for least squares.
    delta: f64,
    /// Smoothness weight per squared second difference: `w_smooth · fps³` (px²/m²).
    s2: f64,
    /// The 3 x 3 blocks of a frame's normal matrix the bone and symmetry terms fill.
    pattern: BlockPattern,
}

/// The reprojection term of one point as the quadratic model it has at the point's start value
/// `x0`: `E(x0 + δ) ≈ e0 + 2 gᵀδ + δᵀ H δ`, with `H = Σ w ρ' JᵀJ`, `g = Σ w ρ' Jᵀr` over its
/// views (`J` the 2 x 3 Jacobian of the projection, `r` the residual, `ρ'` the Huber IRLS
/// weight, all at `x0`). The projections are nearly linear over the millimetres refine moves a
/// point (the second-order term is ~`f δ² / z²`, about 3e-3 px for 5 mm at 3 m), so the model
/// is the Gauss–Newton model of every Levenberg–Marquardt iteration with the IRLS weights of the
/// start value; building it once saves a pass over all projections per iteration.
#[derive(Debug, Clone, Copy)]
struct DataModel {
    x0: Vector3<f64>,
    h: Matrix3<f64>,
    g: Vector3<f64>,
    e0: f64,
    /// Largest residual (px) over the views at `x0`.
    max_r: f64,
}

impl DataModel {
    const NONE: Self = Self {
        x0: Vector3::new(0.0, 0.0, 0.0),
        h: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        g: Vector3::new(0.0, 0.0, 0.0),
        e0: 0.0,
        max_r: 0.0,
    };

    /// The model of the views `sel` of a point at `x0`.
    fn new(cams: &[Camera], sel: &[Sel], x0: Vector3<f64>, w_reproj: f64, delta: f64) -> Self {
        let mut m = Self { x0, ..Self::NONE };
        for s in sel {
            if let Some((px, jac)) = cams[s.cam].project_with_jacobian(&x0) {
                let r = px - s.uv;
                let rn = r.norm();
                m.max_r = m.max_r.max(rn);
                let (cost, irls) = huber(rn, delta);
                let w0 = w_reproj * s.score;
                m.e0 += w0 * cost;
                let w = w0 * irls;
                let jt = jac.transpose();
                m.h += jt * jac * w;
                m.g += jt * r * w;
            }
        }
        m
    }

    /// The model's energy at `x`, and its gradient (half of it: `g + H δ`).
    fn eval(&self, x: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let d = x - self.x0;
        let hd = self.h * d;
        (self.e0 + 2.0 * self.g.dot(&d) + d.dot(&hd), self.g + hd)
    }
}

/// The problem of one chunk of frames.
struct ChunkProblem<'c, 'a> {
    ctx: &'c Ctx<'a>,
    frames: usize,
    /// Per local point `t·J + j`: a variable.
    sup: Vec<bool>,
    /// Per local point, its reprojection term.
    data: Vec<DataModel>,
    obs: Vec<Sel>,
    /// Per local point, its observations `obs[start[i]..start[i + 1]]`.
    start: Vec<usize>,
}

impl<'c, 'a> ChunkProblem<'c, 'a> {
    fn new(ctx: &'c Ctx<'a>, range: Range<usize>, sup: Vec<bool>, x0: &[f64]) -> Self {
        let j_n = ctx.joints;
        let frames = range.len();
        let mut data = Vec::with_capacity(frames * j_n);
        let mut sel = Vec::new();
        let mut obs = Vec::new();
        let mut start = Vec::with_capacity(frames * j_n + 1);
        for (t, f) in range.enumerate() {
            for j in 0..j_n {
                start.push(obs.len());
                if !sup[t * j_n + j] {
                    data.push(DataModel::NONE);
                    continue;
                }
                let i = (t * j_n + j) * 3;
                let xp = Vector3::new(x0[i], x0[i + 1], x0[i + 2]);
                ctx.views.select(f, j, Some(&xp), &mut sel);
                data.push(DataModel::new(
                    ctx.cams,
                    &sel,
                    xp,
                    ctx.params.w_reproj,
                    ctx.delta,
                ));
                obs.extend_from_slice(&sel);
            }
        }
        start.push(obs.len());
        Self {
            ctx,
            frames,
            sup,
            data,
            obs,
            start,
        }
    }

    /// Rebuild the [`DataModel`] of every point that moved far enough from where its model was
    /// built ([`DATA_REFRESH_M`], [`DATA_REFRESH_HUBER_M`]), and update the normal equations
    /// `h`, `g` at `x` (from [`Self::linearize`]) to the new models. Returns the change of the
    /// energy at `x`.
    fn refresh(
        &mut self,
        x: &[f64],
        pat: &BlockPattern,
        h: &mut [Vec<Matrix3<f64>>],
        g: &mut [f64],
    ) -> f64 {
        let jn = self.ctx.joints;
        let near_huber = HUBER_REFRESH_FRACTION * self.ctx.delta;
        let mut de = 0.0;
        for t in 0..self.frames {
            for j in 0..jn {
                let i = t * jn + j;
                if !self.sup[i] {
                    continue;
                }
                let p = self.pt(x, t, j);
                let old = self.data[i];
                let min_move = if old.max_r > near_huber {
                    DATA_REFRESH_HUBER_M
                } else {
                    DATA_REFRESH_M
                };
                if (p - old.x0).norm() < min_move {
                    continue;
                }
                let new = DataModel::new(
                    self.ctx.cams,
                    &self.obs[self.start[i]..self.start[i + 1]],
                    p,
                    self.ctx.params.w_reproj,
                    self.ctx.delta,
                );
                let (e_old, g_old) = old.eval(&p);
                let (e_new, g_new) = new.eval(&p);
                de += e_new - e_old;
                h[t][pat.at(j, j)] += new.h - old.h;
                for a in 0..3 {
                    g[(t * jn + j) * 3 + a] += g_new[a] - g_old[a];
                }
                self.data[i] = new;
            }
        }
        de
    }

    fn n(&self) -> usize {
        3 * self.ctx.joints
    }

    fn pt(&self, x: &[f64], t: usize, j: usize) -> Vector3<f64> {
        let i = (t * self.ctx.joints + j) * 3;
        Vector3::new(x[i], x[i + 1], x[i + 2])
    }

    fn sup3(&self, t: usize, j: usize) -> bool {
        self.sup[t * self.ctx.joints + j]
    }

    /// The energy of the module documentation at `x` (local points, metres).
    fn energy(&self, x: &[f64]) -> f64 {
        let ctx = self.ctx;
        let jn = ctx.joints;
        let mut e = 0.0;
        for t in 0..self.frames {
            for j in 0..jn {
                if !self.sup3(t, j) {
                    continue;
                }
                let p = self.pt(x, t, j);
                e += self.data[t * jn + j].eval(&p).0;
                if t >= 1 && t + 1 < self.frames && self.sup3(t - 1, j) && self.sup3(t + 1, j) {
                    let d = self.pt(x, t + 1, j) - 2.0 * p + self.pt(x, t - 1, j);
                    e += ctx.s2 * d.norm_squared();
                }
            }
            for &(c, p, l) in &ctx.bones {
                if self.sup3(t, c) && self.sup3(t, p) {
                    let d = (self.pt(x, t, c) - self.pt(x, t, p)).norm() - l;
                    e += ctx.params.w_bone * d * d;
                }
            }
            for &(l, pl, r, pr) in &ctx.sym {
                if self.sup3(t, l) && self.sup3(t, pl) && self.sup3(t, r) && self.sup3(t, pr) {
                    let d = (self.pt(x, t, l) - self.pt(x, t, pl)).norm()
                        - (self.pt(x, t, r) - self.pt(x, t, pr)).norm();
                    e += ctx.params.w_sym * d * d;
                }
            }
        }
        e
    }

    /// The constant off-diagonal bands of the smoothness term: `d1[t]` the diagonal of the
    /// block (t, t−1), `d2[t]` of (t, t−2).
    fn smooth_bands(&self) -> (Vec<Array1<f64>>, Vec<Array1<f64>>) {
        let n = self.n();
        let s2 = self.ctx.s2;
        let mut d1 = vec![Array1::zeros(n); self.frames];
        let mut d2 = vec![Array1::zeros(n); self.frames];
        for t in 1..self.frames.saturating_sub(1) {
            for j in 0..self.ctx.joints {
                if self.sup3(t - 1, j) && self.sup3(t, j) && self.sup3(t + 1, j) {
                    for a in 0..3 {
                        d1[t][3 * j + a] -= 2.0 * s2;
                        d1[t + 1][3 * j + a] -= 2.0 * s2;
                        d2[t + 1][3 * j + a] += s2;
                    }
                }
            }
        }
        (d1, d2)
    }

    /// Gauss–Newton normal equations at `x`: diagonal blocks `h[t]` and gradient `g`
    /// (`E ≈ E(x) + 2 gᵀδ + δᵀ H δ`). Non-variables get an identity row and zero gradient.
    /// Returns `E(x)` (the same value as [`Self::energy`], from the same projections).
    fn linearize(
        &self,
        x: &[f64],
        pat: &BlockPattern,
        h: &mut [Vec<Matrix3<f64>>],
        g: &mut [f64],
    ) -> f64 {
        let ctx = self.ctx;
        let jn = ctx.joints;
        let s2 = ctx.s2;
        let mut e = 0.0;
        g.iter_mut().for_each(|v| *v = 0.0);
        for (t, ht) in h.iter_mut().enumerate() {
            ht.clear();
            ht.resize(pat.len(), Matrix3::zeros());
            let gt = &mut g[t * 3 * jn..(t + 1) * 3 * jn];
            for j in 0..jn {
                if !self.sup3(t, j) {
                    continue;
                }
                let m = &self.data[t * jn + j];
                let (ed, gb) = m.eval(&self.pt(x, t, j));
                e += ed;
                let hb = m.h;
                ht[pat.at(j, j)] += hb;
                for a in 0..3 {
                    gt[3 * j + a] += gb[a];
                }
            }
            // Smoothness: triples centred at t−1, t, t+1 touching frame t (diagonal part).
            for j in 0..jn {
                for (centre, coef) in [(t.wrapping_sub(1), 1.0), (t, -2.0), (t + 1, 1.0)] {
                    if centre == usize::MAX
                        || centre == 0
                        || centre + 1 >= self.frames
                        || !self.sup3(centre - 1, j)
                        || !self.sup3(centre, j)
                        || !self.sup3(centre + 1, j)
                    {
                        continue;
                    }
                    let d = self.pt(x, centre + 1, j) - 2.0 * self.pt(x, centre, j)
                        + self.pt(x, centre - 1, j);
                    if centre == t {
                        e += s2 * d.norm_squared();
                    }
                    let jj = pat.at(j, j);
                    for a in 0..3 {
                        ht[jj][(a, a)] += s2 * coef * coef;
                        gt[3 * j + a] += s2 * coef * d[a];
                    }
                }
            }
            for &(c, p, l) in &ctx.bones {
                if !(self.sup3(t, c) && self.sup3(t, p)) {
                    continue;
                }
                let d = self.pt(x, t, c) - self.pt(x, t, p);
                let len = d.norm();
                if len < 1e-9 {
                    continue;
                }
                let u = d / len;
                let w = ctx.params.w_bone;
                e += w * (len - l) * (len - l);
                let uu = u * u.transpose() * w;
                ht[pat.at(c, c)] += uu;
                ht[pat.at(p, p)] += uu;
                pat.add(ht, c.min(p), c.max(p), &(-uu));
                let gr = u * (w * (len - l));
                for a in 0..3 {
                    gt[3 * c + a] += gr[a];
                    gt[3 * p + a] -= gr[a];
                }
            }
            for &(l, pl, r, pr) in &ctx.sym {
                if !(self.sup3(t, l) && self.sup3(t, pl) && self.sup3(t, r) && self.sup3(t, pr)) {
                    continue;
                }
                let dl = self.pt(x, t, l) - self.pt(x, t, pl);
                let dr = self.pt(x, t, r) - self.pt(x, t, pr);
                let (nl, nr) = (dl.norm(), dr.norm());
                if nl < 1e-9 || nr < 1e-9 {
                    continue;
                }
                let (ul, ur) = (dl / nl, dr / nr);
                let res = nl - nr;
                let w = ctx.params.w_sym;
                e += w * res * res;
                let rows = [(l, ul), (pl, -ul), (r, -ur), (pr, ur)];
                for &(a, ja) in &rows {
                    for &(b, jb) in &rows {
                        pat.add(ht, a, b, &(ja * jb.transpose() * w));
                    }
                    for k in 0..3 {
                        gt[3 * a + k] += w * res * ja[k];
                    }
                }
            }
            // Non-variables: identity rows. Every term above skips them, so their other blocks
            // are already zero.
            for j in 0..jn {
                if !self.sup3(t, j) {
                    ht[pat.at(j, j)] = Matrix3::identity();
                    for a in 0..3 {
                        gt[3 * j + a] = 0.0;
                    }
                }
            }
        }
        e
    }

    /// Levenberg–Marquardt from `x` (updated in place).
    fn solve(&mut self, x: &mut Vec<f64>) {
        let iterations = self.ctx.params.iterations;
        if iterations == 0 || self.frames == 0 || self.ctx.joints == 0 {
            return;
        }
        let n = self.n();
        let (d1, d2) = self.smooth_bands();
        let pat = &self.ctx.pattern;
        // The normal equations at `x` (h, g) and at the trial point (hn, gn): a trial is
        // linearised while its energy is evaluated (the last iteration's trials only need the
        // energy).
        let mut h = vec![Vec::<Matrix3<f64>>::new(); self.frames];
        let mut hn = h.clone();
        let mut g = vec![0.0; self.frames * n];
        let mut gn = g.clone();
        let mut chol = BandedCholesky::default();
        let mut pre = JointBandPreconditioner::default();
        let mut e = self.linearize(x, pat, &mut h, &mut g);
        let mut lambda = LM_LAMBDA0;
        let max_factorizations = 2 * iterations + 2;
        let mut factorizations = 0;
        'outer: for it in 0..iterations {
            let last = it + 1 == iterations;
            loop {
                if factorizations >= max_factorizations {
                    break 'outer;
                }
                factorizations += 1;
                let sys = BandSystem {
                    pattern: pat,
                    diag: &h,
                    d1: &d1,
                    d2: &d2,
                    lambda,
                };
                if !pre.factor(&sys) {
                    lambda *= 10.0;
                    continue;
                }
                let neg: Vec<f64> = g.iter().map(|v| -v).collect();
                let cg = pcg(&sys, &pre, &neg, PCG_TOLERANCE, PCG_MAX_ITERATIONS);
                let step = if cg.converged {
                    cg.x
                } else {
                    // Rare (nearly unobserved, weakly coupled points): the exact solve.
                    let dense: Vec<Array2<f64>> = h.iter().map(|b| pat.to_dense(b)).collect();
                    if !chol.factor(&dense, &d1, &d2, lambda) {
                        lambda *= 10.0;
                        continue;
                    }
                    chol.solve(&neg)
                };
                let mut xn = x.clone();
                for (i, s) in step.iter().enumerate() {
                    if self.sup[i / 3] {
                        xn[i] += s;
                    }
                }
                let en = if last {
                    self.energy(&xn)
                } else {
                    self.linearize(&xn, pat, &mut hn, &mut gn)
                };
                if en.is_finite() && en <= e {
                    let rel = (e - en) / e.max(f64::MIN_POSITIVE);
                    *x = xn;
                    e = en;
                    std::mem::swap(&mut h, &mut hn);
                    std::mem::swap(&mut g, &mut gn);
                    if !last {
                        e += self.refresh(x, pat, &mut h, &mut g);
                    }
                    lambda = (lambda / 3.0).max(LM_LAMBDA_MIN);
                    if rel < LM_REL_TOL {
                        break 'outer;
                    }
                    break;
                }
                lambda *= 4.0;
            }
        }
    }
}

/// Cholesky factor `L Lᵀ` of a symmetric positive definite block-banded matrix with `T`
/// diagonal blocks `H[t, t]` (n x n) and two off-diagonal block bands whose blocks
/// `H[t, t−1]`, `H[t, t−2]` are diagonal (the structure of a per-coordinate temporal
/// second-difference prior). `L` is lower block-banded with the same bandwidth; its
/// off-diagonal blocks are dense. Cost `O(T n³)`: per block row four n x n matrix products
/// (matrixmultiply through ndarray) and one blocked n x n Cholesky-and-inverse
/// ([`upper_cholesky_inverse`]). The buffers are kept between factorisations.
#[derive(Debug, Clone, Default)]
pub(crate) struct BandedCholesky {
    n: usize,
    blocks: usize,
    /// `(L[t, t])⁻ᵀ`, upper triangular, row-major.
    mt: Vec<Array2<f64>>,
    /// `L[t, t−1]` (unused for t = 0).
    l1: Vec<Array2<f64>>,
    /// `L[t, t−2]` (unused for t < 2).
    l2: Vec<Array2<f64>>,
    /// Scratch: the Schur complement of the current block row.
    work: Array2<f64>,
}

impl BandedCholesky {
    /// Factor `H + λ · diag(H_ii + 1)`: `diag[t]` = `H[t, t]` (full symmetric), `d1[t]` the
    /// diagonal of `H[t, t−1]` (ignored for t = 0), `d2[t]` of `H[t, t−2]` (ignored for t < 2).
    /// Returns false if the matrix is not (numerically) positive definite.
    pub(crate) fn factor(
        &mut self,
        diag: &[Array2<f64>],
        d1: &[Array1<f64>],
        d2: &[Array1<f64>],
        lambda: f64,
    ) -> bool {
        let tn = diag.len();
        let n = diag.first().map_or(0, |m| m.nrows());
        if self.n != n || self.mt.len() < tn {
            let z = Array2::<f64>::zeros((n, n));
            self.mt.resize(tn, z.clone());
            self.l1.resize(tn, z.clone());
            self.l2.resize(tn, z.clone());
            for m in self
                .mt
                .iter_mut()
                .chain(self.l1.iter_mut())
                .chain(self.l2.iter_mut())
            {
                if m.dim() != (n, n) {
                    *m = z.clone();
                }
            }
            self.work = z;
            self.n = n;
        }
        self.blocks = tn;
        for t in 0..tn {
            self.work.assign(&diag[t]);
            if lambda > 0.0 {
                for i in 0..n {
                    let v = self.work[[i, i]];
                    self.work[[i, i]] = v + lambda * (v + 1.0);
                }
            }
            if t >= 2 {
                // L[t, t−2] = H[t, t−2] L[t−2, t−2]⁻ᵀ: rows of mt[t−2] scaled.
                let l2 = &mut self.l2[t];
                l2.assign(&self.mt[t - 2]);
                for (mut row, &d) in l2.rows_mut().into_iter().zip(d2[t].iter()) {
                    row *= d;
                }
            }
            if t >= 1 {
                // L[t, t−1] = (H[t, t−1] − L[t, t−2] L[t−1, t−2]ᵀ) L[t−1, t−1]⁻ᵀ.
                let mut w = Array2::<f64>::from_diag(&d1[t]);
                if t >= 2 {
                    general_mat_mul(-1.0, &self.l2[t], &self.l1[t - 1].t(), 1.0, &mut w);
                }
                general_mat_mul(1.0, &w, &self.mt[t - 1], 0.0, &mut self.l1[t]);
                let l1 = &self.l1[t];
                general_mat_mul(-1.0, l1, &l1.t(), 1.0, &mut self.work);
            }
            if t >= 2 {
                let l2 = &self.l2[t];
                general_mat_mul(-1.0, l2, &l2.t(), 1.0, &mut self.work);
            }
            // work = L[t, t] L[t, t]ᵀ = Uᵀ U with U = L[t, t]ᵀ, so L[t, t]⁻ᵀ = U⁻¹.
            if !upper_cholesky_inverse(self.work.view(), self.mt[t].view_mut()) {
                return false;
            }
        }
        true
    }

    /// Solve `H x = b` (`b` frame-major, `T · n` values) with the last successful factorisation.
    pub(crate) fn solve(&self, b: &[f64]) -> Vec<f64> {
        let (tn, n) = (self.blocks, self.n);
        let mut y: Vec<Array1<f64>> = Vec::with_capacity(tn);
        let mut v = Array1::<f64>::zeros(n);
        for t in 0..tn {
            v.assign(&ArrayView1::from(&b[t * n..(t + 1) * n]));
            if t >= 1 {
                general_mat_vec_mul(-1.0, &self.l1[t], &y[t - 1], 1.0, &mut v);
            }
            if t >= 2 {
                general_mat_vec_mul(-1.0, &self.l2[t], &y[t - 2], 1.0, &mut v);
            }
            let mut yt = Array1::<f64>::zeros(n);
            general_mat_vec_mul(1.0, &self.mt[t].t(), &v, 0.0, &mut yt);
            y.push(yt);
        }
        let mut x: Vec<Array1<f64>> = vec![Array1::zeros(n); tn];
        for t in (0..tn).rev() {
            v.assign(&y[t]);
            if t + 1 < tn {
                general_mat_vec_mul(-1.0, &self.l1[t + 1].t(), &x[t + 1], 1.0, &mut v);
            }
            if t + 2 < tn {
                general_mat_vec_mul(-1.0, &self.l2[t + 2].t(), &x[t + 2], 1.0, &mut v);
            }
            general_mat_vec_mul(1.0, &self.mt[t], &v, 0.0, &mut x[t]);
        }
        x.iter().flat_map(|v| v.iter().copied()).collect()
    }
}

/// Size up to which [`upper_cholesky_inverse`] uses the scalar kernels.
const CHOLESKY_BLOCK: usize = 16;

/// For a symmetric positive definite `a = Uᵀ U` (U upper triangular), write `U⁻¹` (upper
/// triangular) into `out`. Recursive 2 x 2 blocking, so that most of the work is matrix
/// products:
/// `U12 = U11⁻ᵀ A12`, `U22ᵀ U22 = A22 − U12ᵀ U12`, `(U⁻¹)12 = −U11⁻¹ U12 U22⁻¹`.
/// Returns false if `a` is not (numerically) positive definite.
fn upper_cholesky_inverse(a: ArrayView2<f64>, mut out: ArrayViewMut2<f64>) -> bool {
    let n = a.nrows();
    if n <= CHOLESKY_BLOCK {
        // Row-major symmetric `a` read column-major is `a`; its column-major Cholesky factor L,
        // read row-major, is U = Lᵀ, and the column-major L⁻¹, read row-major, is U⁻¹.
        let mut buf = a.to_owned();
        let mut inv = Array2::<f64>::zeros((n, n));
        let (Some(b), Some(m)) = (buf.as_slice_mut(), inv.as_slice_mut()) else {
            return false;
        };
        if cholesky_in_place(b, n).is_none() {
            return false;
        }
        lower_inverse(b, m, n);
        out.assign(&inv);
        return true;
    }
    let n1 = n / 2;
    let a11 = a.slice(s![..n1, ..n1]);
    let a12 = a.slice(s![..n1, n1..]);
    let a22 = a.slice(s![n1.., n1..]);
    let (top, bottom) = out.view_mut().split_at(Axis(0), n1);
    let (mut o11, mut o12) = top.split_at(Axis(1), n1);
    let (mut o21, mut o22) = bottom.split_at(Axis(1), n1);
    if !upper_cholesky_inverse(a11, o11.view_mut()) {
        return false;
    }
    let mut u12 = Array2::<f64>::zeros((n1, n - n1));
    general_mat_mul(1.0, &o11.t(), &a12, 0.0, &mut u12);
    let mut s22 = a22.to_owned();
    general_mat_mul(-1.0, &u12.t(), &u12, 1.0, &mut s22);
    if !upper_cholesky_inverse(s22.view(), o22.view_mut()) {
        return false;
    }
    let mut tmp = Array2::<f64>::zeros((n1, n - n1));
    general_mat_mul(1.0, &u12, &o22, 0.0, &mut tmp);
    general_mat_mul(-1.0, &o11, &tmp, 0.0, &mut o12);
    o21.fill(0.0);
    true
}

/// In-place lower Cholesky of a symmetric positive definite n x n matrix stored column-major
/// (left-looking; the strict upper triangle is zeroed). `None` if a pivot is not positive.
fn cholesky_in_place(s: &mut [f64], n: usize) -> Option<()> {
    for j in 0..n {
        let (left, right) = s.split_at_mut(j * n);
        let col = &mut right[j..n];
        for k in 0..j {
            let ck = &left[k * n + j..(k + 1) * n];
            let ljk = ck[0];
            if ljk != 0.0 {
                for (c, &l) in col.iter_mut().zip(ck) {
                    *c -= l * ljk;
                }
            }
        }
        let d = col[0];
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let d = d.sqrt();
        col[0] = d;
        let inv = 1.0 / d;
        for v in col.iter_mut().skip(1) {
            *v *= inv;
        }
        for v in right[..j].iter_mut() {
            *v = 0.0;
        }
    }
    Some(())
}

/// `m` = inverse of the lower-triangular n x n `l` (both column-major, positive diagonal).
fn lower_inverse(l: &[f64], m: &mut [f64], n: usize) {
    m.iter_mut().for_each(|v| *v = 0.0);
    for j in 0..n {
        let col = &mut m[j * n..(j + 1) * n];
        col[j] = 1.0;
        for k in j..n {
            let lk = &l[k * n + k..(k + 1) * n];
            let xk = col[k] / lk[0];
            col[k] = xk;
            if xk != 0.0 {
                for (c, &lv) in col[k + 1..].iter_mut().zip(&lk[1..]) {
                    *c -= xk * lv;
                }
            }
        }
    }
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

    // Per-point polish of the reprojection term.
    let polished: Vec<Vec<Option<Vector3<f64>>>> = (0..frames)
        .into_par_iter()
        .map(|f| {
            let mut sel = Vec::new();
            (0..joints)
                .map(|j| {
                    let p = point_of(init, f, j)?;
                    if !params.polish_init {
                        return Some(p);
                    }
                    views.select(f, j, Some(&p), &mut sel);
                    Some(polish_point(input.cameras, &sel, p, delta).unwrap_or(p))
                })
                .collect()
        })
        .collect();
    let mut start = Array3::<f64>::from_elem((frames, joints, 3), f64::NAN);
    let mut polished_track = Track3d::empty(frames, joints, 0);
    for (f, row) in polished.iter().enumerate() {
        for (j, p) in row.iter().enumerate() {
            if let Some(p) = p {
                for a in 0..3 {
                    start[[f, j, a]] = p[a];
                    polished_track.points[[f, j, a]] = p[a] as f32;
                }
            }
        }
    }
    let lengths = estimate_bone_lengths(&polished_track, input.skeleton);
    let max_gap = (MAX_FILL_GAP_S * input.fps).ceil() as usize;
    fill_missing(&mut start, input.skeleton, max_gap);

    let in_range = |j: usize| j < joints;
    let bones: Vec<(usize, usize, f64)> = input
        .skeleton
        .bones()
        .into_iter()
        .filter(|&(c, p)| in_range(c) && in_range(p))
        .filter_map(|(c, p)| {
            let l = lengths[c] as f64;
            (l.is_finite() && l > 0.0).then_some((c, p, l))
        })
        .collect();
    let sym: Vec<(usize, usize, usize, usize)> = input
        .skeleton
        .symmetric_bones()
        .into_iter()
        .filter_map(|(l, r)| {
            let pl = input.skeleton.parents[l]?;
            let pr = input.skeleton.parents[r]?;
            [l, pl, r, pr]
                .iter()
                .all(|&j| in_range(j))
                .then_some((l, pl, r, pr))
        })
        .collect();
    let pattern = BlockPattern::new(
        joints,
        bones
            .iter()
            .map(|&(c, p, _)| (c, p))
            .chain(sym.iter().flat_map(|&(l, pl, r, pr)| {
                let q = [l, pl, r, pr];
                q.into_iter()
                    .flat_map(move |a| q.into_iter().filter(move |&b| a <= b).map(move |b| (a, b)))
            })),
    );
    let ctx = Ctx {
        pattern,
        cams: input.cameras,
        views,
        joints,
        bones,
        sym,
        params: params.clone(),
        delta,
        s2: params.w_smooth * input.fps.powi(3),
    };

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

    // Stitch with linear ramps over the overlaps.
    let ramp = params.overlap.min(params.chunk / 2) as f64 + 1.0;
    let mut acc = Array3::<f64>::zeros((frames, joints, 3));
    let mut wsum = ndarray::Array2::<f64>::zeros((frames, joints));
    for (r, x, sup) in &solved {
        for (t, f) in r.clone().enumerate() {
            let mut w: f64 = 1.0;
            if r.start > 0 {
                w = w.min((t + 1) as f64 / ramp);
            }
            if r.end < frames {
                w = w.min((r.end - f) as f64 / ramp);
            }
            for j in 0..joints {
                if !sup[t * joints + j] {
                    continue;
                }
                let i = (t * joints + j) * 3;
                for a in 0..3 {
                    acc[[f, j, a]] += w * x[i + a];
                }
                wsum[[f, j]] += w;
            }
        }
    }
    let mut track = init.clone();
    for f in 0..frames {
        for j in 0..joints {
            let w = wsum[[f, j]];
            for a in 0..3 {
                track.points[[f, j, a]] = if w > 0.0 {
                    (acc[[f, j, a]] / w) as f32
                } else {
                    f32::NAN
                };
            }
        }
    }

    // Reprojection error after refinement.
    let errors: Vec<Vec<f32>> = (0..frames)
        .into_par_iter()
        .map(|f| {
            let mut sel = Vec::new();
            (0..joints)
                .map(|j| {
                    let Some(p) = point_of(&track, f, j) else {
                        return f32::NAN;
                    };
                    ctx.views.select(f, j, Some(&p), &mut sel);
                    let (mut sum, mut n) = (0.0, 0usize);
                    for s in &sel {
                        if let Some(px) = input.cameras[s.cam].project(&p) {
                            sum += (px - s.uv).norm();
                            n += 1;
                        }
                    }
                    if n > 0 {
                        (sum / n as f64) as f32
                    } else {
                        f32::NAN
                    }
                })
                .collect()
        })
        .collect();
    for (f, row) in errors.iter().enumerate() {
        for (j, &e) in row.iter().enumerate() {
            track.error[[f, j]] = e;
        }
    }
    let bone_lengths = estimate_bone_lengths(&track, input.skeleton);
    Refined {
        track,
        bone_lengths,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipet_core::session::Category;
    use nalgebra::Vector2;
    use nalgebra::{DMatrix, DVector};
    use ndarray::Array3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const FPS: f64 = 60.0;

    fn gauss(sigma: f64) -> Normal<f64> {
        Normal::new(0.0, sigma).unwrap_or_else(|_| unreachable!())
    }

    /// 12 GoPro-like cameras around a 6 m square, alternately 1.0 m and 2.2 m high, looking at
    /// the middle of the floor.
    fn rig() -> Vec<Camera> {
        let k = Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1150.0, 539.5, 0.0, 0.0, 1.0);
        let corners = [(-3.0, -3.0), (3.0, -3.0), (3.0, 3.0), (-3.0, 3.0)];
        (0..12)
            .map(|i| {
                let side = i / 3;
                let s = (i % 3) as f64 / 3.0 + 1.0 / 6.0;
                let (a, b) = (corners[side], corners[(side + 1) % 4]);
                let c = Vector3::new(
                    a.0 + (b.0 - a.0) * s,
                    a.1 + (b.1 - a.1) * s,
                    if i % 2 == 0 { 1.0 } else { 2.2 },
                );
                Camera::look_at(
                    format!("cam{:02}", i + 1),
                    [1920, 1080],
                    k,
                    [-0.12, 0.05, 0.0, 0.0, -0.01],
                    c,
                    Vector3::new(0.0, 0.0, 0.3),
                    Vector3::z(),
                )
            })
            .collect()
    }

    /// A simulated dog (synth), its 2D observations with 2 px noise in all cameras (NaN outside
    /// the image), and a noisy init (ground truth + 2 cm per coordinate).
    struct Scene {
        cams: Vec<Camera>,
        gt: Array3<f64>,
        obs: Vec<Array3<f32>>,
        init: Track3d,
    }

    fn scene(frames: usize, seed: u64) -> Scene {
        let dogs = synth::population::dogs(1);
        let dog = &dogs[6];
        let humans = synth::population::humans(1);
        let script =
            synth::plan::draw_script(Category::FreeForm, dog, &humans[0], FPS, frames, seed);
        let sim = synth::dog::simulate_dog(&script, dog, Vector2::new(0.3, -0.2), 0.4, seed);
        let j_n = 20;
        let gt = sim.keypoints.mapv(|v| v as f64);
        let cams = rig();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0b5);
        let px = gauss(2.0);
        let obs: Vec<Array3<f32>> = cams
            .iter()
            .map(|cam| {
                let mut o = Array3::from_elem((frames, j_n, 3), f32::NAN);
                for f in 0..frames {
                    for j in 0..j_n {
                        let x = Vector3::new(gt[[f, j, 0]], gt[[f, j, 1]], gt[[f, j, 2]]);
                        if let Some(p) = cam.project(&x) {
                            let p = p + Vector2::new(px.sample(&mut rng), px.sample(&mut rng));
                            if cam.in_image(&p) {
                                o[[f, j, 0]] = p.x as f32;
                                o[[f, j, 1]] = p.y as f32;
                                o[[f, j, 2]] = rng.random_range(0.6..1.0);
                            }
                        }
                    }
                }
                o
            })
            .collect();
        let cm = gauss(0.02);
        let mut init = Track3d::empty(frames, j_n, cams.len());
        for f in 0..frames {
            for j in 0..j_n {
                for a in 0..3 {
                    init.points[[f, j, a]] = (gt[[f, j, a]] + cm.sample(&mut rng)) as f32;
                }
                let mut n = 0;
                for (c, o) in obs.iter().enumerate() {
                    if o[[f, j, 0]].is_finite() {
                        init.used[[f, j, c]] = 1;
                        n += 1;
                    }
                }
                init.n_views[[f, j]] = n;
                init.score[[f, j]] = 0.8;
                init.error[[f, j]] = 2.0;
                init.variance[[f, j]] = 4e-4;
            }
        }
        Scene {
            cams,
            gt,
            obs,
            init,
        }
    }

    fn run(s: &Scene, init: &Track3d, obs: &[Array3<f32>], params: &RefineParams) -> Refined {
        let views: Vec<ArrayView3<f32>> = obs.iter().map(|o| o.view()).collect();
        let sk = Skeleton::dog();
        let input = RefineInput {
            cameras: &s.cams,
            observations: &views,
            skeleton: &sk,
            init,
            fps: FPS,
        };
        validate_input(&input).unwrap();
        refine(&input, params)
    }

    fn dist(t: &Track3d, gt: &Array3<f64>, f: usize, j: usize) -> f64 {
        (0..3)
            .map(|a| (t.points[[f, j, a]] as f64 - gt[[f, j, a]]).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    fn mpjpe(t: &Track3d, gt: &Array3<f64>) -> f64 {
        let (mut s, mut n) = (0.0, 0);
        for f in 0..t.frames() {
            for j in 0..t.joints() {
                s += dist(t, gt, f, j);
                n += 1;
            }
        }
        s / n as f64
    }

    fn bone_len(t: &Track3d, f: usize, c: usize, p: usize) -> f64 {
        (0..3)
            .map(|a| (t.points[[f, c, a]] - t.points[[f, p, a]]) as f64)
            .map(|d| d * d)
            .sum::<f64>()
            .sqrt()
    }

    /// Mean over bones of the standard deviation over time of the bone's length (m).
    fn bone_std(t: &Track3d) -> f64 {
        let bones = Skeleton::dog().bones();
        let mut s = 0.0;
        for &(c, p) in &bones {
            let l: Vec<f64> = (0..t.frames()).map(|f| bone_len(t, f, c, p)).collect();
            let m = l.iter().sum::<f64>() / l.len() as f64;
            s += (l.iter().map(|v| (v - m).powi(2)).sum::<f64>() / l.len() as f64).sqrt();
        }
        s / bones.len() as f64
    }

    /// Mean over frames and symmetric bone pairs of |left length − right length| (m).
    fn sym_diff(t: &Track3d) -> f64 {
        let sk = Skeleton::dog();
        let pairs = sk.symmetric_bones();
        let mut s = 0.0;
        for f in 0..t.frames() {
            for &(l, r) in &pairs {
                let (pl, pr) = (sk.parents[l].unwrap_or(l), sk.parents[r].unwrap_or(r));
                s += (bone_len(t, f, l, pl) - bone_len(t, f, r, pr)).abs();
            }
        }
        s / (t.frames() * pairs.len()) as f64
    }

    #[test]
    fn banded_cholesky_matches_dense_solve() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // n > CHOLESKY_BLOCK exercises the recursive blocked kernel (60 = 20 joints).
        for &(tn, n) in &[(1usize, 4usize), (2, 5), (9, 6), (17, 3), (4, 37), (5, 60)] {
            let diag: Vec<Array2<f64>> = (0..tn)
                .map(|_| {
                    let g = Array2::from_shape_fn((n, n), |_| rng.random_range(-1.0..1.0));
                    g.dot(&g.t()) + Array2::<f64>::eye(n) * (2.0 * n as f64 + 6.0)
                })
                .collect();
            let d1: Vec<Array1<f64>> = (0..tn)
                .map(|_| Array1::from_shape_fn(n, |_| rng.random_range(-2.0..2.0)))
                .collect();
            let d2: Vec<Array1<f64>> = (0..tn)
                .map(|_| Array1::from_shape_fn(n, |_| rng.random_range(-1.0..1.0)))
                .collect();
            let mut dense = DMatrix::<f64>::zeros(tn * n, tn * n);
            for t in 0..tn {
                for i in 0..n {
                    for k in 0..n {
                        dense[(t * n + i, t * n + k)] = diag[t][[i, k]];
                    }
                }
                for i in 0..n {
                    if t >= 1 {
                        dense[(t * n + i, (t - 1) * n + i)] = d1[t][i];
                        dense[((t - 1) * n + i, t * n + i)] = d1[t][i];
                    }
                    if t >= 2 {
                        dense[(t * n + i, (t - 2) * n + i)] = d2[t][i];
                        dense[((t - 2) * n + i, t * n + i)] = d2[t][i];
                    }
                }
            }
            let b: Vec<f64> = (0..tn * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut chol = BandedCholesky::default();
            assert!(chol.factor(&diag, &d1, &d2, 0.0));
            let x = chol.solve(&b);
            let xd = dense
                .clone()
                .cholesky()
                .unwrap()
                .solve(&DVector::from_column_slice(&b));
            let err = x
                .iter()
                .zip(xd.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-10, "T={tn} n={n}: {err}");
            // Damping adds λ (H_ii + 1) to the diagonal.
            let lambda = 0.3;
            let mut damped = dense.clone();
            for i in 0..tn * n {
                damped[(i, i)] += lambda * (dense[(i, i)] + 1.0);
            }
            // The same factor object is reused (buffers kept).
            assert!(chol.factor(&diag, &d1, &d2, lambda));
            let x = chol.solve(&b);
            let xd = damped
                .cholesky()
                .unwrap()
                .solve(&DVector::from_column_slice(&b));
            let err = x
                .iter()
                .zip(xd.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-10, "damped T={tn} n={n}: {err}");
        }
        // Not positive definite: refused.
        let bad = vec![Array2::<f64>::eye(3) * -1.0];
        let mut chol = BandedCholesky::default();
        assert!(!chol.factor(&bad, &[Array1::zeros(3)], &[Array1::zeros(3)], 0.0));
    }

    #[test]
    fn bone_lengths_are_medians_averaged_over_symmetric_pairs() {
        let sk = Skeleton::dog();
        let mut t = Track3d::empty(5, 20, 1);
        for f in 0..5 {
            for j in 0..20 {
                for a in 0..3 {
                    t.points[[f, j, a]] = 0.0;
                }
            }
            // L_F_Knee (8) above Throat (5) by 0.1, 0.1, 0.1, 0.1, 0.9 (outlier) m: median 0.1.
            t.points[[f, 8, 2]] = if f == 4 { 0.9 } else { 0.1 };
            // R_F_Knee (9): 0.2 m, seen in 2 frames only.
            if f < 2 {
                t.points[[f, 9, 2]] = 0.2;
            } else {
                t.points[[f, 9, 0]] = f32::NAN;
            }
            // R_B_Elbow (15) never seen; L_B_Elbow (14) 0.3 m below L_B_Knee (10).
            t.points[[f, 15, 1]] = f32::NAN;
            t.points[[f, 14, 2]] = -0.3;
        }
        let l = estimate_bone_lengths(&t, &sk);
        assert_eq!(l[7], 0.0); // Withers is the root
        assert!(
            (l[8] - (5.0 * 0.1 + 2.0 * 0.2) / 7.0).abs() < 1e-6,
            "{}",
            l[8]
        );
        assert_eq!(l[8], l[9]);
        assert!((l[14] - 0.3).abs() < 1e-6 && (l[15] - 0.3).abs() < 1e-6);
        // L_B_Paw (18) at 0 is 0.3 m from L_B_Elbow; R_B_Paw's bone is never observed (its
        // parent is missing) and takes its mirror's length.
        assert!((l[18] - 0.3).abs() < 1e-6 && l[19] == l[18]);
        assert!(l[6].abs() < 1e-9);
        // A joint without any data: NaN.
        let e = estimate_bone_lengths(&Track3d::empty(3, 20, 1), &sk);
        assert!(e[8].is_nan() && e[7] == 0.0);
    }

    #[test]
    fn chunk_ranges_cover_the_clip_with_overlaps() {
        assert_eq!(chunk_ranges(0, 120, 20), Vec::<Range<usize>>::new());
        assert_eq!(chunk_ranges(100, 120, 20), vec![0..100]);
        assert_eq!(chunk_ranges(100, 0, 20), vec![0..100]);
        let r = chunk_ranges(600, 120, 20);
        assert_eq!(
            r,
            vec![0..120, 100..220, 200..320, 300..420, 400..520, 480..600]
        );
        for w in r.windows(2) {
            assert!(w[0].end >= w[1].start + 20);
        }
        let r = chunk_ranges(1000, 50, 40); // overlap clamped to 25
        assert_eq!(r[1], 25..75);
        assert_eq!(r.last(), Some(&(950..1000)));
    }

    #[test]
    fn data_model_matches_the_reprojection_energy_near_its_start() {
        // The solver replaces each point's reprojection term by its Gauss–Newton model at the
        // start; over the few millimetres refine moves a point the model must agree with the
        // projected energy (least squares: exactly up to the projection's curvature).
        let cams = rig();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let noise = gauss(2.0);
        for _ in 0..50 {
            let x = Vector3::new(
                rng.random_range(-1.5..1.5),
                rng.random_range(-1.5..1.5),
                rng.random_range(0.0..0.8),
            );
            let sel: Vec<Sel> = cams
                .iter()
                .enumerate()
                .filter_map(|(c, cam)| {
                    let p = cam.project(&x)?;
                    let n = Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                    Some(Sel {
                        cam: c,
                        uv: p + n,
                        score: rng.random_range(0.5..1.0),
                    })
                })
                .collect();
            let exact = |y: &Vector3<f64>| -> f64 {
                sel.iter()
                    .map(|s| {
                        s.score * (cams[s.cam].project(y).unwrap_or_default() - s.uv).norm_squared()
                    })
                    .sum()
            };
            let m = DataModel::new(&cams, &sel, x, 1.0, f64::INFINITY);
            assert!((m.eval(&x).0 - exact(&x)).abs() < 1e-9 * exact(&x).max(1.0));
            for _ in 0..10 {
                let d = Vector3::new(
                    rng.random_range(-0.005..0.005),
                    rng.random_range(-0.005..0.005),
                    rng.random_range(-0.005..0.005),
                );
                let y = x + d;
                let (model, grad) = m.eval(&y);
                // 5 mm moves the projections by ~2 px; the Gauss–Newton model drops only the
                // residual times the projection's curvature (~1e-3 px): under 0.01 px² a view.
                // 5 mm moves the projections by ~2 px (an energy change of px² per view); the
                // Gauss–Newton model only drops the residual times the projection's curvature
                // (~1e-2 px at 2 m): under 0.02 px² a view.
                let err = (model - exact(&y)).abs();
                assert!(
                    err < 0.02 * sel.len() as f64,
                    "model {model} exact {} ({} views)",
                    exact(&y),
                    sel.len()
                );
                // The half-gradient `g + H δ` against central differences of the model.
                for a in 0..3 {
                    let mut e = Vector3::zeros();
                    e[a] = 1e-6;
                    let num = (m.eval(&(y + e)).0 - m.eval(&(y - e)).0) / 4e-6;
                    assert!((num - grad[a]).abs() < 1e-4 * grad.norm().max(1.0));
                }
            }
        }
    }

    #[test]
    fn refine_improves_noisy_init_bones_and_symmetry() {
        let s = scene(600, 21);
        let r = run(&s, &s.init, &s.obs, &RefineParams::default());
        let (e0, e1) = (mpjpe(&s.init, &s.gt), mpjpe(&r.track, &s.gt));
        let (b0, b1) = (bone_std(&s.init), bone_std(&r.track));
        let (d0, d1) = (sym_diff(&s.init), sym_diff(&r.track));
        println!(
            "MPJPE init {:.2} mm -> refined {:.2} mm",
            e0 * 1e3,
            e1 * 1e3
        );
        println!(
            "bone-length std init {:.2} mm -> refined {:.2} mm",
            b0 * 1e3,
            b1 * 1e3
        );
        println!(
            "left/right difference init {:.2} mm -> refined {:.2} mm",
            d0 * 1e3,
            d1 * 1e3
        );
        assert!(e1 < 0.6 * e0, "{e1} vs {e0}");
        assert!(b1 < 0.5 * b0, "{b1} vs {b0}");
        assert!(d1 < 0.5 * d0, "{d1} vs {d0}");
        // Reprojection error after refinement is about the 2 px noise (mean norm ~2.5 px).
        let err = r.track.error.iter().map(|&v| v as f64).sum::<f64>() / r.track.error.len() as f64;
        println!("mean reprojection error {err:.2} px");
        assert!(err > 1.0 && err < 3.5, "{err}");
        assert_eq!(r.track.n_views, s.init.n_views);
        assert_eq!(r.track.used, s.init.used);
        // Bone lengths come back symmetric and close to the simulated ones.
        let sk = Skeleton::dog();
        for (l, rr) in sk.symmetric_bones() {
            assert_eq!(r.bone_lengths[l], r.bone_lengths[rr]);
        }
        assert_eq!(r.bone_lengths[7], 0.0);
    }

    #[test]
    fn refine_chunk_seams_show_no_jump() {
        let s = scene(600, 5);
        let params = RefineParams::default();
        let r = run(&s, &s.init, &s.obs, &params);
        let whole = run(
            &s,
            &s.init,
            &s.obs,
            &RefineParams {
                chunk: 0,
                ..params.clone()
            },
        );
        // Error of the finite-difference acceleration vs ground truth, max over joints, per frame.
        let acc_err = |t: &Track3d, f: usize| -> f64 {
            (0..t.joints())
                .map(|j| {
                    (0..3)
                        .map(|a| {
                            let x = |g: usize| t.points[[g, j, a]] as f64 - s.gt[[g, j, a]];
                            (x(f + 1) - 2.0 * x(f) + x(f - 1)).powi(2)
                        })
                        .sum::<f64>()
                        .sqrt()
                })
                .fold(0.0, f64::max)
        };
        let ranges = chunk_ranges(600, params.chunk, params.overlap);
        let mut seam = vec![false; 600];
        for (k, rg) in ranges.iter().enumerate() {
            for f in [rg.start, rg.end] {
                if (k > 0 && f == rg.start) || (k + 1 < ranges.len() && f == rg.end) {
                    seam[f.saturating_sub(2)..(f + 3).min(600)].fill(true);
                }
            }
        }
        let (mut max_seam, mut max_else): (f64, f64) = (0.0, 0.0);
        for (f, &at_seam) in seam.iter().enumerate().take(599).skip(1) {
            let e = acc_err(&r.track, f);
            if at_seam {
                max_seam = max_seam.max(e);
            } else {
                max_else = max_else.max(e);
            }
        }
        let mut max_diff: f64 = 0.0;
        for f in 0..600 {
            for j in 0..20 {
                for a in 0..3 {
                    max_diff = max_diff.max(
                        (r.track.points[[f, j, a]] - whole.track.points[[f, j, a]]).abs() as f64,
                    );
                }
            }
        }
        println!(
            "second-difference error: max at seams {:.2} mm, elsewhere {:.2} mm; chunked vs whole max {:.3} mm",
            max_seam * 1e3,
            max_else * 1e3,
            max_diff * 1e3
        );
        assert!(max_seam <= 1.2 * max_else, "{max_seam} vs {max_else}");
        assert!(max_diff < 2e-3, "{max_diff}");
        assert!(mpjpe(&r.track, &s.gt) < 0.6 * mpjpe(&s.init, &s.gt));
    }

    #[test]
    fn refine_fills_missing_points() {
        let s = scene(600, 9);
        let mut init = s.init.clone();
        let mut obs = s.obs.clone();
        let mut holes: Vec<(usize, usize)> = Vec::new();
        let mut clear = |init: &mut Track3d, f: usize, j: usize| {
            for a in 0..3 {
                init.points[[f, j, a]] = f32::NAN;
            }
            init.variance[[f, j]] = f32::NAN;
            init.error[[f, j]] = f32::NAN;
            init.n_views[[f, j]] = 0;
            for c in 0..12 {
                init.used[[f, j, c]] = 0;
            }
            holes.push((f, j));
        };
        // A left front paw missing for 12 frames, seen by one camera only.
        for f in 100..112 {
            clear(&mut init, f, 16);
            for o in obs.iter_mut().skip(1) {
                o[[f, 16, 0]] = f32::NAN;
            }
        }
        // The nose missing for 4 frames and seen by no camera.
        for f in 300..304 {
            clear(&mut init, f, 4);
            for o in obs.iter_mut() {
                o[[f, 4, 0]] = f32::NAN;
            }
        }
        // The withers (root) missing at the clip's end for 6 frames, all views present.
        for f in 594..600 {
            clear(&mut init, f, 7);
        }
        // 2% of the points at random (all views present).
        let mut rng = ChaCha8Rng::seed_from_u64(77);
        for f in 0..600 {
            for j in 0..20 {
                if init.has(f, j) && rng.random_bool(0.02) {
                    clear(&mut init, f, j);
                }
            }
        }
        // With the default (strong) smoothness prior, fast-moving joints whose views were
        // dropped are pulled toward the interpolation: the mean stays small.
        let d = run(&s, &init, &obs, &RefineParams::default());
        let mean_default = holes
            .iter()
            .map(|&(f, j)| dist(&d.track, &s.gt, f, j))
            .sum::<f64>()
            / holes.len() as f64;
        assert!(
            mean_default < 0.008,
            "default params: mean hole error {mean_default}"
        );
        // With a weak prior the views place every hole.
        let weak = RefineParams {
            w_smooth: 0.2,
            ..RefineParams::default()
        };
        let r = run(&s, &init, &obs, &weak);
        let mut max_err: f64 = 0.0;
        let mut sum = 0.0;
        for &(f, j) in &holes {
            assert!(r.track.has(f, j), "({f}, {j}) not filled");
            let e = dist(&r.track, &s.gt, f, j);
            max_err = max_err.max(e);
            sum += e;
        }
        let e_paw = (100..112)
            .map(|f| dist(&r.track, &s.gt, f, 16))
            .fold(0.0, f64::max);
        let e_nose = (300..304)
            .map(|f| dist(&r.track, &s.gt, f, 4))
            .fold(0.0, f64::max);
        println!(
            "{} filled points: mean error {:.2} mm, max {:.2} mm (one-view paw max {:.2} mm, no-view nose max {:.2} mm)",
            holes.len(),
            sum / holes.len() as f64 * 1e3,
            max_err * 1e3,
            e_paw * 1e3,
            e_nose * 1e3
        );
        assert!(max_err < 0.03, "{max_err}");
        assert!(r.track.error[[302, 4]].is_nan());
        assert_eq!(r.track.n_views[[302, 4]], 0);
    }

    #[test]
    fn refine_leaves_unsupported_frames_nan() {
        // Frames with no data at all, far from any, stay NaN; near ones are filled.
        let s = scene(200, 4);
        let mut init = s.init.clone();
        let mut obs = s.obs.clone();
        for f in 0..80 {
            for j in 0..20 {
                for a in 0..3 {
                    init.points[[f, j, a]] = f32::NAN;
                }
                for o in obs.iter_mut() {
                    o[[f, j, 0]] = f32::NAN;
                }
            }
        }
        let r = run(&s, &init, &obs, &RefineParams::default());
        for f in 0..80 {
            for j in 0..20 {
                assert!(!r.track.has(f, j), "({f}, {j})");
            }
        }
        for f in 80..200 {
            for j in 0..20 {
                assert!(r.track.has(f, j));
            }
        }
    }
}
