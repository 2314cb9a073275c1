//! Unit tests of the human animation.

use super::hands::{mano_parent, FingerPose};
use super::math::safe_normalize;
use super::skeleton::{parent_of, read_row};
use super::*;
use crate::script::{
    wrap_angle, Activity, Gesture, GestureEvent, HumanKey, HumanPosture, PostureEvent, Script,
};
use ipet_core::session::Category;
use nalgebra::Vector2;
use ndarray::s;

const FPS: f64 = 60.0;

fn ev(start: f64, end: f64, gesture: Gesture, side: Side) -> GestureEvent {
    GestureEvent {
        start,
        end,
        gesture,
        side,
        target: None,
    }
}

fn base_script(frames: usize) -> Script {
    Script {
        fps: FPS,
        frames,
        category: Category::Commanding,
        clap_time: 0.5,
        human_path: vec![HumanKey {
            t: 0.0,
            pos: Vector2::new(0.0, 0.0),
            yaw: 0.0,
        }],
        postures: vec![],
        gestures: vec![],
        voice: vec![],
        commands: vec![],
        activities: vec![],
        caption: String::new(),
    }
}

/// 6 s: clap at 0.5 s, fist 1-2 s, flat palm 2-3 s, walk 2 m from 3 to 5 s, crouch from
/// 4.9 s (beyond the end), beckon 5.0-5.9 s.
fn test_script() -> Script {
    let mut sc = base_script(360);
    sc.human_path = vec![
        HumanKey {
            t: 0.0,
            pos: Vector2::new(0.0, 0.0),
            yaw: 0.0,
        },
        HumanKey {
            t: 3.0,
            pos: Vector2::new(0.0, 0.0),
            yaw: 0.0,
        },
        HumanKey {
            t: 5.0,
            pos: Vector2::new(2.0, 0.0),
            yaw: 0.0,
        },
    ];
    sc.postures = vec![PostureEvent {
        start: 4.9,
        end: 7.0,
        posture: HumanPosture::Crouch,
    }];
    sc.gestures = vec![
        ev(0.1, 0.9, Gesture::Clap, Side::Right),
        ev(1.0, 2.0, Gesture::Fist, Side::Right),
        ev(2.0, 3.0, Gesture::FlatPalm, Side::Right),
        ev(5.0, 5.9, Gesture::Beckon, Side::Right),
    ];
    sc
}

fn params() -> HumanParams {
    HumanParams {
        height: 1.75,
        gesture_speed: 1.0,
        amplitude: 1.0,
        handedness: Side::Right,
        seed: 7,
    }
}

fn jp(tr: &HumanTrack, f: usize, j: usize) -> V3 {
    V3::new(
        tr.joints[[f, j, 0]] as f64,
        tr.joints[[f, j, 1]] as f64,
        tr.joints[[f, j, 2]] as f64,
    )
}

fn hk(tr: &HumanTrack, f: usize, k: usize) -> V3 {
    V3::new(
        tr.hands[[f, k, 0]] as f64,
        tr.hands[[f, k, 1]] as f64,
        tr.hands[[f, k, 2]] as f64,
    )
}

fn frame_at(t: f64) -> usize {
    (t * FPS).round() as usize
}

/// A dog standing 0.75 m in front of the origin, facing −y, right front paw raised.
fn dog_array(frames: usize) -> Array3<f32> {
    let mut d = Array3::<f32>::zeros((frames, 20, 3));
    for f in 0..frames {
        let mut set = |k: usize, p: [f32; 3]| {
            for c in 0..3 {
                d[[f, k, c]] = p[c];
            }
        };
        for k in 0..20 {
            set(k, [0.75, 0.0, 0.3]);
        }
        set(7, [0.75, 0.1, 0.48]); // withers
        set(6, [0.75, 0.55, 0.45]); // tail base
        set(4, [0.75, -0.3, 0.5]); // nose
        set(16, [0.72, 0.06, 0.03]); // left front paw
        set(17, [0.45, -0.05, 0.32]); // right front paw, raised (offered)
    }
    d
}

#[test]
fn human_shapes_and_finite() {
    let sc = test_script();
    let tr = animate_human(&sc, &params(), None);
    let n = sc.frames;
    assert_eq!(tr.frames(), n);
    assert_eq!(tr.joints.shape(), &[n, 24, 3]);
    assert_eq!(tr.rest_offsets.shape(), &[24, 3]);
    assert_eq!(tr.local_rotations.shape(), &[n, 24, 3]);
    assert_eq!(tr.root_translation.shape(), &[n, 3]);
    assert_eq!(tr.hands.shape(), &[n, 42, 3]);
    assert_eq!(tr.hand_pose.shape(), &[n, 2, 15, 3]);
    assert_eq!(tr.ego_position.shape(), &[n, 3]);
    assert_eq!(tr.ego_rvec.shape(), &[n, 3]);
    for a in [tr.joints.iter(), tr.local_rotations.iter(), tr.hands.iter()] {
        assert!(a.clone().all(|x| x.is_finite()));
    }
    assert!(tr.hand_pose.iter().all(|x| x.is_finite()));
    assert!(tr.root_translation.iter().all(|x| x.is_finite()));
    assert!(tr.ego_position.iter().all(|x| x.is_finite()));
    assert!(tr.ego_rvec.iter().all(|x| x.is_finite()));
    assert_eq!(tr.capsules(0).len(), 11);
    assert!(tr.capsules(n).is_empty());
    let empty = animate_human(&base_script(0), &params(), None);
    assert_eq!(empty.frames(), 0);
}

#[test]
fn human_fk_consistency() {
    let sc = test_script();
    let tr = animate_human(&sc, &params(), None);
    let mut worst = 0.0f32;
    for f in 0..tr.frames() {
        let r = tr.root_translation.row(f);
        let p = forward_kinematics(
            &tr.rest_offsets,
            tr.local_rotations.slice(s![f, .., ..]),
            [r[0], r[1], r[2]],
        );
        for j in 0..24 {
            for k in 0..3 {
                worst = worst.max((p[[j, k]] - tr.joints[[f, j, k]]).abs());
            }
        }
        // Hand wrists are the body wrists.
        for (h, wj) in [(0usize, L_WRIST), (1, R_WRIST)] {
            for k in 0..3 {
                assert_eq!(tr.hands[[f, h * 21, k]], tr.joints[[f, wj, k]]);
            }
        }
    }
    println!("FK max deviation {worst:e} m");
    assert!(worst <= 1e-4, "FK deviation {worst}");
}

#[test]
fn human_bone_lengths_constant() {
    let sc = test_script();
    let tr = animate_human(&sc, &params(), Some(&dog_array(sc.frames)));
    let mut worst = 0.0f64;
    for f in 0..tr.frames() {
        for j in 1..24 {
            let par = parent_of(j).unwrap_or(0);
            let l = (jp(&tr, f, j) - jp(&tr, f, par)).norm();
            let l0 = read_row(tr.rest_offsets.view(), j).norm();
            worst = worst.max((l - l0).abs() / l0);
        }
    }
    // Hand bones too (relative to frame 0).
    let mut worst_h = 0.0f64;
    for f in 0..tr.frames() {
        for h in 0..2 {
            for j in 1..21 {
                let par = mano_parent(j).unwrap_or(0);
                let l = (hk(&tr, f, h * 21 + j) - hk(&tr, f, h * 21 + par)).norm();
                let l0 = (hk(&tr, 0, h * 21 + j) - hk(&tr, 0, h * 21 + par)).norm();
                worst_h = worst_h.max((l - l0).abs() / l0);
            }
        }
    }
    println!("bone length max relative deviation body {worst:e} hands {worst_h:e}");
    assert!(worst <= 1e-4, "{worst}");
    assert!(worst_h <= 1e-3, "{worst_h}");
}

#[test]
fn human_walk_feet_do_not_slide() {
    let sc = test_script();
    let tr = animate_human(&sc, &params(), None);
    let n = tr.frames();
    for (name, j) in [
        ("left ankle", L_ANKLE),
        ("right ankle", R_ANKLE),
        ("left foot", L_FOOT),
        ("right foot", R_FOOT),
    ] {
        let zmin = (0..n)
            .map(|f| jp(&tr, f, j).z)
            .fold(f64::INFINITY, f64::min);
        let ground = |f: usize| jp(&tr, f, j).z <= zmin + 0.02;
        let mut sum = 0.0;
        let mut cnt = 0usize;
        let mut walk_ground = 0usize;
        for f in 1..n {
            if ground(f) && ground(f - 1) {
                let d = jp(&tr, f, j) - jp(&tr, f - 1, j);
                sum += (d.x * d.x + d.y * d.y).sqrt();
                cnt += 1;
                if (frame_at(3.0)..frame_at(5.0)).contains(&f) {
                    walk_ground += 1;
                }
            }
        }
        let mean = sum / cnt.max(1) as f64;
        let travelled = jp(&tr, n - 1, j).x - jp(&tr, 0, j).x;
        println!(
            "{name}: z_min {zmin:.4} grounded pairs {cnt} (walk {walk_ground}) mean slide \
             {:.5} m/frame, travelled {travelled:.2} m",
            mean
        );
        assert!(mean <= 0.01, "{name} slides {mean} m/frame");
        assert!(walk_ground > 20, "{name}: no stance during the walk");
        assert!(travelled > 1.6, "{name} travelled {travelled}");
    }
    // Feet on the ground while standing: the toes at ~2 cm, the ankles at ~7.5 cm.
    let f = frame_at(1.5);
    for j in [L_FOOT, R_FOOT] {
        assert!((jp(&tr, f, j).z - 0.02).abs() < 0.01, "{}", jp(&tr, f, j).z);
    }
    for j in [L_ANKLE, R_ANKLE] {
        assert!((jp(&tr, f, j).z - 0.075).abs() < 0.01);
    }
    // The pelvis moved 2 m, bobbing only a few cm.
    let r = tr.root_translation.row(n - 1);
    assert!((r[0] - 2.0).abs() < 0.2, "{}", r[0]);
    let stand = tr.root_translation[[frame_at(2.5), 2]];
    let low = (frame_at(3.0)..frame_at(4.8))
        .map(|f| tr.root_translation[[f, 2]])
        .fold(f32::INFINITY, f32::min);
    println!("pelvis {stand:.3} standing, lowest {low:.3} while walking");
    assert!(low > 0.9 * stand && low < stand);
    // Arms swing while walking.
    let sw: Vec<f64> = (frame_at(3.5)..frame_at(4.5))
        .map(|f| (jp(&tr, f, L_WRIST) - jp(&tr, f, L_SHOULDER)).dot(&V3::x()))
        .collect();
    let amp = sw.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - sw.iter().cloned().fold(f64::INFINITY, f64::min);
    println!("left wrist fore-aft swing {amp:.3} m");
    assert!(amp > 0.1);
}

#[test]
fn human_clap_meets_at_clap_time() {
    let sc = test_script();
    let tr = animate_human(&sc, &params(), None);
    let fc = frame_at(sc.clap_time);
    let fe = frame_at(sc.clap_time - 0.5);
    let d_w = (hk(&tr, fc, 0) - hk(&tr, fc, 21)).norm();
    let d_m = (hk(&tr, fc, 4) - hk(&tr, fc, 25)).norm();
    let d_early = (hk(&tr, fe, 0) - hk(&tr, fe, 21)).norm();
    let d_late = (hk(&tr, frame_at(sc.clap_time + 0.3), 0)
        - hk(&tr, frame_at(sc.clap_time + 0.3), 21))
    .norm();
    println!(
        "clap: wrists {d_w:.3} m, middle knuckles {d_m:.3} m at contact; {d_early:.3} m \
         0.5 s before, {d_late:.3} m 0.3 s after"
    );
    assert!(d_w < 0.06 && d_m < 0.06);
    assert!(d_early > 0.2);
    assert!(d_late > 0.15);
    // In front of the chest.
    let mid = (hk(&tr, fc, 0) + hk(&tr, fc, 21)) * 0.5;
    let chest = jp(&tr, fc, SPINE3);
    assert!(mid.x - chest.x > 0.15, "{}", mid.x - chest.x);
    // A script without a Clap event still claps at clap_time.
    let mut sc2 = test_script();
    sc2.gestures.retain(|g| g.gesture != Gesture::Clap);
    let tr2 = animate_human(&sc2, &params(), None);
    assert!((hk(&tr2, fc, 0) - hk(&tr2, fc, 21)).norm() < 0.06);
}

#[test]
fn human_fist_and_flat_palm_share_the_arm_pose() {
    let sc = test_script();
    let tr = animate_human(&sc, &params(), None);
    let (ff, fp) = (frame_at(1.5), frame_at(2.5));
    let dw = (jp(&tr, ff, R_WRIST) - jp(&tr, fp, R_WRIST)).norm();
    let de = (jp(&tr, ff, R_ELBOW) - jp(&tr, fp, R_ELBOW)).norm();
    println!("fist vs flat: wrist {dw:.4} m, elbow {de:.4} m apart");
    assert!(dw < 0.02 && de < 0.02);
    // The arm is actually raised (wrist well above the idle hanging position).
    let sh = jp(&tr, ff, R_SHOULDER);
    assert!(jp(&tr, ff, R_WRIST).z > sh.z - 0.25);
    assert!(jp(&tr, ff, R_WRIST).x > sh.x + 0.2);
    // Fingertips (thumb, index, middle, ring, pinky tips are 16..21).
    for tip in 16..21 {
        let k = 21 + tip;
        let a = (hk(&tr, ff, k) - hk(&tr, ff, 21)).norm();
        let b = (hk(&tr, fp, k) - hk(&tr, fp, 21)).norm();
        println!("tip {tip}: fist {a:.3} m, flat {b:.3} m from the wrist");
        if tip > 16 {
            assert!(b - a > 0.03, "tip {tip}: {a} vs {b}");
        }
    }
    // Flat palm: palm toward the front (dog). Palm normal of the right hand from its
    // keypoints: (index1 - pinky1) x (middle1 - wrist) points palm-ward for the right hand.
    let w = hk(&tr, fp, 21);
    let across = hk(&tr, fp, 21 + 1) - hk(&tr, fp, 21 + 7);
    let along = hk(&tr, fp, 21 + 4) - w;
    let normal = safe_normalize(across.cross(&along), V3::zeros());
    println!(
        "flat palm normal {normal:?}, fingers {:?}",
        along.normalize()
    );
    assert!(normal.x > 0.8, "palm normal {normal:?}");
    assert!(along.normalize().z > 0.8);
    // Fingers together: index and pinky tips close for the flat palm.
    let spread = (hk(&tr, fp, 21 + 17) - hk(&tr, fp, 21 + 20)).norm();
    assert!(spread < 0.06, "{spread}");
    let open = FingerPose::open().locals_left();
    assert!(open[0].angle() > FingerPose::flat().locals_left()[0].angle());
    // Left hand stays relaxed (slight curl): between fist and flat.
    let l = (hk(&tr, ff, 18) - hk(&tr, ff, 0)).norm();
    assert!(l > 0.12 && l < 0.19, "{l}");
}

#[test]
fn human_beckon_fingers_cycle() {
    let sc = test_script();
    let tr = animate_human(&sc, &params(), None);
    let (a, b) = (frame_at(5.3), frame_at(5.65));
    let d: Vec<f64> = (a..b)
        .map(|f| (hk(&tr, f, 21 + 18) - hk(&tr, f, 21)).norm())
        .collect();
    let lo = d.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = d.iter().cloned().fold(0.0, f64::max);
    println!("beckon middle tip-wrist {lo:.3}..{hi:.3} m");
    assert!(hi - lo > 0.05);
}

#[test]
fn human_deterministic() {
    let sc = test_script();
    let dog = dog_array(sc.frames);
    let a = animate_human(&sc, &params(), Some(&dog));
    let b = animate_human(&sc, &params(), Some(&dog));
    assert_eq!(a, b);
    let bits = |t: &HumanTrack| -> Vec<u32> {
        t.joints
            .iter()
            .chain(t.hands.iter())
            .chain(t.ego_rvec.iter())
            .map(|x| x.to_bits())
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    let mut p2 = params();
    p2.seed = 8;
    let c = animate_human(&sc, &p2, Some(&dog));
    assert_ne!(a.joints, c.joints);
}

#[test]
fn human_heights_and_crouch() {
    let sc = test_script();
    for h in [1.5, 1.75, 1.95] {
        let mut p = params();
        p.height = h;
        let tr = animate_human(&sc, &p, None);
        for f in frame_at(1.0)..frame_at(2.9) {
            let z = jp(&tr, f, HEAD).z;
            assert!((z - 0.9 * h).abs() <= 0.1 * 0.9 * h, "h {h}: head {z}");
        }
        let f_stand = frame_at(1.5);
        let f_crouch = frame_at(5.7);
        let zs = tr.root_translation[[f_stand, 2]] as f64;
        let zc = tr.root_translation[[f_crouch, 2]] as f64;
        println!(
            "h {h}: head {:.3}, pelvis {zs:.3} standing, {zc:.3} crouched",
            jp(&tr, f_stand, HEAD).z
        );
        assert!((zc / zs - 0.65).abs() < 0.05, "crouch ratio {}", zc / zs);
        // Crouch leans forward: the neck ahead of the pelvis.
        let lean = jp(&tr, f_crouch, NECK).x - jp(&tr, f_crouch, PELVIS).x;
        assert!(lean > 0.15 * h / 1.75, "{lean}");
        // Feet stay on the ground while crouched.
        for j in [L_FOOT, R_FOOT] {
            assert!(jp(&tr, f_crouch, j).z < 0.04);
        }
        // Hand length scales with height.
        let hl = (hk(&tr, 0, 21 + 4) - hk(&tr, 0, 21)).norm()
            + (hk(&tr, 0, 21 + 5) - hk(&tr, 0, 21 + 4)).norm()
            + (hk(&tr, 0, 21 + 6) - hk(&tr, 0, 21 + 5)).norm()
            + (hk(&tr, 0, 21 + 18) - hk(&tr, 0, 21 + 6)).norm();
        assert!((hl - 0.108 * h).abs() < 1e-3, "{hl}");
    }
}

#[test]
fn human_dog_interactions() {
    let mut sc = base_script(330);
    sc.clap_time = -1.0;
    sc.gestures = vec![
        ev(0.5, 2.0, Gesture::Pat, Side::Right),
        ev(2.5, 3.5, Gesture::PalmUp, Side::Right),
        GestureEvent {
            start: 3.8,
            end: 4.9,
            gesture: Gesture::Point,
            side: Side::Left,
            target: Some(Vector2::new(3.0, 2.0)),
        },
    ];
    sc.postures = vec![PostureEvent {
        start: 0.0,
        end: 3.6,
        posture: HumanPosture::Crouch,
    }];
    let dog = dog_array(sc.frames);
    let tr = animate_human(&sc, &params(), Some(&dog));
    let withers = V3::new(0.75, 0.1, 0.48);
    // Pat: the palm (middle knuckle) on the withers, within stroke range.
    let mut worst: f64 = 0.0;
    for f in frame_at(1.0)..frame_at(1.8) {
        worst = worst.max((hk(&tr, f, 21 + 4) - withers).norm());
    }
    println!("pat: middle knuckle within {worst:.3} m of the withers");
    assert!(worst < 0.14);
    // PalmUp: the palm under the raised paw, palm up.
    let f = frame_at(3.0);
    let paw = V3::new(0.45, -0.05, 0.32);
    let palm = (hk(&tr, f, 21) + hk(&tr, f, 21 + 4)) * 0.5;
    let d = (palm - paw).norm();
    let across = hk(&tr, f, 21 + 1) - hk(&tr, f, 21 + 7);
    let along = hk(&tr, f, 21 + 4) - hk(&tr, f, 21);
    let normal = safe_normalize(across.cross(&along), V3::zeros());
    println!("palm-up: palm {d:.3} m from the paw, normal {normal:?}");
    assert!(d < 0.12);
    assert!(normal.z > 0.8);
    // Point: the left index toward the target.
    let f = frame_at(4.4);
    let dir = hk(&tr, f, 17) - hk(&tr, f, 1);
    let sh = jp(&tr, f, L_SHOULDER);
    let az = dir.y.atan2(dir.x);
    let az_t = (2.0 - sh.y).atan2(3.0 - sh.x);
    println!("point azimuth {az:.3} vs target {az_t:.3}");
    assert!((az - az_t).abs() < 0.15);
    // Index extended, middle curled.
    let idx = (hk(&tr, f, 17) - hk(&tr, f, 0)).norm();
    let mid = (hk(&tr, f, 18) - hk(&tr, f, 0)).norm();
    assert!(idx - mid > 0.05, "{idx} {mid}");
    // Gaze at the dog when idle: the ego camera's z axis toward the withers.
    let f = frame_at(4.95) + 10;
    let rv = V3::new(
        tr.ego_rvec[[f, 0]] as f64,
        tr.ego_rvec[[f, 1]] as f64,
        tr.ego_rvec[[f, 2]] as f64,
    );
    let r = Q::from_scaled_axis(rv);
    let zc = r.inverse() * V3::z();
    let c = V3::new(
        tr.ego_position[[f, 0]] as f64,
        tr.ego_position[[f, 1]] as f64,
        tr.ego_position[[f, 2]] as f64,
    );
    let to = (withers - c).normalize();
    let ang = zc.dot(&to).clamp(-1.0, 1.0).acos();
    println!("gaze off the withers by {:.1} deg", ang.to_degrees());
    assert!(ang < 0.35);
    // The ego camera is ~8 cm in front of the head joint.
    let off = (c - jp(&tr, f, HEAD)).norm();
    assert!(off > 0.06 && off < 0.11, "{off}");
}

#[test]
fn human_other_gestures_and_speed() {
    let mut sc = base_script(420);
    sc.gestures = vec![
        ev(1.0, 2.0, Gesture::RaiseArm, Side::Left),
        ev(1.0, 2.2, Gesture::Circle, Side::Right),
        ev(2.5, 3.5, Gesture::PointDown, Side::Left),
        GestureEvent {
            start: 3.8,
            end: 5.2,
            gesture: Gesture::Throw,
            side: Side::Right,
            target: Some(Vector2::new(4.0, -1.0)),
        },
    ];
    sc.activities = vec![crate::script::ActivityEvent {
        start: 5.5,
        end: 7.0,
        activity: Activity::Tug,
    }];
    let t0 = std::time::Instant::now();
    let tr = animate_human(&sc, &params(), None);
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{} frames in {:.2} ms ({:.2} us per joint-frame)",
        tr.frames(),
        dt * 1e3,
        dt * 1e6 / (tr.frames() as f64 * 24.0)
    );
    assert!(tr.joints.iter().all(|x| x.is_finite()));
    let f = frame_at(1.6);
    assert!(
        jp(&tr, f, L_WRIST).z > jp(&tr, f, HEAD).z,
        "raise arm above the head"
    );
    let f = frame_at(3.0);
    let sh = jp(&tr, f, L_SHOULDER);
    let w = jp(&tr, f, L_WRIST);
    assert!(w.x - sh.x > 0.15 && sh.z - w.z > 0.3, "point down");
    let tip = hk(&tr, f, 17) - hk(&tr, f, 1);
    assert!(tip.normalize().z < -0.7, "index toward the floor");
    // Circle: the right wrist moves around a horizontal circle.
    let xs: Vec<V3> = (frame_at(1.4)..frame_at(2.0))
        .map(|f| jp(&tr, f, R_WRIST))
        .collect();
    let zr = xs.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max)
        - xs.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    let yr = xs.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max)
        - xs.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    assert!(yr > 0.1 && zr < 0.06, "circle y range {yr}, z range {zr}");
    // Throw: the hand goes behind the shoulder and above it, then forward.
    let ws: Vec<f64> = (frame_at(3.9)..frame_at(5.0))
        .map(|f| jp(&tr, f, R_WRIST).x - jp(&tr, f, R_SHOULDER).x)
        .collect();
    let back = ws.iter().cloned().fold(f64::INFINITY, f64::min);
    let front = ws.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert!(back < -0.1 && front > 0.25, "throw {back} {front}");
    // Faster gestures: a different circle phase.
    let mut p = params();
    p.gesture_speed = 1.25;
    let tr2 = animate_human(&sc, &p, None);
    assert!((jp(&tr, frame_at(1.8), R_WRIST) - jp(&tr2, frame_at(1.8), R_WRIST)).norm() > 0.02);
}

/// Every gesture in sequence, walking and turning in between.
fn busy_script() -> Script {
    let evt = |start, end, gesture, side| GestureEvent {
        start,
        end,
        gesture,
        side,
        target: Some(Vector2::new(3.0, 1.0)),
    };
    let key = |t, x, y, yaw| HumanKey {
        t,
        pos: Vector2::new(x, y),
        yaw,
    };
    let mut sc = base_script(600);
    sc.human_path = vec![
        key(0.0, 0.0, 0.0, 0.0),
        key(3.0, 0.0, 0.0, 0.0),
        key(5.0, 2.0, 0.0, 0.0),
        key(7.0, 2.0, 2.0, 1.5),
        key(7.6, 2.0, 2.0, -0.5),
    ];
    sc.postures = vec![PostureEvent {
        start: 8.0,
        end: 9.5,
        posture: HumanPosture::Crouch,
    }];
    sc.gestures = vec![
        evt(0.1, 0.9, Gesture::Clap, Side::Right),
        evt(1.0, 2.0, Gesture::Fist, Side::Right),
        evt(2.0, 3.0, Gesture::FlatPalm, Side::Right),
        evt(3.0, 4.0, Gesture::RaiseArm, Side::Left),
        evt(4.2, 5.0, Gesture::Circle, Side::Left),
        evt(5.0, 6.0, Gesture::PointDown, Side::Right),
        evt(6.0, 7.0, Gesture::Beckon, Side::Right),
        evt(7.2, 8.0, Gesture::Point, Side::Left),
        evt(8.0, 9.0, Gesture::Throw, Side::Right),
        evt(9.0, 9.9, Gesture::PalmUp, Side::Left),
        evt(8.1, 8.9, Gesture::Pat, Side::Left),
    ];
    sc
}

#[test]
fn human_motion_is_continuous() {
    let sc = busy_script();
    for dog in [None, Some(dog_array(sc.frames))] {
        let tr = animate_human(&sc, &params(), dog.as_ref());
        let n = tr.frames();
        let q = |f: usize, j: usize| {
            Q::from_scaled_axis(V3::new(
                tr.local_rotations[[f, j, 0]] as f64,
                tr.local_rotations[[f, j, 1]] as f64,
                tr.local_rotations[[f, j, 2]] as f64,
            ))
        };
        let (mut rot, mut pos, mut hand) = (0.0f64, 0.0f64, 0.0f64);
        let mut angle = 0.0f64;
        for f in 1..n {
            for j in 0..24 {
                rot = rot.max(q(f, j).angle_to(&q(f - 1, j)));
                pos = pos.max((jp(&tr, f, j) - jp(&tr, f - 1, j)).norm());
                if j > 0 {
                    angle = angle.max(q(f, j).angle());
                }
            }
            for k in 0..42 {
                hand = hand.max((hk(&tr, f, k) - hk(&tr, f - 1, k)).norm());
            }
        }
        println!(
            "dog {}: max per-frame local rotation change {rot:.3} rad, joint step {pos:.3} \
             m, hand keypoint step {hand:.3} m, largest local angle {angle:.2} rad",
            dog.is_some()
        );
        assert!(rot < 0.7, "{rot}");
        assert!(pos < 0.25, "{pos}");
        assert!(hand < 0.3, "{hand}");
        assert!(angle < 2.9, "{angle}");
        assert!(tr
            .joints
            .iter()
            .chain(tr.hands.iter())
            .all(|x| x.is_finite()));
    }
}

#[test]
fn human_fast_walk_turn_in_place() {
    let key = |t, x, y, yaw| HumanKey {
        t,
        pos: Vector2::new(x, y),
        yaw,
    };
    let mut sc = base_script(480);
    sc.clap_time = -1.0;
    sc.human_path = vec![
        key(0.5, 0.0, 0.0, 0.0),
        key(2.5, 4.0, 0.0, 0.0),
        key(4.0, 4.0, 0.0, 3.0),
        key(6.0, 3.0, 1.5, 2.0),
    ];
    let tr = animate_human(&sc, &params(), None);
    let n = tr.frames();
    let stand = tr.root_translation[[0, 2]];
    let low = (0..n)
        .map(|f| tr.root_translation[[f, 2]])
        .fold(f32::INFINITY, f32::min);
    for j in [L_ANKLE, R_ANKLE, L_FOOT, R_FOOT] {
        let zmin = (0..n)
            .map(|f| jp(&tr, f, j).z)
            .fold(f64::INFINITY, f64::min);
        let (mut sum, mut cnt) = (0.0, 0usize);
        for f in 1..n {
            if jp(&tr, f, j).z <= zmin + 0.02 && jp(&tr, f - 1, j).z <= zmin + 0.02 {
                let d = jp(&tr, f, j) - jp(&tr, f - 1, j);
                sum += (d.x * d.x + d.y * d.y).sqrt();
                cnt += 1;
            }
        }
        let mean = sum / cnt.max(1) as f64;
        println!("joint {j}: mean slide {mean:.5} m/frame over {cnt} grounded pairs");
        assert!(mean <= 0.01);
    }
    println!("pelvis standing {stand:.3}, lowest {low:.3}");
    assert!(low > 0.82 * stand);
    // Facing the final yaw, feet under the body at the end.
    let f = n - 1;
    let mid = (jp(&tr, f, L_ANKLE) + jp(&tr, f, R_ANKLE)) * 0.5;
    let r = jp(&tr, f, PELVIS);
    assert!(((mid - r).xy()).norm() < 0.12, "{:?} vs {:?}", mid, r);
    let lr = jp(&tr, f, L_HIP) - jp(&tr, f, R_HIP);
    let yaw = (-lr.x).atan2(lr.y);
    assert!(wrap_angle(yaw - 2.0).abs() < 0.15, "yaw {yaw}");
}
