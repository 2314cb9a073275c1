//! Helpers shared by the integration tests: run the `ipet` binary and read what it printed.
#![allow(dead_code, clippy::expect_used)]

use std::ffi::OsStr;
use std::path::PathBuf;
use std::process::{Command, Output};

/// Run `ipet` with `args` to completion.
pub fn ipet<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ipet"))
        .args(args)
        .output()
        .expect("run ipet")
}

/// What `ipet` wrote to stderr.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// What `ipet` wrote to stdout.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// stdout then stderr.
pub fn text(o: &Output) -> String {
    format!("{}{}", stdout(o), stderr(o))
}

/// A path under the repository's `tests/data`.
pub fn test_data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// `ipet synth` of one session into `<root>/ds` (30 fps, `seconds`, `cameras`, then `extra`
/// flags); returns the session folder `<root>/ds/sessions/s0001`.
pub fn synth_session(
    root: &std::path::Path,
    seconds: f64,
    cameras: usize,
    extra: &[&str],
) -> PathBuf {
    let out = root.join("ds");
    let (s, c) = (seconds.to_string(), cameras.to_string());
    let mut args = vec![
        "-q",
        "synth",
        "--out",
        out.to_str().expect("utf-8 temp path"),
        "--sessions",
        "1",
        "--seconds",
        &s,
        "--cameras",
        &c,
        "--fps",
        "30",
    ];
    args.extend_from_slice(extra);
    let o = ipet(&args);
    assert!(o.status.success(), "synth: {}", stderr(&o));
    out.join("sessions/s0001")
}

/// `ipet -q synth --out <out>` with `flags`; panics with synth's stderr when it fails.
pub fn synth(out: &std::path::Path, flags: &[&str]) {
    let mut args = vec![
        "-q",
        "synth",
        "--out",
        out.to_str().expect("utf-8 temp path"),
    ];
    args.extend_from_slice(flags);
    let o = ipet(&args);
    assert!(o.status.success(), "synth: {}", stderr(&o));
}
