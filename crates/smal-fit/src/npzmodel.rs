//! Body models as npz in the SMAL/SMPL key schema (what
//! `python-train/tools/convert_body_model.py` writes from the official .pkl files).
//!
//! | key | shape | meaning |
//! |---|---|---|
//! | `v_template` | (V, 3) | rest vertices (m) |
//! | `f` | (M, 3) int | triangles |
//! | `J_regressor` | (J, V) | joint regressor (dense; zeros are dropped) |
//! | `weights` | (V, J) | skinning weights, rows sum to 1 |
//! | `kintree_table` | (2, J) int | row 0: parent of each joint (-1 or 2^32-1 for the root) |
//! | `shapedirs` | (V, 3, B) | shape blend shapes (optional) |
//! | `posedirs` | (V, 3, 9(J-1)) | pose blend shapes (optional) |
//! | `J_template`, `J_shapedirs` | (J, 3), (J, 3, B) | ipet extension: joints without a regressor |
//! | `kp_joint` | (K,) int32 | ipet extension: model joint of each keypoint, -1 = vertices |
//! | `kp_vertices`, `kp_weights` | (K, N) int32, (K, N) | ipet extension: vertex keypoints |
//!
//! Floats may be float32 or float64. Without the `kp_*` keys a keypoint map TOML is needed
//! (`ipet fit --keypoint-map`, see [`crate::keymap`]).

use crate::error::{FitError, Result};
use crate::model::{KeypointSource, LbsModel};
use ipet_core::npz::{NpzIn, NpzOut};
use nalgebra::{Matrix3, Vector3};
use ndarray::{Array1, Array2, Array3, ArrayD};
use std::path::Path;

fn floats(npz: &mut NpzIn, key: &str, ndim: usize) -> Result<ArrayD<f64>> {
    let shape = vec![None; ndim];
    if let Ok(a) = npz.read::<f64>(key, &shape) {
        return Ok(a);
    }
    Ok(npz.read::<f32>(key, &shape)?.mapv(|x| x as f64))
}

fn ints(npz: &mut NpzIn, key: &str, ndim: usize) -> Result<ArrayD<i64>> {
    let shape = vec![None; ndim];
    if let Ok(a) = npz.read::<i64>(key, &shape) {
        return Ok(a);
    }
    if let Ok(a) = npz.read::<u32>(key, &shape) {
        return Ok(a.mapv(|x| if x == u32::MAX { -1 } else { x as i64 }));
    }
    if let Ok(a) = npz.read::<u64>(key, &shape) {
        return Ok(a.mapv(|x| if x >= u32::MAX as u64 { -1 } else { x as i64 }));
    }
    Ok(npz.read::<i32>(key, &shape)?.mapv(|x| x as i64))
}

/// Load a SMAL/SMPL-schema npz. Keypoint names are `keypoint_names` (the skeleton's joints);
/// the keypoint map comes from the `kp_*` keys when present.
pub fn load(path: &Path, keypoint_names: &[String]) -> Result<LbsModel> {
    let origin = path.display().to_string();
    let bad = |m: String| FitError::model(&origin, m);
    let mut z = NpzIn::open(path)?;
    let vt = floats(&mut z, "v_template", 2)?;
    let v = vt.shape()[0];
    if vt.shape()[1] != 3 {
        return Err(bad(format!(
            "`v_template` has shape {:?}, expected (V, 3)",
            vt.shape()
        )));
    }
    let f = ints(&mut z, "f", 2)?;
    let w = floats(&mut z, "weights", 2)?;
    let kt = ints(&mut z, "kintree_table", 2)?;
    if kt.shape()[0] != 2 {
        return Err(bad(format!(
            "`kintree_table` has shape {:?}, expected (2, J)",
            kt.shape()
        )));
    }
    let j = kt.shape()[1];
    if w.shape() != [v, j] {
        return Err(bad(format!(
            "`weights` has shape {:?}, expected (V, J) = ({v}, {j}) from v_template and kintree_table",
            w.shape()
        )));
    }
    let keys = z.keys()?;
    let has = |k: &str| keys.iter().any(|x| x == k);
    let (nb, shapedirs) = if has("shapedirs") {
        let s = floats(&mut z, "shapedirs", 3)?;
        if s.shape()[0] != v || s.shape()[1] != 3 {
            return Err(bad(format!(
                "`shapedirs` has shape {:?}, expected ({v}, 3, B)",
                s.shape()
            )));
        }
        (s.shape()[2], s.iter().copied().collect::<Vec<f64>>())
    } else {
        (0, Vec::new())
    };
    let posedirs = if has("posedirs") {
        let p = floats(&mut z, "posedirs", 3)?;
        if p.shape() != [v, 3, 9 * (j - 1)] {
            return Err(bad(format!(
                "`posedirs` has shape {:?}, expected ({v}, 3, {})",
                p.shape(),
                9 * (j - 1)
            )));
        }
        Some(p.iter().copied().collect::<Vec<f64>>())
    } else {
        None
    };
    // Map the kintree to parents; kintree_table[1] gives the joint ids (SMPL: 0..J).
    let ids: Vec<i64> = (0..j).map(|i| kt[[1, i]]).collect();
    let pos_of = |id: i64| ids.iter().position(|&x| x == id);
    let mut parents = Vec::with_capacity(j);
    for i in 0..j {
        let p = kt[[0, i]];
        if p < 0 {
            parents.push(None);
        } else {
            let Some(pi) = pos_of(p) else {
                return Err(bad(format!(
                    "`kintree_table` names parent {p} of joint {i}, which is not a joint id"
                )));
            };
            parents.push(Some(pi));
        }
    }
    let (joints_template, joint_shapedirs, j_regressor) = if has("J_template") {
        let jt = floats(&mut z, "J_template", 2)?;
        if jt.shape() != [j, 3] {
            return Err(bad(format!(
                "`J_template` has shape {:?}, expected ({j}, 3)",
                jt.shape()
            )));
        }
        let js = if nb > 0 {
            let a = floats(&mut z, "J_shapedirs", 3)?;
            if a.shape() != [j, 3, nb] {
                return Err(bad(format!(
                    "`J_shapedirs` has shape {:?}, expected ({j}, 3, {nb})",
                    a.shape()
                )));
            }
            a.iter().copied().collect()
        } else {
            Vec::new()
        };
        let jt: Vec<Vector3<f64>> = (0..j)
            .map(|i| Vector3::new(jt[[i, 0]], jt[[i, 1]], jt[[i, 2]]))
            .collect();
        (jt, js, None)
    } else {
        let r = floats(&mut z, "J_regressor", 2)?;
        if r.shape() != [j, v] {
            return Err(bad(format!(
                "`J_regressor` has shape {:?}, expected (J, V) = ({j}, {v})",
                r.shape()
            )));
        }
        let sparse: Vec<Vec<(u32, f64)>> = (0..j)
            .map(|i| {
                (0..v)
                    .filter(|&k| r[[i, k]] != 0.0)
                    .map(|k| (k as u32, r[[i, k]]))
                    .collect()
            })
            .collect();
        let jt: Vec<Vector3<f64>> = sparse
            .iter()
            .map(|row| {
                row.iter()
                    .map(|&(k, x)| {
                        x * Vector3::new(
                            vt[[k as usize, 0]],
                            vt[[k as usize, 1]],
                            vt[[k as usize, 2]],
                        )
                    })
                    .sum()
            })
            .collect();
        let mut js = vec![0.0; j * 3 * nb];
        for (i, row) in sparse.iter().enumerate() {
            for &(k, x) in row {
                for c in 0..3 {
                    for b in 0..nb {
                        js[(i * 3 + c) * nb + b] += x * shapedirs[(k as usize * 3 + c) * nb + b];
                    }
                }
            }
        }
        (jt, js, Some(sparse))
    };
    // Reorder check happens in validate(); SMPL/SMAL trees already list parents first.
    let mut keypoints = Vec::new();
    if has("kp_joint") {
        let kj = ints(&mut z, "kp_joint", 1)?;
        let kv = if has("kp_vertices") {
            Some((
                ints(&mut z, "kp_vertices", 2)?,
                floats(&mut z, "kp_weights", 2)?,
            ))
        } else {
            None
        };
        for (k, &jj) in kj.iter().enumerate() {
            if jj >= 0 {
                keypoints.push(KeypointSource::Joint(jj as usize));
            } else {
                let Some((vi, vw)) = &kv else {
                    return Err(bad(format!(
                        "`kp_joint[{k}]` is -1 (vertices) but `kp_vertices`/`kp_weights` are missing"
                    )));
                };
                let list: Vec<(u32, f64)> = (0..vi.shape()[1])
                    .filter(|&n| vi[[k, n]] >= 0 && vw[[k, n]] != 0.0)
                    .map(|n| (vi[[k, n]] as u32, vw[[k, n]]))
                    .collect();
                keypoints.push(KeypointSource::Vertices(list));
            }
        }
        if keypoints.len() != keypoint_names.len() {
            return Err(bad(format!(
                "`kp_joint` maps {} keypoints, the skeleton has {}",
                keypoints.len(),
                keypoint_names.len()
            )));
        }
    }
    let weights: Vec<Vec<(u32, f64)>> = (0..v)
        .map(|i| {
            (0..j)
                .filter(|&k| w[[i, k]] != 0.0)
                .map(|k| (k as u32, w[[i, k]]))
                .collect()
        })
        .collect();
    let faces: Vec<[u32; 3]> = (0..f.shape()[0])
        .map(|i| {
            [
                f[[i, 0]].max(0) as u32,
                f[[i, 1]].max(0) as u32,
                f[[i, 2]].max(0) as u32,
            ]
        })
        .collect();
    let mut limits = vec![[(-std::f64::consts::PI, std::f64::consts::PI); 3]; j];
    limits[0] = [(-1e9, 1e9); 3];
    let mut prior_sigma = vec![0.6; j];
    prior_sigma[0] = f64::INFINITY;
    let model = LbsModel {
        name: path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        joint_names: (0..j).map(|i| format!("joint_{i}")).collect(),
        parents,
        v_template: (0..v)
            .map(|i| Vector3::new(vt[[i, 0]], vt[[i, 1]], vt[[i, 2]]))
            .collect(),
        faces,
        num_betas: nb,
        shapedirs,
        posedirs,
        j_regressor,
        joints_template,
        joint_shapedirs,
        bind_rot: vec![Matrix3::identity(); j],
        weights,
        keypoint_names: if keypoints.is_empty() {
            Vec::new()
        } else {
            keypoint_names.to_vec()
        },
        keypoints,
        limits,
        prior_sigma,
    };
    model.validate(&origin)?;
    Ok(model)
}

/// Write a model in the same schema (with the ipet extensions), e.g. the built-in dog for
/// the PyTorch reference fitter. Bind rotations must be identity (SMPL convention).
pub fn save(model: &LbsModel, path: &Path) -> Result<()> {
    let origin = path.display().to_string();
    if model
        .bind_rot
        .iter()
        .any(|r| (r - Matrix3::identity()).norm() > 1e-9)
    {
        return Err(FitError::model(
            origin,
            "the SMPL schema has no bind rotations; export glTF-skinned models with --export-glb",
        ));
    }
    let v = model.num_vertices();
    let j = model.num_joints();
    let b = model.num_betas;
    let mut out = NpzOut::new();
    out.add(
        "v_template",
        Array2::from_shape_fn((v, 3), |(i, c)| model.v_template[i][c]),
    );
    out.add(
        "f",
        Array2::from_shape_fn((model.faces.len(), 3), |(i, c)| model.faces[i][c] as i32),
    );
    let mut w = Array2::<f64>::zeros((v, j));
    for (i, ws) in model.weights.iter().enumerate() {
        for &(k, x) in ws {
            w[[i, k as usize]] = x;
        }
    }
    out.add("weights", w);
    out.add(
        "kintree_table",
        Array2::from_shape_fn((2, j), |(r, i)| {
            if r == 0 {
                model.parents[i].map(|p| p as i32).unwrap_or(-1)
            } else {
                i as i32
            }
        }),
    );
    out.add(
        "shapedirs",
        Array3::from_shape_vec((v, 3, b), model.shapedirs.clone())
            .map_err(|e| FitError::model(&origin, e.to_string()))?,
    );
    out.add(
        "J_template",
        Array2::from_shape_fn((j, 3), |(i, c)| model.joints_template[i][c]),
    );
    out.add(
        "J_shapedirs",
        Array3::from_shape_vec((j, 3, b), model.joint_shapedirs.clone())
            .map_err(|e| FitError::model(&origin, e.to_string()))?,
    );
    let k = model.num_keypoints();
    let n = model
        .keypoints
        .iter()
        .map(|s| match s {
            KeypointSource::Joint(_) => 1,
            KeypointSource::Vertices(v) => v.len(),
        })
        .max()
        .unwrap_or(1);
    let mut kj = Array1::<i32>::zeros(k);
    let mut kv = Array2::<i32>::from_elem((k, n), -1);
    let mut kw = Array2::<f64>::zeros((k, n));
    for (i, s) in model.keypoints.iter().enumerate() {
        match s {
            KeypointSource::Joint(j) => kj[i] = *j as i32,
            KeypointSource::Vertices(vs) => {
                kj[i] = -1;
                for (q, &(vi, x)) in vs.iter().enumerate() {
                    kv[[i, q]] = vi as i32;
                    kw[[i, q]] = x;
                }
            }
        }
    }
    out.add("kp_joint", kj);
    out.add("kp_vertices", kv);
    out.add("kp_weights", kw);
    // ipet extension for the reference fitter: prior σ and limits per joint.
    out.add(
        "prior_sigma",
        Array1::from_shape_fn(j, |i| {
            let s = model.prior_sigma[i];
            if s.is_finite() {
                s
            } else {
                -1.0
            }
        }),
    );
    out.write(path)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::builtin;

    #[test]
    fn builtin_dog_roundtrips_through_the_npz_schema() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("dog.npz");
        let dog = builtin::dog();
        save(&dog, &p).unwrap();
        let names: Vec<String> = dog.keypoint_names.clone();
        let back = load(&p, &names).unwrap();
        assert_eq!(back.num_joints(), 27);
        assert_eq!(back.num_vertices(), dog.num_vertices());
        assert_eq!(back.keypoints, dog.keypoints);
        let betas = vec![0.4; dog.num_betas];
        let a = dog.shaped_joints(&betas);
        let b = back.shaped_joints(&betas);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).norm() < 1e-12);
        }
    }
}
