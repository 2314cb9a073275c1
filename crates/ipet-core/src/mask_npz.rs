//! Human masks as `masks/<camera>.npz`, in either of two layouts (docs/FORMATS.md):
//!
//! - `mask` `(F, H, W)` uint8 / bool, one byte per cell (1 = human), what numpy users write;
//! - `mask_bits` `(F, H, ⌈W/8⌉)` uint8 with `width` `(1,)` int32 = `W`: the same cells packed
//!   eight to a byte along the width, most significant bit first — `np.packbits(mask, axis=-1)`,
//!   read back with `np.unpackbits(z["mask_bits"], axis=-1, count=int(z["width"][0]))`. ipet
//!   writes this one (`ipet synth`): a 20 s, 60 fps mask of 240 x 135 cells is 4.9 MB to inflate
//!   instead of 39 MB, which is most of what reading a 12-camera session's masks costs.
//!
//! Both carry `scale` `(1,)` int32: cell `(r, c)` covers image pixels `x ∈ [s·c, s·c+s)`,
//! `y ∈ [s·r, s·r+s)`.

use crate::error::CoreError;
use crate::npz::{Compression, NpzIn, NpzOut};
use ndarray::{Array1, Array3};
use std::path::Path;

/// Member of the packed layout.
pub const BITS_KEY: &str = "mask_bits";
/// Member of the one-byte-per-cell layout.
pub const BYTES_KEY: &str = "mask";

/// One frame of a mask, either layout: `height x width` cells.
#[derive(Debug, Clone, Copy)]
pub struct MaskFrame<'a> {
    data: &'a [u8],
    /// Cells per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    packed: bool,
}

impl<'a> MaskFrame<'a> {
    /// A frame of one byte per cell (C order), `data.len() == height * width`.
    pub fn bytes(data: &'a [u8], height: usize, width: usize) -> Self {
        Self {
            data,
            width,
            height,
            packed: false,
        }
    }

    /// Whether cell `(r, c)` is set; cells outside the frame are not.
    #[inline]
    pub fn get(&self, r: usize, c: usize) -> bool {
        if r >= self.height || c >= self.width {
            return false;
        }
        if self.packed {
            let row = self.width.div_ceil(8);
            self.data
                .get(r * row + c / 8)
                .is_some_and(|b| b & (0x80 >> (c % 8)) != 0)
        } else {
            self.data.get(r * self.width + c).is_some_and(|&b| b != 0)
        }
    }
}

/// Which layout a mask file has, and its cell width.
fn layout(path: &Path) -> Result<Option<usize>, CoreError> {
    let mut z = NpzIn::open(path)?;
    if !z.has(BITS_KEY) {
        return Ok(None);
    }
    let w = z.read::<i32>("width", &[Some(1)])?[[0]];
    if w < 1 {
        return Err(CoreError::array(
            path,
            "width",
            format!("is {w}; it must be the mask's width in cells (>= 1) beside `mask_bits`"),
        ));
    }
    Ok(Some(w as usize))
}

/// Visit the frames `range(shape)` of a mask file one at a time (either layout, streamed: the
/// whole mask is never held). `range` gets `[F, H, W]` in cells and returns `[from, to)`.
/// Returns the shape.
pub fn for_each_mask_frame<E: From<CoreError>>(
    path: &Path,
    range: impl FnOnce([usize; 3]) -> Result<(usize, usize), E>,
    mut visit: impl FnMut(usize, MaskFrame<'_>),
) -> Result<[usize; 3], E> {
    match layout(path)? {
        None => stream_bytes(path, range, &mut visit),
        Some(width) => {
            let row = width.div_ceil(8);
            let height = std::cell::Cell::new(0);
            let shape = crate::npz::for_each_u8_frame(
                path,
                BITS_KEY,
                |[nf, nh, nw]| {
                    if nw != row {
                        return Err(E::from(CoreError::array(
                            path,
                            BITS_KEY,
                            format!(
                                "rows of {nw} bytes, but `width` {width} packs into {row}; write it with np.packbits(mask, axis=-1) and width = mask.shape[2]"
                            ),
                        )));
                    }
                    height.set(nh);
                    range([nf, nh, width])
                },
                |f, data| {
                    visit(
                        f,
                        MaskFrame {
                            data,
                            width,
                            height: height.get(),
                            packed: true,
                        },
                    );
                },
            )?;
            Ok([shape[0], shape[1], width])
        }
    }
}

fn stream_bytes<E: From<CoreError>>(
    path: &Path,
    range: impl FnOnce([usize; 3]) -> Result<(usize, usize), E>,
    visit: &mut impl FnMut(usize, MaskFrame<'_>),
) -> Result<[usize; 3], E> {
    let hw = std::cell::Cell::new([0usize; 2]);
    crate::npz::for_each_u8_frame(
        path,
        BYTES_KEY,
        |s| {
            hw.set([s[1], s[2]]);
            range(s)
        },
        |f, data| visit(f, MaskFrame::bytes(data, hw.get()[0], hw.get()[1])),
    )
}

/// The whole mask `(F, H, W)` (one byte per cell, 0 / 1) and its scale, either layout.
pub fn read_mask(path: &Path) -> Result<(Array3<u8>, i32), CoreError> {
    let scale = NpzIn::open(path)?.read::<i32>("scale", &[Some(1)])?[[0]];
    let out: std::cell::RefCell<Option<Array3<u8>>> = std::cell::RefCell::new(None);
    for_each_mask_frame::<CoreError>(
        path,
        |s| {
            *out.borrow_mut() = Some(Array3::zeros((s[0], s[1], s[2])));
            Ok((0, s[0]))
        },
        |f, m| {
            if let Some(o) = out.borrow_mut().as_mut() {
                for ((r, c), v) in o.index_axis_mut(ndarray::Axis(0), f).indexed_iter_mut() {
                    *v = u8::from(m.get(r, c));
                }
            }
        },
    )?;
    let out = out.into_inner().unwrap_or_else(|| Array3::zeros((0, 0, 0)));
    Ok((out, scale))
}

/// Add a mask `(F, H, W)` (non-zero = human) to `z` in the packed layout, with its `scale`.
pub fn add_packed(z: &mut NpzOut, mask: &Array3<u8>, scale: i32) {
    let (nf, nh, nw) = mask.dim();
    let row = nw.div_ceil(8);
    let bits = Array3::from_shape_fn((nf, nh, row), |(f, r, b)| {
        let mut byte = 0u8;
        for k in 0..8 {
            let c = b * 8 + k;
            if c < nw && mask[[f, r, c]] != 0 {
                byte |= 0x80 >> k;
            }
        }
        byte
    });
    z.compression(Compression::Fast)
        .add(BITS_KEY, bits)
        .add("width", Array1::from(vec![nw as i32]))
        .add("scale", Array1::from(vec![scale]));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Array3<u8> {
        // widths that are not a multiple of 8 exercise the last, partial byte of each row
        Array3::from_shape_fn((6, 5, 13), |(f, r, c)| ((f * 7 + r * 3 + c) % 5 == 0) as u8)
    }

    /// The packed layout reads back cell for cell what the one-byte layout holds, streamed
    /// over a range or whole, with the same shape; numpy's bit order (most significant first).
    #[test]
    fn packed_and_byte_masks_read_the_same_cells() {
        let d = tempfile::tempdir().unwrap();
        let m = sample();
        let bytes = d.path().join("bytes.npz");
        let mut z = NpzOut::new();
        z.add(BYTES_KEY, m.clone())
            .add("scale", Array1::from(vec![8i32]));
        z.write(&bytes).unwrap();
        let packed = d.path().join("packed.npz");
        let mut z = NpzOut::new();
        add_packed(&mut z, &m, 8);
        z.write(&packed).unwrap();
        // np.packbits([1,0,0,0,0,1,0,0, 0,0,1,0,0], axis=-1) == [0b1000_0100, 0b0010_0000]
        let bits = NpzIn::open(&packed)
            .unwrap()
            .read::<u8>(BITS_KEY, &[Some(6), Some(5), Some(2)])
            .unwrap();
        assert_eq!(
            m.slice(ndarray::s![0, 0, ..]).to_vec(),
            vec![1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0]
        );
        assert_eq!(
            (bits[[0, 0, 0]], bits[[0, 0, 1]]),
            (0b1000_0100, 0b0010_0000)
        );
        for p in [&bytes, &packed] {
            let (whole, scale) = read_mask(p).unwrap();
            assert_eq!((whole, scale), (m.clone(), 8));
            let mut seen = Vec::new();
            let shape = for_each_mask_frame::<CoreError>(
                p,
                |_| Ok((2, 4)),
                |f, frame| {
                    for r in 0..5 {
                        for c in 0..13 {
                            assert_eq!(frame.get(r, c), m[[f, r, c]] != 0, "{p:?} {f} {r} {c}");
                        }
                    }
                    assert!(
                        !frame.get(5, 0) && !frame.get(0, 13),
                        "outside the frame is not set"
                    );
                    seen.push(f);
                },
            )
            .unwrap();
            assert_eq!((shape, seen), ([6, 5, 13], vec![2, 3]));
        }
    }

    /// A packed mask whose rows do not match its `width`, or without a usable `width`, is
    /// refused naming the file and what to write.
    #[test]
    fn packed_masks_with_a_wrong_width_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.npz");
        // 3 frames x 4 rows x 2 bytes (16 cells a row) with `width` (None = absent)
        let refusal = |width: Option<i32>| {
            let mut z = NpzOut::new();
            z.add(BITS_KEY, Array3::<u8>::zeros((3, 4, 2)))
                .add("scale", Array1::from(vec![8i32]));
            if let Some(w) = width {
                z.add("width", Array1::from(vec![w]));
            }
            z.write(&p).unwrap();
            read_mask(&p).unwrap_err().to_string()
        };
        let e = refusal(Some(30));
        assert!(
            e.contains("m.npz") && e.contains("np.packbits") && e.contains("width` 30"),
            "{e}"
        );
        let e = refusal(Some(0));
        assert!(e.contains("m.npz") && e.contains("width"), "{e}");
        let e = refusal(None);
        assert!(e.contains("m.npz") && e.contains("width"), "{e}");
    }
}
