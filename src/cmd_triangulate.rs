//! `ipet triangulate`.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use ipet_core::session::DatasetInfo;
use ipet_core::Skeleton;
use rayon::prelude::*;
use std::path::PathBuf;
use triangulate::pipeline::{parse_shard, run_session, PipelineParams, SessionResult, Stage};
use triangulate::rts::MotionModel;

/// A stage of `--stages`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StageArg {
    /// Confidence-weighted DLT over every view.
    Dlt,
    /// Outlier-view rejection and inlier refit.
    Robust,
    /// Rauch-Tung-Striebel smoothing.
    Rts,
    /// Skeletal refinement (bone length, symmetry, smoothness).
    Refine,
}

impl From<StageArg> for Stage {
    fn from(s: StageArg) -> Self {
        match s {
            StageArg::Dlt => Stage::Dlt,
            StageArg::Robust => Stage::Robust,
            StageArg::Rts => Stage::Rts,
            StageArg::Refine => Stage::Refine,
        }
    }
}

/// The smoother's motion model (`--motion`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MotionArg {
    /// Constant velocity (white acceleration).
    #[value(alias = "velocity", alias = "constant-velocity")]
    Cv,
    /// Constant acceleration (white jerk).
    #[value(alias = "acceleration", alias = "constant-acceleration")]
    Ca,
}

impl From<MotionArg> for MotionModel {
    fn from(m: MotionArg) -> Self {
        match m {
            MotionArg::Cv => MotionModel::ConstantVelocity,
            MotionArg::Ca => MotionModel::ConstantAcceleration,
        }
    }
}

/// A number, or `auto` (estimated from the data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Auto {
    Auto,
    Value(f64),
}

fn parse_auto(s: &str, what: &str, ok: impl Fn(f64) -> bool) -> Result<Auto, String> {
    if s.eq_ignore_ascii_case("auto") {
        return Ok(Auto::Auto);
    }
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && ok(v) => Ok(Auto::Value(v)),
        _ => Err(format!("expected `auto` or {what}, got `{s}`")),
    }
}

fn parse_auto_px(s: &str) -> Result<Auto, String> {
    parse_auto(s, "a threshold in pixels > 0", |v| v > 0.0)
}

fn parse_auto_score(s: &str) -> Result<Auto, String> {
    parse_auto(s, "a score in [0, 1]", |v| (0.0..=1.0).contains(&v))
}

#[derive(Args, Debug)]
pub struct TriangulateArgs {
    /// Session folder (sessions/<id>/); with --all, a dataset folder.
    pub path: PathBuf,
    /// Skeleton: dog, body, hands, or a skeleton TOML file.
    #[arg(long, default_value = "dog")]
    pub skeleton: String,
    /// Stages in order, comma separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "robust,rts,refine"
    )]
    pub stages: Vec<StageArg>,
    /// Output npz (default <session>/triangulated/<skeleton>.npz; CSV and report beside it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder of per-camera <camera>.npz detections to use instead of <session>/keypoints2d,
    /// e.g. `ipet resample`'s output (already cut to the overlap; its rate from the files'
    /// `fps`). Masks are applied only when they have the same frame count.
    #[arg(long, value_name = "DIR")]
    pub input: Option<PathBuf>,
    /// Treat PATH as a dataset and process every session in dataset.toml.
    #[arg(long)]
    pub all: bool,
    /// Process only shard i of n (0-based, e.g. 3/16) of the dataset's sessions (Slurm arrays).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Robust inlier threshold in pixels, or `auto`: 4 times the detector noise estimated from
    /// this clip's multi-view points (12 px when fewer than 60 residuals of points seen by 3+
    /// views are available).
    #[arg(long, default_value = "auto", value_parser = parse_auto_px)]
    pub threshold: Auto,
    /// Both scores a point seen by exactly two views needs, or `auto`: the clip's 10th
    /// percentile of detection scores (0.7 when there are none).
    #[arg(long, default_value = "auto", value_parser = parse_auto_score)]
    pub two_view_min_score: Auto,
    /// Refine: Huber threshold of the reprojection residuals in pixels, or `auto`: 2.5 times
    /// the detector noise estimated from this clip (5 px when it cannot be estimated).
    #[arg(long, default_value = "auto", value_parser = parse_auto_px)]
    pub huber_px: Auto,
    /// RTS motion model.
    #[arg(long, value_enum, default_value = "cv")]
    pub motion: MotionArg,
    /// Longest gap (frames) the smoother predicts through; longer gaps are NaN.
    #[arg(long, default_value_t = 15)]
    pub max_gap: usize,
    /// Do not drop dog keypoints that fall inside the human masks.
    #[arg(long)]
    pub no_masks: bool,
    /// Refine: weight of temporal smoothness (px^2 s^3 / m^2; default from the refine stage).
    #[arg(long, value_parser = crate::args::non_negative_f64)]
    pub w_smooth: Option<f64>,
    /// Refine: weight of bone-length constancy (px^2 / m^2).
    #[arg(long, value_parser = crate::args::non_negative_f64)]
    pub w_bone: Option<f64>,
    /// Refine: weight of left/right bone-length symmetry (px^2 / m^2).
    #[arg(long, value_parser = crate::args::non_negative_f64)]
    pub w_sym: Option<f64>,
    /// Refine: Levenberg-Marquardt iterations per chunk (default from the refine stage).
    #[arg(long, value_name = "N")]
    pub refine_iterations: Option<usize>,
    /// Refine: frames per chunk (0 = whole clip in one chunk; default from the refine stage).
    #[arg(long, value_name = "FRAMES")]
    pub refine_chunk: Option<usize>,
}

pub fn run(a: TriangulateArgs, quiet: bool) -> Result<()> {
    let skeleton = Skeleton::builtin_or_file(&a.skeleton)?;
    let stages: Vec<Stage> = a.stages.iter().map(|&s| s.into()).collect();
    if a.input.is_some() && a.all {
        bail!("--input names one session's detections; it cannot be combined with --all");
    }
    let mut params = PipelineParams {
        stages,
        input: a.input.clone(),
        ..PipelineParams::default()
    };
    if params.stages.is_empty() {
        bail!("--stages is empty; use e.g. --stages robust,rts,refine");
    }
    if let Auto::Value(t) = a.threshold {
        params.robust.threshold_px = t;
        params.auto_threshold = false;
    }
    if let Auto::Value(s) = a.two_view_min_score {
        params.robust.two_view_min_score = s;
        params.auto_two_view = false;
    }
    if let Auto::Value(h) = a.huber_px {
        params.refine.huber_px = h;
        params.auto_huber = false;
    }
    params.rts.model = a.motion.into();
    params.rts.max_gap = a.max_gap;
    params.use_masks = !a.no_masks;
    if let Some(w) = a.w_smooth {
        params.refine.w_smooth = w;
    }
    if let Some(w) = a.w_bone {
        params.refine.w_bone = w;
    }
    if let Some(w) = a.w_sym {
        params.refine.w_sym = w;
    }
    if let Some(n) = a.refine_iterations {
        params.refine.iterations = n;
    }
    if let Some(n) = a.refine_chunk {
        params.refine.chunk = n;
    }

    let sessions: Vec<PathBuf> = if a.all {
        let ds = a.path.join("dataset.toml");
        let info = DatasetInfo::read(&ds)?;
        let mut ids: Vec<String> = info.sessions.into_iter().map(|s| s.id).collect();
        if let Some(sh) = &a.shard {
            let (i, n) = parse_shard(sh)
                .with_context(|| format!("--shard `{sh}`: expected I/N with 0 <= I < N"))?;
            ids = ids
                .into_iter()
                .enumerate()
                .filter(|(k, _)| k % n == i)
                .map(|(_, s)| s)
                .collect();
        }
        if a.out.is_some() {
            bail!("--out cannot be used with --all (each session writes into its own folder)");
        }
        ids.into_iter()
            .map(|id| a.path.join("sessions").join(id))
            .collect()
    } else {
        if a.shard.is_some() {
            bail!("--shard needs --all");
        }
        vec![a.path.clone()]
    };
    let bar = crate::progress::bar(
        quiet || sessions.len() < 2,
        sessions.len() as u64,
        "{spinner} triangulate [{bar:30}] {pos}/{len} sessions ({elapsed}, eta {eta})",
    );
    let results: Vec<Result<SessionResult>> = sessions
        .par_iter()
        .map(|s| {
            let r =
                run_session(s, &skeleton, &params, a.out.as_deref()).map_err(anyhow::Error::from);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    for r in results {
        let r = r?;
        if !quiet {
            print_result(&r);
        }
    }
    Ok(())
}

fn print_result(r: &SessionResult) {
    println!(
        "{}: {} frames, {} cameras, {} detections dropped by human masks -> {}",
        r.session.display(),
        r.frames,
        r.cameras,
        r.masked,
        r.out.display()
    );
    let how = |auto: bool| if auto { "estimated" } else { "given" };
    let noise = r
        .estimates
        .and_then(|e| {
            e.noise_px
                .map(|n| format!(" (detector noise {n:.2} px from {} residuals)", e.residuals))
        })
        .unwrap_or_default();
    println!(
        "  robust: inlier threshold {:.2} px {}{noise}; two-view minimum score {:.3} {}",
        r.robust.threshold_px,
        how(r.estimates.is_some_and(|e| e.noise_px.is_some()) && r.threshold_auto),
        r.robust.two_view_min_score,
        how(r.estimates.is_some_and(|e| e.score_low.is_some()) && r.two_view_auto),
    );
    if r.stages.iter().any(|s| s.stage == Stage::Refine) {
        println!(
            "  refine: Huber threshold {:.2} px {}",
            r.refine_huber_px,
            how(r.huber_auto)
        );
    }
    println!(
        "  {:<8} {:>9} {:>11} {:>11} {:>10} {:>9} {:>9}",
        "stage", "time s", "mean mm", "median mm", "p95 mm", "coverage", "reproj px"
    );
    for s in &r.stages {
        match s.gt {
            Some(g) => println!(
                "  {:<8} {:>9.3} {:>11.2} {:>11.2} {:>10.2} {:>8.1}% {:>9.2}",
                s.stage.as_str(),
                s.seconds,
                g.mean_mm,
                g.median_mm,
                g.p95_mm,
                100.0 * g.coverage,
                s.mean_reprojection_px
            ),
            None => println!(
                "  {:<8} {:>9.3} {:>11} {:>11} {:>10} {:>9} {:>9.2}",
                s.stage.as_str(),
                s.seconds,
                "-",
                "-",
                "-",
                "-",
                s.mean_reprojection_px
            ),
        }
    }
    if let Some(last) = r.stages.last() {
        let f = last.sources;
        println!(
            "  points: {:.1}% measured, {:.1}% smoothed, {:.1}% filled (gaps <= --max-gap), {:.1}% missing",
            100.0 * f[1],
            100.0 * f[2],
            100.0 * f[3],
            100.0 * f[0]
        );
        if f[0] > 0.5 {
            eprintln!(
                "warning: {}: {:.0}% of the (frame, joint) entries have no point; check the detections' scores and the calibration, or pass --threshold",
                r.session.display(),
                100.0 * f[0]
            );
        }
    }
}
