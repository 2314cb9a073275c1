//! The gesture schedule: which gesture or arm activity drives each arm at a time, with what
//! blend weight (0..1).

use crate::script::{smoothstep, Activity, Gesture, GestureEvent, Script, Side};

/// Gesture blend-in/out time at gesture speed 1, seconds (divided by the gesture speed).
const GESTURE_RAMP: f64 = 0.25;
/// Start of the implied sync clap before the clap time, seconds.
const SYNC_CLAP_LEAD: f64 = 0.6;
/// End of the implied sync clap after the clap time, seconds.
const SYNC_CLAP_TAIL: f64 = 0.5;
/// Blend-in/out time of an arm activity (tug, petting), seconds.
const ACTIVITY_RAMP: f64 = 0.4;

/// Arm index of a side: 0 left, 1 right.
pub(super) fn side_idx(s: Side) -> usize {
    match s {
        Side::Left => 0,
        Side::Right => 1,
    }
}

/// The gestures and arm activities of a script, sorted per arm, with their blend weights.
#[derive(Debug)]
pub(super) struct Schedule<'a> {
    /// Non-clap gestures of each arm (left, right), by start time.
    sides: [Vec<&'a GestureEvent>; 2],
    /// (start, end, contact time).
    claps: Vec<(f64, f64, f64)>,
    /// (start, end, activity) for the arm activities (tug, petting).
    acts: Vec<(f64, f64, Activity)>,
    /// Gesture blend-in/out time, seconds.
    ramp: f64,
}

/// Crossfade half-width between back-to-back gestures of one arm, seconds.
const XFADE_H: f64 = 0.125;
/// Largest gap between two gestures that still crossfades directly, seconds.
const XFADE_GAP: f64 = 0.3;

impl<'a> Schedule<'a> {
    /// The schedule of `script` for a person with gesture tempo factor `gesture_speed`.
    pub(super) fn new(script: &'a Script, gesture_speed: f64) -> Self {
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
            claps.push((tc - SYNC_CLAP_LEAD, tc + SYNC_CLAP_TAIL, tc));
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
            ramp: GESTURE_RAMP / gesture_speed,
        }
    }

    /// Calls `fun(event, weight)` for each gesture of arm `side` with a positive weight at `t`.
    pub(super) fn for_each(&self, side: usize, t: f64, mut fun: impl FnMut(&GestureEvent, f64)) {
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
    pub(super) fn clap(&self, t: f64) -> (f64, f64) {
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
    pub(super) fn activity(&self, t: f64) -> Option<(Activity, f64, f64)> {
        let mut best: Option<(Activity, f64, f64)> = None;
        for &(s, e, a) in &self.acts {
            if t < s || t > e {
                continue;
            }
            let r = ACTIVITY_RAMP.min(0.5 * (e - s)).max(1e-3);
            let w = smoothstep((t - s) / r) * smoothstep((e - t) / r);
            if best.is_none_or(|b| w > b.1) {
                best = Some((a, w, t - s));
            }
        }
        best
    }
}
