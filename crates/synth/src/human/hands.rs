//! The MANO hands: rest keypoints, hand FK and the finger poses of the gestures.

use super::math::{rx, rz, safe_normalize};
use super::skeleton::MIDDLE1_FRAC;
use super::{Q, V3};
use ipet_core::skeleton::MANO_PARENTS;
use nalgebra::Unit;

/// MANO parent of keypoint `j` (`None` for the wrist).
pub(super) fn mano_parent(j: usize) -> Option<usize> {
    MANO_PARENTS.get(j).and_then(|&p| usize::try_from(p).ok())
}

/// Thumb directions of the left hand in its rest frame (x toward the thumb, y along the
/// fingers, z dorsal).
pub(super) fn thumb_dirs() -> (V3, V3) {
    (
        safe_normalize(V3::new(0.62, 0.70, -0.35), V3::y()),
        safe_normalize(V3::new(0.45, 0.85, -0.28), V3::y()),
    )
}

/// MANO rest offsets (parent → keypoint) of one hand in the body's rest frame; `sigma` = +1 for
/// the left hand, −1 for the right (mirror y).
pub(super) fn mano_rest(sigma: f64, hand_len: f64) -> [V3; 21] {
    let (t2, t3) = thumb_dirs();
    let l: [V3; 21] = [
        V3::zeros(),                     // wrist
        V3::new(0.11, 0.43, 0.0),        // index1
        V3::new(0.0, 0.22, 0.0),         // index2
        V3::new(0.0, 0.14, 0.0),         // index3
        V3::new(0.0, MIDDLE1_FRAC, 0.0), // middle1
        V3::new(0.0, 0.25, 0.0),         // middle2
        V3::new(0.0, 0.17, 0.0),         // middle3
        V3::new(-0.19, 0.38, 0.0),       // pinky1
        V3::new(0.0, 0.18, 0.0),         // pinky2
        V3::new(0.0, 0.11, 0.0),         // pinky3
        V3::new(-0.10, 0.42, 0.0),       // ring1
        V3::new(0.0, 0.23, 0.0),         // ring2
        V3::new(0.0, 0.16, 0.0),         // ring3
        V3::new(0.12, 0.12, -0.04),      // thumb1
        t2 * 0.25,                       // thumb2
        t3 * 0.17,                       // thumb3
        t3 * 0.15,                       // thumb tip
        V3::new(0.0, 0.12, 0.0),         // index tip
        V3::new(0.0, 0.13, 0.0),         // middle tip
        V3::new(0.0, 0.12, 0.0),         // ring tip
        V3::new(0.0, 0.10, 0.0),         // pinky tip
    ];
    let mut out = [V3::zeros(); 21];
    for (o, v) in out.iter_mut().zip(l.iter()) {
        *o = V3::new(v.x, sigma * v.y, v.z) * hand_len;
    }
    out
}

/// Hand FK: the 21 MANO keypoints (metres) from the rest offsets, the local rotations of
/// joints 1..15, and the wrist position and global rotation.
pub(super) fn fk_hand(offsets: &[V3; 21], pose: &[Q; 15], wrist: V3, wrist_rot: Q) -> [V3; 21] {
    let mut p = [V3::zeros(); 21];
    let mut g = [Q::identity(); 21];
    p[0] = wrist;
    g[0] = wrist_rot;
    for j in 1..21 {
        let par = match mano_parent(j) {
            Some(par) if par < j => par,
            _ => 0,
        };
        p[j] = p[par] + g[par] * offsets[j];
        g[j] = if (1..16).contains(&j) {
            g[par] * pose[j - 1]
        } else {
            g[par]
        };
    }
    p
}

/// Finger articulation (radians): flexion of joints 1..3 of index, middle, pinky, ring (MANO
/// order), finger spread, thumb flexion 1..3 and thumb adduction (toward the index).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct FingerPose {
    flex: [[f64; 3]; 4],
    spread: f64,
    thumb: [f64; 3],
    thumb_add: f64,
}

impl FingerPose {
    /// The same flexion `f` (rad) for all four fingers.
    fn uniform(f: [f64; 3], spread: f64, thumb: [f64; 3], thumb_add: f64) -> Self {
        Self {
            flex: [f; 4],
            spread,
            thumb,
            thumb_add,
        }
    }
    /// Relaxed, slightly curled hand; `curl` scales the flexion (the person's curl).
    pub(super) fn relaxed(curl: f64) -> Self {
        Self::uniform(
            [0.30 * curl, 0.40 * curl, 0.25 * curl],
            0.06,
            [0.15 * curl, 0.20 * curl, 0.15 * curl],
            0.05,
        )
    }
    /// All fingers curled, thumb over them.
    pub(super) fn fist() -> Self {
        Self::uniform([1.45, 1.65, 0.9], 0.0, [0.55, 0.7, 0.6], 0.1)
    }
    /// Fingers extended and together.
    pub(super) fn flat() -> Self {
        Self::uniform([0.0, 0.02, 0.0], -0.05, [0.0, 0.05, 0.0], 0.35)
    }
    /// Fingers extended and spread.
    pub(super) fn open() -> Self {
        Self::uniform([0.08, 0.08, 0.04], 0.18, [0.0, 0.05, 0.05], -0.15)
    }
    /// Index extended, the other fingers curled.
    pub(super) fn point() -> Self {
        let mut p = Self::uniform([1.45, 1.65, 0.9], 0.0, [0.5, 0.6, 0.5], 0.15);
        p.flex[0] = [0.0, 0.02, 0.0];
        p
    }
    /// Holding a ball (throw wind-up).
    pub(super) fn grip() -> Self {
        Self::uniform([0.75, 0.8, 0.5], 0.1, [0.35, 0.35, 0.3], 0.0)
    }
    /// Slightly curved palm for patting / stroking.
    pub(super) fn pat() -> Self {
        Self::uniform([0.18, 0.2, 0.1], 0.05, [0.05, 0.1, 0.05], 0.2)
    }
    /// Flat, fingers together, for a clap.
    pub(super) fn clap() -> Self {
        Self::uniform([0.05, 0.05, 0.02], 0.0, [0.0, 0.05, 0.0], 0.3)
    }
    /// Beckoning: open (`c` = 0) to curled toward the palm (`c` = 1).
    pub(super) fn beckon(c: f64) -> Self {
        let open = Self::uniform([0.1, 0.1, 0.05], 0.08, [0.1, 0.15, 0.1], 0.05);
        let curl = Self::uniform([1.25, 1.45, 0.85], 0.0, [0.2, 0.3, 0.2], 0.05);
        let mut p = open;
        p.scale(1.0 - c);
        p.axpy(&curl, c);
        p
    }
    /// `self += w · o`, component-wise.
    pub(super) fn axpy(&mut self, o: &FingerPose, w: f64) {
        for (a, b) in self.flex.iter_mut().zip(o.flex.iter()) {
            for (x, y) in a.iter_mut().zip(b.iter()) {
                *x += w * y;
            }
        }
        self.spread += w * o.spread;
        for (x, y) in self.thumb.iter_mut().zip(o.thumb.iter()) {
            *x += w * y;
        }
        self.thumb_add += w * o.thumb_add;
    }
    /// `self *= k`, component-wise.
    pub(super) fn scale(&mut self, k: f64) {
        let o = *self;
        *self = FingerPose::default();
        self.axpy(&o, k);
    }
    /// Local rotations of MANO joints 1..15 of the left hand (mirror for the right).
    pub(super) fn locals_left(&self) -> [Q; 15] {
        let (t2, t3) = thumb_dirs();
        let q1 = safe_normalize(V3::new(-0.4, 0.2, -0.9), -V3::z());
        let np = safe_normalize(V3::new(-0.3, 0.0, -1.0), -V3::z());
        let k1 = Unit::new_normalize(safe_normalize(t2.cross(&q1), V3::z()));
        let k2 = Unit::new_normalize(safe_normalize(t3.cross(&np), V3::z()));
        // Spread about the palm normal: index toward the thumb, ring and pinky away.
        let spread_sign = [-1.0, 0.0, 1.2, 0.6];
        let mut out = [Q::identity(); 15];
        for (fi, fl) in self.flex.iter().enumerate() {
            out[fi * 3] = rz(spread_sign[fi] * self.spread) * rx(-fl[0]);
            out[fi * 3 + 1] = rx(-fl[1]);
            out[fi * 3 + 2] = rx(-fl[2]);
        }
        out[12] = rz(self.thumb_add) * Q::from_axis_angle(&k1, self.thumb[0]);
        out[13] = Q::from_axis_angle(&k2, self.thumb[1]);
        out[14] = Q::from_axis_angle(&k2, self.thumb[2]);
        out
    }
}
