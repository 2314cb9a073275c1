//! The 3D result of triangulation, shared by every stage.

use ndarray::{Array2, Array3};

/// A triangulated clip: per frame and joint a 3D point and its quality.
#[derive(Debug, Clone, PartialEq)]
pub struct Track3d {
    /// (F, J, 3) world points (metres); NaN where not triangulated.
    pub points: Array3<f32>,
    /// (F, J) mean reprojection error over the views used (pixels); NaN where no point.
    pub error: Array2<f32>,
    /// (F, J) number of views used.
    pub n_views: Array2<u8>,
    /// (F, J) mean detector score of the views used.
    pub score: Array2<f32>,
    /// (F, J) isotropic position variance (m^2) of the measurement, from the views used and
    /// the reprojection error; NaN where no point. The RTS smoother uses it.
    pub variance: Array2<f32>,
    /// (F, J, C) 1 where camera c's observation was used for the point (an inlier).
    pub used: Array3<u8>,
    /// (F, J) how the point was obtained: [`source::NONE`] (no point), [`source::MEASURED`]
    /// (triangulated from this frame's detections), [`source::SMOOTHED`] (a smoother's or the
    /// refinement's estimate at a frame that was measured), [`source::FILLED`] (estimated at a
    /// frame without a measurement, inside a gap of at most `--max-gap` frames).
    pub source: Array2<u8>,
}

/// Values of [`Track3d::source`].
pub mod source {
    /// No point.
    pub const NONE: u8 = 0;
    /// Triangulated from the frame's own detections.
    pub const MEASURED: u8 = 1;
    /// Smoothed or refined at a measured frame.
    pub const SMOOTHED: u8 = 2;
    /// Estimated where the frame had no measurement (a short gap).
    pub const FILLED: u8 = 3;
    /// Names in value order (for reports).
    pub const NAMES: [&str; 4] = ["missing", "measured", "smoothed", "filled"];
}

impl Track3d {
    /// An all-NaN track for `cameras` cameras.
    pub fn empty(frames: usize, joints: usize, cameras: usize) -> Self {
        Self {
            points: Array3::from_elem((frames, joints, 3), f32::NAN),
            error: Array2::from_elem((frames, joints), f32::NAN),
            n_views: Array2::zeros((frames, joints)),
            score: Array2::zeros((frames, joints)),
            variance: Array2::from_elem((frames, joints), f32::NAN),
            used: Array3::zeros((frames, joints, cameras)),
            source: Array2::zeros((frames, joints)),
        }
    }

    /// Set every finite point's [`source`](Self::source) after a stage that re-estimates the
    /// points of `before`: measured or smoothed there -> [`source::SMOOTHED`], anything else ->
    /// [`source::FILLED`]; NaN points -> [`source::NONE`].
    pub fn mark_sources_after(&mut self, before: &Track3d) {
        for ((idx, s), b) in self.source.indexed_iter_mut().zip(before.source.iter()) {
            *s = if !self.points[[idx.0, idx.1, 0]].is_finite() {
                source::NONE
            } else if matches!(*b, source::MEASURED | source::SMOOTHED) {
                source::SMOOTHED
            } else {
                source::FILLED
            };
        }
    }

    /// Drop (NaN) every point that is not measured and does not lie in an interior gap of at
    /// most `max_gap` frames between two measured frames of its joint (`measured`, (F, J), from
    /// the triangulation stage): nothing is extrapolated or bridged further than `--max-gap`.
    /// Returns how many points were dropped.
    pub fn drop_beyond_gaps(&mut self, measured: &Array2<u8>, max_gap: usize) -> usize {
        let (frames, joints) = (self.frames(), self.joints());
        let mut dropped = 0;
        for j in 0..joints {
            let meas: Vec<usize> = (0..frames)
                .filter(|&f| measured[[f, j]] == source::MEASURED)
                .collect();
            let mut ok = vec![false; frames];
            for &f in &meas {
                ok[f] = true;
            }
            for w in meas.windows(2) {
                if w[1] - w[0] - 1 <= max_gap {
                    for v in ok.iter_mut().take(w[1]).skip(w[0] + 1) {
                        *v = true;
                    }
                }
            }
            for (f, &keep) in ok.iter().enumerate() {
                if !keep && self.has(f, j) {
                    for a in 0..3 {
                        self.points[[f, j, a]] = f32::NAN;
                    }
                    self.error[[f, j]] = f32::NAN;
                    self.variance[[f, j]] = f32::NAN;
                    self.n_views[[f, j]] = 0;
                    self.score[[f, j]] = 0.0;
                    self.used.slice_mut(ndarray::s![f, j, ..]).fill(0);
                    self.source[[f, j]] = source::NONE;
                    dropped += 1;
                }
            }
        }
        dropped
    }

    /// Fractions of the (F, J) entries by [`source`](Self::source) value (missing, measured,
    /// smoothed, filled).
    pub fn source_fractions(&self) -> [f64; 4] {
        let mut n = [0usize; 4];
        for &s in &self.source {
            n[(s as usize).min(3)] += 1;
        }
        let total = self.source.len().max(1) as f64;
        n.map(|k| k as f64 / total)
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.points.shape()[0]
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.points.shape()[1]
    }

    /// True if (frame, joint) has a finite point.
    pub fn has(&self, f: usize, j: usize) -> bool {
        self.points[[f, j, 0]].is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One joint over `n` frames, measured where `meas` is true, every frame with a point.
    fn filled_track(meas: &[bool]) -> (Track3d, Array2<u8>) {
        let mut t = Track3d::empty(meas.len(), 1, 1);
        let mut m = Array2::zeros((meas.len(), 1));
        for (f, &k) in meas.iter().enumerate() {
            t.points[[f, 0, 0]] = f as f32;
            t.points[[f, 0, 1]] = 0.0;
            t.points[[f, 0, 2]] = 0.0;
            if k {
                m[[f, 0]] = source::MEASURED;
            }
        }
        t.source.assign(&m);
        (t, m)
    }

    #[test]
    fn gaps_up_to_max_gap_are_kept_longer_ones_and_clip_ends_dropped() {
        // frames: 0-1 unmeasured (clip start), 2 measured, 3-5 gap of 3, 6 measured,
        // 7-11 gap of 5, 12 measured, 13-14 unmeasured (clip end)
        let meas: Vec<bool> = (0..15).map(|f| matches!(f, 2 | 6 | 12)).collect();
        let (mut t, m) = filled_track(&meas);
        let before = t.clone();
        t.mark_sources_after(&before);
        let dropped = t.drop_beyond_gaps(&m, 4);
        assert_eq!(dropped, 2 + 5 + 2);
        let kept: Vec<usize> = (0..15).filter(|&f| t.has(f, 0)).collect();
        assert_eq!(kept, vec![2, 3, 4, 5, 6, 12]);
        let src: Vec<u8> = (0..15).map(|f| t.source[[f, 0]]).collect();
        assert_eq!(src, vec![0, 0, 2, 3, 3, 3, 2, 0, 0, 0, 0, 0, 2, 0, 0]);
        let fr = t.source_fractions();
        assert!((fr[0] - 9.0 / 15.0).abs() < 1e-12 && (fr[3] - 3.0 / 15.0).abs() < 1e-12);
        // a longer --max-gap keeps the second gap too
        let (mut t2, m2) = filled_track(&meas);
        assert_eq!(t2.drop_beyond_gaps(&m2, 5), 4);
    }
}
