// Camera shared by every pipeline: OpenCV pinhole + (k1, k2, p1, p2, k3) distortion,
// applied per vertex so that capture-camera views match ipet_core::Camera::project exactly
// at the vertices. Pixel (0, 0) is the centre of the top-left pixel.
struct Camera {
    r0: vec4<f32>,       // world -> camera rotation row 0, w = t.x
    r1: vec4<f32>,       // row 1, w = t.y
    r2: vec4<f32>,       // row 2, w = t.z
    intr: vec4<f32>,     // fx, fy, cx, cy (pixels of the output image)
    dist0: vec4<f32>,    // k1, k2, p1, p2
    dist1: vec4<f32>,    // k3, skew, distortion on (1) / off (0), encode sRGB in shader (1)
    viewport: vec4<f32>, // width, height, near, far
    light: vec4<f32>,    // light direction in camera space (towards the light), ambient
};

@group(0) @binding(0) var<uniform> cam: Camera;

fn to_cam(p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        dot(cam.r0.xyz, p) + cam.r0.w,
        dot(cam.r1.xyz, p) + cam.r1.w,
        dot(cam.r2.xyz, p) + cam.r2.w,
    );
}

// Camera coordinates -> pixel coordinates (distorted when enabled and in front).
fn cam_to_pixel(c: vec3<f32>) -> vec2<f32> {
    let z = max(c.z, 1e-6);
    var x = c.x / z;
    var y = c.y / z;
    if (cam.dist1.z > 0.5) {
        let r2 = x * x + y * y;
        // Beyond ~1.5 rad off-axis the polynomial folds back; leave such points undistorted.
        if (r2 < 2.5) {
            let k1 = cam.dist0.x;
            let k2 = cam.dist0.y;
            let p1 = cam.dist0.z;
            let p2 = cam.dist0.w;
            let k3 = cam.dist1.x;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            x = xd;
            y = yd;
        }
    }
    return vec2<f32>(cam.intr.x * x + cam.dist1.y * y + cam.intr.z, cam.intr.y * y + cam.intr.w);
}

fn pixel_to_ndc(px: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(
        (px.x + 0.5) / cam.viewport.x * 2.0 - 1.0,
        1.0 - (px.y + 0.5) / cam.viewport.y * 2.0,
    );
}

// Depth in [0, 1] between near and far for camera depth z (times z: clip space).
fn clip_z(z: f32) -> f32 {
    let n = cam.viewport.z;
    let f = cam.viewport.w;
    return f * (z - n) / (f - n);
}

// Camera coordinates -> clip space.
fn cam_to_clip(c: vec3<f32>) -> vec4<f32> {
    let ndc = pixel_to_ndc(cam_to_pixel(c));
    let w = max(c.z, 1e-6);
    return vec4<f32>(ndc * w, clip_z(c.z), w);
}

// Linear in camera coordinates (no distortion): valid for points behind the camera.
fn cam_to_clip_linear(c: vec3<f32>) -> vec4<f32> {
    let u = cam.intr.x * c.x + cam.dist1.y * c.y + (cam.intr.z + 0.5) * c.z;
    let v = cam.intr.y * c.y + (cam.intr.w + 0.5) * c.z;
    return vec4<f32>(u / cam.viewport.x * 2.0 - c.z, c.z - v / cam.viewport.y * 2.0, clip_z(c.z), c.z);
}

fn srgb_encode(c: vec3<f32>) -> vec3<f32> {
    let lo = c * 12.92;
    let hi = 1.055 * pow(max(c, vec3<f32>(0.0)), vec3<f32>(1.0 / 2.4)) - 0.055;
    return select(hi, lo, c <= vec3<f32>(0.0031308));
}

fn output(c: vec4<f32>) -> vec4<f32> {
    if (cam.dist1.w > 0.5) {
        return vec4<f32>(srgb_encode(c.rgb), c.a);
    }
    return c;
}
