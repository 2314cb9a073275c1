//! Snapshots of `ipet stats`'s figures (plotters on the CPU, no GPU) for a fixed set of
//! statistics: three dogs of two breeds, two cameras.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod snapshot;
use ipet_core::skeleton::Skeleton;
use snapshot::snapshot;
use std::collections::BTreeMap;
use viewer::stats::{self, BreedStats, CameraStats, ClipStats, DatasetStats, DogStats};

fn fixed() -> DatasetStats {
    let skel = Skeleton::dog();
    let bones: Vec<String> = skel
        .bones()
        .iter()
        .map(|&(c, p)| format!("{}-{}", skel.joints[c], skel.joints[p]))
        .collect();
    let nb = bones.len();
    let dogs = [
        ("dog01", "Beagle", 1.0),
        ("dog02", "Beagle", 1.1),
        ("dog03", "Shiba Inu", 0.8),
    ];
    let mut clips = Vec::new();
    for (d, (id, breed, k)) in dogs.iter().enumerate() {
        for c in 0..3 {
            let e = 0.004 * (c as f64 - 1.0);
            clips.push(ClipStats {
                session: format!("s{:04}", d * 3 + c + 1),
                dog: id.to_string(),
                breed: breed.to_string(),
                source: "gt".into(),
                frames: 300,
                bone_lengths_m: (0..nb).map(|b| k * (0.05 + 0.01 * b as f64) + e).collect(),
                coverage: None,
                measured: None,
                smoothed: None,
                filled: None,
                reprojection_median_px: None,
                reprojection_p90_px: None,
                embedding: Some([4.0 * (k - 1.0) + e * 50.0, e * 100.0 + d as f64 * 0.3]),
                silhouette: Some(0.9 - 0.1 * d as f64),
            });
        }
    }
    let mut breeds = BTreeMap::new();
    for b in ["Beagle", "Shiba Inu"] {
        let mine: Vec<&ClipStats> = clips.iter().filter(|c| c.breed == b).collect();
        breeds.insert(
            b.to_string(),
            BreedStats {
                clips: mine.len(),
                mean_bone_lengths_m: (0..nb)
                    .map(|k| {
                        mine.iter().map(|c| c.bone_lengths_m[k]).sum::<f64>() / mine.len() as f64
                    })
                    .collect(),
            },
        );
    }
    let mut cameras = BTreeMap::new();
    for (i, cam) in ["cam01", "cam02"].iter().enumerate() {
        cameras.insert(
            cam.to_string(),
            CameraStats {
                frames: 900,
                detected: (0..20)
                    .map(|j| 900 - (j as u64 * 37 + i as u64 * 100) % 700)
                    .collect(),
                mask_tested: 1000,
                masked: 40 + 30 * i as u64,
            },
        );
    }
    let reprojection_px: Vec<f64> = (0..2000)
        .map(|i| 2.0 + 6.0 * ((i * 7919) % 1000) as f64 / 1000.0)
        .collect();
    DatasetStats {
        path: "fixed".into(),
        skeleton: "dog".into(),
        bones,
        clips,
        dogs: dogs
            .iter()
            .enumerate()
            .map(|(d, (id, breed, _))| DogStats {
                id: id.to_string(),
                breed: breed.to_string(),
                clips: 3,
                silhouette: Some(0.9 - 0.1 * d as f64),
            })
            .collect(),
        breeds,
        explained: [0.9, 0.07],
        silhouette: Some(0.8),
        cameras,
        keypoints: skel.joints.clone(),
        reprojection_px,
        reprojection_median_px: Some(5.0),
        reprojection_p90_px: Some(7.4),
    }
}

#[test]
fn snapshot_stats_figures() {
    let st = fixed();
    let dir = tempfile::tempdir().unwrap();
    let files = stats::write(&st, dir.path()).unwrap();
    assert_eq!(files.len(), 7, "{files:?}");
    for name in [
        "bones",
        "embedding",
        "separation",
        "detections",
        "reprojection",
    ] {
        let img = image::open(dir.path().join(format!("{name}.png")))
            .unwrap()
            .to_rgba8();
        snapshot(&format!("stats_{name}"), &img, 0.002);
    }
    let md = std::fs::read_to_string(dir.path().join("stats.md")).unwrap();
    assert!(md.contains("| Beagle | Shiba Inu |"), "{md}");
    assert!(md.contains("| cam02 | 900 |"), "{md}");
}
