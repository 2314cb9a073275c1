//! The real anipose calibration files (lambdaloop/aniposelib tests/data, BSD-2-Clause; copied
#![allow(clippy::unwrap_used, clippy::expect_used)]
//! with their LICENSE into tests/fixtures/anipose/).

use ipet_core::Calibration;
use nalgebra::Vector3;
use std::path::PathBuf;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/anipose")
        .join(name)
}

#[test]
fn outdoor_12_cameras_in_numeric_order() {
    let c = Calibration::read(&fixture(
        "calib__mouse-outdoor__calibration_right_4_10_2026_adjusted.toml",
    ))
    .unwrap();
    let names: Vec<String> = (10..22).map(|n| n.to_string()).collect();
    assert_eq!(
        c.names(),
        names.iter().map(|s| s.as_str()).collect::<Vec<_>>()
    );
    let cam = &c.cameras[0];
    assert_eq!(cam.size, [640, 512]);
    assert_eq!(cam.k[(0, 0)], 527.226);
    assert_eq!(cam.k[(1, 2)], 252.6574);
    assert_eq!(cam.dist, [-0.3437, 0.1788, 0.0, 0.0, -0.0527]);
    assert_eq!(
        cam.rvec,
        Vector3::new(
            0.060474844310914926,
            -0.04799192177943883,
            -0.19979243433107793
        )
    );
    // anipose would order cam_10 and cam_11 before cam_2; we must not.
    assert_eq!(c.cameras[2].name, "12");
    assert_eq!(c.cameras[10].name, "20");
}

#[test]
fn lab_rigs_parse_and_round_trip_exactly() {
    for (f, n, adjusted, error) in [
        (
            "calib__12cam-allen-mouse__calibration.toml",
            12,
            false,
            0.324714341039969,
        ),
        (
            "calib__7cam-allen-mouse__calibration.toml",
            7,
            true,
            1.6680509250648916,
        ),
    ] {
        let c = Calibration::read(&fixture(f)).unwrap();
        assert_eq!(c.len(), n, "{f}");
        assert_eq!(
            c.metadata.get("adjusted").and_then(|v| v.as_bool()),
            Some(adjusted)
        );
        assert_eq!(
            c.metadata.get("error").and_then(|v| v.as_float()),
            Some(error)
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("calibration.toml");
        c.write(&p).unwrap();
        let back = Calibration::read(&p).unwrap();
        assert_eq!(back, c, "{f}");
    }
    let c = Calibration::read(&fixture("calib__12cam-allen-mouse__calibration.toml")).unwrap();
    assert_eq!(c.cameras[0].name, "cam088");
    assert_eq!(c.cameras[11].name, "cam899");
    assert_eq!(
        c.cameras[1].tvec,
        Vector3::new(122.27646127659607, 273.5075365568288, 1450.551478333015)
    );
}

#[test]
fn real_cameras_project_their_own_centre_ray() {
    // A point on each camera's optical axis projects to the principal point (undistorted).
    let c = Calibration::read(&fixture("calib__12cam-allen-mouse__calibration.toml")).unwrap();
    for cam in &c.cameras {
        let axis = cam.rotation().transpose() * Vector3::z();
        let p = cam.center() + axis * 500.0;
        let px = cam.project(&p).unwrap();
        assert!((px.x - cam.k[(0, 2)]).abs() < 1e-6 && (px.y - cam.k[(1, 2)]).abs() < 1e-6);
    }
}

#[test]
fn missing_file_and_bad_field_errors() {
    let e = Calibration::read(&fixture("nope.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope.toml"), "{e}");
    let text =
        std::fs::read_to_string(fixture("calib__7cam-allen-mouse__calibration.toml")).unwrap();
    let bad = text.replacen("size = [", "size = [ -3,", 1);
    let e = Calibration::from_toml_str(&bad, std::path::Path::new("x.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("x.toml: field `cam_0.size`"), "{e}");
}
