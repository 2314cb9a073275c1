//! `ipet sync`: align camera recordings by timecode and the glasses by the clap; write
//! `sync.toml`, optionally trimmed copies (`--apply`). `ipet sync --audio-align A B` aligns
//! any two recordings by their audio.

use anyhow::{bail, Result};
use capture_sync::plan::{audio_align_files, find_recordings};
use capture_sync::{apply, sync_recordings, EgoMethod, SyncOptions};
use clap::{Args, ValueEnum};
use ipet_core::session::SessionPaths;
use std::path::PathBuf;

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum EgoMethodArg {
    /// Detect the clap in both tracks, then GCC-PHAT in a window around it.
    Clap,
    /// GCC-PHAT over the whole tracks (no clap needed).
    Full,
}

#[derive(Args, Debug)]
pub struct SyncArgs {
    /// Session folder (recordings in videos/) or a folder of camera recordings.
    #[arg(required_unless_present = "audio_align")]
    pub path: Option<PathBuf>,
    /// Glasses (egocentric) recording to align by audio (default: videos/glasses.mp4 if present).
    #[arg(long, value_name = "FILE")]
    pub ego: Option<PathBuf>,
    /// Do not align a glasses recording even if one is present.
    #[arg(long, conflicts_with = "ego")]
    pub no_ego: bool,
    /// How the glasses are aligned.
    #[arg(long, value_enum, default_value_t = EgoMethodArg::Clap)]
    pub ego_method: EgoMethodArg,
    /// Camera whose frame grid counts the overlap frames and whose audio the glasses are
    /// aligned to (default: the latest-starting camera; audio: the first camera with audio).
    #[arg(long, value_name = "NAME")]
    pub reference: Option<String>,
    /// Also write trimmed recordings (frame-index selection + H.264 re-encode) to <path>/synced/.
    #[arg(long)]
    pub apply: bool,
    /// Output frame rate for --apply and for `ipet resample` (frames/s); stored in sync.toml.
    #[arg(long, value_name = "FPS", value_parser = crate::args::fps_f64)]
    pub fps: Option<f64>,
    /// Manifest to write (default: <path>/sync.toml); with --audio-align, a TOML of the offset
    /// (written only when given).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Align two recordings by their audio (GCC-PHAT over the whole tracks) and print the
    /// offset of the second relative to the first; for files without timecode or clap.
    #[arg(long, num_args = 2, value_names = ["REFERENCE", "FILE"], conflicts_with_all = ["path", "apply", "ego"])]
    pub audio_align: Option<Vec<PathBuf>>,
    /// Largest offset searched by --audio-align (s; default: any).
    #[arg(long, value_name = "SECONDS", requires = "audio_align", value_parser = crate::args::positive_f64)]
    pub max_lag: Option<f64>,
}

pub fn run(a: SyncArgs, quiet: bool) -> Result<()> {
    if let Some(f) = a.fps {
        if !(f.is_finite() && f > 0.0) {
            bail!("--fps {f} must be a positive number of frames per second");
        }
    }
    if let Some(files) = &a.audio_align {
        let (ra, fb) = (&files[0], &files[1]);
        if let Some(l) = a.max_lag {
            if !(l.is_finite() && l > 0.0) {
                bail!("--max-lag {l} must be a positive number of seconds");
            }
        }
        let al = audio_align_files(ra, fb, a.max_lag)?;
        let (sign, when) = if al.offset >= 0.0 {
            ('+', "later")
        } else {
            ('-', "earlier")
        };
        println!(
            "{} time = {} time {sign} {:.6} s  (the same sound is {:.3} ms {when} in {}; GCC-PHAT over the whole tracks, peak-to-sidelobe {:.1})",
            fb.display(),
            ra.display(),
            al.offset.abs(),
            al.offset.abs() * 1e3,
            fb.display(),
            al.psr
        );
        if let Some(out) = &a.out {
            let text = format!(
                "# ipet sync --audio-align: a sound at time t in `reference` is at t + offset in `file`\nreference = {:?}\nfile = {:?}\noffset = {}  # s\npeak_to_sidelobe = {:.2}\nmethod = \"gcc-phat\"\n",
                ra.display().to_string(),
                fb.display().to_string(),
                al.offset,
                al.psr
            );
            ipet_core::fsutil::write_string_atomic(out, &text)?;
            println!("wrote {}", out.display());
        }
        return Ok(());
    }
    let Some(path) = a.path.clone() else {
        bail!("give a session folder, or --audio-align REFERENCE FILE");
    };
    let (cams, found_ego) = find_recordings(&path)?;
    let ego = if a.no_ego {
        None
    } else {
        a.ego.clone().or(found_ego)
    };
    let opts = SyncOptions {
        reference: a.reference.clone(),
        ego: ego.clone(),
        ego_method: match a.ego_method {
            EgoMethodArg::Clap => EgoMethod::Clap,
            EgoMethodArg::Full => EgoMethod::Full,
        },
        output_fps: a.fps,
        root: path.clone(),
    };
    let spinner = crate::progress::spinner(quiet, "{spinner} {msg}");
    spinner.set_message(format!(
        "probing {} recordings{}",
        cams.len(),
        if ego.is_some() {
            ", aligning the glasses audio"
        } else {
            ""
        }
    ));
    let t0 = std::time::Instant::now();
    let report = sync_recordings(&cams, &opts);
    spinner.finish_and_clear();
    let report = report?;
    let m = &report.manifest;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| SessionPaths::new(&path).sync_toml());
    m.write(&out)?;
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    if !quiet {
        let latest = m
            .cameras
            .iter()
            .map(|c| c.start_seconds)
            .fold(f64::NEG_INFINITY, f64::max);
        println!(
            "{:<10} {:>11} {:<12} {:<13} {:>10} {:>8} {:>8}",
            "camera", "fps", "timecode", "source", "offset_s", "trim_in", "frames"
        );
        for c in &m.cameras {
            println!(
                "{:<10} {:>11} {:<12} {:<13} {:>10.4} {:>8} {:>8}",
                c.name,
                c.fps,
                c.start_timecode,
                c.timecode_source,
                c.start_seconds - latest,
                c.trim_in,
                c.frames
            );
        }
        let o = &m.overlap;
        println!(
            "overlap: starts {} ({}), {:.3} s = {} frames of {}{}",
            o.start_timecode,
            o.reference,
            o.duration,
            o.frames,
            o.reference,
            if o.mixed_fps {
                " (mixed frame rates)"
            } else {
                ""
            }
        );
        if let Some(e) = &m.ego {
            println!(
                "ego: {} offset {:.6} s against {} ({}, peak-to-sidelobe {:.1})",
                e.file, e.offset, e.reference, e.method, e.confidence
            );
        }
        println!(
            "wrote {} in {:.2} s",
            out.display(),
            t0.elapsed().as_secs_f64()
        );
    }
    if a.apply {
        let dir = path.join("synced");
        let n = m.cameras.len() + usize::from(m.ego.is_some());
        let bar = crate::progress::ticking_bar(
            quiet,
            n as u64,
            "{spinner} trimming [{bar:30}] {pos}/{len} {msg} ({elapsed})",
        );
        let has_audio = |name: &str| {
            m.cameras
                .iter()
                .position(|c| c.name == name)
                .and_then(|i| report.probes.get(i))
                .is_some_and(|p| p.audio.is_some())
        };
        // all recordings into a hidden sibling folder that replaces synced/ when complete: an
        // error or an interruption never leaves a synced/ with some of the videos
        let tmp = ipet_core::fsutil::partial_dir(&dir)?;
        let res = apply::apply(m, &path, &tmp, &has_audio, &|name| {
            bar.set_message(name.to_string());
            bar.inc(1);
        });
        bar.finish_and_clear();
        let (files, warnings) = res.inspect_err(|_| {
            let _ = std::fs::remove_dir_all(&tmp);
        })?;
        ipet_core::fsutil::replace_dir(&tmp, &dir)?;
        for w in warnings {
            eprintln!("warning: {w}");
        }
        if !quiet {
            println!(
                "wrote {} trimmed recordings to {} (frame-index selection, re-encoded H.264{})",
                files.len(),
                dir.display(),
                m.output_fps
                    .map(|f| format!(" at {f} fps"))
                    .unwrap_or_default()
            );
        }
    }
    Ok(())
}
