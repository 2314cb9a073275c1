//! Human masks as one binary PNG per frame, the form segmentation tools (SAM, Detectron2,
//! MMDetection) write for real recordings: `masks/<camera>/<frame>.png`, where `<frame>` is the
//! session frame index in the file stem (`000123.png`, `frame_123.png`, `cam01_000123.png`: the
//! last run of digits counts). Any non-zero pixel (luma, or alpha for RGBA images) is human.
//! A frame without a PNG has no mask. The image may be the camera's resolution or a whole
//! fraction of it (e.g. 480 x 270 for 1920 x 1080): the scale is taken per image from its
//! width against `image_width`.

use crate::error::CoreError;
use ndarray::Array3;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The frame index in a mask file name: the last run of ASCII digits of the stem.
pub fn frame_of(path: &Path) -> Option<usize> {
    let stem = path.file_stem()?.to_str()?;
    let bytes = stem.as_bytes();
    let end = bytes.iter().rposition(|b| b.is_ascii_digit())? + 1;
    let start = bytes[..end]
        .iter()
        .rposition(|b| !b.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

/// The PNG files of a per-frame mask folder with their frame indices, sorted by frame.
pub fn list_masks(dir: &Path) -> Result<Vec<(usize, PathBuf)>, CoreError> {
    let rd = std::fs::read_dir(dir).map_err(|e| CoreError::Input {
        path: dir.to_path_buf(),
        message: format!("cannot list the mask folder ({e})"),
    })?;
    let mut out = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| CoreError::Input {
            path: dir.to_path_buf(),
            message: format!("cannot list the mask folder ({e})"),
        })?;
        let p = entry.path();
        let is_png = p
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if !is_png {
            continue;
        }
        let Some(f) = frame_of(&p) else {
            return Err(CoreError::Input {
                path: p,
                message:
                    "mask file name has no frame number; name masks <frame>.png (e.g. 000123.png)"
                        .into(),
            });
        };
        out.push((f, p));
    }
    out.sort();
    for w in out.windows(2) {
        if w[0].0 == w[1].0 {
            return Err(CoreError::Input {
                path: w[1].1.clone(),
                message: format!(
                    "frame {} has two mask files (also {}); keep one",
                    w[0].0,
                    w[0].1.display()
                ),
            });
        }
    }
    Ok(out)
}

/// The masks of `dir` for `frames` rows starting at recording frame `first` (the camera's
/// `trim_in`), as (row, file) pairs sorted by row: mask frame `first + f` is row `f`.
pub fn masks_in_window(
    dir: &Path,
    first: usize,
    frames: usize,
) -> Result<Vec<(usize, PathBuf)>, CoreError> {
    Ok(list_masks(dir)?
        .into_iter()
        .filter(|(f, _)| *f >= first && *f - first < frames)
        .map(|(f, p)| (f - first, p))
        .collect())
}

/// One decoded mask image: `true` where the pixel is human.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MaskImage {
    /// Width (px of the mask image, not necessarily of the camera).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Row-major, `height * width` values.
    pub on: Vec<bool>,
}

impl MaskImage {
    /// Whether pixel (column `c`, row `r`) is human; `false` outside the image.
    pub fn is_on(&self, c: u32, r: u32) -> bool {
        c < self.width && r < self.height && self.on[(r * self.width + c) as usize]
    }
}

/// Reads one PNG mask: any non-zero luma is human, or for images with alpha any pixel with
/// non-zero alpha and a non-black colour.
pub fn read_mask_png(p: &Path) -> Result<MaskImage, CoreError> {
    let img = image::open(p).map_err(|e| CoreError::Input {
        path: p.to_path_buf(),
        message: format!("not a readable PNG mask ({e})"),
    })?;
    let (width, height) = (img.width(), img.height());
    if width == 0 || height == 0 {
        return Err(CoreError::Input {
            path: p.to_path_buf(),
            message: "empty mask image".into(),
        });
    }
    let on = if img.color().has_alpha() {
        img.to_rgba8()
            .pixels()
            .map(|px| px.0[3] != 0 && (px.0[0] != 0 || px.0[1] != 0 || px.0[2] != 0))
            .collect()
    } else {
        img.to_luma8().pixels().map(|px| px.0[0] != 0).collect()
    };
    Ok(MaskImage { width, height, on })
}

/// Drop (NaN, score 0) the detections of `det` (F, J, 3) that fall on a non-zero pixel of their
/// frame's PNG mask in `dir`. `image_width` is the camera's image width (px) so masks at a
/// lower resolution scale correctly. Mask frame `first + f` belongs to row `f` of `det` (`first`
/// = the camera's `trim_in` when the masks number the frames of the untrimmed recording);
/// other frames are ignored. Returns the number of detections dropped. A mask whose aspect
/// differs from the camera's `image_size` (by more than a pixel at the mask's scale) is an
/// error naming both sizes: it belongs to another camera or was cropped.
pub fn drop_masked_png(
    det: &mut Array3<f32>,
    dir: &Path,
    image_size: [u32; 2],
    first: usize,
) -> Result<usize, CoreError> {
    let image_width = image_size[0];
    let joints = det.shape()[1];
    let files = masks_in_window(dir, first, det.shape()[0])?;
    // Decode in parallel, test the frame's points, and report which to drop.
    let drops: Vec<Result<Vec<(usize, usize)>, CoreError>> = files
        .par_iter()
        .map(|(f, p)| {
            let mask = read_mask_png(p)?;
            let (w, h) = (mask.width, mask.height);
            let s = image_width.max(1) as f32 / w as f32;
            if (h as f32 * s - image_size[1] as f32).abs() > s.max(1.0) {
                return Err(CoreError::Input {
                    path: p.clone(),
                    message: format!(
                        "mask is {w}x{h} px but the camera image is {}x{} (another aspect); masks must cover the whole image, at the camera's resolution or scaled down evenly",
                        image_size[0], image_size[1]
                    ),
                });
            }
            let mut out = Vec::new();
            for j in 0..joints {
                let (x, y) = (det[[*f, j, 0]], det[[*f, j, 1]]);
                if !(x.is_finite() && y.is_finite()) {
                    continue;
                }
                let c = ((x + 0.5) / s).floor();
                let r = ((y + 0.5) / s).floor();
                if c < 0.0 || r < 0.0 || c >= w as f32 || r >= h as f32 {
                    continue;
                }
                let on = mask.is_on(c as u32, r as u32);
                if on {
                    out.push((*f, j));
                }
            }
            Ok(out)
        })
        .collect();
    let mut n = 0;
    for d in drops {
        for (f, j) in d? {
            det[[f, j, 0]] = f32::NAN;
            det[[f, j, 1]] = f32::NAN;
            det[[f, j, 2]] = 0.0;
            n += 1;
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn frame_numbers_come_from_the_last_digit_run() {
        assert_eq!(frame_of(Path::new("masks/cam01/000123.png")), Some(123));
        assert_eq!(frame_of(Path::new("frame_7.png")), Some(7));
        assert_eq!(frame_of(Path::new("cam01_000042.png")), Some(42));
        assert_eq!(frame_of(Path::new("mask.png")), None);
    }

    #[test]
    fn png_masks_drop_points_on_human_pixels_at_any_resolution() {
        let dir = tempfile::tempdir().unwrap();
        // 1920-wide camera, masks at quarter resolution (480 x 270): human in columns 100..200.
        for f in 0..3usize {
            let mut img = image::GrayImage::new(480, 270);
            if f != 1 {
                for y in 0..270 {
                    for x in 100..200 {
                        img.put_pixel(x, y, image::Luma([255]));
                    }
                }
            }
            img.save(dir.path().join(format!("{f:06}.png"))).unwrap();
        }
        // Frame 3 has no mask file at all.
        let mut det = Array3::<f32>::zeros((4, 2, 3));
        for f in 0..4 {
            // Joint 0 on the human (x = 600 px -> mask column 150), joint 1 beside it.
            det[[f, 0, 0]] = 600.0;
            det[[f, 0, 1]] = 500.0;
            det[[f, 0, 2]] = 0.9;
            det[[f, 1, 0]] = 1000.0;
            det[[f, 1, 1]] = 500.0;
            det[[f, 1, 2]] = 0.9;
        }
        let n = drop_masked_png(&mut det, dir.path(), [1920, 1080], 0).unwrap();
        assert_eq!(
            n, 2,
            "frames 0 and 2 drop joint 0; frame 1 mask is empty; frame 3 has none"
        );
        assert!(det[[0, 0, 0]].is_nan() && det[[2, 0, 0]].is_nan());
        assert_eq!(det[[0, 0, 2]], 0.0);
        assert_eq!(det[[1, 0, 0]], 600.0);
        assert_eq!(det[[3, 0, 0]], 600.0);
        assert_eq!(det[[0, 1, 0]], 1000.0);
        // the same masks for a 4:3 camera: another aspect, refused naming both sizes
        let e = drop_masked_png(&mut det, dir.path(), [1440, 1080], 0)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mask is 480x270 px but the camera image is 1440x1080"),
            "{e}"
        );
    }

    #[test]
    fn duplicate_frames_and_unnumbered_files_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let img = image::GrayImage::new(4, 4);
        img.save(dir.path().join("000001.png")).unwrap();
        img.save(dir.path().join("frame_1.png")).unwrap();
        let e = list_masks(dir.path()).unwrap_err().to_string();
        assert!(e.contains("frame 1 has two mask files"), "{e}");
        let dir2 = tempfile::tempdir().unwrap();
        img.save(dir2.path().join("mask.png")).unwrap();
        let e = list_masks(dir2.path()).unwrap_err().to_string();
        assert!(e.contains("no frame number"), "{e}");
    }
}
