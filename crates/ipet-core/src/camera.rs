//! Pinhole camera with OpenCV's 5-coefficient distortion `(k1, k2, p1, p2, k3)`.
//!
//! Conventions (OpenCV, and anipose's `calibration.toml`):
//! `x_cam = R(rvec) * X_world + t`, camera looks along +z, x right, y down; `R` from the
//! Rodrigues vector `rvec`; pixel `(u, v)` with `(0, 0)` the centre of the top-left pixel.
//! Units of `t` are the units of the world points (ipet's synthetic data: metres).

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

/// Tolerance of [`Camera::undistort_normalized`]: the returned normalised point re-distorts to
/// the input within this distance (normalised units; times the focal length in pixels, about
/// 1e-9 px for 1080p).
pub const UNDISTORT_TOLERANCE: f64 = 1e-12;

/// One calibrated camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Camera name (anipose `name`), e.g. `cam01`.
    pub name: String,
    /// Image size `[width, height]` in pixels.
    pub size: [u32; 2],
    /// Intrinsic matrix `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`.
    pub k: Matrix3<f64>,
    /// Distortion `(k1, k2, p1, p2, k3)`.
    pub dist: [f64; 5],
    /// Rodrigues rotation vector (world to camera).
    pub rvec: Vector3<f64>,
    /// Translation (world to camera).
    pub tvec: Vector3<f64>,
    rot: Matrix3<f64>,
}

/// Rodrigues: rotation vector to rotation matrix.
pub fn rodrigues(rvec: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*rvec).into_inner()
}

/// Inverse Rodrigues: rotation matrix to rotation vector. The matrix is first replaced by the
/// nearest rotation (SVD), then converted through a quaternion (Shepperd's method), which is
/// stable for every angle including 180 degrees.
pub fn rodrigues_inv(r: &Matrix3<f64>) -> Vector3<f64> {
    let svd = r.svd(true, true);
    let m = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => {
            let mut d = Matrix3::identity();
            if (u * vt).determinant() < 0.0 {
                d[(2, 2)] = -1.0;
            }
            u * d * vt
        }
        _ => *r,
    };
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    q.scaled_axis()
}

impl Camera {
    /// Build a camera; the rotation matrix is cached.
    pub fn new(
        name: impl Into<String>,
        size: [u32; 2],
        k: Matrix3<f64>,
        dist: [f64; 5],
        rvec: Vector3<f64>,
        tvec: Vector3<f64>,
    ) -> Self {
        Self {
            name: name.into(),
            size,
            k,
            dist,
            rot: rodrigues(&rvec),
            rvec,
            tvec,
        }
    }

    /// A camera at world position `center` looking at `target`, with world `up` (z up in ipet)
    /// mapping to image up.
    pub fn look_at(
        name: impl Into<String>,
        size: [u32; 2],
        k: Matrix3<f64>,
        dist: [f64; 5],
        center: Vector3<f64>,
        target: Vector3<f64>,
        up: Vector3<f64>,
    ) -> Self {
        let z = (target - center).normalize();
        let x = z.cross(&up).normalize();
        let y = z.cross(&x);
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        let rvec = rodrigues_inv(&r);
        let r = rodrigues(&rvec);
        let tvec = -(r * center);
        Self::new(name, size, k, dist, rvec, tvec)
    }

    /// World-to-camera rotation matrix.
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rot
    }

    /// Replace extrinsics (keeps the cached rotation consistent).
    pub fn set_extrinsics(&mut self, rvec: Vector3<f64>, tvec: Vector3<f64>) {
        self.rvec = rvec;
        self.tvec = tvec;
        self.rot = rodrigues(&rvec);
    }

    /// Camera centre in world coordinates.
    pub fn center(&self) -> Vector3<f64> {
        -(self.rot.transpose() * self.tvec)
    }

    /// World point to camera coordinates.
    pub fn to_camera(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rot * x + self.tvec
    }

    /// Apply distortion to a normalised image point.
    pub fn distort_normalized(&self, p: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Jacobian of [`Camera::distort_normalized`] with respect to the normalised point.
    pub fn distort_jacobian(&self, p: Vector2<f64>) -> Matrix2<f64> {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2); // d radial / d r2
        let dxdx = radial + x * dradial * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x;
        let dxdy = x * dradial * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y;
        let dydx = y * dradial * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y;
        let dydy = radial + y * dradial * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x;
        Matrix2::new(dxdx, dxdy, dydx, dydy)
    }

    /// Normalised (distorted) point to pixels.
    fn apply_k(&self, d: Vector2<f64>) -> Vector2<f64> {
        Vector2::new(
            self.k[(0, 0)] * d.x + self.k[(0, 1)] * d.y + self.k[(0, 2)],
            self.k[(1, 1)] * d.y + self.k[(1, 2)],
        )
    }

    /// Project a world point to pixels. Points behind the camera (z <= 0) give `None`.
    pub fn project(&self, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        let c = self.to_camera(x);
        if c.z <= 1e-12 {
            return None;
        }
        let n = Vector2::new(c.x / c.z, c.y / c.z);
        Some(self.apply_k(self.distort_normalized(n)))
    }

    /// Project a world point and return the 2x3 Jacobian of the pixel with respect to the
    /// world point.
    pub fn project_with_jacobian(
        &self,
        x: &Vector3<f64>,
    ) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
        let c = self.to_camera(x);
        if c.z <= 1e-12 {
            return None;
        }
        let iz = 1.0 / c.z;
        let n = Vector2::new(c.x * iz, c.y * iz);
        let d = self.distort_normalized(n);
        let px = self.apply_k(d);
        // d n / d c
        let dn_dc = Matrix2x3::new(iz, 0.0, -c.x * iz * iz, 0.0, iz, -c.y * iz * iz);
        let kk = Matrix2::new(self.k[(0, 0)], self.k[(0, 1)], 0.0, self.k[(1, 1)]);
        let j = kk * self.distort_jacobian(n) * dn_dc * self.rot;
        Some((px, j))
    }

    /// Pixels to the normalised (distorted) image plane.
    pub fn pixel_to_distorted_normalized(&self, px: Vector2<f64>) -> Vector2<f64> {
        let y = (px.y - self.k[(1, 2)]) / self.k[(1, 1)];
        let x = (px.x - self.k[(0, 2)] - self.k[(0, 1)] * y) / self.k[(0, 0)];
        Vector2::new(x, y)
    }

    /// Invert the distortion by Newton's method, starting from the distorted point.
    /// Returns `None` if it does not converge to [`UNDISTORT_TOLERANCE`] within 50 iterations
    /// (far outside the calibrated field of view).
    pub fn undistort_normalized(&self, d: Vector2<f64>) -> Option<Vector2<f64>> {
        if self.dist.iter().all(|&c| c == 0.0) {
            return Some(d);
        }
        // Start from the fixed-point step `d / radial(d)`, which removes most of the radial
        // part (saves about one Newton step per pixel).
        let [k1, k2, _, _, k3] = self.dist;
        let r2 = d.norm_squared();
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let mut p = if radial > 0.1 { d / radial } else { d };
        for _ in 0..50 {
            let r = self.distort_normalized(p) - d;
            if r.norm_squared() < UNDISTORT_TOLERANCE * UNDISTORT_TOLERANCE {
                return Some(p);
            }
            let j = self.distort_jacobian(p);
            let step = j.try_inverse()? * r;
            p -= step;
            if !p.x.is_finite() || !p.y.is_finite() {
                return None;
            }
        }
        let r = self.distort_normalized(p) - d;
        (r.norm() < UNDISTORT_TOLERANCE * 1e3).then_some(p)
    }

    /// Undistort a pixel to normalised, undistorted image coordinates (a ray `(x, y, 1)`).
    pub fn undistort_pixel(&self, px: Vector2<f64>) -> Option<Vector2<f64>> {
        self.undistort_normalized(self.pixel_to_distorted_normalized(px))
    }

    /// True if the pixel lies inside the image.
    pub fn in_image(&self, px: &Vector2<f64>) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x < self.size[0] as f64 - 0.5
            && px.y < self.size[1] as f64 - 0.5
    }

    /// 3x4 projection matrix `K [R | t]` of the undistorted pinhole part.
    pub fn projection_matrix(&self) -> nalgebra::Matrix3x4<f64> {
        let mut rt = nalgebra::Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rot);
        rt.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.tvec);
        self.k * rt
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn gopro() -> Camera {
        Camera::look_at(
            "cam01",
            [1920, 1080],
            Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1150.0, 539.5, 0.0, 0.0, 1.0),
            [-0.12, 0.05, 0.0008, -0.0005, -0.01],
            Vector3::new(4.0, -3.0, 1.2),
            Vector3::new(0.0, 0.0, 0.5),
            Vector3::z(),
        )
    }

    #[test]
    fn projection_matches_independent_formula() {
        // Independent computation with explicit Rodrigues and OpenCV's formula.
        let cam = gopro();
        let r = cam.rvec;
        let th = r.norm();
        let k = r / th;
        let kx = Matrix3::new(0.0, -k.z, k.y, k.z, 0.0, -k.x, -k.y, k.x, 0.0);
        let rm = Matrix3::identity() + kx * th.sin() + kx * kx * (1.0 - th.cos());
        let x = Vector3::new(0.3, -0.2, 0.4);
        let c = rm * x + cam.tvec;
        let (a, b) = (c.x / c.z, c.y / c.z);
        let r2 = a * a + b * b;
        let [k1, k2, p1, p2, k3] = cam.dist;
        let rad = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        let xd = a * rad + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a);
        let yd = b * rad + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b;
        let u = 1150.0 * xd + 959.5;
        let v = 1150.0 * yd + 539.5;
        let p = cam.project(&x).unwrap();
        assert!(
            (p.x - u).abs() < 1e-9 && (p.y - v).abs() < 1e-9,
            "{p} vs {u},{v}"
        );
        // The target projects near the principal point.
        let c0 = cam.project(&Vector3::new(0.0, 0.0, 0.5)).unwrap();
        assert!((c0.x - 959.5).abs() < 1e-6 && (c0.y - 539.5).abs() < 1e-6);
        // World z-up maps to image up (smaller v).
        let up = cam.project(&Vector3::new(0.0, 0.0, 1.0)).unwrap();
        assert!(up.y < c0.y);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let cam = gopro();
        let x = Vector3::new(0.7, 0.9, 0.2);
        let (_, j) = cam.project_with_jacobian(&x).unwrap();
        let h = 1e-6;
        for a in 0..3 {
            let mut dx = Vector3::zeros();
            dx[a] = h;
            let fd =
                (cam.project(&(x + dx)).unwrap() - cam.project(&(x - dx)).unwrap()) / (2.0 * h);
            for r in 0..2 {
                assert!(
                    (fd[r] - j[(r, a)]).abs() < 1e-4 * (1.0 + j[(r, a)].abs()),
                    "{fd} {j}"
                );
            }
        }
    }

    #[test]
    fn undistort_inverts_distort_over_the_image() {
        let cam = gopro();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..2000 {
            let px = Vector2::new(rng.random_range(0.0..1920.0), rng.random_range(0.0..1080.0));
            let n = cam.undistort_pixel(px).unwrap();
            let back = cam.apply_k(cam.distort_normalized(n));
            assert!((back - px).norm() < 1e-6, "{px} -> {back}");
        }
    }

    #[test]
    fn center_and_rodrigues_round_trip() {
        let cam = gopro();
        assert!((cam.center() - Vector3::new(4.0, -3.0, 1.2)).norm() < 1e-12);
        let r = rodrigues(&Vector3::new(0.3, -1.2, 2.0));
        let v = rodrigues_inv(&r);
        assert!((v - Vector3::new(0.3, -1.2, 2.0)).norm() < 1e-12);
        // Near and at 180 degrees, about every axis.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for k in 0..200 {
            let axis = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            let angle = std::f64::consts::PI - (k as f64) * 1e-4;
            let m = rodrigues(&(axis * angle));
            let back = rodrigues(&rodrigues_inv(&m));
            assert!((back - m).norm() < 1e-9, "angle {angle}");
        }
        // Every look_at camera sees its target in front of it.
        for i in 0..24 {
            let a = i as f64 / 24.0 * std::f64::consts::TAU;
            let cam = Camera::look_at(
                "c",
                [100, 100],
                Matrix3::identity(),
                [0.0; 5],
                Vector3::new(3.8 * a.cos(), 3.8 * a.sin(), 2.4),
                Vector3::new(0.0, 0.0, 0.4),
                Vector3::z(),
            );
            assert!(
                cam.to_camera(&Vector3::new(0.0, 0.0, 0.4)).z > 4.0,
                "camera {i}"
            );
        }
    }
}
