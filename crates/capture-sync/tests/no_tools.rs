//! ffprobe / ffmpeg not installed: an error with the install command (own process: it
//! changes PATH).
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[test]
fn missing_ffprobe_says_how_to_install() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("cam.mp4");
    std::fs::write(&f, b"x").unwrap();
    std::env::set_var("PATH", dir.path());
    let e = capture_sync::probe::probe(&f).unwrap_err().to_string();
    assert!(
        e.contains("ffprobe not found") && e.contains("apt-get install ffmpeg"),
        "{e}"
    );
    let e = capture_sync::audio::decode_audio(&f, 16_000)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("ffmpeg not found") && e.contains("apt-get install ffmpeg"),
        "{e}"
    );
}
