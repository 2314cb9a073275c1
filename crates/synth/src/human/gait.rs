//! The step planner: where each foot is at each frame.
//!
//! A foot stays planted (it does not move at all) until it is lifted for a swing to where it
//! will be under the body during its next stance. Step frequency grows with speed; double
//! support shrinks with speed and turns into a short flight phase when running; the trailing
//! heel of a walk lifts (the foot rolls over its toe) before toe-off. In-place turns and stops
//! are stepped too. Lengths in metres (tuning lengths are for a 1.75 m person, ×s), times in
//! seconds, angles in radians.

use super::joint::*;
use super::math::{ry, rz};
use super::persona::Persona;
use super::{Q, V3};
use crate::script::{smoothstep, wrap_angle, HumanRoot, Script};
use nalgebra::Vector2;
use std::f64::consts::PI;

/// Neutral ankle position behind the root, metres (×s).
const NEUTRAL_ANKLE_BACK: f64 = 0.02;
/// Step frequency standing / walking slowly, steps per second (for s = 1; ÷√s).
const CADENCE_MIN: f64 = 1.5;
/// Step frequency gain with speed, steps per metre.
const CADENCE_PER_SPEED: f64 = 0.6;
/// Highest step frequency, steps per second (for s = 1; ÷√s).
const CADENCE_MAX: f64 = 3.2;
/// How far ahead the planner looks for a speed-up when choosing the step period, seconds.
const SPEED_LOOKAHEAD: f64 = 0.3;
/// Speed where the gait starts turning into a run, m/s.
const RUN_ONSET_SPEED: f64 = 1.8;
/// Speed range over which walking turns into running, m/s.
const RUN_BLEND_SPEED: f64 = 1.0;
/// Double support when walking, fraction of the step period.
const DOUBLE_SUPPORT_WALK: f64 = 0.22;
/// Reduction of double support when running (negative double support = flight), fraction of
/// the step period.
const DOUBLE_SUPPORT_RUN_DROP: f64 = 0.35;
/// A foot lands where the body will be this far into its next stance, fraction of
/// (step period + double support).
const LANDING_LOOKAHEAD: f64 = 0.4;
/// A foot this far from its neutral position triggers a step, metres (×s).
const STEP_TRIGGER_DIST: f64 = 0.04;
/// A foot turned this far from its neutral yaw triggers a step, rad.
const STEP_TRIGGER_YAW: f64 = 0.25;
/// A foot whose heel is up more than this is lifted first, rad.
const HEEL_UP: f64 = 0.02;
/// Step urgency added to a foot whose heel is up (it steps first).
const HEEL_UP_PRIORITY: f64 = 10.0;
/// Step urgency added to the foot that did not step last (feet alternate on ties).
const ALTERNATE_PRIORITY: f64 = 1e-3;
/// Swing foot clearance of a step in place, metres (×s).
const SWING_LIFT_MIN: f64 = 0.015;
/// Swing foot clearance per metre of step length.
const SWING_LIFT_PER_STEP: f64 = 0.12;
/// Largest swing foot clearance, metres (×s).
const SWING_LIFT_MAX: f64 = 0.09;
/// Speed where the trailing heel starts to lift before toe-off, m/s.
const HEEL_OFF_SPEED: f64 = 0.3;
/// Speed range over which the heel-off fades in, m/s.
const HEEL_OFF_SPEED_BLEND: f64 = 0.5;
/// Largest heel lift (foot pitch about the toe), rad.
const HEEL_OFF_MAX: f64 = 0.9;
/// The heel lifts over this long before toe-off, fraction of the step period.
const HEEL_OFF_LEAD: f64 = 0.7;
/// The heel lifts once the toe is this far behind the root, metres (×s)...
const HEEL_OFF_BEHIND: f64 = 0.1;
/// ...fully this much further behind, metres (×s).
const HEEL_OFF_BEHIND_BLEND: f64 = 0.2;
/// The swing foot starts travelling this far into the swing, fraction of the swing.
const SWING_TRAVEL_DELAY: f64 = 0.08;
/// The swing foot travels over this part of the swing, fraction of the swing.
const SWING_TRAVEL_SPAN: f64 = 0.84;
/// The lifted heel comes down over the first part of the swing, fraction of the swing.
const SWING_HEEL_FADE: f64 = 0.5;
/// A swing foot counts as grounded near lift-off and touch-down, fraction of the swing.
const SWING_GROUND_FADE: f64 = 0.25;

/// A foot in the air, from lift-off to touch-down.
#[derive(Debug, Clone, Copy)]
struct Swing {
    /// Ankle at lift-off, world metres.
    from: V3,
    /// Foot yaw at lift-off, rad.
    from_yaw: f64,
    /// Heel lift at lift-off, rad.
    from_pitch: f64,
    /// Ankle xy at touch-down, world metres.
    to: Vector2<f64>,
    /// Foot yaw at touch-down, rad (unwrapped from `from_yaw`).
    to_yaw: f64,
    /// Lift-off time, seconds.
    t0: f64,
    /// Touch-down time, seconds.
    t1: f64,
    /// Clearance at mid-swing, metres.
    lift: f64,
}

/// One foot's planner state.
#[derive(Debug, Clone, Copy)]
struct Foot {
    /// Ankle xy when the foot is flat on the ground.
    ankle: Vector2<f64>,
    /// Foot yaw, rad.
    yaw: f64,
    /// Heel lift (foot pitch about the toe, rad).
    heel: f64,
    /// The swing in progress, if any.
    swing: Option<Swing>,
}

/// Where a foot is at one frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct FootOut {
    /// Ankle joint, world metres.
    pub(super) ankle: V3,
    /// Foot yaw, rad.
    pub(super) yaw: f64,
    /// Foot pitch (heel lift), rad.
    pub(super) pitch: f64,
    /// 1 on the ground, fading to 0 in mid-swing.
    pub(super) ground: f64,
}

/// Step timing at one frame.
#[derive(Debug, Clone, Copy)]
struct StepTiming {
    /// Speed the steps are timed for (now or shortly ahead, the larger), m/s.
    speed: f64,
    /// Step period, seconds.
    period: f64,
    /// Double support (negative: flight), seconds.
    double_support: f64,
    /// Swing duration, seconds.
    swing: f64,
    /// How far into its next stance a foot lands under the body, seconds.
    land_ahead: f64,
}

/// The step planner of one person (state carried from frame to frame).
#[derive(Debug)]
pub(super) struct Planner {
    feet: [Foot; 2],
    /// Last touch-down time, seconds.
    last_land: f64,
    /// The foot that stepped last (0 left, 1 right).
    last_foot: usize,
    /// Body scale `height / 1.75`.
    s: f64,
    /// Ankle height with the foot flat, metres.
    ankle_h: f64,
    /// Ankle → toe offset in the foot frame.
    foot_off: V3,
    /// Half the stance width, metres (×s).
    half_width: f64,
    /// Toe-out angle, rad.
    toe_out: f64,
}

/// The script's root at `t`, with a non-finite root replaced by the origin at rest.
pub(super) fn root_at(script: &Script, t: f64) -> HumanRoot {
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
    /// Both feet in their neutral stance under the script's root at t = 0; `s` = body scale,
    /// `rest` = the scaled rest offsets (metres).
    pub(super) fn new(script: &Script, s: f64, persona: &Persona, rest: &[V3; 24]) -> Self {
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

    /// Neutral ankle xy (world metres) and yaw (rad) of foot `i` under the root `r`.
    fn neutral(&self, r: &HumanRoot, i: usize) -> (Vector2<f64>, f64) {
        let sigma = if i == 0 { 1.0 } else { -1.0 };
        let (sy, cy) = r.yaw.sin_cos();
        let fx = -NEUTRAL_ANKLE_BACK * self.s;
        let ly = sigma * self.half_width * self.s;
        (
            r.pos + Vector2::new(cy * fx - sy * ly, sy * fx + cy * ly),
            r.yaw + sigma * self.toe_out,
        )
    }

    /// Step period at speed `v` (m/s), seconds.
    fn step_period(&self, v: f64) -> f64 {
        let cadence =
            (CADENCE_MIN + CADENCE_PER_SPEED * v).clamp(CADENCE_MIN, CADENCE_MAX) / self.s.sqrt();
        1.0 / cadence
    }

    /// Global foot (ankle joint) rotation from its yaw and pitch (heel lift), rad.
    pub(super) fn foot_rot(yaw: f64, pitch: f64) -> Q {
        rz(yaw) * ry(pitch)
    }

    /// Toe joint of a planted foot, world metres.
    fn toe(&self, f: &Foot) -> V3 {
        V3::new(f.ankle.x, f.ankle.y, self.ankle_h) + rz(f.yaw) * self.foot_off
    }

    /// Ankle of a planted foot, rolled over its toe by the heel lift, world metres.
    fn planted_ankle(&self, f: &Foot) -> V3 {
        self.toe(f) - Self::foot_rot(f.yaw, f.heel) * self.foot_off
    }

    /// Advances the planner to time `t` (seconds, called once per frame in order) and returns
    /// where both feet are.
    pub(super) fn update(&mut self, t: f64, script: &Script) -> [FootOut; 2] {
        self.land(t);
        let now = root_at(script, t);
        let timing = self.timing(t, script, &now);
        self.maybe_lift(t, script, &timing);
        self.heel_off(t, &now, &timing);
        self.feet_at(t)
    }

    /// Plants the swing feet whose touch-down time has come.
    fn land(&mut self, t: f64) {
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
    }

    /// Step timing at `t` for the root `now`.
    fn timing(&self, t: f64, script: &Script, now: &HumanRoot) -> StepTiming {
        let speed = now.speed.max(root_at(script, t + SPEED_LOOKAHEAD).speed);
        let period = self.step_period(speed);
        // Double support shrinks with speed and turns into a flight phase when running.
        let run = smoothstep((speed - RUN_ONSET_SPEED) / RUN_BLEND_SPEED);
        let double_support = (DOUBLE_SUPPORT_WALK - DOUBLE_SUPPORT_RUN_DROP * run) * period;
        StepTiming {
            speed,
            period,
            double_support,
            swing: period - double_support,
            land_ahead: LANDING_LOOKAHEAD * (period + double_support),
        }
    }

    /// Lifts the foot farthest from where it should be at its next stance, once the double
    /// support after the last step is over and it is far enough away.
    fn maybe_lift(&mut self, t: f64, script: &Script, timing: &StepTiming) {
        let t_ds = timing.double_support;
        let swinging = self.feet.iter().position(|f| f.swing.is_some());
        let ready = match swinging {
            Some(k) => self.feet[k]
                .swing
                .is_some_and(|sw| t >= sw.t1 + t_ds - 1e-9),
            None => t - self.last_land >= t_ds - 1e-9,
        };
        let both = self.feet.iter().all(|f| f.swing.is_some());
        if !ready || both {
            return;
        }
        let r_target = root_at(script, t + timing.swing + timing.land_ahead);
        // (foot, urgency, neutral xy, neutral yaw); a step is due when the urgency exceeds 1.
        let mut best: Option<(usize, f64, Vector2<f64>, f64)> = None;
        for i in 0..2 {
            if swinging == Some(i) {
                continue;
            }
            let f = &self.feet[i];
            let (np, ny) = self.neutral(&r_target, i);
            let d = (np - f.ankle).norm();
            let dy = wrap_angle(ny - f.yaw).abs();
            let mut urgency = (d / (STEP_TRIGGER_DIST * self.s)).max(dy / STEP_TRIGGER_YAW);
            if f.heel > HEEL_UP {
                urgency += HEEL_UP_PRIORITY;
            }
            if i != self.last_foot {
                urgency += ALTERNATE_PRIORITY;
            }
            if best.is_none_or(|b| urgency > b.1) {
                best = Some((i, urgency, np, ny));
            }
        }
        if let Some((i, urgency, np, ny)) = best {
            if urgency > 1.0 {
                let f = self.feet[i];
                let d = (np - f.ankle).norm();
                self.feet[i].swing = Some(Swing {
                    from: self.planted_ankle(&f),
                    from_yaw: f.yaw,
                    from_pitch: f.heel,
                    to: np,
                    to_yaw: f.yaw + wrap_angle(ny - f.yaw),
                    t0: t,
                    t1: t + timing.swing,
                    lift: (SWING_LIFT_MIN * self.s + SWING_LIFT_PER_STEP * d)
                        .min(SWING_LIFT_MAX * self.s),
                });
                self.last_foot = i;
            }
        }
    }

    /// Heel-off of the stance foot that lifts next (walking only), while the other swings and
    /// through the double support: the heel rises as the toe falls behind the root.
    fn heel_off(&mut self, t: f64, now: &HumanRoot, timing: &StepTiming) {
        let t_ds = timing.double_support;
        let next = match self.feet.iter().position(|f| f.swing.is_some()) {
            Some(k) => self.feet[k].swing.map(|sw| (1 - k, sw.t1 + t_ds)),
            None if self.last_land.is_finite() => Some((1 - self.last_foot, self.last_land + t_ds)),
            None => None,
        };
        if let Some((i, t_lift)) = next {
            let walk = smoothstep((timing.speed - HEEL_OFF_SPEED) / HEEL_OFF_SPEED_BLEND);
            let fwd = V3::new(now.yaw.cos(), now.yaw.sin(), 0.0);
            let toe = self.toe(&self.feet[i]);
            let behind = -(toe - V3::new(now.pos.x, now.pos.y, 0.0)).dot(&fwd);
            let lead = HEEL_OFF_LEAD * timing.period;
            let heel = HEEL_OFF_MAX
                * walk
                * smoothstep(
                    (behind - HEEL_OFF_BEHIND * self.s) / (HEEL_OFF_BEHIND_BLEND * self.s),
                )
                * smoothstep((t - (t_lift - lead)) / lead);
            self.feet[i].heel = self.feet[i].heel.max(heel);
        }
    }

    /// Where both feet are at `t`: planted feet where they were put down (heel lifted about
    /// the toe), swing feet along their arc.
    fn feet_at(&self, t: f64) -> [FootOut; 2] {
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
                Some(sw) => self.swing_at(&sw, t),
            };
        }
        out
    }

    /// A swing foot at `t`: it travels (smoothly, after a short delay) from lift-off to
    /// touch-down on a half-sine arc of height `lift`, turning, its heel coming down.
    fn swing_at(&self, sw: &Swing, t: f64) -> FootOut {
        let u = ((t - sw.t0) / (sw.t1 - sw.t0).max(1e-6)).clamp(0.0, 1.0);
        let uh = smoothstep((u - SWING_TRAVEL_DELAY) / SWING_TRAVEL_SPAN);
        let xy = sw.from.xy() + (sw.to - sw.from.xy()) * uh;
        let z = sw.from.z + (self.ankle_h - sw.from.z) * uh + sw.lift * (PI * u).sin();
        FootOut {
            ankle: V3::new(xy.x, xy.y, z),
            yaw: sw.from_yaw + (sw.to_yaw - sw.from_yaw) * uh,
            pitch: sw.from_pitch * (1.0 - smoothstep(u / SWING_HEEL_FADE)),
            ground: (1.0 - smoothstep(u / SWING_GROUND_FADE))
                .max(1.0 - smoothstep((1.0 - u) / SWING_GROUND_FADE)),
        }
    }
}
