//! Human motion from a capture, for sessions without ground truth (`gt/human.npz`).
//!
//! The generator's human input is the `gt/human.npz` layout: SMPL joint positions and local
//! rotations (24 joints, axis-angle, row 0 the global orientation), the 42 MANO hand keypoints
//! and the 2 × 15 MANO finger rotations. A capture gives them as:
//!
//! - **body**: `fit/body.npz` of `ipet fit <session> --skeleton body` (`poses` (F,24,3) =
//!   `local_rotations`, `keypoints` (F,24,3) = `joints`). The built-in human's rest pose is
//!   the synthetic humans' (T-pose facing +x, z up, identity bind orientations), so the fit's
//!   rotations are in the convention the models were trained on. Frames the fit had no input
//!   for (`error` NaN) become NaN and are interpolated like every NaN frame
//!   ([`crate::human::validate`]).
//! - **hands**: `triangulated/hands.npz` of `ipet triangulate <session> --skeleton hands`
//!   (`points` (F,42,3), NaN where missing). Each keypoint's gaps are filled linearly in time
//!   between its nearest finite frames (held at the ends), the rule `validate` applies to whole
//!   frames; the finger rotations are then solved per frame and hand by [`crate::hand_ik`]
//!   (no roll about a bone: it is not observable from keypoints and is 0).
//!
//! Arrays may be float32 or float64.

use crate::error::{GenError, Result};
use crate::hand_ik::{self, Side};
use crate::human::{read_floats, rows, HumanMotion, HAND_KEYPOINTS, HAND_ROTATIONS};
use ipet_core::npz::NpzIn;
use ipet_core::skeleton::smpl;
use ipet_core::skeleton::{MANO_JOINTS, SMPL_PARENTS};
use std::path::{Path, PathBuf};

/// What [`read_capture`] used and filled.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureInfo {
    /// The body fit read (`<session>/fit/body.npz`).
    pub body: PathBuf,
    /// The triangulated hands read (`<session>/triangulated/hands.npz`).
    pub hands: PathBuf,
    /// Frames of the body fit without input (`error` NaN), left NaN for interpolation.
    pub body_frames_without_input: usize,
    /// Hand keypoints (frame × keypoint) that were NaN and interpolated in time.
    pub hand_points_filled: usize,
    /// Hand keypoints in all (frames × 42).
    pub hand_points: usize,
    /// Finger bones without a direction (zero length) kept at their rest direction.
    pub degenerate_bones: usize,
    /// Median hand length over the frames (m), left and right: the least-squares scale of the
    /// rest hand to the triangulated bones ([`hand_ik::hand_length`]).
    pub hand_length: [f64; 2],
}

impl CaptureInfo {
    /// One line: which files the human motion came from and what was filled.
    pub fn line(&self) -> String {
        format!(
            "human: capture (no gt/human.npz): body {} (`poses`, `keypoints`), hands {} (`points`, {} of {} keypoints interpolated; finger rotations by IK on the rest hand, twist 0; hand length L {:.3} m, R {:.3} m)",
            self.body.display(),
            self.hands.display(),
            self.hand_points_filled,
            self.hand_points,
            self.hand_length[0],
            self.hand_length[1],
        )
    }
}

/// Fills the non-finite points of one track linearly in time between the nearest finite
/// points, holding the first / last finite point at the ends; returns how many were filled,
/// or `None` when the track has no finite point.
pub fn fill_track(track: &mut [[f64; 3]]) -> Option<usize> {
    let ok = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    let good: Vec<usize> = (0..track.len()).filter(|&i| ok(&track[i])).collect();
    let (&first, &last) = (good.first()?, good.last()?);
    let mut filled = 0;
    let mut g = 0;
    for i in 0..track.len() {
        if ok(&track[i]) {
            continue;
        }
        filled += 1;
        track[i] = if i < first {
            track[first]
        } else if i > last {
            track[last]
        } else {
            while good[g + 1] < i {
                g += 1;
            }
            let (a, b) = (good[g], good[g + 1]);
            let t = (i - a) as f64 / (b - a) as f64;
            let (x, y) = (track[a], track[b]);
            std::array::from_fn(|k| x[k] + t * (y[k] - x[k]))
        };
    }
    Some(filled)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The human motion of a captured session at `fps`: the body of `fit/body.npz`, the hands of
/// `triangulated/hands.npz` with IK finger rotations (see the module docs). A missing file is
/// an error naming the command that writes it.
pub fn read_capture(session: &Path, fps: f64) -> Result<(HumanMotion, CaptureInfo)> {
    let s = session.display();
    let paths = ipet_core::session::SessionPaths::new(session);
    let fit = paths.fit("body");
    let tri_hands = paths.triangulated("hands");
    if !fit.is_file() {
        let msg = if paths.triangulated("body").is_file() {
            format!("not found (and no gt/human.npz); run `ipet fit {s} --skeleton body` to fit the body to triangulated/body.npz, then generate again")
        } else {
            format!("not found, nor triangulated/body.npz or gt/human.npz; for a capture run `ipet triangulate {s} --skeleton body`, `ipet triangulate {s} --skeleton hands` and `ipet fit {s} --skeleton body`, or give --human a human npz or BVH file")
        };
        return Err(GenError::input(&fit, msg));
    }
    if !tri_hands.is_file() {
        return Err(GenError::input(
            &tri_hands,
            format!("not found (and no gt/human.npz); run `ipet triangulate {s} --skeleton hands` for the hands, then generate again"),
        ));
    }
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(GenError::input(
            session.join("session.toml"),
            format!("frame rate {fps} is not a positive number"),
        ));
    }

    // body
    let mut z = NpzIn::open(&fit)?;
    let (shape, poses) = read_floats(&mut z, "poses", &[None, None, Some(3)])?;
    let (f, j) = (shape[0], shape[1]);
    if j != smpl::COUNT {
        return Err(GenError::input(
            &fit,
            format!("`poses` has {j} joints, not SMPL's {}; fit the body with `ipet fit {s} --skeleton body` (built-in human or an SMPL model)", smpl::COUNT),
        ));
    }
    if z.has("parents") {
        let parents: Vec<i64> = match z.read::<i32>("parents", &[Some(smpl::COUNT)]) {
            Ok(a) => a.iter().map(|&p| i64::from(p)).collect(),
            Err(_) => z
                .read::<i64>("parents", &[Some(smpl::COUNT)])?
                .iter()
                .copied()
                .collect(),
        };
        let smpl: Vec<i64> = SMPL_PARENTS.iter().map(|&p| i64::from(p)).collect();
        if parents != smpl {
            return Err(GenError::input(
                &fit,
                format!("`parents` {parents:?} is not SMPL's joint tree; fit the body with `ipet fit {s} --skeleton body` (built-in human or an SMPL model)"),
            ));
        }
    }
    let (_, kp) = read_floats(&mut z, "keypoints", &[Some(f), Some(smpl::COUNT), Some(3)])?;
    let mut joints = rows::<{ smpl::COUNT }>(&kp);
    let mut local_rotations = rows::<{ smpl::COUNT }>(&poses);
    let mut without_input = 0;
    if z.has("error") {
        let (_, err) = read_floats(&mut z, "error", &[Some(f)])?;
        for (i, e) in err.iter().enumerate() {
            if e.is_nan() {
                without_input += 1;
                joints[i] = [[f64::NAN; 3]; smpl::COUNT];
                local_rotations[i] = [[f64::NAN; 3]; smpl::COUNT];
            }
        }
    }

    // hands
    let mut z = NpzIn::open(&tri_hands)?;
    let (shape, pts) = read_floats(&mut z, "points", &[None, Some(2 * HAND_KEYPOINTS), Some(3)])?;
    if shape[0] != f {
        return Err(GenError::input(
            &tri_hands,
            format!("`points` has {} frames but fit/body.npz has {f}; re-run `ipet triangulate {s} --skeleton hands` and `ipet fit {s} --skeleton body` on the same detections", shape[0]),
        ));
    }
    let mut hands = rows::<{ 2 * HAND_KEYPOINTS }>(&pts);
    let mut filled = 0;
    for k in 0..2 * HAND_KEYPOINTS {
        let mut track: Vec<[f64; 3]> = hands.iter().map(|h| h[k]).collect();
        let Some(n) = fill_track(&mut track) else {
            let side = if k < HAND_KEYPOINTS { "left" } else { "right" };
            return Err(GenError::input(
                &tri_hands,
                format!("`points` keypoint {k} ({side}_{}) has no estimate in any frame; check the hand detections (keypoints2d `hands`) and re-run `ipet triangulate {s} --skeleton hands`", MANO_JOINTS[k % HAND_KEYPOINTS]),
            ));
        };
        filled += n;
        for (h, p) in hands.iter_mut().zip(track) {
            h[k] = p;
        }
    }
    let mut degenerate = 0;
    let mut lengths = [Vec::with_capacity(f), Vec::with_capacity(f)];
    let hand_pose: Vec<[[f64; 3]; 2 * HAND_ROTATIONS]> = hands
        .iter()
        .map(|h| {
            let mut out = [[0.0; 3]; 2 * HAND_ROTATIONS];
            for (i, side) in [Side::Left, Side::Right].into_iter().enumerate() {
                let kp: [[f64; 3]; HAND_KEYPOINTS] =
                    std::array::from_fn(|j| h[i * HAND_KEYPOINTS + j]);
                let ik = hand_ik::solve(&kp, side);
                degenerate += ik.degenerate;
                out[i * HAND_ROTATIONS..(i + 1) * HAND_ROTATIONS].copy_from_slice(&ik.pose);
                if let Some(l) = hand_ik::hand_length(&kp, side) {
                    lengths[i].push(l);
                }
            }
            out
        })
        .collect();
    let [ll, lr] = lengths;
    let info = CaptureInfo {
        body: fit.clone(),
        hands: tri_hands,
        body_frames_without_input: without_input,
        hand_points_filled: filled,
        hand_points: f * 2 * HAND_KEYPOINTS,
        degenerate_bones: degenerate,
        hand_length: [median(ll), median(lr)],
    };
    let motion = HumanMotion {
        fps,
        joints,
        local_rotations,
        hands,
        hand_pose,
        source: fit,
    };
    Ok((motion, info))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    use crate::hand_ik::{forward, CHILD, JOINTS};
    use ipet_core::npz::NpzOut;
    use nalgebra::{Rotation3, Unit, Vector3};

    /// Anatomical poses that vary with `t`: fingers flexion after spread, thumb swings (axis
    /// perpendicular to the rest bone), which the IK recovers exactly.
    fn anatomical_pose(side: Side, t: f64) -> [[f64; 3]; JOINTS] {
        let rest = hand_ik::rest_offsets(side);
        std::array::from_fn(|j| {
            let angle = 0.2 + 0.5 * (0.3 * t + j as f64).cos().abs();
            let r = if j < 12 {
                hand_ik::flex_spread(angle, 0.2 * (t + j as f64).sin(), side)
            } else {
                let a = rest[CHILD[j]].normalize();
                let v = Vector3::new(1.0, 0.3 * (t + j as f64).sin(), 0.2);
                Rotation3::from_axis_angle(&Unit::new_normalize(v - a * a.dot(&v)), angle)
            };
            let aa = r.scaled_axis();
            [aa.x, aa.y, aa.z]
        })
    }

    /// A fake captured session with float64 archives: `fit/body.npz` (one frame without input)
    /// and `triangulated/hands.npz` made by the hand FK, with NaN gaps.
    fn fake_session(dir: &Path, f: usize) -> Vec<[[[f64; 3]; JOINTS]; 2]> {
        let mut kp = ndarray::Array3::<f64>::zeros((f, smpl::COUNT, 3));
        let mut poses = ndarray::Array3::<f64>::zeros((f, smpl::COUNT, 3));
        let mut err = ndarray::Array1::<f64>::from_elem(f, 0.01);
        err[5] = f64::NAN;
        let mut pts = ndarray::Array3::<f64>::zeros((f, 2 * HAND_KEYPOINTS, 3));
        let mut truth = Vec::new();
        for t in 0..f {
            for j in 0..smpl::COUNT {
                kp[[t, j, 0]] = 0.01 * t as f64 + 0.05 * j as f64;
                kp[[t, j, 2]] = 1.0;
                poses[[t, j, 1]] = 0.001 * (t * j) as f64;
            }
            let mut both = [[[0.0; 3]; JOINTS]; 2];
            for (i, side) in [Side::Left, Side::Right].into_iter().enumerate() {
                let pose = anatomical_pose(side, t as f64 * 0.1 + i as f64);
                let frame = Rotation3::from_euler_angles(0.3, 0.1 * t as f64, -0.5 + i as f64);
                let hand = forward(&[i as f64 * 0.5, 0.0, 1.0], &frame, &pose, side, 0.19);
                for (j, p) in hand.iter().enumerate() {
                    for k in 0..3 {
                        pts[[t, i * HAND_KEYPOINTS + j, k]] = p[k];
                    }
                }
                both[i] = pose;
            }
            truth.push(both);
        }
        for t in 10..13 {
            pts[[t, 17, 1]] = f64::NAN; // left index tip lost for 3 frames
        }
        for j in 21..42 {
            pts[[20, j, 0]] = f64::NAN; // the right hand lost in frame 20
        }
        let parents = ndarray::Array1::from_iter(SMPL_PARENTS.iter().copied());
        std::fs::create_dir_all(dir.join("fit")).unwrap();
        std::fs::create_dir_all(dir.join("triangulated")).unwrap();
        NpzOut::new()
            .add("poses", poses)
            .add("keypoints", kp)
            .add("error", err)
            .add("parents", parents)
            .add("fps", ndarray::Array1::from_elem(1, 30.0f64))
            .write(&dir.join("fit/body.npz"))
            .unwrap();
        NpzOut::new()
            .add("points", pts)
            .write(&dir.join("triangulated/hands.npz"))
            .unwrap();
        truth
    }

    #[test]
    fn a_float64_capture_gives_fit_body_and_ik_hands() {
        let d = tempfile::tempdir().unwrap();
        let truth = fake_session(d.path(), 40);
        let (m, info) = read_capture(d.path(), 30.0).unwrap();
        assert_eq!(m.fps, 30.0);
        assert_eq!(m.joints.len(), 40);
        assert_eq!(info.body_frames_without_input, 1);
        assert!(m.joints[5][0][0].is_nan() && m.local_rotations[5][3][1].is_nan());
        assert!((m.joints[7][2][0] - 0.17).abs() < 1e-12);
        assert!((m.local_rotations[7][3][1] - 0.021).abs() < 1e-12);
        assert_eq!(
            (info.hand_points_filled, info.hand_points),
            (3 + 21, 40 * 42)
        );
        assert_eq!(info.degenerate_bones, 0);
        assert!((info.hand_length[0] - 0.19).abs() < 1e-9);
        assert!(m.hands.iter().flatten().flatten().all(|v| v.is_finite()));
        // anatomical poses are recovered exactly where nothing was filled
        for (t, both) in truth.iter().enumerate() {
            if (10..13).contains(&t) || t == 20 {
                continue;
            }
            for (i, pose) in both.iter().enumerate() {
                for (j, r) in pose.iter().enumerate() {
                    let got = m.hand_pose[t][i * HAND_ROTATIONS + j];
                    let e = (0..3).map(|k| (got[k] - r[k]).abs()).fold(0.0, f64::max);
                    assert!(e < 1e-9, "frame {t} hand {i} joint {}: {e}", j + 1);
                }
            }
        }
        assert!(info
            .line()
            .starts_with("human: capture (no gt/human.npz): body "));
        assert!(
            info.line().contains("24 of 1680 keypoints interpolated"),
            "{}",
            info.line()
        );

        // missing inputs name the command that writes them, on one line
        std::fs::remove_file(d.path().join("triangulated/hands.npz")).unwrap();
        let e = read_capture(d.path(), 30.0).unwrap_err().to_string();
        assert!(
            e.contains("triangulated/hands.npz: not found") && e.contains("--skeleton hands`"),
            "{e}"
        );
        std::fs::remove_file(d.path().join("fit/body.npz")).unwrap();
        std::fs::write(d.path().join("triangulated/body.npz"), b"").unwrap();
        let e = read_capture(d.path(), 30.0).unwrap_err().to_string();
        assert!(
            e.contains("fit/body.npz: not found") && e.contains(" --skeleton body` to fit"),
            "{e}"
        );
        std::fs::remove_file(d.path().join("triangulated/body.npz")).unwrap();
        let e = read_capture(d.path(), 30.0).unwrap_err().to_string();
        assert!(
            e.contains("ipet triangulate") && e.contains("ipet fit"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }

    #[test]
    fn a_body_fit_of_another_skeleton_or_a_never_seen_keypoint_is_refused() {
        let d = tempfile::tempdir().unwrap();
        fake_session(d.path(), 30);
        NpzOut::new()
            .add(
                "points",
                ndarray::Array3::<f32>::from_elem((30, 42, 3), f32::NAN),
            )
            .write(&d.path().join("triangulated/hands.npz"))
            .unwrap();
        let e = read_capture(d.path(), 30.0).unwrap_err().to_string();
        assert!(
            e.contains("keypoint 0 (left_wrist) has no estimate in any frame"),
            "{e}"
        );
        NpzOut::new()
            .add("poses", ndarray::Array3::<f32>::zeros((30, 27, 3)))
            .add("keypoints", ndarray::Array3::<f32>::zeros((30, 27, 3)))
            .write(&d.path().join("fit/body.npz"))
            .unwrap();
        let e = read_capture(d.path(), 30.0).unwrap_err().to_string();
        assert!(e.contains("`poses` has 27 joints, not SMPL's 24"), "{e}");
    }

    #[test]
    fn tracks_are_filled_linearly_and_held_at_the_ends() {
        let n = f64::NAN;
        let mut t = vec![
            [n; 3],
            [1.0, 0.0, 0.0],
            [n; 3],
            [n, 0.0, 0.0],
            [4.0, 3.0, 0.0],
            [n; 3],
        ];
        assert_eq!(fill_track(&mut t), Some(4));
        assert_eq!(t[0], [1.0, 0.0, 0.0]);
        assert_eq!(t[2], [2.0, 1.0, 0.0]);
        assert_eq!(t[3], [3.0, 2.0, 0.0]);
        assert_eq!(t[5], [4.0, 3.0, 0.0]);
        assert_eq!(fill_track(&mut [[n; 3], [n; 3]]), None);
        assert_eq!(fill_track(&mut [[0.5; 3]]), Some(0));
    }
}
