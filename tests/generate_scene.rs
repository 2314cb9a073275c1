//! `ipet generate` fits the dog and the scene: the generated dog takes the session dog's bone
//! lengths (`--dog`, default the session's own `gt/dog.npz`), and dog keypoints inside the
//! human's body capsules are measured and pushed out (`--no-push-out`). Runs the committed
//! small bundle on a synthetic session (ONNX Runtime from `.venv`, `make setup-python`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, text};

use std::path::{Path, PathBuf};
use std::process::Output;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `ipet generate` on the committed bundle with `extra` arguments.
fn generate(human: &Path, out: &Path, extra: &[&str]) -> Output {
    let model = root().join("models/ipmg-small");
    let mut args = vec![
        "--threads",
        "2",
        "generate",
        "--model",
        model.to_str().unwrap(),
        "--human",
        human.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ipet(&args)
}

fn read<T: ndarray_npy::ReadableElement, D: ndarray::Dimension>(
    p: &Path,
    key: &str,
) -> ndarray::Array<T, D> {
    ndarray_npy::NpzReader::new(std::fs::File::open(p).unwrap())
        .unwrap()
        .by_name(key)
        .unwrap_or_else(|e| panic!("{}: {key}: {e}", p.display()))
}

const PARENTS: [usize; 20] = [
    5, 0, 0, 1, 2, 7, 7, 7, 5, 5, 6, 6, 8, 9, 10, 11, 12, 13, 14, 15,
];

/// Per sample and bone, the median length over frames (m).
fn median_bones(kp: &ndarray::Array4<f64>) -> Vec<[f64; 20]> {
    let (n, f) = (kp.shape()[0], kp.shape()[1]);
    (0..n)
        .map(|i| {
            std::array::from_fn(|j| {
                let p = PARENTS[j];
                let mut l: Vec<f64> = (0..f)
                    .map(|t| {
                        (0..3)
                            .map(|k| (kp[[i, t, j, k]] - kp[[i, t, p, k]]).powi(2))
                            .sum::<f64>()
                            .sqrt()
                    })
                    .collect();
                l.sort_by(f64::total_cmp);
                l[f / 2]
            })
        })
        .collect()
}

/// The number after `key` in `line` (up to the next space).
fn number_after(line: &str, key: &str) -> f64 {
    line.split(key)
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.trim_end_matches([',', ';']).parse().ok())
        .unwrap_or_else(|| panic!("no `{key}` number in: {line}"))
}

#[test]
fn generated_dog_has_the_session_dogs_size_and_penetration_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let o = ipet(&[
        "-q",
        "synth",
        "--out",
        ds.to_str().unwrap(),
        "--sessions",
        "1",
        "--seconds",
        "10",
        "--cameras",
        "2",
        "--seed",
        "7",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let session = ds.join("sessions/s0001");
    let gt = session.join("gt/dog.npz");
    let gt_bones: ndarray::Array1<f32> = read(&gt, "bone_lengths");

    // default: the session's own dog (gt/dog.npz)
    let npz = dir.path().join("gen.npz");
    let o = generate(&session, &npz, &["--samples", "3", "--seed", "2"]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    println!("{out}");
    assert!(
        out.contains(&format!("from {} `bone_lengths`", gt.display())),
        "{out}"
    );
    let size_line = out.lines().find(|l| l.starts_with("dog size:")).unwrap();
    let err_before = number_after(size_line, "bone-length error ");
    let tail = size_line.split("bone-length error ").nth(1).unwrap();
    let err_after = number_after(tail, " -> ");
    assert!(
        err_before > 1.0,
        "generated dog already of the target size? {out}"
    );
    assert!(err_after < 0.05, "{out}");
    let pen_line = out.lines().find(|l| l.starts_with("penetration")).unwrap();
    let gt_rate = number_after(pen_line, "ground truth ");
    let gen_rate = number_after(pen_line, "generated ");
    assert!((0.0..=100.0).contains(&gt_rate) && (0.0..=100.0).contains(&gen_rate));
    let kp: ndarray::Array4<f64> = read(&npz, "keypoints");
    assert_eq!(kp.shape(), &[3, 600, 20, 3]);
    let used: ndarray::Array1<f64> = read(&npz, "bone_lengths");
    let src: ndarray::Array1<u8> = read(&npz, "bone_lengths_source");
    assert_eq!(
        String::from_utf8(src.to_vec()).unwrap(),
        gt.display().to_string()
    );
    for (i, med) in median_bones(&kp).iter().enumerate() {
        for j in 0..20 {
            let want = f64::from(gt_bones[j]);
            assert!((used[j] - want).abs() < 1e-6);
            assert!(
                (med[j] - want).abs() < 1e-3,
                "sample {i} bone {j}: median {:.4} m vs gt {want:.4} m",
                med[j]
            );
        }
    }
    let after: ndarray::Array1<f64> = read(&npz, "penetration_rate");
    let before: ndarray::Array1<f64> = read(&npz, "penetration_rate_before");
    let pushed: ndarray::Array1<u8> = read(&npz, "push_out");
    let gt_npz: ndarray::Array1<f64> = read(&npz, "penetration_rate_gt");
    assert!((100.0 * gt_npz[0] - gt_rate).abs() < 0.051);
    for i in 0..3 {
        assert!(after[i] <= before[i]);
        assert_eq!(pushed[i] == 1, before[i] > gt_npz[0]);
        if pushed[i] == 1 {
            assert_eq!(after[i], 0.0);
        }
    }

    // --no-push-out keeps the rates; a BVH input with --dog takes that dog's size
    let npz2 = dir.path().join("gen_no_push.npz");
    let o = generate(
        &session,
        &npz2,
        &["--samples", "3", "--seed", "2", "--no-push-out"],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("(--no-push-out)"), "{}", text(&o));
    let before2: ndarray::Array1<f64> = read(&npz2, "penetration_rate");
    assert_eq!(before2, before);

    let bvh = root().join("crates/ipmg-infer/tests/fixtures/cmu_131_01.bvh");
    let npz3 = dir.path().join("bvh.npz");
    let o = generate(&bvh, &npz3, &["--dog", gt.to_str().unwrap()]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    assert!(out.contains("ground truth n/a"), "{out}");
    let kp: ndarray::Array4<f64> = read(&npz3, "keypoints");
    let med = &median_bones(&kp)[0];
    assert!((med[16] - f64::from(gt_bones[16])).abs() < 1e-3);

    // without --dog, a BVH keeps the model's size and says so in one line
    let npz4 = dir.path().join("bvh_plain.npz");
    let o = generate(&bvh, &npz4, &[]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    assert_eq!(out.matches("no target dog").count(), 1, "{out}");
    let mut z = ndarray_npy::NpzReader::new(std::fs::File::open(&npz4).unwrap()).unwrap();
    assert!(!z
        .names()
        .unwrap()
        .iter()
        .any(|n| n.starts_with("bone_lengths")));
}

#[test]
fn unusable_dog_files_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let bvh = root().join("crates/ipmg-infer/tests/fixtures/cmu_131_01.bvh");
    let bad = dir.path().join("bad.npz");
    let mut w = ndarray_npy::NpzWriter::new(std::fs::File::create(&bad).unwrap());
    w.add_array(
        "points",
        &ndarray::Array3::<f32>::from_elem((5, 20, 3), f32::NAN),
    )
    .unwrap();
    w.finish().unwrap();
    let o = generate(
        &bvh,
        &dir.path().join("o.npz"),
        &["--dog", bad.to_str().unwrap()],
    );
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    let lines: Vec<&str> = e.lines().collect();
    assert_eq!(lines.len(), 1, "{e}");
    assert!(
        lines[0].contains(bad.to_str().unwrap()) && lines[0].contains("--dog"),
        "{e}"
    );
    assert!(!dir.path().join("o.npz").exists());
}
