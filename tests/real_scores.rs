//! Issue 16.3, scores as they come: the synthetic detector with a real detector's score
//! distribution (`ipet synth --scores openpose`: OpenPose BODY_25B's quantiles from the real
//! Pose2Sim detections) — the scores then look like the real file's, and the triangulation
//! (whose thresholds come from the clip's own score distribution) is as good as with the
//! built-in scores on the same scene.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, synth, text};
use ndarray::ArrayD;
use ndarray_npy::NpzReader;
use std::path::Path;

fn scores(session: &Path, cam: &str) -> Vec<f32> {
    let f = session.join(format!("keypoints2d/{cam}.npz"));
    let mut z = NpzReader::new(std::fs::File::open(f).unwrap()).unwrap();
    let a: ArrayD<f32> = z.by_name("dog.npy").unwrap();
    let mut s: Vec<f32> = a
        .outer_iter()
        .flat_map(|fr| fr.outer_iter().map(|k| k[2]).collect::<Vec<_>>())
        .filter(|v| *v > 0.0)
        .collect();
    s.sort_by(f32::total_cmp);
    s
}

fn report(session: &Path) -> toml::Value {
    let t = std::fs::read_to_string(session.join("triangulated/dog_report.toml")).unwrap();
    toml::from_str(&t).unwrap()
}

#[test]
fn real_score_distribution_and_the_triangulation_holds() {
    let dir = tempfile::tempdir().unwrap();
    let (m, o) = (dir.path().join("model"), dir.path().join("openpose"));
    let flags = ["--sessions", "1", "--seconds", "6", "--seed", "12"];
    synth(&m, &flags);
    let mut f2 = flags.to_vec();
    f2.extend(["--scores", "openpose"]);
    synth(&o, &f2);
    let (sm, so) = (m.join("sessions/s0001"), o.join("sessions/s0001"));
    let (a, b) = (scores(&sm, "cam01"), scores(&so, "cam01"));
    assert_eq!(
        a.len(),
        b.len(),
        "the same detections, only their scores differ"
    );
    let med = |v: &[f32]| v[v.len() / 2];
    assert!(med(&a) > 0.85, "built-in median {}", med(&a));
    assert!(
        (med(&b) - 0.642).abs() < 0.01,
        "openpose median {}",
        med(&b)
    );
    assert!(
        (b[b.len() / 10] - 0.452).abs() < 0.02,
        "openpose p10 {}",
        b[b.len() / 10]
    );
    let mut mpjpe = Vec::new();
    for s in [&sm, &so] {
        let out = ipet(&["-q", "triangulate", s.to_str().unwrap()]);
        assert!(out.status.success(), "{}", text(&out));
        let r = report(s);
        let last = r["stage"].as_array().unwrap().last().unwrap().clone();
        assert!(last["coverage"].as_float().unwrap() > 0.99);
        mpjpe.push(last["mpjpe_mean_mm"].as_float().unwrap());
        // the two-view score minimum follows the clip's scores
        let rob = &r["robust"];
        let p10 = rob["score_p10"].as_float().unwrap();
        assert!((rob["two_view_min_score"].as_float().unwrap() - p10).abs() < 1e-3);
    }
    assert!(
        mpjpe[1] <= 1.15 * mpjpe[0],
        "MPJPE with real-like scores {:.2} mm vs built-in {:.2} mm",
        mpjpe[1],
        mpjpe[0]
    );
}
