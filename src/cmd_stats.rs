//! `ipet stats`: dataset statistics (paper Appendix D) and capture statistics as PNGs plus a
//! JSON / Markdown summary (`viewer::stats`).

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct StatsArgs {
    /// A dataset folder (with dataset.toml) or one session folder.
    pub path: PathBuf,
    /// Where the dog's 3-D keypoints come from: auto (triangulated, else fit, else gt), gt,
    /// triangulated or fit.
    #[arg(long, default_value = "auto", value_name = "SOURCE")]
    pub source: String,
    /// Skeleton: dog (default), body, hands, or a skeleton TOML.
    #[arg(long, default_value = "dog")]
    pub skeleton: String,
    /// Output folder (default: <path>/stats).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn run(a: StatsArgs, quiet: bool) -> Result<()> {
    let source = viewer::stats::Source::parse(&a.source)?;
    let bar = crate::progress::bar(quiet, 0, "{msg} [{bar:30}] {pos}/{len} sessions");
    bar.set_message("reading");
    let skel = ipet_core::skeleton::Skeleton::builtin_or_file(&a.skeleton)?;
    let st = viewer::stats::collect(&a.path, source, &skel, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let out = a.out.unwrap_or_else(|| a.path.join("stats"));
    let files = viewer::stats::write(&st, &out)?;
    if !quiet {
        let who = if st.skeleton == "dog" {
            "dogs"
        } else {
            "subjects"
        };
        println!(
            "{} clips, {} {who}, {} breeds; bone-length PCA {:.0} % + {:.0} %; silhouette {}",
            st.clips.len(),
            st.dogs.len(),
            st.breeds.len(),
            100.0 * st.explained[0],
            100.0 * st.explained[1],
            st.silhouette
                .map_or("- (fewer than two dogs)".into(), |v| format!("{v:.2}"))
        );
        if let (Some(m), Some(p)) = (st.reprojection_median_px, st.reprojection_p90_px) {
            println!("reprojection of the points estimated from detections: median {m:.1} px, p90 {p:.1} px");
        }
        for f in files {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}
