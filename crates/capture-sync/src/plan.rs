//! From probed recordings to the `sync.toml` manifest: offsets relative to the
//! latest-starting camera, trims to the common overlap, and the ego offset.

use crate::audio::{self, Alignment, ALIGN_RATE};
use crate::error::{Result, SyncError};
use crate::probe::{self, ProbeInfo};
use crate::timecode::Timecode;
use ipet_core::sync::{CameraSync, EgoSync, Overlap, SyncManifest, SYNC_VERSION};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Video file extensions treated as recordings.
pub const VIDEO_EXTENSIONS: &[&str] = &["mp4", "mov", "m4v", "mkv"];

/// A camera recording: its name (file stem) and path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraFile {
    /// Camera name (file stem).
    pub name: String,
    /// The file.
    pub path: PathBuf,
}

/// Recordings of a session (`<session>/videos/`) or of a plain folder: cameras in name
/// order, and the glasses recording (stem starting with `glasses` or `ego`) if present.
pub fn find_recordings(folder: &Path) -> Result<(Vec<CameraFile>, Option<PathBuf>)> {
    let dir = if folder.join("videos").is_dir() {
        folder.join("videos")
    } else {
        folder.to_path_buf()
    };
    let rd = std::fs::read_dir(&dir).map_err(|source| SyncError::Io {
        path: dir.clone(),
        err: source,
    })?;
    let mut cams: Vec<CameraFile> = Vec::new();
    let mut ego = None;
    for entry in rd {
        let entry = entry.map_err(|source| SyncError::Io {
            path: dir.clone(),
            err: source,
        })?;
        let path = entry.path();
        let ext_ok = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| VIDEO_EXTENSIONS.iter().any(|v| e.eq_ignore_ascii_case(v)));
        let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        if !ext_ok || stem.starts_with('.') || !path.is_file() {
            continue;
        }
        let lower = stem.to_ascii_lowercase();
        if lower.starts_with("glasses") || lower.starts_with("ego") {
            ego = Some(path);
            continue;
        }
        cams.push(CameraFile {
            name: stem.to_string(),
            path,
        });
    }
    cams.sort_by(|a, b| a.name.cmp(&b.name).then(a.path.cmp(&b.path)));
    check_unique(&cams)?;
    if cams.is_empty() {
        return Err(SyncError::input(
            &dir,
            "contains no camera recordings (*.mp4, *.mov); pass a session folder with videos/ or a folder of camera files",
        ));
    }
    Ok((cams, ego))
}

/// Error when two recordings have the same camera name.
pub fn check_unique(cams: &[CameraFile]) -> Result<()> {
    for w in 0..cams.len() {
        for v in 0..w {
            if cams[v].name == cams[w].name {
                return Err(SyncError::input(
                    &cams[w].path,
                    format!(
                        "two cameras are named `{}` ({} and {}); rename one so that every camera name is unique",
                        cams[w].name,
                        cams[v].path.display(),
                        cams[w].path.display()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// How the glasses recording is aligned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EgoMethod {
    /// Detect the clap in both tracks, GCC-PHAT in a window around it.
    #[default]
    Clap,
    /// GCC-PHAT over the whole tracks (no clap needed).
    Full,
}

/// Options of [`sync_recordings`].
#[derive(Debug, Clone, Default)]
pub struct SyncOptions {
    /// Camera whose frame grid defines the overlap frames (default: the latest-starting one)
    /// and whose audio the glasses are aligned to (default: the first camera with audio).
    pub reference: Option<String>,
    /// The glasses recording.
    pub ego: Option<PathBuf>,
    /// How to align it.
    pub ego_method: EgoMethod,
    /// Target rate for `--apply` / `ipet resample`, stored in the manifest.
    pub output_fps: Option<f64>,
    /// Paths in the manifest are written relative to this folder when inside it.
    pub root: PathBuf,
}

/// The result of [`sync_recordings`].
#[derive(Debug, Clone)]
pub struct SyncReport {
    /// The manifest.
    pub manifest: SyncManifest,
    /// What ffprobe found per camera (manifest order).
    pub probes: Vec<ProbeInfo>,
    /// Things the user should know (timecode fallbacks, mixed rates).
    pub warnings: Vec<String>,
}

fn rel(path: &Path, root: &Path) -> String {
    path.strip_prefix(root)
        .unwrap_or(path)
        .to_string_lossy()
        .into_owned()
}

/// Probe the cameras (in parallel), compute the trims and the overlap, align the glasses.
pub fn sync_recordings(cams: &[CameraFile], opts: &SyncOptions) -> Result<SyncReport> {
    check_unique(cams)?;
    let probes: Vec<ProbeInfo> = cams
        .par_iter()
        .map(|c| probe::probe(&c.path))
        .collect::<Vec<_>>()
        // the first failing camera in the user's order is reported, not the fastest thread's
        .into_iter()
        .collect::<Result<_>>()?;
    let names: Vec<String> = cams.iter().map(|c| c.name.clone()).collect();
    let (cameras, overlap, mut warnings) = plan(&names, &probes, opts)?;
    for p in &probes {
        warnings.extend(p.warnings.iter().cloned());
    }
    let mut manifest = SyncManifest {
        version: SYNC_VERSION,
        output_fps: opts.output_fps,
        cameras,
        overlap,
        ego: None,
    };
    if let Some(ego) = &opts.ego {
        manifest.ego = Some(align_ego(&manifest, &probes, ego, opts)?);
    }
    Ok(SyncReport {
        manifest,
        probes,
        warnings,
    })
}

/// Trims and overlap from probed recordings (`names[i]` is `probes[i]`'s camera).
pub fn plan(
    names: &[String],
    probes: &[ProbeInfo],
    opts: &SyncOptions,
) -> Result<(Vec<CameraSync>, Overlap, Vec<String>)> {
    let mut warnings = Vec::new();
    let mut starts: Vec<f64> = probes.iter().map(ProbeInfo::start_seconds).collect();
    // A capture across midnight: bring the early-morning timecodes to the next day.
    let (lo, hi) = starts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &s| {
            (a.min(s), b.max(s))
        });
    if hi - lo > 43_200.0 {
        for s in starts.iter_mut() {
            if *s < 43_200.0 {
                *s += 86_400.0;
            }
        }
        warnings.push("timecodes wrap past midnight; later-day cameras were moved by 24 h".into());
    }
    let ends: Vec<f64> = probes
        .iter()
        .zip(&starts)
        .map(|(p, s)| s + p.frames as f64 / p.fps.as_f64())
        .collect();
    let mut latest = 0;
    for i in 1..starts.len() {
        if starts[i] > starts[latest] + 1e-9 {
            latest = i;
        }
    }
    let mut first_end = 0;
    for i in 1..ends.len() {
        if ends[i] < ends[first_end] {
            first_end = i;
        }
    }
    let o_start = starts[latest];
    let o_end = ends[first_end];
    if o_end <= o_start + 1e-9 {
        return Err(SyncError::input(
            &probes[first_end].path,
            format!(
                "no common overlap: this recording ends ({:.3} s after {}) before {} starts at {}; sync only recordings of the same take",
                o_end - starts[first_end],
                probes[first_end].timecode,
                probes[latest].path.display(),
                probes[latest].timecode
            ),
        ));
    }
    let reference = match &opts.reference {
        Some(r) => names.iter().position(|n| n == r).ok_or_else(|| {
            SyncError::input(
                &opts.root,
                format!(
                    "--reference `{r}` is not one of the cameras ({})",
                    names.join(", ")
                ),
            )
        })?,
        None => latest,
    };
    let mixed = probes.iter().any(|p| p.fps != probes[0].fps);
    if mixed {
        let rates: Vec<String> = names
            .iter()
            .zip(probes)
            .map(|(n, p)| format!("{n} {}", p.fps))
            .collect();
        warnings.push(format!(
            "mixed frame rates ({}); trims are rounded to the nearest frame of each camera (see `residual`)",
            rates.join(", ")
        ));
    }
    let mut cameras = Vec::with_capacity(probes.len());
    for (i, p) in probes.iter().enumerate() {
        let fps = p.fps.as_f64();
        let trim = ((o_start - starts[i]) * fps).round().max(0.0) as u64;
        let kept_start = starts[i] + trim as f64 / fps;
        let frames = (((o_end - kept_start) * fps + 1e-6).floor().max(0.0) as u64)
            .min(p.frames.saturating_sub(trim));
        cameras.push(CameraSync {
            name: names[i].clone(),
            file: rel(&p.path, &opts.root),
            fps: p.fps.to_string(),
            fps_float: fps,
            start_timecode: p.timecode.to_string(),
            timecode_source: p.timecode_source.to_string(),
            start_seconds: starts[i],
            total_frames: p.frames,
            trim_in: trim,
            frames,
            // Same-rate cameras line up exactly; below 1 ns is floating-point noise.
            residual: if (kept_start - o_start).abs() < 1e-9 {
                0.0
            } else {
                kept_start - o_start
            },
        });
    }
    let rp = &probes[reference];
    let ref_tc = rp
        .timecode
        .frame_number(rp.fps)
        .map(|n| {
            Timecode::from_frame_number(
                n + cameras[reference].trim_in,
                rp.fps,
                rp.timecode.drop_frame,
            )
        })
        .map(|t| t.to_string())
        .unwrap_or_default();
    let overlap = Overlap {
        reference: names[reference].clone(),
        start: o_start,
        start_timecode: ref_tc,
        duration: o_end - o_start,
        frames: cameras[reference].frames,
        mixed_fps: mixed,
    };
    Ok((cameras, overlap, warnings))
}

/// Align the glasses recording to a camera's audio; the offset is the overlap start in the
/// glasses recording (s).
pub fn align_ego(
    manifest: &SyncManifest,
    probes: &[ProbeInfo],
    ego: &Path,
    opts: &SyncOptions,
) -> Result<EgoSync> {
    let with_audio = |i: usize| probes[i].audio.is_some();
    let idx = match &opts.reference {
        Some(r) => manifest.cameras.iter().position(|c| &c.name == r).filter(|&i| with_audio(i)),
        None => None,
    }
    .or_else(|| {
        manifest
            .cameras
            .iter()
            .position(|c| c.name == manifest.overlap.reference)
            .filter(|&i| with_audio(i))
    })
    .or_else(|| (0..probes.len()).find(|&i| with_audio(i)))
    .ok_or_else(|| {
        SyncError::input(
            &opts.root,
            "no camera recording has an audio track to align the glasses to; record audio on one camera",
        )
    })?;
    let ego_probe = probe::probe(ego)?;
    let Some((_, ego_astart)) = ego_probe.audio else {
        return Err(SyncError::input(
            ego,
            "has no audio track; the glasses are aligned by their audio (clap)",
        ));
    };
    let rp = &probes[idx];
    let ref_astart = rp.audio.map(|a| a.1).unwrap_or(0.0);
    let (r, e) = rayon::join(
        || audio::decode_audio(&rp.path, ALIGN_RATE),
        || audio::decode_audio(ego, ALIGN_RATE),
    );
    let (r, e) = (r?, e?);
    let what = format!("{} against {}", ego.display(), rp.path.display());
    let al: Alignment = match opts.ego_method {
        EgoMethod::Clap => audio::align_clap(&r, &e, ALIGN_RATE, &what)?,
        EgoMethod::Full => audio::align_full(&r, &e, ALIGN_RATE, None, &what)?,
    };
    // Recording times of the first samples relative to each recording's first video frame.
    let a_r = ref_astart - rp.video_start;
    let a_e = ego_astart - ego_probe.video_start;
    let d = al.offset + a_e - a_r;
    let cam = &manifest.cameras[idx];
    let overlap_in_ref = cam.trim_in as f64 / cam.fps_float - cam.residual;
    Ok(EgoSync {
        file: rel(ego, &opts.root),
        offset: overlap_in_ref + d,
        confidence: al.psr,
        method: match opts.ego_method {
            EgoMethod::Clap => "clap+gcc-phat".into(),
            EgoMethod::Full => "gcc-phat".into(),
        },
        reference: cam.name.clone(),
        clap: al.clap_other.map(|c| c + a_e),
    })
}

/// `ipet sync --audio-align A B`: where B's audio lies relative to A's (GCC-PHAT over the
/// whole tracks, lags up to `max_lag_s`): `t_B = t_A + offset`, in recording time.
pub fn audio_align_files(a: &Path, b: &Path, max_lag_s: Option<f64>) -> Result<Alignment> {
    let (pa, pb) = rayon::join(
        || audio::decode_audio(a, ALIGN_RATE),
        || audio::decode_audio(b, ALIGN_RATE),
    );
    let what = format!("{} against {}", b.display(), a.display());
    audio::align_full(&pa?, &pb?, ALIGN_RATE, max_lag_s, &what)
}
