//! Skeletons as data: joint names, a parent per joint, and left/right pairs.
//!
//! Built in: the 20-keypoint dog skeleton of the paper's Table 7 (AnimalPose order), the
//! 24-joint SMPL body and two 21-keypoint MANO hands. Users can bring their own skeleton as a
//! TOML file (see [`Skeleton::from_toml_str`] and `docs/FORMATS.md`).
//!
//! ## The dog's root
//! Table 7 writes `-` as the parent of `L_Eye` (index 0) and `Throat` (5) as the parent of
//! `Withers` (7), yet the text says *"We treat the Withers joint as the root"*. Both describe the
//! same 19 undirected bones; ipet keeps Table 7's column verbatim in [`DOG_TABLE7_PARENTS`] and
//! uses the tree re-rooted at Withers ([`Skeleton::dog`]): only the two edges on the path
//! Withers → Throat → L_Eye change direction.

use crate::error::{CoreError, Result};
use std::path::Path;

/// Dog keypoint names in AnimalPose order (paper Table 7).
pub const DOG_JOINTS: [&str; 20] = [
    "L_Eye",
    "R_Eye",
    "L_EarBase",
    "R_EarBase",
    "Nose",
    "Throat",
    "TailBase",
    "Withers",
    "L_F_Knee",
    "R_F_Knee",
    "L_B_Knee",
    "R_B_Knee",
    "L_F_Elbow",
    "R_F_Elbow",
    "L_B_Elbow",
    "R_B_Elbow",
    "L_F_Paw",
    "R_F_Paw",
    "L_B_Paw",
    "R_B_Paw",
];

/// The parent column of Table 7 exactly as printed (`None` for `-`).
pub const DOG_TABLE7_PARENTS: [Option<usize>; 20] = [
    None,
    Some(0),
    Some(0),
    Some(1),
    Some(2),
    Some(0),
    Some(7),
    Some(5),
    Some(5),
    Some(5),
    Some(6),
    Some(6),
    Some(8),
    Some(9),
    Some(10),
    Some(11),
    Some(12),
    Some(13),
    Some(14),
    Some(15),
];

/// Index constants of the dog keypoints, next to their names in [`DOG_JOINTS`] (Table 7,
/// AnimalPose order).
pub mod dog {
    /// Number of dog keypoints.
    pub const COUNT: usize = 20;
    /// `L_Eye`.
    pub const L_EYE: usize = 0;
    /// `R_Eye`.
    pub const R_EYE: usize = 1;
    /// `L_EarBase`.
    pub const L_EAR_BASE: usize = 2;
    /// `R_EarBase`.
    pub const R_EAR_BASE: usize = 3;
    /// `Nose`.
    pub const NOSE: usize = 4;
    /// `Throat`.
    pub const THROAT: usize = 5;
    /// `TailBase`.
    pub const TAIL_BASE: usize = 6;
    /// `Withers`.
    pub const WITHERS: usize = 7;
    /// `L_F_Knee`.
    pub const L_F_KNEE: usize = 8;
    /// `R_F_Knee`.
    pub const R_F_KNEE: usize = 9;
    /// `L_B_Knee`.
    pub const L_B_KNEE: usize = 10;
    /// `R_B_Knee`.
    pub const R_B_KNEE: usize = 11;
    /// `L_F_Elbow`.
    pub const L_F_ELBOW: usize = 12;
    /// `R_F_Elbow`.
    pub const R_F_ELBOW: usize = 13;
    /// `L_B_Elbow`.
    pub const L_B_ELBOW: usize = 14;
    /// `R_B_Elbow`.
    pub const R_B_ELBOW: usize = 15;
    /// `L_F_Paw`.
    pub const L_F_PAW: usize = 16;
    /// `R_F_Paw`.
    pub const R_F_PAW: usize = 17;
    /// `L_B_Paw`.
    pub const L_B_PAW: usize = 18;
    /// `R_B_Paw`.
    pub const R_B_PAW: usize = 19;
}

/// Index of the dog's root keypoint, Withers.
pub const DOG_WITHERS: usize = dog::WITHERS;

/// Index constants of the SMPL body joints, next to their names in [`SMPL_JOINTS`].
pub mod smpl {
    /// Number of SMPL body joints.
    pub const COUNT: usize = 24;
    /// `pelvis`.
    pub const PELVIS: usize = 0;
    /// `left_hip`.
    pub const L_HIP: usize = 1;
    /// `right_hip`.
    pub const R_HIP: usize = 2;
    /// `spine1`.
    pub const SPINE1: usize = 3;
    /// `left_knee`.
    pub const L_KNEE: usize = 4;
    /// `right_knee`.
    pub const R_KNEE: usize = 5;
    /// `spine2`.
    pub const SPINE2: usize = 6;
    /// `left_ankle`.
    pub const L_ANKLE: usize = 7;
    /// `right_ankle`.
    pub const R_ANKLE: usize = 8;
    /// `spine3`.
    pub const SPINE3: usize = 9;
    /// `left_foot`.
    pub const L_FOOT: usize = 10;
    /// `right_foot`.
    pub const R_FOOT: usize = 11;
    /// `neck`.
    pub const NECK: usize = 12;
    /// `left_collar`.
    pub const L_COLLAR: usize = 13;
    /// `right_collar`.
    pub const R_COLLAR: usize = 14;
    /// `head`.
    pub const HEAD: usize = 15;
    /// `left_shoulder`.
    pub const L_SHOULDER: usize = 16;
    /// `right_shoulder`.
    pub const R_SHOULDER: usize = 17;
    /// `left_elbow`.
    pub const L_ELBOW: usize = 18;
    /// `right_elbow`.
    pub const R_ELBOW: usize = 19;
    /// `left_wrist`.
    pub const L_WRIST: usize = 20;
    /// `right_wrist`.
    pub const R_WRIST: usize = 21;
    /// `left_hand`.
    pub const L_HAND: usize = 22;
    /// `right_hand`.
    pub const R_HAND: usize = 23;
}

/// SMPL's 24 body joint names in SMPL order.
pub const SMPL_JOINTS: [&str; 24] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// SMPL's kinematic tree (`kintree_table[0]`), -1 for the root.
pub const SMPL_PARENTS: [i32; 24] = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
];

/// MANO's 16 joints followed by the 5 fingertips, in the order smplx uses
/// (`wrist, index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3, thumb/index/middle/ring/pinky tip`).
pub const MANO_JOINTS: [&str; 21] = [
    "wrist",
    "index1",
    "index2",
    "index3",
    "middle1",
    "middle2",
    "middle3",
    "pinky1",
    "pinky2",
    "pinky3",
    "ring1",
    "ring2",
    "ring3",
    "thumb1",
    "thumb2",
    "thumb3",
    "thumb_tip",
    "index_tip",
    "middle_tip",
    "ring_tip",
    "pinky_tip",
];

/// Index constants of the MANO hand keypoints, next to their names in [`MANO_JOINTS`].
pub mod mano {
    /// Keypoints per hand (16 joints + 5 tips).
    pub const COUNT: usize = 21;
    /// `wrist`, the root.
    pub const WRIST: usize = 0;
}

/// Parents of [`MANO_JOINTS`], -1 for the wrist.
pub const MANO_PARENTS: [i32; 21] = [
    -1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14, 15, 3, 6, 12, 9,
];

/// A kinematic tree (or forest, for two hands) of named joints.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skeleton {
    /// Short name (`dog`, `body`, `hands`, or the user's).
    pub name: String,
    /// Joint names, unique.
    pub joints: Vec<String>,
    /// Parent index per joint; `None` for a root.
    pub parents: Vec<Option<usize>>,
    /// Left/right pairs `(left, right)` used for symmetry terms and flip augmentation.
    pub symmetric_pairs: Vec<(usize, usize)>,
}

fn i32_parents(p: &[i32]) -> Vec<Option<usize>> {
    p.iter()
        .map(|&x| if x < 0 { None } else { Some(x as usize) })
        .collect()
}

impl Skeleton {
    /// The 20-keypoint dog skeleton of Table 7, rooted at Withers.
    pub fn dog() -> Self {
        let mut parents = DOG_TABLE7_PARENTS.to_vec();
        // Re-root at Withers: reverse the path Withers(7) -> Throat(5) -> L_Eye(0).
        parents[DOG_WITHERS] = None;
        parents[5] = Some(DOG_WITHERS);
        parents[0] = Some(5);
        Self {
            name: "dog".into(),
            joints: DOG_JOINTS.iter().map(|s| s.to_string()).collect(),
            parents,
            symmetric_pairs: vec![
                (0, 1),
                (2, 3),
                (8, 9),
                (10, 11),
                (12, 13),
                (14, 15),
                (16, 17),
                (18, 19),
            ],
        }
    }

    /// SMPL's 24-joint body skeleton.
    pub fn body() -> Self {
        let joints: Vec<String> = SMPL_JOINTS.iter().map(|s| s.to_string()).collect();
        let mut pairs = Vec::new();
        for (i, n) in SMPL_JOINTS.iter().enumerate() {
            if let Some(rest) = n.strip_prefix("left_") {
                if let Some(j) = SMPL_JOINTS
                    .iter()
                    .position(|m| *m == format!("right_{rest}"))
                {
                    pairs.push((i, j));
                }
            }
        }
        Self {
            name: "body".into(),
            joints,
            parents: i32_parents(&SMPL_PARENTS),
            symmetric_pairs: pairs,
        }
    }

    /// One 21-keypoint MANO hand; `side` is `"left"` or `"right"` (used as a name prefix).
    pub fn hand(side: &str) -> Self {
        Self {
            name: format!("{side}_hand"),
            joints: MANO_JOINTS.iter().map(|s| format!("{side}_{s}")).collect(),
            parents: i32_parents(&MANO_PARENTS),
            symmetric_pairs: Vec::new(),
        }
    }

    /// Both hands as one 42-point forest: left hand 0..21, right hand 21..42.
    pub fn hands() -> Self {
        let l = Self::hand("left");
        let r = Self::hand("right");
        let mut joints = l.joints;
        joints.extend(r.joints);
        let mut parents = l.parents;
        parents.extend(r.parents.iter().map(|p| p.map(|x| x + 21)));
        Self {
            name: "hands".into(),
            joints,
            parents,
            symmetric_pairs: (0..21).map(|i| (i, i + 21)).collect(),
        }
    }

    /// A built-in skeleton by name: `dog`, `body` or `hands`.
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "dog" => Some(Self::dog()),
            "body" => Some(Self::body()),
            "hands" => Some(Self::hands()),
            _ => None,
        }
    }

    /// A built-in name, or else a path to a skeleton TOML file.
    pub fn builtin_or_file(spec: &str) -> Result<Self> {
        match Self::builtin(spec) {
            Some(s) => Ok(s),
            None => Self::from_toml_file(Path::new(spec)),
        }
    }

    /// Number of joints.
    pub fn len(&self) -> usize {
        self.joints.len()
    }

    /// True if the skeleton has no joints.
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    /// Index of a joint by name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j == name)
    }

    /// Bones as `(child, parent)` pairs, in joint order.
    pub fn bones(&self) -> Vec<(usize, usize)> {
        self.parents
            .iter()
            .enumerate()
            .filter_map(|(c, p)| p.map(|p| (c, p)))
            .collect()
    }

    /// Root joints (one for a tree, more for a forest).
    pub fn roots(&self) -> Vec<usize> {
        (0..self.len())
            .filter(|&i| self.parents[i].is_none())
            .collect()
    }

    /// Joints ordered so that every parent comes before its children.
    pub fn topological_order(&self) -> Vec<usize> {
        let mut order = Vec::with_capacity(self.len());
        let mut stack: Vec<usize> = self.roots();
        stack.reverse();
        while let Some(j) = stack.pop() {
            order.push(j);
            let mut kids: Vec<usize> = (0..self.len())
                .filter(|&c| self.parents[c] == Some(j))
                .collect();
            kids.reverse();
            stack.extend(kids);
        }
        order
    }

    /// Map each joint to its mirror joint (itself when unpaired).
    pub fn mirror_map(&self) -> Vec<usize> {
        let mut m: Vec<usize> = (0..self.len()).collect();
        for &(l, r) in &self.symmetric_pairs {
            m[l] = r;
            m[r] = l;
        }
        m
    }

    /// Pairs of bones `(left_bone_child, right_bone_child)` whose lengths should match: both
    /// endpoints of the one bone are the mirrors of the other's.
    pub fn symmetric_bones(&self) -> Vec<(usize, usize)> {
        let m = self.mirror_map();
        let mut out = Vec::new();
        for &(l, r) in &self.symmetric_pairs {
            if let (Some(pl), Some(pr)) = (self.parents[l], self.parents[r]) {
                if m[pl] == pr {
                    out.push((l, r));
                }
            }
        }
        out
    }

    /// Check that names are unique, parents are in range and the graph has no cycle.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.is_empty() {
            return Err("skeleton has no joints".into());
        }
        if self.parents.len() != self.joints.len() {
            return Err(format!(
                "{} joints but {} parents",
                self.joints.len(),
                self.parents.len()
            ));
        }
        for (i, n) in self.joints.iter().enumerate() {
            if self.joints[..i].contains(n) {
                return Err(format!("joint name `{n}` appears twice"));
            }
        }
        for (i, p) in self.parents.iter().enumerate() {
            if let Some(p) = p {
                if *p >= self.len() {
                    return Err(format!("parent {p} of joint {i} is out of range"));
                }
            }
        }
        if self.roots().is_empty() {
            return Err("no root joint (every joint has a parent: the tree has a cycle)".into());
        }
        if self.topological_order().len() != self.len() {
            return Err("parents form a cycle: some joints are not reachable from a root".into());
        }
        for &(l, r) in &self.symmetric_pairs {
            if l >= self.len() || r >= self.len() || l == r {
                return Err(format!("symmetric pair ({l}, {r}) is invalid"));
            }
        }
        Ok(())
    }

    /// Parse a skeleton TOML:
    ///
    /// ```toml
    /// name = "mouse"
    /// joints = ["snout", "neck", "tail"]
    /// parents = ["neck", "", "neck"]   # names ("" or "-" for a root) or indices (-1)
    /// symmetric = [["l_ear", "r_ear"]] # optional, names or indices
    /// ```
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let table: toml::Table = toml::from_str(text).map_err(|e| CoreError::Toml {
            path: path.into(),
            message: one_line(&e.to_string()),
        })?;
        let name = match table.get("name") {
            Some(toml::Value::String(s)) => s.clone(),
            Some(_) => return Err(CoreError::field(path, "name", "must be a string")),
            None => path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "custom".into()),
        };
        let joints: Vec<String> = match table.get("joints") {
            Some(toml::Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    v.as_str().map(str::to_string).ok_or_else(|| {
                        CoreError::field(path, format!("joints[{i}]"), "must be a string")
                    })
                })
                .collect::<Result<_>>()?,
            _ => {
                return Err(CoreError::field(
                    path,
                    "joints",
                    "missing or not an array of names",
                ))
            }
        };
        let resolve = |v: &toml::Value, field: String| -> Result<Option<usize>> {
            match v {
                toml::Value::Integer(i) if *i < 0 => Ok(None),
                toml::Value::Integer(i) => Ok(Some(*i as usize)),
                toml::Value::String(s) if s.is_empty() || s == "-" => Ok(None),
                toml::Value::String(s) => {
                    joints.iter().position(|j| j == s).map(Some).ok_or_else(|| {
                        CoreError::field(path, field, format!("unknown joint `{s}`"))
                    })
                }
                _ => Err(CoreError::field(
                    path,
                    field,
                    "must be a joint name or index",
                )),
            }
        };
        let parents: Vec<Option<usize>> = match table.get("parents") {
            Some(toml::Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(i, v)| resolve(v, format!("parents[{i}]")))
                .collect::<Result<_>>()?,
            _ => return Err(CoreError::field(path, "parents", "missing or not an array")),
        };
        let mut symmetric_pairs = Vec::new();
        if let Some(v) = table.get("symmetric") {
            let arr = v
                .as_array()
                .ok_or_else(|| CoreError::field(path, "symmetric", "must be an array of pairs"))?;
            for (i, pair) in arr.iter().enumerate() {
                let p = pair.as_array().filter(|p| p.len() == 2).ok_or_else(|| {
                    CoreError::field(
                        path,
                        format!("symmetric[{i}]"),
                        "must be a pair [left, right]",
                    )
                })?;
                let l = resolve(&p[0], format!("symmetric[{i}][0]"))?;
                let r = resolve(&p[1], format!("symmetric[{i}][1]"))?;
                match (l, r) {
                    (Some(l), Some(r)) => symmetric_pairs.push((l, r)),
                    _ => {
                        return Err(CoreError::field(
                            path,
                            format!("symmetric[{i}]"),
                            "pair entries must name joints",
                        ))
                    }
                }
            }
        }
        let sk = Self {
            name,
            joints,
            parents,
            symmetric_pairs,
        };
        sk.validate()
            .map_err(|m| CoreError::field(path, "parents", m))?;
        Ok(sk)
    }

    /// Read a skeleton TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = crate::fsutil::read_string(path)?;
        Self::from_toml_str(&text, path)
    }

    /// Serialise to the TOML accepted by [`Skeleton::from_toml_str`] (parents by name).
    pub fn to_toml_string(&self) -> String {
        let q = |s: &str| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""));
        let joints: Vec<String> = self.joints.iter().map(|j| q(j)).collect();
        let parents: Vec<String> = self
            .parents
            .iter()
            .map(|p| p.map(|p| q(&self.joints[p])).unwrap_or_else(|| q("")))
            .collect();
        let sym: Vec<String> = self
            .symmetric_pairs
            .iter()
            .map(|&(l, r)| format!("[{}, {}]", q(&self.joints[l]), q(&self.joints[r])))
            .collect();
        format!(
            "name = {}\njoints = [{}]\nparents = [{}]\nsymmetric = [{}]\n",
            q(&self.name),
            joints.join(", "),
            parents.join(", "),
            sym.join(", ")
        )
    }
}

pub(crate) use crate::error::one_line;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_constants_name_the_joints() {
        assert_eq!(DOG_JOINTS.len(), dog::COUNT);
        assert_eq!(DOG_JOINTS[dog::WITHERS], "Withers");
        assert_eq!(DOG_JOINTS[dog::TAIL_BASE], "TailBase");
        assert_eq!(DOG_JOINTS[dog::NOSE], "Nose");
        assert_eq!(DOG_JOINTS[dog::THROAT], "Throat");
        assert_eq!(DOG_JOINTS[dog::R_B_PAW], "R_B_Paw");
        assert_eq!(DOG_JOINTS[dog::L_EAR_BASE], "L_EarBase");
        assert_eq!(SMPL_JOINTS.len(), smpl::COUNT);
        assert_eq!(SMPL_JOINTS[smpl::PELVIS], "pelvis");
        assert_eq!(SMPL_JOINTS[smpl::NECK], "neck");
        assert_eq!(SMPL_JOINTS[smpl::HEAD], "head");
        assert_eq!(SMPL_JOINTS[smpl::L_WRIST], "left_wrist");
        assert_eq!(SMPL_JOINTS[smpl::R_HAND], "right_hand");
        assert_eq!(MANO_JOINTS.len(), mano::COUNT);
        assert_eq!(MANO_JOINTS[mano::WRIST], "wrist");
        assert_eq!(Skeleton::dog().roots(), vec![dog::WITHERS]);
    }

    #[test]
    fn dog_matches_table7() {
        let d = Skeleton::dog();
        assert_eq!(d.len(), 20);
        assert_eq!(d.joints[7], "Withers");
        assert_eq!(d.roots(), vec![DOG_WITHERS]);
        // Same undirected edge set as Table 7.
        let mut a: Vec<(usize, usize)> = DOG_TABLE7_PARENTS
            .iter()
            .enumerate()
            .filter_map(|(c, p)| p.map(|p| (c.min(p), c.max(p))))
            .collect();
        let mut b: Vec<(usize, usize)> = d
            .bones()
            .iter()
            .map(|&(c, p)| (c.min(p), c.max(p)))
            .collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        assert_eq!(b.len(), 19);
        // Rows of Table 7 spot-checked verbatim.
        assert_eq!(DOG_TABLE7_PARENTS[4], Some(2)); // Nose <- L_EarBase
        assert_eq!(DOG_TABLE7_PARENTS[17], Some(13)); // R_F_Paw <- R_F_Elbow
        assert_eq!(d.parents[10], Some(6)); // L_B_Knee <- TailBase
        d.validate().unwrap();
        assert_eq!(d.symmetric_bones().len(), 6 + 1); // 6 leg bones + R_EarBase/L_EarBase
    }

    #[test]
    fn body_and_hands() {
        let b = Skeleton::body();
        b.validate().unwrap();
        assert_eq!(b.len(), 24);
        assert_eq!(b.symmetric_pairs.len(), 9); // hip knee ankle foot collar shoulder elbow wrist hand
        assert_eq!(b.parents[21], Some(19));
        let h = Skeleton::hands();
        h.validate().unwrap();
        assert_eq!(h.len(), 42);
        assert_eq!(h.roots(), vec![0, 21]);
        assert_eq!(h.joints[38], "right_index_tip");
        assert_eq!(h.parents[38], Some(24));
    }

    #[test]
    fn toml_round_trip_and_errors() {
        let d = Skeleton::dog();
        let t = d.to_toml_string();
        let back = Skeleton::from_toml_str(&t, Path::new("dog.toml")).unwrap();
        assert_eq!(back, d);
        let bad = "joints = [\"a\", \"b\"]\nparents = [\"b\", \"a\"]\n";
        let e = Skeleton::from_toml_str(bad, Path::new("x.toml")).unwrap_err();
        assert!(e.to_string().contains("x.toml"), "{e}");
        assert!(
            e.to_string().contains("cycle") || e.to_string().contains("root"),
            "{e}"
        );
        let bad = "joints = [\"a\", \"b\"]\nparents = [-1, \"zz\"]\n";
        let e = Skeleton::from_toml_str(bad, Path::new("x.toml")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.toml: field `parents[1]`: unknown joint `zz`"
        );
        let e = Skeleton::from_toml_str("joints = [", Path::new("y.toml")).unwrap_err();
        assert!(e.to_string().starts_with("y.toml: malformed TOML"), "{e}");
    }
}
