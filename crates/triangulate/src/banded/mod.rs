//! Solvers for the normal equations of the refine stage ([`crate::refine`]).
//!
//! The matrix is the one the refine stage builds for a chunk of `T` frames with `J` joints
//! (`n = 3J` variables per frame, frame-major; entries in px²/m², the energy's unit over the
//! squared unit of the points):
//!
//! ```text
//! A = H + λ · diag(H_ii + 1),   H = blockdiag(H[t, t]) + temporal bands
//! ```
//!
//! where `H[t, t]` (n x n) holds the reprojection, bone and symmetry terms of frame `t`, and
//! the bands `H[t, t−1]`, `H[t, t−2]` are diagonal (the second-difference prior couples each
//! coordinate of a joint only with itself in time); `λ` is the Levenberg–Marquardt damping
//! (dimensionless). [`BandSystem`] borrows such a system, with the frame blocks stored
//! sparsely ([`BlockPattern`]: the 3 x 3 blocks of the joint pairs the terms couple).
//!
//! Two solvers:
//!
//! - [`pcg()`] (`pcg.rs`), the one every step tries first: conjugate gradients preconditioned by
//!   the exact solve of the *per-joint* part ([`JointBandPreconditioner`]), `O(T · B)` per
//!   iteration for `B` stored blocks per frame and a handful to ~30 iterations.
//! - [`BandedCholesky`] (`cholesky.rs`), the exact fallback when CG does not converge: a
//!   block-banded Cholesky factorisation, `O(T n³)` (dense `n x n` fill-in, ~1 MFLOP per frame
//!   at J = 20).

mod cholesky;
mod pcg;
mod system;

pub(crate) use cholesky::BandedCholesky;
pub(crate) use pcg::{pcg, JointBandPreconditioner};
pub(crate) use system::{BandSystem, BlockPattern};
