//! Arm goals and their weighted blend.

use super::hands::FingerPose;
use super::math::{safe_normalize, v_finite};
use super::{Q, V3};
use crate::script::wrap_angle;
use nalgebra::{Quaternion, Unit};

/// How a goal specifies the hand orientation.
#[derive(Debug, Clone, Copy)]
pub(super) enum HandSpec {
    /// World orientation of the hand.
    Global(Q),
    /// Orientation relative to the forearm (the wrist's local rotation).
    Local(Q),
}

/// What one gesture asks of one arm.
#[derive(Debug, Clone, Copy)]
pub(super) struct Goal {
    /// Wrist target, world metres.
    pub(super) wrist: V3,
    /// Direction the elbow should point to (world, any length).
    pub(super) pole: V3,
    /// Hand orientation.
    pub(super) hand: HandSpec,
    /// Finger pose.
    pub(super) fingers: FingerPose,
}

/// Weighted blend of arm goals. Wrist targets blend as a direction and a distance from the
/// shoulder (so a blend of "down" and "up" swings the arm round instead of through the
/// shoulder), leaning toward `bias` where the directions disagree.
#[derive(Debug, Clone, Copy)]
pub(super) struct Blend {
    /// Total weight.
    w: f64,
    /// The shoulder, world metres.
    origin: V3,
    /// Unit direction the wrist leans toward where the goals' directions disagree.
    bias: V3,
    /// Weighted sum of the unit shoulder → wrist directions.
    dir: V3,
    /// Weighted sum of the shoulder → wrist distances, metres.
    dist: f64,
    /// Weighted sum of the unit elbow pole directions.
    pole: V3,
    /// Weighted hand orientations (at most `MAX_HANDS`; extra weight goes to the last).
    hands: [(f64, HandSpec); MAX_HANDS],
    /// Number of entries used in `hands`.
    nh: usize,
    /// Weighted sum of the finger poses.
    fingers: FingerPose,
}

/// Most hand orientations one blend keeps.
const MAX_HANDS: usize = 8;

/// Adds `w · q` to the quaternion sum `acc`, sign-aligned with it (q and −q are one rotation).
fn acc_quat(acc: &mut Quaternion<f64>, q: Q, w: f64) {
    let qc = q.into_inner();
    let sgn = if acc.coords.dot(&qc.coords) < 0.0 {
        -1.0
    } else {
        1.0
    };
    *acc += qc * (w * sgn);
}

impl Blend {
    /// An empty blend for the shoulder at `origin` (metres), leaning toward the direction `bias`.
    pub(super) fn new(origin: V3, bias: V3) -> Self {
        Self {
            w: 0.0,
            origin,
            bias: safe_normalize(bias, V3::x()),
            dir: V3::zeros(),
            dist: 0.0,
            pole: V3::zeros(),
            hands: [(0.0, HandSpec::Local(Q::identity())); MAX_HANDS],
            nh: 0,
            fingers: FingerPose::default(),
        }
    }
    /// Adds goal `g` with weight `w` (ignored unless positive and finite).
    pub(super) fn add(&mut self, g: &Goal, w: f64) {
        if w <= 0.0 || !w.is_finite() || !v_finite(&g.wrist) {
            return;
        }
        self.w += w;
        let o = g.wrist - self.origin;
        self.dir += safe_normalize(o, -V3::z()) * w;
        self.dist += o.norm() * w;
        self.pole += safe_normalize(g.pole, -V3::z()) * w;
        self.fingers.axpy(&g.fingers, w);
        if self.nh < MAX_HANDS {
            self.hands[self.nh] = (w, g.hand);
            self.nh += 1;
        } else {
            self.hands[MAX_HANDS - 1].0 += w;
        }
    }
    /// Scales all weights by `k`.
    pub(super) fn scale(&mut self, k: f64) {
        self.w *= k;
        self.dir *= k;
        self.dist *= k;
        self.pole *= k;
        for h in self.hands.iter_mut() {
            h.0 *= k;
        }
        self.fingers.scale(k);
    }
    /// The blended wrist target, world metres.
    pub(super) fn wrist(&self) -> V3 {
        if self.w <= 1e-12 {
            return self.origin;
        }
        let disagree = (self.w - self.dir.norm()).max(0.0);
        let dir = safe_normalize(self.dir + self.bias * (0.5 * disagree), self.bias);
        self.origin + dir * (self.dist / self.w)
    }
    /// The blended elbow pole direction (unit).
    pub(super) fn pole(&self) -> V3 {
        safe_normalize(self.pole, -V3::z())
    }
    /// The blended finger pose.
    pub(super) fn fingers(&self) -> FingerPose {
        let mut f = self.fingers;
        if self.w > 1e-12 {
            f.scale(1.0 / self.w);
        }
        f
    }
    /// Hand orientation relative to the forearm (global rotation `g_fore`), as a twist angle
    /// about the forearm axis `axis` (forearm frame) and the remaining swing: each goal's
    /// orientation is split so that twists blend as angles (palm down to palm up passes
    /// through thumb up) and swings as quaternions.
    pub(super) fn hand_local(&self, g_fore: Q, axis: V3) -> (f64, Q) {
        let inv = g_fore.inverse();
        let mut theta = 0.0;
        let mut wsum = 0.0;
        let mut swing = Quaternion::default();
        for &(w, spec) in self.hands.iter().take(self.nh) {
            if w <= 0.0 {
                continue;
            }
            let r = match spec {
                HandSpec::Global(q) => inv * q,
                HandSpec::Local(q) => q,
            };
            let c = r.into_inner();
            let along = V3::new(c.i, c.j, c.k).dot(&axis);
            let th = wrap_angle(2.0 * along.atan2(c.w));
            let sw = r * Q::from_axis_angle(&Unit::new_unchecked(axis), th).inverse();
            theta += w * th;
            wsum += w;
            acc_quat(&mut swing, sw, w);
        }
        if wsum <= 1e-12 || swing.norm() <= 1e-12 {
            return (0.0, Q::identity());
        }
        (theta / wsum, Q::new_normalize(swing))
    }
}
