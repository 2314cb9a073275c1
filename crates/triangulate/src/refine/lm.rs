//! The Levenberg–Marquardt loop of one chunk (module documentation, "Solver"): each step
//! solves the damped normal equations by preconditioned conjugate gradients
//! ([`crate::banded`]), falling back to the exact banded Cholesky, and is kept if it lowers the
//! energy (px²).

use super::problem::ChunkProblem;
use crate::banded::{pcg, BandSystem, BandedCholesky, JointBandPreconditioner};
use nalgebra::Matrix3;
use ndarray::Array2;

/// Initial Levenberg–Marquardt damping (relative to the normal matrix' diagonal).
const LM_LAMBDA0: f64 = 1e-4;

/// Smallest Levenberg–Marquardt damping.
const LM_LAMBDA_MIN: f64 = 1e-7;

/// Relative residual to which each Levenberg–Marquardt step is solved by preconditioned
/// conjugate gradients ([`crate::banded`]).
const PCG_TOLERANCE: f64 = 1e-3;

/// Conjugate-gradient iterations after which a step falls back to the exact banded Cholesky.
const PCG_MAX_ITERATIONS: usize = 60;

/// Iterations stop when the relative decrease of the energy falls below this.
const LM_REL_TOL: f64 = 1e-3;

impl ChunkProblem<'_, '_> {
    /// Levenberg–Marquardt from `x` (updated in place).
    pub(super) fn solve(&mut self, x: &mut Vec<f64>) {
        let iterations = self.ctx.params.iterations;
        if iterations == 0 || self.frames == 0 || self.ctx.joints == 0 {
            return;
        }
        let n = self.n();
        let (d1, d2) = self.smooth_bands();
        let pat = &self.ctx.pattern;
        // The normal equations at `x` (h, g) and at the trial point (hn, gn): a trial is
        // linearised while its energy is evaluated (the last iteration's trials only need the
        // energy).
        let mut h = vec![Vec::<Matrix3<f64>>::new(); self.frames];
        let mut hn = h.clone();
        let mut g = vec![0.0; self.frames * n];
        let mut gn = g.clone();
        let mut chol = BandedCholesky::default();
        let mut pre = JointBandPreconditioner::default();
        let mut e = self.linearize(x, pat, &mut h, &mut g);
        let mut lambda = LM_LAMBDA0;
        let max_factorizations = 2 * iterations + 2;
        let mut factorizations = 0;
        'outer: for it in 0..iterations {
            let last = it + 1 == iterations;
            loop {
                if factorizations >= max_factorizations {
                    break 'outer;
                }
                factorizations += 1;
                let sys = BandSystem {
                    pattern: pat,
                    diag: &h,
                    d1: &d1,
                    d2: &d2,
                    lambda,
                };
                if !pre.factor(&sys) {
                    lambda *= 10.0;
                    continue;
                }
                let neg: Vec<f64> = g.iter().map(|v| -v).collect();
                let cg = pcg(&sys, &pre, &neg, PCG_TOLERANCE, PCG_MAX_ITERATIONS);
                let step = if cg.converged {
                    cg.x
                } else {
                    // Rare (nearly unobserved, weakly coupled points): the exact solve.
                    let dense: Vec<Array2<f64>> = h.iter().map(|b| pat.to_dense(b)).collect();
                    if !chol.factor(&dense, &d1, &d2, lambda) {
                        lambda *= 10.0;
                        continue;
                    }
                    chol.solve(&neg)
                };
                let mut xn = x.clone();
                for (i, s) in step.iter().enumerate() {
                    if self.sup[i / 3] {
                        xn[i] += s;
                    }
                }
                let en = if last {
                    self.energy(&xn)
                } else {
                    self.linearize(&xn, pat, &mut hn, &mut gn)
                };
                if en.is_finite() && en <= e {
                    let rel = (e - en) / e.max(f64::MIN_POSITIVE);
                    *x = xn;
                    e = en;
                    std::mem::swap(&mut h, &mut hn);
                    std::mem::swap(&mut g, &mut gn);
                    if !last {
                        e += self.refresh(x, pat, &mut h, &mut g);
                    }
                    lambda = (lambda / 3.0).max(LM_LAMBDA_MIN);
                    if rel < LM_REL_TOL {
                        break 'outer;
                    }
                    break;
                }
                lambda *= 4.0;
            }
        }
    }
}
