//! The `ipet` binary: help, synth, and one-line errors on bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, stderr, synth_session};

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh 2-second, 1-session dataset in a temp dir.
fn dataset() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let o = ipet(&[
        "-q",
        "synth",
        "--out",
        out.to_str().unwrap(),
        "--sessions",
        "1",
        "--seconds",
        "2",
        "--seed",
        "3",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = out.join("sessions/s0001");
    (dir, s)
}

/// Assert a failing run printed exactly one error line naming `file` and containing `what`.
fn assert_one_line_error(o: &Output, file: &Path, what: &str) {
    assert!(!o.status.success(), "expected failure");
    let e = stderr(o);
    let lines: Vec<&str> = e.lines().collect();
    assert_eq!(lines.len(), 1, "not one line: {e:?}");
    assert!(lines[0].starts_with("error: "), "{e}");
    assert!(
        lines[0].contains(&file.display().to_string()),
        "does not name {}: {e}",
        file.display()
    );
    assert!(lines[0].contains(what), "does not say `{what}`: {e}");
}

#[test]
fn help_lists_only_working_commands_with_examples() {
    let o = ipet(&["--help"]);
    assert!(o.status.success());
    let h = String::from_utf8_lossy(&o.stdout);
    let commands: Vec<&str> = h
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        commands,
        vec![
            "synth",
            "check",
            "sync",
            "resample",
            "triangulate",
            "import",
            "calibrate",
            "fit",
            "generate",
            "view",
            "render",
            "stats",
            "help"
        ],
        "{h}"
    );
    for c in [
        "synth",
        "check",
        "sync",
        "resample",
        "triangulate",
        "import",
        "fit",
        "generate",
        "view",
        "render",
        "stats",
    ] {
        let o = ipet(&[c, "--help"]);
        assert!(o.status.success());
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("Examples:"),
            "{c} --help has no examples"
        );
    }
}

#[test]
fn synth_prints_summary_and_check_accepts_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let o = ipet(&[
        "synth",
        "--out",
        out.to_str().unwrap(),
        "--sessions",
        "2",
        "--seconds",
        "2",
        "--threads",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("wrote 2 sessions, 240 frames"), "{s}");
    assert!(s.contains("cam12"), "{s}");
    let o = ipet(&["check", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 2);
}

#[test]
fn nan_in_calibration_is_named() {
    let (_d, s) = dataset();
    let p = s.join("calibration.toml");
    let t = std::fs::read_to_string(&p).unwrap();
    let i = t.find("translation = [").unwrap() + "translation = [".len();
    let bad = format!("{}nan{}", &t[..i], &t[i + t[i..].find(',').unwrap()..]);
    std::fs::write(&p, bad).unwrap();
    let o = ipet(&["check", s.to_str().unwrap()]);
    assert_one_line_error(&o, &p, "field `cam_0.translation[0]`: NaN is not finite");
}

#[test]
fn malformed_session_toml_is_named_with_its_line() {
    let (_d, s) = dataset();
    let p = s.join("session.toml");
    let t = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, t.replacen("fps = 60.0", "fps = \"sixty\"", 1)).unwrap();
    let o = ipet(&["check", s.to_str().unwrap()]);
    assert_one_line_error(&o, &p, "malformed TOML: line");
}

#[test]
fn wrong_shaped_npz_is_named_with_its_key() {
    let (_d, s) = dataset();
    let src = s.join("keypoints2d/cam02.npz");
    let dst = s.join("keypoints2d/cam01.npz");
    // A file whose `dog` array has the wrong joint count.
    let mut z = ipet_core::npz::NpzIn::open(&src).unwrap();
    let dog = z.f32("dog", &[None, Some(20), Some(3)]).unwrap();
    let body = z.f32("body", &[None, Some(24), Some(3)]).unwrap();
    let hands = z.f32("hands", &[None, Some(42), Some(3)]).unwrap();
    let cut = dog
        .slice_axis(ndarray::Axis(1), ndarray::Slice::from(0..17))
        .to_owned();
    let mut out = ipet_core::npz::NpzOut::new();
    out.add("dog", cut).add("body", body).add("hands", hands);
    out.write(&dst).unwrap();
    let o = ipet(&["check", s.to_str().unwrap()]);
    assert_one_line_error(
        &o,
        &dst,
        "array `dog`: shape [120, 17, 3] does not match the expected (120, 20, 3)",
    );
}

#[test]
fn unknown_camera_name_is_named() {
    let (_d, s) = dataset();
    let p = s.join("keypoints2d/cam99.npz");
    std::fs::copy(s.join("keypoints2d/cam01.npz"), &p).unwrap();
    let o = ipet(&["check", s.to_str().unwrap()]);
    assert_one_line_error(&o, &p, "unknown camera `cam99`");
}

#[test]
fn bad_arguments_fail_cleanly() {
    let o = ipet(&["synth", "--seconds=0", "--out", "/tmp/ipet-never-written"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--seconds"), "{}", stderr(&o));
    let o = ipet(&["check", "/nonexistent/session"]);
    assert_one_line_error(
        &o,
        Path::new("/nonexistent/session/session.toml"),
        "not found",
    );
}

/// Write camera `cam`'s dog detections of a synthetic session as a DeepLabCut CSV.
fn write_dlc_csv(session: &Path, cam: &str, out: &Path) {
    let mut z =
        ipet_core::npz::NpzIn::open(&session.join(format!("keypoints2d/{cam}.npz"))).unwrap();
    let dog = z.f32("dog", &[None, Some(20), Some(3)]).unwrap();
    let names = ipet_core::skeleton::DOG_JOINTS;
    let mut s = String::new();
    s.push_str("scorer");
    for _ in 0..60 {
        s.push_str(",DLC_resnet50_dogsNov1shuffle1_100000");
    }
    s.push_str("\nbodyparts");
    for n in names {
        s.push_str(&format!(",{n},{n},{n}"));
    }
    s.push_str("\ncoords");
    for _ in 0..20 {
        s.push_str(",x,y,likelihood");
    }
    s.push('\n');
    for f in 0..dog.shape()[0] {
        s.push_str(&f.to_string());
        for j in 0..20 {
            let (x, y, c) = (dog[[f, j, 0]], dog[[f, j, 1]], dog[[f, j, 2]]);
            if x.is_nan() {
                s.push_str(",,,0");
            } else {
                s.push_str(&format!(",{x},{y},{c}"));
            }
        }
        s.push('\n');
    }
    std::fs::write(out, s).unwrap();
}

#[test]
fn import_deeplabcut_then_triangulate() {
    let (d, s) = dataset();
    let mut inputs = Vec::new();
    for cam in ["cam01", "cam03", "cam05", "cam07", "cam09", "cam11"] {
        let p = d.path().join(format!("{cam}DLC.csv"));
        write_dlc_csv(&s, cam, &p);
        inputs.push(format!("{cam}={}", p.display()));
    }
    let out = d.path().join("imported/day1");
    let mut args = vec![
        "import".to_string(),
        out.display().to_string(),
        "--calibration".into(),
        s.join("calibration.toml").display().to_string(),
        "--format".into(),
        "dlc".into(),
    ];
    args.extend(inputs);
    let argv: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    let o = ipet(&argv);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("imported 6 cameras x 120 frames"));
    let o = ipet(&["check", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = ipet(&[
        "-q",
        "triangulate",
        out.to_str().unwrap(),
        "--stages",
        "robust,rts",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut z = ipet_core::npz::NpzIn::open(&out.join("triangulated/dog.npz")).unwrap();
    let est = z.f32("points", &[Some(120), Some(20), Some(3)]).unwrap();
    let gt = ipet_core::npz::NpzIn::open(&s.join("gt/dog.npz"))
        .unwrap()
        .f32("keypoints", &[Some(120), Some(20), Some(3)])
        .unwrap();
    let mut errs = Vec::new();
    for f in 0..120 {
        for j in 0..20 {
            if est[[f, j, 0]].is_finite() {
                let e: f32 = (0..3)
                    .map(|a| (est[[f, j, a]] - gt[[f, j, a]]).powi(2))
                    .sum::<f32>()
                    .sqrt();
                errs.push(e);
            }
        }
    }
    errs.sort_by(f32::total_cmp);
    assert!(errs.len() > 1200, "only {} points", errs.len());
    assert!(
        errs[errs.len() / 2] < 0.015,
        "median {} m",
        errs[errs.len() / 2]
    );
    // A camera the calibration does not have.
    let o = ipet(&[
        "import",
        d.path().join("x").to_str().unwrap(),
        "--calibration",
        s.join("calibration.toml").to_str().unwrap(),
        "--format",
        "dlc",
        "cam77=whatever.csv",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("unknown camera `cam77`"),
        "{}",
        stderr(&o)
    );
}

/// Two cameras (the smallest rig) stand a quarter turn apart and triangulate: two cameras on
/// opposite corners, both aimed at the centre, left the middle of the area unobservable and
/// every point was rejected.
#[test]
fn two_camera_sessions_triangulate() {
    let dir = tempfile::tempdir().unwrap();
    let s = synth_session(dir.path(), 4.0, 2, &[]);
    let o = ipet(&["triangulate", s.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = ipet_core::npz::NpzIn::open(&s.join("triangulated/dog.npz"))
        .unwrap()
        .f32("points", &[None, Some(20), Some(3)])
        .unwrap();
    let g = ipet_core::npz::NpzIn::open(&s.join("gt/dog.npz"))
        .unwrap()
        .f32("keypoints", &[None, Some(20), Some(3)])
        .unwrap();
    let mut errs: Vec<f64> = p
        .outer_iter()
        .zip(g.outer_iter())
        .flat_map(|(a, b)| {
            (0..20)
                .map(|j| {
                    (0..3)
                        .map(|c| f64::from(a[[j, c]] - b[[j, c]]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .collect::<Vec<_>>()
        })
        .filter(|d| d.is_finite())
        .collect();
    assert!(
        errs.len() * 2 > p.len() / 3,
        "coverage {} of {}",
        errs.len(),
        p.len() / 3
    );
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    assert!(median < 0.03, "median {median:.4} m");
}

/// `sync --audio-align A B`: the offset of B against A, its sign said in words, and with
/// --out a TOML of it. Two WAVs of the same noise, B delayed by 0.25 s.
#[test]
fn audio_align_prints_a_signed_offset_and_writes_it() {
    let have_ffmpeg = Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have_ffmpeg {
        eprintln!("ffmpeg not found: `make test` installs it");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let rate = 16000u32;
    let mut x: u64 = 12345;
    let noise: Vec<i16> = (0..rate * 4)
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 33) as i32 % 20000 - 10000) as i16
        })
        .collect();
    let write = |p: &Path, delay: usize| {
        let spec = hound::WavSpec {
            channels: 1,
            sample_rate: rate,
            bits_per_sample: 16,
            sample_format: hound::SampleFormat::Int,
        };
        let mut w = hound::WavWriter::create(p, spec).unwrap();
        for i in 0..noise.len() {
            w.write_sample(if i < delay { 0 } else { noise[i - delay] })
                .unwrap();
        }
        w.finalize().unwrap();
    };
    let (a, b) = (dir.path().join("a.wav"), dir.path().join("b.wav"));
    write(&a, 0);
    write(&b, 4000);
    let out = dir.path().join("offset.toml");
    let o = ipet(&[
        "sync",
        "--audio-align",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let so = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        so.contains("time + 0.25") && so.contains("ms later in"),
        "{so}"
    );
    let t: toml::Table = std::fs::read_to_string(&out).unwrap().parse().unwrap();
    let off = t["offset"].as_float().unwrap();
    assert!((off - 0.25).abs() < 1e-3, "{off}");
    let o = ipet(&[
        "sync",
        "--audio-align",
        b.to_str().unwrap(),
        a.to_str().unwrap(),
    ]);
    let so = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        so.contains("time - 0.25") && so.contains("ms earlier in"),
        "{so}"
    );
    assert!(!so.contains("+ -"), "{so}");
}
