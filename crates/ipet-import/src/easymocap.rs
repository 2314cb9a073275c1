//! EasyMocap calibration: `intri.yml` + `extri.yml` (OpenCV FileStorage YAML; the subset is
//! documented in `opencv_yaml.rs` and parsed by hand, strictly).
//!
//! ```yaml
//! %YAML:1.0
//! ---
//! names:                      # intri.yml: the cameras, in this order
//!   - "01"
//! K_01: !!opencv-matrix       # 3x3 intrinsics
//!   rows: 3
//!   cols: 3
//!   dt: d
//!   data: [1150.0, 0.0, 959.5, 0.0, 1150.0, 539.5, 0.0, 0.0, 1.0]
//! dist_01: !!opencv-matrix    # 1x5 or 5x1 (k1 k2 p1 p2 k3); 4 values: k3 = 0; `D_01` also read
//!   ...
//! H_01: 1080                  # optional image height and width
//! W_01: 1920
//! ```
//!
//! `extri.yml` holds per camera `R_<name>` (3x1 or 1x3 Rodrigues vector) and/or `Rot_<name>`
//! (3x3 rotation matrix), and `T_<name>` (3x1 or 1x3 translation), world → camera as in OpenCV
//! and ipet (`x_cam = R X + T`), in the world units of the calibration (metres for ipet). When
//! both rotations are present `R_` is used (as EasyMocap does) and `Rot_` must agree with it
//! to 1e-4; a `Rot_` alone must be a rotation to 1e-4 (it is then orthonormalised).
//!
//! Distortion models with more than 5 coefficients are accepted only when the extra ones are
//! 0 (ipet has no rational / thin-prism model).
//!
//! **Image size** is not part of EasyMocap's format. In order of precedence: the `size`
//! argument of [`read_easymocap_calibration_sized`]; `W_<name>` and `H_<name>` when the file
//! has them; else an estimate from the principal point, `[round(2 cx + 1), round(2 cy + 1)]`
//! (pixel centres at integers: `cx = (W - 1) / 2` for a centred principal point). The estimate
//! is only as good as the calibration's centring; the names of the cameras whose size was
//! estimated are listed in `metadata.size_estimated`. The size only matters for in-image tests
//! and visualisation, not for projection.

use super::opencv_yaml::{self, Doc, Node};
use super::pose2sim::check_k;
use super::{input_err, read_text};
use crate::ImportError;
use ipet_core::camera::{rodrigues, rodrigues_inv};
use ipet_core::{Calibration, Camera};
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

/// Read EasyMocap `intri.yml` + `extri.yml`; image sizes from `W_`/`H_` or estimated.
pub fn read_easymocap_calibration(intri: &Path, extri: &Path) -> Result<Calibration, ImportError> {
    read_easymocap_calibration_sized(intri, extri, None)
}

/// Read EasyMocap `intri.yml` + `extri.yml`; `size = Some([width, height])` sets every
/// camera's image size.
pub fn read_easymocap_calibration_sized(
    intri: &Path,
    extri: &Path,
    size: Option<[u32; 2]>,
) -> Result<Calibration, ImportError> {
    if let Some([w, h]) = size {
        if w == 0 || h == 0 {
            return Err(ImportError::Invalid(format!(
                "image size override {w} x {h}: width and height must be positive"
            )));
        }
    }
    let idoc = opencv_yaml::parse(&read_text(intri)?, intri)?;
    let edoc = opencv_yaml::parse(&read_text(extri)?, extri)?;
    let names = match idoc.get("names") {
        Some(e) => match &e.value {
            Node::List(n) if !n.is_empty() => n.clone(),
            _ => {
                return Err(input_err(
                    intri,
                    format!("line {}: `names` must be a non-empty list of camera names", e.line),
                ))
            }
        },
        None => {
            return Err(input_err(
                intri,
                "no `names` list; EasyMocap's intri.yml lists its cameras as `names:` then `  - \"01\"` lines",
            ))
        }
    };
    let mut cameras: Vec<Camera> = Vec::with_capacity(names.len());
    let mut estimated: Vec<toml::Value> = Vec::new();
    for (i, name) in names.iter().enumerate() {
        if names[..i].contains(name) {
            return Err(input_err(
                intri,
                format!("`names`: camera `{name}` is listed twice"),
            ));
        }
        let k = mat(&idoc, intri, &format!("K_{name}"), &[(3, 3)])?
            .ok_or_else(|| missing(intri, &format!("K_{name}"), name))?;
        let kmat = Matrix3::from_row_slice(&k.1);
        check_k(&kmat).map_err(|m| input_err(intri, format!("line {}: `K_{name}`: {m}", k.0)))?;
        let d = match mat(&idoc, intri, &format!("dist_{name}"), &[])? {
            Some(d) => (format!("dist_{name}"), d),
            None => match mat(&idoc, intri, &format!("D_{name}"), &[])? {
                Some(d) => (format!("D_{name}"), d),
                None => return Err(missing(intri, &format!("dist_{name}"), name)),
            },
        };
        let dist = distortion(intri, &d.0, &d.1)?;
        let cam_size = match size {
            Some(s) => s,
            None => match (
                whole(&idoc, intri, &format!("W_{name}"))?,
                whole(&idoc, intri, &format!("H_{name}"))?,
            ) {
                (Some(w), Some(h)) => [w, h],
                (None, None) => {
                    estimated.push(toml::Value::String(name.clone()));
                    let w = (2.0 * kmat[(0, 2)] + 1.0).round();
                    let h = (2.0 * kmat[(1, 2)] + 1.0).round();
                    if w < 1.0 || h < 1.0 || w > u32::MAX as f64 || h > u32::MAX as f64 {
                        return Err(input_err(
                            intri,
                            format!(
                                "line {}: `K_{name}`: principal point ({}, {}) gives no image size; \
                                 pass the size explicitly",
                                k.0,
                                kmat[(0, 2)],
                                kmat[(1, 2)]
                            ),
                        ));
                    }
                    [w as u32, h as u32]
                }
                _ => {
                    return Err(input_err(
                        intri,
                        format!("`W_{name}` and `H_{name}` must be given together"),
                    ))
                }
            },
        };
        let r = mat(&edoc, extri, &format!("R_{name}"), &[(3, 1), (1, 3)])?;
        let rot = mat(&edoc, extri, &format!("Rot_{name}"), &[(3, 3)])?;
        let rvec = match (r, rot) {
            (Some((_, rv)), rot) => {
                let rvec = Vector3::new(rv[0], rv[1], rv[2]);
                if let Some((line, m)) = rot {
                    let diff = (rodrigues(&rvec) - Matrix3::from_row_slice(&m)).abs().max();
                    if diff > 1e-4 {
                        return Err(input_err(
                            extri,
                            format!(
                                "line {line}: `Rot_{name}` differs from the rotation of `R_{name}` \
                                 by up to {diff:.3e}; fix or remove one of them"
                            ),
                        ));
                    }
                }
                rvec
            }
            (None, Some((line, m))) => {
                let rm = Matrix3::from_row_slice(&m);
                let ortho = (rm.transpose() * rm - Matrix3::identity()).abs().max();
                if ortho > 1e-4 || rm.determinant() <= 0.0 {
                    return Err(input_err(
                        extri,
                        format!(
                            "line {line}: `Rot_{name}` is not a rotation matrix (|RᵀR - I| = \
                             {ortho:.3e}, det = {:.6})",
                            rm.determinant()
                        ),
                    ));
                }
                rodrigues_inv(&rm)
            }
            (None, None) => {
                return Err(input_err(
                    extri,
                    format!(
                        "no `R_{name}` or `Rot_{name}` for camera `{name}` listed in {}",
                        intri.display()
                    ),
                ))
            }
        };
        let t = mat(&edoc, extri, &format!("T_{name}"), &[(3, 1), (1, 3)])?.ok_or_else(|| {
            input_err(
                extri,
                format!(
                    "no `T_{name}` for camera `{name}` listed in {}",
                    intri.display()
                ),
            )
        })?;
        cameras.push(Camera::new(
            name.clone(),
            cam_size,
            kmat,
            dist,
            rvec,
            Vector3::new(t.1[0], t.1[1], t.1[2]),
        ));
    }
    let mut metadata = toml::Table::new();
    metadata.insert(
        "imported_from".into(),
        toml::Value::String("easymocap".into()),
    );
    if !estimated.is_empty() {
        metadata.insert("size_estimated".into(), toml::Value::Array(estimated));
    }
    Ok(Calibration { cameras, metadata })
}

fn missing(path: &Path, key: &str, name: &str) -> ImportError {
    input_err(
        path,
        format!("no `{key}` for camera `{name}` listed in `names`"),
    )
}

/// A matrix entry `(line, row-major data)`; `shapes` empty = any shape.
fn mat(
    doc: &Doc,
    path: &Path,
    key: &str,
    shapes: &[(usize, usize)],
) -> Result<Option<(usize, Vec<f64>)>, ImportError> {
    let Some(e) = doc.get(key) else {
        return Ok(None);
    };
    match &e.value {
        Node::Matrix { rows, cols, data } => {
            if !shapes.is_empty() && !shapes.contains(&(*rows, *cols)) {
                let want: Vec<String> = shapes.iter().map(|(r, c)| format!("{r}x{c}")).collect();
                return Err(input_err(
                    path,
                    format!(
                        "line {}: `{key}` must be a {} matrix, found {rows}x{cols}",
                        e.line,
                        want.join(" or ")
                    ),
                ));
            }
            Ok(Some((e.line, data.clone())))
        }
        _ => Err(input_err(
            path,
            format!("line {}: `{key}` must be an !!opencv-matrix", e.line),
        )),
    }
}

/// `k1 k2 p1 p2 k3` from a row or column vector of 4, 5 or more (extras 0) values.
fn distortion(
    path: &Path,
    key: &str,
    (line, d): &(usize, Vec<f64>),
) -> Result<[f64; 5], ImportError> {
    let n = d.len();
    if n < 4 {
        return Err(input_err(
            path,
            format!(
                "line {line}: `{key}` has {n} coefficients; expected 4 or 5 (k1 k2 p1 p2 [k3])"
            ),
        ));
    }
    if d.iter().skip(5).any(|&v| v != 0.0) {
        return Err(input_err(
            path,
            format!(
                "line {line}: `{key}` has {n} coefficients with non-zero k4 and beyond (rational / \
                 thin-prism model), which ipet does not support; calibrate with 5 coefficients"
            ),
        ));
    }
    Ok([d[0], d[1], d[2], d[3], d.get(4).copied().unwrap_or(0.0)])
}

/// A positive whole-number scalar entry (`W_` / `H_`).
fn whole(doc: &Doc, path: &Path, key: &str) -> Result<Option<u32>, ImportError> {
    let Some(e) = doc.get(key) else {
        return Ok(None);
    };
    let v = match &e.value {
        Node::Scalar(s) => s.parse::<f64>().ok(),
        _ => None,
    };
    match v {
        Some(v) if v >= 1.0 && v.fract() == 0.0 && v <= u32::MAX as f64 => Ok(Some(v as u32)),
        _ => Err(input_err(
            path,
            format!(
                "line {}: `{key}` must be a positive whole number of pixels",
                e.line
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    fn load() -> Calibration {
        read_easymocap_calibration(
            &fixture("easymocap_intri.yml"),
            &fixture("easymocap_extri.yml"),
        )
        .unwrap()
    }

    #[test]
    fn import_easymocap_two_cameras_exact() {
        let c = load();
        assert_eq!(c.names(), vec!["01", "02"]);
        let a = &c.cameras[0];
        assert_eq!(a.size, [1920, 1080]); // from W_01 / H_01
        assert_eq!(
            a.k,
            Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1151.5, 539.5, 0.0, 0.0, 1.0)
        );
        assert_eq!(a.dist, [-0.12, 0.05, 0.0008, -0.0005, 0.0]);
        assert_eq!(a.rvec, Vector3::new(1.2, -0.9, 0.3)); // R_01 wins over Rot_01
        assert_eq!(a.tvec, Vector3::new(0.1, 0.3, 4.2));
        let b = &c.cameras[1];
        assert_eq!(b.size, [1088, 1920]); // estimated: 2 * 543.5 + 1, 2 * 959.5 + 1
        assert_eq!(b.dist, [0.01, -0.02, 0.0, 0.0, 0.003]); // 5x1
        assert!(
            (b.rvec - Vector3::new(-0.4, 2.1, 0.2)).norm() < 1e-8,
            "{}",
            b.rvec
        );
        assert_eq!(b.tvec, Vector3::new(-0.5, 0.2, 3.9));
        assert_eq!(
            c.metadata
                .get("size_estimated")
                .unwrap()
                .as_array()
                .unwrap()
                .len(),
            1
        );
        let sized = read_easymocap_calibration_sized(
            &fixture("easymocap_intri.yml"),
            &fixture("easymocap_extri.yml"),
            Some([1280, 720]),
        )
        .unwrap();
        assert!(sized.cameras.iter().all(|c| c.size == [1280, 720]));
        assert!(!sized.metadata.contains_key("size_estimated"));
    }

    #[test]
    fn import_easymocap_projects_like_anipose_equivalent() {
        let e = load();
        let a = Calibration::read(&fixture("easymocap_as_anipose.toml")).unwrap();
        assert_eq!(a.names(), e.names());
        for x in [Vector3::new(0.3, -0.2, 0.4), Vector3::new(-0.5, 0.4, 1.1)] {
            for (ce, ca) in e.cameras.iter().zip(&a.cameras) {
                let u = ce.project(&x).unwrap();
                let v = ca.project(&x).unwrap();
                assert!((u - v).norm() < 1e-4, "{}: {u} vs {v}", ce.name);
                assert_eq!(ce.size, ca.size);
            }
        }
    }

    #[test]
    fn import_easymocap_errors_name_file_and_line() {
        let bad = fixture("easymocap_bad_intri.yml");
        let e = read_easymocap_calibration(&bad, &fixture("easymocap_extri.yml"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "{}: line 18: `K_02`: data has 8 numbers, but rows x cols = 3 x 3 = 9",
                bad.display()
            )
        );

        let intri = std::fs::read_to_string(fixture("easymocap_intri.yml")).unwrap();
        let extri = std::fs::read_to_string(fixture("easymocap_extri.yml")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (ip, ep) = (dir.path().join("intri.yml"), dir.path().join("extri.yml"));
        let run = |i: &str, x: &str| {
            std::fs::write(&ip, i).unwrap();
            std::fs::write(&ep, x).unwrap();
            read_easymocap_calibration(&ip, &ep)
                .unwrap_err()
                .to_string()
        };
        let k2x3 = intri.replacen(
            "  rows: 3\r\n  cols: 3\r\n  dt: d\r\n  data: [1400.000000, 0.000000, 543.500000, 0.000000, 1400.000000, 959.500000, 0.000000, 0.000000, 1.000000]",
            "  rows: 2\r\n  cols: 3\r\n  dt: d\r\n  data: [1400.000000, 0.000000, 543.500000, 0.000000, 1400.000000, 959.500000]",
            1,
        );
        assert_ne!(k2x3, intri);
        assert_eq!(
            run(&k2x3, &extri),
            format!(
                "{}: line 18: `K_02` must be a 3x3 matrix, found 2x3",
                ip.display()
            )
        );
        assert_eq!(
            run(&intri.replacen("dist_02", "distortion_02", 1), &extri),
            format!(
                "{}: no `dist_02` for camera `02` listed in `names`",
                ip.display()
            )
        );
        assert_eq!(
            run(&intri, &extri.replacen("T_02", "X_02", 1)),
            format!(
                "{}: no `T_02` for camera `02` listed in {}",
                ep.display(),
                ip.display()
            )
        );
        let wrong_rot = extri.replacen("0.631184", "0.731184", 1);
        assert_ne!(wrong_rot, extri);
        let e = run(&intri, &wrong_rot);
        assert!(
            e.starts_with(&format!(
                "{}: line 11: `Rot_01` differs from the rotation of `R_01` by up to 1.000e-1",
                ep.display()
            )),
            "{e}"
        );
        let e = run(&intri.replacen("%YAML:1.0", "%YAML 2", 1), &extri);
        assert!(
            e.starts_with(&format!(
                "{}: line 1: expected the header `%YAML:1.0`",
                ip.display()
            )),
            "{e}"
        );
        let e = run(&intri.replacen("W_01: 1920", "W_01: 1920.5", 1), &extri);
        assert_eq!(
            e,
            format!(
                "{}: line 17: `W_01` must be a positive whole number of pixels",
                ip.display()
            )
        );
    }
}
