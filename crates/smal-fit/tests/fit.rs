//! Fitting accuracy on a synthetic session, the 2D term, BVH export, and bad input.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use ipet_core::npz::NpzIn;
use ndarray::{Array2, Array3, Ix3};
use smal_fit::fit::{dog_angle_errors, fit_keypoints, FitOptions, PosePrior, Views2d};
use smal_fit::{builtin, bvh, rot};
use std::path::Path;
use std::sync::OnceLock;

/// One synthetic session (4 cameras, 6 s at 60 fps), generated once per test binary.
fn session() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let cfg = synth::generate::SynthConfig {
            out: dir.path().to_path_buf(),
            sessions: 1,
            seconds: 6.0,
            seed: 3,
            cameras: 4,
            ..Default::default()
        };
        synth::generate::generate_dataset(&cfg, &|_| {}).unwrap();
        dir
    })
    .path()
}

fn gt() -> (Array3<f32>, Array3<f32>) {
    let p = session().join("sessions/s0001/gt/dog.npz");
    let mut z = NpzIn::open(&p).unwrap();
    let kp = z.f32("keypoints", &[None, Some(20), Some(3)]).unwrap();
    let rot = z.f32("rotations", &[None, Some(20), Some(3)]).unwrap();
    (
        kp.into_dimensionality::<Ix3>().unwrap(),
        rot.into_dimensionality::<Ix3>().unwrap(),
    )
}

/// Deterministic pseudo-Gaussian noise.
fn noise(i: usize) -> f32 {
    let mut x = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xABCD;
    let mut s = 0.0;
    for _ in 0..4 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        s += (x % 10_000) as f32 / 10_000.0 - 0.5;
    }
    s * (12.0f32).sqrt() / 2.0
}

#[test]
fn fit_to_noisy_keypoints_is_within_bounds_of_the_input_error() {
    let (gt, rots) = gt();
    let f = gt.shape()[0];
    // "Triangulated" input: 1 cm noise, 5% missing keypoints, one all-NaN frame.
    let mut y = gt.clone();
    let mut w = Array2::<f32>::from_elem((f, 20), 0.9);
    for fi in 0..f {
        for k in 0..20 {
            if (fi * 20 + k) % 20 == 7 && fi % 3 == 0 {
                for c in 0..3 {
                    y[[fi, k, c]] = f32::NAN;
                }
                w[[fi, k]] = 0.0;
                continue;
            }
            for c in 0..3 {
                y[[fi, k, c]] += 0.01 * noise((fi * 20 + k) * 3 + c);
            }
        }
    }
    for k in 0..20 {
        for c in 0..3 {
            y[[100, k, c]] = f32::NAN;
        }
    }
    let model = builtin::dog();
    let res = fit_keypoints(&model, y.view(), w.view(), &FitOptions::default()).unwrap();
    assert_eq!(res.poses.len(), f);
    assert!(res.error[100].is_nan());
    let mut in_err = (0.0, 0);
    let mut fit_err = (0.0, 0);
    for fi in 0..f {
        for k in 0..20 {
            let g = nalgebra::Vector3::from_fn(|c, _| gt[[fi, k, c]] as f64);
            let p = nalgebra::Vector3::from_fn(|c, _| y[[fi, k, c]] as f64);
            if p.iter().all(|x| x.is_finite()) {
                in_err.0 += (p - g).norm();
                in_err.1 += 1;
            }
            fit_err.0 += (res.keypoints[fi][k] - g).norm();
            fit_err.1 += 1;
        }
    }
    let in_err = in_err.0 / in_err.1 as f64;
    let fit_err = fit_err.0 / fit_err.1 as f64;
    // Against the input it started from, and against the ground truth.
    let to_input: f64 = res.error.iter().filter(|e| e.is_finite()).sum::<f64>()
        / res.error.iter().filter(|e| e.is_finite()).count() as f64;
    assert!(
        to_input <= 1.5 * in_err,
        "fit-to-input {to_input} vs input error {in_err}"
    );
    assert!(
        fit_err <= 1.5 * in_err,
        "fit vs gt {fit_err} m, input vs gt {in_err} m"
    );
    let s = model.shaped(&res.betas);
    let roots: Vec<_> = res
        .poses
        .iter()
        .zip(&res.trans)
        .map(|(p, t)| model.pose(&s, p, t).rw[0])
        .collect();
    let (bone, torso) = dog_angle_errors(&res.keypoints, &roots, gt.view(), rots.view());
    // The noisy input's own bone directions (1 cm on bones of 3-20 cm) are much worse.
    let input_kp: Vec<Vec<nalgebra::Vector3<f64>>> = (0..f)
        .map(|fi| {
            (0..20)
                .map(|k| nalgebra::Vector3::from_fn(|c, _| y[[fi, k, c]] as f64))
                .collect()
        })
        .collect();
    let (bone_in, _) = dog_angle_errors(&input_kp, &roots, gt.view(), rots.view());
    assert!(
        bone < 0.6 * bone_in,
        "bone direction error {bone} deg, input {bone_in} deg"
    );
    assert!(bone < 8.0, "bone direction error {bone} deg");
    assert!(torso < 6.0, "torso orientation error {torso} deg");
    // A prior learnt from the fit is usable for a second pass.
    let prior = PosePrior::learn(&res.poses, 1e-3).unwrap();
    let opts = FitOptions {
        prior: Some(prior),
        betas: Some(res.betas.clone()),
        ..FitOptions::default()
    };
    let res2 = fit_keypoints(&model, y.view(), w.view(), &opts).unwrap();
    let e2: f64 = res2.error.iter().filter(|e| e.is_finite()).sum::<f64>()
        / res2.error.iter().filter(|e| e.is_finite()).count() as f64;
    assert!(e2 <= 1.5 * in_err, "with learnt prior {e2}");
}

#[test]
fn two_d_term_fits_keypoints_missing_in_3d() {
    let (gt, _) = gt();
    let f = 60;
    let dir = session().join("sessions/s0001");
    let calib = ipet_core::Calibration::read(&dir.join("calibration.toml")).unwrap();
    // 3D input has only the torso and head; the legs come from perfect 2D projections.
    let mut y = gt.slice(ndarray::s![0..f, .., ..]).to_owned();
    let mut w = Array2::<f32>::from_elem((f, 20), 1.0);
    for fi in 0..f {
        for k in 8..20 {
            for c in 0..3 {
                y[[fi, k, c]] = f32::NAN;
            }
            w[[fi, k]] = 0.0;
        }
    }
    let detections: Vec<Array3<f32>> = calib
        .cameras
        .iter()
        .map(|cam| {
            Array3::from_shape_fn((f, 20, 3), |(fi, k, c)| {
                let p = nalgebra::Vector3::from_fn(|a, _| gt[[fi, k, a]] as f64);
                match cam.project(&p) {
                    Some(px) if c < 2 => px[c] as f32,
                    Some(_) => 1.0,
                    None => f32::NAN,
                }
            })
        })
        .collect();
    let model = builtin::dog();
    let mean_leg_err = |res: &smal_fit::FitResult| {
        let mut s = 0.0;
        for fi in 0..f {
            for k in 8..20 {
                let g = nalgebra::Vector3::from_fn(|c, _| gt[[fi, k, c]] as f64);
                s += (res.keypoints[fi][k] - g).norm();
            }
        }
        s / (f * 12) as f64
    };
    let without = fit_keypoints(&model, y.view(), w.view(), &FitOptions::default()).unwrap();
    let opts = FitOptions {
        views: Some(Views2d {
            cameras: calib.cameras.clone(),
            detections,
        }),
        ..FitOptions::default()
    };
    let with = fit_keypoints(&model, y.view(), w.view(), &opts).unwrap();
    let (a, b) = (mean_leg_err(&without), mean_leg_err(&with));
    assert!(b < 0.02, "legs from 2D: {b} m");
    assert!(b < 0.5 * a, "2D term {b} m vs 3D only {a} m");
}

#[test]
fn bvh_reproduces_the_joint_positions() {
    let model = builtin::dog();
    let nj = model.num_joints();
    let poses: Vec<Vec<nalgebra::Vector3<f64>>> = (0..3)
        .map(|i| {
            (0..nj)
                .map(|j| nalgebra::Vector3::new(0.2 * (i + j) as f64 % 0.7, -0.3, 0.25))
                .collect()
        })
        .collect();
    let trans = vec![nalgebra::Vector3::new(1.0, 2.0, 0.0); 3];
    let betas = vec![0.3; model.num_betas];
    let text = bvh::bvh_string(&model, &betas, &poses, &trans, 60.0);
    assert!(text.contains("Frame Time: 0.01666667"));
    // Parse the offsets and motion lines back and run FK with Rz Ry Rx.
    let s = model.shaped(&betas);
    for (fi, pos) in bvh_positions(&text, &model).iter().enumerate() {
        let posed = model.pose(&s, &poses[fi], &trans[fi]);
        for j in 0..nj {
            assert!((pos[j] - posed.o[j]).norm() < 1e-4, "frame {fi} joint {j}");
        }
    }
}

#[test]
fn bad_input_gives_clear_errors() {
    let model = builtin::dog();
    let nan = Array3::<f32>::from_elem((10, 20, 3), f32::NAN);
    let w = Array2::<f32>::from_elem((10, 20), 1.0);
    let e = fit_keypoints(&model, nan.view(), w.view(), &FitOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("all 10 frames have fewer than 3 finite keypoints"),
        "{e}"
    );
    let one = Array3::<f32>::zeros((1, 20, 3));
    let e = fit_keypoints(
        &model,
        one.view(),
        Array2::<f32>::ones((1, 20)).view(),
        &FitOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("shorter than the temporal window"), "{e}");
    let wrong = Array3::<f32>::zeros((5, 24, 3));
    let e = fit_keypoints(
        &model,
        wrong.view(),
        Array2::<f32>::ones((5, 24)).view(),
        &FitOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("predicts 20 keypoints"), "{e}");
    // Model files: weights not summing to 1, inconsistent shapes.
    let mut m = builtin::dog();
    for e in m.weights[5].iter_mut() {
        e.1 *= 0.5;
    }
    let e = m.validate("dog.npz").unwrap_err().to_string();
    assert!(
        e.starts_with("dog.npz: skinning weights of vertex 5 sum to"),
        "{e}"
    );
    let mut m = builtin::dog();
    m.shapedirs.pop();
    let e = m.validate("dog.npz").unwrap_err().to_string();
    assert!(e.contains("shapedirs hold"), "{e}");
    let mut m = builtin::dog();
    m.keypoints[3] = smal_fit::KeypointSource::Joint(99);
    let e = m.validate("dog.npz").unwrap_err().to_string();
    assert!(e.contains("keypoint R_EarBase maps to joint 99"), "{e}");
}

#[test]
fn procedural_human_fits_the_synthetic_smpl_joints() {
    let p = session().join("sessions/s0001/gt/human.npz");
    let joints = NpzIn::open(&p)
        .unwrap()
        .f32("joints", &[None, Some(24), Some(3)])
        .unwrap()
        .into_dimensionality::<Ix3>()
        .unwrap();
    let joints = joints.slice(ndarray::s![0..120, .., ..]).to_owned();
    let w = Array2::<f32>::ones((120, 24));
    let model = builtin::human();
    let res = fit_keypoints(&model, joints.view(), w.view(), &FitOptions::default()).unwrap();
    let mean = res.error.iter().sum::<f64>() / res.error.len() as f64;
    // Noise-free joints; the residual is the proportion mismatch of the 4-beta shape space.
    assert!(mean < 0.015, "human joint error {mean} m");
}

/// Joint positions of a BVH text by forward kinematics (Rz Ry Rx, the channel order written).
fn bvh_positions(
    text: &str,
    model: &smal_fit::model::LbsModel,
) -> Vec<Vec<nalgebra::Vector3<f64>>> {
    let nj = model.num_joints();
    let order = bvh::dfs_order(model);
    let offsets: Vec<nalgebra::Vector3<f64>> = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("OFFSET "))
        .map(|o| {
            let v: Vec<f64> = o.split_whitespace().map(|x| x.parse().unwrap()).collect();
            nalgebra::Vector3::new(v[0], v[1], v[2])
        })
        .collect();
    let mut joint_offsets = vec![nalgebra::Vector3::zeros(); nj];
    let mut it = offsets.iter();
    for &j in &order {
        joint_offsets[j] = *it.next().unwrap();
        if !(0..nj).any(|k| model.parents[k] == Some(j)) {
            it.next();
        }
    }
    text.lines()
        .skip_while(|l| !l.starts_with("Frame Time"))
        .skip(1)
        .map(|line| {
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            let mut rw = vec![nalgebra::Matrix3::identity(); nj];
            let mut pos = vec![nalgebra::Vector3::zeros(); nj];
            for (i, &j) in order.iter().enumerate() {
                let a = &v[3 + 3 * i..6 + 3 * i];
                let r = rot::exp(&(nalgebra::Vector3::z() * a[0].to_radians()))
                    * rot::exp(&(nalgebra::Vector3::y() * a[1].to_radians()))
                    * rot::exp(&(nalgebra::Vector3::x() * a[2].to_radians()));
                match model.parents[j] {
                    None => {
                        rw[j] = r;
                        pos[j] = nalgebra::Vector3::new(v[0], v[1], v[2]);
                    }
                    Some(p) => {
                        rw[j] = rw[p] * r;
                        pos[j] = pos[p] + rw[p] * joint_offsets[j];
                    }
                }
            }
            pos
        })
        .collect()
}

/// `--bvh-up y --bvh-units cm`: the same motion in Blender's / MotionBuilder's axes: every
/// joint at 100 C p (C: x -> -z, y -> -x, z -> y) of the z-up metre file's p; the head above
/// the paws along +y; end sites are not zero length; the legs say front / hind.
#[test]
fn bvh_for_blender_is_the_same_motion_in_y_up_centimetres() {
    let model = builtin::dog();
    let nj = model.num_joints();
    let poses: Vec<Vec<nalgebra::Vector3<f64>>> = (0..3)
        .map(|i| {
            (0..nj)
                .map(|j| nalgebra::Vector3::new(0.1 * ((i + 2 * j) % 5) as f64, 0.2, -0.15))
                .collect()
        })
        .collect();
    let trans = vec![nalgebra::Vector3::new(0.5, -1.0, 0.0); 3];
    let betas = vec![0.0; model.num_betas];
    let z = bvh::bvh_string(&model, &betas, &poses, &trans, 30.0);
    let opts = bvh::BvhOptions {
        up: bvh::BvhUp::Y,
        scale: 100.0,
    };
    let y = bvh::bvh_string_with(&model, &betas, &poses, &trans, 30.0, &opts);
    let c = opts.axes();
    assert!((c.determinant() - 1.0).abs() < 1e-12);
    let (pz, py) = (bvh_positions(&z, &model), bvh_positions(&y, &model));
    for (fz, fy) in pz.iter().zip(&py) {
        for j in 0..nj {
            let want = c * fz[j] * 100.0;
            assert!(
                (fy[j] - want).norm() < 1e-2,
                "joint {j}: {} vs {}",
                fy[j],
                want
            );
        }
        // y is up: the head (joint 5) is above the front paw (joint 14) by the same height
        assert!((fy[5].y - fy[14].y - 100.0 * (fz[5].z - fz[14].z)).abs() < 1e-2);
        assert!(
            fy[5].y > fy[14].y + 10.0,
            "head not above the paw in y-up cm"
        );
    }
    // end sites carry a length, and the joint names say which leg
    let ends: Vec<&str> = y
        .lines()
        .collect::<Vec<_>>()
        .windows(3)
        .filter(|w| w[0].trim() == "End Site")
        .map(|w| w[2].trim())
        .collect();
    assert!(!ends.is_empty());
    for e in &ends {
        let v: Vec<f64> = e
            .strip_prefix("OFFSET ")
            .unwrap()
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        assert!(
            v.iter().map(|x| x * x).sum::<f64>().sqrt() > 0.5,
            "{e}: a zero end site"
        );
    }
    for name in [
        "front_left_elbow",
        "hind_left_knee",
        "hind_right_hock",
        "front_right_wrist",
    ] {
        assert!(y.contains(&format!("JOINT {name}")), "{name}");
    }
    assert!(!y.contains("b_elbow"));
}

/// A sequence that starts with the dog sitting: the first frame is a cold start from the
/// standing rest pose. With the Cauchy loss at its working scale alone the tail base (15 cm
/// from the standing guess) was ignored and the fit stayed wrong for the whole sit (seed 3,
/// session 2, frames 200-400: TailBase 185 mm off, fit/input ratio 2.31 on the session);
/// graduated non-convexity on cold starts brings every keypoint in.
#[test]
fn a_cold_start_in_a_sitting_pose_finds_the_tail() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = synth::generate::SynthConfig {
        out: dir.path().to_path_buf(),
        sessions: 2,
        seconds: 10.0,
        seed: 3,
        cameras: 2,
        ..Default::default()
    };
    synth::generate::generate_dataset(&cfg, &|_| {}).unwrap();
    let mut z = NpzIn::open(&dir.path().join("sessions/s0002/gt/dog.npz")).unwrap();
    let kp = z
        .f32("keypoints", &[None, Some(20), Some(3)])
        .unwrap()
        .into_dimensionality::<Ix3>()
        .unwrap();
    let beh = z.read::<u8>("behaviour", &[None]).unwrap();
    // the sit / shake span of this session (labels 4 = sit, 6 = shake)
    let (a, b) = (210usize, 390usize);
    assert!(
        (a..b).all(|f| matches!(beh[[f]], 4 | 6)),
        "the span is a sit"
    );
    let model = builtin::dog();
    // the dog's shape from the whole session (its canonical frame: a standing one)
    let all_w = Array2::<f32>::from_elem((kp.shape()[0], 20), 0.9);
    let whole = fit_keypoints(&model, kp.view(), all_w.view(), &FitOptions::default()).unwrap();
    let y = kp.slice(ndarray::s![a..b, .., ..]).to_owned();
    let w = Array2::<f32>::from_elem((b - a, 20), 0.9);
    let opts = FitOptions {
        chunk: 1000, // one chunk: frame 0 is the only cold start
        betas: Some(whole.betas.clone()),
        ..FitOptions::default()
    };
    let res = fit_keypoints(&model, y.view(), w.view(), &opts).unwrap();
    let tail = ipet_core::skeleton::dog::TAIL_BASE;
    let err: Vec<f64> = (0..b - a)
        .map(|f| {
            let g = nalgebra::Vector3::from_fn(|c, _| f64::from(y[[f, tail, c]]));
            (res.keypoints[f][tail] - g).norm()
        })
        .collect();
    let mean = err.iter().sum::<f64>() / err.len() as f64;
    assert!(
        err[0] < 0.03,
        "cold start: TailBase {:.0} mm off",
        err[0] * 1e3
    );
    assert!(mean < 0.02, "TailBase {:.0} mm off on average", mean * 1e3);
}

/// Landmarks that sit elsewhere on the head than the model's keypoints (another annotation
/// convention, another breed's skull): eyes, ear bases and throat displaced by a constant
/// 2-4 cm in the head's own frame. The per-clip landmark offsets absorb it; without them the
/// fit spreads the misplacement over the head and neck pose.
#[test]
fn landmark_offsets_absorb_displaced_head_landmarks() {
    let (gt, _) = gt();
    let f = gt.shape()[0];
    let mut y = gt.clone();
    let v = |fi: usize, k: usize| nalgebra::Vector3::from_fn(|c, _| f64::from(gt[[fi, k, c]]));
    let moved = [
        (0usize, [0.02, 0.0, 0.02]),
        (1, [0.02, 0.0, 0.02]),
        (2, [-0.02, 0.01, 0.03]),
        (3, [-0.02, -0.01, 0.03]),
        (5, [0.04, 0.0, -0.02]),
    ];
    for fi in 0..f {
        // head frame: x from the ear bases' midpoint to the nose, y from the right to the left ear
        let mid = 0.5 * (v(fi, 2) + v(fi, 3));
        let x = (v(fi, 4) - mid).normalize();
        let yy = (v(fi, 2) - v(fi, 3)).normalize();
        let z = x.cross(&yy).normalize();
        let yy = z.cross(&x);
        for &(k, d) in &moved {
            let off = d[0] * x + d[1] * yy + d[2] * z;
            for c in 0..3 {
                y[[fi, k, c]] += off[c] as f32;
            }
        }
    }
    let w = Array2::<f32>::from_elem((f, 20), 0.9);
    let model = builtin::dog();
    let err = |o: &FitOptions| {
        let r = fit_keypoints(&model, y.view(), w.view(), o).unwrap();
        let mut e = 0.0;
        for fi in 0..f {
            for &(k, _) in &moved {
                let p = nalgebra::Vector3::from_fn(|c, _| f64::from(y[[fi, k, c]]));
                e += (r.keypoints[fi][k] - p).norm();
            }
        }
        (e / (f * moved.len()) as f64, r)
    };
    let (without, _) = err(&FitOptions {
        landmark_offsets: false,
        ..FitOptions::default()
    });
    let (with, r) = err(&FitOptions::default());
    assert!(
        with < 0.4 * without,
        "moved landmarks: {:.1} mm with offsets, {:.1} mm without",
        with * 1e3,
        without * 1e3
    );
    assert!(with < 0.006, "{:.1} mm", with * 1e3);
    // the throat's offset is about the 4.5 cm it was moved; an untouched paw's stays small
    assert!(
        (r.landmarks.offset[5].norm() - 0.045).abs() < 0.015,
        "{:?}",
        r.landmarks.offset[5]
    );
    assert!(
        r.landmarks.offset[16].norm() < 0.01,
        "{:?}",
        r.landmarks.offset[16]
    );
}
