//! The rest skeleton (T-pose, see the module doc of [`super`]), SMPL forward kinematics and
//! the pose builder the animation fills joint by joint.

use super::joint::*;
use super::{Q, V3};
use ipet_core::skeleton::SMPL_PARENTS;
use ndarray::{Array2, ArrayView2};

/// Reference body height of [`REST_175`], metres.
pub(super) const REF_HEIGHT: f64 = 1.75;
/// Rest pelvis height above the ground of a 1.75 m person, metres.
pub(super) const PELVIS_REST_Z: f64 = 0.955;
/// Hand length (wrist to middle fingertip) per metre of body height, m/m.
pub(super) const HAND_LEN_PER_HEIGHT: f64 = 0.108;
/// Middle knuckle distance from the wrist, as a fraction of the hand length.
pub(super) const MIDDLE1_FRAC: f64 = 0.45;

/// Rest offsets (parent → joint) of a 1.75 m person, T-pose facing +x, left = +y, z up.
pub(super) const REST_175: [[f64; 3]; 24] = [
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

/// [`REST_175`] scaled by `s = height / 1.75`, metres.
pub(super) fn rest_offsets_scaled(s: f64) -> [V3; 24] {
    let mut out = [V3::zeros(); 24];
    for (o, r) in out.iter_mut().zip(REST_175.iter()) {
        *o = V3::new(r[0], r[1], r[2]) * s;
    }
    out
}

/// SMPL parent of joint `j` (`None` for the pelvis).
pub(super) fn parent_of(j: usize) -> Option<usize> {
    SMPL_PARENTS.get(j).and_then(|&p| usize::try_from(p).ok())
}

/// Body FK: global joint positions (metres) and rotations from the rest offsets, the local
/// rotations (row 0 = global root orientation) and the pelvis position `root`.
pub(super) fn fk_body(rest: &[V3; 24], rots: &[Q; 24], root: V3) -> ([V3; 24], [Q; 24]) {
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

/// Row `j` of a (N,3) array as a vector; missing entries read as zero.
pub(super) fn read_row(a: ArrayView2<f32>, j: usize) -> V3 {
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

/// A body pose being built root first, parents before children: local rotations and the
/// resulting global rotations and joint positions (metres).
#[derive(Debug)]
pub(super) struct Builder<'a> {
    rest: &'a [V3; 24],
    /// Local rotation of each joint relative to its parent (row 0 = global root orientation).
    pub(super) local: [Q; 24],
    /// Global rotation of each joint.
    pub(super) g: [Q; 24],
    /// Global position of each joint, metres.
    pub(super) p: [V3; 24],
}

impl<'a> Builder<'a> {
    /// An identity pose on the rest offsets `rest` (metres).
    pub(super) fn new(rest: &'a [V3; 24]) -> Self {
        Self {
            rest,
            local: [Q::identity(); 24],
            g: [Q::identity(); 24],
            p: [V3::zeros(); 24],
        }
    }
    /// Places the pelvis at `pos` (metres) with global orientation `q`.
    pub(super) fn set_root(&mut self, pos: V3, q: Q) {
        self.p[PELVIS] = pos;
        self.g[PELVIS] = q;
        self.local[PELVIS] = q;
    }
    /// Position of joint `j` given its parent's current global transform.
    pub(super) fn child_pos(&self, j: usize) -> V3 {
        match parent_of(j) {
            Some(par) => self.p[par] + self.g[par] * self.rest[j],
            None => self.p[PELVIS],
        }
    }
    /// Sets joint `j` (not the pelvis) from its local rotation `q`.
    pub(super) fn set(&mut self, j: usize, q: Q) {
        if let Some(par) = parent_of(j) {
            self.p[j] = self.child_pos(j);
            self.g[j] = self.g[par] * q;
            self.local[j] = q;
        }
    }
    /// Sets joint `j` (not the pelvis) from its global rotation `qg`.
    pub(super) fn set_global(&mut self, j: usize, qg: Q) {
        if let Some(par) = parent_of(j) {
            self.p[j] = self.child_pos(j);
            self.local[j] = self.g[par].inverse() * qg;
            self.g[j] = qg;
        }
    }
}

/// (collar, shoulder, elbow, wrist, hand) per arm, left then right.
pub(super) const ARMS: [[usize; 5]; 2] = [
    [L_COLLAR, L_SHOULDER, L_ELBOW, L_WRIST, L_HAND],
    [R_COLLAR, R_SHOULDER, R_ELBOW, R_WRIST, R_HAND],
];
/// (hip, knee, ankle, foot) per leg, left then right.
pub(super) const LEGS: [[usize; 4]; 2] = [
    [L_HIP, L_KNEE, L_ANKLE, L_FOOT],
    [R_HIP, R_KNEE, R_ANKLE, R_FOOT],
];
