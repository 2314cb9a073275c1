//! The keypoint sets detectors write, and the shipped maps from each to an ipet skeleton.
//!
//! | set | flag | points | written by | order from |
//! |---|---|---|---|---|
//! | BODY_25 | `body25` | 25 | OpenPose (default model) | OpenPose `poseParameters.cpp` |
//! | BODY_25B | `body25b` | 25 | OpenPose experimental model (Pose2Sim's default) | OpenPose `poseParameters.cpp` (`POSE_BODY_25B_BODY_PARTS`) |
//! | COCO-17 | `coco17` | 17 | MMPose / RTMPose body models, YOLO-pose | MMPose `configs/_base_/datasets/coco.py` |
//! | COCO-18 | `coco18` | 18 | OpenPose COCO model (COCO + a neck) | OpenPose `poseParameters.cpp` |
//! | HALPE-26 | `halpe26` | 26 | AlphaPose, RTMPose body-with-feet (Pose2Sim `HALPE_26`) | MMPose `halpe26.py` |
//! | COCO-WholeBody-133 | `wholebody133` | 133 | RTMPose / MMPose whole-body (Pose2Sim `COCO_133`) | MMPose `coco_wholebody.py` |
//! | AP-10K | `ap10k` | 17 | MMPose / RTMPose animal models (Pose2Sim `ANIMAL2D_17`) | MMPose `ap10k.py` |
//! | AnimalPose | `animalpose` | 20 | MMPose AnimalPose models | MMPose `animalpose.py` |
//!
//! Joint names are the tool's own (OpenPose's for its models, MMPose's for the others), so a
//! user's `--joint-map` uses the names the tool documents. Two pairs have the same number of
//! points, so a file alone cannot tell them apart: BODY_25 / BODY_25B (75 numbers) and
//! COCO-17 / AP-10K (51 numbers); [`KeypointSet::with_len`] lists the candidates.
//!
//! Shipped maps ([`KeypointSet::shipped_map`]) are tables: each entry is a target joint of the
//! ipet skeleton and one source joint, or two whose mean it is (see [`super::map_joints_table`]:
//! `x, y` = the mean, score = the lower of the two, missing if either is). To ipet's SMPL-24
//! `body`:
//!
//! - hips, knees, ankles, shoulders, elbows, wrists: the detector's joint of that name;
//! - `pelvis`: the detector's mid-hip (`MidHip` of BODY_25, `hip` of HALPE-26), else the mean
//!   of the two hips;
//! - `neck`: BODY_25B's `UpperNeck` (on real Pose2Sim data ~6 cm above the shoulders'
//!   midpoint, about where SMPL's neck joint is); the detector's neck for BODY_25 / COCO-18
//!   (`Neck`) and HALPE-26 (`neck`); else the mean of the two shoulders. OpenPose's `Neck` is
//!   trained as that midpoint, so for these sets `neck` sits a few cm below SMPL's;
//! - `head`: the mean of the two ears (SMPL's head joint lies between them);
//! - `left_foot` / `right_foot`: the mean of the big and the small toe where the set has feet
//!   (these are toe tips, a few cm in front of SMPL's foot joint);
//! - `left_hand` / `right_hand` (COCO-WholeBody only): the middle finger's knuckle
//!   (`*_middle_finger1`);
//! - `spine1`, `spine2`, `spine3`, `left_collar`, `right_collar` (and the feet and hands where
//!   the set has none): **missing** (NaN, score 0) — no detector marks them.
//!
//! To ipet's `hands` (MANO names): COCO-WholeBody's two 21-point hands (root → wrist,
//! `thumb1..4` → `thumb1, thumb2, thumb3, thumb_tip`, `forefinger1..4` → `index1..3,
//! index_tip`, ...). To ipet's `dog` (Table 7): AnimalPose by position (its middle leg joint
//! names are swapped relative to Table 7, see [`animalpose_to_dog_mapping`]); AP-10K by the
//! tree: `Neck` (where the head and the forelegs meet) → `Throat`, `Root of tail` →
//! `TailBase`, the leg joints from the body down (`L_Shoulder, L_Elbow, L_F_Paw` → `L_F_Knee,
//! L_F_Elbow, L_F_Paw`; `L_Hip, L_Knee, L_B_Paw` → `L_B_Knee, L_B_Elbow, L_B_Paw`); the ear
//! bases and `Withers` have no AP-10K counterpart and stay missing.

use std::collections::HashMap;

/// One entry of a shipped map: `(target joint of the skeleton, its source joints)`; one
/// source is taken as is, two are averaged (score = the lower one).
pub type MapEntry = (&'static str, &'static [&'static str]);

/// A keypoint layout a detector writes (the order of its flat or per-instance arrays).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KeypointSet {
    /// OpenPose BODY_25.
    Body25,
    /// OpenPose BODY_25B (experimental model; Pose2Sim's default).
    Body25B,
    /// COCO's 17 body keypoints.
    Coco17,
    /// OpenPose's COCO model: COCO's points plus a neck, in OpenPose's order.
    Coco18,
    /// HALPE-26 (AlphaPose; RTMPose body with feet).
    Halpe26,
    /// COCO-WholeBody, 133 points (body, feet, face, hands).
    WholeBody133,
    /// AP-10K, 17 animal keypoints.
    Ap10k,
    /// AnimalPose, 20 animal keypoints.
    AnimalPose,
}

impl KeypointSet {
    /// Every set, in the order of the table above.
    pub const ALL: [KeypointSet; 8] = [
        Self::Body25,
        Self::Body25B,
        Self::Coco17,
        Self::Coco18,
        Self::Halpe26,
        Self::WholeBody133,
        Self::Ap10k,
        Self::AnimalPose,
    ];

    /// The value of `ipet import --keypoints` (`body25b`, ...).
    pub fn flag(self) -> &'static str {
        match self {
            Self::Body25 => "body25",
            Self::Body25B => "body25b",
            Self::Coco17 => "coco17",
            Self::Coco18 => "coco18",
            Self::Halpe26 => "halpe26",
            Self::WholeBody133 => "wholebody133",
            Self::Ap10k => "ap10k",
            Self::AnimalPose => "animalpose",
        }
    }

    /// The set's usual name (`BODY_25B`, ...).
    pub fn label(self) -> &'static str {
        match self {
            Self::Body25 => "BODY_25",
            Self::Body25B => "BODY_25B",
            Self::Coco17 => "COCO-17",
            Self::Coco18 => "COCO-18",
            Self::Halpe26 => "HALPE-26",
            Self::WholeBody133 => "COCO-WholeBody-133",
            Self::Ap10k => "AP-10K",
            Self::AnimalPose => "AnimalPose",
        }
    }

    /// The set of a `--keypoints` value.
    pub fn from_flag(flag: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.flag() == flag)
    }

    /// The set of a Pose2Sim `Config.toml` `[pose] pose_model` (case-insensitive): OpenPose's
    /// `BODY_25B`, `BODY_25`, `COCO` (its 18-point model); `COCO_17`, `HALPE_26`, `COCO_133`,
    /// `ANIMAL2D_17`, and RTMLib's names for them (`Body`, `Body_with_feet`, `Whole_body`,
    /// `Animal`). `None` for the others (BODY_135, MPII, BLAZEPOSE, HALPE_68/136, CUSTOM, ...).
    pub fn from_pose2sim_model(model: &str) -> Option<Self> {
        match model.trim().to_ascii_uppercase().as_str() {
            "BODY_25B" => Some(Self::Body25B),
            "BODY_25" => Some(Self::Body25),
            "COCO" | "COCO_18" => Some(Self::Coco18),
            "COCO_17" | "BODY" => Some(Self::Coco17),
            "HALPE_26" | "BODY_WITH_FEET" => Some(Self::Halpe26),
            "COCO_133" | "WHOLE_BODY" => Some(Self::WholeBody133),
            "ANIMAL2D_17" | "ANIMAL" => Some(Self::Ap10k),
            _ => None,
        }
    }

    /// Number of keypoints.
    pub fn len(self) -> usize {
        match self {
            Self::Body25 | Self::Body25B => 25,
            Self::Coco17 | Self::Ap10k => 17,
            Self::Coco18 => 18,
            Self::Halpe26 => 26,
            Self::WholeBody133 => 133,
            Self::AnimalPose => 20,
        }
    }

    /// Always false (every set has keypoints); for clippy's `len_without_is_empty`.
    pub fn is_empty(self) -> bool {
        false
    }

    /// The sets with `n` keypoints (empty, one, or two for 25 and 17).
    pub fn with_len(n: usize) -> Vec<Self> {
        Self::ALL.into_iter().filter(|s| s.len() == n).collect()
    }

    /// The set whose names are exactly `names`, in order (e.g. MMPose `meta_info`).
    pub fn with_names(names: &[String]) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.joint_names() == names)
    }

    /// Joint names in the set's order.
    pub fn joint_names(self) -> Vec<String> {
        let s = |a: &[&str]| a.iter().map(|n| n.to_string()).collect();
        match self {
            Self::Body25 => s(&BODY25),
            Self::Body25B => s(&BODY25B),
            Self::Coco17 => s(&COCO17),
            Self::Coco18 => s(&COCO18),
            Self::Halpe26 => {
                let mut v: Vec<String> = s(&COCO17);
                v.extend(HALPE26_EXTRA.iter().map(|n| n.to_string()));
                v
            }
            Self::WholeBody133 => wholebody133_names(),
            Self::Ap10k => s(&AP10K),
            Self::AnimalPose => s(&ANIMALPOSE),
        }
    }

    /// The shipped map from this set to the built-in skeleton `skeleton` (`body`, `hands`,
    /// `dog`), if there is one (see the module docs for what each entry means).
    pub fn shipped_map(self, skeleton: &str) -> Option<&'static [MapEntry]> {
        match (self, skeleton) {
            (Self::Body25, "body") => Some(BODY25_TO_BODY),
            (Self::Body25B, "body") => Some(BODY25B_TO_BODY),
            (Self::Coco17, "body") => Some(COCO17_TO_BODY),
            (Self::Coco18, "body") => Some(COCO18_TO_BODY),
            (Self::Halpe26, "body") => Some(HALPE26_TO_BODY),
            (Self::WholeBody133, "body") => Some(WHOLEBODY133_TO_BODY),
            (Self::WholeBody133, "hands") => Some(WHOLEBODY133_TO_HANDS),
            (Self::Ap10k, "dog") => Some(AP10K_TO_DOG),
            (Self::AnimalPose, "dog") => Some(ANIMALPOSE_TO_DOG),
            _ => None,
        }
    }

    /// The built-in skeletons this set has a shipped map to.
    pub fn shipped_skeletons(self) -> Vec<&'static str> {
        ["body", "hands", "dog"]
            .into_iter()
            .filter(|k| self.shipped_map(k).is_some())
            .collect()
    }
}

impl std::fmt::Display for KeypointSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// OpenPose BODY_25 keypoint names in model order.
pub const BODY25: [&str; 25] = [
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

/// OpenPose BODY_25B keypoint names in model order. Pose2Sim calls 17 `Neck` and 18 `Head`
/// (its TRC markers); OpenPose's names are kept here.
pub const BODY25B: [&str; 25] = [
    "Nose",
    "LEye",
    "REye",
    "LEar",
    "REar",
    "LShoulder",
    "RShoulder",
    "LElbow",
    "RElbow",
    "LWrist",
    "RWrist",
    "LHip",
    "RHip",
    "LKnee",
    "RKnee",
    "LAnkle",
    "RAnkle",
    "UpperNeck",
    "HeadTop",
    "LBigToe",
    "LSmallToe",
    "LHeel",
    "RBigToe",
    "RSmallToe",
    "RHeel",
];

/// OpenPose COCO (18 keypoints) names in model order.
pub const COCO18: [&str; 18] = [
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

/// COCO's 17 body keypoints (MMPose's names), in order.
pub const COCO17: [&str; 17] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// HALPE-26 keypoints 17..25 (0..16 are [`COCO17`]).
const HALPE26_EXTRA: [&str; 9] = [
    "head",
    "neck",
    "hip",
    "left_big_toe",
    "right_big_toe",
    "left_small_toe",
    "right_small_toe",
    "left_heel",
    "right_heel",
];

/// COCO-WholeBody keypoints 17..22, the feet (0..16 are [`COCO17`]).
const WHOLEBODY_FEET: [&str; 6] = [
    "left_big_toe",
    "left_small_toe",
    "left_heel",
    "right_big_toe",
    "right_small_toe",
    "right_heel",
];

/// COCO-WholeBody's fingers, each with joints 1..4 (knuckle to tip) after the hand root.
const WHOLEBODY_FINGERS: [&str; 5] = [
    "thumb",
    "forefinger",
    "middle_finger",
    "ring_finger",
    "pinky_finger",
];

/// COCO-WholeBody-133: body 0..16, feet 17..22, face `face-0..face-67` 23..90, left hand
/// 91..111 (`left_hand_root`, `left_thumb1..4`, `left_forefinger1..4`, `left_middle_finger1..4`,
/// `left_ring_finger1..4`, `left_pinky_finger1..4`), right hand 112..132.
fn wholebody133_names() -> Vec<String> {
    let mut v: Vec<String> = COCO17.iter().map(|n| n.to_string()).collect();
    v.extend(WHOLEBODY_FEET.iter().map(|n| n.to_string()));
    v.extend((0..68).map(|i| format!("face-{i}")));
    for side in ["left", "right"] {
        v.push(format!("{side}_hand_root"));
        for finger in WHOLEBODY_FINGERS {
            v.extend((1..=4).map(|k| format!("{side}_{finger}{k}")));
        }
    }
    v
}

/// AP-10K's 17 animal keypoints (MMPose's names), in order.
pub const AP10K: [&str; 17] = [
    "L_Eye",
    "R_Eye",
    "Nose",
    "Neck",
    "Root of tail",
    "L_Shoulder",
    "L_Elbow",
    "L_F_Paw",
    "R_Shoulder",
    "R_Elbow",
    "R_F_Paw",
    "L_Hip",
    "L_Knee",
    "L_B_Paw",
    "R_Hip",
    "R_Knee",
    "R_B_Paw",
];

/// MMPose's AnimalPose keypoint names (`configs/_base_/datasets/animalpose.py`), in its order.
pub const ANIMALPOSE: [&str; 20] = [
    "L_Eye",
    "R_Eye",
    "L_EarBase",
    "R_EarBase",
    "Nose",
    "Throat",
    "TailBase",
    "Withers",
    "L_F_Elbow",
    "R_F_Elbow",
    "L_B_Elbow",
    "R_B_Elbow",
    "L_F_Knee",
    "R_F_Knee",
    "L_B_Knee",
    "R_B_Knee",
    "L_F_Paw",
    "R_F_Paw",
    "L_B_Paw",
    "R_B_Paw",
];

/// A mapping for [`super::map_joints`] from MMPose's AnimalPose names to ipet's dog skeleton
/// **by position**: index `i` of [`ANIMALPOSE`] goes to index `i` of
/// `ipet_core::skeleton::DOG_JOINTS`.
///
/// The two lists agree except at indices 8-15: MMPose names the joints linked to the throat
/// and tail base (8-11) `*_Elbow` and the next ones down (12-15) `*_Knee`; ipet's Table 7 names
/// 8-11 `*_Knee` (parent Throat / TailBase) and 12-15 `*_Elbow`. Matching those by name would
/// put each upper leg joint of an MMPose model on ipet's middle one; this mapping keeps the
/// tree (`L_F_Elbow` → `L_F_Knee`, `L_F_Knee` → `L_F_Elbow`, ...).
pub fn animalpose_to_dog_mapping() -> HashMap<String, String> {
    ANIMALPOSE_TO_DOG
        .iter()
        .map(|(t, s)| (s[0].to_string(), t.to_string()))
        .collect()
}

// ---- Shipped maps: (target, sources) ----

const BODY25_TO_BODY: &[MapEntry] = &[
    ("pelvis", &["MidHip"]),
    ("left_hip", &["LHip"]),
    ("right_hip", &["RHip"]),
    ("left_knee", &["LKnee"]),
    ("right_knee", &["RKnee"]),
    ("left_ankle", &["LAnkle"]),
    ("right_ankle", &["RAnkle"]),
    ("left_foot", &["LBigToe", "LSmallToe"]),
    ("right_foot", &["RBigToe", "RSmallToe"]),
    ("neck", &["Neck"]),
    ("head", &["LEar", "REar"]),
    ("left_shoulder", &["LShoulder"]),
    ("right_shoulder", &["RShoulder"]),
    ("left_elbow", &["LElbow"]),
    ("right_elbow", &["RElbow"]),
    ("left_wrist", &["LWrist"]),
    ("right_wrist", &["RWrist"]),
];

const BODY25B_TO_BODY: &[MapEntry] = &[
    ("pelvis", &["LHip", "RHip"]),
    ("left_hip", &["LHip"]),
    ("right_hip", &["RHip"]),
    ("left_knee", &["LKnee"]),
    ("right_knee", &["RKnee"]),
    ("left_ankle", &["LAnkle"]),
    ("right_ankle", &["RAnkle"]),
    ("left_foot", &["LBigToe", "LSmallToe"]),
    ("right_foot", &["RBigToe", "RSmallToe"]),
    ("neck", &["UpperNeck"]),
    ("head", &["LEar", "REar"]),
    ("left_shoulder", &["LShoulder"]),
    ("right_shoulder", &["RShoulder"]),
    ("left_elbow", &["LElbow"]),
    ("right_elbow", &["RElbow"]),
    ("left_wrist", &["LWrist"]),
    ("right_wrist", &["RWrist"]),
];

const COCO18_TO_BODY: &[MapEntry] = &[
    ("pelvis", &["LHip", "RHip"]),
    ("left_hip", &["LHip"]),
    ("right_hip", &["RHip"]),
    ("left_knee", &["LKnee"]),
    ("right_knee", &["RKnee"]),
    ("left_ankle", &["LAnkle"]),
    ("right_ankle", &["RAnkle"]),
    ("neck", &["Neck"]),
    ("head", &["LEar", "REar"]),
    ("left_shoulder", &["LShoulder"]),
    ("right_shoulder", &["RShoulder"]),
    ("left_elbow", &["LElbow"]),
    ("right_elbow", &["RElbow"]),
    ("left_wrist", &["LWrist"]),
    ("right_wrist", &["RWrist"]),
];

const COCO17_TO_BODY: &[MapEntry] = &[
    ("pelvis", &["left_hip", "right_hip"]),
    ("left_hip", &["left_hip"]),
    ("right_hip", &["right_hip"]),
    ("left_knee", &["left_knee"]),
    ("right_knee", &["right_knee"]),
    ("left_ankle", &["left_ankle"]),
    ("right_ankle", &["right_ankle"]),
    ("neck", &["left_shoulder", "right_shoulder"]),
    ("head", &["left_ear", "right_ear"]),
    ("left_shoulder", &["left_shoulder"]),
    ("right_shoulder", &["right_shoulder"]),
    ("left_elbow", &["left_elbow"]),
    ("right_elbow", &["right_elbow"]),
    ("left_wrist", &["left_wrist"]),
    ("right_wrist", &["right_wrist"]),
];

const HALPE26_TO_BODY: &[MapEntry] = &[
    ("pelvis", &["hip"]),
    ("left_hip", &["left_hip"]),
    ("right_hip", &["right_hip"]),
    ("left_knee", &["left_knee"]),
    ("right_knee", &["right_knee"]),
    ("left_ankle", &["left_ankle"]),
    ("right_ankle", &["right_ankle"]),
    ("left_foot", &["left_big_toe", "left_small_toe"]),
    ("right_foot", &["right_big_toe", "right_small_toe"]),
    ("neck", &["neck"]),
    ("head", &["left_ear", "right_ear"]),
    ("left_shoulder", &["left_shoulder"]),
    ("right_shoulder", &["right_shoulder"]),
    ("left_elbow", &["left_elbow"]),
    ("right_elbow", &["right_elbow"]),
    ("left_wrist", &["left_wrist"]),
    ("right_wrist", &["right_wrist"]),
];

const WHOLEBODY133_TO_BODY: &[MapEntry] = &[
    ("pelvis", &["left_hip", "right_hip"]),
    ("left_hip", &["left_hip"]),
    ("right_hip", &["right_hip"]),
    ("left_knee", &["left_knee"]),
    ("right_knee", &["right_knee"]),
    ("left_ankle", &["left_ankle"]),
    ("right_ankle", &["right_ankle"]),
    ("left_foot", &["left_big_toe", "left_small_toe"]),
    ("right_foot", &["right_big_toe", "right_small_toe"]),
    ("neck", &["left_shoulder", "right_shoulder"]),
    ("head", &["left_ear", "right_ear"]),
    ("left_shoulder", &["left_shoulder"]),
    ("right_shoulder", &["right_shoulder"]),
    ("left_elbow", &["left_elbow"]),
    ("right_elbow", &["right_elbow"]),
    ("left_wrist", &["left_wrist"]),
    ("right_wrist", &["right_wrist"]),
    ("left_hand", &["left_middle_finger1"]),
    ("right_hand", &["right_middle_finger1"]),
];

const WHOLEBODY133_TO_HANDS: &[MapEntry] = &[
    ("left_wrist", &["left_hand_root"]),
    ("left_thumb1", &["left_thumb1"]),
    ("left_thumb2", &["left_thumb2"]),
    ("left_thumb3", &["left_thumb3"]),
    ("left_thumb_tip", &["left_thumb4"]),
    ("left_index1", &["left_forefinger1"]),
    ("left_index2", &["left_forefinger2"]),
    ("left_index3", &["left_forefinger3"]),
    ("left_index_tip", &["left_forefinger4"]),
    ("left_middle1", &["left_middle_finger1"]),
    ("left_middle2", &["left_middle_finger2"]),
    ("left_middle3", &["left_middle_finger3"]),
    ("left_middle_tip", &["left_middle_finger4"]),
    ("left_ring1", &["left_ring_finger1"]),
    ("left_ring2", &["left_ring_finger2"]),
    ("left_ring3", &["left_ring_finger3"]),
    ("left_ring_tip", &["left_ring_finger4"]),
    ("left_pinky1", &["left_pinky_finger1"]),
    ("left_pinky2", &["left_pinky_finger2"]),
    ("left_pinky3", &["left_pinky_finger3"]),
    ("left_pinky_tip", &["left_pinky_finger4"]),
    ("right_wrist", &["right_hand_root"]),
    ("right_thumb1", &["right_thumb1"]),
    ("right_thumb2", &["right_thumb2"]),
    ("right_thumb3", &["right_thumb3"]),
    ("right_thumb_tip", &["right_thumb4"]),
    ("right_index1", &["right_forefinger1"]),
    ("right_index2", &["right_forefinger2"]),
    ("right_index3", &["right_forefinger3"]),
    ("right_index_tip", &["right_forefinger4"]),
    ("right_middle1", &["right_middle_finger1"]),
    ("right_middle2", &["right_middle_finger2"]),
    ("right_middle3", &["right_middle_finger3"]),
    ("right_middle_tip", &["right_middle_finger4"]),
    ("right_ring1", &["right_ring_finger1"]),
    ("right_ring2", &["right_ring_finger2"]),
    ("right_ring3", &["right_ring_finger3"]),
    ("right_ring_tip", &["right_ring_finger4"]),
    ("right_pinky1", &["right_pinky_finger1"]),
    ("right_pinky2", &["right_pinky_finger2"]),
    ("right_pinky3", &["right_pinky_finger3"]),
    ("right_pinky_tip", &["right_pinky_finger4"]),
];

const AP10K_TO_DOG: &[MapEntry] = &[
    ("L_Eye", &["L_Eye"]),
    ("R_Eye", &["R_Eye"]),
    ("Nose", &["Nose"]),
    ("Throat", &["Neck"]),
    ("TailBase", &["Root of tail"]),
    ("L_F_Knee", &["L_Shoulder"]),
    ("L_F_Elbow", &["L_Elbow"]),
    ("L_F_Paw", &["L_F_Paw"]),
    ("R_F_Knee", &["R_Shoulder"]),
    ("R_F_Elbow", &["R_Elbow"]),
    ("R_F_Paw", &["R_F_Paw"]),
    ("L_B_Knee", &["L_Hip"]),
    ("L_B_Elbow", &["L_Knee"]),
    ("L_B_Paw", &["L_B_Paw"]),
    ("R_B_Knee", &["R_Hip"]),
    ("R_B_Elbow", &["R_Knee"]),
    ("R_B_Paw", &["R_B_Paw"]),
];

/// AnimalPose → Table 7 by position (index i to index i of `DOG_JOINTS`).
const ANIMALPOSE_TO_DOG: &[MapEntry] = &[
    ("L_Eye", &["L_Eye"]),
    ("R_Eye", &["R_Eye"]),
    ("L_EarBase", &["L_EarBase"]),
    ("R_EarBase", &["R_EarBase"]),
    ("Nose", &["Nose"]),
    ("Throat", &["Throat"]),
    ("TailBase", &["TailBase"]),
    ("Withers", &["Withers"]),
    ("L_F_Knee", &["L_F_Elbow"]),
    ("R_F_Knee", &["R_F_Elbow"]),
    ("L_B_Knee", &["L_B_Elbow"]),
    ("R_B_Knee", &["R_B_Elbow"]),
    ("L_F_Elbow", &["L_F_Knee"]),
    ("R_F_Elbow", &["R_F_Knee"]),
    ("L_B_Elbow", &["L_B_Knee"]),
    ("R_B_Elbow", &["R_B_Knee"]),
    ("L_F_Paw", &["L_F_Paw"]),
    ("R_F_Paw", &["R_F_Paw"]),
    ("L_B_Paw", &["L_B_Paw"]),
    ("R_B_Paw", &["R_B_Paw"]),
];

#[cfg(test)]
mod tests {
    use super::*;
    use ipet_core::Skeleton;

    #[test]
    fn import_sets_have_their_official_lengths_and_known_indices() {
        for s in KeypointSet::ALL {
            let n = s.joint_names();
            assert_eq!(n.len(), s.len(), "{s}");
            let mut u = n.clone();
            u.sort();
            u.dedup();
            assert_eq!(u.len(), n.len(), "{s}: duplicate names");
            assert_eq!(KeypointSet::from_flag(s.flag()), Some(s));
        }
        let b = KeypointSet::Body25B.joint_names();
        assert_eq!(
            (b[1].as_str(), b[5].as_str(), b[11].as_str(), b[17].as_str()),
            ("LEye", "LShoulder", "LHip", "UpperNeck")
        );
        let h = KeypointSet::Halpe26.joint_names();
        assert_eq!(
            (h[17].as_str(), h[19].as_str(), h[25].as_str()),
            ("head", "hip", "right_heel")
        );
        let w = KeypointSet::WholeBody133.joint_names();
        assert_eq!(w[17], "left_big_toe");
        assert_eq!(w[22], "right_heel");
        assert_eq!(w[23], "face-0");
        assert_eq!(w[90], "face-67");
        assert_eq!(w[91], "left_hand_root");
        assert_eq!(w[96], "left_forefinger1");
        assert_eq!(w[100], "left_middle_finger1");
        assert_eq!(w[111], "left_pinky_finger4");
        assert_eq!(w[112], "right_hand_root");
        assert_eq!(w[132], "right_pinky_finger4");
        let a = KeypointSet::Ap10k.joint_names();
        assert_eq!(
            (a[3].as_str(), a[4].as_str(), a[16].as_str()),
            ("Neck", "Root of tail", "R_B_Paw")
        );
        assert_eq!(
            KeypointSet::with_len(25),
            vec![KeypointSet::Body25, KeypointSet::Body25B]
        );
        assert_eq!(
            KeypointSet::with_len(17),
            vec![KeypointSet::Coco17, KeypointSet::Ap10k]
        );
        assert_eq!(KeypointSet::with_len(26), vec![KeypointSet::Halpe26]);
        assert!(KeypointSet::with_len(21).is_empty());
        assert_eq!(
            KeypointSet::from_pose2sim_model("BODY_25B"),
            Some(KeypointSet::Body25B)
        );
        assert_eq!(
            KeypointSet::from_pose2sim_model("body_with_feet"),
            Some(KeypointSet::Halpe26)
        );
        assert_eq!(KeypointSet::from_pose2sim_model("BODY_135"), None);
    }

    #[test]
    fn import_shipped_maps_name_real_joints_and_cover_the_limbs() {
        for set in KeypointSet::ALL {
            let names = set.joint_names();
            let skeletons = set.shipped_skeletons();
            assert!(!skeletons.is_empty(), "{set} has no shipped map");
            for sk in skeletons {
                let skel = Skeleton::builtin(sk).unwrap();
                let map = set.shipped_map(sk).unwrap();
                let mut targets: Vec<&str> = map.iter().map(|(t, _)| *t).collect();
                for (t, srcs) in map {
                    assert!(skel.index_of(t).is_some(), "{set}->{sk}: target {t}");
                    assert!((1..=2).contains(&srcs.len()), "{set}->{sk}: {t}");
                    for s in *srcs {
                        assert!(names.iter().any(|n| n == s), "{set}->{sk}: source {s}");
                    }
                }
                targets.sort();
                let n = targets.len();
                targets.dedup();
                assert_eq!(targets.len(), n, "{set}->{sk}: a target twice");
                if sk == "body" {
                    // Every human set gives the limbs a fit needs (and a pelvis, neck, head).
                    for j in [
                        "pelvis",
                        "left_hip",
                        "right_hip",
                        "left_knee",
                        "right_knee",
                        "left_ankle",
                        "right_ankle",
                        "neck",
                        "head",
                        "left_shoulder",
                        "right_shoulder",
                        "left_elbow",
                        "right_elbow",
                        "left_wrist",
                        "right_wrist",
                    ] {
                        assert!(targets.contains(&j), "{set}->body lacks {j}");
                    }
                    for j in ["spine1", "spine2", "spine3", "left_collar", "right_collar"] {
                        assert!(!targets.contains(&j), "{set}->body invents {j}");
                    }
                }
            }
        }
        assert_eq!(
            KeypointSet::AnimalPose.shipped_map("dog").unwrap().len(),
            20
        );
        assert_eq!(KeypointSet::Ap10k.shipped_map("dog").unwrap().len(), 17);
        assert_eq!(
            KeypointSet::WholeBody133
                .shipped_map("hands")
                .unwrap()
                .len(),
            42
        );
        assert!(KeypointSet::Body25B.shipped_map("dog").is_none());
    }

    #[test]
    fn import_animalpose_mapping_swaps_only_middle_leg_joints() {
        let m = animalpose_to_dog_mapping();
        assert_eq!(m.len(), 20);
        assert_eq!(m["L_F_Elbow"], "L_F_Knee");
        assert_eq!(m["R_B_Knee"], "R_B_Elbow");
        assert_eq!(m["Withers"], "Withers");
        let same = m.iter().filter(|(a, b)| a == b).count();
        assert_eq!(same, 12);
        // By position: AnimalPose index i is Table 7 index i.
        for (i, a) in ANIMALPOSE.iter().enumerate() {
            assert_eq!(m[*a], ipet_core::skeleton::DOG_JOINTS[i]);
        }
        // The MMPose tree (Throat - L_F_Elbow) lands on ipet's bone (Throat - L_F_Knee).
        let sk = Skeleton::dog();
        let knee = sk.index_of(&m["L_F_Elbow"]).unwrap();
        assert_eq!(sk.parents[knee], sk.index_of("Throat"));
        // AP-10K's top leg joint (its shoulder, linked to Neck) also lands on L_F_Knee.
        let ap = KeypointSet::Ap10k.shipped_map("dog").unwrap();
        assert!(ap.contains(&("L_F_Knee", &["L_Shoulder"][..])));
    }
}
