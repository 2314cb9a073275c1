//! Keypoint map TOML: where each skeleton keypoint sits on a model that has no map of its own
//! (an SMPL/SMAL npz without `kp_*` keys, a glTF skin).
//!
//! ```toml
//! [keypoints]
//! Withers = { joint = "b_Spine02_03" }          # a joint by name (or index: joint = 5)
//! Nose = { vertices = [120, 121], weights = [0.5, 0.5] }
//! ```
//! Every keypoint of the skeleton must be listed.

use crate::error::{FitError, Result};
use crate::model::{KeypointSource, LbsModel};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum JointRef {
    Index(usize),
    Name(String),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    joint: Option<JointRef>,
    vertices: Option<Vec<u32>>,
    weights: Option<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    keypoints: BTreeMap<String, Entry>,
}

/// Parse a keypoint map for `skeleton_joints` and install it on `model`.
pub fn apply(
    model: &mut LbsModel,
    text: &str,
    path: &Path,
    skeleton_joints: &[String],
) -> Result<()> {
    let origin = path.display().to_string();
    let bad = |m: String| FitError::model(&origin, m);
    let file: File = toml::from_str(text)
        .map_err(|e| bad(format!("malformed keypoint map: {}", e.message())))?;
    let mut keypoints = Vec::with_capacity(skeleton_joints.len());
    for name in skeleton_joints {
        let Some(e) = file.keypoints.get(name) else {
            return Err(bad(format!(
                "keypoint `{name}` is missing; list every skeleton keypoint under [keypoints]"
            )));
        };
        let src = match (&e.joint, &e.vertices) {
            (Some(JointRef::Index(i)), None) => {
                if *i >= model.num_joints() {
                    return Err(bad(format!(
                        "keypoint `{name}`: joint {i} does not exist, the model has {} joints",
                        model.num_joints()
                    )));
                }
                KeypointSource::Joint(*i)
            }
            (Some(JointRef::Name(n)), None) => match model.joint_index(n) {
                Some(i) => KeypointSource::Joint(i),
                None => {
                    return Err(bad(format!(
                        "keypoint `{name}`: joint `{n}` is not in the model (joints: {})",
                        model.joint_names.join(", ")
                    )))
                }
            },
            (None, Some(vs)) => {
                let ws = e
                    .weights
                    .clone()
                    .unwrap_or_else(|| vec![1.0 / vs.len().max(1) as f64; vs.len()]);
                if ws.len() != vs.len() || vs.is_empty() {
                    return Err(bad(format!(
                        "keypoint `{name}`: give as many weights as vertices (at least one)"
                    )));
                }
                let s: f64 = ws.iter().sum();
                if (s - 1.0).abs() > 1e-3 {
                    return Err(bad(format!("keypoint `{name}`: weights sum to {s}, not 1")));
                }
                if let Some(v) = vs.iter().find(|&&v| v as usize >= model.num_vertices()) {
                    return Err(bad(format!(
                        "keypoint `{name}`: vertex {v} is beyond the {} vertices",
                        model.num_vertices()
                    )));
                }
                KeypointSource::Vertices(vs.iter().copied().zip(ws).collect())
            }
            _ => {
                return Err(bad(format!(
                    "keypoint `{name}`: give exactly one of `joint` or `vertices`"
                )))
            }
        };
        keypoints.push(src);
    }
    if let Some(extra) = file.keypoints.keys().find(|k| !skeleton_joints.contains(k)) {
        return Err(bad(format!(
            "keypoint `{extra}` is not in the skeleton ({})",
            skeleton_joints.join(", ")
        )));
    }
    model.keypoints = keypoints;
    model.keypoint_names = skeleton_joints.to_vec();
    model.validate(&origin)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::builtin;

    #[test]
    fn unknown_joint_is_a_clear_error() {
        let mut m = builtin::human();
        let names: Vec<String> = vec!["a".into(), "b".into()];
        let text = "[keypoints]\na = { joint = \"pelvis\" }\nb = { joint = \"tail\" }\n";
        let e = apply(&mut m, text, Path::new("map.toml"), &names)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("map.toml: keypoint `b`: joint `tail` is not in the model"),
            "{e}"
        );
        let text =
            "[keypoints]\na = { joint = 3 }\nb = { vertices = [1, 2], weights = [0.5, 0.5] }\n";
        apply(&mut m, text, Path::new("map.toml"), &names).unwrap();
        assert_eq!(m.keypoints[0], KeypointSource::Joint(3));
        assert_eq!(
            m.keypoints[1],
            KeypointSource::Vertices(vec![(1, 0.5), (2, 0.5)])
        );
    }
}
