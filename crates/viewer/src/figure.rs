//! `ipet render`: headless figures (a grid of layers x frames) and videos.

use crate::camera::{bounding_sphere, CameraSpec, Orbit, ViewCamera};
use crate::data::{self, LoadOptions, Project, SkelKind};
use crate::error::{Result, ViewerError};
use crate::overlay::{Label, LabelPainter};
use crate::render::Headless;
use crate::scene::{self, SceneOptions};
use crate::style;
use image::RgbaImage;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How tiles are arranged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridMode {
    /// One row per layer, one column per frame.
    LayersByFrames,
    /// One tile per frame, all layers overlaid.
    Frames,
}

impl GridMode {
    /// Parse `layers×frames` (or `layersxframes`, `layers,frames`) or `frames`.
    pub fn parse(s: &str) -> Result<Self> {
        let t = s.to_ascii_lowercase().replace(['×', 'x', '*', ','], "x");
        match t.as_str() {
            "layersxframes" => Ok(Self::LayersByFrames),
            "frames" | "overlay" => Ok(Self::Frames),
            _ => Err(ViewerError::Usage(format!(
                "--grid `{s}`: expected layers×frames (one row per layer) or frames (layers overlaid)"
            ))),
        }
    }
}

/// Parse `--frames`: `0,30,60`, ranges `0..600` (end exclusive) and steps `0..600:30`.
pub fn parse_frames(s: &str) -> Result<Vec<usize>> {
    let bad = |p: &str| {
        ViewerError::Usage(format!(
            "--frames `{s}`: `{p}` is not a frame number or range; use e.g. 0,30,60 or 0..600:30"
        ))
    };
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if let Some((a, rest)) = part.split_once("..") {
            let (b, step) = match rest.split_once(':') {
                Some((b, st)) => (b, st.parse::<usize>().map_err(|_| bad(part))?),
                None => (rest, 1),
            };
            let a: usize = a.parse().map_err(|_| bad(part))?;
            let b: usize = b.parse().map_err(|_| bad(part))?;
            if step == 0 || b <= a {
                return Err(bad(part));
            }
            out.extend((a..b).step_by(step));
        } else {
            out.push(part.parse().map_err(|_| bad(part))?);
        }
    }
    if out.is_empty() {
        return Err(bad(s));
    }
    Ok(out)
}

/// Parse `--size WxH`.
pub fn parse_size(s: &str) -> Result<[u32; 2]> {
    let bad = || {
        ViewerError::Usage(format!(
            "--size `{s}`: expected WIDTHxHEIGHT, e.g. 1280x720"
        ))
    };
    let (w, h) = s.split_once(['x', 'X', '×']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if !(16..=8192).contains(&w) || !(16..=8192).contains(&h) {
        return Err(ViewerError::Usage(format!(
            "--size `{s}`: width and height must be within 16..8192"
        )));
    }
    Ok([w, h])
}

/// Options of [`render`].
#[derive(Debug, Clone)]
pub struct RenderOptions {
    pub inputs: Vec<PathBuf>,
    pub load: LoadOptions,
    /// Timeline frames (figure tiles, or the video's frames; empty = every frame for a video,
    /// frame 0 for a figure).
    pub frames: Vec<usize>,
    pub grid: GridMode,
    /// Tile / video size (pixels).
    pub size: [u32; 2],
    /// Figure PNG.
    pub out: Option<PathBuf>,
    /// Video (MP4 through ffmpeg; a PNG sequence when ffmpeg is absent).
    pub video: Option<PathBuf>,
    pub camera: CameraSpec,
    /// Only the hands, framed on them (like the paper's Fig. 4).
    pub hands_only: bool,
    /// What the automatic framing fits (not capture cameras or a given orbit distance).
    pub focus: Focus,
    pub scene: SceneOptions,
    /// Draw labels (layer, frame, time) on tiles.
    pub labels: bool,
    /// Render the first tile this many extra times and report the median frame time.
    pub bench_frames: usize,
}

/// What [`render`] did.
#[derive(Debug, Clone)]
pub struct RenderSummary {
    pub adapter: String,
    pub load_seconds: f64,
    pub layers: Vec<String>,
    pub timeline_frames: usize,
    pub fps: f64,
    pub notes: Vec<String>,
    pub outputs: Vec<PathBuf>,
    /// Median and 90th percentile time of one tile (ms), when benchmarking or rendering.
    pub frame_ms_median: f64,
    pub frame_ms_p90: f64,
    pub tiles: usize,
}

/// Automatic framing of a human and a dog: the camera looks along the dog -> human line
/// turned by this much (deg), from this elevation (deg). A pair seen from the side spreads
/// across a wide tile and the dog, a little nearer, is drawn larger: on the viewer's test
/// session (dog 0.9 m from the human, 640x360) the dog's box covers 3.1 % of the tile, 0.4 %
/// from the old fixed azimuth with sphere framing; 35 deg: 2.0 %, 90 deg: 2.5 %.
pub const PAIR_OFFSET_DEG: f32 = 60.0;
pub const PAIR_ELEVATION_DEG: f32 = 18.0;

/// What automatic framing fits (`ipet render --focus`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Focus {
    /// Everything drawn: the human and the dog, both as large as fits.
    #[default]
    Both,
    /// The dog's keypoints only (the human may leave the frame).
    Dog,
    /// The human's body and hands only.
    Human,
}

impl Focus {
    /// Parse `both`, `dog` or `human`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "both" => Ok(Focus::Both),
            "dog" => Ok(Focus::Dog),
            "human" => Ok(Focus::Human),
            _ => Err(ViewerError::Usage(format!(
                "--focus `{s}`: expected both, dog or human"
            ))),
        }
    }

    /// Whether points of a skeleton `kind` count for the framing.
    pub fn frames(self, kind: SkelKind) -> bool {
        match self {
            Focus::Both => true,
            Focus::Dog => matches!(kind, SkelKind::Dog | SkelKind::Points),
            Focus::Human => matches!(kind, SkelKind::Body | SkelKind::Hands),
        }
    }
}

/// The camera for a tile: capture camera, orbit or automatic framing of `frames`.
pub fn choose_camera(
    pr: &Project,
    layers: &[usize],
    frames: &[usize],
    spec: &CameraSpec,
    size: [u32; 2],
    opts: &SceneOptions,
) -> Result<(ViewCamera, Option<String>)> {
    choose_camera_focus(pr, layers, frames, spec, size, opts, Focus::Both)
}

/// [`choose_camera`] framing what `focus` names (falls back to everything drawn when the
/// focus has no finite point in these frames, e.g. `dog` on a human-only file).
pub fn choose_camera_focus(
    pr: &Project,
    layers: &[usize],
    frames: &[usize],
    spec: &CameraSpec,
    size: [u32; 2],
    opts: &SceneOptions,
    focus: Focus,
) -> Result<(ViewCamera, Option<String>)> {
    if let CameraSpec::Capture(name) = spec {
        let calib = pr
            .session
            .as_ref()
            .and_then(|s| s.calibration.as_ref().map(|c| (s, c)))
            .ok_or_else(|| {
                ViewerError::Usage(format!(
                    "--camera capture:{name} needs a session folder with calibration.toml among the inputs"
                ))
            })?;
        let cam = calib
            .1
            .cameras
            .iter()
            .find(|c| &c.name == name)
            .ok_or_else(|| {
                ViewerError::input(
                    calib.0.root.join("calibration.toml"),
                    format!(
                    "no camera `{name}` (cameras: {}); pass one of them to --camera capture:NAME",
                    calib.1.names().join(", ")
                ),
                )
            })?;
        return Ok((ViewCamera::from_capture(cam, size), Some(name.clone())));
    }
    let mut orbit = Orbit::default();
    let (az, el, dist, target) = match spec {
        CameraSpec::Orbit {
            azimuth,
            elevation,
            distance,
            target,
        } => (*azimuth, *elevation, *distance, *target),
        _ => (orbit.azimuth, orbit.elevation, None, None),
    };
    orbit.azimuth = az;
    orbit.elevation = el;
    if dist.is_none() || target.is_none() {
        let collect = |focus: Focus| {
            let mut pts: Vec<[f32; 3]> = Vec::new();
            for &li in layers {
                let l = &pr.layers[li];
                for &f in frames {
                    let Some(lf) = pr.layer_frame(l, f) else {
                        continue;
                    };
                    for p in &l.parts {
                        let on = match p.kind {
                            SkelKind::Dog | SkelKind::Points => opts.dog,
                            SkelKind::Body => opts.body,
                            SkelKind::Hands => opts.hands,
                        };
                        if on && focus.frames(p.kind) {
                            pts.extend_from_slice(p.frame(lf));
                        }
                    }
                    if opts.mesh && focus == Focus::Both {
                        if let Some(m) = &l.mesh {
                            pts.extend(m.frame(lf).iter().step_by(7));
                        }
                    }
                }
            }
            pts
        };
        let mut pts = collect(focus);
        if bounding_sphere(pts.iter()).is_none() {
            pts = collect(Focus::Both);
        }
        if focus == Focus::Both && matches!(spec, CameraSpec::Auto) {
            // see the pair from the side, the dog a little nearer (PAIR_OFFSET_DEG)
            let centre = |k: Focus| bounding_sphere(collect(k).iter()).map(|(c, _)| c);
            if let (Some(d), Some(h)) = (centre(Focus::Dog), centre(Focus::Human)) {
                let v = d - h;
                if v.truncate().length() > 0.2 {
                    orbit.azimuth = v.y.atan2(v.x).to_degrees() + PAIR_OFFSET_DEG;
                    orbit.elevation = PAIR_ELEVATION_DEG;
                }
            }
        }
        let v: Vec<glam::Vec3> = pts.iter().map(|p| glam::Vec3::from(*p)).collect();
        orbit.frame_points(&v, size[0] as f32 / size[1] as f32);
    }
    if let Some(d) = dist {
        orbit.distance = d;
    }
    if let Some(t) = target {
        orbit.target = t;
    }
    Ok((orbit.camera(size), None))
}

fn write_png(path: &Path, img: &RgbaImage) -> Result<()> {
    ipet_core::fsutil::write_atomic(path, |f| {
        let mut w = std::io::BufWriter::new(f);
        image::codecs::png::PngEncoder::new(&mut w)
            .write_image_rgba(img)
            .map_err(std::io::Error::other)?;
        w.flush()
    })?;
    Ok(())
}

trait PngRgba {
    fn write_image_rgba(self, img: &RgbaImage) -> image::ImageResult<()>;
}

impl<W: std::io::Write> PngRgba for image::codecs::png::PngEncoder<W> {
    fn write_image_rgba(self, img: &RgbaImage) -> image::ImageResult<()> {
        use image::ImageEncoder;
        self.write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgba8,
        )
    }
}

/// Save an RGBA image as PNG atomically.
pub fn save_png(path: &Path, img: &RgbaImage) -> Result<()> {
    write_png(path, img).map_err(|e| ViewerError::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// The legend of a tile: per drawn layer a swatch of what is drawn (the dog in the layer's
/// colour, the human in its paler shade; left joints lighter, right darker), and the
/// detection colours in a capture view.
pub fn legend(
    pr: &Project,
    layers: &[usize],
    opts: &SceneOptions,
    detected: &[SkelKind],
) -> Vec<Label> {
    let mut out = Vec::new();
    for &li in layers {
        let Some(l) = pr.layers.get(li) else {
            continue;
        };
        let has = |k: SkelKind| l.parts.iter().any(|p| p.kind == k);
        if opts.dog && (has(SkelKind::Dog) || has(SkelKind::Points)) {
            out.push(Label::legend(
                style::part_color(l.color, SkelKind::Dog),
                &format!("{} dog", l.name),
            ));
        }
        if (opts.body && has(SkelKind::Body)) || (opts.hands && has(SkelKind::Hands)) {
            out.push(Label::legend(
                style::part_color(l.color, SkelKind::Body),
                &format!("{} human", l.name),
            ));
        }
        if opts.mesh && l.mesh.is_some() && !has(SkelKind::Dog) && !has(SkelKind::Body) {
            out.push(Label::legend(l.color, &format!("{} mesh", l.name)));
        }
    }
    if let Some(l) = opts
        .context_human
        .filter(|h| !layers.contains(h))
        .and_then(|h| pr.layers.get(h))
    {
        if opts.body || opts.hands {
            out.push(Label::legend(
                style::part_color(l.color, SkelKind::Body),
                &format!("{} human", l.name),
            ));
        }
    }
    if !out.is_empty() {
        out.push(Label {
            text: "left light / right dark".into(),
            anchor: egui::Align2::RIGHT_TOP,
            swatch: None,
        });
    }
    if opts.detections {
        if detected
            .iter()
            .any(|k| matches!(k, SkelKind::Dog | SkelKind::Points))
            && opts.dog
        {
            out.push(Label::legend(style::DETECTION_DOG, "2D dog"));
        }
        if detected.contains(&SkelKind::Body) && opts.body {
            out.push(Label::legend(style::DETECTION_BODY, "2D human"));
        }
        if detected.contains(&SkelKind::Hands) && opts.hands {
            out.push(Label::legend(style::DETECTION_HANDS, "2D hands"));
        }
    }
    out
}

/// Render one tile: layers `layers` at timeline frame `f` with a label.
#[allow(clippy::too_many_arguments)]
pub fn render_tile(
    hl: &mut Headless,
    labels: Option<&mut LabelPainter>,
    pr: &mut Project,
    layers: &[usize],
    f: usize,
    cam: &ViewCamera,
    capture: Option<&str>,
    opts: &SceneOptions,
    title: &str,
) -> Result<RgbaImage> {
    let list = scene::build(pr, layers, f, cam, capture, opts);
    // the skeletons the capture camera has detections of (for the legend)
    let detected: Vec<SkelKind> = match (capture, pr.session.as_mut()) {
        (Some(name), Some(s)) => s
            .detections(name)
            .map(|d| d.parts.iter().map(|p| p.0).collect())
            .unwrap_or_default(),
        _ => Vec::new(),
    };
    let mut img = render_tile_list(
        hl, labels, pr, layers, f, cam, capture, opts, title, &list, &detected,
    )?;
    // the recorded frame behind a capture camera's view
    if let (Some(name), true) = (capture, opts.video) {
        if let Some((file, t0)) = pr
            .session
            .as_ref()
            .and_then(|s| crate::backdrop::find(&s.root, name))
        {
            let fps = crate::backdrop::video_fps(&file).unwrap_or(30.0);
            if let Some(v) = crate::backdrop::frame_at(&file, t0 + pr.time(f), fps, cam.size) {
                let c = if opts.dark {
                    [24, 26, 32]
                } else {
                    [250, 250, 250]
                };
                crate::backdrop::composite(&mut img, &v, c);
            }
        }
    }
    Ok(img)
}

/// Opacity of each generated sample when several are overlaid in one tile (`--grid frames`):
/// four ghosts on the same spot add up to ~0.9, one alone stays visibly apart from the
/// opaque ground truth.
pub const GHOST_ALPHA: f32 = 0.45;

/// For a tile of one generated layer beside a loaded ground truth: its dog's MPJPE against
/// the ground truth at this frame and over the clip, e.g. `  dog MPJPE vs gt 412 mm (clip 380)`.
pub fn mpjpe_note(pr: &Project, layers: &[usize], f: usize) -> String {
    let (Some(gt), [l]) = (crate::data::gt_layer(pr), layers) else {
        return String::new();
    };
    if *l == gt || !pr.layers[*l].name.starts_with("gen") {
        return String::new();
    }
    let now = crate::data::layer_mpjpe(pr, *l, gt, f)
        .into_iter()
        .find(|(k, _)| *k == SkelKind::Dog)
        .map(|(_, e)| e);
    match (now, crate::data::clip_mpjpe(pr, *l, gt, SkelKind::Dog)) {
        (Some(e), Some(c)) => format!(
            "   dog MPJPE vs gt {:.0} mm (clip {:.0})",
            1000.0 * e,
            1000.0 * c
        ),
        (None, Some(c)) => format!("   dog MPJPE vs gt: clip {:.0} mm", 1000.0 * c),
        _ => String::new(),
    }
}

#[allow(clippy::too_many_arguments)]
fn render_tile_list(
    hl: &mut Headless,
    labels: Option<&mut LabelPainter>,
    pr: &Project,
    layers: &[usize],
    f: usize,
    cam: &ViewCamera,
    capture: Option<&str>,
    opts: &SceneOptions,
    title: &str,
    list: &scene::DrawList,
    detected: &[SkelKind],
) -> Result<RgbaImage> {
    match labels {
        Some(lp) => {
            // a capture view says which camera it is (the layers are in the legend too)
            let title = match capture {
                Some(c) => format!("{title} | camera {c}"),
                None => title.to_string(),
            };
            let mut bottom = format!("frame {f}  t = {:.2} s", pr.time(f));
            bottom.push_str(&mpjpe_note(pr, layers, f));
            let mut text = vec![Label::top_left(&title), Label::bottom_left(&bottom)];
            text.extend(legend(pr, layers, opts, detected));
            hl.render_with(cam, list, |gpu, enc, view, size| {
                lp.paint(gpu, enc, view, size, &text, opts.dark)
            })
        }
        None => hl.render(cam, list),
    }
}

/// `ipet render`: load, render the tiles, write the figure and/or video.
pub fn render(opts: &RenderOptions, progress: &dyn Fn(usize, usize)) -> Result<RenderSummary> {
    if opts.out.is_none() && opts.video.is_none() && opts.bench_frames == 0 {
        return Err(ViewerError::Usage(
            "nothing to write: pass --out fig.png and/or --video out.mp4".into(),
        ));
    }
    let t0 = Instant::now();
    let mut pr = data::load(&opts.inputs, &opts.load)?;
    let load_seconds = t0.elapsed().as_secs_f64();
    let mut sopts = opts.scene.clone();
    if opts.hands_only {
        sopts.dog = false;
        sopts.body = false;
        sopts.hands = true;
        sopts.grid = false;
        sopts.mesh = false;
        if !pr.layers.iter().any(|l| l.part(SkelKind::Hands).is_some()) {
            return Err(ViewerError::Usage(
                "--hands-only: no loaded layer has hands (gt/human.npz `hands` or a 42-joint npz)"
                    .into(),
            ));
        }
    }
    let layers: Vec<usize> = (0..pr.layers.len()).collect();
    let mut notes = pr.notes.clone();
    let figure_frames: Vec<usize> = if opts.frames.is_empty() {
        vec![0]
    } else {
        opts.frames.clone()
    };
    for &f in &figure_frames {
        if f >= pr.frames {
            return Err(ViewerError::Usage(format!(
                "--frames: frame {f} is past the end of the timeline ({} frames at {} fps)",
                pr.frames, pr.fps
            )));
        }
    }
    let mut hl = Headless::new()?;
    let mut lp = if opts.labels {
        Some(LabelPainter::new(&hl.gpu.device))
    } else {
        None
    };
    let mut outputs = Vec::new();
    let mut times = Vec::new();
    let size = opts.size;
    let (cam, capture) = choose_camera_focus(
        &pr,
        &layers,
        &figure_frames,
        &opts.camera,
        size,
        &sopts,
        opts.focus,
    )?;
    if let Some(c) = &capture {
        let cs = pr
            .session
            .as_ref()
            .and_then(|s| s.calibration.as_ref())
            .and_then(|cal| cal.cameras.iter().find(|k| &k.name == c))
            .map(|k| k.size);
        if let Some(cs) = cs {
            let a = cs[0] as f64 / cs[1] as f64;
            let b = size[0] as f64 / size[1] as f64;
            if (a - b).abs() > 0.01 {
                notes.push(format!(
                    "camera {c} is {}x{} but --size is {}x{}: the image is stretched; pass a size with the same aspect",
                    cs[0], cs[1], size[0], size[1]
                ));
            }
        }
    }
    let mut tiles = 0usize;
    if let Some(out) = &opts.out {
        let rows: Vec<(String, Vec<usize>)> = match opts.grid {
            GridMode::LayersByFrames => pr
                .layers
                .iter()
                .enumerate()
                .map(|(i, l)| (l.name.clone(), vec![i]))
                .collect(),
            GridMode::Frames => vec![(
                pr.layers
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(" + "),
                layers.clone(),
            )],
        };
        let cols = figure_frames.len() as u64;
        let (w, h) = (
            u64::from(size[0]) * cols,
            u64::from(size[1]) * rows.len() as u64,
        );
        // a figure is one RGBA image in memory: refuse what cannot be held or written as PNG
        const MAX_BYTES: u64 = 2 << 30;
        if w > 65_535 || h > 65_535 || w * h * 4 > MAX_BYTES {
            return Err(ViewerError::Usage(format!(
                "{}: a figure of {} x {} tiles of {}x{} px is {w}x{h} px ({:.1} GB in memory); at most 65535 px a side and {:.0} GB: pass fewer --frames, a smaller --size, or --video",
                out.display(),
                rows.len(),
                cols,
                size[0],
                size[1],
                (w * h * 4) as f64 / 1e9,
                MAX_BYTES as f64 / 1e9
            )));
        }
        let mut fig = RgbaImage::new(w as u32, h as u32);
        let total = rows.len() * figure_frames.len();
        // rows without a human (generated dogs) draw the first layer's human that has one:
        // the interaction is judged with the human it answers
        let human_layer = pr.layers.iter().position(|l| {
            l.parts
                .iter()
                .any(|p| matches!(p.kind, SkelKind::Body | SkelKind::Hands))
        });
        for (r, (name, ls)) in rows.iter().enumerate() {
            let has_human = ls.iter().any(|&i| {
                pr.layers[i]
                    .parts
                    .iter()
                    .any(|p| matches!(p.kind, SkelKind::Body | SkelKind::Hands))
            });
            // several generated samples overlaid: ghosted over the opaque ground truth
            let gens = ls
                .iter()
                .filter(|&&i| pr.layers[i].name.starts_with("gen"))
                .count();
            let row_opts = SceneOptions {
                context_human: if has_human { None } else { human_layer },
                ghost: if gens >= 2 { GHOST_ALPHA } else { sopts.ghost },
                ..sopts.clone()
            };
            for (c, &f) in figure_frames.iter().enumerate() {
                let t = Instant::now();
                let tile = render_tile(
                    &mut hl,
                    lp.as_mut(),
                    &mut pr,
                    ls,
                    f,
                    &cam,
                    capture.as_deref(),
                    &row_opts,
                    name,
                )?;
                times.push(t.elapsed().as_secs_f64() * 1e3);
                image::imageops::replace(
                    &mut fig,
                    &tile,
                    (c as u32 * size[0]) as i64,
                    (r as u32 * size[1]) as i64,
                );
                tiles += 1;
                progress(tiles, total);
            }
        }
        save_png(out, &fig)?;
        outputs.push(out.clone());
    }
    if opts.bench_frames > 0 {
        times.clear();
        let f = figure_frames[0];
        for _ in 0..opts.bench_frames {
            let t = Instant::now();
            let list = scene::build(&mut pr, &layers, f, &cam, capture.as_deref(), &sopts);
            hl.render(&cam, &list)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    if let Some(video) = &opts.video {
        let frames: Vec<usize> = if opts.frames.is_empty() {
            (0..pr.frames).collect()
        } else {
            opts.frames.clone()
        };
        let (vcam, vcap) = choose_camera_focus(
            &pr,
            &layers,
            &frames,
            &opts.camera,
            size,
            &sopts,
            opts.focus,
        )?;
        let written = write_video(
            &mut hl,
            lp.as_mut(),
            &mut pr,
            &layers,
            &frames,
            &vcam,
            vcap.as_deref(),
            &sopts,
            video,
            &mut notes,
            progress,
        )?;
        outputs.push(written);
    }
    let (median, p90) = percentiles(&mut times);
    Ok(RenderSummary {
        adapter: hl.adapter().to_string(),
        load_seconds,
        layers: pr.layers.iter().map(|l| l.name.clone()).collect(),
        timeline_frames: pr.frames,
        fps: pr.fps,
        notes,
        outputs,
        frame_ms_median: median,
        frame_ms_p90: p90,
        tiles,
    })
}

fn percentiles(t: &mut [f64]) -> (f64, f64) {
    if t.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    t.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| t[((t.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.9))
}

#[allow(clippy::too_many_arguments)]
fn write_video(
    hl: &mut Headless,
    mut lp: Option<&mut LabelPainter>,
    pr: &mut Project,
    layers: &[usize],
    frames: &[usize],
    cam: &ViewCamera,
    capture: Option<&str>,
    opts: &SceneOptions,
    out: &Path,
    notes: &mut Vec<String>,
    progress: &dyn Fn(usize, usize),
) -> Result<PathBuf> {
    let title = pr
        .layers
        .iter()
        .map(|l| l.name.as_str())
        .collect::<Vec<_>>()
        .join(" + ");
    let size = cam.size;
    let have_ffmpeg = std::process::Command::new("ffmpeg")
        .arg("-version")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    let oerr = |p: &Path, m: String| ViewerError::Output {
        path: p.to_path_buf(),
        message: m,
    };
    if !have_ffmpeg {
        let dir = out.with_extension("frames");
        std::fs::create_dir_all(&dir).map_err(|e| oerr(&dir, e.to_string()))?;
        for (i, &f) in frames.iter().enumerate() {
            let img = render_tile(
                hl,
                lp.as_deref_mut(),
                pr,
                layers,
                f,
                cam,
                capture,
                opts,
                &title,
            )?;
            save_png(&dir.join(format!("frame_{i:06}.png")), &img)?;
            progress(i + 1, frames.len());
        }
        notes.push(format!(
            "ffmpeg not found: wrote a PNG sequence to {} (install ffmpeg for MP4)",
            dir.display()
        ));
        return Ok(dir);
    }
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| oerr(dir, e.to_string()))?;
    let tmp = dir.join(format!(
        ".ipet-tmp-{}.{}",
        out.file_name().and_then(|n| n.to_str()).unwrap_or("video"),
        out.extension().and_then(|e| e.to_str()).unwrap_or("mp4")
    ));
    let mut child = std::process::Command::new("ffmpeg")
        .args([
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgba",
            "-s",
        ])
        .arg(format!("{}x{}", size[0], size[1]))
        .arg("-r")
        .arg(format!("{}", pr.fps))
        .args([
            "-i",
            "-",
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-pix_fmt",
            "yuv420p",
        ])
        .args(["-c:v", "libx264", "-preset", "veryfast", "-crf", "20"])
        .arg(&tmp)
        .stdin(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| oerr(out, format!("cannot start ffmpeg: {e}")))?;
    let result = (|| -> Result<()> {
        let stdin = child
            .stdin
            .as_mut()
            .ok_or_else(|| oerr(out, "ffmpeg stdin unavailable".into()))?;
        for (i, &f) in frames.iter().enumerate() {
            let img = render_tile(
                hl,
                lp.as_deref_mut(),
                pr,
                layers,
                f,
                cam,
                capture,
                opts,
                &title,
            )?;
            stdin
                .write_all(img.as_raw())
                .map_err(|e| oerr(out, format!("ffmpeg stopped reading: {e}")))?;
            progress(i + 1, frames.len());
        }
        Ok(())
    })();
    drop(child.stdin.take());
    let status = child
        .wait()
        .map_err(|e| oerr(out, format!("ffmpeg failed: {e}")))?;
    result?;
    if !status.success() {
        let _ = std::fs::remove_file(&tmp);
        return Err(oerr(out, format!("ffmpeg exited with {status}")));
    }
    std::fs::rename(&tmp, out).map_err(|e| oerr(out, e.to_string()))?;
    Ok(out.to_path_buf())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn frames_and_sizes_parse_exactly() {
        assert_eq!(parse_frames("0,30,60").unwrap(), vec![0, 30, 60]);
        assert_eq!(parse_frames("0..10:4, 20").unwrap(), vec![0, 4, 8, 20]);
        assert!(parse_frames("5..5").is_err());
        assert!(parse_frames("a").is_err());
        assert_eq!(parse_size("1280x720").unwrap(), [1280, 720]);
        assert!(parse_size("1280").is_err());
        assert!(parse_size("0x720").is_err());
        assert_eq!(
            GridMode::parse("layers×frames").unwrap(),
            GridMode::LayersByFrames
        );
        assert_eq!(
            GridMode::parse("layersxframes").unwrap(),
            GridMode::LayersByFrames
        );
        assert_eq!(GridMode::parse("frames").unwrap(), GridMode::Frames);
        assert!(GridMode::parse("cols").is_err());
    }
}
