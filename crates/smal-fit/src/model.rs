//! The linear-blend-skinning body model ([`LbsModel`]), its forward function and analytic
//! Jacobians with respect to pose, translation and shape.
//!
//! ## Conventions
//! - Joints are ordered so that every parent precedes its children; joint 0 is the root.
//! - `bind_rot[j]` is the world orientation of joint `j` in the bind (rest) pose: identity
//!   for SMAL/SMPL, the bind orientation of the bone for glTF skins.
//! - Pose: `poses[j]` is the axis-angle (radians) of joint `j` relative to its bind
//!   orientation, i.e. the world rotation of joint `j` is
//!   `Rw[j] = Rw[parent] · bind_rot[parent]^T · bind_rot[j] · exp(poses[j])`, and for the root
//!   `Rw[0] = bind_rot[0] · exp(poses[0])`. The world position of joint `j` is
//!   `o[j] = o[parent] + Rw[parent] · bind_rot[parent]^T · (J[j] - J[parent])`, with
//!   `o[0] = J[0] + trans`. With identity bind rotations this is exactly SMPL's kinematics.
//! - Skinning: `v = Σ_j W[v,j] (Rs[j] (v_posed - J[j]) + o[j])` with
//!   `Rs[j] = Rw[j] · bind_rot[j]^T`, `v_posed = v_template + shapedirs·β + posedirs·P(θ)`
//!   (`P(θ)`: SMPL's pose feature `vec(exp(θ_j) - I)` for joints 1..J, row-major).
//! - Joints of the shaped model: `J(β) = joints_template + joint_shapedirs · β` (for a
//!   SMAL/SMPL npz: the regressor applied to the template and to the shape directions).
//! - Keypoints: each is a joint position or a weighted sum of vertices; both are skinned
//!   without pose blend shapes (as SMPL regresses joints from the shaped rest mesh).

use crate::error::{FitError, Result};
use crate::rot;
use nalgebra::{Matrix3, Vector3};

/// Where a skeleton keypoint sits on the model.
#[derive(Debug, Clone, PartialEq)]
pub enum KeypointSource {
    /// The position of a model joint.
    Joint(usize),
    /// A weighted sum of vertices `(vertex, weight)`; weights sum to 1.
    Vertices(Vec<(u32, f64)>),
}

/// A linear-blend-skinning body model (SMAL/SMPL schema, glTF skin or built-in).
#[derive(Debug, Clone)]
pub struct LbsModel {
    /// Short name (`builtin-dog`, a file name, ...).
    pub name: String,
    /// Joint names (J).
    pub joint_names: Vec<String>,
    /// Parent of each joint, `None` only for joint 0.
    pub parents: Vec<Option<usize>>,
    /// Rest vertices (V), metres.
    pub v_template: Vec<Vector3<f64>>,
    /// Triangles (M), indices into the vertices.
    pub faces: Vec<[u32; 3]>,
    /// Number of shape coefficients B.
    pub num_betas: usize,
    /// Shape blend shapes, `[v][axis][b]` row-major (V·3·B), metres per unit of β.
    pub shapedirs: Vec<f64>,
    /// Optional pose blend shapes, `[v][axis][p]` (V·3·9(J-1)), metres.
    pub posedirs: Option<Vec<f64>>,
    /// Sparse joint regressor per joint `(vertex, weight)`, when the model has one.
    pub j_regressor: Option<Vec<Vec<(u32, f64)>>>,
    /// Rest joint positions for β = 0 (J), metres.
    pub joints_template: Vec<Vector3<f64>>,
    /// Joint shape directions `[j][axis][b]` (J·3·B), metres per unit of β.
    pub joint_shapedirs: Vec<f64>,
    /// World orientation of each joint in the bind pose.
    pub bind_rot: Vec<Matrix3<f64>>,
    /// Skinning weights per vertex `(joint, weight)`, summing to 1.
    pub weights: Vec<Vec<(u32, f64)>>,
    /// Names of the skeleton keypoints this model predicts (K).
    pub keypoint_names: Vec<String>,
    /// Where each keypoint sits on the model (K).
    pub keypoints: Vec<KeypointSource>,
    /// Per joint and axis-angle component: (min, max) in radians, for the joint-limit prior.
    pub limits: Vec<[(f64, f64); 3]>,
    /// Per joint standard deviation (radians) of the default Gaussian pose prior.
    pub prior_sigma: Vec<f64>,
}

/// Rest quantities of a model at fixed β (computed once per fit).
#[derive(Debug, Clone)]
pub struct Shaped {
    /// β used.
    pub betas: Vec<f64>,
    /// Rest joints J(β).
    pub joints: Vec<Vector3<f64>>,
    /// Local bind translation `bind_rot[parent]^T (J[j] - J[parent])`; root: `J[0]`.
    pub local_t: Vec<Vector3<f64>>,
    /// Local bind rotation `bind_rot[parent]^T bind_rot[j]`; root: `bind_rot[0]`.
    pub local_r: Vec<Matrix3<f64>>,
    /// Per keypoint: anchors `(joint, rest offset from the joint in bind world axes, weight)`.
    pub anchors: Vec<Vec<Anchor>>,
    /// Shape derivative of every anchor offset (3·B per anchor), same layout as `anchors`.
    pub anchor_dirs: Vec<Vec<Vec<f64>>>,
}

/// One term of a keypoint: `w · o[joint] + Rs[joint] · p`.
#[derive(Debug, Clone, Copy)]
pub struct Anchor {
    /// Joint whose transform carries the term.
    pub joint: usize,
    /// Offset from the joint in the bind pose (world axes), times the weight.
    pub p: Vector3<f64>,
    /// Weight of the term.
    pub w: f64,
}

/// World transforms of a posed model.
#[derive(Debug, Clone)]
pub struct Posed {
    /// World rotation of each joint.
    pub rw: Vec<Matrix3<f64>>,
    /// World position of each joint (m).
    pub o: Vec<Vector3<f64>>,
    /// Skinning rotation `Rw[j] bind_rot[j]^T`.
    pub rs: Vec<Matrix3<f64>>,
    /// `exp(poses[j])`.
    pub rl: Vec<Matrix3<f64>>,
}

impl LbsModel {
    /// Number of joints J.
    pub fn num_joints(&self) -> usize {
        self.parents.len()
    }

    /// Number of vertices V.
    pub fn num_vertices(&self) -> usize {
        self.v_template.len()
    }

    /// Number of keypoints K.
    pub fn num_keypoints(&self) -> usize {
        self.keypoints.len()
    }

    /// Joint index by name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_names.iter().position(|n| n == name)
    }

    /// Check every array against the others; `origin` names the file in errors.
    pub fn validate(&self, origin: &str) -> Result<()> {
        let j = self.num_joints();
        let v = self.num_vertices();
        let b = self.num_betas;
        let err = |m: String| Err(FitError::model(origin, m));
        if j == 0 {
            return err("the model has no joints".into());
        }
        if self.joint_names.len() != j || self.bind_rot.len() != j {
            return err(format!(
                "{} joint names and {} bind rotations for {} joints; the arrays must agree",
                self.joint_names.len(),
                self.bind_rot.len(),
                j
            ));
        }
        if self.joints_template.len() != j || self.joint_shapedirs.len() != j * 3 * b {
            return err(format!(
                "joint template has {} rows and joint shape directions {} values for {} joints and {} betas",
                self.joints_template.len(),
                self.joint_shapedirs.len(),
                j,
                b
            ));
        }
        if self.limits.len() != j || self.prior_sigma.len() != j {
            return err(format!("limits/prior need one row per joint ({j})"));
        }
        for (i, p) in self.parents.iter().enumerate() {
            match (i, p) {
                (0, None) => {}
                (0, Some(_)) => return err("joint 0 must be the root (parent -1)".into()),
                (_, None) => {
                    return err(format!(
                        "joint {i} ({}) has no parent; a model has exactly one root, joint 0",
                        self.joint_names[i]
                    ))
                }
                (_, Some(p)) if *p >= i => {
                    return err(format!(
                        "joint {i} has parent {p}; parents must precede their children (reorder the kintree)"
                    ))
                }
                _ => {}
            }
        }
        if self.weights.len() != v {
            return err(format!(
                "weights have {} rows for {} vertices",
                self.weights.len(),
                v
            ));
        }
        if self.shapedirs.len() != v * 3 * b {
            return err(format!(
                "shapedirs hold {} values, expected V·3·B = {}·3·{}",
                self.shapedirs.len(),
                v,
                b
            ));
        }
        if let Some(pd) = &self.posedirs {
            if pd.len() != v * 3 * 9 * (j - 1) {
                return err(format!(
                    "posedirs hold {} values, expected V·3·9(J-1) = {}",
                    pd.len(),
                    v * 3 * 9 * (j - 1)
                ));
            }
        }
        for (vi, ws) in self.weights.iter().enumerate() {
            let mut s = 0.0;
            for &(jj, w) in ws {
                if jj as usize >= j {
                    return err(format!(
                        "weights of vertex {vi} name joint {jj}, the model has {j} joints"
                    ));
                }
                if !w.is_finite() || w < -1e-6 {
                    return err(format!(
                        "weight {w} of vertex {vi} is not a finite non-negative number"
                    ));
                }
                s += w;
            }
            if (s - 1.0).abs() > 1e-3 {
                return err(format!(
                    "skinning weights of vertex {vi} sum to {s:.4}, not 1; normalise each row of `weights`"
                ));
            }
        }
        for (fi, f) in self.faces.iter().enumerate() {
            if f.iter().any(|&x| x as usize >= v) {
                return err(format!(
                    "face {fi} {f:?} names a vertex beyond the {v} vertices"
                ));
            }
        }
        if self.keypoint_names.len() != self.keypoints.len() {
            return err("keypoint names and sources differ in length".into());
        }
        for (k, s) in self.keypoints.iter().enumerate() {
            match s {
                KeypointSource::Joint(jj) if *jj >= j => {
                    return err(format!(
                        "keypoint {} maps to joint {jj}, the model has {j} joints",
                        self.keypoint_names[k]
                    ))
                }
                KeypointSource::Vertices(vs)
                    if vs.is_empty() || vs.iter().any(|&(x, _)| x as usize >= v) =>
                {
                    return err(format!(
                        "keypoint {} maps to no vertex or to a vertex beyond {v}",
                        self.keypoint_names[k]
                    ));
                }
                _ => {}
            }
        }
        let finite = self
            .v_template
            .iter()
            .all(|p| p.iter().all(|x| x.is_finite()))
            && self
                .joints_template
                .iter()
                .all(|p| p.iter().all(|x| x.is_finite()))
            && self.shapedirs.iter().all(|x| x.is_finite());
        if !finite {
            return err("template, joints or shapedirs contain NaN/inf".into());
        }
        Ok(())
    }

    /// Shaped vertices `v_template + shapedirs · β`.
    pub fn shaped_vertices(&self, betas: &[f64]) -> Vec<Vector3<f64>> {
        let b = self.num_betas;
        (0..self.num_vertices())
            .map(|v| {
                let mut p = self.v_template[v];
                for (c, pc) in p.iter_mut().enumerate() {
                    let row = &self.shapedirs[(v * 3 + c) * b..(v * 3 + c + 1) * b];
                    *pc += row.iter().zip(betas).map(|(a, x)| a * x).sum::<f64>();
                }
                p
            })
            .collect()
    }

    /// Rest joints `J(β)`.
    pub fn shaped_joints(&self, betas: &[f64]) -> Vec<Vector3<f64>> {
        let b = self.num_betas;
        (0..self.num_joints())
            .map(|j| {
                let mut p = self.joints_template[j];
                for (c, pc) in p.iter_mut().enumerate() {
                    let row = &self.joint_shapedirs[(j * 3 + c) * b..(j * 3 + c + 1) * b];
                    *pc += row.iter().zip(betas).map(|(a, x)| a * x).sum::<f64>();
                }
                p
            })
            .collect()
    }

    /// Precompute the rest quantities for `betas` (missing betas are 0).
    pub fn shaped(&self, betas: &[f64]) -> Shaped {
        let b = self.num_betas;
        let mut beta = vec![0.0; b];
        for (d, s) in beta.iter_mut().zip(betas) {
            *d = *s;
        }
        let joints = self.shaped_joints(&beta);
        let nj = self.num_joints();
        let mut local_t = vec![Vector3::zeros(); nj];
        let mut local_r = vec![Matrix3::identity(); nj];
        for j in 0..nj {
            match self.parents[j] {
                None => {
                    local_t[j] = joints[j];
                    local_r[j] = self.bind_rot[j];
                }
                Some(p) => {
                    local_t[j] = self.bind_rot[p].transpose() * (joints[j] - joints[p]);
                    local_r[j] = self.bind_rot[p].transpose() * self.bind_rot[j];
                }
            }
        }
        let mut anchors = Vec::with_capacity(self.num_keypoints());
        let mut anchor_dirs = Vec::with_capacity(self.num_keypoints());
        for src in &self.keypoints {
            match src {
                KeypointSource::Joint(j) => {
                    anchors.push(vec![Anchor {
                        joint: *j,
                        p: Vector3::zeros(),
                        w: 1.0,
                    }]);
                    anchor_dirs.push(vec![vec![0.0; 3 * b]]);
                }
                KeypointSource::Vertices(vs) => {
                    // Σ_v λ_v Σ_j W_vj (v - J_j)  grouped by joint.
                    let mut per: Vec<(usize, Vector3<f64>, f64, Vec<f64>)> = Vec::new();
                    for &(vi, lam) in vs {
                        let vi = vi as usize;
                        let mut vp = self.v_template[vi];
                        for (c, pc) in vp.iter_mut().enumerate() {
                            let row = &self.shapedirs[(vi * 3 + c) * b..(vi * 3 + c + 1) * b];
                            *pc += row.iter().zip(&beta).map(|(a, x)| a * x).sum::<f64>();
                        }
                        for &(jj, w) in &self.weights[vi] {
                            let jj = jj as usize;
                            let k = match per.iter().position(|e| e.0 == jj) {
                                Some(k) => k,
                                None => {
                                    per.push((jj, Vector3::zeros(), 0.0, vec![0.0; 3 * b]));
                                    per.len() - 1
                                }
                            };
                            let e = &mut per[k];
                            e.1 += lam * w * (vp - joints[jj]);
                            e.2 += lam * w;
                            for c in 0..3 {
                                for bi in 0..b {
                                    e.3[c * b + bi] += lam
                                        * w
                                        * (self.shapedirs[(vi * 3 + c) * b + bi]
                                            - self.joint_shapedirs[(jj * 3 + c) * b + bi]);
                                }
                            }
                        }
                    }
                    anchors.push(
                        per.iter()
                            .map(|e| Anchor {
                                joint: e.0,
                                p: e.1,
                                w: e.2,
                            })
                            .collect(),
                    );
                    anchor_dirs.push(per.into_iter().map(|e| e.3).collect());
                }
            }
        }
        Shaped {
            betas: beta,
            joints,
            local_t,
            local_r,
            anchors,
            anchor_dirs,
        }
    }

    /// World transforms for one frame.
    pub fn pose(&self, s: &Shaped, poses: &[Vector3<f64>], trans: &Vector3<f64>) -> Posed {
        let nj = self.num_joints();
        let mut rw = Vec::with_capacity(nj);
        let mut o = Vec::with_capacity(nj);
        let mut rs = Vec::with_capacity(nj);
        let mut rl = Vec::with_capacity(nj);
        for j in 0..nj {
            let r = rot::exp(&poses[j]);
            let (w, p) = match self.parents[j] {
                None => (s.local_r[j] * r, s.local_t[j] + trans),
                Some(pa) => {
                    let w: Matrix3<f64> = rw[pa] * s.local_r[j] * r;
                    let p = o[pa] + rw[pa] * s.local_t[j];
                    (w, p)
                }
            };
            rs.push(w * self.bind_rot[j].transpose());
            rw.push(w);
            o.push(p);
            rl.push(r);
        }
        Posed { rw, o, rs, rl }
    }

    /// Posed keypoints (K).
    pub fn keypoints_posed(&self, s: &Shaped, posed: &Posed) -> Vec<Vector3<f64>> {
        s.anchors
            .iter()
            .map(|an| {
                an.iter()
                    .map(|a| posed.rs[a.joint] * a.p + a.w * posed.o[a.joint])
                    .sum()
            })
            .collect()
    }

    /// Posed keypoints and their Jacobian, row-major `(3K) x n` with columns
    /// `[θ_0 (3), ..., θ_{J-1} (3), trans (3)]` and, when `shape` is set, `[β (B)]` after them.
    pub fn keypoints_jacobian(
        &self,
        s: &Shaped,
        posed: &Posed,
        poses: &[Vector3<f64>],
        shape: bool,
        jac: &mut Vec<f64>,
    ) -> Vec<Vector3<f64>> {
        let nj = self.num_joints();
        let b = if shape { self.num_betas } else { 0 };
        let n = 3 * nj + 3 + b;
        let k = self.num_keypoints();
        jac.clear();
        jac.resize(3 * k * n, 0.0);
        // World increment per unit axis-angle change: Rw[i] · J_r(θ_i).
        let wj: Vec<Matrix3<f64>> = (0..nj)
            .map(|i| posed.rw[i] * rot::right_jacobian(&poses[i]))
            .collect();
        // Shape derivative of joint world positions: do_j/dβ (3 x B per joint).
        let mut dob: Vec<f64> = Vec::new();
        if shape {
            dob.resize(nj * 3 * b, 0.0);
            for j in 0..nj {
                for bi in 0..b {
                    let dj = Vector3::from_fn(|c, _| self.joint_shapedirs[(j * 3 + c) * b + bi]);
                    let v = match self.parents[j] {
                        None => dj,
                        Some(p) => {
                            let dp =
                                Vector3::from_fn(|c, _| self.joint_shapedirs[(p * 3 + c) * b + bi]);
                            let op = Vector3::from_fn(|c, _| dob[(p * 3 + c) * b + bi]);
                            op + posed.rs[p] * (dj - dp)
                        }
                    };
                    for c in 0..3 {
                        dob[(j * 3 + c) * b + bi] = v[c];
                    }
                }
            }
        }
        let mut out = Vec::with_capacity(k);
        for (ki, an) in s.anchors.iter().enumerate() {
            let mut total = Vector3::zeros();
            for (ai, a) in an.iter().enumerate() {
                let c = posed.rs[a.joint] * a.p + a.w * posed.o[a.joint];
                total += c;
                let mut i = Some(a.joint);
                while let Some(ii) = i {
                    let d = c - a.w * posed.o[ii];
                    let m = -rot::skew(&d) * wj[ii];
                    for r in 0..3 {
                        let row = (3 * ki + r) * n;
                        for q in 0..3 {
                            jac[row + 3 * ii + q] += m[(r, q)];
                        }
                    }
                    i = self.parents[ii];
                }
                for r in 0..3 {
                    jac[(3 * ki + r) * n + 3 * nj + r] += a.w;
                }
                if shape {
                    let dirs = &s.anchor_dirs[ki][ai];
                    for bi in 0..b {
                        let dp = Vector3::new(dirs[bi], dirs[b + bi], dirs[2 * b + bi]);
                        let v = posed.rs[a.joint] * dp;
                        for r in 0..3 {
                            jac[(3 * ki + r) * n + 3 * nj + 3 + bi] +=
                                v[r] + a.w * dob[(a.joint * 3 + r) * b + bi];
                        }
                    }
                }
            }
            out.push(total);
        }
        out
    }

    /// Posed vertices (V) for one frame, with pose blend shapes when the model has them.
    pub fn vertices(
        &self,
        s: &Shaped,
        shaped_vertices: &[Vector3<f64>],
        posed: &Posed,
    ) -> Vec<Vector3<f64>> {
        let nj = self.num_joints();
        let feat: Option<Vec<f64>> = self.posedirs.as_ref().map(|_| {
            let mut f = Vec::with_capacity(9 * (nj - 1));
            for j in 1..nj {
                let r = posed.rl[j] - Matrix3::identity();
                for a in 0..3 {
                    for c in 0..3 {
                        f.push(r[(a, c)]);
                    }
                }
            }
            f
        });
        let np = 9 * (nj.saturating_sub(1));
        shaped_vertices
            .iter()
            .enumerate()
            .map(|(vi, v0)| {
                let mut vp = *v0;
                if let (Some(pd), Some(f)) = (&self.posedirs, &feat) {
                    for (c, pc) in vp.iter_mut().enumerate() {
                        let row = &pd[(vi * 3 + c) * np..(vi * 3 + c + 1) * np];
                        *pc += row.iter().zip(f).map(|(a, x)| a * x).sum::<f64>();
                    }
                }
                let mut out = Vector3::zeros();
                for &(j, w) in &self.weights[vi] {
                    let j = j as usize;
                    out += w * (posed.rs[j] * (vp - s.joints[j]) + posed.o[j]);
                }
                out
            })
            .collect()
    }

    /// Joints whose rotation moves at least one keypoint (the others keep their prior mean
    /// in keypoint fitting).
    pub fn active_joints(&self, s: &Shaped) -> Vec<bool> {
        let nj = self.num_joints();
        let mut act = vec![false; nj];
        for an in &s.anchors {
            for a in an {
                // The anchor's own joint moves it only when it is offset from the joint.
                if a.p.norm() > 1e-9 {
                    act[a.joint] = true;
                }
                let mut i = self.parents[a.joint];
                while let Some(ii) = i {
                    act[ii] = true;
                    i = self.parents[ii];
                }
            }
        }
        act
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::builtin;

    fn fd_check(model: &LbsModel, betas: &[f64], poses: &[Vector3<f64>], trans: Vector3<f64>) {
        let s = model.shaped(betas);
        let posed = model.pose(&s, poses, &trans);
        let mut jac = Vec::new();
        let kp = model.keypoints_jacobian(&s, &posed, poses, true, &mut jac);
        let nj = model.num_joints();
        let b = model.num_betas;
        let n = 3 * nj + 3 + b;
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for col in 0..n {
            let mut p2 = poses.to_vec();
            let mut t2 = trans;
            let mut b2 = betas.to_vec();
            if col < 3 * nj {
                p2[col / 3][col % 3] += h;
            } else if col < 3 * nj + 3 {
                t2[col - 3 * nj] += h;
            } else {
                b2[col - 3 * nj - 3] += h;
            }
            let s2 = model.shaped(&b2);
            let kp2 = model.keypoints_posed(&s2, &model.pose(&s2, &p2, &t2));
            for k in 0..kp.len() {
                for r in 0..3 {
                    let fd = (kp2[k][r] - kp[k][r]) / h;
                    let an = jac[(3 * k + r) * n + col];
                    worst = worst.max((fd - an).abs());
                }
            }
        }
        assert!(worst < 1e-5, "max |FD - analytic| = {worst}");
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let dog = builtin::dog();
        let nj = dog.num_joints();
        let poses: Vec<Vector3<f64>> = (0..nj)
            .map(|j| Vector3::new(0.1 * (j as f64).sin(), 0.2 * (j as f64 * 0.7).cos(), 0.15))
            .collect();
        let betas: Vec<f64> = (0..dog.num_betas).map(|i| 0.3 - 0.1 * i as f64).collect();
        fd_check(&dog, &betas, &poses, Vector3::new(0.5, -1.0, 0.2));
        let human = builtin::human();
        let nj = human.num_joints();
        let poses: Vec<Vector3<f64>> = (0..nj)
            .map(|j| Vector3::new(0.3 * (j as f64).cos(), -0.1, 0.2 * (j as f64).sin()))
            .collect();
        let betas = vec![0.5; human.num_betas];
        fd_check(&human, &betas, &poses, Vector3::new(0.0, 0.3, 0.0));
    }

    #[test]
    fn vertex_keypoints_skin_like_vertices() {
        // A keypoint defined on vertices equals the weighted sum of the posed vertices.
        let mut dog = builtin::dog();
        dog.keypoints[0] = KeypointSource::Vertices(vec![(10, 0.25), (500, 0.75)]);
        let nj = dog.num_joints();
        let poses: Vec<Vector3<f64>> = (0..nj)
            .map(|j| Vector3::new(0.05 * j as f64, 0.1, -0.2))
            .collect();
        let betas = vec![0.7; dog.num_betas];
        let s = dog.shaped(&betas);
        let posed = dog.pose(&s, &poses, &Vector3::new(1.0, 2.0, 0.0));
        let kp = dog.keypoints_posed(&s, &posed);
        let verts = dog.vertices(&s, &dog.shaped_vertices(&betas), &posed);
        let want = 0.25 * verts[10] + 0.75 * verts[500];
        assert!((kp[0] - want).norm() < 1e-12);
        fd_check(&dog, &betas, &poses, Vector3::new(1.0, 2.0, 0.0));
    }
}
