//! Fitting an [`LbsModel`] to 3D keypoints (and optionally to multi-view 2D detections).
//!
//! 1. **Shape** from one canonical frame (chosen automatically: all keypoints present, the
//!    pose closest to the standing rest pose after a similarity alignment, low triangulation
//!    error, high confidence; or given), by Levenberg-Marquardt over pose, translation and β
//!    with a Gaussian shape prior; then fixed, as the paper (§4.2) and SMALify do.
//! 2. **Pose** per frame: Levenberg-Marquardt over the root rotation, translation and the
//!    joint rotations (axis-angle, analytic Jacobians through the right Jacobian of SO(3)),
//!    minimising
//!    - a robust (Cauchy, scale `robust_scale`) keypoint loss weighted by the triangulation
//!      confidence, `σ = kp_sigma`; NaN keypoints are skipped;
//!    - a pose prior: a Gaussian (per-joint σ of the model, or one learnt from data with
//!      [`PosePrior::learn`]) and joint limits (quadratic beyond the model's limits);
//!    - a temporal term to the previous frame's solution (σ in rad/s and m/s, scaled by fps);
//!    - optionally a robust reprojection term on the 2D detections of every camera.
//!
//!    Each frame is warm-started from the previous one; a cold start (a chunk's first frame,
//!    the canonical frame) solves the Cauchy loss at 8, 4, 2 and 1 times its scale in turn
//!    (graduated non-convexity), so a keypoint far from the rest-pose guess is not ignored.
//!    The sequence is cut into chunks solved
//!    in parallel (rayon), each chunk starting `overlap` frames early so that its first kept
//!    frame is already warm. Joints that move no keypoint stay at the prior mean.

use crate::error::{FitError, Result};
use crate::model::{LbsModel, Shaped};
use crate::rot;
use ipet_core::Camera;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use ndarray::{ArrayView2, ArrayView3};
use rayon::prelude::*;

/// Gaussian pose prior over the stacked joint axis-angles (3J), root excluded.
#[derive(Debug, Clone)]
pub struct PosePrior {
    /// Mean pose (3J), radians.
    pub mean: Vec<f64>,
    /// Precision matrix (3J x 3J), 1/rad².
    pub precision: DMatrix<f64>,
}

impl PosePrior {
    /// The model's default: zero mean, independent components with the model's per-joint σ.
    pub fn from_model(model: &LbsModel) -> Self {
        let n = 3 * model.num_joints();
        let mut p = DMatrix::zeros(n, n);
        for (j, s) in model.prior_sigma.iter().enumerate() {
            let w = if s.is_finite() && *s > 0.0 {
                1.0 / (s * s)
            } else {
                0.0
            };
            for c in 0..3 {
                p[(3 * j + c, 3 * j + c)] = w;
            }
        }
        Self {
            mean: vec![0.0; n],
            precision: p,
        }
    }

    /// Learn mean and full covariance from fitted poses (each `J` axis-angles); the root
    /// (joint 0) gets no prior. `ridge` (rad²) is added to the covariance diagonal.
    pub fn learn(poses: &[Vec<Vector3<f64>>], ridge: f64) -> Result<Self> {
        let Some(first) = poses.first() else {
            return Err(FitError::input("pose prior", "no poses to learn from"));
        };
        let nj = first.len();
        let n = 3 * nj;
        let m = poses.len() as f64;
        let mut mean = vec![0.0; n];
        for p in poses {
            if p.len() != nj {
                return Err(FitError::input("pose prior", "poses differ in joint count"));
            }
            for j in 1..nj {
                for c in 0..3 {
                    mean[3 * j + c] += p[j][c] / m;
                }
            }
        }
        let mut cov = DMatrix::<f64>::zeros(n - 3, n - 3);
        for p in poses {
            let d = DVector::from_fn(n - 3, |i, _| p[1 + i / 3][i % 3] - mean[3 + i]);
            cov += &d * d.transpose() / m;
        }
        for i in 0..n - 3 {
            cov[(i, i)] += ridge;
        }
        let inv = cov
            .try_inverse()
            .ok_or_else(|| FitError::input("pose prior", "covariance is singular; raise ridge"))?;
        let mut precision = DMatrix::zeros(n, n);
        precision.view_mut((3, 3), (n - 3, n - 3)).copy_from(&inv);
        Ok(Self { mean, precision })
    }
}

/// Multi-view 2D detections for the optional reprojection term.
#[derive(Debug, Clone)]
pub struct Views2d {
    /// Cameras.
    pub cameras: Vec<Camera>,
    /// Per camera (F, K, 3): x, y (pixels), score; NaN x/y where undetected.
    pub detections: Vec<ndarray::Array3<f32>>,
}

/// Options of [`fit_keypoints`]. Defaults suit the dog at 60 fps.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Canonical frame for the shape; `None` chooses it automatically.
    pub canonical_frame: Option<usize>,
    /// Use these betas instead of fitting the shape.
    pub betas: Option<Vec<f64>>,
    /// Also refine β in every frame (off: shape fixed from the canonical frame).
    pub fit_shape_per_frame: bool,
    /// Frames per second (scales the temporal term).
    pub fps: f64,
    /// Keypoint noise σ (m).
    pub kp_sigma: f64,
    /// Scale of the Cauchy robust loss on keypoints (m).
    pub robust_scale: f64,
    /// Weight of the Gaussian pose prior.
    pub prior_weight: f64,
    /// Weight of the joint-limit term (σ = 0.05 rad beyond the limit).
    pub limit_weight: f64,
    /// Weight of the temporal term (0 = off).
    pub temporal_weight: f64,
    /// Temporal σ of joint rotations (rad/s).
    pub temporal_rot_sigma: f64,
    /// Temporal σ of the translation (m/s).
    pub temporal_trans_sigma: f64,
    /// Weight of the Gaussian shape prior (β in units of σ).
    pub shape_prior_weight: f64,
    /// Frames per parallel chunk.
    pub chunk: usize,
    /// Warm-up frames solved before each chunk (discarded).
    pub overlap: usize,
    /// LM iterations per warm-started frame.
    pub max_iters: usize,
    /// LM iterations for a cold start (first frame of a chunk, shape stage).
    pub cold_iters: usize,
    /// Pose prior; `None` = [`PosePrior::from_model`].
    pub prior: Option<PosePrior>,
    /// Optional multi-view 2D term.
    pub views: Option<Views2d>,
    /// Weight of the 2D term.
    pub view_weight: f64,
    /// 2D noise σ (pixels); the robust scale is 4σ.
    pub pixel_sigma: f64,
    /// Per-frame quality for the canonical-frame choice (e.g. mean reprojection error px).
    pub frame_error: Option<Vec<f64>>,
    /// Fit a constant offset per keypoint on its joint ([`LandmarkOffsets`]).
    pub landmark_offsets: bool,
    /// Fewest frames a keypoint needs for its offset (with at least a tenth of the clip).
    pub landmark_min_frames: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            canonical_frame: None,
            betas: None,
            fit_shape_per_frame: false,
            fps: 60.0,
            kp_sigma: 0.01,
            robust_scale: 0.04,
            prior_weight: 1.0,
            limit_weight: 1.0,
            temporal_weight: 1.0,
            temporal_rot_sigma: 10.0,
            temporal_trans_sigma: 4.0,
            shape_prior_weight: 1.0,
            chunk: 96,
            overlap: 6,
            max_iters: 12,
            cold_iters: 60,
            prior: None,
            views: None,
            view_weight: 1.0,
            pixel_sigma: 3.0,
            frame_error: None,
            landmark_offsets: true,
            landmark_min_frames: 30,
        }
    }
}

/// Output of [`fit_keypoints`].
#[derive(Debug, Clone)]
pub struct FitResult {
    /// Shape coefficients (B).
    pub betas: Vec<f64>,
    /// Per frame and joint: axis-angle relative to the bind orientation (F x J), radians.
    pub poses: Vec<Vec<Vector3<f64>>>,
    /// Per frame root translation (F), metres.
    pub trans: Vec<Vector3<f64>>,
    /// Per frame mean keypoint error over the valid keypoints (m); NaN for a frame without any.
    pub error: Vec<f64>,
    /// Fitted model keypoints (F x K), metres.
    pub keypoints: Vec<Vec<Vector3<f64>>>,
    /// The canonical frame the shape came from.
    pub canonical_frame: usize,
    /// Total LM iterations.
    pub iterations: usize,
    /// The per-clip landmark offsets the keypoints were fitted with.
    pub landmarks: LandmarkOffsets,
}

/// Per-clip landmark offsets: a detector's landmark sits where its annotators put it, not
/// where the model's keypoint is (a real dog's throat landmark moves with the neck's skin; the
/// ear bases and eyes of another breed sit elsewhere on the head). After the pose pass, every
/// keypoint's residual `y - kp` is expressed in the axes of the joint that carries it
/// (`R_s[j]^T (y - kp)`, bind-world axes) and its per-component median over the frames that
/// measured it becomes a constant offset `δ` of that keypoint on that joint
/// (`kp += R_s[j] δ`); every frame is then refined once with it. Keypoints measured in fewer
/// than `max(F / 10, landmark_min_frames)` frames keep `δ = 0`.
#[derive(Debug, Clone)]
pub struct LandmarkOffsets {
    /// Joint carrying each keypoint (K).
    pub joint: Vec<usize>,
    /// Offset per keypoint (K), metres in the joint's bind-world axes.
    pub offset: Vec<Vector3<f64>>,
    /// Frames that measured each keypoint (K).
    pub frames: Vec<usize>,
}

/// One frame's parameters.
#[derive(Debug, Clone)]
struct State {
    poses: Vec<Vector3<f64>>,
    trans: Vector3<f64>,
    betas: Vec<f64>,
}

/// Targets of one frame.
struct Frame {
    y: Vec<Vector3<f64>>,
    c: Vec<f64>,
    /// Per camera (x, y, score) per keypoint.
    views: Vec<Vec<(f64, f64, f64)>>,
}

impl Frame {
    fn valid(&self) -> usize {
        self.c.iter().filter(|&&c| c > 0.0).count()
    }
}

struct Ctx<'a> {
    model: &'a LbsModel,
    opts: &'a FitOptions,
    prior: PosePrior,
    cams: &'a [Camera],
}

struct Prev<'a> {
    s: &'a State,
    w_rot: f64,
    w_trans: f64,
}

impl<'a> Ctx<'a> {
    /// Cost and (optionally) the normal equations over the columns in `cols`.
    #[allow(clippy::too_many_arguments)]
    fn evaluate(
        &self,
        shaped: &Shaped,
        st: &State,
        fr: &Frame,
        prev: Option<&Prev>,
        cols: &[usize],
        shape: bool,
        normal: Option<(&mut DMatrix<f64>, &mut DVector<f64>)>,
        jac: &mut Vec<f64>,
        rmult: f64,
    ) -> f64 {
        let m = self.model;
        let o = self.opts;
        let nj = m.num_joints();
        let posed = m.pose(shaped, &st.poses, &st.trans);
        let want = normal.is_some();
        let kp = if want {
            m.keypoints_jacobian(shaped, &posed, &st.poses, shape, jac)
        } else {
            m.keypoints_posed(shaped, &posed)
        };
        let nfull = 3 * nj + 3 + if shape { m.num_betas } else { 0 };
        let na = cols.len();
        let mut cost = 0.0;
        let mut h = DMatrix::<f64>::zeros(if want { na } else { 0 }, if want { na } else { 0 });
        let mut g = DVector::<f64>::zeros(if want { na } else { 0 });
        let s2 = (rmult * o.robust_scale).powi(2);
        let inv_sig2 = 1.0 / (o.kp_sigma * o.kp_sigma);
        let mut rows: Vec<f64> = vec![0.0; 3 * na];
        for k in 0..kp.len() {
            let ck = fr.c[k];
            if ck <= 0.0 {
                continue;
            }
            let e = kp[k] - fr.y[k];
            let e2 = e.norm_squared();
            cost += ck * inv_sig2 * s2 * (1.0 + e2 / s2).ln();
            if want {
                let w = ck * inv_sig2 / (1.0 + e2 / s2);
                for r in 0..3 {
                    for (a, &col) in cols.iter().enumerate() {
                        rows[r * na + a] = jac[(3 * k + r) * nfull + col];
                    }
                }
                accumulate(&mut h, &mut g, &rows, &e, w, na);
            }
        }
        // 2D reprojection term.
        if !self.cams.is_empty() && o.view_weight > 0.0 {
            let ps2 = (4.0 * o.pixel_sigma).powi(2);
            let ip2 = o.view_weight / (o.pixel_sigma * o.pixel_sigma);
            for (ci, cam) in self.cams.iter().enumerate() {
                let Some(det) = fr.views.get(ci) else {
                    continue;
                };
                for k in 0..kp.len() {
                    let (x, y, sc) = det[k];
                    if !(sc > 0.0 && x.is_finite() && y.is_finite()) {
                        continue;
                    }
                    let Some((px, jp)) = cam.project_with_jacobian(&kp[k]) else {
                        continue;
                    };
                    let e = Vector3::new(px.x - x, px.y - y, 0.0);
                    let e2 = e.norm_squared();
                    cost += sc * ip2 * ps2 * (1.0 + e2 / ps2).ln();
                    if want {
                        let w = sc * ip2 / (1.0 + e2 / ps2);
                        for (a, &col) in cols.iter().enumerate() {
                            let d = Vector3::new(
                                jac[(3 * k) * nfull + col],
                                jac[(3 * k + 1) * nfull + col],
                                jac[(3 * k + 2) * nfull + col],
                            );
                            let r = jp * d;
                            rows[a] = r.x;
                            rows[na + a] = r.y;
                            rows[2 * na + a] = 0.0;
                        }
                        accumulate(&mut h, &mut g, &rows, &e, w, na);
                    }
                }
            }
        }
        if want {
            for a in 0..na {
                for b in 0..a {
                    h[(a, b)] = h[(b, a)];
                }
            }
        }
        // Priors on pose (Gaussian + limits), temporal term, shape prior.
        let pr = &self.prior;
        let theta = |i: usize| st.poses[i / 3][i % 3];
        for (a, &ca) in cols.iter().enumerate() {
            if ca >= 3 * nj {
                break;
            }
            if o.prior_weight > 0.0 {
                let mut gi = 0.0;
                for (b, &cb) in cols.iter().enumerate() {
                    if cb >= 3 * nj {
                        break;
                    }
                    let p = pr.precision[(ca, cb)];
                    if p != 0.0 {
                        gi += p * (theta(cb) - pr.mean[cb]);
                        if want {
                            h[(a, b)] += o.prior_weight * p;
                        }
                    }
                }
                cost += o.prior_weight * gi * (theta(ca) - pr.mean[ca]);
                if want {
                    g[a] += o.prior_weight * gi;
                }
            }
            let (lo, hi) = m.limits[ca / 3][ca % 3];
            let t = theta(ca);
            let over = if t < lo {
                t - lo
            } else if t > hi {
                t - hi
            } else {
                0.0
            };
            if over != 0.0 && o.limit_weight > 0.0 {
                let w = o.limit_weight / (0.05 * 0.05);
                cost += w * over * over;
                if want {
                    h[(a, a)] += w;
                    g[a] += w * over;
                }
            }
            if let Some(p) = prev {
                let d = t - p.s.poses[ca / 3][ca % 3];
                cost += p.w_rot * d * d;
                if want {
                    h[(a, a)] += p.w_rot;
                    g[a] += p.w_rot * d;
                }
            }
        }
        for (a, &ca) in cols.iter().enumerate() {
            if ca >= 3 * nj && ca < 3 * nj + 3 {
                if let Some(p) = prev {
                    let d = st.trans[ca - 3 * nj] - p.s.trans[ca - 3 * nj];
                    cost += p.w_trans * d * d;
                    if want {
                        h[(a, a)] += p.w_trans;
                        g[a] += p.w_trans * d;
                    }
                }
            } else if ca >= 3 * nj + 3 {
                let b = st.betas[ca - 3 * nj - 3];
                let w = o.shape_prior_weight;
                cost += w * b * b;
                if want {
                    h[(a, a)] += w;
                    g[a] += w * b;
                }
            }
        }
        if let Some((hh, gg)) = normal {
            *hh = h;
            *gg = g;
        }
        cost
    }

    /// Levenberg-Marquardt on one frame; returns iterations used.
    #[allow(clippy::too_many_arguments)]
    fn solve(
        &self,
        shaped_in: &Shaped,
        st: &mut State,
        fr: &Frame,
        prev: Option<&Prev>,
        cols: &[usize],
        shape: bool,
        iters: usize,
    ) -> usize {
        self.solve_scaled(shaped_in, st, fr, prev, cols, shape, iters, 1.0)
    }

    /// A cold start (no previous frame): graduated non-convexity. The Cauchy loss ignores a
    /// keypoint far from the rest-pose guess (a sitting dog's tail base 15 cm off a standing
    /// model), so LM from the rigid initialisation could settle with it ignored; the loss is
    /// solved with its scale at 8, 4, 2 and 1 times `robust_scale` in turn (nearly quadratic
    /// first, every keypoint pulling), each stage warm from the one before.
    #[allow(clippy::too_many_arguments)]
    fn solve_cold(
        &self,
        shaped_in: &Shaped,
        st: &mut State,
        fr: &Frame,
        cols: &[usize],
        shape: bool,
        iters: usize,
    ) -> usize {
        [8.0, 4.0, 2.0, 1.0]
            .iter()
            .map(|&m| self.solve_scaled(shaped_in, st, fr, None, cols, shape, iters, m))
            .sum()
    }

    #[allow(clippy::too_many_arguments)]
    fn solve_scaled(
        &self,
        shaped_in: &Shaped,
        st: &mut State,
        fr: &Frame,
        prev: Option<&Prev>,
        cols: &[usize],
        shape: bool,
        iters: usize,
        rmult: f64,
    ) -> usize {
        let m = self.model;
        let nj = m.num_joints();
        let mut shaped = if shape {
            m.shaped(&st.betas)
        } else {
            shaped_in.clone()
        };
        let mut jac = Vec::new();
        let mut h = DMatrix::zeros(0, 0);
        let mut g = DVector::zeros(0);
        let mut lambda = 1e-3;
        let mut used = 0;
        for _ in 0..iters {
            used += 1;
            let cost0 = self.evaluate(
                &shaped,
                st,
                fr,
                prev,
                cols,
                shape,
                Some((&mut h, &mut g)),
                &mut jac,
                rmult,
            );
            let mut accepted = false;
            let mut new_cost = cost0;
            for _ in 0..8 {
                let mut a = h.clone();
                for i in 0..a.nrows() {
                    a[(i, i)] += lambda * a[(i, i)].max(1e-6) + 1e-9;
                }
                let Some(ch) = a.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let delta = ch.solve(&(-&g));
                let mut trial = st.clone();
                for (i, &c) in cols.iter().enumerate() {
                    if c < 3 * nj {
                        trial.poses[c / 3][c % 3] += delta[i];
                    } else if c < 3 * nj + 3 {
                        trial.trans[c - 3 * nj] += delta[i];
                    } else {
                        trial.betas[c - 3 * nj - 3] += delta[i];
                    }
                }
                let trial_shaped = if shape {
                    m.shaped(&trial.betas)
                } else {
                    shaped.clone()
                };
                let c1 = self.evaluate(
                    &trial_shaped,
                    &trial,
                    fr,
                    prev,
                    cols,
                    shape,
                    None,
                    &mut jac,
                    rmult,
                );
                if c1.is_finite() && c1 <= cost0 {
                    *st = trial;
                    shaped = trial_shaped;
                    new_cost = c1;
                    lambda = (lambda / 3.0).max(1e-9);
                    accepted = true;
                    break;
                }
                lambda *= 4.0;
            }
            if !accepted || (cost0 - new_cost) <= 1e-8 * cost0.max(1e-12) {
                break;
            }
        }
        // Keep rotations in the principal range.
        for p in st.poses.iter_mut() {
            let n = p.norm();
            if n > std::f64::consts::PI {
                *p = rot::log(&rot::exp(p));
            }
        }
        used
    }

    /// Rigid initialisation: root rotation and translation from a weighted Kabsch alignment
    /// of the rest keypoints (other joints at the prior mean).
    fn rigid_init(&self, shaped: &Shaped, fr: &Frame, betas: &[f64]) -> State {
        let m = self.model;
        let nj = m.num_joints();
        let mut poses: Vec<Vector3<f64>> = (0..nj)
            .map(|j| {
                Vector3::new(
                    self.prior.mean[3 * j],
                    self.prior.mean[3 * j + 1],
                    self.prior.mean[3 * j + 2],
                )
            })
            .collect();
        poses[0] = Vector3::zeros();
        let posed = m.pose(shaped, &poses, &Vector3::zeros());
        let q = m.keypoints_posed(shaped, &posed);
        let mut wsum = 0.0;
        let mut cq = Vector3::zeros();
        let mut cy = Vector3::zeros();
        for k in 0..q.len() {
            if fr.c[k] > 0.0 {
                wsum += fr.c[k];
                cq += fr.c[k] * q[k];
                cy += fr.c[k] * fr.y[k];
            }
        }
        let mut r = Matrix3::identity();
        if wsum > 0.0 {
            cq /= wsum;
            cy /= wsum;
            let mut cov = Matrix3::zeros();
            for k in 0..q.len() {
                if fr.c[k] > 0.0 {
                    cov += fr.c[k] * (fr.y[k] - cy) * (q[k] - cq).transpose();
                }
            }
            let svd = cov.svd(true, true);
            if let (Some(u), Some(vt)) = (svd.u, svd.v_t) {
                let d = (u * vt).determinant().signum();
                let dm = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
                r = u * dm * vt;
            }
        }
        // p = R q + t'  with q relative to the rest root; root rotates about J0.
        let j0 = shaped.joints[0];
        let rb = m.bind_rot[0];
        poses[0] = rot::log(&(rb.transpose() * r * rb));
        let t = cy - r * cq + r * j0 - j0;
        State {
            poses,
            trans: t,
            betas: betas.to_vec(),
        }
    }
}

fn accumulate(
    h: &mut DMatrix<f64>,
    g: &mut DVector<f64>,
    rows: &[f64],
    e: &Vector3<f64>,
    w: f64,
    na: usize,
) {
    for r in 0..3 {
        let row = &rows[r * na..(r + 1) * na];
        let er = e[r] * w;
        for a in 0..na {
            let ra = row[a];
            if ra == 0.0 {
                continue;
            }
            g[a] += ra * er;
            let wa = w * ra;
            for b in a..na {
                h[(a, b)] += wa * row[b];
            }
        }
    }
}

/// Choose the canonical frame: most valid keypoints, then the pose closest to standing.
pub fn choose_canonical_frame(
    model: &LbsModel,
    keypoints: ArrayView3<f32>,
    weights: ArrayView2<f32>,
    frame_error: Option<&[f64]>,
) -> Option<usize> {
    let shaped = model.shaped(&[]);
    let rest = model.keypoints_posed(
        &shaped,
        &model.pose(
            &shaped,
            &vec![Vector3::zeros(); model.num_joints()],
            &Vector3::zeros(),
        ),
    );
    let f = keypoints.shape()[0];
    let k = keypoints.shape()[1];
    let valid = |fi: usize, ki: usize| {
        weights[[fi, ki]] > 0.0 && (0..3).all(|c| keypoints[[fi, ki, c]].is_finite())
    };
    let best_count = (0..f)
        .map(|fi| (0..k).filter(|&ki| valid(fi, ki)).count())
        .max()?;
    if best_count < 3 {
        return None;
    }
    let mut best: Option<(f64, usize)> = None;
    for fi in 0..f {
        let idx: Vec<usize> = (0..k).filter(|&ki| valid(fi, ki)).collect();
        if idx.len() < best_count {
            continue;
        }
        let y: Vec<Vector3<f64>> = idx
            .iter()
            .map(|&ki| Vector3::from_fn(|c, _| keypoints[[fi, ki, c]] as f64))
            .collect();
        let q: Vec<Vector3<f64>> = idx.iter().map(|&ki| rest[ki]).collect();
        let rel = similarity_residual(&q, &y);
        let mean_w = idx.iter().map(|&ki| weights[[fi, ki]] as f64).sum::<f64>() / idx.len() as f64;
        let err = frame_error
            .and_then(|e| e.get(fi).copied())
            .filter(|e| e.is_finite())
            .unwrap_or(0.0);
        let cost = rel * (1.0 + err / 10.0) / mean_w.max(1e-3);
        if best.map(|b| cost < b.0).unwrap_or(true) {
            best = Some((cost, fi));
        }
    }
    best.map(|b| b.1)
}

/// RMS residual of the best similarity alignment of `q` onto `y`, relative to `y`'s spread
/// (0 = identical up to rotation, translation and scale).
fn similarity_residual(q: &[Vector3<f64>], y: &[Vector3<f64>]) -> f64 {
    let n = q.len() as f64;
    let cq: Vector3<f64> = q.iter().sum::<Vector3<f64>>() / n;
    let cy: Vector3<f64> = y.iter().sum::<Vector3<f64>>() / n;
    let sq: f64 = q.iter().map(|p| (p - cq).norm_squared()).sum();
    let sy: f64 = y.iter().map(|p| (p - cy).norm_squared()).sum();
    if sq <= 0.0 || sy <= 0.0 {
        return f64::INFINITY;
    }
    let mut cov = Matrix3::zeros();
    for (a, b) in q.iter().zip(y) {
        cov += (b - cy) * (a - cq).transpose();
    }
    let sv = cov.svd(true, true);
    let (Some(u), Some(vt)) = (sv.u, sv.v_t) else {
        return f64::INFINITY;
    };
    let d = (u * vt).determinant().signum();
    let trace = sv.singular_values[0] + sv.singular_values[1] + d * sv.singular_values[2];
    // min over s,R of |y - sRq|² = sy - trace²/sq
    ((sy - trace * trace / sq).max(0.0) / sy).sqrt()
}

/// Fit `model` to keypoints `(F, K, 3)` (metres, NaN = missing) with per-keypoint confidence
/// `weights (F, K)` (0 = ignore). `K` must equal the model's keypoint count.
pub fn fit_keypoints(
    model: &LbsModel,
    keypoints: ArrayView3<f32>,
    weights: ArrayView2<f32>,
    opts: &FitOptions,
) -> Result<FitResult> {
    fit_keypoints_with_progress(model, keypoints, weights, opts, &|_| {})
}

/// [`fit_keypoints`] calling `progress(frames)` as chunks of frames finish.
pub fn fit_keypoints_with_progress(
    model: &LbsModel,
    keypoints: ArrayView3<f32>,
    weights: ArrayView2<f32>,
    opts: &FitOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<FitResult> {
    let origin = "keypoints";
    let f = keypoints.shape()[0];
    let k = keypoints.shape()[1];
    if keypoints.shape()[2] != 3 || k != model.num_keypoints() {
        return Err(FitError::input(
            origin,
            format!(
                "shape {:?}; the model {} predicts {} keypoints ({}), give (F, {}, 3)",
                keypoints.shape(),
                model.name,
                model.num_keypoints(),
                model.keypoint_names.join(", "),
                model.num_keypoints()
            ),
        ));
    }
    if weights.shape() != [f, k] {
        return Err(FitError::input(
            origin,
            format!(
                "weights have shape {:?}, expected ({f}, {k})",
                weights.shape()
            ),
        ));
    }
    if f == 0 {
        return Err(FitError::input(origin, "no frames to fit"));
    }
    if f < 2 && opts.temporal_weight > 0.0 {
        return Err(FitError::input(
            origin,
            "1 frame is shorter than the temporal window (2 frames); pass --temporal-weight 0 to fit a single frame",
        ));
    }
    if !(opts.fps > 0.0 && opts.fps.is_finite()) {
        return Err(FitError::input(
            origin,
            format!("fps {} must be positive", opts.fps),
        ));
    }
    let nj = model.num_joints();
    let prior = opts
        .prior
        .clone()
        .unwrap_or_else(|| PosePrior::from_model(model));
    if prior.mean.len() != 3 * nj || prior.precision.nrows() != 3 * nj {
        return Err(FitError::input(
            "pose prior",
            format!(
                "prior is for {} joints, the model has {nj}",
                prior.mean.len() / 3
            ),
        ));
    }
    let cams: &[Camera] = opts
        .views
        .as_ref()
        .map(|v| v.cameras.as_slice())
        .unwrap_or(&[]);
    if let Some(v) = &opts.views {
        if v.detections.len() != v.cameras.len()
            || v.detections.iter().any(|d| d.shape() != [f, k, 3])
        {
            return Err(FitError::input(
                "2D detections",
                format!("need one (F={f}, K={k}, 3) array per camera"),
            ));
        }
    }
    let frame = |fi: usize| -> Frame {
        let mut y = Vec::with_capacity(k);
        let mut c = Vec::with_capacity(k);
        for ki in 0..k {
            let p = Vector3::from_fn(|cc, _| keypoints[[fi, ki, cc]] as f64);
            let w = weights[[fi, ki]] as f64;
            if p.iter().all(|x| x.is_finite()) && w.is_finite() && w > 0.0 {
                y.push(p);
                c.push(w);
            } else {
                y.push(Vector3::zeros());
                c.push(0.0);
            }
        }
        let views = opts
            .views
            .as_ref()
            .map(|v| {
                v.detections
                    .iter()
                    .map(|d| {
                        (0..k)
                            .map(|ki| {
                                (
                                    d[[fi, ki, 0]] as f64,
                                    d[[fi, ki, 1]] as f64,
                                    d[[fi, ki, 2]] as f64,
                                )
                            })
                            .collect()
                    })
                    .collect()
            })
            .unwrap_or_default();
        Frame { y, c, views }
    };
    let ctx = Ctx {
        model,
        opts,
        prior,
        cams,
    };
    let usable = |fr: &Frame| fr.valid() >= 3;
    if !(0..f).any(|fi| usable(&frame(fi))) {
        return Err(FitError::input(
            origin,
            format!("all {f} frames have fewer than 3 finite keypoints with weight > 0 (all NaN?); check the triangulation output"),
        ));
    }
    // 1. Shape from the canonical frame.
    let canonical = match opts.canonical_frame {
        Some(c) if c >= f => {
            return Err(FitError::input(
                origin,
                format!("--canonical-frame {c} is beyond the {f} frames"),
            ))
        }
        Some(c) => c,
        None => choose_canonical_frame(model, keypoints, weights, opts.frame_error.as_deref())
            .unwrap_or(0),
    };
    let nb = model.num_betas;
    let shaped0 = model.shaped(&[]);
    let active = model.active_joints(&shaped0);
    let mut pose_cols: Vec<usize> = Vec::new();
    for j in 0..nj {
        if active[j] || j == 0 {
            pose_cols.extend([3 * j, 3 * j + 1, 3 * j + 2]);
        }
    }
    pose_cols.extend([3 * nj, 3 * nj + 1, 3 * nj + 2]);
    let mut shape_cols = pose_cols.clone();
    shape_cols.extend((0..nb).map(|b| 3 * nj + 3 + b));
    let mut iterations = 0;
    let betas = match &opts.betas {
        Some(b) => {
            if b.len() != nb {
                return Err(FitError::input(
                    origin,
                    format!("{} betas given, the model has {nb}", b.len()),
                ));
            }
            b.clone()
        }
        None if nb == 0 => Vec::new(),
        None => {
            let fr = frame(canonical);
            if !usable(&fr) {
                return Err(FitError::input(
                    origin,
                    format!("canonical frame {canonical} has fewer than 3 valid keypoints"),
                ));
            }
            let zero = vec![0.0; nb];
            let mut st = ctx.rigid_init(&shaped0, &fr, &zero);
            iterations +=
                ctx.solve_cold(&shaped0, &mut st, &fr, &pose_cols, false, opts.cold_iters);
            iterations += ctx.solve(
                &shaped0,
                &mut st,
                &fr,
                None,
                &shape_cols,
                true,
                2 * opts.cold_iters,
            );
            st.betas
        }
    };
    let mut shaped = model.shaped(&betas);
    let cols = if opts.fit_shape_per_frame {
        &shape_cols
    } else {
        &pose_cols
    };
    let w_rot = opts.temporal_weight * (opts.fps / opts.temporal_rot_sigma).powi(2);
    let w_trans = opts.temporal_weight * (opts.fps / opts.temporal_trans_sigma).powi(2);
    // 2. Pose per frame in chunks.
    let chunk = opts.chunk.max(1);
    let starts: Vec<usize> = (0..f).step_by(chunk).collect();
    let chunks: Vec<(Vec<Option<State>>, usize)> = starts
        .par_iter()
        .map(|&s| {
            let e = (s + chunk).min(f);
            let s0 = s.saturating_sub(opts.overlap);
            let mut out: Vec<Option<State>> = Vec::with_capacity(e - s);
            let mut prev: Option<State> = None;
            let mut its = 0;
            for fi in s0..e {
                let fr = frame(fi);
                let st = if !usable(&fr) {
                    prev.clone()
                } else {
                    match &prev {
                        None => {
                            let mut st = ctx.rigid_init(&shaped, &fr, &betas);
                            its += ctx.solve_cold(
                                &shaped,
                                &mut st,
                                &fr,
                                cols,
                                opts.fit_shape_per_frame,
                                opts.cold_iters,
                            );
                            Some(st)
                        }
                        Some(p) => {
                            let mut st = p.clone();
                            let pv = Prev {
                                s: p,
                                w_rot,
                                w_trans,
                            };
                            let pv = if opts.temporal_weight > 0.0 {
                                Some(&pv)
                            } else {
                                None
                            };
                            its += ctx.solve(
                                &shaped,
                                &mut st,
                                &fr,
                                pv,
                                cols,
                                opts.fit_shape_per_frame,
                                opts.max_iters,
                            );
                            Some(st)
                        }
                    }
                };
                if st.is_some() {
                    prev = st.clone();
                }
                if fi >= s {
                    out.push(st);
                    progress(1);
                }
            }
            (out, its)
        })
        .collect();
    let mut states: Vec<Option<State>> = Vec::with_capacity(f);
    for (c, its) in chunks {
        states.extend(c);
        iterations += its;
    }
    // 3. Per-clip landmark offsets, then every frame refined once with them.
    let mut landmark = LandmarkOffsets {
        joint: (0..k).map(|ki| dominant_joint(&shaped, ki)).collect(),
        offset: vec![Vector3::zeros(); k],
        frames: vec![0; k],
    };
    if opts.landmark_offsets && !opts.fit_shape_per_frame {
        let min_frames = (f / 10).max(opts.landmark_min_frames);
        // residuals in the carrying joint's axes: per keypoint, per component
        let mut r: Vec<[Vec<f64>; 3]> = (0..k)
            .map(|_| [Vec::new(), Vec::new(), Vec::new()])
            .collect();
        for (fi, st) in states.iter().enumerate() {
            let Some(st) = st else { continue };
            let fr = frame(fi);
            let posed = model.pose(&shaped, &st.poses, &st.trans);
            let kp = model.keypoints_posed(&shaped, &posed);
            for ki in (0..k).filter(|&ki| fr.c[ki] > 0.0) {
                let d = posed.rs[landmark.joint[ki]].transpose() * (fr.y[ki] - kp[ki]);
                for c in 0..3 {
                    r[ki][c].push(d[c]);
                }
            }
        }
        for (ki, rk) in r.iter_mut().enumerate() {
            landmark.frames[ki] = rk[0].len();
            if rk[0].len() >= min_frames {
                for c in 0..3 {
                    landmark.offset[ki][c] = ipet_core::stats::median(&mut rk[c]).unwrap_or(0.0);
                }
            }
        }
        let nb = model.num_betas;
        for ki in 0..k {
            if landmark.offset[ki].norm() > 0.0 {
                shaped.anchors[ki].push(crate::model::Anchor {
                    joint: landmark.joint[ki],
                    p: landmark.offset[ki],
                    w: 0.0,
                });
                shaped.anchor_dirs[ki].push(vec![0.0; 3 * nb]);
            }
        }
        let first = states.clone();
        let refined: Vec<(Option<State>, usize)> = (0..f)
            .into_par_iter()
            .map(|fi| {
                let fr = frame(fi);
                let Some(s0) = first[fi].clone() else {
                    return (None, 0);
                };
                if !usable(&fr) {
                    return (Some(s0), 0);
                }
                let mut st = s0;
                let prev = if fi > 0 { first[fi - 1].as_ref() } else { None };
                let pv = prev.map(|p| Prev {
                    s: p,
                    w_rot,
                    w_trans,
                });
                let pv = if opts.temporal_weight > 0.0 {
                    pv.as_ref()
                } else {
                    None
                };
                let its = ctx.solve(&shaped, &mut st, &fr, pv, cols, false, opts.max_iters);
                (Some(st), its)
            })
            .collect();
        states = Vec::with_capacity(f);
        for (st, its) in refined {
            states.push(st);
            iterations += its;
        }
    }
    // Frames before the first usable one take its solution.
    let first = states
        .iter()
        .find_map(|s| s.clone())
        .ok_or_else(|| FitError::input(origin, "no frame could be fitted"))?;
    let mut last = first;
    let mut poses = Vec::with_capacity(f);
    let mut trans = Vec::with_capacity(f);
    let mut error = Vec::with_capacity(f);
    let mut kps = Vec::with_capacity(f);
    for (fi, s) in states.into_iter().enumerate() {
        let st = s.unwrap_or_else(|| last.clone());
        let sh = if opts.fit_shape_per_frame {
            model.shaped(&st.betas)
        } else {
            shaped.clone()
        };
        let kp = model.keypoints_posed(&sh, &model.pose(&sh, &st.poses, &st.trans));
        let fr = frame(fi);
        let mut sum = 0.0;
        let mut n = 0;
        for ki in 0..k {
            if fr.c[ki] > 0.0 {
                sum += (kp[ki] - fr.y[ki]).norm();
                n += 1;
            }
        }
        error.push(if n > 0 { sum / n as f64 } else { f64::NAN });
        kps.push(kp);
        poses.push(st.poses.clone());
        trans.push(st.trans);
        last = st;
    }
    Ok(FitResult {
        betas,
        poses,
        trans,
        error,
        keypoints: kps,
        canonical_frame: canonical,
        iterations,
        landmarks: landmark,
    })
}

/// The joint that carries most of keypoint `ki` (its largest anchor weight).
fn dominant_joint(shaped: &Shaped, ki: usize) -> usize {
    shaped.anchors[ki]
        .iter()
        .max_by(|a, b| a.w.abs().total_cmp(&b.w.abs()))
        .map_or(0, |a| a.joint)
}

/// Angle errors of a dog fit against the synthetic ground truth (`gt/dog.npz`), in degrees:
/// (mean angle between fitted and true bone directions over the 19 bones of the dog
/// skeleton, mean torso orientation error). `root_rot` are the fitted world rotations of
/// the model root; `gt_rot` the `rotations` row 7 (torso) as axis-angle. Frames or bones with
/// NaN are skipped.
pub fn dog_angle_errors(
    fitted: &[Vec<Vector3<f64>>],
    root_rot: &[Matrix3<f64>],
    gt: ArrayView3<f32>,
    gt_rotations: ArrayView3<f32>,
) -> (f64, f64) {
    let sk = ipet_core::Skeleton::dog();
    let mut bone = (0.0, 0usize);
    let mut torso = (0.0, 0usize);
    for (f, kp) in fitted.iter().enumerate() {
        if f >= gt.shape()[0] {
            break;
        }
        for (j, p) in sk.parents.iter().enumerate() {
            let Some(p) = *p else { continue };
            let g = Vector3::from_fn(|c, _| (gt[[f, j, c]] - gt[[f, p, c]]) as f64);
            let d = kp[j] - kp[p];
            if g.iter().all(|x| x.is_finite()) && g.norm() > 1e-9 && d.norm() > 1e-9 {
                let c = (g.dot(&d) / (g.norm() * d.norm())).clamp(-1.0, 1.0);
                bone.0 += c.acos().to_degrees();
                bone.1 += 1;
            }
        }
        let w =
            Vector3::from_fn(|c, _| gt_rotations[[f, ipet_core::skeleton::DOG_WITHERS, c]] as f64);
        if w.iter().all(|x| x.is_finite()) && f < root_rot.len() {
            torso.0 += rot::angle_between(&rot::exp(&w), &root_rot[f]).to_degrees();
            torso.1 += 1;
        }
    }
    (
        bone.0 / (bone.1.max(1) as f64),
        torso.0 / (torso.1.max(1) as f64),
    )
}
