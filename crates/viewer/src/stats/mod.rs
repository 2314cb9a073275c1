//! `ipet stats`: the paper's Appendix D figures and the capture statistics of any dataset
//! or session folder.
//!
//! Per session (in parallel): the dog's keypoints from `--source` (`gt/dog.npz` `keypoints`,
//! `triangulated/dog.npz` `points`, `fit/dog.npz` `keypoints`; `auto` = triangulated, else
//! fit, else gt), its per-clip bone lengths ([`compute::bone_lengths`]); from
//! `keypoints2d/<camera>.npz` `dog` the detection rate per camera and keypoint (a detection:
//! finite x, y and score > 0) and, with `masks/<camera>.npz`, the fraction of those
//! detections that fall on the human mask; from `triangulated/dog.npz` the coverage (finite
//! points), the `source` fractions (measured / smoothed / filled) and the reprojection error
//! of the measured points (px).
//!
//! Over the dataset: per-breed mean bone lengths (Fig. 6a), the 2-D PCA embedding of the
//! per-clip bone-length vectors coloured by dog (Fig. 6b) and the dogs' silhouette in the
//! standardised space (the cluster-separation figure) — [`compute`]; pictures by [`plot`].
//! Writes `bones.png`, `embedding.png`, `separation.png`, `detections.png`,
//! `reprojection.png` (when triangulated), `stats.json` and `stats.md`.

pub mod compute;
pub mod plot;

use crate::error::{Result, ViewerError};
use ipet_core::npz::NpzIn;
use ipet_core::session::{DatasetInfo, SessionInfo, SessionPaths};
use ipet_core::skeleton::Skeleton;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Where the dog's 3-D keypoints come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// `triangulated/dog.npz`, else `fit/dog.npz`, else `gt/dog.npz`.
    Auto,
    Gt,
    Triangulated,
    Fit,
}

impl Source {
    /// Parses `auto`, `gt`, `triangulated`, `fit`.
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "auto" => Self::Auto,
            "gt" => Self::Gt,
            "triangulated" => Self::Triangulated,
            "fit" => Self::Fit,
            _ => {
                return Err(ViewerError::Usage(format!(
                    "--source {s}: expected auto, gt, triangulated or fit"
                )))
            }
        })
    }
}

/// One clip (session).
#[derive(Debug, Clone, Serialize)]
pub struct ClipStats {
    pub session: String,
    pub dog: String,
    pub breed: String,
    /// `gt`, `triangulated` or `fit`; empty when the session had none.
    pub source: String,
    pub frames: usize,
    /// Per bone (child -> parent, [`DatasetStats::bones`]) median length (m); NaN (JSON null)
    /// when measured in too few frames.
    pub bone_lengths_m: Vec<f64>,
    /// Triangulated: fraction of (frame, joint) entries with a point.
    pub coverage: Option<f64>,
    /// Triangulated: fractions measured / smoothed / filled (`source`), when written.
    pub measured: Option<f64>,
    pub smoothed: Option<f64>,
    pub filled: Option<f64>,
    pub reprojection_median_px: Option<f64>,
    pub reprojection_p90_px: Option<f64>,
    /// PCA coordinates (None when a bone length is missing).
    pub embedding: Option<[f64; 2]>,
    /// Silhouette of the clip among the dogs.
    pub silhouette: Option<f64>,
}

/// Detections of one camera name over every session that has it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CameraStats {
    /// Rows (frames) of detection files read.
    pub frames: u64,
    /// Per dog keypoint: rows with a detection.
    pub detected: Vec<u64>,
    /// Detections tested against a human mask, and of those inside it.
    pub mask_tested: u64,
    pub masked: u64,
}

impl CameraStats {
    /// Per keypoint detection rate.
    pub fn rates(&self) -> Vec<f64> {
        self.detected
            .iter()
            .map(|&d| d as f64 / self.frames.max(1) as f64)
            .collect()
    }
    /// Fraction of tested detections on the human mask.
    pub fn masked_fraction(&self) -> Option<f64> {
        (self.mask_tested > 0).then(|| self.masked as f64 / self.mask_tested as f64)
    }
}

/// A dog's clips.
#[derive(Debug, Clone, Serialize)]
pub struct DogStats {
    pub id: String,
    pub breed: String,
    pub clips: usize,
    pub silhouette: Option<f64>,
}

/// Everything `ipet stats` reports.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetStats {
    pub path: PathBuf,
    /// The skeleton (`dog`, `body`, `hands` or a TOML's name).
    pub skeleton: String,
    /// Bone names `Child-Parent`, the order of every bone vector.
    pub bones: Vec<String>,
    pub clips: Vec<ClipStats>,
    pub dogs: Vec<DogStats>,
    /// Per breed: clips and mean bone lengths (m) over them.
    pub breeds: BTreeMap<String, BreedStats>,
    /// Fraction of the bone-length variance on PC1 and PC2.
    pub explained: [f64; 2],
    /// Mean silhouette over the clips (None with fewer than two dogs).
    pub silhouette: Option<f64>,
    pub cameras: BTreeMap<String, CameraStats>,
    /// Keypoint names (the columns of the detection rates).
    pub keypoints: Vec<String>,
    /// Reprojection error of every measured triangulated point (px); not serialised.
    #[serde(skip)]
    pub reprojection_px: Vec<f64>,
    pub reprojection_median_px: Option<f64>,
    pub reprojection_p90_px: Option<f64>,
}

/// Per breed.
#[derive(Debug, Clone, Serialize)]
pub struct BreedStats {
    pub clips: usize,
    pub mean_bone_lengths_m: Vec<f64>,
}

struct Loaded {
    clip: ClipStats,
    cameras: Vec<(String, CameraStats)>,
    reprojection: Vec<f64>,
}

/// A session folder with its dog id and breed.
type SessionRef = (PathBuf, String, String);

/// The session folders of `path`: a dataset (with `dataset.toml`) or one session.
fn sessions(path: &Path) -> Result<Vec<SessionRef>> {
    if !path.exists() {
        return Err(ViewerError::Missing(path.to_path_buf()));
    }
    let ds = path.join("dataset.toml");
    if ds.exists() {
        let info = DatasetInfo::read(&ds)?;
        let breed: BTreeMap<&str, &str> = info
            .dogs
            .iter()
            .map(|d| (d.id.as_str(), d.breed.as_str()))
            .collect();
        let list = info
            .sessions
            .iter()
            .map(|s| {
                (
                    path.join("sessions").join(&s.id),
                    s.dog.clone(),
                    breed.get(s.dog.as_str()).unwrap_or(&"unknown").to_string(),
                )
            })
            .collect();
        return Ok(list);
    }
    let st = path.join("session.toml");
    if !st.exists() {
        return Err(ViewerError::input(
            path,
            "neither dataset.toml nor session.toml here; pass a dataset folder (ipet synth) or a session folder",
        ));
    }
    let info = SessionInfo::read(&st)?;
    Ok(vec![(path.to_path_buf(), info.dog, "unknown".into())])
}

/// Reads `key` (F, J, 3) of `file` as f32, row-major.
fn points(file: &Path, key: &str, joints: usize) -> Result<Vec<f32>> {
    let mut z = NpzIn::open(file)?;
    let a = z.f32(key, &[None, Some(joints), Some(3)])?;
    Ok(a.iter().copied().collect())
}

fn load_session(
    root: &Path,
    dog: &str,
    breed: &str,
    source: Source,
    skel: &Skeleton,
) -> Result<Loaded> {
    let info = SessionInfo::read(&root.join("session.toml"))?;
    let nj = skel.len();
    let paths = SessionPaths::new(root);
    let tri = paths.triangulated(&skel.name);
    let fit = paths.fit(&skel.name);
    let (gt, gt_key) = paths
        .gt_of(&skel.name)
        .unwrap_or_else(|| (paths.gt(&format!("{}.npz", skel.name)), "keypoints"));
    let pick: Option<(&str, PathBuf, &str)> = match source {
        Source::Gt => Some(("gt", gt.clone(), gt_key)),
        Source::Triangulated => Some(("triangulated", tri.clone(), "points")),
        Source::Fit => Some(("fit", fit.clone(), "keypoints")),
        Source::Auto => [
            ("triangulated", tri.clone(), "points"),
            ("fit", fit.clone(), "keypoints"),
            ("gt", gt.clone(), gt_key),
        ]
        .into_iter()
        .find(|(_, p, _)| p.exists()),
    };
    let bones = skel.bones();
    let (source_name, pts) = match pick {
        Some((name, file, key)) => {
            if !file.exists() {
                return Err(ViewerError::input(
                    &file,
                    format!("missing: --source {name} needs it; run the stage that writes it or pass --source auto"),
                ));
            }
            (name.to_string(), points(&file, key, nj)?)
        }
        None => (String::new(), Vec::new()),
    };
    let frames = pts.len() / (nj * 3);
    let bone_lengths_m = if pts.is_empty() {
        vec![f64::NAN; bones.len()]
    } else {
        compute::bone_lengths(&pts, nj, &bones)
    };
    let mut clip = ClipStats {
        session: info.id.clone(),
        dog: dog.to_string(),
        breed: breed.to_string(),
        source: source_name,
        frames,
        bone_lengths_m,
        coverage: None,
        measured: None,
        smoothed: None,
        filled: None,
        reprojection_median_px: None,
        reprojection_p90_px: None,
        embedding: None,
        silhouette: None,
    };
    let mut reprojection = Vec::new();
    if tri.exists() {
        let mut z = NpzIn::open(&tri)?;
        let p = z.f32("points", &[None, Some(nj), Some(3)])?;
        let n = p.len() / 3;
        let finite: Vec<bool> = p
            .as_slice()
            .map(|s| {
                s.chunks(3)
                    .map(|c| c.iter().all(|v| v.is_finite()))
                    .collect()
            })
            .unwrap_or_else(|| {
                let v: Vec<f32> = p.iter().copied().collect();
                v.chunks(3)
                    .map(|c| c.iter().all(|v| v.is_finite()))
                    .collect()
            });
        clip.coverage = Some(finite.iter().filter(|&&f| f).count() as f64 / n.max(1) as f64);
        let src: Option<Vec<u8>> = if z.has("source") {
            Some(
                z.read::<u8>("source", &[Some(p.shape()[0]), Some(nj)])?
                    .iter()
                    .copied()
                    .collect(),
            )
        } else {
            None
        };
        if let Some(s) = &src {
            let frac = |k: u8| s.iter().filter(|&&v| v == k).count() as f64 / n.max(1) as f64;
            clip.measured = Some(frac(1));
            clip.smoothed = Some(frac(2));
            clip.filled = Some(frac(3));
        }
        if z.has("error") {
            let e = z.f32("error", &[Some(p.shape()[0]), Some(nj)])?;
            for (i, &v) in e.iter().enumerate() {
                // measured points: source 1 or 2 (an estimate at a frame with detections)
                let measured = src.as_ref().map_or(finite[i], |s| matches!(s[i], 1 | 2));
                if measured && finite[i] && v.is_finite() {
                    reprojection.push(f64::from(v));
                }
            }
            if !reprojection.is_empty() {
                let mut r = reprojection.clone();
                clip.reprojection_median_px = Some(compute::quantile(&mut r, 0.5));
                clip.reprojection_p90_px = Some(compute::quantile(&mut r, 0.9));
            }
        }
    }
    let mut cameras = Vec::new();
    for cam in &info.cameras {
        let kp = root.join("keypoints2d").join(format!("{cam}.npz"));
        if !kp.exists() {
            continue;
        }
        let mut z = NpzIn::open(&kp)?;
        if !z.has(&skel.name) {
            continue; // this camera saw none of this skeleton
        }
        let d: Vec<f32> = z
            .f32(&skel.name, &[None, Some(nj), Some(3)])?
            .iter()
            .copied()
            .collect();
        let rows = d.len() / (nj * 3);
        let mask = root.join("masks").join(format!("{cam}.npz"));
        let mask = if mask.exists() {
            let (m, scale) = ipet_core::mask_npz::read_mask(&mask)?;
            Some((m, scale.max(1) as f64))
        } else {
            None
        };
        let mut c = CameraStats {
            frames: rows as u64,
            detected: vec![0; nj],
            ..Default::default()
        };
        // the human mask is tested against the dog's detections (it hides the human)
        let mask = if skel.name == "dog" { mask } else { None };
        for f in 0..rows {
            for j in 0..nj {
                let o = (f * nj + j) * 3;
                let (x, y, s) = (d[o], d[o + 1], d[o + 2]);
                if !(x.is_finite() && y.is_finite() && s.is_finite() && s > 0.0) {
                    continue;
                }
                c.detected[j] += 1;
                if let Some((m, scale)) = &mask {
                    let sh = m.shape();
                    if f < sh[0] {
                        c.mask_tested += 1;
                        let (r, q) = (
                            (f64::from(y) / scale).floor(),
                            (f64::from(x) / scale).floor(),
                        );
                        if r >= 0.0
                            && q >= 0.0
                            && (r as usize) < sh[1]
                            && (q as usize) < sh[2]
                            && m[[f, r as usize, q as usize]] > 0
                        {
                            c.masked += 1;
                        }
                    }
                }
            }
        }
        cameras.push((cam.clone(), c));
    }
    Ok(Loaded {
        clip,
        cameras,
        reprojection,
    })
}

/// Collects the statistics of `path` (a dataset or a session folder). `progress(done, total)`
/// after each session.
pub fn collect(
    path: &Path,
    source: Source,
    skel: &Skeleton,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<DatasetStats> {
    let list = sessions(path)?;
    if list.is_empty() {
        return Err(ViewerError::input(path, "the dataset lists no sessions"));
    }
    let done = AtomicUsize::new(0);
    let loaded: Vec<Loaded> = list
        .par_iter()
        .map(|(root, dog, breed)| {
            let r = load_session(root, dog, breed, source, skel);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, list.len());
            r
        })
        .collect::<Vec<_>>()
        // the first failing session in dataset order is reported, whichever thread failed first
        .into_iter()
        .collect::<Result<_>>()?;
    let bones: Vec<String> = skel
        .bones()
        .iter()
        .map(|&(c, p)| format!("{}-{}", skel.joints[c], skel.joints[p]))
        .collect();
    let mut clips: Vec<ClipStats> = Vec::with_capacity(loaded.len());
    let mut cameras: BTreeMap<String, CameraStats> = BTreeMap::new();
    let mut reprojection_px = Vec::new();
    for l in loaded {
        for (name, c) in l.cameras {
            let e = cameras.entry(name).or_insert_with(|| CameraStats {
                detected: vec![0; skel.len()],
                ..Default::default()
            });
            e.frames += c.frames;
            e.mask_tested += c.mask_tested;
            e.masked += c.masked;
            for (a, b) in e.detected.iter_mut().zip(&c.detected) {
                *a += b;
            }
        }
        reprojection_px.extend(l.reprojection);
        clips.push(l.clip);
    }
    // breeds: mean of the clips' lengths, NaN-skipping
    let mut breeds: BTreeMap<String, BreedStats> = BTreeMap::new();
    for b in clips
        .iter()
        .map(|c| c.breed.clone())
        .collect::<std::collections::BTreeSet<_>>()
    {
        let mine: Vec<&ClipStats> = clips.iter().filter(|c| c.breed == b).collect();
        let mean = (0..bones.len())
            .map(|k| {
                let v: Vec<f64> = mine
                    .iter()
                    .map(|c| c.bone_lengths_m[k])
                    .filter(|v| v.is_finite())
                    .collect();
                if v.is_empty() {
                    f64::NAN
                } else {
                    v.iter().sum::<f64>() / v.len() as f64
                }
            })
            .collect();
        breeds.insert(
            b,
            BreedStats {
                clips: mine.len(),
                mean_bone_lengths_m: mean,
            },
        );
    }
    // embedding and separation over the clips with every bone measured
    let full: Vec<usize> = (0..clips.len())
        .filter(|&i| {
            !clips[i].bone_lengths_m.is_empty()
                && clips[i].bone_lengths_m.iter().all(|v| v.is_finite())
        })
        .collect();
    let rows: Vec<Vec<f64>> = full
        .iter()
        .map(|&i| clips[i].bone_lengths_m.clone())
        .collect();
    let x = compute::standardise(&rows);
    let (coords, explained) = compute::pca2(&x);
    let dog_ids: Vec<String> = clips
        .iter()
        .map(|c| c.dog.clone())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let label: Vec<usize> = full
        .iter()
        .map(|&i| dog_ids.iter().position(|d| *d == clips[i].dog).unwrap_or(0))
        .collect();
    let sil = compute::silhouette(&x, &label);
    for (k, &i) in full.iter().enumerate() {
        clips[i].embedding = Some(coords[k]);
        clips[i].silhouette = sil.as_ref().map(|s| s[k]);
    }
    let dogs = dog_ids
        .iter()
        .map(|d| {
            let mine: Vec<&ClipStats> = clips.iter().filter(|c| &c.dog == d).collect();
            let s: Vec<f64> = mine.iter().filter_map(|c| c.silhouette).collect();
            DogStats {
                id: d.clone(),
                breed: mine.first().map(|c| c.breed.clone()).unwrap_or_default(),
                clips: mine.len(),
                silhouette: (!s.is_empty()).then(|| s.iter().sum::<f64>() / s.len() as f64),
            }
        })
        .collect();
    let silhouette = sil
        .as_ref()
        .filter(|s| !s.is_empty())
        .map(|s| s.iter().sum::<f64>() / s.len() as f64);
    let (reprojection_median_px, reprojection_p90_px) = if reprojection_px.is_empty() {
        (None, None)
    } else {
        let mut r = reprojection_px.clone();
        (
            Some(compute::quantile(&mut r, 0.5)),
            Some(compute::quantile(&mut r, 0.9)),
        )
    };
    Ok(DatasetStats {
        path: path.to_path_buf(),
        skeleton: skel.name.clone(),
        bones,
        clips,
        dogs,
        breeds,
        explained,
        silhouette,
        cameras,
        keypoints: skel.joints.clone(),
        reprojection_px,
        reprojection_median_px,
        reprojection_p90_px,
    })
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.filter(|v| v.is_finite())
        .map_or("–".into(), |v| format!("{v:.digits$}"))
}

/// The Markdown summary.
pub fn markdown(s: &DatasetStats) -> String {
    let mut m = String::new();
    m.push_str(&format!("# Dataset statistics: {}\n\n", s.path.display()));
    m.push_str(&format!(
        "{} clips, {} dogs, {} breeds. Bone-length PCA: PC1 {:.0} %, PC2 {:.0} % of the variance; dog separation (mean silhouette, standardised bone lengths): {}.\n\n",
        s.clips.len(),
        s.dogs.len(),
        s.breeds.len(),
        100.0 * s.explained[0],
        100.0 * s.explained[1],
        opt(s.silhouette, 2)
    ));
    m.push_str("## Mean bone lengths by breed (mm)\n\n| bone |");
    for b in s.breeds.keys() {
        m.push_str(&format!(" {b} |"));
    }
    m.push_str("\n|---|");
    for _ in &s.breeds {
        m.push_str("---|");
    }
    m.push('\n');
    for (k, bone) in s.bones.iter().enumerate() {
        m.push_str(&format!("| {bone} |"));
        for b in s.breeds.values() {
            m.push_str(&format!(
                " {} |",
                opt(Some(1000.0 * b.mean_bone_lengths_m[k]), 0)
            ));
        }
        m.push('\n');
    }
    m.push_str("\n## Dogs\n\n| dog | breed | clips | silhouette |\n|---|---|---|---|\n");
    for d in &s.dogs {
        m.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            d.id,
            d.breed,
            d.clips,
            opt(d.silhouette, 2)
        ));
    }
    if !s.cameras.is_empty() {
        m.push_str(&format!("\n## Detections per camera ({} keypoints)\n\n| camera | frames | mean detection rate | lowest keypoint | on the human mask |\n|---|---|---|---|---|\n", s.skeleton));
        for (name, c) in &s.cameras {
            let r = c.rates();
            let mean = r.iter().sum::<f64>() / r.len().max(1) as f64;
            let (lo, lv) = r
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map_or((0, f64::NAN), |(i, v)| (i, *v));
            m.push_str(&format!(
                "| {name} | {} | {:.3} | {} {:.3} | {} |\n",
                c.frames,
                mean,
                s.keypoints.get(lo).map_or("", String::as_str),
                lv,
                opt(c.masked_fraction(), 3)
            ));
        }
    }
    let tri: Vec<&ClipStats> = s.clips.iter().filter(|c| c.coverage.is_some()).collect();
    if !tri.is_empty() {
        m.push_str(&format!(
            "\n## Triangulation\n\nReprojection error of the measured points: median {} px, p90 {} px.\n\n| session | coverage | measured | smoothed | filled | reprojection median / p90 (px) |\n|---|---|---|---|---|---|\n",
            opt(s.reprojection_median_px, 1),
            opt(s.reprojection_p90_px, 1)
        ));
        for c in tri {
            m.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} / {} |\n",
                c.session,
                opt(c.coverage, 3),
                opt(c.measured, 3),
                opt(c.smoothed, 3),
                opt(c.filled, 3),
                opt(c.reprojection_median_px, 1),
                opt(c.reprojection_p90_px, 1)
            ));
        }
    }
    m
}

/// Writes the figures, `stats.json` and `stats.md` into `out`; returns the files written.
pub fn write(s: &DatasetStats, out: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).map_err(|e| ViewerError::Output {
        path: out.to_path_buf(),
        message: format!("cannot create the folder: {e}"),
    })?;
    let mut files = vec![
        plot::bones(s, &out.join("bones.png"))?,
        plot::embedding(s, &out.join("embedding.png"))?,
        plot::separation(s, &out.join("separation.png"))?,
    ];
    if !s.cameras.is_empty() {
        files.push(plot::detections(s, &out.join("detections.png"))?);
    }
    if !s.reprojection_px.is_empty() {
        files.push(plot::reprojection(s, &out.join("reprojection.png"))?);
    }
    let json = serde_json::to_string_pretty(s).map_err(|e| ViewerError::Output {
        path: out.join("stats.json"),
        message: e.to_string(),
    })?;
    ipet_core::fsutil::write_string_atomic(&out.join("stats.json"), &json)?;
    ipet_core::fsutil::write_string_atomic(&out.join("stats.md"), &markdown(s))?;
    files.push(out.join("stats.json"));
    files.push(out.join("stats.md"));
    Ok(files)
}
