//! `ipet`: capture human-dog interaction and generate dog motion.
//!
//! Every subcommand listed by `ipet --help` works; stages still being built are not listed.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod args;
mod cmd_calibrate;
mod cmd_check;
mod cmd_fit;
mod cmd_generate;
mod cmd_import;
mod cmd_render;
mod cmd_resample;
mod cmd_stats;
mod cmd_sync;
mod cmd_synth;
mod cmd_triangulate;
mod cmd_view;
mod progress;

#[derive(Parser, Debug)]
#[command(
    name = "ipet",
    version,
    about = "Capture human-dog interaction and generate dog motion (InterPet4D / InterPetMoGen)",
    long_about = None,
    after_help = "Examples:\n  ipet synth --out data/synth --sessions 4 --seconds 20 --videos\n  ipet -q synth --out /tmp/paper --sessions 161 --seconds 60 --threads 2"
)]
struct Cli {
    /// More output (repeat for more).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Only errors; no progress bars.
    #[arg(short, long, global = true)]
    quiet: bool,
    /// Worker threads (default: all cores).
    #[arg(long, global = true, value_name = "N")]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Generate a synthetic InterPet-like dataset with ground truth for every stage.
    #[command(
        after_help = "Examples:\n  ipet synth --out data/synth                      # 2 sessions x 10 s (seconds)\n  ipet synth --out data/synth --sessions 4 --seconds 20 --videos\n  ipet synth --out data/paper --sessions 161 --seconds 60   # the paper's scale"
    )]
    Synth(cmd_synth::SynthArgs),
    /// Validate session folders (or a whole dataset) against the layout in docs/FORMATS.md.
    #[command(
        after_help = "Examples:\n  ipet check data/sessions/s0001\n  ipet check data            # every session listed in data/dataset.toml"
    )]
    Check(cmd_check::CheckArgs),
    /// Align camera recordings by their embedded timecode (trim to the common overlap) and
    /// the glasses recording by the clap in its audio (GCC-PHAT); writes sync.toml.
    #[command(
        after_help = "Examples:\n  ipet sync data/sessions/s0001                    # videos/*.mp4 + videos/glasses.mp4 -> s0001/sync.toml\n  ipet sync gopro_day1/ --ego glasses.mp4 --reference cam01\n  ipet sync data/sessions/s0001 --apply --fps 30   # also write trimmed videos to s0001/synced/\n  ipet sync --audio-align cam01.mp4 phone.mp4      # two files without timecode or clap"
    )]
    Sync(cmd_sync::SyncArgs),
    /// Trim per-frame npz files (2D keypoints) by sync.toml and resample them (e.g. 60 -> 30 fps).
    #[command(
        after_help = "Examples:\n  ipet resample data/sessions/s0001 --fps 30                     # keypoints2d/ -> resampled/keypoints2d/\n  ipet resample s1 --fps 30 --already-trimmed --input s1/keypoints2d --out s1/kp30"
    )]
    Resample(cmd_resample::ResampleArgs),
    /// Triangulate multi-view 2D keypoints to 3D: DLT, robust view selection, human-mask
    /// occlusion, RTS smoothing, skeletal refinement (bone length, symmetry, smoothness).
    #[command(
        after_help = "Examples:\n  ipet triangulate data/sessions/s0001                       # dog, stages robust,rts,refine\n  ipet triangulate data/sessions/s0001 --skeleton body --stages dlt,robust\n  ipet triangulate data --all --shard 3/16                   # one Slurm array task\n  ipet triangulate data/sessions/s0001 --skeleton my_mouse.toml --out mouse3d.npz"
    )]
    Triangulate(cmd_triangulate::TriangulateArgs),
    /// Build a session folder from DeepLabCut / MMPose / OpenPose keypoints and an anipose,
    /// Pose2Sim or EasyMocap calibration, ready for `ipet triangulate`.
    #[command(
        after_help = "Examples:\n  ipet import mydata/sessions/day1 --calibration calibration.toml --format dlc cam1=cam1DLC.csv cam2=cam2DLC.csv\n  ipet import s1 --calibration Calib.toml --format mmpose --keypoints animalpose --fps 30 c1=c1.json c2=c2.json\n  ipet import t01 --calibration Calib.toml --format openpose --skeleton body --fps 60 cam_01=T01/pose-associated/cam01_json cam_02=T01/pose-associated/cam02_json   # Pose2Sim: BODY_25B from its Config.toml\n  ipet import s1 --calibration intri.yml --extri extri.yml --format openpose --keypoints body25 --skeleton body 01=out/01 02=out/02\n  ipet import s1 --calibration intri.yml --extri extri.yml --format openpose --keypoints hand-left --skeleton hands 01=out/01 02=out/02"
    )]
    Import(cmd_import::ImportArgs),
    /// Calibration tools: bundle adjustment from multi-view correspondences.
    #[command(
        subcommand,
        after_help = "Examples:\n  ipet calibrate refine calibration.toml points.npz"
    )]
    Calibrate(cmd_calibrate::CalibrateCmd),
    /// Fit a body model (built-in procedural dog/human, SMAL/SMPL npz, glTF skin) to 3D
    /// keypoints: shape from a canonical frame, per-frame Levenberg-Marquardt; writes the
    /// parameters npz, a skinned animated glTF and a BVH.
    #[command(
        after_help = "Examples:\n  ipet fit data/sessions/s0001                         # -> s0001/fit/dog.npz, dog.glb, dog.bvh\n  ipet fit data/sessions/s0001 --skeleton body --input gt\n  ipet fit data/sessions/s0001 --bvh-up y --bvh-units cm  # dog.bvh for Blender / MotionBuilder (y up, cm)\n  ipet fit s1 --model smal.npz --keypoint-map smal_dog.toml --use-2d\n  ipet fit s1 --model Fox.glb --keypoint-map fox.toml --no-vertices\n  ipet fit s1 --export-model dog_model.npz             # the built-in dog as SMAL-schema npz"
    )]
    Fit(cmd_fit::FitArgs),
    /// Generate dog motion from human motion and audio with an IPMG model bundle (ONNX
    /// Runtime, or libtorch with --backend tch; KV-cached top-k sampling, N samples in one batch).
    #[command(
        after_help = "Examples:\n  ipet generate --model models/ipmg-small --human data/sessions/s0001          # -> s0001/generated/ipmg.npz\n  ipet generate --human myexp/day1                                             # a capture without gt/: fit/body.npz (ipet fit --skeleton body) + triangulated/hands.npz\n  ipet generate --human take.bvh --audio voice.wav --samples 4 --seed 7 --out dog.npz\n  ipet generate --human human.npz --fps 60 --top-k 1 --out greedy.npz              # greedy decoding\n  ipet generate --human data/sessions/s0001 --backend tch                      # libtorch (build with --features tch)"
    )]
    Generate(cmd_generate::GenerateArgs),
    /// Open the interactive viewer: scrub a session, compare ground truth, triangulation, fit
    /// and generators (overlay or split, MPJPE), look through the capture cameras.
    #[command(
        after_help = "Examples:\n  ipet view data                                  # a dataset: session picker\n  ipet view data/sessions/s0001 generated.npz     # compare a generator with the session\n  xvfb-run ipet view data/sessions/s0001 --screenshot-after 60 --screenshot shot.png --exit"
    )]
    View(cmd_view::ViewArgs),
    /// Render figures (layers x frames) and videos without a display: GPU, else Mesa
    /// lavapipe (Vulkan) or GL/EGL.
    #[command(
        after_help = "Examples:\n  ipet render data/sessions/s0001 --frames 0,30,60 --grid layers×frames --out fig.png\n  ipet render data/sessions/s0001 --camera capture:cam03 --frames 120 --out cam03.png\n  ipet render data/sessions/s0001 --focus dog --frames 0,60 --out dog.png          # the dog fills the tile\n  ipet render data/sessions/s0001 --hands-only --frames 0..600:120 --out hands.png\n  ipet render data/sessions/s0001 --video s0001.mp4"
    )]
    Render(cmd_render::RenderArgs),
    /// Dataset statistics (paper Appendix D: bone lengths by breed, their PCA by dog, dog
    /// separation) and capture statistics (detection rates, masked fraction, coverage,
    /// reprojection error) as PNGs, stats.json and stats.md.
    #[command(
        after_help = "Examples:\n  ipet stats data/synth                      # -> data/synth/stats/*.png, stats.json, stats.md\n  ipet stats data/synth --source gt --out figs\n  ipet stats data/sessions/s0001             # one session: its capture statistics"
    )]
    Stats(cmd_stats::StatsArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(cli.command, Cmd::Render(_) | Cmd::View(_)) {
        quiet_wayland_probe();
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// libwayland, which the Vulkan and EGL drivers load while they look for displays, prints
/// `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` when the variable is
/// missing or relative (CI machines, containers, sudo). Rendering needs no Wayland display:
/// point the variable at the temp folder (absolute; no `wayland-0` socket there) for this
/// process, before any thread starts.
fn quiet_wayland_probe() {
    let ok =
        std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_absolute());
    if !ok {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
}

/// The error and its causes as one line: a cause that the message already quotes (errors
/// whose text includes their source, such as `path: os error`) is not repeated.
fn one_line(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for c in e.chain() {
        let c = c.to_string().replace('\n', " ");
        let c = c.trim();
        if c.is_empty() || msg.contains(c) {
            continue;
        }
        if !msg.is_empty() {
            msg.push_str(": ");
        }
        msg.push_str(c);
    }
    msg
}

fn run(cli: Cli) -> Result<()> {
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .context("cannot configure the thread pool")?;
    }
    match cli.command {
        Cmd::Synth(a) => cmd_synth::run(a, cli.quiet, cli.verbose),
        Cmd::Check(a) => cmd_check::run(a, cli.quiet),
        Cmd::Stats(a) => cmd_stats::run(a, cli.quiet),
        Cmd::Sync(a) => cmd_sync::run(a, cli.quiet),
        Cmd::Resample(a) => cmd_resample::run(a, cli.quiet),
        Cmd::Triangulate(a) => cmd_triangulate::run(a, cli.quiet),
        Cmd::Import(a) => cmd_import::run(a, cli.quiet),
        Cmd::Calibrate(c) => cmd_calibrate::run(c, cli.quiet),
        Cmd::Fit(a) => cmd_fit::run(a, cli.quiet),
        Cmd::Generate(a) => cmd_generate::run(a, cli.quiet, cli.verbose, cli.threads),
        Cmd::View(a) => cmd_view::run(a, cli.quiet),
        Cmd::Render(a) => cmd_render::run(a, cli.quiet),
    }
}
