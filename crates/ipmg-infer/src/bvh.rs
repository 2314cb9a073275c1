//! BVH human motion: hierarchy + motion parser, forward kinematics, and the map from common
//! joint names (CMU, Mixamo, SMPL) to the 24 SMPL joints.
//!
//! BVH files are y-up; they are turned to ipet's z-up world with `(x, y, z) -> (x, -z, y)`.
//! Offsets are taken as metres unless the rest-pose height exceeds 10 units, in which case
//! they are centimetres. Global joint rotations give SMPL-parent-relative local rotations;
//! BVH files carry no MANO fingers, so hands are placed at the wrist/hand joints with a
//! neutral (zero) finger pose.

use crate::error::{GenError, Result};
use crate::human::{to_aa, HumanMotion, HAND_KEYPOINTS, HAND_ROTATIONS};
use ipet_core::skeleton::smpl;
use ipet_core::skeleton::Skeleton;
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::path::Path;

#[derive(Debug, Clone)]
struct Joint {
    name: String,
    parent: Option<usize>,
    offset: Vector3<f64>,
    channels: Vec<String>,
}

/// Aliases per SMPL joint, lower case, first match wins (Mixamo names are resolved first when
/// the file has `LeftArm`, where `LeftShoulder` is the clavicle).
fn aliases(mixamo: bool) -> [&'static [&'static str]; smpl::COUNT] {
    let (lc, rc, ls, rs): (&[&str], &[&str], &[&str], &[&str]) = if mixamo {
        (
            &["leftshoulder"],
            &["rightshoulder"],
            &["leftarm"],
            &["rightarm"],
        )
    } else {
        (
            &["leftcollar", "left_collar", "lcollar", "lclavicle"],
            &["rightcollar", "right_collar", "rcollar", "rclavicle"],
            &[
                "leftshoulder",
                "left_shoulder",
                "lshoulder",
                "leftarm",
                "lhumerus",
            ],
            &[
                "rightshoulder",
                "right_shoulder",
                "rshoulder",
                "rightarm",
                "rhumerus",
            ],
        )
    };
    [
        &["hips", "pelvis", "hip", "root"],
        &["lefthip", "left_hip", "leftupleg", "lthigh", "lfemur"],
        &["righthip", "right_hip", "rightupleg", "rthigh", "rfemur"],
        &["lowerback", "spine1", "spine", "abdomen", "lowerback"],
        &["leftknee", "left_knee", "leftleg", "lshin", "ltibia"],
        &["rightknee", "right_knee", "rightleg", "rshin", "rtibia"],
        &["chest", "spine2", "spine1", "upperback"],
        &["leftankle", "left_ankle", "leftfoot", "lfoot"],
        &["rightankle", "right_ankle", "rightfoot", "rfoot"],
        &["chest2", "spine3", "spine2", "thorax", "chest"],
        &["lefttoe", "left_foot", "lefttoebase", "ltoes"],
        &["righttoe", "right_foot", "righttoebase", "rtoes"],
        &["lowerneck", "neck", "neck1"],
        lc,
        rc,
        &["head", "upperneck"],
        ls,
        rs,
        &["leftelbow", "left_elbow", "leftforearm", "lradius"],
        &["rightelbow", "right_elbow", "rightforearm", "rradius"],
        &["leftwrist", "left_wrist", "lefthand", "lwrist"],
        &["rightwrist", "right_wrist", "righthand", "rwrist"],
        &[
            "lhand",
            "left_hand",
            "leftfingers",
            "lfingers",
            "lefthandindex1",
            "lhand",
        ],
        &[
            "rhand",
            "right_hand",
            "rightfingers",
            "rfingers",
            "righthandindex1",
            "rhand",
        ],
    ]
}

fn norm_name(s: &str) -> String {
    let s = s.rsplit(':').next().unwrap_or(s);
    s.to_ascii_lowercase()
}

/// Reads a BVH file into [`HumanMotion`] (SMPL 24 joints).
pub fn read_bvh(path: &Path) -> Result<HumanMotion> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| GenError::input(path, format!("cannot read ({e})")))?;
    let bad = |m: String| GenError::input(path, format!("{m}; not a valid BVH file"));
    let mut tok = text.split_whitespace().peekable();
    let mut joints: Vec<Joint> = Vec::new();
    let mut stack: Vec<Option<usize>> = Vec::new();
    let mut last: Option<usize> = None;
    let mut in_end = false;
    if tok.next() != Some("HIERARCHY") {
        return Err(bad("does not start with HIERARCHY".into()));
    }
    loop {
        let Some(t) = tok.next() else {
            return Err(bad("no MOTION section".into()));
        };
        match t {
            "ROOT" | "JOINT" => {
                let name = tok
                    .next()
                    .ok_or_else(|| bad("joint without a name".into()))?;
                joints.push(Joint {
                    name: name.to_string(),
                    parent: stack.last().copied().flatten(),
                    offset: Vector3::zeros(),
                    channels: Vec::new(),
                });
                last = Some(joints.len() - 1);
                in_end = false;
            }
            "End" => {
                tok.next();
                in_end = true;
            }
            "{" => stack.push(if in_end { None } else { last }),
            "}" => {
                stack.pop();
                in_end = false;
                last = stack.last().copied().flatten();
            }
            "OFFSET" => {
                let mut v = [0.0; 3];
                for x in v.iter_mut() {
                    *x = tok
                        .next()
                        .and_then(|s| s.parse::<f64>().ok())
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| bad("OFFSET needs 3 finite numbers".into()))?;
                }
                if !in_end {
                    if let Some(j) = last {
                        joints[j].offset = Vector3::new(v[0], v[1], v[2]);
                    }
                }
            }
            "CHANNELS" => {
                let n: usize = tok
                    .next()
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| bad("CHANNELS needs a count".into()))?;
                let j = last.ok_or_else(|| bad("CHANNELS outside a joint".into()))?;
                for _ in 0..n {
                    let c = tok.next().ok_or_else(|| bad("truncated CHANNELS".into()))?;
                    joints[j].channels.push(c.to_ascii_lowercase());
                }
            }
            "MOTION" => break,
            other => return Err(bad(format!("unexpected token `{other}` in HIERARCHY"))),
        }
    }
    let mut next_num = || -> Result<f64> {
        loop {
            match tok.next() {
                Some("Frames:") | Some("Frame") | Some("Time:") => continue,
                Some(s) => {
                    return s
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| bad(format!("`{s}` is not a finite number in MOTION")))
                }
                None => return Err(bad("MOTION data is truncated".into())),
            }
        }
    };
    let frames_f = next_num()?;
    if !(frames_f.is_finite() && frames_f >= 1.0 && frames_f.fract() == 0.0) {
        return Err(bad(format!(
            "Frames: {frames_f} is not a frame count (1, 2, ...)"
        )));
    }
    let frames = frames_f as usize;
    let dt = next_num()?;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(bad(format!("Frame Time {dt} is not positive")));
    }
    let nch: usize = joints.iter().map(|j| j.channels.len()).sum();
    let values = frames
        .checked_mul(nch)
        .ok_or_else(|| bad(format!("Frames: {frames} x {nch} channels is too large")))?;
    // every value takes at least two bytes of the file (a digit and a separator): a count the
    // file cannot hold is refused before anything is allocated for it
    if values > text.len() / 2 + 1 {
        return Err(bad(format!(
            "Frames: {frames} x {nch} channels = {values} numbers, but the file has {} bytes; the MOTION header claims more frames than it holds",
            text.len()
        )));
    }
    let mut data = Vec::with_capacity(values);
    for _ in 0..values {
        data.push(next_num()?);
    }
    // name mapping
    let names: Vec<String> = joints.iter().map(|j| norm_name(&j.name)).collect();
    let mixamo = names.iter().any(|n| n == "leftarm");
    let mut map = [usize::MAX; smpl::COUNT];
    for (s, al) in aliases(mixamo).iter().enumerate() {
        if let Some(j) = al.iter().find_map(|a| names.iter().position(|n| n == a)) {
            map[s] = j;
        }
    }
    let smpl = Skeleton::body().joints;
    let missing: Vec<&str> = map
        .iter()
        .enumerate()
        .filter(|(_, j)| **j == usize::MAX)
        .map(|(s, _)| smpl[s].as_str())
        .collect();
    if !missing.is_empty() {
        return Err(GenError::input(
            path,
            format!("wrong joint set: no BVH joint matches SMPL {missing:?}; rename the joints (CMU, Mixamo or SMPL names)"),
        ));
    }
    // scale: rest height
    let mut rest = vec![Vector3::zeros(); joints.len()];
    for (i, j) in joints.iter().enumerate() {
        rest[i] = j.parent.map(|p| rest[p]).unwrap_or_else(Vector3::zeros) + j.offset;
    }
    let ys: Vec<f64> = rest.iter().map(|p| p.y).collect();
    let height =
        ys.iter().cloned().fold(f64::MIN, f64::max) - ys.iter().cloned().fold(f64::MAX, f64::min);
    let scale = if height > 10.0 { 0.01 } else { 1.0 };
    let c = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
    let parents = Skeleton::body().parents;
    let mut m = HumanMotion {
        fps: rate_of(dt),
        joints: Vec::with_capacity(frames),
        local_rotations: Vec::with_capacity(frames),
        hands: Vec::with_capacity(frames),
        hand_pose: vec![[[0.0; 3]; 2 * HAND_ROTATIONS]; frames],
        source: path.to_path_buf(),
    };
    let mut gpos = vec![Vector3::zeros(); joints.len()];
    let mut grot = vec![Matrix3::identity(); joints.len()];
    for f in 0..frames {
        let mut k = f * nch;
        for (i, j) in joints.iter().enumerate() {
            let mut local_t = j.offset * scale;
            let mut r = Matrix3::identity();
            for ch in &j.channels {
                let v = data[k];
                k += 1;
                match ch.as_str() {
                    "xposition" => local_t.x = v * scale,
                    "yposition" => local_t.y = v * scale,
                    "zposition" => local_t.z = v * scale,
                    "xrotation" => {
                        r *= Rotation3::from_axis_angle(&Vector3::x_axis(), v.to_radians()).matrix()
                    }
                    "yrotation" => {
                        r *= Rotation3::from_axis_angle(&Vector3::y_axis(), v.to_radians()).matrix()
                    }
                    "zrotation" => {
                        r *= Rotation3::from_axis_angle(&Vector3::z_axis(), v.to_radians()).matrix()
                    }
                    _ => {}
                }
            }
            match j.parent {
                Some(p) => {
                    gpos[i] = gpos[p] + grot[p] * local_t;
                    grot[i] = grot[p] * r;
                }
                None => {
                    gpos[i] = local_t;
                    grot[i] = r;
                }
            }
        }
        let pz = |i: usize| {
            let v = c * gpos[i];
            [v.x, v.y, v.z]
        };
        let rz = |i: usize| c * grot[i] * c.transpose();
        let jp: [[f64; 3]; smpl::COUNT] = std::array::from_fn(|s| pz(map[s]));
        let lr: [[f64; 3]; smpl::COUNT] = std::array::from_fn(|s| {
            let g = rz(map[s]);
            match parents[s] {
                Some(p) => to_aa(&(rz(map[p]).transpose() * g)),
                None => to_aa(&g),
            }
        });
        let hands: [[f64; 3]; 2 * HAND_KEYPOINTS] = std::array::from_fn(|h| {
            let (wrist, hand) = if h < HAND_KEYPOINTS {
                (20, 22)
            } else {
                (21, 23)
            };
            if h % HAND_KEYPOINTS == 0 {
                jp[wrist]
            } else {
                jp[hand]
            }
        });
        m.joints.push(jp);
        m.local_rotations.push(lr);
        m.hands.push(hands);
    }
    Ok(m)
}

/// Frames per second of a `Frame Time` of `dt` s. Files write the frame time rounded (CMU:
/// `0.008333` for 120 fps, 1 / 0.008333 = 120.0048): a rate within 0.05 % of a whole number
/// (or of the NTSC rates 24, 30, 60 x 1000/1001) is taken as that rate.
pub fn rate_of(dt: f64) -> f64 {
    let fps = 1.0 / dt;
    let whole = fps.round();
    let ntsc = (fps * 1001.0 / 1000.0).round() * 1000.0 / 1001.0;
    if whole >= 1.0 && (fps - whole).abs() <= 5e-4 * fps {
        whole
    } else if ntsc >= 1.0 && (fps - ntsc).abs() <= 5e-5 * fps {
        ntsc
    } else {
        fps
    }
}

#[cfg(test)]
mod rate_tests {
    use super::rate_of;

    #[test]
    fn rounded_frame_times_give_the_rate_they_stand_for() {
        assert_eq!(rate_of(0.008333), 120.0); // CMU mocap
        assert_eq!(rate_of(0.0166667), 60.0);
        assert_eq!(rate_of(0.0333667), 30000.0 / 1001.0); // NTSC 29.97
        assert_eq!(rate_of(0.0125), 80.0);
        let odd = rate_of(0.0142);
        assert!((odd - 1.0 / 0.0142).abs() < 1e-12, "{odd}"); // 70.42 stays as it is
    }
}
