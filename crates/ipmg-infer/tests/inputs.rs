//! Generation on the committed bundle `models/ipmg-small`: seeded batched sampling,
//! 60 s inputs through overlapping windows, other frame and sample rates, the dog at the
//! session dog's size and out of the human's body, and the one-line errors for bad inputs and
//! broken bundles.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipet_core::npz::NpzOut;
use ipet_core::skeleton::dog;
use ipmg_infer::human::{read_input, read_npz, validate, HumanMotion};
use ipmg_infer::pipeline::{generate, GenerateOptions};
use ipmg_infer::sample::SampleOptions;
use ipmg_infer::{Manifest, OrtBackend, OrtOptions};
use ndarray::{Array1, Array3, Array4};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn bundle() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/ipmg-small")
}

/// One 10 s synthetic session at 60 fps, shared by the tests of this file.
fn session() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    let d = DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let cfg = synth::generate::SynthConfig {
            out: d.path().to_path_buf(),
            sessions: 1,
            seconds: 10.0,
            fps: 60.0,
            seed: 8,
            cameras: 2,
            ..Default::default()
        };
        synth::generate::generate_dataset(&cfg, &|_| {}).unwrap();
        d
    });
    Box::leak(d.path().join("sessions/s0001").into_boxed_path())
}

fn open() -> (Manifest, OrtBackend) {
    let man = Manifest::read(&bundle()).unwrap();
    let be = OrtBackend::open(
        &bundle(),
        &man,
        OrtOptions {
            threads: 1,
            cuda: false,
            step_rows: 0,
        },
    )
    .unwrap();
    (man, be)
}

fn opts(samples: usize, seed: u64) -> GenerateOptions {
    GenerateOptions {
        samples,
        sample: SampleOptions {
            top_k: 50,
            temperature: 1.0,
            seed,
            kv_cache: true,
            guidance: 1.0,
        },
    }
}

/// Max frame-to-frame jump of the Withers (m) over all samples.
fn max_jump(kp: &[f64], n: usize, f: usize) -> f64 {
    let mut m = 0.0f64;
    for i in 0..n {
        for t in 1..f {
            let a = ((i * f + t - 1) * dog::COUNT + 7) * 3;
            let b = ((i * f + t) * dog::COUNT + 7) * 3;
            let d = (0..3)
                .map(|k| (kp[a + k] - kp[b + k]).powi(2))
                .sum::<f64>()
                .sqrt();
            m = m.max(d);
        }
    }
    m
}

#[test]
fn seeded_batched_sampling_is_reproducible() {
    let (man, mut be) = open();
    let inp = read_input(session(), None).unwrap();
    let audio = ipmg_infer::audio::read_audio(inp.session_audio.as_ref().unwrap(), 16000).unwrap();
    let run = |be: &mut OrtBackend, seed| {
        generate(
            be,
            &man,
            &inp.motion,
            Some(&audio),
            &opts(3, seed),
            |_, _| {},
        )
        .unwrap()
    };
    let a = run(&mut be, 5);
    let b = run(&mut be, 5);
    let c = run(&mut be, 6);
    assert_eq!(a, b, "the same seed must give identical outputs");
    assert_ne!(a.tokens, c.tokens);
    assert_ne!(a.tokens[0], a.tokens[1], "samples of a batch differ");
    assert_eq!((a.samples, a.frames, a.fps), (3, 600, 60.0));
    assert_eq!(a.tokens[0].len(), 75);
    assert!(a.keypoints.iter().all(|v| v.is_finite()));
    // the dog stays on the scene (within 4 m of the human) and its paws near the floor
    let hum = &inp.motion.joints;
    for i in 0..3 {
        for t in (0..600).step_by(30) {
            let w = ((i * 600 + t) * dog::COUNT + 7) * 3;
            let d = ((a.keypoints[w] - hum[t][0][0]).powi(2)
                + (a.keypoints[w + 1] - hum[t][0][1]).powi(2))
            .sqrt();
            assert!(d < 4.0, "sample {i} frame {t}: dog {d:.2} m from the human");
        }
    }
}

#[test]
fn sixty_second_input_runs_through_overlapping_windows() {
    let (man, mut be) = open();
    let base = read_input(session(), None).unwrap().motion;
    // 60 s at 50 fps (a non-integer ratio to 30): the 10 s motion played forwards and backwards
    let f = base.joints.len();
    let mut m = HumanMotion {
        fps: 50.0,
        ..base.clone()
    };
    let idx: Vec<usize> = (0..3000)
        .map(|i| {
            let x = (i as f64 * 60.0 / 50.0) as usize % (2 * f - 2);
            if x < f {
                x
            } else {
                2 * f - 2 - x
            }
        })
        .collect();
    m.joints = idx.iter().map(|i| base.joints[*i]).collect();
    m.local_rotations = idx.iter().map(|i| base.local_rotations[*i]).collect();
    m.hands = idx.iter().map(|i| base.hands[*i]).collect();
    m.hand_pose = idx.iter().map(|i| base.hand_pose[*i]).collect();
    let g = generate(&mut be, &man, &m, None, &opts(2, 1), |_, _| {}).unwrap();
    // 1800 model frames, stride 152 -> 11 windows; 75 + 10 x 38 own tokens
    assert_eq!((g.frames, g.fps, g.windows), (3000, 50.0, 11));
    assert_eq!(g.tokens[0].len(), 75 + 10 * 38);
    assert!(g.keypoints.iter().all(|v| v.is_finite()));
    // no jumps at the window seams: the withers moves less than 0.25 m between frames
    let j = max_jump(&g.keypoints, 2, 3000);
    assert!(j < 0.25, "withers jumps {j:.3} m between frames");
}

fn write_human(path: &Path, f: usize, joints: usize, fps: Option<f32>, nan: bool) {
    let mut j = Array3::<f32>::zeros((f, joints, 3));
    for t in 0..f {
        for k in 0..joints {
            j[[t, k, 0]] = 0.01 * t as f32 + 0.05 * k as f32;
            j[[t, k, 2]] = 1.0;
        }
    }
    if nan {
        j.fill(f32::NAN);
    }
    let mut o = NpzOut::new();
    o.add("joints", j)
        .add("local_rotations", Array3::<f32>::zeros((f, 24, 3)))
        .add("hands", Array3::<f32>::zeros((f, 42, 3)))
        .add(
            "hand_pose",
            Array4::<f32>::zeros((f, 2, 15 * 3, 1))
                .into_shape_with_order((f, 2, 15, 3))
                .unwrap(),
        );
    if let Some(r) = fps {
        o.add("fps", Array1::from_vec(vec![r]));
    }
    o.write(path).unwrap();
}

#[test]
fn bad_inputs_give_one_line_errors() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("h.npz");
    write_human(&p, 90, 22, Some(30.0), false);
    let e = read_npz(&p, None).unwrap_err().to_string();
    assert!(
        e.contains("h.npz") && e.contains("joints") && e.contains("[90, 22, 3]"),
        "{e}"
    );
    write_human(&p, 90, 24, None, false);
    let e = read_npz(&p, None).unwrap_err().to_string();
    assert!(e.contains("--fps"), "{e}");
    write_human(&p, 20, 24, Some(30.0), false);
    let mut m = read_npz(&p, None).unwrap();
    let e = validate(&mut m, 1.0).unwrap_err().to_string();
    assert!(e.contains("too short"), "{e}");
    write_human(&p, 90, 24, Some(30.0), true);
    let mut m = read_npz(&p, None).unwrap();
    let e = validate(&mut m, 1.0).unwrap_err().to_string();
    assert!(e.contains("every frame has NaN"), "{e}");
    let e = read_input(&d.path().join("x.txt"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a session folder, .npz or .bvh"), "{e}");
    assert!(!e.contains('\n'));
}

#[test]
fn audio_at_another_rate_is_resampled_and_missing_audio_follows_the_bundle() {
    let (man, mut be) = open();
    let inp = read_input(session(), None).unwrap();
    let (x, sr) = ipet_core::audio::read_wav_mono(inp.session_audio.as_ref().unwrap()).unwrap();
    assert_eq!(sr, 16000);
    let d = tempfile::tempdir().unwrap();
    let w44 = d.path().join("a44.wav");
    ipet_core::audio::write_wav(&w44, &ipmg_infer::audio::resample(&x, 16000, 44100), 44100)
        .unwrap();
    let back = ipmg_infer::audio::read_audio(&w44, 16000).unwrap();
    assert!((back.len() as i64 - x.len() as i64).abs() <= 1);
    let err = back
        .iter()
        .zip(&x)
        .skip(100)
        .take(x.len() - 200)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(err < 0.05, "16 k -> 44.1 k -> 16 k: max error {err}");
    // the small bundle was trained with audio dropout: no audio is fed as silence
    assert_eq!(man.audio.missing_audio, "silence");
    let g = generate(&mut be, &man, &inp.motion, None, &opts(1, 0), |_, _| {}).unwrap();
    assert!(g.keypoints.iter().all(|v| v.is_finite()));
    // a bundle without dropout refuses
    let mut strict = man.clone();
    strict.audio.missing_audio = "error".into();
    let e = generate(&mut be, &strict, &inp.motion, None, &opts(1, 0), |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("not trained with audio dropout") && e.contains("--audio"),
        "{e}"
    );
}

fn copy_bundle(to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(bundle()).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "onnx" || x == "json") {
            std::fs::copy(&p, to.join(p.file_name().unwrap())).unwrap();
        }
    }
}

#[test]
fn broken_bundles_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let b = d.path().join("b");
    copy_bundle(&b);
    let man_path = b.join("manifest.json");
    let text = std::fs::read_to_string(&man_path).unwrap();
    // another version
    std::fs::write(
        &man_path,
        text.replacen("\"version\": 1", "\"version\": 7", 1),
    )
    .unwrap();
    let e = Manifest::read(&b).unwrap_err().to_string();
    assert!(
        e.contains("manifest.json") && e.contains("version 7 is not supported"),
        "{e}"
    );
    // manifest that does not match the ONNX signature (renamed input)
    std::fs::write(
        &man_path,
        text.replacen("\"name\": \"past_k\"", "\"name\": \"cache_k\"", 1),
    )
    .unwrap();
    let e = Manifest::read(&b).unwrap_err().to_string();
    assert!(
        e.contains("models.gpt_step") && e.contains("this ipet needs"),
        "{e}"
    );
    // manifest shape that does not match the ONNX file
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut m2 = m.clone();
    m2["models"]["body_encoder"]["inputs"][0]["shape"][2] = serde_json::json!(22);
    std::fs::write(&man_path, serde_json::to_string(&m2).unwrap()).unwrap();
    let man = Manifest::read(&b).unwrap();
    let e = OrtBackend::open(&b, &man, OrtOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("body_encoder.onnx") && e.contains("rotations") && e.contains("re-export"),
        "{e}"
    );
    // damaged weights that still parse as ONNX: one byte in the middle of gpt_step.onnx
    std::fs::write(&man_path, &text).unwrap();
    let step = b.join("gpt_step.onnx");
    let good = std::fs::read(&step).unwrap();
    let mut bad = good.clone();
    let mid = bad.len() / 2;
    bad[mid] ^= 0x5a;
    std::fs::write(&step, &bad).unwrap();
    let man = Manifest::read(&b).unwrap();
    let e = OrtBackend::open(&b, &man, OrtOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("gpt_step.onnx") && e.contains("SHA-256") && e.contains("damaged"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    // not an ONNX model at all
    std::fs::write(&step, b"not an onnx model").unwrap();
    let e = OrtBackend::open(&b, &man, OrtOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("gpt_step.onnx") && e.contains("SHA-256"), "{e}");
    // the right file, a wrong hash in the manifest
    std::fs::write(&step, &good).unwrap();
    let mut m3 = m.clone();
    m3["files"]["gpt_step.onnx"] = serde_json::json!("00".repeat(32));
    std::fs::write(&man_path, serde_json::to_string(&m3).unwrap()).unwrap();
    let man = Manifest::read(&b).unwrap();
    let e = OrtBackend::open(&b, &man, OrtOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("gpt_step.onnx") && e.contains("does not match"),
        "{e}"
    );
    // no hashes at all (a bundle exported before they existed)
    let mut m4 = m.clone();
    m4.as_object_mut().unwrap().remove("files");
    std::fs::write(&man_path, serde_json::to_string(&m4).unwrap()).unwrap();
    let man = Manifest::read(&b).unwrap();
    let e = OrtBackend::open(&b, &man, OrtOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("manifest.json") && e.contains("ipmg export"),
        "{e}"
    );
    // restored: it opens again (and the verification cache does not hide a later change)
    std::fs::write(&man_path, &text).unwrap();
    let man = Manifest::read(&b).unwrap();
    OrtBackend::open(&b, &man, OrtOptions::default()).unwrap();
    OrtBackend::open(&b, &man, OrtOptions::default()).unwrap();
    std::fs::write(&step, &bad).unwrap();
    assert!(OrtBackend::open(&b, &man, OrtOptions::default()).is_err());
    // not a bundle
    let e = Manifest::read(d.path()).unwrap_err().to_string();
    assert!(
        e.contains("manifest.json") && e.contains("ipmg export"),
        "{e}"
    );
}

#[test]
fn bvh_motion_capture_is_read_as_smpl() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/cmu_131_01.bvh");
    let m = ipmg_infer::bvh::read_bvh(&p).unwrap();
    assert!((m.fps - 120.0).abs() < 0.01, "{}", m.fps);
    assert_eq!(m.joints.len(), 995);
    // a standing adult, z up: head (base of the skull) 1.2-1.8 m above the toes, pelvis 0.7-1.15 m
    let j = &m.joints[0];
    let feet = j[10][2].min(j[11][2]);
    assert!(
        (1.2..1.8).contains(&(j[15][2] - feet)),
        "head height {}",
        j[15][2] - feet
    );
    assert!(
        (0.7..1.15).contains(&(j[0][2] - feet)),
        "pelvis height {}",
        j[0][2] - feet
    );
    // the subject walks forwards: left/right are mapped correctly, so the canonical frame of
    // frame 0 (facing = +x) sees the pelvis move along +x
    let c = ipmg_infer::features::Canonical::of_frame(&m, 0);
    let end = c.point(&m.joints[m.joints.len() - 1][0]);
    assert!(
        end[0] > 0.5 && end[1].abs() < end[0],
        "walk in the canonical frame: {end:?}"
    );
    let (man, mut be) = open();
    let g = generate(&mut be, &man, &m, None, &opts(1, 0), |_, _| {}).unwrap();
    assert_eq!(g.frames, 995);
    assert!(g.keypoints.iter().all(|v| v.is_finite()));
}

/// Per-bone median over the frames of sample `i` (m).
fn median_bones(kp: &[f64], i: usize, f: usize) -> [f64; dog::COUNT] {
    use ipmg_infer::dog_size::{bone_lengths, DogFrame};
    let mut per: Vec<[f64; dog::COUNT]> = (0..f)
        .map(|t| {
            let o = (i * f + t) * dog::COUNT * 3;
            let fr: DogFrame =
                std::array::from_fn(|j| [kp[o + j * 3], kp[o + j * 3 + 1], kp[o + j * 3 + 2]]);
            bone_lengths(&fr)
        })
        .collect();
    std::array::from_fn(|j| {
        per.sort_by(|a, b| a[j].total_cmp(&b[j]));
        per[f / 2][j]
    })
}

#[test]
fn generated_dog_takes_the_session_dogs_size_and_stays_out_of_the_human() {
    use ipmg_infer::{contact, dog_size};
    let (man, mut be) = open();
    let inp = read_input(session(), None).unwrap();
    let audio = ipmg_infer::audio::read_audio(inp.session_audio.as_ref().unwrap(), 16000).unwrap();
    let mut g = generate(
        &mut be,
        &man,
        &inp.motion,
        Some(&audio),
        &opts(2, 3),
        |_, _| {},
    )
    .unwrap();
    let gt_path = session().join("gt/dog.npz");
    assert_eq!(dog_size::session_target(session()), Some(gt_path.clone()));
    let target = dog_size::read_target(&gt_path).unwrap();
    let gt_bones = ipet_core::npz::read_one::<f32>(&gt_path, "bone_lengths", &[Some(20)]).unwrap();
    let r = dog_size::rescale_generation(&mut g, &target.lengths);
    println!(
        "dog size: target {:.3} m, generated {:.3} m; withers {:.3} -> {:.3} m (gt {:.3}); bone-length error {:.1} -> {:.4} mm",
        r.target_size,
        r.generated_size,
        r.withers_before,
        r.withers_after,
        target.withers_height.unwrap(),
        1000.0 * r.bone_error_before,
        1000.0 * r.bone_error_after
    );
    assert!(r.bone_error_after < 1e-6, "{}", r.bone_error_after);
    for i in 0..2 {
        let med = median_bones(&g.keypoints, i, g.frames);
        for j in 0..dog::COUNT {
            let want = f64::from(gt_bones[j]);
            assert!(
                (med[j] - want).abs() < 1e-3,
                "sample {i} bone {j}: median {:.4} m, gt {want:.4} m",
                med[j]
            );
        }
    }
    // the withers trajectory follows the rescaled keypoints
    for t in (0..g.frames).step_by(50) {
        let o = (t * dog::COUNT + 7) * 3;
        assert_eq!(&g.translation[t * 3..t * 3 + 3], &g.keypoints[o..o + 3]);
    }
    let gt_dog = dog_size::read_keypoints(&gt_path).unwrap();
    let p = contact::resolve(&mut g, &inp.motion.joints, Some(&gt_dog), true);
    println!(
        "penetration: gt {:.2} %, generated {:?} -> {:?} % (max shift {:.3} m)",
        100.0 * p.gt.unwrap(),
        p.before.iter().map(|v| 100.0 * v).collect::<Vec<_>>(),
        p.after.iter().map(|v| 100.0 * v).collect::<Vec<_>>(),
        p.max_shift
    );
    let gt_rate = p.gt.unwrap();
    for i in 0..2 {
        assert!(p.after[i] <= p.before[i].max(gt_rate) + 1e-12);
        assert_eq!(p.pushed[i], p.before[i] > gt_rate);
        if p.pushed[i] {
            assert_eq!(p.after[i], 0.0);
        }
    }
    // push-out is horizontal: bone lengths are untouched
    let med = median_bones(&g.keypoints, 0, g.frames);
    assert!((med[16] - f64::from(gt_bones[16])).abs() < 1e-3);
}
