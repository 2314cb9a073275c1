//! glTF skins: read a skinned `.glb` as an [`LbsModel`], and write a fitted sequence as a
//! binary glTF (skinned mesh + one animation clip at the sequence fps).
//!
//! ## Reading ([`load_glb`])
//! The first skin of the file: its joints (reordered so parents come first; unweighted
//! single-child joints above the first branching or weighted joint are folded into the bind
//! pose, so the root is the first joint that moves the mesh), inverse bind matrices
//! (rotation + translation; scaled binds are rejected), `JOINTS_0`/`WEIGHTS_0` of every
//! primitive of the skinned mesh. Units are the file's (glTF: metres). Shape: β0 scales the
//! whole model about the root, β(1+b) lengthens bone `b` (joint b+1 to its parent) by that
//! fraction, moving the joints and the vertices skinned to its subtree. No keypoint map: give
//! one with [`crate::keymap`].
//!
//! ## Writing ([`write_glb`])
//! Node 0 `ipet_world` turns ipet's z-up world into glTF's y-up; under it one node per
//! joint (bind translation and rotation, animated rotations, animated root translation) and
//! the skinned mesh (shaped rest vertices, normals, four strongest weights per vertex).
//! Pose blend shapes are not exported. Opens in Blender and three.js.

use crate::error::{FitError, Result};
use crate::model::{LbsModel, Shaped};
use crate::rot;
use nalgebra::{Matrix3, Matrix4, Vector3};
use serde_json::{json, Value};
use std::path::Path;

fn gerr(path: &Path, m: impl Into<String>) -> FitError {
    FitError::Gltf {
        path: path.to_path_buf(),
        message: m.into(),
    }
}

/// Local matrix of a glTF node (TRS or matrix).
pub fn node_matrix(t: [f32; 3], r: [f32; 4], s: [f32; 3]) -> Matrix4<f64> {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        r[3] as f64,
        r[0] as f64,
        r[1] as f64,
        r[2] as f64,
    ));
    let mut m = Matrix4::identity();
    let rm = q.to_rotation_matrix().into_inner();
    for i in 0..3 {
        for j in 0..3 {
            m[(i, j)] = rm[(i, j)] * s[j] as f64;
        }
        m[(i, 3)] = t[i] as f64;
    }
    m
}

/// Load the first skin of a `.glb` file as a model.
pub fn load_glb(path: &Path) -> Result<LbsModel> {
    let bytes = std::fs::read(path).map_err(|e| gerr(path, e.to_string()))?;
    load_glb_bytes(&bytes, path)
}

/// [`load_glb`] from bytes; `path` names the source in errors.
pub fn load_glb_bytes(bytes: &[u8], path: &Path) -> Result<LbsModel> {
    let g = ::gltf::Gltf::from_slice(bytes)
        .map_err(|e| gerr(path, format!("not a readable glTF/GLB file ({e})")))?;
    let blob = g.blob.as_deref();
    let doc = &g.document;
    let get = |b: ::gltf::Buffer| -> Option<&[u8]> {
        match b.source() {
            ::gltf::buffer::Source::Bin => blob,
            _ => None,
        }
    };
    let skin = doc
        .skins()
        .next()
        .ok_or_else(|| gerr(path, "has no skin; export the model with its armature"))?;
    let mesh_node = doc
        .nodes()
        .find(|n| n.skin().map(|s| s.index()) == Some(skin.index()) && n.mesh().is_some())
        .ok_or_else(|| gerr(path, "no mesh node uses the skin"))?;
    let Some(mesh) = mesh_node.mesh() else {
        return Err(gerr(path, "no mesh node uses the skin"));
    };
    let skin_joints: Vec<usize> = skin.joints().map(|n| n.index()).collect();
    let ibms: Vec<[[f32; 4]; 4]> = skin
        .reader(get)
        .read_inverse_bind_matrices()
        .map(|it| it.collect())
        .unwrap_or_else(|| {
            vec![
                [
                    [1.0, 0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0, 0.0],
                    [0.0, 0.0, 0.0, 1.0]
                ];
                skin_joints.len()
            ]
        });
    if ibms.len() != skin_joints.len() {
        return Err(gerr(
            path,
            "inverse bind matrices and joints differ in count",
        ));
    }
    // Node parents.
    let mut node_parent = vec![None; doc.nodes().len()];
    for n in doc.nodes() {
        for c in n.children() {
            node_parent[c.index()] = Some(n.index());
        }
    }
    let nsk = skin_joints.len();
    let skin_parent: Vec<Option<usize>> = skin_joints
        .iter()
        .map(|&n| {
            let mut p = node_parent[n];
            while let Some(pp) = p {
                if let Some(k) = skin_joints.iter().position(|&x| x == pp) {
                    return Some(k);
                }
                p = node_parent[pp];
            }
            None
        })
        .collect();
    // Geometry.
    let mut verts: Vec<Vector3<f64>> = Vec::new();
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let mut wts: Vec<Vec<(usize, f64)>> = Vec::new();
    for prim in mesh.primitives() {
        let r = prim.reader(get);
        let base = verts.len() as u32;
        let pos: Vec<[f32; 3]> = r
            .read_positions()
            .ok_or_else(|| gerr(path, "a primitive has no POSITION"))?
            .collect();
        let js: Vec<[u16; 4]> = r
            .read_joints(0)
            .ok_or_else(|| gerr(path, "a primitive has no JOINTS_0"))?
            .into_u16()
            .collect();
        let ws: Vec<[f32; 4]> = r
            .read_weights(0)
            .ok_or_else(|| gerr(path, "a primitive has no WEIGHTS_0"))?
            .into_f32()
            .collect();
        if js.len() != pos.len() || ws.len() != pos.len() {
            return Err(gerr(
                path,
                "POSITION, JOINTS_0 and WEIGHTS_0 differ in count",
            ));
        }
        for ((p, j), w) in pos.iter().zip(&js).zip(&ws) {
            verts.push(Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            let mut row: Vec<(usize, f64)> = Vec::new();
            for k in 0..4 {
                if w[k] > 0.0 {
                    if j[k] as usize >= nsk {
                        return Err(gerr(
                            path,
                            format!("JOINTS_0 names joint {} of a {nsk}-joint skin", j[k]),
                        ));
                    }
                    match row.iter_mut().find(|e| e.0 == j[k] as usize) {
                        Some(e) => e.1 += w[k] as f64,
                        None => row.push((j[k] as usize, w[k] as f64)),
                    }
                }
            }
            wts.push(row);
        }
        match r.read_indices() {
            Some(ix) => {
                let ix: Vec<u32> = ix.into_u32().collect();
                for t in ix.chunks_exact(3) {
                    faces.push([base + t[0], base + t[1], base + t[2]]);
                }
            }
            None => {
                let n = pos.len() as u32;
                for t in 0..n / 3 {
                    faces.push([base + 3 * t, base + 3 * t + 1, base + 3 * t + 2]);
                }
            }
        }
    }
    // Fold unweighted single-child roots.
    let weighted: Vec<bool> = (0..nsk)
        .map(|k| wts.iter().any(|r| r.iter().any(|e| e.0 == k && e.1 > 0.0)))
        .collect();
    let roots: Vec<usize> = (0..nsk).filter(|&k| skin_parent[k].is_none()).collect();
    if roots.len() != 1 {
        return Err(gerr(
            path,
            format!("the skin has {} root joints; ipet needs one", roots.len()),
        ));
    }
    let mut keep = vec![true; nsk];
    let mut root = roots[0];
    loop {
        let kids: Vec<usize> = (0..nsk).filter(|&k| skin_parent[k] == Some(root)).collect();
        if kids.len() == 1 && !weighted[root] {
            keep[root] = false;
            root = kids[0];
        } else {
            break;
        }
    }
    // Topological order from the new root.
    let mut order = Vec::new();
    let mut stack = vec![root];
    while let Some(k) = stack.pop() {
        order.push(k);
        let mut kids: Vec<usize> = (0..nsk).filter(|&c| skin_parent[c] == Some(k)).collect();
        kids.reverse();
        stack.extend(kids);
    }
    let mut new_index = vec![usize::MAX; nsk];
    for (i, &k) in order.iter().enumerate() {
        new_index[k] = i;
    }
    let nj = order.len();
    let mut bind_rot = Vec::with_capacity(nj);
    let mut joints = Vec::with_capacity(nj);
    for &k in &order {
        let m = ibms[k];
        let ibm = Matrix4::from_fn(|r, c| m[c][r] as f64);
        let b = ibm.try_inverse().ok_or_else(|| {
            gerr(
                path,
                format!("inverse bind matrix of joint {k} is singular"),
            )
        })?;
        let r: Matrix3<f64> = b.fixed_view::<3, 3>(0, 0).into_owned();
        if !(((r.transpose() * r) - Matrix3::identity()).norm() <= 1e-3 && r.determinant() > 0.0) {
            return Err(gerr(
                path,
                format!("joint {k}: scaled or mirrored bind matrices are not supported; apply the scale in the exporter"),
            ));
        }
        // Re-orthonormalise.
        let q = ipet_core::rotation::nearest_rotation(&r).ok_or_else(|| {
            gerr(
                path,
                format!("joint {k}: the bind matrix is not a rotation"),
            )
        })?;
        bind_rot.push(q.into_inner());
        joints.push(Vector3::new(b[(0, 3)], b[(1, 3)], b[(2, 3)]));
    }
    let parents: Vec<Option<usize>> = order
        .iter()
        .map(|&k| skin_parent[k].filter(|&p| keep[p]).map(|p| new_index[p]))
        .collect();
    let mut weights: Vec<Vec<(u32, f64)>> = Vec::with_capacity(verts.len());
    for (vi, row) in wts.iter().enumerate() {
        let mut out: Vec<(u32, f64)> = Vec::new();
        for &(k, w) in row {
            if !keep[k] || new_index[k] == usize::MAX {
                return Err(gerr(
                    path,
                    format!("vertex {vi} is weighted to a folded joint"),
                ));
            }
            out.push((new_index[k] as u32, w));
        }
        let s: f64 = out.iter().map(|e| e.1).sum();
        if s > 0.0 && (s - 1.0).abs() < 0.01 {
            for e in out.iter_mut() {
                e.1 /= s;
            }
        }
        weights.push(out);
    }
    // Shape: global scale + per-bone length.
    let nv = verts.len();
    let nb = nj;
    let mut subtree = vec![vec![false; nj]; nj];
    for j in 0..nj {
        let mut a = Some(j);
        while let Some(x) = a {
            subtree[x][j] = true;
            a = parents[x];
        }
    }
    let mut shapedirs = vec![0.0; nv * 3 * nb];
    let mut joint_shapedirs = vec![0.0; nj * 3 * nb];
    for (vi, v) in verts.iter().enumerate() {
        let d = v - joints[0];
        for c in 0..3 {
            shapedirs[(vi * 3 + c) * nb] = d[c];
        }
    }
    for j in 0..nj {
        let d = joints[j] - joints[0];
        for c in 0..3 {
            joint_shapedirs[(j * 3 + c) * nb] = d[c];
        }
    }
    for b in 1..nj {
        let Some(p) = parents[b] else { continue };
        let bone = joints[b] - joints[p];
        for j in 0..nj {
            if subtree[b][j] {
                for c in 0..3 {
                    joint_shapedirs[(j * 3 + c) * nb + b] = bone[c];
                }
            }
        }
        for (vi, row) in weights.iter().enumerate() {
            let s: f64 = row
                .iter()
                .filter(|e| subtree[b][e.0 as usize])
                .map(|e| e.1)
                .sum();
            if s != 0.0 {
                for c in 0..3 {
                    shapedirs[(vi * 3 + c) * nb + b] = s * bone[c];
                }
            }
        }
    }
    let names: Vec<String> = order
        .iter()
        .map(|&k| {
            doc.nodes()
                .nth(skin_joints[k])
                .and_then(|n| n.name().map(str::to_string))
                .unwrap_or_else(|| format!("joint_{k}"))
        })
        .collect();
    let mut limits = vec![[(-std::f64::consts::PI, std::f64::consts::PI); 3]; nj];
    limits[0] = [(-1e9, 1e9); 3];
    let mut prior_sigma = vec![0.6; nj];
    prior_sigma[0] = f64::INFINITY;
    let model = LbsModel {
        name: path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        joint_names: names,
        parents,
        v_template: verts,
        faces,
        num_betas: nb,
        shapedirs,
        posedirs: None,
        j_regressor: None,
        joints_template: joints,
        joint_shapedirs,
        bind_rot,
        weights,
        keypoint_names: Vec::new(),
        keypoints: Vec::new(),
        limits,
        prior_sigma,
    };
    model.validate(&path.display().to_string())?;
    Ok(model)
}

/// Rotation of ipet's z-up world into glTF's y-up world: (x, y, z) -> (x, z, -y).
pub fn z_up_to_y_up() -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0)
}

struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    fn push(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.data.len().is_multiple_of(4) {
            self.data.push(0);
        }
        let off = self.data.len();
        self.data.extend_from_slice(bytes);
        let mut v = json!({"buffer": 0, "byteOffset": off, "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.views.push(v);
        self.views.len() - 1
    }
    fn accessor(&mut self, view: usize, ctype: u32, count: usize, ty: &str, extra: Value) -> usize {
        let mut a = json!({"bufferView": view, "componentType": ctype, "count": count, "type": ty});
        if let (Some(obj), Value::Object(e)) = (a.as_object_mut(), extra) {
            obj.extend(e);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }
    fn f32s(&mut self, v: &[f32], ty: &str, target: Option<u32>, minmax: bool) -> usize {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.push(&bytes, target);
        let n = match ty {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            "MAT4" => 16,
            _ => 1,
        };
        let extra = if minmax {
            let mut mn = vec![f32::INFINITY; n];
            let mut mx = vec![f32::NEG_INFINITY; n];
            for c in v.chunks_exact(n) {
                for i in 0..n {
                    mn[i] = mn[i].min(c[i]);
                    mx[i] = mx[i].max(c[i]);
                }
            }
            json!({"min": mn, "max": mx})
        } else {
            json!({})
        };
        self.accessor(view, 5126, v.len() / n, ty, extra)
    }
}

/// Vertex normals (area-weighted face normals).
fn normals(v: &[Vector3<f64>], faces: &[[u32; 3]]) -> Vec<Vector3<f64>> {
    let mut n = vec![Vector3::zeros(); v.len()];
    for f in faces {
        let (a, b, c) = (v[f[0] as usize], v[f[1] as usize], v[f[2] as usize]);
        let fn_ = (b - a).cross(&(c - a));
        for &i in f {
            n[i as usize] += fn_;
        }
    }
    n.into_iter()
        .map(|x| {
            let l = x.norm();
            if l > 0.0 {
                x / l
            } else {
                Vector3::z()
            }
        })
        .collect()
}

/// Write a fitted sequence as a binary glTF: `poses` (F x J axis-angle), `trans` (F), at `fps`.
pub fn write_glb(
    path: &Path,
    model: &LbsModel,
    betas: &[f64],
    poses: &[Vec<Vector3<f64>>],
    trans: &[Vector3<f64>],
    fps: f64,
) -> Result<()> {
    let nj = model.num_joints();
    let f = poses.len();
    if trans.len() != f || poses.iter().any(|p| p.len() != nj) || f == 0 {
        return Err(gerr(
            path,
            format!("need F >= 1 frames of {nj} joint rotations and F translations"),
        ));
    }
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(gerr(path, format!("fps {fps} must be positive")));
    }
    let s: Shaped = model.shaped(betas);
    let verts = model.shaped_vertices(&s.betas);
    let mut bin = Bin {
        data: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    };
    let pos: Vec<f32> = verts
        .iter()
        .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect();
    let a_pos = bin.f32s(&pos, "VEC3", Some(34962), true);
    let nrm: Vec<f32> = normals(&verts, &model.faces)
        .iter()
        .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect();
    let a_nrm = bin.f32s(&nrm, "VEC3", Some(34962), false);
    let mut jbytes: Vec<u8> = Vec::with_capacity(verts.len() * 8);
    let mut wv: Vec<f32> = Vec::with_capacity(verts.len() * 4);
    for row in &model.weights {
        let mut r = row.clone();
        r.sort_by(|a, b| b.1.total_cmp(&a.1));
        r.truncate(4);
        let sum: f64 = r.iter().map(|e| e.1).sum();
        for k in 0..4 {
            let (j, w) = r.get(k).copied().unwrap_or((0, 0.0));
            jbytes.extend_from_slice(&(j as u16).to_le_bytes());
            wv.push(if sum > 0.0 { (w / sum) as f32 } else { 0.0 });
        }
    }
    let vj = bin.push(&jbytes, Some(34962));
    let a_j = bin.accessor(vj, 5123, verts.len(), "VEC4", json!({}));
    let a_w = bin.f32s(&wv, "VEC4", Some(34962), false);
    let idx: Vec<u8> = model
        .faces
        .iter()
        .flat_map(|t| t.iter().flat_map(|i| i.to_le_bytes()))
        .collect();
    let vi = bin.push(&idx, Some(34963));
    let a_idx = bin.accessor(vi, 5125, model.faces.len() * 3, "SCALAR", json!({}));
    // Inverse bind matrices (column-major): B_j^-1 = [Rb^T, -Rb^T J].
    let mut ibm: Vec<f32> = Vec::with_capacity(16 * nj);
    for j in 0..nj {
        let rt = model.bind_rot[j].transpose();
        let t = -(rt * s.joints[j]);
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
        for i in 0..3 {
            m[(i, 3)] = t[i];
        }
        for c in 0..4 {
            for r in 0..4 {
                ibm.push(m[(r, c)] as f32);
            }
        }
    }
    let a_ibm = bin.f32s(&ibm, "MAT4", None, false);
    // Animation.
    let times: Vec<f32> = (0..f).map(|i| (i as f64 / fps) as f32).collect();
    let a_time = bin.f32s(&times, "SCALAR", None, true);
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    for j in 0..nj {
        let mut q: Vec<f32> = Vec::with_capacity(4 * f);
        let mut prev: Option<[f64; 4]> = None;
        for p in poses {
            let mut x = rot::quat_xyzw(&(s.local_r[j] * rot::exp(&p[j])));
            // Keep consecutive quaternions in the same hemisphere for interpolation.
            if let Some(pv) = prev {
                let dot: f64 = (0..4).map(|i| pv[i] * x[i]).sum();
                if dot < 0.0 {
                    for v in x.iter_mut() {
                        *v = -*v;
                    }
                }
            }
            prev = Some(x);
            q.extend(x.iter().map(|v| *v as f32));
        }
        let a = bin.f32s(&q, "VEC4", None, false);
        samplers.push(json!({"input": a_time, "output": a, "interpolation": "LINEAR"}));
        channels.push(
            json!({"sampler": samplers.len() - 1, "target": {"node": 1 + j, "path": "rotation"}}),
        );
    }
    let tr: Vec<f32> = trans
        .iter()
        .flat_map(|t| {
            let p = s.local_t[0] + t;
            [p.x as f32, p.y as f32, p.z as f32]
        })
        .collect();
    let a_tr = bin.f32s(&tr, "VEC3", None, false);
    samplers.push(json!({"input": a_time, "output": a_tr, "interpolation": "LINEAR"}));
    channels
        .push(json!({"sampler": samplers.len() - 1, "target": {"node": 1, "path": "translation"}}));
    // Nodes.
    let c = z_up_to_y_up();
    let cq = rot::quat_xyzw(&c);
    let mesh_node = 1 + nj;
    let mut nodes = vec![json!({"name": "ipet_world", "rotation": cq, "children": [1, mesh_node]})];
    for j in 0..nj {
        let kids: Vec<usize> = (0..nj)
            .filter(|&k| model.parents[k] == Some(j))
            .map(|k| 1 + k)
            .collect();
        let t = s.local_t[j];
        let r = rot::quat_xyzw(&s.local_r[j]);
        let mut n = json!({
            "name": model.joint_names[j],
            "translation": [t.x, t.y, t.z],
            "rotation": r,
        });
        if !kids.is_empty() {
            n["children"] = json!(kids);
        }
        nodes.push(n);
    }
    nodes.push(json!({"name": model.name, "mesh": 0, "skin": 0}));
    let doc = json!({
        "asset": {"version": "2.0", "generator": "ipet fit"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": nodes,
        "meshes": [{"name": model.name, "primitives": [{
            "attributes": {"POSITION": a_pos, "NORMAL": a_nrm, "JOINTS_0": a_j, "WEIGHTS_0": a_w},
            "indices": a_idx, "material": 0}]}],
        "materials": [{"name": "fur", "pbrMetallicRoughness": {"baseColorFactor": [0.72, 0.55, 0.38, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.9}}],
        "skins": [{"joints": (1..=nj).collect::<Vec<_>>(), "inverseBindMatrices": a_ibm, "skeleton": 1}],
        "animations": [{"name": "fit", "samplers": samplers, "channels": channels}],
        "buffers": [{"byteLength": bin.data.len()}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
    });
    let mut js = serde_json::to_vec(&doc).map_err(|e| gerr(path, e.to_string()))?;
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let mut data = bin.data;
    while !data.len().is_multiple_of(4) {
        data.push(0);
    }
    let total = 12 + 8 + js.len() + 8 + data.len();
    ipet_core::fsutil::write_atomic(path, |file| {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(file);
        w.write_all(b"glTF")?;
        w.write_all(&2u32.to_le_bytes())?;
        w.write_all(&(total as u32).to_le_bytes())?;
        w.write_all(&(js.len() as u32).to_le_bytes())?;
        w.write_all(b"JSON")?;
        w.write_all(&js)?;
        w.write_all(&(data.len() as u32).to_le_bytes())?;
        w.write_all(b"BIN\0")?;
        w.write_all(&data)?;
        w.flush()
    })?;
    Ok(())
}
