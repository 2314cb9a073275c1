//! Automatic framing (`ipet render --focus`): the dog is not a speck beside the human.
//! Measured through the camera the renderer uses ([`figure::choose_camera_focus`]): the
//! projected extent of the dog's keypoints over the tile (no GPU needed).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use viewer::camera::{CameraSpec, Orbit};
use viewer::data::{self, LoadOptions, SkelKind};
use viewer::figure::{choose_camera_focus, Focus};
use viewer::scene::SceneOptions;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/session")
}

/// Fraction of the tile covered by the bounding box of the projected keypoints of `kind`
/// in frame `f` of the first layer, and whether every one of them is inside the tile.
fn coverage(focus: Focus, kind: SkelKind, f: usize) -> (f64, bool) {
    let pr = data::load(&[fixture()], &LoadOptions::default()).unwrap();
    let size = [640u32, 360];
    let (cam, _) = choose_camera_focus(
        &pr,
        &[0],
        &[f],
        &CameraSpec::Auto,
        size,
        &SceneOptions::default(),
        focus,
    )
    .unwrap();
    let l = &pr.layers[0];
    let lf = pr.layer_frame(l, f).unwrap();
    let part = l.part(kind).unwrap();
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    let mut inside = true;
    for p in part
        .frame(lf)
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
    {
        let q = cam.project(*p).unwrap();
        for k in 0..2 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
        inside &= (0.0..=size[0] as f32).contains(&q[0]) && (0.0..=size[1] as f32).contains(&q[1]);
    }
    let area = f64::from((hi[0] - lo[0]) * (hi[1] - lo[1]));
    (area / f64::from(size[0] * size[1]), inside)
}

#[test]
fn both_keeps_human_and_dog_in_frame_and_dog_fills_it() {
    for f in [0, 80] {
        let (dog_both, dog_in) = coverage(Focus::Both, SkelKind::Dog, f);
        let (_, body_in) = coverage(Focus::Both, SkelKind::Body, f);
        assert!(dog_in && body_in, "frame {f}: something left the frame");
        let (dog_focus, dog_in) = coverage(Focus::Dog, SkelKind::Dog, f);
        assert!(dog_in, "frame {f}: --focus dog cut the dog");
        // the dog's box: 0.4 % of the tile with the old framing (sphere, fixed azimuth), 2.5 %
        // now with the human whole in view, 12-15 % with --focus dog
        assert!(
            dog_both > 0.02,
            "frame {f}: dog box {:.1} % of the tile",
            dog_both * 100.0
        );
        assert!(
            dog_focus > 0.1 && dog_focus > 3.0 * dog_both,
            "frame {f}: --focus dog box {:.1} % (both {:.1} %)",
            dog_focus * 100.0,
            dog_both * 100.0
        );
        let (body_focus, body_in) = coverage(Focus::Human, SkelKind::Body, f);
        assert!(
            body_in && body_focus > 0.1,
            "frame {f}: human {:.1} %",
            body_focus * 100.0
        );
    }
}

/// The exact fit: every point in view, and at least one of them near the edge of the frame
/// (the margin `FRAME_MARGIN` leaves, within 10 % of the tile width).
#[test]
fn frame_points_touches_the_frame() {
    let pts: Vec<glam::Vec3> = [
        [0.0, 0.0, 0.0],
        [0.3, 0.1, 0.0],
        [0.0, 0.0, 1.8],
        [0.8, 0.5, 0.2],
    ]
    .iter()
    .map(|p| glam::Vec3::from(*p))
    .collect();
    let mut o = Orbit::default();
    assert!(o.frame_points(&pts, 16.0 / 9.0));
    let cam = o.camera([1600, 900]);
    let mut margin = f32::INFINITY;
    for p in &pts {
        let q = cam.project(p.to_array()).unwrap();
        assert!(
            (0.0..=1600.0).contains(&q[0]) && (0.0..=900.0).contains(&q[1]),
            "{q:?}"
        );
        margin = margin
            .min(q[0])
            .min(1600.0 - q[0])
            .min(q[1] * 16.0 / 9.0)
            .min((900.0 - q[1]) * 16.0 / 9.0);
    }
    assert!(
        margin < 0.1 * 1600.0,
        "closest point {margin} px from the edge"
    );
    assert!(!o.frame_points(&[glam::Vec3::NAN], 1.0));
}
