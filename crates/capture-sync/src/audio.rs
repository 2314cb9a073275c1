//! Audio alignment: decode with ffmpeg to mono f32, detect the clap, GCC-PHAT.
//!
//! [`gcc_phat`] cross-correlates two signals with the phase transform (every frequency
//! weighted equally, which makes the peak a near-impulse even in reverberant rooms), finds the
//! peak within a lag range and refines it to a fraction of a sample by fitting a parabola
//! through the peak and its two neighbours. Its confidence is the peak-to-sidelobe ratio
//! (PSR): (peak − mean of the correlation outside ±1 ms of the peak) / its standard
//! deviation. [`align_clap`] finds the clap (the strongest broadband transient) in both
//! tracks and runs GCC-PHAT on a window around it; [`align_full`] runs it on the whole tracks.

use crate::error::{Result, SyncError};
use realfft::RealFftPlanner;
use std::path::Path;
use std::process::{Command, Stdio};

/// Sample rate the tracks are decoded at (Hz): 1 sample = 62.5 µs before interpolation.
pub const ALIGN_RATE: u32 = 16_000;

/// Alignments with a peak-to-sidelobe ratio below this are refused as ambiguous.
pub const MIN_PSR: f64 = 8.0;

/// Alignments whose second-highest peak (outside ±1 ms) reaches this fraction of the main
/// peak are refused as ambiguous (periodic signals, repeated claps).
pub const MAX_SECOND_PEAK: f64 = 0.6;

/// Decode the first audio track of `path` to mono f32 at `rate` Hz with ffmpeg.
pub fn decode_audio(path: &Path, rate: u32) -> Result<Vec<f32>> {
    if !path.is_file() {
        return Err(SyncError::input(path, "no such file; check the path"));
    }
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args(["-vn", "-map", "0:a:0", "-ac", "1", "-ar"])
        .arg(rate.to_string())
        .args(["-f", "f32le", "-c:a", "pcm_f32le", "-"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                SyncError::ToolMissing { tool: "ffmpeg" }
            } else {
                SyncError::Tool {
                    path: path.into(),
                    tool: "ffmpeg",
                    message: format!("{e}; check that ffmpeg runs"),
                }
            }
        })?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr
            .lines()
            .map(str::trim)
            .rfind(|l| !l.is_empty())
            .unwrap_or("no message");
        // ffmpeg's own words for a missing track name its stream map (`0:a:0`), which says
        // nothing to a user: say what it means instead
        let message = if last.contains("matches no streams") {
            "the file has no audio track; align it by timecode, or record audio".to_string()
        } else {
            format!("{last}; the file is unreadable or truncated")
        };
        return Err(SyncError::Tool {
            path: path.into(),
            tool: "ffmpeg",
            message,
        });
    }
    let samples: Vec<f32> = out
        .stdout
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if samples.is_empty() {
        return Err(SyncError::input(
            path,
            "the audio track decodes to no samples; the file may be truncated",
        ));
    }
    Ok(samples)
}

/// Result of a GCC-PHAT search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gcc {
    /// Lag in samples (fractional) with `x[t] ≈ y[t − lag]`: `x` is `y` delayed by `lag`.
    pub lag: f64,
    /// Correlation value at the integer peak.
    pub peak: f64,
    /// Peak-to-sidelobe ratio.
    pub psr: f64,
    /// Highest correlation outside ±1 ms of the peak, as a fraction of the peak.
    pub second: f64,
}

/// GCC-PHAT of `x` against `y`, peak searched over lags `-max_lag..=max_lag` samples.
/// Returns `None` when either signal is empty or silent.
pub fn gcc_phat(x: &[f32], y: &[f32], max_lag: usize, rate: u32) -> Option<Gcc> {
    if x.is_empty() || y.is_empty() {
        return None;
    }
    let n = (x.len() + y.len()).next_power_of_two().max(64);
    let mut planner = RealFftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(n);
    let inv = planner.plan_fft_inverse(n);
    // A Tukey taper (10 ms or 5 % of the length at each end) keeps the abrupt starts and
    // ends of the tracks from correlating with each other.
    let spectrum = |s: &[f32]| {
        let mut buf = vec![0.0f64; n];
        let m = s.len();
        let taper = ((rate as usize / 100).min(m / 20)).max(1);
        for (i, (b, v)) in buf.iter_mut().zip(s).enumerate() {
            let edge = i.min(m - 1 - i);
            let w = if edge < taper {
                0.5 - 0.5 * (std::f64::consts::PI * (edge as f64 + 0.5) / taper as f64).cos()
            } else {
                1.0
            };
            *b = f64::from(*v) * w;
        }
        let mut out = fwd.make_output_vec();
        fwd.process(&mut buf, &mut out).ok()?;
        Some(out)
    };
    let fx = spectrum(x)?;
    let fy = spectrum(y)?;
    let mut cross: Vec<_> = fx.iter().zip(&fy).map(|(a, b)| a * b.conj()).collect();
    let maxmag = cross.iter().map(|c| c.norm()).fold(0.0, f64::max);
    if !(maxmag > 0.0 && maxmag.is_finite()) {
        return None;
    }
    let eps = maxmag * 1e-9;
    for c in cross.iter_mut() {
        let m = c.norm();
        *c = if m > eps { *c / m } else { (*c) * 0.0 };
    }
    // The inverse of a real signal's spectrum needs real DC and Nyquist bins.
    if let Some(c) = cross.first_mut() {
        c.im = 0.0;
    }
    if let Some(c) = cross.last_mut() {
        c.im = 0.0;
    }
    let mut r = inv.make_output_vec();
    inv.process(&mut cross, &mut r).ok()?;
    let max_lag = max_lag.min(n / 2 - 1) as i64;
    let at = |k: i64| r[k.rem_euclid(n as i64) as usize];
    let mut best = -max_lag;
    for k in -max_lag..=max_lag {
        if at(k) > at(best) {
            best = k;
        }
    }
    let peak = at(best);
    let excl = (rate as i64 / 1000).max(3);
    let (mut sum, mut sum2, mut cnt, mut second) = (0.0, 0.0, 0usize, f64::NEG_INFINITY);
    for k in -max_lag..=max_lag {
        if (k - best).abs() > excl {
            let v = at(k);
            sum += v;
            sum2 += v * v;
            cnt += 1;
            second = second.max(v);
        }
    }
    let (psr, second) = if cnt > 1 {
        let mean = sum / cnt as f64;
        let sd = (sum2 / cnt as f64 - mean * mean).max(0.0).sqrt();
        ((peak - mean) / sd.max(1e-300), second / peak)
    } else {
        (f64::INFINITY, 0.0)
    };
    let (a, b, c) = (at(best - 1), peak, at(best + 1));
    let den = a - 2.0 * b + c;
    let frac = if den.abs() > 1e-300 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some(Gcc {
        lag: best as f64 + frac,
        peak,
        psr,
        second,
    })
}

/// The clap: the strongest rise of high-passed energy (2.5 ms frames) over the preceding
/// 10-30 ms. Returns `(time in s, strength)` where strength is the rise over the median
/// frame energy; `None` for a signal shorter than 0.1 s.
pub fn detect_clap(x: &[f32], rate: u32) -> Option<(f64, f64)> {
    let hop = (rate as usize / 400).max(1);
    if x.len() < rate as usize / 10 {
        return None;
    }
    let frames = x.len() / hop;
    let mut e = vec![0.0f64; frames];
    for (f, ef) in e.iter_mut().enumerate() {
        let s = f * hop;
        for i in s.max(1)..(s + hop).min(x.len()) {
            let d = f64::from(x[i]) - f64::from(x[i - 1]);
            *ef += d * d;
        }
    }
    let mut sorted = e.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2].max(1e-20);
    let (mut best, mut best_rise) = (0usize, f64::NEG_INFINITY);
    for f in 12..frames {
        let before = e[f - 12..f - 4].iter().copied().fold(0.0, f64::max);
        let rise = e[f] - before;
        if rise > best_rise {
            best_rise = rise;
            best = f;
        }
    }
    if best_rise <= 0.0 {
        return None;
    }
    Some(((best * hop) as f64 / f64::from(rate), best_rise / median))
}

/// An audio alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// `t_other = t_reference + offset` (s): the same sound is `offset` later in `other`.
    pub offset: f64,
    /// Peak-to-sidelobe ratio.
    pub psr: f64,
    /// Second peak / main peak.
    pub second: f64,
    /// Clap time in the other track (s), for the clap method.
    pub clap_other: Option<f64>,
    /// Clap time in the reference track (s), for the clap method.
    pub clap_reference: Option<f64>,
}

fn check_ambiguity(g: &Gcc, what: &str) -> Result<()> {
    if g.psr.is_nan() || g.psr < MIN_PSR || g.second >= MAX_SECOND_PEAK {
        return Err(SyncError::Align {
            message: format!(
                "{what}: ambiguous alignment (peak-to-sidelobe ratio {:.1}, needs >= {MIN_PSR}; second peak {:.0}% of the main one, needs < {:.0}%); the tracks may not share a sound: record a clear clap, or try the other method (--ego-method full / clap)",
                g.psr,
                100.0 * g.second,
                100.0 * MAX_SECOND_PEAK
            ),
        });
    }
    Ok(())
}

/// Minimum clap strength (rise over the median frame energy) to accept a clap.
pub const MIN_CLAP_STRENGTH: f64 = 20.0;

/// Align `other` to `reference` (both at `rate`) by their clap: detect it in both, then
/// GCC-PHAT on [clap − 0.25 s, clap + 1.0 s] windows with lags up to ±0.2 s.
pub fn align_clap(reference: &[f32], other: &[f32], rate: u32, what: &str) -> Result<Alignment> {
    let no_clap = |which: &str| {
        SyncError::Align {
        message: format!(
            "{what}: no clap found in the {which} audio; clap once in view of every camera, or align the whole tracks with --ego-method full"
        ),
    }
    };
    let (cr, sr) = detect_clap(reference, rate).ok_or_else(|| no_clap("reference"))?;
    let (co, so) = detect_clap(other, rate).ok_or_else(|| no_clap("glasses"))?;
    if sr < MIN_CLAP_STRENGTH {
        return Err(no_clap("reference"));
    }
    if so < MIN_CLAP_STRENGTH {
        return Err(no_clap("glasses"));
    }
    let fr = f64::from(rate);
    let window = |x: &[f32], c: f64| -> (usize, Vec<f32>) {
        let s = ((c - 0.25) * fr).max(0.0) as usize;
        let e = (((c + 1.0) * fr) as usize).min(x.len());
        (s, x[s.min(e)..e].to_vec())
    };
    let (sr0, wr) = window(reference, cr);
    let (so0, wo) = window(other, co);
    let g = gcc_phat(&wo, &wr, (0.2 * fr) as usize, rate).ok_or_else(|| SyncError::Align {
        message: format!("{what}: the audio around the clap is silent; record the clap louder"),
    })?;
    check_ambiguity(&g, what)?;
    Ok(Alignment {
        offset: (so0 as f64 - sr0 as f64 + g.lag) / fr,
        psr: g.psr,
        second: g.second,
        clap_other: Some(co),
        clap_reference: Some(cr),
    })
}

/// Align `other` to `reference` with GCC-PHAT over the whole tracks, lags up to
/// `max_lag_s` seconds (`None`: any lag the tracks allow).
pub fn align_full(
    reference: &[f32],
    other: &[f32],
    rate: u32,
    max_lag_s: Option<f64>,
    what: &str,
) -> Result<Alignment> {
    let max_lag = match max_lag_s {
        Some(s) => (s * f64::from(rate)) as usize,
        None => reference.len().max(other.len()),
    };
    let g = gcc_phat(other, reference, max_lag, rate).ok_or_else(|| SyncError::Align {
        message: format!("{what}: a track is silent; nothing to align"),
    })?;
    check_ambiguity(&g, what)?;
    Ok(Alignment {
        offset: g.lag / f64::from(rate),
        psr: g.psr,
        second: g.second,
        clap_other: None,
        clap_reference: None,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn noise(n: usize, amp: f32, seed: u64) -> Vec<f32> {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| amp * (r.random::<f32>() - 0.5)).collect()
    }

    /// A band-limited signal delayed by a fractional number of samples (windowed sinc).
    fn delayed(src: &[f32], d: f64) -> Vec<f32> {
        (0..src.len())
            .map(|t| {
                let c = t as f64 - d;
                let k0 = c.floor() as i64;
                let mut s = 0.0;
                for k in (k0 - 32)..=(k0 + 32) {
                    if k < 0 || k as usize >= src.len() {
                        continue;
                    }
                    let u = c - k as f64;
                    let sinc = if u.abs() < 1e-12 {
                        1.0
                    } else {
                        (std::f64::consts::PI * u).sin() / (std::f64::consts::PI * u)
                    };
                    let w = 0.5 + 0.5 * (std::f64::consts::PI * u / 33.0).cos();
                    s += f64::from(src[k as usize]) * sinc * w;
                }
                s as f32
            })
            .collect()
    }

    #[test]
    fn gcc_phat_finds_integer_and_fractional_lags() {
        let src = noise(8000, 1.0, 1);
        for &d in &[0.0, 17.0, -230.0, 40.3, -5.7] {
            let x = delayed(&src, d);
            let g = gcc_phat(&x, &src, 500, 16_000).unwrap();
            assert!((g.lag - d).abs() < 0.2, "lag {} vs {d}", g.lag);
            assert!(g.psr > 50.0, "psr {}", g.psr);
        }
    }

    #[test]
    fn periodic_signal_is_refused_as_ambiguous() {
        // A pure 100 Hz tone: peaks every 160 samples, all as high as each other.
        let x: Vec<f32> = (0..16_000)
            .map(|i| (i as f32 * 2.0 * std::f32::consts::PI / 160.0).sin())
            .collect();
        let e = align_full(&x, &x[40..], 16_000, Some(0.05), "tone.wav")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tone.wav") && e.contains("ambiguous"), "{e}");
    }

    #[test]
    fn clap_alignment_recovers_offset() {
        let rate = 16_000;
        let base = noise(16_000 * 4, 0.002, 2);
        let mut a = base.clone();
        let clap = noise(800, 1.0, 3);
        for (i, c) in clap.iter().enumerate() {
            let env = (-(i as f32) / 150.0).exp();
            a[24_000 + i] += c * env;
        }
        // `b` hears the same 0.4123 s later, with its own noise.
        let d = 0.4123 * rate as f64;
        let mut b = delayed(&a, d);
        for (v, n) in b.iter_mut().zip(noise(a.len(), 0.002, 4)) {
            *v += n;
        }
        let al = align_clap(&a, &b, rate, "test").unwrap();
        assert!((al.offset - 0.4123).abs() < 1e-4, "{}", al.offset);
        assert!((al.clap_reference.unwrap() - 1.5).abs() < 0.01);
        // Pure noise has no clap.
        let e = align_clap(&base, &noise(base.len(), 0.002, 9), rate, "quiet")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no clap"), "{e}");
    }
}
