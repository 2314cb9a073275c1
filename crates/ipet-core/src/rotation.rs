//! Rotation matrices that come from data: the nearest rotation, in bounded time.
//!
//! `nalgebra`'s `Rotation3::from_matrix` (and `UnitQuaternion::from_matrix`) iterate until
//! convergence with no iteration limit; a matrix holding NaN never converges and the call never
//! returns (a BVH or glb with a NaN angle hung `ipet` that way). Here the matrix must be finite,
//! the start is the closed-form quaternion of the matrix (Shepperd's method, exact for a
//! rotation matrix), and the polish (the same iteration, Müller et al. 2016) is capped at
//! [`MAX_ITER`] steps.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

/// Most polishing iterations of [`nearest_rotation`].
pub const MAX_ITER: usize = 32;

/// The rotation nearest to `m` (its orthonormal polar factor for a proper, nearly orthonormal
/// matrix); `None` when `m` holds a non-finite entry or is degenerate.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*m));
    let q = q.into_inner();
    let n = q.norm();
    if !(n.is_finite() && n > 1e-12) {
        return None;
    }
    let guess = UnitQuaternion::new_normalize(q).to_rotation_matrix();
    let r = Rotation3::from_matrix_eps(m, 1e-12, MAX_ITER, guess);
    r.matrix().iter().all(|v| v.is_finite()).then_some(r)
}

/// Axis-angle vector (radians, norm in [0, pi]) of the rotation nearest to `m`; NaN entries
/// when `m` is not finite.
pub fn log(m: &Matrix3<f64>) -> nalgebra::Vector3<f64> {
    // through the quaternion: `Rotation3::scaled_axis` takes an arccos of the trace, which
    // loses half the digits near the identity
    nearest_rotation(m)
        .map(|r| UnitQuaternion::from_rotation_matrix(&r).scaled_axis())
        .unwrap_or_else(|| nalgebra::Vector3::repeat(f64::NAN))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn recovers_rotations_and_refuses_nan_in_bounded_time() {
        for aa in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.3, -1.2, 0.5),
            Vector3::new(0.0, 3.1, 0.0),
            Vector3::new(2.0, 2.0, -1.0).normalize() * 3.1,
        ] {
            let r = Rotation3::from_scaled_axis(aa);
            let got = nearest_rotation(r.matrix()).unwrap();
            assert!((got.matrix() - r.matrix()).norm() < 1e-9, "{aa}");
            // a slightly scaled / sheared matrix gives the rotation back
            let m = r.matrix() * 1.01 + Matrix3::new(0.0, 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            let near = nearest_rotation(&m).unwrap();
            assert!((near.matrix() - r.matrix()).norm() < 2e-3, "{aa}");
        }
        let mut m = Matrix3::identity();
        m[(1, 2)] = f64::NAN;
        assert!(nearest_rotation(&m).is_none());
        assert!(nearest_rotation(&Matrix3::from_element(f64::INFINITY)).is_none());
        assert!(log(&m).x.is_nan());
        let tiny = Vector3::new(1e-9, 0.0, 2e-9);
        assert!((log(Rotation3::from_scaled_axis(tiny).matrix()) - tiny).norm() < 1e-15);
        assert!(
            (log(&Rotation3::from_scaled_axis(Vector3::new(0.2, 0.0, 0.0)).into_inner()).x - 0.2)
                .abs()
                < 1e-12
        );
    }
}
