//! Per-clip estimates of the robust stage's two data-dependent settings: the inlier threshold
//! (from the detector's reprojection noise in this clip) and the two-view score minimum (from
//! this detector's score distribution). No constant fitted to one detector: a real OpenPose clip
//! scores its detections around 0.62 (10th percentile 0.40), ipet's synthetic detector around
//! 0.89 (10th percentile 0.79), and their pixel noise differs by a factor of two or more.
//!
//! **Noise.** For a point seen by `n` views with isotropic Gaussian pixel noise of standard
//! deviation `sigma` per axis, the reprojection error `e_i` of view `i` at the least-squares
//! point satisfies `E[e_i^2] = 2 sigma^2 (1 - 3 / (2 n))` (3 of the `2 n` degrees of freedom go
//! into the point), and `e_i^2 / (1 - 3 / (2 n))` is `sigma^2 chi^2_2`, whose `q` quantile is
//! `-2 ln(1 - q) sigma^2`. So, with `q` = [`NOISE_QUANTILE`] (the lower quartile),
//!
//! ```text
//! sigma_hat = sqrt( quantile_q [ e_i^2 / (1 - 3 / (2 n_i)) ] / (-2 ln(1 - q)) )
//! ```
//!
//! over the inlier views of points with at least three inliers (two views leave 1 of 4 degrees
//! of freedom and say little). A low quantile keeps it robust to the outliers the robust stage
//! did not reject and to heavy tails. On the real pose2sim trial (OpenPose BODY_25B,
//! 1088x1920) it finds 13.1 px (the median gives 13.9: the noise there is large, not
//! contaminated); on `ipet synth` 2.7 px for the dog and 4.9 px for the body. The inliers come from the robust stage itself, run on an evenly spaced sample of
//! points: first with a wide gate (`START_GATE` of the image diagonal, which no detector noise
//! comes near), then once more with the gate at `K_SIGMA * sigma_hat`; the threshold is
//! `K_SIGMA * sigma_hat` of that second pass. At `4 sigma` a Gaussian inlier is cut with
//! probability `exp(-8) = 3e-4`, so the truncation does not bias `sigma_hat`.
//!
//! **Two-view score minimum.** Two views cannot outvote each other, and a detector's guesses for
//! hidden keypoints (its low scores) agree by chance often enough to matter; a point supported by
//! exactly two views needs both scores at least the clip's `TWO_VIEW_QUANTILE` quantile of
//! detection scores (the weakest tenth of what this detector reported here).

use crate::dlt::{observe, reprojection_errors, Obs};
use crate::robust::{triangulate_robust, RobustParams};
use ipet_core::Camera;
use nalgebra::Vector2;
use ndarray::ArrayView3;
use rayon::prelude::*;

/// The gate of the first pass, as a fraction of the image diagonal (2 %: 44 px at 1080p).
pub const START_GATE: f64 = 0.02;
/// Inlier threshold in units of the estimated noise.
pub const K_SIGMA: f64 = 4.0;
/// Quantile of the clip's detection scores that both views of a two-view point must reach.
pub const TWO_VIEW_QUANTILE: f64 = 0.10;
/// Quantile of the scaled squared residuals the noise is read from (the lower quartile: real
/// detectors' errors are heavy-tailed, and the upper half of the residuals holds the
/// outliers the first wide gate let in).
pub const NOISE_QUANTILE: f64 = 0.25;
/// Points sampled for the noise estimate (evenly spaced over frames and joints).
pub const SAMPLE_POINTS: usize = 4000;
/// Fewest inlier residuals for a noise estimate; with fewer the default threshold stays.
pub const MIN_RESIDUALS: usize = 60;

/// What [`estimate`] found in a clip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipEstimates {
    /// Estimated detector noise (px per axis); `None` with too few multi-view points.
    pub noise_px: Option<f64>,
    /// Inlier residuals behind `noise_px`.
    pub residuals: usize,
    /// Median detection score (scores at least `min_score`); `None` without detections.
    pub score_median: Option<f64>,
    /// The [`TWO_VIEW_QUANTILE`] quantile of the detection scores.
    pub score_low: Option<f64>,
}

impl ClipEstimates {
    /// The inlier threshold these estimates give (`K_SIGMA * noise`, at least 1 px).
    pub fn threshold_px(&self) -> Option<f64> {
        self.noise_px.map(|s| (K_SIGMA * s).max(1.0))
    }
}

/// The `q` quantile (0..1, linear interpolation between the order statistics `i` and `i + 1`)
/// of `v` (reordered in place, by selection: linear time, no full sort); `None` if empty.
fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos - pos.floor());
    let (_, &mut lo, above) = v.select_nth_unstable_by(i, f64::total_cmp);
    // the next order statistic is the smallest of those above the i-th
    let hi = above.iter().copied().min_by(f64::total_cmp).unwrap_or(lo);
    Some(lo + frac * (hi - lo))
}

/// Usable observations of point `(f, j)`: finite, score at least `min_score`, in front of the
/// camera.
fn observations(
    cams: &[Camera],
    obs: &[ArrayView3<f32>],
    f: usize,
    j: usize,
    min_score: f64,
) -> Vec<Obs> {
    let mut list = Vec::with_capacity(obs.len());
    for (c, o) in obs.iter().enumerate() {
        let (x, y, s) = (o[[f, j, 0]], o[[f, j, 1]], o[[f, j, 2]]);
        if !(x.is_finite() && y.is_finite()) || (s as f64) < min_score {
            continue;
        }
        if let Some(ob) = observe(&cams[c], c, Vector2::new(x as f64, y as f64), s as f64) {
            list.push(ob);
        }
    }
    list
}

/// `e^2 / (1 - 3 / (2 n))` of every inlier view of the sampled points with at least three
/// inliers, triangulated by the robust stage with gate `tau`.
fn scaled_residuals(cams: &[Camera], sample: &[Vec<Obs>], p: &RobustParams, tau: f64) -> Vec<f64> {
    let rp = RobustParams {
        threshold_px: tau,
        ..p.clone()
    };
    sample
        .par_iter()
        .flat_map_iter(|list| {
            let mut out = Vec::new();
            if list.len() < 3 {
                return out;
            }
            if let Some(r) = triangulate_robust(cams, list, &rp) {
                let inl: Vec<Obs> = list
                    .iter()
                    .zip(&r.inliers)
                    .filter(|(_, &k)| k)
                    .map(|(o, _)| *o)
                    .collect();
                let n = inl.len();
                if n >= 3 {
                    let dof = 1.0 - 1.5 / n as f64;
                    out.extend(
                        reprojection_errors(cams, &inl, &r.point.x)
                            .into_iter()
                            .map(|e| e * e / dof),
                    );
                }
            }
            out
        })
        .collect()
}

/// Estimate the detector noise and score quantiles of a clip: `obs` are the cameras' `(F, J, 3)`
/// detections (`x, y, score`), `p` the robust stage's parameters (its `min_score`, `max_pairs`,
/// `max_std_per_px`; its threshold and two-view minimum are what this replaces).
pub fn estimate(cams: &[Camera], obs: &[ArrayView3<f32>], p: &RobustParams) -> ClipEstimates {
    let frames = obs.first().map(|o| o.shape()[0]).unwrap_or(0);
    let joints = obs.first().map(|o| o.shape()[1]).unwrap_or(0);
    // the score quantiles (every detection) and the noise (a sample, two robust passes) are
    // independent: side by side
    let ((score_low, score_median), (noise, residuals)) = rayon::join(
        || {
            let mut scores: Vec<f64> = obs
                .iter()
                .flat_map(|o| {
                    o.rows()
                        .into_iter()
                        .filter(|r| r[0].is_finite() && r[1].is_finite() && r[2].is_finite())
                        .map(|r| r[2] as f64)
                        .filter(|&s| s >= p.min_score)
                        .collect::<Vec<_>>()
                })
                .collect();
            let score_low = quantile(&mut scores, TWO_VIEW_QUANTILE);
            let score_median = quantile(&mut scores, 0.5);
            (score_low, score_median)
        },
        || {
            // evenly spaced points over the clip
            let total = frames * joints;
            let step = total.div_ceil(SAMPLE_POINTS).max(1);
            // the sampled points' observations, undistorted once for both passes
            let sample: Vec<Vec<Obs>> = (0..total)
                .step_by(step)
                .collect::<Vec<_>>()
                .par_iter()
                .map(|&k| {
                    observations(cams, obs, k / joints.max(1), k % joints.max(1), p.min_score)
                })
                .collect();
            let diag = cams
                .iter()
                .map(|c| (c.size[0] as f64).hypot(c.size[1] as f64))
                .fold(0.0f64, f64::max);
            let mut tau = (START_GATE * diag).max(4.0);
            let mut noise = None;
            let mut residuals = 0;
            for _pass in 0..2 {
                let mut r = scaled_residuals(cams, &sample, p, tau);
                if r.len() < MIN_RESIDUALS {
                    break;
                }
                residuals = r.len();
                // the q quantile of sigma^2 chi^2_2 is -2 ln(1 - q) sigma^2
                let qv = quantile(&mut r, NOISE_QUANTILE).unwrap_or(0.0);
                let sigma = (qv / (-2.0 * (1.0 - NOISE_QUANTILE).ln())).sqrt();
                noise = Some(sigma);
                tau = (K_SIGMA * sigma).max(1.0);
            }
            (noise, residuals)
        },
    );
    ClipEstimates {
        noise_px: noise,
        residuals,
        score_median,
        score_low,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipet_core::Camera;
    use nalgebra::{Matrix3, Vector3};
    use ndarray::Array3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// `n` cameras on a 4 m circle looking at the origin, 1920 x 1080, f = 1200 px.
    fn rig(n: usize) -> Vec<Camera> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                let c = Vector3::new(4.0 * a.cos(), 4.0 * a.sin(), 1.2);
                Camera::look_at(
                    format!("cam{i}"),
                    [1920, 1080],
                    Matrix3::new(1200.0, 0.0, 960.0, 0.0, 1200.0, 540.0, 0.0, 0.0, 1.0),
                    [0.0; 5],
                    c,
                    Vector3::new(0.0, 0.0, 0.8),
                    Vector3::z(),
                )
            })
            .collect()
    }

    /// Detections of random points with Gaussian noise `sigma`, a fraction `outliers` of
    /// them displaced by 40-120 px, scores uniform in [lo, hi].
    fn detections(
        cams: &[Camera],
        frames: usize,
        joints: usize,
        sigma: f64,
        outliers: f64,
        (lo, hi): (f64, f64),
        seed: u64,
    ) -> Vec<Array3<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma).expect("sigma > 0");
        let pts: Vec<Vector3<f64>> = (0..frames * joints)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.6..0.6),
                    rng.random_range(0.2..1.6),
                )
            })
            .collect();
        cams.iter()
            .map(|cam| {
                let mut a = Array3::<f32>::zeros((frames, joints, 3));
                for f in 0..frames {
                    for j in 0..joints {
                        let q = cam.project(&pts[f * joints + j]).expect("in front");
                        let mut d = Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                        if rng.random::<f64>() < outliers {
                            let ang = rng.random_range(0.0..std::f64::consts::TAU);
                            d += rng.random_range(40.0..120.0) * Vector2::new(ang.cos(), ang.sin());
                        }
                        a[[f, j, 0]] = (q.x + d.x) as f32;
                        a[[f, j, 1]] = (q.y + d.y) as f32;
                        a[[f, j, 2]] = rng.random_range(lo..hi) as f32;
                    }
                }
                a
            })
            .collect()
    }

    #[test]
    fn noise_estimate_recovers_the_pixel_noise_with_outliers() {
        let cams = rig(6);
        for (sigma, seed) in [(1.5, 1), (3.0, 2), (7.0, 3)] {
            let det = detections(&cams, 200, 20, sigma, 0.08, (0.3, 0.9), seed);
            let views: Vec<_> = det.iter().map(|d| d.view()).collect();
            let e = estimate(&cams, &views, &RobustParams::default());
            let got = e.noise_px.expect("enough points");
            assert!(
                (got - sigma).abs() < 0.12 * sigma,
                "sigma {sigma}: estimated {got:.3} px from {} residuals",
                e.residuals
            );
            let tau = e.threshold_px().expect("a threshold");
            assert!(
                (tau - 4.0 * sigma).abs() < 0.5 * sigma,
                "tau {tau:.2} for sigma {sigma}"
            );
        }
    }

    #[test]
    fn two_view_minimum_is_the_clips_low_score_quantile() {
        let cams = rig(3);
        let det = detections(&cams, 50, 10, 2.0, 0.0, (0.4, 0.8), 4);
        let views: Vec<_> = det.iter().map(|d| d.view()).collect();
        let e = estimate(&cams, &views, &RobustParams::default());
        // uniform on [0.4, 0.8]: 10th percentile 0.44, median 0.60
        let low = e.score_low.expect("scores");
        let med = e.score_median.expect("scores");
        assert!((low - 0.44).abs() < 0.01, "p10 {low}");
        assert!((med - 0.60).abs() < 0.01, "median {med}");
    }

    #[test]
    fn too_few_multi_view_points_give_no_noise_estimate() {
        let cams = rig(2); // two views: no point has three
        let det = detections(&cams, 40, 10, 2.0, 0.0, (0.5, 0.9), 5);
        let views: Vec<_> = det.iter().map(|d| d.view()).collect();
        let e = estimate(&cams, &views, &RobustParams::default());
        assert_eq!(e.noise_px, None);
        assert_eq!(e.threshold_px(), None);
        let mut v = vec![3.0, 1.0, 2.0];
        assert_eq!(quantile(&mut v, 0.5), Some(2.0));
        assert_eq!(quantile(&mut [], 0.5), None);
    }

    /// The selection quantile is bit for bit the sorted array's linear interpolation, with
    /// ties, at the ends and in between, whatever order the values come in.
    #[test]
    fn quantile_by_selection_equals_the_sorted_interpolation() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for n in [1usize, 2, 3, 10, 257, 4000] {
            let v: Vec<f64> = (0..n)
                .map(|_| (rng.random_range(0.0..50.0f64)).round() / 7.0)
                .collect();
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            for q in [0.0, 0.1, 0.25, 0.5, 0.9, 1.0] {
                let pos = q * (n - 1) as f64;
                let (i, frac) = (pos.floor() as usize, pos - pos.floor());
                let hi = sorted[(i + 1).min(n - 1)];
                let want = sorted[i] + frac * (hi - sorted[i]);
                assert_eq!(quantile(&mut v.clone(), q), Some(want), "n {n} q {q}");
            }
        }
    }
}
