//! The parameter archive `fit/<skeleton>.npz` (see docs/FORMATS.md) and posed vertices.

use crate::error::{FitError, Result};
use crate::fit::FitResult;
use crate::model::LbsModel;
use ndarray::{Array1, Array2, Array3};
use ndarray_npy::NpzWriter;
use rayon::prelude::*;
use std::path::Path;

/// Posed vertices of every frame (F, V, 3), float32 (m, world), computed in parallel. An error
/// when the model's skinning returns another vertex count than the model declares.
pub fn posed_vertices(model: &LbsModel, res: &FitResult) -> Result<Array3<f32>> {
    let s = model.shaped(&res.betas);
    let sv = model.shaped_vertices(&s.betas);
    let v = model.num_vertices();
    let frames: Vec<Vec<f32>> = res
        .poses
        .par_iter()
        .zip(res.trans.par_iter())
        .map(|(p, t)| {
            let posed = model.pose(&s, p, t);
            model
                .vertices(&s, &sv, &posed)
                .iter()
                .flat_map(|x| [x.x as f32, x.y as f32, x.z as f32])
                .collect()
        })
        .collect();
    let f = frames.len();
    let flat: Vec<f32> = frames.into_iter().flatten().collect();
    let n = flat.len();
    Array3::from_shape_vec((f, v, 3), flat).map_err(|_| {
        FitError::model(
            &model.name,
            format!(
                "posing gave {n} vertex coordinates for {f} frames, expected {f} x {v} x 3; the model's template and skinning weights disagree (check the model file)"
            ),
        )
    })
}

/// Write the fit archive atomically. `vertices`: include posed vertices and faces.
pub fn write_fit_npz(
    path: &Path,
    model: &LbsModel,
    res: &FitResult,
    fps: f64,
    vertices: bool,
) -> Result<()> {
    let f = res.poses.len();
    let j = model.num_joints();
    let k = model.num_keypoints();
    let betas = Array1::from_iter(res.betas.iter().map(|&b| b as f32));
    let poses = Array3::from_shape_fn((f, j, 3), |(a, b, c)| res.poses[a][b][c] as f32);
    let trans = Array2::from_shape_fn((f, 3), |(a, c)| res.trans[a][c] as f32);
    let error = Array1::from_iter(res.error.iter().map(|&e| e as f32));
    let kps = Array3::from_shape_fn((f, k, 3), |(a, b, c)| res.keypoints[a][b][c] as f32);
    let parents = Array1::from_iter(
        model
            .parents
            .iter()
            .map(|p| p.map(|x| x as i32).unwrap_or(-1)),
    );
    let fpsa = Array1::from_elem(1, fps);
    let lm = &res.landmarks;
    let offsets = Array2::from_shape_fn((lm.offset.len(), 3), |(k, c)| lm.offset[k][c]);
    let offset_joints = Array1::from_iter(lm.joint.iter().map(|&j| j as i32));
    let verts = if vertices {
        Some(posed_vertices(model, res)?)
    } else {
        None
    };
    let faces = Array2::from_shape_fn((model.faces.len(), 3), |(a, c)| model.faces[a][c]);
    ipet_core::fsutil::write_atomic(path, |file| {
        use zip::write::SimpleFileOptions;
        let opts = SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .compression_level(Some(1));
        let mut w = NpzWriter::new_with_options(std::io::BufWriter::new(file), opts);
        let e = std::io::Error::other;
        w.add_array("betas", &betas).map_err(e)?;
        w.add_array("poses", &poses).map_err(e)?;
        w.add_array("trans", &trans).map_err(e)?;
        w.add_array("error", &error).map_err(e)?;
        w.add_array("keypoints", &kps).map_err(e)?;
        w.add_array("parents", &parents).map_err(e)?;
        w.add_array("fps", &fpsa).map_err(e)?;
        w.add_array("landmark_offsets", &offsets).map_err(e)?;
        w.add_array("landmark_joints", &offset_joints).map_err(e)?;
        if let Some(v) = &verts {
            w.add_array("vertices", v).map_err(e)?;
            w.add_array("faces", &faces).map_err(e)?;
        }
        let inner = w.finish().map_err(e)?;
        inner.into_inner().map_err(|x| x.into_error())?;
        Ok(())
    })
    .map_err(FitError::from)
}
