//! OpenPose `--write_json` folders and Pose2Sim pose folders: one JSON file per frame.
//!
//! ```json
//! {"version": 1.3, "people": [{"person_id": [-1],
//!   "pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...],
//!   "face_keypoints_2d": [...], "hand_left_keypoints_2d": [...], "hand_right_keypoints_2d": [...],
//!   ...}]}
//! ```
//!
//! - Files: every `*_keypoints.json` directly in the folder (OpenPose's naming; then other
//!   `.json` files are ignored), else every `*.json` (Pose2Sim's `cam01.0000.json`, or any
//!   tool that writes one JSON per frame). The frame number is the run of digits that ends the
//!   name before `_keypoints.json` or `.json` (`video_000000000042_keypoints.json` and
//!   `cam01.0042.json` are frame 42); a `.json` name without one is an error. Row `f` of the
//!   result is frame number `f`, so frames without a file are missing (and a folder whose
//!   numbers start at 1 has an all-missing row 0). All files share one prefix (one camera per
//!   folder).
//! - Arrays: the flat `[x, y, c] * J` array of the [`OpenPoseKind`]; `c == 0` is a missing
//!   point; `c` is clamped to `[0, 1]`. Any other length than `3 J` is an error naming the
//!   file and person (and the keypoint set that length fits); every person's array is
//!   checked.
//! - No detection: a frame with no people, a person that is `{}` (Pose2Sim writes one where
//!   its association found nobody), and a person whose `pose_keypoints_2d` is absent or empty
//!   are all-missing, never an error. For the hands and the face, an empty array in a person
//!   that has a body means OpenPose did not compute that part (`--hand` / `--face` not given)
//!   and is an error.
//! - People: [`read_openpose_folder`] keeps `people[0]`; [`read_openpose_folder_pick`] takes an
//!   [`InstancePick`] (`HighestScore` = highest mean `c` over the kind's array; a person with
//!   no detection never wins over one with). This is a per-frame choice, not tracking.
//! - Keypoint set: [`OpenPoseKind::Pose`] names the set of `pose_keypoints_2d` (BODY_25,
//!   BODY_25B, COCO-18, or what other tools write in OpenPose's format: HALPE-26,
//!   COCO-WholeBody-133, COCO-17, AP-10K, AnimalPose). [`OpenPoseFolder::detect_set`] tells it
//!   only when that is unambiguous: from Pose2Sim's `Config.toml` (`[pose] pose_model`, in the
//!   folder or up to 3 above it), else from the array length when only one set has it; 75
//!   numbers (BODY_25 or BODY_25B) or 51 (COCO-17 or AP-10K) without a `Config.toml` is an
//!   error naming both candidates.
//!
//! Joint names: the set's (see [`crate::keypoint_sets`]); the hands use the names of ipet's
//! `hands` skeleton (`left_wrist, left_thumb1, left_thumb2, left_thumb3, left_thumb_tip,
//! left_index1, ...`: OpenPose's hand keypoint 1 (thumb CMC) is MANO's `thumb1`, 5 (index MCP)
//! `index1`, 4, 8, 12, 16, 20 the tips), so [`super::map_joints`] with `Skeleton::hands()` needs
//! no mapping; the face points are `face_0` ... `face_69`.

use super::{input_err, one_line, read_text, InstancePick, Instances2d, Keypoints2d};
use crate::keypoint_sets::KeypointSet;
use crate::pose2sim::{find_pose2sim_pose_model, CONFIG_SEARCH_LEVELS};
use crate::ImportError;
use ndarray::Array2;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// OpenPose BODY_25 keypoint names in model order.
pub const OPENPOSE_BODY25_JOINTS: [&str; 25] = crate::keypoint_sets::BODY25;

/// OpenPose COCO (18 keypoints) names in model order.
pub const OPENPOSE_COCO18_JOINTS: [&str; 18] = crate::keypoint_sets::COCO18;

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
    /// `pose_keypoints_2d`, holding this keypoint set.
    Pose(KeypointSet),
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
            Self::Pose(_) => "pose_keypoints_2d",
            Self::HandLeft => "hand_left_keypoints_2d",
            Self::HandRight => "hand_right_keypoints_2d",
            Self::Face => "face_keypoints_2d",
        }
    }

    /// Joint names, in the array's order.
    pub fn joint_names(self) -> Vec<String> {
        match self {
            Self::Pose(set) => set.joint_names(),
            Self::HandLeft => HAND_AS_MANO.iter().map(|n| format!("left_{n}")).collect(),
            Self::HandRight => HAND_AS_MANO.iter().map(|n| format!("right_{n}")).collect(),
            Self::Face => (0..70).map(|i| format!("face_{i}")).collect(),
        }
    }

    fn label(self) -> &'static str {
        match self {
            Self::Pose(set) => set.label(),
            Self::HandLeft => "left hand",
            Self::HandRight => "right hand",
            Self::Face => "face",
        }
    }

    fn hint(self, found: usize) -> String {
        match (self, found) {
            (Self::Pose(_), n) if n > 0 && n % 3 == 0 => {
                match KeypointSet::with_len(n / 3).as_slice() {
                    [] => String::new(),
                    [one] => format!("; this looks like {one}: pass --keypoints {}", one.flag()),
                    many => format!(
                        "; this looks like {}: pass {}",
                        many.iter()
                            .map(|s| s.label())
                            .collect::<Vec<_>>()
                            .join(" or "),
                        many.iter()
                            .map(|s| format!("--keypoints {}", s.flag()))
                            .collect::<Vec<_>>()
                            .join(" or ")
                    ),
                }
            }
            (Self::HandLeft | Self::HandRight, 0) => {
                "; OpenPose did not detect hands: run it with --hand".into()
            }
            (Self::Face, 0) => "; OpenPose did not detect faces: run it with --face".into(),
            _ => String::new(),
        }
    }
}

/// How [`OpenPoseFolder::detect_set`] decided the keypoint set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SetOrigin {
    /// Pose2Sim's `Config.toml` says so.
    Pose2SimConfig {
        /// The `Config.toml`.
        config: PathBuf,
        /// Its `[pose] pose_model`.
        pose_model: String,
    },
    /// The only set with this many keypoints.
    OnlySetWithLength {
        /// Keypoints per person.
        keypoints: usize,
        /// The first file with a person.
        file: PathBuf,
    },
}

impl std::fmt::Display for SetOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Pose2SimConfig { config, pose_model } => {
                write!(f, "pose_model = '{pose_model}' in {}", config.display())
            }
            Self::OnlySetWithLength { keypoints, file } => write!(
                f,
                "the only keypoint set with {keypoints} points (as in {})",
                file.display()
            ),
        }
    }
}

/// A folder of per-frame OpenPose-format JSON files (one camera), listed and checked.
#[derive(Debug, Clone)]
pub struct OpenPoseFolder {
    dir: PathBuf,
    files: Vec<(u64, PathBuf)>,
}

impl OpenPoseFolder {
    /// List the frame files of `dir` (see the module docs for the naming rules).
    pub fn open(dir: &Path) -> Result<Self, ImportError> {
        Ok(Self {
            dir: dir.to_path_buf(),
            files: frame_files(dir)?,
        })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Number of frame files.
    pub fn file_count(&self) -> usize {
        self.files.len()
    }

    /// The keypoint set of `pose_keypoints_2d`, when it can be told for sure: Pose2Sim's
    /// `Config.toml` in the folder or up to 3 folders above it, else the only set with the
    /// length of the first person's array. Errors: a `pose_model` ipet does not read; a length
    /// two sets share (BODY_25 / BODY_25B, COCO-17 / AP-10K) or no set has; no person in any
    /// file.
    pub fn detect_set(&self) -> Result<(KeypointSet, SetOrigin), ImportError> {
        if let Some((config, pose_model)) = find_pose2sim_pose_model(&self.dir)? {
            let set = KeypointSet::from_pose2sim_model(&pose_model).ok_or_else(|| {
                input_err(
                    &config,
                    format!(
                        "[pose] pose_model = '{pose_model}' is not a keypoint set ipet reads \
                         (BODY_25B, BODY_25, COCO, COCO_17, HALPE_26, COCO_133, ANIMAL2D_17); \
                         pass --keypoints with the set the JSON files hold"
                    ),
                )
            })?;
            return Ok((set, SetOrigin::Pose2SimConfig { config, pose_model }));
        }
        let key = "pose_keypoints_2d";
        for (_, path) in &self.files {
            let root = parse_file(path)?;
            for (pi, person) in people(path, &root)?.iter().enumerate() {
                let Some(n) = person
                    .as_object()
                    .and_then(|o| o.get(key))
                    .and_then(Value::as_array)
                    .map(Vec::len)
                    .filter(|&n| n > 0)
                else {
                    continue;
                };
                let place = format!("people[{pi}].{key} has {n} numbers");
                if n % 3 != 0 {
                    return Err(input_err(
                        path,
                        format!("{place}, not a multiple of 3 (x, y, score per keypoint)"),
                    ));
                }
                let k = n / 3;
                return match KeypointSet::with_len(k).as_slice() {
                    [one] => Ok((
                        *one,
                        SetOrigin::OnlySetWithLength {
                            keypoints: k,
                            file: path.clone(),
                        },
                    )),
                    [] => Err(input_err(
                        path,
                        format!(
                            "{place} ({k} keypoints), which no keypoint set ipet reads has \
                             (BODY_25 and BODY_25B 25, COCO-17 and AP-10K 17, COCO-18 18, \
                             HALPE-26 26, COCO-WholeBody 133, AnimalPose 20)"
                        ),
                    )),
                    many => Err(input_err(
                        path,
                        format!(
                            "{place} ({k} keypoints), which {} both have; say which with {}, or \
                             keep Pose2Sim's Config.toml (with [pose] pose_model) in the folder \
                             or up to {CONFIG_SEARCH_LEVELS} folders above it",
                            many.iter()
                                .map(|s| s.label())
                                .collect::<Vec<_>>()
                                .join(" and "),
                            many.iter()
                                .map(|s| format!("--keypoints {}", s.flag()))
                                .collect::<Vec<_>>()
                                .join(" or ")
                        ),
                    )),
                };
            }
        }
        Err(input_err(
            &self.dir,
            "no person with pose_keypoints_2d in any file, so the keypoint set cannot be told; \
             pass --keypoints",
        ))
    }

    /// Read every frame, choosing the person of each frame with `pick`.
    pub fn read(&self, kind: OpenPoseKind, pick: InstancePick) -> Result<Keypoints2d, ImportError> {
        let all = self.read_all(kind)?;
        let j = all.joints.len();
        let mut kp = Keypoints2d::missing(all.joints.clone(), all.frames.len());
        for (f, people) in all.frames.iter().enumerate() {
            let means: Vec<f64> = people
                .iter()
                .map(|a| a.rows().into_iter().map(|r| f64::from(r[2])).sum::<f64>() / j as f64)
                .collect();
            if let Some(p) = pick.choose(&means) {
                for (jj, r) in people[p].rows().into_iter().enumerate() {
                    kp.set(f, jj, f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
                }
            }
        }
        Ok(kp)
    }

    /// Every person of every frame (those with a detection of `kind`), in the file's order.
    pub fn read_all(&self, kind: OpenPoseKind) -> Result<Instances2d, ImportError> {
        let names = kind.joint_names();
        let j = names.len();
        let Some(last) = self.files.last().map(|(n, _)| *n) else {
            return Err(input_err(&self.dir, "no frame files"));
        };
        let frames = usize::try_from(last)
            .ok()
            .and_then(|l| l.checked_add(1))
            .filter(|&f| f <= 100 * self.files.len() + 10_000)
            .ok_or_else(|| {
                input_err(
                    &self.dir,
                    format!(
                        "the highest frame number is {last} but there are only {} files; the \
                         number that ends each file name must be the frame number",
                        self.files.len()
                    ),
                )
            })?;
        let mut out = Instances2d {
            joints: names,
            frames: vec![Vec::new(); frames],
        };
        for (frame, path) in &self.files {
            let f = *frame as usize;
            let root = parse_file(path)?;
            let people = people(path, &root)?;
            for (pi, person) in people.iter().enumerate() {
                // a person without a detection of `kind` stays in the list (all missing), so
                // that indices are the file's
                let mut a = Array2::from_elem((j, 3), f32::NAN);
                a.column_mut(2).fill(0.0);
                if let Some(arr) = person_array(path, pi, person, kind, j)? {
                    for (jj, xyc) in arr.chunks_exact(3).enumerate() {
                        let c = xyc[2].clamp(0.0, 1.0);
                        if c > 0.0 && xyc[0].is_finite() && xyc[1].is_finite() {
                            a[[jj, 0]] = xyc[0] as f32;
                            a[[jj, 1]] = xyc[1] as f32;
                            a[[jj, 2]] = c as f32;
                        } else {
                            a[[jj, 2]] = 0.0;
                        }
                    }
                }
                out.frames[f].push(a);
            }
        }
        Ok(out)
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
    OpenPoseFolder::open(dir)?.read(kind, pick)
}

fn parse_file(path: &Path) -> Result<Value, ImportError> {
    let text = read_text(path)?;
    serde_json::from_str(&text).map_err(|e| {
        input_err(
            path,
            format!("malformed JSON: {}", one_line(&e.to_string())),
        )
    })
}

fn people<'a>(path: &Path, root: &'a Value) -> Result<&'a Vec<Value>, ImportError> {
    root.get("people")
        .and_then(Value::as_array)
        .ok_or_else(|| input_err(path, "no `people` list; is this an OpenPose JSON file?"))
}

/// The person's flat array of `kind`, checked; `None` where the person has no detection.
fn person_array(
    path: &Path,
    pi: usize,
    person: &Value,
    kind: OpenPoseKind,
    j: usize,
) -> Result<Option<Vec<f64>>, ImportError> {
    let obj = person.as_object().ok_or_else(|| {
        input_err(
            path,
            format!("people[{pi}] is not an object {{\"pose_keypoints_2d\": [...], ...}}"),
        )
    })?;
    if obj.is_empty() {
        return Ok(None);
    }
    let arr = match obj.get(kind.key()) {
        None if matches!(kind, OpenPoseKind::Pose(_)) => return Ok(None),
        None => {
            return Err(input_err(
                path,
                format!("people[{pi}]: no `{}` list", kind.key()),
            ))
        }
        Some(v) => v
            .as_array()
            .ok_or_else(|| input_err(path, format!("people[{pi}].{} is not a list", kind.key())))?,
    };
    if arr.is_empty() && matches!(kind, OpenPoseKind::Pose(_)) {
        return Ok(None);
    }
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
    Ok(Some(vals))
}

/// `(frame number, path)` of every frame file in `dir`, sorted by number.
fn frame_files(dir: &Path) -> Result<Vec<(u64, PathBuf)>, ImportError> {
    let rd = std::fs::read_dir(dir)
        .map_err(|e| input_err(dir, format!("cannot list the folder: {e}")))?;
    let mut json: Vec<(String, PathBuf)> = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| input_err(dir, format!("cannot list the folder: {e}")))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let path = entry.path();
        if name.ends_with(".json") && !path.is_dir() {
            json.push((name, path));
        }
    }
    let openpose_naming = json.iter().any(|(n, _)| n.ends_with("_keypoints.json"));
    let suffix = if openpose_naming {
        "_keypoints.json"
    } else {
        ".json"
    };
    let mut out: Vec<(u64, PathBuf, String)> = Vec::new();
    for (name, path) in json {
        let Some(stem) = name.strip_suffix(suffix) else {
            continue;
        };
        let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        if digits == 0 {
            return Err(input_err(
                &path,
                format!(
                    "no frame number before `{suffix}`; name the frames <name><number>{suffix} \
                     (OpenPose: <name>_<12-digit number>_keypoints.json, Pose2Sim: \
                     <camera>.<number>.json), or move this file out of the folder"
                ),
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
            "no *_keypoints.json or numbered *.json files; is this an OpenPose --write_json \
             folder or a Pose2Sim pose folder (camNN_json)?",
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
        let kp = read_openpose_folder(&dir, OpenPoseKind::Pose(KeypointSet::Body25)).unwrap();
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
        let best = read_openpose_folder_pick(
            &dir,
            OpenPoseKind::Pose(KeypointSet::Body25),
            InstancePick::HighestScore,
        )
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
        let e = read_openpose_folder(&dir, OpenPoseKind::Pose(KeypointSet::Body25))
            .unwrap_err()
            .to_string();
        let f = dir.join("cam2_000000000001_keypoints.json");
        assert_eq!(
            e,
            format!(
                "{}: people[0].pose_keypoints_2d: 54 numbers, expected 75 (25 BODY_25 keypoints x 3); \
                 this looks like COCO-18: pass --keypoints coco18",
                f.display()
            )
        );
        let tmp = tempfile::tempdir().unwrap();
        let e = read_openpose_folder(tmp.path(), OpenPoseKind::Pose(KeypointSet::Body25))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "{}: no *_keypoints.json or numbered *.json files; is this an OpenPose --write_json folder or a Pose2Sim pose folder (camNN_json)?",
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
        let e = read_openpose_folder(tmp.path(), OpenPoseKind::Pose(KeypointSet::Body25))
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
        let e = read_openpose_folder(tmp.path(), OpenPoseKind::Pose(KeypointSet::Body25))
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

    /// `(frame, joint)` row of `kp` as `[x, y, score]`.
    fn at(kp: &Keypoints2d, f: usize, j: usize) -> Vec<f32> {
        kp.data.slice(s![f, j, ..]).to_vec()
    }

    fn associated(cam: &str) -> PathBuf {
        pose2sim_data(&format!(
            "S00_P00_T01_BalancingTrial/pose-associated/cam{cam}_json"
        ))
    }

    #[test]
    fn import_pose2sim_folder_is_body25b_from_its_config() {
        let folder = OpenPoseFolder::open(&associated("01")).unwrap();
        assert_eq!(folder.file_count(), 60);
        let (set, origin) = folder.detect_set().unwrap();
        assert_eq!(set, KeypointSet::Body25B);
        let SetOrigin::Pose2SimConfig { config, pose_model } = &origin else {
            panic!("{origin:?}");
        };
        assert_eq!(pose_model, "BODY_25B");
        assert_eq!(
            config,
            &std::fs::canonicalize(pose2sim_data("Config.toml")).unwrap()
        );
        let kp = folder
            .read(OpenPoseKind::Pose(set), InstancePick::Index(0))
            .unwrap();
        assert_eq!(kp.data.shape(), &[60, 25, 3]);
        // cam01.0000.json, BODY_25B order: 0 Nose, 1 LEye, 11 LHip, 12 RHip, 17 UpperNeck.
        assert_eq!(kp.joints[1], "LEye");
        assert_eq!(kp.joints[17], "UpperNeck");
        assert_same(&at(&kp, 0, 0), &[505.232, 431.63, 0.664216]);
        assert_same(&at(&kp, 0, 1), &[515.849, 410.613, 0.60741]);
        assert_same(&at(&kp, 0, 11), &[478.869, 736.483, 0.675958]);
        assert_same(&at(&kp, 0, 12), &[389.456, 725.953, 0.649799]);
        assert_same(&at(&kp, 0, 17), &[463.158, 463.215, 0.64987]);
        assert_same(&at(&kp, 0, 18), &[515.746, 342.25, 0.685157]);
        // Every frame has the participant.
        let detected = (0..60)
            .filter(|&f| kp.data.slice(s![f, .., 2]).iter().any(|&c| c > 0.0))
            .count();
        assert_eq!(detected, 60);
    }

    #[test]
    fn import_pose2sim_empty_person_is_a_frame_without_detection() {
        // cam03.0052.json is {"people": [{}]}: Pose2Sim's association found nobody.
        for pick in [InstancePick::Index(0), InstancePick::HighestScore] {
            let kp = read_openpose_folder_pick(
                &associated("03"),
                OpenPoseKind::Pose(KeypointSet::Body25B),
                pick,
            )
            .unwrap();
            assert_eq!(kp.frames(), 60);
            assert!(kp.data.slice(s![52, .., 0..2]).iter().all(|v| v.is_nan()));
            assert!(kp.data.slice(s![52, .., 2]).iter().all(|&c| c == 0.0));
            assert_same(&at(&kp, 51, 17), &[373.847, 678.736, 0.510761]);
            let detected = (0..60)
                .filter(|&f| kp.data.slice(s![f, .., 2]).iter().any(|&c| c > 0.0))
                .count();
            assert_eq!(detected, 59);
        }
        // An empty `people`, an empty pose array and a person without one: no detection.
        let tmp = tempfile::tempdir().unwrap();
        let full = format!("[{}]", vec!["1.0, 2.0, 0.5"; 25].join(", "));
        for (i, body) in [
            r#"{"people": []}"#.to_string(),
            r#"{"people": [{"pose_keypoints_2d": []}]}"#.to_string(),
            r#"{"people": [{"person_id": [-1]}]}"#.to_string(),
            format!(r#"{{"people": [{{}}, {{"pose_keypoints_2d": {full}}}]}}"#),
        ]
        .iter()
        .enumerate()
        {
            std::fs::write(tmp.path().join(format!("c.{i}.json")), body).unwrap();
        }
        let kind = OpenPoseKind::Pose(KeypointSet::Body25);
        let first = read_openpose_folder(tmp.path(), kind).unwrap();
        assert_eq!(first.frames(), 4);
        assert!(first.data.slice(s![.., .., 2]).iter().all(|&c| c == 0.0));
        // With the highest score, a detected person wins over `{}`.
        let best = read_openpose_folder_pick(tmp.path(), kind, InstancePick::HighestScore).unwrap();
        assert!(best.data.slice(s![0..3, .., 2]).iter().all(|&c| c == 0.0));
        assert_same(&at(&best, 3, 24), &[1.0, 2.0, 0.5]);
    }

    #[test]
    fn import_openpose_75_numbers_without_config_is_refused() {
        // A folder three levels deep in a temporary folder: no Config.toml within reach.
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("a/b/cam01_json");
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["cam01.0000.json", "cam01.0001.json"] {
            std::fs::copy(associated("01").join(f), dir.join(f)).unwrap();
        }
        let folder = OpenPoseFolder::open(&dir).unwrap();
        let e = folder.detect_set().unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: people[0].pose_keypoints_2d has 75 numbers (25 keypoints), which BODY_25 and \
                 BODY_25B both have; say which with --keypoints body25 or --keypoints body25b, or \
                 keep Pose2Sim's Config.toml (with [pose] pose_model) in the folder or up to 3 \
                 folders above it",
                dir.join("cam01.0000.json").display()
            )
        );
        // A Config.toml within reach decides; the nearest one with a pose_model wins.
        std::fs::write(
            tmp.path().join("a/Config.toml"),
            "[pose]\npose_model = 'BODY_25'\n",
        )
        .unwrap();
        std::fs::write(
            tmp.path().join("a/b/Config.toml"),
            "[project]\nframe_rate = 60\n",
        )
        .unwrap();
        let (set, origin) = folder.detect_set().unwrap();
        assert_eq!(set, KeypointSet::Body25);
        assert!(
            origin.to_string().starts_with("pose_model = 'BODY_25' in "),
            "{origin}"
        );
        std::fs::write(
            tmp.path().join("a/Config.toml"),
            "[pose]\npose_model = 'BODY_135'\n",
        )
        .unwrap();
        let e = folder.detect_set().unwrap_err().to_string();
        assert!(e.contains("Config.toml: [pose] pose_model = 'BODY_135' is not a keypoint set"));
        assert!(
            e.ends_with("pass --keypoints with the set the JSON files hold"),
            "{e}"
        );
        std::fs::write(tmp.path().join("a/Config.toml"), "[pose\n").unwrap();
        let e = folder.detect_set().unwrap_err().to_string();
        assert!(e.contains("Config.toml: malformed TOML: "), "{e}");
        assert!(!e.contains('\n'), "{e}");

        // A length only one set has is enough (78 numbers: HALPE-26); 51 is COCO-17 or AP-10K.
        let one = |n: usize, file: &str| -> String {
            let arr = vec!["1.0"; n].join(", ");
            let d = tmp.path().join(format!("x/y/{file}"));
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(
                d.join("v.7.json"),
                format!(r#"{{"people": [{{}}, {{"pose_keypoints_2d": [{arr}]}}]}}"#),
            )
            .unwrap();
            match OpenPoseFolder::open(&d).unwrap().detect_set() {
                Ok((s, o)) => format!("{s} / {o}"),
                Err(e) => e.to_string(),
            }
        };
        assert!(
            one(78, "h").starts_with("HALPE-26 / the only keypoint set with 26 points"),
            "{}",
            one(78, "h")
        );
        let e = one(51, "c");
        assert!(e.contains("people[1].pose_keypoints_2d has 51 numbers (17 keypoints), which COCO-17 and AP-10K both have; say which with --keypoints coco17 or --keypoints ap10k"), "{e}");
        let e = one(63, "u");
        assert!(
            e.contains("(21 keypoints), which no keypoint set ipet reads has"),
            "{e}"
        );
    }

    #[test]
    fn import_openpose_frame_file_names() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path();
        let empty = r#"{"people": []}"#;
        std::fs::write(p.join("cam01.0003.json"), empty).unwrap();
        std::fs::write(p.join("cam01.0001.json"), empty).unwrap();
        let f = OpenPoseFolder::open(p).unwrap();
        assert_eq!(f.file_count(), 2);
        let kp = f
            .read(
                OpenPoseKind::Pose(KeypointSet::Coco18),
                InstancePick::Index(0),
            )
            .unwrap();
        assert_eq!(kp.data.shape(), &[4, 18, 3]);
        // A .json without a frame number among numbered ones is an error naming it.
        std::fs::write(p.join("summary.json"), "{}").unwrap();
        let e = OpenPoseFolder::open(p).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!(
                "{}: no frame number before `.json`",
                p.join("summary.json").display()
            )),
            "{e}"
        );
        // OpenPose's own naming takes precedence: other .json files are then not frames.
        std::fs::write(p.join("cam01_000000000000_keypoints.json"), empty).unwrap();
        let f = OpenPoseFolder::open(p).unwrap();
        assert_eq!(f.file_count(), 1);
        // Two recordings in one folder.
        let q = tempfile::tempdir().unwrap();
        std::fs::write(q.path().join("cam01.0000.json"), empty).unwrap();
        std::fs::write(q.path().join("cam02.0001.json"), empty).unwrap();
        let e = OpenPoseFolder::open(q.path()).unwrap_err().to_string();
        assert!(
            e.contains("files of different recordings (`cam01....` and `cam02....`)"),
            "{e}"
        );
    }

    #[test]
    fn import_pose2sim_raw_folder_keeps_people_0() {
        // The raw detector output: 2 people in cam01/cam02 frame 0 (the participant first).
        let dir = pose2sim_data("S00_P00_T01_BalancingTrial/pose/cam02_json");
        let f = OpenPoseFolder::open(&dir).unwrap();
        assert_eq!(f.detect_set().unwrap().0, KeypointSet::Body25B);
        let kind = OpenPoseKind::Pose(KeypointSet::Body25B);
        let first = f.read(kind, InstancePick::Index(0)).unwrap();
        let second = f.read(kind, InstancePick::Index(1)).unwrap();
        assert_eq!(first.frames(), 60);
        assert_same(&at(&first, 0, 17), &[568.23, 515.636, 0.704291]);
        assert_same(&at(&second, 0, 17), &[810.224, 552.589, 0.368323]);
        // The participant also has the higher mean score (0.62 vs 0.33).
        let best = f.read(kind, InstancePick::HighestScore).unwrap();
        assert_same(&at(&best, 0, 17), &at(&first, 0, 17));
    }
}
