//! The priors from the clip (module documentation, "Priors from the clip"): the pixel noise
//! `σ` (px), per joint the spectral density `q_j` (m²/s³) of its acceleration, and per bone and
//! symmetric pair the target length, natural spread and measurement noise (m), all read from
//! per-frame least-squares copies of the points ("raw" points); then the weights of the energy.

use super::data_model::huber;
use super::views::{Sel, Views};
use super::{point_of, ClipPriors, LengthPrior, RefineInput, RefineParams};
use ipet_core::Camera;
use nalgebra::{Matrix3, Vector3};
use ndarray::{Array2, Array3};
use rayon::prelude::*;

/// Quantile of the scaled squared residuals the pixel noise is read from (the lower quartile,
/// as `crate::estimate`: robust to the heavy tails of real detectors).
pub const NOISE_QUANTILE: f64 = 0.25;

/// Fewest residuals for a noise estimate; with fewer, [`FALLBACK_NOISE_PX`] is used.
const MIN_RESIDUALS: usize = 60;

/// Pixel noise (px) assumed when the clip has too few points seen by three views.
pub const FALLBACK_NOISE_PX: f64 = 2.0;

/// Fewest frames (triples of frames for the motion) an estimate is made from; a bone or pair
/// seen in fewer frames gets no term, a joint with fewer triples [`FALLBACK_MOTION_Q`].
pub const MIN_PRIOR_FRAMES: usize = 30;

/// Spectral density (m²/s³) of a joint's acceleration when the clip cannot tell (the RTS
/// smoother's default).
pub const FALLBACK_MOTION_Q: f64 = 10.0;

/// Smallest spectral density (m²/s³) of a joint's acceleration (a joint that seems to stand
/// still is not nailed to its mean).
pub const MIN_MOTION_Q: f64 = 0.05;

/// A polished point that moved further than this (m) from `init` is not used (divergence).
const RAW_MAX_MOVE: f64 = 0.5;

/// Per-frame least-squares points (F, J, 3) metres, NaN where none, and per point `h` (F, J):
/// its per-axis position variance for a pixel noise of 1 px at score 1 (m²/px²), i.e. the
/// variance is `σ² h`.
pub(super) struct Raw {
    pts: Array3<f64>,
    h: Array2<f64>,
    /// `s r² / (1 − 3 / (2 n))` (px²) of every view of the points with `n >= 3` views.
    residuals: Vec<f64>,
}

impl Raw {
    fn get(&self, f: usize, j: usize) -> Option<(Vector3<f64>, f64)> {
        let p = Vector3::new(
            self.pts[[f, j, 0]],
            self.pts[[f, j, 1]],
            self.pts[[f, j, 2]],
        );
        p.x.is_finite().then_some((p, self.h[[f, j]]))
    }
}

/// One Gauss–Newton step with Huber IRLS weights (threshold `delta` px) on the views `sel`
/// from `x0` (a triangulated or smoothed point, millimetres from the least-squares point, where
/// the projections are linear to a few thousandths of a pixel: one step converges); the point,
/// the normal matrix `Σ s JᵀJ` (px²/m², at `x0`) and the squared residuals times scores (px²)
/// at the point.
fn least_squares(
    cams: &[Camera],
    sel: &[Sel],
    x0: Vector3<f64>,
    delta: f64,
) -> Option<(Vector3<f64>, Matrix3<f64>, Vec<f64>)> {
    if sel.len() < 2 {
        return None;
    }
    let mut hw = Matrix3::<f64>::zeros();
    let mut h = Matrix3::<f64>::zeros();
    let mut g = Vector3::<f64>::zeros();
    for s in sel {
        let (p, jac) = cams[s.cam].project_with_jacobian(&x0)?;
        let r = p - s.uv;
        let jtj = jac.transpose() * jac;
        let w = s.score * huber(r.norm(), delta).1;
        hw += jtj * w;
        h += jtj * s.score;
        g += jac.transpose() * r * w;
    }
    let x = x0 - hw.cholesky()?.solve(&g);
    if !(x.x.is_finite() && x.y.is_finite() && x.z.is_finite()) || (x - x0).norm() > RAW_MAX_MOVE {
        return None;
    }
    let mut res = Vec::with_capacity(sel.len());
    for s in sel {
        res.push(s.score * (cams[s.cam].project(&x)? - s.uv).norm_squared());
    }
    Some((x, h, res))
}

/// The raw points of every point of `init` with at least two selected views.
pub(super) fn raw_points(input: &RefineInput, views: &Views, delta: f64) -> Raw {
    let init = input.init;
    let (frames, joints) = (init.frames(), init.joints());
    type Row = Vec<Option<(Vector3<f64>, f64, Vec<f64>)>>;
    let rows: Vec<Row> = (0..frames)
        .into_par_iter()
        .map(|f| {
            let mut sel = Vec::new();
            (0..joints)
                .map(|j| {
                    let p = point_of(init, f, j)?;
                    views.select(f, j, Some(&p), &mut sel);
                    let (x, h, res) = least_squares(input.cameras, &sel, p, delta)?;
                    let hv = h.try_inverse()?.trace() / 3.0;
                    let n = res.len();
                    let scaled = if n >= 3 {
                        let c = 1.0 - 3.0 / (2.0 * n as f64);
                        res.iter().map(|r| r / c).collect()
                    } else {
                        Vec::new()
                    };
                    (hv.is_finite() && hv > 0.0).then_some((x, hv, scaled))
                })
                .collect()
        })
        .collect();
    let mut raw = Raw {
        pts: Array3::from_elem((frames, joints, 3), f64::NAN),
        h: Array2::from_elem((frames, joints), f64::NAN),
        residuals: Vec::new(),
    };
    for (f, row) in rows.into_iter().enumerate() {
        for (j, v) in row.into_iter().enumerate() {
            if let Some((x, hv, res)) = v {
                for a in 0..3 {
                    raw.pts[[f, j, a]] = x[a];
                }
                raw.h[[f, j]] = hv;
                raw.residuals.extend(res);
            }
        }
    }
    raw
}

/// The `q` quantile (nearest rank) of `v` (reordered); NaN if empty.
fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

/// Robust centre and spread of `v` (reordered): the median and 1.4826 times the median
/// absolute deviation (the standard deviation for Gaussian data).
fn median_mad(v: &mut [f64]) -> (f64, f64) {
    let m = quantile(v, 0.5);
    let mut d: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    (m, 1.4826 * quantile(&mut d, 0.5))
}

/// The pixel noise `σ²` (px², at score 1): the [`NOISE_QUANTILE`] quantile of the scaled
/// squared residuals over its `χ²₂` value, or [`FALLBACK_NOISE_PX`]².
fn noise_px2(raw: &mut Raw) -> f64 {
    if raw.residuals.len() < MIN_RESIDUALS {
        return FALLBACK_NOISE_PX * FALLBACK_NOISE_PX;
    }
    let q = quantile(&mut raw.residuals, NOISE_QUANTILE);
    let s2 = q / (-2.0 * (1.0 - NOISE_QUANTILE).ln());
    if s2.is_finite() && s2 > 0.0 {
        s2
    } else {
        FALLBACK_NOISE_PX * FALLBACK_NOISE_PX
    }
}

/// Lags (frames) of the second differences a joint's motion is read from: the first whose
/// signal reaches the noise (module documentation).
pub const MOTION_LAGS: [usize; 6] = [1, 2, 3, 4, 6, 8];

/// Half-width (s) of the window of the local motion estimate.
pub const MOTION_WINDOW_S: f64 = 0.25;

/// In a window, squared second differences above this many times the window's median are
/// clipped to it (gross errors and swaps the robust stage kept; a Gaussian one exceeds 8 times
/// the median with probability 1e-3).
pub const MOTION_CLIP: f64 = 8.0;

/// The median of `χ²₃ / 3`: for Gaussian `D`, `median(‖D‖² / 3) = 0.789 · E[‖D‖² / 3]`.
const CHI2_3_MEDIAN: f64 = 0.7887;

/// Fewest second differences in a window for a local estimate.
const MIN_LOCAL: usize = 8;

/// Per frame the spectral density `q` (m²/s³) of joint `j`'s acceleration (module
/// documentation, "Priors from the clip"), and the lag it was read at; `None` with fewer than
/// [`MIN_PRIOR_FRAMES`] second differences at every lag.
fn motion_q(raw: &Raw, j: usize, s2: f64, fps: f64) -> Option<(usize, Vec<f64>)> {
    let frames = raw.pts.shape()[0];
    // Per frame (‖D_k‖² / 3, its noise variance), m².
    type Diffs = Vec<Option<(f64, f64)>>;
    let diffs = |k: usize| -> Diffs {
        (0..frames)
            .map(|f| {
                if f < k || f + k >= frames {
                    return None;
                }
                let (a, ha) = raw.get(f - k, j)?;
                let (b, hb) = raw.get(f, j)?;
                let (c, hc) = raw.get(f + k, j)?;
                let d = c - 2.0 * b + a;
                Some((d.norm_squared() / 3.0, s2 * (ha + 4.0 * hb + hc)))
            })
            .collect()
    };
    // The lag: the first whose clip-wide signal reaches its noise.
    let mut chosen: Option<(usize, Diffs)> = None;
    for &k in &MOTION_LAGS {
        let d = diffs(k);
        let (mut t, mut n): (Vec<f64>, Vec<f64>) = d.iter().flatten().copied().unzip();
        if t.len() < MIN_PRIOR_FRAMES {
            continue;
        }
        let noise = quantile(&mut n, 0.5);
        let signal = quantile(&mut t, 0.5) / CHI2_3_MEDIAN - noise;
        let done = signal >= noise;
        chosen = Some((k, d));
        if done {
            break;
        }
    }
    let (k, d) = chosen?;
    let q_of = |signal: f64| (1.5 * signal.max(0.0) / (k as f64 / fps).powi(3)).max(MIN_MOTION_Q);
    let w = (MOTION_WINDOW_S * fps).round().max(1.0) as usize;
    let mut buf = Vec::new();
    let mut local = |f: usize| -> Option<f64> {
        buf.clear();
        let (mut sum_n, mut count) = (0.0, 0usize);
        for (t, n) in d[f.saturating_sub(w)..(f + w + 1).min(frames)]
            .iter()
            .flatten()
        {
            buf.push(*t);
            sum_n += n;
            count += 1;
        }
        if count < MIN_LOCAL {
            return None;
        }
        let sum_t: f64 = buf.iter().sum();
        let (_, med, _) = buf.select_nth_unstable_by(count / 2, f64::total_cmp);
        let clip = MOTION_CLIP * *med;
        let excess: f64 = buf.iter().map(|t| (t - clip).max(0.0)).sum();
        Some(q_of((sum_t - excess - sum_n) / count as f64))
    };
    let mut q: Vec<f64> = (0..frames).map(|f| local(f).unwrap_or(f64::NAN)).collect();
    // Frames without a local estimate take the joint's median.
    let mut known: Vec<f64> = q.iter().copied().filter(|v| v.is_finite()).collect();
    let fill = if known.is_empty() {
        FALLBACK_MOTION_Q
    } else {
        quantile(&mut known, 0.5)
    };
    q.iter_mut()
        .filter(|v| !v.is_finite())
        .for_each(|v| *v = fill);
    Some((k, q))
}

/// A length term from per-frame values `v` (m) and their noise variances `n` (m²): target the
/// median, `σ_nat² = max(0, spread² − median noise)`, weight `scale · σ² / (σ_nat² + σ_noise²)`,
/// Huber threshold `k · sqrt(σ_nat² + σ_noise²)`; `None` with fewer than [`MIN_PRIOR_FRAMES`].
fn length_prior(
    joints: [usize; 4],
    v: &mut [f64],
    n: &mut [f64],
    s2: f64,
    params: &RefineParams,
) -> Option<LengthPrior> {
    if v.len() < MIN_PRIOR_FRAMES {
        return None;
    }
    let (target, spread) = median_mad(v);
    let noise = quantile(n, 0.5);
    let nat2 = (spread * spread - noise).max(0.0);
    let var = nat2 + noise;
    let scale = if params.rigidity_scale.is_finite() {
        params.rigidity_scale.max(0.0)
    } else {
        1.0
    };
    let k = params.prior_huber;
    let weight = scale * s2 / var;
    (target.is_finite() && weight.is_finite()).then_some(LengthPrior {
        child: joints[0],
        parent: joints[1],
        mirror_child: joints[2],
        mirror_parent: joints[3],
        target,
        sigma_natural: nat2.sqrt(),
        sigma_noise: noise.sqrt(),
        frames: v.len(),
        weight,
        huber: if k.is_finite() && k > 0.0 {
            k * var.sqrt()
        } else {
            f64::INFINITY
        },
    })
}

/// A fixed term (earlier versions' priors): `weight` for every frame, quadratic.
fn fixed_prior(joints: [usize; 4], target: f64, weight: f64) -> LengthPrior {
    LengthPrior {
        child: joints[0],
        parent: joints[1],
        mirror_child: joints[2],
        mirror_parent: joints[3],
        target,
        sigma_natural: f64::NAN,
        sigma_noise: f64::NAN,
        frames: 0,
        weight,
        huber: f64::INFINITY,
    }
}

/// Whether any term takes its weights from the clip (needs [`raw_points`]).
pub(super) fn needs_raw(params: &RefineParams) -> bool {
    !(params.w_smooth.is_finite() && params.w_bone.is_finite() && params.w_sym.is_finite())
}

/// The priors of `input`'s energy and the (F, J) smoothness weights (px² s³ / m²): the clip
/// estimates from `raw` for each of `w_smooth`,
/// `w_bone`, `w_sym` that is not finite, the fixed weights for the others (`lengths`: the
/// fixed bone term's per-joint targets, m). `bones` and `pairs` are the skeleton's bones
/// (child, parent) and symmetric pairs (left child, left parent, right child, right parent)
/// within the track.
pub(super) fn clip_priors(
    input: &RefineInput,
    params: &RefineParams,
    raw: Option<&mut Raw>,
    lengths: &[f32],
    bones: &[(usize, usize)],
    pairs: &[[usize; 4]],
) -> (ClipPriors, Array2<f64>) {
    let joints = input.init.joints();
    let (raw, s2) = match raw {
        Some(r) => {
            let s2 = noise_px2(r);
            (Some(&*r), s2)
        }
        None => (None, f64::NAN),
    };
    let frames = input.init.frames();
    let mut out = ClipPriors {
        noise_px: s2.sqrt(),
        motion_q: vec![f64::NAN; joints],
        motion_lag: vec![0; joints],
        w_smooth: vec![0.0; joints],
        bones: Vec::new(),
        pairs: Vec::new(),
    };
    // Smoothness.
    let mut w_smooth = Array2::<f64>::zeros((frames, joints));
    match raw.filter(|_| !params.w_smooth.is_finite()) {
        None => {
            out.w_smooth.fill(params.w_smooth.max(0.0));
            w_smooth.fill(params.w_smooth.max(0.0));
        }
        Some(raw) => {
            let scale = if params.smooth_scale.is_finite() {
                params.smooth_scale.max(0.0)
            } else {
                1.0
            };
            let per_joint: Vec<Option<(usize, Vec<f64>)>> = (0..joints)
                .into_par_iter()
                .map(|j| motion_q(raw, j, s2, input.fps))
                .collect();
            for (j, m) in per_joint.into_iter().enumerate() {
                let mut col = match m {
                    Some((k, q)) => {
                        out.motion_lag[j] = k;
                        q
                    }
                    None => vec![FALLBACK_MOTION_Q; frames],
                };
                for (f, q) in col.iter().enumerate() {
                    w_smooth[[f, j]] = scale * s2 / q;
                }
                out.motion_q[j] = quantile(&mut col, 0.5);
                out.w_smooth[j] = scale * s2 / out.motion_q[j];
            }
        }
    }
    let len = |raw: &Raw, f: usize, c: usize, p: usize| -> Option<(f64, f64)> {
        let (a, ha) = raw.get(f, c)?;
        let (b, hb) = raw.get(f, p)?;
        Some(((a - b).norm(), s2 * (ha + hb)))
    };
    // Bones.
    match raw.filter(|_| !params.w_bone.is_finite()) {
        None => {
            for &(c, p) in bones {
                let l = lengths.get(c).map_or(f64::NAN, |&l| l as f64);
                if l.is_finite() && l > 0.0 {
                    out.bones
                        .push(fixed_prior([c, p, c, p], l, params.w_bone.max(0.0)));
                }
            }
        }
        Some(raw) => {
            for &(c, p) in bones {
                let (mut v, mut n): (Vec<f64>, Vec<f64>) =
                    (0..frames).filter_map(|f| len(raw, f, c, p)).unzip();
                if let Some(b) = length_prior([c, p, c, p], &mut v, &mut n, s2, params) {
                    out.bones.push(b);
                }
            }
        }
    }
    // Symmetric pairs.
    match raw.filter(|_| !params.w_sym.is_finite()) {
        None => {
            for &q in pairs {
                out.pairs.push(fixed_prior(q, 0.0, params.w_sym.max(0.0)));
            }
        }
        Some(raw) => {
            for &q in pairs {
                let (mut v, mut n): (Vec<f64>, Vec<f64>) = (0..frames)
                    .filter_map(|f| {
                        let (l, nl) = len(raw, f, q[0], q[1])?;
                        let (r, nr) = len(raw, f, q[2], q[3])?;
                        Some((l - r, nl + nr))
                    })
                    .unzip();
                if let Some(b) = length_prior(q, &mut v, &mut n, s2, params) {
                    out.pairs.push(b);
                }
            }
        }
    }
    (out, w_smooth)
}
