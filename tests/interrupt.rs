//! Interruptions: SIGINT and SIGKILL in the middle of the commands that write several files
//! (synth, triangulate --all, sync --apply, render --video, resample). Whatever an
//! interrupted run leaves must be either complete or invisible to the next command (hidden
//! `.partial` / temporary names): no half-written session, npz, video folder or MP4 that a
//! later command would trust. A rerun afterwards must succeed.
//!
//! Each case waits until the command has visibly started writing (a file in its temporary
//! output), then signals it, and asserts it was still running when signalled.
#![cfg(unix)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, stderr};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy)]
enum Signal {
    Int,
    Kill,
}

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_ipet"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn ipet")
}

/// Wait (polling every 2 ms, at most 120 s) until `started` holds, then send `sig`; panics
/// when the command finished first.
fn interrupt(mut child: Child, sig: Signal, what: &str, started: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !started() {
        if let Some(st) = child.try_wait().unwrap() {
            panic!("{what}: finished ({st}) before it could be interrupted; make the input larger");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "{what}: never started writing"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(
        child.try_wait().unwrap().is_none(),
        "{what}: finished before the signal"
    );
    match sig {
        Signal::Kill => child.kill().unwrap(),
        Signal::Int => {
            let st = Command::new("kill")
                .args(["-s", "INT", &child.id().to_string()])
                .status()
                .unwrap();
            assert!(st.success());
        }
    }
    let st = child.wait().unwrap();
    assert!(!st.success(), "{what}: exit {st} after {sig:?}");
}

/// Files under `dir` (recursively), hidden ones included.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// A hidden folder `dir/.<*>.partial` holding at least one file.
fn partial_with_files(dir: &Path) -> bool {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten().any(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.starts_with('.') && n.ends_with(".partial") && !files(&e.path()).is_empty()
            })
        })
        .unwrap_or(false)
}

fn visible_dirs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
                .map(|e| e.path())
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn synth(out: &Path, extra: &[&str]) {
    let mut args = vec!["-q", "synth", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = ipet(&args);
    assert!(o.status.success(), "synth: {}", stderr(&o));
}

fn check_ok(p: &Path) {
    let o = ipet(&["-q", "check", p.to_str().unwrap()]);
    assert!(
        o.status.success(),
        "{} left by an interrupted run does not pass `ipet check`: {}",
        p.display(),
        stderr(&o)
    );
}

#[test]
fn interrupted_synth_leaves_only_complete_sessions() {
    for sig in [Signal::Int, Signal::Kill] {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("ds");
        let o = out.to_str().unwrap();
        let args = [
            "-q",
            "synth",
            "--out",
            o,
            "--sessions",
            "6",
            "--seconds",
            "20",
            "--cameras",
            "4",
            "--threads",
            "1",
        ];
        let sessions = out.join("sessions");
        // one session finished and the next one half-written
        interrupt(spawn(&args), sig, "synth", || {
            !visible_dirs(&sessions).is_empty() && partial_with_files(&sessions)
        });
        for s in visible_dirs(&sessions) {
            check_ok(&s);
        }
        // no dataset.toml: the dataset is not mistaken for a complete one
        assert!(
            !out.join("dataset.toml").exists(),
            "{sig:?}: dataset.toml written"
        );
        let c = ipet(&["-q", "check", o]);
        assert!(!c.status.success() && stderr(&c).contains("dataset.toml"));
        // a rerun completes and cleans up
        let r = ipet(&args);
        assert!(r.status.success(), "{}", stderr(&r));
        check_ok(&out);
        assert!(
            !partial_with_files(&sessions),
            "{sig:?}: .partial left after a rerun"
        );
    }
}

#[test]
fn interrupted_triangulate_all_leaves_whole_npz_files() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    synth(
        &ds,
        &["--sessions", "4", "--seconds", "20", "--cameras", "6"],
    );
    for sig in [Signal::Int, Signal::Kill] {
        let sessions = visible_dirs(&ds.join("sessions"));
        for s in &sessions {
            let _ = std::fs::remove_dir_all(s.join("triangulated"));
        }
        let args = [
            "-q",
            "triangulate",
            ds.to_str().unwrap(),
            "--all",
            "--threads",
            "1",
        ];
        let outs: Vec<PathBuf> = sessions
            .iter()
            .map(|s| s.join("triangulated/dog.npz"))
            .collect();
        interrupt(spawn(&args), sig, "triangulate --all", || {
            outs.iter().any(|p| p.exists())
        });
        let mut done = 0;
        for p in &outs {
            if p.exists() {
                let mut z = ipet_core::npz::NpzIn::open(p).unwrap();
                z.f32("points", &[None, Some(20), Some(3)])
                    .unwrap_or_else(|e| panic!("{sig:?}: half-written {}: {e}", p.display()));
                done += 1;
            }
            // temporary files of the atomic writes are hidden
            for f in files(p.parent().unwrap()) {
                let n = f.file_name().unwrap().to_string_lossy().into_owned();
                assert!(
                    !n.ends_with(".npz") || n == "dog.npz" || n.starts_with('.'),
                    "{sig:?}: {n}"
                );
            }
        }
        assert!(done < outs.len(), "{sig:?}: every session finished");
        let r = ipet(&args);
        assert!(r.status.success(), "{}", stderr(&r));
        assert!(outs.iter().all(|p| p.exists()));
    }
}

fn have_ffmpeg() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// A synthetic session with videos (`synth --videos`) and its `sync.toml`.
fn video_session(root: &Path) -> PathBuf {
    let ds = root.join("ds");
    synth(
        &ds,
        &[
            "--sessions",
            "1",
            "--seconds",
            "12",
            "--cameras",
            "6",
            "--videos",
        ],
    );
    let s = ds.join("sessions/s0001");
    let o = ipet(&["-q", "sync", s.to_str().unwrap()]);
    assert!(o.status.success(), "sync: {}", stderr(&o));
    s
}

#[test]
fn interrupted_sync_apply_render_video_and_resample_leave_nothing_trusted() {
    if !have_ffmpeg() {
        // `make test` installs ffmpeg; a bare `cargo test` without it cannot make videos
        eprintln!("ffmpeg not found: the video interruption cases need it (make setup-system)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let s = video_session(tmp.path());
    let ss = s.to_str().unwrap();
    let n_videos = files(&s.join("videos"))
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "mp4"))
        .count();
    for sig in [Signal::Int, Signal::Kill] {
        // sync --apply: synced/ is absent or holds every video
        let _ = std::fs::remove_dir_all(s.join("synced"));
        let args = ["-q", "sync", ss, "--apply", "--fps", "30"];
        interrupt(spawn(&args), sig, "sync --apply", || partial_with_files(&s));
        assert!(
            !s.join("synced").exists(),
            "{sig:?}: synced/ exists after an interrupted --apply"
        );
        let r = ipet(&args);
        assert!(r.status.success(), "{}", stderr(&r));
        let synced = files(&s.join("synced"))
            .iter()
            .filter(|p| p.extension().is_some_and(|e| e == "mp4"))
            .count();
        assert_eq!(synced, n_videos, "{sig:?}: a rerun writes every video");

        // resample: the output folder is absent or complete
        let out = s.join("resampled");
        let _ = std::fs::remove_dir_all(&out);
        // (synth's detections already cover only the overlap)
        let args = ["-q", "resample", ss, "--fps", "25", "--already-trimmed"];
        interrupt(spawn(&args), sig, "resample", || partial_with_files(&out));
        assert!(
            !out.join("keypoints2d").exists(),
            "{sig:?}: resampled/keypoints2d exists after an interrupted resample"
        );
        let r = ipet(&args);
        assert!(r.status.success(), "{}", stderr(&r));

        // render --video: no MP4 under the requested name
        let mp4 = tmp.path().join(format!("out-{sig:?}.mp4"));
        let args = [
            "-q",
            "render",
            ss,
            "--video",
            mp4.to_str().unwrap(),
            "--size",
            "320x240",
        ];
        let dir = tmp.path().to_path_buf();
        let name = mp4.file_name().unwrap().to_string_lossy().into_owned();
        interrupt(spawn(&args), sig, "render --video", || {
            files(&dir).iter().any(|p| {
                let n = p.file_name().unwrap().to_string_lossy().into_owned();
                n.starts_with(".ipet-tmp-")
                    && n.contains(&name)
                    && p.metadata().is_ok_and(|m| m.len() > 0)
            })
        });
        std::thread::sleep(Duration::from_millis(300)); // ffmpeg finishing its temporary file
        assert!(
            !mp4.exists(),
            "{sig:?}: {} written by an interrupted render",
            mp4.display()
        );
        let r = ipet(&args);
        assert!(r.status.success(), "{}", stderr(&r));
        assert!(mp4.metadata().unwrap().len() > 1000);
    }
}
