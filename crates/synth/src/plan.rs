//! Drawing a session [`Script`] for an interaction category (paper §3.2).
//!
//! - Petting: the human crouches beside the dog and strokes / pats it, with praise.
//! - Commanding: sit, stay, shake, turn around, down, jump, each by voice only, by hand
//!   signal only, or both, with praise in between.
//! - Calling: the human walks away (the dog is told to stay), turns and calls with voice and
//!   a beckoning hand, repeatedly; the dog comes to the spot the human faces.
//! - Free-form: fetch (the human throws toward a point; the dog runs there and back), tug,
//!   chase (the human walks a loop; the dog follows).

use crate::audio::{word_duration, Speaker};
use crate::population::{Dog, Human};
use crate::script::*;
use ipet_core::session::{Category, Modality};
use nalgebra::Vector2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Half-size of the usable floor area (m): the 6 m x 6 m capture space minus a margin.
pub const AREA: f64 = 2.4;

fn clamp_area(p: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(p.x.clamp(-AREA, AREA), p.y.clamp(-AREA, AREA))
}

fn dir(yaw: f64) -> Vector2<f64> {
    Vector2::new(yaw.cos(), yaw.sin())
}

/// Distance in front of the human where a dog of this size stops (m).
pub fn front_distance(dog: &Dog) -> f64 {
    0.45 + 1.1 * dog.body.h * dog.body.back
}

struct Builder<'a> {
    rng: ChaCha8Rng,
    s: Script,
    human: &'a Human,
    speaker: Speaker,
    dog: &'a Dog,
    t: f64,
    pos: Vector2<f64>,
    yaw: f64,
}

impl Builder<'_> {
    fn end(&self) -> f64 {
        self.s.duration() - 0.5
    }

    fn modality(&mut self) -> Modality {
        let u: f64 = self.rng.random();
        if u < self.human.p_voice_only {
            Modality::Voice
        } else if u < self.human.p_voice_only + self.human.p_gesture_only {
            Modality::Gesture
        } else {
            Modality::Both
        }
    }

    fn say(&mut self, word: CommandWord, at: f64) -> f64 {
        let d = word_duration(word, &self.speaker);
        self.s.voice.push(VoiceEvent {
            word,
            start: at,
            end: at + d,
        });
        at + d
    }

    fn hand(&self) -> Side {
        self.human.handedness
    }

    /// Give a command at `self.t`; returns the time the signal ends.
    fn command(
        &mut self,
        word: CommandWord,
        modality: Modality,
        target: Option<Vector2<f64>>,
    ) -> f64 {
        let t0 = self.t;
        let mut start = f64::INFINITY;
        let mut end: f64 = t0;
        if matches!(modality, Modality::Gesture | Modality::Both) {
            let g_len = match word {
                CommandWord::Come => 2.4,
                CommandWord::Turn => 1.8,
                CommandWord::Fetch => 1.0,
                CommandWord::Shake => 2.2,
                _ => 1.3,
            } / self.human.gesture_speed;
            self.s.gestures.push(GestureEvent {
                start: t0,
                end: t0 + g_len,
                gesture: word.gesture(),
                side: self.hand(),
                target,
            });
            start = start.min(t0);
            end = end.max(t0 + g_len);
        }
        if matches!(modality, Modality::Voice | Modality::Both) {
            let at = if modality == Modality::Both {
                t0 + 0.15
            } else {
                t0
            };
            let e = self.say(word, at);
            start = start.min(at);
            end = end.max(e);
        }
        let complied = self.rng.random_bool(self.dog.info.compliance);
        self.s.commands.push(ScriptCommand {
            word,
            modality,
            start,
            end,
            complied,
            target,
        });
        end
    }

    fn walk_to(&mut self, to: Vector2<f64>, yaw: f64, speed: f64) {
        let to = clamp_area(to);
        let d = (to - self.pos).norm();
        let dur = (d / speed * 1.5).max(0.8);
        self.s.human_path.push(HumanKey {
            t: self.t,
            pos: self.pos,
            yaw: self.yaw,
        });
        self.t += dur;
        self.pos = to;
        self.yaw = yaw;
        self.s.human_path.push(HumanKey {
            t: self.t,
            pos: to,
            yaw,
        });
    }

    fn praise(&mut self) {
        if self.rng.random_bool(0.6) {
            let e = self.say(CommandWord::Good, self.t);
            self.t = e + 0.3;
        }
    }
}

/// Draw the script of one session.
pub fn draw_script(
    category: Category,
    dog: &Dog,
    human: &Human,
    fps: f64,
    frames: usize,
    seed: u64,
) -> Script {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5C41);
    let pos = Vector2::new(rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8));
    let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    let clap_time = rng.random_range(0.6..1.4);
    let speaker = Speaker {
        f0: human.info.voice_f0,
        rate: human.speech_rate,
        seed: seed ^ 0xA0D1,
    };
    let mut b = Builder {
        rng,
        s: Script {
            fps,
            frames,
            category,
            clap_time,
            human_path: vec![HumanKey { t: 0.0, pos, yaw }],
            postures: Vec::new(),
            gestures: vec![GestureEvent {
                start: (clap_time - 0.6).max(0.0),
                end: clap_time + 0.4,
                gesture: Gesture::Clap,
                side: human.handedness,
                target: None,
            }],
            voice: Vec::new(),
            commands: Vec::new(),
            activities: Vec::new(),
            caption: String::new(),
        },
        human,
        speaker,
        dog,
        t: clap_time + 1.0,
        pos,
        yaw,
    };
    let role = if human.info.role == "trainer" {
        "trainer"
    } else {
        "volunteer"
    };
    let mut phrases: Vec<String> = Vec::new();
    match category {
        Category::Commanding => commanding(&mut b, &mut phrases),
        Category::Calling => calling(&mut b, &mut phrases),
        Category::Petting => petting(&mut b, &mut phrases),
        Category::FreeForm => free_form(&mut b, &mut phrases),
    }
    let mut s = b.s;
    s.human_path.sort_by(|a, b| a.t.total_cmp(&b.t));
    s.caption = caption(role, &phrases);
    s
}

fn caption(role: &str, phrases: &[String]) -> String {
    let mut uniq: Vec<&String> = Vec::new();
    for p in phrases {
        if uniq.last() != Some(&p) {
            uniq.push(p);
        }
    }
    match uniq.len() {
        0 => format!("The {role} stands with the dog."),
        1 => format!("The {role} {}.", uniq[0]),
        _ => {
            let last = uniq[uniq.len() - 1];
            let head: Vec<&str> = uniq[..uniq.len() - 1].iter().map(|s| s.as_str()).collect();
            format!("The {role} {}, then {last}.", head.join(", then "))
        }
    }
}

fn phrase_for(word: CommandWord) -> String {
    match word {
        CommandWord::Come => "calls the dog".into(),
        CommandWord::Fetch => "throws a toy for the dog to fetch".into(),
        CommandWord::Good => "praises the dog".into(),
        w => format!("commands the dog to {}", w.as_str()),
    }
}

fn commanding(b: &mut Builder<'_>, phrases: &mut Vec<String>) {
    let words = [
        CommandWord::Sit,
        CommandWord::Stay,
        CommandWord::Shake,
        CommandWord::Turn,
        CommandWord::Down,
        CommandWord::Jump,
    ];
    let mut last: Option<CommandWord> = None;
    while b.t < b.end() - 4.0 {
        let mut w = words[b.rng.random_range(0..words.len())];
        if Some(w) == last {
            w = words[(words.iter().position(|&x| x == w).unwrap_or(0) + 1) % words.len()];
        }
        if w == CommandWord::Shake {
            b.s.postures.push(PostureEvent {
                start: b.t + 0.6,
                end: b.t + 3.6,
                posture: HumanPosture::Crouch,
            });
        }
        let m = b.modality();
        let end = b.command(w, m, None);
        phrases.push(phrase_for(w));
        let hold = match w {
            CommandWord::Turn => 3.5,
            CommandWord::Shake => 3.2,
            CommandWord::Stay => 3.0,
            _ => 2.6,
        };
        b.t = end + hold + b.rng.random_range(0.2..1.2);
        b.praise();
        last = Some(w);
        if b.rng.random_bool(0.2) && b.t < b.end() - 6.0 {
            // Step back a little and re-face the dog.
            let p = b.pos - dir(b.yaw) * 0.4;
            let y = b.yaw;
            b.walk_to(p, y, 0.8);
        }
    }
}

fn calling(b: &mut Builder<'_>, phrases: &mut Vec<String>) {
    while b.t < b.end() - 7.0 {
        // Tell the dog to stay, walk away, turn, call.
        let m = b.modality();
        let e = b.command(CommandWord::Stay, m, None);
        phrases.push("tells the dog to stay".into());
        b.t = e + 0.3;
        let ang = b
            .rng
            .random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let dist = b.rng.random_range(2.5..3.8);
        let mut to = clamp_area(b.pos + dir(ang) * dist);
        if (to - b.pos).norm() < 1.5 {
            to = clamp_area(-b.pos * 0.8);
        }
        let away = (to - b.pos).y.atan2((to - b.pos).x);
        // Face back toward where the dog was, plus a random offset: the dog comes to the
        // spot the human faces.
        let face = wrap_angle(away + std::f64::consts::PI + b.rng.random_range(-0.6..0.6));
        let v = b.rng.random_range(1.0..1.4);
        b.walk_to(to, face, v);
        b.t += 0.5;
        let target = clamp_area(b.pos + dir(face) * front_distance(b.dog));
        // Calling: beckon and repeat "come".
        let m = b.modality();
        let start = b.t;
        let e = b.command(CommandWord::Come, m, Some(target));
        if m != Modality::Gesture {
            let mut at = e + 0.6;
            for _ in 0..b.rng.random_range(1..3) {
                at = b.say(CommandWord::Come, at) + 0.7;
            }
        }
        phrases.push(phrase_for(CommandWord::Come));
        b.t = start + 5.5;
        if b.rng.random_bool(0.5) {
            let m = b.modality();
            let e = b.command(CommandWord::Sit, m, None);
            phrases.push(phrase_for(CommandWord::Sit));
            b.t = e + 2.5;
        }
        b.praise();
    }
}

fn petting(b: &mut Builder<'_>, phrases: &mut Vec<String>) {
    while b.t < b.end() - 6.0 {
        let len = b.rng.random_range(5.0_f64..9.0).min(b.end() - b.t - 1.0);
        b.s.postures.push(PostureEvent {
            start: b.t,
            end: b.t + len,
            posture: HumanPosture::Crouch,
        });
        b.s.activities.push(ActivityEvent {
            start: b.t,
            end: b.t + len,
            activity: Activity::Petting,
        });
        b.s.gestures.push(GestureEvent {
            start: b.t + 0.8,
            end: b.t + len - 0.5,
            gesture: Gesture::Pat,
            side: b.hand(),
            target: None,
        });
        phrases.push("pets the dog".into());
        let mut at = b.t + 1.5;
        while at < b.t + len - 1.0 {
            if b.rng.random_bool(0.5) {
                at = b.say(CommandWord::Good, at);
            }
            at += b.rng.random_range(1.5..3.0);
        }
        b.t += len + 0.8;
        if b.t < b.end() - 8.0 {
            // Stand up, move a few steps, call the dog back.
            let ang = b
                .rng
                .random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let to = clamp_area(b.pos + dir(ang) * b.rng.random_range(1.0..2.0));
            let face = wrap_angle(ang + std::f64::consts::PI);
            b.walk_to(to, face, 1.0);
            let target = clamp_area(b.pos + dir(face) * front_distance(b.dog));
            let m = b.modality();
            let e = b.command(CommandWord::Come, m, Some(target));
            phrases.push(phrase_for(CommandWord::Come));
            b.t = e + 2.5;
        }
    }
}

fn free_form(b: &mut Builder<'_>, phrases: &mut Vec<String>) {
    while b.t < b.end() - 7.0 {
        match b.rng.random_range(0..3) {
            0 => {
                // Fetch: throw toward a point 2-4 m away in the facing direction.
                let ang = b.yaw + b.rng.random_range(-0.7..0.7);
                let target = clamp_area(b.pos + dir(ang) * b.rng.random_range(2.0..4.0));
                b.s.gestures.push(GestureEvent {
                    start: b.t,
                    end: b.t + 1.0,
                    gesture: Gesture::Throw,
                    side: b.hand(),
                    target: Some(target),
                });
                let e = b.say(CommandWord::Fetch, b.t + 0.5);
                b.s.commands.push(ScriptCommand {
                    word: CommandWord::Fetch,
                    modality: Modality::Both,
                    start: b.t,
                    end: e.max(b.t + 1.0),
                    complied: b.rng.random_bool(b.dog.info.compliance.max(0.7)),
                    target: Some(target),
                });
                phrases.push(phrase_for(CommandWord::Fetch));
                b.t += 7.0;
            }
            1 => {
                let len = b.rng.random_range(4.0..7.0);
                b.s.activities.push(ActivityEvent {
                    start: b.t,
                    end: b.t + len,
                    activity: Activity::Tug,
                });
                b.s.postures.push(PostureEvent {
                    start: b.t,
                    end: b.t + len,
                    posture: HumanPosture::Crouch,
                });
                phrases.push("plays tug-of-war with the dog".into());
                b.t += len + 1.0;
            }
            _ => {
                // Chase: walk a loop of 3-4 waypoints.
                let start = b.t;
                let n = b.rng.random_range(3..5);
                for _ in 0..n {
                    let p = Vector2::new(
                        b.rng.random_range(-AREA..AREA),
                        b.rng.random_range(-AREA..AREA),
                    );
                    let d = p - b.pos;
                    let y = d.y.atan2(d.x);
                    let v = b.rng.random_range(1.2..1.8);
                    b.walk_to(p, y, v);
                }
                b.s.activities.push(ActivityEvent {
                    start,
                    end: b.t,
                    activity: Activity::Chase,
                });
                phrases.push("runs around with the dog chasing".into());
                b.t += 1.0;
            }
        }
    }
}
