//! `ipet generate` on a captured session without `gt/`: the human comes from the chain
//! 2D detections → `ipet triangulate` (dog, body, hands) → `ipet fit --skeleton body` →
//! `ipet generate`, and the human inputs it builds are close to the synthetic ground truth.
//! Runs the committed small bundle (ONNX Runtime from `.venv`, `make setup-python`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, text};

use ipmg_infer::human::{from_aa, read_input, HumanSource};
use std::path::{Path, PathBuf};

fn ok(args: &[&str]) -> String {
    let o = ipet(args);
    let t = text(&o);
    assert!(o.status.success(), "ipet {}: {t}", args.join(" "));
    t
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

/// Mean and max distance (mm) over frames and points.
fn mm<const N: usize>(a: &[[[f64; 3]; N]], b: &[[[f64; 3]; N]]) -> (f64, f64) {
    let d: Vec<f64> = a
        .iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| 1000.0 * dist(p, q)))
        .collect();
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    (mean, d.iter().copied().fold(0.0, f64::max))
}

fn read_kp(p: &Path) -> ndarray::Array4<f64> {
    ndarray_npy::NpzReader::new(std::fs::File::open(p).unwrap())
        .unwrap()
        .by_name("keypoints")
        .unwrap()
}

#[test]
fn generate_runs_on_a_captured_session_without_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/ipmg-small");
    let model = model.to_str().unwrap();
    ok(&[
        "-q",
        "synth",
        "--out",
        ds.to_str().unwrap(),
        "--sessions",
        "1",
        "--seconds",
        "4",
        "--fps",
        "30",
        "--cameras",
        "12",
        "--seed",
        "3",
    ]);
    let gt_session = ds.join("sessions/s0001");
    let cap = dir.path().join("capture/s0001");
    copy_dir(&gt_session, &cap);
    std::fs::remove_dir_all(cap.join("gt")).unwrap();
    let s = cap.to_str().unwrap();

    // no human yet: the error names the commands
    let o = ipet(&["generate", "--model", model, "--human", s]);
    let e = text(&o);
    assert!(!o.status.success());
    assert!(
        e.contains("fit/body.npz: not found")
            && e.contains("--skeleton hands`")
            && e.contains("ipet fit"),
        "{e}"
    );
    assert_eq!(e.trim().lines().count(), 1, "{e}");

    for sk in ["dog", "body", "hands"] {
        ok(&["--threads", "2", "-q", "triangulate", s, "--skeleton", sk]);
    }
    let o = ipet(&["generate", "--model", model, "--human", s]);
    let e = text(&o);
    assert!(!o.status.success());
    assert!(
        e.contains(&format!("run `ipet fit {s} --skeleton body`")),
        "{e}"
    );
    ok(&["--threads", "2", "-q", "fit", s, "--skeleton", "body"]);

    let out = ok(&[
        "--threads",
        "2",
        "generate",
        "--model",
        model,
        "--human",
        s,
        "--top-k",
        "1",
    ]);
    println!("{out}");
    assert!(
        out.lines().next().unwrap().starts_with(&format!(
            "human: capture (no gt/human.npz): body {s}/fit/body.npz"
        )),
        "{out}"
    );
    assert!(out.contains("triangulated/dog.npz `points`"), "{out}");
    let gen = cap.join("generated/ipmg.npz");
    let kp = read_kp(&gen);
    assert_eq!(kp.shape(), &[1, 120, 20, 3]);
    assert!(kp.iter().all(|v| v.is_finite()));

    // the human inputs built from the capture against the ground truth's
    let c = read_input(&cap, None).unwrap();
    let g = read_input(&gt_session, None).unwrap();
    assert!(matches!(c.origin, HumanSource::Capture(_)));
    assert!(matches!(g.origin, HumanSource::GroundTruth(_)));
    let (c, g) = (c.motion, g.motion);
    let (body_mean, body_max) = mm(&c.joints, &g.joints);
    let (hand_mean, hand_max) = mm(&c.hands, &g.hands);
    let mut ang: Vec<f64> = c
        .hand_pose
        .iter()
        .zip(&g.hand_pose)
        .flat_map(|(x, y)| {
            x.iter().zip(y).map(|(a, b)| {
                let tr = (from_aa(a).transpose() * from_aa(b)).trace();
                (0.5 * (tr - 1.0)).clamp(-1.0, 1.0).acos().to_degrees()
            })
        })
        .collect();
    ang.sort_by(f64::total_cmp);
    let ang_med = ang[ang.len() / 2];

    // and the dog generated from each (greedy, so only the human input differs)
    let gt_gen = dir.path().join("gt_gen.npz");
    ok(&[
        "--threads",
        "2",
        "-q",
        "generate",
        "--model",
        model,
        "--human",
        gt_session.to_str().unwrap(),
        "--top-k",
        "1",
        "--out",
        gt_gen.to_str().unwrap(),
    ]);
    let kg = read_kp(&gt_gen);
    let dog_mm = 1000.0
        * kp.iter()
            .zip(kg.iter())
            .collect::<Vec<_>>()
            .chunks(3)
            .map(|c| c.iter().map(|(a, b)| (*a - *b).powi(2)).sum::<f64>().sqrt())
            .sum::<f64>()
        / (kp.len() / 3) as f64;
    println!(
        "capture vs gt inputs: body joints mean {body_mean:.1} mm (max {body_max:.1}), hand keypoints mean {hand_mean:.1} mm (max {hand_max:.1}), finger rotations median {ang_med:.1} deg; greedy dog keypoints differ by {dog_mm:.0} mm on average"
    );
    assert!(body_mean < 30.0, "body joints {body_mean:.1} mm from gt");
    assert!(hand_mean < 15.0, "hand keypoints {hand_mean:.1} mm from gt");
    assert!(ang_med < 15.0, "finger rotations {ang_med:.1} deg from gt");
}
