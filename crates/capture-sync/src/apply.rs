//! `ipet sync --apply`: write trimmed recordings with ffmpeg.
//!
//! Frame accurate by **frame-index selection and re-encoding**: the video filter
//! `select=between(n, trim_in, trim_in + frames − 1)` keeps exactly the manifest's frames
//! (counted after decoding, so no keyframe or timestamp rounding is involved), then
//! `setpts=PTS-STARTPTS`; H.264 (`libx264 -preset veryfast -crf 18`) and AAC. The audio is cut
//! at the same instants with `atrim`. With an output rate (`--fps 30`) an `fps` filter follows
//! the selection. The glasses recording is cut from the ego offset for the overlap duration
//! (`trim`/`atrim` on time). Each output goes to a temporary name and is renamed when ffmpeg
//! succeeded.

use crate::error::{Result, SyncError};
use ipet_core::sync::SyncManifest;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn run_ffmpeg(args: &[String], input: &Path, out: &Path) -> Result<()> {
    let dir = out.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|source| SyncError::Io {
        path: dir.into(),
        err: source,
    })?;
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".ipet-tmp-{}-{name}", std::process::id()));
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-y", "-i"])
        .arg(input)
        .args(args)
        .arg(&tmp)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                SyncError::ToolMissing { tool: "ffmpeg" }
            } else {
                SyncError::Tool {
                    path: input.into(),
                    tool: "ffmpeg",
                    message: e.to_string(),
                }
            }
        })?;
    if !o.status.success() {
        let _ = std::fs::remove_file(&tmp);
        let stderr = String::from_utf8_lossy(&o.stderr);
        let last = stderr
            .lines()
            .map(str::trim)
            .rfind(|l| !l.is_empty())
            .unwrap_or("no message");
        return Err(SyncError::Tool {
            path: input.into(),
            tool: "ffmpeg",
            message: format!(
                "{last}; check that your ffmpeg has libx264 and aac (`ffmpeg -encoders`)"
            ),
        });
    }
    std::fs::rename(&tmp, out).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        SyncError::Io {
            path: out.into(),
            err: source,
        }
    })
}

fn encode_args() -> Vec<String> {
    [
        "-c:v", "libx264", "-preset", "veryfast", "-crf", "18", "-pix_fmt", "yuv420p", "-c:a",
        "aac", "-b:a", "128k",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// Write every camera (and the glasses, when the manifest has them and they start before the
/// overlap) trimmed into `out_dir/<name>.mp4`. `root` resolves the manifest's relative
/// paths; `on_file` is called after each file. Returns the written files and warnings.
/// Frames of an output of `frames` input frames at `fps` (frames/s) re-timed to `output_fps`
/// (None: the same rate): the overlap's duration times the output rate, rounded to the
/// nearest frame (the `fps` filter's default rounding).
pub fn output_frames(frames: u64, fps: f64, output_fps: Option<f64>) -> u64 {
    match output_fps {
        Some(out) if fps > 0.0 => (frames as f64 * out / fps).round().max(1.0) as u64,
        _ => frames.max(1),
    }
}

pub fn apply(
    manifest: &SyncManifest,
    root: &Path,
    out_dir: &Path,
    has_audio: &dyn Fn(&str) -> bool,
    on_file: &dyn Fn(&str),
) -> Result<(Vec<PathBuf>, Vec<String>)> {
    let mut written = Vec::new();
    let mut warnings = Vec::new();
    let fps_filter = manifest.output_fps.map(|f| format!(",fps={f}"));
    for c in &manifest.cameras {
        let input = root.join(&c.file);
        let first = c.trim_in;
        let last = c.trim_in + c.frames.max(1) - 1;
        let mut args = vec![
            "-map".to_string(),
            "0:v:0".into(),
            "-vf".into(),
            format!(
                "select='between(n\\,{first}\\,{last})',setpts=PTS-STARTPTS{}",
                fps_filter.clone().unwrap_or_default()
            ),
        ];
        if fps_filter.is_none() {
            args.extend(["-fps_mode".into(), "passthrough".into()]);
        }
        // The fps filter fills up to the *input's* end timestamp, not the selection's: without
        // a cap a camera that recorded on after the overlap came out 5 frames long at 30 fps.
        let n = output_frames(c.frames, c.fps_float, manifest.output_fps);
        args.extend(["-frames:v".into(), n.to_string()]);
        if has_audio(&c.name) {
            let t0 = c.trim_in as f64 / c.fps_float;
            let dur = c.frames as f64 / c.fps_float;
            args.extend([
                "-map".into(),
                "0:a:0".into(),
                "-af".into(),
                format!("atrim=start={t0:.6}:duration={dur:.6},asetpts=PTS-STARTPTS"),
            ]);
        }
        args.extend(encode_args());
        args.extend(["-timecode".into(), manifest.overlap.start_timecode.clone()]);
        let out = out_dir.join(format!("{}.mp4", c.name));
        run_ffmpeg(&args, &input, &out)?;
        written.push(out);
        on_file(&c.name);
    }
    if let Some(e) = &manifest.ego {
        if e.offset < 0.0 {
            warnings.push(format!(
                "{}: the glasses started {:.3} s after the overlap; not trimmed (use the offset in sync.toml)",
                e.file, -e.offset
            ));
        } else {
            let input = root.join(&e.file);
            let dur = manifest.overlap.duration;
            let mut args = vec![
                "-map".to_string(),
                "0:v:0".into(),
                "-vf".into(),
                format!(
                    "trim=start={:.6}:duration={dur:.6},setpts=PTS-STARTPTS{}",
                    e.offset,
                    fps_filter.clone().unwrap_or_default()
                ),
                "-map".into(),
                "0:a:0?".into(),
                "-af".into(),
                format!(
                    "atrim=start={:.6}:duration={dur:.6},asetpts=PTS-STARTPTS",
                    e.offset
                ),
            ];
            if let Some(out) = manifest.output_fps {
                // the overlap's duration at the output rate (see the cameras above)
                let n = (dur * out).round().max(1.0) as u64;
                args.extend(["-frames:v".into(), n.to_string()]);
            }
            args.extend(encode_args());
            let stem = Path::new(&e.file)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "glasses".into());
            let out = out_dir.join(format!("{stem}.mp4"));
            run_ffmpeg(&args, &input, &out)?;
            written.push(out);
            on_file(&stem);
        }
    }
    Ok((written, warnings))
}
