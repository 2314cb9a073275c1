//! The two real GoPro files in tests/fixtures/gopro: exact timecodes, rates, frame counts;
//! audio alignment on their own AAC tracks cut at known sample offsets with added noise.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use capture_sync::audio::{align_full, decode_audio, ALIGN_RATE};
use capture_sync::plan::{sync_recordings, CameraFile, SyncOptions};
use capture_sync::probe::probe;
use ipet_core::sync::Rational;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::path::PathBuf;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/gopro")
        .join(name)
}

#[test]
fn gopro_timecodes_rates_and_frames_are_exact() {
    let ntsc = Rational::new(30000, 1001).unwrap();
    for (file, tc, frames, secs) in [
        (
            "karma.mp4",
            "19:26:48:04",
            362u64,
            (19 * 3600 + 26 * 60 + 48) * 30 + 4,
        ),
        (
            "max-heromode.mp4",
            "15:44:35:10",
            315,
            (15 * 3600 + 44 * 60 + 35) * 30 + 10,
        ),
    ] {
        let p = probe(&fixture(file)).unwrap();
        assert_eq!(
            p.fps, ntsc,
            "{file}: the rate is 30000/1001, not the tmcd byte's 29"
        );
        assert_eq!(p.timecode.to_string(), tc, "{file}");
        assert_eq!(p.timecode_source, "tmcd", "{file}");
        assert_eq!(p.frames, frames, "{file}");
        assert!(p.warnings.is_empty(), "{:?}", p.warnings);
        assert_eq!(p.audio.map(|a| a.0), Some(48_000));
        let want = secs as f64 * 1001.0 / 30000.0;
        assert!(
            (p.start_seconds() - want).abs() < 1e-9,
            "{file}: {}",
            p.start_seconds()
        );
    }
}

#[test]
fn one_gopro_syncs_to_itself_and_two_takes_have_no_overlap() {
    let dir = tempfile::tempdir().unwrap();
    let cams = vec![CameraFile {
        name: "karma".into(),
        path: fixture("karma.mp4"),
    }];
    let r = sync_recordings(
        &cams,
        &SyncOptions {
            root: dir.path().into(),
            ..Default::default()
        },
    )
    .unwrap();
    let c = &r.manifest.cameras[0];
    assert_eq!((c.trim_in, c.frames, c.total_frames), (0, 362, 362));
    assert_eq!(c.fps, "30000/1001");
    assert!((c.fps_float - 29.970_029_97).abs() < 1e-8);
    assert_eq!(r.manifest.overlap.start_timecode, "19:26:48:04");
    assert!((r.manifest.overlap.duration - 362.0 * 1001.0 / 30000.0).abs() < 1e-9);

    // The two files are different takes hours apart: a clear error naming a file.
    let cams = vec![
        CameraFile {
            name: "karma".into(),
            path: fixture("karma.mp4"),
        },
        CameraFile {
            name: "max".into(),
            path: fixture("max-heromode.mp4"),
        },
    ];
    let e = sync_recordings(&cams, &SyncOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no common overlap") && e.contains(".mp4") && !e.contains('\n'),
        "{e}"
    );
}

#[test]
fn real_audio_cut_at_known_offsets_is_aligned_within_half_a_millisecond() {
    let a = decode_audio(&fixture("karma.mp4"), ALIGN_RATE).unwrap();
    assert!(a.len() > 11 * ALIGN_RATE as usize, "{}", a.len());
    let rms = (a.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let len = 6 * ALIGN_RATE as usize;
    for (shift, snr_db) in [(3_217usize, 20.0), (12_001, 10.0), (40_000, 10.0)] {
        let noise = Normal::new(0.0, rms * 10f64.powf(-snr_db / 20.0)).unwrap();
        // Reference = a[0..], other = a[shift..]: the same sound is `shift` samples earlier
        // in `other`, i.e. offset = -shift / rate.
        let r: Vec<f32> = a[..len]
            .iter()
            .map(|v| v + noise.sample(&mut rng) as f32)
            .collect();
        let o: Vec<f32> = a[shift..shift + len]
            .iter()
            .map(|v| v + noise.sample(&mut rng) as f32)
            .collect();
        let al = align_full(&r, &o, ALIGN_RATE, Some(3.0), "karma cut").unwrap();
        let want = -(shift as f64) / f64::from(ALIGN_RATE);
        assert!(
            (al.offset - want).abs() < 5e-4,
            "shift {shift} at {snr_db} dB: {} vs {want}",
            al.offset
        );
        assert!(al.psr > 8.0, "{}", al.psr);
    }
}
