//! Problem set-up (module documentation, "The energy"): the clip's bone lengths `L_b` (m),
//! the bone terms `(c_b, p_b, L_b)` and symmetric pairs `(l, p_l, r, p_r)` that refer to joints
//! of the track, and the block pattern of a frame's normal matrix they fill.

use super::point_of;
use super::views::Views;
use super::{RefineInput, RefineParams};
use crate::banded::BlockPattern;
use crate::track::Track3d;
use ipet_core::{Camera, Skeleton};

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

/// Shared, read-only context of the chunk solves.
pub(super) struct Ctx<'a> {
    pub(super) cams: &'a [Camera],
    pub(super) views: Views<'a>,
    pub(super) joints: usize,
    /// (child, parent, length m) for bones with a finite positive length.
    pub(super) bones: Vec<(usize, usize, f64)>,
    /// (left child, left parent, right child, right parent) of symmetric bones.
    pub(super) sym: Vec<(usize, usize, usize, usize)>,
    pub(super) params: RefineParams,
    /// Huber threshold (px), infinite for least squares.
    pub(super) delta: f64,
    /// Smoothness weight per squared second difference: `w_smooth · fps³` (px²/m²).
    pub(super) s2: f64,
    /// The 3 x 3 blocks of a frame's normal matrix the bone and symmetry terms fill.
    pub(super) pattern: BlockPattern,
}

impl<'a> Ctx<'a> {
    /// The context of `input`'s solve: `views` selects the observations, `delta` is the Huber
    /// threshold (px, infinite for least squares), `lengths` the bone lengths (m, per joint).
    pub(super) fn new(
        input: &RefineInput<'a>,
        params: &RefineParams,
        views: Views<'a>,
        delta: f64,
        lengths: &[f32],
    ) -> Self {
        let joints = input.init.joints();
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
                    q.into_iter().flat_map(move |a| {
                        q.into_iter().filter(move |&b| a <= b).map(move |b| (a, b))
                    })
                })),
        );
        Ctx {
            pattern,
            cams: input.cameras,
            views,
            joints,
            bones,
            sym,
            params: params.clone(),
            delta,
            s2: params.w_smooth * input.fps.powi(3),
        }
    }
}
