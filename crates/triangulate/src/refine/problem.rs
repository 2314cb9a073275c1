//! The problem of one chunk of frames: its variables (points, metres), the reprojection
//! models of its points, its energy (px², module documentation) and Gauss–Newton normal
//! equations, and the refresh of the models of points that moved.

use super::data_model::{huber, DataModel};
use super::setup::Ctx;
use super::views::Sel;
use crate::banded::BlockPattern;
use nalgebra::{Matrix3, Vector3};
use ndarray::Array1;
use std::ops::Range;

/// After every accepted Levenberg–Marquardt step but the last, the reprojection model
/// ([`DataModel`]) of each point that moved at least this far (m) from where its model was built
/// is rebuilt there. Such points (filled across gaps, or smoothed through fast motion) start
/// centimetres away, where the Huber weights and Jacobians of the start are wrong; rebuilding
/// them keeps MPJPE within 0.03 mm of re-linearising every point at every step (synthetic dog
/// session, 12 cameras), while about 1 % of the points are rebuilt.
const DATA_REFRESH_M: f64 = 0.02;

/// A point with a view whose residual at its model's start was above this fraction of the
/// Huber threshold has Huber weights that change as it moves; its model is rebuilt after a
/// move of [`DATA_REFRESH_HUBER_M`] already.
const HUBER_REFRESH_FRACTION: f64 = 0.5;

/// See [`HUBER_REFRESH_FRACTION`].
const DATA_REFRESH_HUBER_M: f64 = 0.002;

/// A length term's cost `weight · ρ(res)` (px²) with `ρ` the Huber loss of threshold `delta`
/// (m; `res²` for an infinite one).
fn prior_cost(weight: f64, res: f64, delta: f64) -> f64 {
    if res.abs() <= delta {
        weight * res * res
    } else {
        weight * huber(res.abs(), delta).0
    }
}

/// The problem of one chunk of frames.
pub(super) struct ChunkProblem<'c, 'a> {
    pub(super) ctx: &'c Ctx<'a>,
    /// The chunk's first frame in the clip.
    f0: usize,
    pub(super) frames: usize,
    /// Per local point `t·J + j`: a variable.
    pub(super) sup: Vec<bool>,
    /// Per local point, its reprojection term.
    data: Vec<DataModel>,
    obs: Vec<Sel>,
    /// Per local point, its observations `obs[start[i]..start[i + 1]]`.
    start: Vec<usize>,
}

impl<'c, 'a> ChunkProblem<'c, 'a> {
    pub(super) fn new(ctx: &'c Ctx<'a>, range: Range<usize>, sup: Vec<bool>, x0: &[f64]) -> Self {
        let j_n = ctx.joints;
        let frames = range.len();
        let f0 = range.start;
        let mut data = Vec::with_capacity(frames * j_n);
        let mut sel = Vec::new();
        let mut obs = Vec::new();
        let mut start = Vec::with_capacity(frames * j_n + 1);
        for (t, f) in range.enumerate() {
            for j in 0..j_n {
                start.push(obs.len());
                if !sup[t * j_n + j] {
                    data.push(DataModel::NONE);
                    continue;
                }
                let i = (t * j_n + j) * 3;
                let xp = Vector3::new(x0[i], x0[i + 1], x0[i + 2]);
                ctx.views.select(f, j, Some(&xp), &mut sel);
                data.push(DataModel::new(
                    ctx.cams,
                    &sel,
                    xp,
                    ctx.params.w_reproj,
                    ctx.delta,
                ));
                obs.extend_from_slice(&sel);
            }
        }
        start.push(obs.len());
        Self {
            ctx,
            f0,
            frames,
            sup,
            data,
            obs,
            start,
        }
    }

    /// Rebuild the [`DataModel`] of every point that moved far enough from where its model was
    /// built ([`DATA_REFRESH_M`], [`DATA_REFRESH_HUBER_M`]), and update the normal equations
    /// `h`, `g` at `x` (from [`Self::linearize`]) to the new models. Returns the change of the
    /// energy at `x`.
    pub(super) fn refresh(
        &mut self,
        x: &[f64],
        pat: &BlockPattern,
        h: &mut [Vec<Matrix3<f64>>],
        g: &mut [f64],
    ) -> f64 {
        let jn = self.ctx.joints;
        let near_huber = HUBER_REFRESH_FRACTION * self.ctx.delta;
        let mut de = 0.0;
        for t in 0..self.frames {
            for j in 0..jn {
                let i = t * jn + j;
                if !self.sup[i] {
                    continue;
                }
                let p = self.pt(x, t, j);
                let old = self.data[i];
                let min_move = if old.max_r > near_huber {
                    DATA_REFRESH_HUBER_M
                } else {
                    DATA_REFRESH_M
                };
                if (p - old.x0).norm() < min_move {
                    continue;
                }
                let new = DataModel::new(
                    self.ctx.cams,
                    &self.obs[self.start[i]..self.start[i + 1]],
                    p,
                    self.ctx.params.w_reproj,
                    self.ctx.delta,
                );
                let (e_old, g_old) = old.eval(&p);
                let (e_new, g_new) = new.eval(&p);
                de += e_new - e_old;
                h[t][pat.at(j, j)] += new.h - old.h;
                for a in 0..3 {
                    g[(t * jn + j) * 3 + a] += g_new[a] - g_old[a];
                }
                self.data[i] = new;
            }
        }
        de
    }

    pub(super) fn n(&self) -> usize {
        3 * self.ctx.joints
    }

    pub(super) fn pt(&self, x: &[f64], t: usize, j: usize) -> Vector3<f64> {
        let i = (t * self.ctx.joints + j) * 3;
        Vector3::new(x[i], x[i + 1], x[i + 2])
    }

    /// The smoothness weight (px²/m²) of the second difference centred at local frame `t`.
    fn s2(&self, t: usize, j: usize) -> f64 {
        self.ctx.s2[[self.f0 + t, j]]
    }

    pub(super) fn sup3(&self, t: usize, j: usize) -> bool {
        self.sup[t * self.ctx.joints + j]
    }

    /// The energy of the module documentation at `x` (local points, metres).
    pub(super) fn energy(&self, x: &[f64]) -> f64 {
        let ctx = self.ctx;
        let jn = ctx.joints;
        let mut e = 0.0;
        for t in 0..self.frames {
            for j in 0..jn {
                if !self.sup3(t, j) {
                    continue;
                }
                let p = self.pt(x, t, j);
                e += self.data[t * jn + j].eval(&p).0;
                if t >= 1 && t + 1 < self.frames && self.sup3(t - 1, j) && self.sup3(t + 1, j) {
                    let d = self.pt(x, t + 1, j) - 2.0 * p + self.pt(x, t - 1, j);
                    e += self.s2(t, j) * d.norm_squared();
                }
            }
            for b in &ctx.bones {
                let (c, p) = (b.child, b.parent);
                if self.sup3(t, c) && self.sup3(t, p) {
                    let d = (self.pt(x, t, c) - self.pt(x, t, p)).norm() - b.target;
                    e += prior_cost(b.weight, d, b.huber);
                }
            }
            for b in &ctx.sym {
                let (l, pl, r, pr) = (b.child, b.parent, b.mirror_child, b.mirror_parent);
                if self.sup3(t, l) && self.sup3(t, pl) && self.sup3(t, r) && self.sup3(t, pr) {
                    let d = (self.pt(x, t, l) - self.pt(x, t, pl)).norm()
                        - (self.pt(x, t, r) - self.pt(x, t, pr)).norm()
                        - b.target;
                    e += prior_cost(b.weight, d, b.huber);
                }
            }
        }
        e
    }

    /// The constant off-diagonal bands of the smoothness term: `d1[t]` the diagonal of the
    /// block (t, t−1), `d2[t]` of (t, t−2).
    pub(super) fn smooth_bands(&self) -> (Vec<Array1<f64>>, Vec<Array1<f64>>) {
        let n = self.n();
        let mut d1 = vec![Array1::zeros(n); self.frames];
        let mut d2 = vec![Array1::zeros(n); self.frames];
        for t in 1..self.frames.saturating_sub(1) {
            for j in 0..self.ctx.joints {
                let s2 = self.s2(t, j);
                if self.sup3(t - 1, j) && self.sup3(t, j) && self.sup3(t + 1, j) {
                    for a in 0..3 {
                        d1[t][3 * j + a] -= 2.0 * s2;
                        d1[t + 1][3 * j + a] -= 2.0 * s2;
                        d2[t + 1][3 * j + a] += s2;
                    }
                }
            }
        }
        (d1, d2)
    }

    /// Gauss–Newton normal equations at `x`: diagonal blocks `h[t]` and gradient `g`
    /// (`E ≈ E(x) + 2 gᵀδ + δᵀ H δ`). Non-variables get an identity row and zero gradient.
    /// Returns `E(x)` (the same value as [`Self::energy`], from the same projections).
    pub(super) fn linearize(
        &self,
        x: &[f64],
        pat: &BlockPattern,
        h: &mut [Vec<Matrix3<f64>>],
        g: &mut [f64],
    ) -> f64 {
        let ctx = self.ctx;
        let jn = ctx.joints;
        let mut e = 0.0;
        g.iter_mut().for_each(|v| *v = 0.0);
        for (t, ht) in h.iter_mut().enumerate() {
            ht.clear();
            ht.resize(pat.len(), Matrix3::zeros());
            let gt = &mut g[t * 3 * jn..(t + 1) * 3 * jn];
            for j in 0..jn {
                if !self.sup3(t, j) {
                    continue;
                }
                let m = &self.data[t * jn + j];
                let (ed, gb) = m.eval(&self.pt(x, t, j));
                e += ed;
                let hb = m.h;
                ht[pat.at(j, j)] += hb;
                for a in 0..3 {
                    gt[3 * j + a] += gb[a];
                }
            }
            // Smoothness: triples centred at t−1, t, t+1 touching frame t (diagonal part).
            for j in 0..jn {
                for (centre, coef) in [(t.wrapping_sub(1), 1.0), (t, -2.0), (t + 1, 1.0)] {
                    if centre == usize::MAX
                        || centre == 0
                        || centre + 1 >= self.frames
                        || !self.sup3(centre - 1, j)
                        || !self.sup3(centre, j)
                        || !self.sup3(centre + 1, j)
                    {
                        continue;
                    }
                    let s2 = self.s2(centre, j);
                    let d = self.pt(x, centre + 1, j) - 2.0 * self.pt(x, centre, j)
                        + self.pt(x, centre - 1, j);
                    if centre == t {
                        e += s2 * d.norm_squared();
                    }
                    let jj = pat.at(j, j);
                    for a in 0..3 {
                        ht[jj][(a, a)] += s2 * coef * coef;
                        gt[3 * j + a] += s2 * coef * d[a];
                    }
                }
            }
            for b in &ctx.bones {
                let (c, p, l) = (b.child, b.parent, b.target);
                if !(self.sup3(t, c) && self.sup3(t, p)) {
                    continue;
                }
                let d = self.pt(x, t, c) - self.pt(x, t, p);
                let len = d.norm();
                if len < 1e-9 {
                    continue;
                }
                let u = d / len;
                let res = len - l;
                e += prior_cost(b.weight, res, b.huber);
                let w = b.weight * huber(res.abs(), b.huber).1;
                let uu = u * u.transpose() * w;
                ht[pat.at(c, c)] += uu;
                ht[pat.at(p, p)] += uu;
                pat.add(ht, c.min(p), c.max(p), &(-uu));
                let gr = u * (w * res);
                for a in 0..3 {
                    gt[3 * c + a] += gr[a];
                    gt[3 * p + a] -= gr[a];
                }
            }
            for term in &ctx.sym {
                let (l, pl, r, pr) = (
                    term.child,
                    term.parent,
                    term.mirror_child,
                    term.mirror_parent,
                );
                if !(self.sup3(t, l) && self.sup3(t, pl) && self.sup3(t, r) && self.sup3(t, pr)) {
                    continue;
                }
                let dl = self.pt(x, t, l) - self.pt(x, t, pl);
                let dr = self.pt(x, t, r) - self.pt(x, t, pr);
                let (nl, nr) = (dl.norm(), dr.norm());
                if nl < 1e-9 || nr < 1e-9 {
                    continue;
                }
                let (ul, ur) = (dl / nl, dr / nr);
                let res = nl - nr - term.target;
                e += prior_cost(term.weight, res, term.huber);
                let w = term.weight * huber(res.abs(), term.huber).1;
                let rows = [(l, ul), (pl, -ul), (r, -ur), (pr, ur)];
                for &(a, ja) in &rows {
                    for &(b, jb) in &rows {
                        pat.add(ht, a, b, &(ja * jb.transpose() * w));
                    }
                    for k in 0..3 {
                        gt[3 * a + k] += w * res * ja[k];
                    }
                }
            }
            // Non-variables: identity rows. Every term above skips them, so their other blocks
            // are already zero.
            for j in 0..jn {
                if !self.sup3(t, j) {
                    ht[pat.at(j, j)] = Matrix3::identity();
                    for a in 0..3 {
                        gt[3 * j + a] = 0.0;
                    }
                }
            }
        }
        e
    }
}
