//! `ipet calibrate refine`: bundle adjustment of a calibration from multi-view correspondences.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use ipet_core::npz::NpzIn;
use ipet_core::Calibration;
use std::path::PathBuf;
use triangulate::bundle::{bundle_adjust, BundleParams, Loss};

#[derive(Subcommand, Debug)]
pub enum CalibrateCmd {
    /// Refine extrinsics (optionally focal length and k1/k2) by bundle adjustment with a
    /// robust loss and progressive outlier thresholds.
    #[command(
        after_help = "Examples:\n  ipet calibrate refine calibration.toml points.npz --out calibration_refined.toml\n  ipet calibrate refine calibration.toml points.npz --focal --k12 --thresholds 80,40,20,10\n\npoints.npz holds `p2d` (C, N, 2) pixels, NaN where camera c did not see point n; rows in [cam_N] order."
    )]
    Refine(RefineArgs),
}

#[derive(Args, Debug)]
pub struct RefineArgs {
    /// anipose calibration.toml to start from.
    pub calibration: PathBuf,
    /// npz with `p2d` (C, N, 2) correspondences.
    pub points: PathBuf,
    /// Output calibration (default: <calibration>_refined.toml).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also refine each camera's focal length.
    #[arg(long)]
    pub focal: bool,
    /// Also refine each camera's k1, k2.
    #[arg(long)]
    pub k12: bool,
    /// Progressive outlier thresholds in pixels, comma separated.
    #[arg(long, default_value = "60,30,15,10")]
    pub thresholds: String,
    /// Robust loss scale (Cauchy) in pixels.
    #[arg(long, default_value_t = 5.0, value_parser = crate::args::positive_f64)]
    pub loss_scale: f64,
    /// Key of the correspondences in the npz.
    #[arg(long, default_value = "p2d")]
    pub key: String,
}

pub fn run(cmd: CalibrateCmd, quiet: bool) -> Result<()> {
    match cmd {
        CalibrateCmd::Refine(a) => refine(a, quiet),
    }
}

fn refine(a: RefineArgs, quiet: bool) -> Result<()> {
    let calib = Calibration::read(&a.calibration)?;
    let p2d = NpzIn::open(&a.points)?.read::<f64>(&a.key, &[Some(calib.len()), None, Some(2)])?;
    let p2d = p2d
        .into_dimensionality::<ndarray::Ix3>()
        .with_context(|| format!("{}: `{}` must be 3-dimensional", a.points.display(), a.key))?;
    let thresholds: Vec<f64> = a
        .thresholds
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .with_context(|| format!("--thresholds: `{t}` is not a number"))
        })
        .collect::<Result<_>>()?;
    if thresholds.iter().any(|t| t.is_nan() || *t <= 0.0) {
        bail!("--thresholds must be positive pixel values");
    }
    let params = BundleParams {
        refine_focal: a.focal,
        refine_k12: a.k12,
        loss: Loss::Cauchy(a.loss_scale),
        thresholds_px: thresholds,
        ..BundleParams::default()
    };
    let bar = crate::progress::spinner(
        quiet,
        "{spinner} bundle adjustment: iteration {pos}, robust rms {msg} px ({elapsed})",
    );
    let (refined, rep) = bundle_adjust(&calib, p2d.view(), &params, &|it, rms| {
        bar.set_position(it as u64);
        bar.set_message(format!("{rms:.2}"));
    })?;
    bar.finish_and_clear();
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = a
            .calibration
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "calibration".into());
        a.calibration.with_file_name(format!("{stem}_refined.toml"))
    });
    let mut refined = refined;
    refined
        .metadata
        .insert("adjusted".into(), toml::Value::Boolean(true));
    refined
        .metadata
        .insert("error".into(), toml::Value::Float(rep.median_after_px));
    refined.write(&out)?;
    if !quiet {
        println!(
            "{} points ({} used): median reprojection {:.2} px -> {:.2} px (mean {:.2}, p90 {:.2}) in {:.1} s, {} iterations",
            rep.points, rep.points_used, rep.median_before_px, rep.median_after_px, rep.mean_after_px, rep.p90_after_px, rep.seconds, rep.iterations
        );
        for (t, n, m) in &rep.per_round {
            println!("  round threshold {t:>6.1} px: {n} points, median {m:.2} px");
        }
        if !rep.relocalised.is_empty() {
            println!("  re-localised cameras: {}", rep.relocalised.join(", "));
        }
        println!("wrote {}", out.display());
    }
    Ok(())
}
