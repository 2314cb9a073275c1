//! `generated/<name>.npz` (docs/FORMATS.md): `keypoints` (N,F,20,3) f64 world m, `fps` (1,),
//! `tokens` (N,K) int32 pet tokens, `translation` (N,F,3) f64 dog root (Withers) world m,
//! `translation_tokens` (N,K) int32; with [`PostInfo`] also the target bone lengths and the
//! penetration rates. Written atomically.

use crate::contact::PenetrationReport;
use crate::dog_size::TargetDog;
use crate::error::{GenError, Result};
use crate::pipeline::Generation;
use ipet_core::npz::NpzOut;
use ipet_core::skeleton::dog;
use ndarray::{Array1, Array2, Array3, Array4};
use std::path::Path;

/// What `ipet generate` did after sampling, recorded beside the motion.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PostInfo {
    /// The dog whose bone lengths the generation was rescaled to.
    pub target: Option<TargetDog>,
    /// Penetration rates (and push-out) of the samples.
    pub penetration: Option<PenetrationReport>,
}

fn tokens2(t: &[Vec<i32>]) -> Result<Array2<i32>> {
    let k = t.first().map(|r| r.len()).unwrap_or(0);
    Array2::from_shape_vec((t.len(), k), t.concat())
        .map_err(|e| GenError::Invalid(format!("token array: {e}")))
}

/// Writes the generation to `path` atomically.
pub fn write_npz(path: &Path, g: &Generation) -> Result<()> {
    write_npz_with(path, g, &PostInfo::default())
}

/// Writes the generation and `post` to `path` atomically: `bone_lengths` (20,) float64 and
/// `bone_lengths_source` (uint8, the UTF-8 path) with a target; `penetration_rate` and
/// `penetration_rate_before` (N,) float64, `push_out` (N,) uint8 and, with a ground truth,
/// `penetration_rate_gt` (1,) float64 with penetration.
pub fn write_npz_with(path: &Path, g: &Generation, post: &PostInfo) -> Result<()> {
    let kp = Array4::from_shape_vec((g.samples, g.frames, dog::COUNT, 3), g.keypoints.clone())
        .map_err(|e| GenError::Invalid(format!("keypoints array: {e}")))?;
    let tr = Array3::from_shape_vec((g.samples, g.frames, 3), g.translation.clone())
        .map_err(|e| GenError::Invalid(format!("translation array: {e}")))?;
    let mut out = NpzOut::new();
    // level 1: f64 keypoints barely compress further at level 6, which takes several times
    // longer (a tenth of a short clip's whole run)
    out.compression(ipet_core::npz::Compression::Fast);
    out.add("keypoints", kp)
        .add("fps", Array1::from_vec(vec![g.fps]))
        .add("tokens", tokens2(&g.tokens)?)
        .add("translation", tr)
        .add("translation_tokens", tokens2(&g.translation_tokens)?);
    if let Some(t) = &post.target {
        out.add("bone_lengths", Array1::from_vec(t.lengths.to_vec()))
            .add(
                "bone_lengths_source",
                Array1::from_vec(t.source.to_string_lossy().as_bytes().to_vec()),
            );
    }
    if let Some(p) = &post.penetration {
        out.add("penetration_rate", Array1::from_vec(p.after.clone()))
            .add(
                "penetration_rate_before",
                Array1::from_vec(p.before.clone()),
            )
            .add(
                "push_out",
                Array1::from_iter(p.pushed.iter().map(|b| u8::from(*b))),
            );
        if let Some(gt) = p.gt {
            out.add("penetration_rate_gt", Array1::from_vec(vec![gt]));
        }
    }
    out.write(path)?;
    Ok(())
}
