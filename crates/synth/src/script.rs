//! The session script: what the human does and says, when, and what the dog is asked to do.
//!
//! A script is drawn first (from the category and the RNG); the human animation
//! ([`crate::human`]), the dog behaviour model ([`crate::dog`]) and the audio
//! ([`crate::audio`]) all read it. Times are seconds from the first frame.

use ipet_core::session::{Category, Modality};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Left or right (hand, arm).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Side {
    Left,
    Right,
}

/// Command vocabulary (the paper's §3.2 plus calling and fetch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CommandWord {
    Sit,
    Stay,
    Shake,
    Turn,
    Down,
    Jump,
    Come,
    Fetch,
    Good,
}

impl CommandWord {
    /// All words, in a fixed order (the order audio formant tables use).
    pub const ALL: [CommandWord; 9] = [
        CommandWord::Sit,
        CommandWord::Stay,
        CommandWord::Shake,
        CommandWord::Turn,
        CommandWord::Down,
        CommandWord::Jump,
        CommandWord::Come,
        CommandWord::Fetch,
        CommandWord::Good,
    ];
    /// The word as written in `session.toml`.
    pub fn as_str(self) -> &'static str {
        match self {
            CommandWord::Sit => "sit",
            CommandWord::Stay => "stay",
            CommandWord::Shake => "shake",
            CommandWord::Turn => "turn around",
            CommandWord::Down => "down",
            CommandWord::Jump => "jump",
            CommandWord::Come => "come",
            CommandWord::Fetch => "fetch",
            CommandWord::Good => "good dog",
        }
    }
    /// The hand signal that goes with the word.
    pub fn gesture(self) -> Gesture {
        match self {
            CommandWord::Sit => Gesture::Fist,
            CommandWord::Stay => Gesture::FlatPalm,
            CommandWord::Shake => Gesture::PalmUp,
            CommandWord::Turn => Gesture::Circle,
            CommandWord::Down => Gesture::PointDown,
            CommandWord::Jump => Gesture::RaiseArm,
            CommandWord::Come => Gesture::Beckon,
            CommandWord::Fetch => Gesture::Throw,
            CommandWord::Good => Gesture::Pat,
        }
    }
}

/// Hand/arm signals. `Fist` (sit) and `FlatPalm` (stay) use the *same* arm motion (forearm
/// raised in front of the chest); only the fingers tell them apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Gesture {
    /// Come: arm forward, hand repeatedly curls toward the body, fingers curl and extend.
    Beckon,
    /// Sit: forearm raised in front of the chest, hand a closed fist.
    Fist,
    /// Stay: same arm pose as `Fist`, fingers extended and together, palm toward the dog.
    FlatPalm,
    /// Down: arm extended down and forward, index finger pointing at the floor.
    PointDown,
    /// Turn around: index extended, the hand traces a horizontal circle at chest height.
    Circle,
    /// Shake: hand low and forward, palm up, fingers open (meets the dog's paw).
    PalmUp,
    /// Jump: arm swings up over the head, open hand.
    RaiseArm,
    /// Point: arm extended toward `target`, index extended.
    Point,
    /// Throw: overhand throw toward `target`.
    Throw,
    /// Petting: crouch, the hand strokes / pats the dog's back.
    Pat,
    /// Both hands clap in front of the chest (the sync clap).
    Clap,
}

/// One hand/arm signal.
#[derive(Debug, Clone, PartialEq)]
pub struct GestureEvent {
    pub start: f64,
    pub end: f64,
    pub gesture: Gesture,
    pub side: Side,
    /// World xy target for `Point` / `Throw`.
    pub target: Option<Vector2<f64>>,
}

/// One spoken word, rendered into the audio at exactly `[start, end]`.
#[derive(Debug, Clone, PartialEq)]
pub struct VoiceEvent {
    pub word: CommandWord,
    pub start: f64,
    pub end: f64,
}

/// A waypoint of the human's root: at time `t` the human stands at `pos` facing `yaw`
/// (radians, 0 = +x, counter-clockwise). Between waypoints the human walks.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanKey {
    pub t: f64,
    pub pos: Vector2<f64>,
    pub yaw: f64,
}

/// Whole-body posture of the human.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HumanPosture {
    Stand,
    /// Knees bent, torso leaning forward (petting, shake).
    Crouch,
}

/// A posture interval; outside every interval the human stands.
#[derive(Debug, Clone, PartialEq)]
pub struct PostureEvent {
    pub start: f64,
    pub end: f64,
    pub posture: HumanPosture,
}

/// What the dog is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptCommand {
    pub word: CommandWord,
    pub modality: Modality,
    /// Start/end of the signal the dog perceives first (voice or gesture, whichever is earlier).
    pub start: f64,
    pub end: f64,
    /// Whether the dog complies (drawn from its compliance).
    pub complied: bool,
    /// Where the dog should go (come, fetch), world xy.
    pub target: Option<Vector2<f64>>,
}

/// Free-form activities that are not commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activity {
    /// The dog pulls on a toy held by the human.
    Tug,
    /// The human walks/jogs and the dog follows.
    Chase,
    /// The human pets the dog.
    Petting,
}

/// An activity interval.
#[derive(Debug, Clone, PartialEq)]
pub struct ActivityEvent {
    pub start: f64,
    pub end: f64,
    pub activity: Activity,
}

/// A whole session script.
#[derive(Debug, Clone, PartialEq)]
pub struct Script {
    pub fps: f64,
    pub frames: usize,
    pub category: Category,
    /// Time of the sync clap (both hands meet; the audio transient starts here).
    pub clap_time: f64,
    pub human_path: Vec<HumanKey>,
    pub postures: Vec<PostureEvent>,
    pub gestures: Vec<GestureEvent>,
    pub voice: Vec<VoiceEvent>,
    pub commands: Vec<ScriptCommand>,
    pub activities: Vec<ActivityEvent>,
    pub caption: String,
}

/// Root state of the human at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HumanRoot {
    pub pos: Vector2<f64>,
    pub yaw: f64,
    /// Horizontal speed (m/s).
    pub speed: f64,
}

/// Smooth interpolation weight 0..1.
pub fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Wrap an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    } else if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

impl Script {
    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        self.frames as f64 / self.fps
    }

    /// Time of frame `f`.
    pub fn time(&self, f: usize) -> f64 {
        f as f64 / self.fps
    }

    /// The human's root at time `t`: waypoints are held, and between two waypoints the human
    /// walks with a smooth (ease-in/ease-out) profile; yaw turns toward the walking direction
    /// while walking and to the waypoint's yaw when arriving.
    pub fn human_root(&self, t: f64) -> HumanRoot {
        let keys = &self.human_path;
        let Some(first) = keys.first() else {
            return HumanRoot {
                pos: Vector2::zeros(),
                yaw: 0.0,
                speed: 0.0,
            };
        };
        if t <= first.t || keys.len() == 1 {
            return HumanRoot {
                pos: first.pos,
                yaw: first.yaw,
                speed: 0.0,
            };
        }
        for w in keys.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            if t < b.t {
                let span = (b.t - a.t).max(1e-6);
                let s = ((t - a.t) / span).clamp(0.0, 1.0);
                let e = smoothstep(s);
                let d = b.pos - a.pos;
                let dist = d.norm();
                let pos = a.pos + d * e;
                let speed = dist * 6.0 * s * (1.0 - s) / span;
                let yaw = if dist > 0.3 {
                    let walk = d.y.atan2(d.x);
                    // Turn to walking direction at the start, to the final yaw at the end.
                    let to_walk = smoothstep(s / 0.2);
                    let to_final = smoothstep((s - 0.8) / 0.2);
                    let y0 = a.yaw + wrap_angle(walk - a.yaw) * to_walk;
                    y0 + wrap_angle(b.yaw - y0) * to_final
                } else {
                    a.yaw + wrap_angle(b.yaw - a.yaw) * e
                };
                return HumanRoot {
                    pos,
                    yaw: wrap_angle(yaw),
                    speed,
                };
            }
        }
        let last = &keys[keys.len() - 1];
        HumanRoot {
            pos: last.pos,
            yaw: last.yaw,
            speed: 0.0,
        }
    }

    /// Gesture active at time `t` for `side`, if any.
    pub fn gesture_at(&self, t: f64, side: Side) -> Option<&GestureEvent> {
        self.gestures
            .iter()
            .find(|g| g.side == side && t >= g.start && t < g.end)
    }

    /// Human posture at time `t` with a blend weight (0 stand .. 1 fully in posture).
    pub fn posture_at(&self, t: f64) -> (HumanPosture, f64) {
        for p in &self.postures {
            if t >= p.start && t < p.end {
                let ramp = 0.6_f64.min((p.end - p.start) / 2.0);
                let w = smoothstep((t - p.start) / ramp).min(smoothstep((p.end - t) / ramp));
                return (p.posture, w);
            }
        }
        (HumanPosture::Stand, 0.0)
    }

    /// Activity active at time `t`.
    pub fn activity_at(&self, t: f64) -> Option<&ActivityEvent> {
        self.activities.iter().find(|a| t >= a.start && t < a.end)
    }
}
