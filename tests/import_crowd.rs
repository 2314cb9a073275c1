//! Several people per frame, from `ipet synth --openpose`: the trainer among bystanders who
//! walk through and false detections, in shuffled order per file, as a person detector
//! reports them. `ipet import --format openpose` must find the trainer as one track (never a
//! bystander, never switching), and `--all-instances` every person; `--instance first` (the
//! first person of every file, what a reader without association does) must not pass.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, stderr, stdout, synth_session};

use ipet_core::npz::NpzIn;
use std::path::{Path, PathBuf};

fn synth(root: &Path) -> PathBuf {
    synth_session(root, 6.0, 4, &["--openpose", "--bystanders", "2"])
}

fn import(s: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let cal = s.join("calibration.toml");
    let mut args: Vec<String> = vec![
        "import".into(),
        out.display().to_string(),
        "--calibration".into(),
        cal.display().to_string(),
        "--format".into(),
        "openpose".into(),
        "--keypoints".into(),
        "body25".into(),
        "--skeleton".into(),
        "body".into(),
        "--fps".into(),
        "30".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    for c in ["cam01", "cam02", "cam03", "cam04"] {
        args.push(format!(
            "{c}={}",
            s.join("openpose").join(format!("{c}_json")).display()
        ));
    }
    ipet(&args)
}

/// Per frame: the mean distance (m) between the triangulated body joints and the ground truth
/// over the joints both have.
fn frame_errors(session: &Path, gt: &Path) -> Vec<f64> {
    let o = ipet(&[
        "-q",
        "triangulate",
        session.to_str().unwrap(),
        "--skeleton",
        "body",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = NpzIn::open(&session.join("triangulated/body.npz"))
        .unwrap()
        .f32("points", &[None, Some(24), Some(3)])
        .unwrap();
    let g = NpzIn::open(&gt.join("gt/human.npz"))
        .unwrap()
        .f32("joints", &[None, Some(24), Some(3)])
        .unwrap();
    assert_eq!(p.shape()[0], g.shape()[0]);
    (0..p.shape()[0])
        .map(|f| {
            let mut s = 0.0;
            let mut n = 0;
            for j in 0..24 {
                let d: f64 = (0..3)
                    .map(|c| f64::from(p[[f, j, c]] - g[[f, j, c]]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                if d.is_finite() {
                    s += d;
                    n += 1;
                }
            }
            if n > 0 {
                s / n as f64
            } else {
                f64::NAN
            }
        })
        .collect()
}

#[test]
fn the_trainer_is_one_track_among_bystanders_and_false_detections() {
    let tmp = tempfile::tempdir().unwrap();
    let s = synth(tmp.path());
    // the files hold several people, shuffled
    let f =
        std::fs::read_to_string(s.join("openpose/cam01_json/cam01_000000000090_keypoints.json"))
            .unwrap();
    assert!(f.matches("pose_keypoints_2d").count() >= 2, "{f}");

    let out = tmp.path().join("imp");
    let o = import(&s, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = format!("{}{}", stdout(&o), stderr(&o));
    let tracks = report.matches("  track ").count();
    assert!(tracks >= 3, "trainer + 2 bystanders expected:\n{report}");
    let e = frame_errors(&out, &s);
    let finite: Vec<f64> = e.iter().copied().filter(|v| v.is_finite()).collect();
    assert!(
        finite.len() * 10 >= e.len() * 9,
        "the trainer in < 90 % of frames"
    );
    let mut sorted = finite.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let worst = sorted[sorted.len() - 1];
    // the trainer every frame: a few cm of triangulation error, never a bystander (metres away)
    assert!(median < 0.05, "median {median:.3} m");
    assert!(worst < 0.25, "worst frame {worst:.3} m: identity switched?");

    // every person as a session of its own
    let all = tmp.path().join("all");
    let o = import(&s, &all, &["--all-instances"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let dirs = std::fs::read_dir(&all)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("instance")
        })
        .count();
    assert!(dirs >= 3, "{dirs} instance folders");

    // people[0] of every file: the shuffled order mixes persons
    let first = tmp.path().join("first");
    let o = import(&s, &first, &["--instance", "first"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = frame_errors(&first, &s);
    let bad = e.iter().filter(|v| !v.is_finite() || **v > 0.25).count();
    assert!(
        bad * 10 > e.len(),
        "without association only {bad} of {} frames are wrong: the test data is not crowded",
        e.len()
    );
}
