//! Problem set-up (module documentation, "The energy"): the clip's bone lengths `L_b` (m),
//! the bone terms `(c_b, p_b, L_b)` and symmetric pairs `(l, p_l, r, p_r)` that refer to joints
//! of the track, and the block pattern of a frame's normal matrix they fill.

use super::point_of;
use super::views::Views;
use super::{ClipPriors, LengthPrior, RefineInput, RefineParams};
use crate::banded::BlockPattern;
use crate::track::Track3d;
use ipet_core::{Camera, Skeleton};
use ndarray::Array2;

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

/// The skeleton's bones `(child, parent)` and symmetric pairs `[left child, left parent, right
/// child, right parent]` whose joints are all within `joints`.
pub(super) fn terms(skeleton: &Skeleton, joints: usize) -> (Vec<(usize, usize)>, Vec<[usize; 4]>) {
    let in_range = |j: usize| j < joints;
    let bones = skeleton
        .bones()
        .into_iter()
        .filter(|&(c, p)| in_range(c) && in_range(p))
        .collect();
    let pairs = skeleton
        .symmetric_bones()
        .into_iter()
        .filter_map(|(l, r)| {
            let pl = skeleton.parents.get(l).copied().flatten()?;
            let pr = skeleton.parents.get(r).copied().flatten()?;
            let q = [l, pl, r, pr];
            q.iter().all(|&j| in_range(j)).then_some(q)
        })
        .collect();
    (bones, pairs)
}

/// Shared, read-only context of the chunk solves.
pub(super) struct Ctx<'a> {
    pub(super) cams: &'a [Camera],
    pub(super) views: Views<'a>,
    pub(super) joints: usize,
    /// The bone terms (`child`, `parent`, `target`, `weight`, `huber`).
    pub(super) bones: Vec<LengthPrior>,
    /// The symmetry terms (left `child`/`parent`, right `mirror_child`/`mirror_parent`).
    pub(super) sym: Vec<LengthPrior>,
    pub(super) params: RefineParams,
    /// Huber threshold (px), infinite for least squares.
    pub(super) delta: f64,
    /// Per frame and joint the smoothness weight per squared second difference centred there:
    /// `w_smooth[f, j] · fps³` (px²/m²), (F, J).
    pub(super) s2: Array2<f64>,
    /// The 3 x 3 blocks of a frame's normal matrix the bone and symmetry terms fill.
    pub(super) pattern: BlockPattern,
}

impl<'a> Ctx<'a> {
    /// The context of `input`'s solve: `views` selects the observations, `delta` is the Huber
    /// threshold (px, infinite for least squares), `priors` the bone and symmetry terms,
    /// `w_smooth` the (F, J) smoothness weights (px² s³ / m²).
    pub(super) fn new(
        input: &RefineInput<'a>,
        params: &RefineParams,
        views: Views<'a>,
        delta: f64,
        priors: &ClipPriors,
        w_smooth: &Array2<f64>,
    ) -> Self {
        let joints = input.init.joints();
        let bones: Vec<LengthPrior> = priors
            .bones
            .iter()
            .filter(|b| b.weight > 0.0)
            .copied()
            .collect();
        let sym: Vec<LengthPrior> = priors
            .pairs
            .iter()
            .filter(|b| b.weight > 0.0)
            .copied()
            .collect();
        let pattern = BlockPattern::new(
            joints,
            bones
                .iter()
                .map(|b| (b.child, b.parent))
                .chain(sym.iter().flat_map(|b| {
                    let q = [b.child, b.parent, b.mirror_child, b.mirror_parent];
                    q.into_iter().flat_map(move |a| {
                        q.into_iter().filter(move |&c| a <= c).map(move |c| (a, c))
                    })
                })),
        );
        let fps3 = input.fps.powi(3);
        Ctx {
            pattern,
            cams: input.cameras,
            views,
            joints,
            bones,
            sym,
            params: params.clone(),
            delta,
            s2: w_smooth.mapv(|w| w * fps3),
        }
    }
}
