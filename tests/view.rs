//! `ipet render` and `ipet view` from the command line: figures, bad input, and an
//! interactive smoke test of the viewer under Xvfb.
//!
//! Needs a wgpu adapter (Mesa lavapipe from `make setup-system`) and Xvfb; skipped only when
//! there is no adapter AND `IPET_ALLOW_NO_GPU=1`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn ipet(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ipet"));
    c.args(args);
    c
}

fn run(mut c: Command) -> Output {
    c.output().expect("run ipet")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).to_string(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/viewer/tests/fixtures/session")
}

/// True when the failure is "no adapter" and skipping is allowed.
fn skip_no_gpu(err: &str) -> bool {
    if err.contains("no GPU adapter") && std::env::var("IPET_ALLOW_NO_GPU").as_deref() == Ok("1") {
        eprintln!("\n!!!!!!!! SKIPPED: no GPU adapter and IPET_ALLOW_NO_GPU=1: {err} !!!!!!!!\n");
        return true;
    }
    false
}

#[test]
fn render_writes_a_layers_by_frames_figure_and_prints_the_adapter() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fig.png");
    let fx = fixture();
    let o = run(ipet(&[
        "render",
        fx.to_str().unwrap(),
        "--frames",
        "0,30,60",
        "--size",
        "320x180",
        "--out",
        out.to_str().unwrap(),
    ]));
    let (so, se) = text(&o);
    if !o.status.success() && skip_no_gpu(&se) {
        return;
    }
    assert!(o.status.success(), "{se}");
    assert!(so.contains("adapter: "), "{so}");
    assert!(so.contains("loaded 2 layers (gt, triangulated)"), "{so}");
    assert!(so.contains(&format!("wrote {}", out.display())), "{so}");
    let img = image::open(&out).unwrap();
    // 3 frames x 2 layers of 320x180.
    assert_eq!((img.width(), img.height()), (960, 360));
}

#[test]
fn render_and_view_reject_bad_input_with_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nope");
    let o = run(ipet(&[
        "render",
        missing.to_str().unwrap(),
        "--out",
        "x.png",
    ]));
    let (_, se) = text(&o);
    assert!(!o.status.success());
    assert_eq!(se.trim().lines().count(), 1, "{se}");
    assert!(se.contains("nope: no such file or folder"), "{se}");

    let fx = fixture();
    let out = tmp.path().join("c.png");
    let o = run(ipet(&[
        "render",
        fx.to_str().unwrap(),
        "--camera",
        "capture:cam99",
        "--out",
        out.to_str().unwrap(),
    ]));
    let (_, se) = text(&o);
    assert!(!o.status.success());
    assert!(
        se.contains("no camera `cam99` (cameras: cam01, cam02, cam03)"),
        "{se}"
    );

    let o = run(ipet(&[
        "render",
        fx.to_str().unwrap(),
        "--frames",
        "0,500",
        "--out",
        out.to_str().unwrap(),
    ]));
    let (_, se) = text(&o);
    assert!(
        se.contains("frame 500 is past the end of the timeline (160 frames at 20 fps)"),
        "{se}"
    );

    let o = run(ipet(&[
        "render",
        fx.to_str().unwrap(),
        "--size",
        "big",
        "--out",
        "x.png",
    ]));
    assert!(text(&o).1.contains("--size `big`: expected WIDTHxHEIGHT"));

    // No window system: `view` says to use `render`.
    let mut c = ipet(&["view", fx.to_str().unwrap()]);
    c.env_remove("DISPLAY").env_remove("WAYLAND_DISPLAY");
    let o = run(c);
    let (_, se) = text(&o);
    assert!(!o.status.success());
    assert!(
        se.contains("no window system") && se.contains("ipet render"),
        "{se}"
    );
}

struct Xvfb(std::process::Child);

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_xvfb() -> (Xvfb, String) {
    // Let Xvfb pick a free display itself (`-displayfd`: it writes the number it chose to the
    // given descriptor, here its stdout) — robust against displays in use and stale locks.
    use std::io::{BufRead, BufReader};
    let mut child = Command::new("Xvfb")
        .args([
            "-displayfd",
            "1",
            "-screen",
            "0",
            "1280x900x24",
            "-nolisten",
            "tcp",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| {
            panic!("cannot start Xvfb ({e}); install it: apt-get install xvfb (make setup-system)")
        });
    let stdout = child.stdout.take().expect("piped stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx.recv_timeout(Duration::from_secs(20)).unwrap_or_default();
    let n: u32 = match line.trim().parse() {
        Ok(n) => n,
        Err(_) => {
            drop(Xvfb(child));
            panic!("Xvfb did not report a display within 20 s (got {line:?})");
        }
    };
    let sock = format!("/tmp/.X11-unix/X{n}");
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(10) {
        if Path::new(&sock).exists() {
            return (Xvfb(child), format!(":{n}"));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(Xvfb(child));
    panic!("Xvfb reported display :{n} but its socket {sock} did not appear");
}

#[test]
fn view_plays_and_takes_an_in_app_screenshot_under_xvfb() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let o = run(ipet(&[
        "-q",
        "synth",
        "--out",
        data.to_str().unwrap(),
        "--sessions",
        "2",
        "--seconds",
        "4",
        "--seed",
        "3",
    ]));
    assert!(o.status.success(), "{}", text(&o).1);
    let (_x, display) = start_xvfb();
    let shot = tmp.path().join("shot.png");
    let cfg = tmp.path().join("viewer.toml");
    let runtime = tmp.path().join("xdg");
    std::fs::create_dir_all(&runtime).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&runtime, std::fs::Permissions::from_mode(0o700)).unwrap();
    }
    let mut c = ipet(&[
        "view",
        data.to_str().unwrap(),
        "--screenshot-after",
        "30",
        "--screenshot",
        shot.to_str().unwrap(),
        "--exit",
        "--window",
        "1100x720",
    ]);
    c.env("DISPLAY", &display)
        .env("IPET_VIEWER_CONFIG", &cfg)
        .env("XDG_RUNTIME_DIR", &runtime)
        .env_remove("WAYLAND_DISPLAY");
    let o = run(c);
    let (so, se) = text(&o);
    if !o.status.success() && skip_no_gpu(&se) {
        return;
    }
    assert!(o.status.success(), "stdout: {so}\nstderr: {se}");
    assert!(so.contains("drew "), "{so}");
    let img = image::open(&shot).unwrap().to_rgba8();
    assert!(
        img.width() >= 1000 && img.height() >= 650,
        "{:?}",
        img.dimensions()
    );
    // Not blank: many distinct colours, and the 3D view is not one flat colour.
    let mut colours = std::collections::HashSet::new();
    for p in img.pixels() {
        colours.insert([p[0] >> 3, p[1] >> 3, p[2] >> 3]);
    }
    assert!(colours.len() > 30, "only {} colours", colours.len());
    // The timeline at the bottom: the waveform colour and the playhead colour appear in the
    // bottom 200 rows, and nowhere near the top.
    let h = img.height();
    let count = |c: [u8; 3], y0: u32, y1: u32| {
        (y0..y1)
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let p = img.get_pixel(x, y);
                (0..3).all(|i| (p[i] as i32 - c[i] as i32).abs() <= 6)
            })
            .count()
    };
    let wave = count([90, 170, 255], h - 200, h);
    let head = count([255, 70, 70], h - 200, h);
    assert!(wave > 100, "waveform pixels {wave}");
    assert!(head > 20, "playhead pixels {head}");
    assert_eq!(
        count([255, 70, 70], 0, 100),
        0,
        "playhead colour at the top"
    );
    // The layout is remembered.
    let saved = std::fs::read_to_string(&cfg).unwrap();
    assert!(saved.contains("window = [1100.0, 720.0]"), "{saved}");
}

#[test]
fn render_video_with_ffmpeg_or_a_png_sequence_without_it() {
    let tmp = tempfile::tempdir().unwrap();
    let fx = fixture();
    let mp4 = tmp.path().join("clip.mp4");
    let args = |out: &Path| {
        vec![
            "render".to_string(),
            fx.to_str().unwrap().to_string(),
            "--frames".into(),
            "0..12".into(),
            "--size".into(),
            "160x96".into(),
            "--video".into(),
            out.to_str().unwrap().to_string(),
        ]
    };
    let a = args(&mp4);
    let o = run(ipet(&a.iter().map(|s| s.as_str()).collect::<Vec<_>>()));
    let (so, se) = text(&o);
    if !o.status.success() && skip_no_gpu(&se) {
        return;
    }
    assert!(o.status.success(), "{se}");
    let have_ffmpeg = Command::new("ffprobe").arg("-version").output().is_ok();
    if have_ffmpeg {
        assert!(so.contains(&format!("wrote {}", mp4.display())), "{so}");
        let p = Command::new("ffprobe")
            .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
            .args([
                "-show_entries",
                "stream=nb_read_frames,width,height",
                "-of",
                "csv=p=0",
            ])
            .arg(&mp4)
            .output()
            .unwrap();
        // 160x96, 12 frames.
        assert_eq!(String::from_utf8_lossy(&p.stdout).trim(), "160,96,12");
    }
    // Without ffmpeg on PATH: a PNG sequence beside the requested file, and a note.
    let empty = tmp.path().join("empty-path");
    std::fs::create_dir_all(&empty).unwrap();
    let seq = tmp.path().join("seq.mp4");
    let a = args(&seq);
    let mut c = ipet(&a.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    c.env("PATH", &empty);
    let o = run(c);
    let (so, se) = text(&o);
    assert!(o.status.success(), "{se}");
    assert!(
        so.contains("ffmpeg not found: wrote a PNG sequence"),
        "{so}"
    );
    let n = std::fs::read_dir(tmp.path().join("seq.frames"))
        .unwrap()
        .count();
    assert_eq!(n, 12);
}
