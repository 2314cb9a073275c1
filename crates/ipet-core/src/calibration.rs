//! anipose `calibration.toml`: read and write.
//!
//! ```toml
//! [cam_0]
//! name = "cam01"
//! size = [1920, 1080]
//! matrix = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
//! distortions = [k1, k2, p1, p2, k3]
//! rotation = [rx, ry, rz]        # Rodrigues, world -> camera
//! translation = [tx, ty, tz]     # world -> camera, world units
//! fisheye = false                # optional; true is rejected (not supported yet)
//!
//! [metadata]                     # optional, kept as is
//! adjusted = false
//! error = 0.32
//! ```
//!
//! Cameras are ordered by the number `N` of `[cam_N]`, compared as numbers. (anipose sorts the
//! keys as text, so its order is cam_0, cam_1, cam_10, cam_11, cam_2, ...; ipet does not copy
//! that.) The camera *names* are what other files refer to.

use crate::camera::Camera;
use crate::error::{CoreError, Result};
use crate::fsutil;
use crate::skeleton::one_line;
use nalgebra::{Matrix3, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// A set of calibrated cameras in `[cam_N]` order.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Cameras, ordered by `N`.
    pub cameras: Vec<Camera>,
    /// The `[metadata]` table, kept verbatim.
    pub metadata: toml::Table,
}

fn num(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn numbers(path: &Path, field: &str, v: Option<&toml::Value>, len: &[usize]) -> Result<Vec<f64>> {
    let arr = v
        .and_then(|v| v.as_array())
        .ok_or_else(|| CoreError::field(path, field, "missing or not an array"))?;
    if !len.contains(&arr.len()) {
        return Err(CoreError::field(
            path,
            field,
            format!("expected {} numbers, found {}", len_text(len), arr.len()),
        ));
    }
    let mut out = Vec::with_capacity(arr.len());
    for (i, x) in arr.iter().enumerate() {
        let f = num(x)
            .ok_or_else(|| CoreError::field(path, format!("{field}[{i}]"), "not a number"))?;
        if !f.is_finite() {
            return Err(CoreError::field(
                path,
                format!("{field}[{i}]"),
                format!("{f} is not finite; recalibrate or fix the value"),
            ));
        }
        out.push(f);
    }
    Ok(out)
}

fn len_text(len: &[usize]) -> String {
    len.iter()
        .map(|l| l.to_string())
        .collect::<Vec<_>>()
        .join(" or ")
}

impl Calibration {
    /// Number of cameras.
    pub fn len(&self) -> usize {
        self.cameras.len()
    }

    /// True if there are no cameras.
    pub fn is_empty(&self) -> bool {
        self.cameras.is_empty()
    }

    /// Camera names in order.
    pub fn names(&self) -> Vec<&str> {
        self.cameras.iter().map(|c| c.name.as_str()).collect()
    }

    /// Index of a camera by name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.cameras.iter().position(|c| c.name == name)
    }

    /// Parse anipose TOML text; `path` is used in error messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let table: toml::Table = toml::from_str(text).map_err(|e| CoreError::Toml {
            path: path.into(),
            message: one_line(&e.to_string()),
        })?;
        let mut cams: Vec<(u64, Camera)> = Vec::new();
        let mut metadata = toml::Table::new();
        for (key, value) in &table {
            if key == "metadata" {
                metadata = value
                    .as_table()
                    .cloned()
                    .ok_or_else(|| CoreError::field(path, "metadata", "must be a table"))?;
                continue;
            }
            let Some(n) = key.strip_prefix("cam_") else {
                continue;
            };
            let n: u64 = n.parse().map_err(|_| {
                CoreError::field(
                    path,
                    key.as_str(),
                    "camera tables must be named [cam_N], N a number",
                )
            })?;
            let t = value
                .as_table()
                .ok_or_else(|| CoreError::field(path, key.as_str(), "must be a table"))?;
            cams.push((n, parse_camera(path, key, t)?));
        }
        if cams.is_empty() {
            return Err(CoreError::field(
                path,
                "cam_0",
                "no [cam_N] tables found; is this an anipose calibration.toml?",
            ));
        }
        cams.sort_by_key(|(n, _)| *n);
        let cameras: Vec<Camera> = cams.into_iter().map(|(_, c)| c).collect();
        for (i, c) in cameras.iter().enumerate() {
            if cameras[..i].iter().any(|o| o.name == c.name) {
                return Err(CoreError::field(
                    path,
                    "name",
                    format!(
                        "camera name `{}` appears twice; names must be unique",
                        c.name
                    ),
                ));
            }
        }
        Ok(Self { cameras, metadata })
    }

    /// Read an anipose `calibration.toml`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = fsutil::read_string(path)?;
        Self::from_toml_str(&text, path)
    }

    /// Serialise as anipose TOML (`[cam_i]` in order, full f64 precision).
    pub fn to_toml_string(&self) -> String {
        let mut s = String::new();
        let f = |x: f64| format!("{x:?}");
        for (i, c) in self.cameras.iter().enumerate() {
            let _ = writeln!(s, "[cam_{i}]");
            let _ = writeln!(s, "name = {}", toml::Value::String(c.name.clone()));
            let _ = writeln!(s, "size = [{}, {}]", c.size[0], c.size[1]);
            let rows: Vec<String> = (0..3)
                .map(|r| {
                    format!(
                        "[{}, {}, {}]",
                        f(c.k[(r, 0)]),
                        f(c.k[(r, 1)]),
                        f(c.k[(r, 2)])
                    )
                })
                .collect();
            let _ = writeln!(s, "matrix = [{}]", rows.join(", "));
            let d: Vec<String> = c.dist.iter().map(|&x| f(x)).collect();
            let _ = writeln!(s, "distortions = [{}]", d.join(", "));
            let _ = writeln!(
                s,
                "rotation = [{}, {}, {}]",
                f(c.rvec.x),
                f(c.rvec.y),
                f(c.rvec.z)
            );
            let _ = writeln!(
                s,
                "translation = [{}, {}, {}]",
                f(c.tvec.x),
                f(c.tvec.y),
                f(c.tvec.z)
            );
            let _ = writeln!(s, "fisheye = false\n");
        }
        if !self.metadata.is_empty() {
            let mut m = toml::Table::new();
            m.insert("metadata".into(), toml::Value::Table(self.metadata.clone()));
            s.push_str(&toml::to_string(&m).unwrap_or_default());
        }
        s
    }

    /// Write atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        fsutil::write_string_atomic(path, &self.to_toml_string())
    }
}

fn parse_camera(path: &Path, key: &str, t: &toml::Table) -> Result<Camera> {
    let fld = |f: &str| format!("{key}.{f}");
    if let Some(v) = t.get("fisheye") {
        match v.as_bool() {
            Some(false) => {}
            Some(true) => {
                return Err(CoreError::Unsupported {
                    path: path.into(),
                    message: format!(
                        "{key} is a fisheye camera, which ipet does not support yet; \
                         calibrate it with the pinhole model (anipose `fisheye = false`)"
                    ),
                })
            }
            None => {
                return Err(CoreError::field(
                    path,
                    fld("fisheye"),
                    "must be true or false",
                ))
            }
        }
    }
    let name = match t.get("name") {
        Some(toml::Value::String(s)) => s.clone(),
        Some(toml::Value::Integer(i)) => i.to_string(),
        Some(_) => return Err(CoreError::field(path, fld("name"), "must be a string")),
        None => key.to_string(),
    };
    let size = numbers(path, &fld("size"), t.get("size"), &[2])?;
    if size.iter().any(|&x| x < 1.0 || x.fract() != 0.0) {
        return Err(CoreError::field(
            path,
            fld("size"),
            "must be two positive integers [width, height]",
        ));
    }
    let rows = t
        .get("matrix")
        .and_then(|v| v.as_array())
        .filter(|a| a.len() == 3)
        .ok_or_else(|| CoreError::field(path, fld("matrix"), "must be a 3x3 array"))?;
    let mut k = Matrix3::zeros();
    for (r, row) in rows.iter().enumerate() {
        let vals = numbers(path, &format!("{key}.matrix[{r}]"), Some(row), &[3])?;
        for c in 0..3 {
            k[(r, c)] = vals[c];
        }
    }
    if k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 {
        return Err(CoreError::field(
            path,
            fld("matrix"),
            "focal lengths must be positive",
        ));
    }
    if k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 || k[(2, 2)] != 1.0 {
        return Err(CoreError::field(
            path,
            fld("matrix"),
            "must be upper triangular with matrix[2] = [0, 0, 1]",
        ));
    }
    let d = numbers(path, &fld("distortions"), t.get("distortions"), &[4, 5])?;
    let dist = [d[0], d[1], d[2], d[3], d.get(4).copied().unwrap_or(0.0)];
    let r = numbers(path, &fld("rotation"), t.get("rotation"), &[3])?;
    let tr = numbers(path, &fld("translation"), t.get("translation"), &[3])?;
    Ok(Camera::new(
        name,
        [size[0] as u32, size[1] as u32],
        k,
        dist,
        Vector3::new(r[0], r[1], r[2]),
        Vector3::new(tr[0], tr[1], tr[2]),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r#"
[cam_10]
name = "B"
size = [640, 480]
matrix = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
distortions = [0.1, 0.0, 0.0, 0.0, 0.0]
rotation = [0.0, 0.0, 0.0]
translation = [0.0, 0.0, 5.0]

[cam_2]
name = "A"
size = [640, 480]
matrix = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
distortions = [0.1, 0.0, 0.0, 0.0]
rotation = [0.1, 0.0, 0.0]
translation = [0.0, 0.0, 5.0]

[metadata]
adjusted = true
"#;

    #[test]
    fn numeric_order_not_text_order() {
        let c = Calibration::from_toml_str(TWO, Path::new("c.toml")).unwrap();
        assert_eq!(c.names(), vec!["A", "B"]);
        assert_eq!(
            c.metadata.get("adjusted").and_then(|v| v.as_bool()),
            Some(true)
        );
        assert_eq!(c.cameras[0].dist, [0.1, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn round_trip_is_exact() {
        let c = Calibration::from_toml_str(TWO, Path::new("c.toml")).unwrap();
        let back = Calibration::from_toml_str(&c.to_toml_string(), Path::new("c2.toml")).unwrap();
        assert_eq!(c, back);
    }

    #[test]
    fn errors_name_file_and_field() {
        let bad = TWO.replace(
            "translation = [0.0, 0.0, 5.0]\n\n[cam_2]",
            "translation = [0.0, nan, 5.0]\n\n[cam_2]",
        );
        let e = Calibration::from_toml_str(&bad, Path::new("calib.toml")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "calib.toml: field `cam_10.translation[1]`: NaN is not finite; recalibrate or fix the value"
        );
        let bad = TWO.replace("distortions = [0.1, 0.0, 0.0, 0.0]", "distortions = [0.1]");
        let e = Calibration::from_toml_str(&bad, Path::new("calib.toml")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "calib.toml: field `cam_2.distortions`: expected 4 or 5 numbers, found 1"
        );
        let fish = TWO.replace("[cam_2]\n", "[cam_2]\nfisheye = true\n");
        let e = Calibration::from_toml_str(&fish, Path::new("calib.toml")).unwrap_err();
        assert!(e.to_string().contains("fisheye"), "{e}");
        let e = Calibration::from_toml_str("[cam_0\n", Path::new("calib.toml")).unwrap_err();
        assert!(e.to_string().starts_with("calib.toml: malformed TOML"));
        assert!(!e.to_string().contains('\n'));
        let dup = TWO.replace("name = \"A\"", "name = \"B\"");
        let e = Calibration::from_toml_str(&dup, Path::new("calib.toml")).unwrap_err();
        assert!(e.to_string().contains("appears twice"), "{e}");
    }
}
