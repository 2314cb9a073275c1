//! One arm goal per gesture: a wrist target, an elbow pole, a hand orientation and a finger
//! pose. Offsets in the heading frame are (forward, outward for the arm, up), in metres for a
//! 1.75 m person (×s = height / 1.75).

use super::blend::{Goal, HandSpec};
use super::hands::FingerPose;
use super::math::{horiz, orient, rx, rz, safe_normalize, v_finite};
use super::persona::{Fam, Persona};
use super::{Q, V3};
use crate::script::{smoothstep, wrap_angle, Gesture, GestureEvent};
use nalgebra::Vector2;
use ndarray::Array3;
use std::f64::consts::TAU;

/// The dog keypoints the human reacts to at one frame, world metres.
#[derive(Debug, Clone, Copy)]
pub(super) struct DogFrame {
    /// Withers (AnimalPose 7).
    pub(super) withers: V3,
    /// Tail base (6).
    pub(super) tail: V3,
    /// Left and right front paw (16, 17).
    pub(super) paw: [V3; 2],
    /// Nose (4).
    pub(super) nose: V3,
}

/// Frame `f` of the (F,K≥18,3) dog keypoints (the last frame past the end); `None` without
/// a dog or where a used keypoint is not finite.
pub(super) fn dog_frame(dog: Option<&Array3<f32>>, f: usize) -> Option<DogFrame> {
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

/// What one frame's arm goals need.
#[derive(Debug)]
pub(super) struct FrameCtx<'a> {
    /// Time, seconds.
    pub(super) t: f64,
    /// Body scale `height / 1.75`.
    pub(super) scale: f64,
    /// Heading, rad.
    pub(super) yaw: f64,
    /// Heading forward (unit, horizontal).
    pub(super) fwd: V3,
    /// Heading left (unit, horizontal).
    pub(super) left: V3,
    /// World up.
    pub(super) up: V3,
    /// Ground point under the root, world metres.
    pub(super) root: V3,
    /// The chest (spine3 joint), world metres; zero until the spine is posed.
    pub(super) spine3: V3,
    /// Gesture tempo factor.
    pub(super) gesture_speed: f64,
    /// Gesture amplitude factor.
    pub(super) amplitude: f64,
    /// Hand length (wrist to middle tip), metres.
    pub(super) hand_len: f64,
    /// The person's variation.
    pub(super) persona: &'a Persona,
    /// The dog this frame, if any.
    pub(super) dog: Option<DogFrame>,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct ArmCtx {
    /// +1 left arm, −1 right arm.
    pub(super) sigma: f64,
    /// Arm index: 0 left, 1 right.
    pub(super) idx: usize,
    /// Shoulder joint, world metres.
    pub(super) shoulder: V3,
    /// Arm length (shoulder to wrist), metres.
    pub(super) reach: f64,
    /// Walking arm swing angle (rad, + = forward).
    pub(super) swing: f64,
}

/// Idle wrist offset from the shoulder (heading frame, ×s; y = outward).
const IDLE_WRIST: [f64; 3] = [0.03, 0.06, -0.49];

/// An array as a vector.
pub(super) fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

impl FrameCtx<'_> {
    /// Heading-frame vector (forward, outward for the arm `sigma`, up) to world.
    pub(super) fn hv(&self, sigma: f64, o: V3) -> V3 {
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
        let o = idle + (v3(o) - idle) * self.amplitude + self.persona.var[fam as usize];
        arm.shoulder + self.hv(arm.sigma, o * self.scale)
    }
}

/// Idle arm: hanging relaxed with a slight elbow bend, swinging with the gait, drifting a
/// few millimetres.
pub(super) fn idle_goal(c: &FrameCtx, a: &ArmCtx) -> Goal {
    let al = a.swing;
    let d = 0.49 - 0.05 * al.sin().max(0.0);
    let drift = 0.004 * (TAU * 0.13 * c.t + c.persona.drift_ph[a.idx]).sin();
    let o = V3::new(
        IDLE_WRIST[0] + d * al.sin() + drift,
        IDLE_WRIST[1],
        -d * al.cos(),
    ) + c.persona.var[Fam::Idle as usize] * 0.5;
    Goal {
        wrist: a.shoulder + c.hv(a.sigma, o * c.scale),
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
pub(super) fn dog_near(c: &FrameCtx, p: V3) -> f64 {
    let d = V3::new(p.x - c.root.x, p.y - c.root.y, 0.0);
    let ahead = safe_normalize(d, c.fwd).dot(&c.fwd);
    (1.0 - smoothstep((d.norm() - 0.9 * c.scale) / (0.4 * c.scale)))
        * smoothstep((ahead + 0.1) / 0.4)
}

/// `Pat` / petting: the palm on the withers (or in the air low in front without a reachable
/// dog), stroking along the back; `tau` = seconds since the pat began.
pub(super) fn pat_goal(c: &FrameCtx, a: &ArmCtx, tau: f64) -> Goal {
    let s = c.scale;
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
    let phase = TAU * 1.1 * c.gesture_speed * tau;
    let stroke =
        back * (0.06 * c.amplitude * s * phase.sin()) + c.up * (0.02 * s * (-phase.cos()).max(0.0));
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
pub(super) fn paw_wrist(c: &FrameCtx, a: &ArmCtx) -> Option<(V3, V3)> {
    let d = c.dog?;
    let paw = if d.paw[0].z >= d.paw[1].z {
        d.paw[0]
    } else {
        d.paw[1]
    };
    let fdir = horiz(paw - a.shoulder, c.fwd);
    let palm = paw - c.up * (0.03 * c.scale);
    Some((
        palm - fdir * (0.42 * c.hand_len) - c.up * (0.015 * c.scale),
        fdir,
    ))
}

/// `PalmUp`: palm up, fingers open, at the higher front paw if reachable, else low forward.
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

/// Wrist offset (×s) and elbow pole at normalised throw time `u` (0..1), interpolated
/// between [`THROW_KEYS`].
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

/// `Throw`: wind-up, release toward the target, follow-through, at time `t` (seconds).
fn throw_goal(c: &FrameCtx, a: &ArmCtx, ev: &GestureEvent, t: f64) -> Goal {
    let dur = (ev.end - ev.start).max(1e-3);
    let t_throw = dur.min(1.3 / c.gesture_speed);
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
    let o = idle + (o - idle) * c.amplitude + c.persona.var[Fam::Throw as usize];
    let turn = rz(az_rel);
    let hv = |v: V3| turn * c.hv(a.sigma, v);
    let open = smoothstep((u - 0.5) / 0.08);
    let mut fingers = FingerPose::grip();
    fingers.scale(1.0 - open);
    fingers.axpy(&FingerPose::open(), open);
    Goal {
        wrist: a.shoulder + hv(o * c.scale),
        pole: hv(pole),
        hand: HandSpec::Local(rx(0.0)),
        fingers,
    }
}

/// `Tug` activity: fist gripping a toy at the dog's nose (or forward), pulling back and
/// forth; `tau` = seconds since the tug began.
pub(super) fn tug_goal(c: &FrameCtx, a: &ArmCtx, tau: f64) -> Goal {
    let (base, toward) = match c.dog {
        Some(d) => {
            let toward = horiz(a.shoulder - d.nose, -c.fwd);
            (d.nose + toward * (0.22 * c.scale), toward)
        }
        None => (c.posed(a, Fam::Tug, [0.38, 0.02, -0.30]), -c.fwd),
    };
    let pull = (TAU * 1.4 * c.gesture_speed * tau).sin() * 0.04 * c.amplitude * c.scale;
    Goal {
        wrist: base + toward * pull,
        pole: c.hv(a.sigma, V3::new(-0.3, 0.5, -1.0)),
        hand: HandSpec::Local(Q::identity()),
        fingers: FingerPose::fist(),
    }
}

/// Clap: the hands meet in front of the chest at the contact time `tc` (seconds).
pub(super) fn clap_goal(c: &FrameCtx, a: &ArmCtx, t: f64, tc: f64) -> Goal {
    let s = c.scale;
    let contact = 0.03 * s;
    let open = 0.32 * s;
    let sep = contact + (open - contact) * smoothstep((t - tc).abs() / (0.22 / c.gesture_speed));
    let mid = c.spine3 + c.fwd * (0.30 * s) + c.up * (0.08 * s);
    Goal {
        wrist: mid + c.left * (a.sigma * 0.5 * sep),
        pole: c.hv(a.sigma, V3::new(-0.3, 0.8, -0.7)),
        hand: c.hand_h(a.sigma, [0.8, 0.0, 0.6], [0.0, -1.0, 0.0]),
        fingers: FingerPose::clap(),
    }
}

/// The goal of gesture `ev` for arm `a` at the frame `c` (see [`super::animate_human`]).
pub(super) fn gesture_goal(ev: &GestureEvent, c: &FrameCtx, a: &ArmCtx) -> Goal {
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
            let var = c.hv(sg, c.persona.var[Fam::Point as usize] * (0.5 * c.scale));
            Goal {
                wrist: a.shoulder + dir * (0.96 * a.reach) + var,
                pole: c.hv(sg, V3::new(-0.2, 0.6, -0.8)),
                hand: c.hand_world(sg, dir, -c.up),
                fingers: FingerPose::point(),
            }
        }
        Gesture::Circle => {
            let th = sg * TAU * 0.9 * c.gesture_speed * tau;
            let r = 0.09 * c.amplitude;
            let o = V3::new(0.34 + r * th.cos(), -0.04 + r * th.sin(), -0.16)
                + c.persona.var[Fam::Circle as usize];
            Goal {
                wrist: a.shoulder + c.hv(sg, o * c.scale),
                pole: c.hv(sg, V3::new(-0.2, 0.5, -1.0)),
                hand: c.hand_h(sg, [0.5, 0.0, -0.85], [-0.85, 0.0, -0.5]),
                fingers: FingerPose::point(),
            }
        }
        Gesture::PalmUp => palm_up_goal(c, a),
        Gesture::Beckon => {
            let cyc = 0.5 - 0.5 * (TAU * 1.5 * c.gesture_speed * tau).cos();
            let base = c.posed(a, Fam::Beckon, [0.38, -0.02, -0.15]);
            let beta = 0.5 * cyc;
            Goal {
                wrist: base
                    + c.hv(
                        sg,
                        V3::new(-0.06, 0.0, 0.02) * (cyc * c.amplitude * c.scale),
                    ),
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
