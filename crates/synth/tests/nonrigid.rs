//! The synthetic dog's non-rigidity (`synth::dog::soft`): how much each bone's length changes
//! over a clip, measured on simulated sessions of every category and several dogs, against the
//! figures real dog motion capture shows (Throat–Withers up to ~20 %, Throat–front knee
//! ~10-15 %, Withers–TailBase ~4-5 %, distal limb segments near-rigid), and the rigid dog.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipet_core::skeleton::dog;
use ipet_core::Skeleton;
use synth::dog::{Softness, FOOT_SLIDE_BOUND};
use synth::generate::simulate_session_with;
use synth::population::{dogs, humans, plan_sessions};

/// Per bone (indexed by child joint): (median length m, std / median, (p99 − p1) / median).
fn spreads(kp: &ndarray::Array3<f32>) -> Vec<(f64, f64, f64)> {
    let sk = Skeleton::dog();
    let frames = kp.shape()[0];
    let mut out = vec![(0.0, 0.0, 0.0); dog::COUNT];
    for (c, p) in sk.bones() {
        let mut l: Vec<f64> = (0..frames)
            .map(|f| {
                (0..3)
                    .map(|a| f64::from(kp[[f, c, a]] - kp[[f, p, a]]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        let n = l.len() as f64;
        let mean = l.iter().sum::<f64>() / n;
        let sd = (l.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        l.sort_by(f64::total_cmp);
        let q = |x: f64| l[((l.len() - 1) as f64 * x).round() as usize];
        let med = q(0.5);
        out[c] = (med, sd / med, (q(0.99) - q(0.01)) / med);
    }
    out
}

/// Bone groups: name and child joints.
const GROUPS: [(&str, &[usize]); 8] = [
    ("Throat-Withers", &[dog::THROAT]),
    ("Throat-F_Knee", &[dog::L_F_KNEE, dog::R_F_KNEE]),
    ("Withers-TailBase", &[dog::TAIL_BASE]),
    ("TailBase-B_Knee", &[dog::L_B_KNEE, dog::R_B_KNEE]),
    (
        "Knee-Elbow",
        &[
            dog::L_F_ELBOW,
            dog::R_F_ELBOW,
            dog::L_B_ELBOW,
            dog::R_B_ELBOW,
        ],
    ),
    (
        "Elbow-Paw",
        &[dog::L_F_PAW, dog::R_F_PAW, dog::L_B_PAW, dog::R_B_PAW],
    ),
    ("Throat-L_Eye", &[dog::L_EYE]),
    (
        "head (eyes, ears, nose)",
        &[dog::R_EYE, dog::L_EAR_BASE, dog::R_EAR_BASE, dog::NOSE],
    ),
];

#[test]
fn soft_dogs_flex_like_real_dogs_and_distal_limbs_stay_near_rigid() {
    let (n, seconds, seed) = (12, 20.0, 7);
    let d = dogs(seed);
    let h = humans(seed);
    let soft = Softness::default();
    // Per group: the (p99 − p1) range of every session and bone, and the relative std.
    let mut ranges: Vec<Vec<f64>> = vec![Vec::new(); GROUPS.len()];
    let mut stds: Vec<Vec<f64>> = vec![Vec::new(); GROUPS.len()];
    for p in plan_sessions(n, seed) {
        let s = simulate_session_with(&p, &d[p.dog], &h[p.human], seconds, 60.0, 20.0, 12, &soft);
        let sp = spreads(&s.dog.keypoints);
        for (g, (_, joints)) in GROUPS.iter().enumerate() {
            for &j in joints.iter() {
                ranges[g].push(sp[j].2);
                stds[g].push(sp[j].1);
            }
        }
        let (mean, max) = s.dog.foot_slide(60.0);
        assert!(
            mean < FOOT_SLIDE_BOUND.0 && max < FOOT_SLIDE_BOUND.1,
            "{}: slide {mean} m/s, {max} m/frame",
            p.id
        );
        // gt bone lengths are the clip medians, their std the spread.
        for (c, _) in Skeleton::dog().bones() {
            assert!((f64::from(s.dog.bone_lengths[c]) - sp[c].0).abs() < 1e-6);
            assert!(f64::from(s.dog.bone_length_std[c]) <= sp[c].1 * sp[c].0 * 1.0001 + 1e-9);
        }
    }
    println!(
        "bone-length spread over {n} sessions of {seconds} s: (p99 - p1) / median, min / median / max over sessions; std / median, median"
    );
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[0], v[v.len() / 2], v[v.len() - 1])
    };
    let mut stats = Vec::new();
    for (g, (name, _)) in GROUPS.iter().enumerate() {
        let r = med(&mut ranges[g]);
        let sd = med(&mut stds[g]).1;
        println!(
            "  {name:24} range {:5.1} / {:5.1} / {:5.1} %   std {:4.1} %",
            100.0 * r.0,
            100.0 * r.1,
            100.0 * r.2,
            100.0 * sd
        );
        stats.push((r, sd));
    }
    // Bands (docs/FORMATS.md "gt/dog.npz"): the median session's range.
    let band = |g: usize, lo: f64, hi: f64| {
        let m = stats[g].0 .1;
        assert!(
            m >= lo && m <= hi,
            "{}: median range {:.3} outside [{lo}, {hi}]",
            GROUPS[g].0,
            m
        );
    };
    band(0, 0.14, 0.24); // Throat-Withers: up to ~20 %
    band(1, 0.09, 0.16); // Throat-F_Knee: ~10-15 %
    band(2, 0.035, 0.06); // Withers-TailBase: ~4-5 %
                          // Distal limb segments: near-rigid in every session.
    for g in [4, 5] {
        assert!(stats[g].0 .2 < 0.03, "{}: {:?}", GROUPS[g].0, stats[g]);
    }
}

#[test]
fn the_rigid_dog_keeps_every_bone_length() {
    let seed = 3;
    let d = dogs(seed);
    let h = humans(seed);
    let sk = Skeleton::dog();
    for p in plan_sessions(4, seed) {
        let s = simulate_session_with(
            &p,
            &d[p.dog],
            &h[p.human],
            8.0,
            60.0,
            20.0,
            12,
            &Softness::rigid(),
        );
        let k = &s.dog.keypoints;
        for f in 0..s.script.frames {
            for (c, par) in sk.bones() {
                let l: f32 = (0..3)
                    .map(|a| (k[[f, c, a]] - k[[f, par, a]]).powi(2))
                    .sum::<f32>()
                    .sqrt();
                assert!(
                    (l - s.dog.bone_lengths[c]).abs() < 2e-4,
                    "{} bone {c} frame {f}: {l} vs {}",
                    p.id,
                    s.dog.bone_lengths[c]
                );
            }
        }
        assert!(s.dog.bone_length_std.iter().all(|&v| v == 0.0));
    }
}
