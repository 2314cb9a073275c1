//! `ipet import` on what real tools write: Pose2Sim's OpenPose BODY_25B JSON of a real
//! recording (`tests/data/pose2sim/`, BSD-3-Clause, see its README), then `ipet triangulate`
//! against Pose2Sim's own triangulation of the same detections.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{ipet, stderr, stdout};

use ipet_core::skeleton::{smpl, SMPL_JOINTS};
use std::path::{Path, PathBuf};
use std::process::Output;

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/pose2sim")
        .join(rel)
}

const TRIAL: &str = "S00_P00_T01_BalancingTrial";

/// `ipet import OUT --calibration Calib_qualisys.toml --format openpose --skeleton body
/// [extra] cam_0N=<folder>/cam0N_json ...` for the four cameras.
fn import(out: &Path, folders: &Path, extra: &[&str]) -> Output {
    let calib = data("Calib_qualisys.toml");
    let mut args: Vec<String> = vec![
        "import".into(),
        out.display().to_string(),
        "--calibration".into(),
        calib.display().to_string(),
        "--format".into(),
        "openpose".into(),
        "--skeleton".into(),
        "body".into(),
        "--fps".into(),
        "60".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    for c in 1..=4 {
        args.push(format!(
            "cam_0{c}={}",
            folders.join(format!("cam0{c}_json")).display()
        ));
    }
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    ipet(&argv)
}

fn keypoints2d(session: &Path, cam: &str) -> ndarray::ArrayD<f32> {
    ipet_core::npz::NpzIn::open(&session.join(format!("keypoints2d/{cam}.npz")))
        .unwrap()
        .f32("body", &[Some(60), Some(24), Some(3)])
        .unwrap()
}

/// Pose2Sim's unfiltered TRC (first 60 frames) in world coordinates: marker name -> (F, 3).
/// Pose2Sim writes TRC Y-up: world (calibration) = (Z, X, Y) of the columns.
fn pose2sim_trc() -> Vec<(String, Vec<[f64; 3]>)> {
    let text =
        std::fs::read_to_string(data(&format!("{TRIAL}/pose-3d/{TRIAL}_0-100.trc"))).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let names: Vec<&str> = lines[3]
        .split('\t')
        .skip(2)
        .filter(|n| !n.is_empty())
        .collect();
    let rows: Vec<Vec<f64>> = lines[5..]
        .iter()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split('\t').skip(2).map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 60);
    names
        .iter()
        .enumerate()
        .map(|(m, n)| {
            let track = rows
                .iter()
                .map(|r| [r[3 * m + 2], r[3 * m], r[3 * m + 1]])
                .collect();
            (n.to_string(), track)
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    assert!(!v.is_empty());
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Triangulated SMPL points of a session, `[frame][joint]`.
fn triangulated(session: &Path) -> Vec<Vec<[f64; 3]>> {
    let p = ipet_core::npz::NpzIn::open(&session.join("triangulated/body.npz"))
        .unwrap()
        .f32("points", &[Some(60), Some(24), Some(3)])
        .unwrap();
    (0..60)
        .map(|f| {
            (0..24)
                .map(|j| {
                    [
                        p[[f, j, 0]] as f64,
                        p[[f, j, 1]] as f64,
                        p[[f, j, 2]] as f64,
                    ]
                })
                .collect()
        })
        .collect()
}

/// SMPL joint -> Pose2Sim TRC marker, for the joints both have.
const SAME_JOINT: [(usize, &str); 12] = [
    (smpl::L_HIP, "LHip"),
    (smpl::R_HIP, "RHip"),
    (smpl::L_KNEE, "LKnee"),
    (smpl::R_KNEE, "RKnee"),
    (smpl::L_ANKLE, "LAnkle"),
    (smpl::R_ANKLE, "RAnkle"),
    (smpl::L_SHOULDER, "LShoulder"),
    (smpl::R_SHOULDER, "RShoulder"),
    (smpl::L_ELBOW, "LElbow"),
    (smpl::R_ELBOW, "RElbow"),
    (smpl::L_WRIST, "LWrist"),
    (smpl::R_WRIST, "RWrist"),
];

/// Median distance (m) of each SAME_JOINT joint of `session` to Pose2Sim's marker.
fn distance_to_pose2sim(session: &Path) -> Vec<(usize, f64)> {
    let ours = triangulated(session);
    let trc = pose2sim_trc();
    SAME_JOINT
        .iter()
        .map(|(j, name)| {
            let theirs = &trc.iter().find(|(n, _)| n == name).unwrap().1;
            let d = (0..60).map(|f| dist(&ours[f][*j], &theirs[f])).collect();
            (*j, median(d))
        })
        .collect()
}

#[test]
fn import_pose2sim_body25b_to_smpl_then_triangulate() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("t01");
    let o = import(&s, &data(&format!("{TRIAL}/pose-associated")), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    // The set comes from the Config.toml two folders above the trial, not from a guess.
    assert!(
        out.contains("keypoints: BODY_25B (pose_model = 'BODY_25B' in "),
        "{out}"
    );
    assert!(
        out.contains(
            "frames with a detection: cam_01 60/60, cam_02 60/60, cam_03 59/60, cam_04 60/60"
        ),
        "{out}"
    );
    assert!(
        out.contains("imported 4 cameras x 60 frames (24 joints, skeleton `body`)"),
        "{out}"
    );

    // cam01.0000.json through the shipped BODY_25B -> SMPL map.
    let k = keypoints2d(&s, "cam_01");
    let row = |j: usize| [k[[0, j, 0]], k[[0, j, 1]], k[[0, j, 2]]];
    assert_eq!(row(smpl::L_HIP), [478.869, 736.483, 0.675958]); // BODY_25B 11
    assert_eq!(row(smpl::R_HIP), [389.456, 725.953, 0.649799]); // BODY_25B 12
    assert_eq!(row(smpl::NECK), [463.158, 463.215, 0.64987]); // BODY_25B 17 UpperNeck
                                                              // pelvis = mean of the hips, score = the lower one.
    let pelvis = row(smpl::PELVIS);
    assert!(
        (pelvis[0] - (478.869 + 389.456) / 2.0).abs() < 1e-3,
        "{pelvis:?}"
    );
    assert!(
        (pelvis[1] - (736.483 + 725.953) / 2.0).abs() < 1e-3,
        "{pelvis:?}"
    );
    assert_eq!(pelvis[2], 0.649799);
    for j in [
        smpl::SPINE1,
        smpl::SPINE2,
        smpl::SPINE3,
        smpl::L_COLLAR,
        smpl::R_HAND,
    ] {
        assert!(k.slice(ndarray::s![.., j, 0]).iter().all(|v| v.is_nan()));
    }
    // cam03.0052.json holds `{}`: that frame is all missing, the others are there.
    let k3 = keypoints2d(&s, "cam_03");
    assert!(k3.slice(ndarray::s![52, .., 2]).iter().all(|&c| c == 0.0));
    assert!(k3.slice(ndarray::s![52, .., 0]).iter().all(|v| v.is_nan()));
    assert!(k3[[51, smpl::NECK, 2]] > 0.0 && k3[[53, smpl::NECK, 2]] > 0.0);

    let o = ipet(&["check", s.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));

    let o = ipet(&[
        "-q",
        "triangulate",
        s.to_str().unwrap(),
        "--skeleton",
        "body",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = triangulated(&s);
    let bone = |a: usize, b: usize| median((0..60).map(|f| dist(&p[f][a], &p[f][b])).collect());
    // An adult's thighs and shanks (Pose2Sim's own TRC: ~0.41-0.42 m and ~0.40-0.42 m).
    for (a, b, lo, hi) in [
        (smpl::L_HIP, smpl::L_KNEE, 0.3, 0.55),
        (smpl::R_HIP, smpl::R_KNEE, 0.3, 0.55),
        (smpl::L_KNEE, smpl::L_ANKLE, 0.3, 0.55),
        (smpl::R_KNEE, smpl::R_ANKLE, 0.3, 0.55),
        (smpl::L_SHOULDER, smpl::L_ELBOW, 0.2, 0.4),
        (smpl::L_HIP, smpl::R_HIP, 0.12, 0.3),
        (smpl::PELVIS, smpl::NECK, 0.4, 0.65),
    ] {
        let l = bone(a, b);
        assert!(
            (lo..hi).contains(&l),
            "{}-{}: {l} m",
            SMPL_JOINTS[a],
            SMPL_JOINTS[b]
        );
    }
    // Joint by joint, within a few cm of Pose2Sim's triangulation of the same detections.
    for (j, d) in distance_to_pose2sim(&s) {
        assert!(d < 0.06, "{}: {d} m from Pose2Sim's", SMPL_JOINTS[j]);
    }
    // Coverage and honesty on a real detector (median score 0.62, ~13 px noise at 1088x1920):
    // every detected joint is triangulated (the fixed two-view minimum of 0.7 kept 44 % of the
    // entries), at most 1 % of them filled, each point says so, and the points reproject
    // within a bound of the detector's noise.
    let mut z = ipet_core::npz::NpzIn::open(&s.join("triangulated/body.npz")).unwrap();
    let src = z.read::<u8>("source", &[Some(60), Some(24)]).unwrap();
    let err = z.f32("error", &[Some(60), Some(24)]).unwrap();
    let detected: Vec<usize> = (0..24)
        .filter(|&j| {
            ![
                smpl::SPINE1,
                smpl::SPINE2,
                smpl::SPINE3,
                smpl::L_COLLAR,
                smpl::R_COLLAR,
                smpl::L_HAND,
                smpl::R_HAND,
            ]
            .contains(&j)
        })
        .collect();
    let n = (60 * detected.len()) as f64;
    let count = |v: u8| {
        detected
            .iter()
            .map(|&j| (0..60).filter(|&f| src[[f, j]] == v).count())
            .sum::<usize>() as f64
    };
    let (missing, filled) = (count(0), count(3));
    assert!(missing / n <= 0.01, "missing {}", missing / n);
    assert!(filled / n <= 0.01, "filled {}", filled / n);
    for j in [smpl::SPINE1, smpl::L_COLLAR] {
        assert!(
            (0..60).all(|f| src[[f, j]] == 0),
            "an undetected joint was invented"
        );
    }
    let mut e: Vec<f32> = detected
        .iter()
        .flat_map(|&j| (0..60).map(move |f| (f, j)))
        .map(|(f, j)| err[[f, j]])
        .filter(|v| v.is_finite())
        .collect();
    e.sort_by(f32::total_cmp);
    let med = e[e.len() / 2];
    assert!(med < 16.0, "median reprojection {med} px");
}

#[test]
fn import_75_numbers_without_config_is_refused_and_body25_mislabels() {
    let tmp = tempfile::tempdir().unwrap();
    // The same JSON folders, copied where no Config.toml is within three folders.
    let folders = tmp.path().join("a/b/pose");
    for c in 1..=4 {
        let from = data(&format!("{TRIAL}/pose-associated/cam0{c}_json"));
        let to = folders.join(format!("cam0{c}_json"));
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(&from).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
    let s = tmp.path().join("s");
    let o = import(&s, &folders, &[]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    let first = folders.join("cam01_json/cam01.0000.json");
    assert!(e.starts_with("error: "), "{e}");
    assert!(e.contains(&first.display().to_string()), "{e}");
    assert!(
        e.contains("which BODY_25 and BODY_25B both have; say which with --keypoints body25 or --keypoints body25b"),
        "{e}"
    );
    assert!(!s.exists());

    // Said explicitly it imports, and labels as the file means.
    let o = import(&s, &folders, &["--keypoints", "body25b"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("keypoints: BODY_25B (--keypoints)"));
    let k = keypoints2d(&s, "cam_01");
    assert_eq!(k[[0, smpl::NECK, 0]], 463.158);

    // Read as BODY_25 the same numbers are other joints (BODY_25's Neck is BODY_25B's LEye):
    // the triangulated joints then lie far from Pose2Sim's.
    let wrong = tmp.path().join("wrong");
    let o = import(&wrong, &folders, &["--keypoints", "body25"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(keypoints2d(&wrong, "cam_01")[[0, smpl::NECK, 0]], 515.849);
    let o = ipet(&[
        "-q",
        "triangulate",
        wrong.to_str().unwrap(),
        "--skeleton",
        "body",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let far = distance_to_pose2sim(&wrong)
        .iter()
        .filter(|(_, d)| *d > 0.15)
        .count();
    assert!(far >= 8, "only {far} of 12 joints far from Pose2Sim's");
}

#[test]
fn import_raw_pose2sim_folders_and_help() {
    // The raw detector folders (1-2 people per frame here): the associated subject.
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("raw");
    let o = import(&s, &data(&format!("{TRIAL}/pose")), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("imported 4 cameras x 60 frames"),
        "{}",
        stdout(&o)
    );
    let k = ipet_core::npz::NpzIn::open(&s.join("keypoints2d/cam_02.npz"))
        .unwrap()
        .f32("body", &[Some(60), Some(24), Some(3)])
        .unwrap();
    assert_eq!(k[[0, smpl::NECK, 0]], 568.23);

    // A keypoint set with no shipped map to the skeleton is refused, naming the one it has.
    let o = ipet(&[
        "import",
        tmp.path().join("dog").to_str().unwrap(),
        "--calibration",
        data("Calib_qualisys.toml").to_str().unwrap(),
        "--format",
        "openpose",
        &format!(
            "cam_01={}",
            data(&format!("{TRIAL}/pose/cam01_json")).display()
        ),
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("no shipped map from BODY_25B keypoints to skeleton `dog` (there is one to body); pass --skeleton body"),
        "{e}"
    );

    let o = ipet(&["import", "--help"]);
    assert!(o.status.success());
    let h = stdout(&o);
    for v in [
        "body25",
        "body25b",
        "coco17",
        "coco18",
        "halpe26",
        "wholebody133",
        "ap10k",
        "animalpose",
        "hand-left",
    ] {
        assert!(
            h.contains(&format!("- {v}:")),
            "--keypoints {v} not in the help"
        );
    }
    assert!(
        h.contains(
            "--format openpose --skeleton body --fps 60 cam_01=T01/pose-associated/cam01_json"
        ),
        "{h}"
    );
}

/// An MMPose inferencer file (no names): one frame, one instance of `n` keypoints with
/// `x = 10 i, y = 10 i + 1, score 0.5`.
fn mmpose_file(path: &Path, n: usize) {
    let kps: Vec<String> = (0..n)
        .map(|i| format!("[{}, {}]", 10 * i, 10 * i + 1))
        .collect();
    let scores = vec!["0.5"; n].join(", ");
    std::fs::write(
        path,
        format!(
            r#"[{{"frame_id": 0, "instances": [{{"keypoints": [{}], "keypoint_scores": [{scores}]}}]}}]"#,
            kps.join(", ")
        ),
    )
    .unwrap();
}

fn import_mmpose(out: &Path, file: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<String> = vec![
        "import".into(),
        out.display().to_string(),
        "--calibration".into(),
        data("Calib_qualisys.toml").display().to_string(),
        "--format".into(),
        "mmpose".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    args.push(format!("cam_01={}", file.display()));
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    ipet(&argv)
}

#[test]
fn import_mmpose_sets_by_length_or_flag_with_shipped_maps() {
    let tmp = tempfile::tempdir().unwrap();
    let dog_kp = |s: &Path| {
        ipet_core::npz::NpzIn::open(&s.join("keypoints2d/cam_01.npz"))
            .unwrap()
            .f32("dog", &[Some(1), Some(20), Some(3)])
            .unwrap()
    };
    // 20 keypoints: only AnimalPose has 20; its shipped map keeps Table 7's tree
    // (AnimalPose 8 `L_F_Elbow` -> ipet 8 `L_F_Knee`).
    let f20 = tmp.path().join("ap20.json");
    mmpose_file(&f20, 20);
    let s = tmp.path().join("s20");
    let o = import_mmpose(&s, &f20, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("keypoints: AnimalPose (the only keypoint set with 20 points)"),
        "{}",
        stdout(&o)
    );
    let k = dog_kp(&s);
    assert_eq!(
        [k[[0, 8, 0]], k[[0, 8, 1]], k[[0, 8, 2]]],
        [80.0, 81.0, 0.5]
    );
    assert_eq!(k[[0, 12, 0]], 120.0);
    // `--joint-map animalpose` is the same map (the file has no names to map by).
    let s2 = tmp.path().join("s20b");
    let o = import_mmpose(&s2, &f20, &["--joint-map", "animalpose"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(dog_kp(&s2), k);

    // 17 keypoints: COCO-17 or AP-10K; refused without --keypoints.
    let f17 = tmp.path().join("k17.json");
    mmpose_file(&f17, 17);
    let o = import_mmpose(&tmp.path().join("s17"), &f17, &[]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("17 keypoints per instance, which COCO-17 and AP-10K both have; say which with --keypoints coco17 or --keypoints ap10k"),
        "{e}"
    );
    // AP-10K to the dog: Neck (3) -> Throat (5), L_Shoulder (5) -> L_F_Knee (8); no Withers.
    let s = tmp.path().join("s17d");
    let o = import_mmpose(&s, &f17, &["--keypoints", "ap10k"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let k = dog_kp(&s);
    assert_eq!(k[[0, 5, 0]], 30.0);
    assert_eq!(k[[0, 8, 0]], 50.0);
    assert!(k[[0, 7, 0]].is_nan() && k[[0, 7, 2]] == 0.0);
    // COCO-17 to SMPL: pelvis = mean of the hips (11, 12), neck = mean of the shoulders (5, 6).
    let s = tmp.path().join("s17b");
    let o = import_mmpose(&s, &f17, &["--keypoints", "coco17", "--skeleton", "body"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let b = ipet_core::npz::NpzIn::open(&s.join("keypoints2d/cam_01.npz"))
        .unwrap()
        .f32("body", &[Some(1), Some(24), Some(3)])
        .unwrap();
    assert_eq!(
        [b[[0, smpl::PELVIS, 0]], b[[0, smpl::PELVIS, 1]]],
        [115.0, 116.0]
    );
    assert_eq!([b[[0, smpl::NECK, 0]], b[[0, smpl::NECK, 1]]], [55.0, 56.0]);
    assert_eq!(b[[0, smpl::L_KNEE, 0]], 130.0);
    // A flag that does not fit the file's length is refused.
    let o = import_mmpose(&tmp.path().join("bad"), &f17, &["--keypoints", "halpe26"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("17 keypoints per instance, but HALPE-26 has 26"),
        "{}",
        stderr(&o)
    );
}

/// Issue 17.1: an import into an existing folder deleted it (videos, gt/, a user's files).
#[test]
fn import_never_deletes_an_existing_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let s = tmp.path().join("mine");
    std::fs::create_dir_all(s.join("videos")).unwrap();
    std::fs::write(s.join("videos/cam01.mp4"), b"my video").unwrap();
    std::fs::write(s.join("notes.txt"), b"my notes").unwrap();
    let folders = data(&format!("{TRIAL}/pose-associated"));
    let o = import(&s, &folders, &[]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(
        e.contains("already exists and is not empty") && e.contains("--force"),
        "{e}"
    );
    assert_eq!(std::fs::read(s.join("notes.txt")).unwrap(), b"my notes");
    assert!(!s.join("session.toml").exists());
    // --force replaces only what an import writes
    let o = import(&s, &folders, &["--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(s.join("notes.txt")).unwrap(), b"my notes");
    assert_eq!(
        std::fs::read(s.join("videos/cam01.mp4")).unwrap(),
        b"my video"
    );
    assert!(s.join("session.toml").is_file() && s.join("keypoints2d/cam_01.npz").is_file());
    let o = import(&s, &folders, &["--force"]);
    assert!(
        o.status.success(),
        "a second --force import: {}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(s.join("notes.txt")).unwrap(), b"my notes");
    // an empty folder is fine without --force; a bad --fps is refused before anything
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(import(&empty, &folders, &[]).status.success());
    let z = tmp.path().join("zero");
    let o = ipet(&[
        "import",
        z.to_str().unwrap(),
        "--calibration",
        data("Calib_qualisys.toml").to_str().unwrap(),
        "--format",
        "openpose",
        "--fps",
        "0",
        "cam_01=x",
    ]);
    assert!(
        !o.status.success()
            && stderr(&o).contains(
                "invalid value '0' for '--fps <FPS>': 0 must be a frame rate in (0, 10000]"
            ),
        "{}",
        stderr(&o)
    );
    assert!(!z.exists());
}

/// A copy of the raw detector folders with every file's `people` reversed (the order a
/// detector lists people in is arbitrary).
fn reversed_copy(to: &Path) {
    for c in 1..=4 {
        let from = data(&format!("{TRIAL}/pose/cam0{c}_json"));
        let dir = to.join(format!("cam0{c}_json"));
        std::fs::create_dir_all(&dir).unwrap();
        for e in std::fs::read_dir(&from).unwrap() {
            let p = e.unwrap().path();
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            if let Some(people) = v.get_mut("people").and_then(|p| p.as_array_mut()) {
                people.reverse();
            }
            std::fs::write(dir.join(p.file_name().unwrap()), v.to_string()).unwrap();
        }
    }
}

/// Several people per frame in real detector output: cam01 and cam02 hold the subject and a
/// false detection in every frame. The association picks the person that Pose2Sim's own person
/// association kept, in every frame and camera, whatever order the files list people in;
/// people[0] of reversed files (`--instance first`) takes the wrong one; `--all-instances`
/// writes each track as a session.
#[test]
fn association_keeps_pose2sim_subject_in_any_order() {
    let tmp = tempfile::tempdir().unwrap();
    let assoc = tmp.path().join("associated");
    let o = import(&assoc, &data(&format!("{TRIAL}/pose-associated")), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rev = tmp.path().join("reversed");
    reversed_copy(&rev);
    let raw = tmp.path().join("raw");
    // the copy has no Config.toml above it: name the set
    let kp: &[&str] = &["--keypoints", "body25b"];
    let o = import(&raw, &rev, kp);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("association: up to 3 people per frame; 2 tracks"),
        "{out}"
    );
    assert!(out.contains("<- imported"), "{out}");
    let first = tmp.path().join("first");
    let o = import(
        &first,
        &rev,
        &["--instance", "first", "--keypoints", "body25b"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for c in 1..=4 {
        let cam = format!("cam_0{c}");
        let want = keypoints2d(&assoc, &cam);
        let got = keypoints2d(&raw, &cam);
        let naive = keypoints2d(&first, &cam);
        let (mut same, mut compared, mut naive_same, mut fragments) = (0, 0, 0, 0);
        for f in 0..60usize {
            let w = want.slice(ndarray::s![f, .., ..]);
            if w.iter().all(|v| v.is_nan() || *v == 0.0) {
                continue; // Pose2Sim has no detection of the subject here
            }
            compared += 1;
            let eq = |x: &ndarray::ArrayD<f32>| {
                x.slice(ndarray::s![f, .., ..])
                    .iter()
                    .zip(w.iter())
                    .all(|(a, b)| a == b || (a.is_nan() && b.is_nan()))
            };
            if !eq(&got) {
                // OpenPose split the subject into two detections here (upper and lower body;
                // cam01 frame 37): Pose2Sim kept one fragment; the association merges both
                // (Subject::fragments). It must be the subject: inside the subject's box of
                // the frames around, holding Pose2Sim's fragment and the other piece.
                let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
                for g in [f.saturating_sub(1), (f + 1).min(59)] {
                    for j in 0..want.shape()[1] {
                        for k in 0..2 {
                            let v = want[[g, j, k]];
                            if v.is_finite() {
                                lo[k] = lo[k].min(v);
                                hi[k] = hi[k].max(v);
                            }
                        }
                    }
                }
                let inside = (0..got.shape()[1]).all(|j| {
                    (0..2).all(|k| {
                        let v = got[[f, j, k]];
                        let pad = 0.2 * (hi[k] - lo[k]);
                        !v.is_finite() || (v >= lo[k] - pad && v <= hi[k] + pad)
                    })
                });
                assert!(inside, "{cam} frame {f}: another person than the subject");
                // both pieces are merged: every joint Pose2Sim's fragment has, and more
                let valid = |x: &[f32]| x[2] > 0.0 && x[0].is_finite();
                // (joints both pieces have, at most 2, take the main piece's values)
                let (mut lost, mut differ, mut have, mut more) = (0, 0, 0, 0);
                for j in 0..want.shape()[1] {
                    let wj = [want[[f, j, 0]], want[[f, j, 1]], want[[f, j, 2]]];
                    let gj = [got[[f, j, 0]], got[[f, j, 1]], got[[f, j, 2]]];
                    if valid(&wj) {
                        have += 1;
                        lost += usize::from(!valid(&gj));
                        differ += usize::from(valid(&gj) && wj != gj);
                    } else if valid(&gj) {
                        more += 1;
                    }
                }
                assert!(
                    lost == 0 && differ <= 2 && have > 0 && more >= 3,
                    "{cam} frame {f}: the split detection is not merged (of Pose2Sim's piece's {have} joints {lost} lost, {differ} differ; {more} more)"
                );
                fragments += 1;
                continue;
            }
            same += usize::from(eq(&got));
            naive_same += usize::from(eq(&naive));
        }
        assert!(compared >= 55, "{cam}: {compared}");
        assert!(
            fragments <= 1,
            "{cam}: {fragments} frames with another fragment"
        );
        assert_eq!(
            same + fragments,
            compared,
            "{cam}: the associated person in {same} of {compared} frames"
        );
        if c <= 2 {
            assert_eq!(
                naive_same, 0,
                "{cam}: people[0] of reversed files is the other person"
            );
        }
    }
    let all = tmp.path().join("all");
    let o = import(&all, &rev, &["--all-instances", "--keypoints", "body25b"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(all.join("instance0/session.toml").exists());
    let k0 = keypoints2d(&all.join("instance0"), "cam_01");
    let k1 = keypoints2d(&raw, "cam_01");
    assert!(
        k0.iter()
            .zip(k1.iter())
            .all(|(a, b)| a == b || (a.is_nan() && b.is_nan())),
        "instance0 is the imported track"
    );
    let o = import(
        &tmp.path().join("bad"),
        &rev,
        &["--instance", "7", "--keypoints", "body25b"],
    );
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--instance 7: the association found"),
        "{}",
        stderr(&o)
    );
}
