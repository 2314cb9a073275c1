//! The glasses microphone track: synthetic spoken command words, the sync clap, room noise.
//! WAV input/output and the log-mel front end live in [`ipet_core::audio`] (re-exported here
//! for the generator's callers).
//!
//! Everything here is deterministic from the seeds it is given.
//!
//! # The voice
//!
//! Each word of [`CommandWord`] is a fixed sequence of phone segments (vowels with F1/F2/F3
//! start and end targets, nasals, fricatives, stop closures and bursts, aspiration). A word is
//! rendered by a small Klatt-style formant synthesiser:
//!
//! * a glottal source (KLGLOTT88-like flow pulse, differentiated for lip radiation) at the
//!   speaker's f0, with a per-word intonation contour (rise then fall, a second peak for the
//!   two-word commands), slow flutter, per-period jitter and shimmer and some breath noise;
//! * a cascade of five two-pole resonators (F1..F3 from the phone table, scaled by the
//!   speaker's vocal-tract factor, F4/F5 fixed) that filters the voicing and the aspiration;
//! * a band-pass (RBJ biquad) noise channel for fricatives and stop bursts.
//!
//! Segment targets are smoothed by one-pole filters (coarticulation), the word is faded in and
//! out over 10 ms, scaled to a fixed RMS and placed exactly in its `[start, end]` window.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::f64::consts::PI;

use crate::script::{CommandWord, VoiceEvent};
pub use ipet_core::audio::{log_mel, read_wav_mono, write_wav, MelParams};

/// Sample rate of the glasses microphone track (Hz).
pub const SAMPLE_RATE: u32 = 16_000;

/// RMS every rendered word is scaled to (before its per-utterance loudness, ±3 dB).
pub const SPEECH_RMS: f64 = 0.05;

/// Peak amplitude of the clap transient returned by [`clap`].
pub const CLAP_PEAK: f64 = 0.9;

/// Breath noise grows with f0 as `(f0/120)^BREATH_EXP` (higher voices are breathier).
const BREATH_EXP: f64 = 2.0;
const TAG_SPEAKER: u64 = 0x5bea_3e11_0000_0001;
const TAG_VOICE: u64 = 0x5bea_3e11_0000_0002;
const TAG_DURATION: u64 = 0x5bea_3e11_0000_0003;
const TAG_WORD: u64 = 0x5bea_3e11_0000_0004;
const TAG_NOISE: u64 = 0x5bea_3e11_0000_0005;
const TAG_CLAP: u64 = 0x5bea_3e11_0000_0006;

/// Mixes two 64-bit values into a well-spread seed (splitmix64 finaliser).
fn mix(a: u64, b: u64) -> u64 {
    let mut z = a ^ b.wrapping_add(0x9e37_79b9_7f4a_7c15).rotate_left(17);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

fn word_index(word: CommandWord) -> u64 {
    CommandWord::ALL
        .iter()
        .position(|w| *w == word)
        .unwrap_or(0) as u64
}

// ---------------------------------------------------------------------------------------------
// Speaker
// ---------------------------------------------------------------------------------------------

/// A synthetic speaker (the human wearing the glasses).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Speaker {
    /// Mean fundamental frequency (Hz), 90..260. Values outside 60..400 are clamped.
    pub f0: f64,
    /// Speaking-rate multiplier, 0.8..1.25 (> 1 speaks faster). Clamped to 0.5..2.
    pub rate: f64,
    /// Seed of the speaker's voice quality (vocal-tract length, open quotient, breathiness)
    /// and of their word durations.
    pub seed: u64,
}

impl Speaker {
    /// Draws a speaker from a seed: f0 log-uniform in 90..260 Hz, rate uniform in 0.8..1.25.
    pub fn from_seed(seed: u64) -> Speaker {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, TAG_SPEAKER));
        let (lo, hi) = (90f64.ln(), 260f64.ln());
        let f0 = (lo + rng.random::<f64>() * (hi - lo)).exp();
        let rate = rng.random_range(0.8..1.25);
        Speaker { f0, rate, seed }
    }

    fn f0_clamped(&self) -> f64 {
        if self.f0.is_finite() {
            self.f0.clamp(60.0, 400.0)
        } else {
            150.0
        }
    }

    fn rate_clamped(&self) -> f64 {
        if self.rate.is_finite() {
            self.rate.clamp(0.5, 2.0)
        } else {
            1.0
        }
    }
}

/// Voice quality derived from a speaker.
#[derive(Debug, Clone, Copy)]
struct Voice {
    f0: f64,
    /// Multiplier of every formant frequency (shorter vocal tract -> higher formants).
    formant_scale: f64,
    /// Open quotient of the glottal pulse.
    oq: f64,
    /// Breath-noise level relative to the voicing.
    breath: f64,
}

impl Voice {
    fn of(speaker: &Speaker) -> Voice {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(speaker.seed, TAG_VOICE));
        let f0 = speaker.f0_clamped();
        let formant_scale =
            (f0 / 150.0).powf(0.12) * (1.0 + 0.02 * (2.0 * rng.random::<f64>() - 1.0));
        let oq = 0.55 + 0.1 * rng.random::<f64>();
        let breath = (0.02 + 0.03 * rng.random::<f64>()) * (f0 / 120.0).powf(BREATH_EXP);
        Voice {
            f0,
            formant_scale,
            oq,
            breath,
        }
    }
}

/// Spoken duration of `word` for `speaker` (seconds): a per-word base length divided by the
/// speaking rate, with a ±6 % per-speaker, per-word variation drawn from `speaker.seed`;
/// clamped to 0.25..0.9 s. The two-word commands ("turn around", "good dog") are always longer
/// than any one-word command of the same speaker.
pub fn word_duration(word: CommandWord, speaker: &Speaker) -> f64 {
    let base = match word {
        CommandWord::Sit => 0.36,
        CommandWord::Stay => 0.46,
        CommandWord::Shake => 0.46,
        CommandWord::Turn => 0.68,
        CommandWord::Down => 0.46,
        CommandWord::Jump => 0.42,
        CommandWord::Come => 0.40,
        CommandWord::Fetch => 0.44,
        CommandWord::Good => 0.64,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(mix(mix(speaker.seed, TAG_DURATION), word_index(word)));
    let jitter = 1.0 + 0.06 * (2.0 * rng.random::<f64>() - 1.0);
    (base * jitter / speaker.rate_clamped()).clamp(0.25, 0.9)
}

// ---------------------------------------------------------------------------------------------
// Phone tables
// ---------------------------------------------------------------------------------------------

/// One phone segment of a word.
#[derive(Debug, Clone, Copy)]
struct Seg {
    /// Relative duration.
    w: f64,
    /// Voicing amplitude.
    av: f64,
    /// Aspiration amplitude (noise through the formant cascade).
    ah: f64,
    /// Frication amplitude (band-pass noise).
    af: f64,
    /// Formant targets at the start of the segment (Hz).
    fa: [f64; 3],
    /// Formant targets at the end of the segment (Hz).
    fb: [f64; 3],
    /// Frication band centre and bandwidth (Hz).
    fc: f64,
    fbw: f64,
    /// Nasal murmur (wider F1 bandwidth).
    nasal: f64,
}

/// `amp` = [voicing, aspiration, frication], `band` = [frication centre, bandwidth].
const fn seg(w: f64, amp: [f64; 3], fa: [f64; 3], fb: [f64; 3], band: [f64; 2]) -> Seg {
    Seg {
        w,
        av: amp[0],
        ah: amp[1],
        af: amp[2],
        fa,
        fb,
        fc: band[0],
        fbw: band[1],
        nasal: 0.0,
    }
}
/// Steady vowel.
const fn vow(w: f64, f: [f64; 3]) -> Seg {
    seg(w, [1.0, 0.0, 0.0], f, f, [3000.0, 2000.0])
}
/// Diphthong / formant glide.
const fn glide(w: f64, a: [f64; 3], b: [f64; 3]) -> Seg {
    seg(w, [1.0, 0.0, 0.0], a, b, [3000.0, 2000.0])
}
/// Approximant (r).
const fn appr(w: f64, f: [f64; 3]) -> Seg {
    seg(w, [0.75, 0.0, 0.0], f, f, [3000.0, 2000.0])
}
/// Nasal murmur.
const fn nas(w: f64, f: [f64; 3]) -> Seg {
    let mut s = seg(w, [0.42, 0.0, 0.0], f, f, [3000.0, 2000.0]);
    s.nasal = 1.0;
    s
}
/// Voiceless fricative (or stop burst when short), formants held at `locus`.
const fn fric(w: f64, fc: f64, fbw: f64, af: f64, locus: [f64; 3]) -> Seg {
    seg(w, [0.0, 0.0, af], locus, locus, [fc, fbw])
}
/// Voiced fricative/affricate release.
const fn vfric(w: f64, fc: f64, fbw: f64, af: f64, locus: [f64; 3]) -> Seg {
    seg(w, [0.35, 0.0, af], locus, locus, [fc, fbw])
}
/// Silent stop closure.
const fn clo(w: f64, locus: [f64; 3]) -> Seg {
    seg(w, [0.0, 0.0, 0.0], locus, locus, [3000.0, 2000.0])
}
/// Voiced stop closure (voice bar: weak low-frequency voicing).
const fn vbar(w: f64) -> Seg {
    seg(w, [0.13, 0.0, 0.0], VBAR, VBAR, [3000.0, 2000.0])
}
/// Aspiration after a voiceless stop release.
const fn asp(w: f64, ah: f64, locus: [f64; 3]) -> Seg {
    seg(w, [0.0, ah, 0.0], locus, locus, [3000.0, 2000.0])
}

// Vowel formants (adult, Hz): F1, F2, F3.
const IH: [f64; 3] = [400.0, 1900.0, 2550.0];
const EY_A: [f64; 3] = [480.0, 2050.0, 2650.0];
const EY_B: [f64; 3] = [350.0, 2250.0, 2850.0];
const AW_A: [f64; 3] = [820.0, 1650.0, 2550.0];
const AW_B: [f64; 3] = [430.0, 950.0, 2300.0];
const AH: [f64; 3] = [640.0, 1190.0, 2390.0];
const EH: [f64; 3] = [580.0, 1800.0, 2500.0];
const ER: [f64; 3] = [470.0, 1350.0, 1650.0];
const AX: [f64; 3] = [520.0, 1450.0, 2450.0];
const UH: [f64; 3] = [450.0, 1050.0, 2250.0];
const AO: [f64; 3] = [600.0, 900.0, 2450.0];
const R: [f64; 3] = [350.0, 1100.0, 1550.0];
// Nasal murmurs.
const N: [f64; 3] = [270.0, 1700.0, 2600.0];
const M: [f64; 3] = [260.0, 1000.0, 2200.0];
// Consonant loci (formants the neighbouring vowels move from/to).
const ALV: [f64; 3] = [300.0, 1800.0, 2650.0];
const VEL_F: [f64; 3] = [300.0, 2200.0, 2600.0];
const VEL_B: [f64; 3] = [300.0, 1300.0, 2100.0];
const LAB: [f64; 3] = [250.0, 850.0, 2200.0];
const PAL: [f64; 3] = [300.0, 2000.0, 2700.0];
const VBAR: [f64; 3] = [220.0, 1000.0, 2300.0];

/// The phone sequence of each word.
fn phones(word: CommandWord) -> &'static [Seg] {
    const SIT: &[Seg] = &[
        fric(0.30, 6000.0, 2500.0, 0.7, ALV),
        vow(0.42, IH),
        clo(0.14, ALV),
        fric(0.04, 4200.0, 3000.0, 0.9, ALV),
        asp(0.10, 0.25, ALV),
    ];
    const STAY: &[Seg] = &[
        fric(0.26, 6000.0, 2500.0, 0.7, ALV),
        clo(0.06, ALV),
        fric(0.03, 4200.0, 3000.0, 0.8, ALV),
        asp(0.04, 0.2, ALV),
        glide(0.63, EY_A, EY_B),
    ];
    const SHAKE: &[Seg] = &[
        fric(0.26, 2700.0, 1400.0, 0.75, PAL),
        glide(0.46, EY_A, EY_B),
        clo(0.12, VEL_F),
        fric(0.05, 2400.0, 1000.0, 0.9, VEL_F),
        asp(0.11, 0.25, VEL_F),
    ];
    const TURN: &[Seg] = &[
        clo(0.03, ALV),
        fric(0.03, 4200.0, 3000.0, 0.8, ALV),
        asp(0.05, 0.3, ER),
        vow(0.20, ER),
        nas(0.09, N),
        vow(0.09, AX),
        appr(0.09, R),
        glide(0.25, AW_A, AW_B),
        nas(0.10, N),
        vbar(0.03),
        fric(0.02, 3600.0, 2500.0, 0.3, ALV),
    ];
    const DOWN: &[Seg] = &[
        vbar(0.05),
        fric(0.03, 3600.0, 2500.0, 0.5, ALV),
        glide(0.62, AW_A, AW_B),
        nas(0.30, N),
    ];
    const JUMP: &[Seg] = &[
        vbar(0.06),
        fric(0.02, 3600.0, 2500.0, 0.5, PAL),
        vfric(0.08, 2700.0, 1400.0, 0.35, PAL),
        vow(0.44, AH),
        nas(0.22, M),
        clo(0.10, LAB),
        fric(0.03, 1200.0, 3000.0, 0.4, LAB),
        asp(0.05, 0.15, LAB),
    ];
    const COME: &[Seg] = &[
        clo(0.04, VEL_B),
        fric(0.04, 1700.0, 900.0, 0.9, VEL_B),
        asp(0.10, 0.35, VEL_B),
        vow(0.50, AH),
        nas(0.32, M),
    ];
    const FETCH: &[Seg] = &[
        fric(0.18, 4000.0, 6000.0, 0.15, LAB),
        vow(0.40, EH),
        clo(0.10, PAL),
        fric(0.03, 4200.0, 3000.0, 0.8, PAL),
        fric(0.29, 2700.0, 1400.0, 0.75, PAL),
    ];
    const GOOD: &[Seg] = &[
        vbar(0.05),
        fric(0.03, 1800.0, 900.0, 0.5, VEL_B),
        vow(0.24, UH),
        vbar(0.08),
        fric(0.02, 3600.0, 2500.0, 0.4, ALV),
        vow(0.36, AO),
        vbar(0.06),
        fric(0.03, 1800.0, 900.0, 0.5, VEL_B),
        asp(0.03, 0.1, VEL_B),
    ];
    match word {
        CommandWord::Sit => SIT,
        CommandWord::Stay => STAY,
        CommandWord::Shake => SHAKE,
        CommandWord::Turn => TURN,
        CommandWord::Down => DOWN,
        CommandWord::Jump => JUMP,
        CommandWord::Come => COME,
        CommandWord::Fetch => FETCH,
        CommandWord::Good => GOOD,
    }
}

// ---------------------------------------------------------------------------------------------
// Filters
// ---------------------------------------------------------------------------------------------

/// Klatt two-pole resonator with unity gain at DC; coefficients may change every sample.
#[derive(Debug, Clone, Copy, Default)]
struct Resonator {
    y1: f64,
    y2: f64,
}

impl Resonator {
    fn step(&mut self, x: f64, f: f64, bw: f64, sr: f64) -> f64 {
        let t = 1.0 / sr;
        let f = f.clamp(50.0, 0.45 * sr);
        let c = -(-2.0 * PI * bw * t).exp();
        let b = 2.0 * (-PI * bw * t).exp() * (2.0 * PI * f * t).cos();
        let a = 1.0 - b - c;
        let y = a * x + b * self.y1 + c * self.y2;
        self.y2 = self.y1;
        self.y1 = y;
        y
    }
}

/// RBJ band-pass biquad (0 dB peak gain); coefficients may change every sample.
#[derive(Debug, Clone, Copy, Default)]
struct BandPass {
    x1: f64,
    x2: f64,
    y1: f64,
    y2: f64,
}

impl BandPass {
    fn step(&mut self, x: f64, fc: f64, bw: f64, sr: f64) -> f64 {
        let fc = fc.clamp(50.0, 0.45 * sr);
        let q = (fc / bw.max(1.0)).max(0.3);
        let w0 = 2.0 * PI * fc / sr;
        let alpha = w0.sin() / (2.0 * q);
        let a0 = 1.0 + alpha;
        let y =
            (alpha * x - alpha * self.x2 + 2.0 * w0.cos() * self.y1 - (1.0 - alpha) * self.y2) / a0;
        self.x2 = self.x1;
        self.x1 = x;
        self.y2 = self.y1;
        self.y1 = y;
        y
    }
}

/// Corner of the glasses microphone's low-frequency roll-off (Hz; 4th order, two biquads).
const MIC_HIGHPASS_HZ: f64 = 140.0;

/// Second-order Butterworth high-pass (RBJ biquad, Q = 1/sqrt 2): the microphone roll-off.
#[derive(Debug, Clone, Copy)]
struct HighPass {
    b: [f64; 3],
    a: [f64; 2],
    x: [f64; 2],
    y: [f64; 2],
}

impl HighPass {
    fn new(fc: f64, sr: f64) -> HighPass {
        let w0 = 2.0 * PI * fc / sr;
        let alpha = w0.sin() / (2.0 * std::f64::consts::FRAC_1_SQRT_2);
        let cw = w0.cos();
        let a0 = 1.0 + alpha;
        HighPass {
            b: [
                (1.0 + cw) / 2.0 / a0,
                -(1.0 + cw) / a0,
                (1.0 + cw) / 2.0 / a0,
            ],
            a: [-2.0 * cw / a0, (1.0 - alpha) / a0],
            x: [0.0; 2],
            y: [0.0; 2],
        }
    }

    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1]
            - self.a[0] * self.y[0]
            - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// One-pole smoother coefficient for time constant `tau` seconds.
fn smooth_coef(tau: f64, sr: f64) -> f64 {
    1.0 - (-1.0 / (tau * sr)).exp()
}

fn rms(x: &[f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

fn normalize(x: &mut [f64]) {
    let r = rms(x);
    if r > 1e-12 {
        for v in x.iter_mut() {
            *v /= r;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Word rendering
// ---------------------------------------------------------------------------------------------

/// Renders `word` spoken by `speaker` into exactly `len` samples at [`SAMPLE_RATE`]: the
/// word's phone sequence is stretched to fill the buffer, 10 ms raised-cosine fades (shorter
/// for buffers under 40 ms) make the first and last samples zero, and the result has RMS
/// [`SPEECH_RMS`]. `seed` draws the utterance's intonation, jitter and noise.
pub fn render_word(word: CommandWord, speaker: &Speaker, len: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, TAG_WORD));
    render(word, &Voice::of(speaker), len, &mut rng)
        .into_iter()
        .map(|v| v as f32)
        .collect()
}

/// Renders one word (RMS [`SPEECH_RMS`]) into `len` samples.
fn render(word: CommandWord, voice: &Voice, len: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    if len < 2 {
        return vec![0.0; len];
    }
    let sr = f64::from(SAMPLE_RATE);
    let segs = phones(word);
    let total: f64 = segs.iter().map(|s| s.w).sum();
    // Segment boundaries in samples.
    let mut bounds = Vec::with_capacity(segs.len() + 1);
    let mut cum = 0.0;
    bounds.push(0usize);
    for s in segs {
        cum += s.w;
        bounds.push(((cum / total) * len as f64).round() as usize);
    }
    if let Some(last) = bounds.last_mut() {
        *last = len;
    }

    // Utterance prosody.
    let two_words = matches!(word, CommandWord::Turn | CommandWord::Good);
    let rise = 0.12 + 0.12 * rng.random::<f64>();
    let peak = 0.2 + 0.2 * rng.random::<f64>();
    let fall = 0.22 + 0.12 * rng.random::<f64>();
    let ph1 = rng.random::<f64>() * 2.0 * PI;
    let ph2 = rng.random::<f64>() * 2.0 * PI;
    let contour = |u: f64, t: f64| {
        let mut c = 1.0 + rise * (-((u - peak) / 0.18).powi(2)).exp() - fall * u;
        if two_words {
            c += 0.6 * rise * (-((u - 0.72) / 0.12).powi(2)).exp();
        }
        c * (1.0
            + 0.005 * (2.0 * PI * 4.3 * t + ph1).sin()
            + 0.004 * (2.0 * PI * 6.7 * t + ph2).sin())
    };

    let k_formant = smooth_coef(0.012, sr);
    let k_voice = smooth_coef(0.006, sr);
    let k_noise = smooth_coef(0.002, sr);
    let k_fc = smooth_coef(0.004, sr);
    let fs = voice.formant_scale;

    let first = segs.first().copied().unwrap_or(vow(1.0, AX));
    let mut f = [first.fa[0] * fs, first.fa[1] * fs, first.fa[2] * fs];
    let (mut av, mut ah, mut af) = (first.av, first.ah, first.af);
    let (mut fc, mut fbw, mut nasal) = (first.fc, first.fbw, first.nasal);

    let mut voiced = vec![0.0; len];
    let mut aspir = vec![0.0; len];
    let mut frica = vec![0.0; len];
    let mut amp_v = vec![0.0; len];
    let mut amp_h = vec![0.0; len];
    let mut amp_f = vec![0.0; len];

    let mut casc_v = [Resonator::default(); 5];
    let mut casc_h = [Resonator::default(); 5];
    let mut bp = BandPass::default();

    // Glottal source state.
    let mut phase = 0.0f64;
    let mut jitter = 1.0;
    let mut shimmer = 1.0;
    let mut prev_flow = 0.0;
    let mut k = 0usize;
    for n in 0..len {
        while k + 1 < segs.len() && n >= bounds[k + 1] {
            k += 1;
        }
        let s = &segs[k];
        let span = (bounds[k + 1].saturating_sub(bounds[k])).max(1) as f64;
        let frac = ((n - bounds[k].min(n)) as f64 / span).clamp(0.0, 1.0);
        for (i, fi) in f.iter_mut().enumerate() {
            let target = (s.fa[i] + (s.fb[i] - s.fa[i]) * frac) * fs;
            *fi += k_formant * (target - *fi);
        }
        av += k_voice * (s.av - av);
        ah += k_noise * (s.ah - ah);
        af += k_noise * (s.af - af);
        fc += k_fc * (s.fc * fs.sqrt() - fc);
        fbw += k_fc * (s.fbw - fbw);
        nasal += k_voice * (s.nasal - nasal);

        // Source.
        let u = n as f64 / (len - 1) as f64;
        let t = n as f64 / sr;
        let f0 = voice.f0 * contour(u, t) * jitter;
        phase += f0 / sr;
        if phase >= 1.0 {
            phase -= phase.floor();
            jitter = 1.0 + 0.01 * gauss(rng);
            shimmer = 1.0 + 0.04 * gauss(rng);
        }
        let flow = if phase < voice.oq {
            let x = phase / voice.oq;
            6.75 * x * x * (1.0 - x) * shimmer
        } else {
            0.0
        };
        let open = if phase < voice.oq { 1.0 } else { 0.3 };
        let dflow = (flow - prev_flow) * sr / (voice.f0 * 20.0);
        prev_flow = flow;
        let source = dflow + voice.breath * open * gauss(rng);

        let b1 = 60.0 + 90.0 * nasal;
        let bws = [b1, 80.0, 120.0, 200.0, 250.0];
        let fr = [f[0], f[1], f[2], 3400.0 * fs, 4300.0 * fs];
        let mut y = source;
        for (i, r) in casc_v.iter_mut().enumerate() {
            y = r.step(y, fr[i], bws[i], sr);
        }
        voiced[n] = y;
        let mut z = gauss(rng);
        for (i, r) in casc_h.iter_mut().enumerate() {
            z = r.step(z, fr[i], bws[i] * 1.5, sr);
        }
        aspir[n] = z;
        frica[n] = bp.step(gauss(rng), fc, fbw, sr);
        amp_v[n] = av;
        amp_h[n] = ah;
        amp_f[n] = af;
    }
    normalize(&mut voiced);
    normalize(&mut aspir);
    normalize(&mut frica);

    let fade = ((0.010 * sr) as usize).min(len / 4).max(1);
    let mut mic = [HighPass::new(MIC_HIGHPASS_HZ, sr); 2];
    let mut out: Vec<f64> = (0..len)
        .map(|n| {
            let x = voiced[n] * amp_v[n] + aspir[n] * amp_h[n] + frica[n] * amp_f[n];
            let x = mic[0].step(x);
            let x = mic[1].step(x);
            let e_in = if n < fade {
                0.5 - 0.5 * (PI * n as f64 / fade as f64).cos()
            } else {
                1.0
            };
            let m = len - 1 - n;
            let e_out = if m < fade {
                0.5 - 0.5 * (PI * m as f64 / fade as f64).cos()
            } else {
                1.0
            };
            x * e_in * e_out
        })
        .collect();
    let r = rms(&out);
    if r > 1e-12 {
        for v in out.iter_mut() {
            *v *= SPEECH_RMS / r;
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Track
// ---------------------------------------------------------------------------------------------

/// Inclusive sample range of `[start, end]` inside a track of `n` samples.
fn window(start: f64, end: f64, n: usize) -> Option<(usize, usize)> {
    if !(start.is_finite() && end.is_finite()) || end <= start || n == 0 {
        return None;
    }
    let sr = f64::from(SAMPLE_RATE);
    let i0 = (start * sr).ceil().max(0.0);
    let i1 = (end * sr).floor().min((n - 1) as f64);
    if i1 < i0 + 1.0 {
        return None;
    }
    Some((i0 as usize, i1 as usize))
}

/// Synthesizes the glasses microphone track at [`SAMPLE_RATE`]:
/// `round(duration * SAMPLE_RATE)` samples (none for a non-finite or negative duration).
///
/// * Every [`VoiceEvent`] is rendered with [`render_word`]'s synthesiser into exactly the
///   samples `ceil(start*SR) ..= floor(end*SR)` (clipped to the track), at RMS [`SPEECH_RMS`]
///   times a ±3 dB per-utterance loudness.
/// * The [`clap`] transient starts at sample `round(clap_time * SR)` (no clap if `clap_time`
///   is not finite; the part outside the track is dropped).
/// * Background noise (pink noise plus 50 or 60 Hz mains hum with two harmonics) covers the
///   whole track at RMS `speech_rms * 10^(-snr_db/20)`, where `speech_rms` is the RMS of the
///   speech over the samples inside word windows ([`SPEECH_RMS`] when there are none). A NaN
///   `snr_db` means no noise.
///
/// The mix is clamped to [-1, 1]. Deterministic from `seed` and `speaker`.
pub fn synthesize(
    duration: f64,
    clap_time: f64,
    voice: &[VoiceEvent],
    speaker: &Speaker,
    snr_db: f64,
    seed: u64,
) -> Vec<f32> {
    let sr = f64::from(SAMPLE_RATE);
    let n = if duration.is_finite() && duration > 0.0 {
        (duration * sr).round() as usize
    } else {
        0
    };
    let traits = Voice::of(speaker);
    let mut track = vec![0.0f64; n];
    let mut inside = vec![false; n];
    for (k, ev) in voice.iter().enumerate() {
        let Some((i0, i1)) = window(ev.start, ev.end, n) else {
            continue;
        };
        let mut rng = ChaCha8Rng::seed_from_u64(mix(mix(seed, TAG_WORD), k as u64));
        let gain = 10f64.powf((1.2 * gauss(&mut rng)).clamp(-3.0, 3.0) / 20.0);
        let w = render(ev.word, &traits, i1 - i0 + 1, &mut rng);
        for (j, v) in w.iter().enumerate() {
            track[i0 + j] += gain * v;
            inside[i0 + j] = true;
        }
    }
    let (sum, count) = track
        .iter()
        .zip(&inside)
        .filter(|(_, &m)| m)
        .fold((0.0, 0usize), |(s, c), (v, _)| (s + v * v, c + 1));
    let speech_rms = if count > 0 && sum > 0.0 {
        (sum / count as f64).sqrt()
    } else {
        SPEECH_RMS
    };

    if clap_time.is_finite() {
        let onset = (clap_time * sr).round();
        let c = clap(mix(seed, TAG_CLAP));
        for (j, v) in c.iter().enumerate() {
            let i = onset + j as f64;
            if i >= 0.0 && i < n as f64 {
                track[i as usize] += f64::from(*v);
            }
        }
    }

    let noise_rms = if snr_db.is_nan() {
        0.0
    } else {
        speech_rms * 10f64.powf(-snr_db / 20.0)
    };
    if noise_rms > 0.0 && n > 0 {
        let noise = background(n, mix(seed, TAG_NOISE));
        for (t, z) in track.iter_mut().zip(&noise) {
            *t += noise_rms * z;
        }
    }
    track
        .into_iter()
        .map(|v| v.clamp(-1.0, 1.0) as f32)
        .collect()
}

/// Unit-RMS background noise: pink noise (Paul Kellet's filter) plus mains hum.
fn background(n: usize, seed: u64) -> Vec<f64> {
    let sr = f64::from(SAMPLE_RATE);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mains = if rng.random::<bool>() { 50.0 } else { 60.0 };
    let ph: [f64; 3] = [
        rng.random::<f64>() * 2.0 * PI,
        rng.random::<f64>() * 2.0 * PI,
        rng.random::<f64>() * 2.0 * PI,
    ];
    let mut b = [0.0f64; 7];
    let mut pink: Vec<f64> = (0..n)
        .map(|_| {
            let w = gauss(&mut rng);
            b[0] = 0.99886 * b[0] + w * 0.0555179;
            b[1] = 0.99332 * b[1] + w * 0.0750759;
            b[2] = 0.96900 * b[2] + w * 0.1538520;
            b[3] = 0.86650 * b[3] + w * 0.3104856;
            b[4] = 0.55000 * b[4] + w * 0.5329522;
            b[5] = -0.7616 * b[5] - w * 0.0168980;
            let p = b[0] + b[1] + b[2] + b[3] + b[4] + b[5] + b[6] + w * 0.5362;
            b[6] = w * 0.115926;
            p
        })
        .collect();
    normalize(&mut pink);
    // Hum RMS ~0.35 relative to the pink noise.
    let hum_gain = 0.35 / ((1.0f64 + 0.25 + 0.09) / 2.0).sqrt();
    for (i, p) in pink.iter_mut().enumerate() {
        let t = i as f64 / sr;
        let w = 2.0 * PI * mains * t;
        *p += hum_gain
            * ((w + ph[0]).sin() + 0.5 * (2.0 * w + ph[1]).sin() + 0.3 * (3.0 * w + ph[2]).sin());
    }
    normalize(&mut pink);
    pink
}

/// The hand-clap transient at [`SAMPLE_RATE`], 0.3 s long, peak [`CLAP_PEAK`]: sample 0 is the
/// onset (an initial pressure spike plus band-passed noise reaching full level within 0.25 ms),
/// the noise decays exponentially (time constant 8..12 ms, so it lasts ~35-55 ms), and it is
/// convolved with a small-room response (a few early reflections within 25 ms and a diffuse
/// tail decaying with a 40 ms time constant). Deterministic from `seed`.
pub fn clap(seed: u64) -> Vec<f32> {
    let sr = f64::from(SAMPLE_RATE);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let len = (0.3 * sr) as usize;
    let tau = rng.random_range(0.008..0.012) * sr;
    let fc = rng.random_range(1200.0..2400.0);
    let dlen = (8.0 * tau) as usize;

    // Direct sound.
    let mut bp = BandPass::default();
    let white: Vec<f64> = (0..dlen + 64).map(|_| gauss(&mut rng)).collect();
    // Let the band-pass settle on the first 64 samples so that the onset stays sharp.
    let mut band: Vec<f64> = white
        .iter()
        .map(|&w| bp.step(w, fc, fc / 0.8, sr))
        .collect();
    let band = band.split_off(64);
    let band_rms = rms(&band).max(1e-12);
    let direct: Vec<f64> = (0..dlen)
        .map(|n| {
            let x = n as f64;
            let env = ((x + 1.0) / 4.0).min(1.0) * (-x / tau).exp();
            let noise = 0.65 * band[n] / band_rms + 0.35 * white[64 + n];
            let spike = 1.5 * (-x / 3.0).exp();
            env * noise + spike
        })
        .collect();

    // Room impulse response.
    let mut ir = vec![0.0f64; len];
    ir[0] = 1.0;
    for _ in 0..6 {
        let d = (rng.random_range(0.0025..0.022) * sr) as usize;
        let g = rng.random_range(0.12..0.3) * if rng.random::<bool>() { 1.0 } else { -1.0 };
        if d < len {
            ir[d] += g;
        }
    }
    let tail_start = (0.008 * sr) as usize;
    for (i, v) in ir.iter_mut().enumerate().skip(tail_start) {
        let t = (i - tail_start) as f64 / sr;
        let fade_in = (t / 0.005).min(1.0);
        *v += 0.03 * fade_in * (-t / 0.04).exp() * gauss(&mut rng);
    }

    let mut out = vec![0.0f64; len];
    for (i, d) in direct.iter().enumerate() {
        for (o, h) in out[i..].iter_mut().zip(&ir) {
            *o += d * h;
        }
    }
    let peak = out.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
    out.iter().map(|v| (v * CLAP_PEAK / peak) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sr() -> f64 {
        f64::from(SAMPLE_RATE)
    }

    fn ev(word: CommandWord, start: f64, end: f64) -> VoiceEvent {
        VoiceEvent { word, start, end }
    }

    fn energy(x: &[f32]) -> f64 {
        if x.is_empty() {
            return 0.0;
        }
        x.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>() / x.len() as f64
    }

    fn test_speaker() -> Speaker {
        Speaker {
            f0: 130.0,
            rate: 1.0,
            seed: 11,
        }
    }

    fn events() -> Vec<VoiceEvent> {
        let s = test_speaker();
        let mut t = 0.3;
        let mut out = Vec::new();
        for w in [
            CommandWord::Come,
            CommandWord::Sit,
            CommandWord::Stay,
            CommandWord::Good,
            CommandWord::Turn,
        ] {
            let d = word_duration(w, &s);
            out.push(ev(w, t, t + d));
            t += d + if out.len() == 1 { 1.7 } else { 0.7 };
        }
        out
    }

    #[test]
    fn audio_length_is_exact() {
        let s = test_speaker();
        for d in [0.0, 0.5, 1.23456, 3.00003, 7.1] {
            let x = synthesize(d, 0.2, &[], &s, 20.0, 1);
            assert_eq!(x.len(), (d * sr()).round() as usize, "duration {d}");
        }
        assert!(synthesize(-1.0, 0.0, &[], &s, 20.0, 1).is_empty());
        assert!(synthesize(f64::NAN, 0.0, &[], &s, 20.0, 1).is_empty());
    }

    #[test]
    fn audio_word_durations() {
        for seed in 0..50 {
            let s = Speaker::from_seed(seed);
            assert!((90.0..=260.0).contains(&s.f0) && (0.8..=1.25).contains(&s.rate));
            let single = CommandWord::ALL
                .iter()
                .filter(|w| !matches!(w, CommandWord::Turn | CommandWord::Good))
                .map(|&w| word_duration(w, &s))
                .fold(0.0f64, f64::max);
            for w in CommandWord::ALL {
                let d = word_duration(w, &s);
                assert!((0.25..=0.9).contains(&d), "{w:?} {d}");
                assert_eq!(d, word_duration(w, &s));
            }
            assert!(word_duration(CommandWord::Turn, &s) > single);
            assert!(word_duration(CommandWord::Good, &s) > single);
        }
    }

    #[test]
    fn audio_words_rendered_only_inside_their_windows() {
        let s = test_speaker();
        let evs = events();
        let x = synthesize(6.5, f64::NAN, &evs, &s, f64::NAN, 3);
        let mut inside = vec![false; x.len()];
        for e in &evs {
            let (i0, i1) = window(e.start, e.end, x.len()).unwrap();
            assert!(i0 as f64 >= e.start * sr() && i1 as f64 <= e.end * sr());
            for v in &mut inside[i0..=i1] {
                *v = true;
            }
            assert!(
                energy(&x[i0..=i1]) > 0.3 * SPEECH_RMS * SPEECH_RMS,
                "{:?}",
                e.word
            );
        }
        for (i, v) in x.iter().enumerate() {
            if !inside[i] {
                assert_eq!(*v, 0.0, "sample {i} outside every word is not silent");
            }
        }
    }

    #[test]
    fn audio_word_energy_dominates_noise_at_20db() {
        let s = test_speaker();
        let evs = events();
        let clap_time = 1.2;
        let x = synthesize(6.5, clap_time, &evs, &s, 20.0, 5);
        let win = (0.2 * sr()) as usize;
        let mut quiet = Vec::new();
        let mut i = 0;
        while i + win <= x.len() {
            let (t0, t1) = (i as f64 / sr(), (i + win) as f64 / sr());
            let near_word = evs.iter().any(|e| t1 > e.start - 0.02 && t0 < e.end + 0.02);
            let near_clap = t1 > clap_time - 0.02 && t0 < clap_time + 0.35;
            if !near_word && !near_clap {
                quiet.push(energy(&x[i..i + win]));
            }
            i += win / 2;
        }
        assert!(quiet.len() >= 5, "only {} quiet windows", quiet.len());
        let worst_quiet = quiet.iter().cloned().fold(0.0f64, f64::max);
        for e in &evs {
            let (i0, i1) = window(e.start, e.end, x.len()).unwrap();
            let ratio = energy(&x[i0..=i1]) / worst_quiet;
            eprintln!("{:?}: word/quiet energy ratio {ratio:.1}", e.word);
            assert!(
                ratio > 10.0,
                "{:?}: word/quiet energy ratio {ratio:.1}",
                e.word
            );
        }
    }

    #[test]
    fn audio_clap_onset_detectable_and_loud() {
        let s = test_speaker();
        let evs = events();
        for (seed, clap_time) in [(1u64, 1.2345), (2, 1.0), (3, 1.41)] {
            let x = synthesize(6.5, clap_time, &evs, &s, 20.0, seed);
            // Energy-jump detector: 8-sample forward energy vs the preceding 30 ms.
            let e: Vec<f64> = x.iter().map(|&v| f64::from(v) * f64::from(v)).collect();
            let mut cum = vec![0.0; e.len() + 1];
            for (i, v) in e.iter().enumerate() {
                cum[i + 1] = cum[i] + v;
            }
            let fwd = |i: usize| (cum[(i + 8).min(e.len())] - cum[i]) / 8.0;
            let max_fwd = (0..e.len()).map(fwd).fold(0.0f64, f64::max);
            let detected = (480..e.len())
                .find(|&i| {
                    let back = (cum[i] - cum[i - 480]) / 480.0;
                    let f = fwd(i);
                    f > 0.2 * max_fwd && f > 50.0 * back
                })
                .unwrap();
            let expected = (clap_time * sr()).round() as i64;
            let err = detected as i64 - expected;
            eprintln!("clap at {clap_time} s detected {err} samples off");
            assert!(err.abs() <= 16, "clap detected {err} samples off");

            // Louder than speech.
            let speech = synthesize(6.5, f64::NAN, &evs, &s, f64::NAN, seed);
            let speech_peak = speech.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let c = clap(seed);
            let clap_peak = c.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(
                clap_peak > 1.5 * speech_peak,
                "{clap_peak} vs {speech_peak}"
            );
            let clap_rms = energy(&c[..(0.03 * sr()) as usize]).sqrt();
            assert!(clap_rms > 1.5 * SPEECH_RMS, "clap rms {clap_rms}");
            let max_e16 = |x: &[f32]| x.windows(16).step_by(4).map(energy).fold(0.0f64, f64::max);
            let (ce, se) = (max_e16(&c), max_e16(&speech));
            assert!(ce > 4.0 * se, "clap 1 ms energy {ce} vs speech {se}");
        }
    }

    #[test]
    fn audio_clap_shape() {
        let c = clap(7);
        assert_eq!(c.len(), (0.3 * sr()) as usize);
        let peak = c.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!((f64::from(peak) - CLAP_PEAK).abs() < 1e-6);
        let peak_at = c.iter().position(|v| v.abs() == peak).unwrap();
        assert!(peak_at < 16, "peak {peak_at} samples after onset");
        assert!(c[0].abs() > 0.3 * peak, "onset sample {}", c[0]);
        let ms = |a: f64, b: f64| energy(&c[(a * sr()) as usize..(b * sr()) as usize]);
        // Decays: the 60-80 ms window is far below the first 10 ms, but the tail is not zero.
        assert!(ms(0.0, 0.01) > 30.0 * ms(0.06, 0.08));
        assert!(ms(0.1, 0.15) > 0.0);
    }

    #[test]
    fn audio_is_deterministic() {
        let s = test_speaker();
        let evs = events();
        let a = synthesize(6.5, 1.2, &evs, &s, 20.0, 42);
        let b = synthesize(6.5, 1.2, &evs, &s, 20.0, 42);
        let c = synthesize(6.5, 1.2, &evs, &s, 20.0, 43);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(clap(9), clap(9));
        assert_eq!(
            render_word(CommandWord::Sit, &s, 5000, 1),
            render_word(CommandWord::Sit, &s, 5000, 1)
        );
    }

    /// Mean log-mel vector of a word rendered alone (40 dB SNR room noise), over the frames
    /// whose centre lies inside the word.
    fn word_signature(word: CommandWord, speaker: &Speaker, seed: u64) -> Vec<f64> {
        let d = word_duration(word, speaker);
        let (start, end) = (0.2, 0.2 + d);
        let x = synthesize(
            end + 0.2,
            f64::NAN,
            &[ev(word, start, end)],
            speaker,
            25.0,
            seed,
        );
        let p = MelParams::default();
        let lm = log_mel(&x, SAMPLE_RATE, &p);
        let frames: Vec<usize> = (0..lm.nrows())
            .filter(|&i| {
                let t = (i * p.hop) as f64 / sr();
                t >= start + 0.02 && t <= end - 0.02
            })
            .collect();
        (0..p.n_mels)
            .map(|m| {
                frames.iter().map(|&i| f64::from(lm[[i, m]])).sum::<f64>() / frames.len() as f64
            })
            .collect()
    }

    fn dist(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt()
    }

    /// Different words of one speaker vs the same word of two speakers whose f0 differ by 30 %.
    /// For each word pair (i, j): ratio = d(word i, word j | speaker a) / max(d(word i | a, b),
    /// d(word j | a, b)), Euclidean distances between mean log-mel vectors.
    #[test]
    fn audio_words_distinguishable_by_spectrum() {
        let words = CommandWord::ALL;
        // (f0 a, f0 b = 1.3 f0 a, seeds, min pairs with ratio > 1.25, min median ratio)
        let cases = [
            (120.0, 156.0, 101u64, 202u64, 34usize, 5.0),
            (100.0, 130.0, 5, 6, 34, 4.5),
            (180.0, 234.0, 7, 8, 26, 2.5),
        ];
        for (fa, fb, seed_a, seed_b, min_good, min_median) in cases {
            let a = Speaker {
                f0: fa,
                rate: 1.0,
                seed: seed_a,
            };
            let b = Speaker {
                f0: fb,
                rate: 1.0,
                seed: seed_b,
            };
            let sa: Vec<Vec<f64>> = words.iter().map(|&w| word_signature(w, &a, 1)).collect();
            let sb: Vec<Vec<f64>> = words.iter().map(|&w| word_signature(w, &b, 1)).collect();
            let same: Vec<f64> = (0..words.len()).map(|i| dist(&sa[i], &sb[i])).collect();
            let mut ratios = Vec::new();
            for i in 0..words.len() {
                for j in i + 1..words.len() {
                    let ratio = dist(&sa[i], &sa[j]) / same[i].max(same[j]);
                    ratios.push((ratio, words[i], words[j]));
                }
            }
            ratios.sort_by(|x, y| x.0.partial_cmp(&y.0).unwrap());
            let good = ratios.iter().filter(|r| r.0 > 1.25).count();
            let median = ratios[ratios.len() / 2].0;
            eprintln!(
                "f0 {fa}/{fb}: {good}/{} pairs > 1.25x, median {median:.2}, lowest {:?}",
                ratios.len(),
                &ratios[..3]
            );
            assert!(
                good >= min_good,
                "f0 {fa}/{fb}: only {good}/36 word pairs are 1.25x farther apart than the same word across speakers"
            );
            assert!(
                median > min_median,
                "f0 {fa}/{fb}: median ratio {median:.2}"
            );
        }
    }
}
