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
        }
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
