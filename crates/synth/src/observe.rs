//! Synthetic 2D detections of one camera: what the paper's detectors (§3.3-3.4: HRNet-W32 dog
//! keypoints, HRNet-WholeBody body and hand keypoints, Mask R-CNN human masks) would report
//! for a known 3D scene.
//!
//! [`observe_camera`] projects the ground-truth dog, SMPL body and MANO hand keypoints of every
//! frame through one calibrated camera (with its lens distortion) and corrupts them like a
//! detector would ([`DetectorModel`]):
//!
//! - **Out of frame.** A point behind the camera or outside the image is undetected.
//! - **Jitter.** Isotropic Gaussian pixel noise, `σ = jitter_px + jitter_rel · d` with `d` the
//!   diagonal of the projected skeleton's bounding box (bigger in the image, bigger errors).
//! - **Correlated error** (dog only). A detector's error on a keypoint persists over frames (the
//!   same appearance gives the same bias): per camera and keypoint a 2D offset
//!   `(corr_px + corr_rel · d) · z(t)`, `z` an AR(1) process per axis with unit variance and
//!   correlation time `corr_frames`; the score does not see it.
//! - **Outliers.** With probability `outlier_rate` a keypoint is displaced 30-200 px.
//! - **Left/right swaps** (dog only). Per symmetric group (eyes, ears, front legs, back legs) a
//!   two-state Markov chain enters "swapped" with probability `swap_rate` per frame and leaves it
//!   after `swap_mean_frames` frames on average (so a swap lasts several frames); a swapped
//!   keypoint is reported at its mirror's position. A leg swaps as a whole (knee, elbow and paw
//!   together).
//! - **Human occlusion** (dog only). A dog keypoint whose camera ray enters a human capsule
//!   before reaching it is occluded; the detector then misses it (`occluded_drop_prob`) or
//!   guesses somewhere 20-120 px off with a medium score.
//! - **Scores** fall with the error: `clamp(score_base − score_slope · min(err/σ, score_err_cap)
//!   + noise)`, so clean points score mostly 0.75-1.0 and gross errors lower, with overlap.
//! - **Human mask.** The human's silhouette (every mask pixel whose centre's camera ray hits a
//!   capsule) at `1/MASK_SCALE` resolution, the Mask R-CNN stand-in the reconstruction uses to
//!   drop dog keypoints in human-occluded regions.
//!
//! Everything is deterministic from the `seed`: each frame and stream (dog, body, hands, swap
//! chain, correlated error) has its own derived random generator, and every keypoint consumes the same number of
//! draws whatever happens to it, so changing one part of the scene does not reshuffle the noise
//! of the rest.

use crate::geom::Capsule;
use ipet_core::{Camera, Skeleton};
use nalgebra::{Vector2, Vector3};
use ndarray::{Array2, Array3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

/// Downsampling factor of the human mask: mask pixel `(r, c)` covers image pixels
/// `[8c, 8c+8) × [8r, 8r+8)`; the mask of a `W × H` image is `ceil(H/8) × ceil(W/8)`.
pub const MASK_SCALE: u32 = 8;

/// Number of dog keypoints (paper Table 7).
pub const DOG_KEYPOINTS: usize = ipet_core::skeleton::dog::COUNT;
/// Number of SMPL body joints.
pub const BODY_JOINTS: usize = ipet_core::skeleton::smpl::COUNT;
/// Number of hand keypoints (two MANO hands, left 0..21 then right 21..42).
pub const HAND_KEYPOINTS: usize = 42;

/// What happened to a dog keypoint detection (`Observation::dog_error_kind`).
pub mod error_kind {
    /// Detected at its true position plus Gaussian jitter and the correlated error.
    pub const CLEAN: u8 = 0;
    /// Detected, displaced by a gross error ([`super::DetectorModel::outlier_rate`]).
    pub const OUTLIER: u8 = 1;
    /// Detected at its left/right mirror's position (a swap episode).
    pub const SWAPPED: u8 = 2;
    /// Occluded by the human; the detector guessed a wrong position.
    pub const OCCLUDED_CORRUPT: u8 = 3;
    /// Occluded by the human; not detected.
    pub const OCCLUDED_DROPPED: u8 = 4;
    /// Behind the camera, outside the image, or not a finite input point; not detected.
    pub const OUT_OF_FRAME: u8 = 5;
}

/// The detector's error model. All rates are per keypoint per frame unless said otherwise;
/// pixel values are in image pixels of the camera's full resolution.
///
/// Values out of range are clamped when used: probabilities to `[0, 1]`, lengths and standard
/// deviations to `>= 0` (a non-finite value counts as 0), and a `(min, max)` range given in the
/// wrong order is swapped.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorModel {
    /// Dog keypoint jitter, constant part of σ (pixels). Default 1.5.
    pub jitter_px: f64,
    /// Dog keypoint jitter, part of σ proportional to the projected dog's bounding-box diagonal
    /// (dimensionless fraction). Default 0.01.
    pub jitter_rel: f64,
    /// Dog keypoint error correlated in time: constant part of its standard deviation per axis
    /// (pixels). Default 1.0.
    pub corr_px: f64,
    /// Correlated error, part of its σ proportional to the projected dog's bounding-box
    /// diagonal (dimensionless fraction). Default 0.005.
    pub corr_rel: f64,
    /// Correlation time of the correlated error (frames): an AR(1) process with coefficient
    /// `exp(−1 / corr_frames)`; 0 makes it white. Default 12 (0.2 s at 60 fps).
    pub corr_frames: f64,
    /// Probability that a visible, unswapped dog keypoint is a gross outlier. Default 0.02.
    pub outlier_rate: f64,
    /// Smallest outlier displacement (pixels), dog, body and hands. Default 30.
    pub outlier_min_px: f64,
    /// Largest outlier displacement (pixels), dog, body and hands. Default 200.
    pub outlier_max_px: f64,
    /// Probability per frame that an unswapped symmetric group (eyes, ears, front legs, back
    /// legs) of the dog enters a left/right swap, per camera. Default 0.005.
    pub swap_rate: f64,
    /// Mean length of a swap episode (frames; geometric, leaving with probability
    /// `1/swap_mean_frames` per frame; values below 1 act as 1). Default 6.
    pub swap_mean_frames: f64,
    /// Mean score of a swapped detection (dimensionless). Default 0.75.
    pub swap_score_mean: f64,
    /// Standard deviation of a swapped detection's score. Default 0.08.
    pub swap_score_sd: f64,
    /// Probability that a human-occluded dog keypoint is not detected at all; otherwise it is
    /// reported with a guessed position. Default 0.5.
    pub occluded_drop_prob: f64,
    /// Smallest error of a guessed occluded keypoint (pixels). Default 20.
    pub occluded_err_min_px: f64,
    /// Largest error of a guessed occluded keypoint (pixels). Default 120.
    pub occluded_err_max_px: f64,
    /// Lowest score of a guessed occluded keypoint (uniform between min and max). Default 0.3.
    pub occluded_score_min: f64,
    /// Highest score of a guessed occluded keypoint. Default 0.7.
    pub occluded_score_max: f64,
    /// Body joint jitter, constant part of σ (pixels). Default 2.0.
    pub body_jitter_px: f64,
    /// Body joint jitter, fraction of the projected body's bounding-box diagonal. Default 0.01.
    pub body_jitter_rel: f64,
    /// Probability that a visible body joint is a gross outlier. Default 0.01.
    pub body_outlier_rate: f64,
    /// Hand keypoint jitter σ (pixels; constant, fingers are small). Default 2.5.
    pub hand_jitter_px: f64,
    /// Probability that a visible hand keypoint is a gross outlier. Default 0.01.
    pub hand_outlier_rate: f64,
    /// A hand whose projected bounding-box diagonal is below this is not detected at all
    /// (pixels). Default 8.
    pub hand_min_size_px: f64,
    /// Score of an error-free detection before noise (dimensionless). Default 0.97.
    pub score_base: f64,
    /// Score lost per σ of pixel error. Default 0.06.
    pub score_slope: f64,
    /// The error term saturates at this many σ (so gross errors still score
    /// `score_base − score_slope · score_err_cap` on average). Default 8.
    pub score_err_cap: f64,
    /// Standard deviation of the score noise of clean detections. Default 0.05.
    pub score_noise: f64,
    /// Standard deviation of the score noise of outliers (detectors are sometimes
    /// overconfident). Default 0.15.
    pub outlier_score_noise: f64,
    /// Lowest score of a reported detection: scores are clamped to `[min_score, 1]`, so a score
    /// of 0 always means "not detected". Default 0.05.
    pub min_score: f64,
    /// A real detector's score distribution: its quantiles at evenly spaced probabilities
    /// (first = minimum, last = maximum, e.g. [`OPENPOSE_SCORE_QUANTILES`]). When set, every
    /// stream's reported scores of a camera are mapped through their own ranks onto it
    /// (`s -> Q(rank(s) / (n - 1))`, linear between quantiles): the ordering — which
    /// detections are worse — is the model's, the distribution the real detector's. `None`
    /// (default): the model's own scores.
    pub score_quantiles: Option<Vec<f64>>,
}

/// Quantiles (0, 5, ..., 100 %) of the scores of real OpenPose BODY_25B detections: the 4,039
/// detections of the tracked person in Pose2Sim's `S00_P00_T01_BalancingTrial` (4 cameras,
/// `tests/data/pose2sim`, imported with `ipet import --format openpose --skeleton body`).
/// Median 0.64 (10th percentile 0.45) where the built-in model's is 0.89 (0.80).
pub const OPENPOSE_SCORE_QUANTILES: [f64; 21] = [
    0.054, 0.361, 0.452, 0.514, 0.560, 0.584, 0.599, 0.613, 0.624, 0.634, 0.642, 0.648, 0.654,
    0.660, 0.665, 0.671, 0.677, 0.686, 0.699, 0.733, 0.852,
];

/// Maps the reported scores of `a` (`(F, J, 3)`, channel 2; 0 = undetected, left alone) onto
/// the distribution with quantiles `q` through their ranks (ties keep their order of
/// appearance).
pub fn map_scores(a: &mut Array3<f32>, q: &[f64]) {
    if q.len() < 2 {
        return;
    }
    let (f, j) = (a.shape()[0], a.shape()[1]);
    let mut idx: Vec<(usize, usize)> = (0..f)
        .flat_map(|t| (0..j).map(move |k| (t, k)))
        .filter(|&(t, k)| a[[t, k, 2]] > 0.0 && a[[t, k, 2]].is_finite())
        .collect();
    let n = idx.len();
    if n == 0 {
        return;
    }
    idx.sort_by(|&(t0, k0), &(t1, k1)| a[[t0, k0, 2]].total_cmp(&a[[t1, k1, 2]]));
    let steps = (q.len() - 1) as f64;
    for (r, &(t, k)) in idx.iter().enumerate() {
        let u = if n > 1 {
            r as f64 / (n - 1) as f64
        } else {
            0.5
        };
        let x = u * steps;
        let i = (x.floor() as usize).min(q.len() - 2);
        let v = q[i] + (x - i as f64) * (q[i + 1] - q[i]);
        // a reported detection keeps a positive score (0 means "not detected")
        a[[t, k, 2]] = v.clamp(1e-3, 1.0) as f32;
    }
}

impl Default for DetectorModel {
    fn default() -> Self {
        Self {
            jitter_px: 1.5,
            jitter_rel: 0.01,
            corr_px: 1.0,
            corr_rel: 0.005,
            corr_frames: 12.0,
            outlier_rate: 0.02,
            outlier_min_px: 30.0,
            outlier_max_px: 200.0,
            swap_rate: 0.005,
            swap_mean_frames: 6.0,
            swap_score_mean: 0.75,
            swap_score_sd: 0.08,
            occluded_drop_prob: 0.5,
            occluded_err_min_px: 20.0,
            occluded_err_max_px: 120.0,
            occluded_score_min: 0.3,
            occluded_score_max: 0.7,
            body_jitter_px: 2.0,
            body_jitter_rel: 0.01,
            body_outlier_rate: 0.01,
            hand_jitter_px: 2.5,
            hand_outlier_rate: 0.01,
            hand_min_size_px: 8.0,
            score_base: 0.97,
            score_slope: 0.06,
            score_err_cap: 8.0,
            score_noise: 0.05,
            outlier_score_noise: 0.15,
            min_score: 0.05,
            score_quantiles: None,
        }
    }
}

fn prob(x: f64) -> f64 {
    if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

fn nonneg(x: f64) -> f64 {
    if x.is_finite() && x > 0.0 {
        x
    } else {
        0.0
    }
}

fn ordered(lo: f64, hi: f64) -> (f64, f64) {
    let (lo, hi) = (nonneg(lo), nonneg(hi));
    (lo.min(hi), lo.max(hi))
}

impl DetectorModel {
    /// The model with every value clamped to its valid range (see the type's documentation).
    fn sanitized(&self) -> Self {
        let (outlier_min_px, outlier_max_px) = ordered(self.outlier_min_px, self.outlier_max_px);
        let (occluded_err_min_px, occluded_err_max_px) =
            ordered(self.occluded_err_min_px, self.occluded_err_max_px);
        let (os0, os1) = (prob(self.occluded_score_min), prob(self.occluded_score_max));
        Self {
            jitter_px: nonneg(self.jitter_px),
            jitter_rel: nonneg(self.jitter_rel),
            corr_px: nonneg(self.corr_px),
            corr_rel: nonneg(self.corr_rel),
            corr_frames: nonneg(self.corr_frames),
            outlier_rate: prob(self.outlier_rate),
            outlier_min_px,
            outlier_max_px,
            swap_rate: prob(self.swap_rate),
            swap_mean_frames: nonneg(self.swap_mean_frames).max(1.0),
            swap_score_mean: prob(self.swap_score_mean),
            swap_score_sd: nonneg(self.swap_score_sd),
            occluded_drop_prob: prob(self.occluded_drop_prob),
            occluded_err_min_px,
            occluded_err_max_px,
            occluded_score_min: os0.min(os1),
            occluded_score_max: os0.max(os1),
            body_jitter_px: nonneg(self.body_jitter_px),
            body_jitter_rel: nonneg(self.body_jitter_rel),
            body_outlier_rate: prob(self.body_outlier_rate),
            hand_jitter_px: nonneg(self.hand_jitter_px),
            hand_outlier_rate: prob(self.hand_outlier_rate),
            hand_min_size_px: nonneg(self.hand_min_size_px),
            score_base: prob(self.score_base),
            score_slope: nonneg(self.score_slope),
            score_err_cap: nonneg(self.score_err_cap),
            score_noise: nonneg(self.score_noise),
            outlier_score_noise: nonneg(self.outlier_score_noise),
            min_score: prob(self.min_score),
            score_quantiles: self.score_quantiles.as_ref().and_then(|q| {
                let mut q: Vec<f64> = q.iter().copied().filter(|v| v.is_finite()).collect();
                q.sort_by(f64::total_cmp);
                (q.len() >= 2).then_some(q)
            }),
        }
    }

    /// Score of a detection `err` pixels off when the jitter is `sigma`, with standard-normal
    /// draw `n` scaled by `noise_sd`. Errors are measured in units of `max(σ, 0.5 px)`.
    fn score(&self, err: f64, sigma: f64, noise_sd: f64, n: f64) -> f64 {
        let z = (err / sigma.max(0.5)).min(self.score_err_cap);
        self.clamp_score(self.score_base - self.score_slope * z + noise_sd * n)
    }

    fn clamp_score(&self, s: f64) -> f64 {
        if s.is_finite() {
            s.clamp(self.min_score, 1.0)
        } else {
            self.min_score
        }
    }
}

/// What one camera sees of one session. `F` is the number of frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Dog detections `(F, 20, 3)`: `x, y` (pixels), score in `[0, 1]`; `x = y = NaN` and score
    /// 0 where undetected.
    pub dog: Array3<f32>,
    /// Body detections `(F, 24, 3)`, same layout.
    pub body: Array3<f32>,
    /// Hand detections `(F, 42, 3)`, same layout (left hand 0..21, right 21..42).
    pub hands: Array3<f32>,
    /// Human mask `(F, ceil(H/8), ceil(W/8))`, 1 = human pixel (see [`MASK_SCALE`]).
    pub mask: Array3<u8>,
    /// Noise-free projection of the dog keypoints `(F, 20, 2)` (pixels, distortion applied;
    /// also slightly outside the image), NaN behind the camera or beyond the lens's field of
    /// view (where the distortion polynomial would fold the point back into the image).
    pub dog_projected: Array3<f32>,
    /// Camera-frame depth `z` of each dog keypoint `(F, 20)` (world units; negative behind the
    /// camera, NaN for a non-finite input point).
    pub dog_depth: Array2<f32>,
    /// `(F, 20)`: 1 where a human capsule is in front of the keypoint on its camera ray.
    pub dog_occluded: Array2<u8>,
    /// `(F, 20)`: what happened to each dog detection, one of [`error_kind`].
    pub dog_error_kind: Array2<u8>,
}

/// Summary fractions of one camera's [`Observation`] (0 for an empty observation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraStats {
    /// Fraction of dog keypoint-frames detected (score > 0).
    pub dog_visible: f64,
    /// Fraction of dog keypoint-frames occluded by the human.
    pub dog_occluded: f64,
    /// Fraction of body joint-frames detected.
    pub body_visible: f64,
    /// Fraction of hand keypoint-frames detected.
    pub hands_visible: f64,
}

fn detected_fraction(a: &Array3<f32>) -> f64 {
    let n = a.len() / 3;
    if n == 0 {
        return 0.0;
    }
    let hits = a
        .outer_iter()
        .map(|f| f.outer_iter().filter(|p| p[2] > 0.0).count())
        .sum::<usize>();
    hits as f64 / n as f64
}

impl Observation {
    /// Detected and occluded fractions.
    pub fn stats(&self) -> CameraStats {
        let n_occ = self.dog_occluded.len();
        CameraStats {
            dog_visible: detected_fraction(&self.dog),
            dog_occluded: if n_occ == 0 {
                0.0
            } else {
                self.dog_occluded.iter().filter(|&&o| o != 0).count() as f64 / n_occ as f64
            },
            body_visible: detected_fraction(&self.body),
            hands_visible: detected_fraction(&self.hands),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Random streams.

const STREAM_DOG: u64 = 1;
const STREAM_SWAP: u64 = 2;
const STREAM_BODY: u64 = 3;
const STREAM_HANDS: u64 = 4;
const STREAM_CORR: u64 = 5;

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of one stream and frame.
fn stream_rng(seed: u64, stream: u64, frame: u64) -> ChaCha8Rng {
    let h = splitmix64(splitmix64(splitmix64(seed) ^ stream) ^ frame);
    ChaCha8Rng::seed_from_u64(h)
}

/// The draws of one keypoint in one frame (always all of them, whatever is used).
struct Draws {
    /// Jitter, standard normal.
    n: Vector2<f64>,
    /// Event uniforms: outlier, occlusion drop.
    u_outlier: f64,
    u_drop: f64,
    /// Direction (radians) and magnitude uniform of a gross displacement.
    angle: f64,
    u_mag: f64,
    /// Score noise (standard normal) and uniform.
    n_score: f64,
    u_score: f64,
}

impl Draws {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let nx: f64 = rng.sample(StandardNormal);
        let ny: f64 = rng.sample(StandardNormal);
        Self {
            n: Vector2::new(nx, ny),
            u_outlier: rng.random(),
            u_drop: rng.random(),
            angle: rng.random::<f64>() * std::f64::consts::TAU,
            u_mag: rng.random(),
            n_score: rng.sample(StandardNormal),
            u_score: rng.random(),
        }
    }

    /// A displacement of length uniform in `[lo, hi]` in a uniform direction.
    fn displacement(&self, lo: f64, hi: f64) -> Vector2<f64> {
        let m = lo + (hi - lo) * self.u_mag;
        Vector2::new(self.angle.cos(), self.angle.sin()) * m
    }
}

// ---------------------------------------------------------------------------------------------
// Geometry helpers.

/// Point `j` of frame `f`, if present and finite.
fn read_point(a: &Array3<f32>, f: usize, j: usize) -> Option<Vector3<f64>> {
    let x = *a.get([f, j, 0])?;
    let y = *a.get([f, j, 1])?;
    let z = *a.get([f, j, 2])?;
    (x.is_finite() && y.is_finite() && z.is_finite())
        .then(|| Vector3::new(x as f64, y as f64, z as f64))
}

/// Diagonal of the bounding box of the points (0 for fewer than one point).
fn bbox_diag<'a>(pts: impl Iterator<Item = &'a Vector2<f64>>) -> f64 {
    let mut lo = Vector2::repeat(f64::INFINITY);
    let mut hi = Vector2::repeat(f64::NEG_INFINITY);
    let mut any = false;
    for p in pts {
        lo = lo.inf(p);
        hi = hi.sup(p);
        any = true;
    }
    if any {
        (hi - lo).norm()
    } else {
        0.0
    }
}

/// True if a capsule (camera frame) is entered by the ray from the camera centre before the
/// ray reaches the camera-frame point `xc`.
fn occluded(caps_cam: &[Capsule], xc: &Vector3<f64>) -> bool {
    let dist = xc.norm();
    if !(dist > 0.0 && dist.is_finite()) {
        return false;
    }
    let d = xc / dist;
    let o = Vector3::zeros();
    caps_cam
        .iter()
        .any(|c| c.ray_hit(&o, &d).is_some_and(|s| s < dist))
}

fn clip_to_image(p: Vector2<f64>, size: [u32; 2]) -> Vector2<f64> {
    let wmax = (size[0] as f64 - 1.0).max(0.0);
    let hmax = (size[1] as f64 - 1.0).max(0.0);
    Vector2::new(p.x.clamp(0.0, wmax), p.y.clamp(0.0, hmax))
}

fn capsule_to_camera(camera: &Camera, c: &Capsule) -> Capsule {
    Capsule::new(camera.to_camera(&c.a), camera.to_camera(&c.b), c.radius)
}

// ---------------------------------------------------------------------------------------------
// Human mask.

/// Capsules nearer than this to the camera plane (world units) get a full-image bounding box.
const NEAR_PLANE: f64 = 1e-3;
/// Samples per edge when mapping a normalised rectangle through the distortion.
const EDGE_SAMPLES: usize = 16;

/// The mask pixel grid of one camera: the unit camera-frame ray through each mask pixel's
/// centre, and the normalised field of view.
struct MaskGrid<'a> {
    camera: &'a Camera,
    rows: usize,
    cols: usize,
    /// Row-major, `None` where undistortion failed.
    rays: Vec<Option<Vector3<f64>>>,
    /// Bounding box `[xmin, xmax, ymin, ymax]` of the image in undistorted normalised
    /// coordinates (slightly enlarged).
    fov: [f64; 4],
}

/// Centre (pixels) of the part of the image covered by mask cell `i` along an axis of `n` pixels.
fn cell_centre(i: usize, n: u32) -> f64 {
    let s = MASK_SCALE as usize;
    let lo = (i * s) as f64 - 0.5;
    let hi = ((i + 1) * s).min(n as usize) as f64 - 0.5;
    0.5 * (lo + hi)
}

impl<'a> MaskGrid<'a> {
    fn new(camera: &'a Camera) -> Self {
        let [w, h] = camera.size;
        let s = MASK_SCALE;
        let (rows, cols) = (h.div_ceil(s) as usize, w.div_ceil(s) as usize);
        let mut rays = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            let v = cell_centre(r, h);
            for c in 0..cols {
                let u = cell_centre(c, w);
                rays.push(
                    camera
                        .undistort_pixel(Vector2::new(u, v))
                        .map(|n| Vector3::new(n.x, n.y, 1.0).normalize()),
                );
            }
        }
        // Normalised field of view from the undistorted image border.
        let mut fov = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let (wf, hf) = (w as f64 - 0.5, h as f64 - 0.5);
        let mut border = Vec::new();
        let step = s as usize;
        for u in (0..=w as usize)
            .step_by(step)
            .map(|u| (u as f64 - 0.5).min(wf))
            .chain([wf])
        {
            border.push(Vector2::new(u, -0.5));
            border.push(Vector2::new(u, hf));
        }
        for v in (0..=h as usize)
            .step_by(step)
            .map(|v| (v as f64 - 0.5).min(hf))
            .chain([hf])
        {
            border.push(Vector2::new(-0.5, v));
            border.push(Vector2::new(wf, v));
        }
        for p in border {
            if let Some(n) = camera.undistort_pixel(p) {
                fov = [
                    fov[0].min(n.x),
                    fov[1].max(n.x),
                    fov[2].min(n.y),
                    fov[3].max(n.y),
                ];
            }
        }
        if fov[0] <= fov[1] && fov[2] <= fov[3] {
            let (mx, my) = (0.02 * (fov[1] - fov[0]), 0.02 * (fov[3] - fov[2]));
            fov = [fov[0] - mx, fov[1] + mx, fov[2] - my, fov[3] + my];
        }
        Self {
            camera,
            rows,
            cols,
            rays,
            fov,
        }
    }

    /// Project a world point, `None` behind the camera or outside the (slightly enlarged)
    /// field of view, where the distortion polynomial may fold far-away points back into the
    /// image.
    fn project(&self, camera: &Camera, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        let c = camera.to_camera(x);
        if c.z.is_nan() || c.z <= 0.0 {
            return None;
        }
        let (nx, ny) = (c.x / c.z, c.y / c.z);
        let inside =
            nx >= self.fov[0] && nx <= self.fov[1] && ny >= self.fov[2] && ny <= self.fov[3];
        camera
            .project(x)
            .filter(|p| inside && p.x.is_finite() && p.y.is_finite())
    }

    /// Distorted pixel of an undistorted normalised point.
    fn to_pixel(&self, n: Vector2<f64>) -> Vector2<f64> {
        let d = self.camera.distort_normalized(n);
        let k = &self.camera.k;
        Vector2::new(
            k[(0, 0)] * d.x + k[(0, 1)] * d.y + k[(0, 2)],
            k[(1, 1)] * d.y + k[(1, 2)],
        )
    }

    /// Inclusive mask-cell ranges `(r0, r1, c0, c1)` that can contain the silhouette of a
    /// camera-frame capsule, or `None` if it cannot be seen.
    fn cell_bbox(&self, cap: &Capsule) -> Option<(usize, usize, usize, usize)> {
        if self.rows == 0 || self.cols == 0 || cap.radius.is_nan() || cap.radius <= 0.0 {
            return None;
        }
        let r = Vector3::repeat(cap.radius);
        let lo = cap.a.inf(&cap.b) - r;
        let hi = cap.a.sup(&cap.b) + r;
        if !(lo.iter().chain(hi.iter()).all(|v| v.is_finite())) || hi.z <= 0.0 {
            return None;
        }
        let full = Some((0, self.rows - 1, 0, self.cols - 1));
        if lo.z <= NEAR_PLANE {
            return full;
        }
        // Pinhole image of the camera-frame box: x/z and y/z are extreme at its corners.
        let x0 = (lo.x / lo.z).min(lo.x / hi.z).max(self.fov[0]);
        let x1 = (hi.x / lo.z).max(hi.x / hi.z).min(self.fov[1]);
        let y0 = (lo.y / lo.z).min(lo.y / hi.z).max(self.fov[2]);
        let y1 = (hi.y / lo.z).max(hi.y / hi.z).min(self.fov[3]);
        if !(x0 <= x1 && y0 <= y1) {
            return None;
        }
        let mut plo = Vector2::repeat(f64::INFINITY);
        let mut phi = Vector2::repeat(f64::NEG_INFINITY);
        for i in 0..=EDGE_SAMPLES {
            let t = i as f64 / EDGE_SAMPLES as f64;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            for n in [
                Vector2::new(x, y0),
                Vector2::new(x, y1),
                Vector2::new(x0, y),
                Vector2::new(x1, y),
            ] {
                let p = self.to_pixel(n);
                plo = plo.inf(&p);
                phi = phi.sup(&p);
            }
        }
        if !(plo.iter().chain(phi.iter()).all(|v| v.is_finite())) {
            return full;
        }
        let s = MASK_SCALE as f64;
        // Cell index of a pixel coordinate, one cell of margin, clamped to the grid.
        let cell = |p: f64, n: usize, margin: f64| -> usize {
            (((p + 0.5) / s).floor() + margin).clamp(0.0, (n - 1) as f64) as usize
        };
        Some((
            cell(plo.y, self.rows, -1.0),
            cell(phi.y, self.rows, 1.0),
            cell(plo.x, self.cols, -1.0),
            cell(phi.x, self.cols, 1.0),
        ))
    }

    /// Rasterise the silhouettes of camera-frame capsules into one frame's mask (row-major,
    /// `rows × cols`), testing only each capsule's bounding box.
    fn rasterize(&self, caps_cam: &[Capsule], out: &mut [u8]) {
        let o = Vector3::zeros();
        for cap in caps_cam {
            let Some((r0, r1, c0, c1)) = self.cell_bbox(cap) else {
                continue;
            };
            for r in r0..=r1 {
                let row = r * self.cols;
                for c in c0..=c1 {
                    let i = row + c;
                    if out[i] != 0 {
                        continue;
                    }
                    if let Some(d) = &self.rays[i] {
                        if cap.ray_hit(&o, d).is_some() {
                            out[i] = 1;
                        }
                    }
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Detection.

/// Left/right groups of the dog that swap together: pairs whose left joint names share the
/// part before the last `_` segment (`L_F_Knee`, `L_F_Elbow`, `L_F_Paw` → the front legs), or
/// the whole name (`L_Eye`).
fn swap_groups(sk: &Skeleton) -> Vec<Vec<(usize, usize)>> {
    let mut keys: Vec<String> = Vec::new();
    let mut groups: Vec<Vec<(usize, usize)>> = Vec::new();
    for &(l, r) in &sk.symmetric_pairs {
        let name = sk.joints.get(l).map(String::as_str).unwrap_or("");
        let key = match name.rsplit_once('_') {
            Some((head, _)) if head.contains('_') => head.to_string(),
            _ => name.to_string(),
        };
        match keys.iter().position(|k| *k == key) {
            Some(g) => groups[g].push((l, r)),
            None => {
                keys.push(key);
                groups.push(vec![(l, r)]);
            }
        }
    }
    groups
}

fn write_det(a: &mut Array3<f32>, f: usize, j: usize, p: Vector2<f64>, score: f64) {
    a[[f, j, 0]] = p.x as f32;
    a[[f, j, 1]] = p.y as f32;
    a[[f, j, 2]] = score as f32;
}

fn undetected(n_frames: usize, n: usize) -> Array3<f32> {
    Array3::from_shape_fn(
        (n_frames, n, 3),
        |(_, _, k)| if k == 2 { 0.0 } else { f32::NAN },
    )
}

/// A jittered detection of a visible point with an outlier chance (body and hands).
fn detect_simple(
    m: &DetectorModel,
    truth: Vector2<f64>,
    sigma: f64,
    outlier_rate: f64,
    dr: &Draws,
    size: [u32; 2],
) -> (Vector2<f64>, f64) {
    let mut p = truth + dr.n * sigma;
    let outlier = dr.u_outlier < outlier_rate;
    if outlier {
        p += dr.displacement(m.outlier_min_px, m.outlier_max_px);
    }
    let p = clip_to_image(p, size);
    let noise = if outlier {
        m.outlier_score_noise
    } else {
        m.score_noise
    };
    (p, m.score((p - truth).norm(), sigma, noise, dr.n_score))
}

/// A point's projection if in front of the camera and inside the field of view, and the same
/// if also inside the image.
type Projected = (Option<Vector2<f64>>, Option<Vector2<f64>>);

/// Project a skeleton's points of frame `f`: `(projection if in front of the camera and inside
/// the lens's field of view, in-image projection)`.
fn project_frame(
    camera: &Camera,
    grid: &MaskGrid<'_>,
    a: &Array3<f32>,
    f: usize,
    n: usize,
) -> Vec<Projected> {
    (0..n)
        .map(|j| {
            let proj = read_point(a, f, j).and_then(|x| grid.project(camera, &x));
            (proj, proj.filter(|p| camera.in_image(p)))
        })
        .collect()
}

/// Simulate one camera's detections of a session.
///
/// - `dog`: `(F, 20, 3)` world dog keypoints (metres, z up); `body`: `(F, 24, 3)` SMPL joints;
///   `hands`: `(F, 42, 3)` MANO keypoints (left 0..21, right 21..42). `F` is taken from `dog`;
///   a point missing from `body` or `hands` (shorter arrays) or not finite is undetected.
/// - `capsules(f)`: the human body's occlusion capsules (world) at frame `f`; called once per
///   frame, in frame order.
/// - `seed`: every random draw derives from it (use a different one per camera).
pub fn observe_camera(
    camera: &Camera,
    dog: &Array3<f32>,
    body: &Array3<f32>,
    hands: &Array3<f32>,
    capsules: &dyn Fn(usize) -> Vec<Capsule>,
    model: &DetectorModel,
    seed: u64,
) -> Observation {
    let m = model.sanitized();
    let n_frames = dog.shape()[0];
    let size = camera.size;
    let grid = MaskGrid::new(camera);

    let skeleton = Skeleton::dog();
    let mirror = skeleton.mirror_map();
    let groups = swap_groups(&skeleton);
    let mut group_of = vec![None; DOG_KEYPOINTS];
    for (g, pairs) in groups.iter().enumerate() {
        for &(l, r) in pairs {
            for j in [l, r] {
                if let Some(slot) = group_of.get_mut(j) {
                    *slot = Some(g);
                }
            }
        }
    }
    let exit_prob = 1.0 / m.swap_mean_frames;
    let mut swapped = vec![false; groups.len()];
    let mut swap_rng = stream_rng(seed, STREAM_SWAP, 0);
    // The correlated error: one unit-variance AR(1) state per keypoint and axis, two draws per
    // keypoint every frame, started stationary.
    let mut corr_rng = stream_rng(seed, STREAM_CORR, 0);
    let corr_a = if m.corr_frames > 0.0 {
        (-1.0 / m.corr_frames).exp()
    } else {
        0.0
    };
    let corr_b = (1.0 - corr_a * corr_a).sqrt();
    let mut corr: Vec<Vector2<f64>> = (0..DOG_KEYPOINTS)
        .map(|_| {
            Vector2::new(
                corr_rng.sample(StandardNormal),
                corr_rng.sample(StandardNormal),
            )
        })
        .collect();

    let mut out_dog = undetected(n_frames, DOG_KEYPOINTS);
    let mut out_body = undetected(n_frames, BODY_JOINTS);
    let mut out_hands = undetected(n_frames, HAND_KEYPOINTS);
    let mut dog_projected = Array3::from_elem((n_frames, DOG_KEYPOINTS, 2), f32::NAN);
    let mut dog_depth = Array2::from_elem((n_frames, DOG_KEYPOINTS), f32::NAN);
    let mut dog_occluded = Array2::zeros((n_frames, DOG_KEYPOINTS));
    let mut dog_error_kind = Array2::from_elem((n_frames, DOG_KEYPOINTS), error_kind::OUT_OF_FRAME);
    let mut caps_all: Vec<Vec<Capsule>> = Vec::with_capacity(n_frames);

    for f in 0..n_frames {
        let caps: Vec<Capsule> = capsules(f)
            .iter()
            .map(|c| capsule_to_camera(camera, c))
            .collect();

        // Swap chains advance every frame, one draw per group.
        for st in swapped.iter_mut() {
            let u: f64 = swap_rng.random();
            *st = if *st { u >= exit_prob } else { u < m.swap_rate };
        }

        // ---- Dog.
        if f > 0 {
            for c in corr.iter_mut() {
                let n = Vector2::new(
                    corr_rng.sample(StandardNormal),
                    corr_rng.sample(StandardNormal),
                );
                *c = *c * corr_a + n * corr_b;
            }
        }
        let mut rng = stream_rng(seed, STREAM_DOG, f as u64);
        let proj = project_frame(camera, &grid, dog, f, DOG_KEYPOINTS);
        let mut occ = [false; DOG_KEYPOINTS];
        for j in 0..DOG_KEYPOINTS {
            if let Some(x) = read_point(dog, f, j) {
                let xc = camera.to_camera(&x);
                dog_depth[[f, j]] = xc.z as f32;
                occ[j] = xc.z > 0.0 && occluded(&caps, &xc);
                dog_occluded[[f, j]] = u8::from(occ[j]);
            }
            if let Some(p) = proj[j].0 {
                dog_projected[[f, j, 0]] = p.x as f32;
                dog_projected[[f, j, 1]] = p.y as f32;
            }
        }
        let diag = bbox_diag(proj.iter().filter_map(|p| p.1.as_ref()));
        let sigma = m.jitter_px + m.jitter_rel * diag;
        let corr_sigma = m.corr_px + m.corr_rel * diag;
        for j in 0..DOG_KEYPOINTS {
            let dr = Draws::new(&mut rng);
            let Some(truth) = proj[j].1 else {
                dog_error_kind[[f, j]] = error_kind::OUT_OF_FRAME;
                continue;
            };
            if occ[j] {
                if dr.u_drop < m.occluded_drop_prob {
                    dog_error_kind[[f, j]] = error_kind::OCCLUDED_DROPPED;
                } else {
                    let p = clip_to_image(
                        truth + dr.displacement(m.occluded_err_min_px, m.occluded_err_max_px),
                        size,
                    );
                    let s = m.occluded_score_min
                        + (m.occluded_score_max - m.occluded_score_min) * dr.u_score;
                    write_det(&mut out_dog, f, j, p, m.clamp_score(s));
                    dog_error_kind[[f, j]] = error_kind::OCCLUDED_CORRUPT;
                }
                continue;
            }
            let partner = mirror[j];
            let swap_to = group_of[j]
                .filter(|&g| swapped[g] && partner != j && !occ[partner])
                .and_then(|_| proj[partner].1);
            let off = corr[j] * corr_sigma;
            if let Some(other) = swap_to {
                let p = clip_to_image(other + off + dr.n * sigma, size);
                let s = m.swap_score_mean + m.swap_score_sd * dr.n_score;
                write_det(&mut out_dog, f, j, p, m.clamp_score(s));
                dog_error_kind[[f, j]] = error_kind::SWAPPED;
                continue;
            }
            let (p, s) = detect_simple(&m, truth + off, sigma, m.outlier_rate, &dr, size);
            write_det(&mut out_dog, f, j, p, s);
            dog_error_kind[[f, j]] = if dr.u_outlier < m.outlier_rate {
                error_kind::OUTLIER
            } else {
                error_kind::CLEAN
            };
        }

        // ---- Body.
        let mut rng = stream_rng(seed, STREAM_BODY, f as u64);
        let proj = project_frame(camera, &grid, body, f, BODY_JOINTS);
        let sigma = m.body_jitter_px
            + m.body_jitter_rel * bbox_diag(proj.iter().filter_map(|p| p.1.as_ref()));
        for (j, pj) in proj.iter().enumerate() {
            let dr = Draws::new(&mut rng);
            if let Some(truth) = pj.1 {
                let (p, s) = detect_simple(&m, truth, sigma, m.body_outlier_rate, &dr, size);
                write_det(&mut out_body, f, j, p, s);
            }
        }

        // ---- Hands.
        let mut rng = stream_rng(seed, STREAM_HANDS, f as u64);
        let proj = project_frame(camera, &grid, hands, f, HAND_KEYPOINTS);
        let half = HAND_KEYPOINTS / 2;
        let big_enough: Vec<bool> = proj
            .chunks(half)
            .map(|h| bbox_diag(h.iter().filter_map(|p| p.0.as_ref())) >= m.hand_min_size_px)
            .collect();
        for (j, pj) in proj.iter().enumerate() {
            let dr = Draws::new(&mut rng);
            if let (Some(truth), true) = (pj.1, big_enough[j / half]) {
                let (p, s) =
                    detect_simple(&m, truth, m.hand_jitter_px, m.hand_outlier_rate, &dr, size);
                write_det(&mut out_hands, f, j, p, s);
            }
        }

        caps_all.push(caps);
    }

    // ---- Human masks (no randomness; frames in parallel).
    let cells = grid.rows * grid.cols;
    let mut mask_data = vec![0u8; n_frames * cells];
    if cells > 0 {
        mask_data
            .par_chunks_mut(cells)
            .zip(caps_all.par_iter())
            .for_each(|(out, caps)| grid.rasterize(caps, out));
    }
    let mask = Array3::from_shape_vec((n_frames, grid.rows, grid.cols), mask_data)
        .unwrap_or_else(|_| Array3::zeros((n_frames, grid.rows, grid.cols)));

    if let Some(q) = &m.score_quantiles {
        for a in [&mut out_dog, &mut out_body, &mut out_hands] {
            map_scores(a, q);
        }
    }
    Observation {
        dog: out_dog,
        body: out_body,
        hands: out_hands,
        mask,
        dog_projected,
        dog_depth,
        dog_occluded,
        dog_error_kind,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn score_mapping_keeps_the_order_and_takes_the_target_distribution() {
        // 5 detections with scores 0.9, 0.5, 0.7, 0.95, 0.6 and one undetected (0)
        let mut a = Array3::<f32>::zeros((6, 1, 3));
        for (t, v) in [0.9f32, 0.5, 0.7, 0.95, 0.6, 0.0].iter().enumerate() {
            a[[t, 0, 2]] = *v;
        }
        map_scores(&mut a, &[0.1, 0.3, 0.5]);
        let got: Vec<f32> = (0..6).map(|t| a[[t, 0, 2]]).collect();
        // ranks 3, 0, 2, 4, 1 of 5 -> u = r / 4 -> Q(u) on (0.1, 0.3, 0.5)
        let want = [0.4f32, 0.1, 0.3, 0.5, 0.2, 0.0];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{got:?}");
        }
    }
    use nalgebra::Matrix3;
    use rand::Rng;

    fn gopro_at(center: Vector3<f64>, target: Vector3<f64>) -> Camera {
        Camera::look_at(
            "cam01",
            [1920, 1080],
            Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1150.0, 539.5, 0.0, 0.0, 1.0),
            [-0.12, 0.05, 0.0008, -0.0005, -0.01],
            center,
            target,
            Vector3::z(),
        )
    }

    /// Side view of the dog from 2.2 m.
    fn camera() -> Camera {
        gopro_at(Vector3::new(0.0, -2.2, 0.45), Vector3::new(0.0, 0.0, 0.35))
    }

    /// A standing dog (x forward, y left, z up), Table 7 order.
    const DOG: [[f64; 3]; 20] = [
        [0.42, 0.04, 0.55],
        [0.42, -0.04, 0.55],
        [0.36, 0.06, 0.60],
        [0.36, -0.06, 0.60],
        [0.50, 0.0, 0.50],
        [0.35, 0.0, 0.42],
        [-0.35, 0.0, 0.45],
        [0.22, 0.0, 0.50],
        [0.22, 0.08, 0.20],
        [0.22, -0.08, 0.20],
        [-0.30, 0.08, 0.22],
        [-0.30, -0.08, 0.22],
        [0.22, 0.08, 0.32],
        [0.22, -0.08, 0.32],
        [-0.28, 0.08, 0.35],
        [-0.28, -0.08, 0.35],
        [0.22, 0.08, 0.02],
        [0.22, -0.08, 0.02],
        [-0.30, 0.08, 0.02],
        [-0.30, -0.08, 0.02],
    ];

    fn repeat(points: &[[f64; 3]], n_frames: usize) -> Array3<f32> {
        Array3::from_shape_fn((n_frames, points.len(), 3), |(_, j, k)| points[j][k] as f32)
    }

    fn dog(n_frames: usize) -> Array3<f32> {
        repeat(&DOG, n_frames)
    }

    /// A (crouching) human's 24 joints near `(x, y)`, in view, and two open hands.
    fn human_points(x: f64, y: f64, hand_spread: f64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let body = (0..BODY_JOINTS)
            .map(|j| {
                [
                    x + 0.2 * ((j % 3) as f64 - 1.0),
                    y,
                    0.1 + 0.7 * j as f64 / BODY_JOINTS as f64,
                ]
            })
            .collect();
        let hands = (0..HAND_KEYPOINTS)
            .map(|j| {
                let side = if j < 21 { -0.3 } else { 0.3 };
                let k = (j % 21) as f64;
                [
                    x + side + hand_spread * (k / 20.0 - 0.5),
                    y,
                    0.6 + hand_spread * ((k * 0.37).sin()),
                ]
            })
            .collect();
        (body, hands)
    }

    fn no_capsules(_: usize) -> Vec<Capsule> {
        Vec::new()
    }

    /// A vertical "human" between the camera and the dog's front half.
    fn occluder(_: usize) -> Vec<Capsule> {
        vec![Capsule::new(
            Vector3::new(0.12, -1.0, 0.0),
            Vector3::new(0.12, -1.0, 1.7),
            0.08,
        )]
    }

    fn run(
        n_frames: usize,
        caps: &dyn Fn(usize) -> Vec<Capsule>,
        model: &DetectorModel,
        seed: u64,
    ) -> Observation {
        let (b, h) = human_points(0.12, -0.5, 0.15);
        observe_camera(
            &camera(),
            &dog(n_frames),
            &repeat(&b, n_frames),
            &repeat(&h, n_frames),
            caps,
            model,
            seed,
        )
    }

    fn projected(o: &Observation, f: usize, j: usize) -> Vector2<f64> {
        Vector2::new(
            o.dog_projected[[f, j, 0]] as f64,
            o.dog_projected[[f, j, 1]] as f64,
        )
    }

    fn detected(a: &Array3<f32>, f: usize, j: usize) -> Option<(Vector2<f64>, f64)> {
        let s = a[[f, j, 2]] as f64;
        (s > 0.0).then(|| (Vector2::new(a[[f, j, 0]] as f64, a[[f, j, 1]] as f64), s))
    }

    fn dog_sigma(o: &Observation, m: &DetectorModel, f: usize) -> f64 {
        let cam = camera();
        let pts: Vec<Vector2<f64>> = (0..DOG_KEYPOINTS)
            .map(|j| projected(o, f, j))
            .filter(|p| cam.in_image(p))
            .collect();
        m.jitter_px + m.jitter_rel * bbox_diag(pts.iter())
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len() as f64
    }

    fn in_mask_with_slack(mask: &Array3<u8>, f: usize, p: &Vector2<f64>) -> bool {
        let s = MASK_SCALE as f64;
        let (r, c) = (
            ((p.y + 0.5) / s).floor() as i64,
            ((p.x + 0.5) / s).floor() as i64,
        );
        let (rows, cols) = (mask.shape()[1] as i64, mask.shape()[2] as i64);
        (-1..=1).any(|dr| {
            (-1..=1).any(|dc| {
                let (rr, cc) = (r + dr, c + dc);
                rr >= 0
                    && cc >= 0
                    && rr < rows
                    && cc < cols
                    && mask[[f, rr as usize, cc as usize]] != 0
            })
        })
    }

    /// First capsule hit on the world ray from the camera centre to `x`, and the distance to `x`.
    fn world_hit(cam: &Camera, caps: &[Capsule], x: &Vector3<f64>) -> (Option<f64>, f64) {
        let o = cam.center();
        let dist = (x - o).norm();
        let d = (x - o) / dist;
        let hit = caps
            .iter()
            .filter_map(|c| c.ray_hit(&o, &d))
            .min_by(f64::total_cmp);
        (hit, dist)
    }

    /// The default detector without swaps and without the correlated error.
    fn no_swaps() -> DetectorModel {
        DetectorModel {
            corr_px: 0.0,
            corr_rel: 0.0,
            swap_rate: 0.0,
            ..DetectorModel::default()
        }
    }

    #[test]
    fn observe_correlated_error_persists_over_frames() {
        // Only the correlated error: no jitter, outliers or swaps.
        let m = DetectorModel {
            jitter_px: 0.0,
            jitter_rel: 0.0,
            outlier_rate: 0.0,
            swap_rate: 0.0,
            ..DetectorModel::default()
        };
        let n = 3000;
        let o = run(n, &no_capsules, &m, 17);
        let cam = camera();
        let mut e: Vec<Vec<Vector2<f64>>> = vec![Vec::new(); DOG_KEYPOINTS];
        let mut sig = Vec::new();
        for f in 0..n {
            let pts: Vec<Vector2<f64>> = (0..DOG_KEYPOINTS)
                .map(|j| projected(&o, f, j))
                .filter(|p| cam.in_image(p))
                .collect();
            sig.push(m.corr_px + m.corr_rel * bbox_diag(pts.iter()));
            for (j, ej) in e.iter_mut().enumerate() {
                let (p, _) = detected(&o.dog, f, j).unwrap_or((Vector2::repeat(f64::NAN), 0.0));
                ej.push((p - projected(&o, f, j)) / sig[f]);
            }
        }
        let (mut var, mut c1, mut c12, mut k) = (0.0, 0.0, 0.0, 0usize);
        for ej in &e {
            for f in 12..n {
                var += ej[f].norm_squared() / 2.0;
                c1 += ej[f].dot(&ej[f - 1]) / 2.0;
                c12 += ej[f].dot(&ej[f - 12]) / 2.0;
                k += 1;
            }
        }
        let (r1, r12) = (c1 / var, c12 / var);
        let var = var / k as f64;
        eprintln!(
            "correlated error: variance {var:.3} σ², lag-1 correlation {r1:.3}, lag-12 {r12:.3}"
        );
        // Unit variance per axis, AR(1) correlations exp(-1/12) = 0.92 and exp(-1) = 0.37.
        assert!((var - 1.0).abs() < 0.15, "{var}");
        assert!((r1 - (-1.0f64 / 12.0).exp()).abs() < 0.03, "{r1}");
        assert!((r12 - (-1.0f64).exp()).abs() < 0.1, "{r12}");
        // Scores do not see it: every detection scores like an error-free one.
        let s_mean = (0..n)
            .flat_map(|f| (0..DOG_KEYPOINTS).map(move |j| (f, j)))
            .map(|(f, j)| o.dog[[f, j, 2]] as f64)
            .sum::<f64>()
            / (n * DOG_KEYPOINTS) as f64;
        assert!((s_mean - m.score_base).abs() < 0.05, "{s_mean}");
    }

    #[test]
    fn observe_clean_jitter_matches_sigma() {
        let m = no_swaps();
        let o = run(400, &no_capsules, &m, 11);
        let sigma = dog_sigma(&o, &m, 0);
        assert!(sigma > 3.0 && sigma < 10.0, "σ = {sigma}");
        let mut err = Vec::new();
        for f in 0..400 {
            for j in 0..DOG_KEYPOINTS {
                if o.dog_error_kind[[f, j]] == error_kind::CLEAN {
                    let (p, _) = detected(&o.dog, f, j).unwrap_or((Vector2::repeat(f64::NAN), 0.0));
                    err.push((p - projected(&o, f, j)).norm());
                }
            }
        }
        let med = median(err) / sigma;
        eprintln!("dog σ {sigma:.3} px, median clean error {med:.4} σ");
        // Median of the Rayleigh distribution: 1.1774 σ.
        assert!((0.8..1.6).contains(&med), "median clean error {med} σ");
        assert!((med - 1.1774).abs() < 0.06, "median clean error {med} σ");

        // Hands: constant σ = hand_jitter_px; outliers (1%) barely move the median.
        let mut herr = Vec::new();
        let cam = camera();
        let (_, hands) = human_points(0.12, -0.5, 0.15);
        for f in 0..400 {
            for (j, h) in hands.iter().enumerate() {
                let truth = cam
                    .project(&Vector3::new(h[0], h[1], h[2]))
                    .unwrap_or(Vector2::repeat(f64::NAN));
                if let Some((p, _)) = detected(&o.hands, f, j) {
                    herr.push((p - truth).norm());
                }
            }
        }
        assert_eq!(herr.len(), 400 * HAND_KEYPOINTS);
        let hmed = median(herr) / m.hand_jitter_px;
        eprintln!("median hand error {hmed:.4} σ");
        assert!((0.8..1.6).contains(&hmed), "median hand error {hmed} σ");
    }

    #[test]
    fn observe_outlier_rate_and_scores() {
        let m = no_swaps();
        let n = 3000;
        let o = run(n, &no_capsules, &m, 5);
        let sigma = dog_sigma(&o, &m, 0);
        let (mut clean_s, mut out_s) = (Vec::new(), Vec::new());
        for f in 0..n {
            for j in 0..DOG_KEYPOINTS {
                let kind = o.dog_error_kind[[f, j]];
                let Some((p, s)) = detected(&o.dog, f, j) else {
                    panic!("undetected visible keypoint, kind {kind}");
                };
                let err = (p - projected(&o, f, j)).norm();
                match kind {
                    error_kind::CLEAN => clean_s.push(s),
                    error_kind::OUTLIER => {
                        assert!(
                            err > m.outlier_min_px - 5.0 * sigma
                                && err < m.outlier_max_px + 5.0 * sigma,
                            "{err}"
                        );
                        out_s.push(s);
                    }
                    k => panic!("unexpected kind {k}"),
                }
            }
        }
        let rate = out_s.len() as f64 / (out_s.len() + clean_s.len()) as f64;
        assert!(
            (rate - m.outlier_rate).abs() < 0.5 * m.outlier_rate,
            "outlier rate {rate}"
        );
        let (mc, mo) = (mean(&clean_s), mean(&out_s));
        eprintln!("outlier rate {rate:.4}; mean score clean {mc:.3}, outlier {mo:.3}");
        assert!(mc - mo > 0.2, "clean {mc} vs outlier {mo}");
        let in_range = clean_s
            .iter()
            .filter(|&&s| (0.7..=1.0).contains(&s))
            .count() as f64
            / clean_s.len() as f64;
        assert!(in_range > 0.95, "{in_range} of clean scores in [0.7, 1]");
        // Overlap: some outliers are overconfident.
        assert!(out_s.iter().any(|&s| s > 0.75), "no overconfident outlier");
        assert!(clean_s
            .iter()
            .chain(&out_s)
            .all(|&s| s >= m.min_score && s <= 1.0));

        // Body outliers at their own rate (1%): count detections more than 25 px off.
        let cam = camera();
        let (body, _) = human_points(0.12, -0.5, 0.15);
        let mut far = 0;
        for f in 0..n {
            for (j, b) in body.iter().enumerate() {
                let truth = cam
                    .project(&Vector3::new(b[0], b[1], b[2]))
                    .unwrap_or(Vector2::repeat(f64::NAN));
                if let Some((p, _)) = detected(&o.body, f, j) {
                    far += usize::from((p - truth).norm() > 25.0);
                }
            }
        }
        let brate = far as f64 / (n * BODY_JOINTS) as f64;
        eprintln!("body outlier rate {brate:.4}");
        assert!(
            (brate - m.body_outlier_rate).abs() < 0.5 * m.body_outlier_rate,
            "body outlier rate {brate}"
        );
    }

    #[test]
    fn observe_swaps_follow_markov_chain() {
        let m = DetectorModel {
            swap_rate: 0.02,
            outlier_rate: 0.0,
            ..DetectorModel::default()
        };
        let n = 20000;
        let o = run(n, &no_capsules, &m, 3);
        let sigma = dog_sigma(&o, &m, 0);
        let is_swapped = |f: usize, j: usize| o.dog_error_kind[[f, j]] == error_kind::SWAPPED;
        let groups = swap_groups(&Skeleton::dog());
        assert_eq!(groups.len(), 4, "{groups:?}");
        assert_eq!(groups[2], vec![(8, 9), (12, 13), (16, 17)]);
        let mirror = Skeleton::dog().mirror_map();
        let (mut runs, mut run_frames, mut frames) = (0usize, 0usize, 0usize);
        for g in &groups {
            let mut prev = false;
            for f in 0..n {
                let s = is_swapped(f, g[0].0);
                // The whole group swaps together, both sides.
                for &(l, r) in g {
                    assert_eq!(is_swapped(f, l), s);
                    assert_eq!(is_swapped(f, r), s);
                }
                if s {
                    frames += 1;
                    run_frames += 1;
                    runs += usize::from(!prev);
                    for &(l, r) in g {
                        // Reported at the mirror's position, moderately high score.
                        for (a, b) in [(l, r), (r, l)] {
                            let (p, sc) =
                                detected(&o.dog, f, a).unwrap_or((Vector2::repeat(f64::NAN), 0.0));
                            assert_eq!(mirror[a], b);
                            assert!((p - projected(&o, f, b)).norm() < 6.0 * sigma);
                            assert!(sc > 0.4, "swap score {sc}");
                        }
                    }
                }
                prev = s;
            }
        }
        let mean_len = run_frames as f64 / runs as f64;
        eprintln!("{runs} swap episodes, mean length {mean_len:.2} frames");
        assert!(
            (4.5..7.5).contains(&mean_len),
            "mean swap length {mean_len}"
        );
        let frac = frames as f64 / (n * groups.len()) as f64;
        let q = 1.0 / m.swap_mean_frames;
        let want = m.swap_rate / (m.swap_rate + q);
        assert!(
            (frac - want).abs() < 0.3 * want,
            "swapped fraction {frac} vs {want}"
        );
        // Entry rate per unswapped group-frame.
        let entry = runs as f64 / (n * groups.len() - frames) as f64;
        assert!(
            (entry - m.swap_rate).abs() < 0.3 * m.swap_rate,
            "entry rate {entry}"
        );
    }

    #[test]
    fn observe_occlusion_agrees_with_mask_and_depth() {
        let m = DetectorModel::default();
        let n = 400;
        let o = run(n, &occluder, &m, 21);
        let cam = camera();
        let caps = occluder(0);
        let (mut n_occ, mut n_vis, mut dropped) = (0, 0, 0);
        for f in 0..n {
            for (j, d) in DOG.iter().enumerate() {
                let x = Vector3::new(d[0], d[1], d[2]);
                let (hit, dist) = world_hit(&cam, &caps, &x);
                let kind = o.dog_error_kind[[f, j]];
                if o.dog_occluded[[f, j]] == 1 {
                    n_occ += 1;
                    let s = hit.unwrap_or(f64::INFINITY);
                    assert!(
                        s < dist,
                        "occluded keypoint {j} nearer ({dist}) than the capsule hit {s}"
                    );
                    assert!(
                        in_mask_with_slack(&o.mask, f, &projected(&o, f, j)),
                        "occluded keypoint {j} outside the mask"
                    );
                    match kind {
                        error_kind::OCCLUDED_DROPPED => {
                            dropped += 1;
                            assert!(o.dog[[f, j, 0]].is_nan() && o.dog[[f, j, 2]] == 0.0);
                        }
                        error_kind::OCCLUDED_CORRUPT => {
                            let (p, s) =
                                detected(&o.dog, f, j).unwrap_or((Vector2::repeat(f64::NAN), 0.0));
                            let err = (p - projected(&o, f, j)).norm();
                            assert!((19.9..120.1).contains(&err), "corrupt error {err}");
                            assert!((0.3..=0.7).contains(&s), "corrupt score {s}");
                        }
                        k => panic!("occluded keypoint of kind {k}"),
                    }
                } else {
                    n_vis += 1;
                    assert!(
                        hit.is_none_or(|s| s >= dist),
                        "keypoint {j} behind a capsule but not occluded"
                    );
                    assert!(
                        kind != error_kind::OCCLUDED_DROPPED
                            && kind != error_kind::OCCLUDED_CORRUPT
                    );
                }
            }
        }
        assert!(
            n_occ >= 3 * n && n_vis >= 10 * n,
            "{n_occ} occluded, {n_vis} visible"
        );
        let drop_frac = dropped as f64 / n_occ as f64;
        eprintln!("{n_occ} occluded, {n_vis} visible keypoint-frames; dropped {drop_frac:.3}");
        assert!(
            (drop_frac - m.occluded_drop_prob).abs() < 0.05,
            "dropped {drop_frac}"
        );
        let st = o.stats();
        assert!((st.dog_occluded - n_occ as f64 / (n * DOG_KEYPOINTS) as f64).abs() < 1e-12);
        assert!(
            st.dog_visible < 1.0 - st.dog_occluded * 0.4 && st.dog_visible > 0.5,
            "{st:?}"
        );
        assert_eq!(st.body_visible, 1.0);
        assert!(st.hands_visible == 1.0);
    }

    #[test]
    fn observe_keypoint_in_front_of_capsule_is_in_mask_but_not_occluded() {
        // A wide capsule behind the dog, covering its whole image.
        let behind = |_: usize| {
            vec![Capsule::new(
                Vector3::new(-1.0, 0.8, 0.3),
                Vector3::new(1.0, 0.8, 0.3),
                0.5,
            )]
        };
        let o = run(50, &behind, &no_swaps(), 2);
        let cam = camera();
        let mut inside = 0;
        for f in 0..50 {
            for (j, d) in DOG.iter().enumerate() {
                let p = projected(&o, f, j);
                assert_eq!(
                    o.dog_occluded[[f, j]],
                    0,
                    "keypoint {j} in front of the capsule marked occluded"
                );
                let kind = o.dog_error_kind[[f, j]];
                assert!(kind == error_kind::CLEAN || kind == error_kind::OUTLIER);
                let x = Vector3::new(d[0], d[1], d[2]);
                let (hit, dist) = world_hit(&cam, &behind(f), &x);
                if let Some(s) = hit {
                    assert!(s > dist);
                }
                let s = MASK_SCALE as f64;
                if o.mask[[f, ((p.y + 0.5) / s) as usize, ((p.x + 0.5) / s) as usize]] == 1 {
                    inside += 1;
                }
            }
        }
        assert!(inside >= 50 * 18, "only {inside} keypoints inside the mask");
    }

    #[test]
    fn observe_mask_matches_silhouettes_everywhere_in_the_image() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        // Cameras looking at the scene from several directions, so capsules land anywhere,
        // corners included.
        let mut checked = 0;
        for k in 0..6 {
            let th = k as f64;
            let cam = gopro_at(
                Vector3::new(3.0 * th.cos(), 3.0 * th.sin(), 1.0 + 0.3 * th.sin()),
                Vector3::new(0.6 * (2.0 * th).sin(), 0.5 * (3.0 * th).cos(), 0.6),
            );
            let n = 40;
            let frames: Vec<Vec<Capsule>> = (0..n)
                .map(|_| {
                    (0..6)
                        .map(|_| {
                            let a = Vector3::new(
                                rng.random_range(-1.5..1.5),
                                rng.random_range(-1.5..1.5),
                                rng.random_range(0.0..1.8),
                            );
                            let b = a + Vector3::new(
                                rng.random_range(-0.5..0.5),
                                rng.random_range(-0.5..0.5),
                                rng.random_range(-0.5..0.5),
                            );
                            Capsule::new(a, b, rng.random_range(0.06..0.2))
                        })
                        .collect()
                })
                .collect();
            let pts: Vec<[f64; 3]> = (0..DOG_KEYPOINTS)
                .map(|_| {
                    [
                        rng.random_range(-1.6..1.6),
                        rng.random_range(-1.6..1.6),
                        rng.random_range(0.0..1.8),
                    ]
                })
                .collect();
            let dogs = Array3::from_shape_fn((n, DOG_KEYPOINTS, 3), |(f, j, c)| {
                (pts[j][c] + 0.05 * ((f * 7 + j * 3 + c) as f64).sin()) as f32
            });
            let caps = |f: usize| frames[f].clone();
            let o = observe_camera(
                &cam,
                &dogs,
                &Array3::zeros((0, 0, 3)),
                &Array3::zeros((0, 0, 3)),
                &caps,
                &DetectorModel::default(),
                4,
            );
            assert_eq!(o.body.shape(), &[n, BODY_JOINTS, 3]);
            assert!(o.body.iter().skip(2).step_by(3).all(|&s| s == 0.0));
            for f in 0..n {
                for j in 0..DOG_KEYPOINTS {
                    let x = Vector3::new(
                        dogs[[f, j, 0]] as f64,
                        dogs[[f, j, 1]] as f64,
                        dogs[[f, j, 2]] as f64,
                    );
                    let (hit, dist) = world_hit(&cam, &frames[f], &x);
                    let occ = hit.is_some_and(|s| s < dist) && cam.to_camera(&x).z > 0.0;
                    assert_eq!(o.dog_occluded[[f, j]] == 1, occ);
                    let p = projected(&o, f, j);
                    if occ && cam.in_image(&p) {
                        checked += 1;
                        assert!(
                            in_mask_with_slack(&o.mask, f, &p),
                            "camera {k} frame {f}: occluded point at {p} outside the mask"
                        );
                    }
                }
                // A mask cell is set exactly when its centre's ray hits a capsule (so the
                // bounding boxes miss nothing).
                if f % 8 != 0 {
                    continue;
                }
                for r in 0..o.mask.shape()[1] {
                    for c in 0..o.mask.shape()[2] {
                        let px = Vector2::new(8.0 * c as f64 + 3.5, 8.0 * r as f64 + 3.5);
                        let Some(nrm) = cam.undistort_pixel(px) else {
                            continue;
                        };
                        let d = cam.rotation().transpose()
                            * Vector3::new(nrm.x, nrm.y, 1.0).normalize();
                        let hits = frames[f]
                            .iter()
                            .any(|cap| cap.ray_hit(&cam.center(), &d).is_some());
                        assert_eq!(
                            o.mask[[f, r, c]] == 1,
                            hits,
                            "camera {k} frame {f} cell ({r}, {c})"
                        );
                    }
                }
            }
        }
        eprintln!("{checked} occluded in-image points checked against the mask");
        assert!(checked > 100, "only {checked} occluded points checked");
    }

    #[test]
    fn observe_mask_area_of_a_sphere() {
        // A sphere on the optical axis, undistorted camera: a disc of radius f r / sqrt(z² - r²).
        let cam = Camera::look_at(
            "c",
            [1920, 1080],
            Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1150.0, 539.5, 0.0, 0.0, 1.0),
            [0.0; 5],
            Vector3::new(0.0, -3.0, 1.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::z(),
        );
        let c = Vector3::new(0.0, 0.0, 1.0);
        let caps = move |_: usize| vec![Capsule::new(c, c, 0.4)];
        let o = observe_camera(
            &cam,
            &dog(1),
            &Array3::zeros((1, BODY_JOINTS, 3)),
            &Array3::zeros((1, HAND_KEYPOINTS, 3)),
            &caps,
            &DetectorModel::default(),
            0,
        );
        assert_eq!(o.mask.shape(), &[1, 135, 240]);
        let area = o.mask.iter().filter(|&&v| v == 1).count() as f64 * 64.0;
        let rad = 1150.0 * 0.4 / (9.0f64 - 0.16).sqrt();
        let want = std::f64::consts::PI * rad * rad;
        eprintln!("sphere mask area {area} px² vs {want:.0} px²");
        assert!(
            (area / want - 1.0).abs() < 0.03,
            "mask area {area} vs {want}"
        );
    }

    #[test]
    fn observe_out_of_frame_is_nan_with_zero_score() {
        let cam = camera();
        let mut pts = DOG;
        pts[0] = [0.0, -3.0, 0.45]; // behind the camera
        pts[1] = [3.0, -1.0, 0.45]; // in front, far outside the field of view
                                    // In front, just right of the image (10 px past the border).
        let n = cam
            .undistort_pixel(Vector2::new(1929.5, 300.0))
            .unwrap_or(Vector2::zeros());
        let xc = Vector3::new(n.x, n.y, 1.0) * 2.0;
        let x = cam.rotation().transpose() * (xc - cam.tvec);
        pts[5] = [x.x, x.y, x.z];
        pts[2] = [f64::NAN, 0.0, 0.0]; // not a point
        let mut d = repeat(&pts, 20);
        d[[3, 4, 2]] = f32::INFINITY;
        let (b, mut h) = human_points(0.12, -0.5, 0.15);
        h[0] = [0.0, -5.0, 1.0]; // a hand keypoint behind the camera
        let o = observe_camera(
            &cam,
            &d,
            &repeat(&b, 20),
            &repeat(&h, 20),
            &no_capsules,
            &DetectorModel::default(),
            1,
        );
        for f in 0..20 {
            for j in [0, 1, 2, 5] {
                assert!(
                    o.dog[[f, j, 0]].is_nan()
                        && o.dog[[f, j, 1]].is_nan()
                        && o.dog[[f, j, 2]] == 0.0
                );
                assert_eq!(o.dog_error_kind[[f, j]], error_kind::OUT_OF_FRAME);
                assert_eq!(o.dog_occluded[[f, j]], 0);
            }
            assert!(o.dog_projected[[f, 0, 0]].is_nan() && o.dog_depth[[f, 0]] < 0.0);
            // Far outside the field of view: no projection (the distortion polynomial would
            // fold it back into the image: check that it does, through Camera::project).
            assert!(o.dog_projected[[f, 1, 0]].is_nan() && o.dog_depth[[f, 1]] > 0.0);
            let folded = cam
                .project(&Vector3::new(3.0, -1.0, 0.45))
                .unwrap_or(Vector2::repeat(f64::NAN));
            assert!(cam.in_image(&folded), "{folded}");
            let p5 = projected(&o, f, 5);
            assert!(
                (p5.x - 1929.5).abs() < 1e-2 && (p5.y - 300.0).abs() < 1e-2 && !cam.in_image(&p5),
                "{p5}"
            );
            assert!(o.dog_depth[[f, 2]].is_nan());
            assert!(o.hands[[f, 0, 0]].is_nan() && o.hands[[f, 0, 2]] == 0.0);
            assert!(o.hands[[f, 1, 2]] > 0.0);
            for j in (3..DOG_KEYPOINTS).filter(|&j| j != 5) {
                let gone = f == 3 && j == 4;
                assert_eq!(o.dog_error_kind[[f, j]] == error_kind::OUT_OF_FRAME, gone);
                assert_eq!(o.dog[[f, j, 2]] == 0.0, gone);
            }
        }
        // Detections, even outliers, stay inside the image.
        for p in o
            .dog
            .outer_iter()
            .flat_map(|f| f.outer_iter().map(|p| p.to_vec()).collect::<Vec<_>>())
        {
            if p[2] > 0.0 {
                assert!(p[0] >= 0.0 && p[0] <= 1919.0 && p[1] >= 0.0 && p[1] <= 1079.0);
            }
        }
    }

    #[test]
    fn observe_hands_drop_when_too_small() {
        let cam = camera();
        let (b, h) = human_points(0.12, -0.5, 0.002);
        let o = observe_camera(
            &cam,
            &dog(10),
            &repeat(&b, 10),
            &repeat(&h, 10),
            &no_capsules,
            &DetectorModel::default(),
            1,
        );
        assert!(o.hands.iter().skip(2).step_by(3).all(|&s| s == 0.0));
        assert_eq!(o.stats().hands_visible, 0.0);
        assert_eq!(o.stats().body_visible, 1.0);
    }

    fn bits(o: &Observation) -> Vec<u32> {
        let f = |a: &Array3<f32>| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let mut v = f(&o.dog);
        v.extend(f(&o.body));
        v.extend(f(&o.hands));
        v.extend(f(&o.dog_projected));
        v.extend(o.dog_depth.iter().map(|v| v.to_bits()));
        v.extend(o.mask.iter().map(|&v| v as u32));
        v.extend(o.dog_occluded.iter().map(|&v| v as u32));
        v.extend(o.dog_error_kind.iter().map(|&v| v as u32));
        v
    }

    #[test]
    fn observe_is_deterministic() {
        let m = DetectorModel {
            swap_rate: 0.05,
            ..DetectorModel::default()
        };
        let a = run(300, &occluder, &m, 77);
        let b = run(300, &occluder, &m, 77);
        assert_eq!(bits(&a), bits(&b));
        let c = run(300, &occluder, &m, 78);
        assert_ne!(bits(&a), bits(&c));
        // Streams are independent: the occluder does not change body or hand noise.
        let d = run(300, &no_capsules, &m, 77);
        let body = |o: &Observation| o.body.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let hands = |o: &Observation| o.hands.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(body(&a), body(&d));
        assert_eq!(hands(&a), hands(&d));
    }

    #[test]
    fn observe_1200_frames_with_a_capsule_human_is_fast() {
        // A 15-capsule standing human 1.2 m from the camera, swaying.
        let human = |f: usize| -> Vec<Capsule> {
            let x = 0.1 * (f as f64 * 0.05).sin();
            let y = -1.0;
            let v = |a: f64, b: f64, c: f64| Vector3::new(x + a, y + b, c);
            vec![
                Capsule::new(v(0.0, 0.0, 0.9), v(0.0, 0.0, 1.4), 0.15),
                Capsule::new(v(0.0, 0.0, 1.55), v(0.0, 0.0, 1.7), 0.1),
                Capsule::new(v(-0.1, 0.0, 0.9), v(-0.1, 0.0, 0.5), 0.08),
                Capsule::new(v(-0.1, 0.0, 0.5), v(-0.1, 0.0, 0.05), 0.06),
                Capsule::new(v(0.1, 0.0, 0.9), v(0.1, 0.0, 0.5), 0.08),
                Capsule::new(v(0.1, 0.0, 0.5), v(0.1, 0.0, 0.05), 0.06),
                Capsule::new(v(-0.2, 0.0, 1.4), v(-0.25, 0.0, 1.1), 0.05),
                Capsule::new(v(-0.25, 0.0, 1.1), v(-0.3, -0.2, 1.0), 0.04),
                Capsule::new(v(0.2, 0.0, 1.4), v(0.25, 0.0, 1.1), 0.05),
                Capsule::new(v(0.25, 0.0, 1.1), v(0.3, -0.2, 1.0), 0.04),
                Capsule::new(v(-0.3, -0.2, 1.0), v(-0.32, -0.27, 1.0), 0.04),
                Capsule::new(v(0.3, -0.2, 1.0), v(0.32, -0.27, 1.0), 0.04),
                Capsule::new(v(-0.1, 0.0, 0.05), v(-0.1, -0.15, 0.03), 0.04),
                Capsule::new(v(0.1, 0.0, 0.05), v(0.1, -0.15, 0.03), 0.04),
                Capsule::new(v(-0.15, 0.0, 1.42), v(0.15, 0.0, 1.42), 0.06),
            ]
        };
        let t = std::time::Instant::now();
        let o = run(1200, &human, &DetectorModel::default(), 8);
        let secs = t.elapsed().as_secs_f64();
        let st = o.stats();
        eprintln!(
            "1200 frames in {secs:.3} s; {st:?}; mask fraction {}",
            o.mask.iter().filter(|&&v| v == 1).count() as f64 / o.mask.len() as f64
        );
        assert!(st.dog_occluded > 0.05 && st.dog_occluded < 0.95, "{st:?}");
        // Generous: a test build on a shared machine (release builds take a fraction of this).
        assert!(secs < 10.0, "{secs} s");
    }
}
