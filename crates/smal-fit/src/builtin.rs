//! Built-in procedural body models, so `ipet fit` works on a fresh clone with no download.
//!
//! ## Dog ([`dog`])
//! 27 joints on a SMAL-like tree rooted at the withers: spine and tail (2), chest, head with
//! eyes, nose and ears, and four legs of four joints each, named in [`DOG_JOINT_NAMES`] by
//! anatomy: front legs shoulder, elbow (keypoint `*_F_Elbow`), wrist (carpus, keypoint
//! `*_F_Knee`), paw; hind legs hip, knee (stifle, keypoint `*_B_Elbow` in AnimalPose's
//! naming), hock (keypoint `*_B_Knee`), paw. Every one of the 20 dog keypoints (paper Table 7) is a joint position
//! (map in [`DOG_KEYPOINT_JOINTS`]), so the keypoint tree of the synthetic generator is
//! reproduced exactly: the bone from a keypoint's parent to the keypoint is turned by the
//! joint sitting at the parent. The mesh (~3,000 vertices) is a set of smooth closed tubes and
//! ellipsoids around the bones (torso, head, ears, legs, paws, tail) with weights blended
//! across each joint.
//!
//! The shape space is a PCA (10 components, β in units of one standard deviation) of the
//! rest poses of 130 dogs stored as data in `builtin_dog_data.rs` ([`DOG_REST_VERSION`]; the
//! 11 breeds of the synthetic population from Pomeranian to Bernese Mountain Dog with their
//! size jitter, and the puppies), so every synthetic dog is represented to a few millimetres.
//! The data is generated, not computed at run time: a change to the synthetic generator does
//! not change `ipet fit`'s model until someone regenerates the file on purpose with
//! `cargo run -p smal-fit --example gen_builtin_dog -- crates/smal-fit/src/builtin_dog_data.rs`.
//!
//! ## Human ([`human`])
//! The 24 SMPL joints with SMPL's tree, a T-pose facing +x (z up, left = +y) with the
//! proportions of `synth::human` for a 1.75 m person, tube mesh, 4 shape coefficients
//! (height, leg length, arm length, width; linearised at the mean).

use crate::model::{KeypointSource, LbsModel};
use ipet_core::skeleton::{SMPL_JOINTS, SMPL_PARENTS};
use nalgebra::{DMatrix, Matrix3, Vector3};
use std::f64::consts::PI;

#[path = "builtin_dog_data.rs"]
mod data;
pub use data::DOG_REST_VERSION;

/// Joint names of the built-in dog.
pub const DOG_JOINT_NAMES: [&str; 27] = [
    "withers",
    "spine",
    "tail_base",
    "tail_mid",
    "chest",
    "head",
    "l_eye",
    "r_eye",
    "nose",
    "l_ear",
    "r_ear",
    "front_left_shoulder",
    "front_left_elbow",
    "front_left_wrist",
    "front_left_paw",
    "front_right_shoulder",
    "front_right_elbow",
    "front_right_wrist",
    "front_right_paw",
    "hind_left_hip",
    "hind_left_knee",
    "hind_left_hock",
    "hind_left_paw",
    "hind_right_hip",
    "hind_right_knee",
    "hind_right_hock",
    "hind_right_paw",
];

/// Parents of [`DOG_JOINT_NAMES`].
pub const DOG_PARENTS: [i32; 27] = [
    -1, 0, 1, 2, 0, 4, 5, 5, 5, 5, 5, 4, 11, 12, 13, 4, 15, 16, 17, 1, 19, 20, 21, 1, 23, 24, 25,
];

/// Model joint of each of the 20 dog keypoints (AnimalPose order).
pub const DOG_KEYPOINT_JOINTS: [usize; 20] = [
    6, 7, 9, 10, 8, 5, 2, 0, 12, 16, 20, 24, 13, 17, 21, 25, 14, 18, 22, 26,
];

/// Number of shape coefficients of the built-in dog.
pub const DOG_BETAS: usize = 10;

/// Mesh and joints of one body, before the shape space is built.
struct Body {
    verts: Vec<Vector3<f64>>,
    faces: Vec<[u32; 3]>,
    weights: Vec<Vec<(u32, f64)>>,
    joints: Vec<Vector3<f64>>,
}

fn perp_frame(d: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let up = if d.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let e1 = d.cross(&up).normalize();
    let e2 = d.cross(&e1);
    (e1, e2)
}

/// Append a closed tube from `a` to `b` (rings of `segs` vertices, radius `r(u)` with
/// u in [0, 1]; lateral scale `sy` on the first perpendicular axis) with per-ring weights.
#[allow(clippy::too_many_arguments)]
fn tube(
    body: &mut Body,
    a: Vector3<f64>,
    b: Vector3<f64>,
    rings: usize,
    segs: usize,
    r: &dyn Fn(f64) -> f64,
    sy: f64,
    w: &dyn Fn(f64) -> Vec<(u32, f64)>,
) {
    let d = b - a;
    let len = d.norm().max(1e-9);
    let dn = d / len;
    let (e1, e2) = perp_frame(&dn);
    let base = body.verts.len() as u32;
    // End caps: one vertex each.
    let w = |u: f64| -> Vec<(u32, f64)> { w(u).into_iter().filter(|e| e.1 > 0.0).collect() };
    body.verts.push(a - dn * r(0.0) * 0.3);
    body.weights.push(w(0.0));
    for i in 0..rings {
        let u = i as f64 / (rings - 1) as f64;
        let c = a + d * u;
        for s in 0..segs {
            let t = 2.0 * PI * s as f64 / segs as f64;
            let ru = r(u);
            body.verts
                .push(c + e1 * (ru * sy * t.cos()) + e2 * (ru * t.sin()));
            body.weights.push(w(u));
        }
    }
    body.verts.push(b + dn * r(1.0) * 0.3);
    body.weights.push(w(1.0));
    let s = segs as u32;
    let ring = |i: u32, k: u32| base + 1 + i * s + (k % s);
    for k in 0..s {
        body.faces.push([base, ring(0, k + 1), ring(0, k)]);
    }
    for i in 0..(rings as u32 - 1) {
        for k in 0..s {
            body.faces
                .push([ring(i, k), ring(i, k + 1), ring(i + 1, k + 1)]);
            body.faces
                .push([ring(i, k), ring(i + 1, k + 1), ring(i + 1, k)]);
        }
    }
    let last = base + 1 + rings as u32 * s;
    for k in 0..s {
        body.faces.push([
            last,
            ring(rings as u32 - 1, k),
            ring(rings as u32 - 1, k + 1),
        ]);
    }
}

/// Weights blending joint `a` (the bone's joint) with `pa` near u = 0 and `b` near u = 1.
fn bone_weights(pa: Option<usize>, a: usize, b: Option<usize>, u: f64) -> Vec<(u32, f64)> {
    let mut w = vec![(a as u32, 1.0)];
    if let Some(p) = pa {
        if u < 0.2 {
            let x = 0.5 * (1.0 - u / 0.2);
            w[0].1 -= x;
            w.push((p as u32, x));
        }
    }
    if let Some(c) = b {
        if u > 0.8 {
            let x = 0.5 * (u - 0.8) / 0.2;
            w[0].1 -= x;
            w.push((c as u32, x));
        }
    }
    w
}

/// One dog of the shape-space sample: size and rest keypoints.
#[derive(Debug, Clone, PartialEq)]
pub struct DogRest {
    /// Standing withers height (m).
    pub h: f64,
    /// Chest width relative to `h`.
    pub width: f64,
    /// Head size relative to `h`.
    pub head: f64,
    /// Rest keypoints (Table 7 order, body frame: x forward, z up, withers at (0, 0, h); m).
    pub keypoints: [Vector3<f64>; 20],
}

/// The rest shapes the built-in dog's shape space is built from (the committed data).
pub fn dog_rest_shapes() -> Vec<DogRest> {
    data::DOG_REST_SHAPES
        .iter()
        .map(|r| DogRest {
            h: r[0],
            width: r[1],
            head: r[2],
            keypoints: std::array::from_fn(|k| {
                Vector3::new(r[3 + 3 * k], r[4 + 3 * k], r[5 + 3 * k])
            }),
        })
        .collect()
}

fn dog_body(b: &DogRest) -> Body {
    let kp = b.keypoints;
    let h = b.h;
    let width = b.width * h;
    let tail_dir = Vector3::new(-0.8, 0.0, 0.6).normalize();
    let mut joints = vec![Vector3::zeros(); 27];
    for (k, &j) in DOG_KEYPOINT_JOINTS.iter().enumerate() {
        joints[j] = kp[k];
    }
    joints[1] = 0.5 * (kp[7] + kp[6]);
    joints[3] = kp[6] + tail_dir * 0.25 * h;
    joints[4] = kp[7];
    for (leg, upper) in [11usize, 15, 19, 23].iter().enumerate() {
        joints[*upper] = if leg < 2 { kp[5] } else { kp[6] };
    }
    let mut body = Body {
        verts: Vec::new(),
        faces: Vec::new(),
        weights: Vec::new(),
        joints: joints.clone(),
    };
    // Torso from behind the tail base to in front of the throat.
    let back = kp[7] - kp[6];
    let a = kp[6] - back * 0.08 + Vector3::new(0.0, 0.0, -0.1 * h);
    let bb = kp[5] + back * 0.1 + Vector3::new(0.0, 0.0, -0.05 * h);
    let rt = 0.2 * h;
    tube(
        &mut body,
        a,
        bb,
        30,
        24,
        &|u| rt * (0.75 + 0.5 * (PI * u).sin().sqrt()),
        width / (2.0 * rt) + 0.3,
        &|u| {
            let ws = ((0.6 - u) / 0.45).clamp(0.0, 1.0);
            let wc = ((u - 0.6) / 0.4).clamp(0.0, 1.0);
            let mut w = vec![(0u32, 1.0 - ws - wc)];
            if ws > 0.0 {
                w.push((1, ws));
            }
            if wc > 0.0 {
                w.push((4, wc));
            }
            w
        },
    );
    // Head: ellipsoid from behind the throat to the nose.
    let hs = b.head * h;
    let ha = kp[5] - (kp[4] - kp[5]) * 0.15;
    let hb = kp[4] + (kp[4] - kp[5]) * 0.05;
    tube(
        &mut body,
        ha,
        hb,
        16,
        20,
        &|u| 0.3 * hs * (PI * (0.08 + 0.84 * u)).sin().powf(0.7) + 0.02 * hs,
        1.1,
        &|_| vec![(5, 1.0)],
    );
    // Ears.
    for (side, j, k) in [(1.0, 9usize, 2usize), (-1.0, 10, 3)] {
        let base = kp[k];
        let tip = base + Vector3::new(-0.05, 0.25 * side, 1.0).normalize() * 0.35 * hs;
        tube(
            &mut body,
            base,
            tip,
            6,
            8,
            &|u| 0.1 * hs * (1.0 - 0.85 * u),
            0.4,
            &|u| {
                if u < 0.2 {
                    vec![(j as u32, 0.5 + 2.5 * u), (5, 0.5 - 2.5 * u)]
                } else {
                    vec![(j as u32, 1.0)]
                }
            },
        );
    }
    // Tail: two segments.
    let tip = kp[6] + tail_dir * 0.5 * h;
    tube(
        &mut body,
        kp[6],
        joints[3],
        8,
        10,
        &|u| 0.05 * h * (1.0 - 0.3 * u),
        1.0,
        &|u| bone_weights(Some(1), 2, Some(3), u),
    );
    tube(
        &mut body,
        joints[3],
        tip,
        8,
        10,
        &|u| 0.035 * h * (1.0 - 0.7 * u),
        1.0,
        &|u| bone_weights(Some(2), 3, None, u),
    );
    // Legs: upper, middle, lower bones and a paw.
    for upper in [11usize, 15, 19, 23] {
        let parent = if upper < 19 { 4 } else { 1 };
        let rs = [0.09 * h, 0.06 * h, 0.04 * h];
        for seg in 0..3 {
            let ja = upper + seg;
            let jb = ja + 1;
            let r0 = rs[seg];
            let r1 = if seg < 2 { rs[seg + 1] } else { 0.035 * h };
            let pa = if seg == 0 { parent } else { ja - 1 };
            tube(
                &mut body,
                joints[ja],
                joints[jb],
                10,
                12,
                &move |u| r0 + (r1 - r0) * u,
                1.0,
                &move |u| bone_weights(Some(pa), ja, if seg < 2 { Some(jb) } else { None }, u),
            );
        }
        let paw = joints[upper + 3];
        let toe = paw + Vector3::new(0.09 * h, 0.0, -0.01 * h);
        tube(
            &mut body,
            paw - Vector3::new(0.03 * h, 0.0, 0.0),
            toe,
            6,
            10,
            &|u| 0.045 * h * (PI * (0.1 + 0.8 * u)).sin(),
            1.0,
            &move |_| vec![((upper + 3) as u32, 1.0)],
        );
    }
    body
}

fn build_shape_space(bodies: &[Body], nb: usize) -> (Vec<f64>, DMatrix<f64>) {
    let n = bodies.len();
    let d = 3 * (bodies[0].verts.len() + bodies[0].joints.len());
    let mut x = DMatrix::<f64>::zeros(n, d);
    for (i, b) in bodies.iter().enumerate() {
        for (k, p) in b.verts.iter().chain(b.joints.iter()).enumerate() {
            for c in 0..3 {
                x[(i, 3 * k + c)] = p[c];
            }
        }
    }
    let mean: Vec<f64> = (0..d).map(|c| x.column(c).mean()).collect();
    for c in 0..d {
        let m = mean[c];
        for v in x.column_mut(c).iter_mut() {
            *v -= m;
        }
    }
    let g = &x * x.transpose();
    let eig = g.symmetric_eigen();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let mut dirs = DMatrix::<f64>::zeros(d, nb);
    let scale = 1.0 / ((n as f64 - 1.0).max(1.0)).sqrt();
    for (k, &o) in order.iter().take(nb).enumerate() {
        let v = eig.eigenvectors.column(o);
        let dir = x.transpose() * v * scale;
        dirs.set_column(k, &dir);
    }
    (mean, dirs)
}

#[allow(clippy::too_many_arguments)]
fn assemble(
    name: &str,
    joint_names: Vec<String>,
    parents: &[i32],
    template: &Body,
    mean: &[f64],
    dirs: &DMatrix<f64>,
    keypoint_names: Vec<String>,
    keypoints: Vec<KeypointSource>,
    limits: Vec<[(f64, f64); 3]>,
    prior_sigma: Vec<f64>,
) -> LbsModel {
    let nv = template.verts.len();
    let nj = template.joints.len();
    let nb = dirs.ncols();
    let pt = |k: usize| Vector3::new(mean[3 * k], mean[3 * k + 1], mean[3 * k + 2]);
    let mut shapedirs = vec![0.0; nv * 3 * nb];
    let mut joint_shapedirs = vec![0.0; nj * 3 * nb];
    for k in 0..nv + nj {
        for c in 0..3 {
            for b in 0..nb {
                let v = dirs[(3 * k + c, b)];
                if k < nv {
                    shapedirs[(k * 3 + c) * nb + b] = v;
                } else {
                    joint_shapedirs[((k - nv) * 3 + c) * nb + b] = v;
                }
            }
        }
    }
    LbsModel {
        name: name.into(),
        joint_names,
        parents: parents
            .iter()
            .map(|&p| if p < 0 { None } else { Some(p as usize) })
            .collect(),
        v_template: (0..nv).map(pt).collect(),
        faces: template.faces.clone(),
        num_betas: nb,
        shapedirs,
        posedirs: None,
        j_regressor: None,
        joints_template: (nv..nv + nj).map(pt).collect(),
        joint_shapedirs,
        bind_rot: vec![Matrix3::identity(); nj],
        weights: template.weights.clone(),
        keypoint_names,
        keypoints,
        limits,
        prior_sigma,
    }
}

/// The built-in procedural dog (see the module documentation).
pub fn dog() -> LbsModel {
    let bodies: Vec<Body> = dog_rest_shapes().iter().map(dog_body).collect();
    let (mean, dirs) = build_shape_space(&bodies, DOG_BETAS);
    let free = (-PI, PI);
    let limits: Vec<[(f64, f64); 3]> = (0..27)
        .map(|j| match j {
            0 => [(-1e9, 1e9); 3],
            1 | 4 => [(-0.6, 0.6); 3],
            5 => [(-1.3, 1.3); 3],
            2 | 3 => [(-1.5, 1.5); 3],
            _ => [free; 3],
        })
        .collect();
    let prior_sigma: Vec<f64> = (0..27)
        .map(|j| match j {
            0 => f64::INFINITY,
            1 | 4 => 0.25,
            5 => 0.6,
            11..=26 => 0.7,
            _ => 0.3,
        })
        .collect();
    assemble(
        "builtin-dog",
        DOG_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        &DOG_PARENTS,
        &bodies[0],
        &mean,
        &dirs,
        ipet_core::skeleton::DOG_JOINTS
            .iter()
            .map(|s| s.to_string())
            .collect(),
        DOG_KEYPOINT_JOINTS
            .iter()
            .map(|&j| KeypointSource::Joint(j))
            .collect(),
        limits,
        prior_sigma,
    )
}

/// SMPL-like T-pose joints of a person: height factor, leg, arm and width factors.
fn human_joints(s: f64, leg: f64, arm: f64, wd: f64) -> Vec<Vector3<f64>> {
    let hip_y = 0.08 * wd;
    let sh_y = 0.18 * wd;
    let pelvis_z = 0.955 + (leg - 1.0) * 0.88;
    let v = |x: f64, y: f64, z: f64| Vector3::new(x, y, z) * s;
    let ly = |l: f64| l * arm;
    vec![
        v(0.0, 0.0, pelvis_z),
        v(0.0, hip_y, pelvis_z - 0.085),
        v(0.0, -hip_y, pelvis_z - 0.085),
        v(0.0, 0.0, pelvis_z + 0.105),
        v(0.0, hip_y + 0.005, pelvis_z - 0.085 - 0.39 * leg),
        v(0.0, -hip_y - 0.005, pelvis_z - 0.085 - 0.39 * leg),
        v(0.0, 0.0, pelvis_z + 0.235),
        v(0.0, hip_y + 0.005, pelvis_z - 0.085 - 0.795 * leg),
        v(0.0, -hip_y - 0.005, pelvis_z - 0.085 - 0.795 * leg),
        v(0.0, 0.0, pelvis_z + 0.29),
        v(0.12, hip_y + 0.005, pelvis_z - 0.085 - 0.795 * leg - 0.055),
        v(0.12, -hip_y - 0.005, pelvis_z - 0.085 - 0.795 * leg - 0.055),
        v(0.0, 0.0, pelvis_z + 0.515),
        v(0.0, 0.07 * wd, pelvis_z + 0.445),
        v(0.0, -0.07 * wd, pelvis_z + 0.445),
        v(0.02, 0.0, pelvis_z + 0.615),
        v(0.0, sh_y, pelvis_z + 0.465),
        v(0.0, -sh_y, pelvis_z + 0.465),
        v(0.0, sh_y + ly(0.26), pelvis_z + 0.465),
        v(0.0, -sh_y - ly(0.26), pelvis_z + 0.465),
        v(0.0, sh_y + ly(0.51), pelvis_z + 0.465),
        v(0.0, -sh_y - ly(0.51), pelvis_z + 0.465),
        v(0.0, sh_y + ly(0.60), pelvis_z + 0.465),
        v(0.0, -sh_y - ly(0.60), pelvis_z + 0.465),
    ]
}

fn human_body(p: [f64; 4]) -> Body {
    let joints = human_joints(p[0], p[1], p[2], p[3]);
    let s = p[0];
    let mut body = Body {
        verts: Vec::new(),
        faces: Vec::new(),
        weights: Vec::new(),
        joints: joints.clone(),
    };
    let parents: Vec<Option<usize>> = SMPL_PARENTS
        .iter()
        .map(|&x| if x < 0 { None } else { Some(x as usize) })
        .collect();
    for c in 1..24 {
        let Some(par) = parents[c] else { continue };
        let r = match par {
            0 | 3 | 6 => 0.13,
            9 => 0.07,
            1 | 2 => 0.075,
            4 | 5 => 0.05,
            12 => 0.05,
            16 | 17 => 0.045,
            18 | 19 => 0.035,
            _ => 0.03,
        } * s;
        // Each bone is turned by its parent joint.
        let grand = parents[par];
        let child_has_bone = (0..24).any(|k| parents[k] == Some(c));
        let a = joints[par];
        let b = joints[c];
        tube(&mut body, a, b, 8, 12, &move |_| r, 1.0, &move |u| {
            bone_weights(grand, par, if child_has_bone { Some(c) } else { None }, u)
        });
    }
    // Head sphere.
    let hc = joints[15] + Vector3::new(0.0, 0.0, 0.05 * s);
    tube(
        &mut body,
        hc - Vector3::new(0.0, 0.0, 0.11 * s),
        hc + Vector3::new(0.0, 0.0, 0.11 * s),
        12,
        16,
        &|u| 0.1 * s * (PI * (0.05 + 0.9 * u)).sin(),
        0.9,
        &|_| vec![(15, 1.0)],
    );
    body
}

/// The built-in procedural human on the SMPL joint tree (see the module documentation).
pub fn human() -> LbsModel {
    let nominal = [1.0, 1.0, 1.0, 1.0];
    let steps = [0.06, 0.05, 0.05, 0.08];
    let t = human_body(nominal);
    let mean: Vec<f64> = t
        .verts
        .iter()
        .chain(t.joints.iter())
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    let d = mean.len();
    let mut dirs = DMatrix::<f64>::zeros(d, 4);
    for k in 0..4 {
        let mut q = nominal;
        q[k] += steps[k];
        let b = human_body(q);
        for (i, p) in b.verts.iter().chain(b.joints.iter()).enumerate() {
            for c in 0..3 {
                dirs[(3 * i + c, k)] = p[c] - mean[3 * i + c];
            }
        }
    }
    let limits = (0..24)
        .map(|j| {
            if j == 0 {
                [(-1e9, 1e9); 3]
            } else {
                [(-PI, PI); 3]
            }
        })
        .collect();
    let prior_sigma = (0..24)
        .map(|j| if j == 0 { f64::INFINITY } else { 0.6 })
        .collect();
    assemble(
        "builtin-human",
        SMPL_JOINTS.iter().map(|s| s.to_string()).collect(),
        &SMPL_PARENTS,
        &t,
        &mean,
        &dirs,
        SMPL_JOINTS.iter().map(|s| s.to_string()).collect(),
        (0..24).map(KeypointSource::Joint).collect(),
        limits,
        prior_sigma,
    )
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::model::LbsModel;

    /// Least-squares betas reproducing rest keypoints, and the worst residual (m).
    fn fit_rest(model: &LbsModel, kp: &[Vector3<f64>; 20]) -> f64 {
        let nb = model.num_betas;
        let mut a = DMatrix::<f64>::zeros(60, nb);
        let mut y = nalgebra::DVector::<f64>::zeros(60);
        for (k, &j) in DOG_KEYPOINT_JOINTS.iter().enumerate() {
            for c in 0..3 {
                y[3 * k + c] = kp[k][c] - model.joints_template[j][c];
                for b in 0..nb {
                    a[(3 * k + c, b)] = model.joint_shapedirs[(j * 3 + c) * nb + b];
                }
            }
        }
        let beta = a.clone().svd(true, true).solve(&y, 1e-12).unwrap();
        (a * beta - y).amax()
    }

    /// Rest keypoints of a synthetic dog body (the generator of `builtin_dog_data.rs`).
    fn synth_rest_keypoints(b: &synth::population::DogBody) -> [Vector3<f64>; 20] {
        let shape = synth::dog::DogShape::new(b);
        let off = synth::dog::rest_pose(&shape);
        let sk = ipet_core::Skeleton::dog();
        let mut p = [Vector3::zeros(); 20];
        for j in sk.topological_order() {
            p[j] = match sk.parents[j] {
                None => Vector3::new(0.0, 0.0, shape.h),
                Some(par) => p[par] + off[j],
            };
        }
        p
    }

    #[test]
    fn committed_rest_shapes_load() {
        let shapes = dog_rest_shapes();
        assert_eq!((shapes.len(), DOG_REST_VERSION), (130, 1));
        let (lo, hi) = shapes.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), d| {
            (lo.min(d.h), hi.max(d.h))
        });
        // Pomeranian puppies to Bernese Mountain Dogs.
        assert!(
            lo > 0.1 && lo < 0.3 && hi > 0.55 && hi < 0.8,
            "withers {lo}..{hi} m"
        );
        for d in &shapes {
            assert_eq!(
                d.keypoints[ipet_core::skeleton::DOG_WITHERS],
                Vector3::new(0.0, 0.0, d.h)
            );
            assert!(d.keypoints.iter().all(|p| p.iter().all(|v| v.is_finite())));
        }
    }

    #[test]
    fn dog_model_is_valid_and_spans_the_synthetic_breeds() {
        let dog = dog();
        dog.validate("builtin-dog").unwrap();
        assert!(
            (2000..6000).contains(&dog.num_vertices()),
            "{}",
            dog.num_vertices()
        );
        // Dogs of a population seed that was not in the PCA sample: within 3 mm.
        let mut worst: f64 = 0.0;
        for d in synth::population::dogs(77) {
            worst = worst.max(fit_rest(&dog, &synth_rest_keypoints(&d.body)));
        }
        assert!(worst < 0.003, "worst rest keypoint residual {worst} m");
    }

    #[test]
    fn human_model_is_valid() {
        let h = human();
        h.validate("builtin-human").unwrap();
        assert_eq!(h.num_joints(), 24);
        // Pelvis at 0.955 m, head at 1.57 m for beta = 0.
        assert!((h.joints_template[0].z - 0.955).abs() < 1e-9);
        assert!((h.joints_template[15].z - 1.57).abs() < 1e-9);
    }
}
