//! What the HDF5 readers share: opening a file with an error that names it, attributes as text
//! or bytes, and numbers of any integer / float datatype as `f64`. HDF5 itself is read by the
//! pure-Rust `hdf5-reader` crate (no libhdf5).

use super::input_err;
use crate::ImportError;
use hdf5_reader::{Attribute, ByteOrder, Dataset, Datatype, Hdf5File, StringSize};
use std::path::Path;

/// Open an HDF5 file; errors name it and say what to check.
pub(crate) fn open(path: &Path) -> Result<Hdf5File, ImportError> {
    if let Err(e) = std::fs::metadata(path) {
        return Err(input_err(path, format!("cannot read: {e}")));
    }
    Hdf5File::open(path).map_err(|e| {
        input_err(
            path,
            format!(
                "not a readable HDF5 file ({}); give the .h5 file the tool wrote, or its CSV export",
                super::one_line(&e.to_string())
            ),
        )
    })
}

/// The attribute called `name`.
pub(crate) fn attr<'a>(attrs: &'a [Attribute], name: &str) -> Option<&'a Attribute> {
    attrs.iter().find(|a| a.name == name)
}

/// A string attribute (fixed-length or variable-length) as text; `None` if it is not a string.
pub(crate) fn attr_text(a: &Attribute) -> Option<String> {
    match &a.datatype {
        Datatype::String { .. } | Datatype::VarLen { .. } => a.read_string().ok(),
        _ => None,
    }
}

/// The bytes of a fixed-length string attribute up to its first NUL (how PyTables stores a
/// pickle); `None` if it is not a fixed-length string.
pub(crate) fn attr_bytes(a: &Attribute) -> Option<&[u8]> {
    match &a.datatype {
        Datatype::String {
            size: StringSize::Fixed(n),
            ..
        } => {
            let raw = &a.raw_data[..(*n as usize).min(a.raw_data.len())];
            let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
            Some(&raw[..end])
        }
        _ => None,
    }
}

/// An integer or boolean-like attribute (any integer size) as `i64`.
pub(crate) fn attr_int(a: &Attribute) -> Option<i64> {
    let v = number(&a.raw_data, &a.datatype)?;
    (v.fract() == 0.0).then_some(v as i64)
}

/// One element of a numeric datatype (integers of 1-8 bytes, floats of 4 or 8 bytes, either
/// byte order) as `f64`; `None` for other datatypes or too few bytes.
pub(crate) fn number(bytes: &[u8], dt: &Datatype) -> Option<f64> {
    fn ordered<const N: usize>(bytes: &[u8], order: ByteOrder) -> Option<[u8; N]> {
        let mut a: [u8; N] = bytes.get(..N)?.try_into().ok()?;
        if matches!(order, ByteOrder::BigEndian) {
            a.reverse();
        }
        Some(a)
    }
    match dt {
        Datatype::FloatingPoint {
            size: 8,
            byte_order,
        } => Some(f64::from_le_bytes(ordered::<8>(bytes, *byte_order)?)),
        Datatype::FloatingPoint {
            size: 4,
            byte_order,
        } => Some(f64::from(f32::from_le_bytes(ordered::<4>(
            bytes,
            *byte_order,
        )?))),
        Datatype::FixedPoint {
            size,
            signed,
            byte_order,
        } if (1..=8).contains(size) => {
            let n = *size as usize;
            let raw = bytes.get(..n)?;
            let mut le = [0u8; 8];
            le[..n].copy_from_slice(raw);
            if matches!(byte_order, ByteOrder::BigEndian) {
                le[..n].reverse();
            }
            if *signed && le[n - 1] & 0x80 != 0 {
                for b in le.iter_mut().skip(n) {
                    *b = 0xff;
                }
            }
            Some(if *signed {
                i64::from_le_bytes(le) as f64
            } else {
                u64::from_le_bytes(le) as f64
            })
        }
        Datatype::Enum { base, .. } => number(bytes, base),
        _ => None,
    }
}

/// Size in bytes of one element of a numeric datatype.
pub(crate) fn numeric_size(dt: &Datatype) -> Option<usize> {
    match dt {
        Datatype::FloatingPoint { size, .. } if matches!(size, 4 | 8) => Some(*size as usize),
        Datatype::FixedPoint { size, .. } if (1..=8).contains(size) => Some(*size as usize),
        Datatype::Enum { base, .. } => numeric_size(base),
        _ => None,
    }
}

/// A numeric dataset: its shape and its elements (row-major) as `f64`. `Err` says what is wrong
/// (not numeric, unreadable), for a message about the dataset.
pub(crate) fn read_numbers(ds: &Dataset) -> Result<(Vec<usize>, Vec<f64>), String> {
    let dt = ds.dtype();
    let size =
        numeric_size(dt).ok_or_else(|| format!("holds {}, expected numbers", describe(dt)))?;
    let raw = ds
        .read_raw_bytes()
        .map_err(|e| format!("cannot be read ({})", super::one_line(&e.to_string())))?;
    let shape: Vec<usize> = ds.shape().iter().map(|&d| d as usize).collect();
    let n: usize = shape.iter().product();
    if raw.len() < n * size {
        return Err(format!("holds {} bytes, {} expected", raw.len(), n * size));
    }
    let values = raw
        .chunks_exact(size)
        .take(n)
        .map(|c| number(c, dt).unwrap_or(f64::NAN))
        .collect();
    Ok((shape, values))
}

/// The strings of a string dataset (fixed- or variable-length); `Err` if it holds no strings.
pub(crate) fn read_strings(ds: &Dataset) -> Result<Vec<String>, String> {
    ds.read_strings().map_err(|e| match ds.dtype() {
        Datatype::String { .. } | Datatype::VarLen { .. } => {
            format!("cannot be read ({})", super::one_line(&e.to_string()))
        }
        other => format!("holds {}, expected strings", describe(other)),
    })
}

/// A short name of a datatype for messages.
pub(crate) fn describe(dt: &Datatype) -> String {
    match dt {
        Datatype::FixedPoint { size, signed, .. } => {
            format!("{}int{}", if *signed { "" } else { "u" }, 8 * *size as u32)
        }
        Datatype::FloatingPoint { size, .. } => format!("float{}", 8 * *size as u32),
        Datatype::String { .. } | Datatype::VarLen { .. } => "strings".into(),
        Datatype::Compound { .. } => "a compound (table) type".into(),
        Datatype::Array { base, dims } => format!("arrays {dims:?} of {}", describe(base)),
        Datatype::Enum { .. } => "an enum type".into(),
        Datatype::Opaque { .. } => "opaque data".into(),
        Datatype::Reference { .. } => "references".into(),
        Datatype::Bitfield { .. } => "bit fields".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn import_h5_numbers_of_every_width_and_order() {
        let le = ByteOrder::LittleEndian;
        let be = ByteOrder::BigEndian;
        let f8 = Datatype::FloatingPoint {
            size: 8,
            byte_order: le,
        };
        assert_eq!(number(&1.5f64.to_le_bytes(), &f8), Some(1.5));
        let f4b = Datatype::FloatingPoint {
            size: 4,
            byte_order: be,
        };
        assert_eq!(number(&0.25f32.to_be_bytes(), &f4b), Some(0.25));
        let i2 = Datatype::FixedPoint {
            size: 2,
            signed: true,
            byte_order: le,
        };
        assert_eq!(number(&(-3i16).to_le_bytes(), &i2), Some(-3.0));
        let u4b = Datatype::FixedPoint {
            size: 4,
            signed: false,
            byte_order: be,
        };
        assert_eq!(number(&4_000_000_000u32.to_be_bytes(), &u4b), Some(4e9));
        assert_eq!(number(&[1, 2], &f8), None);
    }
}
