//! The rough edges of the README tour (issue 18, part 6), each as the user meets it: the
//! 30 fps detections `ipet resample` writes can be triangulated, and `ipet generate` finds
//! its bundle from any folder.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, stderr, stdout, synth, synth_session, text};
use ipet_core::npz::NpzIn;
use std::process::Command;

/// synth (60 fps, videos) -> sync --fps 30 -> resample --already-trimmed -> triangulate
/// --input: 180 frames at 30 fps, each the 60 fps ground truth's even frame within the error
/// of the 60 fps triangulation.
#[test]
fn resampled_detections_triangulate_at_their_rate() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    synth(
        &ds,
        &[
            "--sessions",
            "1",
            "--seconds",
            "6",
            "--cameras",
            "4",
            "--videos",
        ],
    );
    let s = ds.join("sessions/s0001");
    let st = s.to_str().unwrap();
    for args in [
        vec!["-q", "sync", st, "--fps", "30"],
        vec!["-q", "resample", st, "--already-trimmed"],
    ] {
        let o = ipet(&args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    }
    let input = s.join("resampled/keypoints2d");
    let mut z = NpzIn::open(&input.join("cam01.npz")).unwrap();
    assert_eq!(z.read::<f64>("fps", &[Some(1)]).unwrap()[[0]], 30.0);
    let out = dir.path().join("dog30.npz");
    let o = ipet(&[
        "-q",
        "triangulate",
        st,
        "--input",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let p = NpzIn::open(&out)
        .unwrap()
        .f32("points", &[None, Some(20), Some(3)])
        .unwrap();
    assert_eq!(p.shape()[0], 180);
    let gt = NpzIn::open(&s.join("gt/dog.npz"))
        .unwrap()
        .f32("keypoints", &[Some(360), Some(20), Some(3)])
        .unwrap();
    let mut err: Vec<f64> = Vec::new();
    for f in 0..180 {
        for j in 0..20 {
            let d: f32 = (0..3)
                .map(|k| (p[[f, j, k]] - gt[[2 * f, j, k]]).powi(2))
                .sum::<f32>()
                .sqrt();
            if d.is_finite() {
                err.push(f64::from(d) * 1000.0);
            }
        }
    }
    err.sort_by(f64::total_cmp);
    assert!(
        err.len() > 180 * 20 * 95 / 100,
        "{} finite points",
        err.len()
    );
    let median = err[err.len() / 2];
    assert!(
        median < 15.0,
        "median {median:.1} mm against gt frames 0, 2, 4, ..."
    );

    // the wrong folder, and detections of different lengths, in one line each
    let o = ipet(&[
        "triangulate",
        st,
        "--input",
        s.join("nope").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--input: not a folder"),
        "{}",
        stderr(&o)
    );
    std::fs::copy(s.join("keypoints2d/cam02.npz"), input.join("cam02.npz")).unwrap();
    let o = ipet(&["triangulate", st, "--input", input.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("cam02.npz") && e.contains("360 frames") && e.lines().count() == 1,
        "{e}"
    );
}

/// `ipet generate` without `--model`, run from a folder that has no `models/`: it uses the
/// bundle of the checkout it was built from and says which.
#[test]
fn generate_finds_its_bundle_from_any_folder() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_session(dir.path(), 10.0, 2, &[]);
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let out = dir.path().join("gen.npz");
    let o = Command::new(env!("CARGO_BIN_EXE_ipet"))
        .current_dir(&elsewhere)
        .env_remove("IPET_MODEL")
        .args([
            "generate",
            "--human",
            s.to_str().unwrap(),
            "--samples",
            "1",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        stdout(&o).contains("model: ") && stdout(&o).contains("models/ipmg-small"),
        "{}",
        stdout(&o)
    );
    assert!(out.is_file());
    // IPET_MODEL is looked at first
    let medium = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/ipmg-medium");
    let o = Command::new(env!("CARGO_BIN_EXE_ipet"))
        .current_dir(&elsewhere)
        .env("IPET_MODEL", &medium)
        .args(["generate", "--human", s.to_str().unwrap(), "--samples", "1"])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(stdout(&o).contains("models/ipmg-medium"), "{}", stdout(&o));
}

/// `ipet -v generate` says where the time went: one line with the seconds of every phase,
/// which add up to no more than the total; without `-v` there is no such line.
#[test]
fn verbose_generate_prints_seconds_per_phase() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_session(dir.path(), 4.0, 2, &[]);
    let out = dir.path().join("gen.npz");
    let args = |v: bool| {
        let mut a = vec![];
        if v {
            a.push("-v");
        }
        a.extend(["generate", "--human", s.to_str().unwrap()]);
        a.extend(["--out", out.to_str().unwrap()]);
        ipet(&a)
    };
    let o = args(true);
    assert!(o.status.success(), "{}", text(&o));
    let err = stderr(&o);
    let line = err
        .lines()
        .find(|l| l.starts_with("timings (s): "))
        .unwrap_or_else(|| panic!("no timings line: {err}"));
    let (phases, total) = line["timings (s): ".len()..]
        .split_once("; total ")
        .unwrap();
    let names: Vec<&str> = phases
        .split(", ")
        .map(|p| p.rsplit_once(' ').unwrap().0)
        .collect();
    assert_eq!(
        names,
        [
            "read inputs + open models",
            "sample and decode",
            "rescale and push-out",
            "write"
        ]
    );
    let sum: f64 = phases
        .split(", ")
        .map(|p| p.rsplit_once(' ').unwrap().1.parse::<f64>().unwrap())
        .sum();
    let total: f64 = total.trim().parse().unwrap();
    assert!(sum > 0.0 && sum <= total + 0.005, "{line}");
    let quiet = args(false);
    assert!(quiet.status.success());
    assert!(!stderr(&quiet).contains("timings"), "{}", stderr(&quiet));
}

/// `ipet check` goes on after a problem: every broken file of every session is listed, one
/// line each naming the file, the good sessions still say ok, and the exit status fails.
#[test]
fn check_lists_every_problem() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    synth(
        &ds,
        &["--sessions", "2", "--seconds", "2", "--cameras", "3"],
    );
    let s1 = ds.join("sessions/s0001");
    std::fs::write(s1.join("keypoints2d/cam01.npz"), b"not an npz").unwrap();
    std::fs::remove_file(s1.join("keypoints2d/cam03.npz")).unwrap();
    std::fs::copy(
        s1.join("keypoints2d/cam02.npz"),
        s1.join("keypoints2d/cam77.npz"),
    )
    .unwrap();
    let o = ipet(&["check", ds.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    let lines: Vec<&str> = e.lines().collect();
    assert_eq!(lines.len(), 4, "{e}");
    for (want, what) in [
        ("cam01.npz", ""),
        ("cam03.npz", "missing"),
        ("cam77.npz", "unknown camera `cam77`"),
    ] {
        assert!(
            lines.iter().any(|l| l.contains(want) && l.contains(what)),
            "{want}: {e}"
        );
    }
    assert!(
        lines[3].contains("3 problems in 1 of 2 session(s)"),
        "{}",
        lines[3]
    );
    assert!(
        stdout(&o).contains("ok ") && stdout(&o).contains("s0002"),
        "{}",
        stdout(&o)
    );
}
