//! The bad-input corpus: every case is a command line a user could type (or a file they could
//! have), the exit it must give, a pattern its message must contain, and the paths that must
//! not exist afterwards (nothing half-written). Cases of issue 17's campaign that were accepted
//! or crashed before: NaN / negative / zero numeric flags of every command, sizes that cannot
//! be allocated, headers that claim more data than the file holds, audio shorter than the
//! session.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, stderr, synth_session};

use std::path::{Path, PathBuf};

/// One case: arguments, a fragment of stderr, paths that must not exist afterwards.
struct Case {
    args: Vec<String>,
    message: &'static str,
    absent: Vec<PathBuf>,
}

fn case(args: &[&str], message: &'static str, absent: &[&Path]) -> Case {
    Case {
        args: args.iter().map(|s| s.to_string()).collect(),
        message,
        absent: absent.iter().map(|p| p.to_path_buf()).collect(),
    }
}

fn run_all(cases: &[Case]) {
    let mut failed = Vec::new();
    for c in cases {
        let argv: Vec<&str> = c.args.iter().map(String::as_str).collect();
        let o = ipet(&argv);
        let err = String::from_utf8_lossy(&o.stderr);
        let ok_exit = o.status.code().is_some_and(|x| x != 0);
        let ok_msg = err.contains(c.message);
        let no_panic = !err.contains("panicked") && !err.contains("RUST_BACKTRACE");
        let left: Vec<&PathBuf> = c.absent.iter().filter(|p| p.exists()).collect();
        if !(ok_exit && ok_msg && no_panic && left.is_empty()) {
            failed.push(format!(
                "ipet {}: exit {:?}, stderr `{}`, left behind {left:?} (wanted `{}`)",
                c.args.join(" "),
                o.status.code(),
                err.trim(),
                c.message
            ));
        }
    }
    assert!(
        failed.is_empty(),
        "{} of {} cases:\n{}",
        failed.len(),
        cases.len(),
        failed.join("\n")
    );
}

/// A version-1 `.npy` member: a header claiming `descr` and `shape` (a Python tuple), padded to
/// 64 bytes as numpy does, then `data` (which may hold less than the claim).
fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(data);
    bytes
}

fn synth(dir: &Path) -> PathBuf {
    synth_session(dir, 2.0, 2, &[])
}

#[test]
fn numeric_flags_refuse_nan_negative_and_zero() {
    let tmp = tempfile::tempdir().unwrap();
    let s = synth(tmp.path());
    let s = s.to_str().unwrap();
    let new = tmp.path().join("new");
    let n = new.to_str().unwrap();
    let calib = format!("{s}/calibration.toml");
    let cases = vec![
        case(
            &["synth", "--out", n, "--fps", "NaN"],
            "invalid value 'NaN' for '--fps <FPS>'",
            &[&new],
        ),
        case(
            &["synth", "--out", n, "--fps", "1e9"],
            "must be a frame rate in (0, 10000]",
            &[&new],
        ),
        case(
            &["synth", "--out", n, "--snr-db", "NaN"],
            "is not a finite number",
            &[&new],
        ),
        case(
            &["synth", "--out", n, "--seconds=-1"],
            "-1 must be > 0",
            &[&new],
        ),
        case(
            &["synth", "--out", n, "--seconds", "1e7"],
            "GB per session (built in memory)",
            &[&new],
        ),
        case(
            &["synth", "--out", n, "--cameras", "1"],
            "--cameras 1 must be in 2..=64",
            &[&new],
        ),
        case(
            &["fit", s, "--temporal-weight", "NaN"],
            "invalid value 'NaN' for '--temporal-weight",
            &[],
        ),
        case(&["fit", s, "--prior-weight=-1"], "-1 must be >= 0", &[]),
        case(&["fit", s, "--fps", "0"], "0 must be a frame rate", &[]),
        case(&["triangulate", s, "--w-bone=-2"], "-2 must be >= 0", &[]),
        case(
            &["triangulate", s, "--w-smooth", "inf"],
            "is not a finite number",
            &[],
        ),
        case(
            &["triangulate", s, "--threshold", "NaN"],
            "--threshold",
            &[],
        ),
        case(
            &[
                "import",
                n,
                "--calibration",
                &calib,
                "--format",
                "dlc",
                "--fps",
                "0",
                "cam01=x.csv",
            ],
            "0 must be a frame rate",
            &[&new],
        ),
        case(
            &[
                "import",
                n,
                "--calibration",
                &calib,
                "--format",
                "openpose",
                "--assoc-threshold",
                "0",
                "cam01=x",
            ],
            "0 must be > 0",
            &[&new],
        ),
        case(
            &["generate", "--human", s, "--samples", "100000"],
            "--samples 100000: at most 256 per run",
            &[],
        ),
        case(
            &["generate", "--human", s, "--temperature", "NaN"],
            "invalid value 'NaN' for '--temperature",
            &[],
        ),
        case(
            &["generate", "--human", s, "--guidance=-1"],
            "-1 must be >= 0",
            &[],
        ),
        case(
            &["generate", "--human", s, "--fps", "0"],
            "0 must be a frame rate",
            &[],
        ),
        case(
            &["resample", s, "--fps", "0"],
            "0 must be a frame rate",
            &[],
        ),
        case(
            &["sync", s, "--fps", "NaN"],
            "invalid value 'NaN' for '--fps <FPS>'",
            &[],
        ),
        case(
            &["calibrate", "refine", &calib, "x.npz", "--loss-scale", "0"],
            "0 must be > 0",
            &[],
        ),
    ];
    run_all(&cases);
}

#[test]
fn size_claims_beyond_the_data_are_refused() {
    use std::io::Write;
    let tmp = tempfile::tempdir().unwrap();
    let s = synth(tmp.path());
    // a 2D keypoint member whose .npy header claims shape (10^10, 20, 3)
    let kp = s.join("keypoints2d/cam01.npz");
    let mut z = zip::ZipWriter::new(std::fs::File::create(&kp).unwrap());
    z.start_file("dog.npy", zip::write::SimpleFileOptions::default())
        .unwrap();
    z.write_all(&npy("<f4", "(10000000000, 20, 3)", &[0u8; 240]))
        .unwrap();
    z.finish().unwrap();
    // a BVH whose MOTION header claims 4e9 frames
    let bvh = tmp.path().join("huge.bvh");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let real = std::fs::read_dir(root.join("tests/data"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|e| e == "bvh"));
    let text = match real {
        Some(p) => std::fs::read_to_string(p).unwrap(),
        None => "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n0 0 0\n".into(),
    };
    let i = text.find("Frames:").unwrap();
    let j = i + text[i..].find('\n').unwrap();
    std::fs::write(
        &bvh,
        format!("{}Frames: 4000000000{}", &text[..i], &text[j..]),
    )
    .unwrap();
    // correspondences that no two cameras see: camera 0 points 0..29, camera 1 points 30..59
    let pts = tmp.path().join("points.npz");
    let mut p2d = ndarray::Array3::<f64>::from_elem((2, 60, 2), f64::NAN);
    for n in 0..60 {
        let c = n / 30;
        p2d[[c, n, 0]] = 100.0 + n as f64;
        p2d[[c, n, 1]] = 200.0;
    }
    {
        let mut w = ndarray_npy::NpzWriter::new(std::fs::File::create(&pts).unwrap());
        w.add_array("p2d", &p2d).unwrap();
        w.finish().unwrap();
    }
    let refined = tmp.path().join("refined.toml");
    let fig = tmp.path().join("fig.png");
    let tri = s.join("triangulated");
    let cases = vec![
        case(
            &["triangulate", s.to_str().unwrap()],
            "claims shape (10000000000, 20, 3) = 2400000000000 bytes, but the member holds 240 bytes",
            &[&tri],
        ),
        case(
            &[
                "calibrate",
                "refine",
                s.join("calibration.toml").to_str().unwrap(),
                pts.to_str().unwrap(),
                "--out",
                refined.to_str().unwrap(),
            ],
            "only 0 points are seen by at least 2 cameras",
            &[&refined],
        ),
        case(
            &["generate", "--human", bvh.to_str().unwrap()],
            "the MOTION header claims more frames than it holds",
            &[],
        ),
        case(
            &[
                "render",
                s.to_str().unwrap(),
                "--frames",
                "0..60:1",
                "--size",
                "8192x8192",
                "-o",
                fig.to_str().unwrap(),
            ],
            "at most 65535 px a side",
            &[&fig],
        ),
    ];
    run_all(&cases);
}

#[test]
fn audio_shorter_than_the_session_is_named_by_check() {
    let tmp = tempfile::tempdir().unwrap();
    let s = synth(tmp.path());
    let wav = s.join("audio.wav");
    let mut r = hound::WavReader::open(&wav).unwrap();
    let spec = r.spec();
    let samples: Vec<i16> = r.samples::<i16>().map(|x| x.unwrap()).collect();
    let mut w = hound::WavWriter::create(&wav, spec).unwrap();
    for x in &samples[..samples.len() / 2] {
        w.write_sample(*x).unwrap();
    }
    w.finalize().unwrap();
    run_all(&[case(
        &["check", s.to_str().unwrap()],
        "holds 1.00 s of audio but the session is 2.00 s",
        &[],
    )]);
}

#[test]
fn os_errors_are_said_once_and_name_the_users_path() {
    let tmp = tempfile::tempdir().unwrap();
    let s = synth(tmp.path());
    let blocker = tmp.path().join("a-file");
    std::fs::write(&blocker, b"x").unwrap();
    let under = blocker.join("out");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["synth".into(), "--out".into(), under.display().to_string()],
            "synth",
        ),
        (
            vec![
                "render".into(),
                s.display().to_string(),
                "--out".into(),
                under.join("fig.png").display().to_string(),
            ],
            "render",
        ),
        (
            vec![
                "triangulate".into(),
                s.display().to_string(),
                "--out".into(),
                under.join("dog.npz").display().to_string(),
            ],
            "triangulate",
        ),
    ];
    for (args, what) in cases {
        let o = ipet(&args);
        let e = stderr(&o);
        assert!(!o.status.success(), "{what}: {e}");
        let line = e
            .lines()
            .find(|l| l.starts_with("error:"))
            .unwrap_or_else(|| panic!("{what}: no error line in {e}"));
        assert!(line.contains("a-file"), "{what}: {line}");
        assert!(line.matches("os error").count() <= 1, "{what}: {line}");
        assert!(!line.contains(".ipet-tmp-"), "{what}: {line}");
    }
}

/// At least one refusal per command on files that are missing or of the wrong kind.
#[test]
fn every_command_names_what_is_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let s = synth(tmp.path());
    let ss = s.to_str().unwrap();
    let st = s.join("session.toml");
    let o = tmp.path().join("out");
    let png = o.join("fig.png");
    let cal = s.join("calibration.toml");
    let imp = tmp.path().join("imp");
    let refined = o.join("refined.toml");
    let gen = o.join("gen");
    run_all(&[
        case(
            &["check", st.to_str().unwrap()],
            "is a file, not a session folder",
            &[],
        ),
        case(&["sync", "/nonexistent/rec"], "/nonexistent/rec", &[]),
        case(&["resample", ss, "--fps", "30"], "run `ipet sync", &[]),
        case(
            &[
                "render",
                ss,
                "--size",
                "0x0",
                "--out",
                png.to_str().unwrap(),
            ],
            "--size",
            &[&png],
        ),
        case(
            &[
                "render",
                ss,
                "--frames",
                "99999",
                "--out",
                png.to_str().unwrap(),
            ],
            "past the end of the timeline",
            &[&png],
        ),
        case(
            &[
                "render",
                ss,
                "--camera",
                "capture:cam99",
                "--out",
                png.to_str().unwrap(),
            ],
            "no camera `cam99`",
            &[&png],
        ),
        case(
            &[
                "import",
                imp.to_str().unwrap(),
                "--calibration",
                "/nonexistent/calib.toml",
                "--format",
                "dlc",
                "cam01=x.csv",
            ],
            "/nonexistent/calib.toml",
            &[&imp],
        ),
        case(
            &[
                "calibrate",
                "refine",
                cal.to_str().unwrap(),
                "/nonexistent/points.npz",
                "--out",
                refined.to_str().unwrap(),
            ],
            "/nonexistent/points.npz",
            &[&refined],
        ),
        case(
            &[
                "generate",
                "--human",
                "/nonexistent",
                "--out",
                gen.to_str().unwrap(),
            ],
            "not a session folder, .npz or .bvh",
            &[&gen],
        ),
        case(
            &["fit", ss, "--input", "/nonexistent/tri.npz"],
            "/nonexistent/tri.npz",
            &[],
        ),
        case(&["view", ss, "--window", "0x0"], "--window", &[]),
        case(&["triangulate", ss, "--stages", "bogus"], "bogus", &[]),
    ]);
}

/// A human mask that does not fit its camera, or whose data is cut short, is refused naming
/// the mask file, and nothing is written.
#[test]
fn masks_that_do_not_fit_or_are_cut_short_are_refused() {
    use std::io::Write;
    let tmp = tempfile::tempdir().unwrap();
    let s = synth(tmp.path());
    let tri = s.join("triangulated");
    let mask = s.join("masks/cam01.npz");
    let frames = ipet_core::mask_npz::read_mask(&mask).unwrap().0.shape()[0];
    let write = |m: ndarray::Array3<u8>| {
        let mut z = ipet_core::npz::NpzOut::new();
        z.add("mask", m)
            .add("scale", ndarray::Array1::from(vec![8i32]));
        z.write(&mask).unwrap();
    };
    write(ndarray::Array3::zeros((frames, 10, 10)));
    run_all(&[case(
        &["triangulate", s.to_str().unwrap()],
        "masks/cam01.npz: mask is 10x10 cells at scale 8 (80x80 px)",
        &[&tri],
    )]);
    // a member whose header claims every frame but holds 240 bytes of them
    let mut z = zip::ZipWriter::new(std::fs::File::create(&mask).unwrap());
    z.start_file("scale.npy", zip::write::SimpleFileOptions::default())
        .unwrap();
    z.write_all(&npy("<i4", "(1,)", &8i32.to_le_bytes()))
        .unwrap();
    z.start_file("mask.npy", zip::write::SimpleFileOptions::default())
        .unwrap();
    z.write_all(&npy("|u1", &format!("({frames}, 135, 240)"), &[0u8; 240]))
        .unwrap();
    z.finish().unwrap();
    run_all(&[case(
        &["triangulate", s.to_str().unwrap()],
        "cannot be read",
        &[&tri],
    )]);
}
