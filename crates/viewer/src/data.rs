//! Layers: what the viewer shows, loaded from the files of `docs/FORMATS.md`.
//!
//! A [`Project`] holds named, coloured [`Layer`]s (ground truth, triangulation, fit, one per
//! generated sample, bare keypoint files) on one timeline, plus the [`SessionContext`] of the
//! first session opened (cameras, 2D detections, masks, audio, commands, caption).
//! Layers with different frame rates or lengths are aligned by time: the layer frame shown
//! at timeline time `t` is `round(t * layer.fps)`.

use crate::error::{Result, ViewerError};
use crate::mesh::MeshSeq;
use crate::style;
use ipet_core::calibration::Calibration;
use ipet_core::npz::NpzIn;
use ipet_core::session::{DatasetInfo, SessionInfo, SessionPaths};
use ipet_core::Skeleton;
use ndarray::{ArrayD, Axis};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Which skeleton a point set follows (decides bones and left/right colours).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SkelKind {
    /// 20 dog keypoints (Table 7).
    Dog,
    /// 24 SMPL joints.
    Body,
    /// 42 MANO keypoints, left hand then right.
    Hands,
    /// Any other joint count: points only, no bones.
    Points,
}

impl SkelKind {
    /// Guess from the joint count (20 dog, 24 body, 42 hands).
    pub fn from_joints(j: usize) -> Self {
        match j {
            20 => Self::Dog,
            24 => Self::Body,
            42 => Self::Hands,
            _ => Self::Points,
        }
    }

    /// The skeleton definition, when built in.
    pub fn skeleton(self) -> Option<Skeleton> {
        match self {
            Self::Dog => Some(Skeleton::dog()),
            Self::Body => Some(Skeleton::body()),
            Self::Hands => Some(Skeleton::hands()),
            Self::Points => None,
        }
    }

    /// Short name (`dog`, `body`, `hands`, `points`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Dog => "dog",
            Self::Body => "body",
            Self::Hands => "hands",
            Self::Points => "points",
        }
    }
}

/// What a per-joint scalar means (for colouring).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScalarKind {
    /// Mean reprojection error in pixels (`triangulated/*.npz` `error`).
    ErrorPx,
    /// Confidence / detector score in [0, 1].
    Confidence,
}

/// A sequence of 3D points over time: (frames, joints) world positions in metres.
#[derive(Debug, Clone)]
pub struct PointSeq {
    /// Skeleton followed.
    pub kind: SkelKind,
    /// Joints per frame.
    pub joints: usize,
    /// Number of frames.
    pub frames: usize,
    /// Positions, frame-major (`frames * joints`), metres, NaN where missing.
    pub points: Vec<[f32; 3]>,
    /// Optional per-joint scalar (`frames * joints`) and its meaning.
    pub scalar: Option<(ScalarKind, Vec<f32>)>,
}

impl PointSeq {
    /// Points of frame `f` (empty when out of range).
    pub fn frame(&self, f: usize) -> &[[f32; 3]] {
        if f >= self.frames {
            return &[];
        }
        &self.points[f * self.joints..(f + 1) * self.joints]
    }

    /// Scalars of frame `f`.
    pub fn frame_scalar(&self, f: usize) -> Option<(ScalarKind, &[f32])> {
        let (k, s) = self.scalar.as_ref()?;
        if f >= self.frames {
            return None;
        }
        Some((*k, &s[f * self.joints..(f + 1) * self.joints]))
    }

    /// Build from an (F, J, 3) array.
    pub fn from_array(kind: SkelKind, a: &ArrayD<f32>) -> Self {
        let sh = a.shape();
        let (frames, joints) = (sh[0], sh[1]);
        Self {
            kind,
            joints,
            frames,
            points: triples(a),
            scalar: None,
        }
    }
}

/// The elements of an (..., 3) array as xyz triples, in logical order.
fn triples(a: &ArrayD<f32>) -> Vec<[f32; 3]> {
    let flat: Vec<f32> = a.iter().copied().collect();
    flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// One layer: a name, a colour and what it draws.
#[derive(Debug, Clone)]
pub struct Layer {
    /// Display name (`gt`, `triangulated`, `fit`, `gen:name#0`, a file stem).
    pub name: String,
    /// Base colour (sRGB 8-bit).
    pub color: [u8; 3],
    /// Frames per second of this layer's arrays.
    pub fps: f64,
    /// Point sets (dog, body, hands...).
    pub parts: Vec<PointSeq>,
    /// Optional animated mesh (fit).
    pub mesh: Option<MeshSeq>,
    /// Drawn when true.
    pub visible: bool,
    /// File or folder it came from.
    pub source: PathBuf,
}

impl Layer {
    /// Frames of the longest part.
    pub fn frames(&self) -> usize {
        let p = self.parts.iter().map(|p| p.frames).max().unwrap_or(0);
        let m = self.mesh.as_ref().map(|m| m.frames).unwrap_or(0);
        p.max(m)
    }

    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        self.frames() as f64 / self.fps
    }

    /// The part of a skeleton kind.
    pub fn part(&self, kind: SkelKind) -> Option<&PointSeq> {
        self.parts.iter().find(|p| p.kind == kind)
    }
}

/// 2D detections of one camera: per skeleton (F, J, 3) x, y, score.
#[derive(Debug, Clone)]
pub struct Detections {
    /// Per skeleton kind: frames, joints and the flat (x, y, score) data.
    pub parts: Vec<(SkelKind, usize, usize, Vec<[f32; 3]>)>,
}

/// A human mask sequence of one camera.
#[derive(Debug, Clone)]
pub struct MaskSeq {
    /// Frames.
    pub frames: usize,
    /// Mask height (rows).
    pub height: usize,
    /// Mask width (columns).
    pub width: usize,
    /// Image pixels per mask pixel.
    pub scale: u32,
    /// `frames * height * width` bytes, 1 = human.
    pub data: Vec<u8>,
}

impl MaskSeq {
    /// Bytes of frame `f`.
    pub fn frame(&self, f: usize) -> Option<&[u8]> {
        if f >= self.frames {
            return None;
        }
        let n = self.height * self.width;
        Some(&self.data[f * n..(f + 1) * n])
    }
}

/// Audio envelope: per bin the min and max sample in [-1, 1].
#[derive(Debug, Clone)]
pub struct Waveform {
    /// Duration in seconds.
    pub seconds: f64,
    /// (min, max) per bin, bins evenly spaced in time.
    pub bins: Vec<(f32, f32)>,
}

/// A timeline mark: a command word or the caption.
#[derive(Debug, Clone)]
pub struct Mark {
    /// Label.
    pub label: String,
    /// Start (s).
    pub start: f64,
    /// End (s).
    pub end: f64,
}

/// One scored command of a session (`generated/<name>_reaction.json` `events`).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct ReactionEvent {
    pub word: String,
    /// Command start and end (s).
    pub start: f64,
    pub end: f64,
    /// The ground-truth dog carried it out (1) or not (0).
    pub gt: f64,
    /// Per generated sample: carried out (1) or not (0).
    #[serde(default)]
    pub gen: Vec<f64>,
}

/// The reaction of one generated file's samples to the session's commands.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct Reactions {
    /// The generated file's stem (`ipmg`): its samples are the layers `gen:<name>#<i>`.
    pub name: String,
    pub events: Vec<ReactionEvent>,
}

/// Reads `generated/<stem>_reaction.json` beside a generated file, when present; a file that
/// does not parse is a note, not an error.
fn read_reactions(npz: &Path, notes: &mut Vec<String>) -> Option<Reactions> {
    let stem = npz.file_stem()?.to_string_lossy().to_string();
    let p = npz.with_file_name(format!("{stem}_reaction.json"));
    let text = std::fs::read_to_string(&p).ok()?;
    match serde_json::from_str::<Reactions>(&text) {
        Ok(mut r) => {
            r.name = stem;
            Some(r)
        }
        Err(e) => {
            notes.push(format!(
                "{}: not a reaction file ({e}); rerun `ipmg eval reaction --sessions`",
                p.display()
            ));
            None
        }
    }
}

/// Everything of the session a layer came from that is not a layer itself.
#[derive(Debug)]
pub struct SessionContext {
    /// Session folder.
    pub root: PathBuf,
    /// `session.toml`.
    pub info: SessionInfo,
    /// `calibration.toml`, when present.
    pub calibration: Option<Calibration>,
    /// Audio envelope of `audio.wav`, when present.
    pub waveform: Option<Waveform>,
    /// Command words as marks.
    pub marks: Vec<Mark>,
    /// `generated/<name>_reaction.json` of each generated file (`ipmg eval reaction
    /// --sessions`): did each sample carry out each command.
    pub reactions: Vec<Reactions>,
    detections: HashMap<String, Option<Detections>>,
    masks: HashMap<String, Option<MaskSeq>>,
}

impl SessionContext {
    /// 2D detections of `camera` (loaded once; `None` when the file is absent or unreadable).
    pub fn detections(&mut self, camera: &str) -> Option<&Detections> {
        if !self.detections.contains_key(camera) {
            let p = SessionPaths::new(&self.root).keypoints2d(camera);
            let d = if p.exists() {
                load_detections(&p).ok()
            } else {
                None
            };
            self.detections.insert(camera.to_string(), d);
        }
        self.detections.get(camera).and_then(|d| d.as_ref())
    }

    /// Human masks of `camera` (loaded once): `masks/<camera>.npz`, else the per-frame PNGs of
    /// `masks/<camera>/` (numbered in the untrimmed recording when `sync.toml` trims it).
    pub fn masks(&mut self, camera: &str) -> Option<&MaskSeq> {
        if !self.masks.contains_key(camera) {
            let sp = SessionPaths::new(&self.root);
            let p = sp.mask(camera);
            let dir = sp.mask_png_dir(camera);
            let m = if p.exists() {
                load_masks(&p).ok()
            } else if dir.is_dir() {
                let width = self
                    .calibration
                    .as_ref()
                    .and_then(|c| c.index_of(camera).map(|i| c.cameras[i].size[0]));
                let trim = ipet_core::sync::SyncManifest::read(&sp.sync_toml())
                    .ok()
                    .and_then(|m| m.camera(camera).map(|c| c.trim_in as usize))
                    .unwrap_or(0);
                width.and_then(|w| load_mask_pngs(&dir, w, trim, self.info.frames).ok())
            } else {
                None
            };
            self.masks.insert(camera.to_string(), m);
        }
        self.masks.get(camera).and_then(|m| m.as_ref())
    }
}

/// Layers on one timeline.
#[derive(Debug)]
pub struct Project {
    /// Layers in load order.
    pub layers: Vec<Layer>,
    /// The first session opened, if any.
    pub session: Option<SessionContext>,
    /// Sessions of the dataset opened (for the session picker), with the dataset folder.
    pub dataset: Option<(PathBuf, Vec<String>)>,
    /// Timeline frame rate (the session's, else the first layer's).
    pub fps: f64,
    /// Timeline length in frames (the longest layer, by time).
    pub frames: usize,
    /// Things the user should know (alignment by time, guessed skeletons).
    pub notes: Vec<String>,
}

/// Options of [`load`].
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Keep only layers whose name starts with one of these (`gt`, `triangulated`, `fit`,
    /// `gen`); empty = all.
    pub layers: Vec<String>,
    /// Session of a dataset to open (default: the first listed).
    pub session: Option<String>,
    /// Animation of a glTF file to play, by name (default: its first).
    pub animation: Option<String>,
}

impl Project {
    /// Layer frame shown at timeline frame `f` (`None` past the layer's end).
    pub fn layer_frame(&self, layer: &Layer, f: usize) -> Option<usize> {
        let t = f as f64 / self.fps;
        let lf = (t * layer.fps).round() as usize;
        (lf < layer.frames()).then_some(lf)
    }

    /// Timeline time of frame `f` (s).
    pub fn time(&self, f: usize) -> f64 {
        f as f64 / self.fps
    }

    /// Timeline marks (commands) of the session.
    pub fn marks(&self) -> &[Mark] {
        self.session
            .as_ref()
            .map(|s| s.marks.as_slice())
            .unwrap_or(&[])
    }

    /// Caption of the session ("" without one).
    pub fn caption(&self) -> &str {
        self.session
            .as_ref()
            .map(|s| s.info.caption.as_str())
            .unwrap_or("")
    }

    /// Add layers loaded from more paths (drag-and-drop); recomputes the timeline.
    pub fn add(&mut self, paths: &[PathBuf], opts: &LoadOptions) -> Result<()> {
        let more = load(paths, opts)?;
        if self.session.is_none() {
            self.session = more.session;
        }
        if self.dataset.is_none() {
            self.dataset = more.dataset;
        }
        let n = self.layers.len();
        for (i, mut l) in more.layers.into_iter().enumerate() {
            l.color = style::layer_color(n + i, &l.name);
            self.layers.push(l);
        }
        self.notes.extend(more.notes);
        self.retime();
        Ok(())
    }

    fn retime(&mut self) {
        self.fps = self
            .session
            .as_ref()
            .map(|s| s.info.fps)
            .or_else(|| self.layers.first().map(|l| l.fps))
            .unwrap_or(60.0);
        let dur = self
            .layers
            .iter()
            .map(|l| l.duration())
            .fold(0.0f64, f64::max);
        self.frames = ((dur * self.fps).round() as usize).max(1);
        let fps: Vec<f64> = self.layers.iter().map(|l| l.fps).collect();
        let durs: Vec<f64> = self.layers.iter().map(|l| l.duration()).collect();
        self.notes.retain(|n| !n.starts_with("aligned by time"));
        let fps_differ = fps.iter().any(|f| (f - fps[0]).abs() > 1e-9);
        let len_differ = durs.iter().any(|d| (d - durs[0]).abs() > 0.5 / self.fps);
        if !fps.is_empty() && (fps_differ || len_differ) {
            let desc: Vec<String> = self
                .layers
                .iter()
                .map(|l| format!("{} {} frames at {} fps", l.name, l.frames(), l.fps))
                .collect();
            self.notes.push(format!(
                "aligned by time (layers differ in {}): {}; a layer is hidden past its end",
                if fps_differ { "fps" } else { "length" },
                desc.join(", ")
            ));
        }
    }
}

/// Load layers from session folders, dataset folders, `.npz` and `.glb` files.
pub fn load(paths: &[PathBuf], opts: &LoadOptions) -> Result<Project> {
    let mut layers = Vec::new();
    let mut session: Option<SessionContext> = None;
    let mut dataset = None;
    let mut notes = Vec::new();
    if paths.is_empty() {
        return Err(ViewerError::Usage(
            "no input given; pass a session folder, a dataset folder, .npz or .glb files".into(),
        ));
    }
    for p in paths {
        if !p.exists() {
            return Err(ViewerError::Missing(p.clone()));
        }
        if p.is_dir() {
            let (root, ds) = if p.join("dataset.toml").exists() {
                let info = DatasetInfo::read(&p.join("dataset.toml"))?;
                let ids: Vec<String> = info.sessions.iter().map(|s| s.id.clone()).collect();
                let id = match &opts.session {
                    Some(id) => {
                        if !ids.contains(id) {
                            return Err(ViewerError::input(
                                p.join("dataset.toml"),
                                format!(
                                    "no session `{id}` (sessions: {}); pass one of them to --session",
                                    ids.join(", ")
                                ),
                            ));
                        }
                        id.clone()
                    }
                    None => ids.first().cloned().ok_or_else(|| {
                        ViewerError::input(p.join("dataset.toml"), "lists no session")
                    })?,
                };
                (p.join("sessions").join(&id), Some((p.clone(), ids)))
            } else if p.join("session.toml").exists() {
                (p.clone(), None)
            } else {
                return Err(ViewerError::input(
                    p,
                    "folder has neither session.toml nor dataset.toml; pass a session or dataset folder",
                ));
            };
            let (ctx, ls) = load_session(&root, &mut notes)?;
            layers.extend(ls);
            if session.is_none() {
                session = Some(ctx);
            }
            if dataset.is_none() {
                dataset = ds;
            }
        } else {
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("")
                .to_ascii_lowercase();
            let fps = session_fps_near(p);
            match ext.as_str() {
                "npz" => layers.extend(load_npz_layers(p, fps, &mut notes)?),
                "glb" | "gltf" => layers.push(load_glb_layer(
                    p,
                    fps.unwrap_or(60.0),
                    opts.animation.as_deref(),
                )?),
                _ => {
                    return Err(ViewerError::input(
                        p,
                        "unknown file type; the viewer opens .npz, .glb/.gltf and session or dataset folders",
                    ))
                }
            }
        }
    }
    if !opts.layers.is_empty() {
        let all: Vec<String> = layers.iter().map(|l| l.name.clone()).collect();
        layers.retain(|l| opts.layers.iter().any(|w| l.name.starts_with(w.as_str())));
        if layers.is_empty() {
            return Err(ViewerError::Usage(format!(
                "--layers {} matches none of the loaded layers ({})",
                opts.layers.join(","),
                all.join(", ")
            )));
        }
    }
    if layers.is_empty() {
        return Err(ViewerError::Usage(format!(
            "nothing to show in {}: no gt/, triangulated/, fit/ or generated/ arrays found",
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    for (i, l) in layers.iter_mut().enumerate() {
        l.color = style::layer_color(i, &l.name);
    }
    let mut pr = Project {
        layers,
        session,
        dataset,
        fps: 60.0,
        frames: 1,
        notes,
    };
    pr.retime();
    Ok(pr)
}

/// fps of the session folder a file lives in (file in the session or one folder below).
fn session_fps_near(p: &Path) -> Option<f64> {
    let mut dir = p.parent();
    for _ in 0..2 {
        let d = dir?;
        let s = d.join("session.toml");
        if s.exists() {
            return SessionInfo::read(&s).ok().map(|i| i.fps);
        }
        dir = d.parent();
    }
    None
}

fn load_session(root: &Path, notes: &mut Vec<String>) -> Result<(SessionContext, Vec<Layer>)> {
    let sp = SessionPaths::new(root);
    let info = SessionInfo::read(&sp.session_toml())?;
    let fps = info.fps;
    let calibration = if sp.calibration().exists() {
        Some(Calibration::read(&sp.calibration())?)
    } else {
        None
    };
    let waveform = if sp.audio().exists() {
        Some(load_waveform(&sp.audio(), 4000)?)
    } else {
        None
    };
    let marks = info
        .commands
        .iter()
        .map(|c| Mark {
            label: c.word.clone(),
            start: c.start,
            end: c.end,
        })
        .collect();
    let mut layers = Vec::new();
    // Ground truth.
    let mut gt_parts = Vec::new();
    if let Some((dog, key)) = sp.gt_of("dog").filter(|(p, _)| p.exists()) {
        let a = NpzIn::open(&dog)?.f32(key, &[None, Some(20), Some(3)])?;
        gt_parts.push(PointSeq::from_array(SkelKind::Dog, &a));
    }
    if let Some((human, body_key)) = sp.gt_of("body").filter(|(p, _)| p.exists()) {
        let mut z = NpzIn::open(&human)?;
        // Older synthetic sessions called the body joints `keypoints`.
        let key = if z.has(body_key) {
            body_key
        } else {
            "keypoints"
        };
        let a = z.f32(key, &[None, Some(24), Some(3)])?;
        gt_parts.push(PointSeq::from_array(SkelKind::Body, &a));
        let hands_key = sp.gt_of("hands").map_or("hands", |(_, key)| key);
        if z.has(hands_key) {
            let h = z.f32(hands_key, &[None, Some(42), Some(3)])?;
            gt_parts.push(PointSeq::from_array(SkelKind::Hands, &h));
        }
    }
    if !gt_parts.is_empty() {
        layers.push(Layer {
            name: "gt".into(),
            color: [0; 3],
            fps,
            parts: gt_parts,
            mesh: None,
            visible: true,
            source: sp.gt(""),
        });
    }
    // Triangulations: one layer with every skeleton found.
    let tri_dir = sp.triangulated_dir();
    let mut tri_parts = Vec::new();
    for f in sorted_files(&tri_dir, "npz") {
        tri_parts.push(load_triangulated(&f, notes)?);
    }
    if !tri_parts.is_empty() {
        layers.push(Layer {
            name: "triangulated".into(),
            color: [0; 3],
            fps,
            parts: tri_parts,
            mesh: None,
            visible: true,
            source: tri_dir,
        });
    }
    // Fit.
    let fit = sp.fit("dog");
    if fit.exists() {
        let mut l = load_fit(&fit, fps)?;
        l.name = "fit".into();
        layers.push(l);
    }
    // Generated samples.
    // a bad auto-discovered file is skipped with a note, never fatal for the session
    let mut reactions = Vec::new();
    for f in sorted_files(&sp.generated_dir(), "npz") {
        match load_generated(&f, Some(fps)) {
            Ok(l) => {
                layers.extend(l);
                reactions.extend(read_reactions(&f, notes));
            }
            Err(e) => notes.push(format!("skipped a generated layer: {e}")),
        }
    }
    for l in &layers {
        if l.frames() != info.frames {
            notes.push(format!(
                "{}: layer {} has {} frames, session.toml says {}",
                root.display(),
                l.name,
                l.frames(),
                info.frames
            ));
        }
    }
    Ok((
        SessionContext {
            root: root.to_path_buf(),
            info,
            calibration,
            waveform,
            marks,
            reactions,
            detections: HashMap::new(),
            masks: HashMap::new(),
        },
        layers,
    ))
}

fn sorted_files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().and_then(|e| e.to_str()) == Some(ext))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("layer")
        .to_string()
}

fn kind_for(p: &Path, joints: usize, notes: &mut Vec<String>) -> SkelKind {
    let by_name = match stem(p).as_str() {
        "dog" => Some(SkelKind::Dog),
        "body" | "human" => Some(SkelKind::Body),
        "hands" => Some(SkelKind::Hands),
        _ => None,
    };
    let by_j = SkelKind::from_joints(joints);
    match by_name {
        Some(k) if k != by_j => {
            notes.push(format!(
                "{}: {} joints do not match the {} skeleton; drawn as points without bones",
                p.display(),
                joints,
                k.name()
            ));
            SkelKind::Points
        }
        _ => {
            if by_j == SkelKind::Points {
                notes.push(format!(
                    "{}: {} joints match no built-in skeleton (dog 20, body 24, hands 42); drawn as points",
                    p.display(),
                    joints
                ));
            }
            by_j
        }
    }
}

/// `triangulated/<skeleton>.npz`: `points` (F, J, 3) and `error` (F, J).
fn load_triangulated(p: &Path, notes: &mut Vec<String>) -> Result<PointSeq> {
    let mut z = NpzIn::open(p)?;
    let a = z.f32("points", &[None, None, Some(3)])?;
    let kind = kind_for(p, a.shape()[1], notes);
    let mut s = PointSeq::from_array(kind, &a);
    if z.has("error") {
        let e = z.f32("error", &[Some(s.frames), Some(s.joints)])?;
        s.scalar = Some((ScalarKind::ErrorPx, e.iter().copied().collect()));
    }
    Ok(s)
}

fn fps_key(z: &mut NpzIn, default: Option<f64>) -> Result<Option<f64>> {
    if z.has("fps") {
        let a = z.read::<f32>("fps", &[Some(1)]);
        let v = match a {
            Ok(a) => a.iter().next().map(|&x| x as f64),
            Err(_) => z.read::<f64>("fps", &[Some(1)])?.iter().next().copied(),
        };
        match v {
            Some(f) if f.is_finite() && f > 0.0 => return Ok(Some(f)),
            _ => {
                return Err(ViewerError::input(
                    z.path(),
                    "array `fps` must hold one positive number",
                ))
            }
        }
    }
    Ok(default)
}

/// `fit/dog.npz`: `vertices` (F, V, 3), `faces` (M, 3) uint32 (int32 accepted), optional
/// `keypoints` (F, 20, 3).
pub fn load_fit(p: &Path, fps: f64) -> Result<Layer> {
    let mut z = NpzIn::open(p)?;
    let v = z.f32("vertices", &[None, None, Some(3)])?;
    let faces: Vec<[u32; 3]> = match z.read::<u32>("faces", &[None, Some(3)]) {
        Ok(f) => f
            .as_slice()
            .unwrap_or(&[])
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
        Err(_) => {
            let f = z.read::<i32>("faces", &[None, Some(3)])?;
            let mut out = Vec::new();
            for c in f.iter().copied().collect::<Vec<i32>>().chunks_exact(3) {
                if c.iter().any(|&x| x < 0) {
                    return Err(ViewerError::input(p, "array `faces` has a negative index"));
                }
                out.push([c[0] as u32, c[1] as u32, c[2] as u32]);
            }
            out
        }
    };
    let (frames, nv) = (v.shape()[0], v.shape()[1]);
    if let Some(bad) = faces.iter().flatten().find(|&&i| i as usize >= nv) {
        return Err(ViewerError::input(
            p,
            format!("array `faces` indexes vertex {bad} but `vertices` has {nv} per frame"),
        ));
    }
    let positions = triples(&v);
    let fps = fps_key(&mut z, Some(fps))?.unwrap_or(fps);
    let mut parts = Vec::new();
    if z.has("keypoints") {
        let k = z.f32("keypoints", &[Some(frames), Some(20), Some(3)])?;
        parts.push(PointSeq::from_array(SkelKind::Dog, &k));
    }
    Ok(Layer {
        name: stem(p),
        color: [0; 3],
        fps,
        parts,
        mesh: Some(MeshSeq {
            frames,
            verts: nv,
            positions,
            faces,
        }),
        visible: true,
        source: p.to_path_buf(),
    })
}

/// `generated/<name>.npz`: `keypoints` (N, F, 20, 3) or (F, 20, 3), `fps` (1,).
pub fn load_generated(p: &Path, default_fps: Option<f64>) -> Result<Vec<Layer>> {
    let mut z = NpzIn::open(p)?;
    let fps = fps_key(&mut z, default_fps)?.unwrap_or(60.0);
    let a = z.f32("keypoints", &[None, None, Some(20), Some(3)]);
    let samples: Vec<ArrayD<f32>> = match a {
        Ok(a) => a.axis_iter(Axis(0)).map(|s| s.to_owned()).collect(),
        Err(_) => vec![z
            .f32("keypoints", &[None, Some(20), Some(3)])
            .map_err(|_| {
                ViewerError::input(
                    p,
                    "array `keypoints` must be (N, F, 20, 3) or (F, 20, 3) dog keypoints in metres",
                )
            })?],
    };
    let n = samples.len();
    Ok(samples
        .iter()
        .enumerate()
        .map(|(i, s)| Layer {
            name: if n == 1 {
                format!("gen:{}", stem(p))
            } else {
                format!("gen:{}#{i}", stem(p))
            },
            color: [0; 3],
            fps,
            parts: vec![PointSeq::from_array(SkelKind::Dog, s)],
            mesh: None,
            visible: true,
            source: p.to_path_buf(),
        })
        .collect())
}

/// Any keypoint npz: decides by its keys (see the module docs).
pub fn load_npz_layers(
    p: &Path,
    session_fps: Option<f64>,
    notes: &mut Vec<String>,
) -> Result<Vec<Layer>> {
    let mut z = NpzIn::open(p)?;
    let keys = z.keys()?;
    let has = |k: &str| keys.iter().any(|x| x == k);
    let fps_default = session_fps;
    if has("vertices") && has("faces") {
        drop(z);
        if !has("fps") && fps_default.is_none() {
            notes.push(format!(
                "{}: no `fps` array and no session.toml beside it; assuming 60 fps",
                p.display()
            ));
        }
        return Ok(vec![load_fit(p, fps_default.unwrap_or(60.0))?]);
    }
    let fps = fps_key(&mut z, fps_default)?;
    let fps = match fps {
        Some(f) => f,
        None => {
            notes.push(format!(
                "{}: no `fps` array and no session.toml beside it; assuming 60 fps",
                p.display()
            ));
            60.0
        }
    };
    if has("points") {
        drop(z);
        let s = load_triangulated(p, notes)?;
        return Ok(vec![layer_of(p, fps, vec![s])]);
    }
    if has("joints") {
        let a = z.f32("joints", &[None, Some(24), Some(3)])?;
        if a.shape()[0] == 0 {
            return Err(ViewerError::input(p, "array `joints` has 0 frames"));
        }
        let mut parts = vec![PointSeq::from_array(SkelKind::Body, &a)];
        if has("hands") {
            // the same frames as `joints`
            let h = z.f32("hands", &[Some(a.shape()[0]), Some(42), Some(3)])?;
            parts.push(PointSeq::from_array(SkelKind::Hands, &h));
        }
        return Ok(vec![layer_of(p, fps, parts)]);
    }
    if has("keypoints") {
        let a = z.f32("keypoints", &[None, None, None, None]);
        if a.is_ok() {
            drop(z);
            return load_generated(p, Some(fps));
        }
        let a = z.f32("keypoints", &[None, None, Some(3)])?;
        if a.shape()[0] == 0 || a.shape()[1] == 0 {
            return Err(ViewerError::input(
                p,
                format!(
                    "array `keypoints` has shape {:?}: no frames or no joints to draw",
                    a.shape()
                ),
            ));
        }
        let kind = kind_for(p, a.shape()[1], notes);
        return Ok(vec![layer_of(p, fps, vec![PointSeq::from_array(kind, &a)])]);
    }
    Err(ViewerError::input(
        p,
        format!(
            "no array the viewer knows (keys: {}); expected `keypoints` (F, J, 3) or (N, F, 20, 3), `points` (F, J, 3), `joints` (F, 24, 3) or `vertices` + `faces`",
            keys.join(", ")
        ),
    ))
}

fn layer_of(p: &Path, fps: f64, parts: Vec<PointSeq>) -> Layer {
    Layer {
        name: stem(p),
        color: [0; 3],
        fps,
        parts,
        mesh: None,
        visible: true,
        source: p.to_path_buf(),
    }
}

fn load_glb_layer(p: &Path, fps: f64, animation: Option<&str>) -> Result<Layer> {
    let m = crate::gltf_play::load(p, fps, animation)?;
    Ok(Layer {
        name: stem(p),
        color: [0; 3],
        fps,
        parts: Vec::new(),
        mesh: Some(m),
        visible: true,
        source: p.to_path_buf(),
    })
}

/// Read `keypoints2d/<camera>.npz`.
pub fn load_detections(p: &Path) -> Result<Detections> {
    let mut z = NpzIn::open(p)?;
    let mut parts = Vec::new();
    for (key, kind) in [
        ("dog", SkelKind::Dog),
        ("body", SkelKind::Body),
        ("hands", SkelKind::Hands),
    ] {
        if z.has(key) {
            let a = z.f32(key, &[None, None, Some(3)])?;
            let (f, j) = (a.shape()[0], a.shape()[1]);
            let kind = if SkelKind::from_joints(j) == kind {
                kind
            } else {
                SkelKind::Points
            };
            let data = triples(&a);
            parts.push((kind, f, j, data));
        }
    }
    Ok(Detections { parts })
}

/// Read `masks/<camera>.npz` (either layout of [`ipet_core::mask_npz`]).
pub fn load_masks(p: &Path) -> Result<MaskSeq> {
    let (m, scale) = ipet_core::mask_npz::read_mask(p)?;
    if scale < 1 {
        return Err(ViewerError::input(p, "array `scale` must be >= 1"));
    }
    let sh = m.shape().to_vec();
    Ok(MaskSeq {
        frames: sh[0],
        height: sh[1],
        width: sh[2],
        scale: scale as u32,
        data: m.iter().copied().collect(),
    })
}

/// Longest side (px) a PNG mask is kept at in memory; larger masks are reduced by a whole
/// factor (a reduced pixel is human when any of its source pixels is).
const MASK_MAX_WIDTH: u32 = 480;

/// Reads the per-frame PNG masks of `dir` (`ipet_core::mask_png`) into a sequence of `frames`
/// session frames: PNG frame `first + f` is session frame `f` (`first` = the camera's
/// `trim_in`), frames without a PNG are empty. `image_width` is the camera's width (px); all
/// masks must have one size.
pub fn load_mask_pngs(
    dir: &Path,
    image_width: u32,
    first: usize,
    frames: usize,
) -> Result<MaskSeq> {
    use rayon::prelude::*;
    let files = ipet_core::mask_png::masks_in_window(dir, first, frames)?;
    let images = files
        .par_iter()
        .map(|(f, p)| ipet_core::mask_png::read_mask_png(p).map(|m| (*f, p, m)))
        .collect::<Vec<_>>()
        // the first unreadable PNG in frame order is reported, whichever thread failed first
        .into_iter()
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let Some((_, _, m0)) = images.first() else {
        return Err(ViewerError::input(
            dir,
            "no PNG mask for the session's frames",
        ));
    };
    let (w0, h0) = (m0.width, m0.height);
    let k = w0.div_ceil(MASK_MAX_WIDTH).max(1);
    let (width, height) = (w0.div_ceil(k) as usize, h0.div_ceil(k) as usize);
    let mut data = vec![0u8; frames * height * width];
    for (f, p, m) in &images {
        if (m.width, m.height) != (w0, h0) {
            return Err(ViewerError::input(
                p,
                format!(
                    "mask is {} x {} px but the camera's other masks are {w0} x {h0}; write every mask of a camera at one size",
                    m.width, m.height
                ),
            ));
        }
        let frame = &mut data[f * height * width..(f + 1) * height * width];
        for r in 0..h0 {
            for c in 0..w0 {
                if m.is_on(c, r) {
                    frame[(r / k) as usize * width + (c / k) as usize] = 1;
                }
            }
        }
    }
    let scale = (image_width as f64 / width as f64).round().max(1.0) as u32;
    Ok(MaskSeq {
        frames,
        height,
        width,
        scale,
        data,
    })
}

/// Min/max envelope of a WAV file in `bins` bins.
pub fn load_waveform(p: &Path, bins: usize) -> Result<Waveform> {
    let (samples, sample_rate) = ipet_core::audio::read_wav_mono(p)?;
    let n = samples.len();
    let seconds = n as f64 / f64::from(sample_rate.max(1));
    let bins = bins.max(1);
    let mut out = vec![(0.0f32, 0.0f32); bins];
    for (b, o) in out.iter_mut().enumerate() {
        let a = b * n / bins;
        let e = ((b + 1) * n / bins).max(a + 1).min(n);
        let mut lo = 0.0f32;
        let mut hi = 0.0f32;
        for &s in &samples[a..e] {
            lo = lo.min(s);
            hi = hi.max(s);
        }
        *o = (lo, hi);
    }
    Ok(Waveform { seconds, bins: out })
}

/// Mean per-joint position error (m) between two point sets of the same skeleton over the
/// joints finite in both; `None` when none is.
pub fn mpjpe(a: &[[f32; 3]], b: &[[f32; 3]]) -> Option<f64> {
    if a.len() != b.len() {
        return None;
    }
    let mut s = 0.0f64;
    let mut n = 0usize;
    for (p, q) in a.iter().zip(b) {
        let d = (0..3)
            .map(|k| (p[k] as f64 - q[k] as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        if d.is_finite() {
            s += d;
            n += 1;
        }
    }
    (n > 0).then(|| s / n as f64)
}

/// Mean over the timeline of `layer`'s per-frame MPJPE (m) against `reference` for the
/// skeleton `kind` (frames where either lacks it are skipped); `None` when never shared.
pub fn clip_mpjpe(pr: &Project, layer: usize, reference: usize, kind: SkelKind) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for f in 0..pr.frames {
        if let Some((_, e)) = layer_mpjpe(pr, layer, reference, f)
            .into_iter()
            .find(|(k, _)| *k == kind)
        {
            s += e;
            n += 1;
        }
    }
    (n > 0).then(|| s / n as f64)
}

/// The ground-truth layer of a project (named `gt`), if loaded.
pub fn gt_layer(pr: &Project) -> Option<usize> {
    pr.layers.iter().position(|l| l.name == "gt")
}

/// MPJPE (m) of `layer` against `reference` at timeline frame `f`, per shared skeleton kind.
pub fn layer_mpjpe(pr: &Project, layer: usize, reference: usize, f: usize) -> Vec<(SkelKind, f64)> {
    let (Some(l), Some(r)) = (pr.layers.get(layer), pr.layers.get(reference)) else {
        return Vec::new();
    };
    let (Some(lf), Some(rf)) = (pr.layer_frame(l, f), pr.layer_frame(r, f)) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for p in &l.parts {
        if let Some(q) = r.part(p.kind) {
            if let Some(e) = mpjpe(p.frame(lf), q.frame(rf)) {
                out.push((p.kind, e));
            }
        }
    }
    out
}
