//! BVH export of the joint animation.
//!
//! Hierarchy: one `JOINT` per model joint (depth-first), `OFFSET` = the shaped bind offset
//! from the parent in the parent's bind frame, an `End Site` at each leaf half the length of
//! the leaf's own bone, along it (so a viewer draws the last bone). The root has `Xposition
//! Yposition Zposition Zrotation Yrotation Xrotation`, the other joints `Zrotation Yrotation
//! Xrotation` (degrees; local rotation = Rz·Ry·Rx = bind rotation relative to the parent ·
//! exp(pose)). `Frame Time` = 1 / fps.
//!
//! Axes and units ([`BvhOptions`]): by default ipet's own, z up (x forward, y left) in metres
//! (Blender: import with Forward = X, Up = Z). `up = Y` writes the y-up convention Blender's
//! and MotionBuilder's importers assume (forward -z, left -x): every offset and position is
//! `C x` and every rotation `C R Cᵀ` with the rotation `C` taking (x, y, z) to (-y, z, -x), so
//! the whole animation is the same motion seen in the other axes. `scale` multiplies lengths
//! (100: centimetres, MotionBuilder's unit).

use crate::error::Result;
use crate::model::LbsModel;
use crate::rot;
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// Euler angles (z, y, x) in radians with `R = Rz(z) Ry(y) Rx(x)`.
pub fn euler_zyx(r: &nalgebra::Matrix3<f64>) -> (f64, f64, f64) {
    let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(*r).euler_angles();
    (yaw, pitch, roll)
}

/// Depth-first joint order (the order of the BVH channels).
pub fn dfs_order(model: &LbsModel) -> Vec<usize> {
    let mut out = Vec::new();
    let mut stack = vec![0usize];
    while let Some(j) = stack.pop() {
        out.push(j);
        let mut kids: Vec<usize> = (0..model.num_joints())
            .filter(|&k| model.parents[k] == Some(j))
            .collect();
        kids.reverse();
        stack.extend(kids);
    }
    out
}

/// The up axis of a BVH file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BvhUp {
    /// ipet's axes: z up, x forward, y left.
    #[default]
    Z,
    /// y up, forward -z, left -x (Blender's and MotionBuilder's BVH importers).
    Y,
}

/// Axes and units of a BVH export (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BvhOptions {
    /// Up axis.
    pub up: BvhUp,
    /// Length unit per metre (1 = m, 100 = cm).
    pub scale: f64,
}

impl Default for BvhOptions {
    fn default() -> Self {
        Self {
            up: BvhUp::Z,
            scale: 1.0,
        }
    }
}

impl BvhOptions {
    /// The change of axes `C` (identity for z up).
    pub fn axes(&self) -> Matrix3<f64> {
        match self.up {
            BvhUp::Z => Matrix3::identity(),
            BvhUp::Y => Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0),
        }
    }
}

/// BVH text of a sequence in ipet's axes and metres.
pub fn bvh_string(
    model: &LbsModel,
    betas: &[f64],
    poses: &[Vec<Vector3<f64>>],
    trans: &[Vector3<f64>],
    fps: f64,
) -> String {
    bvh_string_with(model, betas, poses, trans, fps, &BvhOptions::default())
}

/// BVH text of a sequence with the axes and units of `opts`.
pub fn bvh_string_with(
    model: &LbsModel,
    betas: &[f64],
    poses: &[Vec<Vector3<f64>>],
    trans: &[Vector3<f64>],
    fps: f64,
    opts: &BvhOptions,
) -> String {
    let s = model.shaped(betas);
    let nj = model.num_joints();
    let c = opts.axes();
    let k = opts.scale;
    let mut out = String::from("HIERARCHY\n");
    #[allow(clippy::too_many_arguments)]
    fn rec(
        model: &LbsModel,
        s: &crate::model::Shaped,
        c: &Matrix3<f64>,
        k: f64,
        j: usize,
        depth: usize,
        out: &mut String,
    ) {
        let ind = "  ".repeat(depth);
        let o = c * s.local_t[j] * k;
        if j == 0 {
            let _ = writeln!(out, "ROOT {}", model.joint_names[j]);
        } else {
            let _ = writeln!(out, "{ind}JOINT {}", model.joint_names[j]);
        }
        let _ = writeln!(out, "{ind}{{");
        let _ = writeln!(out, "{ind}  OFFSET {:.6} {:.6} {:.6}", o.x, o.y, o.z);
        if j == 0 {
            let _ = writeln!(
                out,
                "{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
            );
        } else {
            let _ = writeln!(out, "{ind}  CHANNELS 3 Zrotation Yrotation Xrotation");
        }
        let kids: Vec<usize> = (0..model.num_joints())
            .filter(|&k| model.parents[k] == Some(j))
            .collect();
        if kids.is_empty() {
            // half the leaf's own bone, continued in its direction, in the leaf's bind frame
            let e = c * (s.local_r[j].transpose() * s.local_t[j] * 0.5) * k;
            let _ = writeln!(out, "{ind}  End Site");
            let _ = writeln!(out, "{ind}  {{");
            let _ = writeln!(out, "{ind}    OFFSET {:.6} {:.6} {:.6}", e.x, e.y, e.z);
            let _ = writeln!(out, "{ind}  }}");
        }
        for kid in kids {
            rec(model, s, c, k, kid, depth + 1, out);
        }
        let _ = writeln!(out, "{ind}}}");
    }
    rec(model, &s, &c, k, 0, 0, &mut out);
    let order = dfs_order(model);
    let _ = writeln!(
        out,
        "MOTION\nFrames: {}\nFrame Time: {:.8}",
        poses.len(),
        1.0 / fps
    );
    for (p, t) in poses.iter().zip(trans) {
        let root = c * (s.local_t[0] + t) * k;
        let mut line = format!("{:.6} {:.6} {:.6}", root.x, root.y, root.z);
        for &j in &order {
            if j >= nj {
                continue;
            }
            let r = c * s.local_r[j] * rot::exp(&p[j]) * c.transpose();
            let (z, y, x) = euler_zyx(&r);
            let _ = write!(
                line,
                " {:.6} {:.6} {:.6}",
                z.to_degrees(),
                y.to_degrees(),
                x.to_degrees()
            );
        }
        out.push_str(&line);
        out.push('\n');
    }
    out
}

/// Write the BVH atomically.
pub fn write_bvh(
    path: &Path,
    model: &LbsModel,
    betas: &[f64],
    poses: &[Vec<Vector3<f64>>],
    trans: &[Vector3<f64>],
    fps: f64,
    opts: &BvhOptions,
) -> Result<()> {
    let text = bvh_string_with(model, betas, poses, trans, fps, opts);
    ipet_core::fsutil::write_string_atomic(path, &text)?;
    Ok(())
}
