//! The refine stage on dogs whose keypoints are soft landmarks (`synth::dog::soft`, the default
//! synthetic dog): never worse than its input, and on rigid dogs most of the gain it always had.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipet_core::npz::NpzIn;
use ipet_core::skeleton::dog;
use ipet_core::Skeleton;
use ndarray::{Array3, Ix3};
use std::path::{Path, PathBuf};
use synth::dog::Softness;
use synth::generate::{write_session, SynthConfig};
use synth::population::{dogs, humans, plan_sessions};
use triangulate::pipeline::{run_session, PipelineParams, Stage};
use triangulate::refine::RefineParams;
use triangulate::track::Track3d;

/// The default non-rigidity with every amplitude times `k`.
fn softer(k: f64) -> Softness {
    let d = Softness::default();
    Softness {
        neck_flex: k * d.neck_flex,
        throat_drop: k * d.throat_drop,
        spine_flex: k * d.spine_flex,
        scapula_slide: k * d.scapula_slide,
        hip_slide: k * d.hip_slide,
        withers_slide: k * d.withers_slide,
        landmark_torso: k * d.landmark_torso,
        landmark_ear: k * d.landmark_ear,
        landmark_head: k * d.landmark_head,
        landmark_knee: k * d.landmark_knee,
        landmark_distal: k * d.landmark_distal,
        ..d
    }
}

/// A world by name: `soft` (the default dog), `soft2` (twice as non-rigid), `rigid`; with
/// `:N`, N cameras (default 12).
fn world(kind: &str) -> (Softness, usize) {
    let (name, cams) = kind.split_once(':').unwrap_or((kind, "12"));
    let soft = match name {
        "rigid" => Softness::rigid(),
        "soft2" => softer(2.0),
        _ => Softness::default(),
    };
    (soft, cams.parse().unwrap())
}

/// Write session `dog + 1` of the plan of `seed` (whose dog is `synth::population::dogs`'s
/// `dog`, 0..13: Pomeranian, Toy Poodle, Corgi, French Bulldog, Beagle, Shiba Inu, Border
/// Collie, Golden Retriever, Labrador, German Shepherd, Bernese, two puppies) into `out`;
/// returns its folder.
fn write(out: &Path, seconds: f64, seed: u64, kind: &str, dog: usize) -> PathBuf {
    let (softness, cameras) = world(kind);
    let cfg = SynthConfig {
        out: out.to_path_buf(),
        sessions: dog + 1,
        seconds,
        seed,
        softness,
        cameras,
        ..SynthConfig::default()
    };
    let plan = plan_sessions(dog + 1, seed).pop().unwrap();
    assert_eq!(plan.dog, dog);
    let (d, h) = (dogs(seed), humans(seed));
    write_session(&cfg, &plan, &d[plan.dog], &h[plan.human]).unwrap();
    out.join("sessions").join(&plan.id)
}

fn session(seconds: f64, seed: u64, kind: &str, dog: usize) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let s = write(dir.path(), seconds, seed, kind, dog);
    (dir, s)
}

fn gt_keypoints(s: &Path) -> Array3<f32> {
    NpzIn::open(&s.join("gt/dog.npz"))
        .unwrap()
        .f32("keypoints", &[None, Some(20), Some(3)])
        .unwrap()
        .into_dimensionality::<Ix3>()
        .unwrap()
}

/// Errors (mm) of one track against ground truth over a set of (frame, joint) entries.
#[derive(Debug, Clone, Copy)]
struct Errs {
    mean: f64,
    p95: f64,
    throat: f64,
}

fn dist(t: &Track3d, gt: &Array3<f32>, f: usize, j: usize) -> f64 {
    (0..3)
        .map(|a| f64::from(t.points[[f, j, a]] - gt[[f, j, a]]).powi(2))
        .sum::<f64>()
        .sqrt()
        * 1e3
}

fn errs(t: &Track3d, gt: &Array3<f32>, entries: &[(usize, usize)]) -> Errs {
    let mut e: Vec<f64> = entries.iter().map(|&(f, j)| dist(t, gt, f, j)).collect();
    let th: Vec<f64> = entries
        .iter()
        .filter(|&&(_, j)| j == dog::THROAT)
        .map(|&(f, j)| dist(t, gt, f, j))
        .collect();
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    e.sort_by(f64::total_cmp);
    Errs {
        mean,
        p95: e[((e.len() - 1) as f64 * 0.95).round() as usize],
        throat: th.iter().sum::<f64>() / th.len().max(1) as f64,
    }
}

/// One session through robust → rts → refine (with `refine` params): the errors of each stage,
/// the robust stage's over its own points, rts and refine over the entries both have.
struct Run {
    robust: Errs,
    rts: Errs,
    refine: Errs,
    /// Fraction of rts's points that refine also has.
    kept: f64,
    /// Seconds of the refine stage.
    seconds: f64,
}

fn run(s: &Path, refine: &RefineParams) -> Run {
    let gt = gt_keypoints(s);
    let sk = Skeleton::dog();
    let mut params = PipelineParams {
        stages: vec![Stage::Robust, Stage::Rts, Stage::Refine],
        ..PipelineParams::default()
    };
    params.refine = refine.clone();
    let full = run_session(s, &sk, &params, Some(&s.join("full.npz"))).unwrap();
    params.stages = vec![Stage::Robust, Stage::Rts];
    let rts = run_session(s, &sk, &params, Some(&s.join("rts.npz")))
        .unwrap()
        .track;
    params.stages = vec![Stage::Robust];
    let robust = run_session(s, &sk, &params, Some(&s.join("robust.npz")))
        .unwrap()
        .track;
    let entries = |t: &Track3d| -> Vec<(usize, usize)> {
        (0..t.frames())
            .flat_map(|f| (0..t.joints()).map(move |j| (f, j)))
            .filter(|&(f, j)| t.has(f, j) && gt[[f, j, 0]].is_finite())
            .collect()
    };
    let e_rts = entries(&rts);
    let common: Vec<(usize, usize)> = e_rts
        .iter()
        .copied()
        .filter(|&(f, j)| full.track.has(f, j))
        .collect();
    Run {
        robust: errs(&robust, &gt, &entries(&robust)),
        rts: errs(&rts, &gt, &common),
        refine: errs(&full.track, &gt, &common),
        kept: common.len() as f64 / e_rts.len().max(1) as f64,
        seconds: full.stages.last().map_or(f64::NAN, |s| s.seconds),
    }
}

/// Today's refine before per-bone rigidity: one weight for every bone and symmetric pair.
fn fixed_prior() -> RefineParams {
    RefineParams::fixed()
}

fn line(name: &str, r: &Run) -> String {
    format!(
        "{name:28} robust {:5.2} / {:5.2} / {:5.2}   rts {:5.2} / {:5.2} / {:5.2}   refine {:5.2} / {:5.2} / {:5.2}   (kept {:.3}, {:.2} s)",
        r.robust.mean, r.robust.p95, r.robust.throat, r.rts.mean, r.rts.p95, r.rts.throat,
        r.refine.mean, r.refine.p95, r.refine.throat, r.kept, r.seconds
    )
}

/// Seeds of the guarantee tests: never used to choose anything in the refine (the defaults
/// were set on seeds 11-14).
/// (seed, dog): Golden Retriever, German Shepherd, Beagle.
const SOFT_SEEDS: [(u64, usize); 3] = [(101, 7), (202, 9), (303, 4)];
/// (seed, dog): Labrador, Bernese.
const RIGID_SEEDS: [(u64, usize); 2] = [(404, 8), (505, 10)];

/// On non-rigid dogs (the default synthetic dog: soft landmarks, neck and spine flexion) the
/// refined track is never worse than its input, the RTS track: mean and p95 MPJPE and the
/// Throat's mean error, over the entries both have, on every seed.
#[test]
fn refine_is_never_worse_than_its_input_on_non_rigid_dogs() {
    for (seed, dog) in SOFT_SEEDS {
        let (_d, s) = session(12.0, seed, "soft", dog);
        let r = run(&s, &RefineParams::default());
        println!("{}", line(&format!("soft seed {seed}"), &r));
        assert!(
            r.kept > 0.999,
            "seed {seed}: refine dropped points ({})",
            r.kept
        );
        assert!(
            r.refine.mean <= r.rts.mean,
            "seed {seed}: mean {:.2} > input {:.2} mm",
            r.refine.mean,
            r.rts.mean
        );
        assert!(
            r.refine.p95 <= r.rts.p95,
            "seed {seed}: p95 {:.2} > input {:.2} mm",
            r.refine.p95,
            r.rts.p95
        );
        assert!(
            r.refine.throat <= r.rts.throat,
            "seed {seed}: Throat {:.2} > input {:.2} mm",
            r.refine.throat,
            r.rts.throat
        );
    }
}

/// On rigid dogs the clip's priors keep (at least) 80 % of the gain of the fixed priors of
/// earlier versions over the RTS input, in mean MPJPE and in the Throat's error, and the p95
/// is no worse than the input's.
#[test]
fn refine_keeps_the_rigid_gain() {
    for (seed, dog) in RIGID_SEEDS {
        let (_d, s) = session(12.0, seed, "rigid", dog);
        let fixed = run(&s, &fixed_prior());
        let r = run(&s, &RefineParams::default());
        println!("{}", line(&format!("rigid seed {seed} fixed"), &fixed));
        println!("{}", line(&format!("rigid seed {seed} clip"), &r));
        let keeps = |input: f64, old: f64, new: f64| new <= input - 0.8 * (input - old).max(0.0);
        assert!(
            keeps(r.rts.mean, fixed.refine.mean, r.refine.mean),
            "seed {seed}: mean {:.2} vs fixed {:.2}, input {:.2} mm",
            r.refine.mean,
            fixed.refine.mean,
            r.rts.mean
        );
        assert!(
            keeps(r.rts.throat, fixed.refine.throat, r.refine.throat),
            "seed {seed}: Throat {:.2} vs fixed {:.2}, input {:.2} mm",
            r.refine.throat,
            fixed.refine.throat,
            r.rts.throat
        );
        assert!(r.refine.p95 <= r.rts.p95, "seed {seed}: p95 {:?}", r.refine);
    }
}

/// Per-joint mean errors (mm) of a track over `entries`.
fn per_joint(t: &Track3d, gt: &Array3<f32>, entries: &[(usize, usize)]) -> Vec<f64> {
    let mut s = vec![(0.0, 0usize); 20];
    for &(f, j) in entries {
        s[j].0 += dist(t, gt, f, j);
        s[j].1 += 1;
    }
    s.iter().map(|&(a, n)| a / n.max(1) as f64).collect()
}

fn env_f(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// Before/after on the sessions named by `IPET_REFINE_SEEDS` (comma separated; default
/// 11,12,13), non-rigid and rigid: `cargo test --release -p triangulate --test refine_nonrigid
/// -- --ignored --nocapture`. Errors in mm: mean / p95 / Throat. `IPET_REFINE_CACHE` (a
/// folder) keeps the generated sessions between runs.
#[test]
#[ignore]
fn before_after_table() {
    let seeds: Vec<u64> = std::env::var("IPET_REFINE_SEEDS")
        .unwrap_or_else(|_| "11,12,13".into())
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    let secs = env_f("IPET_REFINE_SECONDS").unwrap_or(12.0);
    let kinds = std::env::var("IPET_REFINE_KINDS").unwrap_or_else(|_| "soft,rigid".into());
    let dog_list: Vec<usize> = std::env::var("IPET_REFINE_DOGS")
        .unwrap_or_else(|_| "0".into())
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    let cache = std::env::var("IPET_REFINE_CACHE").ok().map(PathBuf::from);
    let mut mine = RefineParams::default();
    if let Some(w) = env_f("IPET_W_SMOOTH") {
        mine.w_smooth = w;
    }
    if let Some(w) = env_f("IPET_W_BONE") {
        mine.w_bone = w;
    }
    if let Some(w) = env_f("IPET_W_SYM") {
        mine.w_sym = w;
    }
    if let Some(w) = env_f("IPET_SMOOTH_SCALE") {
        mine.smooth_scale = w;
    }
    if let Some(w) = env_f("IPET_RIGIDITY_SCALE") {
        mine.rigidity_scale = w;
    }
    if let Some(w) = env_f("IPET_PRIOR_HUBER") {
        mine.prior_huber = w;
    }
    for kind in kinds.split(',') {
        for (&seed, &dog) in seeds
            .iter()
            .flat_map(|s| dog_list.iter().map(move |d| (s, d)))
        {
            let (_d, s) = match &cache {
                Some(c) => {
                    let out = c.join(format!("{kind}-{seed}-{dog}-{secs}"));
                    let s = out.join(format!("sessions/s{:04}", dog + 1));
                    if !s.join("gt/dog.npz").exists() {
                        write(&out, secs, seed, kind, dog);
                    }
                    (None, s)
                }
                None => {
                    let (d, s) = session(secs, seed, kind, dog);
                    (Some(d), s)
                }
            };
            let a = run(&s, &fixed_prior());
            let b = run(&s, &mine);
            println!("{}", line(&format!("{kind} {seed} dog {dog} fixed"), &a));
            println!("{}", line(&format!("{kind} {seed} dog {dog} clip"), &b));
            if std::env::var("IPET_REFINE_PRIORS").is_ok() {
                print_priors(&s, &mine);
            }
            if let Some(reps) = env_f("IPET_REFINE_TIMING") {
                let t = |p: &RefineParams| time_refine(&s, p, reps as usize);
                println!(
                    "  refine alone, fastest of {reps}: fixed {:.3} s, clip {:.3} s",
                    t(&fixed_prior()),
                    t(&mine)
                );
            }
            if std::env::var("IPET_REFINE_JOINTS").is_ok() {
                let gt = gt_keypoints(&s);
                let load = |n: &str| {
                    let mut z = NpzIn::open(&s.join(n)).unwrap();
                    let p = z
                        .f32("points", &[None, Some(20), Some(3)])
                        .unwrap()
                        .into_dimensionality::<Ix3>()
                        .unwrap();
                    let mut t = Track3d::empty(p.shape()[0], 20, 0);
                    t.points = p;
                    t
                };
                let (rts, full) = (load("rts.npz"), load("full.npz"));
                let common: Vec<(usize, usize)> = (0..rts.frames())
                    .flat_map(|f| (0..20).map(move |j| (f, j)))
                    .filter(|&(f, j)| rts.has(f, j) && full.has(f, j))
                    .collect();
                let a = per_joint(&rts, &gt, &common);
                let b = per_joint(&full, &gt, &common);
                for j in 0..20 {
                    println!(
                        "    {:10} rts {:6.2}  refine {:6.2}",
                        ipet_core::skeleton::DOG_JOINTS[j],
                        a[j],
                        b[j]
                    );
                }
            }
        }
    }
}

/// The track of a `triangulate` npz.
fn load_track(p: &Path) -> Track3d {
    let mut z = NpzIn::open(p).unwrap();
    let points = z
        .f32("points", &[None, Some(20), Some(3)])
        .unwrap()
        .into_dimensionality::<Ix3>()
        .unwrap();
    let f = points.shape()[0];
    let used: ndarray::Array3<u8> = z
        .read::<u8>("used", &[Some(f), Some(20), None])
        .unwrap()
        .into_dimensionality()
        .unwrap();
    let mut t = Track3d::empty(f, 20, used.shape()[2]);
    t.used = used;
    t.points = points;
    let two = |z: &mut NpzIn, k: &str| {
        z.f32(k, &[Some(f), Some(20)])
            .unwrap()
            .into_dimensionality::<ndarray::Ix2>()
            .unwrap()
    };
    t.error = two(&mut z, "error");
    t.score = two(&mut z, "score");
    t.variance = two(&mut z, "variance");
    t.n_views = z
        .read::<u8>("n_views", &[Some(f), Some(20)])
        .unwrap()
        .into_dimensionality()
        .unwrap();
    t.source = z
        .read::<u8>("source", &[Some(f), Some(20)])
        .unwrap()
        .into_dimensionality()
        .unwrap();
    t
}

/// The fastest of `reps` refines (s) of session `s`'s RTS track (`rts.npz` of [`run`]).
fn time_refine(s: &Path, params: &RefineParams, reps: usize) -> f64 {
    let sk = Skeleton::dog();
    let (info, calib, dets, _) = triangulate::pipeline::load_inputs(s, &sk, true).unwrap();
    let init = load_track(&s.join("rts.npz"));
    let views: Vec<_> = dets.iter().map(|d| d.view()).collect();
    let input = triangulate::refine::RefineInput {
        cameras: &calib.cameras,
        observations: &views,
        skeleton: &sk,
        init: &init,
        fps: info.fps,
    };
    let params = RefineParams {
        polish_init: false,
        ..params.clone()
    };
    (0..reps.max(1))
        .map(|_| {
            let t = std::time::Instant::now();
            let r = triangulate::refine::refine(&input, &params);
            assert!(r.track.frames() > 0);
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// What the refine estimates from session `s`'s RTS track (`rts.npz` of [`run`]).
fn print_priors(s: &Path, params: &RefineParams) {
    let sk = Skeleton::dog();
    let (info, calib, dets, _) = triangulate::pipeline::load_inputs(s, &sk, true).unwrap();
    let init = load_track(&s.join("rts.npz"));
    let views: Vec<_> = dets.iter().map(|d| d.view()).collect();
    let input = triangulate::refine::RefineInput {
        cameras: &calib.cameras,
        observations: &views,
        skeleton: &sk,
        init: &init,
        fps: info.fps,
    };
    let r = triangulate::refine::refine(
        &input,
        &RefineParams {
            polish_init: false,
            ..params.clone()
        },
    );
    let p = &r.priors;
    println!("  noise {:.2} px", p.noise_px);
    for j in 0..20 {
        println!(
            "  {:10} q {:7.2} m2/s3 (lag {})  w_smooth {:7.3}",
            ipet_core::skeleton::DOG_JOINTS[j],
            p.motion_q[j],
            p.motion_lag[j],
            p.w_smooth[j]
        );
    }
    let name = |j: usize| ipet_core::skeleton::DOG_JOINTS[j];
    for b in p.bones.iter().chain(&p.pairs) {
        println!(
            "  {:9}-{:9} {:9}-{:9} target {:7.1} mm  nat {:5.2}  noise {:5.2} mm  w {:9.3e}  huber {:5.2} mm  ({} frames)",
            name(b.child),
            name(b.parent),
            name(b.mirror_child),
            name(b.mirror_parent),
            b.target * 1e3,
            b.sigma_natural * 1e3,
            b.sigma_noise * 1e3,
            b.weight,
            b.huber * 1e3,
            b.frames
        );
    }
}
