//! `ipet fit`: fit a body model to a session's 3D keypoints; write params npz, glTF, BVH.

use anyhow::{bail, Context, Result};
use clap::Args;
use ipet_core::Skeleton;
use smal_fit::bvh::{BvhOptions, BvhUp};
use smal_fit::pipeline::{self, InputSpec, SessionFitParams};
use std::path::PathBuf;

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
    #[arg(long, default_value_t = 1.0, value_parser = crate::args::non_negative_f64)]
    pub temporal_weight: f64,
    /// Weight of the Gaussian pose prior.
    #[arg(long, default_value_t = 1.0, value_parser = crate::args::non_negative_f64)]
    pub prior_weight: f64,
    /// Keep the model's keypoints where they are: no per-clip landmark offsets (by default
    /// each keypoint gets a constant offset on its joint, the median of its residual).
    #[arg(long)]
    pub no_landmark_offsets: bool,
    /// Also fit the 2D detections of every camera (keypoints2d/ + calibration.toml).
    #[arg(long)]
    pub use_2d: bool,
    /// Frames per second when the session has no session.toml.
    #[arg(long, default_value_t = 60.0, value_parser = crate::args::fps_f64)]
    pub fps: f64,
    /// Up axis of the exported BVH: z (ipet's; Blender: import with Up = Z, Forward = X) or y
    /// (forward -z: what Blender's and MotionBuilder's BVH importers assume).
    #[arg(long, value_enum, default_value_t = BvhUpArg::Z)]
    pub bvh_up: BvhUpArg,
    /// Length unit of the exported BVH: m or cm (MotionBuilder).
    #[arg(long, value_enum, default_value_t = BvhUnitArg::M)]
    pub bvh_units: BvhUnitArg,
    /// Write the model as a SMAL/SMPL-schema npz here and exit (e.g. for the PyTorch reference).
    #[arg(long, value_name = "FILE.npz")]
    pub export_model: Option<PathBuf>,
}

/// `--bvh-up`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BvhUpArg {
    Z,
    Y,
}

/// `--bvh-units`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BvhUnitArg {
    M,
    Cm,
}

pub fn run(a: FitArgs, quiet: bool) -> Result<()> {
    let sk = match a.skeleton.as_str() {
        "dog" | "body" => Skeleton::builtin(&a.skeleton).context("skeleton")?,
        other => bail!("--skeleton {other}: ipet fit supports dog and body"),
    };
    let model = pipeline::load_model(&a.model, &sk, a.keypoint_map.as_deref())?;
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
    let input = pipeline::read_input(&a.session, &sk, &InputSpec::parse(&a.input))?;
    let params = SessionFitParams {
        out: a.out.clone(),
        canonical_frame: a.canonical_frame,
        fit_shape_per_frame: a.fit_shape_per_frame,
        no_vertices: a.no_vertices,
        temporal_weight: a.temporal_weight,
        prior_weight: a.prior_weight,
        use_2d: a.use_2d,
        landmark_offsets: !a.no_landmark_offsets,
        fps: a.fps,
        bvh: BvhOptions {
            up: match a.bvh_up {
                BvhUpArg::Z => BvhUp::Z,
                BvhUpArg::Y => BvhUp::Y,
            },
            scale: match a.bvh_units {
                BvhUnitArg::M => 1.0,
                BvhUnitArg::Cm => 100.0,
            },
        },
    };
    let bar = crate::progress::bar(
        quiet,
        input.points.shape()[0] as u64,
        "fit {bar:40} {pos}/{len} frames {per_sec} eta {eta}",
    );
    let fit = pipeline::fit_session(&a.session, &sk, &model, &input, &params, &|n| {
        bar.inc(n as u64)
    })?;
    bar.finish_and_clear();
    println!(
        "fit {}: {} frames, model {} ({} joints, {} vertices), canonical frame {}, {:.2} s ({:.0} frames/s)",
        a.session.display(),
        fit.frames,
        model.name,
        model.num_joints(),
        model.num_vertices(),
        fit.result.canonical_frame,
        fit.seconds,
        fit.frames as f64 / fit.seconds.max(1e-9)
    );
    println!(
        "  keypoint error to the input  {:.1} mm (mean over frames)",
        1000.0 * fit.error
    );
    if let Some(g) = &fit.gt {
        // the ratio is undefined when the input is the ground truth itself (--input gt)
        let ratio = if g.input > 1e-9 {
            format!("ratio {:.2}", g.fit / g.input)
        } else {
            "the input is the ground truth".to_string()
        };
        println!(
            "  against gt/: input {:.1} mm, fitted model keypoints {:.1} mm ({ratio})",
            1000.0 * g.input,
            1000.0 * g.fit,
        );
        if let Some((bone, torso)) = g.angles {
            println!("  joint angles vs gt: bone directions {bone:.1} deg, torso orientation {torso:.1} deg");
        }
    }
    let [npz, glb, bvh, rep] = &fit.outputs;
    println!(
        "  wrote {}, {}, {}, {}",
        npz.display(),
        glb.display(),
        bvh.display(),
        rep.display()
    );
    Ok(())
}
