//! The session layout every ipet command reads (see `docs/FORMATS.md`).
//!
//! ```text
//! <dataset>/dataset.toml
//! <dataset>/sessions/<id>/session.toml
//! <dataset>/sessions/<id>/calibration.toml
//! <dataset>/sessions/<id>/keypoints2d/<camera>.npz
//! <dataset>/sessions/<id>/masks/<camera>.npz        (or masks/<camera>/<frame>.png)
//! <dataset>/sessions/<id>/audio.wav
//! <dataset>/sessions/<id>/videos/<camera>.mp4        (optional)
//! <dataset>/sessions/<id>/sync.toml                  (ipet sync)
//! <dataset>/sessions/<id>/triangulated/<skeleton>.npz (ipet triangulate)
//! <dataset>/sessions/<id>/fit/<skeleton>.npz         (ipet fit)
//! <dataset>/sessions/<id>/generated/<method>.npz     (ipet generate)
//! <dataset>/sessions/<id>/gt/{dog,human,observations}.npz, gt/sync.toml (synthetic only)
//! ```
//!
//! [`SessionPaths`] is the one owner of these names; [`gt_source`] says which ground-truth
//! file and array belong to which skeleton.

use crate::error::{CoreError, Result};
use crate::fsutil;
use crate::skeleton::one_line;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Interaction categories of the paper's §3.2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Category {
    Petting,
    Commanding,
    Calling,
    FreeForm,
}

impl Category {
    /// All categories in the paper's order.
    pub const ALL: [Category; 4] = [
        Category::Petting,
        Category::Commanding,
        Category::Calling,
        Category::FreeForm,
    ];
    /// Name as written in TOML.
    pub fn as_str(self) -> &'static str {
        match self {
            Category::Petting => "petting",
            Category::Commanding => "commanding",
            Category::Calling => "calling",
            Category::FreeForm => "free-form",
        }
    }
}

/// How a command was given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Modality {
    /// Spoken only; no hand signal.
    Voice,
    /// Hand signal only; silent.
    Gesture,
    /// Spoken and signalled.
    Both,
}

/// One command of a session, with the word's boundaries in the audio.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Command word (`sit`, `stay`, `shake`, `turn`, `down`, `jump`, `come`, `fetch`, ...).
    pub word: String,
    /// Start of the spoken word or, for gesture-only commands, of the hand signal (s).
    pub start: f64,
    /// End of the spoken word or of the hand signal (s).
    pub end: f64,
    /// How it was given.
    pub modality: Modality,
    /// Whether the dog complied (ground truth of the behaviour model).
    #[serde(default = "yes")]
    pub complied: bool,
}

fn yes() -> bool {
    true
}

/// The glasses audio track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AudioInfo {
    /// File name relative to the session folder.
    pub file: String,
    /// Samples per second.
    pub sample_rate: u32,
}

/// `session.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionInfo {
    /// Session id (folder name).
    pub id: String,
    /// Dog id (see `dataset.toml`).
    pub dog: String,
    /// Human id.
    pub human: String,
    /// Interaction category (absent for imported real data without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub category: Option<Category>,
    /// Frames per second of every per-frame array.
    pub fps: f64,
    /// Number of frames.
    pub frames: usize,
    /// Camera names, in calibration order.
    pub cameras: Vec<String>,
    /// English caption of the verbal actions.
    pub caption: String,
    /// Audio track (absent when the session has no audio).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub audio: Option<AudioInfo>,
    /// Commands in time order.
    #[serde(default)]
    pub commands: Vec<Command>,
}

/// A dog of the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DogInfo {
    pub id: String,
    pub name: String,
    pub breed: String,
    pub puppy: bool,
    /// Probability of complying with a perceived command.
    pub compliance: f64,
    /// Withers height standing (m).
    pub withers_height: f64,
}

/// A human participant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HumanInfo {
    pub id: String,
    /// `trainer` or `volunteer`.
    pub role: String,
    /// Standing height (m).
    pub height: f64,
    /// Voice fundamental frequency (Hz).
    pub voice_f0: f64,
}

/// One row of the dataset's session index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionEntry {
    pub id: String,
    pub dog: String,
    pub human: String,
    pub category: Category,
    /// `train` or `val`.
    pub split: String,
}

/// `dataset.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// Dataset name.
    pub name: String,
    /// Layout version (1).
    pub version: u32,
    /// Generator seed when synthetic.
    #[serde(default)]
    pub seed: Option<u64>,
    pub dogs: Vec<DogInfo>,
    pub humans: Vec<HumanInfo>,
    pub sessions: Vec<SessionEntry>,
}

fn read_toml<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = fsutil::read_string(path)?;
    toml::from_str(&text).map_err(|e| {
        let msg = one_line(e.message());
        match e.span() {
            Some(span) => {
                let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
                CoreError::Toml {
                    path: path.into(),
                    message: format!("line {line}: {msg}"),
                }
            }
            None => CoreError::Toml {
                path: path.into(),
                message: msg,
            },
        }
    })
}

fn write_toml<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let text = toml::to_string(v)
        .map_err(|e| CoreError::Invalid(format!("{}: cannot serialise: {e}", path.display())))?;
    fsutil::write_string_atomic(path, &text)
}

impl SessionInfo {
    /// Read and validate `session.toml`.
    pub fn read(path: &Path) -> Result<Self> {
        let s: Self = read_toml(path)?;
        s.validate(path)?;
        Ok(s)
    }

    /// Write atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_toml(path, self)
    }

    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        self.frames as f64 / self.fps
    }

    fn validate(&self, path: &Path) -> Result<()> {
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(CoreError::field(path, "fps", "must be a positive number"));
        }
        if self.cameras.is_empty() {
            return Err(CoreError::field(path, "cameras", "lists no camera"));
        }
        for (i, c) in self.commands.iter().enumerate() {
            if !(c.start.is_finite() && c.end.is_finite() && c.start <= c.end && c.start >= 0.0) {
                return Err(CoreError::field(
                    path,
                    format!("commands[{i}]"),
                    format!(
                        "start {} / end {} must satisfy 0 <= start <= end",
                        c.start, c.end
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl DatasetInfo {
    /// Read `dataset.toml`.
    pub fn read(path: &Path) -> Result<Self> {
        read_toml(path)
    }

    /// Write atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_toml(path, self)
    }
}

/// Paths inside one session folder: the one place that knows the layout of
/// `docs/FORMATS.md` (every stage reads and writes through it).
#[derive(Debug, Clone)]
pub struct SessionPaths {
    pub root: PathBuf,
}

impl SessionPaths {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }
    /// `session.toml`.
    pub fn session_toml(&self) -> PathBuf {
        self.root.join("session.toml")
    }
    /// `calibration.toml` (anipose format).
    pub fn calibration(&self) -> PathBuf {
        self.root.join("calibration.toml")
    }
    /// `sync.toml`, written by `ipet sync`.
    pub fn sync_toml(&self) -> PathBuf {
        self.root.join("sync.toml")
    }
    /// `keypoints2d/<camera>.npz`.
    pub fn keypoints2d(&self, camera: &str) -> PathBuf {
        self.root.join("keypoints2d").join(format!("{camera}.npz"))
    }
    /// `masks/<camera>.npz` (all frames in one array).
    pub fn mask(&self, camera: &str) -> PathBuf {
        self.root.join("masks").join(format!("{camera}.npz"))
    }
    /// `masks/<camera>/`: one binary PNG per frame (real recordings; see [`crate::mask_png`]).
    pub fn mask_png_dir(&self, camera: &str) -> PathBuf {
        self.root.join("masks").join(camera)
    }
    /// `audio.wav`, the glasses microphone.
    pub fn audio(&self) -> PathBuf {
        self.root.join("audio.wav")
    }
    /// `videos/<camera>.mp4`.
    pub fn video(&self, camera: &str) -> PathBuf {
        self.root.join("videos").join(format!("{camera}.mp4"))
    }
    /// `gt/<name>` (synthetic sessions only).
    pub fn gt(&self, name: &str) -> PathBuf {
        self.root.join("gt").join(name)
    }
    /// The ground-truth file and array of a skeleton (see [`gt_source`]), when the skeleton
    /// has one.
    pub fn gt_of(&self, skeleton: &str) -> Option<(PathBuf, &'static str)> {
        gt_source(skeleton).map(|g| (self.gt(g.file), g.key))
    }
    /// `triangulated/`.
    pub fn triangulated_dir(&self) -> PathBuf {
        self.root.join("triangulated")
    }
    /// `triangulated/<skeleton>.npz`, written by `ipet triangulate`.
    pub fn triangulated(&self, skeleton: &str) -> PathBuf {
        self.triangulated_dir().join(format!("{skeleton}.npz"))
    }
    /// `fit/`.
    pub fn fit_dir(&self) -> PathBuf {
        self.root.join("fit")
    }
    /// `fit/<skeleton>.npz`, written by `ipet fit`.
    pub fn fit(&self, skeleton: &str) -> PathBuf {
        self.fit_dir().join(format!("{skeleton}.npz"))
    }
    /// `generated/`.
    pub fn generated_dir(&self) -> PathBuf {
        self.root.join("generated")
    }
    /// `generated/<method>.npz`, written by `ipet generate` (`ipmg`) or other methods.
    pub fn generated(&self, method: &str) -> PathBuf {
        self.generated_dir().join(format!("{method}.npz"))
    }
}

/// Where the ground truth of a built-in skeleton lives in a synthetic session's `gt/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GtSource {
    /// File name inside `gt/`.
    pub file: &'static str,
    /// Array key in that file, shape `(frames, joints, 3)` (m, world).
    pub key: &'static str,
}

/// The ground-truth file and key of a skeleton: `dog` → `dog.npz` `keypoints`, `body` →
/// `human.npz` `joints`, `hands` → `human.npz` `hands`; `None` for other skeletons.
pub fn gt_source(skeleton: &str) -> Option<GtSource> {
    let (file, key) = match skeleton {
        "dog" => ("dog.npz", "keypoints"),
        "body" => ("human.npz", "joints"),
        "hands" => ("human.npz", "hands"),
        _ => return None,
    };
    Some(GtSource { file, key })
}

/// Keys and trailing shapes of a `keypoints2d/<camera>.npz` file.
pub const KEYPOINTS2D_KEYS: [(&str, usize); 3] = [("dog", 20), ("body", 24), ("hands", 42)];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_paths_follow_the_layout() {
        let p = SessionPaths::new("/d/s1");
        assert_eq!(
            p.triangulated("dog"),
            Path::new("/d/s1/triangulated/dog.npz")
        );
        assert_eq!(p.fit("body"), Path::new("/d/s1/fit/body.npz"));
        assert_eq!(p.generated("ipmg"), Path::new("/d/s1/generated/ipmg.npz"));
        assert_eq!(p.mask_png_dir("cam01"), Path::new("/d/s1/masks/cam01"));
        assert_eq!(p.sync_toml(), Path::new("/d/s1/sync.toml"));
        assert_eq!(
            p.gt_of("body"),
            Some((PathBuf::from("/d/s1/gt/human.npz"), "joints"))
        );
        assert_eq!(
            p.gt_of("hands"),
            Some((PathBuf::from("/d/s1/gt/human.npz"), "hands"))
        );
        assert_eq!(
            p.gt_of("dog"),
            Some((PathBuf::from("/d/s1/gt/dog.npz"), "keypoints"))
        );
        assert_eq!(p.gt_of("horse"), None);
    }

    #[test]
    fn session_toml_errors_have_line_numbers() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("session.toml");
        std::fs::write(&p, "id = \"s\"\ndog = 3\n").unwrap();
        let e = SessionInfo::read(&p).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: malformed TOML: line 2", p.display())),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }
}
