//! View cameras: a capture camera of `calibration.toml` (with its distortion) or an orbit
//! camera around a target, both in OpenCV form (x right, y down, z forward) as the shaders
//! project them.

use crate::error::{Result, ViewerError};
use glam::Vec3;
use ipet_core::Camera;

/// A camera the shaders can project through.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewCamera {
    /// World-to-camera rotation, rows.
    pub rot: [[f32; 3]; 3],
    /// World-to-camera translation (m).
    pub t: [f32; 3],
    /// Focal lengths and principal point (pixels of `size`).
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// Skew `K[0][1]`.
    pub skew: f32,
    /// OpenCV distortion `(k1, k2, p1, p2, k3)`; all zero for orbit cameras.
    pub dist: [f32; 5],
    /// Image size the intrinsics refer to (pixels).
    pub size: [u32; 2],
    /// Near and far depth (m).
    pub near: f32,
    pub far: f32,
}

/// [`Orbit::frame_points`] backs off this factor beyond the tightest fit, leaving room for
/// the tile's labels and the joints' discs.
pub const FRAME_MARGIN: f32 = 1.15;

/// Orbit parameters: azimuth and elevation in degrees, distance in metres, target point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    /// Azimuth (deg), 0 = looking from +x towards the target, counter-clockwise seen from above.
    pub azimuth: f32,
    /// Elevation above the horizon (deg).
    pub elevation: f32,
    /// Distance from the target (m).
    pub distance: f32,
    /// Point looked at (world m).
    pub target: [f32; 3],
    /// Vertical field of view (deg).
    pub fov_y: f32,
}

impl Default for Orbit {
    fn default() -> Self {
        Self {
            azimuth: -60.0,
            elevation: 25.0,
            distance: 6.0,
            target: [0.0, 0.0, 0.6],
            fov_y: 40.0,
        }
    }
}

impl Orbit {
    /// Camera centre (world m).
    pub fn eye(&self) -> Vec3 {
        let (az, el) = (self.azimuth.to_radians(), self.elevation.to_radians());
        Vec3::from(self.target)
            + self.distance * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
    }

    /// The view camera for an output of `size` pixels.
    pub fn camera(&self, size: [u32; 2]) -> ViewCamera {
        let eye = self.eye();
        let target = Vec3::from(self.target);
        let z = (target - eye).normalize_or(Vec3::X);
        let up = if z.z.abs() > 0.999 { Vec3::Y } else { Vec3::Z };
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        let rot = [x.to_array(), y.to_array(), z.to_array()];
        let t = [-x.dot(eye), -y.dot(eye), -z.dot(eye)];
        let f = size[1] as f32 * 0.5 / (self.fov_y.to_radians() * 0.5).tan();
        let far = (self.distance * 4.0).max(60.0);
        ViewCamera {
            rot,
            t,
            fx: f,
            fy: f,
            cx: (size[0] as f32 - 1.0) * 0.5,
            cy: (size[1] as f32 - 1.0) * 0.5,
            skew: 0.0,
            dist: [0.0; 5],
            size,
            near: (self.distance * 0.01).clamp(0.01, 0.1),
            far,
        }
    }

    /// Move the target and distance so that every point of `points` is in view, as large as
    /// the view allows, from the current azimuth and elevation (`aspect` = width / height).
    ///
    /// Exact for the pinhole: with the view axes right `x`, up `y`, forward `z` and the
    /// target at the centre of the points' extents along `x` and `y`, a point at `(x, y, z)`
    /// relative to the target is inside when `|x| <= (D + z) tan(h_x)` and `|y| <= (D + z)
    /// tan(h_y)`; `D` is the smallest distance meeting that for every point, times
    /// [`FRAME_MARGIN`].
    /// Unlike [`Orbit::frame_sphere`] a tall human beside a small dog does not leave the
    /// frame's corners empty. Returns false (nothing moved) without finite points.
    pub fn frame_points(&mut self, points: &[Vec3], aspect: f32) -> bool {
        let pts: Vec<Vec3> = points.iter().copied().filter(|p| p.is_finite()).collect();
        if pts.is_empty() {
            return false;
        }
        let (az, el) = (self.azimuth.to_radians(), self.elevation.to_radians());
        let back = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let fwd = -back;
        let right = fwd.cross(Vec3::Z).normalize_or(Vec3::Y);
        let up = right.cross(fwd);
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for p in &pts {
            let q = Vec3::new(p.dot(right), p.dot(up), p.dot(fwd));
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let mid = (lo + hi) * 0.5;
        let target = right * mid.x + up * mid.y + fwd * mid.z;
        let ty = (self.fov_y.to_radians() * 0.5).tan();
        let tx = ty * aspect;
        let mut d = 0.05f32;
        for p in &pts {
            let r = *p - target;
            let (x, y, z) = (r.dot(right), r.dot(up), r.dot(fwd));
            d = d.max(x.abs() / tx - z).max(y.abs() / ty - z);
        }
        self.target = target.to_array();
        self.distance = d * FRAME_MARGIN;
        true
    }

    /// Move the target and distance so the sphere (`center`, `radius`) fills the view.
    pub fn frame_sphere(&mut self, center: Vec3, radius: f32, aspect: f32) {
        let half =
            (self.fov_y.to_radians() * 0.5).min((self.fov_y.to_radians() * 0.5 * aspect).atan());
        let half = half.max(0.05);
        self.target = center.to_array();
        self.distance = (radius.max(0.05) / half.sin()) * 1.05;
    }
}

impl ViewCamera {
    /// A calibrated capture camera, its intrinsics scaled to an output of `size` pixels.
    pub fn from_capture(c: &Camera, size: [u32; 2]) -> Self {
        let sx = size[0] as f64 / c.size[0].max(1) as f64;
        let sy = size[1] as f64 / c.size[1].max(1) as f64;
        let r = c.rotation();
        let rot = [
            [r[(0, 0)] as f32, r[(0, 1)] as f32, r[(0, 2)] as f32],
            [r[(1, 0)] as f32, r[(1, 1)] as f32, r[(1, 2)] as f32],
            [r[(2, 0)] as f32, r[(2, 1)] as f32, r[(2, 2)] as f32],
        ];
        // Pixel centres: u' + 0.5 = (u + 0.5) * s.
        let scale_c = |c: f64, s: f64| ((c + 0.5) * s - 0.5) as f32;
        // Depth range from the camera's distance to the world origin (anipose rigs may be in
        // mm): near = 1% and far = 50x of that distance.
        let d = c.tvec.norm().max(1e-3) as f32;
        ViewCamera {
            rot,
            t: [c.tvec[0] as f32, c.tvec[1] as f32, c.tvec[2] as f32],
            fx: (c.k[(0, 0)] * sx) as f32,
            fy: (c.k[(1, 1)] * sy) as f32,
            cx: scale_c(c.k[(0, 2)], sx),
            cy: scale_c(c.k[(1, 2)], sy),
            skew: (c.k[(0, 1)] * sx) as f32,
            dist: [
                c.dist[0] as f32,
                c.dist[1] as f32,
                c.dist[2] as f32,
                c.dist[3] as f32,
                c.dist[4] as f32,
            ],
            size,
            near: d * 0.01,
            far: d * 50.0,
        }
    }

    /// Camera coordinates of a world point.
    pub fn to_camera(&self, p: [f32; 3]) -> Vec3 {
        let v = Vec3::from(p);
        Vec3::new(
            Vec3::from(self.rot[0]).dot(v) + self.t[0],
            Vec3::from(self.rot[1]).dot(v) + self.t[1],
            Vec3::from(self.rot[2]).dot(v) + self.t[2],
        )
    }

    /// Pixel of a world point as the shaders compute it (`None` behind the near plane).
    pub fn project(&self, p: [f32; 3]) -> Option<[f32; 2]> {
        let c = self.to_camera(p);
        if c.z <= self.near {
            return None;
        }
        let (mut x, mut y) = (c.x / c.z, c.y / c.z);
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        if self.has_distortion() && r2 < 2.5 {
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            x = xd;
            y = yd;
        }
        Some([self.fx * x + self.skew * y + self.cx, self.fy * y + self.cy])
    }

    /// True when any distortion coefficient is non-zero.
    pub fn has_distortion(&self) -> bool {
        self.dist.iter().any(|&d| d != 0.0)
    }

    /// Camera centre in world coordinates.
    pub fn center(&self) -> Vec3 {
        let t = Vec3::from(self.t);
        -(Vec3::from(self.rot[0]) * t.x
            + Vec3::from(self.rot[1]) * t.y
            + Vec3::from(self.rot[2]) * t.z)
    }

    /// The 32 floats of the shaders' `Camera` uniform (see `shaders/common.wgsl`).
    #[rustfmt::skip]
    pub fn uniform(&self, encode_srgb: bool) -> [f32; 32] {
        let r = &self.rot;
        // Light from above-left of the viewer, in camera axes (y down).
        let l = Vec3::new(-0.35, -0.6, -0.72).normalize();
        [
            r[0][0], r[0][1], r[0][2], self.t[0],
            r[1][0], r[1][1], r[1][2], self.t[1],
            r[2][0], r[2][1], r[2][2], self.t[2],
            self.fx, self.fy, self.cx, self.cy,
            self.dist[0], self.dist[1], self.dist[2], self.dist[3],
            self.dist[4], self.skew, if self.has_distortion() { 1.0 } else { 0.0 },
            if encode_srgb { 1.0 } else { 0.0 },
            self.size[0] as f32, self.size[1] as f32, self.near, self.far,
            l.x, l.y, l.z, 0.35,
        ]
    }
}

/// Where `ipet render` looks from.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSpec {
    /// Frame everything shown from the default orbit angles.
    Auto,
    /// `orbit:AZ,EL[,DIST[,X,Y,Z]]`: degrees, metres; missing distance/target are framed.
    Orbit {
        azimuth: f32,
        elevation: f32,
        distance: Option<f32>,
        target: Option<[f32; 3]>,
    },
    /// `capture:NAME`: a camera of the session's calibration.
    Capture(String),
}

impl CameraSpec {
    /// Parse `auto`, `orbit:AZ,EL[,DIST[,X,Y,Z]]` or `capture:NAME`.
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || {
            ViewerError::Usage(format!(
                "--camera `{s}`: expected auto, capture:NAME (e.g. capture:cam03) or orbit:AZ,EL[,DIST[,X,Y,Z]] (degrees, metres)"
            ))
        };
        if s == "auto" {
            return Ok(Self::Auto);
        }
        if let Some(name) = s.strip_prefix("capture:") {
            if name.is_empty() {
                return Err(bad());
            }
            return Ok(Self::Capture(name.to_string()));
        }
        if let Some(rest) = s.strip_prefix("orbit:") {
            let v: Vec<f32> = rest
                .split(',')
                .map(|x| x.trim().parse::<f32>().map_err(|_| bad()))
                .collect::<Result<_>>()?;
            if !(v.len() == 2 || v.len() == 3 || v.len() == 6) || v.iter().any(|x| !x.is_finite()) {
                return Err(bad());
            }
            if v.len() >= 3 && v[2] <= 0.0 {
                return Err(bad());
            }
            return Ok(Self::Orbit {
                azimuth: v[0],
                elevation: v[1],
                distance: v.get(2).copied(),
                target: (v.len() == 6).then(|| [v[3], v[4], v[5]]),
            });
        }
        Err(bad())
    }
}

/// Centre and radius of the finite points (`None` when there is none).
pub fn bounding_sphere<'a>(points: impl Iterator<Item = &'a [f32; 3]>) -> Option<(Vec3, f32)> {
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    let mut any = false;
    let pts: Vec<Vec3> = points
        .map(|p| Vec3::from(*p))
        .filter(|p| p.is_finite())
        .collect();
    for p in &pts {
        lo = lo.min(*p);
        hi = hi.max(*p);
        any = true;
    }
    if !any {
        return None;
    }
    let c = (lo + hi) * 0.5;
    let r = pts.iter().map(|p| (*p - c).length()).fold(0.0f32, f32::max);
    Some((c, r))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn capture_projection_matches_ipet_core() {
        let k = Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1150.0, 539.5, 0.0, 0.0, 1.0);
        let cam = Camera::look_at(
            "c",
            [1920, 1080],
            k,
            [-0.12, 0.05, 0.0008, -0.0005, -0.01],
            Vector3::new(4.0, -3.0, 2.0),
            Vector3::new(0.0, 0.0, 0.5),
            Vector3::z(),
        );
        let v = ViewCamera::from_capture(&cam, [1920, 1080]);
        for p in [[0.0, 0.0, 0.5], [0.8, -0.4, 0.2], [-1.0, 1.2, 1.5]] {
            let want = cam
                .project(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .unwrap();
            let got = v.project(p).unwrap();
            assert!((got[0] as f64 - want[0]).abs() < 1e-2, "{got:?} {want:?}");
            assert!((got[1] as f64 - want[1]).abs() < 1e-2, "{got:?} {want:?}");
        }
        // Half size: pixel centres scale as (u + 0.5) / 2 - 0.5.
        let h = ViewCamera::from_capture(&cam, [960, 540]);
        let (a, b) = (
            v.project([0.3, 0.2, 0.9]).unwrap(),
            h.project([0.3, 0.2, 0.9]).unwrap(),
        );
        assert!(((a[0] + 0.5) / 2.0 - 0.5 - b[0]).abs() < 1e-3);
    }

    #[test]
    fn orbit_looks_at_its_target() {
        let o = Orbit::default();
        let c = o.camera([640, 480]);
        let p = c.project(o.target).unwrap();
        assert!((p[0] - 319.5).abs() < 1e-3 && (p[1] - 239.5).abs() < 1e-3);
        assert!((c.center() - o.eye()).length() < 1e-4);
        // A point above the target appears above the image centre (y down).
        let up = c
            .project([o.target[0], o.target[1], o.target[2] + 0.5])
            .unwrap();
        assert!(up[1] < 239.5);
    }

    #[test]
    fn camera_spec_parses() {
        assert_eq!(
            CameraSpec::parse("capture:cam03").unwrap(),
            CameraSpec::Capture("cam03".into())
        );
        assert_eq!(
            CameraSpec::parse("orbit:30,20,5,0,0,1").unwrap(),
            CameraSpec::Orbit {
                azimuth: 30.0,
                elevation: 20.0,
                distance: Some(5.0),
                target: Some([0.0, 0.0, 1.0])
            }
        );
        assert!(CameraSpec::parse("orbit:30").is_err());
        assert!(CameraSpec::parse("orbit:30,20,-1").is_err());
        assert!(CameraSpec::parse("front").is_err());
    }
}
