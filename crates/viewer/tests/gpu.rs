//! Rendering on the GPU (lavapipe in CI): geometry through calibrated cameras and snapshots.
//!
//! These tests need a wgpu adapter (`make setup-system` installs Mesa's software Vulkan/GL).
//! They are skipped only when no adapter exists AND `IPET_ALLOW_NO_GPU=1` is set.
//! `IPET_UPDATE_SNAPSHOTS=1` rewrites the PNGs in `tests/snapshots/`; on a mismatch the new
//! image and a diff image are written to `target/snapshot-diffs/`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod snapshot;
use image::{Rgba, RgbaImage};
use ipet_core::npz::NpzOut;
use ipet_core::Calibration;
use nalgebra::Vector3;
use ndarray::{Array1, Array2, Array3, Array4};
use snapshot::snapshot;
use std::path::{Path, PathBuf};
use viewer::camera::{CameraSpec, ViewCamera};
use viewer::data::{self, LoadOptions, SkelKind};
use viewer::figure::{self, GridMode, RenderOptions};
use viewer::render::Headless;
use viewer::scene::{self, SceneOptions};
use viewer::style;

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fixture() -> PathBuf {
    manifest().join("tests/fixtures/session")
}

fn gpu() -> Option<Headless> {
    match Headless::new() {
        Ok(h) => {
            eprintln!("adapter: {}", h.adapter());
            Some(h)
        }
        Err(e) => {
            if std::env::var("IPET_ALLOW_NO_GPU").as_deref() == Ok("1") {
                eprintln!(
                    "\n!!!!!!!! SKIPPED: no GPU adapter and IPET_ALLOW_NO_GPU=1: {e} !!!!!!!!\n"
                );
                None
            } else {
                panic!("{e} (set IPET_ALLOW_NO_GPU=1 to skip GPU tests on a machine without any adapter)");
            }
        }
    }
}

fn dog_only() -> SceneOptions {
    SceneOptions {
        grid: false,
        body: false,
        hands: false,
        mesh: false,
        detections: false,
        mask: false,
        ..SceneOptions::default()
    }
}

/// For each joint whose CPU projection is inside the image and not crowded by a nearer
/// joint, check that a pixel within +-2 px has the joint's colour (each channel within 3).
/// Returns (checked, matched, failures).
fn check_joints(
    img: &RgbaImage,
    px: &[Option<([f64; 2], f64)>],
    colors: &[[u8; 3]],
    radius: f64,
) -> (usize, usize, Vec<String>) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let (mut checked, mut matched) = (0, 0);
    let mut fails = Vec::new();
    for (j, p) in px.iter().enumerate() {
        let Some(([u, v], depth)) = p else { continue };
        let crowded = px.iter().enumerate().any(|(k, q)| {
            k != j
                && q.is_some_and(|([u2, v2], d2)| {
                    ((u2 - u).powi(2) + (v2 - v).powi(2)).sqrt() < 2.0 * radius + 3.0
                        && d2 <= *depth + 1e-9
                })
        });
        if crowded || *u < 3.0 || *v < 3.0 || *u > (w - 4) as f64 || *v > (h - 4) as f64 {
            continue;
        }
        checked += 1;
        let want = colors[j];
        let (cu, cv) = (u.round() as i64, v.round() as i64);
        let mut ok = false;
        for dy in -2..=2 {
            for dx in -2..=2 {
                let Rgba(c) = *img.get_pixel((cu + dx) as u32, (cv + dy) as u32);
                if (0..3).all(|i| (c[i] as i32 - want[i] as i32).abs() <= 3) {
                    ok = true;
                }
            }
        }
        if ok {
            matched += 1;
        } else {
            let Rgba(c) = *img.get_pixel(cu as u32, cv as u32);
            fails.push(format!(
                "joint {j} at ({u:.1}, {v:.1}): want {want:?}, centre has {c:?}"
            ));
        }
    }
    (checked, matched, fails)
}

#[test]
fn joints_land_on_their_cpu_projection_through_a_distorted_synthetic_camera() {
    let Some(mut hl) = gpu() else { return };
    let mut pr = data::load(
        &[fixture()],
        &LoadOptions {
            layers: vec!["gt".into()],
            session: None,
            animation: None,
        },
    )
    .unwrap();
    let calib = pr.session.as_ref().unwrap().calibration.clone().unwrap();
    let opts = dog_only();
    let mut total = 0;
    for (ci, f) in [
        (0usize, 20usize),
        (1, 20),
        (2, 20),
        (0, 100),
        (1, 100),
        (2, 150),
    ] {
        let cam = &calib.cameras[ci];
        assert!(
            cam.dist.iter().any(|&d| d != 0.0),
            "synthetic cameras are distorted"
        );
        let vc = ViewCamera::from_capture(cam, cam.size);
        let list = scene::build(&mut pr, &[0], f, &vc, None, &opts);
        let img = hl.render(&vc, &list).unwrap();
        assert_eq!((img.width(), img.height()), (cam.size[0], cam.size[1]));
        let dog = pr.layers[0].part(SkelKind::Dog).unwrap().frame(f).to_vec();
        let px: Vec<Option<([f64; 2], f64)>> = dog
            .iter()
            .map(|p| {
                let x = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let d = cam.to_camera(&x).z;
                cam.project(&x).map(|q| ([q[0], q[1]], d))
            })
            .collect();
        let colors: Vec<[u8; 3]> = (0..20)
            .map(|j| style::joint_color(style::GT_COLOR, SkelKind::Dog, j))
            .collect();
        let r = opts.joint_px as f64 * cam.size[1] as f64 / 720.0;
        let (checked, matched, fails) = check_joints(&img, &px, &colors, r);
        assert!(fails.is_empty(), "camera {} frame {f}: {fails:?}", cam.name);
        assert_eq!(checked, matched);
        total += checked;
    }
    // Left and right joints differ in colour, so a mirrored skeleton would fail.
    assert_ne!(
        style::joint_color(style::GT_COLOR, SkelKind::Dog, 16),
        style::joint_color(style::GT_COLOR, SkelKind::Dog, 17)
    );
    assert!(total >= 40, "only {total} joints checked");
}

#[test]
fn joints_land_on_their_cpu_projection_through_a_real_anipose_rig() {
    let Some(mut hl) = gpu() else { return };
    // aniposelib's 12-camera lab rig (mm, radial distortion), see tests/fixtures/anipose.
    let calib = Calibration::read(
        &manifest().join("../../tests/fixtures/anipose/calib__12cam-allen-mouse__calibration.toml"),
    )
    .unwrap();
    // The point closest to every optical axis: where the rig looks.
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut b = Vector3::<f64>::zeros();
    for c in &calib.cameras {
        let d = c.rotation().row(2).transpose();
        let m = nalgebra::Matrix3::identity() - d * d.transpose();
        a += m;
        b += m * c.center();
    }
    let centre = a.try_inverse().unwrap() * b;
    // The synthetic dog (~0.6 m) scaled to ~90 mm around that point.
    let mut pr = data::load(
        &[fixture()],
        &LoadOptions {
            layers: vec!["gt".into()],
            session: None,
            animation: None,
        },
    )
    .unwrap();
    let f = 60;
    let dog = pr.layers[0].part(SkelKind::Dog).unwrap().frame(f).to_vec();
    let mean = dog.iter().fold(Vector3::zeros(), |s, p| {
        s + Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }) / 20.0;
    let placed: Vec<[f32; 3]> = dog
        .iter()
        .map(|p| {
            let q = (Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - mean) * 150.0 + centre;
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    {
        let part = pr.layers[0]
            .parts
            .iter_mut()
            .find(|p| p.kind == SkelKind::Dog)
            .unwrap();
        part.points[f * 20..(f + 1) * 20].copy_from_slice(&placed);
    }
    let opts = dog_only();
    let mut total = 0;
    for ci in 0..calib.cameras.len() {
        let cam = &calib.cameras[ci];
        let vc = ViewCamera::from_capture(cam, cam.size);
        let list = scene::build(&mut pr, &[0], f, &vc, None, &opts);
        let img = hl.render(&vc, &list).unwrap();
        let px: Vec<Option<([f64; 2], f64)>> = placed
            .iter()
            .map(|p| {
                let x = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                cam.project(&x).map(|q| ([q[0], q[1]], cam.to_camera(&x).z))
            })
            .collect();
        let colors: Vec<[u8; 3]> = (0..20)
            .map(|j| style::joint_color(style::GT_COLOR, SkelKind::Dog, j))
            .collect();
        let r = opts.joint_px as f64 * cam.size[1] as f64 / 720.0;
        let (checked, matched, fails) = check_joints(&img, &px, &colors, r);
        assert!(fails.is_empty(), "camera {}: {fails:?}", cam.name);
        assert_eq!(checked, matched);
        total += checked;
    }
    assert!(total >= 40, "only {total} joints checked");
}

/// Compare with `tests/snapshots/<name>.png`: a pixel differs when a channel is off by more
/// than 24; at most `max_frac` of the pixels may differ.
fn render_to_image(opts: &RenderOptions) -> RgbaImage {
    let s = figure::render(opts, &|_, _| {}).unwrap();
    image::open(&s.outputs[0]).unwrap().to_rgba8()
}

fn base_opts(inputs: Vec<PathBuf>, out: &Path) -> RenderOptions {
    RenderOptions {
        inputs,
        load: LoadOptions::default(),
        frames: vec![0, 80],
        grid: GridMode::LayersByFrames,
        size: [320, 180],
        out: Some(out.to_path_buf()),
        video: None,
        camera: CameraSpec::parse("orbit:-60,25,5,0,0,0.5").unwrap(),
        hands_only: false,
        focus: figure::Focus::Both,
        scene: SceneOptions::default(),
        labels: true,
        bench_frames: 0,
    }
}

#[test]
fn snapshot_session_layers_by_frames() {
    if gpu().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let mut o = base_opts(vec![fixture()], &tmp.path().join("fig.png"));
    o.camera = CameraSpec::Auto;
    let img = render_to_image(&o);
    // Two layers (gt, triangulated) x two frames of 320x180.
    assert_eq!(img.dimensions(), (640, 360));
    snapshot("session_layers_by_frames", &img, 0.005);
}

#[test]
fn snapshot_capture_camera_with_detections_and_mask() {
    if gpu().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let mut o = base_opts(vec![fixture()], &tmp.path().join("cam.png"));
    o.camera = CameraSpec::Capture("cam01".into());
    o.size = [480, 270];
    o.frames = vec![60];
    o.grid = GridMode::Frames;
    let img = render_to_image(&o);
    assert_eq!(img.dimensions(), (480, 270));
    // The human mask tints its pixels: find mask pixels away from any drawing and check
    // that they are bluer than the background.
    let m = data::load_masks(&fixture().join("masks/cam01.npz")).unwrap();
    let fm = m.frame(60).unwrap();
    let bg = image::Rgba([24u8, 26, 32, 255]);
    let mut tinted = 0;
    let mut plain = 0;
    for y in (0..270).step_by(3) {
        for x in (0..480).step_by(3) {
            let (r, c) = ((y * 1080 / 270 / 8) as usize, (x * 1920 / 480 / 8) as usize);
            let p = img.get_pixel(x, y);
            if fm[r * m.width + c] == 1 {
                if p[2] > bg[2] + 20 && p[2] > p[0] {
                    tinted += 1;
                }
            } else if *p == bg {
                plain += 1;
            }
        }
    }
    assert!(tinted > 20, "mask pixels tinted: {tinted}");
    assert!(plain > 1000);
    snapshot("capture_cam01_frame60", &img, 0.005);
}

#[test]
fn snapshot_fit_mesh_and_generated_samples() {
    if gpu().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    // A fit layer: capsules around the ground-truth dog (the fit stage's contract:
    // vertices (F,V,3) float32, faces (M,3) uint32, keypoints (F,20,3)).
    let dog = ipet_core::npz::read_one::<f32>(
        &fixture().join("gt/dog.npz"),
        "keypoints",
        &[None, Some(20), Some(3)],
    )
    .unwrap();
    let frames: Vec<Vec<[f32; 3]>> = (0..dog.shape()[0])
        .map(|f| {
            (0..20)
                .map(|j| [dog[[f, j, 0]], dog[[f, j, 1]], dog[[f, j, 2]]])
                .collect()
        })
        .collect();
    let refs: Vec<&[[f32; 3]]> = frames.iter().map(|v| v.as_slice()).collect();
    let m = viewer::mesh::capsule_sequence(&refs, &ipet_core::Skeleton::dog().bones(), 0.035);
    let v = Array3::from_shape_vec(
        (m.frames, m.verts, 3),
        m.positions.iter().flatten().copied().collect(),
    )
    .unwrap();
    let fc = Array2::from_shape_vec(
        (m.faces.len(), 3),
        m.faces.iter().flatten().copied().collect::<Vec<u32>>(),
    )
    .unwrap();
    let fit = tmp.path().join("fit.npz");
    let dog3: Array3<f32> = dog.clone().into_dimensionality().unwrap();
    // u32 faces through ndarray-npy directly (NpzOut has no u32).
    {
        let f = std::fs::File::create(&fit).unwrap();
        let mut w = ndarray_npy::NpzWriter::new(f);
        w.add_array("vertices", &v).unwrap();
        w.add_array("faces", &fc).unwrap();
        w.add_array("keypoints", &dog3).unwrap();
        w.add_array("fps", &Array1::from(vec![20.0f32])).unwrap();
        w.finish().unwrap();
    }
    // Two generated samples, 10 fps, offset sideways.
    let mut k = Array4::<f32>::zeros((2, 80, 20, 3));
    for s in 0..2 {
        for f in 0..80 {
            for j in 0..20 {
                for c in 0..3 {
                    k[[s, f, j, c]] =
                        dog3[[f * 2, j, c]] + if c == 1 { 0.6 * (s as f32 + 1.0) } else { 0.0 };
                }
            }
        }
    }
    let gen = tmp.path().join("gen.npz");
    NpzOut::new()
        .add("keypoints", k)
        .add("fps", Array1::from(vec![10.0f32]))
        .write(&gen)
        .unwrap();
    let mut o = base_opts(vec![fit, gen], &tmp.path().join("mesh.png"));
    o.grid = GridMode::Frames;
    o.camera = CameraSpec::parse("orbit:-70,20,3.2,0.3,0.6,0.3").unwrap();
    o.size = [400, 240];
    let img = render_to_image(&o);
    // The lit mesh has shading: many distinct orange-ish tones.
    let mut tones = std::collections::HashSet::new();
    for p in img.pixels() {
        if p[0] > 60 && p[0] > p[2] + 30 {
            tones.insert(p[0]);
        }
    }
    assert!(tones.len() > 30, "mesh tones {}", tones.len());
    snapshot("fit_mesh_and_generated", &img, 0.005);
}

#[test]
fn glb_and_hands_only_render_non_blank() {
    if gpu().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let fox = manifest().join("tests/fixtures/Fox.glb");
    let mut o = base_opts(vec![fox], &tmp.path().join("fox.png"));
    o.camera = CameraSpec::Auto;
    o.frames = vec![0];
    o.scene.grid = false;
    let img = render_to_image(&o);
    let lit = img
        .pixels()
        .filter(|p| p[0] as u32 + p[1] as u32 + p[2] as u32 > 200)
        .count();
    // The framed fox covers a good part of the tile.
    assert!(lit > 320 * 180 / 20, "fox pixels {lit}");
    let mut h = base_opts(vec![fixture()], &tmp.path().join("hands.png"));
    h.hands_only = true;
    h.camera = CameraSpec::Auto;
    h.layers_only_gt();
    h.labels = false;
    h.scene.grid = false;
    let img = render_to_image(&h);
    // the gt hands: white, left lighter and right darker (one hue per layer)
    let lit = img
        .pixels()
        .filter(|p| p[0] as u32 + p[1] as u32 + p[2] as u32 > 240)
        .count();
    assert!(lit > 200, "hand pixels {lit}");
}

trait OnlyGt {
    fn layers_only_gt(&mut self);
}

impl OnlyGt for RenderOptions {
    fn layers_only_gt(&mut self) {
        self.load.layers = vec!["gt".into()];
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        let q = to.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

/// The recorded frame behind a capture view (issue 18 part 5): a video of cam01 whose frame
/// i shows a disc at the projection of the gt withers of frame i (green at frame 10, red
/// elsewhere), at a quarter of the camera's resolution. Rendered at frame 10 through
/// capture:cam01 at a third of it, the green disc's centre is the withers' projected pixel
/// within 2 px: the right frame, placed and scaled like the overlay.
#[test]
fn video_frame_lies_under_its_capture_view() {
    if gpu().is_none() {
        return;
    }
    if std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_err()
    {
        panic!("ffmpeg missing: make setup-system installs it");
    }
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("s");
    copy_dir(&fixture(), &s);
    let calib = Calibration::read(&s.join("calibration.toml")).unwrap();
    let cam = calib.cameras.iter().find(|c| c.name == "cam01").unwrap();
    assert_eq!(cam.size, [1920, 1080]);
    let dog = ipet_core::npz::NpzIn::open(&s.join("gt/dog.npz"))
        .unwrap()
        .f32("keypoints", &[None, Some(20), Some(3)])
        .unwrap();
    let px = |f: usize| {
        let w = |c: usize| f64::from(dog[[f, 7, c]]);
        let q = cam.project(&Vector3::new(w(0), w(1), w(2))).unwrap();
        [q.x, q.y]
    };
    let (vw, vh) = (480usize, 270usize);
    let mut raw = Vec::with_capacity(20 * vw * vh * 3);
    for f in 0..20 {
        let [u, v] = px(f);
        let (cu, cv) = ((u + 0.5) / 4.0 - 0.5, (v + 0.5) / 4.0 - 0.5);
        let col = if f == 10 {
            [40u8, 230, 40]
        } else {
            [230, 40, 40]
        };
        for y in 0..vh {
            for x in 0..vw {
                let d = ((x as f64 - cu).powi(2) + (y as f64 - cv).powi(2)).sqrt();
                raw.extend_from_slice(if d <= 5.0 { &col } else { &[0, 0, 0] });
            }
        }
    }
    std::fs::create_dir_all(s.join("videos")).unwrap();
    let mut child = std::process::Command::new("ffmpeg")
        .args([
            "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", "480x270",
        ])
        .args([
            "-r", "20", "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv444p", "-crf", "8",
        ])
        .arg(s.join("videos/cam01.mp4"))
        .stdin(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write as _;
    child.stdin.take().unwrap().write_all(&raw).unwrap();
    assert!(child.wait().unwrap().success());

    let mut o = base_opts(vec![s.clone()], &tmp.path().join("v.png"));
    o.camera = CameraSpec::Capture("cam01".into());
    o.size = [640, 360];
    o.frames = vec![10];
    o.grid = GridMode::Frames;
    o.labels = false;
    o.scene = SceneOptions {
        grid: false,
        dog: false,
        body: false,
        hands: false,
        mesh: false,
        detections: false,
        mask: false,
        ..SceneOptions::default()
    };
    let img = render_to_image(&o);
    let (mut n, mut sx, mut sy, mut red) = (0.0, 0.0, 0.0, 0usize);
    for (x, y, p) in img.enumerate_pixels() {
        if p[1] > 150 && p[0] < 110 && p[2] < 110 {
            n += 1.0;
            sx += x as f64;
            sy += y as f64;
        }
        if p[0] > 150 && p[1] < 110 {
            red += 1;
        }
    }
    assert!(
        n > 20.0,
        "no green disc behind the view ({n} px, {red} red: another frame?)"
    );
    assert_eq!(red, 0, "a red disc: the frame shown is not frame 10");
    let [u, v] = px(10);
    let want = ((u + 0.5) / 3.0 - 0.5, (v + 0.5) / 3.0 - 0.5);
    let got = (sx / n, sy / n);
    let err = ((got.0 - want.0).powi(2) + (got.1 - want.1).powi(2)).sqrt();
    assert!(
        err < 2.0,
        "disc at {got:?}, withers projects to {want:?} ({err:.2} px)"
    );
    // without the video the tile is the plain background
    o.scene.video = false;
    let plain = render_to_image(&o);
    assert!(plain.pixels().all(|p| p[1] < 150));
}
