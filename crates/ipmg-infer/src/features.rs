//! Canonicalisation and per-window model inputs, exactly as python-train defines them
//! (`ipmg.features.make_window`, manifest `canonical_frame`): origin = the pelvis ground
//! point `(x, y, 0)` of the window's first frame; `left = (J1 - J2) + (J16 - J17)` on the
//! floor, `forward = (left_y, -left_x)`, `heading = atan2(forward)`,
//! `x_c = Rz(-heading) (x_w - origin)`. Rotations are local and stay as they are; positions
//! are canonical; frames past the end of the motion are zero.
//!
//! These are the inputs of the `body_encoder` / `hand_encoder` graphs. The tokenizer features
//! of manifest `features_version` 2 (pelvis-relative body joints, the pelvis trajectory channel
//! `root` = (step x, step y, height), wrist-relative hand keypoints; python-train
//! `ipmg.features.human_local`) are computed from them *inside* those graphs, so every backend
//! (ONNX Runtime, libtorch) gets exactly the training features without re-implementing them;
//! the graphs tell padding frames (all coordinates exactly 0) from real ones, which is why
//! padding here must stay exact zeros. [`crate::manifest::FEATURES_VERSION`] refuses bundles
//! of the older layout.

use crate::backend::ArrF;
use crate::human::{HumanMotion, HAND_KEYPOINTS, HAND_ROTATIONS};
use ipet_core::skeleton::{dog, smpl};

const L_HIP: usize = 1;
const R_HIP: usize = 2;
const L_SHOULDER: usize = 16;
const R_SHOULDER: usize = 17;

/// A canonical frame: `x_c = Rz(-heading) (x_w - origin)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Canonical {
    /// World point mapped to 0 (`z = 0`).
    pub origin: [f64; 3],
    /// Facing direction (rad, atan2 of forward).
    pub heading: f64,
}

impl Canonical {
    /// The canonical frame of `frame` of `m`.
    pub fn of_frame(m: &HumanMotion, frame: usize) -> Canonical {
        let j = &m.joints[frame];
        let lx = (j[L_HIP][0] - j[R_HIP][0]) + (j[L_SHOULDER][0] - j[R_SHOULDER][0]);
        let ly = (j[L_HIP][1] - j[R_HIP][1]) + (j[L_SHOULDER][1] - j[R_SHOULDER][1]);
        let (fx, fy) = (ly, -lx);
        let heading = if fx * fx + fy * fy > 1e-12 {
            fy.atan2(fx)
        } else {
            0.0
        };
        Canonical {
            origin: [j[smpl::PELVIS][0], j[smpl::PELVIS][1], 0.0],
            heading,
        }
    }
    /// World -> canonical point.
    pub fn point(&self, p: &[f64; 3]) -> [f64; 3] {
        let (s, c) = self.heading.sin_cos();
        let d = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]]
    }
    /// Canonical -> world point.
    pub fn world(&self, p: &[f64; 3]) -> [f64; 3] {
        let (s, c) = self.heading.sin_cos();
        [
            c * p[0] - s * p[1] + self.origin[0],
            s * p[0] + c * p[1] + self.origin[1],
            p[2] + self.origin[2],
        ]
    }
}

/// The model inputs of one window (batch 1), zero past the end of the motion.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowInputs {
    /// Body local rotations (1, T, 24, 3) axis-angle.
    pub body_rot: ArrF,
    /// Body joints (1, T, 24, 3) canonical m.
    pub body_pos: ArrF,
    /// Finger rotations per hand (1, T, 15, 3), left then right.
    pub hand_rot: [ArrF; 2],
    /// Hand keypoints per hand (1, T, 21, 3) canonical m.
    pub hand_pos: [ArrF; 2],
    /// Real frames in the window (the rest is padding).
    pub valid: usize,
    /// The window's canonical frame.
    pub canonical: Canonical,
}

fn push3(v: &mut Vec<f32>, p: &[f64; 3]) {
    v.extend(p.iter().map(|x| *x as f32));
}

/// Builds the inputs of the window `[start, start + t)`.
pub fn window_inputs(m: &HumanMotion, start: usize, t: usize) -> WindowInputs {
    let c = Canonical::of_frame(m, start);
    let valid = m.joints.len().saturating_sub(start).min(t);
    let mut br = Vec::with_capacity(t * 72);
    let mut bp = Vec::with_capacity(t * 72);
    let mut hr = [Vec::with_capacity(t * 45), Vec::with_capacity(t * 45)];
    let mut hp = [Vec::with_capacity(t * 63), Vec::with_capacity(t * 63)];
    for i in 0..valid {
        let f = start + i;
        for j in 0..smpl::COUNT {
            push3(&mut br, &m.local_rotations[f][j]);
            push3(&mut bp, &c.point(&m.joints[f][j]));
        }
        for side in 0..2 {
            for j in 0..HAND_ROTATIONS {
                push3(&mut hr[side], &m.hand_pose[f][side * HAND_ROTATIONS + j]);
            }
            for j in 0..HAND_KEYPOINTS {
                push3(
                    &mut hp[side],
                    &c.point(&m.hands[f][side * HAND_KEYPOINTS + j]),
                );
            }
        }
    }
    br.resize(t * 72, 0.0);
    bp.resize(t * 72, 0.0);
    for side in 0..2 {
        hr[side].resize(t * 45, 0.0);
        hp[side].resize(t * 63, 0.0);
    }
    let a = |d: Vec<f32>, j: usize| ArrF {
        shape: vec![1, t, j, 3],
        data: d,
    };
    let [hr0, hr1] = hr;
    let [hp0, hp1] = hp;
    WindowInputs {
        body_rot: a(br, smpl::COUNT),
        body_pos: a(bp, smpl::COUNT),
        hand_rot: [a(hr0, HAND_ROTATIONS), a(hr1, HAND_ROTATIONS)],
        hand_pos: [a(hp0, HAND_KEYPOINTS), a(hp1, HAND_KEYPOINTS)],
        valid,
        canonical: c,
    }
}

/// Canonical dog keypoints of one frame: `pet + (reference_xy + transl, 0)`; the reference
/// is the frame's pelvis, or the canonical origin for bundles with `transl_frame = window`
/// ([`crate::manifest::TranslFrame::reference`]).
pub fn combine(pet: &[f32], transl: &[f32], pelvis: &[f64; 3]) -> [[f64; 3]; 20] {
    std::array::from_fn(|j| {
        [
            f64::from(pet[j * 3]) + pelvis[0] + f64::from(transl[0]),
            f64::from(pet[j * 3 + 1]) + pelvis[1] + f64::from(transl[1]),
            f64::from(pet[j * 3 + 2]),
        ]
    })
}

/// The dog moves along its heading (python-train `ipmg.system.along_heading`, manifest
/// `dog.transl_along_heading`). For one window of one sample: `pet` (T, 20, 3) the decoded pose,
/// `transl` (T, 2) the decoded translation, `refs` (T) the floor point each frame's translation
/// is relative to ([`crate::manifest::TranslFrame::reference`]). With the withers
/// `w_t = ref_t + transl_t + pet_t[Withers]_xy` and the heading `h_t = (Withers - TailBase)_xy`
/// normalised, `p_0 = w_0`, `p_{t+1} = p_t + ((w_{t+1} - w_t) . m) m` with
/// `m = normalise(h_t + h_{t+1})`; `transl` becomes `transl + p - w`. A frame pair without a
/// heading does not move.
pub fn along_heading(pet: &[f32], transl: &mut [f32], refs: &[[f64; 2]]) {
    let t = refs.len().min(transl.len() / 2).min(pet.len() / 60);
    if t < 2 {
        return;
    }
    let unit = |v: [f64; 2]| {
        let n = v[0].hypot(v[1]).max(1e-9);
        [v[0] / n, v[1] / n]
    };
    let head = |f: usize| {
        let (w, b) = ((f * 20 + dog::WITHERS) * 3, (f * 20 + dog::TAIL_BASE) * 3);
        unit([
            f64::from(pet[w]) - f64::from(pet[b]),
            f64::from(pet[w + 1]) - f64::from(pet[b + 1]),
        ])
    };
    let withers = |f: usize, tr: &[f32]| {
        let w = (f * 20 + dog::WITHERS) * 3;
        [0, 1].map(|k| refs[f][k] + f64::from(tr[f * 2 + k]) + f64::from(pet[w + k]))
    };
    let orig: Vec<[f64; 2]> = (0..t).map(|f| withers(f, transl)).collect();
    let mut p = orig[0];
    let mut h0 = head(0);
    for f in 1..t {
        let h1 = head(f);
        let m = unit([h0[0] + h1[0], h0[1] + h1[1]]);
        let s = [orig[f][0] - orig[f - 1][0], orig[f][1] - orig[f - 1][1]];
        let d = s[0] * m[0] + s[1] * m[1];
        p = [p[0] + d * m[0], p[1] + d * m[1]];
        for k in 0..2 {
            transl[f * 2 + k] += (p[k] - orig[f][k]) as f32;
        }
        h0 = h1;
    }
}

/// Inverse of [`combine`] for one frame of canonical dog keypoints: pet pose relative to
/// `(withers_x, withers_y, 0)` and translation `withers_xy - reference_xy`.
pub fn split(dog: &[[f64; 3]; 20], pelvis: &[f64; 3]) -> ([f32; 60], [f32; 2]) {
    let w = dog[dog::WITHERS];
    let mut pet = [0.0f32; 60];
    for j in 0..20 {
        pet[j * 3] = (dog[j][0] - w[0]) as f32;
        pet[j * 3 + 1] = (dog[j][1] - w[1]) as f32;
        pet[j * 3 + 2] = dog[j][2] as f32;
    }
    (pet, [(w[0] - pelvis[0]) as f32, (w[1] - pelvis[1]) as f32])
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn along_heading_drops_the_sideways_slide() {
        // a dog facing +x (TailBase 0.3 m behind), decoded 1 cm/frame along x and y
        let t = 11;
        let mut pet = vec![0.0f32; t * 60];
        for f in 0..t {
            pet[(f * 20 + dog::TAIL_BASE) * 3] = -0.3;
        }
        let refs = vec![[0.5, -0.2]; t];
        let mut tr: Vec<f32> = (0..t).flat_map(|f| [f as f32 * 0.01, 0.0]).collect();
        let straight = tr.clone();
        along_heading(&pet, &mut tr, &refs);
        assert_eq!(tr, straight, "straight ahead is kept");
        let mut tr: Vec<f32> = (0..t).flat_map(|f| [f as f32 * 0.01; 2]).collect();
        along_heading(&pet, &mut tr, &refs);
        assert!((tr[(t - 1) * 2] - 0.10).abs() < 1e-6 && tr[(t - 1) * 2 + 1].abs() < 1e-6);
        // the heading turns to +y at frame 6 (python-train's test, the same numbers)
        for f in 6..t {
            pet[(f * 20 + dog::TAIL_BASE) * 3] = 0.0;
            pet[(f * 20 + dog::TAIL_BASE) * 3 + 1] = -0.3;
        }
        let mut tr: Vec<f32> = (0..t).flat_map(|f| [f as f32 * 0.01; 2]).collect();
        along_heading(&pet, &mut tr, &refs);
        assert!((tr[(t - 1) * 2] - 0.06).abs() < 1e-6, "{}", tr[(t - 1) * 2]);
        assert!((tr[(t - 1) * 2 + 1] - 0.05).abs() < 1e-6);
    }
    use std::path::PathBuf;

    #[test]
    fn canonical_frame_faces_plus_x_and_round_trips() {
        // left hip/shoulder at smaller x: left = -x, so the human faces +y; heading = 90 deg
        let mut j = [[0.0; 3]; smpl::COUNT];
        j[0] = [2.0, 1.0, 0.9];
        j[L_HIP] = [1.9, 1.0, 0.9];
        j[R_HIP] = [2.1, 1.0, 0.9];
        j[L_SHOULDER] = [1.8, 1.0, 1.4];
        j[R_SHOULDER] = [2.2, 1.0, 1.4];
        let m = HumanMotion {
            fps: 30.0,
            joints: vec![j],
            local_rotations: vec![[[0.0; 3]; smpl::COUNT]],
            hands: vec![[[0.0; 3]; 2 * HAND_KEYPOINTS]],
            hand_pose: vec![[[0.0; 3]; 2 * HAND_ROTATIONS]],
            source: PathBuf::new(),
        };
        let c = Canonical::of_frame(&m, 0);
        assert!((c.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let ahead = c.point(&[2.0, 2.0, 0.5]);
        assert!(
            (ahead[0] - 1.0).abs() < 1e-12
                && ahead[1].abs() < 1e-12
                && (ahead[2] - 0.5).abs() < 1e-12,
            "{ahead:?}"
        );
        let w = c.world(&ahead);
        assert!((w[0] - 2.0).abs() < 1e-12 && (w[1] - 2.0).abs() < 1e-12);
        let dog: [[f64; 3]; 20] =
            std::array::from_fn(|k| [0.3 + 0.01 * k as f64, -0.2, 0.05 * k as f64]);
        let pel = [0.1, 0.4, 0.9];
        let (p, t) = split(&dog, &pel);
        let back = combine(&p, &t, &pel);
        for k in 0..20 {
            for a in 0..3 {
                assert!((back[k][a] - dog[k][a]).abs() < 1e-6);
            }
        }
    }
}
