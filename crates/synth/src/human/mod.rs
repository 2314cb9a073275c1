//! The human: an SMPL-topology body, two MANO hands and the egocentric (glasses) camera,
//! animated from the session [`Script`](crate::script::Script).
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
//! - Root: [`Script::human_root`](crate::script::Script::human_root). Feet follow a step planner: a
//!   foot is planted (it does not move at all) until it is lifted for a swing to where the body
//!   will be during its next stance; step frequency grows with speed (1.5–3.2 steps/s), double
//!   support shrinks and becomes a short flight phase above ≈2 m/s; the trailing heel lifts (the
//!   foot rolls over its toe) before toe-off; the pelvis is lowered as needed to keep the grounded
//!   legs within reach (this produces the bob). In-place turns and stops are stepped too. Legs use
//!   two-bone IK with the knee toward the toes; feet stay flat on the ground (ankle 7.5·s cm, toe
//!   2·s cm) when standing. Walking adds arm swing (opposite to the legs), pelvis twist with thorax
//!   counter-rotation and a slight forward lean.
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
//!
//! ## Code layout
//! - [`animate_human`] (`animate.rs`) runs the per-frame steps: heading and motion signals,
//!   pelvis, spine bend toward a dog an arm must reach; `limbs.rs` poses the arms, legs and
//!   head; `track.rs` stores the pose, runs FK and adds the hands and the glasses camera.
//! - `gait.rs`: the step planner (where each foot is). `schedule.rs`: which gesture or
//!   activity drives each arm, with what weight. `gestures.rs`: one arm goal (wrist target,
//!   elbow pole, hand orientation, finger pose) per gesture; `blend.rs` blends them.
//! - `skeleton.rs`: rest pose, forward kinematics and the pose builder; `hands.rs`: the MANO
//!   hand and finger poses; `persona.rs`: per-person variation; `math.rs`: small geometry and
//!   two-bone IK.

mod animate;
mod blend;
mod gait;
mod gestures;
mod hands;
mod limbs;
mod math;
mod persona;
mod schedule;
mod skeleton;
mod track;

#[cfg(test)]
mod tests;

use crate::geom::Capsule;
use crate::script::Side;
use math::safe_normalize;
use nalgebra::{UnitQuaternion, Vector3};
use ndarray::{Array2, Array3, Array4};
use skeleton::PELVIS_REST_Z;

pub use animate::animate_human;
pub use skeleton::forward_kinematics;

/// A 3-vector (metres for positions, unit for directions).
type V3 = Vector3<f64>;
/// A rotation.
type Q = UnitQuaternion<f64>;

/// SMPL joint indices: `ipet_core::skeleton::smpl`, next to the names in
/// [`ipet_core::skeleton::SMPL_JOINTS`].
pub mod joint {
    pub use ipet_core::skeleton::smpl::*;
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
