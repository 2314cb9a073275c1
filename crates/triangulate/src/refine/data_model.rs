//! The reprojection term of one point as a Gauss–Newton model (module documentation,
//! "Solver"): energies in px², positions in metres.

use super::views::Sel;
use ipet_core::Camera;
use nalgebra::{Matrix3, Vector3};

/// Huber cost `r²` (r <= delta) or `2 delta r − delta²`, and the IRLS weight.
pub(super) fn huber(r: f64, delta: f64) -> (f64, f64) {
    if r <= delta {
        (r * r, 1.0)
    } else {
        (2.0 * delta * r - delta * delta, delta / r)
    }
}

/// The reprojection term of one point as the quadratic model it has at the point's start value
/// `x0`: `E(x0 + δ) ≈ e0 + 2 gᵀδ + δᵀ H δ`, with `H = Σ w ρ' JᵀJ`, `g = Σ w ρ' Jᵀr` over its
/// views (`J` the 2 x 3 Jacobian of the projection, `r` the residual, `ρ'` the Huber IRLS
/// weight, all at `x0`). The projections are nearly linear over the millimetres refine moves a
/// point (the second-order term is ~`f δ² / z²`, about 3e-3 px for 5 mm at 3 m), so the model
/// is the Gauss–Newton model of every Levenberg–Marquardt iteration with the IRLS weights of the
/// start value; building it once saves a pass over all projections per iteration.
#[derive(Debug, Clone, Copy)]
pub(super) struct DataModel {
    /// The start value (m).
    pub(super) x0: Vector3<f64>,
    /// `H` (px²/m²).
    pub(super) h: Matrix3<f64>,
    /// `g` (px²/m).
    pub(super) g: Vector3<f64>,
    /// The energy at `x0` (px²).
    pub(super) e0: f64,
    /// Largest residual (px) over the views at `x0`.
    pub(super) max_r: f64,
}

impl DataModel {
    pub(super) const NONE: Self = Self {
        x0: Vector3::new(0.0, 0.0, 0.0),
        h: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        g: Vector3::new(0.0, 0.0, 0.0),
        e0: 0.0,
        max_r: 0.0,
    };

    /// The model of the views `sel` of a point at `x0`.
    pub(super) fn new(
        cams: &[Camera],
        sel: &[Sel],
        x0: Vector3<f64>,
        w_reproj: f64,
        delta: f64,
    ) -> Self {
        let mut m = Self { x0, ..Self::NONE };
        for s in sel {
            if let Some((px, jac)) = cams[s.cam].project_with_jacobian(&x0) {
                let r = px - s.uv;
                let rn = r.norm();
                m.max_r = m.max_r.max(rn);
                let (cost, irls) = huber(rn, delta);
                let w0 = w_reproj * s.score;
                m.e0 += w0 * cost;
                let w = w0 * irls;
                let jt = jac.transpose();
                m.h += jt * jac * w;
                m.g += jt * r * w;
            }
        }
        m
    }

    /// The model's energy at `x`, and its gradient (half of it: `g + H δ`).
    pub(super) fn eval(&self, x: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let d = x - self.x0;
        let hd = self.h * d;
        (self.e0 + 2.0 * self.g.dot(&d) + d.dot(&hd), self.g + hd)
    }
}
