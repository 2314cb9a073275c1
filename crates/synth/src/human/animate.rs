//! [`animate_human`]: the per-frame animation, one function per step.
//!
//! Each frame: the heading frame and whole-body motion signals ([`frame_motion`]), the pelvis
//! ([`pelvis_orientation`], [`pelvis_position`]), the spine with its bend toward a dog that
//! an arm must reach ([`reach_weights`], [`bend_toward_reach`]), then (in `limbs.rs`) the
//! arms, the legs and the head gaze, and (in `track.rs`) the stored body pose with FK, the
//! hands and the glasses camera.
//!
//! Lengths are metres; tuning lengths are for a 1.75 m person and scale with
//! `s = height / 1.75` (marked "×s"). Angles in radians, times in seconds.

use super::gait::{root_at, FootOut, Planner};
use super::gestures::{dog_frame, dog_near, pat_goal, paw_wrist, ArmCtx, DogFrame, FrameCtx};
use super::hands::{mano_rest, FingerPose};
use super::joint::*;
use super::limbs::{pose_arm, pose_head, pose_leg, ArmFrame, Gaze};
use super::math::{finite_or, ry, rz, smooth_min};
use super::persona::Persona;
use super::schedule::{side_idx, Schedule};
use super::skeleton::{rest_offsets_scaled, Builder, ARMS, HAND_LEN_PER_HEIGHT, LEGS, REF_HEIGHT};
use super::track::Track;
use super::{HumanParams, HumanTrack, Q, V3};
use crate::script::{smoothstep, Activity, Gesture, HumanPosture, HumanRoot, Script};
use ndarray::Array3;
use std::f64::consts::TAU;

// ---------------------------------------------------------------------------------------------
// Parameters
// ---------------------------------------------------------------------------------------------

/// Frame rate used when the script's is not a positive finite number, frames per second.
const FALLBACK_FPS: f64 = 60.0;
/// Smallest body height, metres.
const MIN_HEIGHT: f64 = 0.8;
/// Largest body height, metres.
const MAX_HEIGHT: f64 = 2.4;
/// Range of the gesture tempo factor.
const GESTURE_SPEED_RANGE: (f64, f64) = (0.3, 3.0);
/// Range of the gesture amplitude factor.
const AMPLITUDE_RANGE: (f64, f64) = (0.3, 2.0);
/// Glasses camera in front of the head joint (head frame x), metres (×s).
const EGO_FORWARD: f64 = 0.08;
/// Glasses camera above the head joint (head frame z), metres (×s).
const EGO_UP: f64 = 0.03;

// ---------------------------------------------------------------------------------------------
// Whole-body motion
// ---------------------------------------------------------------------------------------------

/// Root speed where walking starts to blend in, m/s.
const WALK_ONSET_SPEED: f64 = 0.05;
/// Speed range over which walking blends in, m/s.
const WALK_BLEND_SPEED: f64 = 0.3;
/// Foot separation along the heading that gives a full gait signal, metres (×s).
const GAIT_FULL_STRIDE: f64 = 0.3;
/// Forward sway amplitude relative to the lateral sway.
const SWAY_FORWARD_AMP: f64 = 0.6;
/// Forward sway frequency relative to the lateral sway.
const SWAY_FORWARD_FREQ: f64 = 1.37;
/// Forward sway phase relative to the lateral sway's (multiplier).
const SWAY_FORWARD_PHASE: f64 = 2.0;

// ---------------------------------------------------------------------------------------------
// Pelvis
// ---------------------------------------------------------------------------------------------

/// Pelvis twist (yaw, toward the forward leg's side) at a full gait signal, rad.
const PELVIS_TWIST: f64 = 0.10;
/// Forward pelvis tilt when walking, rad.
const WALK_PELVIS_PITCH: f64 = 0.04;
/// Forward pelvis tilt in a full crouch, rad.
const CROUCH_PELVIS_PITCH: f64 = 0.30;
/// Pelvis shift back in a full crouch, metres (×s).
const CROUCH_PELVIS_BACK: f64 = 0.12;
/// Pelvis lowering in a full crouch, fraction of the rest pelvis height.
const CROUCH_PELVIS_DROP: f64 = 0.35;
/// Pelvis lowering when walking, metres (×s).
const WALK_PELVIS_DROP: f64 = 0.02;
/// Largest leg extension the pelvis height allows, fraction of the leg length.
const LEG_MAX_EXTENSION: f64 = 0.995;
/// How much higher a foot in mid-air lets the pelvis be than its reach, metres (×s).
const SWING_LEG_SLACK: f64 = 0.5;
/// Smoothing of the pelvis height limit from the legs' reach, metres (×s).
const PELVIS_LIMIT_SMOOTHING: f64 = 0.01;
/// Lowest pelvis, fraction of the rest pelvis height.
const PELVIS_MIN_HEIGHT: f64 = 0.45;

// ---------------------------------------------------------------------------------------------
// Spine and reaching down
// ---------------------------------------------------------------------------------------------

/// Share of the pelvis twist that spine1, spine2, spine3 each counter-rotate.
const SPINE_COUNTER_TWIST: [f64; 3] = [0.45, 0.45, 0.5];
/// Share of the turn toward a reach target taken by spine1, spine2, spine3.
const SPINE_TURN_SHARE: [f64; 3] = [0.4, 0.3, 0.3];
/// Forward bend of spine1, spine2, spine3 in a full crouch, rad.
const SPINE_CROUCH_PITCH: [f64; 3] = [0.12, 0.15, 0.12];
/// Share of the reach lean taken by spine1, spine2, spine3.
const SPINE_LEAN_SHARE: [f64; 3] = [0.4, 0.3, 0.3];
/// Forward bend of spine1 when walking, rad.
const SPINE_WALK_PITCH: f64 = 0.02;
/// Breathing bend (backward on the in-breath) of spine2 and spine3, rad.
const SPINE_BREATH_PITCH: [f64; 2] = [0.004, 0.005];
/// Iterations of the bend-toward-the-reach-target solve (the last one only poses the spine).
const REACH_PASSES: usize = 4;
/// The arm reaches comfortably to this fraction of its length; beyond, the body bends.
const COMFORT_REACH: f64 = 0.9;
/// Turn of the torso toward the reach target per radian of its bearing.
const REACH_TURN_GAIN: f64 = 0.4;
/// Largest torso turn toward a reach target per arm, rad.
const REACH_TURN_MAX: f64 = 0.3;
/// Reach gained per radian of lean, metres (×s).
const LEAN_REACH: f64 = 0.4;
/// Largest reach lean, rad.
const LEAN_MAX: f64 = 0.9;
/// Share of the reach still missing after the lean that the squat deepens by.
const SQUAT_GAIN: f64 = 0.8;
/// Largest extra squat for a reach, metres (×s).
const SQUAT_MAX: f64 = 0.15;

/// The person's constants for one animation.
#[derive(Debug)]
pub(super) struct Body {
    /// Body scale `height / 1.75`.
    pub(super) scale: f64,
    /// Gesture tempo factor.
    pub(super) gesture_speed: f64,
    /// Gesture amplitude factor.
    pub(super) amplitude: f64,
    /// Dominant arm index (0 left, 1 right).
    pub(super) dominant: usize,
    pub(super) persona: Persona,
    /// Rest offsets (parent → joint), metres.
    pub(super) rest: [V3; 24],
    /// Hand length (wrist to middle tip), metres.
    pub(super) hand_len: f64,
    /// MANO rest offsets of the left and right hand, metres.
    pub(super) hand_rest: [[V3; 21]; 2],
    /// Arm length (shoulder to wrist), metres.
    pub(super) arm_reach: f64,
    /// Leg length (hip to ankle), metres.
    pub(super) leg_len: f64,
    /// Glasses camera offset from the head joint in the head frame, metres.
    pub(super) ego_offset: V3,
}

impl Body {
    /// The body of `params`, non-finite or out-of-range values replaced or clamped.
    fn new(params: &HumanParams) -> Self {
        let height = finite_or(params.height, REF_HEIGHT).clamp(MIN_HEIGHT, MAX_HEIGHT);
        let scale = height / REF_HEIGHT;
        let gesture_speed = finite_or(params.gesture_speed, 1.0)
            .clamp(GESTURE_SPEED_RANGE.0, GESTURE_SPEED_RANGE.1);
        let amplitude =
            finite_or(params.amplitude, 1.0).clamp(AMPLITUDE_RANGE.0, AMPLITUDE_RANGE.1);
        let persona = Persona::draw(params.seed);
        let rest = rest_offsets_scaled(scale);
        let hand_len = HAND_LEN_PER_HEIGHT * height;
        Self {
            scale,
            gesture_speed,
            amplitude,
            dominant: side_idx(params.handedness),
            persona,
            rest,
            hand_len,
            hand_rest: [mano_rest(1.0, hand_len), mano_rest(-1.0, hand_len)],
            arm_reach: rest[L_ELBOW].norm() + rest[L_WRIST].norm(),
            leg_len: rest[L_KNEE].norm() + rest[L_ANKLE].norm(),
            ego_offset: V3::new(EGO_FORWARD * scale, 0.0, EGO_UP * scale),
        }
    }
}

/// The heading frame and whole-body motion signals of one frame.
#[derive(Debug)]
pub(super) struct FrameMotion {
    /// Time, seconds.
    pub(super) t: f64,
    /// Heading, rad.
    pub(super) yaw: f64,
    /// Heading forward (unit, horizontal).
    pub(super) fwd: V3,
    /// Heading left (unit, horizontal).
    pub(super) left: V3,
    /// World up.
    pub(super) up: V3,
    /// Ground point under the root, world metres.
    pub(super) root_xy: V3,
    /// Crouch weight, 0..1.
    pub(super) crouch: f64,
    /// Walking weight, 0..1 (from the root speed).
    pub(super) walk: f64,
    /// Both feet from the step planner.
    pub(super) feet: [FootOut; 2],
    pub(super) dog: Option<DogFrame>,
    /// Gait signal, −1..1: +1 with the left foot ahead (0 when standing).
    pub(super) gait: f64,
    /// Breathing signal, −1..1.
    pub(super) breath: f64,
    /// Standing sway of the pelvis to the left, metres.
    pub(super) sway_left: f64,
    /// Standing sway of the pelvis forward, metres.
    pub(super) sway_forward: f64,
}

/// Heading forward and left unit vectors (horizontal) of the yaw `yaw` (rad).
fn heading(yaw: f64) -> (V3, V3) {
    let (sy, cy) = yaw.sin_cos();
    (V3::new(cy, sy, 0.0), V3::new(-sy, cy, 0.0))
}

/// Crouch weight (0..1) of the script's posture at `t` seconds.
fn crouch_weight(script: &Script, t: f64) -> f64 {
    let (posture, weight) = script.posture_at(t);
    if posture == HumanPosture::Crouch {
        finite_or(weight, 0.0).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Walking weight (0..1) at root speed `speed` (m/s).
fn walk_weight(speed: f64) -> f64 {
    smoothstep((speed - WALK_ONSET_SPEED) / WALK_BLEND_SPEED)
}

/// Gait signal (−1..1, +1 with the left foot ahead) from the feet, scaled by the walking
/// weight `walk`.
fn gait_signal(feet: &[FootOut; 2], fwd: V3, scale: f64, walk: f64) -> f64 {
    let rel = (feet[0].ankle - feet[1].ankle).dot(&fwd);
    (rel / (GAIT_FULL_STRIDE * scale)).clamp(-1.0, 1.0) * walk
}

/// Standing sway of the pelvis (left, forward), metres, at `t` seconds; `still` = 1 − the
/// walking weight.
fn sway(persona: &Persona, scale: f64, t: f64, still: f64) -> (f64, f64) {
    let left =
        persona.sway_amp * scale * (TAU * persona.sway_f * t + persona.sway_ph).sin() * still;
    let forward = SWAY_FORWARD_AMP
        * persona.sway_amp
        * scale
        * (TAU * persona.sway_f * SWAY_FORWARD_FREQ * t + SWAY_FORWARD_PHASE * persona.sway_ph)
            .sin()
        * still;
    (left, forward)
}

/// The heading frame, posture and walking weights, feet, dog and the breathing, gait and
/// sway signals of frame `f` at `t` seconds (advances the step planner).
fn frame_motion(
    script: &Script,
    body: &Body,
    planner: &mut Planner,
    dog_keypoints: Option<&Array3<f32>>,
    f: usize,
    t: f64,
) -> FrameMotion {
    let root: HumanRoot = root_at(script, t);
    let (fwd, left) = heading(root.yaw);
    let crouch = crouch_weight(script, t);
    let walk = walk_weight(root.speed);
    let feet = planner.update(t, script);
    let dog = dog_frame(dog_keypoints, f);
    let gait = gait_signal(&feet, fwd, body.scale, walk);
    let persona = &body.persona;
    let breath = (TAU * persona.breath_f * t + persona.breath_ph).sin();
    let (sway_left, sway_forward) = sway(persona, body.scale, t, 1.0 - walk);
    FrameMotion {
        t,
        yaw: root.yaw,
        fwd,
        left,
        up: V3::z(),
        root_xy: V3::new(root.pos.x, root.pos.y, 0.0),
        crouch,
        walk,
        feet,
        dog,
        gait,
        breath,
        sway_left,
        sway_forward,
    }
}

/// Pelvis twist (yaw relative to the heading), rad: toward the side of the forward leg.
fn pelvis_twist(motion: &FrameMotion) -> f64 {
    -PELVIS_TWIST * motion.gait
}

/// Global pelvis orientation: heading plus `twist` (rad), tilted forward by walking and
/// crouching.
fn pelvis_orientation(motion: &FrameMotion, twist: f64) -> Q {
    rz(motion.yaw + twist)
        * ry(WALK_PELVIS_PITCH * motion.walk + CROUCH_PELVIS_PITCH * motion.crouch)
}

/// Pelvis position, world metres: over the root, shifted back and down by the crouch, down a
/// little when walking, swaying when standing, and lowered (smoothly) where a grounded leg
/// could not reach its ankle (this makes the walking bob).
fn pelvis_position(body: &Body, motion: &FrameMotion, pelvis_rot: Q) -> V3 {
    let scale = body.scale;
    let rest = &body.rest;
    let mut pelvis = motion.root_xy
        + motion.fwd * (-CROUCH_PELVIS_BACK * scale * motion.crouch + motion.sway_forward)
        + motion.left * motion.sway_left;
    let z_base = rest[PELVIS].z * (1.0 - CROUCH_PELVIS_DROP * motion.crouch)
        - WALK_PELVIS_DROP * scale * motion.walk;
    pelvis.z = z_base;
    let mut z_lim = f64::INFINITY;
    for (i, leg) in LEGS.iter().enumerate() {
        let hip = pelvis + pelvis_rot * rest[leg[0]];
        let ankle = motion.feet[i].ankle;
        let horizontal = ((hip.x - ankle.x).powi(2) + (hip.y - ankle.y).powi(2)).sqrt();
        let max_len = LEG_MAX_EXTENSION * body.leg_len;
        let vertical = if horizontal < max_len {
            (max_len * max_len - horizontal * horizontal).sqrt()
        } else {
            0.0
        };
        // A foot in the air does not hold the pelvis down.
        let slack = (1.0 - motion.feet[i].ground) * SWING_LEG_SLACK * scale;
        z_lim = z_lim.min(pelvis.z + (ankle.z + vertical - hip.z) + slack);
    }
    pelvis.z = smooth_min(z_base, z_lim, PELVIS_LIMIT_SMOOTHING * scale)
        .max(PELVIS_MIN_HEIGHT * rest[PELVIS].z);
    pelvis
}

// ---------------------------------------------------------------------------------------------
// Reaching down to the dog
// ---------------------------------------------------------------------------------------------

/// Per-arm weights (0..) of reaching down to the dog at one frame.
#[derive(Debug, Default)]
pub(super) struct ReachWeights {
    /// Weight of explicit `Pat` gestures.
    pub(super) pat: [f64; 2],
    /// Weight of reaching to the dog (pat, petting, palm up to a paw); zero without a dog.
    pub(super) reach: [f64; 2],
    /// Seconds since the pat (or petting) began.
    pub(super) pat_time: [f64; 2],
    /// Whether the reach is to a paw (`PalmUp`) rather than the withers.
    pub(super) to_paw: [bool; 2],
}

/// The reach weights of both arms at `t` seconds; `has_dog`: whether a dog is given.
fn reach_weights(sched: &Schedule, t: f64, has_dog: bool, dominant: usize) -> ReachWeights {
    let mut r = ReachWeights::default();
    for (idx, pat) in r.pat.iter_mut().enumerate() {
        sched.for_each(idx, t, |ev, w| {
            if ev.gesture == Gesture::Pat {
                *pat += w;
            }
        });
    }
    if !has_dog {
        return r;
    }
    for (idx, ((reach, tau), paw)) in r
        .reach
        .iter_mut()
        .zip(r.pat_time.iter_mut())
        .zip(r.to_paw.iter_mut())
        .enumerate()
    {
        sched.for_each(idx, t, |ev, w| match ev.gesture {
            Gesture::Pat => {
                *reach += w;
                *tau = t - ev.start;
            }
            Gesture::PalmUp => {
                *reach += w;
                *paw = true;
            }
            _ => {}
        });
    }
    if let Some((Activity::Petting, wa, tau)) = sched.activity(t) {
        let wd = r.reach[dominant].min(1.0);
        if wd < 1e-9 {
            r.pat_time[dominant] = tau;
        }
        r.reach[dominant] = wd + wa * (1.0 - wd) * (1.0 - r.pat[1 - dominant].min(1.0));
    }
    r
}

/// Poses spine1..3: counter-rotating the pelvis `twist`, turned by `lean_yaw` and bent forward
/// by `lean` (rad) toward a reach target, bent by the crouch and walking, breathing.
fn pose_spine(pose: &mut Builder, motion: &FrameMotion, twist: f64, lean_yaw: f64, lean: f64) {
    let (crouch, walk, breath) = (motion.crouch, motion.walk, motion.breath);
    let turn = |k: usize| rz(-SPINE_COUNTER_TWIST[k] * twist + SPINE_TURN_SHARE[k] * lean_yaw);
    pose.set(
        SPINE1,
        turn(0)
            * ry(SPINE_CROUCH_PITCH[0] * crouch
                + SPINE_WALK_PITCH * walk
                + SPINE_LEAN_SHARE[0] * lean),
    );
    pose.set(
        SPINE2,
        turn(1)
            * ry(
                SPINE_CROUCH_PITCH[1] * crouch - SPINE_BREATH_PITCH[0] * breath
                    + SPINE_LEAN_SHARE[1] * lean,
            ),
    );
    pose.set(
        SPINE3,
        turn(2)
            * ry(
                SPINE_CROUCH_PITCH[2] * crouch - SPINE_BREATH_PITCH[1] * breath
                    + SPINE_LEAN_SHARE[2] * lean,
            ),
    );
}

/// Arm `idx`'s shoulder (world metres) with its collar at rest, from the posed spine3.
pub(super) fn rest_collar_shoulder(pose: &Builder, rest: &[V3; 24], idx: usize) -> V3 {
    pose.child_pos(ARMS[idx][0]) + pose.g[SPINE3] * rest[ARMS[idx][1]]
}

/// Arm `idx`'s reach target (world metres) and its weight (faded by [`dog_near`]): the higher
/// front paw for a palm up, else the pat wrist target on the withers. `None` without a dog.
fn reach_target(
    ctx: &FrameCtx,
    arm: &ArmCtx,
    reach: &ReachWeights,
    weight: f64,
) -> Option<(V3, f64)> {
    let dog = ctx.dog?;
    if reach.to_paw[arm.idx] {
        let (paw, _) = paw_wrist(ctx, arm)?;
        Some((paw, weight * dog_near(ctx, paw)))
    } else {
        Some((
            pat_goal(ctx, arm, reach.pat_time[arm.idx]).wrist,
            weight * dog_near(ctx, dog.withers),
        ))
    }
}

/// Poses the pelvis and spine, bending the torso over (≤ [`LEAN_MAX`]) and turning it toward a
/// reach target that the arm alone cannot reach; what bending cannot give, a deeper squat
/// (≤ [`SQUAT_MAX`]·s) does. Returns the squat depth, metres.
fn bend_toward_reach(
    pose: &mut Builder,
    ctx: &FrameCtx,
    body: &Body,
    motion: &FrameMotion,
    reach: &ReachWeights,
    pelvis: (V3, Q),
    twist: f64,
) -> f64 {
    let scale = body.scale;
    let (pelvis_pos, pelvis_rot) = pelvis;
    let (mut lean, mut lean_yaw, mut drop) = (0.0f64, 0.0f64, 0.0f64);
    for pass in 0..REACH_PASSES {
        pose.set_root(pelvis_pos - motion.up * drop, pelvis_rot);
        pose_spine(pose, motion, twist, lean_yaw, lean);
        if pass == REACH_PASSES - 1 || reach.reach.iter().all(|w| *w <= 0.0) {
            break;
        }
        // How far the most demanding arm's target is beyond its comfortable reach, metres.
        let mut excess = 0.0f64;
        for idx in 0..2 {
            let w = reach.reach[idx].min(1.0);
            if w <= 0.0 {
                continue;
            }
            let shoulder = rest_collar_shoulder(pose, &body.rest, idx);
            let arm = ArmCtx {
                sigma: if idx == 0 { 1.0 } else { -1.0 },
                idx,
                shoulder,
                reach: body.arm_reach,
                swing: 0.0,
            };
            let (target, w) = reach_target(ctx, &arm, reach, w).unwrap_or((shoulder, 0.0));
            if w <= 0.0 {
                continue;
            }
            let d = target - shoulder;
            excess = excess.max(w * (d.norm() - COMFORT_REACH * body.arm_reach));
            if pass == 0 {
                let bearing = d.dot(&motion.left).atan2(d.dot(&motion.fwd));
                lean_yaw += w * (REACH_TURN_GAIN * bearing).clamp(-REACH_TURN_MAX, REACH_TURN_MAX);
            }
        }
        let lean_new = (lean + excess / (LEAN_REACH * scale)).clamp(0.0, LEAN_MAX);
        let used = (lean_new - lean) * LEAN_REACH * scale;
        lean = lean_new;
        drop = (drop + SQUAT_GAIN * (excess - used)).clamp(0.0, SQUAT_MAX * scale);
    }
    drop
}

// ---------------------------------------------------------------------------------------------
// The animation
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
        FALLBACK_FPS
    };
    let body = Body::new(params);
    let sched = Schedule::new(script, body.gesture_speed);
    let mut planner = Planner::new(script, body.scale, &body.persona, &body.rest);
    let mut track = Track::new(n, &body.rest);

    let mut gaze = Gaze::new(fps);
    // Bend-plane memory of the two-bone IK of each arm and leg.
    let mut arm_prev: [Option<V3>; 2] = [None; 2];
    let mut leg_prev: [Option<V3>; 2] = [None; 2];

    for f in 0..n {
        let t = f as f64 / fps;
        let motion = frame_motion(script, &body, &mut planner, dog_keypoints, f, t);

        let twist = pelvis_twist(&motion);
        let pelvis_rot = pelvis_orientation(&motion, twist);
        let mut pelvis = pelvis_position(&body, &motion, pelvis_rot);

        let mut pose = Builder::new(&body.rest);
        pose.set_root(pelvis, pelvis_rot);
        let mut ctx = FrameCtx {
            t,
            scale: body.scale,
            yaw: motion.yaw,
            fwd: motion.fwd,
            left: motion.left,
            up: motion.up,
            root: motion.root_xy,
            spine3: V3::zeros(),
            gesture_speed: body.gesture_speed,
            amplitude: body.amplitude,
            hand_len: body.hand_len,
            persona: &body.persona,
            dog: motion.dog,
        };
        let reach = reach_weights(&sched, t, motion.dog.is_some(), body.dominant);
        let drop = bend_toward_reach(
            &mut pose,
            &ctx,
            &body,
            &motion,
            &reach,
            (pelvis, pelvis_rot),
            twist,
        );
        pelvis.z -= drop;
        ctx.spine3 = pose.p[SPINE3];

        let arm_frame = ArmFrame {
            ctx: &ctx,
            body: &body,
            sched: &sched,
            motion: &motion,
            reach: &reach,
            clap: sched.clap(t),
        };
        let mut fingers = [FingerPose::default(); 2];
        for (idx, fp) in fingers.iter_mut().enumerate() {
            *fp = pose_arm(&mut pose, &arm_frame, idx, &mut arm_prev[idx]);
        }
        for (idx, foot) in motion.feet.iter().enumerate() {
            pose_leg(
                &mut pose,
                &body.rest,
                foot,
                motion.fwd,
                idx,
                &mut leg_prev[idx],
            );
        }
        pose_head(&mut pose, &body, &sched, &motion, &mut gaze);

        let (positions, rotations) = track.store_body(f, &pose.local, pelvis, motion.root_xy);
        track.store_hands(f, &fingers, &body.hand_rest, &positions, &rotations);
        track.store_ego(f, &positions, &rotations, body.ego_offset);
    }
    track.into_track()
}
