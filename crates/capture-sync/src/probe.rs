//! Reading a recording's frame rate, frame count, start timecode and audio track with
//! `ffprobe -print_format json -show_streams -show_format`.
//!
//! Timecode, in order of preference: the `tmcd` data track's `timecode` tag (GoPro, most
//! cameras and `ffmpeg -timecode`), any other stream's `timecode` tag, the container's
//! `timecode` tag, and as a labelled fallback the `creation_time` tag (whole seconds, often
//! the end of the recording: a warning is attached). The frame rate is the video stream's
//! rational rate (its timescale over the frame duration, `r_frame_rate`), never the `tmcd`
//! frame-count byte (GoPros store 29 there while recording at 30000/1001; ffmpeg ticket 5978).

use crate::error::{Result, SyncError};
use crate::timecode::Timecode;
use ipet_core::sync::Rational;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// What `ffprobe` tells about one recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeInfo {
    /// The file.
    pub path: PathBuf,
    /// Exact video frame rate (frames/s).
    pub fps: Rational,
    /// Start timecode.
    pub timecode: Timecode,
    /// `tmcd`, `stream`, `format` or `creation_time`.
    pub timecode_source: &'static str,
    /// Video frames (the container's count; from the duration when it has none).
    pub frames: u64,
    /// Video duration (s).
    pub duration: f64,
    /// Video frame size (pixels).
    pub size: (u32, u32),
    /// Presentation time of the first video frame (s).
    pub video_start: f64,
    /// Audio track, if any: sample rate (Hz) and presentation time of its first sample (s).
    pub audio: Option<(u32, f64)>,
    /// Things the user should know (fallback timecode source, rate disagreement).
    pub warnings: Vec<String>,
}

impl ProbeInfo {
    /// Start of the recording on the timecode clock (s).
    pub fn start_seconds(&self) -> f64 {
        self.timecode.seconds_at(self.fps).unwrap_or(f64::NAN)
    }
}

/// Run `ffprobe` on `path` and return its JSON.
pub fn ffprobe_json(path: &Path) -> Result<Value> {
    if !path.is_file() {
        return Err(SyncError::input(
            path,
            "no such file; check the path (sync reads camera videos such as cam01.mp4)",
        ));
    }
    let out = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-print_format",
            "json",
            "-show_streams",
            "-show_format",
        ])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                SyncError::ToolMissing { tool: "ffprobe" }
            } else {
                SyncError::Tool {
                    path: path.into(),
                    tool: "ffprobe",
                    message: format!("{e}; check that ffprobe runs"),
                }
            }
        })?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stderr
        .lines()
        .map(str::trim)
        .rfind(|l| !l.is_empty())
        .unwrap_or("no message")
        .to_string();
    if !out.status.success() {
        return Err(SyncError::Tool {
            path: path.into(),
            tool: "ffprobe",
            message: format!(
                "{last}; the file is unreadable or truncated (re-copy it from the camera)"
            ),
        });
    }
    serde_json::from_slice(&out.stdout).map_err(|e| SyncError::Tool {
        path: path.into(),
        tool: "ffprobe",
        message: format!("unexpected output ({e}); check the ffprobe version"),
    })
}

/// Probe a recording.
pub fn probe(path: &Path) -> Result<ProbeInfo> {
    let json = ffprobe_json(path)?;
    parse_probe(path, &json)
}

fn tag<'a>(v: &'a Value, key: &str) -> Option<&'a str> {
    v.get("tags")?.as_object()?.iter().find_map(|(k, x)| {
        if k.eq_ignore_ascii_case(key) {
            x.as_str()
        } else {
            None
        }
    })
}

fn num_field(v: &Value, key: &str) -> Option<f64> {
    match v.get(key)? {
        Value::String(s) => s.trim().parse().ok(),
        Value::Number(n) => n.as_f64(),
        _ => None,
    }
}

/// Timecode of an ISO-8601 `creation_time` (`2017-04-17T19:27:57.000000Z`) at `fps`.
fn timecode_from_creation(s: &str, fps: Rational) -> Option<Timecode> {
    let (_, time) = s.split_once('T')?;
    let time = time.trim_end_matches('Z');
    let time = time.split(['+', '-']).next()?;
    let mut it = time.split(':');
    let h: u32 = it.next()?.parse().ok()?;
    let m: u32 = it.next()?.parse().ok()?;
    let sec: f64 = it.next()?.parse().ok()?;
    if h > 23 || m > 59 || !(0.0..60.0).contains(&sec) {
        return None;
    }
    let whole = sec.floor();
    let ff = ((sec - whole) * fps.nominal() as f64).floor() as u32;
    Some(Timecode {
        hours: h,
        minutes: m,
        seconds: whole as u32,
        frames: ff.min(fps.nominal() as u32 - 1),
        drop_frame: false,
    })
}

/// Interpret ffprobe's JSON for `path` (see the module documentation).
pub fn parse_probe(path: &Path, json: &Value) -> Result<ProbeInfo> {
    let empty = Vec::new();
    let streams = json
        .get("streams")
        .and_then(Value::as_array)
        .unwrap_or(&empty);
    let kind = |s: &Value| {
        s.get("codec_type")
            .and_then(Value::as_str)
            .unwrap_or("")
            .to_string()
    };
    let video = streams
        .iter()
        .find(|s| {
            kind(s) == "video"
                && s.get("disposition")
                    .and_then(|d| d.get("attached_pic"))
                    .and_then(Value::as_i64)
                    != Some(1)
        })
        .ok_or_else(|| {
            SyncError::input(
                path,
                "has no video stream; pass camera recordings (MP4/MOV)",
            )
        })?;
    let mut warnings = Vec::new();
    let rate_of = |key: &str| {
        video
            .get(key)
            .and_then(Value::as_str)
            .and_then(Rational::parse)
    };
    let fps = match (rate_of("r_frame_rate"), rate_of("avg_frame_rate")) {
        (Some(r), Some(a)) if (r.as_f64() - a.as_f64()).abs() > 0.01 * a.as_f64() => {
            warnings.push(format!(
                "{}: r_frame_rate {r} and avg_frame_rate {a} disagree (variable frame rate?); using {a}",
                path.display()
            ));
            a
        }
        (Some(r), _) => r,
        (None, Some(a)) => a,
        (None, None) => {
            return Err(SyncError::input(
                path,
                "the video stream has no frame rate (r_frame_rate/avg_frame_rate); the file may be truncated",
            ))
        }
    };
    let tc_of = |s: &str| Timecode::parse(s);
    let tmcd = streams
        .iter()
        .filter(|s| s.get("codec_tag_string").and_then(Value::as_str) == Some("tmcd"))
        .find_map(|s| tag(s, "timecode"));
    let stream_tc = streams.iter().find_map(|s| tag(s, "timecode"));
    let format = json.get("format").unwrap_or(&Value::Null);
    let format_tc = tag(format, "timecode");
    let (tc_text, source) = if let Some(t) = tmcd {
        (t.to_string(), "tmcd")
    } else if let Some(t) = stream_tc {
        (t.to_string(), "stream")
    } else if let Some(t) = format_tc {
        (t.to_string(), "format")
    } else if let Some(c) = tag(format, "creation_time").or_else(|| tag(video, "creation_time")) {
        let tc = timecode_from_creation(c, fps).ok_or_else(|| {
            SyncError::input(
                path,
                format!("no timecode and creation_time `{c}` is not an ISO time; align it by audio with `ipet sync --audio-align REFERENCE FILE`"),
            )
        })?;
        warnings.push(format!(
            "{}: no timecode track; using creation_time {c} (whole seconds, may mark the end of the recording): check the result or use --audio-align",
            path.display()
        ));
        (tc.to_string(), "creation_time")
    } else {
        return Err(SyncError::input(
            path,
            "has no timecode (no tmcd track, no timecode or creation_time tag); align it by audio with `ipet sync --audio-align REFERENCE FILE`",
        ));
    };
    let timecode = tc_of(&tc_text).ok_or_else(|| {
        SyncError::input(path, format!("timecode `{tc_text}` ({source}) is not HH:MM:SS:FF; fix the tag or use --audio-align"))
    })?;
    if timecode.frame_number(fps).is_none() {
        return Err(SyncError::input(
            path,
            format!("timecode `{tc_text}` names a frame that does not exist at {fps} fps; fix the tag or use --audio-align"),
        ));
    }
    if timecode.drop_frame && fps.den != 1001 {
        warnings.push(format!(
            "{}: drop-frame timecode `{tc_text}` at {fps} fps (drop-frame is defined for 30000/1001 and 60000/1001)",
            path.display()
        ));
    }
    let duration = num_field(video, "duration")
        .or_else(|| num_field(format, "duration"))
        .unwrap_or(f64::NAN);
    let frames = match video
        .get("nb_frames")
        .and_then(Value::as_str)
        .and_then(|s| s.parse::<u64>().ok())
    {
        Some(n) if n > 0 => n,
        _ if duration.is_finite() && duration > 0.0 => (duration * fps.as_f64()).round() as u64,
        _ => {
            return Err(SyncError::input(
                path,
                "has no frame count and no duration; the file may be truncated (re-copy it)",
            ))
        }
    };
    let size = (
        video.get("width").and_then(Value::as_u64).unwrap_or(0) as u32,
        video.get("height").and_then(Value::as_u64).unwrap_or(0) as u32,
    );
    let video_start = num_field(video, "start_time").unwrap_or(0.0);
    let audio = streams.iter().find(|s| kind(s) == "audio").and_then(|a| {
        let sr = num_field(a, "sample_rate")? as u32;
        Some((sr, num_field(a, "start_time").unwrap_or(0.0)))
    });
    Ok(ProbeInfo {
        path: path.into(),
        fps,
        timecode,
        timecode_source: source,
        frames,
        duration,
        size,
        video_start,
        audio,
        warnings,
    })
}
