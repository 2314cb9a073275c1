//! Tests of the refine stage: bone lengths, chunking, the reprojection model, the priors from
//! the clip, and refinement of simulated dog sessions (12 cameras, 2 px noise; the default,
//! non-rigid synthetic dog unless said otherwise) against ground truth.

use super::data_model::DataModel;
use super::views::Sel;
use super::*;
use ipet_core::session::Category;
use ipet_core::{Camera, Skeleton};
use nalgebra::{Matrix3, Vector2};
use ndarray::{Array3, ArrayView3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use synth::dog::Softness;

const FPS: f64 = 60.0;

fn gauss(sigma: f64) -> Normal<f64> {
    Normal::new(0.0, sigma).unwrap_or_else(|_| unreachable!())
}

/// 12 GoPro-like cameras around a 6 m square, alternately 1.0 m and 2.2 m high, looking at
/// the middle of the floor.
fn rig() -> Vec<Camera> {
    let k = Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1150.0, 539.5, 0.0, 0.0, 1.0);
    let corners = [(-3.0, -3.0), (3.0, -3.0), (3.0, 3.0), (-3.0, 3.0)];
    (0..12)
        .map(|i| {
            let side = i / 3;
            let s = (i % 3) as f64 / 3.0 + 1.0 / 6.0;
            let (a, b) = (corners[side], corners[(side + 1) % 4]);
            let c = Vector3::new(
                a.0 + (b.0 - a.0) * s,
                a.1 + (b.1 - a.1) * s,
                if i % 2 == 0 { 1.0 } else { 2.2 },
            );
            Camera::look_at(
                format!("cam{:02}", i + 1),
                [1920, 1080],
                k,
                [-0.12, 0.05, 0.0, 0.0, -0.01],
                c,
                Vector3::new(0.0, 0.0, 0.3),
                Vector3::z(),
            )
        })
        .collect()
}

/// A simulated dog (synth), its 2D observations with 2 px noise in all cameras (NaN outside
/// the image), and a noisy init (ground truth + 2 cm per coordinate).
struct Scene {
    cams: Vec<Camera>,
    gt: Array3<f64>,
    obs: Vec<Array3<f32>>,
    init: Track3d,
}

fn scene(frames: usize, seed: u64) -> Scene {
    scene_with(frames, seed, &Softness::default())
}

/// [`scene`] with the dog's non-rigidity `soft` (the default dog is non-rigid).
fn scene_with(frames: usize, seed: u64, soft: &Softness) -> Scene {
    let dogs = synth::population::dogs(1);
    let dog = &dogs[6];
    let humans = synth::population::humans(1);
    let script = synth::plan::draw_script(Category::FreeForm, dog, &humans[0], FPS, frames, seed);
    let sim = synth::dog::simulate_dog_with(&script, dog, Vector2::new(0.3, -0.2), 0.4, seed, soft);
    let j_n = 20;
    let gt = sim.keypoints.mapv(|v| v as f64);
    let cams = rig();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0b5);
    let px = gauss(2.0);
    let obs: Vec<Array3<f32>> = cams
        .iter()
        .map(|cam| {
            let mut o = Array3::from_elem((frames, j_n, 3), f32::NAN);
            for f in 0..frames {
                for j in 0..j_n {
                    let x = Vector3::new(gt[[f, j, 0]], gt[[f, j, 1]], gt[[f, j, 2]]);
                    if let Some(p) = cam.project(&x) {
                        let p = p + Vector2::new(px.sample(&mut rng), px.sample(&mut rng));
                        if cam.in_image(&p) {
                            o[[f, j, 0]] = p.x as f32;
                            o[[f, j, 1]] = p.y as f32;
                            o[[f, j, 2]] = rng.random_range(0.6..1.0);
                        }
                    }
                }
            }
            o
        })
        .collect();
    let cm = gauss(0.02);
    let mut init = Track3d::empty(frames, j_n, cams.len());
    for f in 0..frames {
        for j in 0..j_n {
            for a in 0..3 {
                init.points[[f, j, a]] = (gt[[f, j, a]] + cm.sample(&mut rng)) as f32;
            }
            let mut n = 0;
            for (c, o) in obs.iter().enumerate() {
                if o[[f, j, 0]].is_finite() {
                    init.used[[f, j, c]] = 1;
                    n += 1;
                }
            }
            init.n_views[[f, j]] = n;
            init.score[[f, j]] = 0.8;
            init.error[[f, j]] = 2.0;
            init.variance[[f, j]] = 4e-4;
        }
    }
    Scene {
        cams,
        gt,
        obs,
        init,
    }
}

fn run(s: &Scene, init: &Track3d, obs: &[Array3<f32>], params: &RefineParams) -> Refined {
    let views: Vec<ArrayView3<f32>> = obs.iter().map(|o| o.view()).collect();
    let sk = Skeleton::dog();
    let input = RefineInput {
        cameras: &s.cams,
        observations: &views,
        skeleton: &sk,
        init,
        fps: FPS,
    };
    validate_input(&input).unwrap();
    refine(&input, params)
}

fn dist(t: &Track3d, gt: &Array3<f64>, f: usize, j: usize) -> f64 {
    (0..3)
        .map(|a| (t.points[[f, j, a]] as f64 - gt[[f, j, a]]).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn mpjpe(t: &Track3d, gt: &Array3<f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0);
    for f in 0..t.frames() {
        for j in 0..t.joints() {
            s += dist(t, gt, f, j);
            n += 1;
        }
    }
    s / n as f64
}

fn bone_len(t: &Track3d, f: usize, c: usize, p: usize) -> f64 {
    (0..3)
        .map(|a| (t.points[[f, c, a]] - t.points[[f, p, a]]) as f64)
        .map(|d| d * d)
        .sum::<f64>()
        .sqrt()
}

/// Mean over bones of the standard deviation over time of the bone's length (m).
fn bone_std(t: &Track3d) -> f64 {
    let bones = Skeleton::dog().bones();
    let mut s = 0.0;
    for &(c, p) in &bones {
        let l: Vec<f64> = (0..t.frames()).map(|f| bone_len(t, f, c, p)).collect();
        let m = l.iter().sum::<f64>() / l.len() as f64;
        s += (l.iter().map(|v| (v - m).powi(2)).sum::<f64>() / l.len() as f64).sqrt();
    }
    s / bones.len() as f64
}

/// Mean over frames and symmetric bone pairs of |left length − right length| (m).
fn sym_diff(t: &Track3d) -> f64 {
    let sk = Skeleton::dog();
    let pairs = sk.symmetric_bones();
    let mut s = 0.0;
    for f in 0..t.frames() {
        for &(l, r) in &pairs {
            let (pl, pr) = (sk.parents[l].unwrap_or(l), sk.parents[r].unwrap_or(r));
            s += (bone_len(t, f, l, pl) - bone_len(t, f, r, pr)).abs();
        }
    }
    s / (t.frames() * pairs.len()) as f64
}

#[test]
fn bone_lengths_are_medians_averaged_over_symmetric_pairs() {
    let sk = Skeleton::dog();
    let mut t = Track3d::empty(5, 20, 1);
    for f in 0..5 {
        for j in 0..20 {
            for a in 0..3 {
                t.points[[f, j, a]] = 0.0;
            }
        }
        // L_F_Knee (8) above Throat (5) by 0.1, 0.1, 0.1, 0.1, 0.9 (outlier) m: median 0.1.
        t.points[[f, 8, 2]] = if f == 4 { 0.9 } else { 0.1 };
        // R_F_Knee (9): 0.2 m, seen in 2 frames only.
        if f < 2 {
            t.points[[f, 9, 2]] = 0.2;
        } else {
            t.points[[f, 9, 0]] = f32::NAN;
        }
        // R_B_Elbow (15) never seen; L_B_Elbow (14) 0.3 m below L_B_Knee (10).
        t.points[[f, 15, 1]] = f32::NAN;
        t.points[[f, 14, 2]] = -0.3;
    }
    let l = estimate_bone_lengths(&t, &sk);
    assert_eq!(l[7], 0.0); // Withers is the root
    assert!(
        (l[8] - (5.0 * 0.1 + 2.0 * 0.2) / 7.0).abs() < 1e-6,
        "{}",
        l[8]
    );
    assert_eq!(l[8], l[9]);
    assert!((l[14] - 0.3).abs() < 1e-6 && (l[15] - 0.3).abs() < 1e-6);
    // L_B_Paw (18) at 0 is 0.3 m from L_B_Elbow; R_B_Paw's bone is never observed (its
    // parent is missing) and takes its mirror's length.
    assert!((l[18] - 0.3).abs() < 1e-6 && l[19] == l[18]);
    assert!(l[6].abs() < 1e-9);
    // A joint without any data: NaN.
    let e = estimate_bone_lengths(&Track3d::empty(3, 20, 1), &sk);
    assert!(e[8].is_nan() && e[7] == 0.0);
}

#[test]
fn chunk_ranges_cover_the_clip_with_overlaps() {
    assert_eq!(chunk_ranges(0, 120, 20), Vec::<Range<usize>>::new());
    assert_eq!(chunk_ranges(100, 120, 20), vec![0..100]);
    assert_eq!(chunk_ranges(100, 0, 20), vec![0..100]);
    let r = chunk_ranges(600, 120, 20);
    assert_eq!(
        r,
        vec![0..120, 100..220, 200..320, 300..420, 400..520, 480..600]
    );
    for w in r.windows(2) {
        assert!(w[0].end >= w[1].start + 20);
    }
    let r = chunk_ranges(1000, 50, 40); // overlap clamped to 25
    assert_eq!(r[1], 25..75);
    assert_eq!(r.last(), Some(&(950..1000)));
}

#[test]
fn data_model_matches_the_reprojection_energy_near_its_start() {
    // The solver replaces each point's reprojection term by its Gauss–Newton model at the
    // start; over the few millimetres refine moves a point the model must agree with the
    // projected energy (least squares: exactly up to the projection's curvature).
    let cams = rig();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = gauss(2.0);
    for _ in 0..50 {
        let x = Vector3::new(
            rng.random_range(-1.5..1.5),
            rng.random_range(-1.5..1.5),
            rng.random_range(0.0..0.8),
        );
        let sel: Vec<Sel> = cams
            .iter()
            .enumerate()
            .filter_map(|(c, cam)| {
                let p = cam.project(&x)?;
                let n = Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                Some(Sel {
                    cam: c,
                    uv: p + n,
                    score: rng.random_range(0.5..1.0),
                })
            })
            .collect();
        let exact = |y: &Vector3<f64>| -> f64 {
            sel.iter()
                .map(|s| {
                    s.score * (cams[s.cam].project(y).unwrap_or_default() - s.uv).norm_squared()
                })
                .sum()
        };
        let m = DataModel::new(&cams, &sel, x, 1.0, f64::INFINITY);
        assert!((m.eval(&x).0 - exact(&x)).abs() < 1e-9 * exact(&x).max(1.0));
        for _ in 0..10 {
            let d = Vector3::new(
                rng.random_range(-0.005..0.005),
                rng.random_range(-0.005..0.005),
                rng.random_range(-0.005..0.005),
            );
            let y = x + d;
            let (model, grad) = m.eval(&y);
            // 5 mm moves the projections by ~2 px; the Gauss–Newton model drops only the
            // residual times the projection's curvature (~1e-3 px): under 0.01 px² a view.
            // 5 mm moves the projections by ~2 px (an energy change of px² per view); the
            // Gauss–Newton model only drops the residual times the projection's curvature
            // (~1e-2 px at 2 m): under 0.02 px² a view.
            let err = (model - exact(&y)).abs();
            assert!(
                err < 0.02 * sel.len() as f64,
                "model {model} exact {} ({} views)",
                exact(&y),
                sel.len()
            );
            // The half-gradient `g + H δ` against central differences of the model.
            for a in 0..3 {
                let mut e = Vector3::zeros();
                e[a] = 1e-6;
                let num = (m.eval(&(y + e)).0 - m.eval(&(y - e)).0) / 4e-6;
                assert!((num - grad[a]).abs() < 1e-4 * grad.norm().max(1.0));
            }
        }
    }
}

/// The ground truth as a track.
fn gt_track(s: &Scene) -> Track3d {
    let mut t = s.init.clone();
    t.points = s.gt.mapv(|v| v as f32);
    t
}

#[test]
fn refine_improves_noisy_init_bones_and_symmetry() {
    let s = scene(600, 21);
    let r = run(&s, &s.init, &s.obs, &RefineParams::default());
    let (e0, e1) = (mpjpe(&s.init, &s.gt), mpjpe(&r.track, &s.gt));
    let (b0, b1) = (bone_std(&s.init), bone_std(&r.track));
    let (d0, d1) = (sym_diff(&s.init), sym_diff(&r.track));
    let g = gt_track(&s);
    println!(
        "ground truth (non-rigid dog): bone-length std {:.2} mm, left/right difference {:.2} mm",
        bone_std(&g) * 1e3,
        sym_diff(&g) * 1e3
    );
    println!(
        "MPJPE init {:.2} mm -> refined {:.2} mm",
        e0 * 1e3,
        e1 * 1e3
    );
    println!(
        "bone-length std init {:.2} mm -> refined {:.2} mm",
        b0 * 1e3,
        b1 * 1e3
    );
    println!(
        "left/right difference init {:.2} mm -> refined {:.2} mm",
        d0 * 1e3,
        d1 * 1e3
    );
    assert!(e1 < 0.6 * e0, "{e1} vs {e0}");
    assert!(b1 < 0.5 * b0, "{b1} vs {b0}");
    assert!(d1 < 0.5 * d0, "{d1} vs {d0}");
    // Reprojection error after refinement is about the 2 px noise (mean norm ~2.5 px).
    let err = r.track.error.iter().map(|&v| v as f64).sum::<f64>() / r.track.error.len() as f64;
    println!("mean reprojection error {err:.2} px");
    assert!(err > 1.0 && err < 3.5, "{err}");
    assert_eq!(r.track.n_views, s.init.n_views);
    assert_eq!(r.track.used, s.init.used);
    // Bone lengths come back symmetric and close to the simulated ones.
    let sk = Skeleton::dog();
    for (l, rr) in sk.symmetric_bones() {
        assert_eq!(r.bone_lengths[l], r.bone_lengths[rr]);
    }
    assert_eq!(r.bone_lengths[7], 0.0);
}

#[test]
fn refine_chunk_seams_show_no_jump() {
    let s = scene(600, 5);
    let params = RefineParams::default();
    let r = run(&s, &s.init, &s.obs, &params);
    let whole = run(
        &s,
        &s.init,
        &s.obs,
        &RefineParams {
            chunk: 0,
            ..params.clone()
        },
    );
    // Error of the finite-difference acceleration vs ground truth, max over joints, per frame.
    let acc_err = |t: &Track3d, f: usize| -> f64 {
        (0..t.joints())
            .map(|j| {
                (0..3)
                    .map(|a| {
                        let x = |g: usize| t.points[[g, j, a]] as f64 - s.gt[[g, j, a]];
                        (x(f + 1) - 2.0 * x(f) + x(f - 1)).powi(2)
                    })
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(0.0, f64::max)
    };
    let ranges = chunk_ranges(600, params.chunk, params.overlap);
    let mut seam = vec![false; 600];
    for (k, rg) in ranges.iter().enumerate() {
        for f in [rg.start, rg.end] {
            if (k > 0 && f == rg.start) || (k + 1 < ranges.len() && f == rg.end) {
                seam[f.saturating_sub(2)..(f + 3).min(600)].fill(true);
            }
        }
    }
    let (mut max_seam, mut max_else): (f64, f64) = (0.0, 0.0);
    for (f, &at_seam) in seam.iter().enumerate().take(599).skip(1) {
        let e = acc_err(&r.track, f);
        if at_seam {
            max_seam = max_seam.max(e);
        } else {
            max_else = max_else.max(e);
        }
    }
    let mut max_diff: f64 = 0.0;
    for f in 0..600 {
        for j in 0..20 {
            for a in 0..3 {
                max_diff = max_diff
                    .max((r.track.points[[f, j, a]] - whole.track.points[[f, j, a]]).abs() as f64);
            }
        }
    }
    println!(
        "second-difference error: max at seams {:.2} mm, elsewhere {:.2} mm; chunked vs whole max {:.3} mm",
        max_seam * 1e3,
        max_else * 1e3,
        max_diff * 1e3
    );
    assert!(max_seam <= 1.2 * max_else, "{max_seam} vs {max_else}");
    assert!(max_diff < 2e-3, "{max_diff}");
    assert!(mpjpe(&r.track, &s.gt) < 0.6 * mpjpe(&s.init, &s.gt));
}

#[test]
fn refine_fills_missing_points() {
    let s = scene(600, 9);
    let mut init = s.init.clone();
    let mut obs = s.obs.clone();
    let mut holes: Vec<(usize, usize)> = Vec::new();
    let mut clear = |init: &mut Track3d, f: usize, j: usize| {
        for a in 0..3 {
            init.points[[f, j, a]] = f32::NAN;
        }
        init.variance[[f, j]] = f32::NAN;
        init.error[[f, j]] = f32::NAN;
        init.n_views[[f, j]] = 0;
        for c in 0..12 {
            init.used[[f, j, c]] = 0;
        }
        holes.push((f, j));
    };
    // A left front paw missing for 12 frames, seen by one camera only.
    for f in 100..112 {
        clear(&mut init, f, 16);
        for o in obs.iter_mut().skip(1) {
            o[[f, 16, 0]] = f32::NAN;
        }
    }
    // The nose missing for 4 frames and seen by no camera.
    for f in 300..304 {
        clear(&mut init, f, 4);
        for o in obs.iter_mut() {
            o[[f, 4, 0]] = f32::NAN;
        }
    }
    // The withers (root) missing at the clip's end for 6 frames, all views present.
    for f in 594..600 {
        clear(&mut init, f, 7);
    }
    // 2% of the points at random (all views present).
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    for f in 0..600 {
        for j in 0..20 {
            if init.has(f, j) && rng.random_bool(0.02) {
                clear(&mut init, f, j);
            }
        }
    }
    // With the default (strong) smoothness prior, fast-moving joints whose views were
    // dropped are pulled toward the interpolation: the mean stays small.
    let d = run(&s, &init, &obs, &RefineParams::default());
    let mean_default = holes
        .iter()
        .map(|&(f, j)| dist(&d.track, &s.gt, f, j))
        .sum::<f64>()
        / holes.len() as f64;
    assert!(
        mean_default < 0.008,
        "default params: mean hole error {mean_default}"
    );
    // With a weak prior the views place every hole.
    let weak = RefineParams {
        w_smooth: 0.2,
        ..RefineParams::default()
    };
    let r = run(&s, &init, &obs, &weak);
    let mut max_err: f64 = 0.0;
    let mut sum = 0.0;
    for &(f, j) in &holes {
        assert!(r.track.has(f, j), "({f}, {j}) not filled");
        let e = dist(&r.track, &s.gt, f, j);
        max_err = max_err.max(e);
        sum += e;
    }
    let e_paw = (100..112)
        .map(|f| dist(&r.track, &s.gt, f, 16))
        .fold(0.0, f64::max);
    let e_nose = (300..304)
        .map(|f| dist(&r.track, &s.gt, f, 4))
        .fold(0.0, f64::max);
    println!(
        "{} filled points: mean error {:.2} mm, max {:.2} mm (one-view paw max {:.2} mm, no-view nose max {:.2} mm)",
        holes.len(),
        sum / holes.len() as f64 * 1e3,
        max_err * 1e3,
        e_paw * 1e3,
        e_nose * 1e3
    );
    assert!(max_err < 0.03, "{max_err}");
    assert!(r.track.error[[302, 4]].is_nan());
    assert_eq!(r.track.n_views[[302, 4]], 0);
}

#[test]
fn refine_leaves_unsupported_frames_nan() {
    // Frames with no data at all, far from any, stay NaN; near ones are filled.
    let s = scene(200, 4);
    let mut init = s.init.clone();
    let mut obs = s.obs.clone();
    for f in 0..80 {
        for j in 0..20 {
            for a in 0..3 {
                init.points[[f, j, a]] = f32::NAN;
            }
            for o in obs.iter_mut() {
                o[[f, j, 0]] = f32::NAN;
            }
        }
    }
    let r = run(&s, &init, &obs, &RefineParams::default());
    for f in 0..80 {
        for j in 0..20 {
            assert!(!r.track.has(f, j), "({f}, {j})");
        }
    }
    for f in 80..200 {
        for j in 0..20 {
            assert!(r.track.has(f, j));
        }
    }
}

#[test]
fn clip_priors_find_the_noise_the_motion_and_which_bones_flex() {
    use ipet_core::skeleton::dog;
    let sk = Skeleton::dog();
    let prior_of = |r: &Refined, c: usize| *r.priors.bones.iter().find(|b| b.child == c).unwrap();
    let distal = [
        dog::L_F_ELBOW,
        dog::R_F_ELBOW,
        dog::L_B_ELBOW,
        dog::R_B_ELBOW,
        dog::L_F_PAW,
        dog::R_F_PAW,
        dog::L_B_PAW,
        dog::R_B_PAW,
    ];
    for (name, soft) in [("soft", Softness::default()), ("rigid", Softness::rigid())] {
        let s = scene_with(600, 21, &soft);
        let r = run(&s, &s.init, &s.obs, &RefineParams::default());
        let p = &r.priors;
        // The scene's detections have 2 px noise per axis and scores uniform in 0.6..1: the
        // score-weighted residual `s r²` has the lower quartile of 0.8 · (2 px)² χ²₂ nearly.
        println!("{name}: pixel noise {:.2} px", p.noise_px);
        assert!(p.noise_px > 1.5 && p.noise_px < 2.2, "{}", p.noise_px);
        assert_eq!(p.bones.len(), sk.bones().len());
        assert_eq!(p.pairs.len(), sk.symmetric_bones().len());
        for b in &p.bones {
            println!(
                "  {:>9}: L {:6.1} mm, natural {:5.2} mm, noise {:4.2} mm, w {:.2e}",
                ipet_core::skeleton::DOG_JOINTS[b.child],
                b.target * 1e3,
                b.sigma_natural * 1e3,
                b.sigma_noise * 1e3,
                b.weight
            );
            // The noise model: a bone's noise is that of its two ends, a few mm at 12 views.
            assert!(b.sigma_noise > 5e-4 && b.sigma_noise < 5e-3, "{b:?}");
            assert!(b.weight > 0.0 && b.huber > 0.0);
        }
        let neck = prior_of(&r, dog::THROAT);
        let worst_distal = distal
            .iter()
            .map(|&c| prior_of(&r, c).sigma_natural)
            .fold(0.0, f64::max);
        if name == "soft" {
            // The flexing neck is found soft, the distal limb segments near-rigid.
            assert!(
                neck.sigma_natural > 3.0 * worst_distal.max(1e-3),
                "neck {neck:?}, distal {worst_distal}"
            );
            assert!(neck.weight < 0.5 * prior_of(&r, dog::L_F_PAW).weight);
        } else {
            assert!(neck.sigma_natural < 2e-3, "{neck:?}");
            assert!(
                p.bones.iter().all(|b| b.sigma_natural < 2.5e-3),
                "{:?}",
                p.bones
            );
        }
        // (The MAD of 600 lengths has ~7 % sampling error, so a rigid bone's natural spread
        // reads up to ~1.5 mm against 3 mm of noise.)
        assert!(worst_distal < 2e-3, "{name}: distal {worst_distal}");
        // Motion: the swinging paws move more than the withers; weights follow.
        let q = |j: usize| p.motion_q[j];
        println!(
            "  q: withers {:.2}, throat {:.2}, paws {:.2} {:.2} {:.2} {:.2} m²/s³",
            q(dog::WITHERS),
            q(dog::THROAT),
            q(dog::L_F_PAW),
            q(dog::R_F_PAW),
            q(dog::L_B_PAW),
            q(dog::R_B_PAW)
        );
        for paw in [dog::L_F_PAW, dog::R_F_PAW, dog::L_B_PAW, dog::R_B_PAW] {
            assert!(q(paw) > q(dog::WITHERS), "{name}: paw {paw} q {}", q(paw));
            assert!(p.w_smooth[paw] < p.w_smooth[dog::WITHERS]);
            assert!(p.motion_lag[paw] >= 1);
        }
    }
}

#[test]
fn fixed_weights_give_the_fixed_priors() {
    let s = scene(200, 3);
    let r = run(&s, &s.init, &s.obs, &RefineParams::fixed());
    let p = &r.priors;
    assert!(p.noise_px.is_nan());
    assert!(p.w_smooth.iter().all(|&w| w == 10.0));
    assert!(p.motion_q.iter().all(|q| q.is_nan()));
    let sk = Skeleton::dog();
    assert_eq!(p.bones.len(), sk.bones().len());
    for b in &p.bones {
        assert_eq!((b.weight, b.huber), (1e5, f64::INFINITY));
        assert_eq!(b.frames, 0);
    }
    // Symmetric targets: left and right bones share their length.
    for (l, rr) in sk.symmetric_bones() {
        let t = |c: usize| p.bones.iter().find(|b| b.child == c).unwrap().target;
        assert_eq!(t(l), t(rr));
    }
    for q in &p.pairs {
        assert_eq!((q.weight, q.target, q.huber), (2e4, 0.0, f64::INFINITY));
    }
    // One fixed term, the others from the clip.
    let mixed = run(
        &s,
        &s.init,
        &s.obs,
        &RefineParams {
            w_bone: 3e4,
            ..RefineParams::default()
        },
    );
    assert!(mixed.priors.noise_px.is_finite());
    assert!(mixed.priors.bones.iter().all(|b| b.weight == 3e4));
    assert!(mixed.priors.pairs.iter().all(|b| b.frames > 0));
    assert!(mixed
        .priors
        .w_smooth
        .iter()
        .all(|w| w.is_finite() && *w > 0.0));
}

#[test]
fn refine_on_a_rigid_dog_holds_its_bones() {
    let s = scene_with(600, 21, &Softness::rigid());
    let g = gt_track(&s);
    assert!(bone_std(&g) < 1e-4);
    for (name, params) in [
        ("clip", RefineParams::default()),
        ("fixed", RefineParams::fixed()),
    ] {
        let r = run(&s, &s.init, &s.obs, &params);
        let (e1, b1, d1) = (
            mpjpe(&r.track, &s.gt),
            bone_std(&r.track),
            sym_diff(&r.track),
        );
        println!(
            "rigid dog, {name} priors: MPJPE {:.2} mm, bone-length std {:.2} mm, left/right {:.2} mm",
            e1 * 1e3,
            b1 * 1e3,
            d1 * 1e3
        );
        assert!(
            e1 < 0.005 && b1 < 0.002 && d1 < 0.0015,
            "{name}: {e1} {b1} {d1}"
        );
    }
}
