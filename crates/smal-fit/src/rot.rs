//! SO(3) helpers: axis-angle exponential and logarithm, the right Jacobian, quaternions.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Skew-symmetric matrix `[v]x` with `[v]x w = v x w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Rotation matrix of an axis-angle vector (radians).
pub fn exp(w: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = w.norm_squared();
    let k = skew(w);
    if th2 < 1e-16 {
        return Matrix3::identity() + k + 0.5 * k * k;
    }
    let th = th2.sqrt();
    let a = th.sin() / th;
    let b = (1.0 - th.cos()) / th2;
    Matrix3::identity() + a * k + b * k * k
}

/// Axis-angle vector (radians, norm in [0, pi]) of a rotation matrix.
pub fn log(r: &Matrix3<f64>) -> Vector3<f64> {
    ipet_core::rotation::log(r)
}

/// Right Jacobian `J_r(w)`: `exp(w + d) ~ exp(w) exp(J_r(w) d)` for small `d`.
pub fn right_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = w.norm_squared();
    let k = skew(w);
    if th2 < 1e-12 {
        return Matrix3::identity() - 0.5 * k + (1.0 / 6.0) * k * k;
    }
    let th = th2.sqrt();
    let a = (1.0 - th.cos()) / th2;
    let b = (th - th.sin()) / (th2 * th);
    Matrix3::identity() - a * k + b * k * k
}

/// Unit quaternion `[x, y, z, w]` (glTF order) of a rotation matrix.
pub fn quat_xyzw(r: &Matrix3<f64>) -> [f64; 4] {
    let Some(q) = ipet_core::rotation::nearest_rotation(r) else {
        return [f64::NAN; 4];
    };
    let q = UnitQuaternion::from_rotation_matrix(&q).into_inner();
    [q.i, q.j, q.k, q.w]
}

/// Angle (radians) of the rotation `a^T b`.
pub fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = ((a.transpose() * b).trace() - 1.0) * 0.5;
    c.clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn exp_log_roundtrip_and_right_jacobian() {
        for w in [
            Vector3::new(0.3, -0.2, 0.9),
            Vector3::new(1e-9, 0.0, 2e-9),
            Vector3::new(2.5, 1.0, -0.4),
        ] {
            let r = exp(&w);
            assert!((log(&r) - w).norm() < 1e-9, "{w:?}");
            let jr = right_jacobian(&w);
            for i in 0..3 {
                let mut d = Vector3::zeros();
                d[i] = 1e-6;
                let lhs = exp(&(w + d));
                let rhs = r * exp(&(jr * d));
                assert!((lhs - rhs).norm() < 1e-11, "{}", (lhs - rhs).norm());
            }
        }
    }
}
