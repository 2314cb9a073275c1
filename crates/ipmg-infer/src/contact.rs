//! No dog through the human: body capsules, the penetration rate and the push-out
//! post-process of `ipet generate`.
//!
//! The human body is modelled as capsules (a segment and a radius) along 13 SMPL-24 bones
//! ([`CAPSULES`]): pelvis–spine1–spine2–spine3–neck (torso), neck–head (head), shoulder–elbow
//! and hip–knee (upper arms, thighs), elbow–wrist and knee–ankle (forearms, shins). A frame
//! *penetrates* when any finite dog keypoint is closer than a capsule's radius to its
//! segment; the penetration rate is the fraction of such frames.
//!
//! Push-out ([`push_out`]) moves the whole dog horizontally, never vertically, so paws stay on
//! the floor. Each contact (a run of frames with a keypoint within a radius +
//! [`PUSH_MARGIN`]) gets one direction: the sum of its frames' shortest horizontal ways out
//! of the nearest capsules ([`frame_shift`]), or the compass direction that needs less
//! shifting (a dog passing through the human's legs goes round them instead of being pushed
//! back, then forward). Along it, each frame needs the exact distance beyond which the dog
//! is clear (the capsules are convex, so a ray leaves each one once). The shift of a frame is
//! the largest need within [`RAMP_SECONDS`], weighted by a raised cosine of the time to it:
//! the dog eases out and back in over half a second instead of jumping. What a ramp still
//! leaves inside (it carried the dog towards the human) gets the same treatment from where
//! it is ([`PUSH_PASSES`]); a frame left inside after that is pushed out along its own
//! shortest way, so no keypoint ends within a radius of the body.

use crate::dog_size::DogFrame;
use crate::pipeline::Generation;
use ipet_core::skeleton::{dog, smpl};
use rayon::prelude::*;

/// Capsule radius of the torso (pelvis–spine–neck), m. Like the other radii, a typical adult
/// segment radius (half the body's depth / limb's thickness), not fitted to the subject.
pub const TORSO_RADIUS: f64 = 0.12;
/// Capsule radius of the head (neck–head), m; a typical adult segment radius.
pub const HEAD_RADIUS: f64 = 0.09;
/// Capsule radius of the upper arms (shoulder–elbow) and thighs (hip–knee), m; a typical
/// adult segment radius.
pub const UPPER_LIMB_RADIUS: f64 = 0.06;
/// Capsule radius of the forearms (elbow–wrist) and shins (knee–ankle), m; a typical adult
/// segment radius.
pub const LOWER_LIMB_RADIUS: f64 = 0.045;

/// Clearance [`push_out`] leaves beyond a radius, m.
pub const PUSH_MARGIN: f64 = 0.01;
/// Clearance of the final per-frame step of [`push_out`] (frames a ramp carried in), m.
pub const FINAL_MARGIN: f64 = 1e-3;
/// Ramped passes of [`push_out`], each on what the previous ones left: this many with
/// [`RAMP_SECONDS`] ramps, then as many with ramps a quarter as long, then the final
/// per-frame step.
pub const PUSH_PASSES: usize = 4;
/// Compass directions [`push_out`] tries for each contact (besides the frames' own).
pub const DIRECTIONS: usize = 16;
/// Half-width of the raised-cosine ramp over which [`push_out`] eases the dog out and back, s.
pub const RAMP_SECONDS: f64 = 0.5;

/// A capsule along the SMPL bone `a`–`b` (SMPL-24 joint indices).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// First joint.
    pub a: usize,
    /// Second joint.
    pub b: usize,
    /// Radius, m.
    pub radius: f64,
}

const fn cap(a: usize, b: usize, radius: f64) -> Capsule {
    Capsule { a, b, radius }
}

/// The body capsules (SMPL-24 joints: 0 pelvis, 3/6/9 spine1-3, 12 neck, 15 head, 1/2 hips,
/// 4/5 knees, 7/8 ankles, 16/17 shoulders, 18/19 elbows, 20/21 wrists).
pub const CAPSULES: [Capsule; 13] = [
    cap(0, 3, TORSO_RADIUS),
    cap(3, 6, TORSO_RADIUS),
    cap(6, 9, TORSO_RADIUS),
    cap(9, 12, TORSO_RADIUS),
    cap(12, 15, HEAD_RADIUS),
    cap(16, 18, UPPER_LIMB_RADIUS),
    cap(17, 19, UPPER_LIMB_RADIUS),
    cap(1, 4, UPPER_LIMB_RADIUS),
    cap(2, 5, UPPER_LIMB_RADIUS),
    cap(18, 20, LOWER_LIMB_RADIUS),
    cap(19, 21, LOWER_LIMB_RADIUS),
    cap(4, 7, LOWER_LIMB_RADIUS),
    cap(5, 8, LOWER_LIMB_RADIUS),
];

/// One frame of SMPL-24 joints, world m.
pub type HumanFrame = [[f64; 3]; smpl::COUNT];

fn finite(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// The point of segment `a`–`b` closest to `p`.
pub fn closest_on_segment(p: &[f64; 3], a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = if l2 > 1e-18 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1] + (p[2] - a[2]) * ab[2]) / l2)
            .clamp(0.0, 1.0)
    } else {
        0.0
    };
    [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]]
}

/// The deepest keypoint–capsule overlap of `dog` shifted by `(d, 0)`, counting `margin` as
/// part of every radius: (depth > 0 m, keypoint − closest axis point). `None` when clear.
fn deepest(
    dog: &DogFrame,
    human: &HumanFrame,
    d: [f64; 2],
    margin: f64,
) -> Option<(f64, [f64; 3])> {
    let mut best: Option<(f64, [f64; 3])> = None;
    for c in &CAPSULES {
        let (a, b) = (&human[c.a], &human[c.b]);
        if !finite(a) || !finite(b) {
            continue;
        }
        for p in dog.iter().filter(|p| finite(p)) {
            let q = [p[0] + d[0], p[1] + d[1], p[2]];
            let s = closest_on_segment(&q, a, b);
            let n = [q[0] - s[0], q[1] - s[1], q[2] - s[2]];
            let depth = c.radius + margin - (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if depth > 0.0 && best.is_none_or(|(b, _)| depth > b) {
                best = Some((depth, n));
            }
        }
    }
    best
}

/// True when a finite keypoint of `dog` is closer than a radius to a capsule of `human`.
pub fn penetrates(dog: &DogFrame, human: &HumanFrame) -> bool {
    deepest(dog, human, [0.0; 2], 0.0).is_some()
}

/// The fraction of frames (of the first `min(dogs, humans)`) that [`penetrates`]; 0 for none.
pub fn penetration_rate(dogs: &[DogFrame], humans: &[HumanFrame]) -> f64 {
    let f = dogs.len().min(humans.len());
    // frames in parallel (an exact count)
    let hits = dogs[..f]
        .par_iter()
        .zip(&humans[..f])
        .filter(|(d, h)| penetrates(d, h))
        .count();
    hits as f64 / f.max(1) as f64
}

/// Unit horizontal direction from the pelvis to the (shifted) withers; +x when they coincide.
fn away(dog: &DogFrame, human: &HumanFrame, d: [f64; 2]) -> [f64; 2] {
    let w = dog[dog::WITHERS];
    let p = human[0];
    let v = [w[0] + d[0] - p[0], w[1] + d[1] - p[1]];
    let l = v[0].hypot(v[1]);
    if l > 1e-9 && l.is_finite() {
        [v[0] / l, v[1] / l]
    } else {
        [1.0, 0.0]
    }
}

/// The horizontal shift (m) that moves every keypoint of `dog` at least `margin` outside
/// every capsule of `human`; `[0, 0]` when it is already clear.
pub fn frame_shift(dog: &DogFrame, human: &HumanFrame, margin: f64) -> [f64; 2] {
    let mut d = [0.0f64; 2];
    for _ in 0..100 {
        let Some((depth, n)) = deepest(dog, human, d, margin) else {
            return d;
        };
        let nl = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let hl = n[0].hypot(n[1]);
        let (u, step) = if nl > 1e-9 && hl > 0.3 * nl {
            // along the horizontal part of the normal; first-order depth / cos
            ([n[0] / hl, n[1] / hl], depth * nl / hl)
        } else {
            (away(dog, human, d), depth)
        };
        let step = step.min(0.5);
        d = [d[0] + u[0] * step, d[1] + u[1] * step];
    }
    // caught between capsules: walk away from the pelvis until clear (capsules are bounded)
    let u = away(dog, human, d);
    for _ in 0..500 {
        if deepest(dog, human, d, margin).is_none() {
            break;
        }
        d = [d[0] + 0.01 * u[0], d[1] + 0.01 * u[1]];
    }
    d
}

/// The largest `δ` at which `p + δ (u, 0)` is still closer than `radius` to the segment
/// `a`–`b` (the end of the ray's interval through the convex capsule); `None` when the ray
/// misses it.
fn last_exit(p: &[f64; 3], u: [f64; 2], a: &[f64; 3], b: &[f64; 3], radius: f64) -> Option<f64> {
    let u3 = [u[0], u[1], 0.0];
    let dot = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    // distances across the ray: project out u
    let perp = |v: [f64; 3]| {
        let k = dot(&v, &u3);
        [v[0] - k * u3[0], v[1] - k * u3[1], v[2] - k * u3[2]]
    };
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let w0 = perp([a[0] - p[0], a[1] - p[1], a[2] - p[2]]);
    let w1 = perp(ab);
    let ww = dot(&w1, &w1);
    let t = if ww > 1e-18 {
        (-dot(&w0, &w1) / ww).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let m = [w0[0] + t * w1[0], w0[1] + t * w1[1], w0[2] + t * w1[2]];
    if dot(&m, &m).sqrt() >= radius {
        return None;
    }
    // the closest approach, then bisection on the convex distance beyond it
    let s = [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]];
    let d0 = dot(&[s[0] - p[0], s[1] - p[1], s[2] - p[2]], &u3);
    let dist = |d: f64| {
        let q = [p[0] + d * u[0], p[1] + d * u[1], p[2]];
        let c = closest_on_segment(&q, a, b);
        ((q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2) + (q[2] - c[2]).powi(2)).sqrt()
    };
    let (mut lo, mut hi) = (d0, d0 + radius + dot(&ab, &ab).sqrt() + 1e-9);
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if dist(mid) < radius {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(hi)
}

/// The smallest shift `δ ≥ 0` along `u` from which every further shift along `u` keeps
/// every keypoint at least `margin` outside every capsule.
fn clear_distance(dog: &DogFrame, human: &HumanFrame, u: [f64; 2], margin: f64) -> f64 {
    let mut d = 0.0f64;
    for c in &CAPSULES {
        let (a, b) = (&human[c.a], &human[c.b]);
        if !finite(a) || !finite(b) {
            continue;
        }
        for p in dog.iter().filter(|p| finite(p)) {
            if let Some(e) = last_exit(p, u, a, b, c.radius + margin) {
                d = d.max(e);
            }
        }
    }
    d
}

fn shifted(dog: &DogFrame, d: [f64; 2]) -> DogFrame {
    std::array::from_fn(|j| [dog[j][0] + d[0], dog[j][1] + d[1], dog[j][2]])
}

/// Raised-cosine weight of a frame `k` frames from the one that needs the shift.
fn ramp(k: usize, r: usize) -> f64 {
    0.5 * (1.0 + (std::f64::consts::PI * k as f64 / (r as f64 + 1.0)).cos())
}

/// The direction of one contact `first..=last`: the sum of its frames' shortest ways out
/// ([`frame_shift`]) or one of [`DIRECTIONS`] compass directions, whichever needs the least
/// squared shift over its frames.
fn contact_direction(
    dogs: &[DogFrame],
    humans: &[HumanFrame],
    contact: &[bool],
    first: usize,
    last: usize,
) -> [f64; 2] {
    let frames: Vec<usize> = (first..=last).filter(|s| contact[*s]).collect();
    let mut sum = [0.0f64; 2];
    for &s in &frames {
        let d = frame_shift(&dogs[s], &humans[s], PUSH_MARGIN);
        sum = [sum[0] + d[0], sum[1] + d[1]];
    }
    let l = sum[0].hypot(sum[1]);
    let mut dirs: Vec<[f64; 2]> = (0..DIRECTIONS)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / DIRECTIONS as f64;
            [a.cos(), a.sin()]
        })
        .collect();
    if l > 1e-9 {
        dirs.insert(0, [sum[0] / l, sum[1] / l]);
    }
    let mut best = (f64::INFINITY, dirs[0]);
    for u in dirs {
        let c: f64 = frames
            .iter()
            .map(|&s| clear_distance(&dogs[s], &humans[s], u, PUSH_MARGIN).powi(2))
            .sum();
        if c < best.0 {
            best = (c, u);
        }
    }
    best.1
}

/// Horizontal shifts (m, one per frame of the first `min(dogs, humans)`) that move the dog
/// out of the human's capsules, smoothed in time; `fps` sets the ramp length.
///
/// Frames within a radius + [`PUSH_MARGIN`] of a capsule form contacts (runs; gaps of up to
/// half a ramp are bridged). Each contact gets one horizontal direction
/// ([`contact_direction`]) and each of its frames the distance along it beyond which the
/// dog is clear (exact: a ray leaves a convex capsule once). The contact's shift of a frame
/// is the largest of these distances within [`RAMP_SECONDS`], weighted by a raised cosine of
/// the time to it, so the dog eases out and back in; where two contacts' ramps overlap the
/// shifts add up. What the ramps leave inside (a ramp that carries the dog towards the
/// human) gets the same treatment again ([`PUSH_PASSES`] passes, then as many with ramps a
/// quarter as long); a frame still inside after them is pushed out from there by
/// [`frame_shift`]. Every frame ends outside
/// every capsule.
pub fn push_out(dogs: &[DogFrame], humans: &[HumanFrame], fps: f64) -> Vec<[f64; 2]> {
    let f = dogs.len().min(humans.len());
    let r = (RAMP_SECONDS * fps).round().max(1.0) as usize;
    let mut off = vec![[0.0f64; 2]; f];
    // full-length ramps, then a quarter of the length for what is left
    for pass in 0..2 * PUSH_PASSES {
        let now: Vec<DogFrame> = (0..f).map(|t| shifted(&dogs[t], off[t])).collect();
        if (0..f)
            .into_par_iter()
            .all(|t| !penetrates(&now[t], &humans[t]))
        {
            break;
        }
        let rp = if pass < PUSH_PASSES {
            r
        } else {
            (r / 4).max(1)
        };
        for (o, a) in off.iter_mut().zip(ramped_pass(&now, &humans[..f], rp)) {
            *o = [o[0] + a[0], o[1] + a[1]];
        }
    }
    off.par_iter_mut().enumerate().for_each(|(t, o)| {
        if deepest(&dogs[t], &humans[t], *o, 0.0).is_some() {
            let d = frame_shift(&shifted(&dogs[t], *o), &humans[t], FINAL_MARGIN);
            *o = [o[0] + d[0], o[1] + d[1]];
        }
    });
    off
}

/// One pass of [`push_out`]: the ramped shifts of every contact of `dogs`.
fn ramped_pass(dogs: &[DogFrame], humans: &[HumanFrame], r: usize) -> Vec<[f64; 2]> {
    let f = dogs.len();
    let contact: Vec<bool> = (0..f)
        .into_par_iter()
        .map(|t| deepest(&dogs[t], &humans[t], [0.0; 2], PUSH_MARGIN).is_some())
        .collect();
    let mut off = vec![[0.0f64; 2]; f];
    let mut t = 0;
    while t < f {
        if !contact[t] {
            t += 1;
            continue;
        }
        let first = t;
        let mut last = t;
        let mut k = t + 1;
        while k < f && k <= last + r / 2 + 1 {
            if contact[k] {
                last = k;
            }
            k += 1;
        }
        t = last + 1;
        let u = contact_direction(dogs, humans, &contact, first, last);
        let need: Vec<(usize, f64)> = (first..=last)
            .filter(|s| contact[*s])
            .map(|s| (s, clear_distance(&dogs[s], &humans[s], u, PUSH_MARGIN)))
            .collect();
        let (z0, z1) = (first.saturating_sub(r), (last + r + 1).min(f));
        for (z, o) in off.iter_mut().enumerate().take(z1).skip(z0) {
            let e = need
                .iter()
                .filter(|(s, _)| s.abs_diff(z) <= r)
                .map(|(s, n)| n * ramp(s.abs_diff(z), r))
                .fold(0.0f64, f64::max);
            *o = [o[0] + e * u[0], o[1] + e * u[1]];
        }
    }
    off
}

/// Penetration of a generation and what push-out did.
#[derive(Debug, Clone, PartialEq)]
pub struct PenetrationReport {
    /// Rate of the ground-truth dog (`gt/dog.npz`) with the same human, when there is one.
    pub gt: Option<f64>,
    /// Rate per sample before push-out.
    pub before: Vec<f64>,
    /// Rate per sample after push-out (= `before` for samples not pushed).
    pub after: Vec<f64>,
    /// Whether push-out moved each sample.
    pub pushed: Vec<bool>,
    /// Largest horizontal shift applied to any frame, m.
    pub max_shift: f64,
}

impl PenetrationReport {
    /// Mean of per-sample rates.
    pub fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len().max(1) as f64
    }
}

fn sample_frames(g: &Generation, i: usize) -> Vec<DogFrame> {
    (0..g.frames)
        .map(|t| {
            let o = (i * g.frames + t) * dog::COUNT * 3;
            std::array::from_fn(|j| {
                let q = o + j * 3;
                [g.keypoints[q], g.keypoints[q + 1], g.keypoints[q + 2]]
            })
        })
        .collect()
}

/// Measures the penetration rate of every sample of `g` against `humans` (the human motion
/// at the output frame rate) and of `gt` (the ground-truth dog) when given; with `push`,
/// pushes each sample whose rate exceeds the ground truth's (or 0 without one) out of the
/// capsules ([`push_out`]) and updates `keypoints` and `translation`.
pub fn resolve(
    g: &mut Generation,
    humans: &[HumanFrame],
    gt: Option<&[DogFrame]>,
    push: bool,
) -> PenetrationReport {
    let gt_rate = gt.map(|d| penetration_rate(d, humans));
    let limit = gt_rate.unwrap_or(0.0);
    let mut rep = PenetrationReport {
        gt: gt_rate,
        before: Vec::new(),
        after: Vec::new(),
        pushed: Vec::new(),
        max_shift: 0.0,
    };
    for i in 0..g.samples {
        let dogs = sample_frames(g, i);
        let before = penetration_rate(&dogs, humans);
        rep.before.push(before);
        if !(push && before > limit) {
            rep.after.push(before);
            rep.pushed.push(false);
            continue;
        }
        let off = push_out(&dogs, humans, g.fps);
        for (t, d) in off.iter().enumerate() {
            rep.max_shift = rep.max_shift.max(d[0].hypot(d[1]));
            let o = (i * g.frames + t) * dog::COUNT * 3;
            for j in 0..dog::COUNT {
                g.keypoints[o + j * 3] += d[0];
                g.keypoints[o + j * 3 + 1] += d[1];
            }
            let r = (i * g.frames + t) * 3;
            g.translation[r] += d[0];
            g.translation[r + 1] += d[1];
        }
        rep.after
            .push(penetration_rate(&sample_frames(g, i), humans));
        rep.pushed.push(true);
    }
    rep
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn shifted(dog: &DogFrame, d: [f64; 2]) -> DogFrame {
        std::array::from_fn(|j| [dog[j][0] + d[0], dog[j][1] + d[1], dog[j][2]])
    }

    /// A standing human at (x, y), facing +x: pelvis 0.95 m, head 1.6 m.
    fn human(x: f64, y: f64) -> HumanFrame {
        let mut h = [[x, y, 0.0]; smpl::COUNT];
        let set = |h: &mut HumanFrame, j: usize, p: [f64; 3]| h[j] = [x + p[0], y + p[1], p[2]];
        set(&mut h, 0, [0.0, 0.0, 0.95]);
        set(&mut h, 1, [0.0, 0.09, 0.88]);
        set(&mut h, 2, [0.0, -0.09, 0.88]);
        set(&mut h, 3, [0.0, 0.0, 1.05]);
        set(&mut h, 4, [0.0, 0.1, 0.5]);
        set(&mut h, 5, [0.0, -0.1, 0.5]);
        set(&mut h, 6, [0.0, 0.0, 1.18]);
        set(&mut h, 7, [0.0, 0.1, 0.08]);
        set(&mut h, 8, [0.0, -0.1, 0.08]);
        set(&mut h, 9, [0.0, 0.0, 1.3]);
        set(&mut h, 12, [0.0, 0.0, 1.45]);
        set(&mut h, 15, [0.0, 0.0, 1.6]);
        set(&mut h, 16, [0.0, 0.18, 1.4]);
        set(&mut h, 17, [0.0, -0.18, 1.4]);
        set(&mut h, 18, [0.0, 0.2, 1.12]);
        set(&mut h, 19, [0.0, -0.2, 1.12]);
        set(&mut h, 20, [0.05, 0.2, 0.88]);
        set(&mut h, 21, [0.05, -0.2, 0.88]);
        h
    }

    /// A small dog, withers at (x, y, 0.3), facing +x.
    fn dog(x: f64, y: f64) -> DogFrame {
        std::array::from_fn(|j| {
            let along = -0.35 + 0.7 * (j as f64) / 19.0;
            let side = if j % 2 == 0 { 0.07 } else { -0.07 };
            let z = 0.05 + 0.3 * ((j * 7) % 20) as f64 / 19.0;
            if j == dog::WITHERS {
                [x, y, 0.3]
            } else {
                [x + along, y + side, z]
            }
        })
    }

    #[test]
    fn capsule_membership_by_distance_to_the_bone() {
        let h = human(0.0, 0.0);
        // 0.10 m in front of the spine (torso radius 0.12): inside; 0.13 m: outside
        let mut d = [[5.0, 5.0, 0.3]; dog::COUNT];
        d[3] = [0.10, 0.0, 1.1];
        assert!(penetrates(&d, &h));
        d[3] = [0.13, 0.0, 1.1];
        assert!(!penetrates(&d, &h));
        // beside the left shin (radius 0.045): 0.04 m inside, 0.05 m outside
        d[3] = [0.0, 0.14, 0.3];
        assert!(penetrates(&d, &h));
        d[3] = [0.0, 0.15, 0.3];
        assert!(!penetrates(&d, &h));
        // past the end of the head segment: distance to the endpoint counts (capsule cap)
        d[3] = [0.0, 0.0, 1.68];
        assert!(penetrates(&d, &h));
        d[3] = [0.0, 0.0, 1.70];
        assert!(!penetrates(&d, &h));
        let far: Vec<DogFrame> = vec![dog(3.0, 0.0); 3];
        let mut dogs = far.clone();
        dogs[1] = dog(0.1, 0.0);
        let hs = vec![h; 3];
        assert!((penetration_rate(&far, &hs)).abs() < 1e-12);
        assert!((penetration_rate(&dogs, &hs) - 1.0 / 3.0).abs() < 1e-12);
        assert!(
            (closest_on_segment(&[1.0, 0.0, 0.5], &[0.0; 3], &[0.0, 0.0, 1.0])[2] - 0.5).abs()
                < 1e-12
        );
    }

    #[test]
    fn ray_leaves_a_capsule_at_its_far_side() {
        // vertical bone at x = 0.5, radius 0.1; a point at its mid-height on the x axis
        let (a, b) = ([0.5, 0.0, 0.0], [0.5, 0.0, 1.0]);
        let p = [0.0, 0.0, 0.5];
        let e = last_exit(&p, [1.0, 0.0], &a, &b, 0.1).unwrap();
        assert!((e - 0.6).abs() < 1e-9, "{e}");
        let e = last_exit(&p, [-1.0, 0.0], &a, &b, 0.1).unwrap();
        assert!((e + 0.4).abs() < 1e-9, "{e}");
        // passing 0.05 m beside it: the chord ends at 0.5 + sqrt(0.1² - 0.05²)
        let e = last_exit(&[0.0, 0.05, 0.5], [1.0, 0.0], &a, &b, 0.1).unwrap();
        assert!((e - (0.5 + 0.0075f64.sqrt())).abs() < 1e-9, "{e}");
        assert_eq!(last_exit(&[0.0, 0.2, 0.5], [1.0, 0.0], &a, &b, 0.1), None);
        // above the top end: the spherical cap
        let e = last_exit(&[0.0, 0.0, 1.06], [1.0, 0.0], &a, &b, 0.1).unwrap();
        assert!((e - 0.58).abs() < 1e-9, "{e}");
    }

    #[test]
    fn push_out_clears_every_capsule_smoothly() {
        // 3 s at 30 fps: the dog walks through the human's legs from x = -1 to x = 1
        let f = 90;
        let hs: Vec<HumanFrame> = vec![human(0.0, 0.05); f];
        let dogs: Vec<DogFrame> = (0..f)
            .map(|t| dog(-1.0 + 2.0 * t as f64 / (f - 1) as f64, 0.0))
            .collect();
        let before = penetration_rate(&dogs, &hs);
        assert!(before > 0.2, "{before}");
        let off = push_out(&dogs, &hs, 30.0);
        let out: Vec<DogFrame> = dogs.iter().zip(&off).map(|(d, o)| shifted(d, *o)).collect();
        for (t, (d, h)) in out.iter().zip(&hs).enumerate() {
            for p in d {
                for c in &CAPSULES {
                    let s = closest_on_segment(p, &h[c.a], &h[c.b]);
                    let dist =
                        ((p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) + (p[2] - s[2]).powi(2))
                            .sqrt();
                    assert!(dist >= c.radius, "frame {t}: {dist} < {}", c.radius);
                }
            }
        }
        assert_eq!(penetration_rate(&out, &hs), 0.0);
        // horizontal only, zero far from the human, and eased in and out (no frame-to-frame
        // jump over 0.05 m although the contact starts at full depth)
        assert!(off[0] == [0.0, 0.0] && off[f - 1] == [0.0, 0.0]);
        let max = off.iter().map(|o| o[0].hypot(o[1])).fold(0.0, f64::max);
        assert!(max > 0.05, "{max}");
        for t in 1..f {
            let j = (off[t][0] - off[t - 1][0]).hypot(off[t][1] - off[t - 1][1]);
            assert!(j < 0.05, "jump {j} m at frame {t}");
        }
        for (a, b) in out.iter().zip(&dogs) {
            for j in 0..dog::COUNT {
                assert_eq!(a[j][2], b[j][2]);
            }
        }
    }

    #[test]
    fn resolve_pushes_only_above_the_ground_truth_rate() {
        let f = 60;
        let hs: Vec<HumanFrame> = vec![human(0.0, 0.0); f];
        let inside = dog(0.1, 0.0);
        let mut g = Generation {
            fps: 30.0,
            samples: 1,
            frames: f,
            keypoints: (0..f)
                .flat_map(|_| inside.iter().flatten().copied())
                .collect(),
            translation: (0..f).flat_map(|_| inside[dog::WITHERS]).collect(),
            tokens: vec![vec![]],
            translation_tokens: vec![vec![]],
            first_window_human: Default::default(),
            windows: 1,
        };
        let gt: Vec<DogFrame> = vec![dog(2.0, 0.0); f];
        let r = resolve(&mut g.clone(), &hs, Some(&gt), false);
        assert_eq!(
            (r.gt, r.before.clone(), r.after.clone()),
            (Some(0.0), vec![1.0], vec![1.0])
        );
        let r = resolve(&mut g, &hs, Some(&gt), true);
        assert_eq!(r.after, vec![0.0]);
        assert!(
            r.pushed[0] && r.max_shift > 0.01 && r.max_shift < 0.6,
            "{}",
            r.max_shift
        );
        // translation follows the withers
        for t in 0..f {
            let o = (t * dog::COUNT + dog::WITHERS) * 3;
            assert_eq!(g.translation[t * 3], g.keypoints[o]);
            assert_eq!(g.translation[t * 3 + 1], g.keypoints[o + 1]);
        }
        // a ground truth that penetrates as often: nothing to fix
        let r = resolve(&mut g.clone(), &hs, Some(&vec![inside; f]), true);
        assert!(!r.pushed[0]);
    }
}
