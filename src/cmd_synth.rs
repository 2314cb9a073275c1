//! `ipet synth`: a synthetic capture dataset with ground truth for every stage.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use synth::generate::{generate_dataset_with, session_steps, DatasetSummary, SynthConfig};

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Dataset folder to write (created; existing sessions with the same ids are replaced).
    #[arg(long, short, default_value = "ipet-data")]
    pub out: PathBuf,
    /// Number of sessions (the paper: 161).
    #[arg(long, default_value_t = 2)]
    pub sessions: usize,
    /// Seconds per session (the paper: ~60).
    #[arg(long, default_value_t = 10.0, value_parser = crate::args::positive_f64)]
    pub seconds: f64,
    /// Frames per second.
    #[arg(long, default_value_t = 60.0, value_parser = crate::args::fps_f64)]
    pub fps: f64,
    /// Master seed; the same seed gives identical files.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write small MP4s per camera and the glasses with timecodes and audio (ffmpeg).
    #[arg(long)]
    pub videos: bool,
    /// Audio signal-to-noise ratio in dB.
    #[arg(long, default_value_t = 20.0, value_parser = crate::args::finite_f64)]
    pub snr_db: f64,
    /// Number of capture cameras around the area (the paper: 12).
    #[arg(long, default_value_t = 12)]
    pub cameras: usize,
    /// Also write what a person detector reports, as OpenPose BODY_25 JSON
    /// (<session>/openpose/<camera>_json/): the trainer among --bystanders people walking
    /// around the area and false detections, in no order; `ipet import --format openpose`
    /// must associate them.
    #[arg(long)]
    pub openpose: bool,
    /// Detector score distribution: `model` (the built-in detector's, median ~0.89) or
    /// `openpose` (real OpenPose BODY_25B detections' quantiles, median 0.64, mapped through the
    /// model's ranks): stages that assume a score scale meet a real one.
    #[arg(long, default_value = "model", value_parser = ["model", "openpose"])]
    pub scores: String,
    /// Bystanders in the --openpose detections.
    #[arg(long, default_value_t = 2, value_name = "N", requires = "openpose")]
    pub bystanders: usize,
    /// Also write what a multi-animal DeepLabCut model reports (<session>/deeplabcut/<camera>.csv,
    /// individuals dog1-dog3): the session dog, a second dog walking through and false
    /// detections, under labels that differ per camera and swap over time; `ipet import
    /// --format dlc` must associate them. The second dog's ground truth: gt/second_dog.npz.
    #[arg(long)]
    pub dlc: bool,
}

pub fn run(a: SynthArgs, quiet: bool, verbose: u8) -> Result<()> {
    check_size(&a)?;
    let cfg = SynthConfig {
        out: a.out.clone(),
        sessions: a.sessions,
        seconds: a.seconds,
        fps: a.fps,
        seed: a.seed,
        videos: a.videos,
        snr_db: a.snr_db,
        cameras: a.cameras,
        openpose: a.openpose.then_some(a.bystanders),
        dlc: a.dlc,
        ..SynthConfig::default()
    };
    let mut cfg = cfg;
    if a.scores == "openpose" {
        cfg.detector.score_quantiles = Some(synth::observe::OPENPOSE_SCORE_QUANTILES.to_vec());
    }
    // the bar moves by parts of sessions (simulation, each camera, videos): with as many
    // sessions as cores, whole sessions all finish at the end
    let steps = session_steps(&cfg);
    let bar = crate::progress::ticking_bar(
        quiet,
        a.sessions as u64 * steps,
        "{spinner} synth [{bar:30}] {msg} ({elapsed}, eta {eta})",
    );
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = a.sessions;
    bar.set_message(format!("0/{total} sessions"));
    let summary = generate_dataset_with(
        &cfg,
        &|s| {
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            bar.set_message(format!("{n}/{total} sessions, last {}", s.id));
        },
        &|| bar.inc(1),
    )?;
    bar.finish_and_clear();
    if !quiet {
        print_summary(&summary, verbose > 0);
    }
    Ok(())
}

fn print_summary(s: &DatasetSummary, per_session: bool) {
    let frames = s.frames();
    println!(
        "wrote {} sessions, {} frames to {} in {:.2} s ({:.0} frames/s)",
        s.sessions.len(),
        frames,
        s.out.display(),
        s.seconds,
        frames as f64 / s.seconds.max(1e-9)
    );
    println!();
    println!(
        "{:<8} {:<8} {:<28} {:<11} {:>6} {:>5}  foot slide",
        "session", "dog", "breed", "category", "frames", "cmds"
    );
    let mut rows: Vec<_> = s.sessions.iter().collect();
    rows.sort_by(|a, b| a.id.cmp(&b.id));
    for r in &rows {
        println!(
            "{:<8} {:<8} {:<28} {:<11} {:>6} {:>5}  {:.1} mm/s",
            r.id,
            r.dog,
            r.breed,
            r.category,
            r.frames,
            r.commands,
            r.foot_slide.0 * 1000.0
        );
    }
    println!();
    println!("visibility per camera (mean over sessions): detected fraction of keypoint-frames");
    println!(
        "{:<8} {:>8} {:>13} {:>8} {:>8}",
        "camera", "dog", "dog occluded", "body", "hands"
    );
    if let Some(first) = rows.first() {
        for (ci, (name, _)) in first.cameras.iter().enumerate() {
            let n = rows.len() as f64;
            let mean = |f: &dyn Fn(&synth::observe::CameraStats) -> f64| {
                rows.iter().map(|r| f(&r.cameras[ci].1)).sum::<f64>() / n
            };
            println!(
                "{:<8} {:>7.1}% {:>12.1}% {:>7.1}% {:>7.1}%",
                name,
                100.0 * mean(&|c| c.dog_visible),
                100.0 * mean(&|c| c.dog_occluded),
                100.0 * mean(&|c| c.body_visible),
                100.0 * mean(&|c| c.hands_visible)
            );
        }
    }
    if per_session {
        for r in &rows {
            println!("{}: {:?}", r.id, r.cameras);
        }
    }
}

/// Bytes one session writes, measured on `ipet synth` output (60 s at 30 fps, 2 cameras:
/// 9.4 MB): ground truth ~1.4 kB per frame, each camera's keypoints, observations and mask
/// ~1.5 kB per frame, audio 32 kB per second (16 kHz, 16-bit).
fn session_bytes(a: &SynthArgs) -> f64 {
    let frames = a.seconds * a.fps;
    // --openpose: one JSON per camera frame (a file-system block each, ~650 bytes a person)
    let json = if a.openpose {
        frames * a.cameras as f64 * (4096.0 + 650.0 * (2 + a.bystanders) as f64)
    } else {
        0.0
    };
    // --dlc: one CSV row per camera frame, ~1.2 kB (two dogs and the empty third)
    let dlc = if a.dlc {
        frames * a.cameras as f64 * 1200.0
    } else {
        0.0
    };
    frames * (1400.0 + 1500.0 * a.cameras as f64) + a.seconds * 32_000.0 + json + dlc
}

/// Refuse sizes that cannot be written (a session is built in memory, about 3x its files):
/// at most 8 GiB of files per session, with the estimate in the message.
fn check_size(a: &SynthArgs) -> Result<()> {
    const MAX: f64 = 8.0 * 1024.0 * 1024.0 * 1024.0;
    if a.bystanders > 20 {
        anyhow::bail!("--bystanders {} must be at most 20", a.bystanders);
    }
    if a.cameras < 2 || a.cameras > 64 {
        anyhow::bail!("--cameras {} must be in 2..=64", a.cameras);
    }
    if a.sessions == 0 || a.sessions > 100_000 {
        anyhow::bail!("--sessions {} must be in 1..=100000", a.sessions);
    }
    let b = session_bytes(a);
    if b > MAX {
        let per_s = b / a.seconds;
        anyhow::bail!(
            "--seconds {} x --fps {} x --cameras {}: about {:.1} GB per session (built in memory), more than the {:.0} GB ipet synth allows; at this frame rate and camera count at most {:.0} s per session",
            a.seconds,
            a.fps,
            a.cameras,
            b / 1e9,
            MAX / 1e9,
            MAX / per_s
        );
    }
    Ok(())
}
