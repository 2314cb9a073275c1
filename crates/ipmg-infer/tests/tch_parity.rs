//! The libtorch backend (cargo feature `tch`) against ONNX Runtime on the committed bundle
//! `models/ipmg-small` and synthetic sessions: greedy (top-k 1) human, translation and pet
//! tokens identical, decoded world motion within 1e-4 m (one window, and a 20 s input whose
//! second window re-encodes the first one's motion as context), the KV cache equal to
//! recomputation, seeded batched sampling identical across two runs; and the one-line errors
//! for a corrupt, unloadable, missing or mismatched TorchScript file.
//!
//! Run: `make test-rust-tch` (cargo test --release -p ipmg-infer --features tch, built against
//! the venv's torch 2.13.0).
#![cfg(feature = "tch")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipmg_infer::human::{read_input, validate, HumanMotion};
use ipmg_infer::pipeline::{generate, GenerateOptions, Generation};
use ipmg_infer::sample::SampleOptions;
use ipmg_infer::{GenError, Manifest, OrtBackend, OrtOptions, TchBackend, TchOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

mod common;
use common::{bundle, session_of};

fn input(session: &Path, man: &Manifest) -> (HumanMotion, Vec<f32>) {
    let inp = read_input(session, None).unwrap();
    let mut motion = inp.motion;
    assert_eq!(validate(&mut motion, 1.0).unwrap(), 0);
    let audio =
        ipmg_infer::audio::read_audio(inp.session_audio.as_ref().unwrap(), man.audio.sample_rate)
            .unwrap();
    (motion, audio)
}

fn ort(man: &Manifest) -> OrtBackend {
    OrtBackend::open(
        &bundle(),
        man,
        OrtOptions {
            threads: 1,
            cuda: false,
            step_rows: 0,
        },
    )
    .unwrap()
}

fn tch(dir: &Path, man: &Manifest) -> Result<TchBackend, GenError> {
    TchBackend::open(
        dir,
        man,
        TchOptions {
            threads: 1,
            cuda: false,
        },
    )
}

fn opts(samples: usize, top_k: usize, seed: u64, kv_cache: bool) -> GenerateOptions {
    GenerateOptions {
        samples,
        sample: SampleOptions {
            top_k,
            temperature: 1.0,
            seed,
            kv_cache,
            guidance: 1.0,
        },
    }
}

fn max_diff(a: &Generation, b: &Generation) -> f64 {
    assert_eq!(a.keypoints.len(), b.keypoints.len());
    a.keypoints
        .iter()
        .zip(&b.keypoints)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn greedy_tokens_identical_to_ort_and_motion_within_1e4() {
    let man = Manifest::read(&bundle()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    // 10 s (one window) and 14 s (two windows: the second re-encodes the first's motion)
    for (secs, seed, windows) in [(10.0, 4, 1), (14.0, 11, 2)] {
        let dir = tmp.path().join(format!("d{seed}"));
        let (motion, audio) = input(&session_of(&dir, secs, seed), &man);
        let greedy = opts(2, 1, 0, true);
        let a = generate(
            &mut ort(&man),
            &man,
            &motion,
            Some(&audio),
            &greedy,
            |_, _| {},
        )
        .unwrap();
        let mut tb = tch(&bundle(), &man).unwrap();
        let b = generate(&mut tb, &man, &motion, Some(&audio), &greedy, |_, _| {}).unwrap();
        assert_eq!(a.windows, windows);
        assert_eq!(b.windows, windows);
        assert_eq!(
            a.first_window_human, b.first_window_human,
            "{secs} s: human codes differ between ort and tch"
        );
        assert_eq!(
            a.translation_tokens, b.translation_tokens,
            "{secs} s: greedy translation tokens differ between ort and tch"
        );
        assert_eq!(
            a.tokens, b.tokens,
            "{secs} s: greedy pet tokens differ between ort and tch"
        );
        assert_eq!(
            b.tokens[0].len(),
            windows * man.tokens_per_stream - (windows - 1) * man.tokens_per_stream / 2
        );
        let e = max_diff(&a, &b);
        assert!(
            e < 1e-4,
            "{secs} s: decoded world motion: max |ort - tch| = {e} m"
        );
        // the two greedy samples of a batch are the same sequence
        assert_eq!(b.tokens[0], b.tokens[1]);
        if windows == 1 {
            // recomputing the prefix at every step gives the KV-cached tokens
            let r = generate(
                &mut tb,
                &man,
                &motion,
                Some(&audio),
                &opts(1, 1, 0, false),
                |_, _| {},
            )
            .unwrap();
            assert_eq!(r.tokens[0], b.tokens[0]);
            assert_eq!(r.translation_tokens[0], b.translation_tokens[0]);
        }
    }
}

#[test]
fn seeded_sampling_is_identical_across_tch_runs() {
    let man = Manifest::read(&bundle()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (motion, audio) = input(&session_of(tmp.path(), 10.0, 6), &man);
    let o = opts(3, 50, 7, true);
    let run = || {
        let mut tb = tch(&bundle(), &man).unwrap();
        generate(&mut tb, &man, &motion, Some(&audio), &o, |_, _| {}).unwrap()
    };
    let (a, b) = (run(), run());
    assert_eq!(a.tokens, b.tokens);
    assert_eq!(a.translation_tokens, b.translation_tokens);
    assert_eq!(a.keypoints, b.keypoints, "same seed, bit-identical motion");
    // it does sample: the three streams of the batch differ, and another seed differs
    assert_ne!(a.tokens[0], a.tokens[1]);
    assert_ne!(a.tokens[1], a.tokens[2]);
    let mut tb = tch(&bundle(), &man).unwrap();
    let c = generate(
        &mut tb,
        &man,
        &motion,
        Some(&audio),
        &opts(3, 50, 8, true),
        |_, _| {},
    )
    .unwrap();
    assert_ne!(a.tokens, c.tokens);
    // and seeded sampling on libtorch draws the same tokens as on ONNX Runtime
    let d = generate(&mut ort(&man), &man, &motion, Some(&audio), &o, |_, _| {}).unwrap();
    assert_eq!(a.tokens, d.tokens);
}

/// A copy of the bundle's manifest and TorchScript files.
fn copy_bundle(dst: &Path) -> PathBuf {
    let d = dst.join("bundle");
    std::fs::create_dir_all(&d).unwrap();
    for e in std::fs::read_dir(bundle()).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_str().unwrap().to_string();
        if name == "manifest.json" || name.ends_with(".ts") {
            std::fs::copy(&p, d.join(&name)).unwrap();
        }
    }
    d
}

/// The error of opening `dir`; the manifest's hashes are first set to the files' own (as a
/// re-export would), so the checks behind the SHA-256 check are what is tested.
fn open_err(dir: &Path, man: &Manifest) -> String {
    let mut man = man.clone();
    for (name, sha) in man.files.iter_mut() {
        let p = dir.join(name);
        if p.exists() {
            *sha = ipmg_infer::verify::sha256_file(&p).unwrap();
        }
    }
    let e = tch(dir, &man)
        .expect_err("a broken bundle must not open")
        .to_string();
    assert_eq!(e.lines().count(), 1, "one line: {e:?}");
    e
}

#[test]
fn broken_torchscript_files_give_one_line_errors() {
    let man = Manifest::read(&bundle()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let d = copy_bundle(tmp.path());
    let step = d.join("gpt_step.ts");
    let good = std::fs::read(&step).unwrap();

    // garbage bytes: refused by the manifest's SHA-256 first, then (hashes updated) by libtorch
    std::fs::write(&step, b"this is not a TorchScript archive").unwrap();
    let e = tch(&d, &man)
        .expect_err("a damaged bundle must not open")
        .to_string();
    assert!(e.contains("gpt_step.ts") && e.contains("SHA-256"), "{e}");
    let e = open_err(&d, &man);
    assert!(e.starts_with(&step.display().to_string()), "{e}");
    assert!(e.contains("corrupt") && e.contains("re-export"), "{e}");

    // truncated
    std::fs::write(&step, &good[..good.len() / 2]).unwrap();
    let e = open_err(&d, &man);
    assert!(e.contains("gpt_step.ts") && e.contains("corrupt"), "{e}");

    // a readable archive libtorch cannot load (its constants are gone)
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(good.as_slice())).unwrap();
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = zip::ZipWriter::new(&mut buf);
        let o = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        for i in 0..z.len() {
            let mut f = z.by_index(i).unwrap();
            if f.name().contains("/constants") {
                continue;
            }
            let name = f.name().to_string();
            let mut data = Vec::new();
            f.read_to_end(&mut data).unwrap();
            w.start_file(name, o).unwrap();
            w.write_all(&data).unwrap();
        }
        w.finish().unwrap();
    }
    std::fs::write(&step, buf.get_ref()).unwrap();
    let e = open_err(&d, &man);
    assert!(
        e.contains("gpt_step.ts") && e.contains("not a loadable TorchScript module"),
        "{e}"
    );

    // another model's file under this name: the signature does not match the manifest
    std::fs::copy(d.join("gpt_prefix.ts"), &step).unwrap();
    let e = open_err(&d, &man);
    assert!(
        e.contains("gpt_step.ts")
            && e.contains("TorchScript inputs [\"tokens\", \"audio_memory\"]")
            && e.contains("models.gpt_step"),
        "{e}"
    );
    std::fs::write(&step, &good).unwrap();
    assert!(tch(&d, &man).is_ok(), "restored bundle opens");

    // missing file
    std::fs::remove_file(d.join("body_encoder.ts")).unwrap();
    let e = open_err(&d, &man);
    assert!(
        e.contains("body_encoder.ts") && e.contains("cannot read") && e.contains("--backend ort"),
        "{e}"
    );
}
