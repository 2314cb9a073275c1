//! Alignment-error benchmark for `scripts/bench_sync.sh`.
//!
//! 1. Synthetic claps (`synth::audio::clap` + synthetic spoken words at `SPEECH_RMS`), the
//!    second track delayed by a random fractional number of samples (windowed-sinc delay),
//!    independent white noise per track at SNR 20 / 10 / 0 dB relative to the speech RMS:
//!    clap + GCC-PHAT error.
//! 2. Real audio: the GoPro files' own AAC tracks decoded at 48 kHz, cut at known 48 kHz
//!    sample offsets (non-integer at the 16 kHz alignment rate), low-passed and decimated to
//!    16 kHz, noise added at SNR 20 / 10 / 0 dB relative to the track RMS: whole-track
//!    GCC-PHAT error.
//!
//! Prints TSV rows `kind snr_db trials refused mean_abs_ms p95_abs_ms max_abs_ms median_psr`.
//! Usage: `bench_align <karma.mp4> <max-heromode.mp4> [trials]`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use capture_sync::audio::{align_clap, align_full, decode_audio, ALIGN_RATE};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;
use synth::audio::{clap, synthesize, Speaker, SPEECH_RMS};
use synth::script::{CommandWord, VoiceEvent};

fn delayed(src: &[f32], d: f64) -> Vec<f32> {
    (0..src.len())
        .map(|t| {
            let c = t as f64 - d;
            let k0 = c.floor() as i64;
            let mut s = 0.0;
            for k in (k0 - 24)..=(k0 + 24) {
                if k < 0 || k as usize >= src.len() {
                    continue;
                }
                let u = c - k as f64;
                let sinc = if u.abs() < 1e-12 {
                    1.0
                } else {
                    (PI * u).sin() / (PI * u)
                };
                s += f64::from(src[k as usize]) * sinc * (0.5 + 0.5 * (PI * u / 25.0).cos());
            }
            s as f32
        })
        .collect()
}

/// Low-pass (windowed sinc at 0.9 × 8 kHz) and keep every third sample: 48 kHz -> 16 kHz.
fn decimate3(x: &[f32]) -> Vec<f32> {
    let half = 48i64;
    let fc = 0.9 / 3.0 * 0.5; // cycles per input sample
    let taps: Vec<f64> = (-half..=half)
        .map(|k| {
            let k = k as f64;
            let s = if k == 0.0 {
                2.0 * fc
            } else {
                (2.0 * PI * fc * k).sin() / (PI * k)
            };
            s * (0.42
                + 0.5 * (PI * k / half as f64).cos()
                + 0.08 * (2.0 * PI * k / half as f64).cos())
        })
        .collect();
    (0..x.len() / 3)
        .map(|i| {
            let c = (3 * i) as i64;
            let mut s = 0.0;
            for (j, t) in taps.iter().enumerate() {
                let k = c + j as i64 - half;
                if k >= 0 && (k as usize) < x.len() {
                    s += t * f64::from(x[k as usize]);
                }
            }
            s as f32
        })
        .collect()
}

fn stats(kind: &str, snr: f64, errs: &mut [f64], refused: usize, psr: &mut [f64], trials: usize) {
    errs.sort_by(f64::total_cmp);
    psr.sort_by(f64::total_cmp);
    let n = errs.len().max(1);
    let mean = errs.iter().sum::<f64>() / n as f64;
    let p95 = errs
        .get(((n as f64 * 0.95).ceil() as usize).saturating_sub(1))
        .copied()
        .unwrap_or(f64::NAN);
    let max = errs.last().copied().unwrap_or(f64::NAN);
    let mpsr = psr.get(psr.len() / 2).copied().unwrap_or(f64::NAN);
    println!(
        "{kind}\t{snr}\t{trials}\t{refused}\t{:.4}\t{:.4}\t{:.4}\t{:.1}",
        mean * 1e3,
        p95 * 1e3,
        max * 1e3,
        mpsr
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let trials: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(40);
    let rate = ALIGN_RATE;
    let fr = f64::from(rate);
    println!("kind\tsnr_db\ttrials\trefused\tmean_abs_ms\tp95_abs_ms\tmax_abs_ms\tmedian_psr");
    let words = [
        CommandWord::Sit,
        CommandWord::Stay,
        CommandWord::Come,
        CommandWord::Down,
    ];
    for snr in [20.0, 10.0, 0.0] {
        let mut rng = ChaCha8Rng::seed_from_u64(snr as u64 + 7);
        let noise = Normal::new(0.0, SPEECH_RMS * 10f64.powf(-snr / 20.0)).unwrap();
        let (mut errs, mut psr, mut refused) = (Vec::new(), Vec::new(), 0);
        for t in 0..trials {
            let dur = 6.0;
            let clap_t = rng.random_range(0.8..2.0);
            let voice: Vec<VoiceEvent> = (0..3)
                .map(|i| {
                    let s = clap_t + 0.8 + 1.2 * i as f64;
                    VoiceEvent {
                        word: words[(t + i) % 4],
                        start: s,
                        end: s + 0.45,
                    }
                })
                .collect();
            let mut src = synthesize(
                dur,
                f64::NAN,
                &voice,
                &Speaker::from_seed(t as u64),
                f64::NAN,
                t as u64,
            );
            let c = clap(t as u64 * 31 + 1);
            let i0 = (clap_t * fr) as usize;
            for (j, v) in c.iter().enumerate() {
                if let Some(s) = src.get_mut(i0 + j) {
                    *s += v;
                }
            }
            let d = rng.random_range(0.2..1.5) * fr; // samples, fractional
            let pad = (1.6 * fr) as usize;
            let mut padded = vec![0.0f32; pad];
            padded.extend_from_slice(&src);
            let other = delayed(&padded, d);
            let r: Vec<f32> = padded
                .iter()
                .map(|v| v + noise.sample(&mut rng) as f32)
                .collect();
            let o: Vec<f32> = other
                .iter()
                .map(|v| v + noise.sample(&mut rng) as f32)
                .collect();
            match align_clap(&r, &o, rate, "synthetic") {
                Ok(a) => {
                    errs.push((a.offset - d / fr).abs());
                    psr.push(a.psr);
                }
                Err(e) => {
                    refused += 1;
                    if std::env::var_os("BENCH_VERBOSE").is_some() {
                        eprintln!("snr {snr} trial {t}: {e}");
                    }
                }
            }
        }
        stats("synthetic_clap", snr, &mut errs, refused, &mut psr, trials);
    }
    if args.len() >= 3 {
        let tracks: Vec<Vec<f32>> = args[1..3]
            .iter()
            .map(|p| decode_audio(p.as_ref(), 48_000).unwrap())
            .collect();
        for snr in [20.0, 10.0, 0.0] {
            let mut rng = ChaCha8Rng::seed_from_u64(snr as u64 + 99);
            let (mut errs, mut psr, mut refused) = (Vec::new(), Vec::new(), 0);
            let per = trials / 4;
            for (ti, a) in tracks.iter().enumerate() {
                let rms =
                    (a.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
                let noise = Normal::new(0.0, rms * 10f64.powf(-snr / 20.0)).unwrap();
                for _ in 0..per.max(1) {
                    let shift48 = rng.random_range(4_800..96_000usize);
                    let len48 = 6 * 48_000;
                    let start = rng.random_range(0..a.len() - len48 - shift48);
                    let r = decimate3(&a[start..start + len48]);
                    let o = decimate3(&a[start + shift48..start + shift48 + len48]);
                    let r: Vec<f32> = r
                        .iter()
                        .map(|v| v + noise.sample(&mut rng) as f32)
                        .collect();
                    let o: Vec<f32> = o
                        .iter()
                        .map(|v| v + noise.sample(&mut rng) as f32)
                        .collect();
                    match align_full(&r, &o, rate, Some(2.5), "real") {
                        Ok(al) => {
                            errs.push((al.offset + shift48 as f64 / 48_000.0).abs());
                            psr.push(al.psr);
                        }
                        Err(_) => refused += 1,
                    }
                    let _ = ti;
                }
            }
            stats(
                "gopro_aac_cut",
                snr,
                &mut errs,
                refused,
                &mut psr,
                per.max(1) * tracks.len(),
            );
        }
    }
}
