//! Meshes: animated vertex sequences (fit), glTF loading, vertex normals, capsule bodies.

use crate::error::Result;
use glam::Vec3;
use rayon::prelude::*;
use std::path::Path;

/// An animated triangle mesh: the same faces, `frames` sets of `verts` positions.
#[derive(Debug, Clone)]
pub struct MeshSeq {
    /// Frames (1 for a static mesh).
    pub frames: usize,
    /// Vertices per frame.
    pub verts: usize,
    /// Positions, frame-major, world metres.
    pub positions: Vec<[f32; 3]>,
    /// Triangles as vertex indices.
    pub faces: Vec<[u32; 3]>,
}

impl MeshSeq {
    /// Positions of frame `f` (a static mesh shows its only frame at every time).
    pub fn frame(&self, f: usize) -> &[[f32; 3]] {
        let f = if self.frames == 1 {
            0
        } else {
            f.min(self.frames.saturating_sub(1))
        };
        &self.positions[f * self.verts..(f + 1) * self.verts]
    }
}

/// Area-weighted vertex normals (unit length; zero for unused vertices).
pub fn vertex_normals(pos: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut n = vec![Vec3::ZERO; pos.len()];
    for f in faces {
        let [a, b, c] = [f[0] as usize, f[1] as usize, f[2] as usize];
        if a >= pos.len() || b >= pos.len() || c >= pos.len() {
            continue;
        }
        let (pa, pb, pc) = (Vec3::from(pos[a]), Vec3::from(pos[b]), Vec3::from(pos[c]));
        let fnrm = (pb - pa).cross(pc - pa);
        if fnrm.is_finite() {
            n[a] += fnrm;
            n[b] += fnrm;
            n[c] += fnrm;
        }
    }
    n.par_iter()
        .map(|v| v.normalize_or_zero().to_array())
        .collect()
}

/// Load a glTF/GLB file: its skinned mesh played through its first animation at 60 fps in
/// ipet's z-up axes, or its static meshes (see [`crate::gltf_play`]).
pub fn load_gltf(p: &Path) -> Result<MeshSeq> {
    crate::gltf_play::load(p, 60.0, None)
}

/// Positions and faces of one triangle mesh.
type TriMesh = (Vec<[f32; 3]>, Vec<[u32; 3]>);

/// Rings and segments of a capsule.
const RING: usize = 10;
const SEGS: usize = 4;

/// Triangles of a capsule (cylinder with hemispherical-ish caps) around each bone
/// `(child, parent)` of `points`, radius `radius` m. Bones with a NaN end are skipped.
/// Returns positions and faces (one frame).
pub fn capsules(
    points: &[[f32; 3]],
    bones: &[(usize, usize)],
    radius: f32,
) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let mut pos = Vec::new();
    let mut faces = Vec::new();
    for &(c, p) in bones {
        let (Some(a), Some(b)) = (points.get(p), points.get(c)) else {
            continue;
        };
        let (a, b) = (Vec3::from(*a), Vec3::from(*b));
        if !a.is_finite() || !b.is_finite() {
            continue;
        }
        let axis = b - a;
        let len = axis.length();
        if len < 1e-6 {
            continue;
        }
        let d = axis / len;
        let helper = if d.z.abs() < 0.9 { Vec3::Z } else { Vec3::X };
        let u = d.cross(helper).normalize();
        let v = d.cross(u);
        let base = pos.len() as u32;
        // Rings: cap a (shrunk), body start, body end, cap b (shrunk).
        let rings: [(Vec3, f32); SEGS] = [
            (a - d * radius * 0.7, 0.55),
            (a, 1.0),
            (b, 1.0),
            (b + d * radius * 0.7, 0.55),
        ];
        for (centre, s) in rings {
            for k in 0..RING {
                let t = k as f32 / RING as f32 * std::f32::consts::TAU;
                let off = (u * t.cos() + v * t.sin()) * radius * s;
                pos.push((centre + off).to_array());
            }
        }
        pos.push((a - d * radius).to_array());
        pos.push((b + d * radius).to_array());
        let tip_a = base + (SEGS * RING) as u32;
        let tip_b = tip_a + 1;
        for r in 0..SEGS - 1 {
            for k in 0..RING {
                let k2 = (k + 1) % RING;
                let i0 = base + (r * RING + k) as u32;
                let i1 = base + (r * RING + k2) as u32;
                let j0 = base + ((r + 1) * RING + k) as u32;
                let j1 = base + ((r + 1) * RING + k2) as u32;
                faces.push([i0, j0, i1]);
                faces.push([i1, j0, j1]);
            }
        }
        for k in 0..RING {
            let k2 = (k + 1) % RING;
            faces.push([tip_a, base + k as u32, base + k2 as u32]);
            let l = (SEGS - 1) * RING;
            faces.push([tip_b, base + (l + k2) as u32, base + (l + k) as u32]);
        }
    }
    (pos, faces)
}

/// An animated capsule mesh around the bones of `frames` point sets (used for the optional
/// human capsule body and as a mesh layer for tests and benchmarks).
pub fn capsule_sequence(frames: &[&[[f32; 3]]], bones: &[(usize, usize)], radius: f32) -> MeshSeq {
    let per: Vec<TriMesh> = frames
        .par_iter()
        .map(|p| capsules(p, bones, radius))
        .collect();
    // Frames with skipped (NaN) bones would change the vertex count; pad them with the
    // first complete frame's topology by collapsing missing capsules to a point.
    let verts = per.iter().map(|(p, _)| p.len()).max().unwrap_or(0);
    let faces = per
        .iter()
        .find(|(p, _)| p.len() == verts)
        .map(|(_, f)| f.clone())
        .unwrap_or_default();
    let mut positions = Vec::with_capacity(verts * frames.len());
    for (p, _) in &per {
        if p.len() == verts {
            positions.extend_from_slice(p);
        } else {
            positions.extend(std::iter::repeat_n([f32::NAN; 3], verts));
        }
    }
    MeshSeq {
        frames: frames.len(),
        verts,
        positions,
        faces,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn normals_of_a_flat_square_point_up() {
        let p = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ];
        let f = [[0, 1, 2], [0, 2, 3]];
        for n in vertex_normals(&p, &f) {
            assert!((n[2] - 1.0).abs() < 1e-6 && n[0].abs() < 1e-6 && n[1].abs() < 1e-6);
        }
    }

    #[test]
    fn capsule_surrounds_its_bone_at_the_radius() {
        let pts = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let (p, f) = capsules(&pts, &[(1, 0)], 0.1);
        assert_eq!(p.len(), SEGS * RING + 2);
        assert_eq!(f.len(), (SEGS - 1) * RING * 2 + 2 * RING);
        // Body rings are exactly `radius` from the z axis.
        for q in &p[RING..3 * RING] {
            let r = (q[0] * q[0] + q[1] * q[1]).sqrt();
            assert!((r - 0.1).abs() < 1e-6, "{r}");
        }
        // Closed surface: every edge is used by exactly two triangles.
        let mut edges = std::collections::HashMap::new();
        for t in &f {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        assert!(edges.values().all(|&n| n == 2));
    }
}
