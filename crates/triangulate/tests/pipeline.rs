//! The triangulation pipeline on synthetic sessions with ground truth, and its bad inputs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipet_core::npz::{NpzIn, NpzOut};
use ipet_core::session::SessionInfo;
use ipet_core::{Calibration, Skeleton};
use ndarray::{s, Array3};
use std::path::{Path, PathBuf};
use synth::generate::{generate_dataset, SynthConfig};
use triangulate::pipeline::{run_session, PipelineParams, Stage};
use triangulate::robust::{triangulate_clip, RobustParams};

fn session(seconds: f64, seed: u64) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        out: dir.path().join("ds"),
        sessions: 1,
        seconds,
        seed,
        ..SynthConfig::default()
    };
    generate_dataset(&cfg, &|_| {}).unwrap();
    let s = dir.path().join("ds/sessions/s0001");
    (dir, s)
}

fn all_stages() -> PipelineParams {
    PipelineParams {
        stages: vec![Stage::Dlt, Stage::Robust, Stage::Rts, Stage::Refine],
        ..PipelineParams::default()
    }
}

#[test]
fn each_stage_improves_on_plain_dlt_against_ground_truth() {
    let (_d, s) = session(12.0, 31);
    let r = run_session(&s, &Skeleton::dog(), &all_stages(), None).unwrap();
    let m: Vec<_> = r.stages.iter().map(|x| x.gt.unwrap()).collect();
    let (dlt, robust, rts, refine) = (m[0], m[1], m[2], m[3]);
    assert!(
        robust.mean_mm < 0.5 * dlt.mean_mm,
        "robust {robust:?} vs dlt {dlt:?}"
    );
    assert!(robust.p95_mm < 30.0, "{robust:?}");
    assert!(robust.coverage > 0.85, "{robust:?}");
    assert!(
        rts.mean_mm < robust.mean_mm,
        "rts {rts:?} vs robust {robust:?}"
    );
    assert!(rts.median_mm < robust.median_mm);
    assert!(refine.coverage >= rts.coverage);
    assert!(refine.median_mm < 8.0, "{refine:?}");
    assert!(r.masked > 0, "no detection was dropped by the masks");
    // Outputs: npz with documented keys, CSV, report.
    let mut z = NpzIn::open(&r.out).unwrap();
    let frames = r.frames;
    z.f32("points", &[Some(frames), Some(20), Some(3)]).unwrap();
    z.read::<u8>("n_views", &[Some(frames), Some(20)]).unwrap();
    z.read::<u8>("used", &[Some(frames), Some(20), Some(12)])
        .unwrap();
    z.f32("bone_lengths", &[Some(20)]).unwrap();
    // Every point says how it was obtained; a filled point lies in a gap of at most --max-gap
    // frames between measured frames of its joint, and nothing else is estimated.
    let source = z.read::<u8>("source", &[Some(frames), Some(20)]).unwrap();
    let robust_track = run_session(
        &s,
        &Skeleton::dog(),
        &PipelineParams {
            stages: vec![Stage::Robust],
            ..PipelineParams::default()
        },
        Some(&s.join("robust_only.npz")),
    )
    .unwrap()
    .track;
    let max_gap = PipelineParams::default().rts.max_gap;
    let (mut n_filled, mut n_measured) = (0, 0);
    for j in 0..20 {
        let meas: Vec<usize> = (0..frames)
            .filter(|&f| robust_track.source[[f, j]] == 1)
            .collect();
        for f in 0..frames {
            let v = source[[f, j]];
            assert!(v <= 3);
            assert_eq!(v == 0, !r.track.has(f, j), "frame {f} joint {j}");
            if v == 3 {
                n_filled += 1;
                let before = meas.iter().rev().find(|&&m| m < f).copied();
                let after = meas.iter().find(|&&m| m > f).copied();
                let (Some(a), Some(b)) = (before, after) else {
                    panic!("filled point at frame {f} joint {j} outside any gap")
                };
                assert!(b - a - 1 <= max_gap, "gap {a}..{b} longer than {max_gap}");
            }
            if v == 2 {
                n_measured += 1;
                assert_eq!(robust_track.source[[f, j]], 1, "smoothed but not measured");
            }
        }
    }
    assert!(
        n_measured > frames * 20 / 2,
        "{n_measured} smoothed, {n_filled} filled"
    );
    let csv = std::fs::read_to_string(r.out.with_extension("csv")).unwrap();
    let head = csv.lines().next().unwrap();
    assert!(
        head.starts_with(
            "L_Eye_x,L_Eye_y,L_Eye_z,L_Eye_error,L_Eye_ncams,L_Eye_score,L_Eye_source,R_Eye_x"
        ),
        "{head}"
    );
    assert!(head.ends_with(",fnum"));
    assert_eq!(csv.lines().count(), frames + 1);
    // the TRC beside them: Pose2Sim's header, one row per frame, 20 markers
    let trc = std::fs::read_to_string(r.out.with_extension("trc")).unwrap();
    assert!(
        trc.starts_with("PathFileType\t4\t(X/Y/Z)"),
        "{}",
        &trc[..80]
    );
    assert!(trc.lines().nth(3).unwrap().contains("L_Eye\t\t\tR_Eye"));
    assert_eq!(
        trc.lines().filter(|l| !l.trim().is_empty()).count(),
        frames + 5
    );
    let rep = std::fs::read_to_string(s.join("triangulated/dog_report.toml")).unwrap();
    let t: toml::Table = toml::from_str(&rep).unwrap();
    assert_eq!(t["stage"].as_array().unwrap().len(), 4);
    let last = &t["stage"].as_array().unwrap()[3];
    let frac = |k: &str| last[k].as_float().unwrap();
    let total = frac("missing") + frac("measured") + frac("smoothed") + frac("filled");
    assert!(
        (total - 1.0).abs() < 1e-3 && frac("measured") == 0.0,
        "{last:?}"
    );
    assert!(t["robust"]["threshold_px"].as_float().unwrap() > 1.0);
    // Bone lengths recovered within 1 cm of the generator's.
    let gt = NpzIn::open(&s.join("gt/dog.npz"))
        .unwrap()
        .f32("bone_lengths", &[Some(20)])
        .unwrap();
    for j in 0..20 {
        if j != 7 {
            assert!(
                (r.bone_lengths[j] - gt[[j]]).abs() < 0.01,
                "bone {j}: {} vs {}",
                r.bone_lengths[j],
                gt[[j]]
            );
        }
    }
}

#[test]
fn permuting_cameras_changes_nothing() {
    let (_d, s) = session(2.0, 32);
    let calib = Calibration::read(&s.join("calibration.toml")).unwrap();
    let info = SessionInfo::read(&s.join("session.toml")).unwrap();
    let dets: Vec<Array3<f32>> = info
        .cameras
        .iter()
        .map(|c| {
            NpzIn::open(&s.join(format!("keypoints2d/{c}.npz")))
                .unwrap()
                .f32("dog", &[None, Some(20), Some(3)])
                .unwrap()
                .into_dimensionality()
                .unwrap()
        })
        .collect();
    let views: Vec<_> = dets.iter().map(|d| d.view()).collect();
    let a = triangulate_clip(&calib.cameras, &views, &RobustParams::default());
    let perm: Vec<usize> = (0..12).rev().collect();
    let cams2: Vec<_> = perm.iter().map(|&i| calib.cameras[i].clone()).collect();
    let views2: Vec<_> = perm.iter().map(|&i| dets[i].view()).collect();
    let b = triangulate_clip(&cams2, &views2, &RobustParams::default());
    let mut max: f32 = 0.0;
    for (x, y) in a.points.iter().zip(b.points.iter()) {
        assert_eq!(x.is_nan(), y.is_nan());
        if x.is_finite() {
            max = max.max((x - y).abs());
        }
    }
    assert!(max < 1e-5, "max difference {max} m");
    assert_eq!(a.n_views, b.n_views);
}

#[test]
fn all_nan_frames_give_nan_points_not_garbage() {
    let (_d, s) = session(2.0, 33);
    let info = SessionInfo::read(&s.join("session.toml")).unwrap();
    for c in &info.cameras {
        let p = s.join(format!("keypoints2d/{c}.npz"));
        let mut z = NpzIn::open(&p).unwrap();
        let mut dog = z.f32("dog", &[None, Some(20), Some(3)]).unwrap();
        let body = z.f32("body", &[None, Some(24), Some(3)]).unwrap();
        let hands = z.f32("hands", &[None, Some(42), Some(3)]).unwrap();
        dog.slice_mut(s![10..40, .., 0..2]).fill(f32::NAN);
        dog.slice_mut(s![10..40, .., 2]).fill(0.0);
        let mut o = NpzOut::new();
        o.add("dog", dog).add("body", body).add("hands", hands);
        o.write(&p).unwrap();
    }
    let params = PipelineParams {
        stages: vec![Stage::Robust, Stage::Rts],
        ..PipelineParams::default()
    };
    let r = run_session(&s, &Skeleton::dog(), &params, None).unwrap();
    // A 30-frame gap is longer than the smoother's default max gap (15): NaN, never a copy.
    for f in 10..40 {
        for j in 0..20 {
            assert!(
                r.track.points[[f, j, 0]].is_nan(),
                "frame {f} joint {j} was filled"
            );
            assert_eq!(r.track.n_views[[f, j]], 0);
        }
    }
    assert!(r.track.points[[50, 7, 0]].is_finite());
}

fn assert_err(r: Result<impl std::fmt::Debug, triangulate::TriError>, file: &Path, what: &str) {
    let e = r.unwrap_err().to_string();
    assert!(!e.contains('\n'), "{e}");
    assert!(
        e.contains(&file.display().to_string()),
        "{e} does not name {}",
        file.display()
    );
    assert!(e.contains(what), "{e} does not say {what}");
}

#[test]
fn bad_inputs_are_named() {
    let (_d, s) = session(1.0, 34);
    let p = PipelineParams::default();
    // Wrong skeleton size: the body skeleton against a file whose `body` has 24 joints works,
    // a custom 5-joint skeleton called `dog` does not.
    let dir = tempfile::tempdir().unwrap();
    let sk = dir.path().join("dog5.toml");
    std::fs::write(&sk, "name = \"dog\"\njoints = [\"a\", \"b\", \"c\", \"d\", \"e\"]\nparents = [-1, 0, 1, 2, 3]\n").unwrap();
    let five = Skeleton::from_toml_file(&sk).unwrap();
    assert_err(
        run_session(&s, &five, &p, None),
        &s.join("keypoints2d/cam01.npz"),
        "does not match the expected (*, 5, 3)",
    );
    // A camera listed in session.toml but missing from the calibration.
    let st = s.join("session.toml");
    let text = std::fs::read_to_string(&st).unwrap();
    std::fs::write(&st, text.replacen("\"cam03\"", "\"cam99\"", 1)).unwrap();
    assert_err(
        run_session(&s, &Skeleton::dog(), &p, None),
        &s.join("calibration.toml"),
        "has no camera `cam99`",
    );
    std::fs::write(&st, text).unwrap();
    // Infinite values in the calibration.
    let cp = s.join("calibration.toml");
    let c = std::fs::read_to_string(&cp).unwrap();
    let i = c.find("rotation = [").unwrap() + "rotation = [".len();
    let j = i + c[i..].find(',').unwrap();
    std::fs::write(&cp, format!("{}inf{}", &c[..i], &c[j..])).unwrap();
    assert_err(
        run_session(&s, &Skeleton::dog(), &p, None),
        &cp,
        "cam_0.rotation[0]",
    );
    // Not a session at all.
    let e = run_session(dir.path(), &Skeleton::dog(), &p, None);
    assert_err(e, &dir.path().join("session.toml"), "not found");
}

/// Rewrite camera `cam`'s `dog` detections with `edit`.
fn edit_dog(s: &Path, cam: &str, edit: impl Fn(&mut ndarray::ArrayD<f32>)) {
    let p = s.join(format!("keypoints2d/{cam}.npz"));
    let mut z = NpzIn::open(&p).unwrap();
    let mut dog = z.f32("dog", &[None, Some(20), Some(3)]).unwrap();
    let body = z.f32("body", &[None, Some(24), Some(3)]).unwrap();
    let hands = z.f32("hands", &[None, Some(42), Some(3)]).unwrap();
    edit(&mut dog);
    let mut o = NpzOut::new();
    o.add("dog", dog).add("body", body).add("hands", hands);
    o.write(&p).unwrap();
}

/// What used to give all-NaN output with exit 0 (issue 17.3) is refused, naming the file.
#[test]
fn unusable_detections_are_refused_not_triangulated_to_nan() {
    let (_d, s) = session(1.0, 35);
    let p = PipelineParams::default();
    let cam01 = s.join("keypoints2d/cam01.npz");
    let orig = std::fs::read(&cam01).unwrap();
    // infinite coordinates
    edit_dog(&s, "cam01", |d| d[[3, 4, 0]] = f32::INFINITY);
    assert_err(
        run_session(&s, &Skeleton::dog(), &p, None),
        &cam01,
        "frame 3 joint 4: coordinate inf is not finite",
    );
    // negative and > 1 scores
    std::fs::write(&cam01, &orig).unwrap();
    edit_dog(&s, "cam01", |d| d[[5, 2, 2]] = -0.5);
    assert_err(
        run_session(&s, &Skeleton::dog(), &p, None),
        &cam01,
        "score -0.5 is outside [0, 1]",
    );
    std::fs::write(&cam01, &orig).unwrap();
    edit_dog(&s, "cam01", |d| d[[0, 0, 2]] = 7.0);
    assert_err(
        run_session(&s, &Skeleton::dog(), &p, None),
        &cam01,
        "score 7 is outside [0, 1]",
    );
    std::fs::write(&cam01, &orig).unwrap();
    // no detections anywhere
    let info = SessionInfo::read(&s.join("session.toml")).unwrap();
    let saved: Vec<Vec<u8>> = info
        .cameras
        .iter()
        .map(|c| std::fs::read(s.join(format!("keypoints2d/{c}.npz"))).unwrap())
        .collect();
    for c in &info.cameras {
        edit_dog(&s, c, |d| {
            d.slice_mut(s![.., .., 0..2]).fill(f32::NAN);
            d.slice_mut(s![.., .., 2]).fill(0.0);
        });
    }
    assert_err(
        run_session(&s, &Skeleton::dog(), &p, None),
        &s.join("keypoints2d"),
        "no dog joint could be triangulated in any frame",
    );
    for (c, b) in info.cameras.iter().zip(&saved) {
        std::fs::write(s.join(format!("keypoints2d/{c}.npz")), b).unwrap();
    }
    assert!(
        !s.join("triangulated/dog.npz").exists(),
        "nothing is written on refusal"
    );
    // one camera
    let st = s.join("session.toml");
    let text = std::fs::read_to_string(&st).unwrap();
    let one = SessionInfo::read(&st).unwrap();
    let mut lines: Vec<String> = Vec::new();
    for l in text.lines() {
        if l.trim_start().starts_with("cameras") {
            lines.push(format!("cameras = [\"{}\"]", one.cameras[0]));
        } else {
            lines.push(l.to_string());
        }
    }
    std::fs::write(&st, lines.join("\n") + "\n").unwrap();
    assert_err(
        run_session(&s, &Skeleton::dog(), &p, None),
        &st,
        "needs at least 2 calibrated views",
    );
}

/// Real recordings carry masks as one PNG per frame (`masks/<camera>/<frame>.png`, any
/// resolution that divides the image): converting the synthetic npz masks to that form must
/// drop exactly the same detections.
#[test]
fn png_mask_folders_drop_the_same_detections_as_npz_masks() {
    let (_d, s) = session(2.0, 41);
    let params = PipelineParams {
        stages: vec![Stage::Robust],
        ..PipelineParams::default()
    };
    let from_npz = run_session(&s, &Skeleton::dog(), &params, None)
        .unwrap()
        .masked;
    assert!(from_npz > 0);
    let info = SessionInfo::read(&s.join("session.toml")).unwrap();
    for cam in &info.cameras {
        let npz = s.join("masks").join(format!("{cam}.npz"));
        let (m, scale) = ipet_core::mask_npz::read_mask(&npz).unwrap();
        let scale = scale as u32;
        assert_eq!(scale, 8);
        let dir = s.join("masks").join(cam);
        std::fs::create_dir_all(&dir).unwrap();
        for f in 0..m.shape()[0] {
            // Half resolution (960 x 540): each mask pixel becomes 4 x 4 PNG pixels.
            let (h, w) = (m.shape()[1] as u32 * 4, m.shape()[2] as u32 * 4);
            let img = image::GrayImage::from_fn(w, h, |x, y| {
                image::Luma([255 * m[[f, (y / 4) as usize, (x / 4) as usize]]])
            });
            img.save(dir.join(format!("{f:06}.png"))).unwrap();
        }
        std::fs::remove_file(&npz).unwrap();
    }
    let from_png = run_session(&s, &Skeleton::dog(), &params, None)
        .unwrap()
        .masked;
    assert_eq!(from_png, from_npz);
}

/// Detections run on the untrimmed recordings (each camera with its own leading frames) plus
/// the `sync.toml` of `ipet sync` must triangulate exactly as the trimmed session does.
#[test]
fn sync_manifest_trims_untrimmed_detections_per_camera() {
    use ipet_core::sync::{CameraSync, Overlap, SyncManifest, SYNC_VERSION};
    let (_d, s) = session(2.0, 43);
    let params = PipelineParams {
        stages: vec![Stage::Robust],
        ..PipelineParams::default()
    };
    let trimmed = run_session(&s, &Skeleton::dog(), &params, None).unwrap();
    let reference = NpzIn::open(&trimmed.out)
        .unwrap()
        .f32("points", &[None, None, None])
        .unwrap();
    let info = SessionInfo::read(&s.join("session.toml")).unwrap();
    let frames = info.frames;
    let mut cameras = Vec::new();
    for (k, cam) in info.cameras.iter().enumerate() {
        let trim = 3 * k + 1;
        let tail = k % 3;
        let kp = s.join("keypoints2d").join(format!("{cam}.npz"));
        let mut z = NpzIn::open(&kp).unwrap();
        let mut out = NpzOut::new();
        for key in ["dog", "body", "hands"] {
            let a = z.f32(key, &[Some(frames), None, Some(3)]).unwrap();
            let a = a.into_dimensionality::<ndarray::Ix3>().unwrap();
            let j = a.shape()[1];
            // Leading and trailing frames of garbage: they must never be read.
            let mut big = Array3::<f32>::from_elem((trim + frames + tail, j, 3), 7.0e3);
            big.slice_mut(s![trim..trim + frames, .., ..]).assign(&a);
            out.add(key, big);
        }
        out.write(&kp).unwrap();
        // The masks stay as the session has them (already trimmed): rows == frames.
        cameras.push(CameraSync {
            name: cam.clone(),
            file: format!("videos/{cam}.mp4"),
            fps: "60".into(),
            fps_float: 60.0,
            start_timecode: "00:00:00:00".into(),
            timecode_source: "tmcd".into(),
            start_seconds: 0.0,
            total_frames: (trim + frames + tail) as u64,
            trim_in: trim as u64,
            frames: frames as u64,
            residual: 0.0,
        });
    }
    let m = SyncManifest {
        version: SYNC_VERSION,
        output_fps: None,
        cameras,
        overlap: Overlap {
            reference: "cam01".into(),
            start: 0.0,
            start_timecode: "00:00:00:00".into(),
            duration: frames as f64 / 60.0,
            frames: frames as u64,
            mixed_fps: false,
        },
        ego: None,
    };
    // Without the manifest the longer arrays are an error naming the file.
    let e = run_session(&s, &Skeleton::dog(), &params, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cam01.npz") && e.contains("ipet sync"), "{e}");
    m.write(&s.join("sync.toml")).unwrap();
    let synced = run_session(&s, &Skeleton::dog(), &params, None).unwrap();
    let points = NpzIn::open(&synced.out)
        .unwrap()
        .f32("points", &[None, None, None])
        .unwrap();
    assert_eq!(points.shape(), reference.shape());
    let same = points
        .iter()
        .zip(reference.iter())
        .all(|(a, b)| (a.is_nan() && b.is_nan()) || a == b);
    assert!(
        same,
        "trimmed-by-manifest points differ from the trimmed session"
    );
    assert_eq!(synced.masked, trimmed.masked);
}

/// Doubles a session's image resolution: intrinsics (focal lengths, skew, principal point)
/// and image size, and every detection's pixel coordinates (scores unchanged). The same scene
/// seen by the same cameras at twice the pixels.
fn double_resolution(s: &Path) {
    let cp = s.join("calibration.toml");
    let mut calib = Calibration::read(&cp).unwrap();
    for c in &mut calib.cameras {
        for col in 0..3 {
            c.k[(0, col)] *= 2.0;
            c.k[(1, col)] *= 2.0;
        }
        c.size = [2 * c.size[0], 2 * c.size[1]];
    }
    calib.write(&cp).unwrap();
    let info = SessionInfo::read(&s.join("session.toml")).unwrap();
    for cam in &info.cameras {
        let p = s.join(format!("keypoints2d/{cam}.npz"));
        let mut z = NpzIn::open(&p).unwrap();
        let mut o = NpzOut::new();
        for (key, n) in [("dog", 20), ("body", 24), ("hands", 42)] {
            let mut a = z.f32(key, &[None, Some(n), Some(3)]).unwrap();
            a.slice_each_axis_mut(|ax| {
                if ax.axis.index() == 2 {
                    ndarray::Slice::from(0..2)
                } else {
                    ndarray::Slice::from(..)
                }
            })
            .mapv_inplace(|v| 2.0 * v);
            o.add(key, a);
        }
        o.write(&p).unwrap();
    }
}

/// The refine's Huber threshold is a multiple of the clip's estimated detector noise, so the
/// same capture at twice the resolution (every pixel quantity doubled) gives the same 3D
/// track; a fixed pixel threshold (5 px) would make the fit more L1-like on the sharper
/// images and move the points.
#[test]
fn refine_huber_follows_the_clip_noise_so_resolution_changes_nothing() {
    let (_d, s) = session(3.0, 33);
    let p = PipelineParams {
        use_masks: false,
        ..PipelineParams::default()
    };
    let a = run_session(&s, &Skeleton::dog(), &p, Some(&s.join("a.npz"))).unwrap();
    double_resolution(&s);
    let b = run_session(&s, &Skeleton::dog(), &p, Some(&s.join("b.npz"))).unwrap();
    assert!(a.huber_auto && b.huber_auto);
    let ratio = b.refine_huber_px / a.refine_huber_px;
    assert!(
        (ratio - 2.0).abs() < 0.02,
        "Huber {} -> {} px",
        a.refine_huber_px,
        b.refine_huber_px
    );
    let mut max: f32 = 0.0;
    for (x, y) in a.track.points.iter().zip(b.track.points.iter()) {
        assert_eq!(x.is_nan(), y.is_nan());
        if x.is_finite() {
            max = max.max((x - y).abs());
        }
    }
    assert!(
        max < 2e-4,
        "the doubled-resolution track moved by up to {} mm",
        1000.0 * max
    );
    // with the old fixed threshold the same two captures do not agree
    let fixed = PipelineParams {
        auto_huber: false,
        ..p.clone()
    };
    let c = run_session(&s, &Skeleton::dog(), &fixed, Some(&s.join("c.npz"))).unwrap();
    let moved = b
        .track
        .points
        .iter()
        .zip(c.track.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    eprintln!(
        "Huber {:.2} -> {:.2} px; auto: tracks within {:.4} mm; fixed 5 px: {:.3} mm apart",
        a.refine_huber_px,
        b.refine_huber_px,
        1000.0 * max,
        1000.0 * moved
    );
    assert!(
        moved > 10.0 * max.max(1e-5),
        "fixed 5 px: {} mm",
        1000.0 * moved
    );
}
