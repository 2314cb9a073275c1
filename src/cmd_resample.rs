//! `ipet resample`: trim per-frame npz files (keypoints) by `sync.toml` and resample them to
//! another frame rate.

use anyhow::{bail, Result};
use capture_sync::resample::resample_file;
use clap::Args;
use ipet_core::session::SessionPaths;
use ipet_core::sync::SyncManifest;
use rayon::prelude::*;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ResampleArgs {
    /// Session folder with sync.toml.
    pub session: PathBuf,
    /// Target frame rate (frames/s; default: sync.toml's output_fps).
    #[arg(long, value_name = "FPS", value_parser = crate::args::fps_f64)]
    pub fps: Option<f64>,
    /// Manifest (default: <session>/sync.toml).
    #[arg(long)]
    pub manifest: Option<PathBuf>,
    /// Folder of per-camera files <camera>.npz (default: <session>/keypoints2d).
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Output folder (default: <session>/resampled/<input folder name>).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// The files are already cut to the overlap (frame 0 = overlap start): resample only.
    #[arg(long)]
    pub already_trimmed: bool,
}

pub fn run(a: ResampleArgs, quiet: bool) -> Result<()> {
    let mpath = a
        .manifest
        .clone()
        .unwrap_or_else(|| SessionPaths::new(&a.session).sync_toml());
    if !mpath.is_file() {
        bail!(
            "{}: no sync manifest; run `ipet sync {}` first",
            mpath.display(),
            a.session.display()
        );
    }
    let m = SyncManifest::read(&mpath)?;
    let target = match a.fps.or(m.output_fps) {
        Some(f) if f.is_finite() && f > 0.0 => f,
        Some(f) => bail!("--fps {f} must be a positive number of frames per second"),
        None => bail!(
            "{}: no output_fps; give the target rate with --fps (e.g. --fps 30)",
            mpath.display()
        ),
    };
    let input = a
        .input
        .clone()
        .unwrap_or_else(|| a.session.join("keypoints2d"));
    let out = a.out.clone().unwrap_or_else(|| {
        a.session
            .join("resampled")
            .join(input.file_name().unwrap_or_else(|| "keypoints2d".as_ref()))
    });
    let mut jobs = Vec::new();
    let mut missing = Vec::new();
    for c in &m.cameras {
        let f = input.join(format!("{}.npz", c.name));
        if f.is_file() {
            jobs.push((c, f));
        } else {
            missing.push(c.name.as_str());
        }
    }
    if !jobs.is_empty() && !missing.is_empty() {
        bail!(
            "{}: no <camera>.npz for {} of the {} cameras in {} ({}); resample writes all cameras or none: add them, or remove them from the manifest",
            input.display(),
            missing.len(),
            m.cameras.len(),
            mpath.display(),
            missing.join(", ")
        );
    }
    if jobs.is_empty() {
        bail!(
            "{}: no <camera>.npz for any camera of {} ({}); pass --input",
            input.display(),
            mpath.display(),
            m.cameras
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let bar = crate::progress::bar(
        quiet,
        jobs.len() as u64,
        "{spinner} resample [{bar:30}] {pos}/{len} ({elapsed})",
    );
    // every camera into a hidden sibling folder, which replaces OUT only when all are written:
    // a failure or an interruption leaves OUT as it was
    let tmp = ipet_core::fsutil::partial_dir(&out)?;
    let reports: Vec<_> = jobs
        .par_iter()
        .map(|(c, f)| {
            let r = resample_file(
                f,
                &tmp.join(format!("{}.npz", c.name)),
                c,
                target,
                a.already_trimmed,
            );
            bar.inc(1);
            r.map(|r| (c.name.clone(), r))
        })
        .collect::<capture_sync::Result<_>>()
        .inspect_err(|_| {
            let _ = std::fs::remove_dir_all(&tmp);
        })?;
    bar.finish_and_clear();
    ipet_core::fsutil::replace_dir(&tmp, &out)?;
    if !quiet {
        for (name, r) in &reports {
            println!(
                "{name}: {} -> {} frames at {target} fps ({} resampled, {} copied)",
                r.frames_in,
                r.frames_out,
                r.resampled.join(", "),
                if r.copied.is_empty() {
                    "none".to_string()
                } else {
                    r.copied.join(", ")
                }
            );
        }
        println!("wrote {} files to {}", reports.len(), out.display());
    }
    Ok(())
}
