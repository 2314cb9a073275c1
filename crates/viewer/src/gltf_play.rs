//! glTF playback: a skinned, animated `.glb` as a [`MeshSeq`] in ipet's axes.
//!
//! **Axes.** glTF is y up (forward +z); ipet is z up. Every position is mapped by
//! `A = Rx(+90°)`: `(x, y, z)_gltf -> (x, -z, y)_ipet`. ipet's own glb (smal-fit) has a root
//! node `ipet_world` that applies `A⁻¹`, so its vertices come back exactly in ipet's world.
//!
//! **Skinning** (glTF 2.0 §3.7.3): for the first skinned mesh node, joint matrices
//! `J_k = G(joint_k) · IBM_k` (G the node's global matrix at that time, IBM the skin's inverse
//! bind matrix) and `v' = A · Σ_i w_i J_{j_i} v` over `JOINTS_0` / `WEIGHTS_0` (weights
//! renormalised to sum 1); the skinned mesh node's own transform is ignored, as the spec
//! says. Meshes without a skin keep their node transforms.
//!
//! **Animation.** The first animation (or the one named) is sampled at `fps` from 0 to its
//! last key: node translation / rotation / scale channels, `LINEAR` (rotations by slerp),
//! `STEP`, and `CUBICSPLINE` by its key values (tangents ignored); nodes without a channel
//! keep their rest TRS. A file with a skin but no animation plays its bind pose.

use crate::error::{Result, ViewerError};
use crate::mesh::MeshSeq;
use glam::{Mat4, Quat, Vec3};
use rayon::prelude::*;
use std::path::Path;

/// Most frames sampled from one animation (a 2-minute clip at 30 fps).
pub const MAX_FRAMES: usize = 3600;

/// glTF y-up -> ipet z-up.
pub fn y_up_to_z_up() -> Mat4 {
    Mat4::from_rotation_x(std::f32::consts::FRAC_PI_2)
}

/// One animated property of one node.
struct Track {
    node: usize,
    times: Vec<f32>,
    kind: Kind,
    step: bool,
}

enum Kind {
    T(Vec<Vec3>),
    R(Vec<Quat>),
    S(Vec<Vec3>),
}

/// Index of the key interval holding `t` and the blend in it.
fn locate(times: &[f32], t: f32) -> (usize, usize, f32) {
    let n = times.len();
    if n == 0 || t <= times[0] {
        return (0, 0, 0.0);
    }
    if t >= times[n - 1] {
        return (n - 1, n - 1, 0.0);
    }
    let i = times.partition_point(|&x| x <= t).saturating_sub(1);
    let j = (i + 1).min(n - 1);
    let span = (times[j] - times[i]).max(1e-9);
    (i, j, ((t - times[i]) / span).clamp(0.0, 1.0))
}

impl Track {
    fn apply(&self, t: f32, trs: &mut (Vec3, Quat, Vec3)) {
        let (i, j, u) = locate(&self.times, t);
        let u = if self.step { 0.0 } else { u };
        match &self.kind {
            Kind::T(v) => trs.0 = v[i].lerp(v[j], u),
            Kind::R(v) => trs.1 = v[i].slerp(v[j], u).normalize(),
            Kind::S(v) => trs.2 = v[i].lerp(v[j], u),
        }
    }
}

/// Load `p` and play its first animation (or `animation`, by name) at `fps`: a [`MeshSeq`]
/// with one frame per sample (one frame for a file without skin or animation).
pub fn load(p: &Path, fps: f64, animation: Option<&str>) -> Result<MeshSeq> {
    let (doc, buffers, _images) = gltf::import(p)
        .map_err(|e| ViewerError::input(p, format!("not a readable glTF file ({e})")))?;
    let data = |b: gltf::Buffer| buffers.get(b.index()).map(|d| &d.0[..]);
    let scene = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .ok_or_else(|| ViewerError::input(p, "glTF file has no scene"))?;
    let n_nodes = doc.nodes().count();
    // parents in scene order (a node reachable twice keeps its first parent)
    let mut parent: Vec<Option<usize>> = vec![None; n_nodes];
    let mut order: Vec<usize> = Vec::new();
    let mut seen = vec![false; n_nodes];
    let mut stack: Vec<(gltf::Node, Option<usize>)> =
        scene.nodes().map(|n| (n, None)).collect::<Vec<_>>();
    stack.reverse();
    while let Some((node, par)) = stack.pop() {
        let i = node.index();
        if seen[i] {
            continue;
        }
        seen[i] = true;
        parent[i] = par;
        order.push(i);
        let kids: Vec<_> = node.children().collect();
        for c in kids.into_iter().rev() {
            stack.push((c, Some(i)));
        }
    }
    let rest: Vec<(Vec3, Quat, Vec3)> = doc
        .nodes()
        .map(|n| {
            let (t, r, s) = n.transform().decomposed();
            (
                Vec3::from(t),
                Quat::from_array(r).normalize(),
                Vec3::from(s),
            )
        })
        .collect();
    let globals = |trs: &[(Vec3, Quat, Vec3)]| -> Vec<Mat4> {
        let mut g = vec![Mat4::IDENTITY; n_nodes];
        for &i in &order {
            let (t, r, s) = trs[i];
            let local = Mat4::from_scale_rotation_translation(s, r, t);
            g[i] = match parent[i] {
                Some(pi) => g[pi] * local,
                None => local,
            };
        }
        g
    };
    // meshes: skinned ones (vertices, joints, weights, skin) and static ones (world verts)
    let a = y_up_to_z_up();
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let mut static_pos: Vec<[f32; 3]> = Vec::new();
    struct Skinned {
        base: usize,
        verts: Vec<Vec3>,
        joints: Vec<[u16; 4]>,
        weights: Vec<[f32; 4]>,
        skin_joints: Vec<usize>,
        ibm: Vec<Mat4>,
    }
    let mut skinned: Vec<Skinned> = Vec::new();
    let g0 = globals(&rest);
    for &ni in &order {
        let Some(node) = doc.nodes().nth(ni) else {
            continue;
        };
        let Some(mesh) = node.mesh() else {
            continue;
        };
        let skin = node.skin();
        for prim in mesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            let r = prim.reader(data);
            let Some(pos) = r.read_positions() else {
                continue;
            };
            let pts: Vec<Vec3> = pos.map(Vec3::from).collect();
            let base = static_pos.len();
            let n = pts.len() as u32;
            match r.read_indices() {
                Some(ix) => {
                    let ix: Vec<u32> = ix.into_u32().collect();
                    for c in ix.chunks_exact(3) {
                        if c.iter().all(|&k| k < n) {
                            faces.push([
                                base as u32 + c[0],
                                base as u32 + c[1],
                                base as u32 + c[2],
                            ]);
                        }
                    }
                }
                None => {
                    for i in (0..n.saturating_sub(2)).step_by(3) {
                        let b = base as u32;
                        faces.push([b + i, b + i + 1, b + i + 2]);
                    }
                }
            }
            let sk = skin.as_ref().and_then(|s| {
                let j = r.read_joints(0)?.into_u16().collect::<Vec<_>>();
                let w = r.read_weights(0)?.into_f32().collect::<Vec<_>>();
                (j.len() == pts.len() && w.len() == pts.len()).then_some((s.clone(), j, w))
            });
            match sk {
                Some((s, joints, weights)) => {
                    let skin_joints: Vec<usize> = s.joints().map(|j| j.index()).collect();
                    let ibm: Vec<Mat4> = match s.reader(data).read_inverse_bind_matrices() {
                        Some(m) => m.map(|c| Mat4::from_cols_array_2d(&c)).collect(),
                        None => vec![Mat4::IDENTITY; skin_joints.len()],
                    };
                    if ibm.len() != skin_joints.len()
                        || joints
                            .iter()
                            .any(|q| q.iter().any(|&k| usize::from(k) >= skin_joints.len()))
                    {
                        return Err(ViewerError::input(
                            p,
                            format!(
                                "skin `{}`: {} inverse bind matrices for {} joints, or a vertex names a joint the skin lacks; re-export the file",
                                s.name().unwrap_or("?"),
                                ibm.len(),
                                skin_joints.len()
                            ),
                        ));
                    }
                    static_pos.extend(pts.iter().map(|_| [0.0f32; 3]));
                    skinned.push(Skinned {
                        base,
                        verts: pts,
                        joints,
                        weights,
                        skin_joints,
                        ibm,
                    });
                }
                None => {
                    let m = a * g0[ni];
                    static_pos.extend(pts.iter().map(|q| m.transform_point3(*q).to_array()));
                }
            }
        }
    }
    if faces.is_empty() {
        return Err(ViewerError::input(p, "glTF file has no triangle mesh"));
    }
    // the animation
    let anim = match animation {
        Some(name) => Some(
            doc.animations()
                .find(|x| x.name() == Some(name))
                .ok_or_else(|| {
                    let names: Vec<String> = doc
                        .animations()
                        .enumerate()
                        .map(|(i, x)| x.name().map_or(format!("#{i}"), str::to_string))
                        .collect();
                    ViewerError::input(
                        p,
                        format!("no animation `{name}` (it has: {})", names.join(", ")),
                    )
                })?,
        ),
        None => doc.animations().next(),
    };
    let mut tracks = Vec::new();
    if let Some(anim) = &anim {
        for ch in anim.channels() {
            let rd = ch.reader(data);
            let Some(times) = rd.read_inputs().map(|t| t.collect::<Vec<f32>>()) else {
                continue;
            };
            let interp = ch.sampler().interpolation();
            let cubic = interp == gltf::animation::Interpolation::CubicSpline;
            // CUBICSPLINE stores (in-tangent, value, out-tangent) per key: keep the values
            let pick = |v: Vec<Vec3>| -> Vec<Vec3> {
                if cubic {
                    v.chunks_exact(3).map(|c| c[1]).collect()
                } else {
                    v
                }
            };
            use gltf::animation::util::ReadOutputs;
            let kind = match rd.read_outputs() {
                Some(ReadOutputs::Translations(v)) => Kind::T(pick(v.map(Vec3::from).collect())),
                Some(ReadOutputs::Scales(v)) => Kind::S(pick(v.map(Vec3::from).collect())),
                Some(ReadOutputs::Rotations(v)) => {
                    let q: Vec<Quat> = v
                        .into_f32()
                        .map(|r| Quat::from_array(r).normalize())
                        .collect();
                    Kind::R(if cubic {
                        q.chunks_exact(3).map(|c| c[1]).collect()
                    } else {
                        q
                    })
                }
                _ => continue, // morph weights are not played
            };
            let n = match &kind {
                Kind::T(v) | Kind::S(v) => v.len(),
                Kind::R(v) => v.len(),
            };
            if n != times.len() || n == 0 {
                return Err(ViewerError::input(
                    p,
                    format!(
                        "animation channel on node {}: {} keys but {n} values; re-export the file",
                        ch.target().node().index(),
                        times.len()
                    ),
                ));
            }
            tracks.push(Track {
                node: ch.target().node().index(),
                times,
                kind,
                step: interp == gltf::animation::Interpolation::Step,
            });
        }
    }
    let end = tracks
        .iter()
        .filter_map(|t| t.times.last().copied())
        .fold(0.0f32, f32::max);
    let frames = if skinned.is_empty() || tracks.is_empty() {
        1
    } else {
        ((f64::from(end) * fps).round() as usize + 1).clamp(1, MAX_FRAMES)
    };
    let verts = static_pos.len();
    let mut positions = Vec::with_capacity(frames * verts);
    for f in 0..frames {
        let t = (f as f64 / fps) as f32;
        let mut trs = rest.clone();
        for tr in &tracks {
            if let Some(x) = trs.get_mut(tr.node) {
                tr.apply(t, x);
            }
        }
        let g = globals(&trs);
        let mut frame = static_pos.clone();
        for s in &skinned {
            let jm: Vec<Mat4> = s
                .skin_joints
                .iter()
                .zip(&s.ibm)
                .map(|(&j, ibm)| a * g[j] * *ibm)
                .collect();
            let out: Vec<[f32; 3]> = s
                .verts
                .par_iter()
                .zip(s.joints.par_iter().zip(s.weights.par_iter()))
                .map(|(v, (j, w))| {
                    let sum: f32 = w.iter().sum();
                    let k = if sum > 1e-6 { 1.0 / sum } else { 0.0 };
                    let mut acc = Vec3::ZERO;
                    for i in 0..4 {
                        if w[i] > 0.0 {
                            acc += jm[usize::from(j[i])].transform_point3(*v) * (w[i] * k);
                        }
                    }
                    if sum <= 1e-6 {
                        acc = a.transform_point3(*v);
                    }
                    acc.to_array()
                })
                .collect();
            frame[s.base..s.base + out.len()].copy_from_slice(&out);
        }
        positions.extend(frame);
    }
    Ok(MeshSeq {
        frames,
        verts,
        positions,
        faces,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_located_and_clamped() {
        let t = [0.0, 1.0, 3.0];
        assert_eq!(locate(&t, -1.0), (0, 0, 0.0));
        assert_eq!(locate(&t, 0.5), (0, 1, 0.5));
        assert_eq!(locate(&t, 2.0), (1, 2, 0.5));
        assert_eq!(locate(&t, 9.0), (2, 2, 0.0));
        // y up -> z up: glTF's up (0, 1, 0) is ipet's (0, 0, 1), glTF forward +z is ipet -y
        let a = y_up_to_z_up();
        assert!((a.transform_point3(Vec3::Y) - Vec3::Z).length() < 1e-6);
        assert!((a.transform_point3(Vec3::Z) + Vec3::Y).length() < 1e-6);
    }
}
