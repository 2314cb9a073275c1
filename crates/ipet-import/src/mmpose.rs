//! MMPose 2D predictions (JSON).
//!
//! Accepted top-level forms:
//!
//! 1. **Video, inferencer** (`MMPoseInferencer` / `demo/inferencer_demo.py --pred-out-dir`):
//!    `[{"frame_id": 0, "instances": [INSTANCE, ...]}, ...]`.
//! 2. **Image, inferencer**: a bare list of instances `[INSTANCE, ...]` (one frame).
//! 3. **Single image object**: `{"instances": [INSTANCE, ...]}` (one frame).
//! 4. **`demo/topdown_demo_with_mmdet.py --save-predictions`**:
//!    `{"meta_info": {...}, "instance_info": L}` where `L` is form 1 (video) or 2 (image).
//!
//! `INSTANCE` is `{"keypoints": [[x, y], ...], "keypoint_scores": [s, ...], ...}`; other keys
//! (`bbox`, `bbox_score`, `keypoints_visible`, ...) are ignored. Every instance of a file has
//! the same number of keypoints `J`; 3D keypoints (`[x, y, z]`) are rejected.
//!
//! Frames: one list entry per video frame, in order; row `f` of the result is the `f`-th entry.
//! `frame_id` (an integer, optional) must count up by one from 0 (the inferencer) or from 1
//! (the top-down demo, which increments its counter before saving).
//!
//! Joint names: `meta_info.keypoint_id2name` (or `keypoint_name2id`) when the file has it;
//! otherwise, as the inferencer does not save them, `"0"`, `"1"`, ... `"J-1"` — give
//! [`super::map_joints`] a mapping from those (for MMPose's AnimalPose model see
//! [`super::MMPOSE_ANIMALPOSE_JOINTS`] and [`super::animalpose_to_dog_mapping`]).
//!
//! Scores: clamped to `[0, 1]` (SimCC heads such as RTMPose can give slightly more than 1); a
//! clamped score of 0 is a missing point. [`InstancePick::HighestScore`] compares the mean of
//! the raw `keypoint_scores`. A frame with no (or too few) instances is all missing. A file
//! with no instance at all needs `meta_info` for `J`.

use super::{input_err, one_line, read_text, InstancePick, Keypoints2d};
use crate::ImportError;
use serde_json::Value;
use std::path::Path;

/// Read an MMPose prediction JSON, keeping one instance per frame.
pub fn read_mmpose_json(path: &Path, instance: InstancePick) -> Result<Keypoints2d, ImportError> {
    let text = read_text(path)?;
    let root: Value = serde_json::from_str(&text).map_err(|e| {
        input_err(
            path,
            format!("malformed JSON: {}", one_line(&e.to_string())),
        )
    })?;
    let err = |m: String| input_err(path, m);

    let (list, names): (&Value, Option<Vec<String>>) = match &root {
        Value::Object(o) if o.contains_key("instance_info") => {
            let names = match o.get("meta_info") {
                Some(meta) => meta_names(meta).map_err(|m| err(format!("`meta_info`: {m}")))?,
                None => None,
            };
            (&o["instance_info"], names)
        }
        Value::Object(o) if o.contains_key("instances") => (&root, None),
        Value::Array(_) => (&root, None),
        _ => {
            return Err(err(
                "not an MMPose prediction file: expected a list of frames {\"frame_id\", \
                 \"instances\"}, a list of instances, {\"instances\": [...]} or {\"meta_info\", \
                 \"instance_info\"}"
                    .into(),
            ))
        }
    };

    // (place label, instances) per frame.
    let mut frames: Vec<(String, &Vec<Value>)> = Vec::new();
    match list {
        Value::Object(o) => {
            let inst = o
                .get("instances")
                .and_then(Value::as_array)
                .ok_or_else(|| err("`instances` must be a list of instances".into()))?;
            frames.push(("the image".into(), inst));
        }
        Value::Array(items) => {
            let is_frames = items
                .first()
                .and_then(Value::as_object)
                .is_some_and(|o| o.contains_key("instances"));
            if is_frames {
                let mut first_id: Option<i64> = None;
                for (i, item) in items.iter().enumerate() {
                    let o = item.as_object().ok_or_else(|| {
                        err(format!(
                            "entry {i}: expected a frame {{\"frame_id\", \"instances\"}}"
                        ))
                    })?;
                    let inst = o
                        .get("instances")
                        .and_then(Value::as_array)
                        .ok_or_else(|| {
                            err(format!("entry {i}: `instances` is missing or not a list"))
                        })?;
                    let label = match o.get("frame_id") {
                        None => format!("entry {i}"),
                        Some(v) => {
                            let id = v.as_i64().ok_or_else(|| {
                                err(format!("entry {i}: `frame_id` {v} is not an integer"))
                            })?;
                            let start = *first_id.get_or_insert(id);
                            if i == 0 && id != 0 && id != 1 {
                                return Err(err(format!(
                                    "entry 0: frame_id {id}; expected 0 (inferencer) or 1 \
                                     (top-down demo): the file must start at the video's first frame"
                                )));
                            }
                            if id != start + i as i64 {
                                return Err(err(format!(
                                    "entry {i}: frame_id {id}, expected {}; frames must be \
                                     consecutive, one entry per video frame",
                                    start + i as i64
                                )));
                            }
                            format!("frame_id {id}")
                        }
                    };
                    frames.push((label, inst));
                }
            } else {
                frames.push(("the image".into(), items));
            }
        }
        _ => return Err(err("`instance_info` must be a list".into())),
    }

    // Parse every instance: (points, raw scores).
    type Inst = (Vec<[f64; 2]>, Vec<f64>);
    let mut parsed: Vec<Vec<Inst>> = Vec::with_capacity(frames.len());
    let mut n_joints: Option<usize> = names.as_ref().map(Vec::len);
    for (label, insts) in &frames {
        let mut out = Vec::with_capacity(insts.len());
        for (k, inst) in insts.iter().enumerate() {
            let place = format!("{label}, instance {k}");
            let parsed_inst = parse_instance(inst).map_err(|m| err(format!("{place}: {m}")))?;
            let j = parsed_inst.0.len();
            match n_joints {
                None => n_joints = Some(j),
                Some(n) if n != j => {
                    let from = if names.is_some() {
                        "`meta_info` names"
                    } else {
                        "the first instance has"
                    };
                    return Err(err(format!("{place}: {j} keypoints, but {from} {n}")));
                }
                Some(_) => {}
            }
            out.push(parsed_inst);
        }
        parsed.push(out);
    }
    let Some(j) = n_joints else {
        return Err(err(
            "no instance in any frame and no `meta_info`, so the number of keypoints is unknown"
                .into(),
        ));
    };
    let joints = names.unwrap_or_else(|| (0..j).map(|i| i.to_string()).collect());
    let mut kp = Keypoints2d::missing(joints, parsed.len());
    for (f, insts) in parsed.iter().enumerate() {
        let means: Vec<f64> = insts
            .iter()
            .map(|(_, s)| {
                if s.is_empty() {
                    0.0
                } else {
                    s.iter().sum::<f64>() / s.len() as f64
                }
            })
            .collect();
        if let Some(k) = instance.choose(&means) {
            let (pts, scores) = &insts[k];
            for (jj, (p, s)) in pts.iter().zip(scores).enumerate() {
                kp.set(f, jj, p[0], p[1], s.clamp(0.0, 1.0));
            }
        }
    }
    Ok(kp)
}

fn parse_instance(v: &Value) -> Result<(Vec<[f64; 2]>, Vec<f64>), String> {
    let o = v
        .as_object()
        .ok_or("expected an object with `keypoints` and `keypoint_scores`")?;
    let kps = o
        .get("keypoints")
        .and_then(Value::as_array)
        .ok_or("`keypoints` is missing or not a list")?;
    let scores = o
        .get("keypoint_scores")
        .and_then(Value::as_array)
        .ok_or("`keypoint_scores` is missing or not a list")?;
    if kps.len() != scores.len() {
        return Err(format!(
            "{} keypoints but {} keypoint_scores; they must have the same length",
            kps.len(),
            scores.len()
        ));
    }
    if kps.is_empty() {
        return Err("`keypoints` is empty".into());
    }
    let mut pts = Vec::with_capacity(kps.len());
    for (i, p) in kps.iter().enumerate() {
        let a = p
            .as_array()
            .ok_or_else(|| format!("keypoints[{i}] is not a list [x, y]"))?;
        if a.len() != 2 {
            let hint = if a.len() == 3 {
                " (3D predictions are not read as 2D keypoints)"
            } else {
                ""
            };
            return Err(format!(
                "keypoints[{i}] has {} values, expected [x, y]{hint}",
                a.len()
            ));
        }
        let x = num(&a[0]).ok_or_else(|| format!("keypoints[{i}][0] is not a number"))?;
        let y = num(&a[1]).ok_or_else(|| format!("keypoints[{i}][1] is not a number"))?;
        pts.push([x, y]);
    }
    let mut sc = Vec::with_capacity(scores.len());
    for (i, s) in scores.iter().enumerate() {
        sc.push(num(s).ok_or_else(|| format!("keypoint_scores[{i}] is not a number"))?);
    }
    Ok((pts, sc))
}

fn num(v: &Value) -> Option<f64> {
    v.as_f64().filter(|x| x.is_finite())
}

/// Joint names from `meta_info` (`keypoint_id2name` or `keypoint_name2id`), if any.
fn meta_names(meta: &Value) -> Result<Option<Vec<String>>, String> {
    let Some(m) = meta.as_object() else {
        return Err("must be an object".into());
    };
    let mut names: Vec<Option<String>>;
    if let Some(id2name) = m.get("keypoint_id2name") {
        let o = id2name
            .as_object()
            .ok_or("`keypoint_id2name` must be an object")?;
        names = vec![None; o.len()];
        for (k, v) in o {
            let i: usize = k
                .parse()
                .map_err(|_| format!("`keypoint_id2name` key `{k}` is not an index"))?;
            let n = v
                .as_str()
                .ok_or_else(|| format!("`keypoint_id2name.{k}` is not a string"))?;
            let slot = names.get_mut(i).ok_or_else(|| {
                format!("`keypoint_id2name` index {i} out of range 0..{}", o.len())
            })?;
            *slot = Some(n.to_string());
        }
    } else if let Some(name2id) = m.get("keypoint_name2id") {
        let o = name2id
            .as_object()
            .ok_or("`keypoint_name2id` must be an object")?;
        names = vec![None; o.len()];
        for (n, v) in o {
            let i = v
                .as_u64()
                .ok_or_else(|| format!("`keypoint_name2id.{n}` is not an index"))?
                as usize;
            let slot = names.get_mut(i).ok_or_else(|| {
                format!("`keypoint_name2id.{n}` = {i} out of range 0..{}", o.len())
            })?;
            if slot.is_some() {
                return Err(format!("`keypoint_name2id` gives index {i} twice"));
            }
            *slot = Some(n.clone());
        }
    } else {
        return Ok(None);
    }
    let names: Vec<String> = names
        .into_iter()
        .enumerate()
        .map(|(i, n)| n.ok_or_else(|| format!("no name for keypoint {i}")))
        .collect::<Result<_, _>>()?;
    if let Some(n) = m.get("num_keypoints").and_then(Value::as_u64) {
        if n as usize != names.len() {
            return Err(format!(
                "num_keypoints is {n} but {} keypoint names are given",
                names.len()
            ));
        }
    }
    Ok(Some(names))
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;
    use ndarray::s;

    const NAN: f32 = f32::NAN;

    #[test]
    fn import_mmpose_video_highest_and_index() {
        let p = fixture("mmpose_video.json");
        let kp = read_mmpose_json(&p, InstancePick::HighestScore).unwrap();
        assert_eq!(kp.joints, vec!["0", "1", "2", "3"]);
        assert_eq!(kp.data.shape(), &[3, 4, 3]);
        // Frame 0: instance 0 wins (mean 0.75 vs 0.25).
        assert_same(
            &kp.data
                .slice(s![0, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>(),
            &[
                100.0, 200.0, 0.5, 110.0, 210.0, 1.0, 120.0, 220.0, 0.75, 130.0, 230.0, 0.75,
            ],
        );
        // Frame 1: instance 1 wins; its score 1.25 clamps to 1, its score 0 is missing.
        assert_same(
            &kp.data
                .slice(s![1, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>(),
            &[
                501.0, 601.0, 1.0, 511.0, 611.0, 0.875, NAN, NAN, 0.0, 531.0, 631.0, 0.5,
            ],
        );
        // Frame 2: no instances.
        assert_same(
            &kp.data
                .slice(s![2, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>(),
            &[NAN, NAN, 0.0, NAN, NAN, 0.0, NAN, NAN, 0.0, NAN, NAN, 0.0],
        );
        let second = read_mmpose_json(&p, InstancePick::Index(1)).unwrap();
        assert_same(
            &second.data.slice(s![0, 0, ..]).to_vec(),
            &[500.0, 600.0, 0.25],
        );
        assert_same(
            &second.data.slice(s![1, 0, ..]).to_vec(),
            &[501.0, 601.0, 1.0],
        );
        let first = read_mmpose_json(&p, InstancePick::Index(0)).unwrap();
        assert_same(
            &first.data.slice(s![1, 0, ..]).to_vec(),
            &[101.0, 201.0, 0.5],
        );
        let none = read_mmpose_json(&p, InstancePick::Index(2)).unwrap();
        assert!(none.data.slice(s![.., .., 0]).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn import_mmpose_topdown_demo_names_and_frame_ids() {
        let kp =
            read_mmpose_json(&fixture("mmpose_topdown.json"), InstancePick::HighestScore).unwrap();
        assert_eq!(kp.joints, vec!["Nose", "Withers", "TailBase"]);
        assert_eq!(kp.data.shape(), &[2, 3, 3]);
        assert_same(
            &kp.data
                .slice(s![0, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>(),
            &[640.5, 360.25, 0.875, 600.0, 330.0, 0.625, 520.0, 335.0, 0.5],
        );
        assert!(kp.data.slice(s![1, .., 0]).iter().all(|v| v.is_nan()));
        assert!(kp.data.slice(s![1, .., 2]).iter().all(|v| *v == 0.0));
    }

    #[test]
    fn import_mmpose_single_image_forms() {
        let a =
            read_mmpose_json(&fixture("mmpose_image.json"), InstancePick::HighestScore).unwrap();
        assert_eq!(a.data.shape(), &[1, 2, 3]);
        assert_same(
            a.data.as_slice().unwrap(),
            &[12.0, 13.0, 0.75, 14.0, 15.0, 0.75],
        );
        let dir = tempfile::tempdir().unwrap();
        let text = std::fs::read_to_string(fixture("mmpose_image.json")).unwrap();
        let p = dir.path().join("one.json");
        std::fs::write(&p, format!("{{\"instances\": {text}}}")).unwrap();
        let b = read_mmpose_json(&p, InstancePick::HighestScore).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn import_mmpose_errors_name_file_and_place() {
        let dir = tempfile::tempdir().unwrap();
        let good = std::fs::read_to_string(fixture("mmpose_video.json")).unwrap();
        let cases = [
            (good.replacen("[130.0, 230.0]", "[130.0, 230.0, 1.0]", 1), "frame_id 0, instance 0: keypoints[3] has 3 values, expected [x, y] (3D predictions are not read as 2D keypoints)"),
            (good.replacen("\"frame_id\": 1", "\"frame_id\": 2", 1), "entry 1: frame_id 2, expected 1; frames must be consecutive, one entry per video frame"),
            (good.replacen("[0.5, 1.0, 0.75, 0.75]", "[0.5, 1.0, 0.75]", 1), "frame_id 0, instance 0: 4 keypoints but 3 keypoint_scores; they must have the same length"),
            (good.replacen(", [130.0, 230.0]", "", 1).replacen("[0.5, 1.0, 0.75, 0.75]", "[0.5, 1.0, 0.75]", 1), "frame_id 0, instance 1: 4 keypoints, but the first instance has 3"),
            (good.replacen("\"frame_id\": 0", "\"frame_id\": 5", 1), "entry 0: frame_id 5; expected 0 (inferencer) or 1 (top-down demo): the file must start at the video's first frame"),
            ("{\"predictions\": []}".to_string(), "not an MMPose prediction file: expected a list of frames {\"frame_id\", \"instances\"}, a list of instances, {\"instances\": [...]} or {\"meta_info\", \"instance_info\"}"),
            ("[{\"frame_id\": 0, \"instances\": []}]".to_string(), "no instance in any frame and no `meta_info`, so the number of keypoints is unknown"),
            ("[{\"keypoints\": [[1, 2]], \"keypoint_scores\": [0.5]},]".to_string(), "malformed JSON: trailing comma at line 1 column 52"),
        ];
        for (i, (text, msg)) in cases.iter().enumerate() {
            let p = dir.path().join(format!("bad{i}.json"));
            std::fs::write(&p, text).unwrap();
            let e = read_mmpose_json(&p, InstancePick::HighestScore)
                .unwrap_err()
                .to_string();
            assert_eq!(e, format!("{}: {msg}", p.display()), "case {i}");
        }
    }
}
