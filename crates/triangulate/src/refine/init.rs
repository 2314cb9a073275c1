//! Initialisation (module documentation, "Initialisation and missing points"): every point of
//! `init` with at least two selected views polished by a few Gauss–Newton steps on its
//! reprojection term alone (metres, px), the bone lengths estimated from the polished track,
//! then the missing points filled by interpolation across short gaps or from skeleton
//! neighbours, up to [`MAX_FILL_GAP_S`] away.

use super::data_model::huber;
use super::setup::estimate_bone_lengths;
use super::views::{Sel, Views};
use super::{point_of, RefineInput, RefineParams};
use crate::track::Track3d;
use ipet_core::{Camera, Skeleton};
use nalgebra::{Matrix3, Vector3};
use ndarray::Array3;
use rayon::prelude::*;

/// How far (seconds) from a frame where a joint exists (or, for a skeleton neighbour, where both
/// exist) a missing point is initialised and refined; further points stay NaN.
pub const MAX_FILL_GAP_S: f64 = 0.5;

/// Gauss–Newton iterations of the per-point reprojection polish before the joint solve.
const POLISH_ITERATIONS: usize = 3;

/// A polished point that moved further than this (m) from `init` is discarded (divergence).
const POLISH_MAX_MOVE: f64 = 0.5;

/// The start values of the solve, `(F, J, 3)` metres (NaN where a point is not a variable),
/// and the bone lengths (m, per joint, [`estimate_bone_lengths`]) of the polished track.
pub(super) fn start_points(
    input: &RefineInput,
    params: &RefineParams,
    views: &Views,
    delta: f64,
) -> (Array3<f64>, Vec<f32>) {
    let init = input.init;
    let (frames, joints) = (init.frames(), init.joints());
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
    (start, lengths)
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
