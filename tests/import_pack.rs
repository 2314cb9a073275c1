//! Two dogs per frame, from `ipet synth --dlc`: multi-animal DeepLabCut CSVs holding the
//! session dog, a second dog that walks through and false detections, under labels `dog1` ..
//! `dog3` that differ per camera and swap over time (as maDLC assigns identities per video).
//! `ipet import --format dlc` must find the session dog as one track (never the second dog,
//! never switching), `--instance 1` the second dog, and reading one label (`--individual
//! dog1`, what a reader without association does) must not pass.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, stderr, stdout, synth_session};

use ipet_core::npz::NpzIn;
use std::path::Path;

const CAMS: [&str; 4] = ["cam01", "cam02", "cam03", "cam04"];

fn import(s: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let cal = s.join("calibration.toml");
    let mut args: Vec<String> = vec![
        "import".into(),
        out.display().to_string(),
        "--calibration".into(),
        cal.display().to_string(),
        "--format".into(),
        "dlc".into(),
        "--fps".into(),
        "30".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    for c in CAMS {
        args.push(format!(
            "{c}={}",
            s.join("deeplabcut").join(format!("{c}.csv")).display()
        ));
    }
    ipet(&args)
}

/// Per frame: the mean distance (m) between the triangulated dog keypoints of `session` and
/// the ground truth `truth` `(F, 20, 3)`, over the keypoints both have (NaN: none).
fn frame_errors(session: &Path, truth: &ndarray::ArrayD<f32>) -> Vec<f64> {
    let o = ipet(&["-q", "triangulate", session.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = NpzIn::open(&session.join("triangulated/dog.npz"))
        .unwrap()
        .f32("points", &[None, Some(20), Some(3)])
        .unwrap();
    assert_eq!(p.shape()[0], truth.shape()[0]);
    (0..p.shape()[0])
        .map(|f| {
            let d: Vec<f64> = (0..20)
                .map(|j| {
                    (0..3)
                        .map(|c| f64::from(p[[f, j, c]] - truth[[f, j, c]]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .filter(|d| d.is_finite())
                .collect();
            if d.is_empty() {
                f64::NAN
            } else {
                d.iter().sum::<f64>() / d.len() as f64
            }
        })
        .collect()
}

fn gt(s: &Path, file: &str) -> ndarray::ArrayD<f32> {
    NpzIn::open(&s.join("gt").join(file))
        .unwrap()
        .f32("keypoints", &[None, Some(20), Some(3)])
        .unwrap()
}

fn sorted_finite(e: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = e.iter().copied().filter(|v| v.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    v
}

#[test]
fn the_session_dog_is_one_track_beside_a_second_dog_under_swapping_labels() {
    let tmp = tempfile::tempdir().unwrap();
    let s = synth_session(tmp.path(), 8.0, 4, &["--dlc"]);
    let dog = gt(&s, "dog.npz");
    let second = gt(&s, "second_dog.npz");
    let n = dog.shape()[0];
    let present = (0..n).filter(|&f| second[[f, 7, 0]].is_finite()).count();
    assert!(
        present * 10 >= n * 3,
        "the second dog is there {present} of {n} frames"
    );
    // the labels are not the identities: dog1 of cam01 is the session dog in some frames and
    // the second dog in others
    let header = std::fs::read_to_string(s.join("deeplabcut/cam01.csv")).unwrap();
    assert!(header
        .lines()
        .nth(1)
        .unwrap()
        .starts_with("individuals,dog1,dog1,dog1"));

    let out = tmp.path().join("imp");
    let o = import(&s, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = format!("{}{}", stdout(&o), stderr(&o));
    assert!(
        report.contains("individuals per frame"),
        "no association report:\n{report}"
    );
    assert!(
        report.matches("  track ").count() >= 2,
        "session dog + second dog expected:\n{report}"
    );
    let e = frame_errors(&out, &dog);
    let finite = sorted_finite(&e);
    assert!(
        finite.len() * 100 >= e.len() * 95,
        "the session dog in {} of {} frames",
        finite.len(),
        e.len()
    );
    let median = finite[finite.len() / 2];
    let worst = finite[finite.len() - 1];
    // the session dog every frame: millimetres of triangulation error, never the second dog
    assert!(median < 0.02, "median {median:.3} m");
    assert!(worst < 0.15, "worst frame {worst:.3} m: identity switched?");

    // the second dog is the next track, in the frames it is there
    let other = tmp.path().join("second");
    let o = import(&s, &other, &["--instance", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e2 = frame_errors(&other, &second);
    let f2 = sorted_finite(&e2);
    assert!(
        f2.len() * 10 >= present * 8,
        "second dog in {} of its {present} frames",
        f2.len()
    );
    assert!(
        f2[f2.len() / 2] < 0.03,
        "second dog median {:.3} m",
        f2[f2.len() / 2]
    );

    // one label read as the dog: the swaps mix the two dogs
    let one = tmp.path().join("one");
    let o = import(&s, &one, &["--individual", "dog1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = frame_errors(&one, &dog);
    let bad = e.iter().filter(|v| !v.is_finite() || **v > 0.15).count();
    assert!(
        bad * 10 > e.len(),
        "one label is the dog in all but {bad} of {} frames: the test data has no swaps",
        e.len()
    );

    // the cameras' files from two projects (other bodyparts): refused, naming the file
    let mice = Path::new(env!("CARGO_MANIFEST_DIR")).join(
        "tests/data/deeplabcut/m3v1mp4shortDLC_effnet_b0_multi_mouseApr12shuffle1_5_el_filtered.csv",
    );
    let o = ipet(&[
        "import",
        tmp.path().join("mixed").to_str().unwrap(),
        "--calibration",
        s.join("calibration.toml").to_str().unwrap(),
        "--format",
        "dlc",
        &format!("cam01={}", s.join("deeplabcut/cam01.csv").display()),
        &format!("cam02={}", mice.display()),
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("m3v1mp4shortDLC") && e.contains("other bodyparts") && e.contains("one project"),
        "{e}"
    );
    assert!(!tmp.path().join("mixed").exists(), "nothing written");
}
