//! Colours: layer palette, left/right joint tints, scalar colour maps (all sRGB 8-bit).

use crate::data::SkelKind;

/// Layer palette, in load order (the ground truth is always near-white).
pub const PALETTE: [[u8; 3]; 6] = [
    [255, 176, 32],
    [64, 200, 255],
    [120, 230, 110],
    [240, 96, 200],
    [255, 240, 90],
    [170, 140, 255],
];

/// Colour of the ground truth layer.
pub const GT_COLOR: [u8; 3] = [235, 235, 235];

/// Tint of left-side joints and bones.
pub const LEFT_TINT: [u8; 3] = [255, 60, 40];
/// Tint of right-side joints and bones.
pub const RIGHT_TINT: [u8; 3] = [40, 110, 255];

/// Base colour of layer `i` named `name`.
pub fn layer_color(i: usize, name: &str) -> [u8; 3] {
    if name == "gt" {
        GT_COLOR
    } else {
        PALETTE[i % PALETTE.len()]
    }
}

/// Side of a joint: -1 left, 1 right, 0 centre.
pub fn side(kind: SkelKind, joint: usize) -> i8 {
    match kind {
        SkelKind::Dog => match ipet_core::skeleton::DOG_JOINTS.get(joint) {
            Some(n) if n.starts_with("L_") => -1,
            Some(n) if n.starts_with("R_") => 1,
            _ => 0,
        },
        SkelKind::Body => match ipet_core::skeleton::SMPL_JOINTS.get(joint) {
            Some(n) if n.starts_with("left_") => -1,
            Some(n) if n.starts_with("right_") => 1,
            _ => 0,
        },
        SkelKind::Hands => {
            if joint < 21 {
                -1
            } else {
                1
            }
        }
        SkelKind::Points => 0,
    }
}

/// Linear interpolation of two sRGB colours.
pub fn mix(a: [u8; 3], b: [u8; 3], t: f32) -> [u8; 3] {
    let f = |x: u8, y: u8| {
        (x as f32 + (y as f32 - x as f32) * t)
            .round()
            .clamp(0.0, 255.0) as u8
    };
    [f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2])]
}

/// Colour of joint `j` of a `kind` skeleton in a layer of colour `base`: left joints are
/// tinted red, right joints blue, centre joints keep the layer colour.
pub fn joint_color(base: [u8; 3], kind: SkelKind, j: usize) -> [u8; 3] {
    match side(kind, j) {
        -1 => mix(base, LEFT_TINT, 0.55),
        1 => mix(base, RIGHT_TINT, 0.55),
        _ => base,
    }
}

/// Green (0) -> yellow -> red (>= `max`): reprojection error colouring.
pub fn error_color(e: f32, max: f32) -> [u8; 3] {
    if !e.is_finite() {
        return [128, 128, 128];
    }
    let t = (e / max).clamp(0.0, 1.0);
    if t < 0.5 {
        mix([40, 220, 60], [250, 230, 40], t * 2.0)
    } else {
        mix([250, 230, 40], [240, 40, 30], (t - 0.5) * 2.0)
    }
}

/// Red (0) -> green (1): confidence colouring.
pub fn confidence_color(c: f32) -> [u8; 3] {
    error_color(1.0 - c.clamp(0.0, 1.0), 1.0)
}

/// sRGB 8-bit to linear float (what the shaders output into an sRGB target).
pub fn srgb_to_linear(c: u8) -> f32 {
    let x = c as f32 / 255.0;
    if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}

/// sRGB 8-bit colour with alpha to a linear RGBA float colour.
pub fn linear(c: [u8; 3], alpha: f32) -> [f32; 4] {
    [
        srgb_to_linear(c[0]),
        srgb_to_linear(c[1]),
        srgb_to_linear(c[2]),
        alpha,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dog_sides_follow_names() {
        assert_eq!(side(SkelKind::Dog, 0), -1); // L_Eye
        assert_eq!(side(SkelKind::Dog, 1), 1); // R_Eye
        assert_eq!(side(SkelKind::Dog, 7), 0); // Withers
        assert_eq!(side(SkelKind::Dog, 19), 1); // R_B_Paw
        assert_eq!(side(SkelKind::Body, 16), -1); // left_shoulder
        assert_eq!(side(SkelKind::Hands, 30), 1);
        assert_ne!(
            joint_color(GT_COLOR, SkelKind::Dog, 0),
            joint_color(GT_COLOR, SkelKind::Dog, 1)
        );
    }

    #[test]
    fn srgb_round_trip() {
        for c in [0u8, 1, 10, 100, 200, 255] {
            let l = srgb_to_linear(c);
            let back = if l <= 0.0031308 {
                l * 12.92
            } else {
                1.055 * l.powf(1.0 / 2.4) - 0.055
            };
            assert_eq!((back * 255.0).round() as u8, c);
        }
    }
}
