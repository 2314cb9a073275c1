//! Finger rotations from hand keypoints: inverse kinematics on a MANO-like rest hand.
//!
//! ## Forward model
//! A hand is 21 keypoints in MANO order (`wrist, index1-3, middle1-3, pinky1-3, ring1-3,
//! thumb1-3, thumb_tip, index_tip, middle_tip, ring_tip, pinky_tip`, parents
//! [`ipet_core::skeleton::MANO_PARENTS`]). With the wrist position `p_0` (m), the hand frame
//! `G_0` (world ← hand), the hand length `L` (m) and the local rotations `R_j` of the 15
//! finger joints j = 1..15 (`hand_pose[j - 1]`, axis-angle in radians):
//!
//! ```text
//! G_j = G_par(j) · R_j          j = 1..15 (a tip keeps its parent's frame)
//! p_j = p_par(j) + L · G_par(j) · o_j
//! ```
//!
//! where `o_j` is the rest offset parent → j in hand lengths ([`rest_offsets`]). At rest every
//! frame is the hand frame, so `o_c` is also the rest direction of the bone j → c in joint
//! j's own frame. This is `synth::human`'s hand FK, i.e. the `hand_pose` of `gt/human.npz` that
//! the models were trained on.
//!
//! ## Inverse kinematics ([`solve`])
//! 1. Hand frame: the knuckles k ∈ {index1, middle1, pinky1, ring1, thumb1} hang on the wrist
//!    with no rotation in between, so `p_k − p_0 = L G_0 o_k`. `G_0` is their best rotation
//!    (Kabsch): `H = Σ_k o_k (p_k − p_0)ᵀ = U S Vᵀ`, `G_0 = V diag(1, 1, det(V Uᵀ)) Uᵀ`
//!    (scale-free, so `L` is not needed).
//! 2. Parents first, each finger joint j with child c (the next joint of its finger, or the
//!    tip): the observed direction in the parent's frame `b = G_par(j)ᵀ (p_c − p_j) / |p_c −
//!    p_j|` and the rest direction `a = o_c / |o_c|`; `R_j` takes a to b, then
//!    `G_j = G_par(j) R_j`. Which rotation, of the one-parameter family that does (any of them
//!    composed with a roll about a), is the choice of [`Fingers`]:
//!    - index, middle, pinky, ring (j = 1..12; their rest bones all point along +y, −y for the
//!      right hand) — [`Fingers::FlexSpread`], the default: flexion about the hand's lateral
//!      axis x, then abduction (spread) about the palm normal z, `R_j = Rz(s) · Rx(−f)` (left
//!      hand; the right hand mirrors it, `M R M` with `M = diag(1, −1, 1)`). With
//!      `b = (−sin s cos f, cos s cos f, −sin f)`: `c = sign(b_y) √(b_x² + b_y²)`,
//!      `f = atan2(−b_z, c)`, `s = atan2(−b_x / c, b_y / c)` (so |s| ≤ 90°; s = 0 when the
//!      bone points along ±z). This is the finger model of `synth::human` (the training
//!      data), so its `hand_pose` comes back exactly; or [`Fingers::Swing`]: the
//!      shortest arc from a to b (axis `a × b`, angle `atan2(|a × b|, a · b)`).
//!    - thumb (j = 13..15): always the shortest arc.
//!
//! **Twist is set to 0.** A rotation of a bone about its own axis (a roll) moves no keypoint
//! of a straight finger, so keypoints cannot tell it: no `R_j` rolls its bone (the swing has
//! no component about a; flexion–abduction has no roll in its gimbal). Where the rest bones of
//! a chain are not collinear (the thumb), the true roll of a joint turns the next bone's
//! direction in that joint's frame, and the IK puts the difference into the next joint: the
//! keypoints stay, the rotations differ from the true ones (≈ 1.6° at thumb1 on synthetic
//! data).
//!
//! Why flexion–abduction for the fingers: the synthetic fingers bend about x after a spread
//! about z, so a pure swing differs from them by a small roll (≈ 0.4° at the knuckles) and,
//! through the rolled parent frame, by rotations about tilted axes further out; the tokenizer
//! normalises feature dimensions that are constant over the training hands by a floor of
//! 0.001, so such sub-degree differences change most hand codes (swing IK on ground-truth
//! keypoints: 8 of 75 left-hand codes equal to ground truth's; flexion–abduction: all).
//!
//! Hence forward kinematics of the IK result ([`forward`]) reproduces every observed bone
//! direction exactly; positions differ only by bone lengths (observed vs `L |o_j|`) and the
//! knuckle fit residual of step 1. A bone of zero length or with a NaN end keeps its rest
//! direction (`R_j` = identity) and is counted in [`HandPose::degenerate`].
//!
//! ## Rest hand
//! [`REST_LEFT`] is copied from `synth::human::mano_rest` (the synthetic humans the bundled
//! models were trained on) so that this crate does not need the generator at run time: the
//! left hand in its frame with the fingers along +y, the palm facing −z (back of the hand
//! +z) and the thumb toward +x; the right hand is its mirror image (y → −y). Units: hand
//! lengths, wrist to middle tip along the finger = 0.45 + 0.25 + 0.17 + 0.13 = 1. The thumb
//! bones 2, 3 and tip point along [`THUMB2_DIR`] / [`THUMB3_DIR`] (normalised) with lengths
//! 0.25, 0.17, 0.15. The unit tests check these constants against a synthetic session.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

/// Keypoints of one hand.
pub const KEYPOINTS: usize = 21;
/// Finger joints with a rotation (MANO joints 1..15).
pub const JOINTS: usize = 15;

/// Parent of each keypoint (MANO order; the wrist's entry is unused).
pub const PARENT: [usize; KEYPOINTS] = [
    0, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14, 15, 3, 6, 12, 9,
];

/// The keypoint each finger joint j = 1..15 rotates (its only child): `CHILD[j - 1]`.
pub const CHILD: [usize; JOINTS] = [2, 3, 17, 5, 6, 18, 8, 9, 20, 11, 12, 19, 14, 15, 16];

/// The knuckles (children of the wrist), rigid with the hand frame.
pub const KNUCKLES: [usize; 5] = [1, 4, 7, 10, 13];

/// Direction of the left thumb's second bone (thumb1 → thumb2) in the hand frame, before
/// normalisation (`synth::human::thumb_dirs`).
pub const THUMB2_DIR: [f64; 3] = [0.62, 0.70, -0.35];
/// Direction of the left thumb's third bone and tip (thumb2 → thumb3 → thumb_tip), before
/// normalisation.
pub const THUMB3_DIR: [f64; 3] = [0.45, 0.85, -0.28];

/// Rest offsets parent → keypoint of the left hand, hand lengths, hand frame (see the module
/// docs); `None` marks the thumb bones along [`THUMB2_DIR`] / [`THUMB3_DIR`] with the length
/// given. Copied from `synth::human::mano_rest`.
pub const REST_LEFT: [([f64; 3], Option<f64>); KEYPOINTS] = [
    ([0.0, 0.0, 0.0], None),     // wrist
    ([0.11, 0.43, 0.0], None),   // index1
    ([0.0, 0.22, 0.0], None),    // index2
    ([0.0, 0.14, 0.0], None),    // index3
    ([0.0, 0.45, 0.0], None),    // middle1
    ([0.0, 0.25, 0.0], None),    // middle2
    ([0.0, 0.17, 0.0], None),    // middle3
    ([-0.19, 0.38, 0.0], None),  // pinky1
    ([0.0, 0.18, 0.0], None),    // pinky2
    ([0.0, 0.11, 0.0], None),    // pinky3
    ([-0.10, 0.42, 0.0], None),  // ring1
    ([0.0, 0.23, 0.0], None),    // ring2
    ([0.0, 0.16, 0.0], None),    // ring3
    ([0.12, 0.12, -0.04], None), // thumb1
    (THUMB2_DIR, Some(0.25)),    // thumb2
    (THUMB3_DIR, Some(0.17)),    // thumb3
    (THUMB3_DIR, Some(0.15)),    // thumb_tip
    ([0.0, 0.12, 0.0], None),    // index_tip
    ([0.0, 0.13, 0.0], None),    // middle_tip
    ([0.0, 0.12, 0.0], None),    // ring_tip
    ([0.0, 0.10, 0.0], None),    // pinky_tip
];

/// Which hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Keypoints 0..21 of the `hands` skeleton, `hand_pose[:, 0]`.
    Left,
    /// Keypoints 21..42, `hand_pose[:, 1]`: the left hand mirrored (y → −y).
    Right,
}

/// Rest offsets parent → keypoint of one hand (hand lengths, hand frame).
pub fn rest_offsets(side: Side) -> [Vector3<f64>; KEYPOINTS] {
    let sy = match side {
        Side::Left => 1.0,
        Side::Right => -1.0,
    };
    REST_LEFT.map(|(v, len)| {
        let mut o = Vector3::new(v[0], v[1], v[2]);
        if let Some(l) = len {
            o = o.normalize() * l;
        }
        o.y *= sy;
        o
    })
}

/// The IK result of one hand in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct HandPose {
    /// Hand frame `G_0` (world ← hand).
    pub wrist: Rotation3<f64>,
    /// Axis-angle (rad) of MANO joints 1..15 relative to their parent's frame, twist 0.
    pub pose: [[f64; 3]; JOINTS],
    /// Bones left at rest because the observed bone had zero length or a NaN end (plus 1 when
    /// the knuckles gave no hand frame and `G_0` is the identity).
    pub degenerate: usize,
}

fn v3(p: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Shortest-arc rotation taking the unit vector `a` to the unit vector `b` (a half turn about
/// an axis perpendicular to `a` when they are opposite).
pub fn swing(a: &Vector3<f64>, b: &Vector3<f64>) -> Rotation3<f64> {
    let c = a.cross(b);
    let s = c.norm();
    let d = a.dot(b);
    if s < 1e-12 {
        if d > 0.0 {
            return Rotation3::identity();
        }
        // any axis perpendicular to a: the cross product with the least aligned basis vector
        let e = if a.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let axis = Unit::new_normalize(a.cross(&e));
        return Rotation3::from_axis_angle(&axis, std::f64::consts::PI);
    }
    Rotation3::from_axis_angle(&Unit::new_unchecked(c / s), s.atan2(d))
}

/// Kabsch: the rotation `R` maximising `Σ (p_k − p_0) · R o_k` over the knuckles with finite
/// keypoints; `None` when they do not span a plane (fewer than two, or all collinear).
pub fn wrist_frame(points: &[[f64; 3]; KEYPOINTS], side: Side) -> Option<Rotation3<f64>> {
    let rest = rest_offsets(side);
    let w = v3(&points[0]);
    if !finite(&w) {
        return None;
    }
    let mut h = Matrix3::zeros();
    for &k in &KNUCKLES {
        let d = v3(&points[k]) - w;
        if finite(&d) {
            h += rest[k] * d.transpose();
        }
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut s = svd.singular_values.as_slice().to_vec();
    s.sort_by(|a, b| b.total_cmp(a));
    if !(s[0] > 0.0 && s[1] > 1e-9 * s[0]) {
        return None;
    }
    let v = vt.transpose();
    let det = (v * u.transpose()).determinant();
    let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, det.signum()));
    Some(Rotation3::from_matrix_unchecked(v * d * u.transpose()))
}

/// How the IK picks the rotation of the index, middle, pinky and ring joints (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fingers {
    /// Flexion about the hand's x axis, then abduction about z: `Rz(s) · Rx(−f)` (left hand).
    #[default]
    FlexSpread,
    /// The shortest arc from the rest bone to the observed bone.
    Swing,
}

const MIRROR: Matrix3<f64> = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0);

/// The rotation `Rz(spread) · Rx(−flex)` of a left finger joint (rad), mirrored
/// (`M R M`, `M = diag(1, −1, 1)`) for the right hand: the finger model of the module docs.
pub fn flex_spread(flex: f64, spread: f64, side: Side) -> Rotation3<f64> {
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), spread)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), -flex);
    match side {
        Side::Left => r,
        Side::Right => Rotation3::from_matrix_unchecked(MIRROR * r.matrix() * MIRROR),
    }
}

/// Flexion and spread (rad) of a finger bone with unit direction `b` in its parent's frame
/// (rest direction +y for the left hand, −y for the right): the inverse of [`flex_spread`].
pub fn flex_spread_angles(b: &Vector3<f64>, side: Side) -> (f64, f64) {
    let b = match side {
        Side::Left => *b,
        Side::Right => MIRROR * b,
    };
    let rho = b.x.hypot(b.y);
    let c = if b.y < 0.0 { -rho } else { rho };
    let flex = (-b.z).atan2(c);
    let spread = if rho > 1e-12 {
        (-b.x / c).atan2(b.y / c)
    } else {
        0.0
    };
    (flex, spread)
}

/// Finger rotations of one hand from its 21 keypoints (m, world) with the default
/// [`Fingers::FlexSpread`]; see the module docs.
pub fn solve(points: &[[f64; 3]; KEYPOINTS], side: Side) -> HandPose {
    solve_with(points, side, Fingers::default())
}

/// [`solve`] with a choice of the finger joints' rotation.
pub fn solve_with(points: &[[f64; 3]; KEYPOINTS], side: Side, fingers: Fingers) -> HandPose {
    let rest = rest_offsets(side);
    let mut degenerate = 0;
    let g0 = wrist_frame(points, side).unwrap_or_else(|| {
        degenerate += 1;
        Rotation3::identity()
    });
    let mut g = [g0; KEYPOINTS];
    let mut pose = [[0.0; 3]; JOINTS];
    for j in 1..=JOINTS {
        let c = CHILD[j - 1];
        let parent = g[PARENT[j]];
        let a = rest[c].normalize();
        let d = v3(&points[c]) - v3(&points[j]);
        let l = d.norm();
        let r = if finite(&d) && l > 1e-9 {
            let b = parent.inverse() * (d / l);
            if j <= 12 && fingers == Fingers::FlexSpread {
                let (f, s) = flex_spread_angles(&b, side);
                flex_spread(f, s, side)
            } else {
                swing(&a, &b)
            }
        } else {
            degenerate += 1;
            Rotation3::identity()
        };
        let aa = r.scaled_axis();
        pose[j - 1] = [aa.x, aa.y, aa.z];
        g[j] = parent * r;
    }
    HandPose {
        wrist: g0,
        pose,
        degenerate,
    }
}

/// Forward kinematics of the module docs: keypoints (m) of a hand of `length` m with the wrist
/// at `wrist` (m), hand frame `frame` and finger rotations `pose` (axis-angle, rad).
pub fn forward(
    wrist: &[f64; 3],
    frame: &Rotation3<f64>,
    pose: &[[f64; 3]; JOINTS],
    side: Side,
    length: f64,
) -> [[f64; 3]; KEYPOINTS] {
    let rest = rest_offsets(side);
    let mut g = [*frame; KEYPOINTS];
    let mut p = [v3(wrist); KEYPOINTS];
    for j in 1..KEYPOINTS {
        let par = PARENT[j];
        p[j] = p[par] + g[par] * (rest[j] * length);
        g[j] = if j <= JOINTS {
            g[par] * Rotation3::from_scaled_axis(v3(&pose[j - 1]))
        } else {
            g[par]
        };
    }
    p.map(|v| [v.x, v.y, v.z])
}

/// Hand length (m) of one frame: the least-squares scale of the rest bone lengths to the
/// observed ones, `Σ |p_j − p_par(j)| |o_j| / Σ |o_j|²` over the bones with finite ends;
/// `None` without any.
pub fn hand_length(points: &[[f64; 3]; KEYPOINTS], side: Side) -> Option<f64> {
    let rest = rest_offsets(side);
    let (mut num, mut den) = (0.0, 0.0);
    for j in 1..KEYPOINTS {
        let d = v3(&points[j]) - v3(&points[PARENT[j]]);
        if finite(&d) {
            num += d.norm() * rest[j].norm();
            den += rest[j].norm_squared();
        }
    }
    (den > 0.0).then(|| num / den)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rand_rot(rng: &mut ChaCha8Rng, max_angle: f64) -> Rotation3<f64> {
        let axis = Unit::new_normalize(Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ));
        Rotation3::from_axis_angle(&axis, rng.random_range(0.0..max_angle))
    }

    /// Frobenius distance of two rotation matrices (exact near 0, unlike acos-based angles).
    fn mdist(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
        (a.matrix() - b.matrix()).norm()
    }

    fn max_dist(a: &[[f64; 3]; KEYPOINTS], b: &[[f64; 3]; KEYPOINTS]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (v3(x) - v3(y)).norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn rest_hand_has_unit_length_and_mirrored_right_hand() {
        let l = rest_offsets(Side::Left);
        let r = rest_offsets(Side::Right);
        let middle: f64 = [4, 5, 6, 18].iter().map(|&j| l[j].norm()).sum();
        assert!((middle - 1.0).abs() < 1e-12);
        for j in 0..KEYPOINTS {
            assert_eq!((l[j].x, -l[j].y, l[j].z), (r[j].x, r[j].y, r[j].z));
        }
        assert!((l[15].norm() - 0.17).abs() < 1e-12);
        for (j, &c) in CHILD.iter().enumerate() {
            assert_eq!(PARENT[c], j + 1, "child {c} of joint {}", j + 1);
        }
        for (j, &p) in PARENT.iter().enumerate().skip(1) {
            assert_eq!(ipet_core::skeleton::MANO_PARENTS[j], p as i32);
        }
    }

    #[test]
    fn swing_maps_a_to_b_without_twist() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let a = rand_rot(&mut rng, 3.1) * Vector3::y();
            let b = rand_rot(&mut rng, 3.1) * Vector3::x();
            let r = swing(&a, &b);
            assert!((r * a - b).norm() < 1e-12);
            // a swing's axis is perpendicular to a
            let aa = r.scaled_axis();
            assert!(aa.dot(&a).abs() < 1e-9 * (1.0 + aa.norm()));
        }
        let a = Vector3::new(0.0, 0.6, 0.8);
        assert!((swing(&a, &-a) * a + a).norm() < 1e-12);
        assert_eq!(swing(&a, &a), Rotation3::identity());
    }

    #[test]
    fn flexion_and_spread_come_back_from_the_bone_direction() {
        for side in [Side::Left, Side::Right] {
            let a = rest_offsets(side)[2].normalize();
            for &flex in &[-0.4, 0.0, 0.3, 1.2, 1.5, 1.9, 2.8] {
                for &spread in &[-1.2, -0.3, 0.0, 0.25, 1.0] {
                    let r = flex_spread(flex, spread, side);
                    let (f, s) = flex_spread_angles(&(r * a), side);
                    assert!(
                        (f - flex).abs() < 1e-12 && (s - spread).abs() < 1e-12,
                        "{side:?} {flex} {spread}: {f} {s}"
                    );
                }
            }
            // straight along the palm normal: no spread
            let (f, s) = flex_spread_angles(&-Vector3::z(), side);
            assert!((f - std::f64::consts::FRAC_PI_2).abs() < 1e-12 && s == 0.0);
        }
        // the right hand is the mirror image of the left: synth's mirror of the quaternion
        let l = flex_spread(0.7, 0.2, Side::Left).scaled_axis();
        let r = flex_spread(0.7, 0.2, Side::Right).scaled_axis();
        assert!((r - Vector3::new(-l.x, l.y, -l.z)).norm() < 1e-12);
    }

    /// A hand-built chain: random hand frames and anatomical poses (fingers `Rz(s) Rx(−f)`,
    /// thumb swings) are recovered exactly; with arbitrary rotations (roll included) the
    /// keypoints are reproduced exactly and the first joints of each finger differ only by a
    /// roll about their rest bone.
    #[test]
    fn ik_recovers_anatomical_poses_and_reproduces_rolled_hands() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for side in [Side::Left, Side::Right] {
            let rest = rest_offsets(side);
            for trial in 0..60 {
                let frame = rand_rot(&mut rng, 3.1);
                let wrist = [0.3, -1.2, 1.1];
                let len = 0.17 + 0.03 * rng.random::<f64>();
                let rolled = trial % 3 == 2;
                let fingers = if trial % 3 == 1 {
                    Fingers::Swing
                } else {
                    Fingers::FlexSpread
                };
                let pose: [[f64; 3]; JOINTS] = std::array::from_fn(|j| {
                    let a = rest[CHILD[j]].normalize();
                    let r = if rolled {
                        rand_rot(&mut rng, 1.5)
                    } else if j < 12 && fingers == Fingers::FlexSpread {
                        flex_spread(
                            rng.random_range(-0.3..1.6),
                            rng.random_range(-0.4..0.4),
                            side,
                        )
                    } else {
                        // a random axis perpendicular to the rest bone: a swing
                        let t = Vector3::new(
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                        );
                        let axis = Unit::new_normalize(t - a * a.dot(&t));
                        Rotation3::from_axis_angle(&axis, rng.random_range(0.0..1.5))
                    };
                    let v = r.scaled_axis();
                    [v.x, v.y, v.z]
                });
                let kp = forward(&wrist, &frame, &pose, side, len);
                let ik = solve_with(&kp, side, fingers);
                assert_eq!(ik.degenerate, 0);
                assert!(mdist(&ik.wrist, &frame) < 1e-9);
                let back = forward(&wrist, &ik.wrist, &ik.pose, side, len);
                assert!(max_dist(&kp, &back) < 1e-12, "{side:?} trial {trial}");
                assert!((hand_length(&kp, side).unwrap() - len).abs() < 1e-12);
                for j in 0..JOINTS {
                    let rt = Rotation3::from_scaled_axis(v3(&pose[j]));
                    let ri = Rotation3::from_scaled_axis(v3(&ik.pose[j]));
                    if !rolled {
                        assert!(
                            mdist(&rt, &ri) < 1e-9,
                            "joint {}: {}",
                            j + 1,
                            mdist(&rt, &ri)
                        );
                    } else if PARENT[j + 1] == 0 {
                        // R_ik^-1 R_true fixes the rest bone: a pure roll about it
                        let a = rest[CHILD[j]].normalize();
                        let t = ri.inverse() * rt;
                        assert!((t * a - a).norm() < 1e-9);
                    }
                }
            }
        }
    }

    #[test]
    fn degenerate_bones_stay_at_rest() {
        let frame = Rotation3::from_euler_angles(0.2, -0.4, 1.0);
        let mut kp = forward(&[0.0; 3], &frame, &[[0.0; 3]; JOINTS], Side::Left, 0.19);
        kp[17] = kp[3]; // index tip on index3
        kp[9] = [f64::NAN; 3]; // pinky3 lost: pinky2 and pinky3 have no direction
        let ik = solve(&kp, Side::Left);
        assert_eq!(ik.degenerate, 3);
        assert!(mdist(&ik.wrist, &frame) < 1e-9);
        assert_eq!(ik.pose[2], [0.0; 3]);
        assert!(ik.pose.iter().flatten().all(|v| v.abs() < 1e-9));
        // no knuckles: identity frame
        let mut lost = kp;
        for k in KNUCKLES {
            lost[k] = [f64::NAN; 3];
        }
        assert!(wrist_frame(&lost, Side::Left).is_none());
    }

    /// The IK round trip on a synthetic session's ground truth (`gt/human.npz` `hands` and
    /// `hand_pose`, made by `synth::human` with the rest hand this module copies).
    #[test]
    fn synthetic_ground_truth_hands_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let cfg = synth::generate::SynthConfig {
            out: d.path().to_path_buf(),
            sessions: 1,
            seconds: 4.0,
            fps: 30.0,
            seed: 4,
            cameras: 4,
            ..Default::default()
        };
        synth::generate::generate_dataset(&cfg, &|_| {}).unwrap();
        let gt = d.path().join("sessions/s0001/gt/human.npz");
        let mut z = ipet_core::npz::NpzIn::open(&gt).unwrap();
        let hands = z.f32("hands", &[None, Some(42), Some(3)]).unwrap();
        let hp = z
            .f32("hand_pose", &[None, Some(2), Some(15), Some(3)])
            .unwrap();
        let f = hands.shape()[0];
        assert_eq!(f, 120);
        let (mut worst_mm, mut worst_len, mut knuckle_mm) = (0.0f64, 0.0f64, 0.0f64);
        let (mut finger, mut thumb, mut swing_finger) = (Vec::new(), Vec::new(), Vec::new());
        for t in 0..f {
            for (h, side) in [Side::Left, Side::Right].into_iter().enumerate() {
                let kp: [[f64; 3]; KEYPOINTS] = std::array::from_fn(|j| {
                    std::array::from_fn(|k| f64::from(hands[[t, h * 21 + j, k]]))
                });
                let len = hand_length(&kp, side).unwrap();
                // every gt bone is the rest bone at one scale: the constants' lengths are synth's
                let rest = rest_offsets(side);
                for j in 1..KEYPOINTS {
                    let l = (v3(&kp[j]) - v3(&kp[PARENT[j]])).norm();
                    worst_len = worst_len.max((l - len * rest[j].norm()).abs());
                }
                let ik = solve(&kp, side);
                let sw = solve_with(&kp, side, Fingers::Swing);
                assert_eq!(ik.degenerate, 0);
                for &k in &KNUCKLES {
                    let m = v3(&kp[0]) + ik.wrist * (rest[k] * len);
                    knuckle_mm = knuckle_mm.max(1000.0 * (m - v3(&kp[k])).norm());
                }
                for r in [&ik, &sw] {
                    let back = forward(&kp[0], &r.wrist, &r.pose, side, len);
                    worst_mm = worst_mm.max(1000.0 * max_dist(&kp, &back));
                }
                for j in 0..JOINTS {
                    let g = Rotation3::from_scaled_axis(Vector3::new(
                        f64::from(hp[[t, h, j, 0]]),
                        f64::from(hp[[t, h, j, 1]]),
                        f64::from(hp[[t, h, j, 2]]),
                    ));
                    // the angle between two rotations, exact near 0: 2 asin(|R − G|_F / √8)
                    let deg = |p: &[f64; 3]| {
                        let r = Rotation3::from_scaled_axis(v3(p));
                        (2.0 * (mdist(&g, &r) / 8f64.sqrt()).min(1.0).asin()).to_degrees()
                    };
                    if j < 12 {
                        finger.push(deg(&ik.pose[j]));
                        swing_finger.push(deg(&sw.pose[j]));
                    } else {
                        thumb.push(deg(&ik.pose[j]));
                    }
                }
            }
        }
        let stats = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            (v[v.len() / 2], v[v.len() - 1])
        };
        let (fm, fx) = stats(&mut finger);
        let (tm, tx) = stats(&mut thumb);
        let (sm, sx) = stats(&mut swing_finger);
        println!(
            "hand IK round trip on gt: keypoints max {worst_mm:.4} mm, knuckle fit max {knuckle_mm:.4} mm, bone length max {:.4} mm; rotation vs gt hand_pose: fingers median {fm:.4} max {fx:.4} deg (swing IK: median {sm:.2} max {sx:.2}), thumb median {tm:.2} max {tx:.2} deg",
            1000.0 * worst_len
        );
        assert!(worst_mm < 2.0, "keypoints reproduced within {worst_mm} mm");
        assert!(
            knuckle_mm < 0.05,
            "knuckles off by {knuckle_mm} mm: rest constants"
        );
        assert!(
            worst_len < 5e-5,
            "bone lengths off by {worst_len} m: rest constants"
        );
        // synth's fingers are flexion after spread: they come back (float32 storage)
        assert!(fx < 0.01, "finger rotations up to {fx} deg from gt");
        // the thumb's roll is not observable: the next joints take it
        assert!(
            tm < 2.0 && tx < 10.0,
            "thumb rotations median {tm} max {tx} deg"
        );
    }
}
