//! Property tests of every parser of user files: mutated copies of real and generated files
//! (byte flips, truncations, insertions, numbers replaced by NaN / huge / negative ones, lines
//! dropped or repeated) must give `Ok` or one error line that names the file — never a
//! panic, an abort or a multi-line message.
//!
//! The runs are deterministic (a fixed ChaCha seed) and bounded: `IPET_FUZZ_CASES` cases per
//! parser (default 48, about half a minute for all of them in a release build). A longer
//! campaign: `IPET_FUZZ_CASES=5000 cargo test --release --test fuzz_parsers`; a new seed:
//! `IPET_FUZZ_SEED=<u64>`. A failure prints the mutations that broke the parser (proptest
//! shrinks them to a minimal list).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{synth_session, test_data};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::io::Write;
use std::path::{Path, PathBuf};

/// One edit of a file's bytes.
#[derive(Debug, Clone)]
enum Mutation {
    /// XOR the byte at (pos mod len) with a non-zero value.
    Flip(usize, u8),
    /// Keep the first (pos mod len + 1) bytes.
    Truncate(usize),
    /// Insert bytes at (pos mod len + 1).
    Insert(usize, Vec<u8>),
    /// Replace the k-th (mod count) number of the text with one of [`NUMBERS`].
    Number(usize, usize),
    /// Drop the k-th (mod count) line.
    DropLine(usize),
    /// Repeat the k-th (mod count) line.
    RepeatLine(usize),
}

/// What a number in a file becomes.
const NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "-0.0",
    "1e308",
    "-1e308",
    "1e-320",
    "4000000000",
    "18446744073709551616",
    "99999999999999999999999",
    "2147483648",
    "",
    "\"x\"",
    "[]",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => (any::<usize>(), 1u8..=255).prop_map(|(p, b)| Mutation::Flip(p, b)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        1 => (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(p, v)| Mutation::Insert(p, v)),
        4 => (any::<usize>(), 0..NUMBERS.len()).prop_map(|(k, n)| Mutation::Number(k, n)),
        1 => any::<usize>().prop_map(Mutation::DropLine),
        1 => any::<usize>().prop_map(Mutation::RepeatLine),
    ]
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(mutation(), 1..6)
}

/// Byte ranges of the numbers (`-?digits[.digits][e[+-]digits]`) in `b`.
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && i + 1 < b.len() && b[i + 1].is_ascii_digit());
        let glued = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !glued {
            let s = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_digit()
                    || b[i] == b'.'
                    || b[i] == b'e'
                    || b[i] == b'E'
                    || ((b[i] == b'-' || b[i] == b'+') && matches!(b[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

fn lines(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut s = 0;
    for (i, &c) in b.iter().enumerate() {
        if c == b'\n' {
            out.push((s, i + 1));
            s = i + 1;
        }
    }
    if s < b.len() {
        out.push((s, b.len()));
    }
    out
}

fn apply(seed: &[u8], muts: &[Mutation]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for m in muts {
        if b.is_empty() {
            break;
        }
        match m {
            Mutation::Flip(p, x) => {
                let i = p % b.len();
                b[i] ^= x;
            }
            Mutation::Truncate(p) => b.truncate(p % b.len() + 1),
            Mutation::Insert(p, v) => {
                let i = p % (b.len() + 1);
                b.splice(i..i, v.iter().copied());
            }
            Mutation::Number(k, n) => {
                let nums = numbers(&b);
                if let Some(&(s, e)) = nums.get(k % nums.len().max(1)) {
                    b.splice(s..e, NUMBERS[*n].bytes());
                }
            }
            Mutation::DropLine(k) | Mutation::RepeatLine(k) => {
                let ls = lines(&b);
                let (s, e) = ls[k % ls.len()];
                if matches!(m, Mutation::DropLine(_)) {
                    b.drain(s..e);
                } else {
                    let l = b[s..e].to_vec();
                    b.splice(e..e, l);
                }
            }
        }
    }
    b
}

fn cases() -> u32 {
    std::env::var("IPET_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(48)
}

fn runner() -> TestRunner {
    let seed: u64 = std::env::var("IPET_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x1fe7);
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    TestRunner::new_with_rng(
        Config {
            cases: cases(),
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &key),
    )
}

/// The error contract: one line that names the file (its name, or a path under the folder
/// the parser was given).
fn check_error(msg: &str, named: &[&str]) -> Result<(), TestCaseError> {
    prop_assert!(!msg.trim().is_empty(), "empty error message");
    prop_assert!(
        !msg.trim_end().contains('\n'),
        "a multi-line error message:\n{msg}"
    );
    prop_assert!(
        named.iter().any(|n| msg.contains(n)),
        "the error names none of {named:?}: {msg}"
    );
    Ok(())
}

/// Fuzz `parse` on mutated copies of `seed`, written to `dir/name` each case. The other
/// files of `dir` (written by the caller) stay as they are. Returns how many mutated files
/// parsed without error.
fn fuzz<T, E: std::fmt::Display>(
    label: &str,
    dir: &Path,
    name: &str,
    seed: &[u8],
    parse: impl Fn(&Path) -> Result<T, E>,
) -> usize {
    let path = dir.join(name);
    // the seed itself parses: the mutations start from a valid file
    std::fs::write(&path, seed).unwrap();
    if let Err(e) = parse(&path) {
        panic!("{label}: the unmutated seed {name} does not parse: {e}");
    }
    let stem = Path::new(name)
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or(name)
        .to_string();
    let dname = dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("")
        .to_string();
    let ok = std::cell::Cell::new(0usize);
    let mut r = runner();
    let res = r.run(&mutations(), |muts| {
        let bytes = apply(seed, &muts);
        std::fs::write(&path, &bytes).unwrap();
        match parse(&path) {
            Ok(_) => ok.set(ok.get() + 1),
            Err(e) => check_error(&e.to_string(), &[&stem, &dname])?,
        }
        Ok(())
    });
    if let Err(e) = res {
        panic!("{label}: {e}");
    }
    eprintln!(
        "{label}: {} cases, {} parsed, the rest refused in one line",
        cases(),
        ok.get()
    );
    ok.get()
}

/// A small synthetic session (1 s, 2 cameras) whose files seed the generated formats.
fn session(root: &Path) -> PathBuf {
    synth_session(root, 1.0, 2, &[])
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn toml_session_calibration_and_sync_files() {
    let tmp = tempfile::tempdir().unwrap();
    let s = session(tmp.path());
    let d = tmp.path().join("f");
    std::fs::create_dir_all(&d).unwrap();
    fuzz(
        "session.toml",
        &d,
        "session.toml",
        &read(&s.join("session.toml")),
        ipet_core::session::SessionInfo::read,
    );
    fuzz(
        "dataset.toml",
        &d,
        "dataset.toml",
        &read(&tmp.path().join("ds/dataset.toml")),
        ipet_core::session::DatasetInfo::read,
    );
    fuzz(
        "calibration.toml (ipet)",
        &d,
        "calibration.toml",
        &read(&s.join("calibration.toml")),
        ipet_core::Calibration::read,
    );
    let anipose = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/anipose/calib__7cam-allen-mouse__calibration.toml");
    fuzz(
        "calibration.toml (anipose)",
        &d,
        "anipose.toml",
        &read(&anipose),
        ipet_core::Calibration::read,
    );
    fuzz(
        "Pose2Sim calibration",
        &d,
        "Calib_qualisys.toml",
        &read(&test_data("pose2sim/Calib_qualisys.toml")),
        ipet_import::read_pose2sim_calibration,
    );
    // the documented sync.toml example (docs/FORMATS.md) parses, and its mutations are handled
    let doc =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs/FORMATS.md"))
            .unwrap();
    let at = doc.find("## `sync.toml` (`ipet sync`)").unwrap();
    let body = &doc[at..];
    let a = body.find("```toml\n").unwrap() + 8;
    let b = a + body[a..].find("```").unwrap();
    fuzz("sync.toml", &d, "sync.toml", &body.as_bytes()[a..b], |p| {
        ipet_core::sync::SyncManifest::read(p)
    });
}

/// `.npz` members as (name, .npy bytes), stored (uncompressed) so the mutations reach the
/// headers and the data rather than the deflate stream.
fn npz_members(p: &Path) -> Vec<(String, Vec<u8>)> {
    let f = std::fs::File::open(p).unwrap();
    let mut z = zip::ZipArchive::new(f).unwrap();
    (0..z.len())
        .map(|i| {
            let mut m = z.by_index(i).unwrap();
            let mut v = Vec::new();
            std::io::Read::read_to_end(&mut m, &mut v).unwrap();
            (m.name().to_string(), v)
        })
        .collect()
}

fn write_npz(p: &Path, members: &[(String, Vec<u8>)]) {
    let f = std::fs::File::create(p).unwrap();
    let mut z = zip::ZipWriter::new(f);
    let o =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for (n, b) in members {
        z.start_file(n.as_str(), o).unwrap();
        z.write_all(b).unwrap();
    }
    z.finish().unwrap();
}

/// Fuzz the members of an npz one at a time (each case mutates one member, chosen by the
/// case), the archive rebuilt around it.
fn fuzz_npz<T, E: std::fmt::Display>(
    label: &str,
    path: &Path,
    members: &[(String, Vec<u8>)],
    parse: impl Fn(&Path) -> Result<T, E>,
) {
    write_npz(path, members);
    if let Err(e) = parse(path) {
        panic!("{label}: the unmutated seed does not parse: {e}");
    }
    let name = path.file_name().unwrap().to_str().unwrap().to_string();
    let mut r = runner();
    let res = r.run(&(0..members.len(), mutations()), |(k, muts)| {
        let mut ms = members.to_vec();
        // most mutations in the header (the first 128 bytes): shapes, dtypes, order
        let header = ms[k].1.len().min(128);
        let muts: Vec<Mutation> = muts
            .into_iter()
            .map(|m| match m {
                Mutation::Flip(p, x) if p % 2 == 0 => Mutation::Flip(p % header, x),
                m => m,
            })
            .collect();
        ms[k].1 = apply(&members[k].1, &muts);
        write_npz(path, &ms);
        if let Err(e) = parse(path) {
            check_error(&e.to_string(), &[&name])?;
        }
        Ok(())
    });
    if let Err(e) = res {
        panic!("{label}: {e}");
    }
}

#[test]
fn npz_keypoints_ground_truth_and_masks() {
    use ipet_core::npz::NpzIn;
    let tmp = tempfile::tempdir().unwrap();
    let s = session(tmp.path());
    let d = tmp.path().join("f");
    std::fs::create_dir_all(&d).unwrap();
    // keypoints2d the way `ipet triangulate` reads them: the whole session folder
    let k2 = npz_members(&s.join("keypoints2d/cam01.npz"));
    let sess = tmp.path().join("ds/sessions/s0001");
    let sk = ipet_core::Skeleton::dog();
    fuzz_npz(
        "keypoints2d/cam01.npz",
        &sess.join("keypoints2d/cam01.npz"),
        &k2,
        |_| triangulate::pipeline::load_inputs(&sess, &sk, true),
    );
    write_npz(&sess.join("keypoints2d/cam01.npz"), &k2);
    let masks = npz_members(&s.join("masks/cam01.npz"));
    fuzz_npz(
        "masks/cam01.npz",
        &sess.join("masks/cam01.npz"),
        &masks,
        |_| triangulate::pipeline::load_inputs(&sess, &sk, true),
    );
    // gt/dog.npz as any reader of keypoints does: (T, 20, 3) floats
    let dog = npz_members(&s.join("gt/dog.npz"));
    fuzz_npz("gt/dog.npz", &d.join("dog.npz"), &dog, |p| {
        NpzIn::open(p)?.f32("keypoints", &[None, Some(20), Some(3)])
    });
    // a real anipose points file
    let pts = npz_members(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/anipose/calib__mouse-outdoor__points_right_4_10_2026_sub.npz"),
    );
    fuzz_npz("anipose points npz", &d.join("points.npz"), &pts, |p| {
        // as `ipet calibrate refine` reads it
        NpzIn::open(p)?.read::<f64>("p2d", &[None, None, Some(2)])
    });
    // the generated human the way `ipet generate --human` reads it
    let human = npz_members(&s.join("gt/human.npz"));
    fuzz_npz("gt/human.npz", &d.join("human.npz"), &human, |p| {
        ipmg_infer::human::read_npz(p, Some(30.0))
    });
}

#[test]
fn detector_outputs_openpose_deeplabcut_sleap_mmpose_trc() {
    use ipet_import::{InstancePick, KeypointSet, OpenPoseKind};
    let tmp = tempfile::tempdir().unwrap();
    // OpenPose: a folder of three frames, one of them mutated
    let src = test_data("pose2sim/S00_P00_T01_BalancingTrial/pose/cam01_json");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&src)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let op = tmp.path().join("cam01_json");
    std::fs::create_dir_all(&op).unwrap();
    for f in &files[..3] {
        std::fs::copy(f, op.join(f.file_name().unwrap())).unwrap();
    }
    let first = files[1].file_name().unwrap().to_str().unwrap().to_string();
    fuzz("OpenPose JSON", &op, &first, &read(&files[1]), |_| {
        ipet_import::read_openpose_folder(&op, OpenPoseKind::Pose(KeypointSet::Body25B))
    });
    let d = tmp.path().join("f");
    std::fs::create_dir_all(&d).unwrap();
    let dlc = test_data("deeplabcut/vid1_camera-1DLC_resnet50_TESTNov4shuffle1_10filtered.csv");
    fuzz("DeepLabCut CSV", &d, "dlc.csv", &read(&dlc), |p| {
        ipet_import::read_deeplabcut_csv(p)
    });
    let ma = test_data(
        "deeplabcut/m3v1mp4shortDLC_effnet_b0_multi_mouseApr12shuffle1_5_el_filtered.csv",
    );
    fuzz(
        "DeepLabCut multi-animal CSV",
        &d,
        "ma.csv",
        &read(&ma),
        |p| ipet_import::read_deeplabcut(p, Some("individual1")),
    );
    let h5 = test_data("deeplabcut/vid1_camera-1DLC_resnet50_TESTNov4shuffle1_10filtered.h5");
    fuzz("DeepLabCut .h5", &d, "dlc.h5", &read(&h5), |p| {
        ipet_import::read_deeplabcut_h5(p)
    });
    let sl = test_data("sleap/two_mice.analysis.h5");
    fuzz(
        "SLEAP analysis .h5",
        &d,
        "sleap.analysis.h5",
        &read(&sl),
        ipet_import::read_sleap_analysis,
    );
    let trc = test_data(
        "pose2sim/S00_P00_T01_BalancingTrial/pose-3d/S00_P00_T01_BalancingTrial_0-100.trc",
    );
    fuzz("TRC", &d, "trial.trc", &read(&trc), |p| {
        triangulate::trc::read_trc(p, triangulate::trc::TrcAxes::Pose2SimYUp)
    });
    // MMPose: a list of frames with COCO-17 instances
    let mut mm = String::from("[");
    for f in 0..3 {
        let kp: Vec<String> = (0..17)
            .map(|j| format!("[{}.5, {}.25]", 100 + 3 * j + f, 200 + 7 * j))
            .collect();
        let sc: Vec<String> = (0..17).map(|j| format!("0.{}", 50 + j)).collect();
        mm += &format!(
            "{}{{\"frame_id\": {f}, \"instances\": [{{\"keypoints\": [{}], \"keypoint_scores\": [{}], \"bbox\": [[90.0, 190.0, 200.0, 330.0]]}}]}}",
            if f > 0 { ", " } else { "" },
            kp.join(", "),
            sc.join(", ")
        );
    }
    mm += "]";
    fuzz("MMPose JSON", &d, "pred.json", mm.as_bytes(), |p| {
        ipet_import::read_mmpose_json(p, InstancePick::Index(0))
    });
}

#[test]
fn bvh_glb_wav_png_and_bundle_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("f");
    std::fs::create_dir_all(&d).unwrap();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    fuzz(
        "BVH",
        &d,
        "take.bvh",
        &read(&root.join("crates/ipmg-infer/tests/fixtures/cmu_131_01.bvh")),
        ipmg_infer::bvh::read_bvh,
    );
    let fox = read(&root.join("crates/smal-fit/tests/fixtures/Fox.glb"));
    fuzz("glb (fit model)", &d, "Fox.glb", &fox, |p| {
        smal_fit::gltf::load_glb(p)
    });
    fuzz("glb (viewer)", &d, "Fox2.glb", &fox, |p| {
        viewer::mesh::load_gltf(p)
    });
    let s = session(tmp.path());
    fuzz("WAV", &d, "audio.wav", &read(&s.join("audio.wav")), |p| {
        ipet_core::audio::read_wav_mono(p)
    });
    // a mask PNG as `ipet import` and the viewer read it
    let mask = d.join("seed_mask.png");
    let mut img = image::GrayImage::new(64, 36);
    for (x, y, p) in img.enumerate_pixels_mut() {
        p.0[0] = if (x / 8 + y / 6) % 2 == 0 { 255 } else { 0 };
    }
    img.save(&mask).unwrap();
    fuzz("mask PNG", &d, "mask.png", &read(&mask), |p| {
        ipet_core::mask_png::read_mask_png(p)
    });
    // the bundle manifest (`ipet generate --model`): only manifest.json is read here
    let bundle = d.join("bundle");
    std::fs::create_dir_all(&bundle).unwrap();
    fuzz(
        "manifest.json",
        &bundle,
        "manifest.json",
        &read(&root.join("models/ipmg-small/manifest.json")),
        |_| ipmg_infer::Manifest::read(&bundle),
    );
}

#[test]
fn mutations_do_what_they_say() {
    let t = b"a = 1.5\nb = [2, -3e-4]\nname = \"x9\"\n";
    assert_eq!(numbers(t).len(), 3);
    assert_eq!(
        apply(t, &[Mutation::Number(1, 0)]),
        b"a = 1.5\nb = [NaN, -3e-4]\nname = \"x9\"\n"
    );
    assert_eq!(apply(t, &[Mutation::DropLine(0)]), &t[8..]);
    assert_eq!(apply(t, &[Mutation::Truncate(3)]), b"a = ");
    assert_eq!(
        apply(t, &[Mutation::RepeatLine(0)]).len(),
        t.len() + 8,
        "one line repeated"
    );
}
