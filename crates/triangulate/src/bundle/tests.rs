//! Tests of bundle adjustment on simulated rigs: Jacobians, losses, recovery of perturbed and
//! grossly wrong cameras, bad input.

use super::*;
use crate::dlt::tests::ring;
use ndarray::Array3;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

fn test_camera() -> Camera {
    Camera::look_at(
        "c",
        [1920, 1080],
        Matrix3::new(1150.0, 0.3, 959.5, 0.0, 1140.0, 539.5, 0.0, 0.0, 1.0),
        [-0.12, 0.05, 0.0008, -0.0005, -0.01],
        Vector3::new(4.0, -3.0, 1.2),
        Vector3::new(0.0, 0.0, 0.5),
        Vector3::z(),
    )
}

#[test]
fn bundle_jacobians_match_finite_differences() {
    let cam = test_camera();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for (focal, k12) in [(false, false), (true, false), (false, true), (true, true)] {
        let n = camera_param_count(focal, k12);
        for _ in 0..20 {
            let x = Vector3::new(
                rng.random_range(-1.5..1.5),
                rng.random_range(-1.5..1.5),
                rng.random_range(0.0..1.5),
            );
            let ProjectionJacobians {
                px,
                d_camera: jc,
                d_point: jp,
            } = projection_jacobians(&cam, &x, focal, k12).unwrap();
            assert!((px - cam.project(&x).unwrap()).norm() < 1e-9);
            let (_, jp_ref) = cam.project_with_jacobian(&x).unwrap();
            assert!((jp - jp_ref).norm() < 1e-9 * (1.0 + jp_ref.norm()));
            for p in 0..n {
                // Step sizes suited to each parameter's unit.
                let h = match p {
                    0..=2 => 1e-7,
                    3..=5 => 1e-7,
                    _ if focal && p == 6 => 1e-4,
                    _ => 1e-7,
                };
                let mut d = vec![0.0; n];
                d[p] = h;
                let mut cp = cam.clone();
                apply_camera_update(&mut cp, &d, focal, k12);
                d[p] = -h;
                let mut cm = cam.clone();
                apply_camera_update(&mut cm, &d, focal, k12);
                let fd = (cp.project(&x).unwrap() - cm.project(&x).unwrap()) / (2.0 * h);
                let an = jc.column(p);
                assert!(
                    (fd - an).norm() < 1e-5 * (1.0 + an.norm()),
                    "layout ({focal}, {k12}) parameter {p}: fd {fd} analytic {an}"
                );
            }
        }
    }
}

#[test]
fn bundle_loss_weights_are_cost_derivatives() {
    for loss in [Loss::Huber(3.0), Loss::Cauchy(3.0), Loss::SoftL1(3.0)] {
        for e in [0.5_f64, 2.0, 2.9, 3.1, 10.0, 100.0] {
            let e2 = e * e;
            let h = 1e-6 * e2;
            let fd = (loss.evaluate(e2 + h).0 - loss.evaluate(e2 - h).0) / (2.0 * h);
            let (c, w) = loss.evaluate(e2);
            assert!((fd - w).abs() < 1e-6, "{loss:?} at {e}: {fd} vs {w}");
            // Quadratic near zero.
            assert!((loss.evaluate(1e-6).0 - 1e-6).abs() < 1e-9);
            assert!(c <= e2 + 1e-12);
        }
    }
}

/// Observations of `pts` by `cams` with noise, at most `max_views` random views per point;
/// a fraction of the observations is replaced by a random pixel.
fn observations(
    cams: &[Camera],
    pts: &[Vector3<f64>],
    sigma: f64,
    max_views: usize,
    outliers: f64,
    seed: u64,
) -> Array3<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma).unwrap();
    let mut p2d = Array3::from_elem((cams.len(), pts.len(), 2), f64::NAN);
    for (i, x) in pts.iter().enumerate() {
        let mut vis: Vec<usize> = (0..cams.len())
            .filter(|&c| cams[c].project(x).is_some_and(|p| cams[c].in_image(&p)))
            .collect();
        // Random subset of views.
        for a in (1..vis.len()).rev() {
            vis.swap(a, rng.random_range(0..=a));
        }
        let k = rng.random_range(2..=max_views.max(2));
        vis.truncate(k);
        for &c in &vis {
            let mut p = cams[c].project(x).unwrap();
            if rng.random::<f64>() < outliers {
                p = Vector2::new(rng.random_range(0.0..1920.0), rng.random_range(0.0..1080.0));
            } else {
                p += Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
            }
            p2d[[c, i, 0]] = p.x;
            p2d[[c, i, 1]] = p.y;
        }
    }
    p2d
}

fn random_points(n: usize, seed: u64) -> Vec<Vector3<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            Vector3::new(
                rng.random_range(-1.5..1.5),
                rng.random_range(-1.5..1.5),
                rng.random_range(0.0..1.5),
            )
        })
        .collect()
}

fn perturb(cams: &[Camera], seed: u64, skip_first: bool) -> Vec<Camera> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let deg = std::f64::consts::PI / 180.0;
    cams.iter()
        .enumerate()
        .map(|(j, c)| {
            let mut c = c.clone();
            if !(skip_first && j == 0) {
                let w = Vector3::new(
                    rng.random_range(-2.0..2.0) * deg,
                    rng.random_range(-2.0..2.0) * deg,
                    rng.random_range(-2.0..2.0) * deg,
                );
                let dt = Vector3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                );
                let centre = c.center() + dt;
                let r = rodrigues(&w) * c.rotation();
                c.set_extrinsics(rodrigues_inv(&r), -(r * centre));
            }
            c
        })
        .collect()
}

fn calibration(cams: Vec<Camera>) -> Calibration {
    Calibration {
        cameras: cams,
        metadata: toml::Table::new(),
    }
}

/// Camera centre errors (m) after the similarity that best aligns `got` to `truth`.
fn aligned_centre_errors(got: &[Camera], truth: &[Camera]) -> Vec<f64> {
    let a: Vec<Vector3<f64>> = got.iter().map(Camera::center).collect();
    let b: Vec<Vector3<f64>> = truth.iter().map(Camera::center).collect();
    let (s, q, t) = similarity(&a, &b).unwrap();
    a.iter()
        .zip(&b)
        .map(|(x, y)| (s * q * x + t - y).norm())
        .collect()
}

#[test]
fn bundle_recovers_a_perturbed_rig() {
    let truth = ring(12);
    let pts = random_points(6000, 21);
    let sigma = 0.5;
    let p2d = observations(&truth, &pts, sigma, 4, 0.05, 22);
    let start = perturb(&truth, 23, true);
    let calib0 = calibration(start.clone());
    let true_median = reprojection_median(&calibration(truth.clone()), p2d.view());
    let plain = reprojection_median(&calib0, p2d.view());
    assert!(plain > 5.0 * true_median, "perturbation too small: {plain}");
    let params = BundleParams {
        loss: Loss::Cauchy(2.0),
        thresholds_px: vec![100.0, 30.0, 5.0],
        ..Default::default()
    };
    let (out, rep) = bundle_adjust(&calib0, p2d.view(), &params, &|_, _| {}).unwrap();
    println!("{rep:?}; true median {true_median}");
    assert!((rep.median_before_px - plain).abs() < 1e-9);
    // As good as the true calibration, and near the noise level.
    assert!(rep.median_after_px < 1.05 * true_median + 0.02, "{rep:?}");
    assert!(rep.median_after_px < 1.5 * sigma);
    // Gauge: camera 0 is kept, and the distance between cameras 0 and 1.
    assert!((out.cameras[0].rvec - start[0].rvec).norm() < 1e-12);
    assert!((out.cameras[0].tvec - start[0].tvec).norm() < 1e-12);
    let d = |c: &[Camera]| (c[1].center() - c[0].center()).norm();
    assert!((d(&out.cameras) - d(&start)).abs() < 1e-9);
    // Centres within 1 cm of the truth once the gauge is aligned.
    let errs = aligned_centre_errors(&out.cameras, &truth);
    let worst = errs.iter().copied().fold(0.0, f64::max);
    assert!(worst < 0.01, "centre errors {errs:?}");
    // Rotations within 0.05 degrees.
    let a: Vec<Vector3<f64>> = out.cameras.iter().map(Camera::center).collect();
    let b: Vec<Vector3<f64>> = truth.iter().map(Camera::center).collect();
    let (_, q, _) = similarity(&a, &b).unwrap();
    for (g, t) in out.cameras.iter().zip(&truth) {
        let r = g.rotation() * q.transpose() * t.rotation().transpose();
        let ang = rodrigues_inv(&r).norm().to_degrees();
        assert!(ang < 0.05, "{} off by {ang} deg", g.name);
    }
}

#[test]
fn bundle_refines_focal_and_distortion_without_fixed_camera() {
    let truth = ring(12);
    let pts = random_points(8000, 31);
    let sigma = 0.5;
    let p2d = observations(&truth, &pts, sigma, 5, 0.0, 32);
    let mut start = perturb(&truth, 33, false);
    for (j, c) in start.iter_mut().enumerate() {
        let g = 1.0 + if j % 2 == 0 { 0.02 } else { -0.02 };
        c.k[(0, 0)] *= g;
        c.k[(1, 1)] *= g;
        c.dist[0] += 0.02;
    }
    let calib0 = calibration(start.clone());
    let true_median = reprojection_median(&calibration(truth.clone()), p2d.view());
    let params = BundleParams {
        refine_focal: true,
        refine_k12: true,
        fix_first_camera: false,
        loss: Loss::Huber(2.0),
        thresholds_px: vec![100.0, 10.0],
        ..Default::default()
    };
    let (out, rep) = bundle_adjust(&calib0, p2d.view(), &params, &|_, _| {}).unwrap();
    println!("{rep:?}; true median {true_median}");
    assert!(rep.median_after_px < 1.05 * true_median + 0.02, "{rep:?}");
    for (g, t) in out.cameras.iter().zip(&truth) {
        let rel = (g.k[(0, 0)] / t.k[(0, 0)] - 1.0).abs();
        assert!(rel < 0.003, "{}: focal off by {rel}", g.name);
        assert!((g.k[(1, 1)] / g.k[(0, 0)] - 1.0).abs() < 1e-12);
        assert!(
            (g.dist[0] - t.dist[0]).abs() < 0.01,
            "{}: k1 {}",
            g.name,
            g.dist[0]
        );
    }
    let errs = aligned_centre_errors(&out.cameras, &truth);
    let worst = errs.iter().copied().fold(0.0, f64::max);
    assert!(worst < 0.01, "centre errors {errs:?}");
    // Gauge without a fixed camera: the centroid of the centres is kept.
    let centroid =
        |c: &[Camera]| c.iter().map(Camera::center).sum::<Vector3<f64>>() / c.len() as f64;
    assert!((centroid(&out.cameras) - centroid(&start)).norm() < 1e-9);
}

#[test]
fn bundle_relocalises_a_grossly_wrong_camera() {
    let truth = ring(12);
    let pts = random_points(8000, 41);
    let sigma = 0.5;
    let p2d = observations(&truth, &pts, sigma, 4, 0.05, 42);
    let mut start = perturb(&truth, 43, true);
    // Camera 7: turned by 60 degrees and moved by half a metre.
    let c = &start[7];
    let r = rodrigues(
        &Vector3::new(0.6, -0.7, 0.5)
            .normalize()
            .scale(60f64.to_radians()),
    ) * c.rotation();
    let centre = c.center() + Vector3::new(0.3, -0.3, 0.25);
    start[7].set_extrinsics(rodrigues_inv(&r), -(r * centre));
    let calib0 = calibration(start);
    let true_median = reprojection_median(&calibration(truth.clone()), p2d.view());
    let params = BundleParams::default();
    let (out, rep) = bundle_adjust(&calib0, p2d.view(), &params, &|_, _| {}).unwrap();
    println!("{rep:?}; true median {true_median}");
    assert_eq!(rep.relocalised, vec!["cam07".to_string()]);
    assert!(rep.median_after_px < 1.05 * true_median + 0.02, "{rep:?}");
    let errs = aligned_centre_errors(&out.cameras, &truth);
    let worst = errs.iter().copied().fold(0.0, f64::max);
    assert!(worst < 0.01, "centre errors {errs:?}");
    // Without re-localisation the camera stays lost.
    let params = BundleParams {
        relocalise: false,
        ..BundleParams::default()
    };
    let (out, rep) = bundle_adjust(&calib0, p2d.view(), &params, &|_, _| {}).unwrap();
    assert!(rep.relocalised.is_empty());
    assert!(rep.median_after_px > 1.3 * true_median, "{rep:?}");
    assert!(aligned_centre_errors(&out.cameras, &truth)[7] > 0.1);
}

#[test]
fn bundle_rejects_bad_input() {
    let cams = ring(3);
    let calib = calibration(cams);
    let p2d = Array3::<f64>::from_elem((2, 10, 2), f64::NAN);
    assert!(bundle_adjust(&calib, p2d.view(), &BundleParams::default(), &|_, _| {}).is_err());
    assert!(reprojection_median(&calib, p2d.view()).is_nan());
    let p2d = Array3::<f64>::from_elem((3, 10, 2), f64::NAN);
    assert!(bundle_adjust(&calib, p2d.view(), &BundleParams::default(), &|_, _| {}).is_err());
}

#[test]
fn bundle_quantiles() {
    let mut v = vec![5.0, 1.0, 3.0, 2.0, 4.0];
    assert_eq!(median_of(&mut v), 3.0);
    let mut v = vec![4.0, 1.0, 3.0, 2.0];
    assert_eq!(median_of(&mut v), 2.5);
    let mut v: Vec<f64> = (0..=10).map(f64::from).collect();
    assert!((quantile_of(&mut v, 0.9) - 9.0).abs() < 1e-12);
    assert!(median_of(&mut []).is_nan());
}
