//! ipet plays its own glb (issue 18 part 4): `fit/dog.glb` loaded by the viewer is the same
//! animated mesh as `fit/dog.npz` (every vertex of every frame), upright in ipet's z-up
//! world, and a frame rendered from the glb matches the same frame rendered from the npz.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, synth, text};
use ipet_core::npz::NpzIn;

#[test]
fn fit_glb_plays_back_as_the_fit_npz() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    synth(
        &ds,
        &[
            "--sessions",
            "1",
            "--seconds",
            "2",
            "--cameras",
            "2",
            "--fps",
            "30",
        ],
    );
    let s = ds.join("sessions/s0001");
    let o = ipet(&["-q", "fit", s.to_str().unwrap(), "--input", "gt"]);
    assert!(o.status.success(), "{}", text(&o));
    let npz = s.join("fit/dog.npz");
    let glb = s.join("fit/dog.glb");
    let mut z = NpzIn::open(&npz).unwrap();
    let v = z.f32("vertices", &[None, None, Some(3)]).unwrap();
    let fps = z.read::<f64>("fps", &[Some(1)]).unwrap()[[0]];
    let (frames, verts) = (v.shape()[0], v.shape()[1]);
    let m = viewer::gltf_play::load(&glb, fps, None).unwrap();
    assert_eq!((m.frames, m.verts), (frames, verts));
    let mut worst = 0.0f32;
    for f in 0..frames {
        for (k, p) in m.frame(f).iter().enumerate() {
            for c in 0..3 {
                worst = worst.max((p[c] - v[[f, k, c]]).abs());
            }
        }
    }
    assert!(worst < 1e-3, "glb vs npz vertices: {worst} m");
    // upright: the mesh stands on the floor (z up), not on its side
    let zs: Vec<f32> = m.frame(0).iter().map(|p| p[2]).collect();
    let (lo, hi) = zs
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &z| (a.min(z), b.max(z)));
    assert!(lo > -0.05 && hi > 0.15, "z range {lo}..{hi}");

    // the same frame rendered from both files
    let cam = "orbit:-60,20,1.6,0,0,0.25";
    let png = |input: &std::path::Path, out: &str| {
        let out = dir.path().join(out);
        let o = ipet(&[
            "-q",
            "render",
            input.to_str().unwrap(),
            "--frames",
            "40",
            "--camera",
            cam,
            "--size",
            "320x240",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        image::open(&out).unwrap().to_rgba8()
    };
    let a = png(&glb, "glb.png");
    let b = png(&npz, "npz.png");
    assert_eq!(a.dimensions(), b.dimensions());
    let differ = a
        .pixels()
        .zip(b.pixels())
        .filter(|(p, q)| (0..3).any(|i| (p[i] as i32 - q[i] as i32).abs() > 24))
        .count();
    let lit = a
        .pixels()
        .filter(|p| p[0] as u32 + p[1] as u32 + p[2] as u32 > 300)
        .count();
    assert!(lit > 500, "the dog is drawn ({lit} bright pixels)");
    assert!(
        differ < a.pixels().len() / 100,
        "{differ} of {} pixels differ between the glb and the npz frame",
        a.pixels().len()
    );
}
