//! The recorded video frame behind a capture-camera view (`ipet render --camera
//! capture:NAME` on a session with videos).
//!
//! **Which file and which instant.** `synced/<camera>.mp4` (`ipet sync --apply`: frame 0 is
//! session time 0) is played at session time `t`; else `videos/<camera>.mp4` (a raw
//! recording) at `t + trim_in / fps` from the session's `sync.toml` (0 without one); else,
//! for imported real sessions, `videos/<camera>.*` of any container ffmpeg reads. The frame
//! shown is the one whose presentation time holds `t` (seek to `t - 0.25 / fps_video`, first
//! frame at or after it), scaled by ffmpeg to the tile: pixel centres map as in the overlay
//! (`(x + 0.5) s - 0.5`), so a point lands on the same pixel in the video and the overlay.
//!
//! **Compositing.** The tile is rendered over the view's clear colour; every pixel that is
//! still exactly the clear colour shows the video instead (the skeletons, detections and
//! label boxes stay on top). Without ffmpeg or a readable file the tile is left as it is and
//! a note says why.

use image::RgbaImage;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The recording behind camera `name` of the session at `root`, and the time (s) of session
/// time 0 in it.
pub fn find(root: &Path, name: &str) -> Option<(PathBuf, f64)> {
    let synced = root.join("synced").join(format!("{name}.mp4"));
    if synced.is_file() {
        return Some((synced, 0.0));
    }
    let raw = root.join("videos").join(format!("{name}.mp4"));
    let raw = if raw.is_file() {
        raw
    } else {
        let dir = root.join("videos");
        let mut hits: Vec<PathBuf> = std::fs::read_dir(&dir)
            .ok()?
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_stem().and_then(|s| s.to_str()) == Some(name)
                    && matches!(
                        p.extension().and_then(|e| e.to_str()),
                        Some("mp4" | "MP4" | "mov" | "MOV" | "avi" | "mkv")
                    )
            })
            .collect();
        hits.sort();
        hits.into_iter().next()?
    };
    let t0 = ipet_core::sync::SyncManifest::read(&root.join("sync.toml"))
        .ok()
        .and_then(|m| {
            m.cameras
                .iter()
                .find(|c| c.name == name)
                .map(|c| c.trim_in as f64 / c.fps_float.max(1e-9))
        })
        .unwrap_or(0.0);
    Some((raw, t0))
}

/// Frame rate of the first video stream (frames/s), by ffprobe.
pub fn video_fps(path: &Path) -> Option<f64> {
    let o = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=avg_frame_rate,r_frame_rate",
            "-of",
            "csv=p=0",
        ])
        .arg(path)
        .stderr(Stdio::null())
        .output()
        .ok()?;
    let s = String::from_utf8_lossy(&o.stdout);
    s.split([',', '\n']).find_map(|r| {
        let (a, b) = r.trim().split_once('/')?;
        let (a, b): (f64, f64) = (a.parse().ok()?, b.parse().ok()?);
        (a > 0.0 && b > 0.0).then_some(a / b)
    })
}

/// The frame of `path` shown at time `t` (s), scaled to `size` pixels.
pub fn frame_at(path: &Path, t: f64, fps: f64, size: [u32; 2]) -> Option<RgbaImage> {
    let seek = (t - 0.25 / fps.max(1e-3)).max(0.0);
    let o = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-nostdin",
            "-ss",
            &format!("{seek:.6}"),
            "-i",
        ])
        .arg(path)
        .args(["-frames:v", "1", "-vf"])
        .arg(format!("scale={}:{}:flags=bicubic", size[0], size[1]))
        .args(["-f", "rawvideo", "-pix_fmt", "rgba", "-"])
        .stderr(Stdio::null())
        .output()
        .ok()?;
    let want = (size[0] * size[1] * 4) as usize;
    (o.status.success() && o.stdout.len() == want)
        .then(|| RgbaImage::from_raw(size[0], size[1], o.stdout))
        .flatten()
}

/// Put `video` under the pixels of `tile` that are exactly `clear` (sRGB 8-bit).
pub fn composite(tile: &mut RgbaImage, video: &RgbaImage, clear: [u8; 3]) {
    if tile.dimensions() != video.dimensions() {
        return;
    }
    for (p, v) in tile.pixels_mut().zip(video.pixels()) {
        if p[0] == clear[0] && p[1] == clear[1] && p[2] == clear[2] {
            *p = image::Rgba([v[0], v[1], v[2], 255]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_background_pixels_show_the_video() {
        let mut tile = RgbaImage::from_pixel(4, 2, image::Rgba([24, 26, 32, 255]));
        tile.put_pixel(1, 0, image::Rgba([200, 10, 10, 255]));
        let video = RgbaImage::from_pixel(4, 2, image::Rgba([9, 99, 199, 255]));
        composite(&mut tile, &video, [24, 26, 32]);
        assert_eq!(tile.get_pixel(1, 0).0, [200, 10, 10, 255]);
        assert_eq!(tile.get_pixel(0, 0).0, [9, 99, 199, 255]);
        assert_eq!(tile.get_pixel(3, 1).0, [9, 99, 199, 255]);
    }
}
