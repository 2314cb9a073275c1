//! Bundle adjustment on real correspondences: anipose's `mouse-outdoor` fixture (12 cameras,
#![allow(clippy::unwrap_used, clippy::expect_used)]
//! 176,868 points, mostly seen by two cameras; BSD-2-Clause, see tests/fixtures/anipose/LICENSE).
//!
//! The reference: aniposelib's `bundle_adjust_iter` on every 10th point, ~10 minutes,
//! median 13.8 px. ipet must reach at most that on all points.

use ipet_core::npz::NpzIn;
use ipet_core::Calibration;
use ndarray::{Array3, Ix3};
use std::path::PathBuf;
use triangulate::bundle::{
    bundle_adjust, reprojection_median, reprojection_median_per_point, BundleParams,
};
use triangulate::dlt::{dlt, observe, reprojection_errors, Obs};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/anipose")
        .join(name)
}

type Fixture = (Calibration, Array3<f64>);

fn load() -> Result<Fixture, Box<dyn std::error::Error>> {
    let calib = Calibration::read(&fixture(
        "calib__mouse-outdoor__calibration_right_4_10_2026_adjusted.toml",
    ))?;
    let p2d = NpzIn::open(&fixture(
        "calib__mouse-outdoor__points_right_4_10_2026_sub.npz",
    ))?
    .read::<f64>("p2d", &[Some(12), None, Some(2)])?
    .into_dimensionality::<Ix3>()?;
    Ok((calib, p2d))
}

/// aniposelib's `average_error(p2d, median=True)`: unpolished DLT from every view, median over
/// points of the mean error over the point's views.
fn aniposelib_style_median(calib: &Calibration, p2d: &Array3<f64>) -> f64 {
    let cams = &calib.cameras;
    let mut means = Vec::new();
    for i in 0..p2d.shape()[1] {
        let obs: Vec<Obs> = (0..cams.len())
            .filter(|&c| p2d[[c, i, 0]].is_finite())
            .filter_map(|c| {
                let px = nalgebra::Vector2::new(p2d[[c, i, 0]], p2d[[c, i, 1]]);
                observe(&cams[c], c, px, 1.0)
            })
            .collect();
        if obs.len() < 2 {
            continue;
        }
        let e = dlt(cams, &obs)
            .map(|x| reprojection_errors(cams, &obs, &x))
            .unwrap_or_else(|| vec![f64::INFINITY]);
        means.push(e.iter().sum::<f64>() / e.len() as f64);
    }
    means.sort_by(f64::total_cmp);
    means[means.len() / 2]
}

#[test]
fn bundle_real_mouse_outdoor_reaches_the_target() {
    let (calib, p2d) = load().unwrap();
    assert_eq!(p2d.shape(), &[12, 176_868, 2]);
    // The "~45-50 px" is aniposelib's definition (48.8 px measured with aniposelib
    // 0.8.0); ipet's plain median (polished DLT, per observation) is lower.
    let anipose_before = aniposelib_style_median(&calib, &p2d);
    let plain = reprojection_median(&calib, p2d.view());
    let plain_point = reprojection_median_per_point(&calib, p2d.view());
    println!(
        "before: aniposelib-style {anipose_before:.3} px, plain per observation {plain:.3} px, \
         per point {plain_point:.3} px"
    );
    assert!((40.0..=55.0).contains(&anipose_before), "{anipose_before}");
    assert!((25.0..=32.0).contains(&plain), "{plain}");

    let (refined, rep) =
        bundle_adjust(&calib, p2d.view(), &BundleParams::default(), &|_, _| {}).unwrap();
    println!("{rep:#?}");
    let after_point = reprojection_median_per_point(&refined, p2d.view());
    let anipose_after = aniposelib_style_median(&refined, &p2d);
    println!(
        "after: plain per observation {:.3} px, per point {after_point:.3} px, \
         aniposelib-style {anipose_after:.3} px, {:.1} s",
        rep.median_after_px, rep.seconds
    );
    assert!((rep.median_before_px - plain).abs() < 1e-9);
    assert_eq!(rep.points, 176_868);
    // The target (13.8 px) and its stretch goal (10 px), on every point, in all three
    // definitions; measured: 0.583 / 0.551 / 0.614 px.
    for m in [rep.median_after_px, after_point, anipose_after] {
        assert!(m <= 13.8, "{m}");
        assert!(m < 10.0, "{m}");
        assert!(m < 1.0, "{m}");
    }
    assert!(rep.p90_after_px < 5.0, "{rep:?}");
    // Camera 15 of the input is 111 degrees off and must be re-localised (18, which is also
    // off, is re-localised too with the default parameters).
    assert!(rep.relocalised.contains(&"15".to_string()), "{rep:?}");
    assert!(rep.points_used > 160_000, "{rep:?}");
    // Camera 0 and the distance between cameras 0 and 1 are kept (the gauge).
    assert!((refined.cameras[0].tvec - calib.cameras[0].tvec).norm() < 1e-9);
    let d = |c: &Calibration| (c.cameras[1].center() - c.cameras[0].center()).norm();
    assert!((d(&refined) - d(&calib)).abs() < 1e-9);
    // The refined calibration round-trips through TOML.
    let back = Calibration::from_toml_str(&refined.to_toml_string(), &fixture("x.toml")).unwrap();
    assert!((reprojection_median(&back, p2d.view()) - rep.median_after_px).abs() < 1e-6);
}
