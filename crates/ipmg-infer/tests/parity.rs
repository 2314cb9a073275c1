//! Parity with python-train on the committed bundle `models/ipmg-small` and a synthetic
//! session: window features (canonical frame, padding, log-mel) equal to
//! `ipmg.features.make_window`, human codes and greedy (top-k 1) tokens identical to
//! `System.generate` (PyTorch), decoded world motion within 1e-4, the KV cache equal to
//! recomputation, seeded batched sampling reproducible, 60 s inputs through overlapping
//! windows. The Python side runs through the repository's `.venv` (`make setup-python`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipet_core::npz::NpzIn;
use ipmg_infer::audio::{read_audio, window_mel};
use ipmg_infer::backend::Backend;
use ipmg_infer::features::window_inputs;
use ipmg_infer::human::{read_input, resample, validate};
use ipmg_infer::pipeline::{generate, human_codes, GenerateOptions};
use ipmg_infer::sample::{generate_window, sample_rngs, SampleOptions};
use ipmg_infer::{Manifest, OrtBackend, OrtOptions};
use std::path::Path;
use std::process::Command;

mod common;
use common::{bundle, root, session};

fn python_reference(bundle: &Path, session: &Path, out: &Path) {
    let py = root().join(".venv/bin/python");
    assert!(
        py.is_file(),
        "{} missing: run `make setup-python` (python-train + onnxruntime)",
        py.display()
    );
    let st = Command::new(&py)
        .arg(root().join("crates/ipmg-infer/python/reference.py"))
        .args([bundle, session, out])
        .status()
        .unwrap();
    assert!(st.success(), "reference.py failed");
}

fn max_err(a: &[f32], z: &mut NpzIn, key: &str) -> f32 {
    let want = read_any(z, key);
    assert_eq!(a.len(), want.len(), "{key}: length");
    a.iter()
        .zip(&want)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn read_any(z: &mut NpzIn, key: &str) -> Vec<f32> {
    for rank in 0..5 {
        if let Ok(a) = z.read::<f32>(key, &vec![None; rank]) {
            return a.iter().copied().collect();
        }
    }
    panic!("{key}: not a float32 array");
}

fn ints(z: &mut NpzIn, key: &str) -> Vec<i64> {
    z.read::<i64>(key, &[None])
        .unwrap()
        .iter()
        .copied()
        .collect()
}

#[test]
fn matches_python_train_features_tokens_and_motion() {
    let tmp = tempfile::tempdir().unwrap();
    parity_of(&bundle(), tmp.path());
}

/// The 525-token layout (both hands in one stream, 150 pet tokens at 2x, 75 translation
/// tokens at 4x, `transl_t pet_2t pet_2t+1`) on an untrained bundle exported by python-train:
/// the same parity as the committed 375-layout bundle, then a 60 s input through overlapping
/// windows.
#[test]
fn layout_525_matches_pytorch_and_runs_overlapping_windows() {
    let tmp = tempfile::tempdir().unwrap();
    let b = tmp.path().join("b525");
    let st = Command::new(root().join(".venv/bin/python"))
        .arg(root().join("crates/ipmg-infer/python/tiny_bundle.py"))
        .arg("525")
        .arg(&b)
        .status()
        .unwrap();
    assert!(st.success(), "tiny_bundle.py failed");
    let man = Manifest::read(&b).unwrap();
    assert_eq!(man.tokens.prefix_streams, ["hands", "body"]);
    assert_eq!((man.transl_tokens(), man.pet_tokens()), (75, 150));
    assert_eq!((man.tokens.prefix_len, man.tokens.seq_len), (300, 526));
    assert_eq!(
        (man.transl_step(1), man.pet_step(0), man.pet_step(3)),
        (3, 1, 5)
    );
    parity_of(&b, &tmp.path().join("p"));

    let d = tmp.path().join("long");
    let s = common::session_of(&d, 60.0, 5);
    let mut motion = read_input(&s, None).unwrap().motion;
    validate(&mut motion, 1.0).unwrap();
    let mut be = common::open_ort(&b, &man);
    let opts = GenerateOptions {
        samples: 2,
        sample: SampleOptions {
            top_k: 50,
            temperature: 1.0,
            seed: 3,
            kv_cache: true,
            guidance: 1.0,
        },
    };
    let out = generate(&mut be, &man, &motion, None, &opts, |_, _| {}).unwrap();
    let plan = ipmg_infer::pipeline::plan_windows(&man, 1800);
    assert_eq!(
        (plan.overlap_frames, plan.overlap_transl, plan.overlap_pet),
        (148, 37, 74)
    );
    assert_eq!(out.windows, plan.starts.len());
    assert_eq!(out.frames, 3600);
    let w = out.windows;
    assert_eq!(out.tokens[0].len(), w * 150 - (w - 1) * 74);
    assert_eq!(out.translation_tokens[0].len(), w * 75 - (w - 1) * 37);
    assert!(out.keypoints.iter().all(|v| v.is_finite()));
}

/// A bundle whose translation tokens code the withers in the window's canonical frame
/// (`transl.frame = "window"`, manifest `dog.transl_frame`), smoothed inside the decoder
/// graph (`transl.smooth_frames = 2`): Rust puts the decoded dog where PyTorch does, not
/// offset by the human pelvis (the synthetic session's human walks, so an offset would show
/// as metres).
#[test]
fn window_frame_translation_matches_pytorch() {
    let tmp = tempfile::tempdir().unwrap();
    let b = tmp.path().join("bwin");
    let st = Command::new(root().join(".venv/bin/python"))
        .arg(root().join("crates/ipmg-infer/python/tiny_bundle.py"))
        .args([
            "375",
            b.to_str().unwrap(),
            "transl.frame=\"window\"",
            "transl.smooth_frames=2.0",
            "transl.along_heading=true",
        ])
        .status()
        .unwrap();
    assert!(st.success(), "tiny_bundle.py failed");
    let man = Manifest::read(&b).unwrap();
    assert_eq!(
        man.dog.transl_frame,
        ipmg_infer::manifest::TranslFrame::Window
    );
    assert!(man.dog.transl_along_heading);
    parity_of(&b, &tmp.path().join("p"));
}

fn parity_of(bundle: &Path, dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let s = session(dir);
    let refp = dir.join("ref.npz");
    python_reference(bundle, &s, &refp);
    let mut z = NpzIn::open(&refp).unwrap();
    let man = Manifest::read(bundle).unwrap();
    let input = read_input(&s, None).unwrap();
    let mut motion = input.motion;
    assert_eq!(validate(&mut motion, 1.0).unwrap(), 0);
    let m30 = resample(&motion, man.fps);
    assert_eq!(m30.joints.len(), 300);
    let w = window_inputs(&m30, 0, man.window);
    // features: interleave the two hands as python's (T, 2, J, 3)
    let hand = |a: &[ipmg_infer::backend::ArrF; 2], j: usize| -> Vec<f32> {
        (0..man.window)
            .flat_map(|t| (0..2).flat_map(move |s| a[s].data[t * j * 3..(t + 1) * j * 3].to_vec()))
            .collect()
    };
    assert!(max_err(&w.body_pos.data, &mut z, "body_pos") < 1e-5);
    assert!(max_err(&w.body_rot.data, &mut z, "body_rot") < 1e-6);
    assert!(max_err(&hand(&w.hand_pos, 21), &mut z, "hand_pos") < 1e-5);
    assert!(max_err(&hand(&w.hand_rot, 15), &mut z, "hand_rot") < 1e-6);
    let audio = read_audio(input.session_audio.as_ref().unwrap(), man.audio.sample_rate).unwrap();
    let mel = window_mel(Some(&audio), &man.audio, man.fps, 0, man.window);
    assert_eq!(
        mel.shape,
        vec![1, man.audio.frames_per_window, man.audio.n_mels]
    );
    let e = max_err(&mel.data, &mut z, "mel");
    assert!(e < 2e-3, "log-mel: max |rust - numpy| = {e}");

    let mut be = OrtBackend::open(
        bundle,
        &man,
        OrtOptions {
            threads: 1,
            cuda: false,
            step_rows: 0,
        },
    )
    .unwrap();
    let h = human_codes(&mut be, &man, &w).unwrap();
    for stream in &man.tokens.prefix_streams {
        let got = match stream.as_str() {
            "hand_left" => &h.hand_left,
            "hand_right" => &h.hand_right,
            "hands" => &h.hands,
            _ => &h.body,
        };
        assert_eq!(got, &ints(&mut z, stream), "{stream} codes");
    }
    let memory = Some(be.audio(&mel).unwrap());
    let greedy = SampleOptions {
        top_k: 1,
        temperature: 1.0,
        seed: 0,
        kv_cache: true,
        guidance: 1.0,
    };
    let mut rngs = sample_rngs(0, 1);
    let g = generate_window(
        &mut be,
        &man,
        &h,
        memory.as_ref(),
        1,
        &[],
        &greedy,
        &mut rngs,
    )
    .unwrap();
    assert_eq!(
        g.pet[0],
        ints(&mut z, "pet_codes"),
        "greedy pet tokens differ from PyTorch"
    );
    assert_eq!(
        g.translation[0],
        ints(&mut z, "transl_codes"),
        "greedy translation tokens differ from PyTorch"
    );
    // classifier-free guidance: a batch of the conditional row and the null row (BOS prefix,
    // silent audio), logits l_u + 3 (l_c - l_u): the tokens of PyTorch's guided sampling
    let mut mel2 = mel.clone();
    mel2.shape[0] = 2;
    mel2.data
        .resize(2 * mel.data.len(), man.audio.silence_value as f32);
    let memory2 = Some(be.audio(&mel2).unwrap());
    let guided = SampleOptions {
        guidance: 3.0,
        ..greedy
    };
    let gg = generate_window(
        &mut be,
        &man,
        &h,
        memory2.as_ref(),
        1,
        &[],
        &guided,
        &mut sample_rngs(0, 1),
    )
    .unwrap();
    assert_eq!(
        gg.pet[0],
        ints(&mut z, "pet_codes_guided"),
        "guided pet tokens"
    );
    assert_eq!(
        gg.translation[0],
        ints(&mut z, "transl_codes_guided"),
        "guided translation tokens"
    );
    assert_ne!(gg.pet[0], g.pet[0], "guidance 3 changes the greedy tokens");
    let rec = SampleOptions {
        kv_cache: false,
        ..greedy
    };
    let r = generate_window(&mut be, &man, &h, memory.as_ref(), 1, &[], &rec, &mut rngs).unwrap();
    assert_eq!(
        r, g,
        "recomputing the prefix must give the KV-cached tokens"
    );

    // the whole pipeline, greedy: world motion at the model frames (every 2nd of 60 fps)
    let opts = GenerateOptions {
        samples: 1,
        sample: greedy,
    };
    let out = generate(&mut be, &man, &motion, Some(&audio), &opts, |_, _| {}).unwrap();
    assert_eq!((out.frames, out.windows), (600, 1));
    assert_eq!(
        out.tokens[0]
            .iter()
            .map(|t| i64::from(*t))
            .collect::<Vec<_>>(),
        g.pet[0]
    );
    let want = read_any(&mut z, "dog_world");
    let mut err = 0.0f64;
    for k in 0..300 {
        for q in 0..60 {
            err = err.max((out.keypoints[2 * k * 60 + q] - f64::from(want[k * 60 + q])).abs());
        }
    }
    assert!(
        err < 1e-4,
        "decoded world motion: max |rust - torch| = {err} m"
    );
}
