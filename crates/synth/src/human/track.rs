//! The output arrays of [`super::animate_human`], filled frame by frame.

use super::hands::{fk_hand, FingerPose};
use super::joint::*;
use super::math::{mirror_q, quat_from_matrix, v_finite};
use super::skeleton::{fk_body, read_row, ARMS};
use super::{HumanTrack, Q, V3};
use nalgebra::Matrix3;
use ndarray::{Array2, Array3, Array4};

/// `v` rounded to f32 as it is stored, back in f64.
fn as_stored(v: V3) -> V3 {
    V3::new(v.x as f32 as f64, v.y as f32 as f64, v.z as f32 as f64)
}

/// The output arrays being filled, frame by frame. Positions are derived from the stored
/// (f32) rotations and translations so that FK on the files reproduces them.
#[derive(Debug)]
pub(super) struct Track {
    joints: Array3<f32>,
    rest_offsets: Array2<f32>,
    /// `rest_offsets` as stored, in f64.
    rest_stored: [V3; 24],
    local_rotations: Array3<f32>,
    root_translation: Array2<f32>,
    hands: Array3<f32>,
    hand_pose: Array4<f32>,
    ego_position: Array2<f32>,
    ego_rvec: Array2<f32>,
}

impl Track {
    /// Zeroed arrays for `n` frames, with the rest offsets `rest` (metres).
    pub(super) fn new(n: usize, rest: &[V3; 24]) -> Self {
        let mut rest_offsets = Array2::<f32>::zeros((24, 3));
        let mut rest_stored = [V3::zeros(); 24];
        for (j, r) in rest.iter().enumerate() {
            for k in 0..3 {
                rest_offsets[[j, k]] = r[k] as f32;
            }
            rest_stored[j] = read_row(rest_offsets.view(), j);
        }
        Self {
            joints: Array3::<f32>::zeros((n, 24, 3)),
            rest_offsets,
            rest_stored,
            local_rotations: Array3::<f32>::zeros((n, 24, 3)),
            root_translation: Array2::<f32>::zeros((n, 3)),
            hands: Array3::<f32>::zeros((n, 42, 3)),
            hand_pose: Array4::<f32>::zeros((n, 2, 15, 3)),
            ego_position: Array2::<f32>::zeros((n, 3)),
            ego_rvec: Array2::<f32>::zeros((n, 3)),
        }
    }

    /// Stores frame `f`'s local rotations (non-finite ones as identity) and pelvis position
    /// (`fallback` where it is not finite), then runs FK on the stored values into `joints`.
    /// Returns the global joint positions (metres) and rotations.
    pub(super) fn store_body(
        &mut self,
        f: usize,
        local: &[Q; 24],
        pelvis: V3,
        fallback: V3,
    ) -> ([V3; 24], [Q; 24]) {
        let mut rots = [Q::identity(); 24];
        for (j, q) in local.iter().enumerate() {
            let w = q.scaled_axis();
            let w = if v_finite(&w) { w } else { V3::zeros() };
            for k in 0..3 {
                self.local_rotations[[f, j, k]] = w[k] as f32;
            }
            rots[j] = Q::from_scaled_axis(as_stored(w));
        }
        let pelvis = if v_finite(&pelvis) { pelvis } else { fallback };
        for k in 0..3 {
            self.root_translation[[f, k]] = pelvis[k] as f32;
        }
        let (positions, rotations) = fk_body(&self.rest_stored, &rots, as_stored(pelvis));
        for (j, pj) in positions.iter().enumerate() {
            for k in 0..3 {
                self.joints[[f, j, k]] = pj[k] as f32;
            }
        }
        (positions, rotations)
    }

    /// Stores frame `f`'s finger poses (left, right; the right mirrored) and the MANO
    /// keypoints from hand FK at the body's wrists (`positions`, `rotations`: global joint positions and
    /// rotations).
    pub(super) fn store_hands(
        &mut self,
        f: usize,
        fingers: &[FingerPose; 2],
        hand_rest: &[[V3; 21]; 2],
        positions: &[V3; 24],
        rotations: &[Q; 24],
    ) {
        for (h, fp) in fingers.iter().enumerate() {
            let locals = fp.locals_left();
            let mut pose = [Q::identity(); 15];
            for (m, q) in locals.iter().enumerate() {
                let q = if h == 0 { *q } else { mirror_q(*q) };
                let w = q.scaled_axis();
                for k in 0..3 {
                    self.hand_pose[[f, h, m, k]] = w[k] as f32;
                }
                pose[m] = Q::from_scaled_axis(as_stored(w));
            }
            let wrist = ARMS[h][3];
            let keypoints = fk_hand(&hand_rest[h], &pose, positions[wrist], rotations[wrist]);
            for (m, pm) in keypoints.iter().enumerate() {
                for k in 0..3 {
                    self.hands[[f, h * 21 + m, k]] = pm[k] as f32;
                }
            }
        }
    }

    /// Stores frame `f`'s glasses camera: centre at `ego_offset` (head frame, metres) from
    /// the head joint, OpenCV axes x = −head y (right), y = −head z (down), z = head x (gaze),
    /// as the world→camera Rodrigues vector.
    pub(super) fn store_ego(
        &mut self,
        f: usize,
        positions: &[V3; 24],
        rotations: &[Q; 24],
        ego_offset: V3,
    ) {
        let g_head = rotations[HEAD];
        let centre = positions[HEAD] + g_head * ego_offset;
        let xc = -(g_head * V3::y());
        let yc = -(g_head * V3::z());
        let zc = g_head * V3::x();
        let r_wc = Matrix3::from_rows(&[xc.transpose(), yc.transpose(), zc.transpose()]);
        let rvec = quat_from_matrix(r_wc).scaled_axis();
        for k in 0..3 {
            self.ego_position[[f, k]] = centre[k] as f32;
            self.ego_rvec[[f, k]] = rvec[k] as f32;
        }
    }

    /// The finished track.
    pub(super) fn into_track(self) -> HumanTrack {
        HumanTrack {
            joints: self.joints,
            rest_offsets: self.rest_offsets,
            local_rotations: self.local_rotations,
            root_translation: self.root_translation,
            hands: self.hands,
            hand_pose: self.hand_pose,
            ego_position: self.ego_position,
            ego_rvec: self.ego_rvec,
        }
    }
}
