//! Per-person variation: small, seeded offsets of breathing, sway, stance, arm swing, head
//! pitch, finger curl and of each gesture family's wrist pose.

use super::V3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

/// Gesture families that share one per-person wrist offset ([`Persona::var`]).
#[derive(Debug, Clone, Copy)]
pub(super) enum Fam {
    Idle = 0,
    Raised,
    PointDown,
    Point,
    Circle,
    PalmUp,
    Beckon,
    Raise,
    Throw,
    Tug,
}
/// Number of [`Fam`] variants.
pub(super) const N_FAM: usize = 10;

/// One person's variation, drawn from [`super::HumanParams::seed`].
#[derive(Debug, Clone)]
pub(super) struct Persona {
    /// Breathing frequency, Hz.
    pub(super) breath_f: f64,
    /// Breathing phase, rad.
    pub(super) breath_ph: f64,
    /// Standing sway frequency, Hz.
    pub(super) sway_f: f64,
    /// Standing sway phase, rad.
    pub(super) sway_ph: f64,
    /// Standing sway amplitude, metres (×s).
    pub(super) sway_amp: f64,
    /// Finger curl factor of the relaxed hand.
    pub(super) curl: f64,
    /// Toe-out angle of each foot, rad.
    pub(super) toe_out: f64,
    /// Half the stance width (ankle from the body's centre line), metres (×s).
    pub(super) half_width: f64,
    /// Walking arm swing at full gait, rad.
    pub(super) arm_swing: f64,
    /// Head pitch when looking ahead (negative = down), rad.
    pub(super) head_pitch: f64,
    /// Phase of the idle wrist drift of each arm (left, right), rad.
    pub(super) drift_ph: [f64; 2],
    /// Wrist-pose offset of each gesture family (heading frame, ×s metres).
    pub(super) var: [V3; N_FAM],
}

impl Persona {
    /// Draws the variation of the person with `seed` (one ChaCha8 stream, fixed draw order).
    pub(super) fn draw(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let breath_f = rng.random_range(0.2..0.32);
        let breath_ph = rng.random_range(0.0..TAU);
        let sway_f = rng.random_range(0.1..0.2);
        let sway_ph = rng.random_range(0.0..TAU);
        let sway_amp = rng.random_range(0.002..0.005);
        let curl = rng.random_range(0.8..1.2);
        let toe_out = rng.random_range(0.05..0.15);
        let half_width = rng.random_range(0.075..0.095);
        let arm_swing = rng.random_range(0.25..0.4);
        let head_pitch = rng.random_range(-0.2..-0.08);
        let drift_ph = [rng.random_range(0.0..TAU), rng.random_range(0.0..TAU)];
        let mut var = [V3::zeros(); N_FAM];
        for v in var.iter_mut() {
            for c in v.iter_mut() {
                *c = rng.random_range(-0.018..0.018);
            }
        }
        Self {
            breath_f,
            breath_ph,
            sway_f,
            sway_ph,
            sway_amp,
            curl,
            toe_out,
            half_width,
            arm_swing,
            head_pitch,
            drift_ph,
            var,
        }
    }
}
