// Lit triangle meshes: Lambert with a headlight-style light plus ambient.
struct VIn {
    @location(0) pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

struct VOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) color: vec4<f32>,
    @location(1) normal_cam: vec3<f32>,
};

@vertex
fn vs_main(v: VIn) -> VOut {
    var out: VOut;
    let c = to_cam(v.pos);
    if (c.z <= cam.viewport.z) {
        // Behind the near plane: the undistorted, linear form lets the clipper cut it.
        out.pos = cam_to_clip_linear(c);
    } else {
        out.pos = cam_to_clip(c);
    }
    out.color = v.color;
    let n = vec3<f32>(dot(cam.r0.xyz, v.normal), dot(cam.r1.xyz, v.normal), dot(cam.r2.xyz, v.normal));
    out.normal_cam = n;
    return out;
}

@fragment
fn fs_main(in: VOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    var n = normalize(in.normal_cam);
    if (!front) {
        n = -n;
    }
    let l = normalize(cam.light.xyz);
    let diffuse = max(dot(n, l), 0.0);
    // Rim term so silhouettes stay readable against the background.
    let rim = pow(1.0 - abs(n.z), 3.0) * 0.15;
    let shade = cam.light.w + (1.0 - cam.light.w) * diffuse + rim;
    return output(vec4<f32>(in.color.rgb * shade, in.color.a));
}
