//! `ipet import`: build a session folder from other tools' files (DeepLabCut, MMPose,
//! OpenPose; anipose, Pose2Sim or EasyMocap calibration), ready for `ipet triangulate`.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use ipet_core::npz::NpzOut;
use ipet_core::session::{SessionInfo, SessionPaths};
use ipet_core::{Calibration, Skeleton};
use ipet_import::{self as import, InstancePick, OpenPoseKind};
use ndarray::{s, Array3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Format {
    /// DeepLabCut CSV (scorer / bodyparts / coords header rows), one file per camera.
    Dlc,
    /// MMPose predictions JSON, one file per camera.
    Mmpose,
    /// OpenPose JSON folder (one *_keypoints.json per frame), one folder per camera.
    Openpose,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum OpenPoseSet {
    Body25,
    Coco18,
    HandLeft,
    HandRight,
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
    /// Skeleton the keypoints are mapped to by joint name: dog, body, hands or a TOML file.
    #[arg(long, default_value = "dog")]
    pub skeleton: String,
    /// Joint-name mapping: `animalpose` (MMPose/AnimalPose names to ipet's dog by position),
    /// or a TOML file of `source = "target"` lines.
    #[arg(long)]
    pub joint_map: Option<String>,
    /// Which OpenPose array to read.
    #[arg(long, value_enum, default_value = "body25")]
    pub openpose: OpenPoseSet,
    /// Frames per second of the recordings.
    #[arg(long, default_value_t = 60.0)]
    pub fps: f64,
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

pub fn run(a: ImportArgs, quiet: bool) -> Result<()> {
    let skeleton = Skeleton::builtin_or_file(&a.skeleton)?;
    let calib = read_calibration(&a)?;
    let map = mapping(a.joint_map.as_deref())?;
    let mut per_cam: Vec<(usize, String, Array3<f32>)> = Vec::new();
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
        let kp = match a.format {
            Format::Dlc => import::read_deeplabcut_csv(path)?,
            Format::Mmpose => import::read_mmpose_json(path, InstancePick::HighestScore)?,
            Format::Openpose => import::read_openpose_folder(
                path,
                match a.openpose {
                    OpenPoseSet::Body25 => OpenPoseKind::Body25,
                    OpenPoseSet::Coco18 => OpenPoseKind::Coco18,
                    OpenPoseSet::HandLeft => OpenPoseKind::HandLeft,
                    OpenPoseSet::HandRight => OpenPoseKind::HandRight,
                },
            )?,
        };
        let data = import::map_joints(&kp, &skeleton, map.as_ref()).with_context(|| {
            format!(
                "{}: joints do not match skeleton `{}`",
                path.display(),
                skeleton.name
            )
        })?;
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
    let id = a
        .out
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "session".into());
    let parent = a
        .out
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
    if a.out.exists() {
        std::fs::remove_dir_all(&a.out)
            .with_context(|| format!("{}: cannot replace", a.out.display()))?;
    }
    std::fs::rename(&tmp, &a.out).with_context(|| format!("{}: cannot write", a.out.display()))?;
    if !quiet {
        println!(
            "imported {} cameras x {} frames ({} joints, skeleton `{}`) into {}",
            per_cam.len(),
            frames,
            skeleton.len(),
            skeleton.name,
            a.out.display()
        );
        println!(
            "next: ipet triangulate {} --skeleton {}",
            a.out.display(),
            a.skeleton
        );
    }
    Ok(())
}
