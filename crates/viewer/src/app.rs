//! `ipet view`: the interactive viewer (eframe + egui + wgpu).
//!
//! The 3D views are rendered offscreen with the same pipelines as `ipet render`
//! ([`SceneRenderer`]) into textures that egui shows, so what is seen on screen and what
//! lands in a figure are the same pixels.

use crate::camera::{bounding_sphere, Orbit, ViewCamera};
use crate::data::{self, LoadOptions, Project, SkelKind};
use crate::error::{Result, ViewerError};
use crate::figure::save_png;
use crate::render::{Offscreen, SceneRenderer};
use crate::scene::{self, ColorBy, SceneOptions};
use egui::{Color32, Key, Pos2, Rect, Sense, Stroke, Vec2};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Options of [`run`].
#[derive(Debug, Clone, Default)]
pub struct ViewOptions {
    pub inputs: Vec<PathBuf>,
    pub load: LoadOptions,
    /// Start playing immediately.
    pub play: bool,
    /// Take an in-app screenshot after this many drawn frames ...
    pub screenshot_after: Option<usize>,
    /// ... and write it here (PNG).
    pub screenshot: Option<PathBuf>,
    /// Quit after the screenshot (or after `screenshot_after` frames).
    pub exit: bool,
    /// Initial window size (logical pixels); default: last session's, else 1280x800.
    pub window: Option<[f32; 2]>,
}

/// What a viewer session did (for benchmarks and tests).
#[derive(Debug, Clone, Default)]
pub struct ViewReport {
    /// Frames drawn.
    pub frames_drawn: usize,
    /// Median and 90th percentile time between drawn frames while playing (ms).
    pub frame_ms_median: f64,
    pub frame_ms_p90: f64,
    /// Adapter used.
    pub adapter: String,
    /// Screenshot written.
    pub screenshot: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LoopMode {
    Off,
    All,
    Selection,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ViewMode {
    Orbit,
    Capture(usize),
    CaptureGrid,
}

/// Settings remembered between sessions (`~/.config/ipet/viewer.toml`, or
/// `$IPET_VIEWER_CONFIG`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Settings {
    window: [f32; 2],
    side_panel: f32,
    speed: f32,
    loop_mode: String,
    split: bool,
    grid: bool,
    hands: bool,
    mesh: bool,
    capsules: bool,
    dark: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            window: [1280.0, 800.0],
            side_panel: 260.0,
            speed: 1.0,
            loop_mode: "all".into(),
            split: false,
            grid: true,
            hands: true,
            mesh: true,
            capsules: false,
            dark: true,
        }
    }
}

fn settings_path() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("IPET_VIEWER_CONFIG") {
        return Some(PathBuf::from(p));
    }
    let base = std::env::var_os("XDG_CONFIG_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))?;
    Some(base.join("ipet").join("viewer.toml"))
}

fn load_settings() -> Settings {
    settings_path()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| toml::from_str(&t).ok())
        .unwrap_or_default()
}

fn save_settings(s: &Settings) {
    if let (Some(p), Ok(text)) = (settings_path(), toml::to_string(s)) {
        // Best effort: a read-only home must not stop the viewer.
        let _ = ipet_core::fsutil::write_string_atomic(&p, &text);
    }
}

/// Colours of the timeline (the smoke test looks for them).
pub const WAVEFORM_COLOR: Color32 = Color32::from_rgb(90, 170, 255);
pub const PLAYHEAD_COLOR: Color32 = Color32::from_rgb(255, 70, 70);
const MARK_COLOR: Color32 = Color32::from_rgba_premultiplied(60, 110, 60, 160);

struct ViewSlot {
    target: Offscreen,
    tex: egui::TextureId,
}

struct Viewer {
    pr: Project,
    load: LoadOptions,
    frame: usize,
    frame_acc: f64,
    playing: bool,
    speed: f32,
    loop_mode: LoopMode,
    selection: (usize, usize),
    view: ViewMode,
    split: bool,
    /// Clip MPJPE per (layer, reference, skeleton, layer count): computed once, not per repaint.
    clip_mpjpe: std::collections::HashMap<(usize, usize, SkelKind, usize), Option<f64>>,
    orbit: Orbit,
    /// What `F` framed last (cycles both -> dog -> human).
    focus: crate::figure::Focus,
    scene: SceneOptions,
    reference: usize,
    trail: Option<(SkelKind, usize)>,
    renderer: Option<SceneRenderer>,
    slots: Vec<ViewSlot>,
    settings: Settings,
    shot_after: Option<usize>,
    shot_path: Option<PathBuf>,
    shot_image: Arc<Mutex<Option<Arc<egui::ColorImage>>>>,
    shot_requested: bool,
    exit: bool,
    drawn: usize,
    last: Option<Instant>,
    frame_times: Vec<f64>,
    report: Arc<Mutex<ViewReport>>,
    error: Option<String>,
}

/// Open the viewer window and run until it is closed.
pub fn run(opts: ViewOptions) -> Result<ViewReport> {
    #[cfg(target_os = "linux")]
    if std::env::var_os("DISPLAY").is_none() {
        return Err(ViewerError::Usage(
            "no window system: DISPLAY is not set (ipet view needs X11); for images without a display use `ipet render <inputs> --out fig.png`, or run under `xvfb-run ipet view ...`".into(),
        ));
    }
    let pr = data::load(&opts.inputs, &opts.load)?;
    let settings = load_settings();
    let window = opts.window.unwrap_or(settings.window);
    let title = match &pr.session {
        Some(s) => format!("ipet view — {}", s.root.display()),
        None => "ipet view".to_string(),
    };
    let report = Arc::new(Mutex::new(ViewReport::default()));
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size(window)
            .with_title(title)
            .with_drag_and_drop(true),
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    };
    let rep = report.clone();
    let mut orbit = Orbit::default();
    let pts: Vec<[f32; 3]> = pr
        .layers
        .iter()
        .flat_map(|l| l.parts.iter().flat_map(|p| p.frame(0).iter().copied()))
        .collect();
    if let Some((c, r)) = bounding_sphere(pts.iter()) {
        orbit.frame_sphere(c, (r * 1.6).max(1.5), window[0] / window[1]);
    }
    let frames = pr.frames;
    let app = Viewer {
        pr,
        load: opts.load.clone(),
        frame: 0,
        frame_acc: 0.0,
        playing: opts.play || opts.screenshot_after.is_some(),
        speed: settings.speed,
        loop_mode: match settings.loop_mode.as_str() {
            "off" => LoopMode::Off,
            "selection" => LoopMode::Selection,
            _ => LoopMode::All,
        },
        selection: (0, frames.saturating_sub(1)),
        view: ViewMode::Orbit,
        split: settings.split,
        clip_mpjpe: Default::default(),
        orbit,
        focus: crate::figure::Focus::Both,
        scene: SceneOptions {
            grid: settings.grid,
            hands: settings.hands,
            mesh: settings.mesh,
            capsules: settings.capsules,
            dark: settings.dark,
            ..SceneOptions::default()
        },
        reference: 0,
        trail: None,
        renderer: None,
        slots: Vec::new(),
        settings,
        shot_after: opts.screenshot_after,
        shot_path: opts.screenshot.clone(),
        shot_image: Arc::new(Mutex::new(None)),
        shot_requested: false,
        exit: opts.exit,
        drawn: 0,
        last: None,
        frame_times: Vec::new(),
        report: rep,
        error: None,
    };
    eframe::run_native(
        "ipet view",
        native,
        Box::new(move |cc| {
            if let Some(rs) = cc.wgpu_render_state.as_ref() {
                if let Ok(mut r) = app.report.lock() {
                    r.adapter = format!(
                        "{} ({:?})",
                        rs.adapter.get_info().name,
                        rs.adapter.get_info().backend
                    );
                }
            }
            Ok(Box::new(app) as Box<dyn eframe::App>)
        }),
    )
    .map_err(|e| {
        ViewerError::Usage(format!(
            "cannot open a window ({e}); is the X server at DISPLAY={} running? For headless images use `ipet render <inputs> --out fig.png`",
            std::env::var("DISPLAY").unwrap_or_default()
        ))
    })?;
    let r = report.lock().map(|r| r.clone()).unwrap_or_default();
    Ok(r)
}

impl Viewer {
    fn visible_layers(&self) -> Vec<usize> {
        (0..self.pr.layers.len())
            .filter(|&i| self.pr.layers[i].visible)
            .collect()
    }

    fn camera_names(&self) -> Vec<String> {
        self.pr
            .session
            .as_ref()
            .and_then(|s| s.calibration.as_ref())
            .map(|c| c.names().iter().map(|s| s.to_string()).collect())
            .unwrap_or_default()
    }

    fn step(&mut self, d: i64) {
        let last = self.pr.frames.saturating_sub(1) as i64;
        self.frame = (self.frame as i64 + d).clamp(0, last) as usize;
        self.frame_acc = 0.0;
    }

    fn advance(&mut self, dt: f64) {
        if !self.playing {
            return;
        }
        self.frame_acc += dt * self.pr.fps * self.speed as f64;
        let whole = self.frame_acc.floor();
        if whole < 1.0 {
            return;
        }
        self.frame_acc -= whole;
        let (lo, hi) = match self.loop_mode {
            LoopMode::Selection => (self.selection.0, self.selection.1.max(self.selection.0)),
            _ => (0, self.pr.frames.saturating_sub(1)),
        };
        let next = self.frame + whole as usize;
        if next > hi {
            match self.loop_mode {
                LoopMode::Off => {
                    self.frame = hi;
                    self.playing = false;
                }
                _ => self.frame = lo + (next - hi - 1) % (hi - lo + 1),
            }
        } else {
            self.frame = next.max(if self.loop_mode == LoopMode::Selection {
                lo
            } else {
                0
            });
        }
    }

    /// Frame the current frame's points of [`Self::focus`] from the current angles (key F).
    fn frame_focus(&mut self) {
        let f = self.frame;
        let pts: Vec<glam::Vec3> = self
            .pr
            .layers
            .iter()
            .filter_map(|l| self.pr.layer_frame(l, f).map(|lf| (l, lf)))
            .flat_map(|(l, lf)| {
                l.parts
                    .iter()
                    .filter(|p| self.focus.frames(p.kind))
                    .flat_map(move |p| p.frame(lf).iter().map(|q| glam::Vec3::from(*q)))
            })
            .collect();
        self.orbit.frame_points(&pts, 16.0 / 9.0);
    }

    fn keyboard(&mut self, ctx: &egui::Context) {
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        let (space, left, right, home, end, shift, f) = ctx.input(|i| {
            (
                i.key_pressed(Key::Space),
                i.key_pressed(Key::ArrowLeft),
                i.key_pressed(Key::ArrowRight),
                i.key_pressed(Key::Home),
                i.key_pressed(Key::End),
                i.modifiers.shift,
                i.key_pressed(Key::F),
            )
        });
        if f {
            use crate::figure::Focus;
            self.focus = match self.focus {
                Focus::Both => Focus::Dog,
                Focus::Dog => Focus::Human,
                Focus::Human => Focus::Both,
            };
            self.frame_focus();
        }
        let n = if shift { 10 } else { 1 };
        if space {
            self.playing = !self.playing;
        }
        if left {
            self.step(-n);
        }
        if right {
            self.step(n);
        }
        if home {
            self.frame = 0;
        }
        if end {
            self.frame = self.pr.frames.saturating_sub(1);
        }
    }

    fn dropped_files(&mut self, ctx: &egui::Context) {
        let paths: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect()
        });
        if paths.is_empty() {
            return;
        }
        if let Err(e) = self.pr.add(&paths, &LoadOptions::default()) {
            self.error = Some(e.to_string());
        }
    }

    /// Render a view into slot `slot` and show it in `rect`.
    #[allow(clippy::too_many_arguments)]
    fn view_tile(
        &mut self,
        ui: &mut egui::Ui,
        frame: &eframe::Frame,
        slot: usize,
        rect: Rect,
        layers: &[usize],
        capture: Option<usize>,
        title: &str,
    ) {
        let Some(rs) = frame.wgpu_render_state() else {
            ui.colored_label(Color32::RED, "no wgpu render state");
            return;
        };
        let ppp = ui.ctx().pixels_per_point();
        let size = [
            ((rect.width() * ppp).round() as u32).max(16),
            ((rect.height() * ppp).round() as u32).max(16),
        ];
        while self.slots.len() <= slot {
            let target = Offscreen::new(
                &rs.device,
                [16, 16],
                wgpu::TextureFormat::Rgba8Unorm,
                wgpu::TextureUsages::TEXTURE_BINDING,
            );
            let tex = rs.renderer.write().register_native_texture(
                &rs.device,
                &target.color_view,
                wgpu::FilterMode::Linear,
            );
            self.slots.push(ViewSlot { target, tex });
        }
        let names = self.camera_names();
        let cal_cam = capture.and_then(|ci| {
            self.pr
                .session
                .as_ref()
                .and_then(|s| s.calibration.as_ref())
                .and_then(|c| c.cameras.get(ci).cloned())
        });
        let cam = match &cal_cam {
            Some(c) => ViewCamera::from_capture(c, size),
            None => self.orbit.camera(size),
        };
        let cap_name = capture.and_then(|ci| names.get(ci).cloned());
        // several generated samples in one (overlay) tile: ghosted over the ground truth
        let gens = layers
            .iter()
            .filter(|&&i| {
                self.pr
                    .layers
                    .get(i)
                    .is_some_and(|l| l.name.starts_with("gen"))
            })
            .count();
        // a tile without a human (a generated dog alone, split view) draws the first loaded
        // human beside it: the interaction is judged with the human it answers
        let has_human = |i: usize| {
            self.pr.layers.get(i).is_some_and(|l| {
                l.parts
                    .iter()
                    .any(|p| matches!(p.kind, SkelKind::Body | SkelKind::Hands))
            })
        };
        let context_human = if layers.iter().any(|&i| has_human(i)) {
            None
        } else {
            (0..self.pr.layers.len()).find(|&i| has_human(i))
        };
        let sopts = scene::SceneOptions {
            ghost: if gens >= 2 {
                crate::figure::GHOST_ALPHA
            } else {
                self.scene.ghost
            },
            context_human,
            ..self.scene.clone()
        };
        let list = scene::build(
            &mut self.pr,
            layers,
            self.frame,
            &cam,
            cap_name.as_deref(),
            &sopts,
        );
        let s = &mut self.slots[slot];
        if s.target.size != size {
            s.target = Offscreen::new(
                &rs.device,
                size,
                wgpu::TextureFormat::Rgba8Unorm,
                wgpu::TextureUsages::TEXTURE_BINDING,
            );
            rs.renderer.write().update_egui_texture_from_wgpu_texture(
                &rs.device,
                &s.target.color_view,
                wgpu::FilterMode::Linear,
                s.tex,
            );
        }
        let mut enc = rs
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("view"),
            });
        let renderer = self
            .renderer
            .get_or_insert_with(|| SceneRenderer::new(&rs.device, wgpu::TextureFormat::Rgba8Unorm));
        renderer.encode(
            &rs.device,
            &rs.queue,
            &mut enc,
            &s.target.color_view,
            &s.target.depth_view,
            &cam,
            &list,
        );
        rs.queue.submit([enc.finish()]);
        let tex = s.tex;
        let resp = ui.allocate_rect(rect, Sense::click_and_drag());
        ui.painter().image(
            tex,
            rect,
            Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
            Color32::WHITE,
        );
        ui.painter().text(
            rect.min + Vec2::new(6.0, 4.0),
            egui::Align2::LEFT_TOP,
            title,
            egui::FontId::proportional(13.0),
            Color32::from_gray(220),
        );
        if capture.is_none() {
            if resp.dragged_by(egui::PointerButton::Primary) {
                let d = resp.drag_delta();
                self.orbit.azimuth -= d.x * 0.4;
                self.orbit.elevation = (self.orbit.elevation + d.y * 0.4).clamp(-89.0, 89.0);
            }
            if resp.dragged_by(egui::PointerButton::Secondary)
                || resp.dragged_by(egui::PointerButton::Middle)
            {
                let d = resp.drag_delta();
                let c = self.orbit.camera([1, 1]);
                let k = self.orbit.distance * 0.0015;
                let right = glam::Vec3::from(c.rot[0]);
                let down = glam::Vec3::from(c.rot[1]);
                let t = glam::Vec3::from(self.orbit.target) - right * d.x * k - down * d.y * k;
                self.orbit.target = t.to_array();
            }
            if resp.hovered() {
                let scroll = ui.input(|i| i.smooth_scroll_delta.y);
                if scroll != 0.0 {
                    // zoom towards the point under the cursor (on the plane through the
                    // target facing the camera): it stays under the cursor
                    let d0 = self.orbit.distance;
                    let d1 = (d0 * (1.0 - scroll * 0.002)).clamp(0.2, 200.0);
                    if let Some(pos) = resp.hover_pos() {
                        let size = [rect.width().max(1.0) as u32, rect.height().max(1.0) as u32];
                        let c = self.orbit.camera(size);
                        let (u, v) = (pos.x - rect.min.x, pos.y - rect.min.y);
                        let ray = glam::Vec3::from(c.rot[0]) * ((u - c.cx) / c.fx)
                            + glam::Vec3::from(c.rot[1]) * ((v - c.cy) / c.fy)
                            + glam::Vec3::from(c.rot[2]);
                        let under = self.orbit.eye() + ray * d0;
                        let t = glam::Vec3::from(self.orbit.target);
                        self.orbit.target = (t + (under - t) * (1.0 - d1 / d0)).to_array();
                    }
                    self.orbit.distance = d1;
                }
            }
        }
    }

    fn timeline(&mut self, ui: &mut egui::Ui) {
        let fps = self.pr.fps;
        let last = self.pr.frames.saturating_sub(1);
        ui.horizontal(|ui| {
            if ui
                .button("|<")
                .on_hover_text("first frame (Home)")
                .clicked()
            {
                self.frame = 0;
            }
            if ui
                .button("<")
                .on_hover_text("step back (Left arrow, shift: 10)")
                .clicked()
            {
                self.step(-1);
            }
            let label = if self.playing { "pause" } else { "play" };
            if ui
                .button(label)
                .on_hover_text("play / pause (space)")
                .clicked()
            {
                self.playing = !self.playing;
            }
            if ui
                .button(">")
                .on_hover_text("step forward (Right arrow)")
                .clicked()
            {
                self.step(1);
            }
            if ui.button(">|").on_hover_text("last frame (End)").clicked() {
                self.frame = last;
            }
            egui::ComboBox::from_id_salt("speed")
                .selected_text(format!("{}x", self.speed))
                .show_ui(ui, |ui| {
                    for s in [0.1f32, 0.25, 0.5, 1.0, 2.0, 4.0] {
                        ui.selectable_value(&mut self.speed, s, format!("{s}x"));
                    }
                });
            egui::ComboBox::from_id_salt("loop")
                .selected_text(match self.loop_mode {
                    LoopMode::Off => "loop off",
                    LoopMode::All => "loop all",
                    LoopMode::Selection => "loop selection",
                })
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut self.loop_mode, LoopMode::Off, "loop off");
                    ui.selectable_value(&mut self.loop_mode, LoopMode::All, "loop all");
                    ui.selectable_value(&mut self.loop_mode, LoopMode::Selection, "loop selection");
                });
            if self.loop_mode == LoopMode::Selection {
                ui.label("in");
                ui.add(egui::DragValue::new(&mut self.selection.0).range(0..=last));
                ui.label("out");
                ui.add(egui::DragValue::new(&mut self.selection.1).range(0..=last));
                if ui.button("set in").clicked() {
                    self.selection.0 = self.frame;
                }
                if ui.button("set out").clicked() {
                    self.selection.1 = self.frame;
                }
            }
            ui.separator();
            ui.monospace(format!(
                "frame {:>5} / {}   t = {:>7.3} s / {:.2} s   {} fps",
                self.frame,
                last,
                self.frame as f64 / fps,
                self.pr.frames as f64 / fps,
                fps
            ));
        });
        // The track: waveform, command marks, selection, playhead; click or drag to scrub.
        let h = 64.0;
        let (rect, resp) =
            ui.allocate_exact_size(Vec2::new(ui.available_width(), h), Sense::click_and_drag());
        let p = ui.painter_at(rect);
        p.rect_filled(rect, 2.0, Color32::from_gray(30));
        let dur = (self.pr.frames as f64 / fps).max(1e-9);
        let x_of = |t: f64| rect.left() + (t / dur) as f32 * rect.width();
        if self.loop_mode == LoopMode::Selection {
            let (a, b) = (self.selection.0 as f64 / fps, self.selection.1 as f64 / fps);
            p.rect_filled(
                Rect::from_x_y_ranges(x_of(a)..=x_of(b), rect.y_range()),
                0.0,
                Color32::from_rgba_premultiplied(50, 50, 90, 120),
            );
        }
        let wave_rect = Rect::from_min_max(rect.min + Vec2::new(0.0, 18.0), rect.max);
        if let Some(w) = self.pr.session.as_ref().and_then(|s| s.waveform.as_ref()) {
            let cols = rect.width().max(1.0) as usize;
            let mid = wave_rect.center().y;
            let amp = wave_rect.height() * 0.5;
            let peak = w
                .bins
                .iter()
                .map(|(a, b)| a.abs().max(b.abs()))
                .fold(1e-6f32, f32::max);
            for c in 0..cols {
                let t0 = c as f64 / cols as f64 * dur;
                let t1 = (c + 1) as f64 / cols as f64 * dur;
                let b0 = ((t0 / w.seconds.max(1e-9)) * w.bins.len() as f64) as usize;
                let b1 = (((t1 / w.seconds.max(1e-9)) * w.bins.len() as f64) as usize).max(b0 + 1);
                if b0 >= w.bins.len() {
                    break;
                }
                let (mut lo, mut hi) = (0.0f32, 0.0f32);
                for b in &w.bins[b0..b1.min(w.bins.len())] {
                    lo = lo.min(b.0);
                    hi = hi.max(b.1);
                }
                // At least one pixel tall so silence still shows as a line.
                let y0 = mid - (hi / peak * amp).max(0.5);
                let y1 = mid - (lo / peak * amp).min(-0.5);
                let x = rect.left() + c as f32 + 0.5;
                p.line_segment(
                    [Pos2::new(x, y0), Pos2::new(x, y1)],
                    Stroke::new(1.0, WAVEFORM_COLOR),
                );
            }
        }
        for m in self.pr.marks() {
            let r = Rect::from_x_y_ranges(
                x_of(m.start)..=x_of(m.end).max(x_of(m.start) + 2.0),
                rect.top()..=rect.top() + 16.0,
            );
            p.rect_filled(r, 2.0, MARK_COLOR);
            p.text(
                r.left_center() + Vec2::new(2.0, 0.0),
                egui::Align2::LEFT_CENTER,
                &m.label,
                egui::FontId::proportional(11.0),
                Color32::WHITE,
            );
        }
        // under each scored command: did the ground truth (white) and each generated sample
        // (its layer colour) carry it out? filled = yes, outlined = no
        if let Some(sess) = self.pr.session.as_ref() {
            for r in &sess.reactions {
                for e in &r.events {
                    let x = x_of(e.start) + 1.0;
                    let mut y = rect.top() + 18.0;
                    let mut cell = |col: Color32, done: bool| {
                        let c = Rect::from_min_size(Pos2::new(x, y), Vec2::splat(6.0));
                        if done {
                            p.rect_filled(c, 1.0, col);
                        } else {
                            p.rect_stroke(c, 1.0, Stroke::new(1.0, col), egui::StrokeKind::Inside);
                        }
                        y += 8.0;
                    };
                    cell(Color32::WHITE, e.gt > 0.5);
                    for (i, g) in e.gen.iter().enumerate() {
                        let names = [format!("gen:{}#{i}", r.name), format!("gen:{}", r.name)];
                        let col = self
                            .pr
                            .layers
                            .iter()
                            .find(|l| names.contains(&l.name))
                            .map_or(Color32::GRAY, |l| {
                                Color32::from_rgb(l.color[0], l.color[1], l.color[2])
                            });
                        cell(col, *g > 0.5);
                    }
                }
            }
        }
        let xp = x_of(self.frame as f64 / fps);
        p.line_segment(
            [Pos2::new(xp, rect.top()), Pos2::new(xp, rect.bottom())],
            Stroke::new(2.0, PLAYHEAD_COLOR),
        );
        if resp.dragged() || resp.clicked() {
            if let Some(pos) = resp.interact_pointer_pos() {
                let t = ((pos.x - rect.left()) / rect.width()).clamp(0.0, 1.0) as f64 * dur;
                self.frame = ((t * fps).round() as usize).min(last);
                self.frame_acc = 0.0;
            }
        }
        let cap = self.pr.caption().to_string();
        if !cap.is_empty() {
            ui.label(egui::RichText::new(cap).italics());
        }
    }

    /// MPJPE of every layer against the reference, at this frame and over the clip: first in
    /// the side panel, so it stays in view however many layers are loaded.
    fn metrics(&mut self, ui: &mut egui::Ui) {
        ui.heading("Metrics");
        if self.pr.layers.len() > 1 {
            let names: Vec<String> = self.pr.layers.iter().map(|l| l.name.clone()).collect();
            egui::ComboBox::from_label("reference")
                .selected_text(names.get(self.reference).cloned().unwrap_or_default())
                .show_ui(ui, |ui| {
                    for (i, n) in names.iter().enumerate() {
                        ui.selectable_value(&mut self.reference, i, n);
                    }
                });
            egui::Grid::new("mpjpe").striped(true).show(ui, |ui| {
                ui.label("layer");
                ui.label("MPJPE (mm) this frame");
                ui.label("clip");
                ui.end_row();
                for (i, name) in names.iter().enumerate() {
                    if i == self.reference {
                        continue;
                    }
                    let m = data::layer_mpjpe(&self.pr, i, self.reference, self.frame);
                    ui.label(name);
                    ui.label(if m.is_empty() {
                        "—".to_string()
                    } else {
                        m.iter()
                            .map(|(k, e)| format!("{} {:.1}", k.name(), e * 1000.0))
                            .collect::<Vec<_>>()
                            .join(", ")
                    });
                    let clip: Vec<String> = m
                        .iter()
                        .filter_map(|(k, _)| {
                            let key = (i, self.reference, *k, self.pr.layers.len());
                            let (pr, r) = (&self.pr, self.reference);
                            self.clip_mpjpe
                                .entry(key)
                                .or_insert_with(|| data::clip_mpjpe(pr, i, r, *k))
                                .map(|e| format!("{} {:.1}", k.name(), e * 1000.0))
                        })
                        .collect();
                    ui.label(if clip.is_empty() {
                        "—".to_string()
                    } else {
                        clip.join(", ")
                    });
                    ui.end_row();
                }
            });
        } else {
            ui.label("load two layers to compare (MPJPE to a reference)");
        }
        ui.separator();
    }

    fn side_panel(&mut self, ui: &mut egui::Ui) {
        egui::ScrollArea::vertical().show(ui, |ui| {
            self.metrics(ui);
            if let Some((root, ids)) = self.pr.dataset.clone() {
                let current = self
                    .pr
                    .session
                    .as_ref()
                    .and_then(|s| s.root.file_name().map(|n| n.to_string_lossy().to_string()))
                    .unwrap_or_default();
                let mut pick = current.clone();
                egui::ComboBox::from_label("session")
                    .selected_text(&pick)
                    .show_ui(ui, |ui| {
                        for id in &ids {
                            ui.selectable_value(&mut pick, id.clone(), id);
                        }
                    });
                if pick != current {
                    let mut lo = self.load.clone();
                    lo.session = Some(pick);
                    match data::load(&[root], &lo) {
                        Ok(p) => {
                            self.pr = p;
                            self.clip_mpjpe.clear();
                            self.frame = 0;
                            self.selection = (0, self.pr.frames.saturating_sub(1));
                        }
                        Err(e) => self.error = Some(e.to_string()),
                    }
                }
            }
            ui.heading("Layers");
            for l in self.pr.layers.iter_mut() {
                ui.horizontal(|ui| {
                    ui.checkbox(&mut l.visible, "");
                    egui::color_picker::color_edit_button_srgb(ui, &mut l.color);
                    ui.label(&l.name).on_hover_text(format!(
                        "{}\n{} frames at {} fps",
                        l.source.display(),
                        l.frames(),
                        l.fps
                    ));
                });
            }
            ui.small("drop .npz / .glb files or folders on the window to add layers");
            ui.separator();
            ui.heading("View");
            let names = self.camera_names();
            ui.radio_value(
                &mut self.view,
                ViewMode::Orbit,
                "3D (drag: orbit, right-drag: pan, wheel: zoom to the cursor, F: frame both / dog / human)",
            );
            if !names.is_empty() {
                let mut ci = match self.view {
                    ViewMode::Capture(i) => i,
                    _ => 0,
                };
                ui.horizontal(|ui| {
                    let sel = matches!(self.view, ViewMode::Capture(_));
                    if ui.radio(sel, "camera").clicked() {
                        self.view = ViewMode::Capture(ci);
                    }
                    egui::ComboBox::from_id_salt("cam")
                        .selected_text(names.get(ci).cloned().unwrap_or_default())
                        .show_ui(ui, |ui| {
                            for (i, n) in names.iter().enumerate() {
                                if ui.selectable_value(&mut ci, i, n).clicked() {
                                    self.view = ViewMode::Capture(i);
                                }
                            }
                        });
                });
                ui.radio_value(&mut self.view, ViewMode::CaptureGrid, "all cameras (grid)");
            }
            ui.checkbox(&mut self.split, "compare side by side (split)");
            ui.separator();
            ui.heading("Show");
            ui.checkbox(&mut self.scene.grid, "ground grid");
            ui.checkbox(&mut self.scene.dog, "dog");
            ui.checkbox(&mut self.scene.body, "human body");
            ui.checkbox(&mut self.scene.hands, "hands");
            ui.checkbox(&mut self.scene.capsules, "human capsule body");
            ui.checkbox(&mut self.scene.mesh, "meshes (fit)");
            ui.checkbox(&mut self.scene.detections, "2D detections (camera views)");
            ui.checkbox(&mut self.scene.mask, "human mask (camera views)");
            ui.checkbox(&mut self.scene.dark, "dark background");
            let mut by_err = self.scene.color_by == ColorBy::Scalar;
            ui.checkbox(&mut by_err, "colour joints by reprojection error");
            self.scene.color_by = if by_err {
                ColorBy::Scalar
            } else {
                ColorBy::Layer
            };
            if by_err {
                ui.add(
                    egui::Slider::new(&mut self.scene.error_max_px, 1.0..=50.0).text("px = red"),
                );
            }
            let trail_txt = match self.trail {
                Some((SkelKind::Dog, j)) => ipet_core::skeleton::DOG_JOINTS[j].to_string(),
                Some((SkelKind::Body, j)) => ipet_core::skeleton::SMPL_JOINTS[j].to_string(),
                _ => "none".into(),
            };
            egui::ComboBox::from_label("trail")
                .selected_text(trail_txt)
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut self.trail, None, "none");
                    for (j, n) in ipet_core::skeleton::DOG_JOINTS.iter().enumerate() {
                        ui.selectable_value(
                            &mut self.trail,
                            Some((SkelKind::Dog, j)),
                            format!("dog {n}"),
                        );
                    }
                    for (j, n) in ipet_core::skeleton::SMPL_JOINTS.iter().enumerate() {
                        ui.selectable_value(
                            &mut self.trail,
                            Some((SkelKind::Body, j)),
                            format!("body {n}"),
                        );
                    }
                });
            self.scene.trail = self.trail.map(|(k, j)| (k, j, 90));
            if !self.pr.notes.is_empty() {
                ui.separator();
                ui.heading("Notes");
                for n in &self.pr.notes {
                    ui.small(n);
                }
            }
            if let Some(e) = &self.error {
                ui.colored_label(Color32::from_rgb(255, 120, 120), e);
            }
        });
    }

    fn screenshots(&mut self, ctx: &egui::Context) {
        let Some(after) = self.shot_after else {
            return;
        };
        let ready = self.shot_image.lock().ok().and_then(|mut g| g.take());
        if let Some(img) = ready {
            let mut path = None;
            if let Some(p) = &self.shot_path {
                let [w, h] = img.size;
                let bytes: Vec<u8> = img.pixels.iter().flat_map(|c| c.to_array()).collect();
                match image::RgbaImage::from_raw(w as u32, h as u32, bytes) {
                    Some(rgba) => match save_png(p, &rgba) {
                        Ok(()) => path = Some(p.clone()),
                        Err(e) => eprintln!("error: {e}"),
                    },
                    None => eprintln!("error: screenshot has an unexpected size"),
                }
            }
            self.finish_report(path);
            if self.exit {
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
            self.shot_after = None;
            return;
        }
        if self.drawn >= after && !self.shot_requested {
            if self.shot_path.is_some() {
                let slot = self.shot_image.clone();
                let c2 = ctx.clone();
                ctx.request_screenshot(move |img| {
                    if let Ok(mut g) = slot.lock() {
                        *g = Some(img);
                    }
                    c2.request_repaint();
                });
                self.shot_requested = true;
            } else {
                self.finish_report(None);
                if self.exit {
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                }
                self.shot_after = None;
            }
        }
    }

    fn finish_report(&self, shot: Option<PathBuf>) {
        let mut t = self.frame_times.clone();
        t.sort_by(|a, b| a.total_cmp(b));
        let q = |x: f64| {
            if t.is_empty() {
                f64::NAN
            } else {
                t[((t.len() - 1) as f64 * x).round() as usize]
            }
        };
        if let Ok(mut r) = self.report.lock() {
            r.frames_drawn = self.drawn;
            r.frame_ms_median = q(0.5);
            r.frame_ms_p90 = q(0.9);
            r.screenshot = shot;
        }
    }
}

impl eframe::App for Viewer {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        let now = Instant::now();
        let dt = match self.last {
            Some(l) => {
                let d = now.duration_since(l).as_secs_f64();
                if self.playing {
                    self.frame_times.push(d * 1e3);
                }
                d
            }
            None => 0.0,
        };
        self.last = Some(now);
        self.keyboard(&ctx);
        self.dropped_files(&ctx);
        // Deterministic playback for screenshots: one timeline frame per drawn frame.
        if self.shot_after.is_some() {
            if self.playing {
                self.frame_acc = 0.0;
                self.frame = (self.frame + 1) % self.pr.frames.max(1);
            }
        } else {
            self.advance(dt.min(0.25));
        }
        egui::Panel::bottom("timeline").show(ui, |ui| {
            ui.add_space(4.0);
            self.timeline(ui);
            ui.add_space(4.0);
        });
        let side = egui::Panel::left("side")
            .default_size(self.settings.side_panel)
            .resizable(true)
            .show(ui, |ui| self.side_panel(ui));
        self.settings.side_panel = side.response.rect.width();
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE)
            .show(ui, |ui| {
                let full = ui.available_rect_before_wrap();
                let visible = self.visible_layers();
                let names = self.camera_names();
                let mut tiles: Vec<(Vec<usize>, Option<usize>, String)> = Vec::new();
                match self.view {
                    ViewMode::CaptureGrid if !names.is_empty() => {
                        for (i, n) in names.iter().enumerate() {
                            tiles.push((visible.clone(), Some(i), n.clone()));
                        }
                    }
                    ViewMode::Capture(ci) if ci < names.len() => {
                        if self.split {
                            for &l in &visible {
                                tiles.push((
                                    vec![l],
                                    Some(ci),
                                    format!("{} — {}", names[ci], self.pr.layers[l].name),
                                ));
                            }
                        } else {
                            tiles.push((visible.clone(), Some(ci), names[ci].clone()));
                        }
                    }
                    _ => {
                        if self.split {
                            for &l in &visible {
                                let title = format!(
                                    "{}{}",
                                    self.pr.layers[l].name,
                                    crate::figure::mpjpe_note(&self.pr, &[l], self.frame)
                                );
                                tiles.push((vec![l], None, title));
                            }
                        } else {
                            let t = visible
                                .iter()
                                .map(|&l| self.pr.layers[l].name.as_str())
                                .collect::<Vec<_>>()
                                .join(" + ");
                            tiles.push((visible.clone(), None, t));
                        }
                    }
                }
                if tiles.is_empty() {
                    tiles.push((Vec::new(), None, "no visible layer".into()));
                }
                let n = tiles.len();
                // a grid, not a row of slivers: as many columns as keep the tiles closest to
                // the view's own aspect
                let aspect = full.width() / full.height().max(1.0);
                let cols = if self.view == ViewMode::CaptureGrid || (self.split && n > 2) {
                    (1..=n)
                        .min_by(|&a, &b| {
                            let score = |c: usize| {
                                let r = n.div_ceil(c) as f32;
                                let tile = (full.width() / c as f32) / (full.height() / r);
                                // tiles as wide as the view is (in ratio), few empty cells
                                (tile / aspect).ln().abs() + 0.1 * (c * n.div_ceil(c) - n) as f32
                            };
                            score(a).total_cmp(&score(b))
                        })
                        .unwrap_or(n)
                } else {
                    n
                };
                let rows = n.div_ceil(cols.max(1));
                let w = full.width() / cols as f32;
                let h = full.height() / rows as f32;
                for (i, (ls, cap, title)) in tiles.into_iter().enumerate() {
                    let (r, c) = (i / cols, i % cols);
                    let rect = Rect::from_min_size(
                        full.min + Vec2::new(c as f32 * w, r as f32 * h),
                        Vec2::new(w - 2.0, h - 2.0),
                    );
                    self.view_tile(ui, frame, i, rect, &ls, cap, &title);
                }
            });
        self.drawn += 1;
        self.screenshots(&ctx);
        if self.playing || self.shot_after.is_some() {
            ctx.request_repaint();
        }
        // Remember the layout.
        if let Some(r) = ctx.input(|i| i.viewport().inner_rect) {
            self.settings.window = [r.width(), r.height()];
        }
        self.settings.speed = self.speed;
        self.settings.split = self.split;
        self.settings.grid = self.scene.grid;
        self.settings.hands = self.scene.hands;
        self.settings.mesh = self.scene.mesh;
        self.settings.capsules = self.scene.capsules;
        self.settings.dark = self.scene.dark;
        self.settings.loop_mode = match self.loop_mode {
            LoopMode::Off => "off",
            LoopMode::All => "all",
            LoopMode::Selection => "selection",
        }
        .into();
    }

    fn on_exit(&mut self) {
        save_settings(&self.settings);
        if self
            .report
            .lock()
            .map(|r| r.frames_drawn == 0)
            .unwrap_or(false)
        {
            self.finish_report(None);
        }
    }
}
