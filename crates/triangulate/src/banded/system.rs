//! The banded system: [`BlockPattern`] (which 3 x 3 blocks a frame's `H[t, t]` stores) and
//! [`BandSystem`] (`A = H + λ · diag(H_ii + 1)` borrowed, with its product `A v`).

use nalgebra::{Matrix3, Vector3};
use ndarray::{Array1, Array2};

/// Which 3 x 3 blocks `(a, b)` of joints a frame's `H[t, t]` may fill: every `(j, j)`, and the
/// pairs the bone and symmetry terms couple. Shared by all frames of a chunk. `H[t, t]` is
/// symmetric, so only the blocks with `a <= b` are stored (block `(b, a)` is the transpose).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BlockPattern {
    pub(super) joints: usize,
    /// The stored blocks, `(row joint, column joint)` with row <= column; the diagonal blocks
    /// first, in joint order.
    pub(super) pairs: Vec<(usize, usize)>,
    /// `index[a · J + b]` (a <= b): position of block (a, b) in `pairs`, `usize::MAX` if absent.
    index: Vec<usize>,
}

impl BlockPattern {
    /// The diagonal blocks plus every coupled pair (in either order; out-of-range joints are
    /// ignored).
    pub(crate) fn new(joints: usize, coupled: impl IntoIterator<Item = (usize, usize)>) -> Self {
        let mut index = vec![usize::MAX; joints * joints];
        let mut pairs = Vec::new();
        let mut add = |a: usize, b: usize, pairs: &mut Vec<(usize, usize)>| {
            let (a, b) = (a.min(b), a.max(b));
            if b < joints && index[a * joints + b] == usize::MAX {
                index[a * joints + b] = pairs.len();
                pairs.push((a, b));
            }
        };
        for j in 0..joints {
            add(j, j, &mut pairs);
        }
        for (a, b) in coupled {
            add(a, b, &mut pairs);
        }
        Self {
            joints,
            pairs,
            index,
        }
    }

    /// Number of blocks per frame.
    pub(crate) fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Position of the stored block (a, b), a <= b. Panics if the pattern lacks it (a
    /// programming error: the pattern is built from the same bones and symmetric pairs as the
    /// energy).
    pub(crate) fn at(&self, a: usize, b: usize) -> usize {
        let k = self.index[a * self.joints + b];
        assert!(
            k != usize::MAX && a <= b,
            "block ({a}, {b}) is not in the pattern"
        );
        k
    }

    /// Add `m` to block (a, b) of a frame's blocks, for an assembly that adds every
    /// off-diagonal contribution in both orders (`m` to (a, b), `mᵀ` to (b, a)): only the
    /// upper one is stored, so the lower one is skipped.
    pub(crate) fn add(&self, blocks: &mut [Matrix3<f64>], a: usize, b: usize, m: &Matrix3<f64>) {
        if a <= b {
            blocks[self.at(a, b)] += m;
        }
    }

    /// A frame's blocks as a dense `3J x 3J` matrix.
    pub(crate) fn to_dense(&self, blocks: &[Matrix3<f64>]) -> Array2<f64> {
        let n = 3 * self.joints;
        let mut m = Array2::zeros((n, n));
        for (&(a, b), blk) in self.pairs.iter().zip(blocks) {
            for r in 0..3 {
                for c in 0..3 {
                    m[[3 * a + r, 3 * b + c]] = blk[(r, c)];
                    m[[3 * b + c, 3 * a + r]] = blk[(r, c)];
                }
            }
        }
        m
    }
}

/// The system `A = H + λ · diag(H_ii + 1)` of the [module documentation](super), borrowed.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BandSystem<'a> {
    pub pattern: &'a BlockPattern,
    /// `H[t, t]` per frame: one 3 x 3 block per entry of `pattern`.
    pub diag: &'a [Vec<Matrix3<f64>>],
    /// Diagonal of `H[t, t−1]` (ignored for t = 0), `3J` values per frame.
    pub d1: &'a [Array1<f64>],
    /// Diagonal of `H[t, t−2]` (ignored for t < 2).
    pub d2: &'a [Array1<f64>],
    /// Levenberg–Marquardt damping.
    pub lambda: f64,
}

impl BandSystem<'_> {
    pub(super) fn frames(&self) -> usize {
        self.diag.len()
    }

    pub(super) fn n(&self) -> usize {
        3 * self.pattern.joints
    }

    /// `y = A v` (frame-major vectors of `T · n` values).
    pub(super) fn apply(&self, v: &[f64], y: &mut [f64]) {
        let (tn, n) = (self.frames(), self.n());
        let jn = self.pattern.joints;
        let lam = self.lambda;
        for t in 0..tn {
            let base = t * n;
            let vt = &v[base..base + n];
            let yt = &mut y[base..base + n];
            let blocks = &self.diag[t];
            // The pattern lists the diagonal blocks first, in joint order; the damping adds
            // λ (H_ii + 1) to their diagonals.
            for (j, m) in blocks.iter().enumerate().take(jn) {
                let x = &vt[3 * j..3 * j + 3];
                let r = mat_vec(m, x);
                let a = m.as_slice();
                let out = &mut yt[3 * j..3 * j + 3];
                out[0] = r[0] + lam * (a[0] + 1.0) * x[0];
                out[1] = r[1] + lam * (a[4] + 1.0) * x[1];
                out[2] = r[2] + lam * (a[8] + 1.0) * x[2];
            }
            for (&(a, b), m) in self.pattern.pairs.iter().zip(blocks).skip(jn) {
                let r = mat_vec(m, &vt[3 * b..3 * b + 3]);
                let q = mat_tr_vec(m, &vt[3 * a..3 * a + 3]);
                add3(&mut yt[3 * a..3 * a + 3], &r);
                add3(&mut yt[3 * b..3 * b + 3], &q);
            }
            let mut band = |d: &Array1<f64>, other: usize| {
                let vo = &v[other * n..(other + 1) * n];
                if let Some(d) = d.as_slice() {
                    for ((yi, di), vi) in yt.iter_mut().zip(d).zip(vo) {
                        *yi += di * vi;
                    }
                } else {
                    for ((yi, di), vi) in yt.iter_mut().zip(d.iter()).zip(vo) {
                        *yi += di * vi;
                    }
                }
            };
            if t >= 1 {
                band(&self.d1[t], t - 1);
            }
            if t >= 2 {
                band(&self.d2[t], t - 2);
            }
            if t + 1 < tn {
                band(&self.d1[t + 1], t + 1);
            }
            if t + 2 < tn {
                band(&self.d2[t + 2], t + 2);
            }
        }
    }

    /// The 3 x 3 diagonal block of joint `j` at frame `t`, damped.
    pub(super) fn joint_block(&self, t: usize, j: usize) -> Matrix3<f64> {
        // The pattern lists the diagonal blocks first, in joint order.
        let mut m = self.diag[t][j];
        for a in 0..3 {
            m[(a, a)] += self.lambda * (m[(a, a)] + 1.0);
        }
        m
    }

    pub(super) fn band(d: &Array1<f64>, j: usize) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(d[3 * j], d[3 * j + 1], d[3 * j + 2]))
    }
}

/// `m x` for a 3-vector `x` given as a slice of 3 (nalgebra stores `m` column-major).
#[inline(always)]
pub(super) fn mat_vec(m: &Matrix3<f64>, x: &[f64]) -> [f64; 3] {
    let a = m.as_slice();
    [
        a[0] * x[0] + a[3] * x[1] + a[6] * x[2],
        a[1] * x[0] + a[4] * x[1] + a[7] * x[2],
        a[2] * x[0] + a[5] * x[1] + a[8] * x[2],
    ]
}

/// `mᵀ x`.
#[inline(always)]
pub(super) fn mat_tr_vec(m: &Matrix3<f64>, x: &[f64]) -> [f64; 3] {
    let a = m.as_slice();
    [
        a[0] * x[0] + a[1] * x[1] + a[2] * x[2],
        a[3] * x[0] + a[4] * x[1] + a[5] * x[2],
        a[6] * x[0] + a[7] * x[1] + a[8] * x[2],
    ]
}

#[inline(always)]
fn add3(y: &mut [f64], r: &[f64; 3]) {
    y[0] += r[0];
    y[1] += r[1];
    y[2] += r[2];
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn sparse_pattern_round_trips_and_matches_dense_product() {
        let pat = BlockPattern::new(4, [(0, 1), (2, 1), (1, 0), (3, 3), (9, 0)]);
        assert_eq!(pat.len(), 4 + 2); // 4 diagonal, (0,1), (1,2); repeats and (9,0) ignored
        assert_eq!(pat.at(1, 2), 5);
        let mut blocks: Vec<Matrix3<f64>> = (0..pat.len())
            .map(|k| Matrix3::from_fn(|r, c| (k * 9 + r * 3 + c) as f64))
            .collect();
        for b in blocks.iter_mut().take(4) {
            *b += b.transpose(); // diagonal blocks are symmetric
        }
        let d = pat.to_dense(&blocks);
        assert_eq!(d[[3 + 1, 3 * 2 + 2]], blocks[5][(1, 2)]);
        assert_eq!(d[[3 * 2 + 2, 3 + 1]], blocks[5][(1, 2)]);
        assert_eq!(d[[0, 3 * 3]], 0.0);
        // `add` keeps the upper block only.
        let mut b2 = blocks.clone();
        pat.add(&mut b2, 2, 1, &Matrix3::identity());
        assert_eq!(b2, blocks);
        pat.add(&mut b2, 1, 2, &Matrix3::identity());
        assert_eq!(b2[5], blocks[5] + Matrix3::identity());
        let z = vec![Array1::zeros(12)];
        let diag = vec![blocks];
        let sys = BandSystem {
            pattern: &pat,
            diag: &diag,
            d1: &z,
            d2: &z,
            lambda: 0.0,
        };
        let v: Vec<f64> = (0..12).map(|i| (i as f64).cos()).collect();
        let mut y = vec![0.0; 12];
        sys.apply(&v, &mut y);
        let want = d.dot(&Array1::from_vec(v));
        for (a, b) in y.iter().zip(want.iter()) {
            assert!((a - b).abs() < 1e-9);
        }
    }
}
