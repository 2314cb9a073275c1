//! The numbers behind `ipet stats` (paper Appendix D).
//!
//! - **Per-clip bone lengths** `l_b = median_t |x_t[c] - x_t[p]|` (m) over the frames where
//!   both ends of bone `b = (c, p)` are finite; NaN with fewer than [`MIN_FRAMES`] such frames.
//! - **Embedding**: the clips' bone-length vectors, each bone standardised over the clips
//!   (`z = (l - mean) / std`; bones with zero spread dropped), projected onto their first two
//!   principal axes (SVD of the centred matrix, nalgebra). `explained[k] = s_k^2 / sum s^2`.
//! - **Separation** of the dogs in the standardised space (all bones, not the 2-D picture):
//!   the silhouette `s_i = (b_i - a_i) / max(a_i, b_i)` of every clip, `a_i` the mean Euclidean
//!   distance to the other clips of its dog, `b_i` the smallest mean distance to the clips of
//!   another dog (`s_i = 0` for a dog's only clip); 1 = every dog a tight, distinct cluster,
//!   0 = overlapping, < 0 = closer to another dog than to itself.

use nalgebra::DMatrix;

/// Fewest frames with both ends of a bone finite for its per-clip length.
pub const MIN_FRAMES: usize = 10;

/// Per-bone median length (m) of one clip of `points` (frames x joints x 3, row-major) for
/// the bones `(child, parent)`.
pub fn bone_lengths(points: &[f32], joints: usize, bones: &[(usize, usize)]) -> Vec<f64> {
    let frames = points.len() / (joints * 3).max(1);
    bones
        .iter()
        .map(|&(c, p)| {
            let mut v: Vec<f64> = (0..frames)
                .filter_map(|f| {
                    let a = &points[(f * joints + c) * 3..(f * joints + c) * 3 + 3];
                    let b = &points[(f * joints + p) * 3..(f * joints + p) * 3 + 3];
                    let d: f64 = (0..3)
                        .map(|k| (f64::from(a[k]) - f64::from(b[k])).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    d.is_finite().then_some(d)
                })
                .collect();
            if v.len() < MIN_FRAMES {
                return f64::NAN;
            }
            ipet_core::stats::median(&mut v).unwrap_or(f64::NAN)
        })
        .collect()
}

/// The clips' vectors standardised per column (rows with a NaN are left out by the caller);
/// columns with zero spread are dropped. Returns the n x k matrix.
pub fn standardise(rows: &[Vec<f64>]) -> DMatrix<f64> {
    let n = rows.len();
    let d = rows.first().map_or(0, Vec::len);
    let mut cols = Vec::new();
    for j in 0..d {
        let mean = rows.iter().map(|r| r[j]).sum::<f64>() / n.max(1) as f64;
        let var = rows.iter().map(|r| (r[j] - mean).powi(2)).sum::<f64>() / n.max(1) as f64;
        if var > 1e-18 {
            cols.push((j, mean, var.sqrt()));
        }
    }
    DMatrix::from_fn(n, cols.len(), |i, c| {
        let (j, mean, sd) = cols[c];
        (rows[i][j] - mean) / sd
    })
}

/// First two principal components of the rows of `x` (already centred, e.g. by
/// [`standardise`]): the n coordinates and the explained variance fractions. Fewer than two
/// rows or columns give zeros for the missing axes.
pub fn pca2(x: &DMatrix<f64>) -> (Vec<[f64; 2]>, [f64; 2]) {
    let n = x.nrows();
    if n == 0 || x.ncols() == 0 {
        return (vec![[0.0; 2]; n], [0.0; 2]);
    }
    let svd = x.clone().svd(true, true);
    let Some(u) = svd.u else {
        return (vec![[0.0; 2]; n], [0.0; 2]);
    };
    let s = &svd.singular_values;
    // order the axes by singular value (nalgebra does not promise an order)
    let mut order: Vec<usize> = (0..s.len()).collect();
    order.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
    let total: f64 = s.iter().map(|v| v * v).sum();
    let axis = |k: usize| order.get(k).copied();
    let coords = (0..n)
        .map(|i| {
            [0, 1].map(|k| match axis(k) {
                Some(a) => u[(i, a)] * s[a],
                None => 0.0,
            })
        })
        .collect();
    let explained = [0, 1].map(|k| match axis(k) {
        Some(a) if total > 0.0 => s[a] * s[a] / total,
        _ => 0.0,
    });
    // a fixed sign per axis: the largest-magnitude coordinate positive (stable pictures)
    let mut coords: Vec<[f64; 2]> = coords;
    for k in 0..2 {
        let big = coords
            .iter()
            .map(|c| c[k])
            .max_by(|a, b| a.abs().total_cmp(&b.abs()))
            .unwrap_or(0.0);
        if big < 0.0 {
            for c in &mut coords {
                c[k] = -c[k];
            }
        }
    }
    (coords, explained)
}

/// Silhouette of every row of `x` under the labels `label` (module docs); `None` with fewer
/// than two distinct labels.
pub fn silhouette(x: &DMatrix<f64>, label: &[usize]) -> Option<Vec<f64>> {
    let n = x.nrows();
    let k = label.iter().copied().max().map_or(0, |m| m + 1);
    let distinct = {
        let mut l: Vec<usize> = label.to_vec();
        l.sort_unstable();
        l.dedup();
        l.len()
    };
    if distinct < 2 || label.len() != n {
        return None;
    }
    let dist = |i: usize, j: usize| (x.row(i) - x.row(j)).norm();
    Some(
        (0..n)
            .map(|i| {
                let mut sum = vec![0.0f64; k];
                let mut cnt = vec![0usize; k];
                for j in (0..n).filter(|&j| j != i) {
                    sum[label[j]] += dist(i, j);
                    cnt[label[j]] += 1;
                }
                let own = label[i];
                if cnt[own] == 0 {
                    return 0.0;
                }
                let a = sum[own] / cnt[own] as f64;
                let b = (0..k)
                    .filter(|&c| c != own && cnt[c] > 0)
                    .map(|c| sum[c] / cnt[c] as f64)
                    .fold(f64::INFINITY, f64::min);
                if !b.is_finite() || a.max(b) <= 0.0 {
                    0.0
                } else {
                    (b - a) / a.max(b)
                }
            })
            .collect(),
    )
}

/// Quantile `q` in [0, 1] of `v` (linear between order statistics); NaN when empty.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (a, b) = (x.floor() as usize, x.ceil() as usize);
    v[a] + (x - a as f64) * (v[b] - v[a])
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn bone_length_is_the_median_over_finite_frames() {
        // two joints, 12 frames: distance 0.3 m, one frame 0.9 m, one frame NaN
        let mut p = vec![0.0f32; 12 * 2 * 3];
        for f in 0..12 {
            p[(f * 2 + 1) * 3] = 0.3;
        }
        p[(3 * 2 + 1) * 3] = 0.9;
        p[(5 * 2 + 1) * 3 + 2] = f32::NAN;
        let l = bone_lengths(&p, 2, &[(1, 0)]);
        assert!((l[0] - 0.3).abs() < 1e-6, "{l:?}");
        assert!(
            bone_lengths(&p[..9 * 6], 2, &[(1, 0)])[0].is_nan(),
            "9 frames < MIN_FRAMES"
        );
    }

    #[test]
    fn pca_finds_the_spread_axis_and_silhouette_separates_two_dogs() {
        // dog 0 around (0.30, 0.20), dog 1 around (0.40, 0.30): the difference is along (1, 1)
        let mut rows = Vec::new();
        let mut label = Vec::new();
        for i in 0..8 {
            let e = (i as f64 - 3.5) * 0.002;
            rows.push(vec![0.30 + e, 0.20 - e, 0.5]);
            label.push(0);
            rows.push(vec![0.40 + e, 0.30 - e, 0.5]);
            label.push(1);
        }
        let x = standardise(&rows);
        assert_eq!(x.ncols(), 2, "the constant bone is dropped");
        let (c, ex) = pca2(&x);
        assert!(ex[0] > 0.95 && (ex[0] + ex[1] - 1.0).abs() < 1e-9, "{ex:?}");
        // PC1 splits the dogs: every dog-0 clip on one side of every dog-1 clip
        let s0: Vec<f64> = (0..16)
            .filter(|i| label[*i] == 0)
            .map(|i| c[i][0])
            .collect();
        let s1: Vec<f64> = (0..16)
            .filter(|i| label[*i] == 1)
            .map(|i| c[i][0])
            .collect();
        let (lo0, hi0) = (
            s0.iter().cloned().fold(f64::MAX, f64::min),
            s0.iter().cloned().fold(f64::MIN, f64::max),
        );
        let (lo1, hi1) = (
            s1.iter().cloned().fold(f64::MAX, f64::min),
            s1.iter().cloned().fold(f64::MIN, f64::max),
        );
        assert!(hi0 < lo1 || hi1 < lo0);
        let s = silhouette(&x, &label).unwrap();
        let mean = s.iter().sum::<f64>() / s.len() as f64;
        assert!(mean > 0.8, "{mean}");
        // the same clips with random labels do not separate
        let mixed: Vec<usize> = (0..16).map(|i| (i / 2) % 2).collect();
        let m = silhouette(&x, &mixed).unwrap();
        assert!(m.iter().sum::<f64>() / 16.0 < 0.1);
        assert!(silhouette(&x, &[0; 16]).is_none());
    }

    #[test]
    fn quantiles() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0, 5.0];
        assert_eq!(quantile(&mut v, 0.5), 3.0);
        assert_eq!(quantile(&mut v, 0.9), 4.6);
        assert!(quantile(&mut [], 0.5).is_nan());
    }
}
