//! A multi-animal DeepLabCut detector: per camera one prediction CSV
//! (`ipet synth --dlc`, `<session>/deeplabcut/<camera>.csv`) with the individuals `dog1`,
//! `dog2`, `dog3`, as `deeplabcut.analyze_videos` of a multi-animal project writes them. Real
//! maDLC output looks like this: identities are assigned per video, so `dog1` is not the same
//! animal in every camera, and its tracklets swap identities after close encounters. It is what
//! `ipet import --format dlc` must associate across cameras and time.
//!
//! - **The session dog**: its detections (the detector model of [`crate::observe`]: noise,
//!   scores, swaps, misses), under ipet's dog keypoint names (so `--skeleton dog` maps them by
//!   name).
//! - **A second dog** that walks through: in the area for 40-70 % of the session (from a random
//!   moment), crossing it on a straight line through the middle at 0.6-1.2 m/s; its body moves
//!   as the session dog's does at another moment (ping-pong in time so it never jumps), turned
//!   so that its withers-to-nose direction of that moment points along its walk, and scaled by
//!   0.7-1.3 about its ground point (another breed's size). Projected with detector noise
//!   ([`SECOND_DOG_NOISE_PX`] per axis), likelihoods ~ N(0.8, 0.12) clipped to [0.05, 1],
//!   nothing outside the image or behind the camera. The session dog is so the most persistent
//!   animal, as a capture's subject is.
//! - **Identities as maDLC assigns them**: per camera the two dogs start under a random pair of
//!   labels, and the labels trade places at random moments (on average every
//!   [`SWAP_EVERY_S`] seconds per camera, for the rest of the video, as a tracklet swap does).
//! - **False detections**: `dog3`, in a camera frame with probability [`FALSE_RATE`], 2-5
//!   random keypoints within 40 px of a random image point, likelihoods in [0.05, 0.35].
//!
//! The ground truth of the second dog is `gt/second_dog.npz` `keypoints` `(F, 20, 3)` (world
//! metres, NaN while it is away).

use crate::crowd::{cam_hash, ping_pong};
use crate::SynthError;
use ipet_core::skeleton::{dog, DOG_JOINTS};
use ipet_core::Camera;
use nalgebra::{Rotation3, Vector3};
use ndarray::{Array3, ArrayView3, Axis};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::fmt::Write as _;
use std::path::Path;

/// Probability of a false detection (`dog3`) in a camera frame.
pub const FALSE_RATE: f64 = 0.05;

/// Pixel noise (per axis) of the second dog's detections.
pub const SECOND_DOG_NOISE_PX: f64 = 3.0;

/// Mean seconds between two identity swaps of one camera's labels.
pub const SWAP_EVERY_S: f64 = 8.0;

/// The individuals of every file, in column order.
pub const INDIVIDUALS: [&str; 3] = ["dog1", "dog2", "dog3"];

/// The second dog's walk through the area.
#[derive(Debug, Clone, Copy)]
struct Walk {
    /// Frames `[start, end)` it is in the area.
    frames: (usize, usize),
    /// Where the walk starts (m, on the ground).
    from: Vector3<f64>,
    /// Walking direction (rad about z).
    heading: f64,
    /// m/s.
    speed: f64,
    /// Size relative to the session dog.
    scale: f64,
    /// Time offset of the replayed motion (frames).
    offset: usize,
}

impl Walk {
    /// Drawn from the session seed alone: the same walk in every camera.
    fn draw(seed: u64, n: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xD0C2);
        let start = rng.random_range(0.0..0.3) * n as f64;
        let len = rng.random_range(0.4..0.7) * n as f64;
        let side = rng.random_range(0.0..std::f64::consts::TAU);
        Self {
            frames: (start as usize, ((start + len) as usize).min(n)),
            from: Vector3::new(3.0 * side.cos(), 3.0 * side.sin(), 0.0),
            heading: side + std::f64::consts::PI + rng.random_range(-0.4..0.4),
            speed: rng.random_range(0.6..1.2),
            scale: rng.random_range(0.7..1.3),
            offset: n / 2,
        }
    }
}

/// The second dog's keypoints `(F, 20, 3)` in world metres (NaN while it is away): the session
/// dog's ground truth `keypoints` `(F, 20, 3)` replayed along its walk.
pub fn second_dog(keypoints: ArrayView3<f32>, fps: f64, seed: u64) -> Array3<f32> {
    let n = keypoints.len_of(Axis(0));
    let walk = Walk::draw(seed, n);
    let mut out = Array3::from_elem((n, dog::COUNT, 3), f32::NAN);
    for f in walk.frames.0..walk.frames.1 {
        let src = ping_pong(f, walk.offset, n);
        let p = |j: usize| {
            Vector3::new(
                f64::from(keypoints[[src, j, 0]]),
                f64::from(keypoints[[src, j, 1]]),
                f64::from(keypoints[[src, j, 2]]),
            )
        };
        let (withers, nose) = (p(dog::WITHERS), p(dog::NOSE));
        if !(withers.iter().all(|v| v.is_finite()) && nose.iter().all(|v| v.is_finite())) {
            continue;
        }
        let facing = (nose.y - withers.y).atan2(nose.x - withers.x);
        let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), walk.heading - facing);
        let dist = walk.speed * (f - walk.frames.0) as f64 / fps;
        let at = walk.from + Vector3::new(walk.heading.cos(), walk.heading.sin(), 0.0) * dist;
        for j in 0..dog::COUNT {
            let rel = p(j) - Vector3::new(withers.x, withers.y, 0.0);
            let w = turn * rel * walk.scale + at;
            for c in 0..3 {
                out[[f, j, c]] = w[c] as f32;
            }
        }
    }
    out
}

/// One individual's 20 `(x, y, likelihood)`; NaN x/y undetected.
type Animal = [[f32; 3]; dog::COUNT];

const NONE: Animal = [[f32::NAN, f32::NAN, 0.0]; dog::COUNT];

/// Write `path` (`<camera>.csv`): per frame the session dog's detections `detections`
/// `(F, 20, 3)` (pixels, score; NaN undetected), the second dog `second` `(F, 20, 3)` (world
/// metres, NaN away, from [`second_dog`]) projected into `cam`, and false detections, under
/// labels that differ per camera and swap over time.
pub fn write_dlc_csv(
    path: &Path,
    cam: &Camera,
    detections: ArrayView3<f32>,
    second: ArrayView3<f32>,
    fps: f64,
    seed: u64,
) -> Result<(), SynthError> {
    let n = detections.len_of(Axis(0));
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xD1C ^ cam_hash(&cam.name));
    let noise = Normal::<f64>::new(0.0, SECOND_DOG_NOISE_PX)
        .map_err(|e| SynthError::Invalid(e.to_string()))?;
    let score = Normal::<f64>::new(0.8, 0.12).map_err(|e| SynthError::Invalid(e.to_string()))?;
    let [w, h] = [cam.size[0] as f64, cam.size[1] as f64];
    let swap_p = (1.0 / (SWAP_EVERY_S * fps)).min(1.0);
    let mut swapped = rng.random_bool(0.5);

    let mut s = String::with_capacity(n * 600);
    let cols = INDIVIDUALS.len() * dog::COUNT;
    let row = |label: &str, cell: &dyn Fn(usize, usize) -> String| {
        let mut l = String::from(label);
        for i in 0..INDIVIDUALS.len() {
            for j in 0..dog::COUNT {
                for k in 0..3 {
                    l.push(',');
                    l.push_str(&cell(i, j * 3 + k));
                }
            }
        }
        l.push('\n');
        l
    };
    s.push_str(&row("scorer", &|_, _| "DLC_ipet_synth".to_string()));
    s.push_str(&row("individuals", &|i, _| INDIVIDUALS[i].to_string()));
    s.push_str(&row("bodyparts", &|_, c| DOG_JOINTS[c / 3].to_string()));
    s.push_str(&row("coords", &|_, c| {
        ["x", "y", "likelihood"][c % 3].to_string()
    }));
    debug_assert_eq!(
        cols * 3,
        s.lines().nth(1).map_or(0, |l| l.split(',').count() - 1)
    );

    for f in 0..n {
        if rng.random_bool(swap_p) {
            swapped = !swapped;
        }
        let mut animals = [NONE; 3];
        let main = if swapped { 1 } else { 0 };
        for j in 0..dog::COUNT {
            animals[main][j] = [
                detections[[f, j, 0]],
                detections[[f, j, 1]],
                detections[[f, j, 2]],
            ];
        }
        for j in 0..dog::COUNT {
            let world = Vector3::new(
                f64::from(second[[f, j, 0]]),
                f64::from(second[[f, j, 1]]),
                f64::from(second[[f, j, 2]]),
            );
            if !world.iter().all(|v| v.is_finite()) {
                continue;
            }
            let Some(q) = cam.project(&world) else {
                continue;
            };
            let (u, v) = (q.x + noise.sample(&mut rng), q.y + noise.sample(&mut rng));
            if u >= 0.0 && v >= 0.0 && u < w && v < h {
                let l = score.sample(&mut rng).clamp(0.05, 1.0);
                animals[1 - main][j] = [u as f32, v as f32, l as f32];
            }
        }
        if rng.random_bool(FALSE_RATE) {
            let (cu, cv) = (rng.random_range(0.0..w), rng.random_range(0.0..h));
            for _ in 0..rng.random_range(2..6) {
                let j = rng.random_range(0..dog::COUNT);
                animals[2][j] = [
                    (cu + rng.random_range(-40.0..40.0)).clamp(0.0, w - 1.0) as f32,
                    (cv + rng.random_range(-40.0..40.0)).clamp(0.0, h - 1.0) as f32,
                    rng.random_range(0.05..0.35),
                ];
            }
        }
        let _ = write!(s, "{f}");
        for a in &animals {
            for v in a {
                if v[0].is_finite() && v[1].is_finite() && v[2] > 0.0 {
                    let _ = write!(s, ",{:.3},{:.3},{:.4}", v[0], v[1], v[2]);
                } else {
                    s.push_str(",,,");
                }
            }
        }
        s.push('\n');
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| SynthError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    ipet_core::fsutil::write_string_atomic(path, &s)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_second_dog_walks_straight_at_its_speed_facing_its_walk() {
        // a dog standing still, facing +x, withers at the origin, nose 0.3 m ahead
        let n = 300;
        let mut kp = Array3::<f32>::zeros((n, dog::COUNT, 3));
        for f in 0..n {
            kp[[f, dog::NOSE, 0]] = 0.3;
            kp[[f, dog::WITHERS, 2]] = 0.5;
        }
        let s = second_dog(kp.view(), 30.0, 5);
        let walk = Walk::draw(5, n);
        let present: Vec<usize> = (0..n).filter(|&f| s[[f, 0, 0]].is_finite()).collect();
        assert_eq!(present.first().copied(), Some(walk.frames.0));
        assert_eq!(present.len(), walk.frames.1 - walk.frames.0);
        let (a, b) = (present[0], present[present.len() - 1]);
        let d = |f: usize, j: usize| Vector3::new(s[[f, j, 0]], s[[f, j, 1]], s[[f, j, 2]]);
        let moved = (d(b, dog::WITHERS) - d(a, dog::WITHERS)).norm();
        let want = walk.speed * (b - a) as f64 / 30.0;
        assert!((f64::from(moved) - want).abs() < 1e-3, "{moved} vs {want}");
        // nose ahead of the withers along the walk, at the dog's scaled length
        let ahead = d(a, dog::NOSE) - d(a, dog::WITHERS);
        let dir = Vector3::new(walk.heading.cos() as f32, walk.heading.sin() as f32, 0.0);
        assert!((ahead.dot(&dir) - 0.3 * walk.scale as f32).abs() < 1e-4);
        // the withers keep their height (scaled)
        assert!((d(a, dog::WITHERS).z - 0.5 * walk.scale as f32).abs() < 1e-4);
    }
}
