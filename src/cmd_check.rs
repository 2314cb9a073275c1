//! `ipet check`: validate session folders against the layout of docs/FORMATS.md.

use anyhow::{bail, Result};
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
    // every session, every problem: a dataset with three broken cameras says so in one run
    let mut problems: Vec<String> = Vec::new();
    let mut bad_sessions = 0usize;
    for s in &sessions {
        let c = match ipet_core::check::check_session_all(s) {
            Ok(c) => c,
            Err(errs) => {
                bad_sessions += 1;
                problems.extend(
                    errs.iter()
                        .map(|e| ipet_core::error::one_line(&e.to_string())),
                );
                continue;
            }
        };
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
    match problems.len() {
        0 => Ok(()),
        1 => bail!("{}", problems[0]),
        n => {
            for p in &problems {
                eprintln!("error: {p}");
            }
            bail!(
                "{n} problems in {bad_sessions} of {} session(s) (each listed above)",
                sessions.len()
            )
        }
    }
}
