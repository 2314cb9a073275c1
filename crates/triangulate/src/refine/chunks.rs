//! Long clips are solved in chunks (module documentation, "Solver"): the frame ranges
//! ([`chunk_ranges`]) and the stitching of the chunks' solutions with linear ramps over the
//! overlaps.

use super::RefineParams;
use crate::track::Track3d;
use ndarray::Array3;
use std::ops::Range;

/// The chunks (frame ranges) [`refine`](super::refine) solves for a clip of `frames` frames: `chunk` frames
/// each (the whole clip when `chunk` is 0 or at least `frames`), consecutive chunks overlapping
/// by at least `overlap` frames (clamped to `chunk / 2`), the last one ending at the clip's end.
pub fn chunk_ranges(frames: usize, chunk: usize, overlap: usize) -> Vec<Range<usize>> {
    if frames == 0 {
        return Vec::new();
    }
    if chunk == 0 || chunk >= frames {
        return std::iter::once(0..frames).collect();
    }
    let overlap = overlap.min(chunk / 2);
    let step = (chunk - overlap).max(1);
    let mut out = Vec::new();
    let mut s = 0;
    while s + chunk < frames {
        out.push(s..s + chunk);
        s += step;
    }
    out.push(frames - chunk..frames);
    out
}

/// The refined track: `init` with the points replaced by the chunks' solutions `solved`
/// (frame range, local points in metres, per local point whether it is a variable), each
/// weighted by a ramp over the first and last `overlap + 1` frames of its chunk (not at the
/// clip's ends) and averaged; NaN where no chunk has a variable.
pub(super) fn stitch(
    init: &Track3d,
    solved: &[(Range<usize>, Vec<f64>, Vec<bool>)],
    params: &RefineParams,
) -> Track3d {
    let (frames, joints) = (init.frames(), init.joints());
    // Stitch with linear ramps over the overlaps.
    let ramp = params.overlap.min(params.chunk / 2) as f64 + 1.0;
    let mut acc = Array3::<f64>::zeros((frames, joints, 3));
    let mut wsum = ndarray::Array2::<f64>::zeros((frames, joints));
    for (r, x, sup) in solved {
        for (t, f) in r.clone().enumerate() {
            let mut w: f64 = 1.0;
            if r.start > 0 {
                w = w.min((t + 1) as f64 / ramp);
            }
            if r.end < frames {
                w = w.min((r.end - f) as f64 / ramp);
            }
            for j in 0..joints {
                if !sup[t * joints + j] {
                    continue;
                }
                let i = (t * joints + j) * 3;
                for a in 0..3 {
                    acc[[f, j, a]] += w * x[i + a];
                }
                wsum[[f, j]] += w;
            }
        }
    }
    let mut track = init.clone();
    for f in 0..frames {
        for j in 0..joints {
            let w = wsum[[f, j]];
            for a in 0..3 {
                track.points[[f, j, a]] = if w > 0.0 {
                    (acc[[f, j, a]] / w) as f32
                } else {
                    f32::NAN
                };
            }
        }
    }
    track
}
