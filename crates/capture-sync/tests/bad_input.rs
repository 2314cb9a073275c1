//! Bad input: one-line errors naming the file, no panics.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use capture_sync::plan::{find_recordings, sync_recordings, CameraFile, SyncOptions};
use capture_sync::probe::probe;
use std::path::PathBuf;
use std::process::Command;

fn ffmpeg(args: &[&str]) {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y"])
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn one_line(e: &str, file: &str, what: &str) {
    assert!(!e.contains('\n'), "{e}");
    assert!(e.contains(file), "does not name {file}: {e}");
    assert!(e.contains(what), "does not say {what}: {e}");
}

#[test]
fn bad_inputs_give_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    // No timecode, no creation_time.
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=64x48:rate=30",
        "-t",
        "1",
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-map_metadata",
        "-1",
        "-fflags",
        "+bitexact",
        &p("plain.mp4"),
    ]);
    let e = probe(&d.join("plain.mp4")).unwrap_err().to_string();
    one_line(&e, "plain.mp4", "--audio-align");
    // Truncated file.
    let bytes = std::fs::read(d.join("plain.mp4")).unwrap();
    std::fs::write(d.join("cut.mp4"), &bytes[..bytes.len() / 3]).unwrap();
    let e = probe(&d.join("cut.mp4")).unwrap_err().to_string();
    one_line(&e, "cut.mp4", "truncated");
    // Not a video at all.
    std::fs::write(d.join("notes.mp4"), b"hello").unwrap();
    one_line(
        &probe(&d.join("notes.mp4")).unwrap_err().to_string(),
        "notes.mp4",
        "ffprobe failed",
    );
    // Missing file.
    one_line(
        &probe(&d.join("nope.mp4")).unwrap_err().to_string(),
        "nope.mp4",
        "no such file",
    );

    // Mixed frame rates: handled and reported. a: 60 fps from 10:00:00:00, b: 30 fps from
    // 10:00:00:15 (0.5 s later); a is trimmed by 30 frames.
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=64x48:rate=60",
        "-t",
        "3",
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-timecode",
        "10:00:00:00",
        &p("a.mp4"),
    ]);
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=64x48:rate=30",
        "-t",
        "2",
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-timecode",
        "10:00:00:15",
        &p("b.mp4"),
    ]);
    let cams = vec![
        CameraFile {
            name: "a".into(),
            path: d.join("a.mp4"),
        },
        CameraFile {
            name: "b".into(),
            path: d.join("b.mp4"),
        },
    ];
    let r = sync_recordings(
        &cams,
        &SyncOptions {
            root: d.into(),
            ..Default::default()
        },
    )
    .unwrap();
    let m = &r.manifest;
    assert!(m.overlap.mixed_fps);
    assert!(
        r.warnings.iter().any(|w| w.contains("mixed frame rates")),
        "{:?}",
        r.warnings
    );
    assert_eq!((m.cameras[0].trim_in, m.cameras[0].frames), (30, 120));
    assert_eq!((m.cameras[1].trim_in, m.cameras[1].frames), (0, 60));
    assert_eq!(m.overlap.reference, "b");
    assert_eq!(m.overlap.start_timecode, "10:00:00:15");
    assert!((m.overlap.duration - 2.0).abs() < 1e-9);
    // Drop-frame timecode at 29.97: parsed and converted.
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=64x48:rate=30000/1001",
        "-t",
        "1",
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-timecode",
        "00:01:00;02",
        &p("df.mp4"),
    ]);
    let df = probe(&d.join("df.mp4")).unwrap();
    assert!(df.timecode.drop_frame);
    assert_eq!(df.timecode.frame_number(df.fps), Some(1800));

    // Two cameras with the same name.
    std::fs::create_dir(d.join("dup")).unwrap();
    std::fs::copy(d.join("a.mp4"), d.join("dup/cam1.mp4")).unwrap();
    std::fs::copy(d.join("a.mp4"), d.join("dup/cam1.MOV")).unwrap();
    let e = find_recordings(&d.join("dup")).unwrap_err().to_string();
    one_line(&e, "cam1", "named `cam1`");
    // An unknown --reference.
    let e = sync_recordings(
        &cams,
        &SyncOptions {
            reference: Some("zz".into()),
            root: d.into(),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    one_line(&e, "zz", "not one of the cameras");
    // An empty folder.
    std::fs::create_dir(d.join("empty")).unwrap();
    one_line(
        &find_recordings(&d.join("empty")).unwrap_err().to_string(),
        "empty",
        "no camera recordings",
    );
    // A glasses file without audio.
    let e = sync_recordings(
        &cams,
        &SyncOptions {
            ego: Some(d.join("b.mp4")),
            root: d.into(),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    one_line(&e, d.to_str().unwrap(), "audio");
    let _ = PathBuf::new();
}
