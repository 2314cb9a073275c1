//! Stage `bundle`: bundle adjustment of a calibration from multi-view correspondences
//! (`ipet calibrate refine <calibration.toml> <points2d.npz>`).
//!
//! Input: a calibration and a `(C, N, 2)` array of pixel positions of `N` points in the `C`
//! cameras (NaN where a camera did not see the point; rows in calibration order). Output: the
//! refined calibration and a [`BundleReport`].
//!
//! # Method
//!
//! Rounds with progressive outlier thresholds ([`BundleParams::thresholds_px`], by default
//! `[60, 30, 15, 10]` px). At the start of every round each point is re-triangulated with the
//! current cameras by [`crate::robust::triangulate_robust`] at the round's threshold: views
//! that reproject further than the threshold are dropped, and points left with fewer than
//! [`BundleParams::min_views`] views sit the round out. The round then runs
//! Levenberg-Marquardt on the robust cost `sum s^2 rho(|r|^2 / s^2)` ([`Loss`]) over the
//! per-camera parameters and all the round's 3D points jointly:
//!
//! - **Iteratively reweighted**: each iteration linearises the pixel residuals `r` and weights
//!   each observation by `rho'(|r|^2 / s^2)`, so the normal equations carry the gradient of
//!   the robust cost (for these concave losses this is also what Ceres does). Residuals beyond
//!   10^4 px and views behind their camera cost a constant and weigh nothing.
//! - **Analytic Jacobians** ([`projection_jacobians`], checked against finite differences in
//!   the tests). A camera is parameterised by a rotation about its own centre,
//!   `R <- exp([w]x) R`, and its centre `C` (`t = -R C`), which keeps rotation and position
//!   decoupled and the problem close to linear; optionally the focal length (`fx += df`, with
//!   `fy` and the skew scaled alike) and `k1`, `k2`.
//! - **Schur complement**: every point's 3x3 block is eliminated (rayon over chunks of points,
//!   partial sums added in a fixed order, so results do not depend on the thread count) into
//!   the dense reduced camera system (6-9 parameters per camera, about 100 unknowns for 12
//!   cameras), which is solved by Cholesky; the point updates follow by back-substitution.
//!   Marquardt damping `lambda * diag` applies to the camera and the point blocks.
//! - A step is kept if it lowers the robust cost; `lambda` follows Nielsen's rule on the ratio
//!   of the actual to the predicted decrease. A round ends after
//!   [`BundleParams::max_iterations`] iterations, or when a kept step lowers the cost by less
//!   than `1e-4` (relative; `1e-5` in the last round).
//! - **Re-localisation** ([`BundleParams::relocalise`]): before every round but the first, each
//!   camera is checked against the points the other cameras triangulate; a camera that
//!   reprojects fewer than half of them within the round's threshold gets a fresh pose by
//!   RANSAC over six-point DLT resections plus Gauss-Newton (`relocalise.rs`; the samples come
//!   from a `ChaCha8Rng` per camera), kept if it explains at least twice as many. Local
//!   optimisation cannot repair a camera that is tens of degrees off (camera 5 of the
//!   `mouse-outdoor` fixture is 111 degrees off). With re-localisation on, the first round
//!   refines the extrinsics only, so that no intrinsics are bent to fit a lost camera.
//!
//! # Gauge
//!
//! Reprojection errors do not change under a similarity transform of the world (7 degrees of
//! freedom: rotation, translation, scale; the scale stays free even with only the extrinsics
//! refined). Within a round, a penalty on the flat directions of the reduced camera system
//! keeps the steps out of them; after every round the gauge is restored exactly:
//!
//! - `fix_first_camera = true`: camera 0's rotation and centre are not parameters (its
//!   intrinsics are, if refined), which fixes rotation and translation; the scale is fixed by
//!   rescaling the rig about camera 0's centre so that the distance between the centres of
//!   cameras 0 and 1 stays that of the input.
//! - `fix_first_camera = false`: every camera moves; after each round the rig is mapped by the
//!   similarity (Umeyama) that best aligns the new camera centres onto the input ones, so the
//!   centroid, mean orientation and spread of the centres stay those of the input.
//!
//! # Quality figures
//!
//! [`reprojection_median`] is the "plain triangulation" number: every point seen by at least
//! two cameras is triangulated from all its views (DLT + Gauss-Newton polish, no outlier
//! rejection) and the median is taken over all per-observation pixel errors.
//! [`reprojection_median_per_point`] is aniposelib's `average_error(median=True)` definition
//! (median over points of the mean over the point's views). [`BundleReport`] gives the former
//! before and after.

use crate::dlt::{dlt, observe, polish, reprojection_errors, Obs};
use crate::robust::{triangulate_robust, RobustParams};
use crate::TriError;
use ipet_core::camera::{rodrigues, rodrigues_inv};
use ipet_core::{Calibration, Camera};
use nalgebra::{
    DMatrix, DVector, Dyn, Matrix2, Matrix2x3, Matrix3, OMatrix, SMatrix, SVector, Vector2,
    Vector3, U2,
};
use ndarray::ArrayView3;
use rayon::prelude::*;
use std::time::Instant;

mod relocalise;

/// Robust loss on an observation's pixel residual `r`, with scale `s` (pixels): the cost is
/// `s^2 rho(|r|^2 / s^2)`. All three are quadratic for `|r| << s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    /// `rho(z) = z` for `z <= 1`, `2 sqrt(z) - 1` above: linear tails. Scale in pixels.
    Huber(f64),
    /// `rho(z) = ln(1 + z)`: strongly redescending influence. Scale in pixels.
    Cauchy(f64),
    /// `rho(z) = 2 (sqrt(1 + z) - 1)`: smooth Huber. Scale in pixels.
    SoftL1(f64),
}

impl Loss {
    /// The scale `s` in pixels (at least `1e-9`).
    pub fn scale_px(&self) -> f64 {
        match *self {
            Loss::Huber(s) | Loss::Cauchy(s) | Loss::SoftL1(s) => s.abs().max(1e-9),
        }
    }

    /// Cost `s^2 rho(z)` (px^2) and IRLS weight `rho'(z)` of a squared residual norm `e2`
    /// (px^2), `z = e2 / s^2`.
    pub fn evaluate(&self, e2: f64) -> (f64, f64) {
        let s2 = self.scale_px().powi(2);
        let z = e2 / s2;
        match self {
            Loss::Huber(_) => {
                if z <= 1.0 {
                    (e2, 1.0)
                } else {
                    let sz = z.sqrt();
                    (s2 * (2.0 * sz - 1.0), 1.0 / sz)
                }
            }
            Loss::Cauchy(_) => (s2 * z.ln_1p(), 1.0 / (1.0 + z)),
            Loss::SoftL1(_) => {
                let q = (1.0 + z).sqrt();
                (s2 * 2.0 * (q - 1.0), 1.0 / q)
            }
        }
    }
}

/// Parameters of [`bundle_adjust`].
#[derive(Debug, Clone, PartialEq)]
pub struct BundleParams {
    /// Refine each camera's focal length (`fx`, with `fy` and the skew scaled alike).
    /// Default false.
    pub refine_focal: bool,
    /// Refine each camera's radial distortion `k1`, `k2`. Default false.
    pub refine_k12: bool,
    /// Robust loss and its scale (pixels). Default `Cauchy(5.0)`.
    pub loss: Loss,
    /// Progressive outlier thresholds (pixels), one round each: at the start of a round the
    /// views of a point reprojecting further than the threshold are dropped (and points left
    /// with fewer than `min_views` views), then the round optimises. Empty: one round with
    /// every view of every point. Default `[60, 30, 15, 10]`.
    pub thresholds_px: Vec<f64>,
    /// Most Levenberg-Marquardt iterations per round. Default 20.
    pub max_iterations: usize,
    /// Gauge: keep camera 0's extrinsics and the distance between the centres of cameras 0
    /// and 1 (see the module documentation). Default true.
    pub fix_first_camera: bool,
    /// Fewest views a point needs to take part (at least 2). Default 2.
    pub min_views: usize,
    /// Before every round but the first, re-localise grossly wrong cameras from the points
    /// the other cameras triangulate (RANSAC + DLT resection; see the module documentation
    /// and [`BundleReport::relocalised`]). Local optimisation cannot recover a camera that is
    /// tens of degrees off. Camera 0 is not re-localised while it fixes the gauge. Default true.
    pub relocalise: bool,
}

impl Default for BundleParams {
    fn default() -> Self {
        Self {
            refine_focal: false,
            refine_k12: false,
            loss: Loss::Cauchy(5.0),
            thresholds_px: vec![60.0, 30.0, 15.0, 10.0],
            max_iterations: 20,
            fix_first_camera: true,
            min_views: 2,
            relocalise: true,
        }
    }
}

/// What [`bundle_adjust`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct BundleReport {
    /// Points seen by at least `max(2, min_views)` cameras.
    pub points: usize,
    /// Points used in the last round.
    pub points_used: usize,
    /// [`reprojection_median`] of the input calibration over all points (px).
    pub median_before_px: f64,
    /// [`reprojection_median`] of the refined calibration over all points (px).
    pub median_after_px: f64,
    /// Mean of the per-observation errors behind `median_after_px` that are within the last
    /// threshold (px): the inliers' mean (outliers reach 10^20 px, which no mean survives).
    pub mean_after_px: f64,
    /// 90th percentile of the per-observation errors behind `median_after_px` (px).
    pub p90_after_px: f64,
    /// Levenberg-Marquardt iterations over all rounds.
    pub iterations: usize,
    /// Wall time of [`bundle_adjust`] (s).
    pub seconds: f64,
    /// Per round: threshold (px), points used, median per-observation error of those points
    /// at the end of the round (px).
    pub per_round: Vec<(f64, usize, f64)>,
    /// Names of the cameras whose pose was estimated afresh ([`BundleParams::relocalise`]).
    pub relocalised: Vec<String>,
}

/// Largest number of parameters per camera (6 extrinsics, focal, k1, k2).
pub const MAX_CAMERA_PARAMS: usize = 9;

/// Relative cost decrease of a kept step below which a round has converged: intermediate
/// rounds (their points are re-selected anyway) and the last round.
const FTOL_ROUND: f64 = 1e-4;
const FTOL_LAST: f64 = 1e-5;

/// Points per parallel work unit.
const CHUNK: usize = 2048;

/// Residuals beyond this many pixels, and observations behind their camera, all cost as much
/// as this error and have weight zero: the cost stays continuous where a point crosses a
/// camera's image plane (its projection diverging there).
const CAP_PX: f64 = 1e4;

/// Number of parameters per camera for the given refinement flags.
pub fn camera_param_count(refine_focal: bool, refine_k12: bool) -> usize {
    6 + usize::from(refine_focal) + 2 * usize::from(refine_k12)
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Projection and Jacobians with `N = camera_param_count(focal, k12)` camera parameters.
#[inline]
fn jac<const N: usize>(
    cam: &Camera,
    x: &Vector3<f64>,
    focal: bool,
    k12: bool,
) -> Option<(Vector2<f64>, SMatrix<f64, 2, N>, Matrix2x3<f64>)> {
    let r = cam.rotation();
    let c = r * x + cam.tvec;
    if c.z <= 1e-12 {
        return None;
    }
    let iz = 1.0 / c.z;
    let n = Vector2::new(c.x * iz, c.y * iz);
    let d = cam.distort_normalized(n);
    let (fx, s, fy) = (cam.k[(0, 0)], cam.k[(0, 1)], cam.k[(1, 1)]);
    let px = Vector2::new(fx * d.x + s * d.y + cam.k[(0, 2)], fy * d.y + cam.k[(1, 2)]);
    let dn_dc = Matrix2x3::new(iz, 0.0, -c.x * iz * iz, 0.0, iz, -c.y * iz * iz);
    let kk = Matrix2::new(fx, s, 0.0, fy);
    let a = kk * cam.distort_jacobian(n) * dn_dc;
    let dp = a * r;
    let mut jc = SMatrix::<f64, 2, N>::zeros();
    // c(w, C) = exp([w]x) R (x - C)  =>  dc/dw = -[c]x, dc/dC = -R.
    let jw = -(a * skew(&c));
    for row in 0..2 {
        for col in 0..3 {
            jc[(row, col)] = jw[(row, col)];
            jc[(row, col + 3)] = -dp[(row, col)];
        }
    }
    let mut col = 6;
    if focal && col < N {
        jc[(0, col)] = (fx * d.x + s * d.y) / fx;
        jc[(1, col)] = fy * d.y / fx;
        col += 1;
    }
    if k12 && col + 1 < N {
        let r2 = n.norm_squared();
        let v1 = kk * (n * r2);
        let v2 = v1 * r2;
        jc[(0, col)] = v1.x;
        jc[(1, col)] = v1.y;
        jc[(0, col + 1)] = v2.x;
        jc[(1, col + 1)] = v2.y;
    }
    Some((px, jc, dp))
}

/// A projection and its Jacobians ([`projection_jacobians`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectionJacobians {
    /// Projected pixel.
    pub px: Vector2<f64>,
    /// d pixel / d camera update, 2 x [`camera_param_count`]: `[w (3, rad), dC (3, world
    /// units), df (px, if refine_focal), dk1, dk2 (if refine_k12)]` as applied by
    /// [`apply_camera_update`].
    pub d_camera: OMatrix<f64, U2, Dyn>,
    /// d pixel / d world point (px per world unit).
    pub d_point: Matrix2x3<f64>,
}

/// Projection of world point `x` by `cam` with its Jacobians with respect to the camera's
/// update parameters and the point. `None` for a point behind the camera.
pub fn projection_jacobians(
    cam: &Camera,
    x: &Vector3<f64>,
    refine_focal: bool,
    refine_k12: bool,
) -> Option<ProjectionJacobians> {
    let (px, jc, d_point) = jac::<MAX_CAMERA_PARAMS>(cam, x, refine_focal, refine_k12)?;
    let n = camera_param_count(refine_focal, refine_k12);
    // With fewer flags the columns are packed to the left; copy the used ones.
    let mut d_camera = OMatrix::<f64, U2, Dyn>::zeros(n);
    for col in 0..n {
        d_camera[(0, col)] = jc[(0, col)];
        d_camera[(1, col)] = jc[(1, col)];
    }
    Some(ProjectionJacobians {
        px,
        d_camera,
        d_point,
    })
}

/// Apply an update `delta` (laid out as in [`projection_jacobians`]; missing trailing entries
/// count as zero) to a camera: `R <- exp([w]x) R` (a rotation about the camera centre),
/// centre `C <- C + dC` (so `t <- -R C`), `fx <- fx + df` with `fy` and
/// the skew scaled by the same factor (kept within a factor 2 per step), `k1 += dk1`,
/// `k2 += dk2`.
pub fn apply_camera_update(cam: &mut Camera, delta: &[f64], refine_focal: bool, refine_k12: bool) {
    let at = |i: usize| delta.get(i).copied().unwrap_or(0.0);
    let w = Vector3::new(at(0), at(1), at(2));
    let centre = cam.center() + Vector3::new(at(3), at(4), at(5));
    let rvec = rodrigues_inv(&(rodrigues(&w) * cam.rotation()));
    let rot = rodrigues(&rvec);
    cam.set_extrinsics(rvec, -(rot * centre));
    let mut col = 6;
    if refine_focal {
        let fx = cam.k[(0, 0)];
        let g = ((fx + at(col)) / fx).clamp(0.5, 2.0);
        cam.k[(0, 0)] *= g;
        cam.k[(0, 1)] *= g;
        cam.k[(1, 1)] *= g;
        col += 1;
    }
    if refine_k12 {
        cam.dist[0] += at(col);
        cam.dist[1] += at(col + 1);
    }
}

/// The observations of the points: compressed rows, cameras ascending within a point.
#[derive(Debug, Clone, Default)]
struct Tracks {
    /// `ptr[i]..ptr[i + 1]` are point `i`'s observations.
    ptr: Vec<usize>,
    cam: Vec<usize>,
    px: Vec<Vector2<f64>>,
}

impl Tracks {
    fn len(&self) -> usize {
        self.ptr.len().saturating_sub(1)
    }

    fn range(&self, i: usize) -> std::ops::Range<usize> {
        self.ptr[i]..self.ptr[i + 1]
    }

    /// Every point with at least `min_views` finite observations.
    fn from_array(p2d: &ArrayView3<f64>, min_views: usize) -> Self {
        let (nc, np) = (p2d.shape()[0], p2d.shape()[1]);
        let mut t = Tracks {
            ptr: vec![0],
            ..Default::default()
        };
        for i in 0..np {
            let start = t.cam.len();
            for c in 0..nc {
                let (u, v) = (p2d[[c, i, 0]], p2d[[c, i, 1]]);
                if u.is_finite() && v.is_finite() {
                    t.cam.push(c);
                    t.px.push(Vector2::new(u, v));
                }
            }
            if t.cam.len() - start >= min_views {
                t.ptr.push(t.cam.len());
            } else {
                t.cam.truncate(start);
                t.px.truncate(start);
            }
        }
        t
    }
}

fn median_of(v: &mut [f64]) -> f64 {
    quantile_of(v, 0.5)
}

/// Quantile by selection, interpolating linearly between order statistics (numpy's default).
fn quantile_of(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let n = v.len();
    let pos = q * (n - 1) as f64;
    let lo = pos.floor() as usize;
    let frac = pos - lo as f64;
    let (_, &mut a, rest) = v.select_nth_unstable_by(lo, f64::total_cmp);
    if frac == 0.0 || rest.is_empty() {
        return a;
    }
    let b = rest.iter().copied().fold(f64::INFINITY, f64::min);
    a + frac * (b - a)
}

/// Per-observation errors of plain triangulation (see [`reprojection_median`]); infinite for
/// a point behind a camera or not triangulable.
fn plain_errors(cams: &[Camera], tracks: &Tracks) -> Vec<f64> {
    (0..tracks.len())
        .into_par_iter()
        .flat_map_iter(|i| {
            let r = tracks.range(i);
            let obs: Vec<Obs> = r
                .clone()
                .filter_map(|k| observe(&cams[tracks.cam[k]], tracks.cam[k], tracks.px[k], 1.0))
                .collect();
            let errs = if obs.len() == r.len() {
                dlt(cams, &obs).map(|x0| {
                    let (x, _) = polish(cams, &obs, x0, 3);
                    reprojection_errors(cams, &obs, &x)
                })
            } else {
                None
            };
            errs.unwrap_or_else(|| vec![f64::INFINITY; r.len()])
        })
        .collect()
}

/// Median over points of the mean reprojection error over each point's views (px), with the
/// triangulation of [`reprojection_median`]: the definition of aniposelib's
/// `CameraGroup.average_error(p2d, median=True)`. NaN as for [`reprojection_median`].
pub fn reprojection_median_per_point(calib: &Calibration, p2d: ArrayView3<f64>) -> f64 {
    if p2d.shape()[0] != calib.len() || p2d.shape()[2] != 2 {
        return f64::NAN;
    }
    let tracks = Tracks::from_array(&p2d, 2);
    let errs = plain_errors(&calib.cameras, &tracks);
    let mut means: Vec<f64> = (0..tracks.len())
        .map(|i| {
            let r = tracks.range(i);
            let n = r.len() as f64;
            errs[r].iter().sum::<f64>() / n
        })
        .collect();
    median_of(&mut means)
}

/// Median per-observation reprojection error (px) of plain triangulation: every point seen by
/// at least two cameras is triangulated from all its views (DLT + Gauss-Newton polish, in
/// parallel) and reprojected into them. Points behind a camera count as infinite errors. NaN
/// if `p2d` is not `(C, N, 2)` with `C` the number of cameras, or no point has two views.
pub fn reprojection_median(calib: &Calibration, p2d: ArrayView3<f64>) -> f64 {
    if p2d.shape()[0] != calib.len() || p2d.shape()[2] != 2 {
        return f64::NAN;
    }
    let tracks = Tracks::from_array(&p2d, 2);
    median_of(&mut plain_errors(&calib.cameras, &tracks))
}

/// Global indices of the free camera parameters.
#[derive(Debug, Clone)]
struct Index {
    /// First free slot per camera (6 for a fixed camera 0, else 0).
    first: Vec<usize>,
    /// Global index of slot `first[j]` of camera `j`.
    base: Vec<usize>,
    /// Number of unknowns.
    m: usize,
}

impl Index {
    fn new(ncams: usize, n: usize, fix_first: bool) -> Self {
        let mut first = vec![0; ncams];
        let mut base = vec![0; ncams];
        let mut m = 0;
        for j in 0..ncams {
            first[j] = if fix_first && j == 0 { 6 } else { 0 };
            base[j] = m;
            m += n - first[j];
        }
        Self { first, base, m }
    }

    /// The camera-parameter directions along which the cost is exactly flat (the gauge),
    /// normalised: with camera 0 fixed, scaling the rig about its centre; otherwise a
    /// rotation (3), translation (3) and scaling (1) of the world.
    fn gauge_directions(&self, cams: &[Camera], n: usize) -> Vec<DVector<f64>> {
        // Per camera (w, dC) of an infinitesimal world motion X' = X + [psi]x X + tau + sigma X:
        // R' = R (I - [psi]x) so w = -R psi; dC = psi x C + tau + sigma C.
        let mut dirs: Vec<Vec<[f64; 6]>> = Vec::new();
        let fixed = self.first.first().is_some_and(|&f| f >= 6);
        if fixed {
            // Scaling about camera 0's centre c0: tau = -sigma c0.
            let c0 = cams[0].center();
            dirs.push(
                cams.iter()
                    .map(|c| {
                        let dc = c.center() - c0;
                        [0.0, 0.0, 0.0, dc.x, dc.y, dc.z]
                    })
                    .collect(),
            );
        } else {
            for k in 0..3 {
                let e = Vector3::ith(k, 1.0);
                dirs.push(
                    cams.iter()
                        .map(|c| {
                            let w = -(c.rotation() * e);
                            let dc = e.cross(&c.center());
                            [w.x, w.y, w.z, dc.x, dc.y, dc.z]
                        })
                        .collect(),
                );
                dirs.push(
                    cams.iter()
                        .map(|_| [0.0, 0.0, 0.0, e.x, e.y, e.z])
                        .collect(),
                );
            }
            dirs.push(
                cams.iter()
                    .map(|c| {
                        let dc = c.center();
                        [0.0, 0.0, 0.0, dc.x, dc.y, dc.z]
                    })
                    .collect(),
            );
        }
        dirs.into_iter()
            .filter_map(|d| {
                let mut v = DVector::<f64>::zeros(self.m);
                for (j, dj) in d.iter().enumerate() {
                    for (p, &val) in dj.iter().enumerate().take(n.min(6)).skip(self.first[j]) {
                        v[self.base[j] + p - self.first[j]] = val;
                    }
                }
                let norm = v.norm();
                (norm > 1e-12).then(|| v / norm)
            })
            .collect()
    }

    /// Per-camera update vectors (zeros at fixed slots) from the global solution.
    fn split(&self, n: usize, dc: &DVector<f64>) -> Vec<[f64; MAX_CAMERA_PARAMS]> {
        (0..self.first.len())
            .map(|j| {
                let mut d = [0.0; MAX_CAMERA_PARAMS];
                for (p, slot) in d.iter_mut().enumerate().take(n).skip(self.first[j]) {
                    *slot = dc[self.base[j] + p - self.first[j]];
                }
                d
            })
            .collect()
    }
}

/// One observation's share of the normal equations.
struct ObsLin<const N: usize> {
    /// Camera index.
    cam: usize,
    /// `W = Jc^T w Jp`.
    w: SMatrix<f64, N, 3>,
    /// `Jc^T w r`.
    g: SVector<f64, N>,
    /// `Jc^T w Jc`.
    u: SMatrix<f64, N, N>,
}

/// The linearisation of one point's observations, reused from point to point (no allocation
/// per point).
struct PointLin<const N: usize> {
    /// Per valid observation.
    obs: Vec<ObsLin<N>>,
    /// Scratch: `W_k V*^-1` per observation.
    ys: Vec<SMatrix<f64, N, 3>>,
    /// Damped point block, inverted.
    vinv: Matrix3<f64>,
    /// Diagonal of the undamped point block (the damping's scale).
    vdiag: Vector3<f64>,
    /// `Jp^T w r` summed.
    gp: Vector3<f64>,
    /// Robust cost at the linearisation point.
    cost: f64,
}

impl<const N: usize> PointLin<N> {
    fn new() -> Self {
        Self {
            obs: Vec::with_capacity(16),
            ys: Vec::with_capacity(16),
            vinv: Matrix3::zeros(),
            vdiag: Vector3::zeros(),
            gp: Vector3::zeros(),
            cost: 0.0,
        }
    }
}

/// Per-chunk sums of the reduced system.
struct Acc {
    /// Row-major `m x m`, upper triangle.
    s: Vec<f64>,
    b: Vec<f64>,
    /// Camera part of the gradient (before elimination).
    g: Vec<f64>,
    du: Vec<f64>,
    cost: f64,
}

struct Lm<'a> {
    tracks: &'a Tracks,
    loss: Loss,
    focal: bool,
    k12: bool,
    index: Index,
}

impl Lm<'_> {
    fn behind_cost(&self) -> f64 {
        self.loss.evaluate(CAP_PX * CAP_PX).0
    }

    /// Cost and weight of a squared residual, capped at [`CAP_PX`].
    fn evaluate(&self, e2: f64) -> (f64, f64) {
        if e2 < CAP_PX * CAP_PX {
            self.loss.evaluate(e2)
        } else {
            (self.behind_cost(), 0.0)
        }
    }

    /// Weight of a squared residual, zero beyond [`CAP_PX`].
    fn weight(&self, e2: f64) -> f64 {
        if e2 < CAP_PX * CAP_PX {
            self.loss.evaluate(e2).1
        } else {
            0.0
        }
    }

    /// Robust cost of point `i` at `x`.
    fn point_cost(&self, cams: &[Camera], i: usize, x: &Vector3<f64>) -> f64 {
        self.tracks
            .range(i)
            .map(|k| match cams[self.tracks.cam[k]].project(x) {
                Some(p) => self.evaluate((p - self.tracks.px[k]).norm_squared()).0,
                None => self.behind_cost(),
            })
            .sum()
    }

    /// Linearise point `i` at `x` with damping `lambda` into `lin`. False if fewer than two
    /// views are in front of their cameras or the point block is singular; such a point is
    /// held still.
    fn linearise<const N: usize>(
        &self,
        cams: &[Camera],
        i: usize,
        x: &Vector3<f64>,
        lambda: f64,
        want_cost: bool,
        lin: &mut PointLin<N>,
    ) -> bool {
        let mut v = Matrix3::<f64>::zeros();
        let mut gp = Vector3::<f64>::zeros();
        let mut cost = 0.0;
        let obs = &mut lin.obs;
        obs.clear();
        for k in self.tracks.range(i) {
            let j = self.tracks.cam[k];
            let Some((px, jc, jp)) = jac::<N>(&cams[j], x, self.focal, self.k12) else {
                cost += self.behind_cost();
                continue;
            };
            let r = px - self.tracks.px[k];
            let e2 = r.norm_squared();
            let w = self.weight(e2);
            if want_cost {
                cost += self.evaluate(e2).0;
            }
            let jpw = jp.transpose() * w;
            v += jpw * jp;
            gp += jpw * r;
            let jcw = jc.transpose() * w;
            obs.push(ObsLin {
                cam: j,
                w: jcw * jp,
                g: jcw * r,
                u: jcw * jc,
            });
        }
        if obs.len() < 2 {
            return false;
        }
        let vdiag = v.diagonal().map(|d| d.max(1e-12));
        let mut vd = v;
        for a in 0..3 {
            vd[(a, a)] += lambda * vdiag[a];
        }
        let Some(vinv) = vd.try_inverse() else {
            return false;
        };
        lin.vinv = vinv;
        lin.vdiag = vdiag;
        lin.gp = gp;
        lin.cost = cost;
        true
    }

    /// Reduced camera system at the current state: `S` (damped points eliminated, camera
    /// blocks not yet damped), right-hand side `b`, and the sums behind them.
    fn reduced<const N: usize>(
        &self,
        cams: &[Camera],
        xs: &[Vector3<f64>],
        lambda: f64,
        want_cost: bool,
    ) -> (DMatrix<f64>, DVector<f64>, Acc) {
        let m = self.index.m;
        let np = xs.len();
        let nchunks = np.div_ceil(CHUNK);
        let zero = || Acc {
            s: vec![0.0; m * m],
            b: vec![0.0; m],
            g: vec![0.0; m],
            du: vec![0.0; m],
            cost: 0.0,
        };
        // Chunk sums are added in chunk order, so the result does not depend on scheduling.
        let parts: Vec<Acc> = (0..nchunks)
            .into_par_iter()
            .map(|ch| {
                let mut acc = zero();
                let mut lin = PointLin::<N>::new();
                let start = ch * CHUNK;
                for (k, x) in xs[start..(start + CHUNK).min(np)].iter().enumerate() {
                    if self.linearise::<N>(cams, start + k, x, lambda, want_cost, &mut lin) {
                        acc.cost += lin.cost;
                        self.accumulate(&mut lin, &mut acc);
                    } else if want_cost {
                        acc.cost += self.point_cost(cams, start + k, x);
                    }
                }
                acc
            })
            .collect();
        let mut acc = zero();
        for b in &parts {
            acc.s.iter_mut().zip(&b.s).for_each(|(x, y)| *x += y);
            acc.b.iter_mut().zip(&b.b).for_each(|(x, y)| *x += y);
            acc.g.iter_mut().zip(&b.g).for_each(|(x, y)| *x += y);
            acc.du.iter_mut().zip(&b.du).for_each(|(x, y)| *x += y);
            acc.cost += b.cost;
        }
        // Mirror the upper triangle.
        for r in 0..m {
            for c in 0..r {
                acc.s[r * m + c] = acc.s[c * m + r];
            }
        }
        let s = DMatrix::from_row_slice(m, m, &acc.s);
        let b = DVector::from_vec(std::mem::take(&mut acc.b));
        (s, b, acc)
    }

    /// Add one point's Schur contribution to the upper triangle of `s` (row-major) and to `b`.
    fn accumulate<const N: usize>(&self, lin: &mut PointLin<N>, acc: &mut Acc) {
        let m = self.index.m;
        let (s, b) = (&mut acc.s, &mut acc.b);
        lin.ys.clear();
        let vinv = lin.vinv;
        lin.ys.extend(lin.obs.iter().map(|o| o.w * vinv));
        let ys = &lin.ys;
        for (ka, oa) in lin.obs.iter().enumerate() {
            let ja = oa.cam;
            let (fa, ba) = (self.index.first[ja], self.index.base[ja]);
            let ga = oa.g - ys[ka] * lin.gp;
            for p in fa..N {
                b[ba + p - fa] += ga[p];
                acc.g[ba + p - fa] += oa.g[p];
                acc.du[ba + p - fa] += oa.u[(p, p)];
            }
            for (kb, ob) in lin.obs.iter().enumerate().skip(ka) {
                let jb = ob.cam;
                let (fb, bb) = (self.index.first[jb], self.index.base[jb]);
                let mut blk = -(ys[ka] * ob.w.transpose());
                if kb == ka {
                    blk += oa.u;
                }
                // Cameras ascend within a point, so (ja, jb) lies in the upper triangle.
                for p in fa..N {
                    let row = (ba + p - fa) * m + bb;
                    let q0 = if kb == ka { p } else { fb };
                    for q in q0..N {
                        s[row + q - fb] += blk[(p, q)];
                    }
                }
            }
        }
    }

    /// Trial step: new cameras and points, their robust cost, and the points' part of the
    /// decrease predicted by the linear model, `sum(-2 gp.dX + 2 lambda dX.diag(V).dX)`.
    fn trial<const N: usize>(
        &self,
        cams: &[Camera],
        xs: &[Vector3<f64>],
        lambda: f64,
        dc: &DVector<f64>,
    ) -> (Vec<Camera>, Vec<Vector3<f64>>, f64, f64) {
        let deltas = self.index.split(N, dc);
        let mut new_cams = cams.to_vec();
        for (cam, d) in new_cams.iter_mut().zip(&deltas) {
            apply_camera_update(cam, d, self.focal, self.k12);
        }
        let res: Vec<(Vector3<f64>, f64, f64)> = (0..xs.len())
            .into_par_iter()
            .with_min_len(256)
            .map_init(PointLin::<N>::new, |lin, i| {
                let (x, pred) = if self.linearise::<N>(cams, i, &xs[i], lambda, false, lin) {
                    let mut rhs = lin.gp;
                    for o in &lin.obs {
                        let d = SVector::<f64, N>::from_column_slice(&deltas[o.cam][..N]);
                        rhs += o.w.transpose() * d;
                    }
                    let dx = -(lin.vinv * rhs);
                    let damp = dx.component_mul(&lin.vdiag).dot(&dx);
                    (xs[i] + dx, 2.0 * (lambda * damp - lin.gp.dot(&dx)))
                } else {
                    (xs[i], 0.0)
                };
                (x, self.point_cost(&new_cams, i, &x), pred)
            })
            .collect();
        let cost = res.iter().map(|r| r.1).sum();
        let pred = res.iter().map(|r| r.2).sum();
        (new_cams, res.into_iter().map(|r| r.0).collect(), cost, pred)
    }

    /// One round of Levenberg-Marquardt; returns the iterations done.
    fn run<const N: usize>(
        &self,
        cams: &mut Vec<Camera>,
        xs: &mut Vec<Vector3<f64>>,
        max_iterations: usize,
        ftol: f64,
        iter_offset: usize,
        progress: &dyn Fn(usize, f64),
    ) -> usize {
        let nobs = self.tracks.cam.len().max(1) as f64;
        let mut lambda = 1e-4;
        let mut nu = 2.0;
        let mut it = 0;
        // The cost at the current state: from the first linearisation, then from kept steps.
        let mut cost = f64::NAN;
        while it < max_iterations {
            it += 1;
            let gauge = self.index.gauge_directions(cams, N);
            let (mut s, b, acc) = self.reduced::<N>(cams, xs, lambda, cost.is_nan());
            if cost.is_nan() {
                cost = acc.cost;
            }
            let du: Vec<f64> = acc.du.iter().map(|d| d.max(1e-9)).collect();
            for (a, d) in du.iter().enumerate() {
                s[(a, a)] += lambda * d;
            }
            // Gauge: a penalty on the flat directions keeps the step out of them (exactly so
            // without damping, as the reduced gradient is orthogonal to them).
            let kappa = s.trace() / s.nrows().max(1) as f64;
            for z in &gauge {
                s.ger(kappa, z, z, 1.0);
            }
            let Some(chol) = s.cholesky() else {
                lambda *= nu;
                nu *= 2.0;
                if lambda > 1e10 {
                    break;
                }
                continue;
            };
            let dc = -chol.solve(&b);
            let (nc, nx, new_cost, pred_points) = self.trial::<N>(cams, xs, lambda, &dc);
            let damp_c: f64 = dc.iter().zip(&du).map(|(d, u)| d * d * u).sum();
            let grad_c: f64 = dc.iter().zip(&acc.g).map(|(d, g)| d * g).sum();
            let pred = pred_points + 2.0 * (lambda * damp_c - grad_c);
            // Gain ratio of the actual to the predicted decrease (Nielsen's damping update).
            let rho = (cost - new_cost) / pred.max(1e-300);
            if new_cost.is_finite() && new_cost < cost {
                let old = cost;
                cost = new_cost;
                *cams = nc;
                *xs = nx;
                progress(iter_offset + it, (new_cost / nobs).sqrt());
                lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                lambda = lambda.max(1e-12);
                nu = 2.0;
                if (old - new_cost) <= ftol * old {
                    break;
                }
            } else {
                lambda *= nu;
                nu *= 2.0;
                if lambda > 1e10 {
                    break;
                }
            }
        }
        it
    }
}

/// Best similarity `(s, Q, T)` with `to ~ s Q from + T` (Umeyama); `None` if degenerate.
fn similarity(
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
) -> Option<(f64, Matrix3<f64>, Vector3<f64>)> {
    let n = from.len();
    if n < 3 || to.len() != n {
        return None;
    }
    let mf = from.iter().sum::<Vector3<f64>>() / n as f64;
    let mt = to.iter().sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::<f64>::zeros();
    let mut var = 0.0;
    for (a, b) in from.iter().zip(to) {
        cov += (b - mt) * (a - mf).transpose();
        var += (a - mf).norm_squared();
    }
    if var < 1e-18 {
        return None;
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let q = u * d * vt;
    let s = (svd.singular_values.component_mul(&d.diagonal())).sum() / var;
    if !(s.is_finite() && s > 0.0) {
        return None;
    }
    Some((s, q, mt - s * q * mf))
}

/// Move the world by `X' = s Q X + T` (cameras only; reprojection is unchanged).
fn transform_cameras(cams: &mut [Camera], s: f64, q: &Matrix3<f64>, t: &Vector3<f64>) {
    for cam in cams.iter_mut() {
        let r = cam.rotation() * q.transpose();
        let tvec = cam.tvec * s - r * t;
        cam.set_extrinsics(rodrigues_inv(&r), tvec);
    }
}

/// Fix the gauge after a round (see the module documentation).
fn fix_gauge(cams: &mut [Camera], initial: &[Camera], fix_first: bool) {
    if fix_first {
        if cams.len() < 2 {
            return;
        }
        let d0 = (initial[1].center() - initial[0].center()).norm();
        let c0 = cams[0].center();
        let d = (cams[1].center() - c0).norm();
        if d < 1e-12 || d0 < 1e-12 {
            return;
        }
        let s = d0 / d;
        // X' = c0 + s (X - c0): Q = I, T = (1 - s) c0; camera 0 is unchanged.
        transform_cameras(cams, s, &Matrix3::identity(), &(c0 * (1.0 - s)));
    } else {
        let from: Vec<Vector3<f64>> = cams.iter().map(Camera::center).collect();
        let to: Vec<Vector3<f64>> = initial.iter().map(Camera::center).collect();
        if let Some((s, q, t)) = similarity(&from, &to) {
            transform_cameras(cams, s, &q, &t);
        }
    }
}

/// Robust triangulation as used here: every view counts (unit weights), views beyond
/// `threshold` px are rejected; poorly conditioned points are kept (the cameras may still be
/// wrong) and two-view points need no minimum score.
fn robust_params(threshold: f64) -> RobustParams {
    RobustParams {
        threshold_px: threshold,
        min_score: 0.0,
        max_pairs: 45,
        reject: true,
        max_std_per_px: f64::INFINITY,
        two_view_min_score: 0.0,
    }
}

/// Every observation undistorted with its camera's intrinsics (unit weight); `None` where the
/// undistortion fails.
fn undistorted(cams: &[Camera], t: &Tracks) -> Vec<Option<Obs>> {
    (0..t.cam.len())
        .into_par_iter()
        .with_min_len(1024)
        .map(|k| observe(&cams[t.cam[k]], t.cam[k], t.px[k], 1.0))
        .collect()
}

/// Select and triangulate the points of a round: views within `threshold` px of the robust
/// point, points with at least `min_views` of them.
fn select(
    cams: &[Camera],
    all: &Tracks,
    obs_all: &[Option<Obs>],
    threshold: f64,
    min_views: usize,
) -> (Tracks, Vec<Vector3<f64>>) {
    let rp = robust_params(threshold);
    // Per point: the kept views (camera, pixel) and the triangulated point.
    type Picked = Option<(Vec<(usize, Vector2<f64>)>, Vector3<f64>)>;
    let picked: Vec<Picked> = (0..all.len())
        .into_par_iter()
        .map(|i| {
            let obs: Vec<Obs> = all.range(i).filter_map(|k| obs_all[k]).collect();
            let r = triangulate_robust(cams, &obs, &rp)?;
            let kept: Vec<(usize, Vector2<f64>)> = obs
                .iter()
                .zip(&r.inliers)
                .filter(|(_, &k)| k)
                .map(|(o, _)| (o.cam, o.px))
                .collect();
            (kept.len() >= min_views).then_some((kept, r.point.x))
        })
        .collect();
    let mut t = Tracks {
        ptr: vec![0],
        ..Default::default()
    };
    let mut xs = Vec::new();
    for (kept, x) in picked.into_iter().flatten() {
        for (c, p) in kept {
            t.cam.push(c);
            t.px.push(p);
        }
        t.ptr.push(t.cam.len());
        xs.push(x);
    }
    (t, xs)
}

/// Per-observation errors of the points at `xs` (infinite behind a camera).
fn fitted_errors(cams: &[Camera], t: &Tracks, xs: &[Vector3<f64>]) -> Vec<f64> {
    (0..t.len())
        .into_par_iter()
        .flat_map_iter(|i| {
            t.range(i).map(move |k| {
                cams[t.cam[k]]
                    .project(&xs[i])
                    .map(|p| (p - t.px[k]).norm())
                    .unwrap_or(f64::INFINITY)
            })
        })
        .collect()
}

/// Bundle adjustment of `calib` from the correspondences `p2d` (`(C, N, 2)` pixels, NaN where
/// unseen, rows in calibration order); see the module documentation for the method and the
/// gauge. `progress(iteration, robust_rms_px)` is called after every kept Levenberg-Marquardt
/// step with the running iteration count and `sqrt(robust cost / observations)` of the round
/// (pixels; the RMS error where all residuals are well below the loss scale).
///
/// Errors: `p2d` of the wrong shape, fewer than two cameras, or a round left with fewer
/// points than needed to constrain the cameras (the calibration is too far off for that
/// threshold: start the thresholds higher).
pub fn bundle_adjust(
    calib: &Calibration,
    p2d: ArrayView3<f64>,
    params: &BundleParams,
    progress: &dyn Fn(usize, f64),
) -> Result<(Calibration, BundleReport), TriError> {
    let t0 = Instant::now();
    let nc = calib.len();
    if nc < 2 {
        return Err(TriError::Invalid(format!(
            "bundle adjustment needs at least two cameras, the calibration has {nc}"
        )));
    }
    let shape = p2d.shape();
    if shape[0] != nc || shape[2] != 2 {
        return Err(TriError::Invalid(format!(
            "points2d: shape {shape:?} does not match (cameras = {nc}, points, 2); give one row \
             per camera in calibration order"
        )));
    }
    let min_views = params.min_views.max(2);
    let all = Tracks::from_array(&p2d, min_views);
    let initial = calib.cameras.clone();
    let two = Tracks::from_array(&p2d, 2);
    let need0 = (Index::new(
        nc,
        camera_param_count(params.refine_focal, params.refine_k12),
        params.fix_first_camera,
    )
    .m / 2)
        .max(10);
    if all.len() < need0 {
        // not a calibration problem: the points themselves are not seen often enough
        return Err(TriError::Invalid(format!(
            "points2d: only {} points are seen by at least {min_views} cameras, need at least {need0} to constrain {nc} cameras; give correspondences that two or more cameras see",
            all.len()
        )));
    }
    let before = median_of(&mut plain_errors(&initial, &two));
    let mut thresholds = params.thresholds_px.clone();
    if thresholds.is_empty() {
        thresholds.push(f64::INFINITY);
    }
    let mut cams = initial.clone();
    let mut per_round = Vec::new();
    let mut iterations = 0;
    let mut points_used = 0;
    let mut relocalised = Vec::new();
    let refine_intrinsics = params.refine_focal || params.refine_k12;
    let mut obs_all = undistorted(&cams, &all);
    for (round, &thr) in thresholds.iter().enumerate() {
        if refine_intrinsics && round > 0 {
            obs_all = undistorted(&cams, &all);
        }
        if params.relocalise && round > 0 {
            for c in relocalise::relocalise(&mut cams, &all, &obs_all, thr, params.fix_first_camera)
            {
                if !relocalised.contains(&cams[c].name) {
                    relocalised.push(cams[c].name.clone());
                }
            }
        }
        // With re-localisation ahead, the first round leaves the intrinsics alone: they would
        // bend to fit the cameras that are grossly off.
        let hold = params.relocalise && round == 0 && thresholds.len() > 1;
        let (focal, k12) = if hold {
            (false, false)
        } else {
            (params.refine_focal, params.refine_k12)
        };
        let n = camera_param_count(focal, k12);
        let index = Index::new(nc, n, params.fix_first_camera);
        let (tracks, mut xs) = select(&cams, &all, &obs_all, thr, min_views);
        let need = (index.m / 2).max(10);
        if xs.len() < need {
            return Err(TriError::Invalid(format!(
                "bundle adjustment round {} (threshold {thr} px): only {} points reproject \
                 within the threshold, need at least {need}; the calibration is too far off, \
                 start with a larger threshold",
                round + 1,
                xs.len()
            )));
        }
        let lm = Lm {
            tracks: &tracks,
            loss: params.loss,
            focal,
            k12,
            index,
        };
        let ftol = if round + 1 == thresholds.len() {
            FTOL_LAST
        } else {
            FTOL_ROUND
        };
        let it = match n {
            6 => lm.run::<6>(
                &mut cams,
                &mut xs,
                params.max_iterations,
                ftol,
                iterations,
                progress,
            ),
            7 => lm.run::<7>(
                &mut cams,
                &mut xs,
                params.max_iterations,
                ftol,
                iterations,
                progress,
            ),
            8 => lm.run::<8>(
                &mut cams,
                &mut xs,
                params.max_iterations,
                ftol,
                iterations,
                progress,
            ),
            _ => lm.run::<9>(
                &mut cams,
                &mut xs,
                params.max_iterations,
                ftol,
                iterations,
                progress,
            ),
        };
        iterations += it;
        let med = median_of(&mut fitted_errors(&cams, &tracks, &xs));
        per_round.push((thr, xs.len(), med));
        points_used = xs.len();
        fix_gauge(&mut cams, &initial, params.fix_first_camera);
    }
    let mut out = calib.clone();
    out.cameras = cams;
    let mut errs = plain_errors(&out.cameras, &two);
    let last = thresholds.last().copied().unwrap_or(f64::INFINITY);
    let inl: Vec<f64> = errs
        .iter()
        .copied()
        .filter(|&e| e <= last && e.is_finite())
        .collect();
    let mean_after = inl.iter().sum::<f64>() / inl.len().max(1) as f64;
    let p90 = quantile_of(&mut errs.clone(), 0.9);
    let median_after = median_of(&mut errs);
    let report = BundleReport {
        points: all.len(),
        points_used,
        median_before_px: before,
        median_after_px: median_after,
        mean_after_px: mean_after,
        p90_after_px: p90,
        iterations,
        seconds: t0.elapsed().as_secs_f64(),
        per_round,
        relocalised,
    };
    Ok((out, report))
}

#[cfg(test)]
mod tests;
