//! Preconditioned conjugate gradients for the banded system (see [`super`]).
//!
//! A direct block-banded Cholesky ([`super::BandedCholesky`]) costs `O(T n³)`. Here the system
//! is solved by conjugate gradients instead, preconditioned by the exact solve of the
//! *per-joint* part: for every joint, the block-pentadiagonal system of its 3 x 3 diagonal
//! blocks and its temporal bands (all of the smoothness prior and of each point's own
//! reprojection and bone terms), factored by a 3 x 3 block-banded Cholesky in `O(T)`. What the
//! preconditioner leaves out is the coupling between joints of one frame (bones, symmetry),
//! which is weaker than the smoothness and data terms it keeps, so CG needs a handful of
//! iterations (3-8 on well observed clips, up to ~30 where occlusion leaves points held by the
//! priors alone), each `O(T · B)` for the product with the block-sparse `H[t, t]` (B stored
//! 3 x 3 blocks per frame, [`super::BlockPattern`]) and `O(T J)` small solves.

use super::system::{mat_tr_vec, mat_vec, BandSystem};
use nalgebra::Matrix3;

/// The per-joint block-banded Cholesky factors (the preconditioner) of one LM system.
#[derive(Debug, Clone, Default)]
pub(crate) struct JointBandPreconditioner {
    frames: usize,
    joints: usize,
    /// `L[t, t]⁻¹` per (joint, frame), index `j · T + t`.
    linv: Vec<Matrix3<f64>>,
    /// `L[t, t−1]`.
    l1: Vec<Matrix3<f64>>,
    /// `L[t, t−2]`.
    l2: Vec<Matrix3<f64>>,
}

/// Inverse of a lower-triangular 3 x 3 matrix with positive diagonal.
fn lower3_inverse(l: &Matrix3<f64>) -> Matrix3<f64> {
    let (a, b, c) = (l[(0, 0)], l[(1, 1)], l[(2, 2)]);
    let (d, e, f) = (l[(1, 0)], l[(2, 0)], l[(2, 1)]);
    let ia = 1.0 / a;
    let ib = 1.0 / b;
    let ic = 1.0 / c;
    let m10 = -d * ia * ib;
    let m21 = -f * ib * ic;
    let m20 = (d * f * ib - e) * ia * ic;
    Matrix3::new(ia, 0.0, 0.0, m10, ib, 0.0, m20, m21, ic)
}

impl JointBandPreconditioner {
    /// Factor the per-joint part of `sys`. Returns false if a block is not positive definite
    /// (then `A` is not either: the blocks are principal submatrices of it).
    pub(crate) fn factor(&mut self, sys: &BandSystem) -> bool {
        let tn = sys.frames();
        let joints = sys.pattern.joints;
        if sys.diag.iter().any(|d| d.len() != sys.pattern.len()) {
            return false;
        }
        let len = tn * joints;
        self.frames = tn;
        self.joints = joints;
        self.linv.resize(len, Matrix3::zeros());
        self.l1.resize(len, Matrix3::zeros());
        self.l2.resize(len, Matrix3::zeros());
        for j in 0..joints {
            let base = j * tn;
            for t in 0..tn {
                let mut s = sys.joint_block(t, j);
                if t >= 2 {
                    // L[t, t−2] = H[t, t−2] L[t−2, t−2]⁻ᵀ.
                    let l2 = BandSystem::band(&sys.d2[t], j) * self.linv[base + t - 2].transpose();
                    s -= l2 * l2.transpose();
                    self.l2[base + t] = l2;
                }
                if t >= 1 {
                    // L[t, t−1] = (H[t, t−1] − L[t, t−2] L[t−1, t−2]ᵀ) L[t−1, t−1]⁻ᵀ.
                    let mut w = BandSystem::band(&sys.d1[t], j);
                    if t >= 2 {
                        w -= self.l2[base + t] * self.l1[base + t - 1].transpose();
                    }
                    let l1 = w * self.linv[base + t - 1].transpose();
                    s -= l1 * l1.transpose();
                    self.l1[base + t] = l1;
                }
                let Some(ch) = s.cholesky() else {
                    return false;
                };
                let l = ch.l();
                if !l.iter().all(|v| v.is_finite()) {
                    return false;
                }
                self.linv[base + t] = lower3_inverse(&l);
            }
        }
        true
    }

    /// `z = M⁻¹ r`. `linv` is lower triangular and `l2` upper triangular (a diagonal band
    /// times `linvᵀ`); both products skip the zero triangle.
    fn apply(&self, r: &[f64], z: &mut [f64], y: &mut Vec<[f64; 3]>) {
        let (tn, jn) = (self.frames, self.joints);
        let n = 3 * jn;
        y.resize(tn, [0.0; 3]);
        for j in 0..jn {
            let base = j * tn;
            let (linv, l1, l2) = (
                &self.linv[base..base + tn],
                &self.l1[base..base + tn],
                &self.l2[base..base + tn],
            );
            for t in 0..tn {
                let i = t * n + 3 * j;
                let mut v = [r[i], r[i + 1], r[i + 2]];
                if t >= 1 {
                    let q = mat_vec(&l1[t], &y[t - 1]);
                    v = [v[0] - q[0], v[1] - q[1], v[2] - q[2]];
                }
                if t >= 2 {
                    let a = l2[t].as_slice();
                    let w = &y[t - 2];
                    // upper triangular: a[1], a[2], a[5] (below the diagonal) are zero
                    v[0] -= a[0] * w[0] + a[3] * w[1] + a[6] * w[2];
                    v[1] -= a[4] * w[1] + a[7] * w[2];
                    v[2] -= a[8] * w[2];
                }
                let a = linv[t].as_slice();
                y[t] = [
                    a[0] * v[0],
                    a[1] * v[0] + a[4] * v[1],
                    a[2] * v[0] + a[5] * v[1] + a[8] * v[2],
                ];
            }
            let mut x1 = [0.0; 3];
            let mut x2 = [0.0; 3];
            for t in (0..tn).rev() {
                let mut v = y[t];
                if t + 1 < tn {
                    let q = mat_tr_vec(&l1[t + 1], &x1);
                    v = [v[0] - q[0], v[1] - q[1], v[2] - q[2]];
                }
                if t + 2 < tn {
                    let a = l2[t + 2].as_slice();
                    // l2ᵀ is lower triangular
                    v[0] -= a[0] * x2[0];
                    v[1] -= a[3] * x2[0] + a[4] * x2[1];
                    v[2] -= a[6] * x2[0] + a[7] * x2[1] + a[8] * x2[2];
                }
                let a = linv[t].as_slice();
                // linvᵀ is upper triangular
                let x = [
                    a[0] * v[0] + a[1] * v[1] + a[2] * v[2],
                    a[4] * v[1] + a[5] * v[2],
                    a[8] * v[2],
                ];
                let i = t * n + 3 * j;
                z[i] = x[0];
                z[i + 1] = x[1];
                z[i + 2] = x[2];
                x2 = x1;
                x1 = x;
            }
        }
    }
}

/// Outcome of [`pcg`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PcgResult {
    pub x: Vec<f64>,
    pub iterations: usize,
    /// `‖b − A x‖ / ‖b‖` reached.
    pub relative_residual: f64,
    pub converged: bool,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solve `A x = b` by conjugate gradients preconditioned with `pre` (factored for `sys`),
/// from `x = 0`, until `‖b − A x‖ ≤ tol ‖b‖` or `max_iter` iterations.
pub(crate) fn pcg(
    sys: &BandSystem,
    pre: &JointBandPreconditioner,
    b: &[f64],
    tol: f64,
    max_iter: usize,
) -> PcgResult {
    let len = b.len();
    let mut x = vec![0.0; len];
    let bnorm = dot(b, b).sqrt();
    if bnorm == 0.0 || !bnorm.is_finite() {
        return PcgResult {
            x,
            iterations: 0,
            relative_residual: 0.0,
            converged: bnorm == 0.0,
        };
    }
    let mut r = b.to_vec();
    let mut z = vec![0.0; len];
    let mut scratch = Vec::new();
    pre.apply(&r, &mut z, &mut scratch);
    let mut p = z.clone();
    let mut ap = vec![0.0; len];
    let mut rz = dot(&r, &z);
    let mut rel = 1.0;
    for it in 0..max_iter {
        sys.apply(&p, &mut ap);
        let pap = dot(&p, &ap);
        if !(pap > 0.0 && pap.is_finite()) {
            return PcgResult {
                x,
                iterations: it,
                relative_residual: rel,
                converged: false,
            };
        }
        let alpha = rz / pap;
        for i in 0..len {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        rel = dot(&r, &r).sqrt() / bnorm;
        if rel <= tol {
            return PcgResult {
                x,
                iterations: it + 1,
                relative_residual: rel,
                converged: true,
            };
        }
        pre.apply(&r, &mut z, &mut scratch);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        for (pi, zi) in p.iter_mut().zip(&z) {
            *pi = zi + beta * *pi;
        }
    }
    PcgResult {
        x,
        iterations: max_iter,
        relative_residual: rel,
        converged: false,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::banded::BlockPattern;
    use nalgebra::{DMatrix, DVector};
    use ndarray::{Array1, Array2};
    use rand::{Rng, SeedableRng};

    type Dense = (Vec<Array2<f64>>, Vec<Array1<f64>>, Vec<Array1<f64>>);

    /// A random system with the refine stage's structure: per-frame blocks with strong
    /// per-joint 3 x 3 parts and weaker couplings between joints, temporal bands.
    fn system(frames: usize, joints: usize, seed: u64) -> Dense {
        let n = 3 * joints;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut diag = Vec::new();
        for _ in 0..frames {
            let g = Array2::from_shape_fn((n, n + 4), |(i, k)| {
                let same_joint = k < n && i / 3 == k / 3;
                let s = if same_joint { 3.0 } else { 0.3 };
                s * rng.random_range(-1.0..1.0)
            });
            diag.push(g.dot(&g.t()) + Array2::<f64>::eye(n) * 5.0);
        }
        let s2 = 40.0;
        let mut d1 = vec![Array1::zeros(n); frames];
        let mut d2 = vec![Array1::zeros(n); frames];
        for t in 1..frames.saturating_sub(1) {
            for i in 0..n {
                diag[t - 1][[i, i]] += s2;
                diag[t][[i, i]] += 4.0 * s2;
                diag[t + 1][[i, i]] += s2;
                d1[t][i] -= 2.0 * s2;
                d1[t + 1][i] -= 2.0 * s2;
                d2[t + 1][i] += s2;
            }
        }
        (diag, d1, d2)
    }

    /// The dense frame blocks as a full block pattern.
    fn blocks(diag: &[Array2<f64>], joints: usize) -> (BlockPattern, Vec<Vec<Matrix3<f64>>>) {
        let all = (0..joints).flat_map(|a| (a..joints).map(move |b| (a, b)));
        let pat = BlockPattern::new(joints, all);
        let b = diag
            .iter()
            .map(|h| {
                pat.pairs
                    .iter()
                    .map(|&(a, b)| Matrix3::from_fn(|r, c| h[[3 * a + r, 3 * b + c]]))
                    .collect()
            })
            .collect();
        (pat, b)
    }

    fn dense(sys: &BandSystem) -> DMatrix<f64> {
        let (tn, n) = (sys.frames(), sys.n());
        let mut a = DMatrix::zeros(tn * n, tn * n);
        for k in 0..tn * n {
            let mut e = vec![0.0; tn * n];
            e[k] = 1.0;
            let mut y = vec![0.0; tn * n];
            sys.apply(&e, &mut y);
            a.set_column(k, &DVector::from_vec(y));
        }
        a
    }

    #[test]
    fn pcg_matches_dense_solve() {
        for (frames, joints, lambda) in [(1, 1, 0.0), (2, 3, 1e-3), (17, 4, 1e-4), (40, 6, 0.0)] {
            let (diag, d1, d2) = system(frames, joints, frames as u64);
            let (pattern, diag) = blocks(&diag, joints);
            let sys = BandSystem {
                pattern: &pattern,
                diag: &diag,
                d1: &d1,
                d2: &d2,
                lambda,
            };
            let a = dense(&sys);
            assert!((&a - a.transpose()).abs().max() < 1e-9, "A is symmetric");
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            let b: Vec<f64> = (0..frames * joints * 3)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let want = a
                .clone()
                .cholesky()
                .unwrap()
                .solve(&DVector::from_vec(b.clone()));
            let mut pre = JointBandPreconditioner::default();
            assert!(pre.factor(&sys));
            let got = pcg(&sys, &pre, &b, 1e-12, 500);
            assert!(got.converged, "{got:?}");
            let err = (DVector::from_vec(got.x) - &want).abs().max();
            assert!(
                err < 1e-8 * want.abs().max().max(1.0),
                "{frames}x{joints}: {err}"
            );
        }
    }

    #[test]
    fn preconditioner_is_exact_without_joint_coupling() {
        // With no coupling between joints, M = A and CG converges in one iteration.
        let (frames, joints) = (25, 5);
        let (mut diag, d1, d2) = system(frames, joints, 3);
        for h in &mut diag {
            for r in 0..3 * joints {
                for c in 0..3 * joints {
                    if r / 3 != c / 3 {
                        h[[r, c]] = 0.0;
                    }
                }
            }
        }
        let (pattern, diag) = blocks(&diag, joints);
        let sys = BandSystem {
            pattern: &pattern,
            diag: &diag,
            d1: &d1,
            d2: &d2,
            lambda: 1e-4,
        };
        let mut pre = JointBandPreconditioner::default();
        assert!(pre.factor(&sys));
        let b: Vec<f64> = (0..frames * joints * 3)
            .map(|i| (i as f64 * 0.37).sin())
            .collect();
        let got = pcg(&sys, &pre, &b, 1e-10, 50);
        assert!(got.converged && got.iterations == 1, "{got:?}");
    }

    #[test]
    fn indefinite_block_is_refused() {
        let mut m = Matrix3::identity();
        m[(1, 1)] = -1.0;
        let pattern = BlockPattern::new(1, []);
        let diag = vec![vec![m]];
        let z = vec![Array1::zeros(3)];
        let sys = BandSystem {
            pattern: &pattern,
            diag: &diag,
            d1: &z,
            d2: &z,
            lambda: 0.0,
        };
        let mut pre = JointBandPreconditioner::default();
        assert!(!pre.factor(&sys));
    }
}
