//! A crowded detector: OpenPose BODY_25 JSON of every person a detector would report in a
//! camera, the trainer among bystanders and false detections, in no particular order
//! (`ipet synth --openpose`, `<session>/openpose/<camera>_json/`). Real detector output looks
//! like this (the Pose2Sim trial's raw `pose/` folders hold 1-3 people per frame); it is what
//! `ipet import --format openpose` must associate across cameras and time.
//!
//! - **The trainer**: the session's body detections (the detector model of [`crate::observe`]:
//!   noise, scores, misses) mapped to BODY_25: MidHip = pelvis, hips, knees, ankles, both toes
//!   of a foot = its foot joint, both ears = the head joint, the neck, shoulders, elbows,
//!   wrists. BODY_25 points with no SMPL counterpart (nose, eyes, heels) are undetected
//!   (`0, 0, 0`, as OpenPose writes them).
//! - **Bystanders** (`bystanders`): people who walk through: each is in the area for 30-60 %
//!   of the session (from a random moment), crossing it on a straight line at 0.5-0.9 m/s
//!   from a random side; their body moves as the trainer's does at another moment (ping-pong
//!   in time so it never jumps), turned to the walking direction. Projected into each camera
//!   with detector noise (3 px), scores ~ N(0.7, 0.12) clipped to [0.05, 1], nothing outside
//!   the image or behind the camera. The trainer is so the most persistent person, as a
//!   capture's subject is.
//! - **False detections**: in each camera frame with probability [`FALSE_RATE`], a blob of 3-7
//!   random BODY_25 points within 40 px of a random image point, scores in [0.05, 0.35].
//!
//! People are shuffled per file. `person_id` is `[-1]` (OpenPose without tracking).

use crate::SynthError;
use ipet_core::Camera;
use nalgebra::{Rotation3, Vector3};
use ndarray::{ArrayView3, Axis};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::fmt::Write as _;
use std::path::Path;

/// Probability of a false detection in a camera frame.
pub const FALSE_RATE: f64 = 0.08;

/// Pixel noise (per axis) of the bystanders' detections.
pub const BYSTANDER_NOISE_PX: f64 = 3.0;

/// BODY_25 index <- SMPL-24 joint index (the inverse of the import's shipped map for the
/// points it reads; `None`: no counterpart, written undetected).
const BODY25_FROM_SMPL: [Option<usize>; 25] = [
    None,     // Nose
    Some(12), // Neck
    Some(17), // RShoulder
    Some(19), // RElbow
    Some(21), // RWrist
    Some(16), // LShoulder
    Some(18), // LElbow
    Some(20), // LWrist
    Some(0),  // MidHip
    Some(2),  // RHip
    Some(5),  // RKnee
    Some(8),  // RAnkle
    Some(1),  // LHip
    Some(4),  // LKnee
    Some(7),  // LAnkle
    None,     // REye
    None,     // LEye
    Some(15), // REar (head)
    Some(15), // LEar (head)
    Some(10), // LBigToe (left foot)
    Some(10), // LSmallToe
    None,     // LHeel
    Some(11), // RBigToe (right foot)
    Some(11), // RSmallToe
    None,     // RHeel
];

/// A bystander's walk through the area.
#[derive(Debug, Clone, Copy)]
struct Walk {
    /// Frames `[start, end)` the bystander is in the area.
    frames: (usize, usize),
    /// Where the walk starts (m, on the ground).
    from: Vector3<f64>,
    /// Walking direction (rad about z).
    heading: f64,
    /// m/s.
    speed: f64,
}

/// One person's 25 `(x, y, score)`; `(0, 0, 0)` undetected.
type Person = [[f32; 3]; 25];

fn body25(mut smpl: impl FnMut(usize) -> Option<[f32; 3]>) -> Person {
    let mut p = [[0.0f32; 3]; 25];
    for (k, src) in BODY25_FROM_SMPL.iter().enumerate() {
        if let Some(v) = src.and_then(&mut smpl) {
            if v[0].is_finite() && v[1].is_finite() && v[2] > 0.0 {
                p[k] = v;
            }
        }
    }
    p
}

fn detected(p: &Person) -> bool {
    p.iter().any(|v| v[2] > 0.0)
}

/// Frame `f + offset` played back and forth over `0..n` (no jump at the ends).
pub(crate) fn ping_pong(f: usize, offset: usize, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let k = (f + offset) % period;
    if k < n {
        k
    } else {
        period - k
    }
}

/// Write `<dir>/<camera>_<frame:012>_keypoints.json` for every frame: the trainer's
/// detections `trainer` `(F, 24, 3)` (pixels, score; NaN undetected), `bystanders` people
/// replaying `joints` `(F, 24, 3)` (the trainer's ground truth, world metres) elsewhere, and
/// false detections; `fps` paces the bystanders' walk.
pub fn write_openpose(
    dir: &Path,
    cam: &Camera,
    trainer: ArrayView3<f32>,
    joints: ArrayView3<f32>,
    bystanders: usize,
    fps: f64,
    seed: u64,
) -> Result<(), SynthError> {
    std::fs::create_dir_all(dir).map_err(|source| SynthError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let n = trainer.len_of(Axis(0));
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0C0D ^ cam_hash(&cam.name));
    let noise = Normal::<f64>::new(0.0, BYSTANDER_NOISE_PX)
        .map_err(|e| SynthError::Invalid(e.to_string()))?;
    let score = Normal::<f64>::new(0.7, 0.12).map_err(|e| SynthError::Invalid(e.to_string()))?;
    let [w, h] = [cam.size[0] as f64, cam.size[1] as f64];
    // the same walks in every camera: drawn from the session seed alone
    let mut walk_rng = ChaCha8Rng::seed_from_u64(seed ^ 0xB157);
    let walks: Vec<Walk> = (0..bystanders)
        .map(|_| {
            let start = walk_rng.random_range(0.0..0.4) * n as f64;
            let len = walk_rng.random_range(0.3..0.6) * n as f64;
            let side = walk_rng.random_range(0.0..std::f64::consts::TAU);
            let from = Vector3::new(3.0 * side.cos(), 3.0 * side.sin(), 0.0);
            let aim = side + std::f64::consts::PI + walk_rng.random_range(-0.6..0.6);
            let speed = walk_rng.random_range(0.5..0.9);
            Walk {
                frames: (start as usize, (start + len) as usize),
                from,
                heading: aim,
                speed,
            }
        })
        .collect();
    for f in 0..n {
        let mut people: Vec<Person> = Vec::new();
        let t = body25(|j| Some([trainer[[f, j, 0]], trainer[[f, j, 1]], trainer[[f, j, 2]]]));
        if detected(&t) {
            people.push(t);
        }
        for (b, walk) in walks.iter().enumerate() {
            if f < walk.frames.0 || f >= walk.frames.1 {
                continue;
            }
            let src = ping_pong(f, (b + 1) * n / (bystanders + 1), n);
            let pelvis = [joints[[src, 0, 0]], joints[[src, 0, 1]]];
            let dist = walk.speed * (f - walk.frames.0) as f64 / fps;
            let dir = Vector3::new(walk.heading.cos(), walk.heading.sin(), 0.0);
            let at = walk.from + dir * dist;
            let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), walk.heading);
            let p = body25(|j| {
                let rel = Vector3::new(
                    f64::from(joints[[src, j, 0]] - pelvis[0]),
                    f64::from(joints[[src, j, 1]] - pelvis[1]),
                    f64::from(joints[[src, j, 2]]),
                );
                let world = turn * Vector3::new(rel.x, rel.y, 0.0) + at + Vector3::z() * rel.z;
                let q = cam.project(&world)?;
                let (u, v) = (q.x + noise.sample(&mut rng), q.y + noise.sample(&mut rng));
                (u >= 0.0 && v >= 0.0 && u < w && v < h).then(|| {
                    [
                        u as f32,
                        v as f32,
                        score.sample(&mut rng).clamp(0.05, 1.0) as f32,
                    ]
                })
            });
            if detected(&p) {
                people.push(p);
            }
        }
        if rng.random_bool(FALSE_RATE) {
            let (cu, cv) = (rng.random_range(0.0..w), rng.random_range(0.0..h));
            let mut p = [[0.0f32; 3]; 25];
            for _ in 0..rng.random_range(3..8) {
                let k = rng.random_range(0..25);
                p[k] = [
                    (cu + rng.random_range(-40.0..40.0)).clamp(0.0, w - 1.0) as f32,
                    (cv + rng.random_range(-40.0..40.0)).clamp(0.0, h - 1.0) as f32,
                    rng.random_range(0.05..0.35),
                ];
            }
            people.push(p);
        }
        // no particular order, as a detector gives them
        for i in (1..people.len()).rev() {
            let j = rng.random_range(0..=i);
            people.swap(i, j);
        }
        let path = dir.join(format!("{}_{f:012}_keypoints.json", cam.name));
        ipet_core::fsutil::write_string_atomic(&path, &json(&people))?;
    }
    Ok(())
}

/// A stable per-camera seed offset (FNV-1a of the name).
pub(crate) fn cam_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

/// OpenPose's JSON of one frame.
fn json(people: &[Person]) -> String {
    let mut s = String::from("{\"version\":1.3,\"people\":[");
    for (i, p) in people.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        s.push_str("{\"person_id\":[-1],\"pose_keypoints_2d\":[");
        for (k, v) in p.iter().enumerate() {
            if k > 0 {
                s.push(',');
            }
            let _ = write!(s, "{:.3},{:.3},{:.4}", v[0], v[1], v[2]);
        }
        s.push_str("],\"face_keypoints_2d\":[],\"hand_left_keypoints_2d\":[],\"hand_right_keypoints_2d\":[],\"pose_keypoints_3d\":[],\"face_keypoints_3d\":[],\"hand_left_keypoints_3d\":[],\"hand_right_keypoints_3d\":[]}");
    }
    s.push_str("]}");
    s
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn ping_pong_never_jumps_and_maps_smpl_to_body25() {
        let n = 10;
        let seq: Vec<usize> = (0..40).map(|f| ping_pong(f, 3, n)).collect();
        assert!(seq.windows(2).all(|w| w[0].abs_diff(w[1]) <= 1), "{seq:?}");
        assert!(seq.iter().all(|&k| k < n));
        // the import's shipped BODY_25 map reads back the SMPL joint each point came from
        let p = body25(|j| Some([j as f32, 0.0, 0.9]));
        assert_eq!(p[8][0], 0.0, "MidHip = pelvis (joint 0)");
        assert_eq!(p[8][2], 0.9);
        assert_eq!(p[1][0], 12.0, "Neck");
        assert_eq!(p[4][0], 21.0, "RWrist = right_wrist");
        assert_eq!(p[0][2], 0.0, "no nose");
        let j = json(&[p]);
        assert!(j.starts_with("{\"version\":1.3,\"people\":[{\"person_id\":[-1],\"pose_keypoints_2d\":[0.000,0.000,0.0000,12.000,"), "{j}");
    }
}
