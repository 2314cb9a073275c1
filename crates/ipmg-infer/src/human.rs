//! Human motion input: `gt/human.npz`-style archives, session folders and BVH files;
//! validation (joint counts, length, NaN frames) and resampling to the model frame rate.

use crate::error::{GenError, Result};
use ipet_core::npz::NpzIn;
use ipet_core::skeleton::Skeleton;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// SMPL body joints.
pub const BODY_JOINTS: usize = 24;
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
    pub joints: Vec<[[f64; 3]; BODY_JOINTS]>,
    /// Axis-angle of each joint relative to its SMPL parent (row 0: global root orientation).
    pub local_rotations: Vec<[[f64; 3]; BODY_JOINTS]>,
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
}

fn rows<const N: usize>(a: &ndarray::ArrayD<f32>) -> Vec<[[f64; 3]; N]> {
    let f = a.shape()[0];
    let flat: Vec<f64> = a.iter().map(|v| f64::from(*v)).collect();
    (0..f)
        .map(|i| {
            let mut r = [[0.0; 3]; N];
            for (j, p) in r.iter_mut().enumerate() {
                let o = (i * N + j) * 3;
                *p = [flat[o], flat[o + 1], flat[o + 2]];
            }
            r
        })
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
    let joints = z.f32(key, &[None, Some(BODY_JOINTS), Some(3)])?;
    let f = joints.shape()[0];
    let rot = z.f32("local_rotations", &[Some(f), Some(BODY_JOINTS), Some(3)])?;
    let hands = z.f32("hands", &[Some(f), Some(2 * HAND_KEYPOINTS), Some(3)])?;
    let hp = z.f32(
        "hand_pose",
        &[Some(f), Some(2), Some(HAND_ROTATIONS), Some(3)],
    )?;
    let fps = if z.has("fps") {
        let a = z.f32("fps", &[Some(1)])?;
        Some(f64::from(a.iter().next().copied().unwrap_or(0.0)))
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

/// Reads `--human`: a session folder (uses `gt/human.npz` and `session.toml`'s fps), a
/// human `.npz`, or a `.bvh`.
pub fn read_input(path: &Path, fps: Option<f64>) -> Result<HumanInput> {
    if path.is_dir() {
        let toml = path.join("session.toml");
        let info = ipet_core::session::SessionInfo::read(&toml)?;
        let npz = path.join("gt").join("human.npz");
        if !npz.is_file() {
            return Err(GenError::input(
                path,
                "session has no gt/human.npz (human motion); give --human a human npz or BVH file instead",
            ));
        }
        let motion = read_npz(&npz, Some(fps.unwrap_or(info.fps)))?;
        let audio = info
            .audio
            .as_ref()
            .map(|a| path.join(&a.file))
            .filter(|p| p.is_file());
        return Ok(HumanInput {
            motion,
            session_audio: audio,
            session: Some(path.to_path_buf()),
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
            format!("{f} frames at {} fps ({dur:.2} s) is too short; the model needs at least {min_seconds:.1} s of human motion", m.fps),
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
        for j in 0..BODY_JOINTS {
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

/// Axis-angle of a rotation matrix.
pub fn to_aa(r: &Matrix3<f64>) -> [f64; 3] {
    let v = Rotation3::from_matrix(r).scaled_axis();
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
                .map(|i| [[i as f64 * 0.1, 0.0, 1.0]; BODY_JOINTS])
                .collect(),
            local_rotations: (0..f)
                .map(|i| [[0.0, 0.0, i as f64 * 0.01]; BODY_JOINTS])
                .collect(),
            hands: vec![[[0.0; 3]; 2 * HAND_KEYPOINTS]; f],
            hand_pose: vec![[[0.0; 3]; 2 * HAND_ROTATIONS]; f],
            source: PathBuf::from("x.npz"),
        }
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
