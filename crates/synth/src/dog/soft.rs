//! The dog's non-rigidity: keypoints are soft landmarks on a flexing body, not the joints of a
//! rigid tree (what real AnimalPose dogs look like in motion capture).
//!
//! The simulation ([`super::simulate_dog`]) first places the rigid skeleton of the module
//! documentation ("Body"); [`Softness`] then bends and slides it, every mechanism driven by what
//! the dog is doing plus slow random processes:
//!
//! - **Neck flexion.** The neck's base point (the Throat landmark and the head's hinge) moves
//!   along the Withers → Throat direction by `neck_flex · n(t)` of its rest distance, with
//!   `n = tanh(−head_pitch / 0.5 + 1.2 · z_neck(t))` in (−1, 1): a lowered head stretches the
//!   neck, a raised one shortens it, `z_neck` (unit variance, [`Softness::slow_tau_s`]) varies
//!   it on its own.
//! - **Throat drop.** The Throat landmark (not the head) moves along the torso's down axis by
//!   `throat_drop · h · clamp(−head_pitch / 0.6, −1, 1)`: the throat sinks as the head goes
//!   down.
//! - **Spine flexion.** TailBase moves along the Withers → TailBase direction by
//!   `spine_flex · s(t)` of the rest back length, `s = tanh(g · sin 2πφ − 1.5 · sit + z_spine(t))`
//!   (`φ` the gait phase, `g` the gallop weight `v / (v + 0.5 m/s)` in a gallop, 0 otherwise):
//!   the back flexes and extends with every gallop stride and curls when sitting. The hind legs
//!   hang from the moved TailBase.
//! - **Shoulder-blade sliding.** The top of each front leg (the point its IK chain starts from)
//!   moves by `scapula_slide · h · p` along the torso's forward axis and `0.5 · scapula_slide ·
//!   h · p` along its up axis, with `p = clamp(protraction / 0.35, −1, 1)` and protraction =
//!   (paw − leg top) · forward over the leg's length: the shoulder follows the limb forward and
//!   up as it reaches. The hind legs' tops slide the same way by `hip_slide`. The Withers
//!   landmark (the top of the shoulder blades) moves forward by `withers_slide · h` times the
//!   mean `p` of the two front legs.
//! - **Soft landmarks.** Every keypoint but the paws gets an offset in the torso frame, per axis
//!   `amplitude · h · z(t)` with `z` a unit-variance smooth random process
//!   ([`Softness::landmark_tau_s`]): `landmark_torso` for Withers, TailBase and Throat,
//!   `landmark_ear` for the ear bases, `landmark_head` for eyes and nose, `landmark_knee` for
//!   the knees and `landmark_distal` for the elbows. Paws stay exact (a planted paw does not
//!   slide).
//!
//! The distal limb segments (knee → elbow → paw) keep their lengths up to the small knee and
//! elbow offsets: they are near-rigid, as real forearms and shanks are. What the defaults give
//! (the spread of each bone's length over a clip, measured by the `nonrigid` tests of this crate
//! and stated in `docs/FORMATS.md`): Throat–Withers changes by up to ~20 %, Throat–front knee
//! by ~10-15 %, Withers–TailBase by ~4-5 %, knee–elbow and elbow–paw by ~1-2 %.
//!
//! The random processes have their own random stream (seeded from the session seed), so the
//! rigid dog ([`Softness::rigid`]: every amplitude 0) is bit-identical to the dog of the rigid
//! generator, and changing an amplitude does not change the behaviour or gait.
//!
//! A smooth process `z` is white Gaussian noise through three first-order low-pass stages with
//! time constant `tau / 3` each (so `z` has a continuous velocity and about `tau` of
//! correlation), scaled to unit stationary variance and started in its stationary state.

use ipet_core::skeleton::dog;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// How non-rigid the synthetic dog is (module documentation). Amplitudes are dimensionless:
/// fractions of a rest length, or of the dog's withers height `h`. Negative or non-finite
/// values act as 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Softness {
    /// Neck flexion: change of the Withers–Throat distance, fraction of its rest length, at
    /// full flexion. Default 0.08.
    pub neck_flex: f64,
    /// Throat drop with the head lowered (fraction of `h`). Default 0.035.
    pub throat_drop: f64,
    /// Spine flexion: change of the Withers–TailBase distance, fraction of the rest back length.
    /// Default 0.02.
    pub spine_flex: f64,
    /// Shoulder-blade sliding: forward travel of a front leg's top at full protraction
    /// (fraction of `h`; half of it upward). Default 0.04.
    pub scapula_slide: f64,
    /// Hip sliding: the same for the hind legs (fraction of `h`). Default 0.02.
    pub hip_slide: f64,
    /// Forward travel of the Withers landmark with the front legs' mean protraction (fraction
    /// of `h`). Default 0.015.
    pub withers_slide: f64,
    /// Soft-landmark offset of Withers, TailBase and Throat: standard deviation per axis
    /// (fraction of `h`). Default 0.006.
    pub landmark_torso: f64,
    /// The same for the ear bases. Default 0.003.
    pub landmark_ear: f64,
    /// The same for the eyes and the nose. Default 0.001.
    pub landmark_head: f64,
    /// The same for the front and back knees. Default 0.0015.
    pub landmark_knee: f64,
    /// The same for the front and back elbows. Default 0.001.
    pub landmark_distal: f64,
    /// Correlation time of the soft-landmark offsets (s). Default 0.4.
    pub landmark_tau_s: f64,
    /// Correlation time of the random parts of the neck and spine flexion (s). Default 1.5.
    pub slow_tau_s: f64,
}

impl Default for Softness {
    fn default() -> Self {
        Self {
            neck_flex: 0.07,
            throat_drop: 0.02,
            spine_flex: 0.018,
            scapula_slide: 0.04,
            hip_slide: 0.02,
            withers_slide: 0.01,
            landmark_torso: 0.003,
            landmark_ear: 0.003,
            landmark_head: 0.001,
            landmark_knee: 0.0008,
            landmark_distal: 0.0004,
            landmark_tau_s: 0.4,
            slow_tau_s: 1.5,
        }
    }
}

/// A non-negative finite amplitude (anything else is 0).
fn amp(x: f64) -> f64 {
    if x.is_finite() && x > 0.0 {
        x
    } else {
        0.0
    }
}

impl Softness {
    /// The rigid dog: every bone keeps its rest length in every frame.
    pub fn rigid() -> Self {
        Self {
            neck_flex: 0.0,
            throat_drop: 0.0,
            spine_flex: 0.0,
            scapula_slide: 0.0,
            hip_slide: 0.0,
            withers_slide: 0.0,
            landmark_torso: 0.0,
            landmark_ear: 0.0,
            landmark_head: 0.0,
            landmark_knee: 0.0,
            landmark_distal: 0.0,
            ..Self::default()
        }
    }

    /// Whether every amplitude is 0 (after [`Self::sanitized`]): the rigid dog.
    pub fn is_rigid(&self) -> bool {
        let s = self.sanitized();
        [
            s.neck_flex,
            s.throat_drop,
            s.spine_flex,
            s.scapula_slide,
            s.hip_slide,
            s.withers_slide,
            s.landmark_torso,
            s.landmark_ear,
            s.landmark_head,
            s.landmark_knee,
            s.landmark_distal,
        ]
        .iter()
        .all(|&a| a == 0.0)
    }

    /// The same with every amplitude made non-negative and finite (see the type's docs).
    pub(super) fn sanitized(&self) -> Self {
        let tau = |t: f64| if t.is_finite() && t > 0.0 { t } else { 0.4 };
        Self {
            neck_flex: amp(self.neck_flex),
            throat_drop: amp(self.throat_drop),
            spine_flex: amp(self.spine_flex),
            scapula_slide: amp(self.scapula_slide),
            hip_slide: amp(self.hip_slide),
            withers_slide: amp(self.withers_slide),
            landmark_torso: amp(self.landmark_torso),
            landmark_ear: amp(self.landmark_ear),
            landmark_head: amp(self.landmark_head),
            landmark_knee: amp(self.landmark_knee),
            landmark_distal: amp(self.landmark_distal),
            landmark_tau_s: tau(self.landmark_tau_s),
            slow_tau_s: tau(self.slow_tau_s),
        }
    }

    /// Soft-landmark standard deviation (fraction of `h`) of keypoint `j`.
    pub(super) fn landmark_sd(&self, j: usize) -> f64 {
        match j {
            dog::WITHERS | dog::TAIL_BASE | dog::THROAT => self.landmark_torso,
            dog::L_EAR_BASE | dog::R_EAR_BASE => self.landmark_ear,
            dog::L_EYE | dog::R_EYE | dog::NOSE => self.landmark_head,
            dog::L_F_KNEE | dog::R_F_KNEE | dog::L_B_KNEE | dog::R_B_KNEE => self.landmark_knee,
            dog::L_F_ELBOW | dog::R_F_ELBOW | dog::L_B_ELBOW | dog::R_B_ELBOW => {
                self.landmark_distal
            }
            _ => 0.0,
        }
    }
}

/// Per-purpose constant of the soft-body random stream (mixed into the session seed).
const SOFT_STREAM: u64 = 0x50F7_B0D7;

/// Unit-variance smooth random processes (module documentation) for one session: per frame
/// the neck and spine drivers and the (20, 3) landmark offsets.
pub(super) struct SoftNoise {
    /// (frames) neck driver `z_neck`.
    pub(super) neck: Vec<f64>,
    /// (frames) spine driver `z_spine`.
    pub(super) spine: Vec<f64>,
    /// (frames · 20 · 3) landmark processes, frame-major.
    landmarks: Vec<f64>,
}

/// Three cascaded first-order low-pass stages (time constant `tau / 3` each) on white noise,
/// scaled to unit stationary variance, sampled every `dt` for `frames` frames after a burn-in
/// of ten `tau`.
struct Smooth {
    a: f64,
    scale: f64,
    burn: usize,
}

impl Smooth {
    const STAGES: usize = 3;

    fn new(tau: f64, dt: f64) -> Self {
        let a = (-dt * Self::STAGES as f64 / tau).exp();
        // Stationary variance: the sum of the squared impulse response.
        let n = ((30.0 * tau / dt).ceil() as usize).max(64);
        let mut s = [0.0; Self::STAGES];
        let mut var = 0.0;
        for k in 0..n {
            let mut x = if k == 0 { 1.0 } else { 0.0 };
            for v in s.iter_mut() {
                *v = a * *v + (1.0 - a) * x;
                x = *v;
            }
            var += x * x;
        }
        Self {
            a,
            scale: 1.0 / var.sqrt().max(1e-300),
            burn: (10.0 * tau / dt).ceil() as usize,
        }
    }

    fn series(&self, frames: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let mut s = [0.0; Self::STAGES];
        let mut out = Vec::with_capacity(frames);
        for k in 0..self.burn + frames {
            let mut x: f64 = StandardNormal.sample(rng);
            for v in s.iter_mut() {
                *v = self.a * *v + (1.0 - self.a) * x;
                x = *v;
            }
            if k >= self.burn {
                out.push(x * self.scale);
            }
        }
        out
    }
}

impl SoftNoise {
    pub(super) fn new(soft: &Softness, frames: usize, fps: f64, seed: u64) -> Self {
        let dt = 1.0 / fps;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ SOFT_STREAM);
        let slow = Smooth::new(soft.slow_tau_s, dt);
        let fast = Smooth::new(soft.landmark_tau_s, dt);
        let neck = slow.series(frames, &mut rng);
        let spine = slow.series(frames, &mut rng);
        let mut landmarks = vec![0.0; frames * dog::COUNT * 3];
        for c in 0..dog::COUNT * 3 {
            for (f, v) in fast.series(frames, &mut rng).into_iter().enumerate() {
                landmarks[f * dog::COUNT * 3 + c] = v;
            }
        }
        Self {
            neck,
            spine,
            landmarks,
        }
    }

    /// The unit-variance landmark process of keypoint `j`, axis `a`, at frame `f`.
    pub(super) fn landmark(&self, f: usize, j: usize, a: usize) -> f64 {
        self.landmarks[(f * dog::COUNT + j) * 3 + a]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_process_has_unit_variance_and_tau_correlation() {
        let s = Smooth::new(0.5, 1.0 / 60.0);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let x = s.series(60 * 600, &mut rng);
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n;
        assert!((v - 1.0).abs() < 0.1, "variance {v}");
        // Correlation at lag tau (30 frames) is substantial, at 4 tau small.
        let corr = |lag: usize| {
            x.iter().zip(&x[lag..]).map(|(a, b)| a * b).sum::<f64>() / (n - lag as f64) / v
        };
        let (c1, c4) = (corr(30), corr(120));
        assert!(c1 > 0.3 && c1 < 0.9 && c4.abs() < 0.15, "{c1} {c4}");
        // Smooth: the second difference is much smaller than the value.
        let dd = x
            .windows(3)
            .map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2))
            .sum::<f64>()
            / n;
        assert!(dd < 1e-4, "{dd}");
    }
}
