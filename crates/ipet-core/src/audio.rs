//! Audio I/O and the log-mel front end shared by every stage: WAV reading and writing (any
//! PCM / float WAV in, 16-bit PCM out) and the librosa-compatible Slaney log-mel that
//! `python-train` (`ipmg.features.log_mel`) re-implements and `ipet generate` feeds the models.
//!
//! # The log-mel front end
//!
//! [`log_mel`] is specified so that it can be re-implemented in Python to float precision: it
//! is `librosa.stft(y, n_fft, hop_length=hop, window="hann", center=True,
//! pad_mode="constant")`, power `|X|^2`, `librosa.filters.mel(sr, n_fft, n_mels, fmin, fmax,
//! htk=False, norm="slaney")` (Slaney mel scale with Slaney area normalisation) and
//! `np.log(np.maximum(m, 1e-10))`. Frequencies in Hz, samples in [-1, 1], times in samples.

use std::f64::consts::PI;
use std::path::Path;

use ndarray::Array2;
use rayon::prelude::*;
use realfft::num_complex::Complex;
use realfft::RealFftPlanner;

use crate::error::{CoreError, Result};
use crate::fsutil;

/// Header facts of a WAV file, read without decoding the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WavInfo {
    /// Samples per second per channel (Hz).
    pub sample_rate: u32,
    /// Interleaved channels.
    pub channels: u16,
    /// Samples per channel.
    pub frames: u64,
}

impl WavInfo {
    /// Duration (s).
    pub fn seconds(&self) -> f64 {
        self.frames as f64 / f64::from(self.sample_rate.max(1))
    }
}

/// Reads the header of a WAV file.
pub fn wav_info(path: &Path) -> Result<WavInfo> {
    let r = hound::WavReader::open(path).map_err(|e| wav_read_error(path, e))?;
    let spec = r.spec();
    Ok(WavInfo {
        sample_rate: spec.sample_rate,
        channels: spec.channels,
        frames: u64::from(r.duration()),
    })
}

// ---------------------------------------------------------------------------------------------
// WAV
// ---------------------------------------------------------------------------------------------

fn hound_to_io(e: hound::Error) -> std::io::Error {
    match e {
        hound::Error::IoError(e) => e,
        other => std::io::Error::other(format!("cannot encode WAV: {other}")),
    }
}

/// Writes mono `samples` as a 16-bit PCM WAV at `sample_rate`, atomically (a temporary file in
/// the destination folder, renamed when complete; missing parent folders are created).
/// Samples are clamped to [-1, 1] and scaled by 32767 (NaN becomes 0).
pub fn write_wav(path: &Path, samples: &[f32], sample_rate: u32) -> Result<()> {
    if sample_rate == 0 {
        return Err(CoreError::Invalid(format!(
            "{}: sample rate 0 Hz is invalid; pass the track's rate (e.g. 16000)",
            path.display()
        )));
    }
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    fsutil::write_atomic(path, |file| {
        let mut w =
            hound::WavWriter::new(std::io::BufWriter::new(file), spec).map_err(hound_to_io)?;
        for &s in samples {
            let v = (f64::from(s).clamp(-1.0, 1.0) * 32767.0).round() as i16;
            w.write_sample(v).map_err(hound_to_io)?;
        }
        w.finalize().map_err(hound_to_io)
    })?;
    Ok(())
}

fn wav_read_error(path: &Path, e: hound::Error) -> CoreError {
    match e {
        hound::Error::IoError(source) => CoreError::io(path, source),
        other => CoreError::Invalid(format!(
            "{}: not a readable WAV file ({other}); re-export it as 16-bit PCM or 32-bit float WAV",
            path.display()
        )),
    }
}

/// Reads any WAV that hound can decode (8/16/24/32-bit integer PCM, 32-bit float), scales
/// integer samples by `1 / 2^(bits-1)`, and down-mixes to mono by averaging the channels.
/// Returns the samples and the sample rate.
pub fn read_wav_mono(path: &Path) -> Result<(Vec<f32>, u32)> {
    let reader = hound::WavReader::open(path).map_err(|e| wav_read_error(path, e))?;
    let spec = reader.spec();
    let channels = usize::from(spec.channels);
    if channels == 0 || spec.sample_rate == 0 {
        return Err(CoreError::Invalid(format!(
            "{}: WAV header has {} channels at {} Hz; re-export the file",
            path.display(),
            spec.channels,
            spec.sample_rate
        )));
    }
    let interleaved: Vec<f32> = match spec.sample_format {
        hound::SampleFormat::Float => reader
            .into_samples::<f32>()
            .collect::<Result<_, _>>()
            .map_err(|e| wav_read_error(path, e))?,
        hound::SampleFormat::Int => {
            let bits = u32::from(spec.bits_per_sample).clamp(1, 32);
            let scale = 1.0 / (1u64 << (bits - 1)) as f64;
            reader
                .into_samples::<i32>()
                .map(|s| s.map(|v| (f64::from(v) * scale) as f32))
                .collect::<Result<_, _>>()
                .map_err(|e| wav_read_error(path, e))?
        }
    };
    let mono = interleaved
        .chunks_exact(channels)
        .map(|c| c.iter().sum::<f32>() / channels as f32)
        .collect();
    Ok((mono, spec.sample_rate))
}

// ---------------------------------------------------------------------------------------------
// Log-mel
// ---------------------------------------------------------------------------------------------

/// Parameters of [`log_mel`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MelParams {
    /// FFT size = frame length = Hann window length (samples).
    pub n_fft: usize,
    /// Hop between frames (samples); 0 is treated as 1.
    pub hop: usize,
    /// Number of mel bands.
    pub n_mels: usize,
    /// Lowest band edge (Hz).
    pub fmin: f64,
    /// Highest band edge (Hz).
    pub fmax: f64,
}

impl Default for MelParams {
    /// `n_fft 400, hop 160, n_mels 80, fmin 0, fmax 8000` (25 ms / 10 ms at 16 kHz).
    fn default() -> Self {
        MelParams {
            n_fft: 400,
            hop: 160,
            n_mels: 80,
            fmin: 0.0,
            fmax: 8000.0,
        }
    }
}

/// Hz to mel on the Slaney scale (librosa `htk=False`): linear `3f/200` below 1 kHz,
/// `15 + ln(f/1000) / (ln(6.4)/27)` above.
pub fn hz_to_mel(f: f64) -> f64 {
    let logstep = 6.4f64.ln() / 27.0;
    if f >= 1000.0 {
        15.0 + (f / 1000.0).ln() / logstep
    } else {
        f * 3.0 / 200.0
    }
}

/// Inverse of [`hz_to_mel`].
pub fn mel_to_hz(m: f64) -> f64 {
    let logstep = 6.4f64.ln() / 27.0;
    if m >= 15.0 {
        1000.0 * (logstep * (m - 15.0)).exp()
    } else {
        m * 200.0 / 3.0
    }
}

/// The mel filterbank, shape `(n_mels, n_fft/2 + 1)`, identical to `librosa.filters.mel(sr,
/// n_fft, n_mels, fmin, fmax, htk=False, norm="slaney")` (computed in f64): band edges
/// `mel_to_hz(linspace(hz_to_mel(fmin), hz_to_mel(fmax), n_mels + 2))`, triangles over the
/// FFT bin frequencies `k * sr / n_fft`, each scaled by `2 / (f[i+2] - f[i])`.
pub fn mel_filterbank(sample_rate: u32, params: &MelParams) -> Array2<f32> {
    let weights = filterbank_f64(sample_rate, params);
    weights.mapv(|v| v as f32)
}

fn filterbank_f64(sample_rate: u32, params: &MelParams) -> Array2<f64> {
    let n_freqs = params.n_fft / 2 + 1;
    let n_mels = params.n_mels;
    let mut w = Array2::<f64>::zeros((n_mels, n_freqs));
    if params.n_fft == 0 {
        return w;
    }
    let sr = f64::from(sample_rate);
    let (m0, m1) = (hz_to_mel(params.fmin), hz_to_mel(params.fmax));
    let edges: Vec<f64> = (0..n_mels + 2)
        .map(|i| mel_to_hz(m0 + (m1 - m0) * i as f64 / (n_mels + 1) as f64))
        .collect();
    for i in 0..n_mels {
        let (lo, c, hi) = (edges[i], edges[i + 1], edges[i + 2]);
        if c <= lo || hi <= c {
            continue;
        }
        let enorm = 2.0 / (hi - lo);
        for k in 0..n_freqs {
            let f = k as f64 * sr / params.n_fft as f64;
            let lower = (f - lo) / (c - lo);
            let upper = (hi - f) / (hi - c);
            w[[i, k]] = lower.min(upper).max(0.0) * enorm;
        }
    }
    w
}

/// Log-mel spectrogram, shape `(frames, n_mels)`.
///
/// Exact definition (all arithmetic in f64, the result cast to f32):
///
/// 1. Frames: `frames = 1 + (len + 2*(n_fft/2) - n_fft) / hop` (integer division; 0 frames
///    when `len + 2*(n_fft/2) < n_fft` or `n_fft == 0`). Frame `i` holds samples
///    `x[i*hop - n_fft/2 + j]`, `j in 0..n_fft`, with samples outside the signal taken as 0
///    (librosa `center=True, pad_mode="constant"`).
/// 2. Window: periodic Hann, `w[j] = 0.5 - 0.5 cos(2 pi j / n_fft)` (scipy `hann`,
///    `fftbins=True`).
/// 3. Spectrum: the exact length-`n_fft` real DFT (no zero padding; `realfft`, any length),
///    bins `0..=n_fft/2`,
///    power `|X[k]|^2`.
/// 4. Mel: `M = P · W^T` with `W` = [`mel_filterbank`] (Slaney mel scale, Slaney area
///    normalisation, like librosa's defaults).
/// 5. Log: natural log of `max(M, 1e-10)`.
///
/// Python equivalent: `np.log(np.maximum(librosa.filters.mel(sr=sr, n_fft=n_fft, n_mels=n_mels,
/// fmin=fmin, fmax=fmax) @ np.abs(librosa.stft(y, n_fft=n_fft, hop_length=hop, window="hann",
/// center=True, pad_mode="constant"))**2, 1e-10)).T`.
pub fn log_mel(samples: &[f32], sample_rate: u32, params: &MelParams) -> Array2<f32> {
    let n_fft = params.n_fft;
    let hop = params.hop.max(1);
    let n_mels = params.n_mels;
    let half = n_fft / 2;
    let padded = samples.len() + 2 * half;
    if n_fft == 0 || padded < n_fft {
        return Array2::zeros((0, n_mels));
    }
    let frames = 1 + (padded - n_fft) / hop;
    let weights = filterbank_f64(sample_rate, params);
    // each triangle's nonzero span: the dot product skips only exact zeros, in the same order,
    // so the sums are bit-identical to the dense product (a triangle covers a few bins of 201)
    let bands: Vec<(usize, Vec<f64>)> = weights
        .rows()
        .into_iter()
        .map(|row| {
            let lo = row.iter().position(|&w| w != 0.0).unwrap_or(row.len());
            let hi = row.iter().rposition(|&w| w != 0.0).map_or(lo, |k| k + 1);
            (lo, row.iter().skip(lo).take(hi - lo).copied().collect())
        })
        .collect();
    let window: Vec<f64> = (0..n_fft)
        .map(|j| 0.5 - 0.5 * (2.0 * PI * j as f64 / n_fft as f64).cos())
        .collect();
    let fft = RealFftPlanner::<f64>::new().plan_fft_forward(n_fft);
    let mut out = vec![0.0f32; frames * n_mels];
    // frames in parallel, each worker with its own FFT buffers
    out.par_chunks_mut(n_mels.max(1)).enumerate().for_each_init(
        || {
            (
                fft.make_input_vec(),
                fft.make_output_vec(),
                fft.make_scratch_vec(),
                vec![0.0f64; half + 1],
            )
        },
        |(buf, spec, scratch, power), (i, row_out)| {
            let start = (i * hop) as i64 - half as i64;
            for (j, b) in buf.iter_mut().enumerate() {
                let idx = start + j as i64;
                let x = if idx >= 0 && (idx as usize) < samples.len() {
                    f64::from(samples[idx as usize])
                } else {
                    0.0
                };
                *b = x * window[j];
            }
            // The input and output lengths are the plan's own, so the transform cannot fail.
            if fft.process_with_scratch(buf, spec, scratch).is_err() {
                spec.iter_mut().for_each(|v| *v = Complex::new(0.0, 0.0));
            }
            for (p, s) in power.iter_mut().zip(spec.iter()) {
                *p = s.norm_sqr();
            }
            for (o, (lo, w)) in row_out.iter_mut().zip(&bands) {
                let e: f64 = w.iter().zip(&power[*lo..]).map(|(w, p)| w * p).sum();
                *o = e.max(1e-10).ln() as f32;
            }
        },
    );
    Array2::from_shape_vec((frames, n_mels), out)
        .unwrap_or_else(|_| Array2::zeros((frames, n_mels)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    const SR: u32 = 16_000;

    fn noise(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(-0.5f32..0.5)).collect()
    }

    #[test]
    fn wav_round_trip_is_atomic_and_within_16_bit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/audio.wav");
        let x = noise(8000, 1);
        write_wav(&path, &x, SR).unwrap();
        let (y, rate) = read_wav_mono(&path).unwrap();
        assert_eq!((rate, y.len()), (SR, x.len()));
        let err = x
            .iter()
            .zip(&y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 1e-4, "max error {err}");
        let info = wav_info(&path).unwrap();
        assert_eq!(
            (info.sample_rate, info.channels, info.frames),
            (SR, 1, 8000)
        );
        assert!((info.seconds() - 0.5).abs() < 1e-12);
        // No temporary files left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path().join("sub"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("audio.wav")]);
    }

    #[test]
    fn wav_stereo_float_downmix_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("st.wav");
        let spec = hound::WavSpec {
            channels: 2,
            sample_rate: 48_000,
            bits_per_sample: 32,
            sample_format: hound::SampleFormat::Float,
        };
        let mut w = hound::WavWriter::create(&path, spec).unwrap();
        for i in 0..100 {
            w.write_sample(i as f32 / 100.0).unwrap();
            w.write_sample(-0.5f32).unwrap();
        }
        w.finalize().unwrap();
        let (y, rate) = read_wav_mono(&path).unwrap();
        assert_eq!((y.len(), rate), (100, 48_000));
        assert!((y[50] - (0.5 - 0.5) / 2.0).abs() < 1e-6);
        assert_eq!(wav_info(&path).unwrap().channels, 2);

        let bad = dir.path().join("bad.wav");
        std::fs::write(&bad, b"not a wav file at all").unwrap();
        let e = read_wav_mono(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.wav") && !e.contains('\n'), "{e}");
        let e = wav_info(&bad).unwrap_err().to_string();
        assert!(
            e.contains("bad.wav") && e.contains("not a readable WAV"),
            "{e}"
        );
        let missing = read_wav_mono(&dir.path().join("missing.wav"))
            .unwrap_err()
            .to_string();
        assert!(missing.contains("missing.wav"), "{missing}");
        let e = write_wav(&dir.path().join("x.wav"), &[0.0], 0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.wav"), "{e}");
    }

    #[test]
    fn mel_scale_and_filterbank() {
        assert!((hz_to_mel(1000.0) - 15.0).abs() < 1e-12);
        assert!((hz_to_mel(500.0) - 7.5).abs() < 1e-12);
        for f in [0.0, 300.0, 999.0, 1000.0, 2500.0, 8000.0] {
            assert!((mel_to_hz(hz_to_mel(f)) - f).abs() < 1e-9);
        }
        let p = MelParams::default();
        let w = mel_filterbank(SR, &p);
        assert_eq!(w.dim(), (80, 201));
        // Slaney normalisation: each triangle's area (in Hz) is 1.
        let df = f64::from(SR) / p.n_fft as f64;
        for m in 0..80 {
            let area: f64 = w.row(m).iter().map(|&v| f64::from(v) * df).sum();
            let tol = if m >= 40 { 0.1 } else { 0.3 };
            assert!((area - 1.0).abs() < tol, "band {m}: area {area}");
        }
    }

    /// The log-mel equals its definition computed with a naive O(n^2) DFT, for the default
    /// 400-point frame (not a power of two) and an odd 243-point one.
    #[test]
    fn log_mel_equals_naive_dft_definition() {
        for (n_fft, hop) in [(400usize, 160usize), (243, 100)] {
            let p = MelParams {
                n_fft,
                hop,
                n_mels: 40,
                fmin: 20.0,
                fmax: 7600.0,
            };
            let x = noise(2000, n_fft as u64);
            let lm = log_mel(&x, SR, &p);
            let w = filterbank_f64(SR, &p);
            let half = n_fft / 2;
            let frames = 1 + (x.len() + 2 * half - n_fft) / hop;
            assert_eq!(lm.dim(), (frames, 40));
            let mut worst = 0.0f64;
            for i in [0usize, 3, frames - 1] {
                let frame: Vec<f64> = (0..n_fft)
                    .map(|j| {
                        let idx = (i * hop + j) as i64 - half as i64;
                        let v = if idx >= 0 && (idx as usize) < x.len() {
                            f64::from(x[idx as usize])
                        } else {
                            0.0
                        };
                        v * (0.5 - 0.5 * (2.0 * PI * j as f64 / n_fft as f64).cos())
                    })
                    .collect();
                let power: Vec<f64> = (0..=half)
                    .map(|k| {
                        let (mut re, mut im) = (0.0, 0.0);
                        for (j, v) in frame.iter().enumerate() {
                            let a = -2.0 * PI * ((j * k) % n_fft) as f64 / n_fft as f64;
                            re += v * a.cos();
                            im += v * a.sin();
                        }
                        re * re + im * im
                    })
                    .collect();
                for m in 0..40 {
                    let e: f64 = w.row(m).iter().zip(&power).map(|(a, b)| a * b).sum();
                    let want = e.max(1e-10).ln();
                    worst = worst.max((want - f64::from(lm[[i, m]])).abs());
                }
            }
            assert!(
                worst < 1e-4,
                "n_fft {n_fft}: max |log-mel - naive| = {worst}"
            );
        }
    }

    #[test]
    fn log_mel_sine_peaks_at_1khz_band() {
        let p = MelParams::default();
        let n = SR as usize;
        let x: Vec<f32> = (0..n)
            .map(|i| (0.5 * (2.0 * PI * 1000.0 * i as f64 / f64::from(SR)).sin()) as f32)
            .collect();
        let lm = log_mel(&x, SR, &p);
        assert_eq!(lm.dim(), (1 + n / p.hop, p.n_mels));
        // The band whose triangle contains 1 kHz closest to its apex.
        let (m0, m1) = (hz_to_mel(p.fmin), hz_to_mel(p.fmax));
        let edge = |i: usize| mel_to_hz(m0 + (m1 - m0) * i as f64 / (p.n_mels + 1) as f64);
        let expected = (0..p.n_mels)
            .filter(|&m| edge(m) < 1000.0 && 1000.0 < edge(m + 2))
            .min_by(|&a, &b| {
                (edge(a + 1) - 1000.0)
                    .abs()
                    .partial_cmp(&(edge(b + 1) - 1000.0).abs())
                    .unwrap()
            })
            .unwrap();
        for frame in [10usize, 50, 90] {
            let row = lm.row(frame);
            let argmax = (0..p.n_mels)
                .max_by(|&a, &b| row[a].partial_cmp(&row[b]).unwrap())
                .unwrap();
            assert_eq!(argmax, expected, "frame {frame}");
        }
        // Silence hits the 1e-10 floor.
        let z = log_mel(&[0.0; 1600], SR, &p);
        assert_eq!(z.dim(), (11, 80));
        assert!(z
            .iter()
            .all(|&v| (f64::from(v) - 1e-10f64.ln()).abs() < 1e-4));
        assert_eq!(log_mel(&[], SR, &p).dim(), (1, 80));
    }
}
