//! Small geometry shared by the generator's modules.

use nalgebra::Vector3;

/// Below this squared length a capsule's axis is treated as a point (a sphere), and below this
/// squared sine a ray is treated as parallel to the axis (metres², dimensionless).
const DEGENERATE: f64 = 1e-18;

/// A capsule (segment `a`-`b` swept by a sphere of `radius`), the human body's occlusion proxy.
///
/// Units are those of the world (metres in ipet's synthetic data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// First end of the axis segment.
    pub a: Vector3<f64>,
    /// Second end of the axis segment (may equal `a`: a sphere).
    pub b: Vector3<f64>,
    /// Radius of the swept sphere; a capsule with a radius that is not positive (or not finite)
    /// is empty.
    pub radius: f64,
}

impl Capsule {
    /// A capsule from its axis end points and radius.
    pub fn new(a: Vector3<f64>, b: Vector3<f64>, radius: f64) -> Self {
        Self { a, b, radius }
    }

    /// Distance from `p` to the axis segment `a`-`b` (so `p` is inside when it is `<= radius`).
    pub fn axis_distance(&self, p: &Vector3<f64>) -> f64 {
        let u = self.b - self.a;
        let uu = u.dot(&u);
        let t = if uu > DEGENERATE {
            ((p - self.a).dot(&u) / uu).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (self.a + u * t)).norm()
    }

    /// True if `p` lies inside the capsule or on its surface.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        self.axis_distance(p) <= self.radius
    }

    /// The parameter interval `[s_in, s_out]` over which the whole line `o + s d` (`d` unit,
    /// `s` of either sign) lies inside the capsule, or `None` if the line misses it.
    ///
    /// Exact: the capsule is the union of a finite cylinder and two end spheres, and since it
    /// is convex its chord is the hull of the three pieces' chords.
    pub fn ray_interval(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, f64)> {
        let r = self.radius;
        if !(r > 0.0 && r.is_finite()) {
            return None;
        }
        let r2 = r * r;
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        let mut merge = |iv: Option<(f64, f64)>| {
            if let Some((s0, s1)) = iv {
                lo = lo.min(s0);
                hi = hi.max(s1);
            }
        };
        merge(sphere_chord(o, d, &self.a, r2));
        merge(sphere_chord(o, d, &self.b, r2));
        let u = self.b - self.a;
        let len2 = u.dot(&u);
        if len2 > DEGENERATE {
            let len = len2.sqrt();
            let ua = u / len;
            let w = o - self.a;
            let w_ax = w.dot(&ua);
            let d_ax = d.dot(&ua);
            // Infinite cylinder: |w_perp + s d_perp|^2 <= r^2.
            let w_perp = w - ua * w_ax;
            let d_perp = d - ua * d_ax;
            let qa = d_perp.dot(&d_perp);
            let qb = w_perp.dot(&d_perp);
            let qc = w_perp.dot(&w_perp) - r2;
            let cyl = if qa > DEGENERATE {
                let disc = qb * qb - qa * qc;
                if disc >= 0.0 {
                    let sq = disc.sqrt();
                    Some(((-qb - sq) / qa, (-qb + sq) / qa))
                } else {
                    None
                }
            } else if qc <= 0.0 {
                Some((f64::NEG_INFINITY, f64::INFINITY))
            } else {
                None
            };
            // Slab between the two end planes: 0 <= w_ax + s d_ax <= len.
            let slab = if d_ax.abs() > DEGENERATE {
                let s0 = -w_ax / d_ax;
                let s1 = (len - w_ax) / d_ax;
                Some((s0.min(s1), s0.max(s1)))
            } else if (0.0..=len).contains(&w_ax) {
                Some((f64::NEG_INFINITY, f64::INFINITY))
            } else {
                None
            };
            if let (Some((c0, c1)), Some((p0, p1))) = (cyl, slab) {
                let (s0, s1) = (c0.max(p0), c1.min(p1));
                if s0 <= s1 {
                    merge(Some((s0, s1)));
                }
            }
        }
        (lo.is_finite() && hi.is_finite() && lo <= hi).then_some((lo, hi))
    }

    /// Where the ray `o + s d` (`s >= 0`, `d` a unit vector) enters the capsule: the smallest
    /// `s >= 0` inside it, `Some(0.0)` if `o` is already inside, `None` if the ray misses it
    /// (or the capsule lies behind `o`). Exact, up to rounding.
    pub fn ray_hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let (s_in, s_out) = self.ray_interval(o, d)?;
        (s_out >= 0.0).then_some(s_in.max(0.0))
    }
}

/// Chord of the line `o + s d` (`d` unit) through the sphere of squared radius `r2` at `c`.
fn sphere_chord(
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    c: &Vector3<f64>,
    r2: f64,
) -> Option<(f64, f64)> {
    let oc = o - c;
    let b = oc.dot(d);
    let cq = oc.dot(&oc) - r2;
    let disc = b * b - cq;
    if disc >= 0.0 {
        let sq = disc.sqrt();
        Some((-b - sq, -b + sq))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Brute-force reference: march along the ray in steps of `step`, then bisect the first
    /// outside-to-inside transition. Returns the entry distance and the number of inside samples.
    fn reference_entry(
        c: &Capsule,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        s_max: f64,
        step: f64,
    ) -> (Option<f64>, usize) {
        let n = (s_max / step).ceil() as usize;
        let mut first = None;
        let mut inside = 0;
        for i in 0..=n {
            let s = i as f64 * step;
            if c.contains(&(o + d * s)) {
                inside += 1;
                if first.is_none() {
                    first = Some(i);
                }
            }
        }
        let entry = first.map(|i| {
            if i == 0 {
                return 0.0;
            }
            let (mut a, mut b) = ((i - 1) as f64 * step, i as f64 * step);
            for _ in 0..60 {
                let m = 0.5 * (a + b);
                if c.contains(&(o + d * m)) {
                    b = m;
                } else {
                    a = m;
                }
            }
            b
        });
        (entry, inside)
    }

    fn random_unit(rng: &mut impl Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        }
    }

    #[test]
    fn ray_hit_matches_brute_force_sampling() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let step = 2e-4;
        let (mut hits, mut misses, mut inside_starts) = (0, 0, 0);
        for k in 0..400 {
            let a = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            // Every 10th capsule is a sphere (a == b).
            let b = if k % 10 == 0 {
                a
            } else {
                a + random_unit(&mut rng) * rng.random_range(0.05..1.5)
            };
            let cap = Capsule::new(a, b, rng.random_range(0.03..0.5));
            // Origins mostly outside at 1-4 m, some inside; directions aimed near the capsule.
            let o = if k % 17 == 0 {
                a + (b - a) * 0.5 + random_unit(&mut rng) * cap.radius * 0.5
            } else {
                a + random_unit(&mut rng) * rng.random_range(1.0..4.0)
            };
            let target = a
                + (b - a) * rng.random_range(-0.3..1.3)
                + random_unit(&mut rng) * rng.random_range(0.0..0.8);
            let d = (target - o).normalize();
            let got = cap.ray_hit(&o, &d);
            let (want, inside) = reference_entry(&cap, &o, &d, 8.0, step);
            match (got, want) {
                (Some(g), Some(w)) => {
                    assert!((g - w).abs() < 1e-6, "capsule {cap:?} o {o} d {d}: {g} vs reference {w}");
                    hits += 1;
                    if g == 0.0 {
                        inside_starts += 1;
                    }
                }
                (None, None) => misses += 1,
                (Some(g), None) => {
                    // Only a grazing chord shorter than the sampling step may be missed.
                    let (s0, s1) = cap.ray_interval(&o, &d).unwrap_or((g, g));
                    assert!(s1 - s0.max(0.0) < 2.0 * step, "missed chord [{s0}, {s1}] of {cap:?}");
                }
                (None, Some(w)) => panic!("ray_hit missed, reference enters at {w} ({inside} samples), {cap:?} o {o} d {d}"),
            }
        }
        assert!(
            hits > 100 && misses > 50 && inside_starts >= 10,
            "{hits} hits, {misses} misses, {inside_starts} inside"
        );
    }

    #[test]
    fn ray_hit_simple_cases() {
        // Vertical capsule at x = 1, radius 0.2, z in [0, 2]; rays from the origin along +x.
        let cap = Capsule::new(
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 2.0),
            0.2,
        );
        let o = Vector3::new(0.0, 0.0, 1.0);
        let x = Vector3::x();
        assert!((cap.ray_hit(&o, &x).unwrap_or(f64::NAN) - 0.8).abs() < 1e-12);
        // Behind the origin: no hit; pointing away: no hit.
        assert_eq!(cap.ray_hit(&Vector3::new(2.0, 0.0, 1.0), &x), None);
        // Inside: entry 0.
        assert_eq!(cap.ray_hit(&Vector3::new(1.05, 0.0, 1.0), &x), Some(0.0));
        // Through the top cap: the sphere at (1, 0, 2), hit from above along -z.
        let down = -Vector3::z();
        let h = cap
            .ray_hit(&Vector3::new(1.1, 0.0, 5.0), &down)
            .unwrap_or(f64::NAN);
        let want = 3.0 - (0.2f64 * 0.2 - 0.1 * 0.1).sqrt();
        assert!((h - want).abs() < 1e-12, "{h} vs {want}");
        // Parallel to the axis outside the radius: miss; inside the radius: enters at the cap.
        assert_eq!(cap.ray_hit(&Vector3::new(1.3, 0.0, 5.0), &down), None);
        // Just past the radius sideways: miss.
        assert_eq!(cap.ray_hit(&Vector3::new(0.0, 0.2001, 1.0), &x), None);
        // Degenerate radius: empty.
        assert_eq!(Capsule::new(cap.a, cap.b, 0.0).ray_hit(&o, &x), None);
        // Non-finite input: no hit, no panic.
        assert_eq!(cap.ray_hit(&Vector3::new(f64::NAN, 0.0, 1.0), &x), None);
    }
}
