//! `ipet fit`: fit a body model to a session's 3D keypoints; write params npz, glTF, BVH.

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use ipet_core::npz::NpzIn;
use ipet_core::session::SessionInfo;
use ipet_core::{Calibration, Skeleton};
use ndarray::{Array2, Array3, Ix2, Ix3};
use smal_fit::fit::{dog_angle_errors, FitOptions, Views2d};
use smal_fit::model::LbsModel;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct FitArgs {
    /// Session folder (sessions/<id>/).
    pub session: PathBuf,
    /// Skeleton of the keypoints: dog or body.
    #[arg(long, default_value = "dog")]
    pub skeleton: String,
    /// Body model: builtin (procedural dog / human), a SMAL/SMPL-schema FILE.npz, or a glTF
    /// skin FILE.glb.
    #[arg(long, default_value = "builtin")]
    pub model: String,
    /// Keypoint map TOML for models without one (glTF skins, npz without kp_* keys).
    #[arg(long, value_name = "TOML")]
    pub keypoint_map: Option<PathBuf>,
    /// Keypoints to fit: triangulated (<session>/triangulated/<skeleton>.npz), gt
    /// (<session>/gt/, synthetic only), or an npz with `points` or `keypoints` (F,K,3).
    #[arg(long, default_value = "triangulated")]
    pub input: String,
    /// Output folder (default <session>/fit).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Frame whose keypoints fix the shape (default: chosen automatically).
    #[arg(long, value_name = "N")]
    pub canonical_frame: Option<usize>,
    /// Refine the shape in every frame too (the paper fixes it).
    #[arg(long)]
    pub fit_shape_per_frame: bool,
    /// Do not write posed vertices and faces into the npz.
    #[arg(long)]
    pub no_vertices: bool,
    /// Weight of the temporal term (0 = off).
    #[arg(long, default_value_t = 1.0)]
    pub temporal_weight: f64,
    /// Weight of the Gaussian pose prior.
    #[arg(long, default_value_t = 1.0)]
    pub prior_weight: f64,
    /// Also fit the 2D detections of every camera (keypoints2d/ + calibration.toml).
    #[arg(long)]
    pub use_2d: bool,
    /// Frames per second when the session has no session.toml.
    #[arg(long, default_value_t = 60.0)]
    pub fps: f64,
    /// Write the model as a SMAL/SMPL-schema npz here and exit (e.g. for the PyTorch reference).
    #[arg(long, value_name = "FILE.npz")]
    pub export_model: Option<PathBuf>,
}

/// Load the body model named by `--model` for `skeleton`.
pub fn load_model(spec: &str, sk: &Skeleton, keymap: Option<&Path>) -> Result<LbsModel> {
    let names = sk.joints.clone();
    let mut model = match spec {
        "builtin" => match sk.name.as_str() {
            "dog" => smal_fit::builtin::dog(),
            "body" => smal_fit::builtin::human(),
            other => bail!(
                "--model builtin has no model for skeleton `{other}`; give --model FILE.npz or FILE.glb with --keypoint-map"
            ),
        },
        f if f.ends_with(".glb") => smal_fit::gltf::load_glb(Path::new(f))?,
        f if f.ends_with(".npz") => smal_fit::npzmodel::load(Path::new(f), &names)?,
        other => bail!("--model {other}: expected builtin, FILE.npz or FILE.glb"),
    };
    if let Some(km) = keymap {
        let text = std::fs::read_to_string(km).with_context(|| format!("{}", km.display()))?;
        smal_fit::keymap::apply(&mut model, &text, km, &names)?;
    }
    if model.keypoints.is_empty() {
        bail!(
            "{}: the model has no keypoint map for skeleton `{}`; pass --keypoint-map map.toml (see docs/FORMATS.md)",
            spec,
            sk.name
        );
    }
    if model.keypoint_names != names {
        bail!(
            "{}: the model's keypoints ({}) are not the `{}` skeleton's; pass --keypoint-map",
            spec,
            model.keypoint_names.join(", "),
            sk.name
        );
    }
    Ok(model)
}

struct Input {
    points: Array3<f32>,
    weights: Array2<f32>,
    frame_error: Option<Vec<f64>>,
    label: String,
}

fn read_input(a: &FitArgs, sk: &Skeleton) -> Result<Input> {
    let k = sk.len();
    let s = &a.session;
    let gt_name = if sk.name == "body" { "human" } else { &sk.name };
    let (path, key, score_key) = match a.input.as_str() {
        "triangulated" => (
            s.join("triangulated").join(format!("{}.npz", sk.name)),
            "points",
            Some("score"),
        ),
        "gt" => (
            s.join("gt").join(format!("{gt_name}.npz")),
            if sk.name == "body" {
                "joints"
            } else {
                "keypoints"
            },
            None,
        ),
        f => (PathBuf::from(f), "", Some("score")),
    };
    if !path.exists() {
        bail!(
            "{}: not found; run `ipet triangulate {}` first or pass --input gt|FILE.npz",
            path.display(),
            s.display()
        );
    }
    let mut z = NpzIn::open(&path)?;
    let key = if key.is_empty() {
        if z.has("points") {
            "points"
        } else {
            "keypoints"
        }
    } else {
        key
    };
    let points = z
        .f32(key, &[None, Some(k), Some(3)])?
        .into_dimensionality::<Ix3>()
        .context("points")?;
    let f = points.shape()[0];
    let weights = match score_key {
        Some(sc) if z.has(sc) => z
            .f32(sc, &[Some(f), Some(k)])?
            .into_dimensionality::<Ix2>()
            .context("score")?
            .mapv(|x| if x.is_finite() { x.max(0.0) } else { 0.0 }),
        _ => Array2::from_elem((f, k), 1.0),
    };
    let frame_error = if z.has("error") {
        let e = z
            .f32("error", &[Some(f), Some(k)])?
            .into_dimensionality::<Ix2>()
            .context("error")?;
        Some(
            e.outer_iter()
                .map(|r| {
                    let v: Vec<f64> = r
                        .iter()
                        .filter(|x| x.is_finite())
                        .map(|&x| x as f64)
                        .collect();
                    if v.is_empty() {
                        f64::NAN
                    } else {
                        v.iter().sum::<f64>() / v.len() as f64
                    }
                })
                .collect(),
        )
    } else {
        None
    };
    Ok(Input {
        points,
        weights,
        frame_error,
        label: path.display().to_string(),
    })
}

fn read_views(session: &Path, sk: &Skeleton, f: usize) -> Result<Views2d> {
    let calib = Calibration::read(&session.join("calibration.toml"))?;
    let mut cameras = Vec::new();
    let mut detections = Vec::new();
    for cam in calib.cameras.iter() {
        let p = session
            .join("keypoints2d")
            .join(format!("{}.npz", cam.name));
        if !p.exists() {
            continue;
        }
        let mut z = NpzIn::open(&p)?;
        let d = z
            .f32(&sk.name, &[Some(f), Some(sk.len()), Some(3)])?
            .into_dimensionality::<Ix3>()
            .context("keypoints2d")?;
        cameras.push(cam.clone());
        detections.push(d);
    }
    if cameras.is_empty() {
        bail!(
            "{}: --use-2d found no keypoints2d/<camera>.npz for the calibration's cameras",
            session.display()
        );
    }
    Ok(Views2d {
        cameras,
        detections,
    })
}

fn mean_finite(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

pub fn run(a: FitArgs, quiet: bool) -> Result<()> {
    let sk = match a.skeleton.as_str() {
        "dog" | "body" => Skeleton::builtin(&a.skeleton).context("skeleton")?,
        other => bail!("--skeleton {other}: ipet fit supports dog and body"),
    };
    let model = load_model(&a.model, &sk, a.keypoint_map.as_deref())?;
    if let Some(p) = &a.export_model {
        smal_fit::npzmodel::save(&model, p)?;
        println!(
            "wrote {} ({} vertices, {} joints, {} betas)",
            p.display(),
            model.num_vertices(),
            model.num_joints(),
            model.num_betas
        );
        return Ok(());
    }
    let info_path = a.session.join("session.toml");
    let fps = if info_path.exists() {
        SessionInfo::read(&info_path)?.fps
    } else {
        a.fps
    };
    let input = read_input(&a, &sk)?;
    let f = input.points.shape()[0];
    let mut opts = FitOptions {
        canonical_frame: a.canonical_frame,
        fit_shape_per_frame: a.fit_shape_per_frame,
        fps,
        temporal_weight: a.temporal_weight,
        prior_weight: a.prior_weight,
        frame_error: input.frame_error.clone(),
        ..FitOptions::default()
    };
    if a.use_2d {
        opts.views = Some(read_views(&a.session, &sk, f)?);
    }
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new(f as u64);
        b.set_style(
            ProgressStyle::with_template("fit {bar:40} {pos}/{len} frames {per_sec} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    };
    let t0 = Instant::now();
    let res = smal_fit::fit::fit_keypoints_with_progress(
        &model,
        input.points.view(),
        input.weights.view(),
        &opts,
        &|n| bar.inc(n as u64),
    )
    .with_context(|| input.label.clone())?;
    let secs = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let out = a.out.clone().unwrap_or_else(|| a.session.join("fit"));
    let npz = out.join(format!("{}.npz", sk.name));
    let glb = out.join(format!("{}.glb", sk.name));
    let bvh = out.join(format!("{}.bvh", sk.name));
    let vertices = !a.no_vertices && model.num_vertices() < 10_000;
    smal_fit::output::write_fit_npz(&npz, &model, &res, fps, vertices)?;
    smal_fit::gltf::write_glb(&glb, &model, &res.betas, &res.poses, &res.trans, fps)?;
    smal_fit::bvh::write_bvh(&bvh, &model, &res.betas, &res.poses, &res.trans, fps)?;
    let err_mm = 1000.0 * mean_finite(res.error.iter().copied());
    println!(
        "fit {}: {} frames, model {} ({} joints, {} vertices), canonical frame {}, {:.2} s ({:.0} frames/s)",
        a.session.display(),
        f,
        model.name,
        model.num_joints(),
        model.num_vertices(),
        res.canonical_frame,
        secs,
        f as f64 / secs.max(1e-9)
    );
    println!("  keypoint error to the input  {err_mm:.1} mm (mean over frames)");
    // Against ground truth when the session is synthetic.
    let gt_path = a.session.join("gt").join(if sk.name == "body" {
        "human.npz"
    } else {
        "dog.npz"
    });
    let mut report = format!(
        "frames = {f}\nfps = {fps}\nmodel = \"{}\"\ncanonical_frame = {}\nseconds = {secs:.3}\nframes_per_second = {:.1}\nkeypoint_error_mm = {err_mm:.3}\n",
        model.name,
        res.canonical_frame,
        f as f64 / secs.max(1e-9)
    );
    if gt_path.exists() {
        let mut z = NpzIn::open(&gt_path)?;
        let key = if sk.name == "body" {
            "joints"
        } else {
            "keypoints"
        };
        let gt = z
            .f32(key, &[Some(f), Some(sk.len()), Some(3)])?
            .into_dimensionality::<Ix3>()
            .context("gt")?;
        let d = |fi: usize, ki: usize, p: [f64; 3]| -> f64 {
            ((p[0] - gt[[fi, ki, 0]] as f64).powi(2)
                + (p[1] - gt[[fi, ki, 1]] as f64).powi(2)
                + (p[2] - gt[[fi, ki, 2]] as f64).powi(2))
            .sqrt()
        };
        let fit_gt = mean_finite(
            (0..f)
                .flat_map(|fi| {
                    let r = &res.keypoints[fi];
                    (0..sk.len()).map(move |ki| (fi, ki, [r[ki].x, r[ki].y, r[ki].z]))
                })
                .map(|(fi, ki, p)| d(fi, ki, p)),
        );
        let in_gt = mean_finite(
            (0..f)
                .flat_map(|fi| (0..sk.len()).map(move |ki| (fi, ki)))
                .map(|(fi, ki)| {
                    let p = [
                        input.points[[fi, ki, 0]] as f64,
                        input.points[[fi, ki, 1]] as f64,
                        input.points[[fi, ki, 2]] as f64,
                    ];
                    d(fi, ki, p)
                }),
        );
        println!(
            "  against gt/: input {:.1} mm, fitted model keypoints {:.1} mm (ratio {:.2})",
            1000.0 * in_gt,
            1000.0 * fit_gt,
            fit_gt / in_gt
        );
        report.push_str(&format!(
            "input_gt_error_mm = {:.3}\nfit_gt_error_mm = {:.3}\n",
            1000.0 * in_gt,
            1000.0 * fit_gt
        ));
        if sk.name == "dog" && z.has("rotations") {
            let rots = z
                .f32("rotations", &[Some(f), Some(20), Some(3)])?
                .into_dimensionality::<Ix3>()
                .context("rotations")?;
            let s = model.shaped(&res.betas);
            let roots: Vec<_> = res
                .poses
                .iter()
                .zip(&res.trans)
                .map(|(p, t)| model.pose(&s, p, t).rw[0])
                .collect();
            let (bone, torso) = dog_angle_errors(&res.keypoints, &roots, gt.view(), rots.view());
            println!("  joint angles vs gt: bone directions {bone:.1} deg, torso orientation {torso:.1} deg");
            report.push_str(&format!(
                "bone_direction_error_deg = {bone:.3}\ntorso_orientation_error_deg = {torso:.3}\n"
            ));
        }
    }
    let rep = out.join(format!("{}_report.toml", sk.name));
    ipet_core::fsutil::write_string_atomic(&rep, &report)?;
    println!(
        "  wrote {}, {}, {}, {}",
        npz.display(),
        glb.display(),
        bvh.display(),
        rep.display()
    );
    Ok(())
}
