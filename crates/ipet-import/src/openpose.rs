//! OpenPose `--write_json` folders: one `<prefix><number>_keypoints.json` per frame.
//!
//! ```json
//! {"version": 1.3, "people": [{"person_id": [-1],
//!   "pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...],
//!   "face_keypoints_2d": [...], "hand_left_keypoints_2d": [...], "hand_right_keypoints_2d": [...],
//!   ...}]}
//! ```
//!
//! - Files: every `*_keypoints.json` directly in the folder. The frame number is the run of
//!   digits that ends the name before `_keypoints.json` (`video_000000000042_keypoints.json` is
//!   frame 42); row `f` of the result is frame number `f`, so frames without a file are
//!   missing (and a folder whose numbers start at 1 has an all-missing row 0). All files share
//!   one prefix (one camera per folder).
//! - Arrays: the flat `[x, y, c] * J` array of the [`OpenPoseKind`]; `c == 0` is a missing
//!   point; `c` is clamped to `[0, 1]`. An empty array means OpenPose did not compute that
//!   part (`--hand` / `--face` not given) and is an error; any other length than `3 J` is an
//!   error naming the file and person. Every person's array is checked.
//! - People: [`read_openpose_folder`] keeps `people[0]`; [`read_openpose_folder_pick`] takes an
//!   [`InstancePick`] (`HighestScore` = highest mean `c` over the kind's array). A frame with
//!   no people is all missing.
//!
//! Joint names: BODY_25 and COCO-18 use OpenPose's names ([`OPENPOSE_BODY25_JOINTS`],
//! [`OPENPOSE_COCO18_JOINTS`]); the hands use the names of ipet's `hands` skeleton
//! (`left_wrist, left_thumb1, left_thumb2, left_thumb3, left_thumb_tip, left_index1, ...`:
//! OpenPose's hand keypoint 1 (thumb CMC) is MANO's `thumb1`, 5 (index MCP) `index1`, 4, 8, 12,
//! 16, 20 the tips), so [`super::map_joints`] with `Skeleton::hands()` needs no mapping; the
//! face points are `face_0` ... `face_69`.

use super::{input_err, one_line, read_text, InstancePick, Keypoints2d};
use crate::ImportError;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// OpenPose BODY_25 keypoint names in model order.
pub const OPENPOSE_BODY25_JOINTS: [&str; 25] = [
    "Nose",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "MidHip",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "REye",
    "LEye",
    "REar",
    "LEar",
    "LBigToe",
    "LSmallToe",
    "LHeel",
    "RBigToe",
    "RSmallToe",
    "RHeel",
];

/// OpenPose COCO (18 keypoints) names in model order.
pub const OPENPOSE_COCO18_JOINTS: [&str; 18] = [
    "Nose",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "REye",
    "LEye",
    "REar",
    "LEar",
];

/// OpenPose hand keypoints 0..20 as MANO joint names (without the side prefix).
const HAND_AS_MANO: [&str; 21] = [
    "wrist",
    "thumb1",
    "thumb2",
    "thumb3",
    "thumb_tip",
    "index1",
    "index2",
    "index3",
    "index_tip",
    "middle1",
    "middle2",
    "middle3",
    "middle_tip",
    "ring1",
    "ring2",
    "ring3",
    "ring_tip",
    "pinky1",
    "pinky2",
    "pinky3",
    "pinky_tip",
];

/// Which OpenPose array to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OpenPoseKind {
    /// `pose_keypoints_2d` of the BODY_25 model (25 points).
    Body25,
    /// `pose_keypoints_2d` of the COCO model (18 points).
    Coco18,
    /// `hand_left_keypoints_2d` (21 points).
    HandLeft,
    /// `hand_right_keypoints_2d` (21 points).
    HandRight,
    /// `face_keypoints_2d` (70 points).
    Face,
}

impl OpenPoseKind {
    /// The JSON key of the flat array.
    pub fn key(self) -> &'static str {
        match self {
            Self::Body25 | Self::Coco18 => "pose_keypoints_2d",
            Self::HandLeft => "hand_left_keypoints_2d",
            Self::HandRight => "hand_right_keypoints_2d",
            Self::Face => "face_keypoints_2d",
        }
    }

    /// Joint names, in OpenPose's order.
    pub fn joint_names(self) -> Vec<String> {
        let s = |a: &[&str]| a.iter().map(|n| n.to_string()).collect();
        match self {
            Self::Body25 => s(&OPENPOSE_BODY25_JOINTS),
            Self::Coco18 => s(&OPENPOSE_COCO18_JOINTS),
            Self::HandLeft => HAND_AS_MANO.iter().map(|n| format!("left_{n}")).collect(),
            Self::HandRight => HAND_AS_MANO.iter().map(|n| format!("right_{n}")).collect(),
            Self::Face => (0..70).map(|i| format!("face_{i}")).collect(),
        }
    }

    fn label(self) -> &'static str {
        match self {
            Self::Body25 => "BODY_25",
            Self::Coco18 => "COCO-18",
            Self::HandLeft => "left hand",
            Self::HandRight => "right hand",
            Self::Face => "face",
        }
    }

    fn hint(self, found: usize) -> &'static str {
        match (self, found) {
            (Self::Body25, 54) => "; this looks like the COCO model: read it as Coco18",
            (Self::Coco18, 75) => "; this looks like BODY_25: read it as Body25",
            (Self::HandLeft | Self::HandRight, 0) => {
                "; OpenPose did not detect hands: run it with --hand"
            }
            (Self::Face, 0) => "; OpenPose did not detect faces: run it with --face",
            _ => "",
        }
    }
}

/// Read an OpenPose JSON folder, keeping `people[0]` of each frame.
pub fn read_openpose_folder(dir: &Path, kind: OpenPoseKind) -> Result<Keypoints2d, ImportError> {
    read_openpose_folder_pick(dir, kind, InstancePick::Index(0))
}

/// Read an OpenPose JSON folder, choosing the person of each frame with `pick`.
pub fn read_openpose_folder_pick(
    dir: &Path,
    kind: OpenPoseKind,
    pick: InstancePick,
) -> Result<Keypoints2d, ImportError> {
    let files = frame_files(dir)?;
    let names = kind.joint_names();
    let j = names.len();
    let Some(last) = files.last().map(|(n, _)| *n) else {
        return Err(input_err(dir, "no *_keypoints.json files"));
    };
    let frames = usize::try_from(last)
        .ok()
        .and_then(|l| l.checked_add(1))
        .filter(|&f| f <= 100 * files.len() + 10_000)
        .ok_or_else(|| {
            input_err(
                dir,
                format!(
                    "the highest frame number is {last} but there are only {} files; the number \
                     before `_keypoints.json` must be the frame number",
                    files.len()
                ),
            )
        })?;
    let mut kp = Keypoints2d::missing(names, frames);
    for (frame, path) in &files {
        let f = *frame as usize;
        let text = read_text(path)?;
        let root: Value = serde_json::from_str(&text).map_err(|e| {
            input_err(
                path,
                format!("malformed JSON: {}", one_line(&e.to_string())),
            )
        })?;
        let people = root
            .get("people")
            .and_then(Value::as_array)
            .ok_or_else(|| input_err(path, "no `people` list; is this an OpenPose JSON file?"))?;
        let mut arrays: Vec<Vec<f64>> = Vec::with_capacity(people.len());
        for (pi, person) in people.iter().enumerate() {
            let arr = person
                .get(kind.key())
                .and_then(Value::as_array)
                .ok_or_else(|| {
                    input_err(path, format!("people[{pi}]: no `{}` list", kind.key()))
                })?;
            if arr.len() != 3 * j {
                return Err(input_err(
                    path,
                    format!(
                        "people[{pi}].{}: {} numbers, expected {} ({j} {} keypoints x 3){}",
                        kind.key(),
                        arr.len(),
                        3 * j,
                        kind.label(),
                        kind.hint(arr.len())
                    ),
                ));
            }
            let mut vals = Vec::with_capacity(arr.len());
            for (i, v) in arr.iter().enumerate() {
                let x = v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                    input_err(
                        path,
                        format!("people[{pi}].{}[{i}] is not a number", kind.key()),
                    )
                })?;
                vals.push(x);
            }
            arrays.push(vals);
        }
        let means: Vec<f64> = arrays
            .iter()
            .map(|a| a.iter().skip(2).step_by(3).sum::<f64>() / j as f64)
            .collect();
        if let Some(p) = pick.choose(&means) {
            for (jj, xyc) in arrays[p].chunks_exact(3).enumerate() {
                kp.set(f, jj, xyc[0], xyc[1], xyc[2].clamp(0.0, 1.0));
            }
        }
    }
    Ok(kp)
}

/// `(frame number, path)` of every `*_keypoints.json` in `dir`, sorted by number.
fn frame_files(dir: &Path) -> Result<Vec<(u64, PathBuf)>, ImportError> {
    let rd = std::fs::read_dir(dir)
        .map_err(|e| input_err(dir, format!("cannot list the folder: {e}")))?;
    let mut out: Vec<(u64, PathBuf, String)> = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| input_err(dir, format!("cannot list the folder: {e}")))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix("_keypoints.json") else {
            continue;
        };
        let path = entry.path();
        let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        if digits == 0 {
            return Err(input_err(
                &path,
                "no frame number before `_keypoints.json`; OpenPose names frames \
                 <name>_<12-digit number>_keypoints.json",
            ));
        }
        let (prefix, num) = stem.split_at(stem.len() - digits);
        let n: u64 = num
            .parse()
            .map_err(|_| input_err(&path, format!("frame number `{num}` is too large")))?;
        out.push((n, path, prefix.to_string()));
    }
    if out.is_empty() {
        return Err(input_err(
            dir,
            "no *_keypoints.json files; is this an OpenPose --write_json folder?",
        ));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
    for w in out.windows(2) {
        if w[0].2 != w[1].2 {
            return Err(input_err(
                dir,
                format!(
                    "files of different recordings (`{}...` and `{}...`); put each camera's JSON \
                     files in a folder of their own",
                    w[0].2, w[1].2
                ),
            ));
        }
        if w[0].0 == w[1].0 {
            return Err(input_err(
                dir,
                format!(
                    "two files for frame {}: {} and {}",
                    w[0].0,
                    file_name(&w[0].1),
                    file_name(&w[1].1)
                ),
            ));
        }
    }
    Ok(out.into_iter().map(|(n, p, _)| (n, p)).collect())
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::super::map_joints;
    use super::super::test_util::*;
    use super::*;
    use ndarray::s;

    const NAN: f32 = f32::NAN;

    #[test]
    fn import_openpose_folder_body25() {
        let dir = fixture("openpose");
        let kp = read_openpose_folder(&dir, OpenPoseKind::Body25).unwrap();
        assert_eq!(kp.joints.len(), 25);
        assert_eq!(kp.joints[8], "MidHip");
        assert_eq!(kp.data.shape(), &[3, 25, 3]);
        // Frame 0, people[0]: Nose, Neck, and MidHip; c = 0 elsewhere.
        assert_same(
            &kp.data.slice(s![0, 0, ..]).to_vec(),
            &[320.5, 100.25, 0.875],
        );
        assert_same(&kp.data.slice(s![0, 1, ..]).to_vec(), &[321.0, 140.0, 0.75]);
        assert_same(&kp.data.slice(s![0, 8, ..]).to_vec(), &[322.0, 260.0, 0.5]);
        assert_same(&kp.data.slice(s![0, 2, ..]).to_vec(), &[NAN, NAN, 0.0]);
        // Frame 1 has no people.
        assert!(kp.data.slice(s![1, .., 0]).iter().all(|v| v.is_nan()));
        assert!(kp.data.slice(s![1, .., 2]).iter().all(|v| *v == 0.0));
        // Frame 2: people[0] is the low-confidence one.
        assert_same(&kp.data.slice(s![2, 0, ..]).to_vec(), &[10.0, 20.0, 0.125]);
        let finite = kp
            .data
            .slice(s![.., .., 0])
            .iter()
            .filter(|v| v.is_finite())
            .count();
        assert_eq!(finite, 3 + 1);
        // Highest mean confidence picks people[1] in frame 2.
        let best =
            read_openpose_folder_pick(&dir, OpenPoseKind::Body25, InstancePick::HighestScore)
                .unwrap();
        assert_same(
            &best.data.slice(s![2, 0, ..]).to_vec(),
            &[330.0, 105.0, 1.0],
        );
        assert_same(
            &best.data.slice(s![2, 1, ..]).to_vec(),
            &[331.0, 145.0, 0.5],
        );
        assert_same(
            &best
                .data
                .slice(s![0, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>(),
            &kp.data
                .slice(s![0, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>(),
        );
    }

    #[test]
    fn import_openpose_hands_use_ipet_hand_names() {
        let dir = fixture("openpose");
        let kp = read_openpose_folder(&dir, OpenPoseKind::HandRight).unwrap();
        assert_eq!(kp.joints[0], "right_wrist");
        assert_eq!(kp.joints[4], "right_thumb_tip");
        assert_eq!(kp.joints[5], "right_index1");
        assert_same(&kp.data.slice(s![0, 0, ..]).to_vec(), &[400.0, 300.0, 0.75]);
        assert_same(&kp.data.slice(s![0, 8, ..]).to_vec(), &[410.0, 280.0, 0.5]);
        let hands = ipet_core::Skeleton::hands();
        let m = map_joints(&kp, &hands, None).unwrap();
        assert_eq!(m.shape(), &[3, 42, 3]);
        let wrist = hands.index_of("right_wrist").unwrap();
        let index_tip = hands.index_of("right_index_tip").unwrap();
        assert_same(&m.slice(s![0, wrist, ..]).to_vec(), &[400.0, 300.0, 0.75]);
        assert_same(
            &m.slice(s![0, index_tip, ..]).to_vec(),
            &[410.0, 280.0, 0.5],
        );
        assert!(m.slice(s![.., 0..21, 0]).iter().all(|v| v.is_nan()));
        // Every OpenPose hand name is a joint of ipet's hands skeleton.
        for n in OpenPoseKind::HandLeft.joint_names() {
            assert!(hands.index_of(&n).is_some(), "{n}");
        }
        let e = read_openpose_folder(&dir, OpenPoseKind::Face)
            .unwrap_err()
            .to_string();
        let f = dir.join("cam1_000000000000_keypoints.json");
        assert_eq!(e, format!("{}: people[0].face_keypoints_2d: 0 numbers, expected 210 (70 face keypoints x 3); OpenPose did not detect faces: run it with --face", f.display()));
    }

    #[test]
    fn import_openpose_errors_name_the_frame_file() {
        let dir = fixture("openpose_bad");
        let e = read_openpose_folder(&dir, OpenPoseKind::Body25)
            .unwrap_err()
            .to_string();
        let f = dir.join("cam2_000000000001_keypoints.json");
        assert_eq!(
            e,
            format!(
                "{}: people[0].pose_keypoints_2d: 54 numbers, expected 75 (25 BODY_25 keypoints x 3); \
                 this looks like the COCO model: read it as Coco18",
                f.display()
            )
        );
        let tmp = tempfile::tempdir().unwrap();
        let e = read_openpose_folder(tmp.path(), OpenPoseKind::Body25)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "{}: no *_keypoints.json files; is this an OpenPose --write_json folder?",
                tmp.path().display()
            )
        );
        std::fs::write(
            tmp.path().join("a_000000000000_keypoints.json"),
            "{\"people\": []}",
        )
        .unwrap();
        std::fs::write(
            tmp.path().join("b_000000000001_keypoints.json"),
            "{\"people\": []}",
        )
        .unwrap();
        let e = read_openpose_folder(tmp.path(), OpenPoseKind::Body25)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("files of different recordings (`a_...` and `b_...`)"),
            "{e}"
        );
        std::fs::remove_file(tmp.path().join("b_000000000001_keypoints.json")).unwrap();
        std::fs::write(
            tmp.path().join("a_000000000003_keypoints.json"),
            "{\"people\": [}",
        )
        .unwrap();
        let e = read_openpose_folder(tmp.path(), OpenPoseKind::Body25)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(&format!(
                "{}: malformed JSON: ",
                tmp.path().join("a_000000000003_keypoints.json").display()
            )),
            "{e}"
        );
    }
}
