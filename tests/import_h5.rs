//! `ipet import --format dlc` on DeepLabCut's real `.h5` files (`tests/data/deeplabcut/`,
//! LGPL-3.0, see its README): the session it writes equals the one from the matching CSV, for a
//! single-animal camera pair and every individual of a multi-animal file; `--format sleap` on
//! generated files in SLEAP's analysis layout (`tests/data/sleap/`, NOT real SLEAP output).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, stderr};

use std::path::{Path, PathBuf};
use std::process::Output;

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

const CAM1: &str = "deeplabcut/vid1_camera-1DLC_resnet50_TESTNov4shuffle1_10filtered";
const CAM2: &str = "deeplabcut/vid1_camera-2DLC_resnet50_TESTNov4shuffle2_10filtered";
const MULTI: &str = "deeplabcut/m3v1mp4shortDLC_effnet_b0_multi_mouseApr12shuffle1_5_el_filtered";

/// A `--joint-map` TOML file of `source = "dog joint"` lines.
fn joint_map(dir: &Path, name: &str, pairs: &[(&str, &str)]) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    let text: String = pairs
        .iter()
        .map(|(s, t)| format!("{s} = \"{t}\"\n"))
        .collect();
    std::fs::write(&p, text).unwrap();
    p
}

const BODYPARTS: [(&str, &str); 3] = [
    ("bodypart1", "Nose"),
    ("bodypart2", "Withers"),
    ("bodypart3", "TailBase"),
];

/// `ipet import OUT --calibration <7-camera anipose> --format F --joint-map MAP [extra] INPUTS`.
fn import(
    out: &Path,
    format: &str,
    map: &Path,
    extra: &[&str],
    inputs: &[(&str, PathBuf)],
) -> Output {
    let mut args: Vec<String> = vec![
        "import".into(),
        out.display().to_string(),
        "--calibration".into(),
        data("../fixtures/anipose/calib__7cam-allen-mouse__calibration.toml")
            .display()
            .to_string(),
        "--format".into(),
        format.into(),
        "--joint-map".into(),
        map.display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    for (cam, p) in inputs {
        args.push(format!("{cam}={}", p.display()));
    }
    ipet(&args)
}

fn keypoints2d(session: &Path, cam: &str) -> ndarray::ArrayD<f32> {
    ipet_core::npz::NpzIn::open(&session.join(format!("keypoints2d/{cam}.npz")))
        .unwrap()
        .f32("dog", &[None, Some(20), Some(3)])
        .unwrap()
}

/// Bit-for-bit equality, NaN matching NaN.
fn assert_identical(a: &ndarray::ArrayD<f32>, b: &ndarray::ArrayD<f32>) {
    assert_eq!(a.shape(), b.shape());
    for (x, y) in a.iter().zip(b.iter()) {
        assert!(
            (x.is_nan() && y.is_nan()) || x.to_bits() == y.to_bits(),
            "{x} vs {y}"
        );
    }
}

#[test]
fn import_dlc_h5_session_equals_csv_session() {
    let d = tempfile::tempdir().unwrap();
    let mut single = BODYPARTS.to_vec();
    single.push(("objectA", "L_F_Paw"));
    let map = joint_map(d.path(), "single", &single);
    let (h5, csv) = (d.path().join("h5"), d.path().join("csv"));
    let ext = |stem: &str, e: &str| data(&format!("{stem}.{e}"));
    let o = import(
        &h5,
        "dlc",
        &map,
        &[],
        &[("cam088", ext(CAM1, "h5")), ("cam091", ext(CAM2, "h5"))],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("imported 2 cameras x 12 frames"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let o = import(
        &csv,
        "dlc",
        &map,
        &[],
        &[("cam088", ext(CAM1, "csv")), ("cam091", ext(CAM2, "csv"))],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for cam in ["cam088", "cam091"] {
        let (a, b) = (keypoints2d(&h5, cam), keypoints2d(&csv, cam));
        assert_eq!(a.shape(), &[12, 20, 3]);
        assert_identical(&a, &b);
        // Nose (bodypart1) is detected in every frame of these files.
        assert!((0..12).all(|f| a[[f, 4, 2]] > 0.0));
    }
    let o = ipet(&["check".to_string(), h5.display().to_string()]);
    assert!(o.status.success(), "{}", stderr(&o));

    // Multi-animal: every individual, .h5 against .csv.
    let animal = joint_map(d.path(), "animal", &BODYPARTS);
    let corners = joint_map(
        d.path(),
        "corners",
        &[("corner1", "L_F_Paw"), ("corner2", "R_F_Paw")],
    );
    for ind in ["individual1", "individual2", "individual3", "single"] {
        let map = if ind == "single" { &corners } else { &animal };
        let (a, b) = (
            d.path().join(format!("{ind}-h5")),
            d.path().join(format!("{ind}-csv")),
        );
        for (out, e) in [(&a, "h5"), (&b, "csv")] {
            let o = import(
                out,
                "dlc",
                map,
                &["--individual", ind],
                &[("cam088", ext(MULTI, e))],
            );
            assert!(o.status.success(), "{ind} {e}: {}", stderr(&o));
        }
        let (ka, kb) = (keypoints2d(&a, "cam088"), keypoints2d(&b, "cam088"));
        assert_eq!(ka.shape(), &[31, 20, 3]);
        assert_identical(&ka, &kb);
    }

    // One-line errors that name the file.
    let o = import(
        &d.path().join("x"),
        "dlc",
        &animal,
        &["--individual", "mouse7"],
        &[("cam088", data(&format!("{MULTI}.h5")))],
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("no individual `mouse7`; the file has `individual1`"),
        "{e}"
    );
    assert_eq!(e.trim_end().lines().count(), 1, "{e}");
    let o = import(
        &d.path().join("x"),
        "dlc",
        &map,
        &[],
        &[("cam088", data("deeplabcut/CollectedData_Mackenzie.h5"))],
    );
    assert!(!o.status.success());
    assert!(
        stderr(&o)
            .contains("CollectedData_Mackenzie.h5: bodypart `Hand` has no `likelihood` column"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn import_sleap_analysis_generated_file() {
    // tests/data/sleap holds generated files in SLEAP's layout, not real SLEAP output.
    let d = tempfile::tempdir().unwrap();
    let map = joint_map(
        d.path(),
        "sleap",
        &[
            ("nose", "Nose"),
            ("left_ear", "L_EarBase"),
            ("right_ear", "R_EarBase"),
            ("tail_base", "TailBase"),
        ],
    );
    let out = d.path().join("s");
    let o = import(
        &out,
        "sleap",
        &map,
        &["--individual", "mouse_b"],
        &[("cam088", data("sleap/two_mice.analysis.h5"))],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let k = keypoints2d(&out, "cam088");
    assert_eq!(k.shape(), &[6, 20, 3]);
    // mouse_b (track 1), frame 0, nose: x = 100 + 50, y = 200.25, score 0.45.
    assert_eq!(
        [k[[0, 4, 0]], k[[0, 4, 1]], k[[0, 4, 2]]],
        [150.0, 200.25, 0.45]
    );
    // Absent in frame 2 (track_occupancy 0).
    assert!((0..20).all(|j| k[[2, j, 2]] == 0.0 && k[[2, j, 0]].is_nan()));
    let o = import(
        &d.path().join("s2"),
        "sleap",
        &map,
        &[],
        &[("cam088", data(&format!("{CAM1}.h5")))],
    );
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains(
            "no dataset `tracks`; this is a DeepLabCut file; import it with --format dlc"
        ),
        "{}",
        stderr(&o)
    );
}
