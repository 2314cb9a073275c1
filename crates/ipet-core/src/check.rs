//! `ipet check`: validate a session folder against the layout of `docs/FORMATS.md`.
//!
//! Reads everything a later stage will read. Every problem is an error that names the file,
//! the field or array, and what to do; [`check_session_all`] goes on after a problem and
//! returns them all (one per camera file, audio, ...), [`check_session`] the first.

use crate::calibration::Calibration;
use crate::error::{CoreError, Result};
use crate::npz::NpzIn;
use crate::session::{SessionInfo, SessionPaths, KEYPOINTS2D_KEYS};
use std::path::Path;

/// Detection coverage of one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCheck {
    pub name: String,
    /// Fraction of (frame, keypoint) entries detected, per group (dog, body, hands).
    pub detected: [f64; 3],
    /// A mask file is present and valid.
    pub mask: bool,
}

/// Result of checking a session.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionCheck {
    pub info: SessionInfo,
    pub cameras: Vec<CameraCheck>,
    /// Audio duration (s) when `audio.wav` exists.
    pub audio_seconds: Option<f64>,
}

/// Validate one session folder: the first problem of [`check_session_all`].
pub fn check_session(dir: &Path) -> Result<SessionCheck> {
    check_session_all(dir).map_err(|mut e| e.swap_remove(0))
}

/// Validate one session folder and return every problem found (at least one on `Err`): a
/// missing or unreadable session.toml / calibration.toml stops the check; after that each
/// camera's files and the audio are checked whatever the others hold.
pub fn check_session_all(dir: &Path) -> std::result::Result<SessionCheck, Vec<CoreError>> {
    let (info, paths, calib) = session_files(dir).map_err(|e| vec![e])?;
    let st = paths.session_toml();
    let mut problems = Vec::new();
    for (i, name) in info.cameras.iter().enumerate() {
        if calib.index_of(name).is_none() {
            problems.push(CoreError::field(
                &st,
                format!("cameras[{i}]"),
                format!(
                    "camera `{name}` is not in calibration.toml (it has: {})",
                    calib.names().join(", ")
                ),
            ));
        }
    }
    let kp_dir = dir.join("keypoints2d");
    if let Ok(rd) = std::fs::read_dir(&kp_dir) {
        let mut names: Vec<_> = rd.flatten().map(|e| e.path()).collect();
        names.sort();
        for p in names {
            if p.extension().and_then(|e| e.to_str()) != Some("npz") {
                continue;
            }
            let stem = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            if !info.cameras.contains(&stem) {
                problems.push(CoreError::Invalid(format!(
                    "{}: unknown camera `{stem}`: session.toml lists {}; rename the file or add the camera",
                    p.display(),
                    info.cameras.join(", ")
                )));
            }
        }
    }
    let mut cameras = Vec::new();
    for name in &info.cameras {
        match check_camera(&paths, &info, name) {
            Ok(c) => cameras.push(c),
            Err(e) => problems.push(e),
        }
    }
    let audio_seconds = match check_audio(dir, &info, &st) {
        Ok(a) => a,
        Err(e) => {
            problems.push(e);
            None
        }
    };
    if !problems.is_empty() {
        return Err(problems);
    }
    Ok(SessionCheck {
        info,
        cameras,
        audio_seconds,
    })
}

/// session.toml and calibration.toml of a session folder (the errors that stop a check).
fn session_files(dir: &Path) -> Result<(SessionInfo, SessionPaths, Calibration)> {
    let paths = SessionPaths::new(dir);
    let st = paths.session_toml();
    if !st.exists() {
        if dir.is_file() {
            let parent = dir
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            return Err(CoreError::Invalid(format!(
                "{}: is a file, not a session folder; pass the folder that holds session.toml (`ipet check {}`)",
                dir.display(),
                parent.display()
            )));
        }
        if dir.join("sessions").is_dir() {
            // a dataset folder whose dataset.toml is missing: an interrupted `ipet synth`
            // writes it last, so its sessions are not all there
            return Err(CoreError::Invalid(format!(
                "{}: not found; {} holds sessions/ but no dataset.toml, so it is not a complete dataset (an interrupted `ipet synth`? run it again); check one session with `ipet check {}/sessions/<id>`",
                dir.join("dataset.toml").display(),
                dir.display(),
                dir.display()
            )));
        }
        return Err(CoreError::Invalid(format!(
            "{}: not found; is {} a session folder (sessions/<id>/)?",
            st.display(),
            dir.display()
        )));
    }
    let info = SessionInfo::read(&st)?;
    let calib = Calibration::read(&paths.calibration())?;
    Ok((info, paths, calib))
}

/// One camera's 2D keypoints (shape, finite x/y, scores in [0, 1]) and its mask.
fn check_camera(paths: &SessionPaths, info: &SessionInfo, name: &str) -> Result<CameraCheck> {
    {
        let p = paths.keypoints2d(name);
        if !p.exists() {
            return Err(CoreError::Invalid(format!(
                "{}: missing: every camera in session.toml needs its 2D keypoints file",
                p.display()
            )));
        }
        let mut z = NpzIn::open(&p)?;
        let mut detected = [0.0; 3];
        let present = z.keys()?;
        if !KEYPOINTS2D_KEYS
            .iter()
            .any(|(k, _)| present.iter().any(|p| p == k))
        {
            return Err(CoreError::array(
                &p,
                "dog",
                format!(
                    "none of `dog`, `body`, `hands` found (keys present: {})",
                    present.join(", ")
                ),
            ));
        }
        for (g, (key, j)) in KEYPOINTS2D_KEYS.iter().enumerate() {
            if !present.iter().any(|p| p == key) {
                detected[g] = f64::NAN;
                continue;
            }
            let a = z.f32(key, &[Some(info.frames), Some(*j), Some(3)])?;
            let mut n = 0usize;
            for (fi, row) in a.outer_iter().enumerate() {
                for (ji, kp) in row.outer_iter().enumerate() {
                    let (x, y, s) = (kp[0], kp[1], kp[2]);
                    if x.is_nan() != y.is_nan() || x.is_infinite() || y.is_infinite() {
                        return Err(CoreError::array(
                            &p,
                            *key,
                            format!("frame {fi} joint {ji}: x/y must both be finite or both NaN"),
                        ));
                    }
                    if !(0.0..=1.0).contains(&s) {
                        return Err(CoreError::array(
                            &p,
                            *key,
                            format!("frame {fi} joint {ji}: score {s} outside [0, 1]"),
                        ));
                    }
                    if !x.is_nan() {
                        n += 1;
                    }
                }
            }
            detected[g] = n as f64 / (info.frames * j).max(1) as f64;
        }
        let mp = paths.mask(name);
        let mask = if mp.exists() {
            let shape =
                crate::mask_npz::for_each_mask_frame::<CoreError>(&mp, |_| Ok((0, 0)), |_, _| {})?;
            NpzIn::open(&mp)?.read::<i32>("scale", &[Some(1)])?;
            if shape[0] != info.frames {
                return Err(CoreError::array(
                    &mp,
                    "mask",
                    format!(
                        "has {} frames, the session {}; write one mask frame per session frame",
                        shape[0], info.frames
                    ),
                ));
            }
            true
        } else {
            false
        };
        Ok(CameraCheck {
            name: name.to_string(),
            detected,
            mask,
        })
    }
}

/// The audio file: present when session.toml names one, its rate, and long enough.
fn check_audio(dir: &Path, info: &SessionInfo, st: &Path) -> Result<Option<f64>> {
    let st = st.to_path_buf();
    let audio_seconds = match &info.audio {
        Some(audio) if dir.join(&audio.file).exists() => {
            let ap = dir.join(&audio.file);
            let spec = crate::audio::wav_info(&ap)?;
            if spec.sample_rate != audio.sample_rate {
                return Err(CoreError::field(
                    &st,
                    "audio.sample_rate",
                    format!(
                        "{} Hz but {} is {} Hz",
                        audio.sample_rate,
                        ap.display(),
                        spec.sample_rate
                    ),
                ));
            }
            let session_s = info.frames as f64 / info.fps;
            // the audio must cover the session (within one video frame): the audio features of
            // `ipet generate` and the clap alignment read it all along
            if spec.seconds() + 1.0 / info.fps < session_s {
                return Err(CoreError::field(
                    &st,
                    "audio.file",
                    format!(
                        "{} holds {:.2} s of audio but the session is {:.2} s ({} frames at {} fps); record or pad the audio to the session's length",
                        ap.display(),
                        spec.seconds(),
                        session_s,
                        info.frames,
                        info.fps
                    ),
                ));
            }
            Some(spec.seconds())
        }
        Some(audio) => {
            return Err(CoreError::field(
                &st,
                "audio.file",
                format!(
                    "{} does not exist; remove the [audio] table or add the file",
                    dir.join(&audio.file).display()
                ),
            ))
        }
        None => None,
    };
    Ok(audio_seconds)
}
