//! The session driver behind `ipet fit`: one session's 3D keypoints in, the fit files out.
//!
//! ```text
//! <session>/triangulated/<skeleton>.npz  points (F,K,3) m, score (F,K), error (F,K) px
//!   (or gt/<file> for synthetic sessions, or any npz with `points` / `keypoints`)
//! <session>/keypoints2d/<camera>.npz + calibration.toml   only with `use_2d`
//!        -> fit::fit_keypoints_with_progress
//! <session>/fit/<skeleton>.npz, .glb, .bvh, _report.toml
//! ```
//!
//! Weights: the triangulation's `score` (clamped to ≥ 0, NaN → 0), else 1. The per-frame mean
//! reprojection `error` (px) steers the choice of the canonical frame. When the session has
//! ground truth (`gt/`, [`ipet_core::session::gt_source`]) the report adds the input's and the
//! fit's keypoint error against it (mm) and, for the dog, bone-direction and torso-orientation
//! errors (degrees).

use crate::error::{FitError, Result};
use crate::fit::{dog_angle_errors, FitOptions, FitResult, Views2d};
use crate::model::LbsModel;
use ipet_core::npz::NpzIn;
use ipet_core::session::{SessionInfo, SessionPaths};
use ipet_core::{Calibration, Skeleton};
use ndarray::{Array2, Array3, ArrayView3, Ix2, Ix3};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Largest model whose posed vertices go into the npz (the glTF always has the mesh).
const MAX_NPZ_VERTICES: usize = 10_000;

/// Loads the body model named by `spec` for skeleton `sk`: `builtin` (procedural dog / human),
/// a SMAL/SMPL-schema `FILE.npz` or a glTF skin `FILE.glb`, with an optional keypoint map.
pub fn load_model(spec: &str, sk: &Skeleton, keymap: Option<&Path>) -> Result<LbsModel> {
    let names = sk.joints.clone();
    let mut model = match spec {
        "builtin" => match sk.name.as_str() {
            "dog" => crate::builtin::dog(),
            "body" => crate::builtin::human(),
            other => return Err(FitError::Invalid(format!(
                "--model builtin has no model for skeleton `{other}`; give --model FILE.npz or FILE.glb with --keypoint-map"
            ))),
        },
        f if f.ends_with(".glb") => crate::gltf::load_glb(Path::new(f))?,
        f if f.ends_with(".npz") => crate::npzmodel::load(Path::new(f), &names)?,
        other => {
            return Err(FitError::Invalid(format!(
                "--model {other}: expected builtin, FILE.npz or FILE.glb"
            )))
        }
    };
    if let Some(km) = keymap {
        let text = std::fs::read_to_string(km)
            .map_err(|e| FitError::Invalid(format!("{}: {e}", km.display())))?;
        crate::keymap::apply(&mut model, &text, km, &names)?;
    }
    if model.keypoints.is_empty() {
        return Err(FitError::Invalid(format!(
            "{}: the model has no keypoint map for skeleton `{}`; pass --keypoint-map map.toml (see docs/FORMATS.md)",
            spec, sk.name
        )));
    }
    if model.keypoint_names != names {
        return Err(FitError::Invalid(format!(
            "{}: the model's keypoints ({}) are not the `{}` skeleton's; pass --keypoint-map",
            spec,
            model.keypoint_names.join(", "),
            sk.name
        )));
    }
    Ok(model)
}

/// Which 3D keypoints to fit.
#[derive(Debug, Clone, PartialEq)]
pub enum InputSpec {
    /// `<session>/triangulated/<skeleton>.npz` (`points`, `score`, `error`).
    Triangulated,
    /// The session's ground truth (synthetic sessions only).
    Gt,
    /// Any npz with `points` or `keypoints` (F, K, 3) and optionally `score`, `error`.
    File(PathBuf),
}

impl InputSpec {
    /// `triangulated`, `gt` or a file path (the `--input` flag).
    pub fn parse(s: &str) -> Self {
        match s {
            "triangulated" => InputSpec::Triangulated,
            "gt" => InputSpec::Gt,
            f => InputSpec::File(PathBuf::from(f)),
        }
    }
}

/// The 3D keypoints to fit, with their weights.
#[derive(Debug, Clone)]
pub struct FitInput {
    /// (F, K, 3) m, NaN where missing.
    pub points: Array3<f32>,
    /// (F, K) keypoint weights ≥ 0.
    pub weights: Array2<f32>,
    /// Mean reprojection error per frame (px), when the input has `error`.
    pub frame_error: Option<Vec<f64>>,
    /// The file read.
    pub path: PathBuf,
}

fn shape_err(path: &Path, key: &str) -> impl FnOnce(ndarray::ShapeError) -> FitError {
    let (path, key) = (path.display().to_string(), key.to_string());
    move |e| FitError::input(path, format!("array `{key}`: {e}"))
}

/// Reads the keypoints to fit for skeleton `sk` of `session`.
pub fn read_input(session: &Path, sk: &Skeleton, input: &InputSpec) -> Result<FitInput> {
    let k = sk.len();
    let paths = SessionPaths::new(session);
    let (path, key, score_key) = match input {
        InputSpec::Triangulated => (paths.triangulated(&sk.name), "points", Some("score")),
        InputSpec::Gt => match paths.gt_of(&sk.name) {
            Some((p, key)) => (p, key, None),
            None => {
                return Err(FitError::Invalid(format!(
                    "--input gt: skeleton `{}` has no ground truth in gt/; pass --input triangulated|FILE.npz",
                    sk.name
                )))
            }
        },
        InputSpec::File(f) => (f.clone(), "", Some("score")),
    };
    if !path.exists() {
        return Err(FitError::Invalid(format!(
            "{}: not found; run `ipet triangulate {}` first or pass --input gt|FILE.npz",
            path.display(),
            session.display()
        )));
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
        .map_err(shape_err(&path, key))?;
    let f = points.shape()[0];
    let weights = match score_key {
        Some(sc) if z.has(sc) => z
            .f32(sc, &[Some(f), Some(k)])?
            .into_dimensionality::<Ix2>()
            .map_err(shape_err(&path, sc))?
            .mapv(|x| if x.is_finite() { x.max(0.0) } else { 0.0 }),
        _ => Array2::from_elem((f, k), 1.0),
    };
    let frame_error = if z.has("error") {
        let e = z
            .f32("error", &[Some(f), Some(k)])?
            .into_dimensionality::<Ix2>()
            .map_err(shape_err(&path, "error"))?;
        Some(
            e.outer_iter()
                .map(|r| mean_finite(r.iter().map(|&x| f64::from(x))))
                .collect(),
        )
    } else {
        None
    };
    Ok(FitInput {
        points,
        weights,
        frame_error,
        path,
    })
}

/// The 2D detections of skeleton `sk` in every calibrated camera that has a
/// `keypoints2d/<camera>.npz` (the optional reprojection term).
pub fn read_views(session: &Path, sk: &Skeleton, frames: usize) -> Result<Views2d> {
    let paths = SessionPaths::new(session);
    let calib = Calibration::read(&paths.calibration())?;
    let mut cameras = Vec::new();
    let mut detections = Vec::new();
    for cam in calib.cameras.iter() {
        let p = paths.keypoints2d(&cam.name);
        if !p.exists() {
            continue;
        }
        let mut z = NpzIn::open(&p)?;
        let d = z
            .f32(&sk.name, &[Some(frames), Some(sk.len()), Some(3)])?
            .into_dimensionality::<Ix3>()
            .map_err(shape_err(&p, &sk.name))?;
        cameras.push(cam.clone());
        detections.push(d);
    }
    if cameras.is_empty() {
        return Err(FitError::Invalid(format!(
            "{}: --use-2d found no keypoints2d/<camera>.npz for the calibration's cameras",
            session.display()
        )));
    }
    Ok(Views2d {
        cameras,
        detections,
    })
}

/// Mean of the finite values (NaN when there is none).
pub fn mean_finite(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Options of one session fit (the `ipet fit` flags).
#[derive(Debug, Clone)]
pub struct SessionFitParams {
    /// Output folder (default `<session>/fit`).
    pub out: Option<PathBuf>,
    /// Frame whose keypoints fix the shape (default: chosen automatically).
    pub canonical_frame: Option<usize>,
    /// Refine the shape in every frame too.
    pub fit_shape_per_frame: bool,
    /// Leave posed vertices and faces out of the npz.
    pub no_vertices: bool,
    /// Weight of the temporal term (0 = off).
    pub temporal_weight: f64,
    /// Weight of the Gaussian pose prior.
    pub prior_weight: f64,
    /// Also fit the 2D detections of every camera.
    pub use_2d: bool,
    /// Frames per second when the session has no `session.toml`.
    pub fps: f64,
    /// Axes and units of the BVH export.
    pub bvh: crate::bvh::BvhOptions,
    /// Fit per-clip landmark offsets ([`crate::fit::LandmarkOffsets`]).
    pub landmark_offsets: bool,
}

/// Errors of a fit against the session's ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtComparison {
    /// Mean keypoint error of the input (m).
    pub input: f64,
    /// Mean keypoint error of the fitted model's keypoints (m).
    pub fit: f64,
    /// Dog only (gt with `rotations`): bone-direction and torso-orientation errors (degrees).
    pub angles: Option<(f64, f64)>,
}

/// What one session fit did.
#[derive(Debug, Clone)]
pub struct SessionFit {
    /// The fit itself.
    pub result: FitResult,
    /// The keypoints file fitted.
    pub input: PathBuf,
    /// Frames fitted.
    pub frames: usize,
    /// Frames per second written into the outputs.
    pub fps: f64,
    /// Wall time of the fit (s).
    pub seconds: f64,
    /// Mean keypoint error to the input (m).
    pub error: f64,
    /// Against `gt/` when the session has it.
    pub gt: Option<GtComparison>,
    /// `fit/<skeleton>.npz`, `.glb`, `.bvh`, `_report.toml`.
    pub outputs: [PathBuf; 4],
}

/// Fits `model` to `input` (skeleton `sk` of `session`, from [`read_input`]) and writes
/// `fit/<skeleton>.{npz,glb,bvh}` and `_report.toml` (each atomically). `progress` receives
/// the number of frames finished.
pub fn fit_session(
    session: &Path,
    sk: &Skeleton,
    model: &LbsModel,
    input: &FitInput,
    params: &SessionFitParams,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<SessionFit> {
    let paths = SessionPaths::new(session);
    let info_path = paths.session_toml();
    let fps = if info_path.exists() {
        SessionInfo::read(&info_path)?.fps
    } else {
        params.fps
    };
    let f = input.points.shape()[0];
    let mut opts = FitOptions {
        canonical_frame: params.canonical_frame,
        fit_shape_per_frame: params.fit_shape_per_frame,
        fps,
        temporal_weight: params.temporal_weight,
        prior_weight: params.prior_weight,
        frame_error: input.frame_error.clone(),
        landmark_offsets: params.landmark_offsets,
        ..FitOptions::default()
    };
    if params.use_2d {
        opts.views = Some(read_views(session, sk, f)?);
    }
    let t0 = Instant::now();
    let res = crate::fit::fit_keypoints_with_progress(
        model,
        input.points.view(),
        input.weights.view(),
        &opts,
        progress,
    )
    .map_err(|e| FitError::Invalid(format!("{}: {e}", input.path.display())))?;
    let seconds = t0.elapsed().as_secs_f64();
    let out = params.out.clone().unwrap_or_else(|| paths.fit_dir());
    let npz = out.join(format!("{}.npz", sk.name));
    let glb = out.join(format!("{}.glb", sk.name));
    let bvh = out.join(format!("{}.bvh", sk.name));
    let rep = out.join(format!("{}_report.toml", sk.name));
    let vertices = !params.no_vertices && model.num_vertices() < MAX_NPZ_VERTICES;
    crate::output::write_fit_npz(&npz, model, &res, fps, vertices)?;
    crate::gltf::write_glb(&glb, model, &res.betas, &res.poses, &res.trans, fps)?;
    crate::bvh::write_bvh(
        &bvh,
        model,
        &res.betas,
        &res.poses,
        &res.trans,
        fps,
        &params.bvh,
    )?;
    let error = mean_finite(res.error.iter().copied());
    let mut report = format!(
        "frames = {f}\nfps = {fps}\nmodel = \"{}\"\ncanonical_frame = {}\nseconds = {seconds:.3}\nframes_per_second = {:.1}\nkeypoint_error_mm = {:.3}\n",
        model.name,
        res.canonical_frame,
        f as f64 / seconds.max(1e-9),
        1000.0 * error
    );
    if model.name == "builtin-dog" {
        report.push_str(&format!(
            "builtin_dog_version = {}\n",
            crate::builtin::DOG_REST_VERSION
        ));
    }
    let gt = compare_with_gt(&paths, sk, model, &res, input.points.view(), f)?;
    if let Some(g) = &gt {
        report.push_str(&format!(
            "input_gt_error_mm = {:.3}\nfit_gt_error_mm = {:.3}\n",
            1000.0 * g.input,
            1000.0 * g.fit
        ));
        if let Some((bone, torso)) = g.angles {
            report.push_str(&format!(
                "bone_direction_error_deg = {bone:.3}\ntorso_orientation_error_deg = {torso:.3}\n"
            ));
        }
    }
    // a table: after every top-level key
    if params.landmark_offsets && !params.fit_shape_per_frame {
        report.push_str("\n[landmark_offset_mm]\n");
        for (k, o) in res.landmarks.offset.iter().enumerate() {
            report.push_str(&format!(
                "{} = {:.1}\n",
                model.keypoint_names.get(k).map_or("?", String::as_str),
                1000.0 * o.norm()
            ));
        }
    }
    ipet_core::fsutil::write_string_atomic(&rep, &report)?;
    Ok(SessionFit {
        result: res,
        input: input.path.clone(),
        frames: f,
        fps,
        seconds,
        error,
        gt,
        outputs: [npz, glb, bvh, rep],
    })
}

/// The fit against the session's ground truth, when it has one for `sk`.
fn compare_with_gt(
    paths: &SessionPaths,
    sk: &Skeleton,
    model: &LbsModel,
    res: &FitResult,
    input: ArrayView3<f32>,
    f: usize,
) -> Result<Option<GtComparison>> {
    let Some((gt_path, key)) = paths.gt_of(&sk.name).filter(|(p, _)| p.exists()) else {
        return Ok(None);
    };
    let mut z = NpzIn::open(&gt_path)?;
    let gt = z
        .f32(key, &[Some(f), Some(sk.len()), Some(3)])?
        .into_dimensionality::<Ix3>()
        .map_err(shape_err(&gt_path, key))?;
    let d = |fi: usize, ki: usize, p: [f64; 3]| -> f64 {
        ((p[0] - gt[[fi, ki, 0]] as f64).powi(2)
            + (p[1] - gt[[fi, ki, 1]] as f64).powi(2)
            + (p[2] - gt[[fi, ki, 2]] as f64).powi(2))
        .sqrt()
    };
    let fit = mean_finite(
        (0..f)
            .flat_map(|fi| {
                let r = &res.keypoints[fi];
                (0..sk.len()).map(move |ki| (fi, ki, [r[ki].x, r[ki].y, r[ki].z]))
            })
            .map(|(fi, ki, p)| d(fi, ki, p)),
    );
    let input_err = mean_finite(
        (0..f)
            .flat_map(|fi| (0..sk.len()).map(move |ki| (fi, ki)))
            .map(|(fi, ki)| {
                let p = [
                    input[[fi, ki, 0]] as f64,
                    input[[fi, ki, 1]] as f64,
                    input[[fi, ki, 2]] as f64,
                ];
                d(fi, ki, p)
            }),
    );
    let angles = if sk.name == "dog" && z.has("rotations") {
        let rots = z
            .f32("rotations", &[Some(f), Some(20), Some(3)])?
            .into_dimensionality::<Ix3>()
            .map_err(shape_err(&gt_path, "rotations"))?;
        let s = model.shaped(&res.betas);
        let roots: Vec<_> = res
            .poses
            .iter()
            .zip(&res.trans)
            .map(|(p, t)| model.pose(&s, p, t).rw[0])
            .collect();
        Some(dog_angle_errors(
            &res.keypoints,
            &roots,
            gt.view(),
            rots.view(),
        ))
    } else {
        None
    };
    Ok(Some(GtComparison {
        input: input_err,
        fit,
        angles,
    }))
}
