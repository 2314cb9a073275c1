//! `ipet render`: headless figures and videos (no display needed).

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use viewer::camera::CameraSpec;
use viewer::data::LoadOptions;
use viewer::figure::{self, GridMode, RenderOptions};
use viewer::scene::{ColorBy, SceneOptions};

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Session folders, dataset folders, keypoint / fit / generated .npz, .glb files.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Timeline frames: 0,30,60 or ranges 0..600:30 (default: 0; a video: every frame).
    #[arg(long)]
    pub frames: Option<String>,
    /// Tile layout: layers×frames (one row per layer) or frames (layers overlaid).
    #[arg(long, default_value = "layers×frames")]
    pub grid: String,
    /// Size of one tile / of the video (WIDTHxHEIGHT pixels).
    #[arg(long, default_value = "1280x720")]
    pub size: String,
    /// Figure PNG to write.
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Video to write (MP4 via ffmpeg; a PNG sequence folder when ffmpeg is missing).
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// auto, capture:NAME (a calibrated camera, with its 2D detections and mask) or
    /// orbit:AZ,EL[,DIST[,X,Y,Z]] (degrees, metres).
    #[arg(long, default_value = "auto")]
    pub camera: String,
    /// Only the hands, framed on them (like the paper's Fig. 4).
    #[arg(long)]
    pub hands_only: bool,
    /// What the automatic camera frames: both (the human and the dog, each as large as fits),
    /// dog (the dog fills the tile) or human.
    #[arg(long, default_value = "both")]
    pub focus: String,
    /// Layers to keep, comma separated name prefixes (gt, triangulated, fit, gen).
    #[arg(long)]
    pub layers: Option<String>,
    /// Session of a dataset folder (default: the first).
    #[arg(long)]
    pub session: Option<String>,
    /// Animation of a glTF input to play, by name (default: its first; e.g. Fox.glb's Walk).
    #[arg(long)]
    pub animation: Option<String>,
    /// Colour joints by reprojection error (triangulated layers).
    #[arg(long)]
    pub color_by_error: bool,
    /// Draw the human as capsules.
    #[arg(long)]
    pub capsules: bool,
    /// White background (for print).
    #[arg(long)]
    pub light: bool,
    /// No ground grid.
    #[arg(long)]
    pub no_grid: bool,
    /// In a capture camera view, do not show the recorded frame behind it (the session's
    /// synced/<camera>.mp4, else videos/<camera>.* with sync.toml's trim).
    #[arg(long)]
    pub no_video: bool,
    /// No text labels on tiles.
    #[arg(long)]
    pub no_labels: bool,
    /// Benchmark: render the first tile N more times and print the median frame time.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub bench: usize,
}

pub fn run(a: RenderArgs, quiet: bool) -> Result<()> {
    let frames = match &a.frames {
        Some(s) => figure::parse_frames(s)?,
        None => Vec::new(),
    };
    let opts = RenderOptions {
        inputs: a.inputs.clone(),
        load: LoadOptions {
            layers: a
                .layers
                .as_deref()
                .map(|s| {
                    s.split(',')
                        .map(|x| x.trim().to_string())
                        .filter(|x| !x.is_empty())
                        .collect()
                })
                .unwrap_or_default(),
            session: a.session.clone(),
            animation: a.animation.clone(),
        },
        frames,
        grid: GridMode::parse(&a.grid)?,
        size: figure::parse_size(&a.size)?,
        out: a.out.clone(),
        video: a.video.clone(),
        camera: CameraSpec::parse(&a.camera)?,
        hands_only: a.hands_only,
        focus: figure::Focus::parse(&a.focus)?,
        scene: SceneOptions {
            grid: !a.no_grid,
            video: !a.no_video,
            capsules: a.capsules,
            dark: !a.light,
            color_by: if a.color_by_error {
                ColorBy::Scalar
            } else {
                ColorBy::Layer
            },
            ..SceneOptions::default()
        },
        labels: !a.no_labels,
        bench_frames: a.bench,
    };
    let bar = crate::progress::bar(
        quiet,
        0,
        "{spinner} render [{bar:30}] {pos}/{len} frames ({elapsed}, eta {eta})",
    );
    let s = figure::render(&opts, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    if !quiet {
        println!("adapter: {}", s.adapter);
        println!(
            "loaded {} layers ({}) in {:.3} s: {} frames at {} fps",
            s.layers.len(),
            s.layers.join(", "),
            s.load_seconds,
            s.timeline_frames,
            s.fps
        );
        for n in &s.notes {
            println!("note: {n}");
        }
        if a.bench > 0 || s.tiles > 0 {
            println!(
                "frame time: median {:.2} ms, p90 {:.2} ms at {} ({} samples)",
                s.frame_ms_median,
                s.frame_ms_p90,
                a.size,
                if a.bench > 0 { a.bench } else { s.tiles }
            );
        }
        for o in &s.outputs {
            println!("wrote {}", o.display());
        }
    }
    Ok(())
}
