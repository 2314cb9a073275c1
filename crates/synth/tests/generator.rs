//! End-to-end properties of the generator that the later stages rely on.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipet_core::npz::NpzIn;
use ipet_core::session::{Category, DatasetInfo, Modality, SessionInfo};
use ipet_core::Skeleton;
use synth::dog::{behaviour, FOOT_SLIDE_BOUND};
use synth::generate::{
    generate_dataset, generate_dataset_with, observe, session_steps, simulate_session,
    SimulatedSession, SynthConfig,
};
use synth::observe::{error_kind, DetectorModel, MASK_SCALE};
use synth::population::{dogs, humans, plan_sessions};
use synth::script::CommandWord;

fn sessions(n: usize, seconds: f64, seed: u64) -> Vec<SimulatedSession> {
    let d = dogs(seed);
    let h = humans(seed);
    plan_sessions(n, seed)
        .iter()
        .map(|p| simulate_session(p, &d[p.dog], &h[p.human], seconds, 60.0, 20.0, 12))
        .collect()
}

#[test]
fn layout_is_complete_and_deterministic() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let mk = |out: &std::path::Path| SynthConfig {
        out: out.to_path_buf(),
        sessions: 2,
        seconds: 3.0,
        seed: 11,
        ..SynthConfig::default()
    };
    let sa = generate_dataset(&mk(a.path()), &|_| {}).unwrap();
    // the progress steps: every part of every session, each once (the bar of ipet synth)
    let steps = std::sync::atomic::AtomicU64::new(0);
    let sessions_done = std::sync::atomic::AtomicU64::new(0);
    let cfg_b = mk(b.path());
    generate_dataset_with(
        &cfg_b,
        &|_| {
            sessions_done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        },
        &|| {
            steps.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        },
    )
    .unwrap();
    assert_eq!(session_steps(&cfg_b), 1 + cfg_b.cameras as u64);
    assert_eq!(steps.into_inner(), 2 * session_steps(&cfg_b));
    assert_eq!(sessions_done.into_inner(), 2);
    assert_eq!(sa.frames(), 2 * 180);
    let ds = DatasetInfo::read(&a.path().join("dataset.toml")).unwrap();
    assert_eq!(ds.dogs.len(), 13);
    assert_eq!(ds.humans.len(), 23);
    for s in &ds.sessions {
        let dir = a.path().join("sessions").join(&s.id);
        let info = SessionInfo::read(&dir.join("session.toml")).unwrap();
        assert_eq!(info.frames, 180);
        assert_eq!(info.cameras.len(), 12);
        let check = ipet_core::check::check_session(&dir).unwrap();
        assert!((check.audio_seconds.unwrap() - 3.0).abs() < 1e-9);
        // Same seed, same content.
        for rel in [
            "session.toml",
            "calibration.toml",
            "audio.wav",
            "gt/voice.toml",
        ] {
            let x = std::fs::read(dir.join(rel)).unwrap();
            let y = std::fs::read(b.path().join("sessions").join(&s.id).join(rel)).unwrap();
            assert!(x == y, "{rel} differs between runs");
        }
        for rel in ["keypoints2d/cam05.npz", "gt/dog.npz"] {
            let mut x = NpzIn::open(&dir.join(rel)).unwrap();
            let mut y = NpzIn::open(&b.path().join("sessions").join(&s.id).join(rel)).unwrap();
            for k in x.keys().unwrap() {
                if let Ok(ax) = x.f32(&k, &[None, None, None]) {
                    let ay = y.f32(&k, &[None, None, None]).unwrap();
                    let same = ax
                        .iter()
                        .zip(ay.iter())
                        .all(|(p, q)| p.to_bits() == q.to_bits());
                    assert!(same, "{rel}:{k} differs between runs");
                }
            }
        }
        assert!(!a
            .path()
            .join("sessions")
            .join(format!(".{}.partial", s.id))
            .exists());
    }
    let other = tempfile::tempdir().unwrap();
    generate_dataset(
        &SynthConfig {
            seed: 12,
            ..mk(other.path())
        },
        &|_| {},
    )
    .unwrap();
    let x = std::fs::read(a.path().join("sessions/s0001/audio.wav")).unwrap();
    let y = std::fs::read(other.path().join("sessions/s0001/audio.wav")).unwrap();
    assert_ne!(x, y, "a different seed must give different data");
}

#[test]
fn distal_bones_keep_their_length_and_feet_do_not_slide() {
    // The default dog is non-rigid (tests/nonrigid.rs measures how much); its distal limb
    // segments (knee -> elbow -> paw) stay within 3 % of their clip length in every frame.
    let sk = Skeleton::dog();
    for s in sessions(8, 12.0, 3) {
        let k = &s.dog.keypoints;
        for f in (0..s.script.frames).step_by(7) {
            for (c, p) in sk.bones().into_iter().filter(|&(c, _)| c >= 12) {
                let d: f32 = (0..3)
                    .map(|a| (k[[f, c, a]] - k[[f, p, a]]).powi(2))
                    .sum::<f32>()
                    .sqrt();
                assert!(
                    (d / s.dog.bone_lengths[c] - 1.0).abs() < 0.03,
                    "bone {c}-{p} frame {f}: {d} vs {}",
                    s.dog.bone_lengths[c]
                );
            }
        }
        let (mean, max) = s.dog.foot_slide(60.0);
        assert!(
            mean < FOOT_SLIDE_BOUND.0,
            "{:?}: mean slide {mean} m/s",
            s.script.category
        );
        assert!(
            max < FOOT_SLIDE_BOUND.1,
            "{:?}: max slide {max} m/frame",
            s.script.category
        );
        // Paws never go through the floor.
        for f in 0..s.script.frames {
            for j in [16, 17, 18, 19] {
                assert!(k[[f, j, 2]] > -1e-4);
            }
        }
    }
}

#[test]
fn dog_reacts_to_commands_it_complies_with() {
    let mut asked = 0;
    let mut reacted = 0;
    for s in sessions(26, 30.0, 5) {
        if s.script.category != Category::Commanding {
            continue;
        }
        for c in s.script.commands.iter().filter(|c| c.complied) {
            let want = match c.word {
                CommandWord::Sit => behaviour::SIT,
                CommandWord::Down => behaviour::DOWN,
                CommandWord::Turn => behaviour::TURN,
                CommandWord::Jump => behaviour::JUMP,
                CommandWord::Shake => behaviour::SHAKE,
                _ => continue,
            };
            let f0 = (c.start * 60.0) as usize;
            let f1 = ((c.start + 4.5) * 60.0) as usize;
            asked += 1;
            if (f0..f1.min(s.script.frames)).any(|f| s.dog.behaviour[f] == want) {
                reacted += 1;
            }
        }
    }
    assert!(asked >= 10, "only {asked} commands");
    assert!(
        reacted as f64 >= 0.9 * asked as f64,
        "reacted {reacted}/{asked}"
    );
}

#[test]
fn every_modality_occurs_and_each_is_exclusive() {
    let mut seen = [0usize; 3];
    for s in sessions(26, 30.0, 7) {
        for c in &s.script.commands {
            let idx = match c.modality {
                Modality::Voice => 0,
                Modality::Gesture => 1,
                Modality::Both => 2,
            };
            seen[idx] += 1;
            let spoken = s
                .script
                .voice
                .iter()
                .any(|v| v.word == c.word && v.start >= c.start - 1e-9 && v.start <= c.end);
            let signalled = s
                .script
                .gestures
                .iter()
                .any(|g| g.gesture == c.word.gesture() && (g.start - c.start).abs() < 1e-9);
            match c.modality {
                Modality::Voice => assert!(spoken && !signalled, "{c:?}"),
                Modality::Gesture => assert!(signalled && !spoken, "{c:?}"),
                Modality::Both => assert!(spoken && signalled, "{c:?}"),
            }
        }
    }
    assert!(seen.iter().all(|&n| n >= 5), "modalities {seen:?}");
}

#[test]
fn detections_follow_the_noise_model_and_masks_agree_with_depth() {
    let s = &sessions(2, 10.0, 9)[1];
    let model = DetectorModel::default();
    for ci in 0..12 {
        let o = observe(s, ci, &model, 9);
        let (w, h) = (240i64, 135i64);
        let mut errs = Vec::new();
        for f in 0..s.script.frames {
            for j in 0..20 {
                let kind = o.dog_error_kind[[f, j]];
                let (px, py) = (o.dog_projected[[f, j, 0]], o.dog_projected[[f, j, 1]]);
                if kind == error_kind::CLEAN {
                    let dx = o.dog[[f, j, 0]] - px;
                    let dy = o.dog[[f, j, 1]] - py;
                    errs.push((dx * dx + dy * dy).sqrt());
                }
                if o.dog_occluded[[f, j]] == 1 {
                    let c = ((px + 0.5) / MASK_SCALE as f32).floor() as i64;
                    let r = ((py + 0.5) / MASK_SCALE as f32).floor() as i64;
                    let mut hit = false;
                    for dr in -1..=1 {
                        for dc in -1..=1 {
                            let (rr, cc) = (r + dr, c + dc);
                            if rr >= 0
                                && cc >= 0
                                && rr < h
                                && cc < w
                                && o.mask[[f, rr as usize, cc as usize]] == 1
                            {
                                hit = true;
                            }
                        }
                    }
                    assert!(
                        hit,
                        "occluded keypoint outside the mask (cam {ci} frame {f} joint {j})"
                    );
                }
            }
        }
        errs.sort_by(f32::total_cmp);
        assert!(!errs.is_empty(), "camera {ci} saw nothing");
        let med = errs[errs.len() / 2];
        assert!(
            (0.8..8.0).contains(&med),
            "camera {ci}: median clean error {med} px"
        );
    }
}
