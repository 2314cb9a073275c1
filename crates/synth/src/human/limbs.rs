//! The limbs and the head of one frame: arms from the blended gesture goals (two-bone IK,
//! collar lift, forearm twist), legs to the step planner's feet, and the head's gaze.
//! Lengths in metres (tuning lengths ×s = height / 1.75), angles in radians.

use super::animate::{rest_collar_shoulder, Body, FrameMotion, ReachWeights};
use super::blend::Blend;
use super::gait::{FootOut, Planner};
use super::gestures::{
    clap_goal, gesture_goal, idle_goal, pat_goal, tug_goal, v3, ArmCtx, FrameCtx,
};
use super::hands::FingerPose;
use super::joint::*;
use super::math::{rx, ry, rz, safe_normalize, two_bone, v_finite};
use super::schedule::Schedule;
use super::skeleton::{Builder, ARMS, LEGS};
use super::{Q, V3};
use crate::script::{smoothstep, Activity, Gesture};
use nalgebra::Unit;

// Tuning of the arms and legs.

/// Where the wrist blend leans when the goals disagree (heading frame: forward, outward, up;
/// unnormalised).
const ARM_BLEND_BIAS: [f64; 3] = [0.6, 0.6, -0.3];
/// Farthest the wrist may be behind the shoulder, metres (×s).
const WRIST_MAX_BEHIND: f64 = 0.25;
/// Farthest the wrist may be across the body from the shoulder, metres (×s).
const WRIST_MAX_ACROSS: f64 = 0.25;
/// Lowest wrist above the ground, metres (×s).
const WRIST_MIN_HEIGHT: f64 = 0.05;
/// Collar elevation with the wrist well above the shoulder, rad.
const COLLAR_RAISE: f64 = 0.28;
/// Wrist height above the shoulder for the full collar elevation, metres (×s).
const COLLAR_RAISE_HEIGHT: f64 = 0.45;
/// Collar elevation with the breath, rad.
const COLLAR_BREATH: f64 = 0.006;
/// Largest forearm twist (pronation / supination), rad.
const FOREARM_TWIST_MAX: f64 = 1.8;
/// Knee pole: weight of the foot's direction...
const KNEE_POLE_FOOT: f64 = 0.7;
/// ...and of the heading.
const KNEE_POLE_HEADING: f64 = 0.3;

// Tuning of the head.

/// Extra head pitch (down) when walking and no dog is given, rad.
const WALK_HEAD_PITCH: f64 = 0.1;
/// How far the gaze turns toward a point / throw target (rest: the dog or ahead).
const TARGET_GAZE_SHARE: f64 = 0.7;
/// Largest gaze yaw relative to the chest, rad.
const GAZE_YAW_MAX: f64 = 1.2;
/// Lowest gaze pitch relative to the chest, rad.
const GAZE_PITCH_MIN: f64 = -1.0;
/// Highest gaze pitch relative to the chest, rad.
const GAZE_PITCH_MAX: f64 = 0.6;
/// Time constant of the gaze smoothing, seconds.
const GAZE_SMOOTHING: f64 = 0.12;
/// Share of the gaze turn taken by the neck...
const NECK_GAZE_SHARE: f64 = 0.4;
/// ...and by the head.
const HEAD_GAZE_SHARE: f64 = 0.6;

// ---------------------------------------------------------------------------------------------
// Arms
// ---------------------------------------------------------------------------------------------

/// What posing an arm needs of the frame.
#[derive(Debug)]
pub(super) struct ArmFrame<'a> {
    /// The frame as the gesture goals see it.
    pub(super) ctx: &'a FrameCtx<'a>,
    pub(super) body: &'a Body,
    pub(super) sched: &'a Schedule<'a>,
    pub(super) motion: &'a FrameMotion,
    pub(super) reach: &'a ReachWeights,
    /// Clap weight (0..1) and contact time (seconds), see [`Schedule::clap`].
    pub(super) clap: (f64, f64),
}

/// The blend of arm `arm`'s goals: its gestures (total weight ≤ 1), then the dominant hand's
/// activity (tug, petting) in what is left, the idle arm in the rest, and over all of it the
/// clap.
fn arm_blend(frame: &ArmFrame, arm: &ArmCtx) -> Blend {
    let (ctx, body, sched, reach) = (frame.ctx, frame.body, frame.sched, frame.reach);
    let (idx, t) = (arm.idx, ctx.t);
    let mut blend = Blend::new(arm.shoulder, ctx.hv(arm.sigma, v3(ARM_BLEND_BIAS)));
    let mut wsum = 0.0;
    sched.for_each(idx, t, |ev, w| {
        blend.add(&gesture_goal(ev, ctx, arm), w);
        wsum += w;
    });
    if wsum > 1.0 {
        blend.scale(1.0 / wsum);
        wsum = 1.0;
    }
    if idx == body.dominant {
        if let Some((act, wa, tau)) = sched.activity(t) {
            // Petting uses the dominant hand unless the other hand already pats.
            let other = if act == Activity::Petting {
                reach.pat[1 - idx].min(1.0)
            } else {
                0.0
            };
            let w = wa * (1.0 - wsum) * (1.0 - other);
            let g = match act {
                Activity::Tug => tug_goal(ctx, arm, tau),
                _ => pat_goal(ctx, arm, tau),
            };
            blend.add(&g, w);
            wsum += w;
        }
    }
    blend.add(&idle_goal(ctx, arm), 1.0 - wsum);
    let (w_clap, t_contact) = frame.clap;
    if w_clap > 0.0 {
        blend.scale(1.0 - w_clap);
        blend.add(&clap_goal(ctx, arm, t, t_contact), w_clap);
    }
    blend
}

/// `target` (world metres) moved within the comfort limits around `shoulder`: not far behind
/// it, not far across the body, not below the floor.
fn comfortable_wrist(target: V3, shoulder: V3, sigma: f64, motion: &FrameMotion, scale: f64) -> V3 {
    let mut target = target;
    let o = target - shoulder;
    let back = (-WRIST_MAX_BEHIND * scale - o.dot(&motion.fwd)).max(0.0);
    let across = (-WRIST_MAX_ACROSS * scale - sigma * o.dot(&motion.left)).max(0.0);
    target += motion.fwd * back + motion.left * (sigma * across);
    target.z = target.z.max(WRIST_MIN_HEIGHT * scale);
    target
}

/// Poses arm `idx` (collar, shoulder, elbow, wrist, hand) from its goal blend with two-bone
/// IK; returns its finger pose. `arm_prev` is the IK's bend-plane memory of this arm.
pub(super) fn pose_arm(
    pose: &mut Builder,
    frame: &ArmFrame,
    idx: usize,
    arm_prev: &mut Option<V3>,
) -> FingerPose {
    let (body, motion) = (frame.body, frame.motion);
    let rest = &body.rest;
    let scale = body.scale;
    let [collar, shoulder_j, elbow_j, wrist_j, hand_j] = ARMS[idx];
    let sigma = if idx == 0 { 1.0 } else { -1.0 };
    let shoulder0 = rest_collar_shoulder(pose, rest, idx);
    let swing = body.persona.arm_swing * if idx == 0 { -motion.gait } else { motion.gait };
    let arm = ArmCtx {
        sigma,
        idx,
        shoulder: shoulder0,
        reach: body.arm_reach,
        swing,
    };
    let blend = arm_blend(frame, &arm);
    let target = comfortable_wrist(blend.wrist(), shoulder0, sigma, motion, scale);
    // The collar lifts as the hand rises above the shoulder, and with the breath.
    let elev = COLLAR_RAISE * smoothstep((target.z - shoulder0.z) / (COLLAR_RAISE_HEIGHT * scale))
        + COLLAR_BREATH * motion.breath;
    pose.set(collar, rx(sigma * elev));
    let shoulder = pose.child_pos(shoulder_j);
    let (g_upper, g_fore) = two_bone(
        shoulder,
        target,
        blend.pole(),
        (rest[elbow_j], rest[wrist_j], -V3::x()),
        arm_prev,
    );
    // The forearm takes the hand's twist about its axis (pronation / supination, as in SMPL
    // fits, within ±FOREARM_TWIST_MAX); the wrist keeps the rest (flexion / deviation).
    let axis = Unit::new_normalize(safe_normalize(rest[wrist_j], V3::y()));
    let (theta, hand_swing) = blend.hand_local(g_fore, axis.into_inner());
    let g_hand = g_fore * hand_swing * Q::from_axis_angle(&axis, theta);
    let g_fore =
        g_fore * Q::from_axis_angle(&axis, theta.clamp(-FOREARM_TWIST_MAX, FOREARM_TWIST_MAX));
    pose.set_global(shoulder_j, g_upper);
    pose.set_global(elbow_j, g_fore);
    pose.set_global(wrist_j, g_hand);
    pose.set(hand_j, Q::identity());
    blend.fingers()
}

// ---------------------------------------------------------------------------------------------
// Legs
// ---------------------------------------------------------------------------------------------

/// Poses leg `idx` (hip, knee, ankle, foot) with two-bone IK to the planner's ankle, the knee
/// toward the toes; the foot takes the planner's yaw and pitch. `leg_prev` is the IK's
/// bend-plane memory of this leg.
pub(super) fn pose_leg(
    pose: &mut Builder,
    rest: &[V3; 24],
    foot: &FootOut,
    fwd: V3,
    idx: usize,
    leg_prev: &mut Option<V3>,
) {
    let [hip, knee, ankle, toe] = LEGS[idx];
    let hip_pos = pose.child_pos(hip);
    let foot_dir = V3::new(foot.yaw.cos(), foot.yaw.sin(), 0.0);
    let pole = safe_normalize(foot_dir * KNEE_POLE_FOOT + fwd * KNEE_POLE_HEADING, fwd);
    let (g_thigh, g_shin) = two_bone(
        hip_pos,
        foot.ankle,
        pole,
        (rest[knee], rest[ankle], V3::x()),
        leg_prev,
    );
    pose.set_global(hip, g_thigh);
    pose.set_global(knee, g_shin);
    pose.set_global(ankle, Planner::foot_rot(foot.yaw, foot.pitch));
    pose.set(toe, Q::identity());
}

// ---------------------------------------------------------------------------------------------
// Head
// ---------------------------------------------------------------------------------------------

/// Where the eyes (at `eye`, world metres) want to look (unit, world): at the dog's withers,
/// else ahead and slightly down; turned most of the way toward an active point / throw target.
fn gaze_direction(body: &Body, sched: &Schedule, motion: &FrameMotion, eye: V3) -> V3 {
    let head_pitch = body.persona.head_pitch - WALK_HEAD_PITCH * motion.walk;
    let mut dir = match motion.dog {
        Some(d) => safe_normalize(d.withers - eye, motion.fwd),
        None => motion.fwd * head_pitch.cos() + motion.up * head_pitch.sin(),
    };
    let mut w_target = 0.0;
    let mut target_dir = V3::zeros();
    for idx in 0..2 {
        sched.for_each(idx, motion.t, |ev, w| {
            if matches!(ev.gesture, Gesture::Point | Gesture::Throw) {
                if let Some(tg) = ev.target {
                    let d = V3::new(tg.x, tg.y, 0.0) - eye;
                    if v_finite(&d) {
                        target_dir += safe_normalize(d, motion.fwd) * w;
                        w_target += w;
                    }
                }
            }
        });
    }
    if w_target > 1e-9 {
        let k = TARGET_GAZE_SHARE * w_target.min(1.0);
        dir = safe_normalize(dir * (1.0 - k) + safe_normalize(target_dir, dir) * k, dir);
    }
    dir
}

/// The smoothed gaze, carried from frame to frame.
#[derive(Debug)]
pub(super) struct Gaze {
    /// Last frame's gaze yaw and pitch relative to the chest, rad.
    last: Option<(f64, f64)>,
    /// Per-frame smoothing factor (0..1).
    alpha: f64,
}

impl Gaze {
    /// No gaze yet, smoothing over [`GAZE_SMOOTHING`] at `fps` frames per second.
    pub(super) fn new(fps: f64) -> Self {
        Self {
            last: None,
            alpha: 1.0 - (-(1.0 / fps) / GAZE_SMOOTHING).exp(),
        }
    }
}

/// Poses the neck and head toward [`gaze_direction`]: yaw and pitch relative to the chest,
/// clamped, smoothed (`gaze`, updated) and shared between neck and head.
pub(super) fn pose_head(
    pose: &mut Builder,
    body: &Body,
    sched: &Schedule,
    motion: &FrameMotion,
    gaze: &mut Gaze,
) {
    let g_chest = pose.g[SPINE3];
    let eye = pose.child_pos(NECK) + g_chest * (body.rest[HEAD] + body.ego_offset);
    let dir = gaze_direction(body, sched, motion, eye);
    let d = g_chest.inverse() * dir;
    let yaw_t = d.y.atan2(d.x).clamp(-GAZE_YAW_MAX, GAZE_YAW_MAX);
    let pitch_t =
        d.z.atan2((d.x * d.x + d.y * d.y).sqrt())
            .clamp(GAZE_PITCH_MIN, GAZE_PITCH_MAX);
    let (yaw, pitch) = match gaze.last {
        Some((gy, gp)) => (
            gy + (yaw_t - gy) * gaze.alpha,
            gp + (pitch_t - gp) * gaze.alpha,
        ),
        None => (yaw_t, pitch_t),
    };
    gaze.last = Some((yaw, pitch));
    pose.set(
        NECK,
        rz(NECK_GAZE_SHARE * yaw) * ry(-NECK_GAZE_SHARE * pitch),
    );
    pose.set(
        HEAD,
        rz(HEAD_GAZE_SHARE * yaw) * ry(-HEAD_GAZE_SHARE * pitch),
    );
}
