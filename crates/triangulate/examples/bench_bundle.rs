//! Bundle adjustment benchmark (the ipet side of `scripts/bench_bundle.sh`).
//!
//! ```text
//! cargo run --release -p triangulate --example bench_bundle -- \
//!     <calibration.toml> <points2d.npz> [--focal] [--k12] [--every K] \
//!     [--loss cauchy:5] [--thresholds 60,30,15,10] [--iters 50] \
//!     [--out refined.toml] [--compare other.toml]...
//! ```
//!
//! Runs [`triangulate::bundle::bundle_adjust`] with the default parameters on every point (or
//! every K-th with `--every`) and prints `key value` lines: the plain-triangulation medians
//! before and after, on all points and on every 10th point, and the wall time. Each
//! `--compare` calibration (e.g. aniposelib's result) is scored with the same
//! [`triangulate::bundle::reprojection_median`].

use ipet_core::npz::NpzIn;
use ipet_core::Calibration;
use ndarray::{s, Array3, Ix3};
use std::path::PathBuf;
use std::time::Instant;
use triangulate::bundle::{
    bundle_adjust, reprojection_median, reprojection_median_per_point, BundleParams, Loss,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut pos = Vec::new();
    let mut params = BundleParams::default();
    let mut every = 1usize;
    let mut out: Option<PathBuf> = None;
    let mut compare = Vec::new();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--focal" => params.refine_focal = true,
            "--k12" => params.refine_k12 = true,
            "--no-relocalise" => params.relocalise = false,
            "--every" => every = args.next().ok_or("--every needs a number")?.parse()?,
            "--iters" => {
                params.max_iterations = args.next().ok_or("--iters needs a number")?.parse()?
            }
            "--thresholds" => {
                params.thresholds_px = args
                    .next()
                    .ok_or("--thresholds needs a list like 60,30,15,10")?
                    .split(',')
                    .map(str::parse)
                    .collect::<Result<_, _>>()?
            }
            "--loss" => {
                let v = args
                    .next()
                    .ok_or("--loss needs huber:S, cauchy:S or soft_l1:S")?;
                let (kind, scale) = v.split_once(':').ok_or("--loss: write e.g. cauchy:5")?;
                let scale: f64 = scale.parse()?;
                params.loss = match kind {
                    "huber" => Loss::Huber(scale),
                    "cauchy" => Loss::Cauchy(scale),
                    "soft_l1" => Loss::SoftL1(scale),
                    _ => return Err(format!("--loss: unknown loss `{kind}`").into()),
                };
            }
            "--out" => out = Some(args.next().ok_or("--out needs a path")?.into()),
            "--compare" => {
                compare.push(PathBuf::from(args.next().ok_or("--compare needs a path")?))
            }
            _ => pos.push(PathBuf::from(a)),
        }
    }
    let [calib_path, npz_path] = pos.as_slice() else {
        return Err("usage: bench_bundle <calibration.toml> <points2d.npz> [options]".into());
    };
    let calib = Calibration::read(calib_path)?;
    let p2d: Array3<f64> = NpzIn::open(npz_path)?
        .read::<f64>("p2d", &[Some(calib.len()), None, Some(2)])?
        .into_dimensionality::<Ix3>()?;
    let sub10 = p2d.slice(s![.., ..;10, ..]);
    let input = p2d.slice(s![.., ..;every, ..]);
    println!("threads {}", rayon::current_num_threads());
    println!("points_all {}", p2d.shape()[1]);
    println!("points_input {}", input.shape()[1]);
    println!("points_sub10 {}", sub10.shape()[1]);
    let t = Instant::now();
    let plain = reprojection_median(&calib, p2d.view());
    println!("plain_median_all_px {plain:.3}");
    println!(
        "plain_median_per_point_all_px {:.3}",
        reprojection_median_per_point(&calib, p2d.view())
    );
    println!("plain_seconds {:.3}", t.elapsed().as_secs_f64());
    println!(
        "plain_median_sub10_px {:.3}",
        reprojection_median(&calib, sub10)
    );
    let t = Instant::now();
    let (refined, rep) = bundle_adjust(&calib, input, &params, &|it, rms| {
        eprintln!("  iteration {it:3}: rms {rms:.3} px");
    })?;
    let secs = t.elapsed().as_secs_f64();
    for (thr, n, med) in &rep.per_round {
        println!("round threshold {thr} px: {n} points, median {med:.3} px");
    }
    println!("ipet_relocalised {:?}", rep.relocalised);
    println!("ipet_iterations {}", rep.iterations);
    println!("ipet_points_used {}", rep.points_used);
    println!("ipet_seconds {secs:.3}");
    println!("ipet_median_input_px {:.3}", rep.median_after_px);
    println!("ipet_mean_input_px {:.3}", rep.mean_after_px);
    println!("ipet_p90_input_px {:.3}", rep.p90_after_px);
    println!(
        "ipet_median_all_px {:.3}",
        reprojection_median(&refined, p2d.view())
    );
    println!(
        "ipet_median_per_point_all_px {:.3}",
        reprojection_median_per_point(&refined, p2d.view())
    );
    println!(
        "ipet_median_sub10_px {:.3}",
        reprojection_median(&refined, sub10)
    );
    for c in &compare {
        let other = Calibration::read(c)?;
        println!(
            "compare {} median_all_px {:.3} median_sub10_px {:.3}",
            c.display(),
            reprojection_median(&other, p2d.view()),
            reprojection_median(&other, sub10)
        );
    }
    if let Some(o) = out {
        std::fs::write(&o, refined.to_toml_string())?;
        println!("wrote {}", o.display());
    }
    Ok(())
}
