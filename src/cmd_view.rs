//! `ipet view`: the interactive viewer window.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use viewer::app::{self, ViewOptions};
use viewer::data::LoadOptions;

#[derive(Args, Debug)]
pub struct ViewArgs {
    /// Session folders, dataset folders, keypoint / fit / generated .npz, .glb files.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Layers to keep, comma separated name prefixes (gt, triangulated, fit, gen).
    #[arg(long)]
    pub layers: Option<String>,
    /// Session of a dataset folder to open first (default: the first).
    #[arg(long)]
    pub session: Option<String>,
    /// Start playing.
    #[arg(long)]
    pub play: bool,
    /// Take an in-app screenshot after N drawn frames (plays one timeline frame per drawn
    /// frame until then).
    #[arg(long, value_name = "N")]
    pub screenshot_after: Option<usize>,
    /// Where to write the screenshot (PNG).
    #[arg(long, value_name = "PNG")]
    pub screenshot: Option<PathBuf>,
    /// Quit after the screenshot; prints the frame times.
    #[arg(long)]
    pub exit: bool,
    /// Window size in logical pixels (WIDTHxHEIGHT); default: the last one used.
    #[arg(long)]
    pub window: Option<String>,
    /// Animation of a glTF input to play, by name (default: its first; e.g. Fox.glb's Walk).
    #[arg(long)]
    pub animation: Option<String>,
}

pub fn run(a: ViewArgs, quiet: bool) -> Result<()> {
    let window = match &a.window {
        Some(s) => {
            let [w, h] = viewer::figure::parse_size(s)
                .map_err(|e| anyhow::anyhow!(e.to_string().replace("--size", "--window")))?;
            Some([w as f32, h as f32])
        }
        None => None,
    };
    let want_shot = a.screenshot.is_some();
    if a.exit && a.screenshot_after.is_none() {
        anyhow::bail!("--exit needs --screenshot-after N (when to quit)");
    }
    let r = app::run(ViewOptions {
        inputs: a.inputs,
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
            session: a.session,
            animation: a.animation,
        },
        play: a.play,
        screenshot_after: a.screenshot_after,
        screenshot: a.screenshot,
        exit: a.exit,
        window,
    })?;
    if !quiet && a.exit {
        println!("adapter: {}", r.adapter);
        println!(
            "drew {} frames; interactive frame time median {:.2} ms, p90 {:.2} ms",
            r.frames_drawn, r.frame_ms_median, r.frame_ms_p90
        );
        if let Some(p) = &r.screenshot {
            println!("wrote {}", p.display());
        }
    }
    if want_shot && r.screenshot.is_none() {
        anyhow::bail!("the viewer closed before the screenshot was taken");
    }
    Ok(())
}
