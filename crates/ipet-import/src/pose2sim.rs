//! Pose2Sim `Calib.toml` (the anipose layout, as Pose2Sim writes it).
//!
//! ```toml
//! [cam_01]                                  # any table name; Pose2Sim uses the camera name
//! name = "cam_01"                           # optional: the table name otherwise
//! size = [ 1920.0, 1080.0]                  # width, height; floats with no fraction are fine
//! matrix = [ [ 1203.2, 0.0, 959.5], [ 0.0, 1203.9, 539.5], [ 0.0, 0.0, 1.0]]
//! distortions = [ -0.047, 0.13, 0.0004, -0.0002]   # k1 k2 p1 p2 (a 5th value is k3)
//! rotation = [ 1.66, 1.02, -0.48]           # Rodrigues, world -> camera
//! translation = [ 0.22, 0.86, 4.24]         # world -> camera, metres
//! fisheye = false                           # optional; true is rejected
//!
//! [metadata]                                # optional, kept verbatim
//! adjusted = false
//! error = 0.0
//! ```
//!
//! Differences from [`ipet_core::Calibration::read`] (anipose): every top-level table except
//! `[metadata]` is a camera, whatever its name (Pose2Sim writes `[cam_01]`, `[int_cam01_img]`,
//! ...); cameras keep the **order the tables appear in the file** (Pose2Sim's order, which
//! pairs them with its per-camera folders), not the number in the name; `size` may be written
//! as floats. Top-level keys that are not tables are rejected. Conventions are OpenCV's, as in
//! ipet (`x_cam = R(rvec) X + t`).

use super::{input_err, line_of, one_line, read_text};
use crate::ImportError;
use ipet_core::{Calibration, Camera};
use nalgebra::{Matrix3, Vector3};
use std::path::{Path, PathBuf};

/// Read a Pose2Sim `Calib.toml`.
pub fn read_pose2sim_calibration(path: &Path) -> Result<Calibration, ImportError> {
    let text = read_text(path)?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| {
        input_err(
            path,
            format!("malformed TOML: {}", one_line(&e.to_string())),
        )
    })?;
    // Order and line numbers of the tables and their fields, from the spans.
    let spanned = toml::de::DeTable::parse(&text).map_err(|e| {
        input_err(
            path,
            format!("malformed TOML: {}", one_line(&e.to_string())),
        )
    })?;
    // (byte offset, table key, [(field, line)])
    type Located = (usize, String, Vec<(String, usize)>);
    let mut order: Vec<Located> = Vec::new();
    for (k, v) in spanned.get_ref().iter() {
        let fields = match v.get_ref().as_table() {
            Some(t) => t
                .iter()
                .map(|(fk, _)| (fk.get_ref().to_string(), line_of(&text, fk.span().start)))
                .collect(),
            None => Vec::new(),
        };
        order.push((k.span().start, k.get_ref().to_string(), fields));
    }
    order.sort_by_key(|(start, _, _)| *start);

    let mut cameras: Vec<Camera> = Vec::new();
    let mut metadata = toml::Table::new();
    for (start, key, fields) in &order {
        let line = line_of(&text, *start);
        let value = table.get(key.as_str()).ok_or_else(|| {
            input_err(
                path,
                format!("line {line}: key `{key}` could not be read back"),
            )
        })?;
        if key == "metadata" {
            metadata = value.as_table().cloned().ok_or_else(|| {
                input_err(path, format!("line {line}: `metadata` must be a table"))
            })?;
            continue;
        }
        let t = value.as_table().ok_or_else(|| {
            input_err(
                path,
                format!(
                    "line {line}: top-level key `{key}` is not a table; a Pose2Sim Calib.toml has \
                     one [camera] table per camera and [metadata]"
                ),
            )
        })?;
        let at = |field: &str| -> String {
            let base = field.split('[').next().unwrap_or(field);
            match fields.iter().find(|(f, _)| f == base) {
                Some((_, l)) => format!("line {l}, `{key}.{field}`"),
                None => format!("table [{key}] (line {line}), `{field}`"),
            }
        };
        let cam = parse_camera(key, t, &at).map_err(|m| input_err(path, m))?;
        if let Some(prev) = cameras.iter().find(|c| c.name == cam.name) {
            return Err(input_err(
                path,
                format!(
                    "table [{key}] (line {line}): camera name `{}` is used twice; names must be unique",
                    prev.name
                ),
            ));
        }
        cameras.push(cam);
    }
    if cameras.is_empty() {
        return Err(input_err(
            path,
            "no camera tables; is this a Pose2Sim Calib.toml ([cam_01] name, size, matrix, ...)?",
        ));
    }
    Ok(Calibration { cameras, metadata })
}

fn numbers(
    v: Option<&toml::Value>,
    len: &[usize],
    at: &dyn Fn(&str) -> String,
    field: &str,
) -> Result<Vec<f64>, String> {
    let arr = v
        .and_then(|v| v.as_array())
        .ok_or_else(|| format!("{}: missing or not an array", at(field)))?;
    if !len.contains(&arr.len()) {
        let want: Vec<String> = len.iter().map(|l| l.to_string()).collect();
        return Err(format!(
            "{}: expected {} numbers, found {}",
            at(field),
            want.join(" or "),
            arr.len()
        ));
    }
    arr.iter()
        .enumerate()
        .map(|(i, x)| {
            let f = match x {
                toml::Value::Float(f) => *f,
                toml::Value::Integer(n) => *n as f64,
                _ => return Err(format!("{}: not a number", at(&format!("{field}[{i}]")))),
            };
            if f.is_finite() {
                Ok(f)
            } else {
                Err(format!(
                    "{}: {f} is not finite; recalibrate or fix the value",
                    at(&format!("{field}[{i}]"))
                ))
            }
        })
        .collect()
}

fn parse_camera(key: &str, t: &toml::Table, at: &dyn Fn(&str) -> String) -> Result<Camera, String> {
    match t.get("fisheye") {
        None | Some(toml::Value::Boolean(false)) => {}
        Some(toml::Value::Boolean(true)) => {
            return Err(format!(
                "{}: camera `{key}` is a fisheye camera, which ipet does not support yet; \
                 calibrate it with the pinhole model",
                at("fisheye")
            ))
        }
        Some(_) => return Err(format!("{}: must be true or false", at("fisheye"))),
    }
    let name = match t.get("name") {
        None => key.to_string(),
        Some(toml::Value::String(s)) => s.clone(),
        Some(toml::Value::Integer(i)) => i.to_string(),
        Some(_) => return Err(format!("{}: must be a string", at("name"))),
    };
    let size = numbers(t.get("size"), &[2], at, "size")?;
    if size
        .iter()
        .any(|&s| s < 1.0 || s.fract() != 0.0 || s > u32::MAX as f64)
    {
        return Err(format!(
            "{}: [{}, {}] must be two positive whole numbers [width, height]",
            at("size"),
            size[0],
            size[1]
        ));
    }
    let rows = t
        .get("matrix")
        .and_then(|v| v.as_array())
        .filter(|a| a.len() == 3)
        .ok_or_else(|| {
            format!(
                "{}: must be a 3x3 array [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]",
                at("matrix")
            )
        })?;
    let mut k = Matrix3::zeros();
    for (r, row) in rows.iter().enumerate() {
        let vals = numbers(Some(row), &[3], at, &format!("matrix[{r}]"))?;
        for (c, v) in vals.into_iter().enumerate() {
            k[(r, c)] = v;
        }
    }
    check_k(&k).map_err(|m| format!("{}: {m}", at("matrix")))?;
    let d = numbers(t.get("distortions"), &[4, 5], at, "distortions")?;
    let dist = [d[0], d[1], d[2], d[3], d.get(4).copied().unwrap_or(0.0)];
    let r = numbers(t.get("rotation"), &[3], at, "rotation")?;
    let tr = numbers(t.get("translation"), &[3], at, "translation")?;
    Ok(Camera::new(
        name,
        [size[0] as u32, size[1] as u32],
        k,
        dist,
        Vector3::new(r[0], r[1], r[2]),
        Vector3::new(tr[0], tr[1], tr[2]),
    ))
}

/// The checks anipose's reader makes on an intrinsic matrix.
pub(crate) fn check_k(k: &Matrix3<f64>) -> Result<(), String> {
    if k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 {
        return Err(format!(
            "focal lengths fx = {}, fy = {} must be positive",
            k[(0, 0)],
            k[(1, 1)]
        ));
    }
    if k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 || k[(2, 2)] != 1.0 {
        return Err("must be upper triangular with last row [0, 0, 1]".into());
    }
    Ok(())
}

/// How many folders above a keypoint folder [`find_pose2sim_pose_model`] looks.
pub const CONFIG_SEARCH_LEVELS: usize = 3;

/// Pose2Sim's keypoint model for the keypoint folder `dir`: the `[pose] pose_model` of the
/// nearest `Config.toml` in `dir` or up to [`CONFIG_SEARCH_LEVELS`] folders above it (Pose2Sim
/// keeps one per session, optionally overridden per participant or trial; a `Config.toml`
/// without `pose_model` is passed over). Returns `(the Config.toml, pose_model)`, or `None` when
/// there is none. Errors: a `Config.toml` that cannot be read or is not TOML, a `pose_model`
/// that is not a string.
pub fn find_pose2sim_pose_model(dir: &Path) -> Result<Option<(PathBuf, String)>, ImportError> {
    let start = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    for folder in start.ancestors().take(CONFIG_SEARCH_LEVELS + 1) {
        let cfg = folder.join("Config.toml");
        if !cfg.is_file() {
            continue;
        }
        let text = read_text(&cfg)?;
        let table: toml::Table = toml::from_str(&text).map_err(|e| {
            input_err(
                &cfg,
                format!(
                    "malformed TOML: {}; fix it, or pass --keypoints to say which keypoint set \
                     the files hold",
                    one_line(&e.to_string())
                ),
            )
        })?;
        let Some(model) = table.get("pose").and_then(|p| p.get("pose_model")) else {
            continue;
        };
        let model = model.as_str().ok_or_else(|| {
            input_err(
                &cfg,
                format!("`pose.pose_model` must be a string such as 'BODY_25B', not {model}"),
            )
        })?;
        return Ok(Some((cfg, model.to_string())));
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    #[test]
    fn import_pose2sim_two_cameras_exact() {
        let c = read_pose2sim_calibration(&fixture("pose2sim_Calib.toml")).unwrap();
        // Table order, not name order: cam_02 is written first.
        assert_eq!(c.names(), vec!["cam_02", "cam_01"]);
        let a = &c.cameras[1];
        assert_eq!(a.size, [1920, 1080]);
        assert_eq!(
            a.k,
            Matrix3::new(1150.0, 0.0, 959.5, 0.0, 1151.5, 539.5, 0.0, 0.0, 1.0)
        );
        assert_eq!(a.dist, [-0.12, 0.05, 0.0008, -0.0005, 0.0]);
        assert_eq!(a.rvec, Vector3::new(1.2, -0.9, 0.3));
        assert_eq!(a.tvec, Vector3::new(0.1, 0.3, 4.2));
        let b = &c.cameras[0];
        assert_eq!(b.size, [1088, 1920]);
        assert_eq!(b.dist, [0.01, -0.02, 0.0, 0.0, 0.003]);
        assert_eq!(
            c.metadata.get("error").and_then(|v| v.as_float()),
            Some(0.25)
        );
        assert_eq!(
            c.metadata.get("adjusted").and_then(|v| v.as_bool()),
            Some(false)
        );
    }

    #[test]
    fn import_pose2sim_projects_like_anipose_equivalent() {
        let p = read_pose2sim_calibration(&fixture("pose2sim_Calib.toml")).unwrap();
        let a = Calibration::read(&fixture("pose2sim_as_anipose.toml")).unwrap();
        let x = nalgebra::Vector3::new(0.3, -0.2, 0.4);
        for cam in &p.cameras {
            let other = &a.cameras[a.index_of(&cam.name).unwrap()];
            let u = cam.project(&x).unwrap();
            let v = other.project(&x).unwrap();
            assert!((u - v).norm() < 1e-9, "{} {u} {v}", cam.name);
            assert!(u.x.is_finite() && u.x > 0.0);
        }
    }

    #[test]
    fn import_pose2sim_errors_name_file_and_line() {
        let good = std::fs::read_to_string(fixture("pose2sim_Calib.toml")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            (good.replacen("distortions = [ -0.12, 0.05, 0.0008, -0.0005]", "distortions = [ -0.12, 0.05]", 1), "line 14, `cam_01.distortions`: expected 4 or 5 numbers, found 2"),
            (good.replacen("size = [ 1920.0, 1080.0]", "size = [ 1920.5, 1080.0]", 1), "line 12, `cam_01.size`: [1920.5, 1080] must be two positive whole numbers [width, height]"),
            (good.replacen("translation = [ 0.1, 0.3, 4.2]", "translation = [ 0.1, nan, 4.2]", 1), "line 16, `cam_01.translation[1]`: NaN is not finite; recalibrate or fix the value"),
            (good.replacen("fisheye = false", "fisheye = true", 1), "line 8, `cam_02.fisheye`: camera `cam_02` is a fisheye camera, which ipet does not support yet; calibrate it with the pinhole model"),
            (good.replacen("rotation = [ 1.2, -0.9, 0.3]\n", "", 1), "table [cam_01] (line 10), `rotation`: missing or not an array"),
            (good.replacen("name = \"cam_01\"", "name = \"cam_02\"", 1), "table [cam_01] (line 10): camera name `cam_02` is used twice; names must be unique"),
            (format!("version = 2\n{good}"), "line 1: top-level key `version` is not a table; a Pose2Sim Calib.toml has one [camera] table per camera and [metadata]"),
        ];
        for (i, (text, msg)) in cases.iter().enumerate() {
            let p = dir.path().join(format!("bad{i}.toml"));
            std::fs::write(&p, text).unwrap();
            let e = read_pose2sim_calibration(&p).unwrap_err().to_string();
            assert_eq!(e, format!("{}: {msg}", p.display()), "case {i}");
        }
        let p = dir.path().join("broken.toml");
        std::fs::write(&p, "[cam_01\nname = 1\n").unwrap();
        let e = read_pose2sim_calibration(&p).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: malformed TOML: ", p.display())),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }
}
