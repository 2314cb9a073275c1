//! `ipet synth --videos` end to end: every camera's trim exact to the frame, the ego offset
//! within 2 ms, `--apply` frame accurate (frame barcodes), `ipet resample` 60 -> 30 fps.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use capture_sync::apply::apply;
use capture_sync::plan::{find_recordings, sync_recordings, SyncOptions};
use capture_sync::resample::resample_file;
use ipet_core::npz::NpzIn;
use std::path::Path;
use std::process::Command;
use synth::generate::{generate_dataset, SynthConfig};

#[derive(serde::Deserialize)]
struct GtCam {
    name: String,
    start_offset: u64,
    frames: u64,
}
#[derive(serde::Deserialize)]
struct GtEgo {
    offset: f64,
}
#[derive(serde::Deserialize)]
struct Gt {
    session_frames: u64,
    session_start_timecode: String,
    camera: Vec<GtCam>,
    ego: GtEgo,
}

/// The session frame index in the barcode of frame `n` of `video` (width `w`).
fn barcode(video: &Path, n: u64, w: usize, h: usize) -> i64 {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(video)
        .args([
            "-vf",
            &format!("select=eq(n\\,{n})"),
            "-frames:v",
            "1",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "gray",
            "-",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(o.stdout.len(), w * h);
    let row = &o.stdout[3 * w..4 * w];
    let mut code = 0u32;
    for k in 0..16 {
        let x = (k * w / 16 + (k + 1) * w / 16) / 2;
        code = (code << 1) | u32::from(row[x] > 128);
    }
    i64::from(code as u16 as i16)
}

#[test]
fn synthetic_session_syncs_exactly_applies_and_resamples() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        out: dir.path().join("ds"),
        sessions: 1,
        seconds: 4.0,
        seed: 11,
        videos: true,
        ..SynthConfig::default()
    };
    generate_dataset(&cfg, &|_| {}).unwrap();
    let session = dir.path().join("ds/sessions/s0001");
    let gt: Gt =
        toml::from_str(&std::fs::read_to_string(session.join("gt/sync.toml")).unwrap()).unwrap();

    let (cams, ego) = find_recordings(&session).unwrap();
    assert_eq!(cams.len(), 12);
    assert!(ego.as_ref().unwrap().ends_with("videos/glasses.mp4"));
    let opts = SyncOptions {
        ego,
        output_fps: Some(30.0),
        root: session.clone(),
        ..Default::default()
    };
    let r = sync_recordings(&cams, &opts).unwrap();
    let m = &r.manifest;
    assert_eq!(m.overlap.frames, gt.session_frames);
    assert_eq!(m.overlap.start_timecode, gt.session_start_timecode);
    assert!(!m.overlap.mixed_fps);
    for g in &gt.camera {
        let c = m.camera(&g.name).unwrap();
        assert_eq!(c.trim_in, g.start_offset, "{}: trim_in", g.name);
        assert_eq!(c.frames, gt.session_frames, "{}: frames", g.name);
        assert_eq!(c.total_frames, g.frames, "{}: total", g.name);
        assert_eq!(c.fps, "60/1");
        assert_eq!(c.residual, 0.0);
    }
    let e = m.ego.as_ref().unwrap();
    assert!(
        (e.offset - gt.ego.offset).abs() < 0.002,
        "ego offset {} vs truth {}",
        e.offset,
        gt.ego.offset
    );
    assert_eq!(e.method, "clap+gcc-phat");
    assert!(e.confidence > 8.0, "{}", e.confidence);

    // The manifest round-trips through sync.toml.
    let mp = session.join("sync.toml");
    m.write(&mp).unwrap();
    assert_eq!(&ipet_core::sync::SyncManifest::read(&mp).unwrap(), m);

    // --apply without a rate change: frame 0 and the last frame of every output carry the
    // session frames 0 and F-1.
    let mut m60 = m.clone();
    m60.output_fps = None;
    m60.cameras.truncate(3);
    let out = session.join("synced");
    let (files, _) = apply(&m60, &session, &out, &|n| n == "cam01", &|_| {}).unwrap();
    assert_eq!(files.len(), 4);
    for c in &m60.cameras {
        let f = out.join(format!("{}.mp4", c.name));
        assert_eq!(barcode(&f, 0, 320, 180), 0, "{}", c.name);
        assert_eq!(
            barcode(&f, gt.session_frames - 1, 320, 180),
            gt.session_frames as i64 - 1,
            "{}",
            c.name
        );
        let p = capture_sync::probe::probe(&f).unwrap();
        assert_eq!(p.frames, gt.session_frames, "{}", c.name);
    }
    // The glasses are cut at the ego offset: frame 0 shows session frame 0 (its frames are
    // not on the camera grid: within one frame).
    assert!(barcode(&out.join("glasses.mp4"), 0, 120, 160).abs() <= 1);

    // --apply --fps 30: ffmpeg's fps filter fills up to each input's own end (a camera that
    // recorded on after the overlap came out 5 frames long); every output has exactly the
    // overlap's frames at 30 fps, the last one showing session frame F-2.
    let mut m30 = m.clone();
    m30.output_fps = Some(30.0);
    m30.cameras.truncate(3);
    let out30 = session.join("synced30");
    apply(&m30, &session, &out30, &|n| n == "cam01", &|_| {}).unwrap();
    for c in &m30.cameras {
        let f = out30.join(format!("{}.mp4", c.name));
        let p = capture_sync::probe::probe(&f).unwrap();
        assert_eq!(p.frames, gt.session_frames / 2, "{} at 30 fps", c.name);
        let last = barcode(&f, gt.session_frames / 2 - 1, 320, 180);
        assert!(
            (last - (gt.session_frames as i64 - 2)).abs() <= 1,
            "{}: last frame shows session frame {last}",
            c.name
        );
    }
    let g = capture_sync::probe::probe(&out30.join("glasses.mp4")).unwrap();
    assert_eq!(g.frames, gt.session_frames / 2, "glasses at 30 fps");

    // resample: synth keypoints are already on the session grid; 60 -> 30 keeps every
    // second frame exactly.
    let c = m.camera("cam02").unwrap();
    let src = session.join("keypoints2d/cam02.npz");
    let dst = session.join("resampled/cam02.npz");
    let rep = resample_file(&src, &dst, c, 30.0, true).unwrap();
    assert_eq!(rep.frames_out as u64, gt.session_frames / 2);
    let a = NpzIn::open(&src)
        .unwrap()
        .f32("dog", &[None, Some(20), Some(3)])
        .unwrap();
    let b = NpzIn::open(&dst)
        .unwrap()
        .f32("dog", &[None, Some(20), Some(3)])
        .unwrap();
    assert_eq!(b.shape()[0] as u64, gt.session_frames / 2);
    for k in [0usize, 1, 57, b.shape()[0] - 1] {
        for j in 0..20 {
            for d in 0..3 {
                let (x, y) = (a[[2 * k, j, d]], b[[k, j, d]]);
                assert!(x == y || (x.is_nan() && y.is_nan()), "frame {k} joint {j}");
            }
        }
    }
    // Without --already-trimmed the file must have the raw recording's frame count.
    let e = resample_file(&src, &dst, c, 30.0, false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cam02.npz") && e.contains("--already-trimmed"),
        "{e}"
    );
}
