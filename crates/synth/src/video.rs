//! Small MP4 videos (for `ipet sync` tests and previews), encoded by an external `ffmpeg`.
//!
//! Frames are drawn into an RGB24 buffer (see [`Canvas`]) and piped to
//! `ffmpeg -f rawvideo -pix_fmt rgb24 -s WxH -r num/den -i -`, encoded with
//! `libx264 -preset ultrafast -pix_fmt yuv420p`, with an optional AAC audio track and a start
//! timecode (`-timecode`, which gives the MP4 a `tmcd` track like a GoPro's). The output is
//! written to a temporary file next to the destination and renamed into place only when
//! ffmpeg succeeded, so a failed or interrupted run never leaves a half-written video.

use std::ffi::OsStr;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::SynthError;

/// The message of the error returned when `ffmpeg` cannot be run.
pub const FFMPEG_MISSING: &str = "ffmpeg not found: install it with `apt-get install ffmpeg` \
     (Debian/Ubuntu) or `brew install ffmpeg`, or run without --videos";

/// Whether an `ffmpeg` executable is on `PATH` and runs (`ffmpeg -version` succeeds).
pub fn ffmpeg_available() -> bool {
    program_runs(OsStr::new("ffmpeg"))
}

fn program_runs(program: &OsStr) -> bool {
    Command::new(program)
        .arg("-version")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// What to write: destination, frame size and rate, start timecode and optional audio.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoSpec {
    /// Destination file (MP4; a `.mov` extension gives a QuickTime file). Parent folders are
    /// created.
    pub path: PathBuf,
    /// Frame width in pixels (even: yuv420p needs it).
    pub width: u32,
    /// Frame height in pixels (even).
    pub height: u32,
    /// Frame rate numerator.
    pub fps_num: u32,
    /// Frame rate denominator.
    pub fps_den: u32,
    /// Start timecode `HH:MM:SS:FF` (`;` before the frames for drop-frame), stored in the
    /// file's `tmcd` track.
    pub timecode: String,
    /// Mono audio samples in [-1, 1] and their sample rate; encoded as AAC.
    pub audio: Option<(Vec<f32>, u32)>,
}

/// Non-drop-frame SMPTE timecode `HH:MM:SS:FF` of frame number `frames` at an integer `fps`
/// (frame 0 is `00:00:00:00`). Hours wrap at 24. `fps == 0` is treated as 1.
pub fn timecode_from_frames(frames: u64, fps: u32) -> String {
    let fps = u64::from(fps.max(1));
    let ff = frames % fps;
    let secs = frames / fps;
    format!(
        "{:02}:{:02}:{:02}:{:02}",
        (secs / 3600) % 24,
        (secs / 60) % 60,
        secs % 60,
        ff
    )
}

/// Checks a `HH:MM:SS:FF` / `HH:MM:SS;FF` timecode against the frame rate.
fn validate_timecode(tc: &str, fps_ceil: u64, path: &Path) -> Result<(), SynthError> {
    let bad = |why: &str| {
        SynthError::Invalid(format!(
            "{}: timecode `{tc}` {why}; give it as HH:MM:SS:FF, e.g. 01:02:03:04",
            path.display()
        ))
    };
    let b = tc.as_bytes();
    let shape_ok = b.len() == 11
        && b[2] == b':'
        && b[5] == b':'
        && (b[8] == b':' || b[8] == b';')
        && [0, 1, 3, 4, 6, 7, 9, 10]
            .iter()
            .all(|&i| b[i].is_ascii_digit());
    if !shape_ok {
        return Err(bad("is not of the form HH:MM:SS:FF"));
    }
    let num = |i: usize| u64::from(b[i] - b'0') * 10 + u64::from(b[i + 1] - b'0');
    if num(0) > 23 || num(3) > 59 || num(6) > 59 {
        return Err(bad("has hours > 23, minutes > 59 or seconds > 59"));
    }
    if num(9) >= fps_ceil {
        return Err(bad(&format!(
            "has a frame number not below the frame rate ({fps_ceil})"
        )));
    }
    Ok(())
}

/// Removes the file when dropped (temporary outputs).
#[derive(Debug)]
struct TempFile(PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A unique temporary path in `dir`, named after `base`.
fn temp_path(dir: &Path, base: &OsStr, ext: &str) -> PathBuf {
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let mut name = std::ffi::OsString::from(".");
    name.push(base);
    name.push(format!(
        ".ipet-tmp-{}-{n}-{nanos}.{ext}",
        std::process::id()
    ));
    dir.join(name)
}

/// Last non-empty line of ffmpeg's stderr.
fn last_line(stderr: &str) -> &str {
    stderr
        .lines()
        .map(str::trim)
        .rfind(|l| !l.is_empty())
        .unwrap_or("(no message)")
}

/// Encodes `frames` frames into `spec.path`. For every frame, `draw(index, buffer)` fills a
/// `width * height * 3` RGB24 buffer (row-major, top row first), which is cleared to black
/// before each call; wrap it in a [`Canvas`] to draw shapes.
///
/// Errors: [`SynthError::Tool`] when ffmpeg is missing ([`FFMPEG_MISSING`]) or fails (with
/// the path and ffmpeg's last stderr line), [`SynthError::Invalid`] for an odd or zero frame
/// size, a zero frame rate, a malformed timecode or no frames, [`SynthError::Io`] when the
/// destination cannot be created. On any error no file is left at `spec.path` and the
/// temporary files are removed.
pub fn write_video(
    spec: &VideoSpec,
    frames: usize,
    draw: &mut dyn FnMut(usize, &mut [u8]),
) -> Result<(), SynthError> {
    write_video_with(OsStr::new("ffmpeg"), spec, frames, draw)
}

fn write_video_with(
    program: &OsStr,
    spec: &VideoSpec,
    frames: usize,
    draw: &mut dyn FnMut(usize, &mut [u8]),
) -> Result<(), SynthError> {
    let path = &spec.path;
    let invalid = |why: String| SynthError::Invalid(format!("{}: {why}", path.display()));
    if spec.width == 0 || spec.height == 0 || spec.width % 2 == 1 || spec.height % 2 == 1 {
        return Err(invalid(format!(
            "frame size {}x{} is not allowed; use a non-zero, even width and height",
            spec.width, spec.height
        )));
    }
    if spec.fps_num == 0 || spec.fps_den == 0 {
        return Err(invalid(format!(
            "frame rate {}/{} is not allowed; use a positive rate such as 60/1",
            spec.fps_num, spec.fps_den
        )));
    }
    if frames == 0 {
        return Err(invalid(
            "no frames to write; ask for at least one frame".to_string(),
        ));
    }
    let fps_ceil = u64::from(spec.fps_num).div_ceil(u64::from(spec.fps_den));
    validate_timecode(&spec.timecode, fps_ceil, path)?;
    let frame_bytes = (spec.width as usize)
        .checked_mul(spec.height as usize)
        .and_then(|p| p.checked_mul(3))
        .ok_or_else(|| {
            invalid(format!(
                "frame size {}x{} is too large; use a smaller frame",
                spec.width, spec.height
            ))
        })?;
    if let Some((samples, rate)) = &spec.audio {
        if *rate == 0 || samples.is_empty() {
            return Err(invalid(format!(
                "audio track has {} samples at {rate} Hz; pass non-empty audio with its sample rate, or none",
                samples.len()
            )));
        }
    }
    if !program_runs(program) {
        return Err(SynthError::Tool(FFMPEG_MISSING.to_string()));
    }

    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(|source| SynthError::Io {
        path: dir.clone(),
        source,
    })?;
    let base = path
        .file_name()
        .map(OsStr::to_os_string)
        .unwrap_or_else(|| "video".into());
    let is_mov = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mov"));
    let (format, ext) = if is_mov {
        ("mov", "mov")
    } else {
        ("mp4", "mp4")
    };

    let out_tmp = TempFile(temp_path(&dir, &base, ext));
    let audio_tmp = match &spec.audio {
        Some((samples, rate)) => {
            let wav = TempFile(temp_path(&dir, &base, "wav"));
            crate::audio::write_wav(&wav.0, samples, *rate)?;
            Some(wav)
        }
        None => None,
    };

    let mut cmd = Command::new(program);
    cmd.args(["-hide_banner", "-loglevel", "error", "-y"])
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24"])
        .arg("-s")
        .arg(format!("{}x{}", spec.width, spec.height))
        .arg("-r")
        .arg(format!("{}/{}", spec.fps_num, spec.fps_den))
        .args(["-i", "-"]);
    if let Some(wav) = &audio_tmp {
        cmd.arg("-i").arg(&wav.0);
    }
    cmd.args(["-map", "0:v:0"]);
    if audio_tmp.is_some() {
        cmd.args(["-map", "1:a:0", "-c:a", "aac", "-b:a", "128k"]);
    }
    cmd.args([
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-pix_fmt",
        "yuv420p",
    ])
    .arg("-timecode")
    .arg(&spec.timecode)
    .args(["-f", format])
    .arg(&out_tmp.0)
    .stdin(Stdio::piped())
    .stdout(Stdio::null())
    .stderr(Stdio::piped());

    let mut child = cmd.spawn().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            SynthError::Tool(FFMPEG_MISSING.to_string())
        } else {
            SynthError::Tool(format!(
                "cannot start ffmpeg to write {}: {e}; check that ffmpeg runs",
                path.display()
            ))
        }
    })?;
    // Read stderr on a thread so that a chatty ffmpeg cannot block while we feed stdin.
    let stderr_reader = child.stderr.take().map(|mut err| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            s
        })
    });
    let mut write_error = None;
    if let Some(mut stdin) = child.stdin.take() {
        let mut buf = vec![0u8; frame_bytes];
        for f in 0..frames {
            buf.fill(0);
            draw(f, &mut buf);
            if let Err(e) = stdin.write_all(&buf) {
                write_error = Some(e);
                break;
            }
        }
        if write_error.is_none() {
            if let Err(e) = stdin.flush() {
                write_error = Some(e);
            }
        }
        // Dropping stdin closes the pipe: ffmpeg sees the end of the input.
    }
    let status = child.wait().map_err(|e| {
        SynthError::Tool(format!(
            "ffmpeg did not finish writing {}: {e}; run it again",
            path.display()
        ))
    })?;
    let stderr = stderr_reader
        .and_then(|h| h.join().ok())
        .unwrap_or_default();
    if !status.success() {
        let code = status
            .code()
            .map_or_else(|| "killed by a signal".to_string(), |c| format!("exit {c}"));
        return Err(SynthError::Tool(format!(
            "ffmpeg failed writing {} ({code}): {}; check that your ffmpeg has libx264 and aac (`ffmpeg -encoders`)",
            path.display(),
            last_line(&stderr)
        )));
    }
    if let Some(e) = write_error {
        return Err(SynthError::Tool(format!(
            "ffmpeg stopped reading frames for {}: {e}: {}; run it again",
            path.display(),
            last_line(&stderr)
        )));
    }
    std::fs::rename(&out_tmp.0, path).map_err(|source| SynthError::Io {
        path: path.clone(),
        source,
    })?;
    drop(audio_tmp);
    Ok(())
}

/// Drawing helpers over an RGB24 frame buffer (row-major, 3 bytes per pixel).
///
/// Coordinates are `f64` pixels: pixel `(i, j)` covers `[i, i+1) x [j, j+1)` and its centre is
/// `(i + 0.5, j + 0.5)`; `x` grows to the right, `y` downwards. Shapes fill every pixel whose
/// centre they cover and are clipped to the frame; non-finite coordinates draw nothing.
#[derive(Debug)]
pub struct Canvas<'a> {
    buf: &'a mut [u8],
    width: u32,
    height: u32,
}

impl<'a> Canvas<'a> {
    /// Wraps `buf` as a `width x height` frame. If `buf` is shorter than `width * height * 3`,
    /// only its complete rows are drawn on.
    pub fn new(buf: &'a mut [u8], width: u32, height: u32) -> Canvas<'a> {
        let row = (width as usize).saturating_mul(3);
        let rows = buf.len().checked_div(row).unwrap_or(0);
        let height = height.min(u32::try_from(rows).unwrap_or(u32::MAX));
        Canvas { buf, width, height }
    }

    /// Frame width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Frame height in pixels (the rows actually available).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Fills the whole frame with `rgb`.
    pub fn clear(&mut self, rgb: [u8; 3]) {
        let n = self.width as usize * self.height as usize * 3;
        for px in self.buf[..n].chunks_exact_mut(3) {
            px.copy_from_slice(&rgb);
        }
    }

    /// Sets pixel `(i, j)` (ignored outside the frame).
    pub fn pixel(&mut self, i: i64, j: i64, rgb: [u8; 3]) {
        if i < 0 || j < 0 || i >= i64::from(self.width) || j >= i64::from(self.height) {
            return;
        }
        let k = (j as usize * self.width as usize + i as usize) * 3;
        self.buf[k..k + 3].copy_from_slice(&rgb);
    }

    /// The colour of pixel `(i, j)`, `None` outside the frame.
    pub fn get(&self, i: i64, j: i64) -> Option<[u8; 3]> {
        if i < 0 || j < 0 || i >= i64::from(self.width) || j >= i64::from(self.height) {
            return None;
        }
        let k = (j as usize * self.width as usize + i as usize) * 3;
        Some([self.buf[k], self.buf[k + 1], self.buf[k + 2]])
    }

    /// Pixel index range `[lo, hi)` whose centres may lie in `[a, b]`, clipped to `0..n`.
    fn span(a: f64, b: f64, n: u32) -> (i64, i64) {
        let lo = (a - 0.5).ceil().max(0.0);
        let hi = ((b - 0.5).floor() + 1.0).min(f64::from(n));
        if hi <= lo {
            (0, 0)
        } else {
            (lo as i64, hi as i64)
        }
    }

    /// Fills the axis-aligned rectangle `[x0, x1] x [y0, y1]` (corners in any order).
    pub fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, rgb: [u8; 3]) {
        if ![x0, y0, x1, y1].iter().all(|v| v.is_finite()) {
            return;
        }
        let (i0, i1) = Self::span(x0.min(x1), x0.max(x1), self.width);
        let (j0, j1) = Self::span(y0.min(y1), y0.max(y1), self.height);
        for j in j0..j1 {
            for i in i0..i1 {
                self.pixel(i, j, rgb);
            }
        }
    }

    /// Fills the disc of radius `r` centred at `(x, y)`.
    pub fn disc(&mut self, x: f64, y: f64, r: f64, rgb: [u8; 3]) {
        if !(x.is_finite() && y.is_finite() && r.is_finite()) || r < 0.0 {
            return;
        }
        let (i0, i1) = Self::span(x - r, x + r, self.width);
        let (j0, j1) = Self::span(y - r, y + r, self.height);
        let r2 = r * r;
        for j in j0..j1 {
            let dy = j as f64 + 0.5 - y;
            for i in i0..i1 {
                let dx = i as f64 + 0.5 - x;
                if dx * dx + dy * dy <= r2 {
                    self.pixel(i, j, rgb);
                }
            }
        }
    }

    /// Draws the segment `(x0, y0)-(x1, y1)` with width `w` (at least 1 pixel): every pixel
    /// whose centre is within `max(w, 1) / 2` of the segment.
    pub fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, w: f64, rgb: [u8; 3]) {
        if ![x0, y0, x1, y1, w].iter().all(|v| v.is_finite()) {
            return;
        }
        let h = w.max(1.0) / 2.0;
        let (i0, i1) = Self::span(x0.min(x1) - h, x0.max(x1) + h, self.width);
        let (j0, j1) = Self::span(y0.min(y1) - h, y0.max(y1) + h, self.height);
        let (dx, dy) = (x1 - x0, y1 - y0);
        let len2 = dx * dx + dy * dy;
        let h2 = h * h;
        for j in j0..j1 {
            let py = j as f64 + 0.5;
            for i in i0..i1 {
                let px = i as f64 + 0.5;
                let t = if len2 > 0.0 {
                    (((px - x0) * dx + (py - y0) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (ex, ey) = (px - (x0 + t * dx), py - (y0 + t * dy));
                if ex * ex + ey * ey <= h2 {
                    self.pixel(i, j, rgb);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn video_timecode_from_frames() {
        assert_eq!(timecode_from_frames(3723 * 60 + 4, 60), "01:02:03:04");
        assert_eq!(timecode_from_frames(0, 30), "00:00:00:00");
        assert_eq!(timecode_from_frames(29, 30), "00:00:00:29");
        assert_eq!(timecode_from_frames(30, 30), "00:00:01:00");
        assert_eq!(
            timecode_from_frames(59 * 60 * 25 + 59 * 25 + 24, 25),
            "00:59:59:24"
        );
        assert_eq!(timecode_from_frames(3600 * 24, 24), "01:00:00:00");
        assert_eq!(timecode_from_frames(86_400 * 25, 25), "00:00:00:00");
        assert_eq!(timecode_from_frames(23 * 3600 * 50 + 49, 50), "23:00:00:49");
        assert_eq!(timecode_from_frames(7, 0), "00:00:07:00");
    }

    #[test]
    fn video_timecode_validation() {
        let p = Path::new("v.mp4");
        assert!(validate_timecode("01:02:03:04", 60, p).is_ok());
        assert!(validate_timecode("01:02:03;29", 30, p).is_ok());
        for bad in [
            "1:02:03:04",
            "01:02:03:60",
            "01:60:03:04",
            "24:00:00:00",
            "aa:bb:cc:dd",
            "",
        ] {
            let e = validate_timecode(bad, 60, p).unwrap_err().to_string();
            assert!(e.contains("v.mp4") && e.contains("HH:MM:SS:FF"), "{e}");
        }
        assert!(validate_timecode("00:00:00:30", 30, p).is_err());
    }

    #[test]
    fn video_canvas_shapes_and_clipping() {
        let (w, h) = (20u32, 10u32);
        let mut buf = vec![0u8; (w * h * 3) as usize];
        let mut c = Canvas::new(&mut buf, w, h);
        c.clear([1, 2, 3]);
        assert_eq!(c.get(19, 9), Some([1, 2, 3]));
        c.disc(10.0, 5.0, 2.0, [255, 0, 0]);
        assert_eq!(c.get(10, 5), Some([255, 0, 0]));
        assert_eq!(c.get(9, 4), Some([255, 0, 0]));
        assert_eq!(c.get(12, 5), Some([1, 2, 3])); // centre 12.5 is 2.5 away
                                                   // A horizontal line along the row centres of row 2, 1 px wide.
        c.line(0.0, 2.5, 19.9, 2.5, 1.0, [0, 255, 0]);
        for i in 0..20 {
            assert_eq!(c.get(i, 2), Some([0, 255, 0]), "pixel {i}");
        }
        assert_eq!(c.get(5, 0), Some([1, 2, 3]));
        // Diagonal line: connected (one pixel per column at least).
        c.line(0.0, 0.0, 20.0, 10.0, 1.0, [0, 0, 255]);
        for i in 0..20 {
            assert!(
                (0..10).any(|j| c.get(i, j) == Some([0, 0, 255])),
                "column {i}"
            );
        }
        // Clipping: shapes far outside, or partly outside, never panic.
        c.disc(-100.0, -100.0, 5.0, [9, 9, 9]);
        c.disc(0.0, 0.0, 3.0, [7, 7, 7]);
        assert_eq!(c.get(0, 0), Some([7, 7, 7]));
        c.line(-50.0, 5.0, 70.0, 5.0, 3.0, [8, 8, 8]);
        c.line(f64::NAN, 0.0, 1.0, 1.0, 1.0, [8, 8, 8]);
        c.rect(18.0, 8.0, 40.0, 40.0, [6, 6, 6]);
        assert_eq!(c.get(19, 9), Some([6, 6, 6]));
        assert_eq!(c.get(17, 9), Some([1, 2, 3]));
        c.pixel(-1, 3, [0, 0, 0]);
        c.pixel(20, 3, [0, 0, 0]);
        assert_eq!(c.get(20, 3), None);
        // A short buffer: only complete rows are used.
        let mut short = vec![0u8; 20 * 3 * 4 + 5];
        let mut c = Canvas::new(&mut short, 20, 10);
        assert_eq!(c.height(), 4);
        c.clear([5, 5, 5]);
        c.disc(10.0, 8.0, 10.0, [1, 1, 1]);
    }

    /// Minimal JSON value for reading ffprobe's output.
    #[derive(Debug, Clone, PartialEq)]
    enum Json {
        Null,
        Bool(bool),
        Num(f64),
        Str(String),
        Arr(Vec<Json>),
        Obj(Vec<(String, Json)>),
    }

    impl Json {
        fn get(&self, key: &str) -> Option<&Json> {
            match self {
                Json::Obj(kv) => kv.iter().find(|(k, _)| k == key).map(|(_, v)| v),
                _ => None,
            }
        }
        fn str(&self) -> Option<&str> {
            match self {
                Json::Str(s) => Some(s),
                _ => None,
            }
        }
        fn arr(&self) -> &[Json] {
            match self {
                Json::Arr(a) => a,
                _ => &[],
            }
        }
    }

    fn parse_json(s: &str) -> Json {
        fn ws(b: &[u8], i: &mut usize) {
            while *i < b.len() && b[*i].is_ascii_whitespace() {
                *i += 1;
            }
        }
        fn string(b: &[u8], i: &mut usize) -> String {
            assert_eq!(b[*i], b'"');
            *i += 1;
            let mut out = Vec::new();
            while b[*i] != b'"' {
                if b[*i] == b'\\' {
                    *i += 1;
                    match b[*i] {
                        b'n' => out.push(b'\n'),
                        b't' => out.push(b'\t'),
                        b'u' => {
                            let hex = std::str::from_utf8(&b[*i + 1..*i + 5]).unwrap();
                            let c = char::from_u32(u32::from_str_radix(hex, 16).unwrap()).unwrap();
                            out.extend(c.to_string().bytes());
                            *i += 4;
                        }
                        c => out.push(c),
                    }
                } else {
                    out.push(b[*i]);
                }
                *i += 1;
            }
            *i += 1;
            String::from_utf8(out).unwrap()
        }
        fn value(b: &[u8], i: &mut usize) -> Json {
            ws(b, i);
            match b[*i] {
                b'{' => {
                    *i += 1;
                    let mut kv = Vec::new();
                    loop {
                        ws(b, i);
                        if b[*i] == b'}' {
                            *i += 1;
                            return Json::Obj(kv);
                        }
                        let k = string(b, i);
                        ws(b, i);
                        assert_eq!(b[*i], b':');
                        *i += 1;
                        kv.push((k, value(b, i)));
                        ws(b, i);
                        if b[*i] == b',' {
                            *i += 1;
                        }
                    }
                }
                b'[' => {
                    *i += 1;
                    let mut a = Vec::new();
                    loop {
                        ws(b, i);
                        if b[*i] == b']' {
                            *i += 1;
                            return Json::Arr(a);
                        }
                        a.push(value(b, i));
                        ws(b, i);
                        if b[*i] == b',' {
                            *i += 1;
                        }
                    }
                }
                b'"' => Json::Str(string(b, i)),
                b't' => {
                    *i += 4;
                    Json::Bool(true)
                }
                b'f' => {
                    *i += 5;
                    Json::Bool(false)
                }
                b'n' => {
                    *i += 4;
                    Json::Null
                }
                _ => {
                    let start = *i;
                    while *i < b.len() && (b"+-.eE".contains(&b[*i]) || b[*i].is_ascii_digit()) {
                        *i += 1;
                    }
                    Json::Num(std::str::from_utf8(&b[start..*i]).unwrap().parse().unwrap())
                }
            }
        }
        let mut i = 0;
        value(s.as_bytes(), &mut i)
    }

    fn tools_available() -> bool {
        let ok = ffmpeg_available() && program_runs(OsStr::new("ffprobe"));
        if !ok {
            eprintln!("skipping: ffmpeg/ffprobe not on PATH");
        }
        ok
    }

    #[test]
    fn video_mp4_has_frames_rate_timecode_and_audio() {
        if !tools_available() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cams/gopro1.mp4");
        let rate = 48_000u32;
        let audio: Vec<f32> = (0..2 * rate as usize)
            .map(|i| {
                (0.3 * (2.0 * std::f64::consts::PI * 440.0 * i as f64 / f64::from(rate)).sin())
                    as f32
            })
            .collect();
        let spec = VideoSpec {
            path: path.clone(),
            width: 160,
            height: 90,
            fps_num: 60,
            fps_den: 1,
            timecode: "01:02:03:04".to_string(),
            audio: Some((audio, rate)),
        };
        let mut drawn = 0usize;
        write_video(&spec, 120, &mut |f, buf| {
            assert_eq!(buf.len(), 160 * 90 * 3);
            assert!(buf.iter().all(|&b| b == 0), "buffer not cleared");
            drawn += 1;
            let mut c = Canvas::new(buf, 160, 90);
            c.clear([30, 30, 30]);
            c.disc(10.0 + f as f64, 45.0, 8.0, [255, 200, 0]);
            c.line(0.0, 0.0, 160.0, 90.0, 2.0, [0, 128, 255]);
        })
        .unwrap();
        assert_eq!(drawn, 120);
        assert!(path.is_file());
        let leftovers: Vec<_> = std::fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers, vec![std::ffi::OsString::from("gopro1.mp4")]);

        let out = Command::new("ffprobe")
            .args([
                "-v",
                "error",
                "-count_frames",
                "-print_format",
                "json",
                "-show_streams",
                "-show_format",
            ])
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let json = parse_json(&String::from_utf8(out.stdout).unwrap());
        let streams = json.get("streams").unwrap().arr();
        let kind = |s: &Json| {
            s.get("codec_type")
                .and_then(Json::str)
                .unwrap_or("")
                .to_string()
        };
        let video = streams.iter().find(|s| kind(s) == "video").unwrap();
        assert_eq!(video.get("codec_name").and_then(Json::str), Some("h264"));
        assert_eq!(video.get("width"), Some(&Json::Num(160.0)));
        assert_eq!(video.get("height"), Some(&Json::Num(90.0)));
        assert_eq!(video.get("nb_read_frames").and_then(Json::str), Some("120"));
        assert_eq!(video.get("r_frame_rate").and_then(Json::str), Some("60/1"));
        assert_eq!(video.get("pix_fmt").and_then(Json::str), Some("yuv420p"));
        let audio = streams.iter().find(|s| kind(s) == "audio").unwrap();
        assert_eq!(audio.get("codec_name").and_then(Json::str), Some("aac"));
        assert_eq!(audio.get("sample_rate").and_then(Json::str), Some("48000"));

        let tag = |v: &Json| {
            v.get("tags")
                .and_then(|t| t.get("timecode"))
                .and_then(Json::str)
                .map(str::to_string)
        };
        let data_tc = streams
            .iter()
            .filter(|s| kind(s) == "data")
            .find(|s| s.get("codec_tag_string").and_then(Json::str) == Some("tmcd"))
            .and_then(tag);
        let format_tc = json.get("format").and_then(tag);
        assert_eq!(data_tc.as_deref(), Some("01:02:03:04"), "tmcd stream");
        assert!(format_tc.is_none() || format_tc.as_deref() == Some("01:02:03:04"));
    }

    #[test]
    fn video_without_audio_and_atomic_failure() {
        if !tools_available() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plain.mp4");
        let spec = VideoSpec {
            path: path.clone(),
            width: 32,
            height: 18,
            fps_num: 30000,
            fps_den: 1001,
            timecode: "00:00:10:00".to_string(),
            audio: None,
        };
        write_video(&spec, 5, &mut |_, buf| buf.fill(128)).unwrap();
        assert!(path.is_file());

        // The destination is a folder: ffmpeg succeeds, the rename fails; nothing is left over.
        let blocked = dir.path().join("blocked.mp4");
        std::fs::create_dir(&blocked).unwrap();
        let e = write_video(
            &VideoSpec {
                path: blocked.clone(),
                ..spec.clone()
            },
            3,
            &mut |_, _| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("blocked.mp4"), "{e}");
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(
            names,
            vec!["blocked.mp4".to_string(), "plain.mp4".to_string()]
        );
    }

    #[cfg(unix)]
    #[test]
    fn video_ffmpeg_failure_reports_last_stderr_line() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let fake = dir.path().join("fake-ffmpeg");
        std::fs::write(
            &fake,
            "#!/bin/sh\nif [ \"$1\" = -version ]; then exit 0; fi\ncat >/dev/null\n\
             echo 'some warning' >&2\necho \"Unknown encoder 'libx264'\" >&2\nexit 1\n",
        )
        .unwrap();
        std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
        let out_dir = dir.path().join("out");
        let spec = VideoSpec {
            path: out_dir.join("cam.mp4"),
            width: 16,
            height: 16,
            fps_num: 30,
            fps_den: 1,
            timecode: "00:00:00:00".to_string(),
            audio: Some((vec![0.0; 1000], 16_000)),
        };
        let e = write_video_with(fake.as_os_str(), &spec, 10, &mut |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cam.mp4") && e.contains("Unknown encoder 'libx264'"),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
        // Neither the output nor the temporary video/WAV are left behind.
        assert_eq!(std::fs::read_dir(&out_dir).unwrap().count(), 0);
    }

    #[test]
    fn video_errors_are_one_line_and_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let spec = VideoSpec {
            path: dir.path().join("x.mp4"),
            width: 160,
            height: 90,
            fps_num: 60,
            fps_den: 1,
            timecode: "01:02:03:04".to_string(),
            audio: None,
        };
        // Missing ffmpeg.
        let e = write_video_with(
            OsStr::new("ffmpeg-definitely-not-installed"),
            &spec,
            2,
            &mut |_, _| {},
        )
        .unwrap_err();
        assert!(matches!(e, SynthError::Tool(_)));
        assert_eq!(e.to_string(), FFMPEG_MISSING);
        // Invalid specs are rejected before ffmpeg runs.
        let cases = [
            VideoSpec {
                width: 161,
                ..spec.clone()
            },
            VideoSpec {
                height: 0,
                ..spec.clone()
            },
            VideoSpec {
                fps_den: 0,
                ..spec.clone()
            },
            VideoSpec {
                timecode: "1:2:3:4".into(),
                ..spec.clone()
            },
            VideoSpec {
                audio: Some((vec![], 48_000)),
                ..spec.clone()
            },
        ];
        for s in &cases {
            let e = write_video_with(
                OsStr::new("ffmpeg-definitely-not-installed"),
                s,
                2,
                &mut |_, _| {},
            )
            .unwrap_err()
            .to_string();
            assert!(e.contains("x.mp4") && !e.contains('\n'), "{e}");
        }
        let e = write_video(&spec, 0, &mut |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.mp4") && !e.contains('\n'), "{e}");
        assert!(!spec.path.exists());
        assert_eq!(last_line("a\nb: bad thing\n\n"), "b: bad thing");
        assert_eq!(last_line(""), "(no message)");
    }
}
