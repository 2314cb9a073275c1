//! Per-stage timing of the default pipeline (robust → rts → refine) on one session, repeated
//! in one process so that run-to-run noise can be separated from real changes: prints each
//! stage's minimum and median over the repetitions and the final MPJPE when `gt/` exists.
//! Used while optimising; `scripts/bench_triangulate.sh` is the benchmark against aniposelib.
//!
//! ```text
//! cargo run --release -p triangulate --example stage_timing -- <session> [reps] [threads]
//! ```

use ipet_core::npz::NpzIn;
use ipet_core::session::SessionPaths;
use ipet_core::Skeleton;
use std::time::Instant;
use triangulate::pipeline::{error_stats, load_inputs, PipelineParams};
use triangulate::refine::{refine, RefineInput, RefineParams};
use triangulate::robust::triangulate_clip;
use triangulate::rts::rts_smooth;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = std::path::PathBuf::from(
        args.next()
            .ok_or("usage: stage_timing <session> [reps] [threads]")?,
    );
    let reps: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(15);
    let threads: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(2);
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()?;
    let skeleton = Skeleton::dog();
    let (info, calib, dets, _) = load_inputs(&dir, &skeleton, true)?;
    let views: Vec<_> = dets.iter().map(|d| d.view()).collect();
    let p = PipelineParams::default();
    let mut times = vec![Vec::new(); 3];
    let mut last = None;
    for _ in 0..reps {
        let t = Instant::now();
        let rob = triangulate_clip(&calib.cameras, &views, &p.robust);
        times[0].push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let sm = rts_smooth(&rob, info.fps, &p.rts);
        times[1].push(t.elapsed().as_secs_f64());
        let local: Vec<_> = dets.iter().map(|d| d.view()).collect();
        let t = Instant::now();
        let input = RefineInput {
            cameras: &calib.cameras,
            observations: &local,
            skeleton: &skeleton,
            init: &sm,
            fps: info.fps,
        };
        let out = refine(
            &input,
            &RefineParams {
                polish_init: false,
                ..p.refine.clone()
            },
        );
        times[2].push(t.elapsed().as_secs_f64());
        last = Some(out.track);
    }
    let mut total: Vec<f64> = (0..reps)
        .map(|i| times.iter().map(|t| t[i]).sum())
        .collect();
    for (name, t) in ["robust", "rts", "refine"]
        .iter()
        .zip(times.iter_mut())
        .chain([(&"total", &mut total)])
    {
        t.sort_by(f64::total_cmp);
        println!(
            "{name:8} min {:7.2} ms  median {:7.2} ms",
            t[0] * 1e3,
            t[t.len() / 2] * 1e3
        );
    }
    let gt_path = SessionPaths::new(&dir).gt("dog.npz");
    if let (Some(track), true) = (last, gt_path.exists()) {
        let gt = NpzIn::open(&gt_path)?.f32("keypoints", &[None, None, Some(3)])?;
        let gt = gt.into_dimensionality::<ndarray::Ix3>()?;
        let e = error_stats(&track.points, &gt);
        println!(
            "mpjpe    mean {:.3} mm  median {:.3}  p95 {:.3}",
            e.mean_mm, e.median_mm, e.p95_mm
        );
    }
    Ok(())
}
