//! Stage `dlt`: undistortion and confidence-weighted, normalised DLT, polished by
//! Gauss-Newton on the pixel reprojection error.
//!
//! The DLT is solved in *normalised* image coordinates (undistorted, `K^-1` applied), where
//! every camera's projection matrix is `[R | t]` with entries of order one — this is the
//! Hartley normalisation without a per-point similarity transform. Each view's two rows are
//! weighted by its detector score. The algebraic solution is then polished by one Gauss-Newton
//! step on the weighted pixel reprojection error through the full distortion model.

use ipet_core::Camera;
use nalgebra::{Matrix3, Matrix4, SymmetricEigen, Vector2, Vector3, Vector4};

/// One 2D observation of a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obs {
    /// Index of the camera.
    pub cam: usize,
    /// Pixel position (distorted image).
    pub px: Vector2<f64>,
    /// Undistorted normalised coordinates (ray `(x, y, 1)` in the camera frame).
    pub norm: Vector2<f64>,
    /// Weight (detector score).
    pub w: f64,
}

/// A triangulated point with its quality.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub x: Vector3<f64>,
    /// Mean reprojection error over the views used (px).
    pub error: f64,
    /// Isotropic position variance (m^2) from the Gauss-Newton normal matrix and a pixel
    /// noise of max(rms error, 1 px).
    pub variance: f64,
    /// Standard deviation (m) along the worst-determined direction for 1 px of image noise:
    /// large when the rays are nearly parallel (two cameras facing each other, or close
    /// together), which a reprojection error cannot reveal.
    pub std_per_px: f64,
    /// Largest reprojection error over the views used (px).
    pub max_error: f64,
}

/// Minimum angle (radians) between the two most separated rays for a point to be
/// triangulated; below it the geometry is degenerate (e.g. collinear centres and point).
pub const MIN_RAY_ANGLE: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// Build an observation from a pixel; `None` if it cannot be undistorted.
pub fn observe(cam: &Camera, cam_index: usize, px: Vector2<f64>, w: f64) -> Option<Obs> {
    let norm = cam.undistort_pixel(px)?;
    Some(Obs {
        cam: cam_index,
        px,
        norm,
        w,
    })
}

/// Weighted linear triangulation in normalised coordinates. Needs at least two views.
///
/// Each view contributes the two DLT rows `x P3 - P1`, `y P3 - P2` (weighted by its score);
/// with the point's fourth homogeneous coordinate fixed to 1 the least-squares solution is a
/// 3x3 symmetric solve (the inhomogeneous DLT), several times cheaper than the 4x4 eigen
/// decomposition of the homogeneous form and identical after the Gauss-Newton polish for
/// points at finite distance. Falls back to the homogeneous form when the 3x3 system is
/// singular.
pub fn dlt(cams: &[Camera], obs: &[Obs]) -> Option<Vector3<f64>> {
    if obs.len() < 2 {
        return None;
    }
    let mut ata = Matrix4::<f64>::zeros();
    for o in obs {
        let c = &cams[o.cam];
        let r = c.rotation();
        let t = c.tvec;
        let p1 = Vector4::new(r[(0, 0)], r[(0, 1)], r[(0, 2)], t.x);
        let p2 = Vector4::new(r[(1, 0)], r[(1, 1)], r[(1, 2)], t.y);
        let p3 = Vector4::new(r[(2, 0)], r[(2, 1)], r[(2, 2)], t.z);
        let w = o.w.max(1e-6);
        let a = (p3 * o.norm.x - p1) * w;
        let b = (p3 * o.norm.y - p2) * w;
        ata += a * a.transpose() + b * b.transpose();
    }
    let m3 = ata.fixed_view::<3, 3>(0, 0).into_owned();
    let rhs = -ata.fixed_view::<3, 1>(0, 3).into_owned();
    if let Some(x) = solve_spd3(&m3, &rhs) {
        return Some(x);
    }
    let eig = SymmetricEigen::new(ata);
    let (mut imin, mut vmin) = (0, f64::INFINITY);
    for i in 0..4 {
        if eig.eigenvalues[i] < vmin {
            vmin = eig.eigenvalues[i];
            imin = i;
        }
    }
    let v = eig.eigenvectors.column(imin);
    if v[3].abs() < 1e-12 {
        return None;
    }
    let x = Vector3::new(v[0] / v[3], v[1] / v[3], v[2] / v[3]);
    x.iter().all(|c| c.is_finite()).then_some(x)
}

/// Solve `m x = b` for a symmetric positive definite 3x3 `m` by the adjugate (Cramer's rule),
/// a few times cheaper than a general factorisation at this size. `None` when `m` is singular
/// to working precision (reciprocal condition estimate below 1e-12) or the result is not
/// finite.
fn solve_spd3(m: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let c00 = m[(1, 1)] * m[(2, 2)] - m[(1, 2)] * m[(2, 1)];
    let c01 = m[(1, 2)] * m[(2, 0)] - m[(1, 0)] * m[(2, 2)];
    let c02 = m[(1, 0)] * m[(2, 1)] - m[(1, 1)] * m[(2, 0)];
    let det = m[(0, 0)] * c00 + m[(0, 1)] * c01 + m[(0, 2)] * c02;
    // det = product of the eigenvalues; the trace bounds the largest, so det / trace³ small
    // means a tiny eigenvalue relative to the largest.
    let tr = m.trace();
    if det.is_nan() || det <= 1e-12 * tr * tr * tr {
        return None;
    }
    let adj = Matrix3::new(
        c00,
        m[(0, 2)] * m[(2, 1)] - m[(0, 1)] * m[(2, 2)],
        m[(0, 1)] * m[(1, 2)] - m[(0, 2)] * m[(1, 1)],
        c01,
        m[(0, 0)] * m[(2, 2)] - m[(0, 2)] * m[(2, 0)],
        m[(0, 2)] * m[(1, 0)] - m[(0, 0)] * m[(1, 2)],
        c02,
        m[(0, 1)] * m[(2, 0)] - m[(0, 0)] * m[(2, 1)],
        m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)],
    );
    let x = adj * b / det;
    x.iter().all(|c| c.is_finite()).then_some(x)
}

/// Largest angle between the viewing lines of the observations to `x`, folded to [0, 90°]
/// (rays from opposite cameras are as degenerate as rays from the same side).
pub fn max_ray_angle(cams: &[Camera], obs: &[Obs], x: &Vector3<f64>) -> f64 {
    let dirs = ray_directions(cams, obs, x);
    let mut best: f64 = 0.0;
    for i in 0..dirs.len() {
        for j in i + 1..dirs.len() {
            let a = dirs[i].dot(&dirs[j]).clamp(-1.0, 1.0).acos();
            best = best.max(a.min(std::f64::consts::PI - a));
        }
    }
    best
}

fn ray_directions(cams: &[Camera], obs: &[Obs], x: &Vector3<f64>) -> Vec<Vector3<f64>> {
    obs.iter()
        .filter_map(|o| {
            let d = x - cams[o.cam].center();
            let n = d.norm();
            (n > 1e-12).then(|| d / n)
        })
        .collect()
}

/// Whether two of the viewing lines to `x` are at least `min_angle` apart (folded as in
/// [`max_ray_angle`]); compares cosines and stops at the first such pair, so it costs one dot
/// product per pair only for degenerate points. Allocates nothing for up to 32 views.
pub fn rays_separated(cams: &[Camera], obs: &[Obs], x: &Vector3<f64>, min_angle: f64) -> bool {
    let cmax = min_angle.cos();
    let dir = |o: &Obs| {
        let d = x - cams[o.cam].center();
        let n = d.norm();
        (n > 1e-12).then(|| d / n)
    };
    let mut stack = [Vector3::<f64>::zeros(); 32];
    let mut heap = Vec::new();
    let mut seen = 0usize;
    for o in obs {
        let Some(d) = dir(o) else { continue };
        let earlier = if seen <= stack.len() {
            &stack[..seen]
        } else {
            &heap[..]
        };
        if earlier.iter().any(|e| e.dot(&d).abs() <= cmax) {
            return true;
        }
        if seen < stack.len() {
            stack[seen] = d;
        } else {
            if seen == stack.len() {
                heap.extend_from_slice(&stack);
            }
            heap.push(d);
        }
        seen += 1;
    }
    false
}

/// Largest eigenvalue of a symmetric positive semi-definite 3x3 matrix, in closed form
/// (the trigonometric solution of the characteristic cubic).
pub fn max_eigenvalue_sym3(m: &Matrix3<f64>) -> f64 {
    let p1 = m[(0, 1)].powi(2) + m[(0, 2)].powi(2) + m[(1, 2)].powi(2);
    let q = m.trace() / 3.0;
    if p1 <= 1e-30 * (q * q).max(f64::MIN_POSITIVE) {
        return m[(0, 0)].max(m[(1, 1)]).max(m[(2, 2)]);
    }
    let p2 = (m[(0, 0)] - q).powi(2) + (m[(1, 1)] - q).powi(2) + (m[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let b = (m - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    q + 2.0 * p * phi.cos()
}

/// Pixel reprojection error of each observation (infinite behind a camera).
pub fn reprojection_errors(cams: &[Camera], obs: &[Obs], x: &Vector3<f64>) -> Vec<f64> {
    obs.iter()
        .map(|o| {
            cams[o.cam]
                .project(x)
                .map(|p| (p - o.px).norm())
                .unwrap_or(f64::INFINITY)
        })
        .collect()
}

/// Gauss-Newton polish of `x` on the weighted pixel reprojection error; returns the point and
/// the inverse normal matrix (for the variance).
pub fn polish(
    cams: &[Camera],
    obs: &[Obs],
    x0: Vector3<f64>,
    iters: usize,
) -> (Vector3<f64>, Option<Matrix3<f64>>) {
    let mut x = x0;
    let mut inv = None;
    for _ in 0..iters {
        let mut h = Matrix3::<f64>::zeros();
        let mut g = Vector3::<f64>::zeros();
        for o in obs {
            let Some((p, j)) = cams[o.cam].project_with_jacobian(&x) else {
                return (x, None);
            };
            let r = p - o.px;
            let w = o.w.max(1e-6);
            h += j.transpose() * j * w;
            g += j.transpose() * r * w;
        }
        let Some(hi) = h.try_inverse() else {
            return (x, None);
        };
        let step = hi * g;
        x -= step;
        inv = Some(hi);
        if step.norm() < 1e-9 {
            break;
        }
    }
    (x, inv)
}

/// Gauss-Newton steps after the DLT in [`triangulate`]: the normalised DLT is already within
/// a small fraction of a pixel of the optimum, and one step removes what is left (a second
/// step moved points by under 1e-3 mm on the synthetic sessions).
pub const POLISH_STEPS: usize = 1;

/// DLT + polish + quality. `None` with fewer than two views, degenerate geometry, or a point
/// behind any of the cameras used.
pub fn triangulate(cams: &[Camera], obs: &[Obs]) -> Option<Point> {
    triangulate_from(cams, obs, dlt(cams, obs)?)
}

/// [`triangulate`] from an already computed DLT solution `x0` of the same observations.
pub fn triangulate_from(cams: &[Camera], obs: &[Obs], x0: Vector3<f64>) -> Option<Point> {
    if !rays_separated(cams, obs, &x0, MIN_RAY_ANGLE) {
        return None;
    }
    let (x, inv) = polish(cams, obs, x0, POLISH_STEPS);
    let (mut sum, mut sum2, mut max_error) = (0.0, 0.0, 0.0f64);
    for o in obs {
        let e = cams[o.cam].project(&x).map(|p| (p - o.px).norm())?;
        if !e.is_finite() {
            return None;
        }
        sum += e;
        sum2 += e * e;
        max_error = max_error.max(e);
    }
    let n = obs.len() as f64;
    let error = sum / n;
    let rms = (sum2 / n).sqrt();
    let wmean = obs.iter().map(|o| o.w.max(1e-6)).sum::<f64>() / n;
    let variance = inv
        .map(|m| m.trace() / 3.0 * rms.max(1.0).powi(2) * wmean)
        .unwrap_or(f64::NAN);
    let std_per_px = inv
        .map(|m| (max_eigenvalue_sym3(&m).max(0.0) * wmean).sqrt())
        .unwrap_or(f64::INFINITY);
    Some(Point {
        x,
        error,
        variance,
        std_per_px,
        max_error,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    pub(crate) fn ring(n: usize) -> Vec<Camera> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                let z = if i % 3 == 0 { 2.4 } else { 0.5 };
                Camera::look_at(
                    format!("cam{i:02}"),
                    [1920, 1080],
                    Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1150.0, 539.5, 0.0, 0.0, 1.0),
                    [-0.12, 0.05, 0.0005, -0.0003, -0.01],
                    Vector3::new(3.8 * a.cos(), 3.8 * a.sin(), z),
                    Vector3::new(0.0, 0.0, 0.4),
                    Vector3::z(),
                )
            })
            .collect()
    }

    #[test]
    fn noise_free_points_come_back_to_1e6_relative() {
        let cams = ring(12);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for _ in 0..500 {
            let x = Vector3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(0.0..1.5),
            );
            let obs: Vec<Obs> = cams
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.project(&x).filter(|p| c.in_image(p)).map(|p| (i, p)))
                .filter_map(|(i, p)| observe(&cams[i], i, p, rng.random_range(0.5..1.0)))
                .collect();
            let p = triangulate(&cams, &obs).unwrap();
            assert!(
                (p.x - x).norm() <= 1e-6 * x.norm().max(1.0),
                "{} vs {}",
                p.x,
                x
            );
            assert!(p.error < 1e-6);
        }
    }

    #[test]
    fn adjugate_solve_matches_cholesky_and_refuses_singular() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        for _ in 0..2000 {
            let a = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let m = a * a.transpose() + Matrix3::identity() * 1e-3;
            let b = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let want = m.cholesky().unwrap().solve(&b);
            let got = solve_spd3(&m, &b).unwrap();
            assert!(
                (got - want).norm() <= 1e-8 * want.norm().max(1.0),
                "{got} vs {want}"
            );
        }
        let u = Vector3::new(1.0, 2.0, 3.0);
        assert!(solve_spd3(&(u * u.transpose()), &u).is_none());
    }

    #[test]
    fn closed_form_eigenvalue_matches_nalgebra() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for k in 0..2000 {
            let a = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let mut m = a * a.transpose();
            if k % 7 == 0 {
                m = Matrix3::from_diagonal(&Vector3::new(3.0, 1e-9, 2.0)); // already diagonal
            }
            let want = m.symmetric_eigenvalues().max();
            let got = max_eigenvalue_sym3(&m);
            assert!(
                (got - want).abs() <= 1e-9 * want.abs().max(1.0),
                "{got} vs {want}"
            );
        }
    }

    #[test]
    fn ray_separation_test_agrees_with_the_angle() {
        let cams = ring(6);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for _ in 0..300 {
            let x = Vector3::new(
                rng.random_range(-30.0..30.0),
                rng.random_range(-30.0..30.0),
                rng.random_range(0.0..1.5),
            );
            let obs: Vec<Obs> = (0..6)
                .filter(|_| rng.random_bool(0.6))
                .map(|i| Obs {
                    cam: i,
                    px: Vector2::zeros(),
                    norm: Vector2::zeros(),
                    w: 1.0,
                })
                .collect();
            for min in [0.01, 0.1, 0.3] {
                assert_eq!(
                    rays_separated(&cams, &obs, &x, min),
                    max_ray_angle(&cams, &obs, &x) >= min
                );
            }
        }
    }

    #[test]
    fn camera_order_does_not_matter() {
        let cams = ring(8);
        let x = Vector3::new(0.3, -0.4, 0.6);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let obs: Vec<Obs> = (0..8)
            .map(|i| {
                let p = cams[i].project(&x).unwrap()
                    + Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
                observe(&cams[i], i, p, 0.9).unwrap()
            })
            .collect();
        let a = triangulate(&cams, &obs).unwrap();
        let mut rev = obs.clone();
        rev.reverse();
        let b = triangulate(&cams, &rev).unwrap();
        assert!((a.x - b.x).norm() < 1e-9);
    }

    #[test]
    fn one_view_and_degenerate_geometry_give_none() {
        let cams = ring(4);
        let x = Vector3::new(0.0, 0.0, 0.5);
        let o = observe(&cams[0], 0, cams[0].project(&x).unwrap(), 1.0).unwrap();
        assert!(triangulate(&cams, &[o]).is_none());
        // Two cameras on a line with the point: rays are parallel.
        let k = Matrix3::new(1000.0, 0.0, 640.0, 0.0, 1000.0, 360.0, 0.0, 0.0, 1.0);
        let c1 = Camera::look_at(
            "a",
            [1280, 720],
            k,
            [0.0; 5],
            Vector3::new(-3.0, 0.0, 1.0),
            Vector3::new(3.0, 0.0, 1.0),
            Vector3::z(),
        );
        let c2 = Camera::look_at(
            "b",
            [1280, 720],
            k,
            [0.0; 5],
            Vector3::new(-2.0, 0.0, 1.0),
            Vector3::new(3.0, 0.0, 1.0),
            Vector3::z(),
        );
        let cams = vec![c1, c2];
        let p = Vector3::new(1.0, 0.0, 1.0);
        let obs: Vec<Obs> = (0..2)
            .map(|i| observe(&cams[i], i, cams[i].project(&p).unwrap(), 1.0).unwrap())
            .collect();
        assert!(triangulate(&cams, &obs).is_none());
    }
}
