//! `ipet check`: validate session folders against the layout of docs/FORMATS.md.

use anyhow::Result;
use clap::Args;
use ipet_core::session::DatasetInfo;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CheckArgs {
    /// Session folders, or dataset folders containing dataset.toml.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
}

pub fn run(a: CheckArgs, quiet: bool) -> Result<()> {
    let mut sessions = Vec::new();
    for p in &a.paths {
        let ds = p.join("dataset.toml");
        if ds.exists() {
            let info = DatasetInfo::read(&ds)?;
            for s in info.sessions {
                sessions.push(p.join("sessions").join(s.id));
            }
        } else {
            sessions.push(p.clone());
        }
    }
    for s in &sessions {
        let c = ipet_core::check::check_session(s)?;
        if !quiet {
            let n = c.cameras.len() as f64;
            let mean = |g: usize| {
                100.0 * c.cameras.iter().map(|x| x.detected[g]).sum::<f64>() / n.max(1.0)
            };
            println!(
                "ok {}: {} frames at {} fps, {} cameras (detected dog {:.1}%, body {:.1}%, hands {:.1}%), {} command{}, audio {}",
                s.display(),
                c.info.frames,
                c.info.fps,
                c.cameras.len(),
                mean(0),
                mean(1),
                mean(2),
                c.info.commands.len(),
                if c.info.commands.len() == 1 { "" } else { "s" },
                c.audio_seconds.map(|x| format!("{x:.2} s")).unwrap_or_else(|| "none".into())
            );
        }
    }
    Ok(())
}
