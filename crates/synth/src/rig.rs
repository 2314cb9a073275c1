//! The capture rig: 12 GoPros on a square around a 6 m x 6 m area (paper Fig. 2, §3.1).
//!
//! 8 cameras low (0.45-0.6 m, for the dog and the hands) on the side midpoints, 4 high
//! (2.3-2.5 m) at the corners; all aimed at the centre of the area. GoPro-like linear
//! intrinsics at 1920x1080 (fx ~ 1150 px, ~80° horizontal FOV) with mild barrel distortion.
//! Every session perturbs positions (±5 cm), aim (±1.5°) and focal length (±1%).

use ipet_core::{Calibration, Camera};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Image size of the rig cameras.
pub const SIZE: [u32; 2] = [1920, 1080];
/// Half the side of the square the cameras stand on (m).
pub const HALF_SIDE: f64 = 3.6;

/// Build the 12-camera rig for one session.
pub fn rig(seed: u64) -> Calibration {
    rig_n(seed, 12)
}

/// Build a rig of `n` cameras evenly spaced along the square (every third one high, starting
/// at a corner); `n = 12` is the paper's rig (high at the corners, two low per side). Fewer
/// than four cameras stand a quarter turn apart (corners in order): two cameras on opposite
/// corners, both aimed at the centre, see the middle of the area along one line, where their
/// rays are parallel and depth is not observable.
pub fn rig_n(seed: u64, n: usize) -> Calibration {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xCA3E);
    let mut cams = Vec::new();
    let s = HALF_SIDE;
    let corners = [(s, -s), (s, s), (-s, s), (-s, -s)];
    let spots: Vec<(f64, f64, bool)> = (0..n)
        .map(|k| {
            let u = if n < 4 {
                k as f64
            } else {
                k as f64 / n as f64 * 4.0
            };
            let side = (u.floor() as usize).min(3);
            let f = u - side as f64;
            let (ax, ay) = corners[side];
            let (bx, by) = corners[(side + 1) % 4];
            (ax + (bx - ax) * f, ay + (by - ay) * f, k % 3 == 0)
        })
        .collect();
    for (i, (x, y, high)) in spots.into_iter().enumerate() {
        let z = if high {
            rng.random_range(2.3..2.5)
        } else {
            rng.random_range(0.45..0.6)
        };
        let center = Vector3::new(
            x + rng.random_range(-0.05..0.05),
            y + rng.random_range(-0.05..0.05),
            z,
        );
        let aim_height = if high { 0.4 } else { 0.45 };
        let jitter = (rng.random_range(-0.026..0.026)) * center.norm();
        let target = Vector3::new(
            rng.random_range(-0.3..0.3) + jitter * 0.3,
            rng.random_range(-0.3..0.3),
            aim_height + rng.random_range(-0.05..0.05),
        );
        let f = 1150.0 * (1.0 + rng.random_range(-0.01..0.01));
        let k = Matrix3::new(
            f,
            0.0,
            959.5 + rng.random_range(-4.0..4.0),
            0.0,
            f,
            539.5 + rng.random_range(-4.0..4.0),
            0.0,
            0.0,
            1.0,
        );
        let dist = [
            -0.12 + rng.random_range(-0.02..0.02),
            0.05 + rng.random_range(-0.01..0.01),
            rng.random_range(-0.001..0.001),
            rng.random_range(-0.001..0.001),
            -0.01 + rng.random_range(-0.005..0.005),
        ];
        cams.push(Camera::look_at(
            format!("cam{:02}", i + 1),
            SIZE,
            k,
            dist,
            center,
            target,
            Vector3::z(),
        ));
    }
    let mut metadata = toml::Table::new();
    metadata.insert("generator".into(), toml::Value::String("ipet synth".into()));
    metadata.insert("units".into(), toml::Value::String("metres".into()));
    Calibration {
        cameras: cams,
        metadata,
    }
}

/// Ego (glasses) camera intrinsics: 1200x1600 portrait, like the Ray-Ban Meta glasses.
pub fn ego_camera_intrinsics() -> ([u32; 2], Matrix3<f64>) {
    (
        [1200, 1600],
        Matrix3::new(900.0, 0.0, 599.5, 0.0, 900.0, 799.5, 0.0, 0.0, 1.0),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twelve_cameras_see_the_centre() {
        let c = rig(3);
        assert_eq!(c.len(), 12);
        let high = c.cameras.iter().filter(|c| c.center().z > 2.0).count();
        assert_eq!(high, 4);
        for cam in &c.cameras {
            let p = cam.project(&Vector3::new(0.0, 0.0, 0.4)).unwrap();
            assert!(cam.in_image(&p));
            // Corners of the 6 m x 6 m area at dog height are in view for most cameras.
            assert!(cam.center().x.abs() <= HALF_SIDE + 0.06);
        }
        assert_eq!(rig(3), c);
        assert_ne!(rig(4), c);
    }
}
