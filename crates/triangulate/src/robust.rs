//! Stage `robust`: reject outlier views per point (gross detector errors, left/right swaps)
//! and triangulate whole clips in parallel.
//!
//! Method (MSAC over view pairs, then inlier refit): every pair of views proposes a point by
//! two-view DLT; each proposal is scored by the truncated quadratic reprojection cost
//! `sum_i w_i min(e_i^2, tau^2)` over all views; the best proposal's inliers (`e < tau`) are
//! re-triangulated (weighted DLT + Gauss-Newton) and the inlier set is recomputed once from the
//! refit point. With `n` views this costs at most [`RobustParams::max_pairs`] two-view solves
//! and `n` projections each — linear in `n`, unlike aniposelib's exhaustive subset search
//! (`2^n`).
//!
//! Two shortcuts come first. When every view is within `tau` of the DLT point of all views, that
//! point (polished) is the answer. When a majority of at least three is, the majority is refit
//! and kept if the refit separates the views cleanly (every view within `tau` or beyond
//! `2 tau`) and its inliers are again a majority that all fit it within `tau`. Anything else
//! goes to the pair hypotheses. On synthetic sessions the trimmed refit decides most of the
//! points with a view beyond `tau` of the DLT point, and the stage's MPJPE stays that of the
//! pair search for all of them: `scripts/bench_triangulate.sh` prints how many points each
//! branch decides and both MPJPEs (example `robust_paths`).

use crate::dlt::{observe, reprojection_errors, triangulate, Obs};
use crate::track::Track3d;
use ipet_core::Camera;
use nalgebra::Vector2;
use ndarray::ArrayView3;
use rayon::prelude::*;

/// Parameters of the robust stage.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustParams {
    /// Inlier threshold (px). Default 12 px: ~4 sigma of the detector noise at 1080p while
    /// outliers and swaps are displaced by 30 px or more.
    pub threshold_px: f64,
    /// Detections with a lower score are ignored. Default 0.05.
    pub min_score: f64,
    /// Most view pairs tried per point (the highest-scoring pairs first). Default 24.
    pub max_pairs: usize,
    /// Disable outlier rejection (plain weighted DLT over every view): stage `dlt`.
    pub reject: bool,
    /// Reject points whose worst-direction standard deviation exceeds this (m per px of image
    /// noise): nearly parallel rays. Default 0.008 m/px (~2.5 cm at 3 px of noise).
    pub max_std_per_px: f64,
    /// A point supported by exactly two views needs both scores at least this: two views
    /// cannot outvote each other, and a detector's guesses for hidden keypoints (medium scores)
    /// agree by chance often enough to matter. Default 0.7.
    pub two_view_min_score: f64,
}

impl Default for RobustParams {
    fn default() -> Self {
        Self {
            threshold_px: 12.0,
            min_score: 0.05,
            max_pairs: 24,
            reject: true,
            max_std_per_px: 0.008,
            two_view_min_score: 0.7,
        }
    }
}

/// Result for one point: the point and which observations were used.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustPoint {
    pub point: crate::dlt::Point,
    /// Flags parallel to the input observations.
    pub inliers: Vec<bool>,
}

/// Triangulate one point from its observations, rejecting outlier views.
pub fn triangulate_robust(cams: &[Camera], obs: &[Obs], p: &RobustParams) -> Option<RobustPoint> {
    robust_traced(cams, obs, p, true).0
}

/// Which branch of the outlier rejection (module documentation) decided a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Branch {
    /// Every view within `tau` of the DLT point of all views.
    AllViews,
    /// A majority agreed with that point and its trimmed refit was kept.
    TrimmedRefit,
    /// The pair hypotheses (tried, or for two disagreeing views, none to try).
    PairSearch,
}

/// How many points each branch of the outlier rejection decided (module documentation), over
/// the points with at least two usable views. For `scripts/bench_triangulate.sh`.
#[doc(hidden)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BranchCounts {
    pub all_views: usize,
    pub trimmed_refit: usize,
    pub pair_search: usize,
}

/// [`triangulate_robust`], with the trimmed refit on or off, and the branch that decided the
/// point (`None` without outlier rejection or with fewer than two views).
fn robust_traced(
    cams: &[Camera],
    obs: &[Obs],
    p: &RobustParams,
    trimmed: bool,
) -> (Option<RobustPoint>, Option<Branch>) {
    if obs.len() < 2 {
        return (None, None);
    }
    if !p.reject {
        let point = triangulate(cams, obs).map(|point| RobustPoint {
            point,
            inliers: vec![true; obs.len()],
        });
        return (point, None);
    }
    let (r, branch) = triangulate_consensus(cams, obs, p, trimmed);
    let Some(r) = r else {
        return (None, Some(branch));
    };
    let n_in = r.inliers.iter().filter(|&&k| k).count();
    let weak_pair = n_in == 2
        && obs
            .iter()
            .zip(&r.inliers)
            .any(|(o, &k)| k && o.w < p.two_view_min_score);
    (
        (r.point.std_per_px <= p.max_std_per_px && !weak_pair).then_some(r),
        Some(branch),
    )
}

/// Confidence of the adaptive stopping rule of the pair hypotheses.
const CONFIDENCE: f64 = 0.99;

/// Pair hypotheses tried at least (when the views disagree).
const MIN_PAIRS: usize = 4;

/// The observations flagged in `keep` (parallel to `obs`).
fn selected(obs: &[Obs], keep: &[bool]) -> Vec<Obs> {
    obs.iter()
        .zip(keep)
        .filter(|(_, &k)| k)
        .map(|(o, _)| *o)
        .collect()
}

/// The trimmed refit of [`triangulate_consensus`]: triangulate the views marked in `keep`,
/// take as inliers the views within `tau` px of that point, and accept them when they are a
/// majority of at least three whose own refit leaves every one of them within `tau`.
fn trimmed_refit(cams: &[Camera], obs: &[Obs], keep: &[bool], tau: f64) -> Option<RobustPoint> {
    let select = |inl: &[bool]| selected(obs, inl);
    let first = triangulate(cams, &select(keep))?;
    let errs = reprojection_errors(cams, obs, &first.x);
    // Every view is clearly in or out: an ambiguous one (between tau and 2 tau) is left to the
    // pair hypotheses.
    if errs.iter().any(|&e| e >= tau && e < 2.0 * tau) {
        return None;
    }
    let inliers: Vec<bool> = errs.iter().map(|e| *e < tau).collect();
    let n_in = inliers.iter().filter(|&&k| k).count();
    if n_in < 3 || 2 * n_in <= obs.len() {
        return None;
    }
    let point = if inliers == keep {
        first
    } else {
        triangulate(cams, &select(&inliers))?
    };
    (point.max_error < tau).then_some(RobustPoint { point, inliers })
}

/// The outlier rejection of the module documentation (the trimmed refit only with `trimmed`),
/// and the branch that decided.
fn triangulate_consensus(
    cams: &[Camera],
    obs: &[Obs],
    p: &RobustParams,
    trimmed: bool,
) -> (Option<RobustPoint>, Branch) {
    let tau2 = p.threshold_px * p.threshold_px;
    // All views agree? Cheap path. The plain DLT decides (a gross outlier shows at the DLT
    // point already; the polish moves points by a fraction of a pixel), and only then is the
    // point polished and checked again.
    if let Some(x0) = crate::dlt::dlt(cams, obs) {
        let near: Vec<bool> = obs
            .iter()
            .map(|o| {
                cams[o.cam]
                    .project(&x0)
                    .is_some_and(|q| (q - o.px).norm_squared() < tau2)
            })
            .collect();
        let n_near = near.iter().filter(|&&k| k).count();
        if n_near == obs.len() {
            if let Some(all) = crate::dlt::triangulate_from(cams, obs, x0) {
                if all.max_error < p.threshold_px {
                    let point = RobustPoint {
                        point: all,
                        inliers: near,
                    };
                    return (Some(point), Branch::AllViews);
                }
            }
        } else if trimmed && n_near >= 3 && 2 * n_near > obs.len() {
            // A majority agrees with the DLT of all views (a few gross outliers pull the DLT
            // point by a fraction of their error): refit on it, and keep the result if the
            // views within the threshold of the refit are again a majority that all fit it.
            if let Some(r) = trimmed_refit(cams, obs, &near, p.threshold_px) {
                return (Some(r), Branch::TrimmedRefit);
            }
        }
    }
    (pair_search(cams, obs, p), Branch::PairSearch)
}

/// The pair hypotheses and the inlier refit of the best one (module documentation).
fn pair_search(cams: &[Camera], obs: &[Obs], p: &RobustParams) -> Option<RobustPoint> {
    let tau2 = p.threshold_px * p.threshold_px;
    if obs.len() == 2 {
        return None;
    }
    // Pairs, highest score product first.
    let mut order: Vec<usize> = (0..obs.len()).collect();
    order.sort_by(|&a, &b| obs[b].w.total_cmp(&obs[a].w));
    let mut pairs = Vec::new();
    'outer: for s in 1..order.len() {
        for a in 0..s {
            pairs.push((order[a], order[s]));
            if pairs.len() >= p.max_pairs {
                break 'outer;
            }
        }
    }
    let mut best: Option<(f64, nalgebra::Vector3<f64>)> = None;
    // Adaptive stopping (RANSAC's): with an inlier fraction w, a random pair is all-inlier with
    // probability w², so after k pairs a good one was missed with probability (1 − w²)^k. Stop
    // once that falls below 1 − CONFIDENCE for the best hypothesis' w (pairs are tried
    // highest-scoring first, which only makes an early good pair likelier).
    let mut needed = pairs.len();
    for (k, (a, b)) in pairs.into_iter().enumerate() {
        if k >= needed {
            break;
        }
        let two = [obs[a], obs[b]];
        let Some(x) = crate::dlt::dlt(cams, &two) else {
            continue;
        };
        let bound = best.map_or(f64::INFINITY, |(c, _)| c);
        let (mut cost, mut n_in) = (0.0, 0usize);
        for o in obs {
            let e2 = cams[o.cam]
                .project(&x)
                .map(|p| (p - o.px).norm_squared())
                .unwrap_or(f64::INFINITY);
            if e2 < tau2 {
                n_in += 1;
            }
            cost += o.w.max(1e-6) * e2.min(tau2);
            if cost >= bound {
                break; // cannot beat the best hypothesis
            }
        }
        if cost < bound {
            best = Some((cost, x));
            let w = n_in as f64 / obs.len() as f64;
            let miss = 1.0 - w * w;
            if miss <= 0.0 {
                needed = k + 1;
            } else if miss < 1.0 {
                let n = ((1.0 - CONFIDENCE).ln() / miss.ln()).ceil();
                needed = needed.min((n as usize).max(MIN_PAIRS));
            }
        }
    }
    let (_, x) = best?;
    let inliers: Vec<bool> = reprojection_errors(cams, obs, &x)
        .iter()
        .map(|e| *e < p.threshold_px * 1.5)
        .collect();
    // One refit on the hypothesis' inliers, inliers recomputed, then the final refit below.
    let select = |inl: &[bool]| selected(obs, inl);
    let sel = select(&inliers);
    if sel.len() < 2 {
        return None;
    }
    let point = triangulate(cams, &sel)?;
    let refit: Vec<bool> = reprojection_errors(cams, obs, &point.x)
        .iter()
        .map(|e| *e < p.threshold_px)
        .collect();
    let n_in = refit.iter().filter(|&&k| k).count();
    if n_in < 2 {
        return None;
    }
    // Report the quality over the final inlier set (the refit already is when the set is
    // unchanged).
    let point = if refit == inliers {
        point
    } else {
        triangulate(cams, &select(&refit)).unwrap_or(point)
    };
    Some(RobustPoint {
        point,
        inliers: refit,
    })
}

/// Triangulate a clip: `obs[c]` is camera c's (F, J, 3) x, y, score (NaN = missing). Frames are
/// processed in parallel. Every (frame, joint) seen by fewer than two usable views is NaN with
/// `n_views` equal to the number of views it had (0 or 1); a point whose views could not be
/// reconciled is NaN with `n_views` 0.
pub fn triangulate_clip(cams: &[Camera], obs: &[ArrayView3<f32>], p: &RobustParams) -> Track3d {
    triangulate_clip_traced(cams, obs, p, true).0
}

/// [`triangulate_clip`] with the trimmed refit on (as there) or off (the pair search for every
/// point whose views disagree with their all-view DLT point), and how many points each branch
/// decided. For `scripts/bench_triangulate.sh` (example `robust_paths`).
#[doc(hidden)]
pub fn triangulate_clip_traced(
    cams: &[Camera],
    obs: &[ArrayView3<f32>],
    p: &RobustParams,
    trimmed_refit: bool,
) -> (Track3d, BranchCounts) {
    let frames = obs.first().map(|o| o.shape()[0]).unwrap_or(0);
    let joints = obs.first().map(|o| o.shape()[1]).unwrap_or(0);
    let nc = cams.len();
    let mut track = Track3d::empty(frames, joints, nc);
    /// One point's outcome.
    struct Out {
        point: Option<crate::dlt::Point>,
        /// Usable views (before outlier rejection).
        views: u8,
        /// Inlier views.
        n: u8,
        /// Mean score over the inliers, or over the usable views when rejected.
        score: f32,
        branch: Option<Branch>,
    }
    // Per frame: the points and the (J, C) inlier marks. The observation buffers are reused
    // across the joints of a frame.
    let rows: Vec<(Vec<Out>, Vec<u8>)> = (0..frames)
        .into_par_iter()
        .map(|f| {
            let mut list = Vec::with_capacity(nc);
            let mut cams_of = Vec::with_capacity(nc);
            let mut used = vec![0u8; joints * nc];
            let outs = (0..joints)
                .map(|j| {
                    list.clear();
                    cams_of.clear();
                    for (c, o) in obs.iter().enumerate() {
                        let (x, y, s) = (o[[f, j, 0]], o[[f, j, 1]], o[[f, j, 2]]);
                        if !(x.is_finite() && y.is_finite()) || (s as f64) < p.min_score {
                            continue;
                        }
                        if let Some(ob) =
                            observe(&cams[c], c, Vector2::new(x as f64, y as f64), s as f64)
                        {
                            list.push(ob);
                            cams_of.push(c);
                        }
                    }
                    let views = cams_of.len().min(u8::MAX as usize) as u8;
                    let (point, branch) = robust_traced(cams, &list, p, trimmed_refit);
                    match point {
                        Some(rp) => {
                            let (mut n, mut ssum) = (0u8, 0.0f32);
                            for (k, &c) in cams_of.iter().enumerate() {
                                if rp.inliers[k] {
                                    used[j * nc + c] = 1;
                                    n = n.saturating_add(1);
                                    ssum += obs[c][[f, j, 2]];
                                }
                            }
                            Out {
                                point: Some(rp.point),
                                views,
                                n,
                                score: ssum / n.max(1) as f32,
                                branch,
                            }
                        }
                        None => Out {
                            point: None,
                            views,
                            n: 0,
                            score: if list.is_empty() {
                                0.0
                            } else {
                                (list.iter().map(|o| o.w).sum::<f64>() / list.len() as f64) as f32
                            },
                            branch,
                        },
                    }
                })
                .collect();
            (outs, used)
        })
        .collect();
    let mut counts = BranchCounts::default();
    for (f, (outs, used)) in rows.into_iter().enumerate() {
        for (j, o) in outs.into_iter().enumerate() {
            match o.branch {
                Some(Branch::AllViews) => counts.all_views += 1,
                Some(Branch::TrimmedRefit) => counts.trimmed_refit += 1,
                Some(Branch::PairSearch) => counts.pair_search += 1,
                None => {}
            }
            track.score[[f, j]] = o.score;
            match o.point {
                Some(pt) => {
                    for c in 0..nc {
                        track.used[[f, j, c]] = used[j * nc + c];
                    }
                    for a in 0..3 {
                        track.points[[f, j, a]] = pt.x[a] as f32;
                    }
                    track.error[[f, j]] = pt.error as f32;
                    track.variance[[f, j]] = pt.variance as f32;
                    track.n_views[[f, j]] = o.n;
                    track.source[[f, j]] = crate::track::source::MEASURED;
                }
                None => {
                    // Fewer than two views: report how many there were; rejected: no inliers.
                    track.n_views[[f, j]] = if o.views < 2 { o.views } else { 0 };
                }
            }
        }
    }
    (track, counts)
}

/// Drop (set NaN, score 0) the detections of one frame `det` `(J, 3)` that lie inside the
/// human mask of their view: `mask` the frame's `H/s x W/s` cells (either layout of
/// [`ipet_core::mask_npz`]), `scale` = s. Returns how many were dropped.
pub fn drop_masked_frame(
    mut det: ndarray::ArrayViewMut2<f32>,
    mask: ipet_core::mask_npz::MaskFrame<'_>,
    scale: u32,
) -> usize {
    let s = scale.max(1) as f32;
    let mut n = 0;
    for j in 0..det.shape()[0] {
        let (x, y) = (det[[j, 0]], det[[j, 1]]);
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        let c = ((x + 0.5) / s).floor();
        let r = ((y + 0.5) / s).floor();
        if r >= 0.0 && c >= 0.0 && mask.get(r as usize, c as usize) {
            det[[j, 0]] = f32::NAN;
            det[[j, 1]] = f32::NAN;
            det[[j, 2]] = 0.0;
            n += 1;
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dlt::tests::ring;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};

    #[test]
    fn rejects_gross_outliers_and_swaps() {
        let cams = ring(12);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut worst: f64 = 0.0;
        for _ in 0..300 {
            let x = Vector3::new(
                rng.random_range(-1.5..1.5),
                rng.random_range(-1.5..1.5),
                rng.random_range(0.0..1.0),
            );
            let mut obs = Vec::new();
            for (i, c) in cams.iter().enumerate() {
                let mut p = c.project(&x).unwrap();
                if !c.in_image(&p) {
                    continue;
                }
                p += Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
                if i % 4 == 1 {
                    // 3 of 12 views are wrong by 40-150 px with high confidence.
                    let a = rng.random_range(0.0..std::f64::consts::TAU);
                    p += Vector2::new(a.cos(), a.sin()) * rng.random_range(40.0..150.0);
                    p = Vector2::new(p.x.clamp(0.0, 1919.0), p.y.clamp(0.0, 1079.0));
                }
                obs.push(observe(c, i, p, 0.9).unwrap());
            }
            let r = triangulate_robust(&cams, &obs, &RobustParams::default()).unwrap();
            for (o, &k) in obs.iter().zip(&r.inliers) {
                assert_eq!(k, o.cam % 4 != 1, "view {}", o.cam);
            }
            worst = worst.max((r.point.x - x).norm());
            let plain = triangulate(&cams, &obs).unwrap();
            assert!((plain.x - x).norm() > (r.point.x - x).norm());
        }
        assert!(worst < 0.01, "worst error {worst} m");
    }

    #[test]
    fn single_view_gives_nan_with_one_view_counted() {
        let cams = ring(4);
        let mut det = ndarray::Array3::<f32>::from_elem((1, 2, 3), f32::NAN);
        let x = Vector3::new(0.1, 0.2, 0.3);
        let p = cams[0].project(&x).unwrap();
        let mut per_cam = vec![det.clone(); 4];
        det[[0, 0, 0]] = p.x as f32;
        det[[0, 0, 1]] = p.y as f32;
        det[[0, 0, 2]] = 0.9;
        per_cam[0] = det;
        let views: Vec<_> = per_cam.iter().map(|a| a.view()).collect();
        let t = triangulate_clip(&cams, &views, &RobustParams::default());
        assert!(t.points[[0, 0, 0]].is_nan());
        assert_eq!(t.n_views[[0, 0]], 1);
        assert_eq!(t.n_views[[0, 1]], 0);
    }
}
