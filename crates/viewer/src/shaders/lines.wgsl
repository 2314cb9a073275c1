// Screen-space thick lines and discs, one instance each (6 vertices: a quad).
// kind 0: 3D line p0-p1, 1: 3D disc at p0, 2: 2D line in pixels, 3: 2D disc in pixels.
// size = half width (lines) or radius (discs) in pixels; bias (a fraction of the depth)
// pulls discs towards the camera along their ray so joints draw over the bones that meet them.
struct Inst {
    @location(0) a: vec4<f32>, // p0.xyz, size px
    @location(1) b: vec4<f32>, // p1.xyz, kind
    @location(2) color: vec4<f32>,
    @location(3) extra: vec4<f32>, // depth bias (fraction of depth), unused
};

struct VOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) color: vec4<f32>,
    @location(1) uv: vec2<f32>,
    @location(2) @interpolate(flat) disc: f32,
};

@vertex
fn vs_main(@builtin(vertex_index) vi: u32, inst: Inst) -> VOut {
    var out: VOut;
    var corner_x = array<f32, 6>(-1.0, 1.0, 1.0, -1.0, 1.0, -1.0);
    var corner_y = array<f32, 6>(-1.0, -1.0, 1.0, -1.0, 1.0, 1.0);
    let cx = corner_x[vi];
    let cy = corner_y[vi];
    let kind = i32(inst.b.w + 0.5);
    let size = inst.a.w;
    let wh = cam.viewport.xy;
    out.color = inst.color;
    out.uv = vec2<f32>(cx, cy);
    out.disc = select(0.0, 1.0, kind == 1 || kind == 3);
    if (kind >= 2) {
        // Pixel coordinates, drawn on top (depth 0).
        let p0 = inst.a.xy;
        let p1 = select(inst.b.xy, p0, kind == 3);
        var px: vec2<f32>;
        if (kind == 3) {
            px = p0 + vec2<f32>(cx, cy) * size;
        } else {
            let d = p1 - p0;
            let len = max(length(d), 1e-6);
            let dir = d / len;
            let nrm = vec2<f32>(-dir.y, dir.x);
            let base = select(p0 - dir * size, p1 + dir * size, cx > 0.0);
            px = base + nrm * cy * size;
        }
        out.pos = vec4<f32>(pixel_to_ndc(px), 0.0, 1.0);
        return out;
    }
    var c0 = to_cam(inst.a.xyz);
    var c1 = to_cam(inst.b.xyz);
    let near = cam.viewport.z;
    if (kind == 1) {
        // Pull the disc towards the camera along its ray by a fraction of its depth
        // (scale-free: works for scenes in metres or millimetres).
        let pulled = c0 * (1.0 - inst.extra.x);
        if (pulled.z > near) {
            c0 = pulled;
        }
        if (c0.z <= near) {
            out.pos = vec4<f32>(2.0, 2.0, 2.0, 1.0); // outside the clip volume
            return out;
        }
        let clip = cam_to_clip(c0);
        let off = vec2<f32>(cx, cy) * size * 2.0 / wh;
        out.pos = vec4<f32>(clip.xy + off * clip.w, clip.z, clip.w);
        return out;
    }
    // Line: clip against the near plane in camera space.
    if (c0.z <= near && c1.z <= near) {
        out.pos = vec4<f32>(2.0, 2.0, 2.0, 1.0);
        return out;
    }
    if (c0.z <= near) {
        c0 = mix(c1, c0, (c1.z - near * 1.001) / (c1.z - c0.z));
    }
    if (c1.z <= near) {
        c1 = mix(c0, c1, (c0.z - near * 1.001) / (c0.z - c1.z));
    }
    let q0 = cam_to_clip(c0);
    let q1 = cam_to_clip(c1);
    let n0 = q0.xy / q0.w;
    let n1 = q1.xy / q1.w;
    let d = (n1 - n0) * wh * 0.5;
    let len = max(length(d), 1e-6);
    let dir = d / len;
    let nrm = vec2<f32>(-dir.y, dir.x);
    let use1 = cx > 0.0;
    let q = select(q0, q1, use1);
    let along = select(-1.0, 1.0, use1);
    let off_px = dir * along * size + nrm * cy * size;
    let off = off_px * 2.0 / wh;
    out.pos = vec4<f32>(q.xy + off * q.w, q.z, q.w);
    return out;
}

@fragment
fn fs_main(in: VOut) -> @location(0) vec4<f32> {
    var c = in.color;
    if (in.disc > 0.5) {
        let r = length(in.uv);
        if (r > 1.0) {
            discard;
        }
        // Dark rim in the outer fifth; the centre keeps the exact colour.
        if (r > 0.8) {
            c = vec4<f32>(c.rgb * 0.35, c.a);
        }
    }
    return output(c);
}
