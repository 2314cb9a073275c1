//! `ipet resample`: trim keypoint (or any per-frame) npz files by `sync.toml` and resample
//! them to another frame rate (60 → 30 fps as the paper's §6.1 does).
//!
//! Output frame k is at time k / target after the overlap start; its source position is
//! `s = k · fps / target`. When `s` is a whole frame (60 → 30: every second frame) the frame
//! is copied; otherwise float32 arrays are interpolated linearly between the two neighbours (NaN
//! if either is NaN) and other arrays (integers, float64) take the nearest frame. Arrays whose first dimension
//! is not the file's frame count are copied unchanged.

use crate::error::{Result, SyncError};
use ipet_core::npz::{NpzIn, NpzOut};
use ipet_core::sync::CameraSync;
use ndarray::{ArrayD, Axis, IxDyn};
use std::path::Path;

/// What happened to one file.
#[derive(Debug, Clone, PartialEq)]
pub struct ResampleReport {
    /// Frames read (before trimming).
    pub frames_in: usize,
    /// Frames written.
    pub frames_out: usize,
    /// Arrays resampled along time.
    pub resampled: Vec<String>,
    /// Arrays copied unchanged.
    pub copied: Vec<String>,
}

/// Source positions (frames, after the trim) of the output frames.
pub fn source_positions(frames: u64, fps: f64, target: f64) -> Vec<f64> {
    if frames == 0 || !(fps > 0.0 && target > 0.0) {
        return Vec::new();
    }
    let last = (frames - 1) as f64;
    let step = fps / target;
    let n = (last / step + 1e-9).floor() as usize + 1;
    (0..n).map(|k| k as f64 * step).collect()
}

fn resample_f32(a: &ArrayD<f32>, offset: usize, pos: &[f64]) -> ArrayD<f32> {
    let mut shape = a.shape().to_vec();
    shape[0] = pos.len();
    let mut out = ArrayD::<f32>::zeros(IxDyn(&shape));
    for (k, &s) in pos.iter().enumerate() {
        let i0 = s.floor();
        let w = s - i0;
        let i0 = i0 as usize + offset;
        let mut dst = out.index_axis_mut(Axis(0), k);
        if w < 1e-9 || i0 + 1 >= a.shape()[0] {
            dst.assign(&a.index_axis(Axis(0), i0.min(a.shape()[0] - 1)));
        } else {
            let a0 = a.index_axis(Axis(0), i0);
            let a1 = a.index_axis(Axis(0), i0 + 1);
            ndarray::Zip::from(&mut dst)
                .and(&a0)
                .and(&a1)
                .for_each(|d, &x, &y| {
                    *d = ((1.0 - w) * f64::from(x) + w * f64::from(y)) as f32;
                });
        }
    }
    out
}

fn resample_nearest<T: Clone + num_zero::Zero>(
    a: &ArrayD<T>,
    offset: usize,
    pos: &[f64],
) -> ArrayD<T> {
    let mut shape = a.shape().to_vec();
    shape[0] = pos.len();
    let mut out = ArrayD::<T>::from_elem(IxDyn(&shape), T::zero());
    for (k, &s) in pos.iter().enumerate() {
        let i = ((s.round() as usize) + offset).min(a.shape()[0] - 1);
        out.index_axis_mut(Axis(0), k)
            .assign(&a.index_axis(Axis(0), i));
    }
    out
}

mod num_zero {
    pub trait Zero {
        fn zero() -> Self;
    }
    impl Zero for u8 {
        fn zero() -> Self {
            0
        }
    }
    impl Zero for i32 {
        fn zero() -> Self {
            0
        }
    }
    impl Zero for f64 {
        fn zero() -> Self {
            0.0
        }
    }
}

/// Read `key` whatever its rank (0-6); `None` when it is not of dtype `T`.
fn read_any<T: ndarray_npy::ReadableElement>(npz: &mut NpzIn, key: &str) -> Option<ArrayD<T>> {
    (0..=6).find_map(|r| npz.read::<T>(key, &vec![None; r]).ok())
}

/// Trim (unless `already_trimmed`) and resample `input` for camera `cam` to `target` fps,
/// writing `output` atomically. The file's frame count must be the camera's `total_frames`
/// (raw recording) or, with `already_trimmed`, its `frames`.
pub fn resample_file(
    input: &Path,
    output: &Path,
    cam: &CameraSync,
    target: f64,
    already_trimmed: bool,
) -> Result<ResampleReport> {
    let (expect, offset) = if already_trimmed {
        (cam.frames as usize, 0usize)
    } else {
        (cam.total_frames as usize, cam.trim_in as usize)
    };
    let mut npz = NpzIn::open(input)?;
    let keys = npz.keys()?;
    let pos = source_positions(cam.frames, cam.fps_float, target);
    let mut out = NpzOut::new();
    let mut report = ResampleReport {
        frames_in: expect,
        frames_out: pos.len(),
        resampled: Vec::new(),
        copied: Vec::new(),
    };
    let mut leading = Vec::new();
    for k in &keys {
        if k == "fps" {
            continue; // the input's rate: replaced by the output's below
        }
        let is_time = |shape: &[usize]| !shape.is_empty() && shape[0] == expect;
        if let Some(a) = read_any::<f32>(&mut npz, k) {
            leading.push(a.shape().first().copied().unwrap_or(0));
            if is_time(a.shape()) {
                out.add(k, resample_f32(&a, offset, &pos));
                report.resampled.push(k.clone());
            } else {
                out.add(k, a);
                report.copied.push(k.clone());
            }
            continue;
        }
        macro_rules! nearest {
            ($t:ty) => {
                if let Some(a) = read_any::<$t>(&mut npz, k) {
                    leading.push(a.shape().first().copied().unwrap_or(0));
                    if is_time(a.shape()) {
                        out.add(k, resample_nearest(&a, offset, &pos));
                        report.resampled.push(k.clone());
                    } else {
                        out.add(k, a);
                        report.copied.push(k.clone());
                    }
                    continue;
                }
            };
        }
        nearest!(u8);
        nearest!(i32);
        nearest!(f64);
        return Err(SyncError::input(
            input,
            format!("array `{k}` is not float32/float64/int32/uint8 of rank <= 6; convert it with numpy"),
        ));
    }
    if report.resampled.is_empty() {
        return Err(SyncError::input(
            input,
            format!(
                "no array has {expect} frames ({} for camera `{}` in sync.toml; first dimensions here: {leading:?}); {}",
                if already_trimmed { "`frames`" } else { "`total_frames`" },
                cam.name,
                if already_trimmed {
                    "drop --already-trimmed if the file indexes the raw recording"
                } else {
                    "pass --already-trimmed if the file is already cut to the overlap"
                }
            ),
        ));
    }
    // the output's rate, so that `ipet triangulate --input` knows it (an input's own `fps`
    // member is replaced, see the loop)
    out.add("fps", ndarray::arr1(&[target]));
    out.write(output)?;
    Ok(report)
}
