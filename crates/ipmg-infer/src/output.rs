//! `generated/<name>.npz` (docs/FORMATS.md): `keypoints` (N,F,20,3) f64 world m, `fps` (1,),
//! `tokens` (N,K) int32 pet tokens, `translation` (N,F,3) f64 dog root (Withers) world m,
//! `translation_tokens` (N,K) int32. Written atomically.

use crate::error::{GenError, Result};
use crate::pipeline::{Generation, DOG_JOINTS};
use ipet_core::npz::NpzOut;
use ndarray::{Array1, Array2, Array3, Array4};
use std::path::Path;

fn tokens2(t: &[Vec<i32>]) -> Result<Array2<i32>> {
    let k = t.first().map(|r| r.len()).unwrap_or(0);
    Array2::from_shape_vec((t.len(), k), t.concat())
        .map_err(|e| GenError::Invalid(format!("token array: {e}")))
}

/// Writes the generation to `path` atomically.
pub fn write_npz(path: &Path, g: &Generation) -> Result<()> {
    let kp = Array4::from_shape_vec((g.samples, g.frames, DOG_JOINTS, 3), g.keypoints.clone())
        .map_err(|e| GenError::Invalid(format!("keypoints array: {e}")))?;
    let tr = Array3::from_shape_vec((g.samples, g.frames, 3), g.translation.clone())
        .map_err(|e| GenError::Invalid(format!("translation array: {e}")))?;
    let mut out = NpzOut::new();
    out.add("keypoints", kp)
        .add("fps", Array1::from_vec(vec![g.fps]))
        .add("tokens", tokens2(&g.tokens)?)
        .add("translation", tr)
        .add("translation_tokens", tokens2(&g.translation_tokens)?);
    out.write(path)?;
    Ok(())
}
