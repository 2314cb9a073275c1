//! Audio front end: WAV reading, resampling to the manifest rate and per-window log-mel
//! features (the librosa-compatible Slaney log-mel of `ipet_core::audio::log_mel`, shared with
//! the synthetic generator and re-implemented by python-train).

use crate::backend::ArrF;
use crate::error::{GenError, Result};
use crate::manifest::AudioSpec;
use ipet_core::audio::{log_mel, MelParams};
use std::f64::consts::PI;
use std::path::Path;

/// Reads a WAV as mono f32 and resamples it to `rate`.
pub fn read_audio(path: &Path, rate: u32) -> Result<Vec<f32>> {
    let (x, sr) =
        ipet_core::audio::read_wav_mono(path).map_err(|e| GenError::input(path, e.to_string()))?;
    if x.is_empty() {
        return Err(GenError::input(
            path,
            "WAV has no samples; pass a recording or drop --audio",
        ));
    }
    Ok(resample(&x, sr, rate))
}

/// Band-limited resampling: windowed-sinc interpolation (Hann window, 16 zero crossings),
/// cut-off at the lower Nyquist frequency. Identity when the rates are equal.
pub fn resample(x: &[f32], from: u32, to: u32) -> Vec<f32> {
    if from == to || x.is_empty() {
        return x.to_vec();
    }
    let ratio = f64::from(to) / f64::from(from);
    let n = ((x.len() as f64) * ratio).round() as usize;
    let fc = ratio.min(1.0);
    let zc = 16.0;
    let half = (zc / fc).ceil() as i64;
    (0..n)
        .map(|i| {
            let t = i as f64 / ratio;
            let c = t.floor() as i64;
            let mut acc = 0.0;
            for k in (c - half + 1)..=(c + half) {
                if k < 0 || k as usize >= x.len() {
                    continue;
                }
                let d = t - k as f64;
                let u = d * fc;
                let sinc = if u.abs() < 1e-12 {
                    1.0
                } else {
                    (PI * u).sin() / (PI * u)
                };
                let w = if d.abs() >= half as f64 {
                    0.0
                } else {
                    0.5 + 0.5 * (PI * d / half as f64).cos()
                };
                acc += f64::from(x[k as usize]) * fc * sinc * w;
            }
            acc as f32
        })
        .collect()
}

/// Mel parameters of the manifest.
pub fn mel_params(a: &AudioSpec) -> MelParams {
    MelParams {
        n_fft: a.n_fft,
        hop: a.hop,
        n_mels: a.n_mels,
        fmin: a.fmin,
        fmax: a.fmax,
    }
}

/// Log-mel (M, n_mels) of the window starting at motion frame `start` (model rate `fps`)
/// and `frames` long, as python-train's `make_window`: samples
/// `[round(start/fps*sr), +round(frames/fps*sr))`, zero past the end; all `silence_value`
/// when there is no audio.
pub fn window_mel(
    samples: Option<&[f32]>,
    a: &AudioSpec,
    fps: f64,
    start: usize,
    frames: usize,
) -> ArrF {
    let sr = f64::from(a.sample_rate);
    let n = (frames as f64 / fps * sr).round() as usize;
    let m_frames = 1 + n / a.hop;
    let Some(x) = samples else {
        return ArrF {
            shape: vec![1, m_frames, a.n_mels],
            data: vec![a.silence_value as f32; m_frames * a.n_mels],
        };
    };
    let s0 = (start as f64 / fps * sr).round() as usize;
    let seg: Vec<f32> = (s0..s0 + n)
        .map(|i| x.get(i).copied().unwrap_or(0.0))
        .collect();
    let m = log_mel(&seg, a.sample_rate, &mel_params(a));
    ArrF {
        shape: vec![1, m.nrows(), a.n_mels],
        data: m.iter().copied().collect(),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn resampling_keeps_a_tone() {
        // 440 Hz at 48 kHz -> 16 kHz: compare with the analytic tone away from the edges
        let x: Vec<f32> = (0..48000)
            .map(|i| (2.0 * PI * 440.0 * i as f64 / 48000.0).sin() as f32)
            .collect();
        let y = resample(&x, 48000, 16000);
        assert_eq!(y.len(), 16000);
        let err = (1000..15000)
            .map(|i| (f64::from(y[i]) - (2.0 * PI * 440.0 * i as f64 / 16000.0).sin()).abs())
            .fold(0.0, f64::max);
        assert!(err < 2e-3, "max error {err}");
        // a 7 kHz tone at 48 kHz is removed when going to 8 kHz (Nyquist 4 kHz)
        let x: Vec<f32> = (0..48000)
            .map(|i| (2.0 * PI * 7000.0 * i as f64 / 48000.0).sin() as f32)
            .collect();
        let y = resample(&x, 48000, 8000);
        let rms = (y[500..7500]
            .iter()
            .map(|v| f64::from(*v).powi(2))
            .sum::<f64>()
            / 7000.0)
            .sqrt();
        assert!(rms < 0.02, "aliased rms {rms}");
    }
}
