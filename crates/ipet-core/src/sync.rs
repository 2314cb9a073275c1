//! `sync.toml`, the manifest written by `ipet sync` at `<session>/sync.toml`.
//!
//! It says, per camera recording, how many frames to drop at the start (`trim_in`) so that
//! frame 0 of every camera is the same instant, and how many frames follow (`frames`, the
//! common overlap); and where the overlap starts in the egocentric (glasses) recording.
//! `ipet triangulate` and `ipet resample` index frames with it; they do not depend on the
//! crate that computes it (`capture-sync`).

use crate::error::{CoreError, Result};
use crate::fsutil;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// Current manifest version.
pub const SYNC_VERSION: u32 = 1;

/// An exact frame rate `num / den` frames per second (e.g. 30000/1001 for "29.97").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rational {
    /// Numerator (frames).
    pub num: u64,
    /// Denominator (seconds); never 0 for a value built by [`Rational::new`] or parsed.
    pub den: u64,
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

impl Rational {
    /// `num / den` in lowest terms; `None` when either is 0.
    pub fn new(num: u64, den: u64) -> Option<Self> {
        if num == 0 || den == 0 {
            return None;
        }
        let g = gcd(num, den);
        Some(Self {
            num: num / g,
            den: den / g,
        })
    }

    /// Parse `"30000/1001"`, `"60"` or `"60/1"`; `None` for anything else or a zero.
    pub fn parse(s: &str) -> Option<Self> {
        let s = s.trim();
        match s.split_once('/') {
            Some((n, d)) => Self::new(n.trim().parse().ok()?, d.trim().parse().ok()?),
            None => Self::new(s.parse().ok()?, 1),
        }
    }

    /// The value as a float (frames per second).
    pub fn as_f64(self) -> f64 {
        self.num as f64 / self.den as f64
    }

    /// The nominal integer rate a timecode counts in: 30 for 30000/1001, 60 for 60000/1001.
    pub fn nominal(self) -> u64 {
        (self.num as f64 / self.den as f64).round().max(1.0) as u64
    }
}

impl fmt::Display for Rational {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.num, self.den)
    }
}

/// One camera recording in `sync.toml` (`[[camera]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraSync {
    /// Camera name (the file stem, e.g. `cam01`); unique in the manifest.
    pub name: String,
    /// The recording, relative to the session folder when inside it.
    pub file: String,
    /// Exact frame rate as a rational string, e.g. `"30000/1001"` (frames/s).
    pub fps: String,
    /// The same rate as a float (frames/s), for readers that do not parse rationals.
    pub fps_float: f64,
    /// Start timecode of the recording `HH:MM:SS:FF` (`;` before FF = drop-frame).
    pub start_timecode: String,
    /// Where the timecode came from: `tmcd`, `stream`, `format` or `creation_time`.
    pub timecode_source: String,
    /// Start of the recording on the shared timecode clock (s since 00:00:00:00).
    pub start_seconds: f64,
    /// Frames in the recording before trimming.
    pub total_frames: u64,
    /// Frames to drop at the start so that frame 0 of every camera is the same instant.
    pub trim_in: u64,
    /// Frames kept after `trim_in` (the common overlap in this camera's frames).
    pub frames: u64,
    /// Start of the kept frames minus the overlap start (s); 0 unless frame rates are mixed
    /// (then within half a frame).
    #[serde(default)]
    pub residual: f64,
}

impl CameraSync {
    /// The exact frame rate; error naming `path` when `fps` is not a rational.
    pub fn rate(&self, path: &Path) -> Result<Rational> {
        Rational::parse(&self.fps).ok_or_else(|| {
            CoreError::field(
                path,
                format!("camera `{}`.fps", self.name),
                format!(
                    "`{}` is not a frame rate; write it as \"30000/1001\" or \"60\"",
                    self.fps
                ),
            )
        })
    }
}

/// The common overlap of all cameras (`[overlap]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Overlap {
    /// Camera whose frame grid defines `frames` (the latest-starting one unless chosen).
    pub reference: String,
    /// Start on the shared timecode clock (s) = the latest camera start.
    pub start: f64,
    /// Start as a timecode at the reference camera's rate.
    pub start_timecode: String,
    /// Length (s).
    pub duration: f64,
    /// Length in frames of the reference camera.
    pub frames: u64,
    /// True when the cameras do not all run at the same rate.
    #[serde(default)]
    pub mixed_fps: bool,
}

/// The egocentric stream (`[ego]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgoSync {
    /// The glasses recording.
    pub file: String,
    /// Time in the glasses recording (s) of the overlap start (frame 0 of every camera).
    pub offset: f64,
    /// Peak-to-sidelobe ratio of the GCC-PHAT peak (dimensionless; higher = surer).
    pub confidence: f64,
    /// `clap+gcc-phat` (clap onset, then GCC-PHAT in a window) or `gcc-phat` (whole track).
    pub method: String,
    /// Camera whose audio track the glasses audio was aligned to.
    pub reference: String,
    /// Time of the detected clap in the glasses recording (s), when `method` uses a clap.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clap: Option<f64>,
}

/// The whole manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SyncManifest {
    /// Layout version ([`SYNC_VERSION`]).
    pub version: u32,
    /// Target frame rate for `ipet sync --apply` / `ipet resample` (frames/s), if chosen.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_fps: Option<f64>,
    /// Cameras in name order.
    #[serde(rename = "camera")]
    pub cameras: Vec<CameraSync>,
    /// The common overlap.
    pub overlap: Overlap,
    /// The glasses stream, when one was aligned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ego: Option<EgoSync>,
}

impl SyncManifest {
    /// Read and validate a `sync.toml`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = fsutil::read_string(path)?;
        let m: Self = toml::from_str(&text).map_err(|e| CoreError::Toml {
            path: path.into(),
            message: e.message().replace('\n', " "),
        })?;
        m.validate(path)?;
        Ok(m)
    }

    /// Write atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let body = toml::to_string(self).map_err(|e| {
            CoreError::Invalid(format!("{}: cannot serialise: {e}", path.display()))
        })?;
        let text = format!(
            "# ipet sync manifest (docs/FORMATS.md). Frame 0 of every camera = the same instant:\n\
             # drop `trim_in` frames, keep `frames`. [ego] offset: overlap start in the glasses recording (s).\n{body}"
        );
        fsutil::write_string_atomic(path, &text)
    }

    /// The camera called `name`.
    pub fn camera(&self, name: &str) -> Option<&CameraSync> {
        self.cameras.iter().find(|c| c.name == name)
    }

    fn validate(&self, path: &Path) -> Result<()> {
        if self.version != SYNC_VERSION {
            return Err(CoreError::field(
                path,
                "version",
                format!(
                    "is {}, this ipet reads version {SYNC_VERSION}; re-run `ipet sync`",
                    self.version
                ),
            ));
        }
        if self.cameras.is_empty() {
            return Err(CoreError::field(path, "camera", "lists no camera"));
        }
        for (i, c) in self.cameras.iter().enumerate() {
            c.rate(path)?;
            if self.cameras[..i].iter().any(|d| d.name == c.name) {
                return Err(CoreError::field(
                    path,
                    format!("camera[{i}].name"),
                    format!("`{}` appears twice; camera names must be unique", c.name),
                ));
            }
            if c.trim_in + c.frames > c.total_frames {
                return Err(CoreError::field(
                    path,
                    format!("camera `{}`", c.name),
                    format!(
                        "trim_in {} + frames {} exceeds total_frames {}",
                        c.trim_in, c.frames, c.total_frames
                    ),
                ));
            }
        }
        if let Some(e) = &self.ego {
            if !e.offset.is_finite() {
                return Err(CoreError::field(
                    path,
                    "ego.offset",
                    "is not a finite number",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn rational_parse_and_reduce() {
        let r = Rational::parse("90000/3003").unwrap();
        assert_eq!((r.num, r.den), (30000, 1001));
        assert_eq!(r.to_string(), "30000/1001");
        assert_eq!(r.nominal(), 30);
        assert_eq!(
            Rational::parse("60").unwrap(),
            Rational::new(60, 1).unwrap()
        );
        assert!(Rational::parse("0/0").is_none());
        assert!(Rational::parse("30/0").is_none());
        assert!(Rational::parse("abc").is_none());
        assert!((Rational::parse("60000/1001").unwrap().as_f64() - 59.94006).abs() < 1e-5);
    }

    fn manifest() -> SyncManifest {
        SyncManifest {
            version: 1,
            output_fps: Some(30.0),
            cameras: vec![CameraSync {
                name: "cam01".into(),
                file: "videos/cam01.mp4".into(),
                fps: "30000/1001".into(),
                fps_float: 30000.0 / 1001.0,
                start_timecode: "19:26:48:04".into(),
                timecode_source: "tmcd".into(),
                start_seconds: 70079.9,
                total_frames: 362,
                trim_in: 2,
                frames: 300,
                residual: 0.0,
            }],
            overlap: Overlap {
                reference: "cam01".into(),
                start: 70080.0,
                start_timecode: "19:26:48:06".into(),
                duration: 10.01,
                frames: 300,
                mixed_fps: false,
            },
            ego: Some(EgoSync {
                file: "videos/glasses.mp4".into(),
                offset: 1.234567,
                confidence: 42.0,
                method: "clap+gcc-phat".into(),
                reference: "cam01".into(),
                clap: Some(2.0),
            }),
        }
    }

    #[test]
    fn manifest_round_trip_and_validation() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sync.toml");
        let m = manifest();
        m.write(&p).unwrap();
        let back = SyncManifest::read(&p).unwrap();
        assert_eq!(back, m);
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(
            text.contains("[[camera]]") && text.contains("[overlap]") && text.contains("[ego]")
        );

        let mut bad = m.clone();
        bad.cameras[0].trim_in = 100;
        bad.write(&p).unwrap();
        let e = SyncManifest::read(&p).unwrap_err().to_string();
        assert!(
            e.contains("sync.toml") && e.contains("exceeds total_frames"),
            "{e}"
        );

        let mut bad = m.clone();
        bad.cameras[0].fps = "fast".into();
        bad.write(&p).unwrap();
        let e = SyncManifest::read(&p).unwrap_err().to_string();
        assert!(e.contains("not a frame rate"), "{e}");

        let mut bad = m;
        bad.cameras.push(bad.cameras[0].clone());
        bad.write(&p).unwrap();
        let e = SyncManifest::read(&p).unwrap_err().to_string();
        assert!(e.contains("appears twice"), "{e}");
    }
}
