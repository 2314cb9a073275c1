//! TRC marker trajectories (OpenSim's `.trc`, as Pose2Sim writes them), for Pose2Sim / OpenSim
//! users: [`write_trc`] writes a track's `(F, J, 3)` points, [`read_trc`] reads one back.
//!
//! Layout (tab-separated; exactly Pose2Sim's `make_trc`):
//!
//! ```text
//! PathFileType  4  (X/Y/Z)  <file name>
//! DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
//! 60        60          100        21          m      60            0                   100
//! Frame#  Time  RHip      RKnee  ...            (each name followed by two empty cells)
//!               X1 Y1 Z1  X2 Y2 Z2 ...
//! 1       0.0   x  y  z   x  y  z  ...          one row per frame; an empty cell for NaN
//! ```
//!
//! - Units are metres (`m`), as everywhere in ipet.
//! - `Frame#` is `start_frame + f + 1` (1-based, as OpenSim counts); `Time` is
//!   `(start_frame + f) / fps` ([`TrcTime::FromZero`]) or `Frame# / fps`
//!   ([`TrcTime::FrameNumber`], what Pose2Sim writes: its first row is at `1 / fps`).
//! - Axes ([`TrcAxes`]): ipet's z-up world as is, or Pose2Sim's Y-up columns, where column
//!   `(X, Y, Z)` = world `(y, z, x)` (Pose2Sim's `zup2yup`; reading back, world `(x, y, z)` =
//!   column `(Z, X, Y)`).
//! - A marker whose x, y or z is not finite is written as three empty cells.
//! - The file only has positions: how each point was obtained (measured / smoothed / filled) is
//!   in the npz and CSV beside it (`source`).

use crate::TriError;
use ndarray::{Array3, ArrayView3};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The axes of a TRC file's X, Y, Z columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrcAxes {
    /// ipet's world as is: columns (X, Y, Z) = world (x, y, z), z up.
    #[default]
    ZUp,
    /// Pose2Sim's / OpenSim's Y-up: columns (X, Y, Z) = world (y, z, x).
    Pose2SimYUp,
}

impl TrcAxes {
    /// The three columns of world point `p`.
    fn to_columns<T: Copy>(self, p: [T; 3]) -> [T; 3] {
        match self {
            TrcAxes::ZUp => p,
            TrcAxes::Pose2SimYUp => [p[1], p[2], p[0]],
        }
    }

    /// The world point of three columns `c`.
    fn to_world(self, c: [f64; 3]) -> [f64; 3] {
        match self {
            TrcAxes::ZUp => c,
            TrcAxes::Pose2SimYUp => [c[2], c[0], c[1]],
        }
    }
}

/// How the `Time` column counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrcTime {
    /// `(start_frame + f) / fps`: the first frame of the recording at 0 s.
    #[default]
    FromZero,
    /// `Frame# / fps` (Frame# is 1-based), as Pose2Sim writes.
    FrameNumber,
}

/// What [`write_trc`] writes besides the points.
#[derive(Debug, Clone, PartialEq)]
pub struct TrcOptions {
    /// Frames per second (Hz): `DataRate`, `CameraRate` and `OrigDataRate`.
    pub fps: f64,
    /// Axes of the columns.
    pub axes: TrcAxes,
    /// How `Time` counts.
    pub time: TrcTime,
    /// Frame of the recording that row 0 is (0-based): `OrigDataStartFrame`; `Frame#` of row `f`
    /// is `start_frame + f + 1`.
    pub start_frame: usize,
    /// `OrigNumFrames`; `None`: `start_frame + F` (Pose2Sim's convention, the end of the range).
    pub orig_num_frames: Option<usize>,
}

impl TrcOptions {
    /// ipet's z-up axes, time from 0, row 0 = frame 0.
    pub fn new(fps: f64) -> Self {
        Self {
            fps,
            axes: TrcAxes::ZUp,
            time: TrcTime::FromZero,
            start_frame: 0,
            orig_num_frames: None,
        }
    }

    /// What Pose2Sim writes: Y-up columns, `Time = Frame# / fps`.
    pub fn pose2sim(fps: f64) -> Self {
        Self {
            axes: TrcAxes::Pose2SimYUp,
            time: TrcTime::FrameNumber,
            ..Self::new(fps)
        }
    }

    /// `Frame#` and `Time` of row `f`.
    fn frame_and_time(&self, f: usize) -> (usize, f64) {
        let frame = self.start_frame + f + 1;
        let t = match self.time {
            TrcTime::FromZero => (self.start_frame + f) as f64 / self.fps,
            TrcTime::FrameNumber => frame as f64 / self.fps,
        };
        (frame, t)
    }
}

/// A coordinate type [`write_trc`] writes: `f32` (the track's type, written with the digits
/// an `f32` needs) or `f64`.
pub trait TrcValue: Copy + std::fmt::Debug {
    /// As `f64`.
    fn to_f64(self) -> f64;
}

impl TrcValue for f32 {
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl TrcValue for f64 {
    fn to_f64(self) -> f64 {
        self
    }
}

/// The TRC text of `points` ((F, J, 3) world metres) for `markers` (J names); `file_name` goes
/// in the first line. Errors: a shape / name mismatch, a marker name with a tab or line break
/// or empty, a non-positive frame rate.
pub fn trc_string<T: TrcValue>(
    file_name: &str,
    points: ArrayView3<T>,
    markers: &[String],
    opts: &TrcOptions,
) -> Result<String, TriError> {
    let (frames, joints, three) = points.dim();
    if three != 3 {
        return Err(TriError::Invalid(format!(
            "TRC: points have {three} coordinates per marker, expected 3 (x, y, z)"
        )));
    }
    if markers.len() != joints {
        return Err(TriError::Invalid(format!(
            "TRC: {} marker names for {joints} markers; give one name per joint",
            markers.len()
        )));
    }
    if let Some(bad) = markers
        .iter()
        .find(|m| m.trim().is_empty() || m.contains(['\t', '\n', '\r']))
    {
        return Err(TriError::Invalid(format!(
            "TRC: marker name {bad:?} is empty or holds a tab or line break; rename the joint"
        )));
    }
    if !(opts.fps.is_finite() && opts.fps > 0.0) {
        return Err(TriError::Invalid(format!(
            "TRC: frame rate {} is not a positive number of frames per second",
            opts.fps
        )));
    }
    let fps = opts.fps;
    let orig_num = opts.orig_num_frames.unwrap_or(opts.start_frame + frames);
    let mut s = String::with_capacity(64 + frames * joints * 3 * 12);
    // Writing to a String cannot fail.
    let _ = writeln!(s, "PathFileType\t4\t(X/Y/Z)\t{file_name}");
    s.push_str(
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n",
    );
    let _ = writeln!(
        s,
        "{fps}\t{fps}\t{frames}\t{joints}\tm\t{fps}\t{}\t{orig_num}",
        opts.start_frame
    );
    let _ = writeln!(s, "Frame#\tTime\t{}\t\t", markers.join("\t\t\t"));
    s.push('\t');
    for m in 1..=joints {
        let _ = write!(s, "\tX{m}\tY{m}\tZ{m}");
    }
    s.push('\n');
    for f in 0..frames {
        let (frame, t) = opts.frame_and_time(f);
        let _ = write!(s, "{frame}\t{t:?}");
        for j in 0..joints {
            let p = [points[[f, j, 0]], points[[f, j, 1]], points[[f, j, 2]]];
            if p.iter().all(|v| v.to_f64().is_finite()) {
                // In the points' own type, so an f32 is written with the digits it needs.
                let cols = opts.axes.to_columns(p);
                let _ = write!(s, "\t{:?}\t{:?}\t{:?}", cols[0], cols[1], cols[2]);
            } else {
                s.push_str("\t\t\t");
            }
        }
        s.push('\n');
    }
    Ok(s)
}

/// Write `points` ((F, J, 3) world metres, NaN where missing) for `markers` (J names) as a TRC
/// file at `path`, atomically. Errors as [`trc_string`], or the file cannot be written.
pub fn write_trc<T: TrcValue>(
    path: &Path,
    points: ArrayView3<T>,
    markers: &[String],
    opts: &TrcOptions,
) -> Result<(), TriError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let text = trc_string(&name, points, markers, opts)?;
    ipet_core::fsutil::write_string_atomic(path, &text)?;
    Ok(())
}

/// A TRC file as read by [`read_trc`].
#[derive(Debug, Clone, PartialEq)]
pub struct Trc {
    /// The file name of the `PathFileType` line.
    pub file_name: String,
    /// `DataRate` (Hz).
    pub data_rate: f64,
    /// `CameraRate` (Hz).
    pub camera_rate: f64,
    /// `NumFrames` as the header says (the rows may be fewer in a cut file).
    pub num_frames: usize,
    /// `Units` as written (`m`, `mm` or `cm`); [`Trc::points`] are metres whatever it is.
    pub units: String,
    /// `OrigDataRate` (Hz).
    pub orig_data_rate: f64,
    /// `OrigDataStartFrame`.
    pub orig_data_start_frame: usize,
    /// `OrigNumFrames`.
    pub orig_num_frames: usize,
    /// Marker names, in column order.
    pub markers: Vec<String>,
    /// `Frame#` of each row.
    pub frame_numbers: Vec<usize>,
    /// `Time` of each row (s).
    pub times: Vec<f64>,
    /// (rows, markers, 3) world points (metres) through the `axes` given to [`read_trc`]; NaN
    /// for empty cells.
    pub points: Array3<f64>,
}

/// Read a TRC file, its columns in `axes`, into world metres. Errors name the file and line.
pub fn read_trc(path: &Path, axes: TrcAxes) -> Result<Trc, TriError> {
    let err = |message: String| TriError::Input {
        path: PathBuf::from(path),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let lines: Vec<&str> = text.lines().map(|l| l.trim_end_matches('\r')).collect();
    if lines.len() < 5 {
        return Err(err(format!(
            "{} lines; a TRC file has 5 header lines (PathFileType, the header names, their \
             values, marker names, X1 Y1 Z1 ...)",
            lines.len()
        )));
    }
    let first: Vec<&str> = lines[0].split('\t').collect();
    if first.first().map(|c| c.trim()) != Some("PathFileType") {
        return Err(err(
            "line 1: does not start with `PathFileType`; is this a TRC file?".into(),
        ));
    }
    let file_name = first.get(3).map_or("", |s| s.trim()).to_string();
    let keys: Vec<&str> = lines[1].split('\t').map(str::trim).collect();
    let vals: Vec<&str> = lines[2].split('\t').map(str::trim).collect();
    let field = |name: &str| -> Result<&str, TriError> {
        keys.iter()
            .position(|k| *k == name)
            .and_then(|i| vals.get(i).copied())
            .ok_or_else(|| err(format!("lines 2-3: no `{name}` value")))
    };
    let num = |name: &str| -> Result<f64, TriError> {
        let v = field(name)?;
        v.parse::<f64>()
            .map_err(|_| err(format!("line 3: {name} `{v}` is not a number")))
    };
    let count = |name: &str| -> Result<usize, TriError> {
        let v = field(name)?;
        v.parse::<usize>()
            .map_err(|_| err(format!("line 3: {name} `{v}` is not a whole number")))
    };
    let units = field("Units")?.to_string();
    let scale = match units.as_str() {
        "m" => 1.0,
        "cm" => 0.01,
        "mm" => 0.001,
        other => {
            return Err(err(format!(
                "line 3: Units `{other}`; expected m, cm or mm"
            )))
        }
    };
    let markers: Vec<String> = lines[3]
        .split('\t')
        .skip(2)
        .map(str::trim)
        .filter(|n| !n.is_empty())
        .map(str::to_string)
        .collect();
    let num_markers = count("NumMarkers")?;
    if markers.len() != num_markers {
        return Err(err(format!(
            "line 4: {} marker names but NumMarkers is {num_markers}",
            markers.len()
        )));
    }
    let width = 2 + 3 * num_markers;
    let mut frame_numbers = Vec::new();
    let mut times = Vec::new();
    let mut values: Vec<f64> = Vec::new();
    for (i, l) in lines.iter().enumerate().skip(5) {
        if l.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = l.split('\t').collect();
        let ln = i + 1;
        if cells.len() < width || cells[width..].iter().any(|c| !c.trim().is_empty()) {
            return Err(err(format!(
                "line {ln}: {} cells, expected {width} (Frame#, Time, 3 per marker)",
                cells.len()
            )));
        }
        let frame = cells[0].trim().parse::<usize>().map_err(|_| {
            err(format!(
                "line {ln}: Frame# `{}` is not a whole number",
                cells[0]
            ))
        })?;
        let t = cells[1]
            .trim()
            .parse::<f64>()
            .map_err(|_| err(format!("line {ln}: Time `{}` is not a number", cells[1])))?;
        frame_numbers.push(frame);
        times.push(t);
        for m in 0..num_markers {
            let mut c = [f64::NAN; 3];
            for (k, v) in c.iter_mut().enumerate() {
                let cell = cells[2 + 3 * m + k].trim();
                if !cell.is_empty() {
                    *v = cell.parse::<f64>().map_err(|_| {
                        err(format!(
                            "line {ln}: marker `{}` column {}: `{cell}` is not a number",
                            markers[m],
                            ["X", "Y", "Z"][k]
                        ))
                    })? * scale;
                }
            }
            values.extend(axes.to_world(c));
        }
    }
    let rows = frame_numbers.len();
    let points = Array3::from_shape_vec((rows, num_markers, 3), values)
        .map_err(|e| err(format!("internal shape error: {e}")))?;
    Ok(Trc {
        file_name,
        data_rate: num("DataRate")?,
        camera_rate: num("CameraRate")?,
        num_frames: count("NumFrames")?,
        units,
        orig_data_rate: num("OrigDataRate")?,
        orig_data_start_frame: count("OrigDataStartFrame")?,
        orig_num_frames: count("OrigNumFrames")?,
        markers,
        frame_numbers,
        times,
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    const TRIAL: &str = "S00_P00_T01_BalancingTrial";

    /// Pose2Sim's own TRC (tests/data/pose2sim, BSD-3-Clause: its header and first 60 rows).
    fn pose2sim_trc() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data/pose2sim")
            .join(format!("{TRIAL}/pose-3d/{TRIAL}_0-100.trc"))
    }

    fn cells(line: &str) -> Vec<&str> {
        line.split('\t').collect()
    }

    #[test]
    fn trc_round_trip_of_pose2sims_own_file() {
        let path = pose2sim_trc();
        let theirs = read_trc(&path, TrcAxes::Pose2SimYUp).unwrap();
        assert_eq!(theirs.file_name, format!("{TRIAL}_0-100.trc"));
        assert_eq!(
            (theirs.data_rate, theirs.camera_rate, theirs.orig_data_rate),
            (60.0, 60.0, 60.0)
        );
        assert_eq!(theirs.units, "m");
        assert_eq!(theirs.markers.len(), 21);
        assert_eq!(&theirs.markers[..3], ["RHip", "RKnee", "RAnkle"]);
        assert_eq!(theirs.markers[20], "LWrist");
        // The subset keeps 60 of the 100 rows; the header still says 100.
        assert_eq!((theirs.num_frames, theirs.orig_num_frames), (100, 100));
        assert_eq!(theirs.orig_data_start_frame, 0);
        assert_eq!(theirs.points.dim(), (60, 21, 3));
        assert_eq!(theirs.frame_numbers, (1..=60).collect::<Vec<_>>());
        // World = (Z, X, Y) of the columns: row 1's RHip columns are
        // -0.06497214796810755, 0.9015045550714222, -1.4005886926185436.
        assert_eq!(
            theirs.points.slice(ndarray::s![0, 0, ..]).to_vec(),
            vec![
                -1.400_588_692_618_543_6,
                -0.064_972_147_968_107_55,
                0.901_504_555_071_422_2
            ]
        );

        // Written back the way Pose2Sim writes, under the same file name.
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join(format!("{TRIAL}_0-100.trc"));
        let opts = TrcOptions {
            orig_num_frames: Some(100),
            ..TrcOptions::pose2sim(60.0)
        };
        write_trc(&out, theirs.points.view(), &theirs.markers, &opts).unwrap();
        let ours = read_trc(&out, TrcAxes::Pose2SimYUp).unwrap();
        assert_eq!(ours.markers, theirs.markers);
        assert_eq!(ours.frame_numbers, theirs.frame_numbers);
        // Same numbers, bit for bit: positions and times.
        assert_eq!(ours.times, theirs.times);
        assert_eq!(ours.points.dim(), theirs.points.dim());
        for (a, b) in ours.points.iter().zip(theirs.points.iter()) {
            assert_eq!(a.to_bits(), b.to_bits(), "{a} vs {b}");
        }
        // Header fields: all equal but NumFrames (60 rows written; the subset's header says 100).
        assert_eq!(ours.num_frames, 60);
        let (t, o) = (
            std::fs::read_to_string(&path).unwrap(),
            std::fs::read_to_string(&out).unwrap(),
        );
        let (t, o): (Vec<&str>, Vec<&str>) = (t.lines().collect(), o.lines().collect());
        assert_eq!(o.len(), t.len());
        for i in [0, 1, 3, 4] {
            assert_eq!(o[i], t[i], "header line {}", i + 1);
        }
        let (mut t3, mut o3) = (cells(t[2]), cells(o[2]));
        assert_eq!((t3[2], o3[2]), ("100", "60"));
        t3.remove(2);
        o3.remove(2);
        assert_eq!(o3, t3);
        // Pose2Sim writes the shortest round-trip digits of each float64, and so does ipet:
        // the data rows are the same text.
        assert_eq!(o[5..], t[5..]);
    }

    #[test]
    fn trc_zup_nan_cells_and_f32_digits() {
        let mut p = Array3::<f32>::from_elem((3, 2, 3), f32::NAN);
        for f in 0..3 {
            for j in 0..2 {
                for a in 0..3 {
                    p[[f, j, a]] = 0.1 * (f + 1) as f32 + j as f32 + 10.0 * a as f32;
                }
            }
        }
        p[[1, 1, 2]] = f32::NAN; // one NaN coordinate: the whole marker is empty
        let names = vec!["Nose".to_string(), "TailBase".to_string()];
        let opts = TrcOptions {
            start_frame: 10,
            ..TrcOptions::new(30.0)
        };
        let s = trc_string("dog.trc", p.view(), &names, &opts).unwrap();
        let lines: Vec<&str> = s.lines().collect();
        assert_eq!(lines[0], "PathFileType\t4\t(X/Y/Z)\tdog.trc");
        assert_eq!(lines[2], "30\t30\t3\t2\tm\t30\t10\t13");
        assert_eq!(lines[3], "Frame#\tTime\tNose\t\t\tTailBase\t\t");
        assert_eq!(lines[4], "\t\tX1\tY1\tZ1\tX2\tY2\tZ2");
        // z up as is; f32 digits (0.1 * 1 = 0.1, not 0.10000000149011612); time (10 + f) / 30.
        assert_eq!(
            lines[5],
            "11\t0.3333333333333333\t0.1\t10.1\t20.1\t1.1\t11.1\t21.1"
        );
        assert_eq!(lines[6], "12\t0.36666666666666664\t0.2\t10.2\t20.2\t\t\t");
        assert_eq!(lines.len(), 8);
        // Read back z-up: NaN where empty, the f32 values exactly.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dog.trc");
        write_trc(&path, p.view(), &names, &opts).unwrap();
        let r = read_trc(&path, TrcAxes::ZUp).unwrap();
        for f in 0..3 {
            for j in 0..2 {
                let blank = (f, j) == (1, 1);
                for a in 0..3 {
                    let v = r.points[[f, j, a]];
                    assert!(
                        if blank {
                            v.is_nan()
                        } else {
                            v as f32 == p[[f, j, a]]
                        },
                        "{v}"
                    );
                }
            }
        }
        // Y-up columns of the same points: (X, Y, Z) = world (y, z, x).
        let y = trc_string("dog.trc", p.view(), &names, &TrcOptions::pose2sim(30.0)).unwrap();
        let row: Vec<&str> = y.lines().nth(5).unwrap().split('\t').collect();
        assert_eq!(
            row[..5],
            ["1", "0.03333333333333333", "10.1", "20.1", "0.1"]
        );
    }

    #[test]
    fn trc_of_a_track3d_as_the_pipeline_writes_it() {
        // What `pipeline::write_outputs` is to call: the track's f32 points, the skeleton's names.
        let skeleton = ipet_core::Skeleton::dog();
        let mut t = crate::Track3d::empty(4, skeleton.len(), 2);
        t.points[[2, 7, 0]] = 1.5;
        t.points[[2, 7, 1]] = -0.25;
        t.points[[2, 7, 2]] = 0.5;
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("triangulated/dog.npz");
        let trc = TrcOptions::pose2sim(30.0);
        write_trc(
            &out.with_extension("trc"),
            t.points.view(),
            &skeleton.joints,
            &trc,
        )
        .unwrap();
        let r = read_trc(&out.with_extension("trc"), TrcAxes::Pose2SimYUp).unwrap();
        assert_eq!(r.markers, skeleton.joints);
        assert_eq!(r.points.dim(), (4, 20, 3));
        assert_eq!(
            r.points.slice(ndarray::s![2, 7, ..]).to_vec(),
            vec![1.5, -0.25, 0.5]
        );
        assert_eq!(r.points.iter().filter(|v| v.is_finite()).count(), 3);
    }

    #[test]
    fn trc_errors_say_what_to_fix() {
        let p = Array3::<f64>::zeros((2, 2, 3));
        let two = vec!["a".to_string(), "b".to_string()];
        let e = trc_string("x.trc", p.view(), &two[..1], &TrcOptions::new(30.0))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "TRC: 1 marker names for 2 markers; give one name per joint"
        );
        let tab = vec!["a".to_string(), "b\tc".to_string()];
        let e = trc_string("x.trc", p.view(), &tab, &TrcOptions::new(30.0))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("holds a tab or line break; rename the joint"),
            "{e}"
        );
        let e = trc_string("x.trc", p.view(), &two, &TrcOptions::new(0.0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("frame rate 0 is not a positive number"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.trc");
        std::fs::write(&bad, "hello\n1\n2\n3\n4\n").unwrap();
        let e = read_trc(&bad, TrcAxes::ZUp).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: line 1: does not start with `PathFileType`; is this a TRC file?",
                bad.display()
            )
        );
        let good = trc_string("x.trc", p.view(), &two, &TrcOptions::new(30.0)).unwrap();
        std::fs::write(
            &bad,
            good.replacen("\t0.0\t0.0\t0.0\n", "\t0.0\tzero\t0.0\n", 1),
        )
        .unwrap();
        let e = read_trc(&bad, TrcAxes::ZUp).unwrap_err().to_string();
        assert!(
            e.ends_with("line 6: marker `b` column Y: `zero` is not a number"),
            "{e}"
        );
    }
}
