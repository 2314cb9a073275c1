//! glTF: the Fox skin posed by its own "Walk" clip against an independent skinning, and the
//! written glb re-imported with the `gltf` crate against our vertices at sampled frames.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use nalgebra::{Matrix4, Vector3, Vector4};
use smal_fit::gltf::{load_glb, node_matrix, write_glb, z_up_to_y_up};
use smal_fit::{builtin, rot};
use std::path::Path;

struct Doc {
    g: gltf::Gltf,
}

impl Doc {
    fn open(bytes: &[u8]) -> Self {
        Self {
            g: gltf::Gltf::from_slice(bytes).unwrap(),
        }
    }
    fn blob(&self) -> &[u8] {
        self.g.blob.as_deref().unwrap()
    }
    /// Local TRS of every node at keyframe `key` of animation `anim` (rest TRS otherwise).
    fn locals(&self, anim: usize, key: usize) -> Vec<Matrix4<f64>> {
        let doc = &self.g.document;
        let mut trs: Vec<([f32; 3], [f32; 4], [f32; 3])> = doc
            .nodes()
            .map(|n| {
                let (t, r, s) = n.transform().decomposed();
                (t, r, s)
            })
            .collect();
        let a = doc.animations().nth(anim).unwrap();
        for ch in a.channels() {
            let node = ch.target().node().index();
            let r = ch.reader(|_| Some(self.blob()));
            match r.read_outputs().unwrap() {
                gltf::animation::util::ReadOutputs::Rotations(q) => {
                    trs[node].1 = q.into_f32().nth(key).unwrap();
                }
                gltf::animation::util::ReadOutputs::Translations(t) => {
                    trs[node].0 = t.into_iter().nth(key).unwrap();
                }
                gltf::animation::util::ReadOutputs::Scales(s) => {
                    trs[node].2 = s.into_iter().nth(key).unwrap();
                }
                _ => {}
            }
        }
        trs.iter()
            .map(|(t, r, s)| node_matrix(*t, *r, *s))
            .collect()
    }
    fn worlds(&self, locals: &[Matrix4<f64>]) -> Vec<Matrix4<f64>> {
        let doc = &self.g.document;
        let mut parent = vec![None; locals.len()];
        for n in doc.nodes() {
            for c in n.children() {
                parent[c.index()] = Some(n.index());
            }
        }
        (0..locals.len())
            .map(|i| {
                let mut m = locals[i];
                let mut p = parent[i];
                while let Some(pp) = p {
                    m = locals[pp] * m;
                    p = parent[pp];
                }
                m
            })
            .collect()
    }
    /// Independent skinning of the first skinned mesh: Σ w (W_joint · IBM) v.
    fn skin(&self, worlds: &[Matrix4<f64>]) -> Vec<Vector3<f64>> {
        let doc = &self.g.document;
        let skin = doc.skins().next().unwrap();
        let joints: Vec<usize> = skin.joints().map(|n| n.index()).collect();
        let ibm: Vec<[[f32; 4]; 4]> = skin
            .reader(|_| Some(self.blob()))
            .read_inverse_bind_matrices()
            .unwrap()
            .collect();
        let mats: Vec<Matrix4<f64>> = joints
            .iter()
            .zip(&ibm)
            .map(|(&n, m)| worlds[n] * Matrix4::from_fn(|r, c| m[c][r] as f64))
            .collect();
        let mesh = doc
            .nodes()
            .find(|n| n.skin().is_some())
            .unwrap()
            .mesh()
            .unwrap();
        let mut out = Vec::new();
        for prim in mesh.primitives() {
            let r = prim.reader(|_| Some(self.blob()));
            let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
            let js: Vec<[u16; 4]> = r.read_joints(0).unwrap().into_u16().collect();
            let ws: Vec<[f32; 4]> = r.read_weights(0).unwrap().into_f32().collect();
            for i in 0..pos.len() {
                let v = Vector4::new(pos[i][0] as f64, pos[i][1] as f64, pos[i][2] as f64, 1.0);
                let mut acc = Vector4::zeros();
                for k in 0..4 {
                    acc += ws[i][k] as f64 * (mats[js[i][k] as usize] * v);
                }
                out.push(acc.xyz());
            }
        }
        out
    }
}

#[test]
fn fox_walk_skinned_by_lbs_model_matches_independent_skinning() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/Fox.glb");
    let model = load_glb(&path).unwrap();
    // _rootJoint and b_Root_00 carry no weights and are folded: the hip is the root.
    assert_eq!(model.joint_names[0], "b_Hip_01");
    assert_eq!(model.num_joints(), 22);
    assert_eq!(model.num_vertices(), 1728);
    let bytes = std::fs::read(&path).unwrap();
    let doc = Doc::open(&bytes);
    let walk = doc
        .g
        .document
        .animations()
        .position(|a| a.name() == Some("Walk"))
        .unwrap();
    let s = model.shaped(&[]);
    let sv = model.shaped_vertices(&s.betas);
    let name_to_node = |n: &str| {
        doc.g
            .document
            .nodes()
            .find(|x| x.name() == Some(n))
            .unwrap()
            .index()
    };
    let mut worst: f64 = 0.0;
    for key in [0usize, 4, 9, 13, 17] {
        let locals = doc.locals(walk, key);
        let worlds = doc.worlds(&locals);
        let want = doc.skin(&worlds);
        // Our parameters from the clip: local rotations relative to the bind, root world pose.
        let nj = model.num_joints();
        let mut poses = vec![Vector3::zeros(); nj];
        let hip = worlds[name_to_node(&model.joint_names[0])];
        let hip_r = hip.fixed_view::<3, 3>(0, 0).into_owned();
        poses[0] = rot::log(&(model.bind_rot[0].transpose() * hip_r));
        let trans = Vector3::new(hip[(0, 3)], hip[(1, 3)], hip[(2, 3)]) - s.joints[0];
        for j in 1..nj {
            let l = locals[name_to_node(&model.joint_names[j])];
            let r = l.fixed_view::<3, 3>(0, 0).into_owned();
            poses[j] = rot::log(&(s.local_r[j].transpose() * r));
            // Bones keep their bind length in the clip.
            let t = Vector3::new(l[(0, 3)], l[(1, 3)], l[(2, 3)]);
            assert!(
                (t - s.local_t[j]).norm() < 1e-3,
                "joint {j} translation differs"
            );
        }
        let posed = model.pose(&s, &poses, &trans);
        let got = model.vertices(&s, &sv, &posed);
        for (a, b) in got.iter().zip(&want) {
            worst = worst.max((a - b).norm());
        }
        // The clip really moves the mesh.
        let rest_diff = sv
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(
            rest_diff > 5.0,
            "keyframe {key} barely differs from rest ({rest_diff})"
        );
    }
    // Fox units: the model is ~130 units long; float32 data.
    assert!(worst < 2e-3, "max vertex difference {worst}");
}

#[test]
fn written_glb_reimports_with_the_same_vertices() {
    let model = builtin::dog();
    let nj = model.num_joints();
    let f = 12;
    let poses: Vec<Vec<Vector3<f64>>> = (0..f)
        .map(|i| {
            (0..nj)
                .map(|j| {
                    let t = i as f64 * 0.2 + j as f64;
                    Vector3::new(0.3 * t.sin(), 0.2 * t.cos(), 0.1 * (2.0 * t).sin())
                })
                .collect()
        })
        .collect();
    let trans: Vec<Vector3<f64>> = (0..f)
        .map(|i| Vector3::new(0.05 * i as f64, -0.5, 0.1))
        .collect();
    let betas: Vec<f64> = (0..model.num_betas).map(|b| 0.5 - 0.1 * b as f64).collect();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("dog.glb");
    write_glb(&p, &model, &betas, &poses, &trans, 30.0).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    // Also a valid glTF for the full importer (buffers, accessors, bounds).
    gltf::import_slice(&bytes).unwrap();
    let doc = Doc::open(&bytes);
    let anim = doc.g.document.animations().next().unwrap();
    let times: Vec<f32> = anim
        .channels()
        .next()
        .unwrap()
        .reader(|_| Some(doc.blob()))
        .read_inputs()
        .unwrap()
        .collect();
    assert_eq!(times.len(), f);
    assert!((times[3] - 0.1).abs() < 1e-6, "30 fps keyframes");
    let s = model.shaped(&betas);
    let sv = model.shaped_vertices(&s.betas);
    let c_inv = z_up_to_y_up().transpose();
    let mut worst: f64 = 0.0;
    for key in [0usize, 5, 11] {
        let worlds = doc.worlds(&doc.locals(0, key));
        let skinned = doc.skin(&worlds);
        let ours = model.vertices(&s, &sv, &model.pose(&s, &poses[key], &trans[key]));
        for (a, b) in skinned.iter().zip(&ours) {
            worst = worst.max((c_inv * a - b).norm());
        }
    }
    assert!(worst < 1e-4, "max vertex difference {worst} m");
}
