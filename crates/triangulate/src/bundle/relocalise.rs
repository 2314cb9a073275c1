//! Re-localisation of grossly wrong cameras (module documentation, "Re-localisation"): a
//! camera that reprojects fewer than half of the points the other cameras triangulate within
//! the round's threshold (px) gets a fresh pose by RANSAC over six-point DLT resections plus
//! Gauss-Newton, kept if it explains at least twice as many. The RANSAC samples come from a
//! `ChaCha8Rng` seeded from the camera's index and [`RELOC_SEED`], so results are reproducible
//! (and independent of the thread count).

use super::{apply_camera_update, jac, robust_params, Tracks};
use crate::dlt::Obs;
use crate::robust::triangulate_robust;
use ipet_core::camera::rodrigues_inv;
use ipet_core::Camera;
use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Fewest 2D-3D correspondences (and inliers) for re-localising a camera.
const RELOC_MIN_POINTS: usize = 30;

/// Most RANSAC hypotheses per camera.
const RELOC_MAX_TRIALS: usize = 2000;

/// Correspondences scored per RANSAC hypothesis (a fixed subset; the best is rescored on all).
const RELOC_SCORE_POINTS: usize = 2000;

/// Per-purpose constant of the RANSAC sampling streams: camera `c` samples from
/// `ChaCha8Rng::seed_from_u64(c ^ RELOC_SEED)`.
const RELOC_SEED: u64 = 0x4E5E_C7A1_B0C4_11E5;

/// A 2D-3D correspondence for re-localisation: world point, pixel, undistorted normalised
/// coordinates of the pixel.
type Corr = (Vector3<f64>, Vector2<f64>, Vector2<f64>);

/// Number of correspondences `cam` reprojects within `threshold` px.
fn count_inliers(cam: &Camera, corr: &[Corr], threshold: f64) -> usize {
    corr.iter()
        .filter(|(x, px, _)| cam.project(x).is_some_and(|p| (p - px).norm() < threshold))
        .count()
}

/// Camera pose from at least six correspondences by the linear DLT in normalised image
/// coordinates (world points centred and scaled first); `None` if degenerate or if most points
/// end up behind the camera.
fn dlt_pose(cam: &Camera, corr: &[&Corr]) -> Option<Camera> {
    if corr.len() < 6 {
        return None;
    }
    let n = corr.len() as f64;
    let mean = corr.iter().map(|c| c.0).sum::<Vector3<f64>>() / n;
    let spread = corr.iter().map(|c| (c.0 - mean).norm()).sum::<f64>() / n;
    if spread < 1e-12 {
        return None;
    }
    let scale = 3f64.sqrt() / spread;
    let mut ata = SMatrix::<f64, 12, 12>::zeros();
    for (x, _, nm) in corr.iter().copied() {
        let q = (x - mean) * scale;
        let h = [q.x, q.y, q.z, 1.0];
        let mut r1 = SVector::<f64, 12>::zeros();
        let mut r2 = SVector::<f64, 12>::zeros();
        for a in 0..4 {
            r1[a] = h[a];
            r1[8 + a] = -nm.x * h[a];
            r2[4 + a] = h[a];
            r2[8 + a] = -nm.y * h[a];
        }
        ata += r1 * r1.transpose() + r2 * r2.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(ata);
    let imin = eig.eigenvalues.imin();
    let p = eig.eigenvectors.column(imin);
    // P_world = P_norm * [[scale I, -scale mean], [0, 1]].
    let mut m = Matrix3::from_fn(|r, c| p[4 * r + c] * scale);
    let mut t = Vector3::from_fn(|r, _| p[4 * r + 3]) - m * mean;
    if m.determinant() < 0.0 {
        m = -m;
        t = -t;
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let alpha = svd.singular_values.sum() / 3.0;
    if !(alpha.is_finite() && alpha > 1e-12) {
        return None;
    }
    let r = u * vt;
    let t = t / alpha;
    let mut out = cam.clone();
    out.set_extrinsics(rodrigues_inv(&r), t);
    let in_front = corr.iter().filter(|c| out.to_camera(&c.0).z > 0.0).count();
    (2 * in_front > corr.len()).then_some(out)
}

/// Gauss-Newton on the pose of `cam` over the correspondences within `threshold` px.
fn refine_pose(cam: &mut Camera, corr: &[Corr], threshold: f64) {
    let cost = |c: &Camera| -> f64 {
        corr.iter()
            .map(|(x, px, _)| {
                c.project(x)
                    .map(|p| (p - px).norm_squared().min(threshold * threshold))
                    .unwrap_or(threshold * threshold)
            })
            .sum()
    };
    let mut current = cost(cam);
    for _ in 0..10 {
        let mut h = SMatrix::<f64, 6, 6>::zeros();
        let mut g = SVector::<f64, 6>::zeros();
        for (x, px, _) in corr {
            let Some((p, jc, _)) = jac::<6>(cam, x, false, false) else {
                continue;
            };
            let r = p - px;
            if r.norm() < threshold {
                h += jc.transpose() * jc;
                g += jc.transpose() * r;
            }
        }
        for a in 0..6 {
            h[(a, a)] *= 1.0 + 1e-6;
        }
        let Some(step) = h.cholesky().map(|c| -c.solve(&g)) else {
            return;
        };
        let mut trial = cam.clone();
        apply_camera_update(&mut trial, step.as_slice(), false, false);
        let c = cost(&trial);
        if !c.is_finite() || c >= current {
            return;
        }
        let done = current - c <= 1e-9 * current;
        *cam = trial;
        current = c;
        if done {
            return;
        }
    }
}

/// RANSAC over six-point DLT poses (samples drawn with `seed`, the camera's index), then
/// Gauss-Newton on the inliers. `None` if no hypothesis reaches [`RELOC_MIN_POINTS`] inliers.
fn resect(cam: &Camera, corr: &[Corr], threshold: f64, seed: u64) -> Option<Camera> {
    let n = corr.len();
    if n < RELOC_MIN_POINTS {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ RELOC_SEED);
    let score_set: Vec<Corr> = if n > RELOC_SCORE_POINTS {
        (0..RELOC_SCORE_POINTS)
            .map(|_| corr[rng.random_range(0..n)])
            .collect()
    } else {
        corr.to_vec()
    };
    let mut best: Option<(usize, Camera)> = None;
    let mut trials = RELOC_MAX_TRIALS;
    let mut t = 0;
    while t < trials {
        t += 1;
        let mut idx = [0usize; 6];
        let mut k = 0;
        while k < 6 {
            let c = rng.random_range(0..n);
            if !idx[..k].contains(&c) {
                idx[k] = c;
                k += 1;
            }
        }
        let sample: Vec<&Corr> = idx.iter().map(|&i| &corr[i]).collect();
        let Some(cand) = dlt_pose(cam, &sample) else {
            continue;
        };
        let score = count_inliers(&cand, &score_set, threshold);
        if best.as_ref().is_none_or(|(b, _)| score > *b) {
            let w = score as f64 / score_set.len() as f64;
            // Trials for a 99.9% chance of an all-inlier sample at this inlier ratio.
            let need = (0.001f64.ln() / (1.0 - w.powi(6)).max(1e-12).ln()).ceil();
            if need.is_finite() && need >= 0.0 {
                trials = trials.min((need as usize).max(50));
            }
            best = Some((score, cand));
        }
    }
    let (_, mut cam) = best?;
    // Refit on all inliers by DLT, then refine.
    let inl: Vec<&Corr> = corr
        .iter()
        .filter(|(x, px, _)| cam.project(x).is_some_and(|p| (p - px).norm() < threshold))
        .collect();
    if let Some(c) = dlt_pose(&cam, &inl) {
        if count_inliers(&c, corr, threshold) >= inl.len() {
            cam = c;
        }
    }
    refine_pose(&mut cam, corr, threshold);
    (count_inliers(&cam, corr, threshold) >= RELOC_MIN_POINTS).then_some(cam)
}

/// Re-localise grossly wrong cameras: for each camera (but camera 0 when it fixes the gauge),
/// the points it sees with at least two other cameras are triangulated from those others
/// (robustly, at `threshold`); if fewer than half of them reproject into the camera within
/// `threshold` px, its pose is estimated afresh by RANSAC + DLT + Gauss-Newton from these
/// 2D-3D correspondences, and kept if it has at least twice as many inliers. Returns the
/// indices of the cameras moved.
pub(super) fn relocalise(
    cams: &mut [Camera],
    all: &Tracks,
    obs_all: &[Option<Obs>],
    threshold: f64,
    fix_first: bool,
) -> Vec<usize> {
    let rp = robust_params(threshold);
    // Per camera, the points it sees with at least two other cameras: (point, its observation).
    let mut seen: Vec<Vec<(usize, usize)>> = vec![Vec::new(); cams.len()];
    for i in 0..all.len() {
        let r = all.range(i);
        if r.len() >= 3 {
            for k in r {
                seen[all.cam[k]].push((i, k));
            }
        }
    }
    let mut moved = Vec::new();
    for c in usize::from(fix_first)..cams.len() {
        let view: &[Camera] = cams;
        let build = |list: &[(usize, usize)]| -> Vec<Corr> {
            list.par_iter()
                .filter_map(|&(i, kc)| {
                    let obs: Vec<Obs> = all
                        .range(i)
                        .filter(|&k| k != kc)
                        .filter_map(|k| obs_all[k])
                        .collect();
                    let point = triangulate_robust(view, &obs, &rp)?;
                    let norm = obs_all[kc]?.norm;
                    Some((point.point.x, all.px[kc], norm))
                })
                .collect()
        };
        // Screen on an evenly spread subset first: most cameras are fine.
        let list = &seen[c];
        let step = list.len().div_ceil(RELOC_SCORE_POINTS).max(1);
        let sample: Vec<(usize, usize)> = list.iter().step_by(step).copied().collect();
        let probe = build(&sample);
        if probe.len() < RELOC_MIN_POINTS
            || 2 * count_inliers(&view[c], &probe, threshold) >= probe.len()
        {
            continue;
        }
        let corr = if step > 1 { build(list) } else { probe };
        let current = count_inliers(&view[c], &corr, threshold);
        if 2 * current >= corr.len() {
            continue;
        }
        if let Some(cand) = resect(&view[c], &corr, threshold, c as u64) {
            let new = count_inliers(&cand, &corr, threshold);
            if new >= 2 * current.max(RELOC_MIN_POINTS / 2) {
                cams[c] = cand;
                moved.push(c);
            }
        }
    }
    moved
}
