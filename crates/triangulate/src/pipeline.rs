//! The `ipet triangulate` pipeline on a session folder: read, mask, triangulate, smooth,
//! refine, write, report.

use crate::estimate::{estimate, ClipEstimates};
use crate::refine::{estimate_bone_lengths, refine, RefineInput, RefineParams};
use crate::robust::{drop_masked_frame, triangulate_clip, RobustParams};
use crate::rts::{rts_smooth, RtsParams};
use crate::track::Track3d;
use crate::TriError;
use ipet_core::npz::{Compression, NpzIn, NpzOut};
use ipet_core::session::{SessionInfo, SessionPaths};
use ipet_core::sync::SyncManifest;
use ipet_core::{Calibration, Camera, Skeleton};
use ndarray::{Array1, Array3};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A pipeline stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Confidence-weighted DLT over every view.
    Dlt,
    /// Outlier-view rejection + inlier refit.
    Robust,
    /// RTS smoother.
    Rts,
    /// Skeletal refinement.
    Refine,
}

impl Stage {
    /// Name.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Dlt => "dlt",
            Stage::Robust => "robust",
            Stage::Rts => "rts",
            Stage::Refine => "refine",
        }
    }
}

/// The refine's Huber threshold in units of the clip's estimated detector noise (px per axis):
/// Huber's classic 1.345 sigma (95 % efficiency under Gaussian noise, robust beyond it). On
/// `ipet synth` dogs (sigma ~3.2 px) it gives ~4.3 px, where the fixed 5 px of earlier versions
/// gave the same MPJPE; on the real Pose2Sim trial (sigma 13.1 px) 17.6 px instead of 5 px
/// (reprojection median / p90 12.2 / 29.8 -> 12.8 / 28.3 px).
pub const HUBER_SIGMAS: f64 = 1.345;

/// Everything the pipeline needs to know.
#[derive(Debug, Clone)]
pub struct PipelineParams {
    /// Stages to run, in pipeline order (dlt, robust, rts, refine).
    pub stages: Vec<Stage>,
    pub robust: RobustParams,
    pub rts: RtsParams,
    pub refine: RefineParams,
    /// Drop dog detections inside human masks (only for the dog skeleton).
    pub use_masks: bool,
    /// Replace `robust.threshold_px` by `K_SIGMA` times the clip's estimated detector noise
    /// ([`crate::estimate`]); it stays when the clip has too few points seen by three views.
    pub auto_threshold: bool,
    /// Replace `robust.two_view_min_score` by the clip's low score quantile
    /// ([`crate::estimate`]).
    pub auto_two_view: bool,
    /// Replace `refine.huber_px` by [`HUBER_SIGMAS`] times the clip's estimated detector
    /// noise ([`crate::estimate`]): where the refine's reprojection residuals stop counting
    /// quadratically is a multiple of this detector's noise in this clip, not a fixed pixel
    /// count (5 px is ~1.5 sigma of `ipet synth`'s detector but 0.4 sigma of a real OpenPose
    /// clip, an L1 fit there; and the same capture at twice the resolution would be fitted
    /// differently). It stays when the clip has too few points seen by three views.
    pub auto_huber: bool,
    /// Read `<camera>.npz` from this folder instead of `<session>/keypoints2d` (an `ipet
    /// resample` output: already cut to the overlap, at the rate of its `fps` member).
    pub input: Option<std::path::PathBuf>,
}

impl Default for PipelineParams {
    fn default() -> Self {
        Self {
            stages: vec![Stage::Robust, Stage::Rts, Stage::Refine],
            robust: RobustParams::default(),
            rts: RtsParams::default(),
            refine: RefineParams::default(),
            use_masks: true,
            auto_threshold: true,
            auto_two_view: true,
            auto_huber: true,
            input: None,
        }
    }
}

/// Error statistics against ground truth (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    pub mean_mm: f64,
    pub median_mm: f64,
    pub p95_mm: f64,
    /// Fraction of ground-truth (frame, joint) entries with an estimate.
    pub coverage: f64,
}

/// Per-stage outcome.
#[derive(Debug, Clone)]
pub struct StageResult {
    pub stage: Stage,
    pub seconds: f64,
    pub gt: Option<ErrorStats>,
    pub mean_reprojection_px: f64,
    /// Fractions of the (F, J) entries missing, measured, smoothed, filled
    /// ([`Track3d::source`]).
    pub sources: [f64; 4],
}

/// Outcome of one session.
#[derive(Debug, Clone)]
pub struct SessionResult {
    pub session: PathBuf,
    pub skeleton: String,
    pub frames: usize,
    pub cameras: usize,
    pub masked: usize,
    pub stages: Vec<StageResult>,
    pub out: PathBuf,
    pub track: Track3d,
    pub bone_lengths: Vec<f32>,
    /// The robust stage's settings as used (after the clip's estimates).
    pub robust: RobustParams,
    /// What the clip's detections said (with `auto_threshold` or `auto_two_view`).
    pub estimates: Option<ClipEstimates>,
    /// `robust.threshold_px` / `two_view_min_score` were to come from the estimates.
    pub threshold_auto: bool,
    pub two_view_auto: bool,
    /// The refine's Huber threshold as used (px), and whether it came from the clip's noise.
    pub refine_huber_px: f64,
    pub huber_auto: bool,
}

/// Compare with ground truth: per (frame, joint) Euclidean error over entries where both exist.
pub fn error_stats(est: &Array3<f32>, gt: &Array3<f32>) -> ErrorStats {
    let mut e = Vec::new();
    let mut total = 0usize;
    let frames = est.shape()[0].min(gt.shape()[0]);
    let joints = est.shape()[1].min(gt.shape()[1]);
    for f in 0..frames {
        for j in 0..joints {
            if !gt[[f, j, 0]].is_finite() {
                continue;
            }
            total += 1;
            if est[[f, j, 0]].is_finite() {
                let d: f32 = (0..3)
                    .map(|a| (est[[f, j, a]] - gt[[f, j, a]]).powi(2))
                    .sum::<f32>()
                    .sqrt();
                e.push(d as f64 * 1000.0);
            }
        }
    }
    let coverage = e.len() as f64 / total.max(1) as f64;
    if e.is_empty() {
        return ErrorStats {
            mean_mm: f64::NAN,
            median_mm: f64::NAN,
            p95_mm: f64::NAN,
            coverage,
        };
    }
    e.sort_by(f64::total_cmp);
    let q = |p: f64| e[((e.len() - 1) as f64 * p).round() as usize];
    ErrorStats {
        mean_mm: e.iter().sum::<f64>() / e.len() as f64,
        median_mm: q(0.5),
        p95_mm: q(0.95),
        coverage,
    }
}

fn mean_finite(a: &ndarray::Array2<f32>) -> f64 {
    let (s, n) = a
        .iter()
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), &x| (s + x as f64, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// What [`load_inputs`] returns: the session, its cameras in session order, the per-camera
/// (F, J, 3) detections, and how many detections the masks dropped.
pub type Inputs = (SessionInfo, Calibration, Vec<Array3<f32>>, usize);

/// The first row of the `frames` session frames in a per-camera array of `rows` rows.
///
/// Without a `sync.toml` the array must hold exactly the session's frames. With one (written
/// by `ipet sync`), an array of the camera's whole recording (`total_frames` rows, e.g.
/// detections run on the untrimmed video) starts at the camera's `trim_in`; an array of exactly
/// `frames` rows is taken as already trimmed (`ipet sync --apply`, `ipet resample`).
fn frame_window(
    sync: Option<&SyncManifest>,
    sync_path: &Path,
    camera: &str,
    rows: usize,
    frames: usize,
    file: &Path,
) -> Result<usize, TriError> {
    if rows == frames {
        return Ok(0);
    }
    let Some(m) = sync else {
        return Err(TriError::Input {
            path: file.to_path_buf(),
            message: format!(
                "has {rows} frames but session.toml says {frames}; run `ipet sync` to write sync.toml (trim per camera) or fix session.toml"
            ),
        });
    };
    let Some(c) = m.camera(camera) else {
        return Err(TriError::Input {
            path: sync_path.to_path_buf(),
            message: format!(
                "has no [[camera]] `{camera}`, whose {} has {rows} frames instead of the session's {frames}; re-run `ipet sync`",
                file.display()
            ),
        });
    };
    if m.overlap.mixed_fps {
        return Err(TriError::Input {
            path: sync_path.to_path_buf(),
            message: "cameras run at different frame rates; resample the keypoints first with `ipet resample`".into(),
        });
    }
    let trim = c.trim_in as usize;
    if rows as u64 != c.total_frames || trim + frames > rows {
        return Err(TriError::Input {
            path: file.to_path_buf(),
            message: format!(
                "has {rows} frames; expected the session's {frames} or the whole recording's {} (trim_in {trim} in {})",
                c.total_frames,
                sync_path.display()
            ),
        });
    }
    Ok(trim)
}

/// Load a session's calibration and the 2D detections of `skeleton` (masked when asked),
/// trimmed by `sync.toml` when the session has one (see [`frame_window`]).
pub fn load_inputs(dir: &Path, skeleton: &Skeleton, use_masks: bool) -> Result<Inputs, TriError> {
    load_inputs_from(dir, skeleton, use_masks, None)
}

/// The frame count and rate of the per-camera files of an `--input` folder: every file the
/// same number of frames; the rate from the files' `fps` member (`ipet resample` writes it),
/// else the session's when the count is the session's.
fn input_timing(
    files: &[std::path::PathBuf],
    key: &str,
    info: &SessionInfo,
) -> Result<(usize, f64), TriError> {
    let mut frames: Option<(usize, &Path)> = None;
    let mut fps: Option<f64> = None;
    for p in files {
        let mut z = NpzIn::open(p)?;
        let a = z.f32(key, &[None, None, Some(3)])?;
        let n = a.shape()[0];
        match frames {
            Some((m, q)) if m != n => {
                return Err(TriError::Input {
                    path: p.clone(),
                    message: format!(
                        "`{key}` has {n} frames but {} has {m}; every camera of an --input folder must cover the same frames (resample them together with ipet resample)",
                        q.display()
                    ),
                })
            }
            None => frames = Some((n, p)),
            _ => {}
        }
        if z.keys()?.iter().any(|k| k == "fps") {
            let f = z.read::<f64>("fps", &[Some(1)])?[[0]];
            if !(f.is_finite() && f > 0.0) {
                return Err(TriError::Input {
                    path: p.clone(),
                    message: format!("`fps` is {f}, not a positive frame rate; rewrite the file with ipet resample"),
                });
            }
            fps = Some(f);
        }
    }
    let n = frames.map_or(0, |(n, _)| n);
    match fps {
        Some(f) => Ok((n, f)),
        None if n == info.frames => Ok((n, info.fps)),
        None => Err(TriError::Input {
            path: files.first().cloned().unwrap_or_default(),
            message: format!(
                "has {n} frames, the session {} at {} fps, and no `fps` member says the rate; write the folder with ipet resample (it records fps)",
                info.frames, info.fps
            ),
        }),
    }
}

/// Drop the detections `a` `(frames, J, 3)` of camera `cam` (its file's frames from `trim`)
/// that fall inside the session's human mask of that camera: `masks/<camera>.npz` (streamed
/// frame by frame, [`ipet_core::npz::for_each_u8_frame`]) or a folder of PNGs. Returns how many
/// were dropped (0 without a mask).
fn mask_camera(
    a: &mut Array3<f32>,
    paths: &SessionPaths,
    cam: &Camera,
    trim: usize,
    sync: Option<&SyncManifest>,
    sync_path: &Path,
    frames: usize,
) -> Result<usize, TriError> {
    let name = cam.name.as_str();
    let mp = paths.mask(name);
    let png_dir = paths.mask_png_dir(name);
    if !mp.exists() && png_dir.is_dir() {
        return Ok(ipet_core::mask_png::drop_masked_png(
            a, &png_dir, cam.size, trim,
        )?);
    }
    if !mp.exists() {
        return Ok(0);
    }
    let scale = NpzIn::open(&mp)?.read::<i32>("scale", &[Some(1)])?[[0]];
    let [cw, ch] = cam.size;
    let from = std::cell::Cell::new(0usize);
    let mut masked = 0;
    ipet_core::mask_npz::for_each_mask_frame(
        &mp,
        |[mf, mh, mw]| {
            let (h, w) = (mh as i64, mw as i64);
            let sc = i64::from(scale);
            let fits = |n: i64, px: u32| (n * sc - i64::from(px)).abs() < sc.max(1);
            if scale < 1 || !fits(w, cw) || !fits(h, ch) {
                return Err(TriError::Input {
                    path: mp.clone(),
                    message: format!(
                        "mask is {w}x{h} cells at scale {scale} ({}x{} px) but camera `{name}` is {cw}x{ch} px; write the mask for this camera's image size (scale = image width / mask width)",
                        w * sc,
                        h * sc
                    ),
                });
            }
            from.set(frame_window(sync, sync_path, name, mf, frames, &mp)?);
            Ok((from.get(), from.get() + frames))
        },
        |f, mask| {
            masked += drop_masked_frame(
                a.index_axis_mut(ndarray::Axis(0), f - from.get()),
                mask,
                scale.max(1) as u32,
            );
        },
    )?;
    Ok(masked)
}

/// [`load_inputs`] reading the cameras' files from `input` (an `ipet resample` output folder:
/// already trimmed, frames and rate from the files) instead of `<session>/keypoints2d`. Masks
/// are applied when they cover the input's frames one to one (same count), else left out.
pub fn load_inputs_from(
    dir: &Path,
    skeleton: &Skeleton,
    use_masks: bool,
    input: Option<&Path>,
) -> Result<Inputs, TriError> {
    let paths = SessionPaths::new(dir);
    let st = paths.session_toml();
    if !st.exists() {
        return Err(TriError::Input {
            path: st,
            message: "not found; pass a session folder (sessions/<id>/) or use --all <dataset>"
                .into(),
        });
    }
    let mut info = SessionInfo::read(&st)?;
    let calib = Calibration::read(&paths.calibration())?;
    let file_of = |name: &str| match input {
        Some(d) => d.join(format!("{name}.npz")),
        None => paths.keypoints2d(name),
    };
    let session_frames = info.frames;
    if let Some(d) = input {
        if !d.is_dir() {
            return Err(TriError::Input {
                path: d.to_path_buf(),
                message: "--input: not a folder; pass the folder of <camera>.npz files (e.g. <session>/resampled/keypoints2d)".into(),
            });
        }
        let files: Vec<_> = info.cameras.iter().map(|c| file_of(c)).collect();
        if let Some(p) = files.iter().find(|p| !p.exists()) {
            return Err(TriError::Input {
                path: p.clone(),
                message:
                    "missing: every camera in session.toml needs its file in the --input folder"
                        .into(),
            });
        }
        let (n, fps) = input_timing(&files, &skeleton.name, &info)?;
        info.frames = n;
        info.fps = fps;
    }
    // The skeleton's array in `keypoints2d/<camera>.npz` has the skeleton's name.
    let key = skeleton.name.as_str();
    let sync_path = paths.sync_toml();
    let sync = if sync_path.exists() {
        Some(SyncManifest::read(&sync_path)?)
    } else {
        None
    };
    // masks index the session's own frames: with another rate they do not line up
    let use_masks = use_masks && info.frames == session_frames && skeleton.name == "dog";
    // one camera at a time per thread: reading and masking are independent per view
    let per_cam: Vec<(Camera, Array3<f32>, usize)> = info
        .cameras
        .par_iter()
        .map(|name| {
            let Some(ci) = calib.index_of(name) else {
                return Err(TriError::Input {
                    path: paths.calibration(),
                    message: format!(
                        "has no camera `{name}` (listed in session.toml); recalibrate or fix the names"
                    ),
                });
            };
            let p = file_of(name);
            if !p.exists() {
                return Err(TriError::Input {
                    path: p,
                    message: "missing: every camera in session.toml needs its 2D keypoints file"
                        .into(),
                });
            }
            let a = NpzIn::open(&p)?.f32(key, &[None, Some(skeleton.len()), Some(3)])?;
            let a = a
                .into_dimensionality::<ndarray::Ix3>()
                .map_err(|e| TriError::Invalid(e.to_string()))?;
            // an --input folder is cut to the overlap already (ipet resample)
            let trim = if input.is_some() {
                0
            } else {
                frame_window(
                    sync.as_ref(),
                    &sync_path,
                    name,
                    a.shape()[0],
                    info.frames,
                    &p,
                )?
            };
            let mut a = a
                .slice(ndarray::s![trim..trim + info.frames, .., ..])
                .to_owned();
            check_detections(&a, &p, key)?;
            let mut masked = 0;
            if use_masks {
                masked = mask_camera(
                    &mut a,
                    &paths,
                    &calib.cameras[ci],
                    trim,
                    sync.as_ref(),
                    &sync_path,
                    info.frames,
                )?;
            }
            Ok((calib.cameras[ci].clone(), a, masked))
        })
        .collect::<Vec<Result<_, TriError>>>()
        // every camera is read; the error reported is the first camera's in session order,
        // whichever thread failed first (the same message on every run)
        .into_iter()
        .collect::<Result<_, TriError>>()?;
    let masked = per_cam.iter().map(|c| c.2).sum::<usize>();
    let (cams, dets): (Vec<Camera>, Vec<Array3<f32>>) =
        per_cam.into_iter().map(|(c, a, _)| (c, a)).unzip();
    if cams.len() < 2 {
        return Err(TriError::Input {
            path: st,
            message: format!(
                "lists {} camera(s); triangulation needs at least 2 calibrated views",
                cams.len()
            ),
        });
    }
    let calib = Calibration {
        cameras: cams,
        metadata: calib.metadata,
    };
    Ok((info, calib, dets, masked))
}

/// Detections must be `x, y` finite or NaN (missing) and scores in `[0, 1]` (NaN = missing);
/// anything else (inf, a negative or > 1 score) is refused with the first place it occurs.
fn check_detections(a: &ndarray::Array3<f32>, path: &Path, key: &str) -> Result<(), TriError> {
    for ((f, j, c), &v) in a.indexed_iter() {
        let bad = if c < 2 {
            v.is_infinite()
        } else {
            !v.is_nan() && !(0.0..=1.0).contains(&v)
        };
        if bad {
            let what = if c < 2 {
                format!("`{key}` frame {f} joint {j}: coordinate {v} is not finite (missing points are NaN)")
            } else {
                format!(
                    "`{key}` frame {f} joint {j}: score {v} is outside [0, 1] (0 or NaN = missing)"
                )
            };
            return Err(TriError::Input {
                path: path.to_path_buf(),
                message: format!("{what}; fix the detections or re-import them"),
            });
        }
    }
    Ok(())
}

/// Run the pipeline on one session and write `<out>` (npz), `<out>.csv` and `<out>_report.toml`.
pub fn run_session(
    dir: &Path,
    skeleton: &Skeleton,
    params: &PipelineParams,
    out: Option<&Path>,
) -> Result<SessionResult, TriError> {
    let (info, calib, dets, masked) =
        load_inputs_from(dir, skeleton, params.use_masks, params.input.as_deref())?;
    let views: Vec<_> = dets.iter().map(|d| d.view()).collect();
    let mut robust = params.robust.clone();
    let estimates = (params.auto_threshold || params.auto_two_view || params.auto_huber)
        .then(|| estimate(&calib.cameras, &views, &params.robust));
    let mut refine_params = params.refine.clone();
    if let Some(e) = &estimates {
        if let (true, Some(n)) = (params.auto_huber, e.noise_px) {
            refine_params.huber_px = HUBER_SIGMAS * n;
        }
        if let (true, Some(t)) = (params.auto_threshold, e.threshold_px()) {
            robust.threshold_px = t;
        }
        if let (true, Some(s)) = (params.auto_two_view, e.score_low) {
            robust.two_view_min_score = s;
        }
    }
    let gt = match SessionPaths::new(dir).gt_of(&skeleton.name) {
        Some((p, key)) => {
            if p.exists() {
                let a = NpzIn::open(&p)?.f32(key, &[None, Some(skeleton.len()), Some(3)])?;
                let a = a
                    .into_dimensionality::<ndarray::Ix3>()
                    .map_err(|e| TriError::Invalid(e.to_string()))?;
                // ground truth is at the session's rate: an --input at another rate has none
                match (a.shape()[0] == info.frames, params.input.is_some()) {
                    (true, _) => Some(a),
                    (false, true) => None,
                    (false, false) => {
                        return Err(TriError::Input {
                            path: p,
                            message: format!(
                                "`{key}` has {} frames, the session {}; regenerate the session or fix session.toml",
                                a.shape()[0],
                                info.frames
                            ),
                        })
                    }
                }
            } else {
                None
            }
        }
        None => None,
    };
    let mut results = Vec::new();
    let mut track: Option<Track3d> = None;
    // (F, J) sources of the triangulation stage: which points were measured
    let mut measured: Option<ndarray::Array2<u8>> = None;
    let record = |stage: Stage, t: &Track3d, secs: f64, results: &mut Vec<StageResult>| {
        results.push(StageResult {
            stage,
            seconds: secs,
            gt: gt.as_ref().map(|g| error_stats(&t.points, g)),
            mean_reprojection_px: mean_finite(&t.error),
            sources: t.source_fractions(),
        });
    };
    for &stage in &params.stages {
        let t0 = Instant::now();
        let next = match stage {
            Stage::Dlt => triangulate_clip(
                &calib.cameras,
                &views,
                &RobustParams {
                    reject: false,
                    ..robust.clone()
                },
            ),
            Stage::Robust => triangulate_clip(&calib.cameras, &views, &robust),
            Stage::Rts => {
                let base = track.as_ref().ok_or_else(|| {
                    TriError::Invalid("stage rts needs dlt or robust before it".into())
                })?;
                rts_smooth(base, info.fps, &params.rts)
            }
            Stage::Refine => {
                let base = track.as_ref().ok_or_else(|| {
                    TriError::Invalid("stage refine needs dlt or robust before it".into())
                })?;
                let local: Vec<_> = dets.iter().map(|d| d.view()).collect();
                let input = RefineInput {
                    cameras: &calib.cameras,
                    observations: &local,
                    skeleton,
                    init: base,
                    fps: info.fps,
                };
                let rp = RefineParams {
                    polish_init: !matches!(
                        results.last().map(|r: &StageResult| r.stage),
                        Some(Stage::Rts)
                    ),
                    ..refine_params.clone()
                };
                refine(&input, &rp).track
            }
        };
        let mut next = next;
        match stage {
            Stage::Dlt | Stage::Robust => {
                if !next.points.iter().any(|v| v.is_finite()) {
                    // which check removed everything: no two views at all, or the robust
                    // stage's gates (a plain DLT of the same detections says which)
                    let plain = triangulate_clip(
                        &calib.cameras,
                        &views,
                        &RobustParams {
                            reject: false,
                            ..robust.clone()
                        },
                    );
                    let seen = plain.points.iter().filter(|v| v.is_finite()).count() / 3;
                    let message = if seen == 0 {
                        format!(
                            "no {} joint could be triangulated in any frame (no joint is detected \
                             in two views with a score of at least {}); check the detections, the \
                             calibration and --skeleton",
                            skeleton.name, robust.min_score
                        )
                    } else {
                        format!(
                            "the robust stage rejected every {} point although {seen} (frame, \
                             joint) entries are seen by two or more views: their rays are nearly \
                             parallel (worst-direction std above {} m/px, e.g. two cameras facing \
                             each other), their views disagree by more than the inlier threshold \
                             ({:.1} px), or two-view points score below {:.3}; add a camera at an \
                             angle, check the calibration, or see the unfiltered result with \
                             --stages dlt,rts",
                            skeleton.name,
                            robust.max_std_per_px,
                            robust.threshold_px,
                            robust.two_view_min_score
                        )
                    };
                    return Err(TriError::Input {
                        path: dir.join("keypoints2d"),
                        message,
                    });
                }
                measured = Some(next.source.clone());
            }
            Stage::Rts | Stage::Refine => {
                if let Some(m) = &measured {
                    next.drop_beyond_gaps(m, params.rts.max_gap);
                }
            }
        }
        record(stage, &next, t0.elapsed().as_secs_f64(), &mut results);
        track = Some(next);
    }
    let track =
        track.ok_or_else(|| TriError::Invalid("no stage to run (--stages is empty)".into()))?;
    let bone_lengths = estimate_bone_lengths(&track, skeleton);
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| SessionPaths::new(dir).triangulated(&skeleton.name));
    write_outputs(&out, &track, &bone_lengths, skeleton, &calib, info.fps)?;
    let res = SessionResult {
        session: dir.to_path_buf(),
        skeleton: skeleton.name.clone(),
        frames: info.frames,
        cameras: calib.len(),
        masked,
        stages: results,
        out: out.clone(),
        track,
        bone_lengths,
        robust,
        estimates,
        threshold_auto: params.auto_threshold,
        two_view_auto: params.auto_two_view,
        huber_auto: params.auto_huber && estimates.is_some_and(|e| e.noise_px.is_some()),
        refine_huber_px: refine_params.huber_px,
    };
    ipet_core::fsutil::write_string_atomic(&with_suffix(&out, "_report.toml"), &report_toml(&res))?;
    Ok(res)
}

fn with_suffix(p: &Path, suffix: &str) -> PathBuf {
    let stem = p
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    p.with_file_name(format!("{stem}{suffix}"))
}

/// Write the npz (keys `points, error, n_views, score, variance, used, source, bone_lengths`), the
/// anipose-compatible CSV and a TRC (Pose2Sim's Y-up axes) next to it.
pub fn write_outputs(
    out: &Path,
    t: &Track3d,
    bone_lengths: &[f32],
    skeleton: &Skeleton,
    calib: &Calibration,
    fps: f64,
) -> Result<(), TriError> {
    // three independent files: written side by side
    let npz = || -> Result<(), TriError> {
        let mut z = NpzOut::new();
        // level 1: float tracks gain little from level 6 and it was most of the write
        z.compression(Compression::Fast)
            .add("points", t.points.clone())
            .add("error", t.error.clone())
            .add("n_views", t.n_views.clone())
            .add("score", t.score.clone())
            .add("variance", t.variance.clone())
            .add("used", t.used.clone())
            .add("source", t.source.clone())
            .add("bone_lengths", Array1::from(bone_lengths.to_vec()));
        z.write(out)?;
        Ok(())
    };
    let csv = || -> Result<(), TriError> {
        ipet_core::fsutil::write_string_atomic(&out.with_extension("csv"), &csv_text(t, skeleton))?;
        Ok(())
    };
    // Pose2Sim / OpenSim users: the same points as TRC, in Pose2Sim's Y-up axes
    let trc = || -> Result<(), TriError> {
        let trc = crate::trc::TrcOptions::pose2sim(fps);
        crate::trc::write_trc(
            &out.with_extension("trc"),
            t.points.view(),
            &skeleton.joints,
            &trc,
        )?;
        Ok(())
    };
    let _ = calib;
    let (a, (b, c)) = rayon::join(npz, || rayon::join(csv, trc));
    a.and(b).and(c)
}

/// The CSV of a track: per joint `x, y, z, error, ncams, score, source`, then `fnum`.
fn csv_text(t: &Track3d, skeleton: &Skeleton) -> String {
    use std::fmt::Write as _;
    let mut csv = String::with_capacity(t.frames() * t.joints() * 48 + 64);
    for (k, j) in skeleton.joints.iter().enumerate() {
        for (i, s) in ["x", "y", "z", "error", "ncams", "score", "source"]
            .iter()
            .enumerate()
        {
            if k + i > 0 {
                csv.push(',');
            }
            let _ = write!(csv, "{j}_{s}");
        }
    }
    csv.push_str(",fnum\n");
    let fmt = |csv: &mut String, v: f32| {
        if v.is_finite() {
            let _ = write!(csv, "{v}");
        }
    };
    for f in 0..t.frames() {
        for j in 0..t.joints() {
            fmt(&mut csv, t.points[[f, j, 0]]);
            csv.push(',');
            fmt(&mut csv, t.points[[f, j, 1]]);
            csv.push(',');
            fmt(&mut csv, t.points[[f, j, 2]]);
            csv.push(',');
            fmt(&mut csv, t.error[[f, j]]);
            let _ = write!(csv, ",{},", t.n_views[[f, j]]);
            fmt(&mut csv, t.score[[f, j]]);
            csv.push(',');
            csv.push_str(crate::track::source::NAMES[(t.source[[f, j]] as usize).min(3)]);
            csv.push(',');
        }
        let _ = writeln!(csv, "{f}");
    }
    csv
}

fn report_toml(r: &SessionResult) -> String {
    let mut s = format!(
        "# ipet triangulate report\nsession = {:?}\nskeleton = {:?}\nframes = {}\ncameras = {}\nmasked_detections = {}\noutput = {:?}\n\n",
        r.session.display().to_string(),
        r.skeleton,
        r.frames,
        r.cameras,
        r.masked,
        r.out.display().to_string()
    );
    s.push_str(&format!(
        "[robust]\nthreshold_px = {:.3}\ntwo_view_min_score = {:.4}\n",
        r.robust.threshold_px, r.robust.two_view_min_score
    ));
    if let Some(e) = &r.estimates {
        if let Some(n) = e.noise_px {
            s.push_str(&format!(
                "estimated_noise_px = {n:.3}\nnoise_residuals = {}\n",
                e.residuals
            ));
        }
        if let (Some(m), Some(l)) = (e.score_median, e.score_low) {
            s.push_str(&format!("score_median = {m:.4}\nscore_p10 = {l:.4}\n"));
        }
    }
    s.push_str(&format!(
        "\n[refine]\nhuber_px = {:.3}\nhuber_estimated = {}\n",
        r.refine_huber_px, r.huber_auto
    ));
    s.push('\n');
    for st in &r.stages {
        s.push_str(&format!(
            "[[stage]]\nname = \"{}\"\nseconds = {:.4}\nmean_reprojection_px = {:.3}\n",
            st.stage.as_str(),
            st.seconds,
            st.mean_reprojection_px
        ));
        let fr = st.sources;
        s.push_str(&format!(
            "missing = {:.4}\nmeasured = {:.4}\nsmoothed = {:.4}\nfilled = {:.4}\n",
            fr[0], fr[1], fr[2], fr[3]
        ));
        if let Some(g) = st.gt {
            s.push_str(&format!(
                "mpjpe_mean_mm = {:.3}\nmpjpe_median_mm = {:.3}\nmpjpe_p95_mm = {:.3}\ncoverage = {:.4}\n",
                g.mean_mm, g.median_mm, g.p95_mm, g.coverage
            ));
        }
        s.push('\n');
    }
    s
}

/// Parse `--shard i/n` (0-based i).
pub fn parse_shard(s: &str) -> Option<(usize, usize)> {
    let (a, b) = s.split_once('/')?;
    let (i, n) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
    (n > 0 && i < n).then_some((i, n))
}
