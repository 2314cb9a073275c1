//! Which branch of the robust stage decides the points of a session, and what the trimmed
//! refit costs in accuracy: the robust stage (default parameters) is run twice, once as
//! `ipet triangulate` runs it and once with the pair search for every point whose views
//! disagree with their all-view DLT point (no trimmed refit), and the counts per branch and
//! the MPJPE against `gt/dog.npz` (mm) of both are printed. Run by
//! `scripts/bench_triangulate.sh`; the numbers behind the robust stage's documentation.
//!
//! ```text
//! cargo run --release -p triangulate --example robust_paths -- <session>
//! ```

use ipet_core::npz::NpzIn;
use ipet_core::session::SessionPaths;
use ipet_core::Skeleton;
use std::time::Instant;
use triangulate::pipeline::{error_stats, load_inputs};
use triangulate::robust::{triangulate_clip_traced, RobustParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or("usage: robust_paths <session>")?,
    );
    let skeleton = Skeleton::dog();
    let (_, calib, dets, _) = load_inputs(&dir, &skeleton, true)?;
    let views: Vec<_> = dets.iter().map(|d| d.view()).collect();
    let gt = NpzIn::open(&SessionPaths::new(&dir).gt("dog.npz"))?
        .f32("keypoints", &[None, None, Some(3)])?
        .into_dimensionality::<ndarray::Ix3>()?;
    let p = RobustParams::default();
    for (name, trimmed) in [
        ("with the trimmed refit", true),
        ("pair search only", false),
    ] {
        let t = Instant::now();
        let (track, n) = triangulate_clip_traced(&calib.cameras, &views, &p, trimmed);
        let secs = t.elapsed().as_secs_f64();
        let e = error_stats(&track.points, &gt);
        println!(
            "{name:24} points: {} all views agree, {} trimmed refit, {} pair search; \
             MPJPE {:.3} mm (coverage {:.4}); {:.0} ms",
            n.all_views,
            n.trimmed_refit,
            n.pair_search,
            e.mean_mm,
            e.coverage,
            secs * 1e3
        );
    }
    Ok(())
}
