//! Human motion input: `gt/human.npz`-style archives (float32 or float64), session folders
//! (their ground truth or, without it, their capture: [`crate::capture`]) and BVH files;
//! validation (joint counts, length, NaN frames) and resampling to the model frame rate.

use crate::error::{GenError, Result};
use ipet_core::npz::{Dim, NpzIn};
use ipet_core::skeleton::smpl;
use ipet_core::skeleton::Skeleton;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// MANO keypoints per hand.
pub const HAND_KEYPOINTS: usize = 21;
/// MANO finger joints with a rotation per hand.
pub const HAND_ROTATIONS: usize = 15;

/// Human motion at some frame rate (all per-frame arrays have `frames` rows).
#[derive(Debug, Clone, PartialEq)]
pub struct HumanMotion {
    /// Frames per second.
    pub fps: f64,
    /// SMPL joint positions, world m, z up: `[frame][joint]`.
    pub joints: Vec<[[f64; 3]; smpl::COUNT]>,
    /// Axis-angle of each joint relative to its SMPL parent (row 0: global root orientation).
    pub local_rotations: Vec<[[f64; 3]; smpl::COUNT]>,
    /// MANO keypoints, left hand 0-20 then right 21-41, world m.
    pub hands: Vec<[[f64; 3]; 2 * HAND_KEYPOINTS]>,
    /// Axis-angle of the 15 MANO finger joints, left then right.
    pub hand_pose: Vec<[[f64; 3]; 2 * HAND_ROTATIONS]>,
    /// Where it was read from (for messages).
    pub source: PathBuf,
}

/// Where the input came from, and the audio that goes with it.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanInput {
    /// The motion at its own frame rate.
    pub motion: HumanMotion,
    /// `<session>/audio.wav` when the input is a session folder with audio.
    pub session_audio: Option<PathBuf>,
    /// The session folder when the input is one.
    pub session: Option<PathBuf>,
    /// Which files the motion was built from.
    pub origin: HumanSource,
}

/// The files a [`HumanMotion`] was built from.
#[derive(Debug, Clone, PartialEq)]
pub enum HumanSource {
    /// A session's ground truth `gt/human.npz` (synthetic sessions).
    GroundTruth(PathBuf),
    /// A captured session without `gt/`: `fit/body.npz` and `triangulated/hands.npz`.
    Capture(crate::capture::CaptureInfo),
    /// A human npz or BVH file given directly.
    File(PathBuf),
}

impl HumanSource {
    /// One line for the generate summary: which human motion was used.
    pub fn line(&self) -> String {
        match self {
            HumanSource::GroundTruth(p) => format!("human: ground truth {}", p.display()),
            HumanSource::Capture(c) => c.line(),
            HumanSource::File(p) => format!("human: {}", p.display()),
        }
    }
}

/// Reads `key` as float64 whether the archive stores it as float32 or float64, checking the
/// shape; returns the shape and the values in C order.
pub fn read_floats(z: &mut NpzIn, key: &str, shape: &[Dim]) -> Result<(Vec<usize>, Vec<f64>)> {
    match z.read::<f32>(key, shape) {
        Ok(a) => Ok((
            a.shape().to_vec(),
            a.iter().map(|v| f64::from(*v)).collect(),
        )),
        Err(e32) => match z.read::<f64>(key, shape) {
            Ok(a) => Ok((a.shape().to_vec(), a.iter().copied().collect())),
            // a float64 array of the wrong shape: say so rather than "not float32"
            Err(e64) if e32.to_string().contains("unreadable") => Err(e64.into()),
            Err(_) => Err(e32.into()),
        },
    }
}

/// Per-frame rows of `N` points from C-order values of shape (F, N, 3).
pub(crate) fn rows<const N: usize>(flat: &[f64]) -> Vec<[[f64; 3]; N]> {
    flat.chunks_exact(N * 3)
        .map(|c| std::array::from_fn(|j| [c[j * 3], c[j * 3 + 1], c[j * 3 + 2]]))
        .collect()
}

/// Reads a human npz (`gt/human.npz` layout: `joints` or `keypoints` (F,24,3),
/// `local_rotations` (F,24,3), `hands` (F,42,3), `hand_pose` (F,2,15,3)). The frame rate is
/// the archive's `fps` (1,) when present, else `fps`.
pub fn read_npz(path: &Path, fps: Option<f64>) -> Result<HumanMotion> {
    let mut z = NpzIn::open(path)?;
    let key = if z.has("joints") {
        "joints"
    } else {
        "keypoints"
    };
    let (shape, joints) = read_floats(&mut z, key, &[None, Some(smpl::COUNT), Some(3)])?;
    let f = shape[0];
    let (_, rot) = read_floats(
        &mut z,
        "local_rotations",
        &[Some(f), Some(smpl::COUNT), Some(3)],
    )?;
    let (_, hands) = read_floats(
        &mut z,
        "hands",
        &[Some(f), Some(2 * HAND_KEYPOINTS), Some(3)],
    )?;
    let (_, hp) = read_floats(
        &mut z,
        "hand_pose",
        &[Some(f), Some(2), Some(HAND_ROTATIONS), Some(3)],
    )?;
    let fps = if z.has("fps") {
        let (_, a) = read_floats(&mut z, "fps", &[Some(1)])?;
        Some(a.first().copied().unwrap_or(0.0))
    } else {
        fps
    };
    let Some(fps) = fps else {
        return Err(GenError::input(
            path,
            "no `fps` array and no --fps given; pass --fps or add `fps` (1,) to the archive",
        ));
    };
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(GenError::input(
            path,
            format!("frame rate {fps} is not a positive number"),
        ));
    }
    Ok(HumanMotion {
        fps,
        joints: rows(&joints),
        local_rotations: rows(&rot),
        hands: rows(&hands),
        hand_pose: rows(&hp),
        source: path.to_path_buf(),
    })
}

/// Reads `--human`: a session folder (its `gt/human.npz`, or without one the captured human
/// of [`crate::capture::read_capture`]; the frame rate from `session.toml` unless `fps`), a
/// human `.npz`, or a `.bvh`.
pub fn read_input(path: &Path, fps: Option<f64>) -> Result<HumanInput> {
    if path.is_dir() {
        let paths = ipet_core::session::SessionPaths::new(path);
        let info = ipet_core::session::SessionInfo::read(&paths.session_toml())?;
        let npz = paths.gt("human.npz");
        let (motion, origin) = if npz.is_file() {
            let m = read_npz(&npz, Some(fps.unwrap_or(info.fps)))?;
            (m, HumanSource::GroundTruth(npz))
        } else {
            let (m, c) = crate::capture::read_capture(path, fps.unwrap_or(info.fps))?;
            (m, HumanSource::Capture(c))
        };
        let audio = info
            .audio
            .as_ref()
            .map(|a| path.join(&a.file))
            .filter(|p| p.is_file());
        return Ok(HumanInput {
            motion,
            session_audio: audio,
            session: Some(path.to_path_buf()),
            origin,
        });
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let motion = match ext.as_str() {
        "npz" => read_npz(path, fps)?,
        "bvh" => crate::bvh::read_bvh(path)?,
        _ => {
            return Err(GenError::input(
                path,
                "not a session folder, .npz or .bvh; --human takes one of those",
            ))
        }
    };
    Ok(HumanInput {
        motion,
        session_audio: None,
        session: None,
        origin: HumanSource::File(path.to_path_buf()),
    })
}

fn finite_frame(m: &HumanMotion, i: usize) -> bool {
    let ok = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    m.joints[i].iter().all(ok)
        && m.local_rotations[i].iter().all(ok)
        && m.hands[i].iter().all(ok)
        && m.hand_pose[i].iter().all(ok)
}

/// Checks the motion and fills frames with NaNs by linear interpolation from the nearest
/// finite frames (holding the first/last finite frame at the ends). Errors: fewer than
/// `min_seconds` of motion, every frame NaN, or more than half the frames NaN.
pub fn validate(m: &mut HumanMotion, min_seconds: f64) -> Result<usize> {
    let f = m.joints.len();
    let dur = f as f64 / m.fps;
    if f < 2 || dur < min_seconds {
        return Err(GenError::input(
            &m.source,
            format!("{f} frames at {:.3} fps ({dur:.2} s) is too short; the model needs at least {min_seconds:.1} s of human motion", m.fps),
        ));
    }
    let good: Vec<usize> = (0..f).filter(|i| finite_frame(m, *i)).collect();
    if good.is_empty() {
        return Err(GenError::input(
            &m.source,
            "every frame has NaN joints; the human motion is empty (re-run triangulation/fitting)",
        ));
    }
    let bad = f - good.len();
    if bad * 2 > f {
        return Err(GenError::input(
            &m.source,
            format!("{bad} of {f} frames have NaN joints (more than half); the human motion is too incomplete to condition on"),
        ));
    }
    if bad == 0 {
        return Ok(0);
    }
    let mut g = 0usize;
    for i in 0..f {
        while g + 1 < good.len() && good[g + 1] <= i {
            g += 1;
        }
        if good.binary_search(&i).is_ok() {
            continue;
        }
        let (a, b) = if i < good[0] {
            (good[0], good[0])
        } else if g + 1 < good.len() {
            (good[g], good[g + 1])
        } else {
            (good[g], good[g])
        };
        let t = if b > a {
            (i - a) as f64 / (b - a) as f64
        } else {
            0.0
        };
        let lerp = |x: &[f64; 3], y: &[f64; 3]| [0, 1, 2].map(|k| x[k] + t * (y[k] - x[k]));
        let (ja, jb) = (m.joints[a], m.joints[b]);
        let (ra, rb) = (m.local_rotations[a], m.local_rotations[b]);
        let (ha, hb) = (m.hands[a], m.hands[b]);
        let (pa, pb) = (m.hand_pose[a], m.hand_pose[b]);
        for j in 0..smpl::COUNT {
            m.joints[i][j] = lerp(&ja[j], &jb[j]);
            m.local_rotations[i][j] = slerp_aa(&ra[j], &rb[j], t);
        }
        for j in 0..2 * HAND_KEYPOINTS {
            m.hands[i][j] = lerp(&ha[j], &hb[j]);
        }
        for j in 0..2 * HAND_ROTATIONS {
            m.hand_pose[i][j] = slerp_aa(&pa[j], &pb[j], t);
        }
    }
    Ok(bad)
}

fn quat(aa: &[f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(Vector3::new(aa[0], aa[1], aa[2]))
}

/// Spherical interpolation of two axis-angle rotations.
pub fn slerp_aa(a: &[f64; 3], b: &[f64; 3], t: f64) -> [f64; 3] {
    let (qa, qb) = (quat(a), quat(b));
    let q = qa.try_slerp(&qb, t, 1e-12).unwrap_or(qa);
    let v = q.scaled_axis();
    [v.x, v.y, v.z]
}

/// Resamples to `fps` as python-train does (`ipmg.features.resample_motion`): every k-th
/// frame when the ratio is an integer k, else linear interpolation at times `i / fps` of
/// every array, axis-angle included; `floor((F - 1) * fps / fps_in) + 1` frames.
pub fn resample(m: &HumanMotion, fps: f64) -> HumanMotion {
    let ratio = m.fps / fps;
    let f = m.joints.len();
    if (ratio - ratio.round()).abs() < 1e-6 && ratio.round() >= 1.0 {
        let k = ratio.round() as usize;
        let mut out = m.clone();
        out.fps = fps;
        out.joints = m.joints.iter().step_by(k).copied().collect();
        out.local_rotations = m.local_rotations.iter().step_by(k).copied().collect();
        out.hands = m.hands.iter().step_by(k).copied().collect();
        out.hand_pose = m.hand_pose.iter().step_by(k).copied().collect();
        return out;
    }
    let n = (((f - 1) as f64) / ratio).floor() as usize + 1;
    let mut out = HumanMotion {
        fps,
        joints: Vec::with_capacity(n),
        local_rotations: Vec::with_capacity(n),
        hands: Vec::with_capacity(n),
        hand_pose: Vec::with_capacity(n),
        source: m.source.clone(),
    };
    fn lerp<const N: usize>(x: &[[f64; 3]; N], y: &[[f64; 3]; N], t: f64) -> [[f64; 3]; N] {
        std::array::from_fn(|j| [0, 1, 2].map(|k| x[j][k] * (1.0 - t) + y[j][k] * t))
    }
    for i in 0..n {
        let x = i as f64 * ratio;
        let a = (x.floor() as usize).min(f - 1);
        let b = (a + 1).min(f - 1);
        let t = x - a as f64;
        out.joints.push(lerp(&m.joints[a], &m.joints[b], t));
        out.local_rotations
            .push(lerp(&m.local_rotations[a], &m.local_rotations[b], t));
        out.hands.push(lerp(&m.hands[a], &m.hands[b], t));
        out.hand_pose
            .push(lerp(&m.hand_pose[a], &m.hand_pose[b], t));
    }
    out
}

/// Axis-angle of a rotation matrix (NaN for a non-finite one).
pub fn to_aa(r: &Matrix3<f64>) -> [f64; 3] {
    let v = ipet_core::rotation::log(r);
    [v.x, v.y, v.z]
}

/// Rotation matrix of an axis-angle vector.
pub fn from_aa(a: &[f64; 3]) -> Matrix3<f64> {
    *Rotation3::from_scaled_axis(Vector3::new(a[0], a[1], a[2])).matrix()
}

/// SMPL parent indices.
pub fn smpl_parents() -> Vec<Option<usize>> {
    Skeleton::body().parents
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn motion(f: usize, fps: f64) -> HumanMotion {
        HumanMotion {
            fps,
            joints: (0..f)
                .map(|i| [[i as f64 * 0.1, 0.0, 1.0]; smpl::COUNT])
                .collect(),
            local_rotations: (0..f)
                .map(|i| [[0.0, 0.0, i as f64 * 0.01]; smpl::COUNT])
                .collect(),
            hands: vec![[[0.0; 3]; 2 * HAND_KEYPOINTS]; f],
            hand_pose: vec![[[0.0; 3]; 2 * HAND_ROTATIONS]; f],
            source: PathBuf::from("x.npz"),
        }
    }

    #[test]
    fn float64_and_float32_human_archives_read_alike() {
        let d = tempfile::tempdir().unwrap();
        let f = 8;
        let joints = ndarray::Array3::<f64>::from_shape_fn((f, smpl::COUNT, 3), |(t, j, k)| {
            0.1 * t as f64 + 0.01 * j as f64 + k as f64
        });
        let write = |name: &str, wide: bool| {
            let p = d.path().join(name);
            let mut z = ipet_core::npz::NpzOut::new();
            let hp = ndarray::Array4::<f64>::from_elem((f, 2, HAND_ROTATIONS, 3), 0.25);
            let hands = ndarray::Array3::<f64>::from_elem((f, 2 * HAND_KEYPOINTS, 3), 0.5);
            if wide {
                z.add("joints", joints.clone())
                    .add("local_rotations", joints.mapv(|v| v * 0.5))
                    .add("hands", hands)
                    .add("hand_pose", hp)
                    .add("fps", ndarray::Array1::from_elem(1, 30.0f64));
            } else {
                z.add("joints", joints.mapv(|v| v as f32))
                    .add("local_rotations", joints.mapv(|v| (v * 0.5) as f32))
                    .add("hands", hands.mapv(|v| v as f32))
                    .add("hand_pose", hp.mapv(|v| v as f32))
                    .add("fps", ndarray::Array1::from_elem(1, 30.0f32));
            }
            z.write(&p).unwrap();
            read_npz(&p, None).unwrap()
        };
        let a = write("f64.npz", true);
        let b = write("f32.npz", false);
        assert_eq!((a.fps, a.joints.len()), (30.0, f));
        assert!((a.joints[3][5][2] - 2.35).abs() < 1e-15);
        assert!((a.joints[3][5][2] - b.joints[3][5][2]).abs() < 1e-6);
        assert_eq!(a.hand_pose[7][29], [0.25; 3]);
        assert_eq!(a.hands, b.hands);
        // a float64 array of the wrong shape says so
        let p = d.path().join("bad.npz");
        ipet_core::npz::NpzOut::new()
            .add("joints", ndarray::Array3::<f64>::zeros((f, 20, 3)))
            .write(&p)
            .unwrap();
        let e = read_npz(&p, Some(30.0)).unwrap_err().to_string();
        assert!(e.contains("joints") && e.contains("shape"), "{e}");
    }

    #[test]
    fn resample_60_to_30_keeps_every_other_frame() {
        let m = motion(61, 60.0);
        let r = resample(&m, 30.0);
        assert_eq!(r.joints.len(), 31);
        assert!((r.joints[5][3][0] - 1.0).abs() < 1e-12);
        assert!((r.local_rotations[5][0][2] - 0.10).abs() < 1e-12);
        assert_eq!(r.joints[5], m.joints[10]);
        // 50 fps -> 30: frame 1 at t = 1/30 = input 1.6667
        let m = motion(51, 50.0);
        let r = resample(&m, 30.0);
        assert_eq!(r.joints.len(), 31);
        assert!((r.joints[1][0][0] - 0.1 * 50.0 / 30.0).abs() < 1e-12);
    }

    #[test]
    fn nan_frames_are_interpolated_and_limits_enforced() {
        let mut m = motion(60, 30.0);
        m.joints[10][4][1] = f64::NAN;
        m.joints[0][0][0] = f64::NAN;
        assert_eq!(validate(&mut m, 1.0).unwrap(), 2);
        assert!((m.joints[10][0][0] - 1.0).abs() < 1e-12);
        assert!((m.joints[0][0][0] - 0.1).abs() < 1e-12);
        let mut all = motion(60, 30.0);
        for f in all.joints.iter_mut() {
            f[0][0] = f64::NAN;
        }
        let e = validate(&mut all, 1.0).unwrap_err().to_string();
        assert!(e.contains("every frame has NaN"), "{e}");
        let e = validate(&mut motion(20, 30.0), 1.0)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("x.npz: 20 frames") && e.contains("too short"),
            "{e}"
        );
    }
}
