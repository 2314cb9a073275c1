//! `ipet generate --glb`: the generated dog motion is fitted with the built-in dog body model
//! (smal-fit) and written as an animated, skinned glTF binary. Runs the committed small bundle
//! on a synthetic session (ONNX Runtime from the repository's `.venv`, `make setup-python`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, text};

use std::path::Path;

#[test]
fn generate_writes_an_animated_skinned_glb_close_to_the_generated_keypoints() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let o = ipet(&[
        "-q",
        "synth",
        "--out",
        ds.to_str().unwrap(),
        "--sessions",
        "1",
        "--seconds",
        "5",
        "--cameras",
        "2",
        "--seed",
        "3",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let session = ds.join("sessions/s0001");
    let npz = dir.path().join("dog.npz");
    let glb = dir.path().join("dog.glb");
    let o = ipet(&[
        "--threads",
        "2",
        "generate",
        "--model",
        root.join("models/ipmg-small").to_str().unwrap(),
        "--human",
        session.to_str().unwrap(),
        "--samples",
        "1",
        "--seed",
        "5",
        "--out",
        npz.to_str().unwrap(),
        "--glb",
        glb.to_str().unwrap(),
    ]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    // The fit's mean keypoint error, as printed.
    let err_mm: f64 = out
        .split("mean keypoint error ")
        .nth(1)
        .and_then(|s| s.split(" mm").next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("no fit error in: {out}"));
    assert!(err_mm < 60.0, "fit error {err_mm} mm");

    let frames = 300; // 5 s at the session's 60 fps
    let (doc, buffers, _) = gltf::import(&glb).unwrap();
    assert_eq!(doc.skins().count(), 1);
    let skin = doc.skins().next().unwrap();
    assert!(
        skin.joints().count() >= 20,
        "{} joints",
        skin.joints().count()
    );
    assert_eq!(doc.animations().count(), 1);
    let anim = doc.animations().next().unwrap();
    let mut root_track = None;
    for ch in anim.channels() {
        let r = ch.reader(|b| Some(&buffers[b.index()]));
        let times: Vec<f32> = r.read_inputs().unwrap().collect();
        assert_eq!(
            times.len(),
            frames,
            "keyframes of node {}",
            ch.target().node().index()
        );
        assert!((times[frames - 1] - (frames - 1) as f32 / 60.0).abs() < 1e-4);
        if let Some(gltf::animation::util::ReadOutputs::Translations(t)) = r.read_outputs() {
            root_track = Some(t.collect::<Vec<[f32; 3]>>());
        }
    }
    // The root translation follows the generated dog: within 0.25 m of the keypoints' centroid
    // on average (the model root is a body joint, not the centroid).
    let root_track = root_track.expect("a translation channel");
    let kp: ndarray::Array4<f64> = ndarray_npy::NpzReader::new(std::fs::File::open(&npz).unwrap())
        .unwrap()
        .by_name("keypoints")
        .unwrap();
    assert_eq!(kp.shape(), &[1, frames, 20, 3]);
    let mut d = 0.0;
    for (f, t) in root_track.iter().enumerate() {
        let c: Vec<f64> = (0..3)
            .map(|a| (0..20).map(|j| kp[[0, f, j, a]]).sum::<f64>() / 20.0)
            .collect();
        d += ((t[0] as f64 - c[0]).powi(2)
            + (t[1] as f64 - c[1]).powi(2)
            + (t[2] as f64 - c[2]).powi(2))
        .sqrt();
    }
    let mean = d / frames as f64;
    assert!(
        mean < 0.25,
        "root track {mean} m from the keypoints' centroid"
    );
}
