//! The generated dog at the target dog's size (`ipet generate --dog`).
//!
//! The pet decoder draws a dog from the training population, so a session's 0.22 m dog can be
//! generated 0.33 m tall. [`rescale_frame`] fits each generated frame to the target's bone
//! lengths in two steps: a uniform scale about the withers ground point `(withers_x,
//! withers_y, 0)` (the point the pet pose is relative to, see [`crate::features::combine`]) by
//! `s = target size / generated size` (size = the sum of the 19 bone lengths of the Table 7
//! tree rooted at Withers, [`DOG_PARENTS`]), so the withers height and the stance scale
//! together; then the tree is rebuilt from the withers outward, each bone keeping its
//! direction and taking the target's length.
//!
//! Target bone lengths come from a dog npz ([`read_target`]): `triangulated/dog.npz`
//! (`points` (F, 20, 3), NaN allowed), `gt/dog.npz` (`bone_lengths` (20,), else `keypoints`)
//! or `fit/dog.npz` (`keypoints` (F, 20, 3)); keypoints give the median length per bone over
//! the frames where both ends are finite.

use crate::error::{GenError, Result};
use crate::pipeline::Generation;
use ipet_core::error::CoreError;
use ipet_core::npz::{Dim, NpzIn};
use ipet_core::skeleton::dog;
use std::path::{Path, PathBuf};

/// Parent of each dog keypoint in the Table 7 tree re-rooted at Withers (7), as
/// `ipet_core::skeleton::Skeleton::dog`; `None` for the withers.
pub const DOG_PARENTS: [Option<usize>; dog::COUNT] = [
    Some(5),
    Some(0),
    Some(0),
    Some(1),
    Some(2),
    Some(7),
    Some(7),
    None,
    Some(5),
    Some(5),
    Some(6),
    Some(6),
    Some(8),
    Some(9),
    Some(10),
    Some(11),
    Some(12),
    Some(13),
    Some(14),
    Some(15),
];

/// One frame of dog keypoints, world m.
pub type DogFrame = [[f64; 3]; dog::COUNT];

/// Keypoints in an order where every parent comes before its children (withers first).
fn tree_order() -> [usize; dog::COUNT] {
    let mut order = [dog::WITHERS; dog::COUNT];
    let mut done = [false; dog::COUNT];
    done[dog::WITHERS] = true;
    let mut n = 1;
    while n < dog::COUNT {
        let before = n;
        for j in 0..dog::COUNT {
            if let Some(p) = DOG_PARENTS[j] {
                if !done[j] && done[p] {
                    done[j] = true;
                    order[n] = j;
                    n += 1;
                }
            }
        }
        if n == before {
            break; // unreachable for a tree; keeps a broken table from looping
        }
    }
    order
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm(a: &[f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Length of the bone from each keypoint to its parent (m; 0 for the withers, NaN when an
/// end is not finite).
pub fn bone_lengths(frame: &DogFrame) -> [f64; dog::COUNT] {
    std::array::from_fn(|j| match DOG_PARENTS[j] {
        Some(p) => norm(&sub(&frame[j], &frame[p])),
        None => 0.0,
    })
}

/// Dog size: the sum of the 19 bone lengths (m).
pub fn size(lengths: &[f64; dog::COUNT]) -> f64 {
    lengths.iter().sum()
}

/// One frame at the target's size: uniform scale about the withers ground point by
/// `size(target) / size(frame)`, then each bone rebuilt from the withers outward with its
/// (scaled, hence unchanged) direction and the target's length. A zero-length generated bone
/// has no direction and stays zero length. Pure; `target` holds one length per keypoint
/// (to its parent; the withers entry is ignored).
pub fn rescale_frame(frame: &DogFrame, target: &[f64; dog::COUNT]) -> DogFrame {
    let gen = size(&bone_lengths(frame));
    let mut want = *target;
    want[dog::WITHERS] = 0.0;
    let s = if gen > 1e-12 { size(&want) / gen } else { 1.0 };
    let w = frame[dog::WITHERS];
    let ground = [w[0], w[1], 0.0];
    let scaled: DogFrame =
        std::array::from_fn(|j| std::array::from_fn(|k| ground[k] + s * (frame[j][k] - ground[k])));
    let mut out = scaled;
    for &j in tree_order().iter().skip(1) {
        let Some(p) = DOG_PARENTS[j] else { continue };
        let d = sub(&scaled[j], &scaled[p]);
        let l = norm(&d);
        let f = if l > 1e-12 { want[j] / l } else { 0.0 };
        out[j] = std::array::from_fn(|k| out[p][k] + f * d[k]);
    }
    out
}

/// The target dog of `ipet generate`.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetDog {
    /// Bone length from each keypoint to its parent (m; 0 for the withers).
    pub lengths: [f64; dog::COUNT],
    /// Median withers height over the file's frames (m), when it holds keypoints.
    pub withers_height: Option<f64>,
    /// The file read.
    pub source: PathBuf,
    /// The array the lengths came from (`bone_lengths`, `points` or `keypoints`).
    pub key: String,
}

/// The session's own dog, in the order `gt/dog.npz`, `triangulated/dog.npz`, `fit/dog.npz`;
/// `None` when the session has none of them.
pub fn session_target(session: &Path) -> Option<PathBuf> {
    let paths = ipet_core::session::SessionPaths::new(session);
    [
        paths.gt("dog.npz"),
        paths.triangulated("dog"),
        paths.fit("dog"),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

const HINT: &str = "--dog takes a dog npz with `bone_lengths` (20,) (gt/dog.npz) or dog keypoints `points` / `keypoints` (F, 20, 3) (triangulated/dog.npz, fit/dog.npz)";

/// Reads `key` as float64 (stored as float32 or float64), checking the shape.
fn read_floats(z: &mut NpzIn, key: &str, shape: &[Dim]) -> Result<(Vec<usize>, Vec<f64>)> {
    let path = z.path().to_path_buf();
    let wrap = |e: CoreError| match e {
        CoreError::Array { key, message, .. } => {
            GenError::input(&path, format!("array `{key}`: {message}; {HINT}"))
        }
        e => GenError::Core(e),
    };
    match z.read::<f32>(key, shape) {
        Ok(a) => Ok((
            a.shape().to_vec(),
            a.iter().map(|v| f64::from(*v)).collect(),
        )),
        Err(e32) => match z.read::<f64>(key, shape) {
            Ok(a) => Ok((a.shape().to_vec(), a.iter().copied().collect())),
            // a float64 array of the wrong shape: say so rather than "not float32"
            Err(e64) if e32.to_string().contains("unreadable") => Err(wrap(e64)),
            Err(_) => Err(wrap(e32)),
        },
    }
}

use ipet_core::stats::median;

fn frames_of(data: &[f64]) -> Vec<DogFrame> {
    data.chunks_exact(dog::COUNT * 3)
        .map(|c| std::array::from_fn(|j| [c[j * 3], c[j * 3 + 1], c[j * 3 + 2]]))
        .collect()
}

/// Median bone lengths (over frames where both ends are finite) and median withers height.
fn keypoint_lengths(path: &Path, key: &str, frames: &[DogFrame]) -> Result<[f64; dog::COUNT]> {
    let names = ipet_core::skeleton::DOG_JOINTS;
    let mut out = [0.0; dog::COUNT];
    for j in 0..dog::COUNT {
        let Some(p) = DOG_PARENTS[j] else { continue };
        let mut v: Vec<f64> = frames
            .iter()
            .map(|f| norm(&sub(&f[j], &f[p])))
            .filter(|l| l.is_finite())
            .collect();
        match median(&mut v) {
            Some(l) if l > 0.0 => out[j] = l,
            _ => {
                return Err(GenError::input(
                    path,
                    format!(
                        "array `{key}`: the bone {}–{} has no frame where both ends are finite (or is zero length); pass --dog a dog npz where every keypoint is seen (gt/dog.npz, fit/dog.npz)",
                        names[p], names[j]
                    ),
                ))
            }
        }
    }
    Ok(out)
}

fn withers_height(frames: &[DogFrame]) -> Option<f64> {
    let mut z: Vec<f64> = frames
        .iter()
        .map(|f| f[dog::WITHERS][2])
        .filter(|v| v.is_finite())
        .collect();
    median(&mut z)
}

/// Reads the target dog's bone lengths from `path`: `points` (F, 20, 3) (triangulated
/// layout), else `bone_lengths` (20,) (gt layout), else `keypoints` (F, 20, 3) (gt / fit
/// layout); keypoints give per-bone medians over finite frames. Errors name the file.
pub fn read_target(path: &Path) -> Result<TargetDog> {
    let mut z = NpzIn::open(path).map_err(|e| GenError::Invalid(format!("{e}; {HINT}")))?;
    let keys = z.keys()?;
    let has = |k: &str| keys.iter().any(|x| x == k);
    let kp_key = ["points", "keypoints"].into_iter().find(|k| has(k));
    let frames = match kp_key {
        Some(k) => {
            let (_, d) = read_floats(&mut z, k, &[None, Some(dog::COUNT), Some(3)])?;
            Some((k, frames_of(&d)))
        }
        None => None,
    };
    let wh = frames.as_ref().and_then(|(_, f)| withers_height(f));
    let lengths_from_frames = |k: &str, f: &[DogFrame]| keypoint_lengths(path, k, f);
    let (lengths, key) = match (&frames, has("bone_lengths")) {
        (Some(("points", f)), _) => (lengths_from_frames("points", f)?, "points"),
        (_, true) => {
            let (_, d) = read_floats(&mut z, "bone_lengths", &[Some(dog::COUNT)])?;
            let mut l = [0.0; dog::COUNT];
            for j in 0..dog::COUNT {
                if DOG_PARENTS[j].is_none() {
                    continue;
                }
                if !(d[j].is_finite() && d[j] > 0.0) {
                    return Err(GenError::input(
                        path,
                        format!(
                            "array `bone_lengths`: entry {j} ({}) is {}, not a positive length; {HINT}",
                            ipet_core::skeleton::DOG_JOINTS[j],
                            d[j]
                        ),
                    ));
                }
                l[j] = d[j];
            }
            (l, "bone_lengths")
        }
        (Some((k, f)), false) => (lengths_from_frames(k, f)?, *k),
        (None, false) => {
            return Err(GenError::input(
                path,
                format!(
                    "no `bone_lengths`, `points` or `keypoints` array (keys present: {}); {HINT}",
                    keys.join(", ")
                ),
            ))
        }
    };
    Ok(TargetDog {
        lengths,
        withers_height: wh,
        source: path.to_path_buf(),
        key: key.to_string(),
    })
}

/// Dog keypoints `keypoints` (F, 20, 3) of `path` (e.g. `gt/dog.npz`), world m.
pub fn read_keypoints(path: &Path) -> Result<Vec<DogFrame>> {
    let mut z = NpzIn::open(path)?;
    let (_, d) = read_floats(&mut z, "keypoints", &[None, Some(dog::COUNT), Some(3)])?;
    Ok(frames_of(&d))
}

/// What [`rescale_generation`] did (medians over every frame of every sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizeReport {
    /// Target dog size (sum of bone lengths, m).
    pub target_size: f64,
    /// Generated dog size before rescaling (m, median).
    pub generated_size: f64,
    /// Withers height before rescaling (m, median).
    pub withers_before: f64,
    /// Withers height after rescaling (m, median).
    pub withers_after: f64,
    /// Mean |generated − target| bone length before rescaling (m).
    pub bone_error_before: f64,
    /// Mean |generated − target| bone length after rescaling (m).
    pub bone_error_after: f64,
}

fn frame_at(kp: &[f64], i: usize) -> DogFrame {
    frames_of(&kp[i * dog::COUNT * 3..(i + 1) * dog::COUNT * 3])[0]
}

/// Mean absolute bone-length error of `frames` against `target` (m; the 19 bones).
pub fn bone_error(frames: &[DogFrame], target: &[f64; dog::COUNT]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for f in frames {
        let l = bone_lengths(f);
        for j in 0..dog::COUNT {
            if DOG_PARENTS[j].is_some() && l[j].is_finite() {
                sum += (l[j] - target[j]).abs();
                n += 1;
            }
        }
    }
    sum / n.max(1) as f64
}

/// Rescales every frame of every sample of `g` to `target` ([`rescale_frame`]) and updates
/// the withers trajectory (`translation`).
pub fn rescale_generation(g: &mut Generation, target: &[f64; dog::COUNT]) -> SizeReport {
    let n = g.samples * g.frames;
    let before: Vec<DogFrame> = (0..n).map(|i| frame_at(&g.keypoints, i)).collect();
    let mut sizes: Vec<f64> = before.iter().map(|f| size(&bone_lengths(f))).collect();
    let mut wb: Vec<f64> = before.iter().map(|f| f[dog::WITHERS][2]).collect();
    let after: Vec<DogFrame> = before.iter().map(|f| rescale_frame(f, target)).collect();
    let mut wa: Vec<f64> = after.iter().map(|f| f[dog::WITHERS][2]).collect();
    for (i, f) in after.iter().enumerate() {
        let o = i * dog::COUNT * 3;
        for (j, p) in f.iter().enumerate() {
            g.keypoints[o + j * 3..o + j * 3 + 3].copy_from_slice(p);
        }
        g.translation[i * 3..i * 3 + 3].copy_from_slice(&f[dog::WITHERS]);
    }
    let mut t = *target;
    t[dog::WITHERS] = 0.0;
    SizeReport {
        target_size: size(&t),
        generated_size: median(&mut sizes).unwrap_or(f64::NAN),
        withers_before: median(&mut wb).unwrap_or(f64::NAN),
        withers_after: median(&mut wa).unwrap_or(f64::NAN),
        bone_error_before: bone_error(&before, &t),
        bone_error_after: bone_error(&after, &t),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use ipet_core::npz::NpzOut;
    use ndarray::{Array1, Array3};

    /// A standing dog of roughly synthetic proportions, world m, withers at (1, 2, 0.3).
    fn dog(scale: f64) -> DogFrame {
        let rel: DogFrame = [
            [0.33, 0.03, 0.12],   // L_Eye
            [0.33, -0.03, 0.12],  // R_Eye
            [0.28, 0.05, 0.17],   // L_EarBase
            [0.28, -0.05, 0.17],  // R_EarBase
            [0.42, 0.0, 0.07],    // Nose
            [0.18, 0.0, 0.02],    // Throat
            [-0.35, 0.0, 0.0],    // TailBase
            [0.0, 0.0, 0.0],      // Withers
            [0.12, 0.08, -0.15],  // L_F_Knee
            [0.12, -0.08, -0.15], // R_F_Knee
            [-0.32, 0.08, -0.14], // L_B_Knee
            [-0.32, -0.08, -0.14],
            [0.13, 0.08, -0.22], // L_F_Elbow
            [0.13, -0.08, -0.22],
            [-0.36, 0.08, -0.22],
            [-0.36, -0.08, -0.22],
            [0.14, 0.08, -0.3], // L_F_Paw
            [0.14, -0.08, -0.3],
            [-0.33, 0.08, -0.3],
            [-0.33, -0.08, -0.3],
        ];
        std::array::from_fn(|j| {
            [
                1.0 + scale * rel[j][0],
                2.0 + scale * rel[j][1],
                scale * (0.3 + rel[j][2]),
            ]
        })
    }

    #[test]
    fn parents_are_the_withers_rooted_table_7_tree() {
        let sk = ipet_core::skeleton::Skeleton::dog();
        assert_eq!(sk.parents, DOG_PARENTS.to_vec());
        let o = tree_order();
        let mut seen = [false; dog::COUNT];
        for j in o {
            if let Some(p) = DOG_PARENTS[j] {
                assert!(seen[p], "{j} before its parent {p}");
            }
            seen[j] = true;
        }
        assert!(seen.iter().all(|s| *s));
    }

    #[test]
    fn rescaled_frame_has_target_lengths_and_generated_directions() {
        let big = dog(1.5);
        let small = dog(1.0);
        let mut target = bone_lengths(&small);
        // a non-uniform target: longer legs
        for j in [12, 13, 14, 15] {
            target[j] *= 1.2;
        }
        let out = rescale_frame(&big, &target);
        let l = bone_lengths(&out);
        for j in 0..dog::COUNT {
            if let Some(p) = DOG_PARENTS[j] {
                assert!(
                    (l[j] - target[j]).abs() < 1e-6,
                    "bone {j}: {} vs {}",
                    l[j],
                    target[j]
                );
                let a = sub(&big[j], &big[p]);
                let b = sub(&out[j], &out[p]);
                let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (norm(&a) * norm(&b));
                assert!(cos > 1.0 - 1e-12, "bone {j} turned: cos {cos}");
            }
        }
        // scaled about the withers ground point: x, y of the withers kept, height scaled
        let s = size(&target) / size(&bone_lengths(&big));
        assert!(
            (out[dog::WITHERS][0] - 1.0).abs() < 1e-12
                && (out[dog::WITHERS][1] - 2.0).abs() < 1e-12
        );
        assert!((out[dog::WITHERS][2] - s * big[dog::WITHERS][2]).abs() < 1e-12);
        // 1.5x dog to the 1x dog's (uniform) lengths: the whole 1x dog back
        let back = rescale_frame(&big, &bone_lengths(&small));
        for j in 0..dog::COUNT {
            for k in 0..3 {
                assert!((back[j][k] - small[j][k]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn a_dog_of_the_right_size_is_unchanged() {
        let d = dog(1.0);
        let out = rescale_frame(&d, &bone_lengths(&d));
        for j in 0..dog::COUNT {
            for k in 0..3 {
                assert!((out[j][k] - d[j][k]).abs() < 1e-9, "{j} {k}");
            }
        }
    }

    #[test]
    fn targets_are_read_from_gt_triangulated_and_fit_layouts() {
        let dir = tempfile::tempdir().unwrap();
        let d = dog(0.8);
        let want = bone_lengths(&d);
        let f = 12;
        let mut kp = Array3::<f32>::zeros((f, dog::COUNT, 3));
        for t in 0..f {
            for j in 0..dog::COUNT {
                for k in 0..3 {
                    kp[[t, j, k]] = d[j][k] as f32;
                }
            }
        }
        // gt: bone_lengths wins over keypoints
        let gt = dir.path().join("gt.npz");
        let bl = Array1::from_iter(want.iter().map(|v| *v as f32 * 1.1));
        NpzOut::new()
            .add("keypoints", kp.clone())
            .add("bone_lengths", bl)
            .write(&gt)
            .unwrap();
        let t = read_target(&gt).unwrap();
        assert_eq!(t.key, "bone_lengths");
        assert!((t.lengths[0] - want[0] * 1.1).abs() < 1e-6);
        assert!((t.withers_height.unwrap() - 0.24).abs() < 1e-6);
        // triangulated: points with NaN frames and an outlier frame; median per bone
        let mut pts = kp.clone();
        for k in 0..3 {
            pts[[0, 4, k]] = f32::NAN;
            pts[[1, 16, k]] = 9.0;
        }
        let tri = dir.path().join("tri.npz");
        NpzOut::new().add("points", pts).write(&tri).unwrap();
        let t = read_target(&tri).unwrap();
        assert_eq!(t.key, "points");
        for (j, (got, w)) in t.lengths.iter().zip(&want).enumerate() {
            assert!((got - w).abs() < 1e-6, "{j}");
        }
        // fit: keypoints (float64 accepted)
        let fit = dir.path().join("fit.npz");
        NpzOut::new()
            .add("keypoints", kp.mapv(f64::from))
            .write(&fit)
            .unwrap();
        let t = read_target(&fit).unwrap();
        assert_eq!(t.key, "keypoints");
        assert!((t.lengths[16] - want[16]).abs() < 1e-6);
    }

    #[test]
    fn unusable_dog_files_give_one_line_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let check = |p: &Path, what: &str| {
            let e = read_target(p).unwrap_err().to_string();
            assert!(e.contains(p.to_str().unwrap()), "{e}");
            assert!(e.contains(what), "{e}");
            assert!(e.contains("--dog"), "{e}");
            assert!(!e.contains('\n'), "{e}");
        };
        let none = dir.path().join("none.npz");
        NpzOut::new()
            .add("vertices", Array3::<f32>::zeros((2, 5, 3)))
            .write(&none)
            .unwrap();
        check(&none, "no `bone_lengths`");
        let shape = dir.path().join("shape.npz");
        NpzOut::new()
            .add("points", Array3::<f32>::zeros((4, 17, 3)))
            .write(&shape)
            .unwrap();
        check(&shape, "shape [4, 17, 3]");
        let nan = dir.path().join("nan.npz");
        NpzOut::new()
            .add("points", Array3::<f32>::from_elem((4, 20, 3), f32::NAN))
            .write(&nan)
            .unwrap();
        check(&nan, "no frame where both ends are finite");
        let bl = dir.path().join("bl.npz");
        NpzOut::new()
            .add("bone_lengths", Array1::<f32>::zeros(20))
            .write(&bl)
            .unwrap();
        check(&bl, "not a positive length");
        let toml = dir.path().join("session.toml");
        std::fs::write(&toml, "fps = 60\n").unwrap();
        check(&toml, "not a readable .npz");
        let bl = dir.path().join("bl19.npz");
        NpzOut::new()
            .add("bone_lengths", Array1::<f32>::ones(19))
            .write(&bl)
            .unwrap();
        check(&bl, "shape [19]");
    }

    #[test]
    fn session_target_prefers_gt_then_triangulated_then_fit() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(session_target(dir.path()), None);
        for d in ["fit", "triangulated", "gt"] {
            std::fs::create_dir_all(dir.path().join(d)).unwrap();
            std::fs::write(dir.path().join(d).join("dog.npz"), b"x").unwrap();
            assert_eq!(
                session_target(dir.path()),
                Some(dir.path().join(d).join("dog.npz"))
            );
        }
    }
}
