//! Rauch-Tung-Striebel smoothing of a triangulated track (paper §4.2: "augmented with an RTS
//! smoother to improve temporal consistency").
//!
//! Every joint is smoothed on its own (in parallel over joints), and within a joint every axis
//! is an independent scalar linear-Gaussian model that shares the isotropic per-frame
//! measurement variance [`Track3d::variance`]. Because the three axes share the noise model,
//! one covariance recursion per joint serves all three axes.
//!
//! ## Motion models
//! The state of one axis is position and velocity ([`MotionModel::ConstantVelocity`], driven by
//! white acceleration of spectral density `q` in m²/s³) or position, velocity and acceleration
//! ([`MotionModel::ConstantAcceleration`], driven by white jerk of spectral density `q` in
//! m²/s⁵). The discretisation over one frame `dt = 1/fps` is the exact one of the continuous
//! white-noise models (e.g. CV: `Q = q [[dt³/3, dt²/2], [dt²/2, dt]]`).
//!
//! In steady state the smoother is a low-pass filter (a smoothing spline) whose cutoff is
//! about `(q / (R dt))^(1/4)` rad/s for CV and `(q / (R dt))^(1/6)` for CA, with `R` the
//! measurement variance (m²). The defaults ([`RtsParams::default`],
//! [`MotionModel::default_process_noise`]) put that cutoff near 6-8 Hz for 1 cm of measurement
//! noise at 60 fps (and higher for better-triangulated points): above a dog's stride frequency
//! (2-4 Hz at trot and gallop) and its first harmonics, so paw swings are kept, while
//! frame-to-frame triangulation jitter (up to the 30 Hz Nyquist frequency) is removed. On
//! 1 cm white noise this lowers the RMSE to about 0.46x (CV) and 0.40x (CA).
//!
//! ## Gaps
//! Frames where the input has no point are predicted only (no update). After the backward pass:
//! - a gap of at most [`RtsParams::max_gap`] frames between two measured frames is filled with
//!   the smoother's interpolation (with its, larger, posterior variance);
//! - a longer gap is entirely NaN in the output, and the filter restarts after it (the two sides
//!   are smoothed independently);
//! - frames before a joint's first and after its last measurement are NaN.
//!
//! No output is ever a silently copied last value.

use crate::track::Track3d;
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// Standard deviation (m) of one triangulated point used when [`Track3d::variance`] is NaN but
/// the point exists: the typical two-view triangulation error at about
/// [`FALLBACK_ERROR_PX`] pixels of reprojection error (1150 px focal length, 3-4 m away).
pub const FALLBACK_SIGMA_M: f64 = 0.005;

/// Reprojection error (px) at which [`FALLBACK_SIGMA_M`] applies; larger errors scale the
/// fallback standard deviation proportionally.
pub const FALLBACK_ERROR_PX: f64 = 2.0;

/// Prior standard deviation of the velocity (m/s) at the first frame of a segment (diffuse:
/// the data decide).
const PRIOR_VELOCITY_SIGMA: f64 = 1.0e3;

/// Prior standard deviation of the acceleration (m/s²) at the first frame of a segment.
const PRIOR_ACCELERATION_SIGMA: f64 = 1.0e4;

/// Smallest process-noise spectral density used (non-positive values are clamped to this).
const MIN_PROCESS_NOISE: f64 = 1e-12;

/// The per-axis motion model of the smoother.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MotionModel {
    /// Position and velocity, driven by white acceleration (`q` in m²/s³).
    #[default]
    ConstantVelocity,
    /// Position, velocity and acceleration, driven by white jerk (`q` in m²/s⁵).
    ConstantAcceleration,
}

impl MotionModel {
    /// The default process-noise spectral density for this model, tuned for dogs at 60 fps
    /// with up to a centimetre of triangulation noise: 10 m²/s³ for constant velocity (a
    /// frame-mean acceleration standard deviation of `sqrt(q / dt)` ≈ 25 m/s², the order of a
    /// trotting dog's paw; cutoff ≈ 7.9 Hz at 1 cm noise, 14 Hz at 3 mm), 3e3 m²/s⁵ for
    /// constant acceleration (cutoff ≈ 5.6 Hz at 1 cm noise, 8.3 Hz at 3 mm; the extra state
    /// makes gap filling noisier, hence the lower bandwidth).
    pub fn default_process_noise(self) -> f64 {
        match self {
            MotionModel::ConstantVelocity => 10.0,
            MotionModel::ConstantAcceleration => 3.0e3,
        }
    }
}

/// Parameters of [`rts_smooth`].
#[derive(Debug, Clone, PartialEq)]
pub struct RtsParams {
    /// Motion model. Default: [`MotionModel::ConstantVelocity`].
    pub model: MotionModel,
    /// Spectral density of the driving white noise: m²/s³ (white acceleration) for
    /// [`MotionModel::ConstantVelocity`], m²/s⁵ (white jerk) for
    /// [`MotionModel::ConstantAcceleration`]. Larger follows the data more closely. Default:
    /// 10 m²/s³ ([`MotionModel::default_process_noise`]); values `<= 0` act as 1e-12.
    pub process_noise: f64,
    /// Longest gap (frames without a point between two measured frames) that is filled by the
    /// smoother; longer gaps are NaN in the output. Default: 15 frames (0.25 s at 60 fps).
    pub max_gap: usize,
    /// Floor of the measurement variance (m²), so that a very confident point does not pin the
    /// smoother. Default: 4e-6 m² (2 mm standard deviation).
    pub min_variance: f64,
}

impl Default for RtsParams {
    fn default() -> Self {
        Self {
            model: MotionModel::ConstantVelocity,
            process_noise: MotionModel::ConstantVelocity.default_process_noise(),
            max_gap: 15,
            min_variance: 4e-6,
        }
    }
}

impl RtsParams {
    /// The defaults with the constant-acceleration model and its default process noise.
    pub fn constant_acceleration() -> Self {
        Self {
            model: MotionModel::ConstantAcceleration,
            process_noise: MotionModel::ConstantAcceleration.default_process_noise(),
            ..Self::default()
        }
    }
}

/// The measurement variance (m²) of a point whose [`Track3d::variance`] is NaN (or not
/// positive): [`FALLBACK_SIGMA_M`]², scaled by `(error / FALLBACK_ERROR_PX)²` when the
/// reprojection error is larger than [`FALLBACK_ERROR_PX`], and by `2 / n_views` when more than
/// two views were used. A NaN error counts as [`FALLBACK_ERROR_PX`].
pub fn fallback_variance(error_px: f32, n_views: u8) -> f64 {
    let e = if error_px.is_finite() {
        (error_px as f64 / FALLBACK_ERROR_PX).max(1.0)
    } else {
        1.0
    };
    let views = (n_views as f64).max(2.0);
    FALLBACK_SIGMA_M * FALLBACK_SIGMA_M * e * e * 2.0 / views
}

/// Smooth `track` (recorded at `fps` frames per second) joint by joint with a forward Kalman
/// filter and a Rauch-Tung-Striebel backward pass.
///
/// Measurement variance per point: `track.variance[f, j]` (m²), or [`fallback_variance`] where
/// that is not a positive finite number; floored at [`RtsParams::min_variance`]. A point counts
/// as measured when all three coordinates are finite.
///
/// The output has the smoothed points and, in `variance`, the smoothed posterior variance of
/// the position (m², per axis). `error`, `n_views`, `score` and `used` are copied from the
/// input on measured frames; on filled frames (gaps of at most `max_gap` frames) and on NaN
/// frames they are NaN, 0, 0 and 0, so callers can tell measured frames from filled ones.
/// See the module documentation for gaps.
///
/// # Panics
/// If `fps` is not a finite positive number.
pub fn rts_smooth(track: &Track3d, fps: f64, params: &RtsParams) -> Track3d {
    assert!(
        fps.is_finite() && fps > 0.0,
        "rts_smooth: fps must be finite and positive, got {fps}"
    );
    let frames = track.frames();
    let joints = track.joints();
    let dt = 1.0 / fps;
    let q = if params.process_noise.is_finite() && params.process_noise > 0.0 {
        params.process_noise
    } else {
        MIN_PROCESS_NOISE
    };
    let min_var = if params.min_variance.is_finite() {
        params.min_variance.max(0.0)
    } else {
        0.0
    };

    let per_joint: Vec<JointResult> = (0..joints)
        .into_par_iter()
        .map(|j| {
            let mut z = Vec::with_capacity(frames);
            let mut r = Vec::with_capacity(frames);
            for f in 0..frames {
                let p = [
                    track.points[[f, j, 0]] as f64,
                    track.points[[f, j, 1]] as f64,
                    track.points[[f, j, 2]] as f64,
                ];
                if p.iter().all(|v| v.is_finite()) {
                    let v = track.variance[[f, j]] as f64;
                    let v = if v.is_finite() && v > 0.0 {
                        v
                    } else {
                        fallback_variance(track.error[[f, j]], track.n_views[[f, j]])
                    };
                    z.push(p);
                    r.push(v.max(min_var));
                } else {
                    z.push([f64::NAN; 3]);
                    r.push(f64::NAN);
                }
            }
            match params.model {
                MotionModel::ConstantVelocity => {
                    let model = LinearModel::<2>::constant_velocity(dt, q);
                    smooth_series(&model, &z, &r, params.max_gap)
                }
                MotionModel::ConstantAcceleration => {
                    let model = LinearModel::<3>::constant_acceleration(dt, q);
                    smooth_series(&model, &z, &r, params.max_gap)
                }
            }
        })
        .collect();

    let mut out = track.clone();
    let cameras = track.used.shape()[2];
    // sources are set below from the smoothed points
    for (j, res) in per_joint.iter().enumerate() {
        for f in 0..frames {
            let measured = res.measured[f];
            for a in 0..3 {
                out.points[[f, j, a]] = res.points[f][a] as f32;
            }
            out.variance[[f, j]] = res.variance[f] as f32;
            if !measured {
                out.error[[f, j]] = f32::NAN;
                out.n_views[[f, j]] = 0;
                out.score[[f, j]] = 0.0;
                for c in 0..cameras {
                    out.used[[f, j, c]] = 0;
                }
            }
        }
    }
    out.mark_sources_after(track);
    out
}

/// Smoothed series of one joint.
struct JointResult {
    /// Per frame smoothed position (m), NaN where not estimated.
    points: Vec<[f64; 3]>,
    /// Per frame posterior position variance (m²), NaN where not estimated.
    variance: Vec<f64>,
    /// Per frame: the input had a measurement.
    measured: Vec<bool>,
}

/// A discrete linear-Gaussian motion model of one axis with state dimension `N`
/// (position first).
struct LinearModel<const N: usize> {
    /// State transition over one frame.
    f: SMatrix<f64, N, N>,
    /// Process noise covariance over one frame.
    q: SMatrix<f64, N, N>,
    /// Prior variances of the state components other than position at a segment's start.
    prior: SVector<f64, N>,
}

impl LinearModel<2> {
    fn constant_velocity(dt: f64, q: f64) -> Self {
        let f = SMatrix::<f64, 2, 2>::new(1.0, dt, 0.0, 1.0);
        let (d2, d3) = (dt * dt, dt * dt * dt);
        let qm = SMatrix::<f64, 2, 2>::new(d3 / 3.0, d2 / 2.0, d2 / 2.0, dt) * q;
        let prior = SVector::<f64, 2>::new(0.0, PRIOR_VELOCITY_SIGMA * PRIOR_VELOCITY_SIGMA);
        Self { f, q: qm, prior }
    }
}

impl LinearModel<3> {
    fn constant_acceleration(dt: f64, q: f64) -> Self {
        let d2 = dt * dt;
        let f = SMatrix::<f64, 3, 3>::new(1.0, dt, d2 / 2.0, 0.0, 1.0, dt, 0.0, 0.0, 1.0);
        let (d3, d4, d5) = (d2 * dt, d2 * d2, d2 * d2 * dt);
        let qm = SMatrix::<f64, 3, 3>::new(
            d5 / 20.0,
            d4 / 8.0,
            d3 / 6.0,
            d4 / 8.0,
            d3 / 3.0,
            d2 / 2.0,
            d3 / 6.0,
            d2 / 2.0,
            dt,
        ) * q;
        let prior = SVector::<f64, 3>::new(
            0.0,
            PRIOR_VELOCITY_SIGMA * PRIOR_VELOCITY_SIGMA,
            PRIOR_ACCELERATION_SIGMA * PRIOR_ACCELERATION_SIGMA,
        );
        Self { f, q: qm, prior }
    }
}

/// Smooth one joint's series: `z[f]` the measured point (NaN where missing), `r[f]` its
/// variance. Splits into segments at gaps longer than `max_gap`.
fn smooth_series<const N: usize>(
    model: &LinearModel<N>,
    z: &[[f64; 3]],
    r: &[f64],
    max_gap: usize,
) -> JointResult {
    let frames = z.len();
    let measured: Vec<bool> = r.iter().map(|v| v.is_finite()).collect();
    let mut out = JointResult {
        points: vec![[f64::NAN; 3]; frames],
        variance: vec![f64::NAN; frames],
        measured: measured.clone(),
    };
    let idx: Vec<usize> = (0..frames).filter(|&f| measured[f]).collect();
    let mut seg_start = 0;
    for k in 0..idx.len() {
        let last = k + 1 == idx.len() || idx[k + 1] - idx[k] - 1 > max_gap;
        if last {
            smooth_segment(model, z, r, idx[seg_start], idx[k], &mut out);
            seg_start = k + 1;
        }
    }
    out
}

/// Kalman filter + RTS smoother over frames `a..=b` (both measured; inner gaps predicted only).
fn smooth_segment<const N: usize>(
    model: &LinearModel<N>,
    z: &[[f64; 3]],
    r: &[f64],
    a: usize,
    b: usize,
    out: &mut JointResult,
) {
    let len = b - a + 1;
    // Filtered state (N x 3: one column per axis) and covariance; predicted ones for k > 0.
    let mut xf: Vec<SMatrix<f64, N, 3>> = Vec::with_capacity(len);
    let mut pf: Vec<SMatrix<f64, N, N>> = Vec::with_capacity(len);
    let mut xp: Vec<SMatrix<f64, N, 3>> = Vec::with_capacity(len);
    let mut pp: Vec<SMatrix<f64, N, N>> = Vec::with_capacity(len);

    // First frame: the measurement itself, with diffuse higher-order states.
    let mut x0 = SMatrix::<f64, N, 3>::zeros();
    for ax in 0..3 {
        x0[(0, ax)] = z[a][ax];
    }
    let mut p0 = SMatrix::<f64, N, N>::from_diagonal(&model.prior);
    p0[(0, 0)] = r[a];
    xp.push(x0);
    pp.push(p0);
    xf.push(x0);
    pf.push(p0);

    let ft = model.f.transpose();
    for k in 1..len {
        let f = a + k;
        let x_pred = model.f * xf[k - 1];
        let p_pred = symmetrize(model.f * pf[k - 1] * ft + model.q);
        let (x_upd, p_upd) = if r[f].is_finite() {
            // H = [1, 0, ...]: scalar innovation per axis, shared gain.
            let s = p_pred[(0, 0)] + r[f];
            let gain: SVector<f64, N> = p_pred.column(0) / s;
            let mut x = x_pred;
            for ax in 0..3 {
                let innov = z[f][ax] - x_pred[(0, ax)];
                for i in 0..N {
                    x[(i, ax)] += gain[i] * innov;
                }
            }
            let p = symmetrize(p_pred - gain * p_pred.row(0));
            (x, p)
        } else {
            (x_pred, p_pred)
        };
        xp.push(x_pred);
        pp.push(p_pred);
        xf.push(x_upd);
        pf.push(p_upd);
    }

    // Backward pass.
    let mut xs = xf[len - 1];
    let mut ps = pf[len - 1];
    write_out(out, b, &xs, &ps);
    for k in (0..len - 1).rev() {
        // C = P_f[k] F^T P_p[k+1]^-1, via C^T = P_p[k+1]^-1 F P_f[k].
        let rhs = model.f * pf[k];
        let ct = match pp[k + 1].cholesky() {
            Some(ch) => Some(ch.solve(&rhs)),
            None => pp[k + 1].try_inverse().map(|inv| inv * rhs),
        };
        match ct {
            Some(ct) => {
                let c = ct.transpose();
                xs = xf[k] + c * (xs - xp[k + 1]);
                ps = symmetrize(pf[k] + c * (ps - pp[k + 1]) * ct);
            }
            None => {
                xs = xf[k];
                ps = pf[k];
            }
        }
        write_out(out, a + k, &xs, &ps);
    }
}

fn write_out<const N: usize>(
    out: &mut JointResult,
    f: usize,
    x: &SMatrix<f64, N, 3>,
    p: &SMatrix<f64, N, N>,
) {
    out.points[f] = [x[(0, 0)], x[(0, 1)], x[(0, 2)]];
    out.variance[f] = p[(0, 0)].max(0.0);
}

fn symmetrize<const N: usize>(p: SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (p + p.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const FPS: f64 = 60.0;
    const FRAMES: usize = 600;

    /// A smooth 3D trajectory per joint: sum of sinusoids (0.2-0.8 Hz, 5-25 cm) plus a drift.
    fn truth(joints: usize, seed: u64) -> Vec<Vec<[f64; 3]>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..joints)
            .map(|_| {
                let comps: Vec<(usize, f64, f64, f64)> = (0..9)
                    .map(|i| {
                        (
                            i % 3,
                            rng.random_range(0.2..0.8),
                            rng.random_range(0.05..0.25),
                            rng.random_range(0.0..std::f64::consts::TAU),
                        )
                    })
                    .collect();
                let v = [
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.3..0.3),
                    0.0,
                ];
                (0..FRAMES)
                    .map(|f| {
                        let t = f as f64 / FPS;
                        let mut p = [v[0] * t, v[1] * t, 0.4 + v[2] * t];
                        for &(ax, fr, amp, ph) in &comps {
                            p[ax] += amp * (std::f64::consts::TAU * fr * t + ph).sin();
                        }
                        p
                    })
                    .collect()
            })
            .collect()
    }

    fn noisy_track(gt: &[Vec<[f64; 3]>], sigma: f64, seed: u64) -> Track3d {
        let joints = gt.len();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, sigma).unwrap_or_else(|_| unreachable!());
        let mut t = Track3d::empty(FRAMES, joints, 4);
        for (j, series) in gt.iter().enumerate() {
            for (f, p) in series.iter().enumerate() {
                for (a, &v) in p.iter().enumerate() {
                    t.points[[f, j, a]] = (v + n.sample(&mut rng)) as f32;
                }
                t.variance[[f, j]] = (sigma * sigma) as f32;
                t.error[[f, j]] = 1.5;
                t.n_views[[f, j]] = 4;
                t.score[[f, j]] = 0.9;
                for c in 0..4 {
                    t.used[[f, j, c]] = 1;
                }
            }
        }
        t
    }

    fn rmse(t: &Track3d, gt: &[Vec<[f64; 3]>], frames: impl Iterator<Item = usize> + Clone) -> f64 {
        let mut s = 0.0;
        let mut n = 0usize;
        for (j, series) in gt.iter().enumerate() {
            for f in frames.clone() {
                for (a, &v) in series[f].iter().enumerate() {
                    let d = t.points[[f, j, a]] as f64 - v;
                    s += d * d;
                }
                n += 1;
            }
        }
        (s / n as f64).sqrt()
    }

    #[test]
    fn rts_reduces_noise_for_both_models() {
        let gt = truth(4, 7);
        let raw = noisy_track(&gt, 0.01, 8);
        let raw_rmse = rmse(&raw, &gt, 0..FRAMES);
        for params in [RtsParams::default(), RtsParams::constant_acceleration()] {
            let s = rts_smooth(&raw, FPS, &params);
            let e = rmse(&s, &gt, 0..FRAMES);
            println!(
                "{:?}: raw RMSE {:.2} mm, smoothed {:.2} mm",
                params.model,
                raw_rmse * 1e3,
                e * 1e3
            );
            assert!(
                e < 0.5 * raw_rmse,
                "{:?}: {e} vs raw {raw_rmse}",
                params.model
            );
            // Posterior variance below the measurement variance on measured frames.
            let v = s.variance[[300, 0]];
            assert!(v > 0.0 && v < 1e-4, "{v}");
            assert_eq!(s.n_views, raw.n_views);
            assert_eq!(s.used, raw.used);
        }
    }

    #[test]
    fn rts_fills_short_gaps_and_leaves_long_ones_nan() {
        let gt = truth(3, 11);
        let mut t = noisy_track(&gt, 0.01, 12);
        let clear = |t: &mut Track3d, j: usize, r: std::ops::Range<usize>| {
            for f in r {
                for a in 0..3 {
                    t.points[[f, j, a]] = f32::NAN;
                }
                t.variance[[f, j]] = f32::NAN;
                t.error[[f, j]] = f32::NAN;
                t.n_views[[f, j]] = 0;
                t.score[[f, j]] = 0.0;
                for c in 0..4 {
                    t.used[[f, j, c]] = 0;
                }
            }
        };
        // 10-frame gaps (filled), on joints 0 and 2.
        let short: Vec<(usize, usize)> = vec![(0, 200), (0, 300), (2, 100), (2, 250), (2, 500)];
        for &(j, f0) in &short {
            clear(&mut t, j, f0..f0 + 10);
        }
        clear(&mut t, 0, 400..440); // 40 frames: NaN
        clear(&mut t, 1, 0..25); // leading
        clear(&mut t, 1, 570..600); // trailing
        let params = RtsParams::default();
        assert_eq!(params.max_gap, 15);
        for params in [params, RtsParams::constant_acceleration()] {
            let s = rts_smooth(&t, FPS, &params);
            let (mut sum, mut sum2, mut n, mut max_err) = (0.0, 0.0, 0usize, 0.0f64);
            for &(j, f0) in &short {
                for (f, g) in gt[j].iter().enumerate().skip(f0).take(10) {
                    assert!(s.has(f, j));
                    assert_eq!(s.n_views[[f, j]], 0);
                    assert_eq!(s.used[[f, j, 0]], 0);
                    assert!(s.error[[f, j]].is_nan());
                    assert!(s.variance[[f, j]] > s.variance[[f0 - 10, j]]);
                    let d2: f64 = (0..3)
                        .map(|a| (s.points[[f, j, a]] as f64 - g[a]).powi(2))
                        .sum();
                    sum += d2.sqrt();
                    sum2 += d2;
                    n += 1;
                    max_err = max_err.max(d2.sqrt());
                }
            }
            let mean = sum / n as f64;
            let rms = (sum2 / n as f64).sqrt();
            println!(
                "{:?}: 10-frame gaps filled with mean 3D error {:.2} mm (RMS {:.2}, max {:.2})",
                params.model,
                mean * 1e3,
                rms * 1e3,
                max_err * 1e3
            );
            // The error is dominated by the 1 cm noise on the gap's ends (RMS ~1.7 cm in 3D on
            // measured frames before smoothing).
            assert!(mean < 0.02, "{mean}");
            assert!(max_err < 0.04, "{max_err}");
            for f in 400..440 {
                assert!(!s.has(f, 0), "frame {f} of a 40-frame gap is not NaN");
                assert!(s.variance[[f, 0]].is_nan());
            }
            assert!(s.has(399, 0) && s.has(440, 0));
            for f in (0..25).chain(570..600) {
                assert!(!s.has(f, 1), "leading/trailing frame {f} is not NaN");
                assert!(s.points[[f, 1, 1]].is_nan() && s.points[[f, 1, 2]].is_nan());
            }
            assert!(s.has(25, 1) && s.has(569, 1));
        }
    }

    #[test]
    fn rts_reproduces_a_noise_free_constant_velocity_line() {
        let mut t = Track3d::empty(FRAMES, 1, 1);
        let p0 = [-1.2, 0.5, 0.3];
        let v = [0.4, -0.15, 0.05];
        let line = |f: usize| -> [f64; 3] {
            let s = f as f64 / FPS;
            [p0[0] + v[0] * s, p0[1] + v[1] * s, p0[2] + v[2] * s]
        };
        for f in 0..FRAMES {
            if (300..305).contains(&f) {
                continue; // a short gap is interpolated exactly too
            }
            for (a, &v) in line(f).iter().enumerate() {
                t.points[[f, 0, a]] = v as f32;
            }
            t.variance[[f, 0]] = 1e-4;
        }
        for params in [RtsParams::default(), RtsParams::constant_acceleration()] {
            let s = rts_smooth(&t, FPS, &params);
            let mut max_err: f64 = 0.0;
            for f in 0..FRAMES {
                for (a, &v) in line(f).iter().enumerate() {
                    max_err = max_err.max((s.points[[f, 0, a]] as f64 - v).abs());
                }
            }
            println!(
                "{:?}: constant-velocity line max error {max_err:.3e} m",
                params.model
            );
            assert!(max_err < 1e-6, "{:?}: {max_err}", params.model);
        }
    }

    #[test]
    fn rts_fallback_variance_and_single_points() {
        assert!((fallback_variance(f32::NAN, 2) - 2.5e-5).abs() < 1e-12);
        assert!((fallback_variance(4.0, 2) - 1e-4).abs() < 1e-12);
        assert!((fallback_variance(1.0, 8) - 6.25e-6).abs() < 1e-12);
        // An isolated measurement between long gaps stays itself; NaN variance uses the fallback.
        let mut t = Track3d::empty(100, 1, 2);
        for a in 0..3 {
            t.points[[50, 0, a]] = 0.25 * a as f32;
        }
        t.n_views[[50, 0]] = 2;
        let s = rts_smooth(&t, FPS, &RtsParams::default());
        for f in 0..100 {
            assert_eq!(s.has(f, 0), f == 50);
        }
        assert_eq!(s.points[[50, 0, 2]], 0.5);
        assert!((s.variance[[50, 0]] as f64 - 2.5e-5).abs() < 1e-9);
        // Empty tracks are fine.
        let e = rts_smooth(&Track3d::empty(0, 3, 1), FPS, &RtsParams::default());
        assert_eq!(e.frames(), 0);
    }
}
