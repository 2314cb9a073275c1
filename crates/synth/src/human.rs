//! The human: an SMPL-topology body, two MANO hands and the egocentric (glasses) camera,
//! animated from the session [`Script`].
//!
//! ## Skeleton and rest pose
//! The body has the 24 SMPL joints in SMPL order with SMPL's parents
//! ([`ipet_core::skeleton::SMPL_PARENTS`]). Its rest pose is a **T-pose facing +x, z up**
//! (left of the body = +y), standing on the ground plane z = 0, with SMPL-like proportions for
//! a 1.75 m person scaled uniformly by `height / 1.75`: arms horizontal along ±y with the palms
//! down and the thumbs forward, legs vertical, feet pointing +x. In that pose the pelvis joint is
//! at 0.955·s m, the ankles at 0.075·s m, the foot (toe) joints at 0.02·s m and the head joint at
//! 1.57·s m (≈ 0.9·height), with `s = height / 1.75`.
//!
//! Rotations follow SMPL: `local_rotations[f, j]` is the axis-angle of joint `j` relative to its
//! parent and rotates the bones to `j`'s children; row 0 is the global orientation of the pelvis
//! (including the heading yaw). [`forward_kinematics`] places the pelvis at the root translation
//! and every other joint at `p[parent] + G[parent] · rest_offsets[j]` with
//! `G[j] = G[parent] · R(local[j])`. Row 0 of `rest_offsets` is the rest pelvis position
//! relative to the ground point under it (it is informational; FK does not add it).
//!
//! ## Hands
//! Each hand has the 21 MANO keypoints (16 joints + 5 tips, [`ipet_core::skeleton::MANO_JOINTS`]
//! order), hand length (wrist to middle tip) 0.108·height. The MANO wrist is the body's wrist
//! joint and the hand frame is the body wrist joint's global rotation; the body's `*_hand` joint
//! coincides with the MANO `middle1` knuckle. In the rest frame the left hand's fingers point
//! +y, the right hand's −y, palms down (−z), thumbs forward (+x): the right hand is the mirror
//! image of the left (y → −y). `hand_pose` holds the local axis-angle of MANO joints 1..15.
//!
//! ## Egocentric camera
//! The glasses camera sits between the eyes, 8 cm (×s) in front of and 3 cm (×s) above the head
//! joint in the head frame, looking along the head's forward axis; `ego_rvec` is the OpenCV
//! world→camera Rodrigues vector (camera x right, y down, z along the gaze).
//!
//! ## Motion
//! - Root: [`Script::human_root`]. Feet follow a step planner: a foot is planted (it does not
//!   move at all) until it is lifted for a swing to where the body will be during its next
//!   stance; step frequency grows with speed (1.5–3.2 steps/s), double support shrinks and
//!   becomes a short flight phase above ≈2 m/s; the trailing heel lifts (the foot rolls over
//!   its toe) before toe-off; the pelvis is lowered as needed to keep the grounded legs within
//!   reach (this produces the bob). In-place turns and stops are stepped too. Legs use
//!   two-bone IK with the knee toward the toes; feet stay flat on the ground (ankle 7.5·s cm,
//!   toe 2·s cm) when standing. Walking adds arm swing (opposite to the legs), pelvis twist
//!   with thorax counter-rotation and a slight forward lean.
//! - Posture: `Crouch` lowers the pelvis by 35 %, shifts it back and leans the torso forward
//!   (≈40°). To reach a dog's withers (`Pat`, petting) or a paw (`PalmUp`) that is near and in
//!   front but out of arm's reach, the spine bends further (≤ 0.9 rad), turns toward it and,
//!   beyond that, the squat deepens (≤ 15·s cm).
//! - Gestures: see [`animate_human`]; each is blended in/out over ≈0.25 s / `gesture_speed`
//!   (back-to-back gestures of one arm crossfade), with the arm placed by two-bone IK (wrist
//!   targets blend by direction and distance from the shoulder), a hand orientation and a
//!   finger pose per gesture. Hand twist (pronation/supination) is carried by the elbow's
//!   rotation about the forearm, as in SMPL fits; the wrist keeps flexion/deviation.
//! - Idle: breathing, a slight sway, relaxed hands hanging with a slight elbow bend; the head
//!   looks at the dog's withers when dog keypoints are given (neck/head share the turn, yaw
//!   within ±1.2 rad and pitch within −1.0..0.6 rad of the chest, smoothed over ≈0.12 s),
//!   else ahead and slightly down; it also turns toward a `Point` / `Throw` target.
//!
//! Everything is a deterministic function of the script, the parameters and the dog keypoints.

use crate::geom::Capsule;
use crate::script::{
    smoothstep, wrap_angle, Activity, Gesture, GestureEvent, HumanPosture, HumanRoot, Script, Side,
};
use ipet_core::skeleton::{MANO_PARENTS, SMPL_PARENTS};
use nalgebra::{Matrix3, Quaternion, Rotation3, Unit, UnitQuaternion, Vector2, Vector3};
use ndarray::{Array2, Array3, Array4, ArrayView2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{PI, TAU};

type V3 = Vector3<f64>;
type Q = UnitQuaternion<f64>;

/// SMPL joint indices (see [`ipet_core::skeleton::SMPL_JOINTS`]).
pub mod joint {
    /// Pelvis (the root).
    pub const PELVIS: usize = 0;
    /// Left hip.
    pub const L_HIP: usize = 1;
    /// Right hip.
    pub const R_HIP: usize = 2;
    /// Lower spine.
    pub const SPINE1: usize = 3;
    /// Left knee.
    pub const L_KNEE: usize = 4;
    /// Right knee.
    pub const R_KNEE: usize = 5;
    /// Middle spine.
    pub const SPINE2: usize = 6;
    /// Left ankle.
    pub const L_ANKLE: usize = 7;
    /// Right ankle.
    pub const R_ANKLE: usize = 8;
    /// Upper spine (chest).
    pub const SPINE3: usize = 9;
    /// Left foot (toe) joint.
    pub const L_FOOT: usize = 10;
    /// Right foot (toe) joint.
    pub const R_FOOT: usize = 11;
    /// Neck.
    pub const NECK: usize = 12;
    /// Left collar.
    pub const L_COLLAR: usize = 13;
    /// Right collar.
    pub const R_COLLAR: usize = 14;
    /// Head.
    pub const HEAD: usize = 15;
    /// Left shoulder.
    pub const L_SHOULDER: usize = 16;
    /// Right shoulder.
    pub const R_SHOULDER: usize = 17;
    /// Left elbow.
    pub const L_ELBOW: usize = 18;
    /// Right elbow.
    pub const R_ELBOW: usize = 19;
    /// Left wrist.
    pub const L_WRIST: usize = 20;
    /// Right wrist.
    pub const R_WRIST: usize = 21;
    /// Left hand (at the middle-finger knuckle).
    pub const L_HAND: usize = 22;
    /// Right hand (at the middle-finger knuckle).
    pub const R_HAND: usize = 23;
}
use joint::*;

/// Parameters of one simulated person.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HumanParams {
    /// Body height in metres (1.5..1.95); all lengths scale with it.
    pub height: f64,
    /// Gesture tempo factor (0.8..1.25): scales cyclic gesture frequencies, throw timing and
    /// the blend-in/out time.
    pub gesture_speed: f64,
    /// Gesture amplitude factor (0.8..1.2): how far gesture poses depart from the idle pose and
    /// how large oscillations (beckon, circle, stroke) are.
    pub amplitude: f64,
    /// Dominant hand: it holds the toy in tug and pets during a petting activity.
    pub handedness: Side,
    /// Seed of the small per-person variations (stance, breathing, pose offsets, finger curl).
    pub seed: u64,
}

impl Default for HumanParams {
    fn default() -> Self {
        Self {
            height: 1.75,
            gesture_speed: 1.0,
            amplitude: 1.0,
            handedness: Side::Right,
            seed: 0,
        }
    }
}

/// The animated human of one session, `F` frames at the script's fps.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanTrack {
    /// (F,24,3) SMPL-order joint positions, world metres.
    pub joints: Array3<f32>,
    /// (24,3) offset of each joint from its parent in the rest pose (world axes of the rest
    /// T-pose); row 0 = pelvis rest position relative to the ground point under it.
    pub rest_offsets: Array2<f32>,
    /// (F,24,3) axis-angle of each joint relative to its parent; row 0 = global root
    /// orientation including the heading yaw.
    pub local_rotations: Array3<f32>,
    /// (F,3) pelvis position, world metres.
    pub root_translation: Array2<f32>,
    /// (F,42,3) MANO keypoints of both hands (left 0..21, right 21..42), world metres; each
    /// wrist equals the body's wrist joint.
    pub hands: Array3<f32>,
    /// (F,2,15,3) axis-angle of MANO joints 1..15 (index1-3, middle1-3, pinky1-3, ring1-3,
    /// thumb1-3) relative to their parents, left hand then right hand.
    pub hand_pose: Array4<f32>,
    /// (F,3) egocentric (glasses) camera centre, world metres.
    pub ego_position: Array2<f32>,
    /// (F,3) Rodrigues vector of the world→camera rotation (OpenCV: x right, y down, z gaze).
    pub ego_rvec: Array2<f32>,
}

impl HumanTrack {
    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.joints.shape()[0]
    }

    /// The body's occlusion proxy at `frame` (empty when out of range), in this order: lower
    /// torso (pelvis–spine3) and upper torso (spine3–neck), radius 0.15·s; head (a short
    /// capsule above the head joint), 0.10·s; left/right upper arm, 0.05·s; left/right forearm,
    /// 0.04·s; left/right thigh, 0.075·s; left/right shin, 0.055·s; where `s = height / 1.75`
    /// is recovered from the rest pelvis height in `rest_offsets`.
    pub fn capsules(&self, frame: usize) -> Vec<Capsule> {
        if frame >= self.frames() || self.joints.shape()[1] < 24 {
            return Vec::new();
        }
        let rest_z = self.rest_offsets.get((0, 2)).copied().unwrap_or(0.0) as f64;
        let s = if rest_z.is_finite() && rest_z > 0.1 {
            rest_z / PELVIS_REST_Z
        } else {
            1.0
        };
        let p = |j: usize| {
            V3::new(
                self.joints[[frame, j, 0]] as f64,
                self.joints[[frame, j, 1]] as f64,
                self.joints[[frame, j, 2]] as f64,
            )
        };
        let cap = |a: V3, b: V3, r: f64| Capsule {
            a,
            b,
            radius: r * s,
        };
        let head = p(HEAD);
        let head_up = safe_normalize(head - p(NECK), V3::z());
        vec![
            cap(p(PELVIS), p(SPINE3), 0.15),
            cap(p(SPINE3), p(NECK), 0.15),
            cap(
                head + head_up * (0.02 * s),
                head + head_up * (0.09 * s),
                0.10,
            ),
            cap(p(L_SHOULDER), p(L_ELBOW), 0.05),
            cap(p(R_SHOULDER), p(R_ELBOW), 0.05),
            cap(p(L_ELBOW), p(L_WRIST), 0.04),
            cap(p(R_ELBOW), p(R_WRIST), 0.04),
            cap(p(L_HIP), p(L_KNEE), 0.075),
            cap(p(R_HIP), p(R_KNEE), 0.075),
            cap(p(L_KNEE), p(L_ANKLE), 0.055),
            cap(p(R_KNEE), p(R_ANKLE), 0.055),
        ]
    }
}

// ---------------------------------------------------------------------------------------------
// Rest skeleton
// ---------------------------------------------------------------------------------------------

const REF_HEIGHT: f64 = 1.75;
const PELVIS_REST_Z: f64 = 0.955;
const HAND_LEN_PER_HEIGHT: f64 = 0.108;
/// Middle knuckle distance from the wrist, as a fraction of the hand length.
const MIDDLE1_FRAC: f64 = 0.45;

/// Rest offsets (parent → joint) of a 1.75 m person, T-pose facing +x, left = +y, z up.
const REST_175: [[f64; 3]; 24] = [
    [0.0, 0.0, PELVIS_REST_Z], // pelvis above the ground
    [0.0, 0.065, -0.09],       // left_hip
    [0.0, -0.065, -0.09],      // right_hip
    [-0.015, 0.0, 0.11],       // spine1
    [0.005, 0.0, -0.38],       // left_knee
    [0.005, 0.0, -0.38],       // right_knee
    [0.01, 0.0, 0.13],         // spine2
    [-0.025, 0.0, -0.41],      // left_ankle
    [-0.025, 0.0, -0.41],      // right_ankle
    [0.005, 0.0, 0.055],       // spine3
    [0.12, 0.0, -0.055],       // left_foot
    [0.12, 0.0, -0.055],       // right_foot
    [-0.02, 0.0, 0.22],        // neck
    [-0.01, 0.07, 0.115],      // left_collar
    [-0.01, -0.07, 0.115],     // right_collar
    [0.05, 0.0, 0.10],         // head
    [-0.01, 0.12, 0.045],      // left_shoulder
    [-0.01, -0.12, 0.045],     // right_shoulder
    [0.0, 0.26, 0.0],          // left_elbow
    [0.0, -0.26, 0.0],         // right_elbow
    [0.0, 0.25, 0.0],          // left_wrist
    [0.0, -0.25, 0.0],         // right_wrist
    [0.0, MIDDLE1_FRAC * HAND_LEN_PER_HEIGHT * REF_HEIGHT, 0.0], // left_hand
    [0.0, -MIDDLE1_FRAC * HAND_LEN_PER_HEIGHT * REF_HEIGHT, 0.0], // right_hand
];

fn rest_offsets_scaled(s: f64) -> [V3; 24] {
    let mut out = [V3::zeros(); 24];
    for (o, r) in out.iter_mut().zip(REST_175.iter()) {
        *o = V3::new(r[0], r[1], r[2]) * s;
    }
    out
}

fn parent_of(j: usize) -> Option<usize> {
    SMPL_PARENTS.get(j).and_then(|&p| usize::try_from(p).ok())
}

fn mano_parent(j: usize) -> Option<usize> {
    MANO_PARENTS.get(j).and_then(|&p| usize::try_from(p).ok())
}

/// Thumb directions of the left hand in its rest frame (x toward the thumb, y along the
/// fingers, z dorsal).
fn thumb_dirs() -> (V3, V3) {
    (
        safe_normalize(V3::new(0.62, 0.70, -0.35), V3::y()),
        safe_normalize(V3::new(0.45, 0.85, -0.28), V3::y()),
    )
}

/// MANO rest offsets (parent → keypoint) of one hand in the body's rest frame; `sigma` = +1 for
/// the left hand, −1 for the right (mirror y).
fn mano_rest(sigma: f64, hand_len: f64) -> [V3; 21] {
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

// ---------------------------------------------------------------------------------------------
// Small geometry
// ---------------------------------------------------------------------------------------------

fn rx(a: f64) -> Q {
    Q::from_axis_angle(&V3::x_axis(), a)
}
fn ry(a: f64) -> Q {
    Q::from_axis_angle(&V3::y_axis(), a)
}
fn rz(a: f64) -> Q {
    Q::from_axis_angle(&V3::z_axis(), a)
}

fn finite_or(x: f64, d: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        d
    }
}

fn v_finite(v: &V3) -> bool {
    v.iter().all(|c| c.is_finite())
}

fn safe_normalize(v: V3, fallback: V3) -> V3 {
    let n = v.norm();
    if n > 1e-9 && n.is_finite() {
        v / n
    } else {
        fallback
    }
}

/// Horizontal unit vector of `v`, or `fallback`.
fn horiz(v: V3, fallback: V3) -> V3 {
    safe_normalize(V3::new(v.x, v.y, 0.0), fallback)
}

fn any_perp(d: V3) -> V3 {
    let a = if d.x.abs() < 0.6 {
        V3::x()
    } else if d.y.abs() < 0.6 {
        V3::y()
    } else {
        V3::z()
    };
    safe_normalize(d.cross(&a), V3::y())
}

/// `n` made orthogonal to the unit vector `f`, normalised.
fn ortho(n: V3, f: V3) -> V3 {
    safe_normalize(n - f * n.dot(&f), any_perp(f))
}

fn quat_from_matrix(m: Matrix3<f64>) -> Q {
    let q = Q::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)).into_inner();
    let n = q.norm();
    if n > 1e-12 && n.is_finite() {
        Q::new_normalize(q)
    } else {
        Q::identity()
    }
}

/// The rotation taking the orthonormal pair (`d0`, `b0`) to (`d`, `b`).
fn rot_between_frames(d: V3, b: V3, d0: V3, b0: V3) -> Q {
    let f = Matrix3::from_columns(&[d, b, d.cross(&b)]);
    let f0 = Matrix3::from_columns(&[d0, b0, d0.cross(&b0)]);
    quat_from_matrix(f * f0.transpose())
}

/// Hand orientation: rest finger direction `f0` and palm normal `n0` to `f` and `n`.
fn orient(f: V3, n: V3, f0: V3, n0: V3) -> Q {
    let f = safe_normalize(f, f0);
    let n = ortho(n, f);
    rot_between_frames(f, n, f0, n0)
}

fn mirror_q(q: Q) -> Q {
    let c = q.into_inner();
    Q::new_normalize(Quaternion::new(c.w, -c.i, c.j, -c.k))
}

/// `min(a, b)` smoothed over `k`; never above `min(a, b)`.
fn smooth_min(a: f64, b: f64, k: f64) -> f64 {
    if !b.is_finite() {
        return a;
    }
    let m = a.min(b);
    m - k * (1.0 + (-(a - b).abs() / k).exp()).ln()
}

/// Two-bone IK: global rotations of the upper and lower bone (rest offsets `o1`, `o2` from the
/// upper joint `u`) that put the end at `target` (clamped to reach), the middle joint displaced
/// toward `pole`. `perp0` is the direction the middle joint displaces in the rest pose. Where
/// the pole is nearly along the limb, `prev` (the displacement direction used last frame) keeps
/// the bend plane from spinning; `prev` is updated.
fn two_bone(u: V3, target: V3, pole: V3, limb: (V3, V3, V3), prev: &mut Option<V3>) -> (Q, Q) {
    let (o1, o2, perp0) = limb;
    let l1 = o1.norm().max(1e-6);
    let l2 = o2.norm().max(1e-6);
    let dv = target - u;
    let dir = safe_normalize(dv, -V3::z());
    let dist = dv.norm().clamp((l1 - l2).abs() + 1e-4, (l1 + l2) * 0.9999);
    let pole = safe_normalize(pole, any_perp(dir));
    let mut p = pole - dir * pole.dot(&dir);
    let m = p.norm();
    if let Some(q) = *prev {
        let q = q - dir * q.dot(&dir);
        p += safe_normalize(q, V3::zeros()) * (2.0 * (0.5 - m)).max(0.0);
    }
    if p.norm() < 1e-6 || !v_finite(&p) {
        p = any_perp(dir);
    }
    let p = safe_normalize(p, any_perp(dir));
    *prev = Some(p);
    let a = (l1 * l1 - l2 * l2 + dist * dist) / (2.0 * dist);
    let h = (l1 * l1 - a * a).max(0.0).sqrt();
    let mid = u + dir * a + p * h;
    let end = u + dir * dist;
    let d1 = safe_normalize(mid - u, dir);
    let d2 = safe_normalize(end - mid, dir);
    let b = safe_normalize(dir.cross(&p), any_perp(dir));
    let d01 = safe_normalize(o1, V3::y());
    let d02 = safe_normalize(o2, V3::y());
    let b01 = safe_normalize(d01.cross(&perp0), any_perp(d01));
    let b02 = safe_normalize(d02.cross(&perp0), any_perp(d02));
    (
        rot_between_frames(d1, b, d01, b01),
        rot_between_frames(d2, b, d02, b02),
    )
}

// ---------------------------------------------------------------------------------------------
// Forward kinematics
// ---------------------------------------------------------------------------------------------

fn fk_body(rest: &[V3; 24], rots: &[Q; 24], root: V3) -> ([V3; 24], [Q; 24]) {
    let mut p = [V3::zeros(); 24];
    let mut g = [Q::identity(); 24];
    for j in 0..24 {
        match parent_of(j) {
            Some(par) if par < j => {
                p[j] = p[par] + g[par] * rest[j];
                g[j] = g[par] * rots[j];
            }
            _ => {
                p[j] = root;
                g[j] = rots[j];
            }
        }
    }
    (p, g)
}

fn read_row(a: ArrayView2<f32>, j: usize) -> V3 {
    let g = |k: usize| a.get((j, k)).copied().unwrap_or(0.0) as f64;
    V3::new(g(0), g(1), g(2))
}

/// SMPL forward kinematics: joint positions (24,3) from the rest offsets (24,3), local
/// axis-angle rotations (24,3, row 0 = global root orientation) and the pelvis position.
///
/// The pelvis is placed at `root_translation` (row 0 of `rest_offsets` is not added); every
/// other joint at `p[parent] + G[parent] · rest_offsets[j]`, `G[j] = G[parent] · R(local[j])`.
/// Missing rows or columns read as zero.
pub fn forward_kinematics(
    rest_offsets: &Array2<f32>,
    local_rotations: ArrayView2<f32>,
    root_translation: [f32; 3],
) -> Array2<f32> {
    let mut rest = [V3::zeros(); 24];
    let mut rots = [Q::identity(); 24];
    for j in 0..24 {
        rest[j] = read_row(rest_offsets.view(), j);
        rots[j] = Q::from_scaled_axis(read_row(local_rotations, j));
    }
    let root = V3::new(
        root_translation[0] as f64,
        root_translation[1] as f64,
        root_translation[2] as f64,
    );
    let (p, _) = fk_body(&rest, &rots, root);
    let mut out = Array2::<f32>::zeros((24, 3));
    for (j, pj) in p.iter().enumerate() {
        for k in 0..3 {
            out[[j, k]] = pj[k] as f32;
        }
    }
    out
}

fn fk_hand(offsets: &[V3; 21], pose: &[Q; 15], wrist: V3, wrist_rot: Q) -> [V3; 21] {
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

// ---------------------------------------------------------------------------------------------
// Fingers
// ---------------------------------------------------------------------------------------------

/// Finger articulation (radians): flexion of joints 1..3 of index, middle, pinky, ring (MANO
/// order), finger spread, thumb flexion 1..3 and thumb adduction (toward the index).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct FingerPose {
    flex: [[f64; 3]; 4],
    spread: f64,
    thumb: [f64; 3],
    thumb_add: f64,
}

impl FingerPose {
    fn uniform(f: [f64; 3], spread: f64, thumb: [f64; 3], thumb_add: f64) -> Self {
        Self {
            flex: [f; 4],
            spread,
            thumb,
            thumb_add,
        }
    }
    fn relaxed(curl: f64) -> Self {
        Self::uniform(
            [0.30 * curl, 0.40 * curl, 0.25 * curl],
            0.06,
            [0.15 * curl, 0.20 * curl, 0.15 * curl],
            0.05,
        )
    }
    fn fist() -> Self {
        Self::uniform([1.45, 1.65, 0.9], 0.0, [0.55, 0.7, 0.6], 0.1)
    }
    fn flat() -> Self {
        Self::uniform([0.0, 0.02, 0.0], -0.05, [0.0, 0.05, 0.0], 0.35)
    }
    fn open() -> Self {
        Self::uniform([0.08, 0.08, 0.04], 0.18, [0.0, 0.05, 0.05], -0.15)
    }
    fn point() -> Self {
        let mut p = Self::uniform([1.45, 1.65, 0.9], 0.0, [0.5, 0.6, 0.5], 0.15);
        p.flex[0] = [0.0, 0.02, 0.0];
        p
    }
    fn grip() -> Self {
        Self::uniform([0.75, 0.8, 0.5], 0.1, [0.35, 0.35, 0.3], 0.0)
    }
    fn pat() -> Self {
        Self::uniform([0.18, 0.2, 0.1], 0.05, [0.05, 0.1, 0.05], 0.2)
    }
    fn clap() -> Self {
        Self::uniform([0.05, 0.05, 0.02], 0.0, [0.0, 0.05, 0.0], 0.3)
    }
    fn beckon(c: f64) -> Self {
        let open = Self::uniform([0.1, 0.1, 0.05], 0.08, [0.1, 0.15, 0.1], 0.05);
        let curl = Self::uniform([1.25, 1.45, 0.85], 0.0, [0.2, 0.3, 0.2], 0.05);
        let mut p = open;
        p.scale(1.0 - c);
        p.axpy(&curl, c);
        p
    }
    fn axpy(&mut self, o: &FingerPose, w: f64) {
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
    fn scale(&mut self, k: f64) {
        let o = *self;
        *self = FingerPose::default();
        self.axpy(&o, k);
    }
    /// Local rotations of MANO joints 1..15 of the left hand (mirror for the right).
    fn locals_left(&self) -> [Q; 15] {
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

// ---------------------------------------------------------------------------------------------
// Per-person variation
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy)]
enum Fam {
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
const N_FAM: usize = 10;

#[derive(Debug, Clone)]
struct Persona {
    breath_f: f64,
    breath_ph: f64,
    sway_f: f64,
    sway_ph: f64,
    sway_amp: f64,
    curl: f64,
    toe_out: f64,
    half_width: f64,
    arm_swing: f64,
    head_pitch: f64,
    drift_ph: [f64; 2],
    var: [V3; N_FAM],
}

impl Persona {
    fn draw(seed: u64) -> Self {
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

// ---------------------------------------------------------------------------------------------
// Gesture schedule
// ---------------------------------------------------------------------------------------------

fn side_idx(s: Side) -> usize {
    match s {
        Side::Left => 0,
        Side::Right => 1,
    }
}

#[derive(Debug)]
struct Schedule<'a> {
    sides: [Vec<&'a GestureEvent>; 2],
    /// (start, end, contact time).
    claps: Vec<(f64, f64, f64)>,
    /// (start, end, activity) for the arm activities (tug, petting).
    acts: Vec<(f64, f64, Activity)>,
    ramp: f64,
}

/// Crossfade half-width between back-to-back gestures of one arm.
const XFADE_H: f64 = 0.125;
/// Largest gap between two gestures that still crossfades directly.
const XFADE_GAP: f64 = 0.3;

impl<'a> Schedule<'a> {
    fn new(script: &'a Script, gs: f64) -> Self {
        let mut sides: [Vec<&GestureEvent>; 2] = [Vec::new(), Vec::new()];
        let mut claps = Vec::new();
        for g in &script.gestures {
            if !(g.start.is_finite() && g.end.is_finite()) || g.end <= g.start {
                continue;
            }
            if g.gesture == Gesture::Clap {
                let tc = script.clap_time;
                let tc = if tc.is_finite() && tc >= g.start && tc <= g.end {
                    tc
                } else {
                    0.5 * (g.start + g.end)
                };
                claps.push((g.start, g.end, tc));
            } else {
                sides[side_idx(g.side)].push(g);
            }
        }
        for s in sides.iter_mut() {
            s.sort_by(|a, b| a.start.total_cmp(&b.start));
        }
        let tc = script.clap_time;
        if claps.is_empty() && tc.is_finite() && tc >= 0.0 && tc <= script.duration() {
            // The sync clap happens even when the script lists no Clap gesture.
            claps.push((tc - 0.6, tc + 0.5, tc));
        }
        let acts = script
            .activities
            .iter()
            .filter(|a| matches!(a.activity, Activity::Tug | Activity::Petting))
            .filter(|a| a.start.is_finite() && a.end.is_finite() && a.end > a.start)
            .map(|a| (a.start, a.end, a.activity))
            .collect();
        Self {
            sides,
            claps,
            acts,
            ramp: 0.25 / gs,
        }
    }

    /// Calls `fun(event, weight)` for each gesture of arm `side` with a positive weight at `t`.
    fn for_each(&self, side: usize, t: f64, mut fun: impl FnMut(&GestureEvent, f64)) {
        let list = &self.sides[side];
        for (i, e) in list.iter().enumerate() {
            if t < e.start - XFADE_GAP || t > e.end + XFADE_GAP {
                continue;
            }
            let dur = e.end - e.start;
            let r = self.ramp.min(0.5 * dur).max(1e-3);
            let w_in = match i.checked_sub(1).and_then(|k| list.get(k)) {
                Some(p) if (0.0..=XFADE_GAP).contains(&(e.start - p.end)) => {
                    let c = 0.5 * (e.start + p.end);
                    let h = XFADE_H
                        .min(0.5 * dur)
                        .min(0.5 * (p.end - p.start))
                        .max(1e-3);
                    smoothstep((t - (c - h)) / (2.0 * h))
                }
                _ => smoothstep((t - e.start) / r),
            };
            let w_out = match list.get(i + 1) {
                Some(n) if (0.0..=XFADE_GAP).contains(&(n.start - e.end)) => {
                    let c = 0.5 * (n.start + e.end);
                    let h = XFADE_H
                        .min(0.5 * dur)
                        .min(0.5 * (n.end - n.start))
                        .max(1e-3);
                    1.0 - smoothstep((t - (c - h)) / (2.0 * h))
                }
                _ => smoothstep((e.end - t) / r),
            };
            let w = w_in * w_out;
            if w > 0.0 {
                fun(e, w);
            }
        }
    }

    /// Clap weight and contact time at `t`.
    fn clap(&self, t: f64) -> (f64, f64) {
        let mut best = (0.0, 0.0);
        for &(s, e, tc) in &self.claps {
            if t < s || t > e {
                continue;
            }
            let r_in = self.ramp.min(tc - s).max(0.02);
            let r_out = self.ramp.min(e - tc).max(0.02);
            let w = smoothstep((t - s) / r_in) * smoothstep((e - t) / r_out);
            if w > best.0 {
                best = (w, tc);
            }
        }
        best
    }

    /// Arm activity of the dominant hand at `t`: (activity, weight, time since its start).
    fn activity(&self, t: f64) -> Option<(Activity, f64, f64)> {
        let mut best: Option<(Activity, f64, f64)> = None;
        for &(s, e, a) in &self.acts {
            if t < s || t > e {
                continue;
            }
            let r = 0.4f64.min(0.5 * (e - s)).max(1e-3);
            let w = smoothstep((t - s) / r) * smoothstep((e - t) / r);
            if best.is_none_or(|b| w > b.1) {
                best = Some((a, w, t - s));
            }
        }
        best
    }
}

// ---------------------------------------------------------------------------------------------
// Arm goals
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy)]
struct DogFrame {
    withers: V3,
    tail: V3,
    paw: [V3; 2],
    nose: V3,
}

fn dog_frame(dog: Option<&Array3<f32>>, f: usize) -> Option<DogFrame> {
    let d = dog?;
    let sh = d.shape();
    if sh[0] == 0 || sh[1] < 18 || sh[2] < 3 {
        return None;
    }
    let fi = f.min(sh[0] - 1);
    let p = |k: usize| {
        V3::new(
            d[[fi, k, 0]] as f64,
            d[[fi, k, 1]] as f64,
            d[[fi, k, 2]] as f64,
        )
    };
    let fr = DogFrame {
        withers: p(7),
        tail: p(6),
        paw: [p(16), p(17)],
        nose: p(4),
    };
    let ok = [fr.withers, fr.tail, fr.paw[0], fr.paw[1], fr.nose]
        .iter()
        .all(v_finite);
    ok.then_some(fr)
}

#[derive(Debug, Clone, Copy)]
enum HandSpec {
    /// World orientation of the hand.
    Global(Q),
    /// Orientation relative to the forearm (the wrist's local rotation).
    Local(Q),
}

#[derive(Debug, Clone, Copy)]
struct Goal {
    wrist: V3,
    pole: V3,
    hand: HandSpec,
    fingers: FingerPose,
}

/// Weighted blend of arm goals. Wrist targets blend as a direction and a distance from the
/// shoulder (so a blend of "down" and "up" swings the arm round instead of through the
/// shoulder), leaning toward `bias` where the directions disagree.
#[derive(Debug, Clone, Copy)]
struct Blend {
    w: f64,
    origin: V3,
    bias: V3,
    dir: V3,
    dist: f64,
    pole: V3,
    /// Weighted hand orientations (at most `MAX_HANDS`; extra weight goes to the last).
    hands: [(f64, HandSpec); MAX_HANDS],
    nh: usize,
    fingers: FingerPose,
}

const MAX_HANDS: usize = 8;

fn acc_quat(acc: &mut Quaternion<f64>, q: Q, w: f64) {
    let qc = q.into_inner();
    let sgn = if acc.coords.dot(&qc.coords) < 0.0 {
        -1.0
    } else {
        1.0
    };
    *acc += qc * (w * sgn);
}

impl Blend {
    fn new(origin: V3, bias: V3) -> Self {
        Self {
            w: 0.0,
            origin,
            bias: safe_normalize(bias, V3::x()),
            dir: V3::zeros(),
            dist: 0.0,
            pole: V3::zeros(),
            hands: [(0.0, HandSpec::Local(Q::identity())); MAX_HANDS],
            nh: 0,
            fingers: FingerPose::default(),
        }
    }
    fn add(&mut self, g: &Goal, w: f64) {
        if w <= 0.0 || !w.is_finite() || !v_finite(&g.wrist) {
            return;
        }
        self.w += w;
        let o = g.wrist - self.origin;
        self.dir += safe_normalize(o, -V3::z()) * w;
        self.dist += o.norm() * w;
        self.pole += safe_normalize(g.pole, -V3::z()) * w;
        self.fingers.axpy(&g.fingers, w);
        if self.nh < MAX_HANDS {
            self.hands[self.nh] = (w, g.hand);
            self.nh += 1;
        } else {
            self.hands[MAX_HANDS - 1].0 += w;
        }
    }
    fn scale(&mut self, k: f64) {
        self.w *= k;
        self.dir *= k;
        self.dist *= k;
        self.pole *= k;
        for h in self.hands.iter_mut() {
            h.0 *= k;
        }
        self.fingers.scale(k);
    }
    fn wrist(&self) -> V3 {
        if self.w <= 1e-12 {
            return self.origin;
        }
        let disagree = (self.w - self.dir.norm()).max(0.0);
        let dir = safe_normalize(self.dir + self.bias * (0.5 * disagree), self.bias);
        self.origin + dir * (self.dist / self.w)
    }
    fn pole(&self) -> V3 {
        safe_normalize(self.pole, -V3::z())
    }
    fn fingers(&self) -> FingerPose {
        let mut f = self.fingers;
        if self.w > 1e-12 {
            f.scale(1.0 / self.w);
        }
        f
    }
    /// Hand orientation relative to the forearm (global rotation `g_fore`), as a twist angle
    /// about the forearm axis `axis` (forearm frame) and the remaining swing: each goal's
    /// orientation is split so that twists blend as angles (palm down to palm up passes
    /// through thumb up) and swings as quaternions.
    fn hand_local(&self, g_fore: Q, axis: V3) -> (f64, Q) {
        let inv = g_fore.inverse();
        let mut theta = 0.0;
        let mut wsum = 0.0;
        let mut swing = Quaternion::default();
        for &(w, spec) in self.hands.iter().take(self.nh) {
            if w <= 0.0 {
                continue;
            }
            let r = match spec {
                HandSpec::Global(q) => inv * q,
                HandSpec::Local(q) => q,
            };
            let c = r.into_inner();
            let along = V3::new(c.i, c.j, c.k).dot(&axis);
            let th = wrap_angle(2.0 * along.atan2(c.w));
            let sw = r * Q::from_axis_angle(&Unit::new_unchecked(axis), th).inverse();
            theta += w * th;
            wsum += w;
            acc_quat(&mut swing, sw, w);
        }
        if wsum <= 1e-12 || swing.norm() <= 1e-12 {
            return (0.0, Q::identity());
        }
        (theta / wsum, Q::new_normalize(swing))
    }
}

/// What one frame's arm goals need.
#[derive(Debug)]
struct FrameCtx<'a> {
    t: f64,
    s: f64,
    yaw: f64,
    fwd: V3,
    left: V3,
    up: V3,
    /// Ground point under the root.
    root: V3,
    spine3: V3,
    gs: f64,
    amp: f64,
    hand_len: f64,
    persona: &'a Persona,
    dog: Option<DogFrame>,
}

#[derive(Debug, Clone, Copy)]
struct ArmCtx {
    /// +1 left arm, −1 right arm.
    sigma: f64,
    idx: usize,
    shoulder: V3,
    reach: f64,
    /// Walking arm swing angle (rad, + = forward).
    swing: f64,
}

/// Idle wrist offset from the shoulder (heading frame, ×s; y = outward).
const IDLE_WRIST: [f64; 3] = [0.03, 0.06, -0.49];

fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

impl FrameCtx<'_> {
    /// Heading-frame vector (forward, outward for the arm `sigma`, up) to world.
    fn hv(&self, sigma: f64, o: V3) -> V3 {
        self.fwd * o.x + self.left * (sigma * o.y) + self.up * o.z
    }
    /// Rest finger direction and palm normal of the hand `sigma`.
    fn rest_hand(sigma: f64) -> (V3, V3) {
        (V3::new(0.0, sigma, 0.0), -V3::z())
    }
    /// Global hand orientation from world finger direction `f` and palm normal `n`.
    fn hand_world(&self, sigma: f64, f: V3, n: V3) -> HandSpec {
        let (f0, n0) = Self::rest_hand(sigma);
        HandSpec::Global(orient(f, n, f0, n0))
    }
    /// Global hand orientation from heading-frame finger direction and palm normal.
    fn hand_h(&self, sigma: f64, f: [f64; 3], n: [f64; 3]) -> HandSpec {
        self.hand_world(sigma, self.hv(sigma, v3(f)), self.hv(sigma, v3(n)))
    }
    /// A shoulder-relative wrist pose `o` (heading frame, ×s), amplitude-scaled away from the
    /// idle pose, with the person's variation for the family.
    fn posed(&self, arm: &ArmCtx, fam: Fam, o: [f64; 3]) -> V3 {
        let idle = v3(IDLE_WRIST);
        let o = idle + (v3(o) - idle) * self.amp + self.persona.var[fam as usize];
        arm.shoulder + self.hv(arm.sigma, o * self.s)
    }
}

fn idle_goal(c: &FrameCtx, a: &ArmCtx) -> Goal {
    let al = a.swing;
    let d = 0.49 - 0.05 * al.sin().max(0.0);
    let drift = 0.004 * (TAU * 0.13 * c.t + c.persona.drift_ph[a.idx]).sin();
    let o = V3::new(
        IDLE_WRIST[0] + d * al.sin() + drift,
        IDLE_WRIST[1],
        -d * al.cos(),
    ) + c.persona.var[Fam::Idle as usize] * 0.5;
    Goal {
        wrist: a.shoulder + c.hv(a.sigma, o * c.s),
        pole: c.hv(a.sigma, V3::new(-1.0, 0.35, -0.1)),
        hand: HandSpec::Local(Q::identity()),
        fingers: FingerPose::relaxed(c.persona.curl),
    }
}

/// Pointing direction from the shoulder toward the ground point under `target`.
fn aim_dir(c: &FrameCtx, a: &ArmCtx, target: Option<Vector2<f64>>) -> V3 {
    let (az_rel, elev) = match target {
        Some(tg) if tg.x.is_finite() && tg.y.is_finite() => {
            let d = V3::new(tg.x, tg.y, 0.0) - a.shoulder;
            let az = wrap_angle(d.y.atan2(d.x) - c.yaw);
            let a_out = (a.sigma * az).clamp(-0.6, 1.9);
            let elev = d.z.atan2((d.x * d.x + d.y * d.y).sqrt()).clamp(-1.0, 0.25);
            (a.sigma * a_out, elev)
        }
        _ => (a.sigma * 0.2, -0.35),
    };
    let h = rz(c.yaw + az_rel) * V3::x();
    h * elev.cos() + c.up * elev.sin()
}

/// 1 when `p` is horizontally within bending reach of the person and in front, fading to 0
/// (from the root, so independent of the current lean).
fn dog_near(c: &FrameCtx, p: V3) -> f64 {
    let d = V3::new(p.x - c.root.x, p.y - c.root.y, 0.0);
    let ahead = safe_normalize(d, c.fwd).dot(&c.fwd);
    (1.0 - smoothstep((d.norm() - 0.9 * c.s) / (0.4 * c.s))) * smoothstep((ahead + 0.1) / 0.4)
}

fn pat_goal(c: &FrameCtx, a: &ArmCtx, tau: f64) -> Goal {
    let s = c.s;
    // Without a dog (or with one far out of reach, even bending over) the hand pats the air
    // low in front.
    let free = c.root + c.fwd * (0.5 * s) + c.left * (a.sigma * 0.12 * s) + c.up * (0.45 * s);
    let (palm_c, back) = match c.dog {
        Some(d) => {
            let on_dog = d.withers + c.up * (0.045 * s);
            let k = dog_near(c, d.withers);
            (
                free * (1.0 - k) + on_dog * k,
                safe_normalize(
                    c.fwd * (1.0 - k) + horiz(d.tail - d.withers, c.fwd) * k,
                    c.fwd,
                ),
            )
        }
        None => (free, c.fwd),
    };
    let phase = TAU * 1.1 * c.gs * tau;
    let stroke =
        back * (0.06 * c.amp * s * phase.sin()) + c.up * (0.02 * s * (-phase.cos()).max(0.0));
    let fdir = horiz(palm_c - a.shoulder, c.fwd);
    let f = fdir * 0.15f64.cos() - c.up * 0.15f64.sin();
    Goal {
        wrist: palm_c + stroke - fdir * (0.42 * c.hand_len) + c.up * (0.02 * s),
        pole: c.hv(a.sigma, V3::new(-0.4, 0.8, -0.2)),
        hand: c.hand_world(a.sigma, f, -c.up),
        fingers: FingerPose::pat(),
    }
}

/// Wrist target and finger direction for meeting the higher front paw, palm up.
fn paw_wrist(c: &FrameCtx, a: &ArmCtx) -> Option<(V3, V3)> {
    let d = c.dog?;
    let paw = if d.paw[0].z >= d.paw[1].z {
        d.paw[0]
    } else {
        d.paw[1]
    };
    let fdir = horiz(paw - a.shoulder, c.fwd);
    let palm = paw - c.up * (0.03 * c.s);
    Some((
        palm - fdir * (0.42 * c.hand_len) - c.up * (0.015 * c.s),
        fdir,
    ))
}

fn palm_up_goal(c: &FrameCtx, a: &ArmCtx) -> Goal {
    let low = c.posed(a, Fam::PalmUp, [0.36, 0.0, -0.32]);
    let f_low = c.hv(a.sigma, V3::new(1.0, -0.1, -0.1));
    let (wrist, f) = match paw_wrist(c, a) {
        Some((w_paw, fdir)) => {
            let dist = (w_paw - a.shoulder).norm();
            let wr = 1.0 - smoothstep((dist - 0.95 * a.reach) / (0.2 * a.reach));
            (
                low * (1.0 - wr) + w_paw * wr,
                f_low * (1.0 - wr) + fdir * wr,
            )
        }
        None => (low, f_low),
    };
    Goal {
        wrist,
        pole: c.hv(a.sigma, V3::new(-0.3, 0.4, -1.0)),
        hand: c.hand_world(a.sigma, f, c.up),
        fingers: FingerPose::open(),
    }
}

/// Throw keyframes over normalised throw time: (u, wrist offset ×s, elbow pole), heading frame
/// turned toward the target.
const THROW_KEYS: [(f64, [f64; 3], [f64; 3]); 6] = [
    (0.0, [0.05, 0.06, -0.49], [-1.0, 0.35, -0.1]),
    (0.2, [0.0, 0.40, -0.15], [-0.3, 0.3, -1.0]),
    (0.40, [-0.08, 0.24, 0.22], [0.0, 1.0, -1.0]),
    (0.55, [0.30, 0.02, 0.30], [0.0, 1.0, -0.2]),
    (0.75, [0.40, -0.12, -0.15], [0.0, 0.6, -1.0]),
    (1.0, [0.30, -0.05, -0.30], [-0.3, 0.5, -1.0]),
];

fn throw_key(u: f64) -> (V3, V3) {
    for w in THROW_KEYS.windows(2) {
        let (u0, p0, q0) = w[0];
        let (u1, p1, q1) = w[1];
        if u <= u1 {
            let k = smoothstep((u - u0) / (u1 - u0));
            let (a, b) = (v3(p0), v3(p1));
            let dir = safe_normalize(a.normalize() * (1.0 - k) + b.normalize() * k, b);
            let dist = a.norm() * (1.0 - k) + b.norm() * k;
            return (dir * dist, v3(q0) + (v3(q1) - v3(q0)) * k);
        }
    }
    let (_, p, q) = THROW_KEYS[THROW_KEYS.len() - 1];
    (v3(p), v3(q))
}

fn throw_goal(c: &FrameCtx, a: &ArmCtx, ev: &GestureEvent, t: f64) -> Goal {
    let dur = (ev.end - ev.start).max(1e-3);
    let t_throw = dur.min(1.3 / c.gs);
    let u = ((t - ev.start) / t_throw).clamp(0.0, 1.0);
    let az_rel = match ev.target {
        Some(tg) if tg.x.is_finite() && tg.y.is_finite() => {
            let d = V3::new(tg.x, tg.y, 0.0) - a.shoulder;
            wrap_angle(d.y.atan2(d.x) - c.yaw).clamp(-1.0, 1.0)
        }
        _ => 0.0,
    };
    let (o, pole) = throw_key(u);
    let idle = v3(IDLE_WRIST);
    let o = idle + (o - idle) * c.amp + c.persona.var[Fam::Throw as usize];
    let turn = rz(az_rel);
    let hv = |v: V3| turn * c.hv(a.sigma, v);
    let open = smoothstep((u - 0.5) / 0.08);
    let mut fingers = FingerPose::grip();
    fingers.scale(1.0 - open);
    fingers.axpy(&FingerPose::open(), open);
    Goal {
        wrist: a.shoulder + hv(o * c.s),
        pole: hv(pole),
        hand: HandSpec::Local(rx(0.0)),
        fingers,
    }
}

fn tug_goal(c: &FrameCtx, a: &ArmCtx, tau: f64) -> Goal {
    let (base, toward) = match c.dog {
        Some(d) => {
            let toward = horiz(a.shoulder - d.nose, -c.fwd);
            (d.nose + toward * (0.22 * c.s), toward)
        }
        None => (c.posed(a, Fam::Tug, [0.38, 0.02, -0.30]), -c.fwd),
    };
    let pull = (TAU * 1.4 * c.gs * tau).sin() * 0.04 * c.amp * c.s;
    Goal {
        wrist: base + toward * pull,
        pole: c.hv(a.sigma, V3::new(-0.3, 0.5, -1.0)),
        hand: HandSpec::Local(Q::identity()),
        fingers: FingerPose::fist(),
    }
}

fn clap_goal(c: &FrameCtx, a: &ArmCtx, t: f64, tc: f64) -> Goal {
    let s = c.s;
    let contact = 0.03 * s;
    let open = 0.32 * s;
    let sep = contact + (open - contact) * smoothstep((t - tc).abs() / (0.22 / c.gs));
    let mid = c.spine3 + c.fwd * (0.30 * s) + c.up * (0.08 * s);
    Goal {
        wrist: mid + c.left * (a.sigma * 0.5 * sep),
        pole: c.hv(a.sigma, V3::new(-0.3, 0.8, -0.7)),
        hand: c.hand_h(a.sigma, [0.8, 0.0, 0.6], [0.0, -1.0, 0.0]),
        fingers: FingerPose::clap(),
    }
}

fn gesture_goal(ev: &GestureEvent, c: &FrameCtx, a: &ArmCtx) -> Goal {
    let tau = c.t - ev.start;
    let sg = a.sigma;
    match ev.gesture {
        Gesture::Fist | Gesture::FlatPalm => Goal {
            wrist: c.posed(a, Fam::Raised, [0.30, -0.05, -0.12]),
            pole: c.hv(sg, V3::new(-0.2, 0.45, -1.0)),
            hand: c.hand_h(sg, [0.12, 0.0, 1.0], [1.0, 0.0, -0.12]),
            fingers: if ev.gesture == Gesture::Fist {
                FingerPose::fist()
            } else {
                FingerPose::flat()
            },
        },
        Gesture::PointDown => {
            let d = safe_normalize(V3::new(0.55, 0.12, -0.83), -V3::z()) * 0.49;
            Goal {
                wrist: c.posed(a, Fam::PointDown, [d.x, d.y, d.z]),
                pole: c.hv(sg, V3::new(-0.6, 0.6, -0.3)),
                hand: c.hand_h(sg, [0.35, 0.05, -0.94], [-0.94, 0.0, -0.35]),
                fingers: FingerPose::point(),
            }
        }
        Gesture::Point => {
            let dir = aim_dir(c, a, ev.target);
            let var = c.hv(sg, c.persona.var[Fam::Point as usize] * (0.5 * c.s));
            Goal {
                wrist: a.shoulder + dir * (0.96 * a.reach) + var,
                pole: c.hv(sg, V3::new(-0.2, 0.6, -0.8)),
                hand: c.hand_world(sg, dir, -c.up),
                fingers: FingerPose::point(),
            }
        }
        Gesture::Circle => {
            let th = sg * TAU * 0.9 * c.gs * tau;
            let r = 0.09 * c.amp;
            let o = V3::new(0.34 + r * th.cos(), -0.04 + r * th.sin(), -0.16)
                + c.persona.var[Fam::Circle as usize];
            Goal {
                wrist: a.shoulder + c.hv(sg, o * c.s),
                pole: c.hv(sg, V3::new(-0.2, 0.5, -1.0)),
                hand: c.hand_h(sg, [0.5, 0.0, -0.85], [-0.85, 0.0, -0.5]),
                fingers: FingerPose::point(),
            }
        }
        Gesture::PalmUp => palm_up_goal(c, a),
        Gesture::Beckon => {
            let cyc = 0.5 - 0.5 * (TAU * 1.5 * c.gs * tau).cos();
            let base = c.posed(a, Fam::Beckon, [0.38, -0.02, -0.15]);
            let beta = 0.5 * cyc;
            Goal {
                wrist: base + c.hv(sg, V3::new(-0.06, 0.0, 0.02) * (cyc * c.amp * c.s)),
                pole: c.hv(sg, V3::new(-0.2, 0.4, -1.0)),
                hand: c.hand_h(
                    sg,
                    [beta.cos(), -0.05, beta.sin()],
                    [-beta.sin(), 0.0, beta.cos()],
                ),
                fingers: FingerPose::beckon(cyc),
            }
        }
        Gesture::RaiseArm => Goal {
            wrist: c.posed(a, Fam::Raise, [0.06, 0.10, 0.47]),
            pole: c.hv(sg, V3::new(0.1, 1.0, 0.0)),
            hand: c.hand_h(sg, [0.1, 0.05, 1.0], [1.0, 0.0, -0.1]),
            fingers: FingerPose::open(),
        },
        Gesture::Throw => throw_goal(c, a, ev, c.t),
        Gesture::Pat => pat_goal(c, a, tau),
        // Claps are handled for both arms at once (see `Schedule::clap`).
        Gesture::Clap => clap_goal(c, a, c.t, 0.5 * (ev.start + ev.end)),
    }
}

// ---------------------------------------------------------------------------------------------
// Step planner
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy)]
struct Swing {
    from: V3,
    from_yaw: f64,
    from_pitch: f64,
    to: Vector2<f64>,
    to_yaw: f64,
    t0: f64,
    t1: f64,
    lift: f64,
}

#[derive(Debug, Clone, Copy)]
struct Foot {
    /// Ankle xy when the foot is flat on the ground.
    ankle: Vector2<f64>,
    yaw: f64,
    /// Heel lift (foot pitch about the toe, rad).
    heel: f64,
    swing: Option<Swing>,
}

/// Where a foot is at one frame.
#[derive(Debug, Clone, Copy)]
struct FootOut {
    ankle: V3,
    yaw: f64,
    pitch: f64,
    /// 1 on the ground, fading to 0 in mid-swing.
    ground: f64,
}

#[derive(Debug)]
struct Planner {
    feet: [Foot; 2],
    last_land: f64,
    last_foot: usize,
    s: f64,
    ankle_h: f64,
    /// Ankle → toe offset in the foot frame.
    foot_off: V3,
    half_width: f64,
    toe_out: f64,
}

fn root_at(script: &Script, t: f64) -> HumanRoot {
    let r = script.human_root(t);
    if r.pos.x.is_finite() && r.pos.y.is_finite() && r.yaw.is_finite() && r.speed.is_finite() {
        r
    } else {
        HumanRoot {
            pos: Vector2::zeros(),
            yaw: 0.0,
            speed: 0.0,
        }
    }
}

impl Planner {
    fn new(script: &Script, s: f64, persona: &Persona, rest: &[V3; 24]) -> Self {
        let ankle_h = rest[PELVIS].z + rest[L_HIP].z + rest[L_KNEE].z + rest[L_ANKLE].z;
        let mut p = Self {
            feet: [Foot {
                ankle: Vector2::zeros(),
                yaw: 0.0,
                heel: 0.0,
                swing: None,
            }; 2],
            last_land: f64::NEG_INFINITY,
            last_foot: 1,
            s,
            ankle_h,
            foot_off: rest[L_FOOT],
            half_width: persona.half_width,
            toe_out: persona.toe_out,
        };
        let r0 = root_at(script, 0.0);
        for i in 0..2 {
            let (pos, yaw) = p.neutral(&r0, i);
            p.feet[i].ankle = pos;
            p.feet[i].yaw = yaw;
        }
        p
    }

    fn neutral(&self, r: &HumanRoot, i: usize) -> (Vector2<f64>, f64) {
        let sigma = if i == 0 { 1.0 } else { -1.0 };
        let (sy, cy) = r.yaw.sin_cos();
        let fx = -0.02 * self.s;
        let ly = sigma * self.half_width * self.s;
        (
            r.pos + Vector2::new(cy * fx - sy * ly, sy * fx + cy * ly),
            r.yaw + sigma * self.toe_out,
        )
    }

    fn step_period(&self, v: f64) -> f64 {
        let cadence = (1.5 + 0.6 * v).clamp(1.5, 3.2) / self.s.sqrt();
        1.0 / cadence
    }

    fn foot_rot(yaw: f64, pitch: f64) -> Q {
        rz(yaw) * ry(pitch)
    }

    fn toe(&self, f: &Foot) -> V3 {
        V3::new(f.ankle.x, f.ankle.y, self.ankle_h) + rz(f.yaw) * self.foot_off
    }

    fn planted_ankle(&self, f: &Foot) -> V3 {
        self.toe(f) - Self::foot_rot(f.yaw, f.heel) * self.foot_off
    }

    fn update(&mut self, t: f64, script: &Script) -> [FootOut; 2] {
        for i in 0..2 {
            if let Some(sw) = self.feet[i].swing {
                if t >= sw.t1 - 1e-9 {
                    self.feet[i] = Foot {
                        ankle: sw.to,
                        yaw: sw.to_yaw,
                        heel: 0.0,
                        swing: None,
                    };
                    self.last_land = sw.t1;
                }
            }
        }
        let now = root_at(script, t);
        let v = now.speed.max(root_at(script, t + 0.3).speed);
        let period = self.step_period(v);
        // Double support shrinks with speed and turns into a flight phase when running.
        let run = smoothstep((v - 1.8) / 1.0);
        let t_ds = (0.22 - 0.35 * run) * period;
        let t_sw = period - t_ds;
        let land_off = 0.4 * (period + t_ds);
        let swinging = self.feet.iter().position(|f| f.swing.is_some());
        let ready = match swinging {
            Some(k) => self.feet[k]
                .swing
                .is_some_and(|sw| t >= sw.t1 + t_ds - 1e-9),
            None => t - self.last_land >= t_ds - 1e-9,
        };
        let both = self.feet.iter().all(|f| f.swing.is_some());
        if ready && !both {
            let r_target = root_at(script, t + t_sw + land_off);
            let mut best: Option<(usize, f64, Vector2<f64>, f64)> = None;
            for i in 0..2 {
                if swinging == Some(i) {
                    continue;
                }
                let f = &self.feet[i];
                let (np, ny) = self.neutral(&r_target, i);
                let d = (np - f.ankle).norm();
                let dy = wrap_angle(ny - f.yaw).abs();
                let mut e = (d / (0.04 * self.s)).max(dy / 0.25);
                if f.heel > 0.02 {
                    e += 10.0;
                }
                if i != self.last_foot {
                    e += 1e-3;
                }
                if best.is_none_or(|b| e > b.1) {
                    best = Some((i, e, np, ny));
                }
            }
            if let Some((i, e, np, ny)) = best {
                if e > 1.0 {
                    let f = self.feet[i];
                    let d = (np - f.ankle).norm();
                    self.feet[i].swing = Some(Swing {
                        from: self.planted_ankle(&f),
                        from_yaw: f.yaw,
                        from_pitch: f.heel,
                        to: np,
                        to_yaw: f.yaw + wrap_angle(ny - f.yaw),
                        t0: t,
                        t1: t + t_sw,
                        lift: (0.015 * self.s + 0.12 * d).min(0.09 * self.s),
                    });
                    self.last_foot = i;
                }
            }
        }
        // Heel-off of the stance foot that lifts next (walking only), while the other swings
        // and through the double support.
        let next = match self.feet.iter().position(|f| f.swing.is_some()) {
            Some(k) => self.feet[k].swing.map(|sw| (1 - k, sw.t1 + t_ds)),
            None if self.last_land.is_finite() => Some((1 - self.last_foot, self.last_land + t_ds)),
            None => None,
        };
        if let Some((i, t_lift)) = next {
            {
                let walk = smoothstep((v - 0.3) / 0.5);
                let fwd = V3::new(now.yaw.cos(), now.yaw.sin(), 0.0);
                let toe = self.toe(&self.feet[i]);
                let behind = -(toe - V3::new(now.pos.x, now.pos.y, 0.0)).dot(&fwd);
                let th = 0.7 * period;
                let heel = 0.9
                    * walk
                    * smoothstep((behind - 0.1 * self.s) / (0.2 * self.s))
                    * smoothstep((t - (t_lift - th)) / th);
                self.feet[i].heel = self.feet[i].heel.max(heel);
            }
        }
        let mut out = [FootOut {
            ankle: V3::zeros(),
            yaw: 0.0,
            pitch: 0.0,
            ground: 1.0,
        }; 2];
        for (o, f) in out.iter_mut().zip(self.feet.iter()) {
            *o = match f.swing {
                None => FootOut {
                    ankle: self.planted_ankle(f),
                    yaw: f.yaw,
                    pitch: f.heel,
                    ground: 1.0,
                },
                Some(sw) => {
                    let u = ((t - sw.t0) / (sw.t1 - sw.t0).max(1e-6)).clamp(0.0, 1.0);
                    let uh = smoothstep((u - 0.08) / 0.84);
                    let xy = sw.from.xy() + (sw.to - sw.from.xy()) * uh;
                    let z = sw.from.z + (self.ankle_h - sw.from.z) * uh + sw.lift * (PI * u).sin();
                    FootOut {
                        ankle: V3::new(xy.x, xy.y, z),
                        yaw: sw.from_yaw + (sw.to_yaw - sw.from_yaw) * uh,
                        pitch: sw.from_pitch * (1.0 - smoothstep(u / 0.5)),
                        ground: (1.0 - smoothstep(u / 0.25))
                            .max(1.0 - smoothstep((1.0 - u) / 0.25)),
                    }
                }
            };
        }
        out
    }
}

// ---------------------------------------------------------------------------------------------
// Pose builder
// ---------------------------------------------------------------------------------------------

#[derive(Debug)]
struct Builder<'a> {
    rest: &'a [V3; 24],
    local: [Q; 24],
    g: [Q; 24],
    p: [V3; 24],
}

impl<'a> Builder<'a> {
    fn new(rest: &'a [V3; 24]) -> Self {
        Self {
            rest,
            local: [Q::identity(); 24],
            g: [Q::identity(); 24],
            p: [V3::zeros(); 24],
        }
    }
    fn set_root(&mut self, pos: V3, q: Q) {
        self.p[PELVIS] = pos;
        self.g[PELVIS] = q;
        self.local[PELVIS] = q;
    }
    /// Position of joint `j` given its parent's current global transform.
    fn child_pos(&self, j: usize) -> V3 {
        match parent_of(j) {
            Some(par) => self.p[par] + self.g[par] * self.rest[j],
            None => self.p[PELVIS],
        }
    }
    fn set(&mut self, j: usize, q: Q) {
        if let Some(par) = parent_of(j) {
            self.p[j] = self.child_pos(j);
            self.g[j] = self.g[par] * q;
            self.local[j] = q;
        }
    }
    fn set_global(&mut self, j: usize, qg: Q) {
        if let Some(par) = parent_of(j) {
            self.p[j] = self.child_pos(j);
            self.local[j] = self.g[par].inverse() * qg;
            self.g[j] = qg;
        }
    }
}

/// (collar, shoulder, elbow, wrist, hand) per arm, left then right.
const ARMS: [[usize; 5]; 2] = [
    [L_COLLAR, L_SHOULDER, L_ELBOW, L_WRIST, L_HAND],
    [R_COLLAR, R_SHOULDER, R_ELBOW, R_WRIST, R_HAND],
];
/// (hip, knee, ankle, foot) per leg, left then right.
const LEGS: [[usize; 4]; 2] = [
    [L_HIP, L_KNEE, L_ANKLE, L_FOOT],
    [R_HIP, R_KNEE, R_ANKLE, R_FOOT],
];

// ---------------------------------------------------------------------------------------------
// Animation
// ---------------------------------------------------------------------------------------------

/// Animate the human of `script`.
///
/// `dog_keypoints` (F,20,3), AnimalPose order, is optional: with it the head looks at the
/// dog's withers (7), `Pat` strokes the withers, `PalmUp` meets the higher front paw (16/17)
/// when it is within reach and the tug toy is held at the nose (4). A shorter dog array reuses
/// its last frame; non-finite dog frames are ignored.
///
/// Gestures (per arm, from `script.gestures`), all blended in/out over ≈0.25 s / speed:
/// - `Fist` / `FlatPalm`: forearm raised in front of the chest, palm toward the front, the
///   same arm pose for both; fist = all fingers curled, flat = fingers extended and together.
/// - `Point`: arm extended toward the ground point under `target`, index extended, palm down.
/// - `PointDown`: arm down and forward, index pointing at the floor.
/// - `Circle`: index extended, the hand traces a horizontal circle in front of the chest.
/// - `PalmUp`: palm up, fingers open, at the higher front paw if reachable, else low forward.
/// - `Beckon`: arm forward, palm up; hand and fingers curl toward the body at 1.5 Hz × speed.
/// - `RaiseArm`: arm up over the head, open hand, palm forward.
/// - `Throw`: overhand wind-up, release toward `target`, follow-through; grip, then open.
/// - `Pat`: the palm on the withers (a few cm up), stroking along the back.
/// - `Clap` (either side's event drives both arms): the hands meet in front of the chest
///   exactly at `script.clap_time` (palms 3 cm·s apart) and are apart before/after. When the
///   script has no `Clap` event at all, a clap around `clap_time` is still performed.
///
/// Dominant-hand activities when no gesture uses that arm: `Tug` (fist gripping a toy held at
/// the dog's nose, pulling back and forth) and `Petting` (as `Pat`, unless the other hand is
/// already patting). Point / throw targets outside the comfortable range (behind, far across
/// the body) are clamped; a far-away dog is patted "in the air" low in front.
pub fn animate_human(
    script: &Script,
    params: &HumanParams,
    dog_keypoints: Option<&Array3<f32>>,
) -> HumanTrack {
    let n = script.frames;
    let fps = if script.fps.is_finite() && script.fps > 0.0 {
        script.fps
    } else {
        60.0
    };
    let height = finite_or(params.height, REF_HEIGHT).clamp(0.8, 2.4);
    let s = height / REF_HEIGHT;
    let gs = finite_or(params.gesture_speed, 1.0).clamp(0.3, 3.0);
    let amp = finite_or(params.amplitude, 1.0).clamp(0.3, 2.0);
    let persona = Persona::draw(params.seed);
    let rest = rest_offsets_scaled(s);
    let hand_len = HAND_LEN_PER_HEIGHT * height;
    let hand_rest = [mano_rest(1.0, hand_len), mano_rest(-1.0, hand_len)];
    let sched = Schedule::new(script, gs);
    let dominant = side_idx(params.handedness);
    let mut planner = Planner::new(script, s, &persona, &rest);
    let reach_arm = rest[L_ELBOW].norm() + rest[L_WRIST].norm();
    let leg_len = rest[L_KNEE].norm() + rest[L_ANKLE].norm();
    let ego_off = V3::new(0.08 * s, 0.0, 0.03 * s);

    let mut rest_offsets = Array2::<f32>::zeros((24, 3));
    let mut rest32 = [V3::zeros(); 24];
    for (j, r) in rest.iter().enumerate() {
        for k in 0..3 {
            rest_offsets[[j, k]] = r[k] as f32;
        }
        rest32[j] = read_row(rest_offsets.view(), j);
    }

    let mut joints = Array3::<f32>::zeros((n, 24, 3));
    let mut local_rotations = Array3::<f32>::zeros((n, 24, 3));
    let mut root_translation = Array2::<f32>::zeros((n, 3));
    let mut hands = Array3::<f32>::zeros((n, 42, 3));
    let mut hand_pose = Array4::<f32>::zeros((n, 2, 15, 3));
    let mut ego_position = Array2::<f32>::zeros((n, 3));
    let mut ego_rvec = Array2::<f32>::zeros((n, 3));

    let mut gaze: Option<(f64, f64)> = None;
    let mut arm_prev: [Option<V3>; 2] = [None; 2];
    let mut leg_prev: [Option<V3>; 2] = [None; 2];
    let gaze_alpha = 1.0 - (-(1.0 / fps) / 0.12).exp();

    for f in 0..n {
        let t = f as f64 / fps;
        let root = root_at(script, t);
        let yaw = root.yaw;
        let (sy, cy) = yaw.sin_cos();
        let fwd = V3::new(cy, sy, 0.0);
        let left = V3::new(-sy, cy, 0.0);
        let up = V3::z();
        let (posture, pw) = script.posture_at(t);
        let wc = if posture == HumanPosture::Crouch {
            finite_or(pw, 0.0).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let wf = smoothstep((root.speed - 0.05) / 0.3);
        let feet = planner.update(t, script);
        let dog = dog_frame(dog_keypoints, f);

        // Gait signal: +1 with the left foot ahead.
        let rel = (feet[0].ankle - feet[1].ankle).dot(&fwd);
        let gait = (rel / (0.3 * s)).clamp(-1.0, 1.0) * wf;
        let breath = (TAU * persona.breath_f * t + persona.breath_ph).sin();
        let still = 1.0 - wf;
        let sway_l =
            persona.sway_amp * s * (TAU * persona.sway_f * t + persona.sway_ph).sin() * still;
        let sway_f = 0.6
            * persona.sway_amp
            * s
            * (TAU * persona.sway_f * 1.37 * t + 2.0 * persona.sway_ph).sin()
            * still;

        // Pelvis.
        let twist = -0.10 * gait;
        let q0 = rz(yaw + twist) * ry(0.04 * wf + 0.30 * wc);
        let root_xy = V3::new(root.pos.x, root.pos.y, 0.0);
        let mut pelvis = root_xy + fwd * (-0.12 * s * wc + sway_f) + left * sway_l;
        let z_base = rest[PELVIS].z * (1.0 - 0.35 * wc) - 0.02 * s * wf;
        pelvis.z = z_base;
        let mut z_lim = f64::INFINITY;
        for (i, leg) in LEGS.iter().enumerate() {
            let hp = pelvis + q0 * rest[leg[0]];
            let a = feet[i].ankle;
            let dh = ((hp.x - a.x).powi(2) + (hp.y - a.y).powi(2)).sqrt();
            let rmax = 0.995 * leg_len;
            let vz = if dh < rmax {
                (rmax * rmax - dh * dh).sqrt()
            } else {
                0.0
            };
            // A foot in the air does not hold the pelvis down.
            let slack = (1.0 - feet[i].ground) * 0.5 * s;
            z_lim = z_lim.min(pelvis.z + (a.z + vz - hp.z) + slack);
        }
        pelvis.z = smooth_min(z_base, z_lim, 0.01 * s).max(0.45 * rest[PELVIS].z);

        let mut b = Builder::new(&rest);
        b.set_root(pelvis, q0);
        let mut ctx = FrameCtx {
            t,
            s,
            yaw,
            fwd,
            left,
            up,
            root: root_xy,
            spine3: V3::zeros(),
            gs,
            amp,
            hand_len,
            persona: &persona,
            dog,
        };
        // Weight of explicit Pat gestures per arm.
        let mut pat_w = [0.0f64; 2];
        for (idx, pw) in pat_w.iter_mut().enumerate() {
            sched.for_each(idx, t, |ev, w| {
                if ev.gesture == Gesture::Pat {
                    *pw += w;
                }
            });
        }
        // Reaching down to the dog (pat, petting, palm up to a paw): per-arm weight, gesture
        // time and whether it is a paw.
        let mut w_reach = [0.0f64; 2];
        let mut pat_tau = [0.0f64; 2];
        let mut to_paw = [false; 2];
        if dog.is_some() {
            for (idx, ((wr, tau), paw)) in w_reach
                .iter_mut()
                .zip(pat_tau.iter_mut())
                .zip(to_paw.iter_mut())
                .enumerate()
            {
                sched.for_each(idx, t, |ev, w| match ev.gesture {
                    Gesture::Pat => {
                        *wr += w;
                        *tau = t - ev.start;
                    }
                    Gesture::PalmUp => {
                        *wr += w;
                        *paw = true;
                    }
                    _ => {}
                });
            }
            if let Some((Activity::Petting, wa, tau)) = sched.activity(t) {
                let wd = w_reach[dominant].min(1.0);
                if wd < 1e-9 {
                    pat_tau[dominant] = tau;
                }
                w_reach[dominant] = wd + wa * (1.0 - wd) * (1.0 - pat_w[1 - dominant].min(1.0));
            }
        }
        // The torso bends (and turns) toward a pat / paw target that the arm alone cannot
        // reach; what bending cannot give, a deeper squat (up to 15 cm·s) does.
        let (mut lean, mut lean_yaw, mut drop) = (0.0f64, 0.0f64, 0.0f64);
        for pass in 0..4 {
            b.set_root(pelvis - up * drop, q0);
            b.set(
                SPINE1,
                rz(-0.45 * twist + 0.4 * lean_yaw) * ry(0.12 * wc + 0.02 * wf + 0.4 * lean),
            );
            b.set(
                SPINE2,
                rz(-0.45 * twist + 0.3 * lean_yaw) * ry(0.15 * wc - 0.004 * breath + 0.3 * lean),
            );
            b.set(
                SPINE3,
                rz(-0.5 * twist + 0.3 * lean_yaw) * ry(0.12 * wc - 0.005 * breath + 0.3 * lean),
            );
            if pass == 3 || w_reach.iter().all(|w| *w <= 0.0) {
                break;
            }
            let mut excess = 0.0f64;
            for (idx, arm_j) in ARMS.iter().enumerate() {
                let w = w_reach[idx].min(1.0);
                if w <= 0.0 {
                    continue;
                }
                let sh = b.child_pos(arm_j[0]) + b.g[SPINE3] * rest[arm_j[1]];
                let arm = ArmCtx {
                    sigma: if idx == 0 { 1.0 } else { -1.0 },
                    idx,
                    shoulder: sh,
                    reach: reach_arm,
                    swing: 0.0,
                };
                // Bend over for a withers / paw near enough in front (see `dog_near`).
                let (target, w) = match ctx.dog {
                    Some(_) if to_paw[idx] => match paw_wrist(&ctx, &arm) {
                        Some((p, _)) => (p, w * dog_near(&ctx, p)),
                        None => (sh, 0.0),
                    },
                    Some(d) => (
                        pat_goal(&ctx, &arm, pat_tau[idx]).wrist,
                        w * dog_near(&ctx, d.withers),
                    ),
                    None => (sh, 0.0),
                };
                if w <= 0.0 {
                    continue;
                }
                let d = target - sh;
                excess = excess.max(w * (d.norm() - 0.9 * reach_arm));
                if pass == 0 {
                    let lat = d.dot(&left).atan2(d.dot(&fwd));
                    lean_yaw += w * (0.4 * lat).clamp(-0.3, 0.3);
                }
            }
            let lean_new = (lean + excess / (0.4 * s)).clamp(0.0, 0.9);
            let used = (lean_new - lean) * 0.4 * s;
            lean = lean_new;
            drop = (drop + 0.8 * (excess - used)).clamp(0.0, 0.15 * s);
        }
        pelvis.z -= drop;
        ctx.spine3 = b.p[SPINE3];
        let (w_clap, tc) = sched.clap(t);
        let mut fingers = [FingerPose::default(); 2];
        for (idx, arm_j) in ARMS.iter().enumerate() {
            let [collar, sh, el, wr, hd] = *arm_j;
            let sigma = if idx == 0 { 1.0 } else { -1.0 };
            let shoulder0 = b.child_pos(collar) + b.g[SPINE3] * rest[sh];
            let swing = persona.arm_swing * if idx == 0 { -gait } else { gait };
            let arm = ArmCtx {
                sigma,
                idx,
                shoulder: shoulder0,
                reach: reach_arm,
                swing,
            };
            let mut blend = Blend::new(shoulder0, ctx.hv(sigma, V3::new(0.6, 0.6, -0.3)));
            let mut wsum = 0.0;
            sched.for_each(idx, t, |ev, w| {
                blend.add(&gesture_goal(ev, &ctx, &arm), w);
                wsum += w;
            });
            if wsum > 1.0 {
                blend.scale(1.0 / wsum);
                wsum = 1.0;
            }
            if idx == dominant {
                if let Some((act, wa, tau)) = sched.activity(t) {
                    // Petting uses the dominant hand unless the other hand already pats.
                    let other = if act == Activity::Petting {
                        pat_w[1 - idx].min(1.0)
                    } else {
                        0.0
                    };
                    let w = wa * (1.0 - wsum) * (1.0 - other);
                    let g = match act {
                        Activity::Tug => tug_goal(&ctx, &arm, tau),
                        _ => pat_goal(&ctx, &arm, tau),
                    };
                    blend.add(&g, w);
                    wsum += w;
                }
            }
            blend.add(&idle_goal(&ctx, &arm), 1.0 - wsum);
            if w_clap > 0.0 {
                blend.scale(1.0 - w_clap);
                blend.add(&clap_goal(&ctx, &arm, t, tc), w_clap);
            }
            let mut target = blend.wrist();
            // Comfort limits: not far behind the shoulder nor far across the body.
            let o = target - shoulder0;
            let back = (-0.25 * s - o.dot(&fwd)).max(0.0);
            let across = (-0.25 * s - sigma * o.dot(&left)).max(0.0);
            target += fwd * back + left * (sigma * across);
            target.z = target.z.max(0.05 * s);
            let elev = 0.28 * smoothstep((target.z - shoulder0.z) / (0.45 * s)) + 0.006 * breath;
            b.set(collar, rx(sigma * elev));
            let shoulder = b.child_pos(sh);
            let (gu, gl) = two_bone(
                shoulder,
                target,
                blend.pole(),
                (rest[el], rest[wr], -V3::x()),
                &mut arm_prev[idx],
            );
            // The forearm takes the hand's twist about its axis (pronation / supination, as in
            // SMPL fits, within ±1.8 rad); the wrist keeps the rest (flexion / deviation).
            let axis = Unit::new_normalize(safe_normalize(rest[wr], V3::y()));
            let (theta, swing) = blend.hand_local(gl, axis.into_inner());
            let qh = gl * swing * Q::from_axis_angle(&axis, theta);
            let gl = gl * Q::from_axis_angle(&axis, theta.clamp(-1.8, 1.8));
            b.set_global(sh, gu);
            b.set_global(el, gl);
            b.set_global(wr, qh);
            b.set(hd, Q::identity());
            fingers[idx] = blend.fingers();
        }

        for (idx, leg) in LEGS.iter().enumerate() {
            let [hip, knee, ankle, foot] = *leg;
            let ft = feet[idx];
            let hp = b.child_pos(hip);
            let fy = V3::new(ft.yaw.cos(), ft.yaw.sin(), 0.0);
            let pole = safe_normalize(fy * 0.7 + fwd * 0.3, fwd);
            let (gu, gl) = two_bone(
                hp,
                ft.ankle,
                pole,
                (rest[knee], rest[ankle], V3::x()),
                &mut leg_prev[idx],
            );
            b.set_global(hip, gu);
            b.set_global(knee, gl);
            b.set_global(ankle, Planner::foot_rot(ft.yaw, ft.pitch));
            b.set(foot, Q::identity());
        }

        // Head: look at the dog (or ahead), toward a pointing/throw target while signalling.
        let g9 = b.g[SPINE3];
        let eye = b.child_pos(NECK) + g9 * (rest[HEAD] + ego_off);
        let hp = persona.head_pitch - 0.1 * wf;
        let mut dir = match dog {
            Some(d) => safe_normalize(d.withers - eye, fwd),
            None => fwd * hp.cos() + up * hp.sin(),
        };
        let mut wp = 0.0;
        let mut pdir = V3::zeros();
        for idx in 0..2 {
            sched.for_each(idx, t, |ev, w| {
                if matches!(ev.gesture, Gesture::Point | Gesture::Throw) {
                    if let Some(tg) = ev.target {
                        let d = V3::new(tg.x, tg.y, 0.0) - eye;
                        if v_finite(&d) {
                            pdir += safe_normalize(d, fwd) * w;
                            wp += w;
                        }
                    }
                }
            });
        }
        if wp > 1e-9 {
            let k = 0.7 * wp.min(1.0);
            dir = safe_normalize(dir * (1.0 - k) + safe_normalize(pdir, dir) * k, dir);
        }
        let d = g9.inverse() * dir;
        let yaw_t = d.y.atan2(d.x).clamp(-1.2, 1.2);
        let pitch_t = d.z.atan2((d.x * d.x + d.y * d.y).sqrt()).clamp(-1.0, 0.6);
        let (gy, gp) = match gaze {
            Some((gy, gp)) => (
                gy + (yaw_t - gy) * gaze_alpha,
                gp + (pitch_t - gp) * gaze_alpha,
            ),
            None => (yaw_t, pitch_t),
        };
        gaze = Some((gy, gp));
        b.set(NECK, rz(0.4 * gy) * ry(-0.4 * gp));
        b.set(HEAD, rz(0.6 * gy) * ry(-0.6 * gp));

        // Store, then derive positions from the stored values.
        let mut rots = [Q::identity(); 24];
        for (j, q) in b.local.iter().enumerate() {
            let w = q.scaled_axis();
            let w = if v_finite(&w) { w } else { V3::zeros() };
            for k in 0..3 {
                local_rotations[[f, j, k]] = w[k] as f32;
            }
            rots[j] = Q::from_scaled_axis(V3::new(
                local_rotations[[f, j, 0]] as f64,
                local_rotations[[f, j, 1]] as f64,
                local_rotations[[f, j, 2]] as f64,
            ));
        }
        let pelvis = if v_finite(&pelvis) { pelvis } else { root_xy };
        for k in 0..3 {
            root_translation[[f, k]] = pelvis[k] as f32;
        }
        let root32 = V3::new(
            root_translation[[f, 0]] as f64,
            root_translation[[f, 1]] as f64,
            root_translation[[f, 2]] as f64,
        );
        let (p, g) = fk_body(&rest32, &rots, root32);
        for (j, pj) in p.iter().enumerate() {
            for k in 0..3 {
                joints[[f, j, k]] = pj[k] as f32;
            }
        }

        // Hands.
        for (h, fp) in fingers.iter().enumerate() {
            let locals = fp.locals_left();
            let mut pose = [Q::identity(); 15];
            for (m, q) in locals.iter().enumerate() {
                let q = if h == 0 { *q } else { mirror_q(*q) };
                let w = q.scaled_axis();
                for k in 0..3 {
                    hand_pose[[f, h, m, k]] = w[k] as f32;
                }
                pose[m] = Q::from_scaled_axis(V3::new(
                    hand_pose[[f, h, m, 0]] as f64,
                    hand_pose[[f, h, m, 1]] as f64,
                    hand_pose[[f, h, m, 2]] as f64,
                ));
            }
            let wj = ARMS[h][3];
            let kp = fk_hand(&hand_rest[h], &pose, p[wj], g[wj]);
            for (m, pm) in kp.iter().enumerate() {
                for k in 0..3 {
                    hands[[f, h * 21 + m, k]] = pm[k] as f32;
                }
            }
        }

        // Egocentric camera.
        let gh = g[HEAD];
        let c = p[HEAD] + gh * ego_off;
        let xc = -(gh * V3::y());
        let yc = -(gh * V3::z());
        let zc = gh * V3::x();
        let r_wc = Matrix3::from_rows(&[xc.transpose(), yc.transpose(), zc.transpose()]);
        let rvec = quat_from_matrix(r_wc).scaled_axis();
        for k in 0..3 {
            ego_position[[f, k]] = c[k] as f32;
            ego_rvec[[f, k]] = rvec[k] as f32;
        }
    }

    HumanTrack {
        joints,
        rest_offsets,
        local_rotations,
        root_translation,
        hands,
        hand_pose,
        ego_position,
        ego_rvec,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::script::{GestureEvent, HumanKey, PostureEvent};
    use ipet_core::session::Category;
    use ndarray::s;

    const FPS: f64 = 60.0;

    fn ev(start: f64, end: f64, gesture: Gesture, side: Side) -> GestureEvent {
        GestureEvent {
            start,
            end,
            gesture,
            side,
            target: None,
        }
    }

    fn base_script(frames: usize) -> Script {
        Script {
            fps: FPS,
            frames,
            category: Category::Commanding,
            clap_time: 0.5,
            human_path: vec![HumanKey {
                t: 0.0,
                pos: Vector2::new(0.0, 0.0),
                yaw: 0.0,
            }],
            postures: vec![],
            gestures: vec![],
            voice: vec![],
            commands: vec![],
            activities: vec![],
            caption: String::new(),
        }
    }

    /// 6 s: clap at 0.5 s, fist 1-2 s, flat palm 2-3 s, walk 2 m from 3 to 5 s, crouch from
    /// 4.9 s (beyond the end), beckon 5.0-5.9 s.
    fn test_script() -> Script {
        let mut sc = base_script(360);
        sc.human_path = vec![
            HumanKey {
                t: 0.0,
                pos: Vector2::new(0.0, 0.0),
                yaw: 0.0,
            },
            HumanKey {
                t: 3.0,
                pos: Vector2::new(0.0, 0.0),
                yaw: 0.0,
            },
            HumanKey {
                t: 5.0,
                pos: Vector2::new(2.0, 0.0),
                yaw: 0.0,
            },
        ];
        sc.postures = vec![PostureEvent {
            start: 4.9,
            end: 7.0,
            posture: HumanPosture::Crouch,
        }];
        sc.gestures = vec![
            ev(0.1, 0.9, Gesture::Clap, Side::Right),
            ev(1.0, 2.0, Gesture::Fist, Side::Right),
            ev(2.0, 3.0, Gesture::FlatPalm, Side::Right),
            ev(5.0, 5.9, Gesture::Beckon, Side::Right),
        ];
        sc
    }

    fn params() -> HumanParams {
        HumanParams {
            height: 1.75,
            gesture_speed: 1.0,
            amplitude: 1.0,
            handedness: Side::Right,
            seed: 7,
        }
    }

    fn jp(tr: &HumanTrack, f: usize, j: usize) -> V3 {
        V3::new(
            tr.joints[[f, j, 0]] as f64,
            tr.joints[[f, j, 1]] as f64,
            tr.joints[[f, j, 2]] as f64,
        )
    }

    fn hk(tr: &HumanTrack, f: usize, k: usize) -> V3 {
        V3::new(
            tr.hands[[f, k, 0]] as f64,
            tr.hands[[f, k, 1]] as f64,
            tr.hands[[f, k, 2]] as f64,
        )
    }

    fn frame_at(t: f64) -> usize {
        (t * FPS).round() as usize
    }

    /// A dog standing 0.75 m in front of the origin, facing −y, right front paw raised.
    fn dog_array(frames: usize) -> Array3<f32> {
        let mut d = Array3::<f32>::zeros((frames, 20, 3));
        for f in 0..frames {
            let mut set = |k: usize, p: [f32; 3]| {
                for c in 0..3 {
                    d[[f, k, c]] = p[c];
                }
            };
            for k in 0..20 {
                set(k, [0.75, 0.0, 0.3]);
            }
            set(7, [0.75, 0.1, 0.48]); // withers
            set(6, [0.75, 0.55, 0.45]); // tail base
            set(4, [0.75, -0.3, 0.5]); // nose
            set(16, [0.72, 0.06, 0.03]); // left front paw
            set(17, [0.45, -0.05, 0.32]); // right front paw, raised (offered)
        }
        d
    }

    #[test]
    fn human_shapes_and_finite() {
        let sc = test_script();
        let tr = animate_human(&sc, &params(), None);
        let n = sc.frames;
        assert_eq!(tr.frames(), n);
        assert_eq!(tr.joints.shape(), &[n, 24, 3]);
        assert_eq!(tr.rest_offsets.shape(), &[24, 3]);
        assert_eq!(tr.local_rotations.shape(), &[n, 24, 3]);
        assert_eq!(tr.root_translation.shape(), &[n, 3]);
        assert_eq!(tr.hands.shape(), &[n, 42, 3]);
        assert_eq!(tr.hand_pose.shape(), &[n, 2, 15, 3]);
        assert_eq!(tr.ego_position.shape(), &[n, 3]);
        assert_eq!(tr.ego_rvec.shape(), &[n, 3]);
        for a in [tr.joints.iter(), tr.local_rotations.iter(), tr.hands.iter()] {
            assert!(a.clone().all(|x| x.is_finite()));
        }
        assert!(tr.hand_pose.iter().all(|x| x.is_finite()));
        assert!(tr.root_translation.iter().all(|x| x.is_finite()));
        assert!(tr.ego_position.iter().all(|x| x.is_finite()));
        assert!(tr.ego_rvec.iter().all(|x| x.is_finite()));
        assert_eq!(tr.capsules(0).len(), 11);
        assert!(tr.capsules(n).is_empty());
        let empty = animate_human(&base_script(0), &params(), None);
        assert_eq!(empty.frames(), 0);
    }

    #[test]
    fn human_fk_consistency() {
        let sc = test_script();
        let tr = animate_human(&sc, &params(), None);
        let mut worst = 0.0f32;
        for f in 0..tr.frames() {
            let r = tr.root_translation.row(f);
            let p = forward_kinematics(
                &tr.rest_offsets,
                tr.local_rotations.slice(s![f, .., ..]),
                [r[0], r[1], r[2]],
            );
            for j in 0..24 {
                for k in 0..3 {
                    worst = worst.max((p[[j, k]] - tr.joints[[f, j, k]]).abs());
                }
            }
            // Hand wrists are the body wrists.
            for (h, wj) in [(0usize, L_WRIST), (1, R_WRIST)] {
                for k in 0..3 {
                    assert_eq!(tr.hands[[f, h * 21, k]], tr.joints[[f, wj, k]]);
                }
            }
        }
        println!("FK max deviation {worst:e} m");
        assert!(worst <= 1e-4, "FK deviation {worst}");
    }

    #[test]
    fn human_bone_lengths_constant() {
        let sc = test_script();
        let tr = animate_human(&sc, &params(), Some(&dog_array(sc.frames)));
        let mut worst = 0.0f64;
        for f in 0..tr.frames() {
            for j in 1..24 {
                let par = parent_of(j).unwrap_or(0);
                let l = (jp(&tr, f, j) - jp(&tr, f, par)).norm();
                let l0 = read_row(tr.rest_offsets.view(), j).norm();
                worst = worst.max((l - l0).abs() / l0);
            }
        }
        // Hand bones too (relative to frame 0).
        let mut worst_h = 0.0f64;
        for f in 0..tr.frames() {
            for h in 0..2 {
                for j in 1..21 {
                    let par = mano_parent(j).unwrap_or(0);
                    let l = (hk(&tr, f, h * 21 + j) - hk(&tr, f, h * 21 + par)).norm();
                    let l0 = (hk(&tr, 0, h * 21 + j) - hk(&tr, 0, h * 21 + par)).norm();
                    worst_h = worst_h.max((l - l0).abs() / l0);
                }
            }
        }
        println!("bone length max relative deviation body {worst:e} hands {worst_h:e}");
        assert!(worst <= 1e-4, "{worst}");
        assert!(worst_h <= 1e-3, "{worst_h}");
    }

    #[test]
    fn human_walk_feet_do_not_slide() {
        let sc = test_script();
        let tr = animate_human(&sc, &params(), None);
        let n = tr.frames();
        for (name, j) in [
            ("left ankle", L_ANKLE),
            ("right ankle", R_ANKLE),
            ("left foot", L_FOOT),
            ("right foot", R_FOOT),
        ] {
            let zmin = (0..n)
                .map(|f| jp(&tr, f, j).z)
                .fold(f64::INFINITY, f64::min);
            let ground = |f: usize| jp(&tr, f, j).z <= zmin + 0.02;
            let mut sum = 0.0;
            let mut cnt = 0usize;
            let mut walk_ground = 0usize;
            for f in 1..n {
                if ground(f) && ground(f - 1) {
                    let d = jp(&tr, f, j) - jp(&tr, f - 1, j);
                    sum += (d.x * d.x + d.y * d.y).sqrt();
                    cnt += 1;
                    if (frame_at(3.0)..frame_at(5.0)).contains(&f) {
                        walk_ground += 1;
                    }
                }
            }
            let mean = sum / cnt.max(1) as f64;
            let travelled = jp(&tr, n - 1, j).x - jp(&tr, 0, j).x;
            println!(
                "{name}: z_min {zmin:.4} grounded pairs {cnt} (walk {walk_ground}) mean slide \
                 {:.5} m/frame, travelled {travelled:.2} m",
                mean
            );
            assert!(mean <= 0.01, "{name} slides {mean} m/frame");
            assert!(walk_ground > 20, "{name}: no stance during the walk");
            assert!(travelled > 1.6, "{name} travelled {travelled}");
        }
        // Feet on the ground while standing: the toes at ~2 cm, the ankles at ~7.5 cm.
        let f = frame_at(1.5);
        for j in [L_FOOT, R_FOOT] {
            assert!((jp(&tr, f, j).z - 0.02).abs() < 0.01, "{}", jp(&tr, f, j).z);
        }
        for j in [L_ANKLE, R_ANKLE] {
            assert!((jp(&tr, f, j).z - 0.075).abs() < 0.01);
        }
        // The pelvis moved 2 m, bobbing only a few cm.
        let r = tr.root_translation.row(n - 1);
        assert!((r[0] - 2.0).abs() < 0.2, "{}", r[0]);
        let stand = tr.root_translation[[frame_at(2.5), 2]];
        let low = (frame_at(3.0)..frame_at(4.8))
            .map(|f| tr.root_translation[[f, 2]])
            .fold(f32::INFINITY, f32::min);
        println!("pelvis {stand:.3} standing, lowest {low:.3} while walking");
        assert!(low > 0.9 * stand && low < stand);
        // Arms swing while walking.
        let sw: Vec<f64> = (frame_at(3.5)..frame_at(4.5))
            .map(|f| (jp(&tr, f, L_WRIST) - jp(&tr, f, L_SHOULDER)).dot(&V3::x()))
            .collect();
        let amp = sw.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - sw.iter().cloned().fold(f64::INFINITY, f64::min);
        println!("left wrist fore-aft swing {amp:.3} m");
        assert!(amp > 0.1);
    }

    #[test]
    fn human_clap_meets_at_clap_time() {
        let sc = test_script();
        let tr = animate_human(&sc, &params(), None);
        let fc = frame_at(sc.clap_time);
        let fe = frame_at(sc.clap_time - 0.5);
        let d_w = (hk(&tr, fc, 0) - hk(&tr, fc, 21)).norm();
        let d_m = (hk(&tr, fc, 4) - hk(&tr, fc, 25)).norm();
        let d_early = (hk(&tr, fe, 0) - hk(&tr, fe, 21)).norm();
        let d_late = (hk(&tr, frame_at(sc.clap_time + 0.3), 0)
            - hk(&tr, frame_at(sc.clap_time + 0.3), 21))
        .norm();
        println!(
            "clap: wrists {d_w:.3} m, middle knuckles {d_m:.3} m at contact; {d_early:.3} m \
             0.5 s before, {d_late:.3} m 0.3 s after"
        );
        assert!(d_w < 0.06 && d_m < 0.06);
        assert!(d_early > 0.2);
        assert!(d_late > 0.15);
        // In front of the chest.
        let mid = (hk(&tr, fc, 0) + hk(&tr, fc, 21)) * 0.5;
        let chest = jp(&tr, fc, SPINE3);
        assert!(mid.x - chest.x > 0.15, "{}", mid.x - chest.x);
        // A script without a Clap event still claps at clap_time.
        let mut sc2 = test_script();
        sc2.gestures.retain(|g| g.gesture != Gesture::Clap);
        let tr2 = animate_human(&sc2, &params(), None);
        assert!((hk(&tr2, fc, 0) - hk(&tr2, fc, 21)).norm() < 0.06);
    }

    #[test]
    fn human_fist_and_flat_palm_share_the_arm_pose() {
        let sc = test_script();
        let tr = animate_human(&sc, &params(), None);
        let (ff, fp) = (frame_at(1.5), frame_at(2.5));
        let dw = (jp(&tr, ff, R_WRIST) - jp(&tr, fp, R_WRIST)).norm();
        let de = (jp(&tr, ff, R_ELBOW) - jp(&tr, fp, R_ELBOW)).norm();
        println!("fist vs flat: wrist {dw:.4} m, elbow {de:.4} m apart");
        assert!(dw < 0.02 && de < 0.02);
        // The arm is actually raised (wrist well above the idle hanging position).
        let sh = jp(&tr, ff, R_SHOULDER);
        assert!(jp(&tr, ff, R_WRIST).z > sh.z - 0.25);
        assert!(jp(&tr, ff, R_WRIST).x > sh.x + 0.2);
        // Fingertips (thumb, index, middle, ring, pinky tips are 16..21).
        for tip in 16..21 {
            let k = 21 + tip;
            let a = (hk(&tr, ff, k) - hk(&tr, ff, 21)).norm();
            let b = (hk(&tr, fp, k) - hk(&tr, fp, 21)).norm();
            println!("tip {tip}: fist {a:.3} m, flat {b:.3} m from the wrist");
            if tip > 16 {
                assert!(b - a > 0.03, "tip {tip}: {a} vs {b}");
            }
        }
        // Flat palm: palm toward the front (dog). Palm normal of the right hand from its
        // keypoints: (index1 - pinky1) x (middle1 - wrist) points palm-ward for the right hand.
        let w = hk(&tr, fp, 21);
        let across = hk(&tr, fp, 21 + 1) - hk(&tr, fp, 21 + 7);
        let along = hk(&tr, fp, 21 + 4) - w;
        let normal = safe_normalize(across.cross(&along), V3::zeros());
        println!(
            "flat palm normal {normal:?}, fingers {:?}",
            along.normalize()
        );
        assert!(normal.x > 0.8, "palm normal {normal:?}");
        assert!(along.normalize().z > 0.8);
        // Fingers together: index and pinky tips close for the flat palm.
        let spread = (hk(&tr, fp, 21 + 17) - hk(&tr, fp, 21 + 20)).norm();
        assert!(spread < 0.06, "{spread}");
        let open = FingerPose::open().locals_left();
        assert!(open[0].angle() > FingerPose::flat().locals_left()[0].angle());
        // Left hand stays relaxed (slight curl): between fist and flat.
        let l = (hk(&tr, ff, 18) - hk(&tr, ff, 0)).norm();
        assert!(l > 0.12 && l < 0.19, "{l}");
    }

    #[test]
    fn human_beckon_fingers_cycle() {
        let sc = test_script();
        let tr = animate_human(&sc, &params(), None);
        let (a, b) = (frame_at(5.3), frame_at(5.65));
        let d: Vec<f64> = (a..b)
            .map(|f| (hk(&tr, f, 21 + 18) - hk(&tr, f, 21)).norm())
            .collect();
        let lo = d.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = d.iter().cloned().fold(0.0, f64::max);
        println!("beckon middle tip-wrist {lo:.3}..{hi:.3} m");
        assert!(hi - lo > 0.05);
    }

    #[test]
    fn human_deterministic() {
        let sc = test_script();
        let dog = dog_array(sc.frames);
        let a = animate_human(&sc, &params(), Some(&dog));
        let b = animate_human(&sc, &params(), Some(&dog));
        assert_eq!(a, b);
        let bits = |t: &HumanTrack| -> Vec<u32> {
            t.joints
                .iter()
                .chain(t.hands.iter())
                .chain(t.ego_rvec.iter())
                .map(|x| x.to_bits())
                .collect()
        };
        assert_eq!(bits(&a), bits(&b));
        let mut p2 = params();
        p2.seed = 8;
        let c = animate_human(&sc, &p2, Some(&dog));
        assert_ne!(a.joints, c.joints);
    }

    #[test]
    fn human_heights_and_crouch() {
        let sc = test_script();
        for h in [1.5, 1.75, 1.95] {
            let mut p = params();
            p.height = h;
            let tr = animate_human(&sc, &p, None);
            for f in frame_at(1.0)..frame_at(2.9) {
                let z = jp(&tr, f, HEAD).z;
                assert!((z - 0.9 * h).abs() <= 0.1 * 0.9 * h, "h {h}: head {z}");
            }
            let f_stand = frame_at(1.5);
            let f_crouch = frame_at(5.7);
            let zs = tr.root_translation[[f_stand, 2]] as f64;
            let zc = tr.root_translation[[f_crouch, 2]] as f64;
            println!(
                "h {h}: head {:.3}, pelvis {zs:.3} standing, {zc:.3} crouched",
                jp(&tr, f_stand, HEAD).z
            );
            assert!((zc / zs - 0.65).abs() < 0.05, "crouch ratio {}", zc / zs);
            // Crouch leans forward: the neck ahead of the pelvis.
            let lean = jp(&tr, f_crouch, NECK).x - jp(&tr, f_crouch, PELVIS).x;
            assert!(lean > 0.15 * h / 1.75, "{lean}");
            // Feet stay on the ground while crouched.
            for j in [L_FOOT, R_FOOT] {
                assert!(jp(&tr, f_crouch, j).z < 0.04);
            }
            // Hand length scales with height.
            let hl = (hk(&tr, 0, 21 + 4) - hk(&tr, 0, 21)).norm()
                + (hk(&tr, 0, 21 + 5) - hk(&tr, 0, 21 + 4)).norm()
                + (hk(&tr, 0, 21 + 6) - hk(&tr, 0, 21 + 5)).norm()
                + (hk(&tr, 0, 21 + 18) - hk(&tr, 0, 21 + 6)).norm();
            assert!((hl - 0.108 * h).abs() < 1e-3, "{hl}");
        }
    }

    #[test]
    fn human_dog_interactions() {
        let mut sc = base_script(330);
        sc.clap_time = -1.0;
        sc.gestures = vec![
            ev(0.5, 2.0, Gesture::Pat, Side::Right),
            ev(2.5, 3.5, Gesture::PalmUp, Side::Right),
            GestureEvent {
                start: 3.8,
                end: 4.9,
                gesture: Gesture::Point,
                side: Side::Left,
                target: Some(Vector2::new(3.0, 2.0)),
            },
        ];
        sc.postures = vec![PostureEvent {
            start: 0.0,
            end: 3.6,
            posture: HumanPosture::Crouch,
        }];
        let dog = dog_array(sc.frames);
        let tr = animate_human(&sc, &params(), Some(&dog));
        let withers = V3::new(0.75, 0.1, 0.48);
        // Pat: the palm (middle knuckle) on the withers, within stroke range.
        let mut worst: f64 = 0.0;
        for f in frame_at(1.0)..frame_at(1.8) {
            worst = worst.max((hk(&tr, f, 21 + 4) - withers).norm());
        }
        println!("pat: middle knuckle within {worst:.3} m of the withers");
        assert!(worst < 0.14);
        // PalmUp: the palm under the raised paw, palm up.
        let f = frame_at(3.0);
        let paw = V3::new(0.45, -0.05, 0.32);
        let palm = (hk(&tr, f, 21) + hk(&tr, f, 21 + 4)) * 0.5;
        let d = (palm - paw).norm();
        let across = hk(&tr, f, 21 + 1) - hk(&tr, f, 21 + 7);
        let along = hk(&tr, f, 21 + 4) - hk(&tr, f, 21);
        let normal = safe_normalize(across.cross(&along), V3::zeros());
        println!("palm-up: palm {d:.3} m from the paw, normal {normal:?}");
        assert!(d < 0.12);
        assert!(normal.z > 0.8);
        // Point: the left index toward the target.
        let f = frame_at(4.4);
        let dir = hk(&tr, f, 17) - hk(&tr, f, 1);
        let sh = jp(&tr, f, L_SHOULDER);
        let az = dir.y.atan2(dir.x);
        let az_t = (2.0 - sh.y).atan2(3.0 - sh.x);
        println!("point azimuth {az:.3} vs target {az_t:.3}");
        assert!((az - az_t).abs() < 0.15);
        // Index extended, middle curled.
        let idx = (hk(&tr, f, 17) - hk(&tr, f, 0)).norm();
        let mid = (hk(&tr, f, 18) - hk(&tr, f, 0)).norm();
        assert!(idx - mid > 0.05, "{idx} {mid}");
        // Gaze at the dog when idle: the ego camera's z axis toward the withers.
        let f = frame_at(4.95) + 10;
        let rv = V3::new(
            tr.ego_rvec[[f, 0]] as f64,
            tr.ego_rvec[[f, 1]] as f64,
            tr.ego_rvec[[f, 2]] as f64,
        );
        let r = Q::from_scaled_axis(rv);
        let zc = r.inverse() * V3::z();
        let c = V3::new(
            tr.ego_position[[f, 0]] as f64,
            tr.ego_position[[f, 1]] as f64,
            tr.ego_position[[f, 2]] as f64,
        );
        let to = (withers - c).normalize();
        let ang = zc.dot(&to).clamp(-1.0, 1.0).acos();
        println!("gaze off the withers by {:.1} deg", ang.to_degrees());
        assert!(ang < 0.35);
        // The ego camera is ~8 cm in front of the head joint.
        let off = (c - jp(&tr, f, HEAD)).norm();
        assert!(off > 0.06 && off < 0.11, "{off}");
    }

    #[test]
    fn human_other_gestures_and_speed() {
        let mut sc = base_script(420);
        sc.gestures = vec![
            ev(1.0, 2.0, Gesture::RaiseArm, Side::Left),
            ev(1.0, 2.2, Gesture::Circle, Side::Right),
            ev(2.5, 3.5, Gesture::PointDown, Side::Left),
            GestureEvent {
                start: 3.8,
                end: 5.2,
                gesture: Gesture::Throw,
                side: Side::Right,
                target: Some(Vector2::new(4.0, -1.0)),
            },
        ];
        sc.activities = vec![crate::script::ActivityEvent {
            start: 5.5,
            end: 7.0,
            activity: Activity::Tug,
        }];
        let t0 = std::time::Instant::now();
        let tr = animate_human(&sc, &params(), None);
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "{} frames in {:.2} ms ({:.2} us per joint-frame)",
            tr.frames(),
            dt * 1e3,
            dt * 1e6 / (tr.frames() as f64 * 24.0)
        );
        assert!(tr.joints.iter().all(|x| x.is_finite()));
        let f = frame_at(1.6);
        assert!(
            jp(&tr, f, L_WRIST).z > jp(&tr, f, HEAD).z,
            "raise arm above the head"
        );
        let f = frame_at(3.0);
        let sh = jp(&tr, f, L_SHOULDER);
        let w = jp(&tr, f, L_WRIST);
        assert!(w.x - sh.x > 0.15 && sh.z - w.z > 0.3, "point down");
        let tip = hk(&tr, f, 17) - hk(&tr, f, 1);
        assert!(tip.normalize().z < -0.7, "index toward the floor");
        // Circle: the right wrist moves around a horizontal circle.
        let xs: Vec<V3> = (frame_at(1.4)..frame_at(2.0))
            .map(|f| jp(&tr, f, R_WRIST))
            .collect();
        let zr = xs.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max)
            - xs.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        let yr = xs.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max)
            - xs.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
        assert!(yr > 0.1 && zr < 0.06, "circle y range {yr}, z range {zr}");
        // Throw: the hand goes behind the shoulder and above it, then forward.
        let ws: Vec<f64> = (frame_at(3.9)..frame_at(5.0))
            .map(|f| jp(&tr, f, R_WRIST).x - jp(&tr, f, R_SHOULDER).x)
            .collect();
        let back = ws.iter().cloned().fold(f64::INFINITY, f64::min);
        let front = ws.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        assert!(back < -0.1 && front > 0.25, "throw {back} {front}");
        // Faster gestures: a different circle phase.
        let mut p = params();
        p.gesture_speed = 1.25;
        let tr2 = animate_human(&sc, &p, None);
        assert!((jp(&tr, frame_at(1.8), R_WRIST) - jp(&tr2, frame_at(1.8), R_WRIST)).norm() > 0.02);
    }

    /// Every gesture in sequence, walking and turning in between.
    fn busy_script() -> Script {
        let evt = |start, end, gesture, side| GestureEvent {
            start,
            end,
            gesture,
            side,
            target: Some(Vector2::new(3.0, 1.0)),
        };
        let key = |t, x, y, yaw| HumanKey {
            t,
            pos: Vector2::new(x, y),
            yaw,
        };
        let mut sc = base_script(600);
        sc.human_path = vec![
            key(0.0, 0.0, 0.0, 0.0),
            key(3.0, 0.0, 0.0, 0.0),
            key(5.0, 2.0, 0.0, 0.0),
            key(7.0, 2.0, 2.0, 1.5),
            key(7.6, 2.0, 2.0, -0.5),
        ];
        sc.postures = vec![PostureEvent {
            start: 8.0,
            end: 9.5,
            posture: HumanPosture::Crouch,
        }];
        sc.gestures = vec![
            evt(0.1, 0.9, Gesture::Clap, Side::Right),
            evt(1.0, 2.0, Gesture::Fist, Side::Right),
            evt(2.0, 3.0, Gesture::FlatPalm, Side::Right),
            evt(3.0, 4.0, Gesture::RaiseArm, Side::Left),
            evt(4.2, 5.0, Gesture::Circle, Side::Left),
            evt(5.0, 6.0, Gesture::PointDown, Side::Right),
            evt(6.0, 7.0, Gesture::Beckon, Side::Right),
            evt(7.2, 8.0, Gesture::Point, Side::Left),
            evt(8.0, 9.0, Gesture::Throw, Side::Right),
            evt(9.0, 9.9, Gesture::PalmUp, Side::Left),
            evt(8.1, 8.9, Gesture::Pat, Side::Left),
        ];
        sc
    }

    #[test]
    fn human_motion_is_continuous() {
        let sc = busy_script();
        for dog in [None, Some(dog_array(sc.frames))] {
            let tr = animate_human(&sc, &params(), dog.as_ref());
            let n = tr.frames();
            let q = |f: usize, j: usize| {
                Q::from_scaled_axis(V3::new(
                    tr.local_rotations[[f, j, 0]] as f64,
                    tr.local_rotations[[f, j, 1]] as f64,
                    tr.local_rotations[[f, j, 2]] as f64,
                ))
            };
            let (mut rot, mut pos, mut hand) = (0.0f64, 0.0f64, 0.0f64);
            let mut angle = 0.0f64;
            for f in 1..n {
                for j in 0..24 {
                    rot = rot.max(q(f, j).angle_to(&q(f - 1, j)));
                    pos = pos.max((jp(&tr, f, j) - jp(&tr, f - 1, j)).norm());
                    if j > 0 {
                        angle = angle.max(q(f, j).angle());
                    }
                }
                for k in 0..42 {
                    hand = hand.max((hk(&tr, f, k) - hk(&tr, f - 1, k)).norm());
                }
            }
            println!(
                "dog {}: max per-frame local rotation change {rot:.3} rad, joint step {pos:.3} \
                 m, hand keypoint step {hand:.3} m, largest local angle {angle:.2} rad",
                dog.is_some()
            );
            assert!(rot < 0.7, "{rot}");
            assert!(pos < 0.25, "{pos}");
            assert!(hand < 0.3, "{hand}");
            assert!(angle < 2.9, "{angle}");
            assert!(tr
                .joints
                .iter()
                .chain(tr.hands.iter())
                .all(|x| x.is_finite()));
        }
    }

    #[test]
    fn human_fast_walk_turn_in_place() {
        let key = |t, x, y, yaw| HumanKey {
            t,
            pos: Vector2::new(x, y),
            yaw,
        };
        let mut sc = base_script(480);
        sc.clap_time = -1.0;
        sc.human_path = vec![
            key(0.5, 0.0, 0.0, 0.0),
            key(2.5, 4.0, 0.0, 0.0),
            key(4.0, 4.0, 0.0, 3.0),
            key(6.0, 3.0, 1.5, 2.0),
        ];
        let tr = animate_human(&sc, &params(), None);
        let n = tr.frames();
        let stand = tr.root_translation[[0, 2]];
        let low = (0..n)
            .map(|f| tr.root_translation[[f, 2]])
            .fold(f32::INFINITY, f32::min);
        for j in [L_ANKLE, R_ANKLE, L_FOOT, R_FOOT] {
            let zmin = (0..n)
                .map(|f| jp(&tr, f, j).z)
                .fold(f64::INFINITY, f64::min);
            let (mut sum, mut cnt) = (0.0, 0usize);
            for f in 1..n {
                if jp(&tr, f, j).z <= zmin + 0.02 && jp(&tr, f - 1, j).z <= zmin + 0.02 {
                    let d = jp(&tr, f, j) - jp(&tr, f - 1, j);
                    sum += (d.x * d.x + d.y * d.y).sqrt();
                    cnt += 1;
                }
            }
            let mean = sum / cnt.max(1) as f64;
            println!("joint {j}: mean slide {mean:.5} m/frame over {cnt} grounded pairs");
            assert!(mean <= 0.01);
        }
        println!("pelvis standing {stand:.3}, lowest {low:.3}");
        assert!(low > 0.82 * stand);
        // Facing the final yaw, feet under the body at the end.
        let f = n - 1;
        let mid = (jp(&tr, f, L_ANKLE) + jp(&tr, f, R_ANKLE)) * 0.5;
        let r = jp(&tr, f, PELVIS);
        assert!(((mid - r).xy()).norm() < 0.12, "{:?} vs {:?}", mid, r);
        let lr = jp(&tr, f, L_HIP) - jp(&tr, f, R_HIP);
        let yaw = (-lr.x).atan2(lr.y);
        assert!(wrap_angle(yaw - 2.0).abs() < 0.15, "yaw {yaw}");
    }
}
