//! The dog: a 20-keypoint body of soft landmarks on a flexing skeleton, a behaviour model that
//! reacts to the human, and a gait / posture controller.
//!
//! ## Body
//! The skeleton is placed by forward kinematics over the Table 7 tree rooted at Withers: the
//! head (eyes, ear bases, nose) is a rigid body hinged at the Throat; the torso (Withers,
//! TailBase, Throat) is a spine with a neck hinge; each leg is a 3-bone chain (`Throat ->
//! F_Knee -> F_Elbow -> F_Paw`, `TailBase -> B_Knee -> B_Elbow -> B_Paw`) placed by analytic
//! IK onto its paw target. The keypoints are soft landmarks on that skeleton ([`soft`]): the
//! neck and spine flex, the shoulder blades and hips slide with the legs, and every landmark
//! but the paws wanders a little, so only the distal limb segments keep their lengths (near
//! rigid); [`Softness::rigid`] gives the rigid dog, whose every bone keeps its rest length in
//! every frame.
//!
//! ## Behaviour
//! The dog perceives each command of the script after a per-dog latency (puppies are slower)
//! and complies with its per-dog probability (drawn into the script). Responses: sit, down,
//! stay (hold posture and place), shake (sit and lift a front paw to the human's hand),
//! turn around (walk a tight circle), jump (ballistic hop), come (go to the spot in front of
//! where the human faces), fetch (gallop to the throw target, pick up, return). Activities:
//! petting (stand close, lean in), tug (pull back and forth), chase (follow the human).
//! Otherwise the dog idles: small wanders, sniffing, looking at the human.
//!
//! ## Gaits and feet
//! Walk, trot and gallop are chosen from the speed relative to the withers height, with the
//! classic footfall phase offsets and duty factors. The gait phase advances with the distance
//! the leg attachment points travel (so the legs follow the body speed, also when turning on
//! the spot). A stance paw is planted at a fixed world point; a swing paw moves on a
//! minimum-jerk arc to a foothold predicted half a stance ahead. Feet therefore do not slide
//! except when a leg would have to over-stretch; [`DogTrack::foot_slide`] measures it and
//! [`FOOT_SLIDE_BOUND`] states the bound the tests enforce.

pub mod soft;

pub use soft::Softness;

use crate::plan::{front_distance, AREA};
use crate::population::{Dog, DogBody};
use crate::script::{smoothstep, wrap_angle, Activity, CommandWord, Script};
use ipet_core::skeleton::Skeleton;
use nalgebra::{Rotation3, UnitQuaternion, Vector2, Vector3};
use ndarray::{Array1, Array2, Array3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use soft::SoftNoise;
use std::f64::consts::PI;

/// Per-frame behaviour labels stored in `gt/dog.npz` (`behaviour`).
pub mod behaviour {
    pub const STAND: u8 = 0;
    pub const WALK: u8 = 1;
    pub const TROT: u8 = 2;
    pub const GALLOP: u8 = 3;
    pub const SIT: u8 = 4;
    pub const DOWN: u8 = 5;
    pub const SHAKE: u8 = 6;
    pub const TURN: u8 = 7;
    pub const JUMP: u8 = 8;
    pub const TUG: u8 = 9;
    /// Names indexed by label.
    pub const NAMES: [&str; 10] = [
        "stand", "walk", "trot", "gallop", "sit", "down", "shake", "turn", "jump", "tug",
    ];
}

/// Bound on foot sliding enforced by the tests: over a session, the mean horizontal speed of
/// paws that are in ground contact in two consecutive frames is below 2 cm/s, and no paw in
/// contact moves more than 2 cm in one frame.
pub const FOOT_SLIDE_BOUND: (f64, f64) = (0.02, 0.02);

/// Keypoint indices (AnimalPose order): the names of `ipet_core::skeleton::dog`, plus the legs.
mod kp {
    pub use ipet_core::skeleton::dog::*;
    /// Per leg (LF, RF, LB, RB): upper joint, middle joint, paw.
    pub const LEGS: [[usize; 3]; 4] = [
        [L_F_KNEE, L_F_ELBOW, L_F_PAW],
        [R_F_KNEE, R_F_ELBOW, R_F_PAW],
        [L_B_KNEE, L_B_ELBOW, L_B_PAW],
        [R_B_KNEE, R_B_ELBOW, R_B_PAW],
    ];
}

/// The dog's fixed dimensions, derived from its [`DogBody`].
#[derive(Debug, Clone, PartialEq)]
pub struct DogShape {
    /// Standing withers height (m).
    pub h: f64,
    /// Withers to TailBase.
    pub back: f64,
    /// Withers to Throat (neck base) offset in the body frame at rest.
    pub neck: Vector3<f64>,
    /// Head keypoints relative to the Throat in the head frame: L_Eye, R_Eye, L_EarBase,
    /// R_EarBase, Nose.
    pub head: [Vector3<f64>; 5],
    /// Leg bone lengths: front (upper, middle, lower), back (upper, middle, lower).
    pub front: [f64; 3],
    pub hind: [f64; 3],
    /// Lateral half-distance between left and right paws.
    pub half_width: f64,
    /// Height of the paw keypoint above the floor in contact.
    pub paw_r: f64,
}

impl DogShape {
    /// Dimensions from a body description.
    pub fn new(b: &DogBody) -> Self {
        let h = b.h;
        let s = b.head * h;
        let f2 = 0.36 * h * b.leg;
        let f3 = 0.14 * h * b.leg;
        let throat_z = 0.9 * h;
        let paw_r = 0.03 * h;
        let f1 = (throat_z - paw_r) * 1.06 - f2 - f3;
        let h2 = 0.34 * h * b.leg;
        let h3 = 0.20 * h * b.leg;
        let tail_z = 0.93 * h;
        let h1 = (tail_z - paw_r) * 1.06 - h2 - h3;
        Self {
            h,
            back: b.back * h,
            neck: Vector3::new(0.30 * h, 0.0, -0.10 * h),
            head: [
                Vector3::new(0.35 * s, 0.22 * s, 0.55 * s),
                Vector3::new(0.35 * s, -0.22 * s, 0.55 * s),
                Vector3::new(0.0, 0.35 * s, 0.85 * s),
                Vector3::new(0.0, -0.35 * s, 0.85 * s),
                Vector3::new(0.85 * s, 0.0, 0.35 * s),
            ],
            front: [f1, f2, f3],
            hind: [h1, h2, h3],
            half_width: 0.5 * b.width * h * 0.8,
            paw_r,
        }
    }

    fn leg(&self, i: usize) -> [f64; 3] {
        if i < 2 {
            self.front
        } else {
            self.hind
        }
    }
}

/// Output of the dog simulation for one session.
#[derive(Debug, Clone)]
pub struct DogTrack {
    /// (F, 20, 3) keypoints (the soft landmarks a detector sees), world metres.
    pub keypoints: Array3<f32>,
    /// (F, 20, 3) axis-angle: row 7 (Withers) is the torso orientation; every other row `j`
    /// is the global rotation `R_j` with `p_j - p_parent(j) = s_j R_j rest_offsets[j]`, `s_j`
    /// the bone's length in that frame over its rest length (1 for the rigid dog), taken as
    /// the shortest-arc (swing) rotation composed with the torso orientation.
    pub rotations: Array3<f32>,
    /// (F, 3) Withers position of the skeleton (m; the Withers keypoint is a soft landmark
    /// near it).
    pub root: Array2<f32>,
    /// (20, 3) rest pose bone offsets in the dog's body frame (x forward, y left, z up; m).
    pub rest_offsets: Array2<f32>,
    /// (20,) median over the frames of the length (m) of the bone from each keypoint to its
    /// parent in `keypoints` (0 for Withers); the rest length for the rigid dog.
    pub bone_lengths: Array1<f32>,
    /// (20,) standard deviation over the frames of that length (m; 0 for Withers, ~0 for the
    /// rigid dog).
    pub bone_length_std: Array1<f32>,
    /// (F,) behaviour label, see [`behaviour`].
    pub behaviour: Array1<u8>,
    /// (F,) index of the script command being executed, -1 when none.
    pub command: Array1<i32>,
    /// (F, 4) paw contact (LF, RF, LB, RB).
    pub contacts: Array2<u8>,
    /// (F,) horizontal speed of the withers (m/s).
    pub speed: Array1<f32>,
}

impl DogTrack {
    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.keypoints.shape()[0]
    }

    /// Foot sliding: (mean horizontal speed in m/s of paws in contact in consecutive frames,
    /// max per-frame displacement in m).
    pub fn foot_slide(&self, fps: f64) -> (f64, f64) {
        let mut sum = 0.0;
        let mut n = 0usize;
        let mut max: f64 = 0.0;
        for f in 1..self.frames() {
            for (leg, k) in kp::LEGS.iter().enumerate() {
                if self.contacts[[f, leg]] == 1 && self.contacts[[f - 1, leg]] == 1 {
                    let dx = self.keypoints[[f, k[2], 0]] - self.keypoints[[f - 1, k[2], 0]];
                    let dy = self.keypoints[[f, k[2], 1]] - self.keypoints[[f - 1, k[2], 1]];
                    let d = ((dx * dx + dy * dy) as f64).sqrt();
                    sum += d;
                    n += 1;
                    max = max.max(d);
                }
            }
        }
        if n == 0 {
            (0.0, 0.0)
        } else {
            (sum / n as f64 * fps, max)
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Gait {
    Walk,
    Trot,
    Gallop,
}

impl Gait {
    /// Phase offsets (LF, RF, LB, RB), duty factor, stride length / h, clearance / h.
    fn params(self) -> ([f64; 4], f64, f64, f64) {
        match self {
            Gait::Walk => ([0.25, 0.75, 0.0, 0.5], 0.65, 1.3, 0.10),
            Gait::Trot => ([0.0, 0.5, 0.5, 0.0], 0.5, 1.9, 0.14),
            Gait::Gallop => ([0.55, 0.65, 0.0, 0.1], 0.38, 2.8, 0.2),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum LegState {
    Stance {
        at: Vector2<f64>,
    },
    /// In the air from `from` since `t0` for `dur` seconds; the landing point is locked once
    /// the swing is 60% done, so the paw comes down vertically-ish, never skidding.
    Swing {
        from: Vector3<f64>,
        t0: f64,
        dur: f64,
        lock: Option<Vector2<f64>>,
    },
    /// Paw held in the body frame (air, shake): body-frame offset from the attach point.
    Held,
}

#[derive(Debug, Clone, PartialEq)]
enum Mode {
    Idle {
        wander: Option<Vector2<f64>>,
        next: f64,
    },
    GoTo {
        target: Vector2<f64>,
        speed: f64,
        face_human: bool,
    },
    Hold {
        until: f64,
    },
    Turn {
        start: f64,
        dur: f64,
        dir: f64,
    },
    Shake {
        start: f64,
        dur: f64,
        paw: usize,
    },
    Jump {
        start: f64,
        dur: f64,
    },
    FetchOut {
        target: Vector2<f64>,
    },
    FetchPick {
        until: f64,
    },
    Tug,
    Follow,
    Petted,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum PostureGoal {
    Stand,
    Sit,
    Down,
}

struct Sim<'a> {
    script: &'a Script,
    dog: &'a Dog,
    shape: DogShape,
    rng: ChaCha8Rng,
    pos: Vector2<f64>,
    yaw: f64,
    speed: f64,
    yaw_rate: f64,
    sit: f64,
    down: f64,
    goal: PostureGoal,
    mode: Mode,
    cmd: i32,
    gait: Gait,
    phase: f64,
    legs: [LegState; 4],
    head_yaw: f64,
    head_pitch: f64,
    neck_pitch: f64,
    z_off: f64,
    prev_attach: [Vector3<f64>; 4],
}

fn minjerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

fn approach(x: f64, target: f64, rate: f64, dt: f64) -> f64 {
    x + (target - x) * (1.0 - (-dt * rate).exp())
}

/// Two-bone IK: joint position between `a` and `e` with lengths `l1`, `l2`, bending toward
/// `pole`. Returns (knee, end); `end` is pulled toward `a` when out of reach.
fn two_bone(
    a: Vector3<f64>,
    e: Vector3<f64>,
    l1: f64,
    l2: f64,
    pole: Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let v = e - a;
    let d0 = v.norm().max(1e-9);
    let u = v / d0;
    let dmin = (l1 - l2).abs() + 1e-4 * (l1 + l2);
    let dmax = (l1 + l2) * 0.9995;
    let d = d0.clamp(dmin, dmax);
    let e2 = a + u * d;
    let x = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d);
    let y = (l1 * l1 - x * x).max(0.0).sqrt();
    let mut w = pole - u * pole.dot(&u);
    if w.norm() < 1e-9 {
        w = Vector3::z().cross(&u);
        if w.norm() < 1e-9 {
            w = Vector3::x();
        }
    }
    let w = w.normalize();
    (a + u * x + w * y, e2)
}

impl Sim<'_> {
    fn fwd(&self) -> Vector2<f64> {
        Vector2::new(self.yaw.cos(), self.yaw.sin())
    }

    fn human_pos(&self, t: f64) -> (Vector2<f64>, f64) {
        let r = self.script.human_root(t);
        (r.pos, r.yaw)
    }

    fn front_of_human(&self, t: f64) -> Vector2<f64> {
        let (p, y) = self.human_pos(t);
        clamp_area(p + Vector2::new(y.cos(), y.sin()) * front_distance(self.dog))
    }

    fn max_speed(&self, gait: Gait) -> f64 {
        let h = self.shape.h;
        let v = match gait {
            Gait::Walk => 2.0 * h + 0.3,
            Gait::Trot => 4.5 * h + 0.6,
            Gait::Gallop => self.dog.max_speed,
        };
        v.min(self.dog.max_speed)
    }

    fn gait_for(&self, v: f64) -> Gait {
        let walk_max = self.max_speed(Gait::Walk);
        let trot_max = self.max_speed(Gait::Trot);
        let hyst = 0.08 * walk_max;
        match self.gait {
            Gait::Walk if v > walk_max + hyst => Gait::Trot,
            Gait::Trot if v > trot_max + hyst => Gait::Gallop,
            Gait::Trot if v < walk_max - hyst => Gait::Walk,
            Gait::Gallop if v < trot_max - hyst => Gait::Trot,
            g => g,
        }
    }

    /// React to commands whose perception time is now.
    fn perceive(&mut self, t: f64, frame: usize, reaction: &[usize]) {
        for (i, c) in self.script.commands.iter().enumerate() {
            if reaction[i] != frame {
                continue;
            }
            if !c.complied {
                continue;
            }
            self.cmd = i as i32;
            let h = self.shape.h;
            match c.word {
                CommandWord::Sit => {
                    self.goal = PostureGoal::Sit;
                    self.mode = Mode::Hold { until: t + 30.0 };
                }
                CommandWord::Down => {
                    self.goal = PostureGoal::Down;
                    self.mode = Mode::Hold { until: t + 30.0 };
                }
                CommandWord::Stay => {
                    self.mode = Mode::Hold { until: t + 30.0 };
                }
                CommandWord::Shake => {
                    self.goal = PostureGoal::Sit;
                    self.mode = Mode::Shake {
                        start: t + 0.6,
                        dur: 2.2,
                        paw: 1,
                    };
                }
                CommandWord::Turn => {
                    self.goal = PostureGoal::Stand;
                    let dir = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    self.mode = Mode::Turn {
                        start: t + 0.3,
                        dur: 2.0 + 2.5 * h,
                        dir,
                    };
                }
                CommandWord::Jump => {
                    self.goal = PostureGoal::Stand;
                    let hj = 0.5 * h + 0.08;
                    self.mode = Mode::Jump {
                        start: t + 0.4,
                        dur: 2.0 * (2.0 * hj / 9.81).sqrt(),
                    };
                }
                CommandWord::Come => {
                    self.goal = PostureGoal::Stand;
                    let target = c.target.unwrap_or_else(|| self.front_of_human(t));
                    let speed = self.max_speed(Gait::Trot) * self.rng.random_range(0.7..1.15);
                    self.mode = Mode::GoTo {
                        target: clamp_area(target),
                        speed,
                        face_human: true,
                    };
                }
                CommandWord::Fetch => {
                    self.goal = PostureGoal::Stand;
                    if let Some(target) = c.target {
                        self.mode = Mode::FetchOut {
                            target: clamp_area(target),
                        };
                    }
                }
                CommandWord::Good => {}
            }
        }
    }

    fn activities(&mut self, t: f64) {
        let act = self.script.activity_at(t).map(|a| a.activity);
        match (act, &self.mode) {
            (Some(Activity::Tug), m) if !matches!(m, Mode::Tug) => {
                self.goal = PostureGoal::Stand;
                self.mode = Mode::Tug;
            }
            (Some(Activity::Chase), m) if !matches!(m, Mode::Follow) => {
                self.goal = PostureGoal::Stand;
                self.mode = Mode::Follow;
            }
            (Some(Activity::Petting), m)
                if !matches!(m, Mode::Petted | Mode::Hold { .. } | Mode::Shake { .. }) =>
            {
                self.mode = Mode::Petted;
            }
            (None, Mode::Tug | Mode::Follow | Mode::Petted) => {
                self.mode = Mode::Idle {
                    wander: None,
                    next: t + 1.0,
                };
            }
            _ => {}
        }
    }

    /// Desired (target position, speed limit, face-yaw) from the mode; also advances modes.
    fn desire(&mut self, t: f64) -> (Option<Vector2<f64>>, f64, Option<f64>) {
        let (hp, hyaw) = self.human_pos(t);
        let to_human = hp - self.pos;
        let face_human = to_human.y.atan2(to_human.x);
        let trot = self.max_speed(Gait::Trot);
        match self.mode.clone() {
            Mode::Idle { wander, next } => {
                if t >= next {
                    let e = self.dog.energy;
                    let w = if self.rng.random_bool(0.35 + 0.5 * e) {
                        let ang = self.rng.random_range(-PI..PI);
                        let r = self.rng.random_range(0.3..1.2);
                        let mut p = self.pos + Vector2::new(ang.cos(), ang.sin()) * r;
                        if (p - hp).norm() < 0.7 {
                            p = hp + (p - hp).normalize() * 0.9;
                        }
                        Some(clamp_area(p))
                    } else {
                        None
                    };
                    self.mode = Mode::Idle {
                        wander: w,
                        next: t + self.rng.random_range(3.0..8.0) * (1.2 - 0.6 * e),
                    };
                }
                match wander {
                    Some(p) => (Some(p), self.max_speed(Gait::Walk) * 0.7, None),
                    None => (None, 0.0, Some(face_human)),
                }
            }
            Mode::GoTo {
                target,
                speed,
                face_human: fh,
            } => {
                if (target - self.pos).norm() < 0.06 && self.speed < 0.05 {
                    self.mode = Mode::Hold { until: t + 2.0 };
                }
                (Some(target), speed, fh.then_some(face_human))
            }
            Mode::Hold { until } => {
                if t > until {
                    self.goal = PostureGoal::Stand;
                    self.mode = Mode::Idle {
                        wander: None,
                        next: t + 1.0,
                    };
                }
                (
                    None,
                    0.0,
                    if self.sit + self.down > 0.3 {
                        None
                    } else {
                        Some(face_human)
                    },
                )
            }
            Mode::Turn { start, dur, .. } => {
                if t > start + dur {
                    self.mode = Mode::Hold { until: t + 1.5 };
                }
                (None, 0.0, None)
            }
            Mode::Shake { start, dur, .. } => {
                if t > start + dur {
                    self.mode = Mode::Hold { until: t + 2.0 };
                }
                (None, 0.0, None)
            }
            Mode::Jump { start, dur } => {
                if t > start + dur + 0.3 {
                    self.mode = Mode::Hold { until: t + 1.5 };
                }
                (None, 0.0, None)
            }
            Mode::FetchOut { target } => {
                if (target - self.pos).norm() < 0.15 {
                    self.mode = Mode::FetchPick { until: t + 0.8 };
                }
                (Some(target), self.max_speed(Gait::Gallop), None)
            }
            Mode::FetchPick { until } => {
                if t > until {
                    let target = self.front_of_human(t);
                    self.mode = Mode::GoTo {
                        target,
                        speed: trot,
                        face_human: true,
                    };
                }
                (None, 0.0, None)
            }
            Mode::Tug => {
                let d = front_distance(self.dog) + 0.15;
                let pull = 0.06 * (t * 2.0 * PI * 1.3).sin() * self.shape.h.sqrt();
                let p = hp + Vector2::new(hyaw.cos(), hyaw.sin()) * (d + pull);
                (Some(clamp_area(p)), trot, Some(face_human))
            }
            Mode::Follow => {
                let r = self.script.human_root(t);
                let back = Vector2::new(r.yaw.cos(), r.yaw.sin()) * -1.0;
                let p = r.pos + back * (0.8 + front_distance(self.dog) * 0.5);
                (Some(clamp_area(p)), self.max_speed(Gait::Gallop), None)
            }
            Mode::Petted => {
                // Stand beside the human, to the human's front-side, facing the human.
                let side = Vector2::new(-hyaw.sin(), hyaw.cos());
                let p = hp + Vector2::new(hyaw.cos(), hyaw.sin()) * 0.45 + side * 0.25;
                (
                    Some(clamp_area(p)),
                    self.max_speed(Gait::Walk),
                    Some(face_human),
                )
            }
        }
    }

    fn step_body(&mut self, t: f64, dt: f64) {
        let (target, vmax, face) = self.desire(t);
        let stand_w = 1.0 - self.sit - self.down;
        let h = self.shape.h;
        let acc = 3.0 + 4.0 * h;
        let mut v_des = 0.0;
        let mut yaw_des = face;
        if let Some(p) = target {
            let d = p - self.pos;
            let dist = d.norm();
            if dist > 0.04 {
                let dir_yaw = d.y.atan2(d.x);
                if dist > 0.25 + 0.3 * h || face.is_none() {
                    yaw_des = Some(dir_yaw);
                }
                let err = wrap_angle(dir_yaw - self.yaw).abs();
                let align = if err > 1.2 { 0.15 } else { err.cos().max(0.2) };
                v_des = vmax.min((2.0 * acc * 0.6 * dist).sqrt()) * align * stand_w.powi(2);
                if dist < 0.25 + 0.3 * h && face.is_some() {
                    v_des = v_des.min(dist * 2.0);
                }
            }
        }
        // Turning around in a circle.
        let mut forced_rate = None;
        if let Mode::Turn { start, dur, dir } = self.mode {
            if t >= start && t <= start + dur {
                forced_rate = Some(dir * 2.0 * PI / dur);
                v_des = (0.6 * h + 0.1) * 2.0 * PI / dur;
            }
        }
        self.speed = if v_des > self.speed {
            (self.speed + acc * dt).min(v_des)
        } else {
            (self.speed - acc * 1.3 * dt).max(v_des)
        };
        let max_rate = 3.5 + 2.0 / (0.5 + self.speed);
        let rate_des = match (forced_rate, yaw_des) {
            (Some(r), _) => r,
            (None, Some(y)) => (wrap_angle(y - self.yaw) * 4.0).clamp(-max_rate, max_rate),
            (None, None) => 0.0,
        } * if forced_rate.is_some() {
            1.0
        } else {
            stand_w.max(0.1)
        };
        self.yaw_rate = approach(self.yaw_rate, rate_des, 10.0, dt);
        self.yaw = wrap_angle(self.yaw + self.yaw_rate * dt);
        self.pos += self.fwd() * self.speed * dt;
        self.pos = Vector2::new(
            self.pos.x.clamp(-AREA - 0.4, AREA + 0.4),
            self.pos.y.clamp(-AREA - 0.4, AREA + 0.4),
        );
        // Posture weights.
        let (sit_goal, down_goal) = match self.goal {
            PostureGoal::Stand => (0.0, 0.0),
            PostureGoal::Sit => (1.0, 0.0),
            PostureGoal::Down => (0.0, 1.0),
        };
        let moving = self.speed > 0.05;
        let rate = 2.2 + 1.0 / (0.3 + h);
        if moving {
            self.sit = approach(self.sit, 0.0, rate * 2.0, dt);
            self.down = approach(self.down, 0.0, rate * 2.0, dt);
        } else {
            // Go through standing when switching between sit and down.
            if down_goal > 0.5 && self.sit > 0.05 {
                self.sit = approach(self.sit, 0.0, rate, dt);
                self.down = approach(self.down, 0.3, rate, dt);
            } else {
                self.sit = approach(self.sit, sit_goal, rate, dt);
                self.down = approach(self.down, down_goal, rate, dt);
            }
        }
        // Jump height.
        self.z_off = 0.0;
        if let Mode::Jump { start, dur } = self.mode {
            if t >= start && t <= start + dur {
                let s = (t - start) / dur;
                let hj = 0.5 * h + 0.08;
                self.z_off = 4.0 * hj * s * (1.0 - s);
            }
        }
    }

    /// Torso rotation (yaw, pitch, roll) and the withers position.
    fn torso(&self, t: f64) -> (Rotation3<f64>, Vector3<f64>) {
        let h = self.shape.h;
        let (st, dn, si) = (1.0 - self.sit - self.down, self.down, self.sit);
        let wz = st * h + si * 0.86 * h + dn * 0.5 * h;
        let tz = st * 0.93 * h + si * 0.16 * h + dn * 0.40 * h;
        let mut pitch = ((wz - tz) / self.shape.back).clamp(-0.9, 0.9).asin();
        let v = self.speed;
        let bob = match self.gait {
            Gait::Gallop => 0.05 * h * (self.phase * 2.0 * PI).sin(),
            _ => 0.015 * h * (self.phase * 4.0 * PI).cos(),
        } * (v / (v + 0.2));
        if self.gait == Gait::Gallop {
            pitch += 0.08 * (self.phase * 2.0 * PI + 0.8).sin() * (v / (v + 0.5));
        }
        let breathe = 0.003 * h * (t * 2.0 * PI * 0.5).sin();
        let roll = (-0.08 * self.yaw_rate * v).clamp(-0.2, 0.2);
        let rot = Rotation3::from_euler_angles(roll, -pitch, self.yaw);
        let w = Vector3::new(self.pos.x, self.pos.y, wz + bob + breathe + self.z_off);
        (rot, w)
    }

    fn head_target(&self, t: f64) -> (f64, f64) {
        // Returns desired head yaw (relative to torso) and pitch.
        let (hp, _) = self.human_pos(t);
        let to = hp - self.pos;
        let rel = wrap_angle(to.y.atan2(to.x) - self.yaw);
        let dist = to.norm().max(0.3);
        let look_up = ((1.3 - self.shape.h) / dist).atan().clamp(-0.3, 0.7);
        match self.mode {
            Mode::FetchPick { .. } => (0.0, -0.9),
            Mode::Tug => (rel.clamp(-0.5, 0.5), -0.35 + 0.15 * (t * 8.0).sin()),
            Mode::Idle {
                wander: Some(_), ..
            } => (0.2 * (t * 0.7).sin(), -0.5 + 0.25 * (t * 1.3).sin()),
            Mode::Jump { .. } => (rel.clamp(-0.6, 0.6), 0.4),
            Mode::Turn { .. } => (0.0, 0.0),
            _ if self.speed > 0.3 => (0.0, -0.05),
            _ => (rel.clamp(-1.1, 1.1), look_up),
        }
    }
}

fn clamp_area(p: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(p.x.clamp(-AREA, AREA), p.y.clamp(-AREA, AREA))
}

/// Rest offsets of the Table 7 tree (rooted at Withers) for the standing pose, body frame.
pub fn rest_pose(shape: &DogShape) -> [Vector3<f64>; 20] {
    let h = shape.h;
    let mut p = [Vector3::zeros(); 20];
    p[kp::WITHERS] = Vector3::new(0.0, 0.0, h);
    p[kp::TAIL_BASE] = p[kp::WITHERS] + Vector3::new(-shape.back, 0.0, -0.07 * h);
    p[kp::THROAT] = p[kp::WITHERS] + shape.neck;
    for (k, idx) in [
        kp::L_EYE,
        kp::R_EYE,
        kp::L_EAR_BASE,
        kp::R_EAR_BASE,
        kp::NOSE,
    ]
    .iter()
    .enumerate()
    {
        p[*idx] = p[kp::THROAT] + shape.head[k];
    }
    for (leg, k) in kp::LEGS.iter().enumerate() {
        let side = if leg % 2 == 0 { 1.0 } else { -1.0 };
        let a = if leg < 2 {
            p[kp::THROAT]
        } else {
            p[kp::TAIL_BASE]
        };
        let l = shape.leg(leg);
        let fx = if leg < 2 { -0.03 * h } else { 0.06 * h };
        let paw = Vector3::new(a.x + fx, side * shape.half_width, shape.paw_r);
        let d3 = if leg < 2 {
            Vector3::new(0.15, 0.0, -1.0).normalize()
        } else {
            Vector3::new(-0.2, 0.0, -1.0).normalize()
        };
        let e = paw - d3 * l[2];
        let pole = if leg < 2 { -Vector3::x() } else { Vector3::x() };
        let (knee, e2) = two_bone(a, e, l[0], l[1], pole);
        p[k[0]] = knee;
        p[k[1]] = e2;
        p[k[2]] = e2 + d3 * l[2];
    }
    let sk = Skeleton::dog();
    let mut off = [Vector3::zeros(); 20];
    for j in 0..20 {
        off[j] = match sk.parents[j] {
            Some(par) => p[j] - p[par],
            None => Vector3::zeros(),
        };
    }
    off
}

/// Simulate the dog for a whole session, with the default non-rigidity
/// ([`Softness::default`]).
pub fn simulate_dog(
    script: &Script,
    dog: &Dog,
    start: Vector2<f64>,
    start_yaw: f64,
    seed: u64,
) -> DogTrack {
    simulate_dog_with(script, dog, start, start_yaw, seed, &Softness::default())
}

/// Simulate the dog for a whole session with the non-rigidity `softness` ([`soft`]).
pub fn simulate_dog_with(
    script: &Script,
    dog: &Dog,
    start: Vector2<f64>,
    start_yaw: f64,
    seed: u64,
    softness: &Softness,
) -> DogTrack {
    let soft = softness.sanitized();
    let shape = DogShape::new(&dog.body);
    let fps = script.fps;
    let dt = 1.0 / fps;
    let frames = script.frames;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xD0D0);
    let reaction: Vec<usize> = script
        .commands
        .iter()
        .map(|c| c.start + dog.latency * rng.random_range(0.7..1.3))
        .map(|t| (t * fps).round().max(0.0) as usize)
        .collect();
    let mut sim = Sim {
        script,
        dog,
        shape: shape.clone(),
        rng,
        pos: start,
        yaw: start_yaw,
        speed: 0.0,
        yaw_rate: 0.0,
        sit: 0.0,
        down: 0.0,
        goal: PostureGoal::Stand,
        mode: Mode::Idle {
            wander: None,
            next: 2.0,
        },
        cmd: -1,
        gait: Gait::Walk,
        phase: 0.0,
        legs: [LegState::Held; 4],
        head_yaw: 0.0,
        head_pitch: 0.0,
        neck_pitch: 0.0,
        z_off: 0.0,
        prev_attach: [Vector3::zeros(); 4],
    };
    let sk = Skeleton::dog();
    let rest = rest_pose(&shape);
    let mut out_kp = Array3::<f32>::zeros((frames, 20, 3));
    let mut out_rot = Array3::<f32>::zeros((frames, 20, 3));
    let mut out_root = Array2::<f32>::zeros((frames, 3));
    let mut out_beh = Array1::<u8>::zeros(frames);
    let mut out_cmd = Array1::<i32>::from_elem(frames, -1);
    let mut out_contact = Array2::<u8>::zeros((frames, 4));
    let mut out_speed = Array1::<f32>::zeros(frames);
    let h = shape.h;
    let noise = SoftNoise::new(&soft, frames, fps, seed);

    // Initialise legs planted at the rest pose.
    {
        let (rot, w) = sim.torso(0.0);
        let mut p = [Vector3::zeros(); 20];
        p[kp::WITHERS] = w;
        for j in sk.topological_order() {
            if let Some(par) = sk.parents[j] {
                p[j] = p[par] + rot * rest[j];
            }
        }
        for (leg, k) in kp::LEGS.iter().enumerate() {
            sim.legs[leg] = LegState::Stance {
                at: Vector2::new(p[k[2]].x, p[k[2]].y),
            };
            sim.prev_attach[leg] = if leg < 2 {
                p[kp::THROAT]
            } else {
                p[kp::TAIL_BASE]
            };
        }
    }

    for f in 0..frames {
        let t = f as f64 * dt;
        sim.perceive(t, f, &reaction);
        sim.activities(t);
        sim.step_body(t, dt);
        let (rot, w) = sim.torso(t);
        let fwd3 = rot * Vector3::x();
        let left3 = rot * Vector3::y();
        let fwd_flat = Vector3::new(sim.yaw.cos(), sim.yaw.sin(), 0.0);

        // Neck and head.
        let (hy, hpitch) = sim.head_target(t);
        sim.head_yaw = approach(sim.head_yaw, hy, 8.0, dt);
        sim.head_pitch = approach(sim.head_pitch, hpitch, 8.0, dt);
        let torso_pitch = -(rot * Vector3::x()).z.asin();
        let neck_goal = (0.4 * sim.head_pitch).clamp(-0.25, 0.25) - 0.3 * torso_pitch.max(0.0);
        sim.neck_pitch = approach(sim.neck_pitch, neck_goal, 6.0, dt);
        let neck_rot = rot * Rotation3::from_euler_angles(0.0, -sim.neck_pitch, 0.0);
        let mut p = [Vector3::zeros(); 20];
        p[kp::WITHERS] = w;
        // The rigid skeleton's neck base and TailBase (they drive the gait), and the flexed
        // ones (soft.rs: neck and spine flexion).
        let throat_rigid = w + neck_rot * rest[kp::THROAT];
        let tail_rigid = w + rot * rest[kp::TAIL_BASE];
        let neck_n = (-sim.head_pitch / 0.5 + 1.2 * noise.neck[f]).tanh();
        let gallop_w = if sim.gait == Gait::Gallop {
            sim.speed / (sim.speed + 0.5)
        } else {
            0.0
        };
        let spine_s =
            (gallop_w * (sim.phase * 2.0 * PI).sin() - 1.5 * sim.sit + noise.spine[f]).tanh();
        p[kp::TAIL_BASE] = w + rot * (rest[kp::TAIL_BASE] * (1.0 + soft.spine_flex * spine_s));
        p[kp::THROAT] = w + neck_rot * (rest[kp::THROAT] * (1.0 + soft.neck_flex * neck_n));
        let head_rot = Rotation3::from_euler_angles(0.0, 0.0, sim.yaw + sim.head_yaw)
            * Rotation3::from_euler_angles(0.0, -sim.head_pitch, 0.0);
        for (k, idx) in [
            kp::L_EYE,
            kp::R_EYE,
            kp::L_EAR_BASE,
            kp::R_EAR_BASE,
            kp::NOSE,
        ]
        .iter()
        .enumerate()
        {
            p[*idx] = p[kp::THROAT] + head_rot * shape.head[k];
        }

        // Gait phase from the distance the (rigid) attach points travel.
        let attach = [throat_rigid, throat_rigid, tail_rigid, tail_rigid];
        // Where the IK chains start: the front legs below the rigid neck base, the hind legs
        // at the flexed TailBase (plus the shoulder / hip slide below).
        let ik_top = [
            throat_rigid,
            throat_rigid,
            p[kp::TAIL_BASE],
            p[kp::TAIL_BASE],
        ];
        let mut protraction = [0.0; 4];
        let mut travel: f64 = 0.0;
        for (a, prev) in attach.iter().zip(&sim.prev_attach) {
            let d = a - prev;
            travel = travel.max((d.x * d.x + d.y * d.y).sqrt());
        }
        sim.prev_attach = attach;
        sim.gait = sim.gait_for(sim.speed);
        let (offsets, duty, stride_h, clear_h) = sim.gait.params();
        let stride = stride_h * h;
        let airborne = sim.z_off > 1e-6;
        if !airborne {
            sim.phase = (sim.phase + travel / stride) % 1.0;
        }
        let cycle_time = if sim.speed > 0.05 {
            stride / sim.speed
        } else {
            0.9
        };
        let swing_dur = ((1.0 - duty) * cycle_time).clamp(0.12, 0.45);
        let stance_time = duty * cycle_time;

        // Nominal footholds in the body frame for the current posture.
        let (si, dn) = (sim.sit, sim.down);
        let shake = match sim.mode {
            Mode::Shake { start, dur, paw } if t >= start && t <= start + dur => {
                let s = ((t - start) / 0.4)
                    .min((start + dur - t) / 0.4)
                    .clamp(0.0, 1.0);
                Some((paw, smoothstep(s)))
            }
            _ => None,
        };
        let mut n_swing = sim
            .legs
            .iter()
            .filter(|l| matches!(l, LegState::Swing { .. }))
            .count();
        for (leg, k) in kp::LEGS.iter().enumerate() {
            let side = if leg % 2 == 0 { 1.0 } else { -1.0 };
            let front = leg < 2;
            let a = attach[leg];
            let l = shape.leg(leg);
            let fx = if front {
                -0.03 * h + dn * 0.45 * h
            } else {
                0.06 * h + si * 0.22 * h + dn * 0.25 * h
            };
            let nominal_xy = {
                let base = Vector3::new(a.x, a.y, 0.0)
                    + fwd_flat * fx
                    + Vector3::new(-sim.yaw.sin(), sim.yaw.cos(), 0.0) * (side * shape.half_width);
                Vector2::new(base.x, base.y)
            };
            let predicted = nominal_xy
                + Vector2::new(fwd_flat.x, fwd_flat.y)
                    * (sim.speed * (swing_dur + stance_time * 0.5));
            // Last-bone direction by posture (world).
            let d3_body = if front {
                Vector3::new(0.15 + dn * 2.0, 0.0, -1.0)
            } else {
                Vector3::new(-0.2 + si * 1.8 + dn * 1.8, 0.0, -1.0 + si * 0.6 + dn * 0.6)
            }
            .normalize();
            let yaw_rot = Rotation3::from_euler_angles(0.0, 0.0, sim.yaw);
            let mut d3 = yaw_rot * d3_body;
            let pole = if front { -fwd3 } else { fwd3 };

            // State transitions.
            let lifted = shake.map(|(pl, _)| pl == leg).unwrap_or(false);
            if airborne || lifted {
                sim.legs[leg] = LegState::Held;
            } else {
                match sim.legs[leg] {
                    LegState::Held => {
                        // Land / put the paw down at the current paw location.
                        let prev = Vector3::new(
                            out_kp[[f.saturating_sub(1), k[2], 0]] as f64,
                            out_kp[[f.saturating_sub(1), k[2], 1]] as f64,
                            out_kp[[f.saturating_sub(1), k[2], 2]] as f64,
                        );
                        if f == 0 || prev.z < shape.paw_r + 0.02 * h {
                            sim.legs[leg] = LegState::Stance {
                                at: Vector2::new(prev.x, prev.y),
                            };
                        } else {
                            sim.legs[leg] = LegState::Swing {
                                from: prev,
                                t0: t,
                                dur: 0.2,
                                lock: None,
                            };
                        }
                    }
                    LegState::Stance { at } => {
                        let ph = (sim.phase + offsets[leg]) % 1.0;
                        let in_swing_window = ph >= duty;
                        let dev = (at - nominal_xy).norm();
                        let locomoting = sim.speed > 0.05 || sim.yaw_rate.abs() > 0.3;
                        let e_at = Vector3::new(at.x, at.y, shape.paw_r) - d3 * l[2];
                        let over = (e_at - a).norm() > (l[0] + l[1]) * 0.97;
                        let want = (locomoting && in_swing_window && dev > 0.05 * h)
                            || (!locomoting && dev > 0.22 * h && n_swing == 0)
                            || over;
                        if want {
                            sim.legs[leg] = LegState::Swing {
                                from: Vector3::new(at.x, at.y, shape.paw_r),
                                t0: t,
                                dur: if locomoting { swing_dur } else { 0.3 },
                                lock: None,
                            };
                            n_swing += 1;
                        }
                    }
                    LegState::Swing { .. } => {}
                }
            }
            // Paw position.
            let paw = match sim.legs[leg] {
                LegState::Stance { at } => Vector3::new(at.x, at.y, shape.paw_r),
                LegState::Swing {
                    from,
                    t0,
                    dur,
                    lock,
                } => {
                    let s = ((t - t0) / dur).clamp(0.0, 1.0);
                    let target = lock.unwrap_or(if sim.speed > 0.05 {
                        predicted
                    } else {
                        nominal_xy
                    });
                    if lock.is_none() && s >= 0.6 {
                        sim.legs[leg] = LegState::Swing {
                            from,
                            t0,
                            dur,
                            lock: Some(target),
                        };
                    }
                    let e = minjerk(s);
                    let xy = Vector2::new(from.x, from.y) * (1.0 - e) + target * e;
                    let z0 = from.z * (1.0 - e) + shape.paw_r * e;
                    let z = z0 + clear_h * h * (PI * s).sin();
                    if s >= 1.0 {
                        sim.legs[leg] = LegState::Stance { at: xy };
                    }
                    d3 = (d3 - fwd3 * (0.8 * (PI * s).sin() * if front { 1.0 } else { -0.3 }))
                        .normalize();
                    Vector3::new(xy.x, xy.y, z)
                }
                LegState::Held => {
                    if let Some((_, wgt)) = shake.filter(|(pl, _)| *pl == leg) {
                        let base = a + fwd3 * (0.05 * h) + left3 * (side * shape.half_width)
                            - Vector3::z() * (a.z - shape.paw_r);
                        let up = a
                            + fwd3 * (0.5 * h)
                            + left3 * (side * shape.half_width)
                            + Vector3::z() * (-0.35 * h + 0.05 * h * (t * 2.0 * PI * 2.0).sin());
                        d3 = (fwd3 * 0.8 - Vector3::z() * 0.6).normalize();
                        base * (1.0 - wgt) + up * wgt
                    } else {
                        // Tucked in the air.
                        a + fwd3 * (if front { 0.12 } else { -0.05 } * h)
                            + left3 * (side * shape.half_width)
                            - (rot * Vector3::z()) * (0.62 * (l[0] + l[1] + l[2]))
                    }
                }
            };
            // Shoulder-blade / hip sliding (soft.rs): the top of the leg follows the limb.
            let slide = if front {
                soft.scapula_slide
            } else {
                soft.hip_slide
            };
            let pp = ((paw - a).dot(&fwd3) / (0.35 * (l[0] + l[1] + l[2]))).clamp(-1.0, 1.0);
            protraction[leg] = pp;
            let mut top = ik_top[leg];
            if slide > 0.0 {
                top += (fwd3 + (rot * Vector3::z()) * 0.5) * (slide * h * pp);
            }
            let e = paw - d3 * l[2];
            let (knee, e2) = two_bone(top, e, l[0], l[1], pole);
            p[k[0]] = knee;
            p[k[1]] = e2;
            p[k[2]] = e2 + d3 * l[2];
            let contact = match sim.legs[leg] {
                LegState::Stance { .. } => p[k[2]].z < shape.paw_r + 0.01,
                LegState::Swing { .. } => false,
                LegState::Held => false,
            };
            out_contact[[f, leg]] = contact as u8;
            if let LegState::Stance { at } = sim.legs[leg] {
                // Keep the stance anchor where the (possibly over-stretched) leg put the paw.
                let actual = Vector2::new(p[k[2]].x, p[k[2]].y);
                if (actual - at).norm() > 1e-9 {
                    sim.legs[leg] = LegState::Stance { at: actual };
                }
            }
        }

        // Soft landmarks (soft.rs): throat drop, withers slide, per-landmark offsets.
        if soft.throat_drop > 0.0 {
            let d = (-sim.head_pitch / 0.6).clamp(-1.0, 1.0);
            p[kp::THROAT] -= (rot * Vector3::z()) * (soft.throat_drop * h * d);
        }
        if soft.withers_slide > 0.0 {
            let m = 0.5 * (protraction[0] + protraction[1]);
            p[kp::WITHERS] += fwd3 * (soft.withers_slide * h * m);
        }
        for (j, pj) in p.iter_mut().enumerate() {
            let sd = soft.landmark_sd(j);
            if sd > 0.0 {
                let z = Vector3::new(
                    noise.landmark(f, j, 0),
                    noise.landmark(f, j, 1),
                    noise.landmark(f, j, 2),
                );
                *pj += rot * z * (sd * h);
            }
        }

        // Outputs.
        for j in 0..20 {
            for c in 0..3 {
                out_kp[[f, j, c]] = p[j][c] as f32;
            }
        }
        let torso_q = UnitQuaternion::from_rotation_matrix(&rot);
        let aa = torso_q.scaled_axis();
        for c in 0..3 {
            out_rot[[f, kp::WITHERS, c]] = aa[c] as f32;
            out_root[[f, c]] = w[c] as f32;
        }
        for j in 0..20 {
            if let Some(par) = sk.parents[j] {
                let b = p[j] - p[par];
                let r0 = rot * rest[j];
                let swing = UnitQuaternion::rotation_between(&r0, &b)
                    .unwrap_or_else(UnitQuaternion::identity);
                let g = (swing * torso_q).scaled_axis();
                for c in 0..3 {
                    out_rot[[f, j, c]] = g[c] as f32;
                }
            }
        }
        out_speed[f] = sim.speed as f32;
        out_cmd[f] = sim.cmd;
        out_beh[f] = match sim.mode {
            Mode::Jump { start, dur } if t >= start && t <= start + dur => behaviour::JUMP,
            Mode::Shake { .. } if shake.is_some() => behaviour::SHAKE,
            Mode::Turn { start, dur, .. } if t >= start && t <= start + dur => behaviour::TURN,
            Mode::Tug => behaviour::TUG,
            _ if sim.speed > 0.08 => match sim.gait {
                Gait::Walk => behaviour::WALK,
                Gait::Trot => behaviour::TROT,
                Gait::Gallop => behaviour::GALLOP,
            },
            _ if sim.sit > 0.5 => behaviour::SIT,
            _ if sim.down > 0.5 => behaviour::DOWN,
            _ => behaviour::STAND,
        };
        if matches!(sim.mode, Mode::Idle { .. }) {
            sim.cmd = -1;
        }
    }
    let mut rest_a = Array2::<f32>::zeros((20, 3));
    for j in 0..20 {
        for c in 0..3 {
            rest_a[[j, c]] = rest[j][c] as f32;
        }
    }
    let (bl, bl_std) = if soft.is_rigid() {
        let rest_len = |j: usize| {
            if sk.parents[j].is_some() {
                rest[j].norm() as f32
            } else {
                0.0
            }
        };
        (Array1::from_shape_fn(20, rest_len), Array1::zeros(20))
    } else {
        length_stats(&out_kp, &sk)
    };
    DogTrack {
        keypoints: out_kp,
        rotations: out_rot,
        root: out_root,
        rest_offsets: rest_a,
        bone_lengths: bl,
        bone_length_std: bl_std,
        behaviour: out_beh,
        command: out_cmd,
        contacts: out_contact,
        speed: out_speed,
    }
}

/// Per joint the median and the standard deviation over the frames of the length (m) of the
/// bone joint → parent in `kp` (F, 20, 3); 0 for the root.
pub fn length_stats(kp: &Array3<f32>, sk: &Skeleton) -> (Array1<f32>, Array1<f32>) {
    let frames = kp.shape()[0];
    let mut med = Array1::<f32>::zeros(sk.len());
    let mut sd = Array1::<f32>::zeros(sk.len());
    for (c, par) in sk.bones() {
        let mut l: Vec<f64> = (0..frames)
            .map(|f| {
                (0..3)
                    .map(|a| f64::from(kp[[f, c, a]] - kp[[f, par, a]]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        if l.is_empty() {
            continue;
        }
        let n = l.len() as f64;
        let mean = l.iter().sum::<f64>() / n;
        sd[c] = (l.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt() as f32;
        l.sort_by(f64::total_cmp);
        med[c] = l[l.len() / 2] as f32;
    }
    (med, sd)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::draw_script;
    use crate::population::{dogs, humans};
    use ipet_core::session::Category;

    fn run(cat: Category, dog: usize, seed: u64, secs: f64) -> (Script, DogTrack) {
        let d = dogs(1);
        let h = humans(1);
        let s = draw_script(
            cat,
            &d[dog],
            &h[dog % 23],
            60.0,
            (secs * 60.0) as usize,
            seed,
        );
        let r = s.human_root(0.0);
        let start = r.pos + Vector2::new(r.yaw.cos(), r.yaw.sin()) * 1.0;
        let t = simulate_dog(&s, &d[dog], start, r.yaw + PI, seed);
        (s, t)
    }

    #[test]
    fn dog_sim_keeps_bones_and_feet() {
        let sk = Skeleton::dog();
        for (i, cat) in Category::ALL.iter().enumerate() {
            for dog in [0usize, 2, 10, 11] {
                let (s, soft) = run(*cat, dog, 10 + i as u64, 30.0);
                assert!(soft.keypoints.iter().all(|x| x.is_finite()));
                let (mean, max) = soft.foot_slide(60.0);
                assert!(
                    mean < FOOT_SLIDE_BOUND.0 && max < FOOT_SLIDE_BOUND.1,
                    "{cat:?} dog {dog} (soft): slide {mean} m/s, {max} m/frame"
                );
                // The rigid dog: every bone at its rest length.
                let d = dogs(1);
                let r = s.human_root(0.0);
                let start = r.pos + Vector2::new(r.yaw.cos(), r.yaw.sin()) * 1.0;
                let t = simulate_dog_with(
                    &s,
                    &d[dog],
                    start,
                    r.yaw + PI,
                    10 + i as u64,
                    &Softness::rigid(),
                );
                // Softness changes the landmarks, not what the dog does.
                assert_eq!(soft.behaviour, t.behaviour);
                assert_eq!(soft.root, t.root);
                let k = &t.keypoints;
                assert!(k.iter().all(|x| x.is_finite()));
                for f in (0..t.frames()).step_by(5) {
                    for (c, p) in sk.bones() {
                        let d: f32 = (0..3)
                            .map(|a| (k[[f, c, a]] - k[[f, p, a]]).powi(2))
                            .sum::<f32>()
                            .sqrt();
                        assert!(
                            (d - t.bone_lengths[c]).abs() < 2e-4,
                            "{cat:?} dog {dog} f {f} bone {c}: {d} vs {}",
                            t.bone_lengths[c]
                        );
                    }
                }
                let (mean, max) = t.foot_slide(60.0);
                assert!(
                    mean < FOOT_SLIDE_BOUND.0 && max < FOOT_SLIDE_BOUND.1,
                    "{cat:?} dog {dog}: slide {mean} m/s, {max} m/frame"
                );
            }
        }
    }
}
