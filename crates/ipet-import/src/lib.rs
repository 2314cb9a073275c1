//! `ipet import`'s readers: the files other capture tools write, as ipet's 2D keypoints and
//! calibrations (a crate of its own, apart from the triangulation it feeds).
//!
//! | tool | reader | what |
//! |---|---|---|
//! | DeepLabCut | [`read_deeplabcut_csv`], [`read_deeplabcut_csv_individual`], [`read_deeplabcut_csv_all`] | `analyze_videos` prediction CSV (single- and multi-animal) |
//! | DeepLabCut | [`read_deeplabcut_h5`], [`read_deeplabcut_h5_individual`], [`read_deeplabcut_h5_all`]; [`read_deeplabcut`], [`read_deeplabcut_all`] (by extension) | the prediction `.h5` (pandas/PyTables table `df_with_missing`, single- and multi-animal) |
//! | SLEAP | [`read_sleap_analysis`], [`read_sleap_analysis_track`], [`read_sleap_analysis_all`] | analysis `.h5` (`tracks`, `node_names`, `track_names`, `point_scores`, `track_occupancy`) |
//! | MMPose | [`read_mmpose_json`] | inferencer `--pred-out-dir` JSON, `topdown_demo_with_mmdet.py --save-predictions` JSON |
//! | OpenPose, Pose2Sim | [`OpenPoseFolder`], [`read_openpose_folder`], [`read_openpose_folder_pick`] | a folder of per-frame JSON (`*_keypoints.json`, or any `*.json` whose name ends in the frame number, as Pose2Sim's `cam01.0000.json`) |
//! | Pose2Sim | [`read_pose2sim_calibration`], [`find_pose2sim_pose_model`] | `Calib.toml`; `Config.toml`'s `[pose] pose_model` |
//! | EasyMocap | [`read_easymocap_calibration`], [`read_easymocap_calibration_sized`] | `intri.yml` + `extri.yml` (OpenCV FileStorage YAML) |
//!
//! The 2D readers return [`Keypoints2d`]: one camera's `(F, J, 3)` array of `x, y, score`
//! (pixels of the distorted image, score in `[0, 1]`) in `float32`, with `x = y = NaN` and
//! `score = 0` where a joint is missing, and the tool's joint names. Row `f` is frame `f` as the
//! tool numbers it (see each reader). [`map_joints`] (by name or a name → name mapping) or
//! [`map_joints_table`] (a shipped map of a [`KeypointSet`], with averaged joints) then
//! reorders the columns into an ipet skeleton's joint order, which is the layout of
//! `keypoints2d/<camera>.npz` (`docs/FORMATS.md`); write it with `ipet_core::npz::NpzOut`.
//!
//! Which keypoint set a file holds ([`keypoint_sets`]) is never assumed: it is given, or read
//! from Pose2Sim's `Config.toml`, or the only set with the file's number of keypoints
//! ([`OpenPoseFolder::detect_set`]); BODY_25 and BODY_25B (or COCO-17 and AP-10K) are told apart
//! only by the first two.
//!
//! Across all readers: a score of exactly 0 (after clamping, for MMPose) means *missing*, so
//! its `x, y` become NaN; any other non-finite number in a file is an error.
//!
//! Every error is an [`ImportError::Input`] whose one-line message names the file, the place
//! (line, column, key, frame, person) and what is wrong or what to do. [`map_joints`] and
//! [`map_joints_table`] return [`ImportError::Invalid`] (they read no file).

pub mod associate;
mod deeplabcut;
mod deeplabcut_h5;
mod easymocap;
mod h5;
pub mod keypoint_sets;
mod mmpose;
mod opencv_yaml;
mod openpose;
mod pickle;
mod pose2sim;
mod sleap;

pub use associate::{associate, AssocOptions, Association, Instances2d, Subject, Track};
pub use deeplabcut::{
    read_deeplabcut_csv, read_deeplabcut_csv_all, read_deeplabcut_csv_individual,
};
pub use deeplabcut_h5::{
    read_deeplabcut, read_deeplabcut_all, read_deeplabcut_h5, read_deeplabcut_h5_all,
    read_deeplabcut_h5_individual,
};
pub use easymocap::{read_easymocap_calibration, read_easymocap_calibration_sized};
pub use keypoint_sets::{
    animalpose_to_dog_mapping, KeypointSet, MapEntry, ANIMALPOSE as MMPOSE_ANIMALPOSE_JOINTS,
};
pub use mmpose::read_mmpose_json;
pub use openpose::{
    read_openpose_folder, read_openpose_folder_pick, OpenPoseFolder, OpenPoseKind, SetOrigin,
    OPENPOSE_BODY25_JOINTS, OPENPOSE_COCO18_JOINTS,
};
pub use pose2sim::{find_pose2sim_pose_model, read_pose2sim_calibration};
pub use sleap::{read_sleap_analysis, read_sleap_analysis_all, read_sleap_analysis_track};

use ipet_core::Skeleton;
use ndarray::Array3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Errors of the importers.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// A file that cannot be read or is not what its reader expects; `message` names the place
    /// (line, column, key, frame, person) and what is wrong or what to do, on one line.
    #[error("{path}: {message}")]
    Input {
        /// The file.
        path: PathBuf,
        /// What is wrong there, on one line.
        message: String,
    },
    /// Arguments that do not fit together (no file involved), e.g. a joint mapping.
    #[error("{0}")]
    Invalid(String),
}

/// 2D keypoints of one camera, as read from another tool's files.
#[derive(Debug, Clone, PartialEq)]
pub struct Keypoints2d {
    /// Joint names in the file's order (one per column of `data`).
    pub joints: Vec<String>,
    /// `(F, J, 3)`: `x, y` (pixels, distorted image) and score in `[0, 1]`; `x = y = NaN` and
    /// score 0 where missing.
    pub data: Array3<f32>,
}

impl Keypoints2d {
    /// All-missing keypoints: `frames` rows of NaN with score 0.
    pub fn missing(joints: Vec<String>, frames: usize) -> Self {
        let mut data = Array3::from_elem((frames, joints.len(), 3), f32::NAN);
        data.slice_mut(ndarray::s![.., .., 2]).fill(0.0);
        Self { joints, data }
    }

    /// Number of frames `F`.
    pub fn frames(&self) -> usize {
        self.data.shape()[0]
    }

    /// Number of joints `J`.
    pub fn n_joints(&self) -> usize {
        self.data.shape()[1]
    }

    /// Store one point; a score of 0 (or a non-finite x/y) stores it as missing.
    pub(crate) fn set(&mut self, frame: usize, joint: usize, x: f64, y: f64, score: f64) {
        if score > 0.0 && x.is_finite() && y.is_finite() {
            self.data[[frame, joint, 0]] = x as f32;
            self.data[[frame, joint, 1]] = y as f32;
            self.data[[frame, joint, 2]] = score as f32;
        } else {
            self.data[[frame, joint, 0]] = f32::NAN;
            self.data[[frame, joint, 1]] = f32::NAN;
            self.data[[frame, joint, 2]] = 0.0;
        }
    }
}

/// Which detected instance (person / animal) of a frame to keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InstancePick {
    /// The instance with the highest mean keypoint score (ties: the first). This is a
    /// per-frame choice, not tracking: with several subjects in view it can switch between
    /// them from frame to frame.
    #[default]
    HighestScore,
    /// The instance at this position in the frame's list; frames with fewer instances are
    /// all missing.
    Index(usize),
}

impl InstancePick {
    /// Pick among instances given their mean scores; `None` if there is nothing to pick.
    pub(crate) fn choose(self, mean_scores: &[f64]) -> Option<usize> {
        match self {
            InstancePick::Index(i) => (i < mean_scores.len()).then_some(i),
            InstancePick::HighestScore => {
                let mut best: Option<usize> = None;
                for (i, &s) in mean_scores.iter().enumerate() {
                    match best {
                        Some(b) if mean_scores[b] >= s => {}
                        _ => best = Some(i),
                    }
                }
                best
            }
        }
    }
}

/// Reorder (and select) the columns of `kp` into `skeleton`'s joint order: `(F, S, 3)` with
/// `S = skeleton.len()`; skeleton joints without a source are missing (NaN, score 0).
///
/// Without `mapping`, a source joint goes to the skeleton joint of the same name (exact,
/// case-sensitive). With `mapping` (source name → skeleton name), exactly the mapped joints
/// are used and names are not matched otherwise; every key must be a joint of `kp` and every
/// value a joint of `skeleton`. Errors: no joint matches, a mapping entry names an unknown
/// joint, or two sources land on one skeleton joint.
///
/// For the dog, note [`animalpose_to_dog_mapping`]: MMPose's AnimalPose names and ipet's
/// Table 7 names differ for the middle leg joints.
pub fn map_joints(
    kp: &Keypoints2d,
    skeleton: &Skeleton,
    mapping: Option<&HashMap<String, String>>,
) -> Result<Array3<f32>, ImportError> {
    let mut plan: Vec<Option<Vec<usize>>> = vec![None; skeleton.len()];
    let mut assign = |src: usize, target: usize| -> Result<(), ImportError> {
        if let Some(prev) = &plan[target] {
            return Err(ImportError::Invalid(format!(
                "source joints `{}` and `{}` both map to skeleton joint `{}`; map each skeleton \
                 joint from one source only",
                kp.joints[prev[0]], kp.joints[src], skeleton.joints[target]
            )));
        }
        plan[target] = Some(vec![src]);
        Ok(())
    };
    match mapping {
        None => {
            for (s, name) in kp.joints.iter().enumerate() {
                if let Some(t) = skeleton.index_of(name) {
                    assign(s, t)?;
                }
            }
        }
        Some(m) => {
            let mut entries: Vec<(&String, &String)> = m.iter().collect();
            entries.sort();
            for (src, dst) in entries {
                let s = source_index(kp, src)?;
                let t = skeleton.index_of(dst).ok_or_else(|| {
                    ImportError::Invalid(format!(
                        "joint mapping: `{src}` -> `{dst}`, but skeleton `{}` has no joint `{dst}` \
                         (it has {}); fix the mapping's value",
                        skeleton.name,
                        name_list(&skeleton.joints)
                    ))
                })?;
                assign(s, t)?;
            }
        }
    }
    if plan.iter().all(Option::is_none) {
        let how = if mapping.is_some() {
            "the joint mapping is empty"
        } else {
            "pass a joint mapping (source name -> skeleton name)"
        };
        return Err(ImportError::Invalid(format!(
            "none of the {} source joints ({}) matches a joint of skeleton `{}` ({}); {how}",
            kp.joints.len(),
            name_list(&kp.joints),
            skeleton.name,
            name_list(&skeleton.joints)
        )));
    }
    Ok(assemble(kp, &plan))
}

/// Reorder the columns of `kp` into `skeleton`'s joint order through a table of `(target
/// joint, source joints)` entries, such as a [`KeypointSet::shipped_map`]: `(F, S, 3)`.
///
/// One source is copied. Several sources are averaged per frame and camera: `x, y` = the
/// mean of the sources' pixels, score = the lowest of their scores, and the target is missing
/// wherever any source is. (The mean of two projected points is the projection of their 3D
/// midpoint up to a perspective error of about half their pixel distance times their
/// relative depth difference: ~1 px for two hips 0.2 m apart seen from 3 m.) Skeleton joints
/// the table does not name are missing. Errors: a source not in `kp`, a target not in
/// `skeleton`, a target twice, an entry without sources.
pub fn map_joints_table(
    kp: &Keypoints2d,
    skeleton: &Skeleton,
    table: &[(&str, &[&str])],
) -> Result<Array3<f32>, ImportError> {
    let mut plan: Vec<Option<Vec<usize>>> = vec![None; skeleton.len()];
    for (target, sources) in table {
        let t = skeleton.index_of(target).ok_or_else(|| {
            ImportError::Invalid(format!(
                "joint map: skeleton `{}` has no joint `{target}` (it has {}); use the skeleton \
                 the map is for",
                skeleton.name,
                name_list(&skeleton.joints)
            ))
        })?;
        if sources.is_empty() {
            return Err(ImportError::Invalid(format!(
                "joint map: `{target}` has no source joint"
            )));
        }
        if plan[t].is_some() {
            return Err(ImportError::Invalid(format!(
                "joint map: skeleton joint `{target}` is given twice; give each one once"
            )));
        }
        let idx = sources
            .iter()
            .map(|s| source_index(kp, s))
            .collect::<Result<Vec<_>, _>>()?;
        plan[t] = Some(idx);
    }
    Ok(assemble(kp, &plan))
}

/// Index of joint `name` in `kp`, or an error naming the joints it has.
fn source_index(kp: &Keypoints2d, name: &str) -> Result<usize, ImportError> {
    kp.joints.iter().position(|j| j == name).ok_or_else(|| {
        ImportError::Invalid(format!(
            "joint mapping: source joint `{name}` is not in the keypoints (they have {}); \
             fix the mapping's key",
            name_list(&kp.joints)
        ))
    })
}

/// `(F, S, 3)` from a plan: per skeleton joint, the source columns whose mean it is.
fn assemble(kp: &Keypoints2d, plan: &[Option<Vec<usize>>]) -> Array3<f32> {
    let frames = kp.frames();
    let mut out = Array3::from_elem((frames, plan.len(), 3), f32::NAN);
    out.slice_mut(ndarray::s![.., .., 2]).fill(0.0);
    for (t, src) in plan.iter().enumerate() {
        match src.as_deref() {
            None | Some([]) => {}
            Some([s]) => out
                .slice_mut(ndarray::s![.., t, ..])
                .assign(&kp.data.slice(ndarray::s![.., *s, ..])),
            Some(many) => {
                let n = many.len() as f32;
                for f in 0..frames {
                    let mut x = 0.0f32;
                    let mut y = 0.0f32;
                    let mut score = f32::INFINITY;
                    for &s in many {
                        x += kp.data[[f, s, 0]];
                        y += kp.data[[f, s, 1]];
                        score = score.min(kp.data[[f, s, 2]]);
                    }
                    if score > 0.0 && x.is_finite() && y.is_finite() {
                        out[[f, t, 0]] = x / n;
                        out[[f, t, 1]] = y / n;
                        out[[f, t, 2]] = score;
                    }
                }
            }
        }
    }
    out
}

/// `a, b, c, ... (N in all)` for error messages, at most 8 names.
pub(crate) fn name_list(names: &[String]) -> String {
    let shown: Vec<String> = names.iter().take(8).map(|n| format!("`{n}`")).collect();
    if names.len() > 8 {
        format!("{}, ... ({} in all)", shown.join(", "), names.len())
    } else if names.is_empty() {
        "none".into()
    } else {
        shown.join(", ")
    }
}

/// A [`ImportError::Input`] about `path`.
pub(crate) fn input_err(path: &Path, message: impl Into<String>) -> ImportError {
    ImportError::Input {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Read a UTF-8 text file; errors name the file.
pub(crate) fn read_text(path: &Path) -> Result<String, ImportError> {
    let bytes = std::fs::read(path).map_err(|e| input_err(path, format!("cannot read: {e}")))?;
    let mut text = String::from_utf8(bytes).map_err(|e| {
        input_err(
            path,
            format!(
                "not UTF-8 text (byte {}); save it as UTF-8",
                e.utf8_error().valid_up_to()
            ),
        )
    })?;
    if text.starts_with('\u{feff}') {
        text.remove(0);
    }
    Ok(text)
}

pub(crate) use ipet_core::error::one_line;

/// 1-based line number of a byte offset.
pub(crate) fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

#[cfg(test)]
pub(crate) mod test_util {
    use std::path::PathBuf;

    /// Path of a fixture under `tests/fixtures/`.
    pub fn fixture(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name)
    }

    /// The real Pose2Sim subset under the workspace's `tests/data/pose2sim/` (see its README).
    pub fn pose2sim_data(rel: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data/pose2sim")
            .join(rel)
    }

    /// A file of the workspace's `tests/data/` (real files with their licences, see the
    /// folders' READMEs).
    pub fn test_data(rel: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data")
            .join(rel)
    }

    /// Assert two f32 arrays are equal, NaN matching NaN.
    pub fn assert_same(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
        for (x, y) in a.iter().zip(b) {
            assert!((x.is_nan() && y.is_nan()) || x == y, "{a:?} vs {b:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_util::*;
    use super::*;

    fn kp(names: &[&str]) -> Keypoints2d {
        let mut k = Keypoints2d::missing(names.iter().map(|s| s.to_string()).collect(), 2);
        for j in 0..names.len() {
            k.set(0, j, j as f64, 10.0 + j as f64, 0.5);
        }
        k
    }

    #[test]
    fn import_pick_highest_and_index() {
        assert_eq!(InstancePick::HighestScore.choose(&[0.2, 0.7, 0.7]), Some(1));
        assert_eq!(InstancePick::HighestScore.choose(&[]), None);
        assert_eq!(InstancePick::Index(2).choose(&[0.2, 0.7]), None);
        assert_eq!(InstancePick::Index(1).choose(&[0.2, 0.7]), Some(1));
    }

    #[test]
    fn import_map_joints_by_name_and_mapping() {
        let sk = Skeleton::dog();
        let k = kp(&["Nose", "Tail_end", "Withers", "L_Eye"]);
        let m = map_joints(&k, &sk, None).unwrap();
        assert_eq!(m.shape(), &[2, 20, 3]);
        assert_same(
            m.slice(ndarray::s![0, 4, ..]).as_slice().unwrap(),
            &[0.0, 10.0, 0.5],
        );
        assert_same(
            m.slice(ndarray::s![0, 7, ..]).as_slice().unwrap(),
            &[2.0, 12.0, 0.5],
        );
        assert_same(
            m.slice(ndarray::s![0, 0, ..]).as_slice().unwrap(),
            &[3.0, 13.0, 0.5],
        );
        assert_same(
            m.slice(ndarray::s![0, 1, ..]).as_slice().unwrap(),
            &[f32::NAN, f32::NAN, 0.0],
        );
        assert_same(
            m.slice(ndarray::s![1, 4, ..]).as_slice().unwrap(),
            &[f32::NAN, f32::NAN, 0.0],
        );

        // An explicit mapping uses only its entries.
        let map: HashMap<String, String> = [("Tail_end".to_string(), "TailBase".to_string())]
            .into_iter()
            .collect();
        let m = map_joints(&k, &sk, Some(&map)).unwrap();
        assert_same(
            m.slice(ndarray::s![0, 6, ..]).as_slice().unwrap(),
            &[1.0, 11.0, 0.5],
        );
        assert!(m[[0, 4, 0]].is_nan());

        let e = map_joints(&kp(&["nose", "tail"]), &sk, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "none of the 2 source joints (`nose`, `tail`) matches a joint of skeleton `dog`"
            ),
            "{e}"
        );
        assert!(
            e.ends_with("pass a joint mapping (source name -> skeleton name)"),
            "{e}"
        );
        let bad: HashMap<String, String> = [("Nose".to_string(), "Snout".to_string())]
            .into_iter()
            .collect();
        let e = map_joints(&k, &sk, Some(&bad)).unwrap_err().to_string();
        assert!(
            e.starts_with(
                "joint mapping: `Nose` -> `Snout`, but skeleton `dog` has no joint `Snout`"
            ),
            "{e}"
        );
        let dup: HashMap<String, String> = [
            ("Nose".to_string(), "Withers".to_string()),
            ("Withers".to_string(), "Withers".to_string()),
        ]
        .into_iter()
        .collect();
        let e = map_joints(&k, &sk, Some(&dup)).unwrap_err().to_string();
        assert!(e.contains("both map to skeleton joint `Withers`"), "{e}");
        assert!(!e.contains('\n'));
    }

    #[test]
    fn import_map_joints_table_averages_with_the_lower_score() {
        let sk = Skeleton::body();
        let mut k = Keypoints2d::missing(vec!["LHip".into(), "RHip".into(), "LKnee".into()], 3);
        k.set(0, 0, 100.0, 200.0, 0.75);
        k.set(0, 1, 140.0, 210.0, 0.5);
        k.set(0, 2, 101.0, 300.0, 0.25);
        k.set(1, 0, 100.0, 200.0, 0.75); // RHip missing in frame 1
        let table: &[(&str, &[&str])] = &[
            ("pelvis", &["LHip", "RHip"]),
            ("left_hip", &["LHip"]),
            ("left_knee", &["LKnee"]),
        ];
        let m = map_joints_table(&k, &sk, table).unwrap();
        assert_eq!(m.shape(), &[3, 24, 3]);
        let pelvis = ipet_core::skeleton::smpl::PELVIS;
        let l_knee = ipet_core::skeleton::smpl::L_KNEE;
        assert_same(
            m.slice(ndarray::s![0, pelvis, ..]).as_slice().unwrap(),
            &[120.0, 205.0, 0.5],
        );
        assert_same(
            m.slice(ndarray::s![0, l_knee, ..]).as_slice().unwrap(),
            &[101.0, 300.0, 0.25],
        );
        // One source missing: the mean is missing, the single-source joint is not.
        assert_same(
            m.slice(ndarray::s![1, pelvis, ..]).as_slice().unwrap(),
            &[f32::NAN, f32::NAN, 0.0],
        );
        assert_same(
            m.slice(ndarray::s![1, ipet_core::skeleton::smpl::L_HIP, ..])
                .as_slice()
                .unwrap(),
            &[100.0, 200.0, 0.75],
        );
        // Joints the table does not name are missing everywhere.
        assert!(m
            .slice(ndarray::s![.., ipet_core::skeleton::smpl::SPINE1, 0])
            .iter()
            .all(|v| v.is_nan()));
        let e = map_joints_table(&k, &sk, &[("pelvis", &["MidHip"])])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("source joint `MidHip` is not in the keypoints"),
            "{e}"
        );
        let e = map_joints_table(&k, &sk, &[("Withers", &["LHip"])])
            .unwrap_err()
            .to_string();
        assert!(e.contains("skeleton `body` has no joint `Withers`"), "{e}");
        let e = map_joints_table(&k, &sk, &[("pelvis", &["LHip"]), ("pelvis", &["RHip"])])
            .unwrap_err()
            .to_string();
        assert!(e.contains("`pelvis` is given twice"), "{e}");
    }
}
