// A single-channel image (human mask) drawn over the view in pixel coordinates:
// rect = (x0, y0, x1, y1) in output pixels, colour with the mask value as alpha.
struct Overlay {
    rect: vec4<f32>,
    color: vec4<f32>,
};

@group(1) @binding(0) var<uniform> ov: Overlay;
@group(1) @binding(1) var tex: texture_2d<f32>;
@group(1) @binding(2) var samp: sampler;

struct VOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_main(@builtin(vertex_index) vi: u32) -> VOut {
    var xs = array<f32, 6>(0.0, 1.0, 1.0, 0.0, 1.0, 0.0);
    var ys = array<f32, 6>(0.0, 0.0, 1.0, 0.0, 1.0, 1.0);
    let u = xs[vi];
    let v = ys[vi];
    let px = vec2<f32>(mix(ov.rect.x, ov.rect.z, u), mix(ov.rect.y, ov.rect.w, v));
    var out: VOut;
    // Rect corners are pixel edges, not centres: undo the half-pixel shift of pixel_to_ndc.
    out.pos = vec4<f32>(pixel_to_ndc(px - vec2<f32>(0.5, 0.5)), 0.0, 1.0);
    out.uv = vec2<f32>(u, v);
    return out;
}

@fragment
fn fs_main(in: VOut) -> @location(0) vec4<f32> {
    let m = textureSample(tex, samp, in.uv).r;
    if (m < 0.5) {
        discard;
    }
    return output(ov.color);
}
