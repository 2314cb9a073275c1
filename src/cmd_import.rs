//! `ipet import`: build a session folder from other tools' files (DeepLabCut CSV / .h5, SLEAP
//! analysis .h5, MMPose, OpenPose / Pose2Sim; anipose, Pose2Sim or EasyMocap calibration),
//! ready for `ipet triangulate`.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use ipet_core::npz::NpzOut;
use ipet_core::session::{SessionInfo, SessionPaths};
use ipet_core::{Calibration, Skeleton};
use ipet_import::{self as import, InstancePick, KeypointSet, OpenPoseFolder, OpenPoseKind};
use ndarray::{s, Array3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Format {
    /// DeepLabCut predictions, one file per camera: the .h5 (its default output) or the CSV
    /// (scorer / [individuals /] bodyparts / coords header rows), by extension.
    Dlc,
    /// SLEAP analysis .h5 (File > Export Analysis HDF5: tracks, node_names, ...), one file per
    /// camera.
    Sleap,
    /// MMPose predictions JSON, one file per camera.
    Mmpose,
    /// OpenPose / Pose2Sim JSON folder (one JSON per frame: *_keypoints.json, or any
    /// *.json ending in the frame number such as cam01.0000.json), one folder per camera.
    Openpose,
}

/// `--keypoints`: the keypoint set of the files (or an OpenPose hand array).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum KeypointsArg {
    /// OpenPose BODY_25 (25 points).
    #[value(name = "body25")]
    Body25,
    /// OpenPose BODY_25B (25 points; Pose2Sim's default model).
    #[value(name = "body25b")]
    Body25b,
    /// COCO-17 (MMPose/RTMPose body, YOLO-pose).
    #[value(name = "coco17")]
    Coco17,
    /// OpenPose COCO (18 points, with a neck).
    #[value(name = "coco18")]
    Coco18,
    /// HALPE-26 (AlphaPose, RTMPose body with feet).
    #[value(name = "halpe26")]
    Halpe26,
    /// COCO-WholeBody 133 (RTMPose/MMPose whole body).
    #[value(name = "wholebody133")]
    Wholebody133,
    /// AP-10K (17 animal points).
    #[value(name = "ap10k")]
    Ap10k,
    /// AnimalPose (20 animal points).
    #[value(name = "animalpose")]
    Animalpose,
    /// OpenPose's hand_left_keypoints_2d (21 points, to --skeleton hands).
    #[value(name = "hand-left")]
    HandLeft,
    /// OpenPose's hand_right_keypoints_2d (21 points, to --skeleton hands).
    #[value(name = "hand-right")]
    HandRight,
}

impl KeypointsArg {
    fn set(self) -> Option<KeypointSet> {
        Some(match self {
            Self::Body25 => KeypointSet::Body25,
            Self::Body25b => KeypointSet::Body25B,
            Self::Coco17 => KeypointSet::Coco17,
            Self::Coco18 => KeypointSet::Coco18,
            Self::Halpe26 => KeypointSet::Halpe26,
            Self::Wholebody133 => KeypointSet::WholeBody133,
            Self::Ap10k => KeypointSet::Ap10k,
            Self::Animalpose => KeypointSet::AnimalPose,
            Self::HandLeft | Self::HandRight => return None,
        })
    }
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// Session folder to create (its name becomes the session id).
    pub out: PathBuf,
    /// Calibration: anipose calibration.toml, Pose2Sim Calib.toml, or EasyMocap intri.yml
    /// (with --extri).
    #[arg(long)]
    pub calibration: PathBuf,
    /// EasyMocap extri.yml (with --calibration intri.yml).
    #[arg(long)]
    pub extri: Option<PathBuf>,
    /// Input format of the keypoint files.
    #[arg(long, value_enum)]
    pub format: Format,
    /// Skeleton the keypoints are mapped to: dog, body (SMPL-24), hands or a TOML file. A
    /// known keypoint set uses its shipped map to dog / body / hands (docs/FORMATS.md);
    /// otherwise joints are matched by name.
    #[arg(long, default_value = "dog")]
    pub skeleton: String,
    /// The animal to read from multi-animal files: a DeepLabCut individual (its
    /// `individuals` name) or a SLEAP track (its `track_names` entry). Default: DeepLabCut
    /// files from 2 or more cameras are associated (--instance; maDLC's labels differ per
    /// camera and swap), as are SLEAP tracks; one camera: the first.
    #[arg(long, value_name = "NAME")]
    pub individual: Option<String>,
    /// Joint-name mapping instead of the shipped one: `animalpose` (MMPose/AnimalPose names
    /// to ipet's dog by position), or a TOML file of `source = "target"` lines.
    #[arg(long)]
    pub joint_map: Option<String>,
    /// Keypoint set of the JSON files (openpose, mmpose). Default: Pose2Sim's Config.toml
    /// (`pose_model`) in the keypoint folder or up to 3 folders above it, else the only set
    /// with the files' number of keypoints; BODY_25 / BODY_25B (75 numbers) and COCO-17 /
    /// AP-10K (17 points) cannot be told apart without it.
    #[arg(long, value_enum, alias = "openpose")]
    pub keypoints: Option<KeypointsArg>,
    /// Frames per second of the recordings.
    #[arg(long, default_value_t = 60.0, value_parser = crate::args::fps_f64)]
    pub fps: f64,
    /// OUT may exist: replace the files an import writes there (session.toml,
    /// calibration.toml, keypoints2d/<camera>.npz) and keep everything else (videos, gt/, your
    /// own files). Without it an existing non-empty OUT is refused.
    #[arg(long)]
    pub force: bool,
    /// Which subject to import when the OpenPose files hold several people per frame (or
    /// multi-animal DeepLabCut / SLEAP files several animals, without --individual): the
    /// most persistent track (`persistent`, the default: most (frame, camera) detections), the
    /// `largest` in 3D, `first` (people[0] / the first individual of every file, no
    /// association) or a track number
    /// as listed by the import (0 = most persistent). Detections are associated across
    /// cameras by reprojection and over time by 3D distance (docs/FORMATS.md).
    #[arg(long, default_value = "persistent", value_name = "RULE|N")]
    pub instance: String,
    /// Write every associated track as a session of its own: OUT/instance<N>/ (N as listed),
    /// instead of one subject into OUT.
    #[arg(long)]
    pub all_instances: bool,
    /// Largest reprojection cost of one subject seen from two cameras, as a fraction of its
    /// on-screen size (bounding-box diagonal) for the association.
    #[arg(long, default_value_t = 0.1, value_parser = crate::args::positive_f64)]
    pub assoc_threshold: f64,
    /// Keypoint files, one per camera: CAMERA=PATH (camera names as in the calibration).
    #[arg(required = true, value_name = "CAMERA=PATH")]
    pub inputs: Vec<String>,
}

fn read_calibration(a: &ImportArgs) -> Result<Calibration> {
    if let Some(extri) = &a.extri {
        return Ok(import::read_easymocap_calibration(&a.calibration, extri)?);
    }
    let ext = a
        .calibration
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("");
    if ext == "yml" || ext == "yaml" {
        bail!(
            "{}: EasyMocap intrinsics need --extri extri.yml",
            a.calibration.display()
        );
    }
    let text = std::fs::read_to_string(&a.calibration)
        .with_context(|| format!("{}: cannot read", a.calibration.display()))?;
    if text.contains("[cam_") {
        Ok(Calibration::from_toml_str(&text, &a.calibration)?)
    } else {
        Ok(import::read_pose2sim_calibration(&a.calibration)?)
    }
}

fn mapping(spec: Option<&str>) -> Result<Option<HashMap<String, String>>> {
    match spec {
        None => Ok(None),
        Some("animalpose") => Ok(Some(import::animalpose_to_dog_mapping())),
        Some(file) => {
            let p = Path::new(file);
            let t: toml::Table = toml::from_str(
                &std::fs::read_to_string(p).with_context(|| format!("{file}: cannot read"))?,
            )
            .with_context(|| format!("{file}: malformed TOML"))?;
            let mut m = HashMap::new();
            for (k, v) in t {
                let v = v
                    .as_str()
                    .with_context(|| format!("{file}: `{k}` must map to a joint name string"))?;
                m.insert(k, v.to_string());
            }
            Ok(Some(m))
        }
    }
}

/// Read one camera's keypoints: the data, its keypoint set (if known) and how the set was
/// decided. `user_map`: a --joint-map is given (then an MMPose file keeps its own names
/// unless --keypoints or its meta_info names say which set it is).
fn read_keypoints(
    a: &ImportArgs,
    path: &Path,
    user_map: bool,
    associated: Option<&HashMap<PathBuf, import::Keypoints2d>>,
) -> Result<(import::Keypoints2d, Option<KeypointSet>, String)> {
    let flag = a.keypoints;
    let given = || "--keypoints".to_string();
    match a.format {
        Format::Dlc => {
            if flag.is_some() {
                bail!(
                    "--keypoints applies to --format openpose and mmpose; a DeepLabCut file names \
                     its body parts (map them with --joint-map)"
                );
            }
            let kp = match associated.and_then(|m| m.get(path)) {
                Some(kp) => kp.clone(),
                None => import::read_deeplabcut(path, a.individual.as_deref())?,
            };
            Ok((kp, None, String::new()))
        }
        Format::Sleap => {
            if flag.is_some() {
                bail!(
                    "--keypoints applies to --format openpose and mmpose; a SLEAP analysis file \
                     names its nodes (map them with --joint-map)"
                );
            }
            let kp = match (
                associated.and_then(|m| m.get(path)),
                a.individual.as_deref(),
            ) {
                (Some(kp), _) => kp.clone(),
                (None, None) => import::read_sleap_analysis(path)?,
                (None, Some(t)) => import::read_sleap_analysis_track(path, t)?,
            };
            Ok((kp, None, String::new()))
        }
        Format::Mmpose => {
            if matches!(flag, Some(KeypointsArg::HandLeft | KeypointsArg::HandRight)) {
                bail!("--keypoints hand-left / hand-right read OpenPose JSON (--format openpose)");
            }
            let mut kp = import::read_mmpose_json(path, InstancePick::HighestScore)?;
            let n = kp.n_joints();
            let set = match flag.and_then(KeypointsArg::set) {
                Some(s) => Some((s, given())),
                None => match KeypointSet::with_names(&kp.joints) {
                    Some(s) => Some((s, "its meta_info keypoint names".to_string())),
                    None if user_map => None,
                    None => match KeypointSet::with_len(n).as_slice() {
                        [one] => Some((*one, format!("the only keypoint set with {n} points"))),
                        [] => None,
                        many => bail!(
                            "{}: {n} keypoints per instance, which {} both have; say which with {}",
                            path.display(),
                            many.iter()
                                .map(|s| s.label())
                                .collect::<Vec<_>>()
                                .join(" and "),
                            many.iter()
                                .map(|s| format!("--keypoints {}", s.flag()))
                                .collect::<Vec<_>>()
                                .join(" or ")
                        ),
                    },
                },
            };
            match set {
                Some((s, how)) => {
                    if n != s.len() {
                        bail!(
                            "{}: {n} keypoints per instance, but {s} has {}; pass the --keypoints \
                             of the model that wrote the file",
                            path.display(),
                            s.len()
                        );
                    }
                    kp.joints = s.joint_names();
                    Ok((kp, Some(s), how))
                }
                None => Ok((kp, None, String::new())),
            }
        }
        Format::Openpose => {
            let folder = OpenPoseFolder::open(path)?;
            let (kind, set, how) = openpose_kind(flag, &folder)?;
            let kp = match associated.and_then(|m| m.get(path)) {
                Some(kp) => kp.clone(),
                // people[0] of each frame (one person per frame, or `--instance first`)
                None => folder.read(kind, InstancePick::Index(0))?,
            };
            Ok((kp, set, how))
        }
    }
}

/// The OpenPose keypoint kind of a folder: `--keypoints`, else detected.
fn openpose_kind(
    flag: Option<KeypointsArg>,
    folder: &OpenPoseFolder,
) -> Result<(OpenPoseKind, Option<KeypointSet>, String)> {
    let given = || "--keypoints".to_string();
    Ok({
        match flag {
            Some(KeypointsArg::HandLeft) => (OpenPoseKind::HandLeft, None, String::new()),
            Some(KeypointsArg::HandRight) => (OpenPoseKind::HandRight, None, String::new()),
            Some(f) => match f.set() {
                Some(s) => (OpenPoseKind::Pose(s), Some(s), given()),
                None => bail!("--keypoints {f:?} is not a body keypoint set"),
            },
            None => {
                let (s, origin) = folder.detect_set()?;
                (OpenPoseKind::Pose(s), Some(s), origin.to_string())
            }
        }
    })
}

/// What `--instance` asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
enum InstanceRule {
    Persistent,
    Largest,
    First,
    Track(usize),
}

fn instance_rule(v: &str) -> Result<InstanceRule> {
    Ok(match v {
        "persistent" => InstanceRule::Persistent,
        "largest" => InstanceRule::Largest,
        "first" => InstanceRule::First,
        n => InstanceRule::Track(n.parse().map_err(|_| {
            anyhow::anyhow!(
                "--instance {n}: expected persistent, largest, first or a track number (0, 1, ...)"
            )
        })?),
    })
}

/// The associated subjects of inputs with several subjects per frame (OpenPose people, the
/// individuals of multi-animal DeepLabCut files read without `--individual`): per track (in
/// the association's order) the keypoints of each input path, and a report. `None` when every
/// frame of every camera has at most one subject, or with `--instance first`.
#[allow(clippy::type_complexity)]
fn associate_instances(
    a: &ImportArgs,
    calib: &Calibration,
) -> Result<
    Option<(
        Vec<HashMap<PathBuf, import::Keypoints2d>>,
        usize,
        Vec<String>,
    )>,
> {
    let rule = instance_rule(&a.instance)?;
    // multi-animal files read without --individual: DeepLabCut individuals, SLEAP tracks
    let animals = matches!(a.format, Format::Dlc | Format::Sleap) && a.individual.is_none();
    if !(matches!(a.format, Format::Openpose) || animals) || rule == InstanceRule::First {
        return Ok(None);
    }
    let (what, one_rule) = if animals {
        (
            "individuals",
            "the first individual / track of every file is imported (name one with --individual)",
        )
    } else {
        ("people", "people[0] of every file is imported")
    };
    let mut cams = Vec::new();
    let mut inputs = Vec::new();
    let mut paths = Vec::new();
    for spec in &a.inputs {
        let Some((cam, path)) = spec.split_once('=') else {
            return Ok(None); // reported by the main loop
        };
        let Some(ci) = calib.index_of(cam) else {
            return Ok(None);
        };
        if animals {
            let p = Path::new(path);
            let all = if matches!(a.format, Format::Sleap) {
                import::read_sleap_analysis_all(p)?
            } else {
                import::read_deeplabcut_all(p)?
            };
            match animal_instances(all) {
                Some(i) => inputs.push(i),
                None => return Ok(None), // single-animal files: one subject per frame
            }
        } else {
            let folder = OpenPoseFolder::open(Path::new(path))?;
            let (kind, _, _) = openpose_kind(a.keypoints, &folder)?;
            inputs.push(folder.read_all(kind)?);
        }
        cams.push(calib.cameras[ci].clone());
        paths.push(PathBuf::from(path));
    }
    if animals {
        if let Some(c) = inputs.iter().position(|i| i.joints != inputs[0].joints) {
            bail!(
                "{}: its individuals have other bodyparts than those of {} ({} vs {}); the \
                 cameras' files must come from one project",
                paths[c].display(),
                paths[0].display(),
                inputs[c].joints.join(", "),
                inputs[0].joints.join(", ")
            );
        }
    }
    let most = inputs.iter().map(import::Instances2d::max_per_frame).max();
    if most.unwrap_or(0) <= 1 {
        return Ok(None);
    }
    if inputs.len() < 2 {
        eprintln!(
            "warning: the files hold several {what} per frame, and one camera cannot tell them apart (association needs 2 or more): {one_rule}"
        );
        return Ok(None);
    }
    let sub = Calibration {
        cameras: cams,
        metadata: calib.metadata.clone(),
    };
    let opts = import::AssocOptions {
        rel_threshold: a.assoc_threshold,
        fps: a.fps,
        ..Default::default()
    };
    let assoc = import::associate(&sub, &inputs, &opts)?;
    if assoc.tracks.is_empty() {
        bail!(
            "the files hold several {what} per frame, but none is seen consistently by two \
             cameras (reprojection above --assoc-threshold {} of their size); check the \
             calibration and the camera names, or pass --instance first",
            a.assoc_threshold
        );
    }
    let chosen = match rule {
        InstanceRule::Persistent | InstanceRule::First => 0,
        InstanceRule::Largest => assoc.largest().unwrap_or(0),
        InstanceRule::Track(n) => {
            if n >= assoc.tracks.len() {
                bail!(
                    "--instance {n}: the association found {} tracks (0..{})",
                    assoc.tracks.len(),
                    assoc.tracks.len() - 1
                );
            }
            n
        }
    };
    let mut report = vec![format!(
        "association: up to {} {what} per frame; {} tracks (subjects seen by >= 2 cameras)",
        most.unwrap_or(0),
        assoc.tracks.len()
    )];
    for (i, t) in assoc.tracks.iter().enumerate().take(8) {
        report.push(format!(
            "  track {i}: frames {}-{} ({} frames), {} detections, size {:.2}, reprojection median {:.1} px{}",
            t.frames.first().map_or(0, |f| f.0),
            t.frames.last().map_or(0, |f| f.0),
            t.frames.len(),
            t.detections(),
            t.size(),
            t.reproj_px(),
            if i == chosen && !a.all_instances { "  <- imported" } else { "" }
        ));
    }
    if assoc.tracks.len() > 8 {
        report.push(format!("  ... {} more", assoc.tracks.len() - 8));
    }
    let per_track: Vec<HashMap<PathBuf, import::Keypoints2d>> = (0..assoc.tracks.len())
        .map(|t| {
            paths
                .iter()
                .cloned()
                .zip(assoc.keypoints(t, &inputs))
                .collect()
        })
        .collect();
    Ok(Some((per_track, chosen, report)))
}

/// The animals of one multi-animal file (its individuals or tracks, each with its name) as
/// instances per frame: every named one with the bodyparts of the first (DeepLabCut's
/// `single` individual of unique bodyparts is left out), those with a detection that frame.
/// `None`: a single-animal file, or one animal.
fn animal_instances(all: Vec<(String, import::Keypoints2d)>) -> Option<import::Instances2d> {
    let (_, first) = all.first()?;
    let joints = first.joints.clone();
    let same: Vec<&import::Keypoints2d> = all
        .iter()
        .filter(|(n, kp)| !n.is_empty() && kp.joints == joints)
        .map(|(_, kp)| kp)
        .collect();
    if same.len() < 2 {
        return None;
    }
    let frames = same.iter().map(|k| k.frames()).max().unwrap_or(0);
    let per_frame = (0..frames)
        .map(|f| {
            same.iter()
                .filter(|k| f < k.frames() && k.data.slice(s![f, .., 2]).iter().any(|&c| c > 0.0))
                .map(|k| k.data.slice(s![f, .., ..]).to_owned())
                .collect()
        })
        .collect();
    Some(import::Instances2d {
        joints,
        frames: per_frame,
    })
}

/// Map one camera's keypoints to the skeleton: `--joint-map`, else the keypoint set's shipped
/// map to a built-in skeleton, else by name. Returns the data and a line saying how.
fn map_to_skeleton(
    a: &ImportArgs,
    kp: &import::Keypoints2d,
    set: Option<KeypointSet>,
    skeleton: &Skeleton,
    map: Option<&HashMap<String, String>>,
) -> Result<(Array3<f32>, String)> {
    let mapped = |d: &Array3<f32>| -> Vec<String> {
        (0..skeleton.len())
            .filter(|&j| d.slice(s![.., j, 2]).iter().any(|&c| c > 0.0))
            .map(|j| skeleton.joints[j].clone())
            .collect()
    };
    if let Some(m) = map {
        let d = import::map_joints(kp, skeleton, Some(m))?;
        let note = format!("--joint-map: {} of {} joints", m.len(), skeleton.len());
        return Ok((d, note));
    }
    let builtin = Skeleton::builtin(&a.skeleton).is_some();
    if let (Some(s), true) = (set, builtin) {
        let Some(table) = s.shipped_map(&skeleton.name) else {
            let to = s.shipped_skeletons();
            bail!(
                "no shipped map from {s} keypoints to skeleton `{}` (there is one to {}); pass \
                 --skeleton {} or a --joint-map FILE",
                skeleton.name,
                to.join(", "),
                to.first().copied().unwrap_or("FILE")
            );
        };
        let d = import::map_joints_table(kp, skeleton, table)?;
        let named: Vec<&str> = table.iter().map(|(t, _)| *t).collect();
        let missing: Vec<&str> = skeleton
            .joints
            .iter()
            .map(String::as_str)
            .filter(|j| !named.contains(j))
            .collect();
        let averaged: Vec<String> = table
            .iter()
            .filter(|(_, src)| src.len() > 1)
            .map(|(t, src)| format!("{t} = mean({})", src.join(", ")))
            .collect();
        let mut note = format!(
            "{s} -> {} (shipped map): {} of {} joints",
            skeleton.name,
            table.len(),
            skeleton.len()
        );
        if !averaged.is_empty() {
            note.push_str(&format!("; {}", averaged.join(", ")));
        }
        if !missing.is_empty() {
            note.push_str(&format!("; no source for {}", missing.join(", ")));
        }
        return Ok((d, note));
    }
    let d = import::map_joints(kp, skeleton, None)?;
    let note = format!("by name: {} of {} joints", mapped(&d).len(), skeleton.len());
    Ok((d, note))
}

/// A valid `--fps`; an existing OUT refused unless empty or `--force` (never deleted).
fn check_out(a: &ImportArgs) -> Result<()> {
    if !(a.fps.is_finite() && a.fps > 0.0 && a.fps <= 10_000.0) {
        bail!("--fps {} must be a frame rate in (0, 10000]", a.fps);
    }
    if !a.out.exists() {
        return Ok(());
    }
    if !a.out.is_dir() {
        bail!(
            "{}: exists and is not a folder; choose another session folder",
            a.out.display()
        );
    }
    let empty = std::fs::read_dir(&a.out)
        .with_context(|| format!("{}: cannot list", a.out.display()))?
        .next()
        .is_none();
    if !empty && !a.force {
        bail!(
            "{}: already exists and is not empty; ipet import never deletes a folder: choose a new one, or pass --force to replace only the files an import writes (session.toml, calibration.toml, keypoints2d/<camera>.npz)",
            a.out.display()
        );
    }
    Ok(())
}

/// Move what the import wrote into `tmp` into `out`: a rename when `out` does not exist (or is
/// empty), else file by file, replacing only those files.
fn install(tmp: &Path, out: &Path) -> Result<()> {
    let empty = out.is_dir()
        && std::fs::read_dir(out)
            .map(|mut d| d.next().is_none())
            .unwrap_or(false);
    if empty {
        std::fs::remove_dir(out).with_context(|| format!("{}: cannot replace", out.display()))?;
    }
    if !out.exists() {
        std::fs::rename(tmp, out).with_context(|| format!("{}: cannot write", out.display()))?;
        return Ok(());
    }
    let mut files = Vec::new();
    let mut stack = vec![tmp.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).with_context(|| format!("{}: cannot list", d.display()))? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                files.push(p);
            }
        }
    }
    for f in files {
        let rel = f.strip_prefix(tmp).unwrap_or(&f);
        let to = out.join(rel);
        if let Some(dir) = to.parent() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("{}: cannot create", dir.display()))?;
        }
        std::fs::rename(&f, &to).with_context(|| format!("{}: cannot write", to.display()))?;
    }
    let _ = std::fs::remove_dir_all(tmp);
    Ok(())
}

pub fn run(mut a: ImportArgs, quiet: bool) -> Result<()> {
    check_out(&a)?;
    let skeleton = Skeleton::builtin_or_file(&a.skeleton)?;
    let calib = read_calibration(&a)?;
    // For JSON inputs `--joint-map animalpose` is the AnimalPose set with its shipped map
    // (an MMPose inferencer file has no names to map by); DeepLabCut / SLEAP files map their
    // names.
    if a.individual.is_some() && !matches!(a.format, Format::Dlc | Format::Sleap) {
        bail!(
            "--individual applies to --format dlc and sleap (multi-animal files); OpenPose and \
             MMPose files are read one person per frame"
        );
    }
    let named = matches!(a.format, Format::Dlc | Format::Sleap);
    let map = if a.joint_map.as_deref() == Some("animalpose") && !named {
        match a.keypoints {
            None | Some(KeypointsArg::Animalpose) => a.keypoints = Some(KeypointsArg::Animalpose),
            Some(k) => bail!(
                "--joint-map animalpose maps AnimalPose keypoints, but --keypoints {} says the \
                 files hold another set; drop one of the two",
                k.to_possible_value()
                    .map(|v| v.get_name().to_string())
                    .unwrap_or_default()
            ),
        }
        None
    } else {
        mapping(a.joint_map.as_deref())?
    };
    let assoc = associate_instances(&a, &calib)?;
    if a.all_instances && assoc.is_none() {
        bail!(
            "--all-instances: the inputs hold at most one subject per frame (or --instance \
             first); import them without it"
        );
    }
    match assoc {
        None => import_one(&a, &a.out, &calib, &skeleton, map.as_ref(), None, quiet),
        Some((tracks, chosen, report)) => {
            if !quiet {
                for line in &report {
                    println!("{line}");
                }
            }
            if a.all_instances {
                for (t, kp) in tracks.iter().enumerate() {
                    let out = a.out.join(format!("instance{t}"));
                    import_one(&a, &out, &calib, &skeleton, map.as_ref(), Some(kp), quiet)?;
                }
                Ok(())
            } else {
                let kp = &tracks[chosen];
                import_one(&a, &a.out, &calib, &skeleton, map.as_ref(), Some(kp), quiet)
            }
        }
    }
}

/// Import the inputs (or, for associated OpenPose inputs, the track `associated`) into the
/// session folder `out`.
fn import_one(
    a: &ImportArgs,
    out: &Path,
    calib: &Calibration,
    skeleton: &Skeleton,
    map: Option<&HashMap<String, String>>,
    associated: Option<&HashMap<PathBuf, import::Keypoints2d>>,
    quiet: bool,
) -> Result<()> {
    let mut per_cam: Vec<(usize, String, Array3<f32>)> = Vec::new();
    // (camera, set, how it was decided) of the first input with a keypoint set.
    let mut chosen: Option<(String, KeypointSet, String)> = None;
    let mut map_note: Option<String> = None;
    let mut coverage: Vec<String> = Vec::new();
    for spec in &a.inputs {
        let (cam, path) = spec
            .split_once('=')
            .with_context(|| format!("`{spec}`: expected CAMERA=PATH"))?;
        let Some(ci) = calib.index_of(cam) else {
            bail!(
                "`{spec}`: unknown camera `{cam}`; {} has {}",
                a.calibration.display(),
                calib.names().join(", ")
            );
        };
        if per_cam.iter().any(|(i, _, _)| *i == ci) {
            bail!("`{spec}`: camera `{cam}` given twice");
        }
        let path = Path::new(path);
        let (kp, set, how) = read_keypoints(a, path, map.is_some(), associated)?;
        if let Some(s) = set {
            match &chosen {
                Some((first_cam, first, first_how)) if *first != s => bail!(
                    "`{spec}`: camera `{cam}` holds {s} ({how}) but camera `{first_cam}` holds \
                     {first} ({first_how}); import cameras of one keypoint set together, or say \
                     which with --keypoints"
                ),
                Some(_) => {}
                None => chosen = Some((cam.to_string(), s, how.clone())),
            }
        }
        let (data, note) = map_to_skeleton(a, &kp, set, skeleton, map).with_context(|| {
            format!(
                "{}: joints do not match skeleton `{}`",
                path.display(),
                skeleton.name
            )
        })?;
        if map_note.is_none() {
            map_note = Some(note);
        }
        let detected = (0..data.shape()[0])
            .filter(|&f| (0..data.shape()[1]).any(|j| data[[f, j, 2]] > 0.0))
            .count();
        coverage.push(format!("{cam} {detected}/{}", data.shape()[0]));
        per_cam.push((ci, cam.to_string(), data));
    }
    per_cam.sort_by_key(|(i, _, _)| *i);
    let frames = per_cam
        .iter()
        .map(|(_, _, d)| d.shape()[0])
        .max()
        .unwrap_or(0);
    if frames == 0 {
        bail!("no frames in any input");
    }
    let id = out
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "session".into());
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .with_context(|| format!("{}: cannot create", parent.display()))?;
    let tmp = parent.join(format!(".{id}.partial"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    let paths = SessionPaths::new(&tmp);
    let used = Calibration {
        cameras: per_cam
            .iter()
            .map(|(i, _, _)| calib.cameras[*i].clone())
            .collect(),
        metadata: calib.metadata.clone(),
    };
    used.write(&paths.calibration())?;
    let key = match skeleton.name.as_str() {
        "dog" | "body" | "hands" => skeleton.name.clone(),
        other => other.to_string(),
    };
    for (_, cam, d) in &per_cam {
        let mut full = Array3::<f32>::from_elem((frames, skeleton.len(), 3), f32::NAN);
        full.slice_mut(s![.., .., 2]).fill(0.0);
        full.slice_mut(s![..d.shape()[0], .., ..]).assign(d);
        let mut z = NpzOut::new();
        z.add(&key, full);
        z.write(&paths.keypoints2d(cam))?;
    }
    let info = SessionInfo {
        id: id.clone(),
        dog: "unknown".into(),
        human: "unknown".into(),
        category: None,
        fps: a.fps,
        frames,
        cameras: per_cam.iter().map(|(_, c, _)| c.clone()).collect(),
        caption: String::new(),
        audio: None,
        commands: Vec::new(),
    };
    info.write(&paths.session_toml())?;
    install(&tmp, out)?;
    if !quiet {
        if let Some((_, set, how)) = &chosen {
            println!("keypoints: {set} ({how})");
        }
        if let Some(note) = &map_note {
            println!("joints: {note}");
        }
        println!("frames with a detection: {}", coverage.join(", "));
        println!(
            "imported {} cameras x {} frames ({} joints, skeleton `{}`) into {}",
            per_cam.len(),
            frames,
            skeleton.len(),
            skeleton.name,
            out.display()
        );
        println!(
            "next: ipet triangulate {} --skeleton {}",
            out.display(),
            a.skeleton
        );
    }
    Ok(())
}
