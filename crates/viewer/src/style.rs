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

/// How far left joints go towards white and right joints towards black (a layer keeps one
/// hue: left light, right dark, centre the layer colour itself, the swatch).
pub const SIDE_SHADE: f32 = 0.4;
/// The human of a layer is its colour this much towards [`HUMAN_GREY`]: the dog carries the
/// layer's full colour, the human a paler one of the same hue.
pub const HUMAN_FADE: f32 = 0.45;
pub const HUMAN_GREY: [u8; 3] = [150, 150, 150];

/// 2D detections of a capture camera, per skeleton (the dog's red, the human's deep blue:
/// hues no layer of [`PALETTE`] uses).
pub const DETECTION_DOG: [u8; 3] = [255, 60, 60];
pub const DETECTION_BODY: [u8; 3] = [60, 100, 255];
pub const DETECTION_HANDS: [u8; 3] = [120, 140, 255];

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

/// The colour a `kind` skeleton of a layer of colour `base` is drawn in (its centre joints):
/// the layer colour for the dog, the paler [`HUMAN_FADE`] of it for the human.
pub fn part_color(base: [u8; 3], kind: SkelKind) -> [u8; 3] {
    match kind {
        SkelKind::Body | SkelKind::Hands => mix(base, HUMAN_GREY, HUMAN_FADE),
        SkelKind::Dog | SkelKind::Points => base,
    }
}

/// Colour of joint `j` of a `kind` skeleton in a layer of colour `base`: [`part_color`],
/// lighter for left joints and darker for right ones ([`SIDE_SHADE`]); one hue per layer.
pub fn joint_color(base: [u8; 3], kind: SkelKind, j: usize) -> [u8; 3] {
    let c = part_color(base, kind);
    match side(kind, j) {
        -1 => mix(c, [255, 255, 255], SIDE_SHADE),
        1 => mix(c, [0, 0, 0], SIDE_SHADE),
        _ => c,
    }
}

/// Colour of the 2D detections of a `kind` skeleton in a capture camera view.
pub fn detection_color(kind: SkelKind) -> [u8; 3] {
    match kind {
        SkelKind::Dog | SkelKind::Points => DETECTION_DOG,
        SkelKind::Body => DETECTION_BODY,
        SkelKind::Hands => DETECTION_HANDS,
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

#[cfg(test)]
mod identity_tests {
    use super::*;

    /// Hue (deg) and saturation of an sRGB colour.
    fn hue_sat(c: [u8; 3]) -> (f32, f32) {
        let [r, g, b] = c.map(|x| x as f32 / 255.0);
        let (mx, mn) = (r.max(g).max(b), r.min(g).min(b));
        let d = mx - mn;
        if d < 1e-6 {
            return (0.0, 0.0);
        }
        let h = if mx == r {
            60.0 * (((g - b) / d).rem_euclid(6.0))
        } else if mx == g {
            60.0 * ((b - r) / d + 2.0)
        } else {
            60.0 * ((r - g) / d + 4.0)
        };
        (h, d / mx)
    }

    fn hue_gap(a: f32, b: f32) -> f32 {
        let d = (a - b).abs() % 360.0;
        d.min(360.0 - d)
    }

    /// Every joint of a layer, left, right or centre, dog or human, has the layer's hue; the
    /// human is paler than the dog; the palette's layers are hues apart (issue 18: layers told
    /// apart, the swatch is what is drawn).
    #[test]
    fn one_hue_per_layer_and_the_human_paler_than_the_dog() {
        for (i, base) in PALETTE.iter().enumerate() {
            let (h0, s0) = hue_sat(*base);
            for kind in [SkelKind::Dog, SkelKind::Body] {
                let joints = if kind == SkelKind::Dog { 20 } else { 24 };
                for j in 0..joints {
                    let (h, _) = hue_sat(joint_color(*base, kind, j));
                    assert!(
                        hue_gap(h, h0) < 4.0,
                        "layer {i} {kind:?} joint {j}: hue {h} vs {h0}"
                    );
                }
            }
            assert_eq!(joint_color(*base, SkelKind::Dog, 7), *base); // withers = the swatch
            let (_, sh) = hue_sat(part_color(*base, SkelKind::Body));
            assert!(
                sh < 0.8 * s0,
                "layer {i}: human saturation {sh} vs dog {s0}"
            );
            let l = joint_color(*base, SkelKind::Dog, 0);
            let r = joint_color(*base, SkelKind::Dog, 1);
            let lum = |c: [u8; 3]| c.iter().map(|&x| u32::from(x)).sum::<u32>();
            assert!(
                lum(l) > lum(*base) && lum(r) < lum(*base),
                "layer {i}: left light, right dark"
            );
            for (k, other) in PALETTE.iter().enumerate().skip(i + 1) {
                let gap = hue_gap(h0, hue_sat(*other).0);
                assert!(gap > 12.0, "layers {i} and {k}: hues {gap} deg apart");
            }
        }
        // detections: the dog's and the human's differ
        assert_ne!(
            detection_color(SkelKind::Dog),
            detection_color(SkelKind::Body)
        );
    }
}
