//! BVH export of the joint animation.
//!
//! Hierarchy: one `JOINT` per model joint (depth-first), `OFFSET` = the shaped bind offset
//! from the parent in the parent's bind frame (metres), `End Site` of length 0 at leaves.
//! The root has `Xposition Yposition Zposition Zrotation Yrotation Xrotation`, the other
//! joints `Zrotation Yrotation Xrotation` (degrees; local rotation = Rz·Ry·Rx =
//! bind rotation relative to the parent · exp(pose)). Axes are ipet's: z up (in Blender:
//! import with Forward = X, Up = Z). `Frame Time` = 1 / fps.

use crate::error::Result;
use crate::model::LbsModel;
use crate::rot;
use nalgebra::{Rotation3, Vector3};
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

/// BVH text of a sequence.
pub fn bvh_string(
    model: &LbsModel,
    betas: &[f64],
    poses: &[Vec<Vector3<f64>>],
    trans: &[Vector3<f64>],
    fps: f64,
) -> String {
    let s = model.shaped(betas);
    let nj = model.num_joints();
    let mut out = String::from("HIERARCHY\n");
    fn rec(model: &LbsModel, s: &crate::model::Shaped, j: usize, depth: usize, out: &mut String) {
        let ind = "  ".repeat(depth);
        let o = s.local_t[j];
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
            let _ = writeln!(out, "{ind}  End Site");
            let _ = writeln!(out, "{ind}  {{");
            let _ = writeln!(out, "{ind}    OFFSET 0.000000 0.000000 0.000000");
            let _ = writeln!(out, "{ind}  }}");
        }
        for k in kids {
            rec(model, s, k, depth + 1, out);
        }
        let _ = writeln!(out, "{ind}}}");
    }
    rec(model, &s, 0, 0, &mut out);
    let order = dfs_order(model);
    let _ = writeln!(
        out,
        "MOTION\nFrames: {}\nFrame Time: {:.8}",
        poses.len(),
        1.0 / fps
    );
    for (p, t) in poses.iter().zip(trans) {
        let root = s.local_t[0] + t;
        let mut line = format!("{:.6} {:.6} {:.6}", root.x, root.y, root.z);
        for &j in &order {
            if j >= nj {
                continue;
            }
            let r = s.local_r[j] * rot::exp(&p[j]);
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
) -> Result<()> {
    let text = bvh_string(model, betas, poses, trans, fps);
    ipet_core::fsutil::write_string_atomic(path, &text)?;
    Ok(())
}
