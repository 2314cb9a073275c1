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
    let csv = std::fs::read_to_string(r.out.with_extension("csv")).unwrap();
    let head = csv.lines().next().unwrap();
    assert!(
        head.starts_with("L_Eye_x,L_Eye_y,L_Eye_z,L_Eye_error,L_Eye_ncams,L_Eye_score,R_Eye_x"),
        "{head}"
    );
    assert!(head.ends_with(",fnum"));
    assert_eq!(csv.lines().count(), frames + 1);
    let rep = std::fs::read_to_string(s.join("triangulated/dog_report.toml")).unwrap();
    let t: toml::Table = toml::from_str(&rep).unwrap();
    assert_eq!(t["stage"].as_array().unwrap().len(), 4);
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
        "does not match the expected (60, 5, 3)",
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
