//! Loading layers from the formats of docs/FORMATS.md (no GPU needed).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipet_core::npz::NpzOut;
use ndarray::{Array1, Array2, Array3, Array4};
use std::path::{Path, PathBuf};
use viewer::data::{self, LoadOptions, ScalarKind, SkelKind};
use viewer::ViewerError;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/session")
}

fn gt_dog() -> Array3<f32> {
    let a = ipet_core::npz::read_one::<f32>(
        &fixture().join("gt/dog.npz"),
        "keypoints",
        &[None, Some(20), Some(3)],
    )
    .unwrap();
    a.into_dimensionality().unwrap()
}

#[test]
fn session_folder_gives_gt_and_triangulated_layers_with_marks_audio_and_caption() {
    let mut pr = data::load(&[fixture()], &LoadOptions::default()).unwrap();
    let names: Vec<&str> = pr.layers.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(names, ["gt", "triangulated"]);
    let gt = &pr.layers[0];
    let kinds: Vec<SkelKind> = gt.parts.iter().map(|p| p.kind).collect();
    assert_eq!(kinds, [SkelKind::Dog, SkelKind::Body, SkelKind::Hands]);
    assert_eq!(gt.frames(), 160);
    assert_eq!((pr.fps, pr.frames), (20.0, 160));
    let tri = pr.layers[1].part(SkelKind::Dog).unwrap();
    assert_eq!(tri.scalar.as_ref().unwrap().0, ScalarKind::ErrorPx);
    // The command word of session.toml is a timeline mark at its exact times.
    let m = pr.marks();
    assert_eq!(m.len(), 1);
    assert_eq!(m[0].label, "jump");
    assert!((m[0].start - 2.010303).abs() < 1e-9 && (m[0].end - 3.099753).abs() < 1e-9);
    assert_eq!(pr.caption(), "The trainer commands the dog to jump.");
    let w = pr.session.as_ref().unwrap().waveform.as_ref().unwrap();
    assert!((w.seconds - 8.0).abs() < 1e-6, "{}", w.seconds);
    assert_eq!(w.bins.len(), 4000);
    // The clap is loud: the envelope peak is well above the noise floor.
    let peak = w.bins.iter().map(|b| b.1).fold(0.0f32, f32::max);
    assert!(peak > 0.2, "peak {peak}");
    // Detections and masks of cam01 load on demand; cam02's files were removed.
    let s = pr.session.as_mut().unwrap();
    let d = s.detections("cam01").unwrap();
    assert_eq!(d.parts.len(), 3);
    assert_eq!((d.parts[0].1, d.parts[0].2), (160, 20));
    assert!(s.detections("cam02").is_none());
    let mk = s.masks("cam01").unwrap();
    assert_eq!((mk.frames, mk.scale), (160, 8));
    assert_eq!((mk.height, mk.width), (135, 240));
    // No alignment note: every layer has 160 frames at 20 fps.
    assert!(
        pr.notes.iter().all(|n| !n.starts_with("aligned by time")),
        "{:?}",
        pr.notes
    );
}

#[test]
fn triangulation_is_close_to_ground_truth_and_mpjpe_is_exact() {
    let pr = data::load(&[fixture()], &LoadOptions::default()).unwrap();
    let mut sum = 0.0;
    for f in 0..pr.frames {
        let m = data::layer_mpjpe(&pr, 1, 0, f);
        assert_eq!(m.len(), 1);
        assert_eq!(m[0].0, SkelKind::Dog);
        sum += m[0].1;
    }
    let mean_mm = sum / pr.frames as f64 * 1000.0;
    // The triangulation of the synthetic session is good to a few centimetres.
    assert!(mean_mm < 40.0 && mean_mm > 0.1, "mean MPJPE {mean_mm} mm");
    // Exact: shifting every joint by 0.1 m gives 100 mm.
    let a = [[0.0f32, 0.0, 0.0], [1.0, 2.0, 3.0]];
    let b = [[0.1f32, 0.0, 0.0], [1.0, 2.1, 3.0]];
    assert!((data::mpjpe(&a, &b).unwrap() - 0.1).abs() < 1e-6);
    let n = [[f32::NAN, 0.0, 0.0], [1.0, 2.0, 3.0]];
    assert!((data::mpjpe(&n, &a).unwrap()).abs() < 1e-12);
}

fn write_generated(dir: &Path, samples: usize, frames: usize, fps: f32) -> PathBuf {
    let dog = gt_dog();
    let mut k = Array4::<f32>::zeros((samples, frames, 20, 3));
    for s in 0..samples {
        for f in 0..frames {
            for j in 0..20 {
                for c in 0..3 {
                    let src = dog[[(f * 2).min(dog.shape()[0] - 1), j, c]];
                    k[[s, f, j, c]] = src + if c == 0 { 0.5 * s as f32 } else { 0.0 };
                }
            }
        }
    }
    let p = dir.join("generated").join("ipmg.npz");
    NpzOut::new()
        .add("keypoints", k)
        .add("fps", Array1::from(vec![fps]))
        .write(&p)
        .unwrap();
    p
}

#[test]
fn generated_samples_become_layers_aligned_by_time() {
    let tmp = tempfile::tempdir().unwrap();
    let g = write_generated(tmp.path(), 3, 80, 10.0);
    let pr = data::load(&[fixture(), g], &LoadOptions::default()).unwrap();
    let names: Vec<&str> = pr.layers.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "gt",
            "triangulated",
            "gen:ipmg#0",
            "gen:ipmg#1",
            "gen:ipmg#2"
        ]
    );
    let g1 = &pr.layers[3];
    assert_eq!((g1.fps, g1.frames()), (10.0, 80));
    // 10 fps vs 20 fps: timeline frame 40 (t = 2 s) shows generated frame 20.
    assert_eq!(pr.layer_frame(g1, 40), Some(20));
    assert_eq!(pr.layer_frame(g1, 159), None, "past the layer's 8 s end");
    assert!(pr
        .notes
        .iter()
        .any(|n| n.starts_with("aligned by time (layers differ in fps)")));
    // Sample 1 is sample 0 shifted by 0.5 m: MPJPE exactly 500 mm.
    let m = data::layer_mpjpe(&pr, 3, 2, 40);
    assert!((m[0].1 - 0.5).abs() < 1e-6, "{m:?}");
    // --layers keeps only matching names.
    let lo = LoadOptions {
        layers: vec!["gen".into()],
        session: None,
        animation: None,
    };
    let g = tmp.path().join("generated/ipmg.npz");
    let only = data::load(&[fixture(), g], &lo).unwrap();
    assert_eq!(only.layers.len(), 3);
}

#[test]
fn fit_npz_loads_as_a_mesh_layer_and_glb_as_its_animation() {
    let tmp = tempfile::tempdir().unwrap();
    let dog = gt_dog();
    let frames: Vec<Vec<[f32; 3]>> = (0..dog.shape()[0])
        .map(|f| {
            (0..20)
                .map(|j| [dog[[f, j, 0]], dog[[f, j, 1]], dog[[f, j, 2]]])
                .collect()
        })
        .collect();
    let refs: Vec<&[[f32; 3]]> = frames.iter().map(|v| v.as_slice()).collect();
    let m = viewer::mesh::capsule_sequence(&refs, &ipet_core::Skeleton::dog().bones(), 0.03);
    let v = Array3::from_shape_vec(
        (m.frames, m.verts, 3),
        m.positions.iter().flatten().copied().collect(),
    )
    .unwrap();
    let f = Array2::from_shape_vec(
        (m.faces.len(), 3),
        m.faces.iter().flatten().map(|&x| x as i32).collect(),
    )
    .unwrap();
    let p = tmp.path().join("fit/dog.npz");
    NpzOut::new()
        .add("vertices", v)
        .add("faces", f)
        .add("keypoints", dog.clone())
        .write(&p)
        .unwrap();
    let pr = data::load(std::slice::from_ref(&p), &LoadOptions::default()).unwrap();
    let l = &pr.layers[0];
    let mesh = l.mesh.as_ref().unwrap();
    assert_eq!(
        (mesh.frames, mesh.verts, mesh.faces.len()),
        (160, m.verts, m.faces.len())
    );
    assert_eq!(l.part(SkelKind::Dog).unwrap().frames, 160);
    // No fps key and no session beside it: 60 fps, said in a note.
    assert_eq!(l.fps, 60.0);
    assert!(
        pr.notes.iter().any(|n| n.contains("assuming 60 fps")),
        "{:?}",
        pr.notes
    );

    // Fox.glb (skinned, 3 animations): its first animation ("Survey", 3.4 s) played at the
    // layer's 60 fps, upright in z-up (its legs below its back), moving
    let fox = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/Fox.glb");
    let pr = data::load(&[fox], &LoadOptions::default()).unwrap();
    let mesh = pr.layers[0].mesh.as_ref().unwrap();
    assert_eq!(mesh.verts, 1728);
    assert_eq!(mesh.faces.len(), 576);
    assert!((200..=215).contains(&mesh.frames), "{} frames", mesh.frames);
    let (a, b) = (mesh.frame(0), mesh.frame(mesh.frames / 2));
    let moved = a
        .iter()
        .zip(b)
        .map(|(p, q)| (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f32>().sqrt())
        .fold(0.0f32, f32::max);
    assert!(moved > 1.0, "the fox does not move ({moved})");
    let ext = |k: usize| {
        let (lo, hi) = a
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), p| (l.min(p[k]), h.max(p[k])));
        (lo, hi)
    };
    let (zlo, zhi) = ext(2);
    let (ylo, yhi) = ext(1);
    assert!(
        zlo > -1.0 && zhi > 40.0,
        "z {zlo}..{zhi}: not standing on the floor"
    );
    assert!(
        zhi - zlo < 1.5 * (yhi - ylo).max(ext(0).1 - ext(0).0),
        "taller than long"
    );
}

#[test]
fn bad_inputs_give_one_line_errors_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nope");
    let e = data::load(std::slice::from_ref(&missing), &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, ViewerError::Missing(_)));
    assert!(
        e.to_string().contains("nope: no such file or folder"),
        "{e}"
    );

    // A dog array with 19 joints in gt/dog.npz.
    let s = tmp.path().join("s");
    std::fs::create_dir_all(s.join("gt")).unwrap();
    std::fs::copy(fixture().join("session.toml"), s.join("session.toml")).unwrap();
    NpzOut::new()
        .add("keypoints", Array3::<f32>::zeros((160, 19, 3)))
        .write(&s.join("gt/dog.npz"))
        .unwrap();
    let e = data::load(std::slice::from_ref(&s), &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("gt/dog.npz") && e.contains("keypoints") && e.contains("(*, 20, 3)"),
        "{e}"
    );
    assert!(!e.contains('\n'));

    // A generated file with the wrong joint count.
    let g = tmp.path().join("gen.npz");
    NpzOut::new()
        .add("keypoints", Array4::<f32>::zeros((2, 10, 17, 3)))
        .write(&g)
        .unwrap();
    let e = data::load(&[g], &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("gen.npz") && e.contains("(N, F, 20, 3)"), "{e}");

    // An npz without any known key.
    let u = tmp.path().join("u.npz");
    NpzOut::new()
        .add("foo", Array1::<f32>::zeros(3))
        .write(&u)
        .unwrap();
    let e = data::load(&[u], &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("u.npz") && e.contains("keys: foo"), "{e}");

    // A folder that is neither a session nor a dataset.
    let e = data::load(&[tmp.path().to_path_buf()], &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("neither session.toml nor dataset.toml"), "{e}");

    // Unknown joint count in a bare keypoint file: drawn as points, with a note.
    let k = tmp.path().join("mouse.npz");
    NpzOut::new()
        .add("keypoints", Array3::<f32>::zeros((5, 7, 3)))
        .add("fps", Array1::from(vec![30.0f32]))
        .write(&k)
        .unwrap();
    let pr = data::load(&[k], &LoadOptions::default()).unwrap();
    assert_eq!(pr.layers[0].parts[0].kind, SkelKind::Points);
    assert!(pr
        .notes
        .iter()
        .any(|n| n.contains("7 joints match no built-in skeleton")));
}

/// Real recordings bring masks as one PNG per frame (`masks/<camera>/<frame>.png`); the viewer
/// reads them through ipet-core, offset by the camera's `trim_in`, reduced to at most 480 px.
#[test]
fn png_mask_folders_load_with_trim_and_reduction() {
    let dir = tempfile::tempdir().unwrap();
    // 1920-wide camera, masks at camera resolution: human in columns 400..800 of frames 5, 7.
    for f in [5usize, 7, 30] {
        let mut img = image::GrayImage::new(1920, 1080);
        for y in 100..200 {
            for x in 400..800 {
                img.put_pixel(x, y, image::Luma([255]));
            }
        }
        img.save(dir.path().join(format!("{f:06}.png"))).unwrap();
    }
    // trim_in 5: PNG frame 5 is session frame 0; frame 30 is past the 10 session frames.
    let m = data::load_mask_pngs(dir.path(), 1920, 5, 10).unwrap();
    assert_eq!((m.frames, m.width, m.height, m.scale), (10, 480, 270, 4));
    let on = |f: usize, c: usize, r: usize| m.frame(f).unwrap()[r * m.width + c];
    assert_eq!(on(0, 150, 40), 1); // 600 px, 160 px in the camera
    assert_eq!(on(0, 50, 40), 0);
    assert_eq!(on(2, 150, 40), 1);
    assert_eq!(on(1, 150, 40), 0, "frame 6 has no PNG: empty");
    // Masks of two sizes in one camera are an error naming the file.
    image::GrayImage::new(960, 540)
        .save(dir.path().join("000008.png"))
        .unwrap();
    let e = data::load_mask_pngs(dir.path(), 1920, 5, 10)
        .unwrap_err()
        .to_string();
    assert!(e.contains("000008.png") && e.contains("one size"), "{e}");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let t = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &t);
        } else {
            std::fs::copy(e.path(), t).unwrap();
        }
    }
}

/// `ipet generate` writes float64 keypoints: the session still opens with them as layers, and
/// a broken auto-discovered file is skipped with a note instead of failing the session.
#[test]
fn float64_generated_layers_open_and_a_bad_one_is_skipped() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("session");
    copy_dir(&fixture(), &s);
    let dog = gt_dog();
    let frames = dog.shape()[0];
    let mut k = Array4::<f64>::zeros((2, frames, 20, 3));
    for f in 0..frames {
        for j in 0..20 {
            for c in 0..3 {
                k[[0, f, j, c]] = dog[[f, j, c]] as f64;
                k[[1, f, j, c]] = dog[[f, j, c]] as f64 + if c == 1 { 0.25 } else { 0.0 };
            }
        }
    }
    NpzOut::new()
        .add("keypoints", k)
        .write(&s.join("generated/ipmg.npz"))
        .unwrap();
    NpzOut::new()
        .add("keypoints", Array4::<f32>::zeros((1, 10, 17, 3)))
        .write(&s.join("generated/broken.npz"))
        .unwrap();
    let pr = data::load(std::slice::from_ref(&s), &LoadOptions::default()).unwrap();
    let names: Vec<&str> = pr.layers.iter().map(|l| l.name.as_str()).collect();
    assert!(
        names.contains(&"gen:ipmg#0") && names.contains(&"gen:ipmg#1"),
        "{names:?}"
    );
    assert!(!names.iter().any(|n| n.contains("broken")), "{names:?}");
    assert!(
        pr.notes
            .iter()
            .any(|n| n.starts_with("skipped a generated layer") && n.contains("broken.npz")),
        "{:?}",
        pr.notes
    );
    // the float64 sample 1 is sample 0 shifted by 0.25 m
    let i0 = names.iter().position(|n| *n == "gen:ipmg#0").unwrap();
    let i1 = names.iter().position(|n| *n == "gen:ipmg#1").unwrap();
    let m = data::layer_mpjpe(&pr, i0, i1, 3);
    assert!((m[0].1 - 0.25).abs() < 1e-6, "{m:?}");
}

/// Per-sample MPJPE over the clip (the number each generated tile of `ipet render` shows):
/// sample s is the ground-truth dog (at 10 fps) moved 0.5·s m, so its clip MPJPE is 0.5·s m.
#[test]
fn clip_mpjpe_of_each_generated_sample() {
    let tmp = tempfile::tempdir().unwrap();
    copy_dir(&fixture(), tmp.path());
    write_generated(tmp.path(), 3, 80, 10.0);
    let pr = data::load(&[tmp.path().to_path_buf()], &LoadOptions::default()).unwrap();
    let gt = data::gt_layer(&pr).unwrap();
    assert_eq!(pr.layers[gt].name, "gt");
    for s in 0..3 {
        let name = format!("gen:ipmg#{s}");
        let l = pr.layers.iter().position(|l| l.name == name).unwrap();
        let e = data::clip_mpjpe(&pr, l, gt, SkelKind::Dog).unwrap();
        // within the half-frame of the 10 fps samples on the 20 fps timeline
        assert!((e - 0.5 * s as f64).abs() < 0.01, "{name}: {e}");
    }
    assert!(data::clip_mpjpe(&pr, gt, gt, SkelKind::Dog).unwrap().abs() < 1e-12);
}

/// Overlaid samples are ghosted: every line and disc of a generated layer carries the ghost
/// opacity, the ground truth stays opaque.
#[test]
fn ghosted_generated_layers_in_an_overlay() {
    use viewer::camera::Orbit;
    use viewer::scene::{self, SceneOptions};
    let tmp = tempfile::tempdir().unwrap();
    copy_dir(&fixture(), tmp.path());
    write_generated(tmp.path(), 2, 80, 10.0);
    let mut pr = data::load(&[tmp.path().to_path_buf()], &LoadOptions::default()).unwrap();
    let gt = data::gt_layer(&pr).unwrap();
    let g0 = pr
        .layers
        .iter()
        .position(|l| l.name == "gen:ipmg#0")
        .unwrap();
    let cam = Orbit::default().camera([320, 180]);
    let opts = SceneOptions {
        grid: false,
        ghost: viewer::figure::GHOST_ALPHA,
        ..SceneOptions::default()
    };
    let alphas = |pr: &mut data::Project, ls: &[usize]| -> Vec<f32> {
        scene::build(pr, ls, 10, &cam, None, &opts)
            .lines
            .iter()
            .map(|l| l.color[3])
            .collect()
    };
    let a_gt = alphas(&mut pr, &[gt]);
    let a_gen = alphas(&mut pr, &[g0]);
    assert!(!a_gt.is_empty() && !a_gen.is_empty());
    assert!(a_gt.iter().all(|a| *a == 1.0), "the ground truth is opaque");
    assert!(
        a_gen
            .iter()
            .all(|a| (*a - viewer::figure::GHOST_ALPHA).abs() < 1e-6),
        "{a_gen:?}"
    );
}

/// `generated/<name>_reaction.json` (`ipmg eval reaction --sessions`) comes with the session:
/// per command, whether the ground truth and each sample carried it out (drawn under the
/// timeline's command marks); a broken file is a note.
#[test]
fn reaction_files_load_with_the_session() {
    let tmp = tempfile::tempdir().unwrap();
    copy_dir(&fixture(), tmp.path());
    write_generated(tmp.path(), 2, 80, 10.0);
    std::fs::write(
        tmp.path().join("generated/ipmg_reaction.json"),
        r#"{"name": "ipmg", "classifier_val_accuracy": 0.96, "events": [
            {"word": "sit", "start": 2.5, "end": 3.0, "modality": "voice", "gt": 1.0,
             "gen": [1.0, 0.0], "gt_dominant": "sit", "gen_dominant": ["sit", "stand"]}]}"#,
    )
    .unwrap();
    let pr = data::load(&[tmp.path().to_path_buf()], &LoadOptions::default()).unwrap();
    let r = &pr.session.as_ref().unwrap().reactions;
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].name, "ipmg");
    assert_eq!(r[0].events.len(), 1);
    let e = &r[0].events[0];
    assert_eq!(
        (e.word.as_str(), e.start, e.end, e.gt),
        ("sit", 2.5, 3.0, 1.0)
    );
    assert_eq!(e.gen, vec![1.0, 0.0]);
    std::fs::write(tmp.path().join("generated/ipmg_reaction.json"), "{ nope").unwrap();
    let pr = data::load(&[tmp.path().to_path_buf()], &LoadOptions::default()).unwrap();
    assert!(pr.session.as_ref().unwrap().reactions.is_empty());
    assert!(
        pr.notes
            .iter()
            .any(|n| n.contains("ipmg_reaction.json") && n.contains("not a reaction file")),
        "{:?}",
        pr.notes
    );
}
