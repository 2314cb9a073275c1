//! Draw lists: what one frame of a view shows, built on the CPU from the layers.

use crate::camera::ViewCamera;
use crate::data::{Project, ScalarKind, SkelKind};
use crate::mesh;
use crate::style;
use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

/// One thick line or disc (see `shaders/lines.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct LineInst {
    /// p0.xyz, size (half width or radius, pixels).
    pub a: [f32; 4],
    /// p1.xyz, kind (0 line, 1 disc, 2 pixel line, 3 pixel disc).
    pub b: [f32; 4],
    /// Linear RGBA.
    pub color: [f32; 4],
    /// Depth bias towards the camera (fraction of the depth), unused.
    pub extra: [f32; 4],
}

/// One mesh vertex.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct MeshVertex {
    pub pos: [f32; 3],
    pub normal: [f32; 3],
    /// Linear RGBA.
    pub color: [f32; 4],
}

/// A mask drawn over the view.
#[derive(Debug, Clone)]
pub struct MaskOverlay {
    pub width: u32,
    pub height: u32,
    /// Row-major, 1 = human.
    pub data: Vec<u8>,
    /// Output-pixel rectangle covered (x0, y0, x1, y1; pixel edges).
    pub rect: [f32; 4],
    /// Linear RGBA.
    pub color: [f32; 4],
}

/// Everything one view draws.
#[derive(Debug, Clone, Default)]
pub struct DrawList {
    pub lines: Vec<LineInst>,
    pub mesh_vertices: Vec<MeshVertex>,
    pub mesh_indices: Vec<u32>,
    pub mask: Option<MaskOverlay>,
    /// Clear colour (linear RGBA).
    pub clear: [f32; 4],
}

/// How joints are coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorBy {
    /// Layer colour with left/right tints.
    Layer,
    /// Per-joint reprojection error or confidence where the layer has one.
    Scalar,
}

/// What a view shows.
#[derive(Debug, Clone)]
pub struct SceneOptions {
    pub grid: bool,
    pub dog: bool,
    pub body: bool,
    pub hands: bool,
    pub mesh: bool,
    /// Capsule body around the human skeleton.
    pub capsules: bool,
    pub color_by: ColorBy,
    /// Error (px) shown as full red when colouring by error.
    pub error_max_px: f32,
    /// Trail of one joint: skeleton kind, joint index, frames back.
    pub trail: Option<(SkelKind, usize, usize)>,
    /// Joint disc radius and bone half width at 720 rows (pixels, scaled with the height).
    pub joint_px: f32,
    pub bone_px: f32,
    /// In a capture camera view: the camera's 2D detections and the human mask.
    pub detections: bool,
    pub mask: bool,
    /// Dark background (else light).
    pub dark: bool,
    /// A layer whose human (body and hands only) is drawn in every tile that does not hold
    /// it: the session's human beside a generated dog (figure rows of `gen` layers).
    pub context_human: Option<usize>,
    /// In a capture camera view: the recorded video frame behind it when the session has
    /// the camera's video (`crate::backdrop`).
    pub video: bool,
    /// Opacity of generated layers (`gen…`), below 1 to ghost overlaid samples over the
    /// ground truth (`ipet render --grid frames` with several samples).
    pub ghost: f32,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            grid: true,
            dog: true,
            body: true,
            hands: true,
            mesh: true,
            capsules: false,
            color_by: ColorBy::Layer,
            error_max_px: 10.0,
            trail: None,
            joint_px: 4.5,
            bone_px: 2.0,
            detections: true,
            mask: true,
            dark: true,
            context_human: None,
            video: true,
            ghost: 1.0,
        }
    }
}

fn line(p0: [f32; 3], p1: [f32; 3], size: f32, color: [f32; 4]) -> LineInst {
    LineInst {
        a: [p0[0], p0[1], p0[2], size],
        b: [p1[0], p1[1], p1[2], 0.0],
        color,
        extra: [0.0; 4],
    }
}

fn disc(p: [f32; 3], r: f32, color: [f32; 4], bias: f32) -> LineInst {
    LineInst {
        a: [p[0], p[1], p[2], r],
        b: [p[0], p[1], p[2], 1.0],
        color,
        extra: [bias, 0.0, 0.0, 0.0],
    }
}

fn finite(p: &[f32; 3]) -> bool {
    p.iter().all(|x| x.is_finite())
}

/// Colour (sRGB) of joint `j` of a part drawn with these options.
pub fn joint_srgb(
    base: [u8; 3],
    kind: SkelKind,
    j: usize,
    scalar: Option<(ScalarKind, &[f32])>,
    opts: &SceneOptions,
) -> [u8; 3] {
    match (opts.color_by, scalar) {
        (ColorBy::Scalar, Some((ScalarKind::ErrorPx, s))) => {
            style::error_color(s.get(j).copied().unwrap_or(f32::NAN), opts.error_max_px)
        }
        (ColorBy::Scalar, Some((ScalarKind::Confidence, s))) => {
            style::confidence_color(s.get(j).copied().unwrap_or(0.0))
        }
        _ => style::joint_color(base, kind, j),
    }
}

/// Ground grid on z = 0: `extent` m each side, lines every `step` m.
pub fn grid(list: &mut DrawList, extent: f32, step: f32, dark: bool) {
    let n = (extent / step).round() as i32;
    let c = if dark {
        style::linear([70, 74, 82], 1.0)
    } else {
        style::linear([190, 190, 196], 1.0)
    };
    for i in -n..=n {
        let v = i as f32 * step;
        list.lines
            .push(line([v, -extent, 0.0], [v, extent, 0.0], 0.6, c));
        list.lines
            .push(line([-extent, v, 0.0], [extent, v, 0.0], 0.6, c));
    }
    // Axes: x red, y green.
    list.lines.push(line(
        [0.0; 3],
        [0.5, 0.0, 0.0],
        1.2,
        style::linear([220, 60, 60], 1.0),
    ));
    list.lines.push(line(
        [0.0; 3],
        [0.0, 0.5, 0.0],
        1.2,
        style::linear([60, 200, 60], 1.0),
    ));
}

/// Add layer `li` at timeline frame `f` to `list`.
pub fn add_layer(
    list: &mut DrawList,
    pr: &Project,
    li: usize,
    f: usize,
    cam: &ViewCamera,
    opts: &SceneOptions,
) {
    let Some(layer) = pr.layers.get(li) else {
        return;
    };
    let Some(lf) = pr.layer_frame(layer, f) else {
        return;
    };
    let s = cam.size[1] as f32 / 720.0;
    let alpha = if layer.name.starts_with("gen") {
        opts.ghost.clamp(0.05, 1.0)
    } else {
        1.0
    };
    for part in &layer.parts {
        let on = match part.kind {
            SkelKind::Dog | SkelKind::Points => opts.dog,
            SkelKind::Body => opts.body,
            SkelKind::Hands => opts.hands,
        };
        if !on {
            continue;
        }
        let pts = part.frame(lf);
        let scal = part.frame_scalar(lf);
        let (bone, joint) = match part.kind {
            SkelKind::Hands => (opts.bone_px * 0.6 * s, opts.joint_px * 0.55 * s),
            SkelKind::Body => (opts.bone_px * 0.9 * s, opts.joint_px * 0.8 * s),
            _ => (opts.bone_px * s, opts.joint_px * s),
        };
        // Depth bias as a fraction of the depth: 2% (12 cm at 6 m), less for the small hands.
        let bias = match part.kind {
            SkelKind::Hands => 0.006,
            _ => 0.02,
        };
        if let Some(sk) = part.kind.skeleton() {
            for (c, p) in sk.bones() {
                let (Some(a), Some(b)) = (pts.get(p), pts.get(c)) else {
                    continue;
                };
                if !finite(a) || !finite(b) {
                    continue;
                }
                // A bone takes the colour of its child joint (left/right sides).
                let col = joint_srgb(layer.color, part.kind, c, None, opts);
                let col = style::mix(col, [0, 0, 0], 0.15);
                list.lines
                    .push(line(*a, *b, bone, style::linear(col, alpha)));
            }
        }
        for (j, p) in pts.iter().enumerate() {
            if !finite(p) {
                continue;
            }
            let col = joint_srgb(layer.color, part.kind, j, scal, opts);
            list.lines
                .push(disc(*p, joint, style::linear(col, alpha), bias));
        }
        if let Some((kind, joint_i, back)) = opts.trail {
            if kind == part.kind {
                let start = lf.saturating_sub(back);
                let col = style::joint_color(layer.color, part.kind, joint_i);
                for k in start..lf {
                    let (Some(a), Some(b)) =
                        (part.frame(k).get(joint_i), part.frame(k + 1).get(joint_i))
                    else {
                        continue;
                    };
                    if finite(a) && finite(b) {
                        let alpha = 0.15 + 0.85 * (k - start) as f32 / back.max(1) as f32;
                        list.lines
                            .push(line(*a, *b, 1.2 * s, style::linear(col, alpha)));
                    }
                }
            }
        }
        if opts.capsules && part.kind == SkelKind::Body {
            if let Some(sk) = part.kind.skeleton() {
                let (pos, faces) = mesh::capsules(pts, &sk.bones(), 0.055);
                let col = style::mix(layer.color, [120, 120, 120], 0.3);
                push_mesh(list, &pos, &faces, style::linear(col, 0.55));
            }
        }
    }
    if opts.mesh {
        if let Some(m) = &layer.mesh {
            let pos = m.frame(lf);
            push_mesh(list, pos, &m.faces, style::linear(layer.color, 1.0));
        }
    }
}

/// Append a mesh with per-vertex normals (rayon) in one colour.
pub fn push_mesh(list: &mut DrawList, pos: &[[f32; 3]], faces: &[[u32; 3]], color: [f32; 4]) {
    let base = list.mesh_vertices.len() as u32;
    let normals = mesh::vertex_normals(pos, faces);
    let verts: Vec<MeshVertex> = pos
        .par_iter()
        .zip(normals.par_iter())
        .map(|(p, n)| MeshVertex {
            pos: *p,
            normal: *n,
            color,
        })
        .collect();
    list.mesh_vertices.extend(verts);
    list.mesh_indices.extend(
        faces
            .iter()
            .filter(|f| f.iter().all(|&i| (i as usize) < pos.len()))
            .filter(|f| f.iter().all(|&i| finite(&pos[i as usize])))
            .flat_map(|f| [base + f[0], base + f[1], base + f[2]]),
    );
}

/// 2D detections of camera `name` at timeline frame `f`, drawn in pixels of a view of
/// `out_size` whose capture image is `cam_size`; plus the human mask.
pub fn add_capture_overlays(
    list: &mut DrawList,
    pr: &mut Project,
    name: &str,
    f: usize,
    cam_size: [u32; 2],
    out_size: [u32; 2],
    opts: &SceneOptions,
) {
    let fps = pr.fps;
    let Some(sess) = pr.session.as_mut() else {
        return;
    };
    let sf = ((f as f64 / fps) * sess.info.fps).round() as usize;
    let sx = out_size[0] as f32 / cam_size[0].max(1) as f32;
    let sy = out_size[1] as f32 / cam_size[1].max(1) as f32;
    let to_out = |x: f32, y: f32| [(x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5, 0.0];
    let s = out_size[1] as f32 / 720.0;
    if opts.mask {
        if let Some(m) = sess.masks(name) {
            if let Some(data) = m.frame(sf) {
                let sc = m.scale as f32;
                list.mask = Some(MaskOverlay {
                    width: m.width as u32,
                    height: m.height as u32,
                    data: data.to_vec(),
                    rect: [
                        0.0,
                        0.0,
                        m.width as f32 * sc * sx,
                        m.height as f32 * sc * sy,
                    ],
                    color: style::linear([90, 160, 255], 0.28),
                });
            }
        }
    }
    if opts.detections {
        if let Some(d) = sess.detections(name) {
            for (kind, frames, joints, data) in &d.parts {
                if sf >= *frames {
                    continue;
                }
                let on = match kind {
                    SkelKind::Dog | SkelKind::Points => opts.dog,
                    SkelKind::Body => opts.body,
                    SkelKind::Hands => opts.hands,
                };
                if !on {
                    continue;
                }
                let row = &data[sf * joints..(sf + 1) * joints];
                let r = if *kind == SkelKind::Hands { 2.0 } else { 3.5 } * s;
                for kp in row {
                    if !(kp[0].is_finite() && kp[1].is_finite()) || kp[2] <= 0.0 {
                        continue;
                    }
                    // Detections: rings in the skeleton's colour (dog warm, human cool), alpha
                    // by score.
                    let col = style::linear(
                        style::detection_color(*kind),
                        0.35 + 0.65 * kp[2].clamp(0.0, 1.0),
                    );
                    let p = to_out(kp[0], kp[1]);
                    list.lines.push(LineInst {
                        a: [p[0], p[1], 0.0, r],
                        b: [p[0], p[1], 0.0, 3.0],
                        color: col,
                        extra: [0.0; 4],
                    });
                }
            }
        }
    }
}

/// The background colour of a view.
pub fn clear_color(dark: bool) -> [f32; 4] {
    if dark {
        style::linear([24, 26, 32], 1.0)
    } else {
        style::linear([250, 250, 250], 1.0)
    }
}

/// Draw list of `layers` at timeline frame `f`: grid, skeletons, meshes and, for a capture
/// camera view, that camera's detections and mask.
pub fn build(
    pr: &mut Project,
    layers: &[usize],
    f: usize,
    cam: &ViewCamera,
    capture: Option<&str>,
    opts: &SceneOptions,
) -> DrawList {
    let mut list = DrawList {
        clear: clear_color(opts.dark),
        ..Default::default()
    };
    if opts.grid {
        grid(&mut list, 3.0, 0.5, opts.dark);
    }
    for &li in layers {
        add_layer(&mut list, pr, li, f, cam, opts);
    }
    if let Some(h) = opts.context_human.filter(|h| !layers.contains(h)) {
        let human = SceneOptions {
            dog: false,
            mesh: false,
            trail: None,
            ..opts.clone()
        };
        add_layer(&mut list, pr, h, f, cam, &human);
    }
    if let Some(name) = capture {
        let cam_size = pr
            .session
            .as_ref()
            .and_then(|s| s.calibration.as_ref())
            .and_then(|c| c.cameras.iter().find(|c| c.name == name))
            .map(|c| c.size)
            .unwrap_or(cam.size);
        add_capture_overlays(&mut list, pr, name, f, cam_size, cam.size, opts);
    }
    list
}
