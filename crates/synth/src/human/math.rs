//! Small geometry: elementary rotations, safe normalisation, frames from vector pairs and
//! two-bone IK. Angles in radians, lengths in metres.

use super::{Q, V3};
use nalgebra::{Matrix3, Quaternion, Rotation3};

/// Rotation by `a` radians about the x axis.
pub(super) fn rx(a: f64) -> Q {
    Q::from_axis_angle(&V3::x_axis(), a)
}
/// Rotation by `a` radians about the y axis.
pub(super) fn ry(a: f64) -> Q {
    Q::from_axis_angle(&V3::y_axis(), a)
}
/// Rotation by `a` radians about the z axis (a yaw, z up).
pub(super) fn rz(a: f64) -> Q {
    Q::from_axis_angle(&V3::z_axis(), a)
}

/// `x`, or `d` where `x` is NaN or infinite.
pub(super) fn finite_or(x: f64, d: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        d
    }
}

/// Whether every component of `v` is finite.
pub(super) fn v_finite(v: &V3) -> bool {
    v.iter().all(|c| c.is_finite())
}

/// `v` as a unit vector, or `fallback` where `v` is (nearly) zero or not finite.
pub(super) fn safe_normalize(v: V3, fallback: V3) -> V3 {
    let n = v.norm();
    if n > 1e-9 && n.is_finite() {
        v / n
    } else {
        fallback
    }
}

/// Horizontal unit vector of `v`, or `fallback`.
pub(super) fn horiz(v: V3, fallback: V3) -> V3 {
    safe_normalize(V3::new(v.x, v.y, 0.0), fallback)
}

/// Some unit vector perpendicular to `d` (deterministic in `d`).
pub(super) fn any_perp(d: V3) -> V3 {
    let a = if d.x.abs() < 0.6 {
        V3::x()
    } else if d.y.abs() < 0.6 {
        V3::y()
    } else {
        V3::z()
    };
    safe_normalize(d.cross(&a), V3::y())
}

/// `n` made orthogonal to the unit vector `f`, normalised.
pub(super) fn ortho(n: V3, f: V3) -> V3 {
    safe_normalize(n - f * n.dot(&f), any_perp(f))
}

/// The unit quaternion of a rotation matrix; identity where it is degenerate.
pub(super) fn quat_from_matrix(m: Matrix3<f64>) -> Q {
    let q = Q::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)).into_inner();
    let n = q.norm();
    if n > 1e-12 && n.is_finite() {
        Q::new_normalize(q)
    } else {
        Q::identity()
    }
}

/// The rotation taking the orthonormal pair (`d0`, `b0`) to (`d`, `b`).
pub(super) fn rot_between_frames(d: V3, b: V3, d0: V3, b0: V3) -> Q {
    let f = Matrix3::from_columns(&[d, b, d.cross(&b)]);
    let f0 = Matrix3::from_columns(&[d0, b0, d0.cross(&b0)]);
    quat_from_matrix(f * f0.transpose())
}

/// Hand orientation: rest finger direction `f0` and palm normal `n0` to `f` and `n`.
pub(super) fn orient(f: V3, n: V3, f0: V3, n0: V3) -> Q {
    let f = safe_normalize(f, f0);
    let n = ortho(n, f);
    rot_between_frames(f, n, f0, n0)
}

/// `q` mirrored through the x-z plane (y → −y): the right hand's rotation from the left's.
pub(super) fn mirror_q(q: Q) -> Q {
    let c = q.into_inner();
    Q::new_normalize(Quaternion::new(c.w, -c.i, c.j, -c.k))
}

/// `min(a, b)` smoothed over `k`; never above `min(a, b)`.
pub(super) fn smooth_min(a: f64, b: f64, k: f64) -> f64 {
    if !b.is_finite() {
        return a;
    }
    let m = a.min(b);
    m - k * (1.0 + (-(a - b).abs() / k).exp()).ln()
}

/// Two-bone IK: global rotations of the upper and lower bone (rest offsets `o1`, `o2` from the
/// upper joint `u`) that put the end at `target` (clamped to reach), the middle joint displaced
/// toward `pole`. `perp0` is the direction the middle joint displaces in the rest pose. Where
/// the pole is nearly along the limb, `prev` (the displacement direction used last frame) keeps
/// the bend plane from spinning; `prev` is updated.
pub(super) fn two_bone(
    u: V3,
    target: V3,
    pole: V3,
    limb: (V3, V3, V3),
    prev: &mut Option<V3>,
) -> (Q, Q) {
    let (o1, o2, perp0) = limb;
    let l1 = o1.norm().max(1e-6);
    let l2 = o2.norm().max(1e-6);
    let dv = target - u;
    let dir = safe_normalize(dv, -V3::z());
    let dist = dv.norm().clamp((l1 - l2).abs() + 1e-4, (l1 + l2) * 0.9999);
    let pole = safe_normalize(pole, any_perp(dir));
    let mut p = pole - dir * pole.dot(&dir);
    let m = p.norm();
    if let Some(q) = *prev {
        let q = q - dir * q.dot(&dir);
        p += safe_normalize(q, V3::zeros()) * (2.0 * (0.5 - m)).max(0.0);
    }
    if p.norm() < 1e-6 || !v_finite(&p) {
        p = any_perp(dir);
    }
    let p = safe_normalize(p, any_perp(dir));
    *prev = Some(p);
    let a = (l1 * l1 - l2 * l2 + dist * dist) / (2.0 * dist);
    let h = (l1 * l1 - a * a).max(0.0).sqrt();
    let mid = u + dir * a + p * h;
    let end = u + dir * dist;
    let d1 = safe_normalize(mid - u, dir);
    let d2 = safe_normalize(end - mid, dir);
    let b = safe_normalize(dir.cross(&p), any_perp(dir));
    let d01 = safe_normalize(o1, V3::y());
    let d02 = safe_normalize(o2, V3::y());
    let b01 = safe_normalize(d01.cross(&perp0), any_perp(d01));
    let b02 = safe_normalize(d02.cross(&perp0), any_perp(d02));
    (
        rot_between_frames(d1, b, d01, b01),
        rot_between_frames(d2, b, d02, b02),
    )
}
