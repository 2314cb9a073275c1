//! `ipet stats` (issue 18 part 7): the paper's Appendix D figures and the capture statistics,
//! checked against numbers recomputed here from the files themselves — on a synthetic
//! dataset (ground truth + one triangulated session) and on the real Pose2Sim detections.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, synth, test_data, text};
use ndarray::{ArrayD, IxDyn};
use ndarray_npy::NpzReader;
use serde_json::Value;
use std::path::Path;

fn npz(path: &Path, key: &str) -> ArrayD<f32> {
    let mut z = NpzReader::new(std::fs::File::open(path).unwrap()).unwrap();
    z.by_name(&format!("{key}.npy")).unwrap()
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn u64s(v: &Value) -> Vec<u64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect()
}

fn png_size(path: &Path) -> (u32, u32) {
    let img = image::open(path).unwrap();
    (img.width(), img.height())
}

/// Detection rows of `key` in `files` per keypoint: finite x, y and score > 0.
fn detected(files: &[std::path::PathBuf], key: &str, joints: usize) -> (u64, Vec<u64>) {
    let mut rows = 0u64;
    let mut d = vec![0u64; joints];
    for f in files {
        let a = npz(f, key);
        let n = a.shape()[0];
        rows += n as u64;
        for t in 0..n {
            for (j, dj) in d.iter_mut().enumerate() {
                let (x, y, s) = (a[[t, j, 0]], a[[t, j, 1]], a[[t, j, 2]]);
                if x.is_finite() && y.is_finite() && s.is_finite() && s > 0.0 {
                    *dj += 1;
                }
            }
        }
    }
    (rows, d)
}

#[test]
fn stats_of_a_synthetic_dataset_match_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    synth(&ds, &["--sessions", "3", "--seconds", "4", "--seed", "5"]);
    let s1 = ds.join("sessions/s0001");
    let o = ipet(&["-q", "triangulate", s1.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let out = dir.path().join("stats");
    let o = ipet(&[
        "stats",
        ds.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("3 clips"), "{}", text(&o));
    for f in [
        "bones.png",
        "embedding.png",
        "separation.png",
        "detections.png",
        "reprojection.png",
        "stats.md",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    assert_eq!(png_size(&out.join("embedding.png")), (1280, 720));
    let st = json(&out.join("stats.json"));
    let clips = st["clips"].as_array().unwrap();
    assert_eq!(clips.len(), 3);
    assert_eq!(st["bones"].as_array().unwrap().len(), 19);
    let bones: Vec<String> = st["bones"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_str().unwrap().to_string())
        .collect();
    let skel = ipet_core::skeleton::Skeleton::dog();
    for c in clips {
        let id = c["session"].as_str().unwrap();
        let root = ds.join("sessions").join(id);
        // auto: the triangulated session from its triangulation, the others from gt
        let want = if id == "s0001" { "triangulated" } else { "gt" };
        assert_eq!(c["source"], want, "{id}");
        // per-clip bone lengths against the generator's own (gt `bone_lengths`: joint -> parent)
        let gt = npz(&root.join("gt/dog.npz"), "bone_lengths");
        let tol = if id == "s0001" { 0.06 } else { 0.03 }; // soft landmarks; triangulation noise
        for (k, (ch, _)) in skel.bones().iter().enumerate() {
            let got = c["bone_lengths_m"][k].as_f64().unwrap();
            let truth = f64::from(gt[IxDyn(&[*ch])]);
            assert!(
                (got - truth).abs() <= tol * truth + 0.003,
                "{id} {}: {got:.4} vs gt {truth:.4}",
                bones[k]
            );
        }
    }
    // the triangulated clip's coverage and source fractions, recounted from its npz
    let tri = s1.join("triangulated/dog.npz");
    let p = npz(&tri, "points");
    let n = p.len() / 3;
    let finite = p
        .as_slice()
        .unwrap()
        .chunks(3)
        .filter(|c| c.iter().all(|v| v.is_finite()))
        .count();
    let c1 = clips.iter().find(|c| c["session"] == "s0001").unwrap();
    let cov = c1["coverage"].as_f64().unwrap();
    assert!((cov - finite as f64 / n as f64).abs() < 1e-12, "{cov}");
    let frac: f64 = ["measured", "smoothed", "filled"]
        .iter()
        .map(|k| c1[k].as_f64().unwrap())
        .sum();
    assert!(
        (frac - cov).abs() < 1e-12,
        "measured + smoothed + filled = coverage"
    );
    assert!(clips.iter().filter(|c| c["coverage"].is_null()).count() == 2);
    // detection rates per camera over the three sessions, recounted
    let cams = st["cameras"].as_object().unwrap();
    assert!(!cams.is_empty());
    for (cam, v) in cams {
        let files: Vec<_> = (1..=3)
            .map(|i| ds.join(format!("sessions/s000{i}/keypoints2d/{cam}.npz")))
            .collect();
        let (rows, d) = detected(&files, "dog", 20);
        assert_eq!(v["frames"].as_u64().unwrap(), rows, "{cam}");
        let got = u64s(&v["detected"]);
        assert_eq!(got, d, "{cam}");
        // every detection was tested against the session's human mask
        let tested = v["mask_tested"].as_u64().unwrap();
        assert_eq!(tested, d.iter().sum::<u64>(), "{cam}");
        assert!(v["masked"].as_u64().unwrap() < tested);
    }
    // three dogs: an embedding for each clip and a silhouette in [-1, 1]
    assert_eq!(st["dogs"].as_array().unwrap().len(), 3);
    let ex0 = st["explained"][0].as_f64().unwrap();
    assert!(ex0 > 0.5 && ex0 <= 1.0, "{ex0}");
    let sil = st["silhouette"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&sil));
    let md = std::fs::read_to_string(out.join("stats.md")).unwrap();
    assert!(md.contains("| TailBase-Withers |"), "{md}");
}

#[test]
fn stats_of_the_real_pose2sim_capture() {
    let dir = tempfile::tempdir().unwrap();
    let s = dir.path().join("t01");
    let data = test_data("pose2sim");
    let calib = data.join("Calib_qualisys.toml");
    let mut args: Vec<String> = [
        "-q",
        "import",
        s.to_str().unwrap(),
        "--calibration",
        calib.to_str().unwrap(),
        "--format",
        "openpose",
        "--skeleton",
        "body",
        "--fps",
        "60",
    ]
    .iter()
    .map(|x| x.to_string())
    .collect();
    for c in 1..=4 {
        args.push(format!(
            "cam_0{c}={}",
            data.join(format!("S00_P00_T01_BalancingTrial/pose/cam0{c}_json"))
                .display()
        ));
    }
    let o = ipet(&args);
    assert!(o.status.success(), "{}", text(&o));
    let o = ipet(&[
        "-q",
        "triangulate",
        s.to_str().unwrap(),
        "--skeleton",
        "body",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let out = dir.path().join("st");
    let o = ipet(&[
        "stats",
        s.to_str().unwrap(),
        "--skeleton",
        "body",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let st = json(&out.join("stats.json"));
    assert_eq!(st["skeleton"], "body");
    let cams = st["cameras"].as_object().unwrap();
    assert_eq!(cams.len(), 4);
    for (cam, v) in cams {
        let (rows, d) = detected(&[s.join(format!("keypoints2d/{cam}.npz"))], "body", 24);
        assert_eq!(v["frames"].as_u64().unwrap(), rows);
        let got = u64s(&v["detected"]);
        assert_eq!(got, d, "{cam}");
        // a person seen in every frame: the pelvis (mid-hip) detected in nearly all of them
        assert!(
            d[0] as f64 >= 0.95 * rows as f64,
            "{cam}: pelvis {} / {rows}",
            d[0]
        );
    }
    // the reprojection summary is the median of the npz's `error` over the points estimated
    // at frames with detections (source 1 or 2)
    let tri = s.join("triangulated/body.npz");
    let e = npz(&tri, "error");
    let mut z = NpzReader::new(std::fs::File::open(&tri).unwrap()).unwrap();
    let src: ArrayD<u8> = z.by_name("source.npy").unwrap();
    let mut v: Vec<f64> = e
        .iter()
        .zip(src.iter())
        .filter(|(e, s)| e.is_finite() && matches!(**s, 1 | 2))
        .map(|(e, _)| f64::from(*e))
        .collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let med = 0.5 * (v[(n - 1) / 2] + v[n / 2]);
    let got = st["reprojection_median_px"].as_f64().unwrap();
    assert!((got - med).abs() < 1e-6, "{got} vs {med}");
    assert!(got < 25.0, "real detections reproject at {got} px");
    let (w, h) = png_size(&out.join("detections.png"));
    assert!(w >= 720 && h >= 24 * 30, "{w}x{h}");
}

#[test]
fn stats_errors_name_the_file_and_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    let o = ipet(&["stats", missing.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = text(&o);
    assert!(e.contains("nope") && e.contains("no such file"), "{e}");
    // a folder that is neither a dataset nor a session
    let o = ipet(&["stats", dir.path().to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("neither dataset.toml nor session.toml"),
        "{}",
        text(&o)
    );
    let ds = dir.path().join("ds");
    synth(&ds, &["--sessions", "1", "--seconds", "2"]);
    let o = ipet(&["stats", ds.to_str().unwrap(), "--source", "fit"]);
    assert!(!o.status.success());
    let e = text(&o);
    assert!(
        e.contains("fit/dog.npz") && e.contains("--source auto"),
        "{e}"
    );
    let o = ipet(&["stats", ds.to_str().unwrap(), "--source", "guess"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("expected auto, gt, triangulated or fit"));
    assert!(!ds.join("stats").exists(), "nothing written on an error");
}
