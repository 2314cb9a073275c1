//! Snapshot comparison shared by the viewer's tests: `IPET_UPDATE_SNAPSHOTS=1` rewrites
//! `tests/snapshots/<name>.png`; on a mismatch the new image and a diff image are written to
//! `target/snapshot-diffs/`.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)]

use image::{Rgba, RgbaImage};
use std::path::PathBuf;
use viewer::figure;

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Compares `img` with the stored snapshot `name`: at most `max_frac` of the pixels may
/// differ by more than 24 levels in a channel.
pub fn snapshot(name: &str, img: &RgbaImage, max_frac: f64) {
    let path = manifest()
        .join("tests/snapshots")
        .join(format!("{name}.png"));
    if std::env::var("IPET_UPDATE_SNAPSHOTS").as_deref() == Ok("1") {
        figure::save_png(&path, img).unwrap();
        eprintln!("updated {}", path.display());
        return;
    }
    let want = image::open(&path)
        .unwrap_or_else(|e| {
            panic!(
                "{}: {e}; create it with IPET_UPDATE_SNAPSHOTS=1",
                path.display()
            )
        })
        .to_rgba8();
    assert_eq!(want.dimensions(), img.dimensions(), "{name}: size changed");
    let mut diff = RgbaImage::new(img.width(), img.height());
    let mut bad = 0usize;
    for (x, y, p) in img.enumerate_pixels() {
        let q = want.get_pixel(x, y);
        let d = (0..3)
            .map(|i| (p[i] as i32 - q[i] as i32).abs())
            .max()
            .unwrap_or(0);
        if d > 24 {
            bad += 1;
            diff.put_pixel(x, y, Rgba([255, 0, 0, 255]));
        } else {
            let g = (p[0] as u32 + p[1] as u32 + p[2] as u32) / 12;
            diff.put_pixel(x, y, Rgba([g as u8, g as u8, g as u8, 255]));
        }
    }
    let frac = bad as f64 / (img.width() * img.height()) as f64;
    if frac > max_frac {
        let out = manifest().join("../../target/snapshot-diffs");
        std::fs::create_dir_all(&out).unwrap();
        figure::save_png(&out.join(format!("{name}.new.png")), img).unwrap();
        figure::save_png(&out.join(format!("{name}.diff.png")), &diff).unwrap();
        panic!(
            "{name}: {:.3}% of pixels differ (allowed {:.3}%); see {}/{name}.diff.png; if the change is intended, rerun with IPET_UPDATE_SNAPSHOTS=1",
            frac * 100.0,
            max_frac * 100.0,
            out.display()
        );
    }
}
