//! Which 2D observations of a point the reprojection term counts (module documentation,
//! "reprojection"), and the mean reprojection error (px) of the refined track over them.

use super::{point_of, RefineInput};
use crate::track::Track3d;
use ipet_core::Camera;
use nalgebra::{Vector2, Vector3};
use ndarray::{Array3, ArrayView3};
use rayon::prelude::*;

/// One selected 2D observation.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sel {
    pub(super) cam: usize,
    pub(super) uv: Vector2<f64>,
    pub(super) score: f64,
}

/// The usable observation arrays and the inlier marks.
pub(super) struct Views<'a> {
    /// (camera index, observations) for the arrays whose shape matches the track.
    list: Vec<(usize, ArrayView3<'a, f32>)>,
    used: &'a Array3<u8>,
    /// The init carries inlier marks (it came from the robust stage): a point with no view
    /// marked was rejected there (or filled by the smoother), so its observations are not
    /// trusted and only the priors place it.
    marked: bool,
    cams: &'a [Camera],
}

/// Gate (px) for the observations of a point the robust stage did not mark: only views within
/// this distance of the point's starting estimate (interpolated or smoothed) are used.
pub const UNMARKED_GATE_PX: f64 = 15.0;

impl<'a> Views<'a> {
    pub(super) fn new(input: &RefineInput<'a>) -> Self {
        let (f, j) = (input.init.frames(), input.init.joints());
        let list = input
            .observations
            .iter()
            .enumerate()
            .take(input.cameras.len())
            .filter(|(_, o)| {
                let s = o.shape();
                s[0] == f && s[1] == j && s[2] >= 3
            })
            .map(|(c, o)| (c, o.view()))
            .collect();
        Self {
            list,
            used: &input.init.used,
            marked: input.init.used.iter().any(|&u| u == 1),
            cams: input.cameras,
        }
    }

    /// The views of point (f, j): the finite observations with a positive score marked used in
    /// `init`; when `init` carries no marks at all (a track from elsewhere), all finite ones;
    /// for a point without marks in a marked track (rejected by the robust stage, or filled
    /// by the smoother), the views within [`UNMARKED_GATE_PX`] of its estimate `x` (none
    /// without an estimate).
    pub(super) fn select(&self, f: usize, j: usize, x: Option<&Vector3<f64>>, out: &mut Vec<Sel>) {
        out.clear();
        let ncu = self.used.shape()[2];
        let mut any_used = false;
        for (cam, o) in &self.list {
            let cam = *cam;
            let (u, v, s) = (o[[f, j, 0]], o[[f, j, 1]], o[[f, j, 2]]);
            if !(u.is_finite() && v.is_finite() && s.is_finite() && s > 0.0) {
                continue;
            }
            if cam < ncu && self.used[[f, j, cam]] == 1 {
                any_used = true;
            }
            out.push(Sel {
                cam,
                uv: Vector2::new(u as f64, v as f64),
                score: s as f64,
            });
        }
        if any_used {
            out.retain(|s| s.cam < ncu && self.used[[f, j, s.cam]] == 1);
        } else if self.marked {
            match x {
                Some(x) => out.retain(|s| {
                    self.cams
                        .get(s.cam)
                        .and_then(|c| c.project(x))
                        .map(|p| (p - s.uv).norm() < UNMARKED_GATE_PX)
                        .unwrap_or(false)
                }),
                None => out.clear(),
            }
        }
    }

    /// Set `track.error` to the mean reprojection error (px) of every point over its views
    /// ([`Self::select`] at the point), NaN for points without a position or any view.
    pub(super) fn reprojection_errors(&self, track: &mut Track3d) {
        let (frames, joints) = (track.frames(), track.joints());
        let errors: Vec<Vec<f32>> = (0..frames)
            .into_par_iter()
            .map(|f| {
                let mut sel = Vec::new();
                (0..joints)
                    .map(|j| {
                        let Some(p) = point_of(track, f, j) else {
                            return f32::NAN;
                        };
                        self.select(f, j, Some(&p), &mut sel);
                        let (mut sum, mut n) = (0.0, 0usize);
                        for s in &sel {
                            if let Some(px) = self.cams[s.cam].project(&p) {
                                sum += (px - s.uv).norm();
                                n += 1;
                            }
                        }
                        if n > 0 {
                            (sum / n as f64) as f32
                        } else {
                            f32::NAN
                        }
                    })
                    .collect()
            })
            .collect();
        for (f, row) in errors.iter().enumerate() {
            for (j, &e) in row.iter().enumerate() {
                track.error[[f, j]] = e;
            }
        }
    }
}
