//! The figures of `ipet stats`, drawn on the CPU with plotters (no GPU needed) in egui's
//! bundled Ubuntu font.

use super::DatasetStats;
use crate::error::{Result, ViewerError};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};
use std::sync::Once;

const FONT: &str = "ipet-sans";
const W: u32 = 1280;
const H: u32 = 720;

fn font_ready() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the bytes are a valid TTF compiled into egui; a failure only loses the text
        let _ = plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

/// Colour `i` of `n`: evenly spaced hues, alternating lightness so neighbours differ.
pub fn palette(i: usize, n: usize) -> RGBColor {
    let h = i as f64 / n.max(1) as f64;
    let l = if i.is_multiple_of(2) { 0.42 } else { 0.58 };
    let c = HSLColor(h, 0.75, l).to_rgba();
    RGBColor(c.0, c.1, c.2)
}

fn err(path: &Path, e: impl std::fmt::Display) -> ViewerError {
    ViewerError::Output {
        path: path.to_path_buf(),
        message: format!("drawing the figure failed: {e}"),
    }
}

/// Draws with `draw` on a white W x H canvas and writes the PNG atomically.
fn figure(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> std::result::Result<(), String>,
) -> Result<PathBuf> {
    font_ready();
    let mut buf = vec![255u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        draw(&root).map_err(|e| err(path, e))?;
        root.present().map_err(|e| err(path, e))?;
    }
    let rgba: Vec<u8> = buf
        .chunks(3)
        .flat_map(|p| [p[0], p[1], p[2], 255])
        .collect();
    let img =
        image::RgbaImage::from_raw(size.0, size.1, rgba).ok_or_else(|| err(path, "buffer size"))?;
    crate::figure::save_png(path, &img)?;
    Ok(path.to_path_buf())
}

fn s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Fig. 6a: per-bone mean length (mm) grouped by breed.
pub fn bones(st: &DatasetStats, path: &Path) -> Result<PathBuf> {
    let breeds: Vec<(&String, &super::BreedStats)> = st.breeds.iter().collect();
    let nb = st.bones.len();
    let xmax = breeds
        .iter()
        .flat_map(|(_, b)| b.mean_bone_lengths_m.iter())
        .filter(|v| v.is_finite())
        .fold(0.0f64, |a, &b| a.max(b))
        * 1000.0
        * 1.35;
    let xmax = if xmax > 0.0 { xmax } else { 1.0 };
    let h = (120 + nb as u32 * (10 + 4 * breeds.len() as u32).max(28)).clamp(H, 2400);
    figure(path, (W, h), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Mean {} bone length by breed ({} clips)",
                    st.skeleton,
                    st.clips.len()
                ),
                (FONT, 26),
            )
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(170)
            .build_cartesian_2d(0f64..xmax, 0f64..nb as f64)
            .map_err(s)?;
        let names = st.bones.clone();
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(nb * 2 + 1)
            .y_label_formatter(&|y| centre_label(&names, nb, *y, true))
            .x_desc("length (mm)")
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 17))
            .light_line_style(WHITE)
            .draw()
            .map_err(s)?;
        let n = breeds.len().max(1);
        let w = 0.8 / n as f64;
        for (bi, (name, b)) in breeds.iter().enumerate() {
            let c = palette(bi, n);
            chart
                .draw_series(
                    b.mean_bone_lengths_m
                        .iter()
                        .enumerate()
                        .filter(|(_, v)| v.is_finite())
                        .map(|(k, v)| {
                            // bone k from the top
                            let y1 = (nb - k) as f64 - 0.1 - bi as f64 * w;
                            Rectangle::new([(0.0, y1 - w), (1000.0 * v, y1)], c.filled())
                        }),
                )
                .map_err(s)?
                .label(format!("{name} ({})", b.clips))
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 12, y + 6)], c.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()
            .map_err(s)?;
        Ok(())
    })
}

/// The label of the row / column whose centre is at `v` (`names[k]` spans `[k, k + 1)`, from
/// the top when `top_down`), else empty: plotters asks for evenly spaced ticks.
fn centre_label(names: &[String], n: usize, v: f64, top_down: bool) -> String {
    let k = v.floor();
    if (v - k - 0.5).abs() > 0.26 || k < 0.0 {
        return String::new();
    }
    let k = k as usize;
    let i = if top_down {
        n.checked_sub(k + 1)
    } else {
        Some(k)
    };
    i.and_then(|i| names.get(i)).cloned().unwrap_or_default()
}

fn extent(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    (lo - pad, hi + pad)
}

/// Fig. 6b: the clips' bone-length vectors on their first two principal axes, one colour per
/// dog.
pub fn embedding(st: &DatasetStats, path: &Path) -> Result<PathBuf> {
    let pts: Vec<(&super::ClipStats, [f64; 2])> = st
        .clips
        .iter()
        .filter_map(|c| c.embedding.map(|e| (c, e)))
        .collect();
    let (x0, x1) = extent(pts.iter().map(|p| p.1[0]));
    let (y0, y1) = extent(pts.iter().map(|p| p.1[1]));
    let n = st.dogs.len().max(1);
    figure(path, (W, H), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Per-clip bone lengths, PCA ({} of {} clips); silhouette of the dogs {}",
                    pts.len(),
                    st.clips.len(),
                    st.silhouette.map_or("–".into(), |v| format!("{v:.2}"))
                ),
                (FONT, 24),
            )
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(s)?;
        chart
            .configure_mesh()
            .light_line_style(RGBColor(238, 238, 238))
            .x_desc(format!("PC1 ({:.0} %)", 100.0 * st.explained[0]))
            .y_desc(format!("PC2 ({:.0} %)", 100.0 * st.explained[1]))
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(s)?;
        for (di, d) in st.dogs.iter().enumerate() {
            let c = palette(di, n);
            let mine: Vec<(f64, f64)> = pts
                .iter()
                .filter(|(cl, _)| cl.dog == d.id)
                .map(|(_, e)| (e[0], e[1]))
                .collect();
            if mine.is_empty() {
                continue;
            }
            let series = chart
                .draw_series(mine.into_iter().map(|p| Circle::new(p, 6, c.filled())))
                .map_err(s)?;
            if n <= 24 {
                series
                    .label(format!("{} ({})", d.id, d.breed))
                    .legend(move |(x, y)| Circle::new((x + 6, y), 5, c.filled()));
            }
        }
        if n <= 24 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 13))
                .draw()
                .map_err(s)?;
        }
        Ok(())
    })
}

/// Cluster separation: the mean silhouette of each dog's clips (bars; 1 = tight and distinct,
/// 0 = overlapping another dog).
pub fn separation(st: &DatasetStats, path: &Path) -> Result<PathBuf> {
    let n = st.dogs.len();
    let lo = st
        .dogs
        .iter()
        .filter_map(|d| d.silhouette)
        .fold(0.0f64, f64::min)
        .min(0.0)
        - 0.05;
    let h = (140 + 30 * n as u32).clamp(360, 2400);
    figure(path, (W, h), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Dog separation by bone lengths: mean silhouette {}",
                    st.silhouette
                        .map_or("- (fewer than two dogs)".into(), |v| format!("{v:.2}"))
                ),
                (FONT, 24),
            )
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(260)
            .build_cartesian_2d(lo..1.0, 0f64..n.max(1) as f64)
            .map_err(s)?;
        let labels: Vec<String> = st
            .dogs
            .iter()
            .map(|d| format!("{} {} ({})", d.id, d.breed, d.clips))
            .collect();
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(n * 2 + 1)
            .y_label_formatter(&|y| centre_label(&labels, n, *y, true))
            .x_desc("silhouette of the dog's clips (1: tight and apart from every other dog; 0: overlapping)")
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .light_line_style(WHITE)
            .draw()
            .map_err(s)?;
        chart
            .draw_series(st.dogs.iter().enumerate().filter_map(|(k, d)| {
                d.silhouette.map(|v| {
                    let y = (n - k) as f64;
                    Rectangle::new([(0.0, y - 0.85), (v, y - 0.15)], palette(k, n).filled())
                })
            }))
            .map_err(s)?;
        Ok(())
    })
}

/// Viridis-like ramp for a rate in [0, 1].
fn ramp(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let x = t * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    RGBColor(
        (a.0 + f * (b.0 - a.0)) as u8,
        (a.1 + f * (b.1 - a.1)) as u8,
        (a.2 + f * (b.2 - a.2)) as u8,
    )
}

/// Detection rate per camera (rows) and dog keypoint (columns), with the value in each cell.
pub fn detections(st: &DatasetStats, path: &Path) -> Result<PathBuf> {
    let cams: Vec<(&String, &super::CameraStats)> = st.cameras.iter().collect();
    let (nc, nk) = (cams.len(), st.keypoints.len());
    let w = (260 + 90 * nc as u32).clamp(720, 2400);
    figure(path, (w, 180 + 30 * nk as u32), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("{} keypoint detection rate (%) per camera", st.skeleton),
                (FONT, 24),
            )
            .margin(12)
            .x_label_area_size(60)
            .y_label_area_size(110)
            .build_cartesian_2d(0f64..nc.max(1) as f64, 0f64..nk as f64)
            .map_err(s)?;
        let kp = st.keypoints.clone();
        let cn: Vec<String> = cams
            .iter()
            .map(|(n, c)| match c.masked_fraction() {
                Some(m) => format!("{n} ({:.0}% on mask)", 100.0 * m),
                None => (*n).clone(),
            })
            .collect();
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(nc * 2 + 1)
            .y_labels(nk * 2 + 1)
            .x_label_formatter(&|x| centre_label(&cn, nc, *x, false))
            .y_label_formatter(&|y| centre_label(&kp, nk, *y, true))
            .label_style((FONT, 13))
            .draw()
            .map_err(s)?;
        for (ci, (_, c)) in cams.iter().enumerate() {
            let rates = c.rates();
            let x = ci as f64;
            chart
                .draw_series(rates.iter().enumerate().map(|(k, &v)| {
                    let y = (nk - k - 1) as f64;
                    Rectangle::new([(x, y), (x + 1.0, y + 1.0)], ramp(v).filled())
                }))
                .map_err(s)?;
            chart
                .draw_series(rates.iter().enumerate().map(|(k, &v)| {
                    let col: &'static RGBColor = if v > 0.6 { &BLACK } else { &WHITE };
                    let y = (nk - k - 1) as f64;
                    Text::new(
                        format!("{:.0}", 100.0 * v),
                        (x + 0.4, y + 0.7),
                        TextStyle::from((FONT, 14).into_font()).color(col),
                    )
                }))
                .map_err(s)?;
        }
        Ok(())
    })
}

/// Histogram of the reprojection error of the measured triangulated points, with the median
/// and the 90th percentile marked.
pub fn reprojection(st: &DatasetStats, path: &Path) -> Result<PathBuf> {
    let mut v = st.reprojection_px.clone();
    let top = super::compute::quantile(&mut v, 0.99).max(1.0);
    let bins = 60usize;
    let bw = top / bins as f64;
    let mut count = vec![0u64; bins];
    for &e in &st.reprojection_px {
        if e <= top {
            count[((e / bw) as usize).min(bins - 1)] += 1;
        }
    }
    let total = st.reprojection_px.len().max(1) as f64;
    let ymax = count.iter().copied().max().unwrap_or(1) as f64 / total * 1.15;
    let (med, p90) = (
        st.reprojection_median_px.unwrap_or(f64::NAN),
        st.reprojection_p90_px.unwrap_or(f64::NAN),
    );
    figure(path, (W, H), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Reprojection error of {} points estimated from detections: median {med:.1} px, p90 {p90:.1} px",
                    st.reprojection_px.len()
                ),
                (FONT, 24),
            )
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..top, 0f64..ymax.max(1e-6))
            .map_err(s)?;
        chart
            .configure_mesh()
            .light_line_style(RGBColor(238, 238, 238))
            .x_desc("reprojection error (px; up to the 99th percentile)")
            .y_desc("fraction of points")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(s)?;
        let blue = RGBColor(59, 82, 139);
        chart
            .draw_series(count.iter().enumerate().map(|(i, &c)| {
                Rectangle::new(
                    [
                        (i as f64 * bw, 0.0),
                        ((i + 1) as f64 * bw, c as f64 / total),
                    ],
                    blue.filled(),
                )
            }))
            .map_err(s)?;
        for (x, name, col) in [(med, "median", RED), (p90, "p90", BLACK)] {
            if x.is_finite() {
                chart
                    .draw_series(LineSeries::new([(x, 0.0), (x, ymax)], col.stroke_width(2)))
                    .map_err(s)?
                    .label(format!("{name} {x:.1} px"))
                    .legend(move |(a, b)| {
                        PathElement::new([(a, b), (a + 16, b)], col.stroke_width(2))
                    });
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()
            .map_err(s)?;
        Ok(())
    })
}
