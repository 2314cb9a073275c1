//! The exact solver of the banded system (see [`super`]): a block-banded Cholesky
//! factorisation `A = L Lᵀ`, `O(T n³)`, used where conjugate gradients do not converge.

use ndarray::linalg::{general_mat_mul, general_mat_vec_mul};
use ndarray::{s, Array1, Array2, ArrayView1, ArrayView2, ArrayViewMut2, Axis};

/// Cholesky factor `L Lᵀ` of a symmetric positive definite block-banded matrix with `T`
/// diagonal blocks `H[t, t]` (n x n) and two off-diagonal block bands whose blocks
/// `H[t, t−1]`, `H[t, t−2]` are diagonal (the structure of a per-coordinate temporal
/// second-difference prior). `L` is lower block-banded with the same bandwidth; its
/// off-diagonal blocks are dense. Cost `O(T n³)`: per block row four n x n matrix products
/// (matrixmultiply through ndarray) and one blocked n x n Cholesky-and-inverse
/// ([`upper_cholesky_inverse`]). The buffers are kept between factorisations.
#[derive(Debug, Clone, Default)]
pub(crate) struct BandedCholesky {
    n: usize,
    blocks: usize,
    /// `(L[t, t])⁻ᵀ`, upper triangular, row-major.
    mt: Vec<Array2<f64>>,
    /// `L[t, t−1]` (unused for t = 0).
    l1: Vec<Array2<f64>>,
    /// `L[t, t−2]` (unused for t < 2).
    l2: Vec<Array2<f64>>,
    /// Scratch: the Schur complement of the current block row.
    work: Array2<f64>,
}

impl BandedCholesky {
    /// Factor `H + λ · diag(H_ii + 1)`: `diag[t]` = `H[t, t]` (full symmetric), `d1[t]` the
    /// diagonal of `H[t, t−1]` (ignored for t = 0), `d2[t]` of `H[t, t−2]` (ignored for t < 2).
    /// Returns false if the matrix is not (numerically) positive definite.
    pub(crate) fn factor(
        &mut self,
        diag: &[Array2<f64>],
        d1: &[Array1<f64>],
        d2: &[Array1<f64>],
        lambda: f64,
    ) -> bool {
        let tn = diag.len();
        let n = diag.first().map_or(0, |m| m.nrows());
        if self.n != n || self.mt.len() < tn {
            let z = Array2::<f64>::zeros((n, n));
            self.mt.resize(tn, z.clone());
            self.l1.resize(tn, z.clone());
            self.l2.resize(tn, z.clone());
            for m in self
                .mt
                .iter_mut()
                .chain(self.l1.iter_mut())
                .chain(self.l2.iter_mut())
            {
                if m.dim() != (n, n) {
                    *m = z.clone();
                }
            }
            self.work = z;
            self.n = n;
        }
        self.blocks = tn;
        for t in 0..tn {
            self.work.assign(&diag[t]);
            if lambda > 0.0 {
                for i in 0..n {
                    let v = self.work[[i, i]];
                    self.work[[i, i]] = v + lambda * (v + 1.0);
                }
            }
            if t >= 2 {
                // L[t, t−2] = H[t, t−2] L[t−2, t−2]⁻ᵀ: rows of mt[t−2] scaled.
                let l2 = &mut self.l2[t];
                l2.assign(&self.mt[t - 2]);
                for (mut row, &d) in l2.rows_mut().into_iter().zip(d2[t].iter()) {
                    row *= d;
                }
            }
            if t >= 1 {
                // L[t, t−1] = (H[t, t−1] − L[t, t−2] L[t−1, t−2]ᵀ) L[t−1, t−1]⁻ᵀ.
                let mut w = Array2::<f64>::from_diag(&d1[t]);
                if t >= 2 {
                    general_mat_mul(-1.0, &self.l2[t], &self.l1[t - 1].t(), 1.0, &mut w);
                }
                general_mat_mul(1.0, &w, &self.mt[t - 1], 0.0, &mut self.l1[t]);
                let l1 = &self.l1[t];
                general_mat_mul(-1.0, l1, &l1.t(), 1.0, &mut self.work);
            }
            if t >= 2 {
                let l2 = &self.l2[t];
                general_mat_mul(-1.0, l2, &l2.t(), 1.0, &mut self.work);
            }
            // work = L[t, t] L[t, t]ᵀ = Uᵀ U with U = L[t, t]ᵀ, so L[t, t]⁻ᵀ = U⁻¹.
            if !upper_cholesky_inverse(self.work.view(), self.mt[t].view_mut()) {
                return false;
            }
        }
        true
    }

    /// Solve `H x = b` (`b` frame-major, `T · n` values) with the last successful factorisation.
    pub(crate) fn solve(&self, b: &[f64]) -> Vec<f64> {
        let (tn, n) = (self.blocks, self.n);
        let mut y: Vec<Array1<f64>> = Vec::with_capacity(tn);
        let mut v = Array1::<f64>::zeros(n);
        for t in 0..tn {
            v.assign(&ArrayView1::from(&b[t * n..(t + 1) * n]));
            if t >= 1 {
                general_mat_vec_mul(-1.0, &self.l1[t], &y[t - 1], 1.0, &mut v);
            }
            if t >= 2 {
                general_mat_vec_mul(-1.0, &self.l2[t], &y[t - 2], 1.0, &mut v);
            }
            let mut yt = Array1::<f64>::zeros(n);
            general_mat_vec_mul(1.0, &self.mt[t].t(), &v, 0.0, &mut yt);
            y.push(yt);
        }
        let mut x: Vec<Array1<f64>> = vec![Array1::zeros(n); tn];
        for t in (0..tn).rev() {
            v.assign(&y[t]);
            if t + 1 < tn {
                general_mat_vec_mul(-1.0, &self.l1[t + 1].t(), &x[t + 1], 1.0, &mut v);
            }
            if t + 2 < tn {
                general_mat_vec_mul(-1.0, &self.l2[t + 2].t(), &x[t + 2], 1.0, &mut v);
            }
            general_mat_vec_mul(1.0, &self.mt[t], &v, 0.0, &mut x[t]);
        }
        x.iter().flat_map(|v| v.iter().copied()).collect()
    }
}

/// Size up to which [`upper_cholesky_inverse`] uses the scalar kernels.
const CHOLESKY_BLOCK: usize = 16;

/// For a symmetric positive definite `a = Uᵀ U` (U upper triangular), write `U⁻¹` (upper
/// triangular) into `out`. Recursive 2 x 2 blocking, so that most of the work is matrix
/// products:
/// `U12 = U11⁻ᵀ A12`, `U22ᵀ U22 = A22 − U12ᵀ U12`, `(U⁻¹)12 = −U11⁻¹ U12 U22⁻¹`.
/// Returns false if `a` is not (numerically) positive definite.
fn upper_cholesky_inverse(a: ArrayView2<f64>, mut out: ArrayViewMut2<f64>) -> bool {
    let n = a.nrows();
    if n <= CHOLESKY_BLOCK {
        // Row-major symmetric `a` read column-major is `a`; its column-major Cholesky factor L,
        // read row-major, is U = Lᵀ, and the column-major L⁻¹, read row-major, is U⁻¹.
        let mut buf = a.to_owned();
        let mut inv = Array2::<f64>::zeros((n, n));
        let (Some(b), Some(m)) = (buf.as_slice_mut(), inv.as_slice_mut()) else {
            return false;
        };
        if cholesky_in_place(b, n).is_none() {
            return false;
        }
        lower_inverse(b, m, n);
        out.assign(&inv);
        return true;
    }
    let n1 = n / 2;
    let a11 = a.slice(s![..n1, ..n1]);
    let a12 = a.slice(s![..n1, n1..]);
    let a22 = a.slice(s![n1.., n1..]);
    let (top, bottom) = out.view_mut().split_at(Axis(0), n1);
    let (mut o11, mut o12) = top.split_at(Axis(1), n1);
    let (mut o21, mut o22) = bottom.split_at(Axis(1), n1);
    if !upper_cholesky_inverse(a11, o11.view_mut()) {
        return false;
    }
    let mut u12 = Array2::<f64>::zeros((n1, n - n1));
    general_mat_mul(1.0, &o11.t(), &a12, 0.0, &mut u12);
    let mut s22 = a22.to_owned();
    general_mat_mul(-1.0, &u12.t(), &u12, 1.0, &mut s22);
    if !upper_cholesky_inverse(s22.view(), o22.view_mut()) {
        return false;
    }
    let mut tmp = Array2::<f64>::zeros((n1, n - n1));
    general_mat_mul(1.0, &u12, &o22, 0.0, &mut tmp);
    general_mat_mul(-1.0, &o11, &tmp, 0.0, &mut o12);
    o21.fill(0.0);
    true
}

/// In-place lower Cholesky of a symmetric positive definite n x n matrix stored column-major
/// (left-looking; the strict upper triangle is zeroed). `None` if a pivot is not positive.
fn cholesky_in_place(s: &mut [f64], n: usize) -> Option<()> {
    for j in 0..n {
        let (left, right) = s.split_at_mut(j * n);
        let col = &mut right[j..n];
        for k in 0..j {
            let ck = &left[k * n + j..(k + 1) * n];
            let ljk = ck[0];
            if ljk != 0.0 {
                for (c, &l) in col.iter_mut().zip(ck) {
                    *c -= l * ljk;
                }
            }
        }
        let d = col[0];
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let d = d.sqrt();
        col[0] = d;
        let inv = 1.0 / d;
        for v in col.iter_mut().skip(1) {
            *v *= inv;
        }
        for v in right[..j].iter_mut() {
            *v = 0.0;
        }
    }
    Some(())
}

/// `m` = inverse of the lower-triangular n x n `l` (both column-major, positive diagonal).
fn lower_inverse(l: &[f64], m: &mut [f64], n: usize) {
    m.iter_mut().for_each(|v| *v = 0.0);
    for j in 0..n {
        let col = &mut m[j * n..(j + 1) * n];
        col[j] = 1.0;
        for k in j..n {
            let lk = &l[k * n + k..(k + 1) * n];
            let xk = col[k] / lk[0];
            col[k] = xk;
            if xk != 0.0 {
                for (c, &lv) in col[k + 1..].iter_mut().zip(&lk[1..]) {
                    *c -= xk * lv;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn banded_cholesky_matches_dense_solve() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // n > CHOLESKY_BLOCK exercises the recursive blocked kernel (60 = 20 joints).
        for &(tn, n) in &[(1usize, 4usize), (2, 5), (9, 6), (17, 3), (4, 37), (5, 60)] {
            let diag: Vec<Array2<f64>> = (0..tn)
                .map(|_| {
                    let g = Array2::from_shape_fn((n, n), |_| rng.random_range(-1.0..1.0));
                    g.dot(&g.t()) + Array2::<f64>::eye(n) * (2.0 * n as f64 + 6.0)
                })
                .collect();
            let d1: Vec<Array1<f64>> = (0..tn)
                .map(|_| Array1::from_shape_fn(n, |_| rng.random_range(-2.0..2.0)))
                .collect();
            let d2: Vec<Array1<f64>> = (0..tn)
                .map(|_| Array1::from_shape_fn(n, |_| rng.random_range(-1.0..1.0)))
                .collect();
            let mut dense = DMatrix::<f64>::zeros(tn * n, tn * n);
            for t in 0..tn {
                for i in 0..n {
                    for k in 0..n {
                        dense[(t * n + i, t * n + k)] = diag[t][[i, k]];
                    }
                }
                for i in 0..n {
                    if t >= 1 {
                        dense[(t * n + i, (t - 1) * n + i)] = d1[t][i];
                        dense[((t - 1) * n + i, t * n + i)] = d1[t][i];
                    }
                    if t >= 2 {
                        dense[(t * n + i, (t - 2) * n + i)] = d2[t][i];
                        dense[((t - 2) * n + i, t * n + i)] = d2[t][i];
                    }
                }
            }
            let b: Vec<f64> = (0..tn * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut chol = BandedCholesky::default();
            assert!(chol.factor(&diag, &d1, &d2, 0.0));
            let x = chol.solve(&b);
            let xd = dense
                .clone()
                .cholesky()
                .unwrap()
                .solve(&DVector::from_column_slice(&b));
            let err = x
                .iter()
                .zip(xd.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-10, "T={tn} n={n}: {err}");
            // Damping adds λ (H_ii + 1) to the diagonal.
            let lambda = 0.3;
            let mut damped = dense.clone();
            for i in 0..tn * n {
                damped[(i, i)] += lambda * (dense[(i, i)] + 1.0);
            }
            // The same factor object is reused (buffers kept).
            assert!(chol.factor(&diag, &d1, &d2, lambda));
            let x = chol.solve(&b);
            let xd = damped
                .cholesky()
                .unwrap()
                .solve(&DVector::from_column_slice(&b));
            let err = x
                .iter()
                .zip(xd.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-10, "damped T={tn} n={n}: {err}");
        }
        // Not positive definite: refused.
        let bad = vec![Array2::<f64>::eye(3) * -1.0];
        let mut chol = BandedCholesky::default();
        assert!(!chol.factor(&bad, &[Array1::zeros(3)], &[Array1::zeros(3)], 0.0));
    }
}
