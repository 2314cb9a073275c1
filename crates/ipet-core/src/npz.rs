//! numpy-compatible `.npz` archives (via `ndarray-npy`), with shape checks and atomic writes.
//!
//! Float data is `float32` (`<f4`); labels and counts are `uint8` / `int32`. Archives are
//! written deflate-compressed, which `numpy.load` reads directly.

use crate::error::{CoreError, Result};
use crate::fsutil;
use ndarray::ArrayD;
use ndarray_npy::{NpzReader, NpzWriter, ReadableElement};
use std::fs::File;
use std::path::{Path, PathBuf};

/// One array to be written, of any supported dtype.
#[derive(Debug, Clone)]
pub enum NpzArray {
    F32(ArrayD<f32>),
    F64(ArrayD<f64>),
    I32(ArrayD<i32>),
    U8(ArrayD<u8>),
}

macro_rules! from_array {
    ($t:ty, $v:ident) => {
        impl<D: ndarray::Dimension> From<ndarray::Array<$t, D>> for NpzArray {
            fn from(a: ndarray::Array<$t, D>) -> Self {
                NpzArray::$v(a.into_dyn())
            }
        }
    };
}
from_array!(f32, F32);
from_array!(f64, F64);
from_array!(i32, I32);
from_array!(u8, U8);

/// How members of an archive are stored.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    /// Deflate at zlib level 6 (numpy's `savez_compressed`).
    #[default]
    Default,
    /// Deflate at level 1: several times faster, slightly larger (masks, bulk data).
    Fast,
    /// No compression (`numpy.savez`).
    Stored,
}

/// Builder for an npz archive, written atomically by [`NpzOut::write`].
#[derive(Debug, Default, Clone)]
pub struct NpzOut {
    arrays: Vec<(String, NpzArray)>,
    compression: Compression,
}

impl NpzOut {
    /// Empty archive.
    pub fn new() -> Self {
        Self::default()
    }

    /// Choose how members are stored.
    pub fn compression(&mut self, c: Compression) -> &mut Self {
        self.compression = c;
        self
    }

    /// Add an array under `key` (without `.npy`).
    pub fn add(&mut self, key: &str, array: impl Into<NpzArray>) -> &mut Self {
        self.arrays.push((key.to_string(), array.into()));
        self
    }

    /// Keys added so far.
    pub fn keys(&self) -> Vec<&str> {
        self.arrays.iter().map(|(k, _)| k.as_str()).collect()
    }

    /// Write the archive compressed, atomically (temporary file, then rename).
    pub fn write(&self, path: &Path) -> Result<()> {
        fsutil::write_atomic(path, |f| {
            use zip::write::SimpleFileOptions;
            use zip::CompressionMethod;
            let opts = match self.compression {
                Compression::Default => SimpleFileOptions::default()
                    .compression_method(CompressionMethod::Deflated)
                    .compression_level(Some(6)),
                Compression::Fast => SimpleFileOptions::default()
                    .compression_method(CompressionMethod::Deflated)
                    .compression_level(Some(1)),
                Compression::Stored => {
                    SimpleFileOptions::default().compression_method(CompressionMethod::Stored)
                }
            };
            let mut w = NpzWriter::new_with_options(std::io::BufWriter::new(f), opts);
            for (k, a) in &self.arrays {
                let r = match a {
                    NpzArray::F32(a) => w.add_array(k.as_str(), a),
                    NpzArray::F64(a) => w.add_array(k.as_str(), a),
                    NpzArray::I32(a) => w.add_array(k.as_str(), a),
                    NpzArray::U8(a) => w.add_array(k.as_str(), a),
                };
                r.map_err(std::io::Error::other)?;
            }
            let inner = w.finish().map_err(std::io::Error::other)?;
            inner.into_inner().map_err(|e| e.into_error())?;
            Ok(())
        })
    }
}

/// Reader with errors that name the file and the key.
pub struct NpzIn {
    path: PathBuf,
    reader: NpzReader<File>,
}

/// A dimension in an expected shape: a fixed size or any size.
pub type Dim = Option<usize>;

fn shape_text(s: &[Dim]) -> String {
    let parts: Vec<String> = s
        .iter()
        .map(|d| d.map(|x| x.to_string()).unwrap_or_else(|| "*".into()))
        .collect();
    format!("({})", parts.join(", "))
}

impl std::fmt::Debug for NpzIn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NpzIn").field("path", &self.path).finish()
    }
}

impl NpzIn {
    /// Open an npz archive.
    pub fn open(path: &Path) -> Result<Self> {
        let f = File::open(path).map_err(|e| CoreError::io(path, e))?;
        let reader = NpzReader::new(f).map_err(|e| {
            CoreError::Invalid(format!(
                "{}: not a readable .npz archive ({e}); write it with numpy.savez",
                path.display()
            ))
        })?;
        Ok(Self {
            path: path.into(),
            reader,
        })
    }

    /// Keys in the archive (without `.npy`).
    pub fn keys(&mut self) -> Result<Vec<String>> {
        let names = self
            .reader
            .names()
            .map_err(|e| CoreError::array(&self.path, "*", e.to_string()))?;
        Ok(names
            .into_iter()
            .map(|n| n.strip_suffix(".npy").map(str::to_string).unwrap_or(n))
            .collect())
    }

    /// True if `key` is present.
    pub fn has(&mut self, key: &str) -> bool {
        self.keys()
            .map(|k| k.iter().any(|x| x == key))
            .unwrap_or(false)
    }

    /// Read `key` and check its shape against `shape` (`None` = any size).
    pub fn read<T: ReadableElement>(&mut self, key: &str, shape: &[Dim]) -> Result<ArrayD<T>> {
        let name = format!("{key}.npy");
        check_member_size(&self.path, key, &name)?;
        let a: ArrayD<T> = match self.reader.by_name(&name) {
            Ok(a) => a,
            Err(ndarray_npy::ReadNpzError::Zip(_)) => {
                let keys = self.keys().unwrap_or_default().join(", ");
                return Err(CoreError::array(
                    &self.path,
                    key,
                    format!("missing (keys present: {keys})"),
                ));
            }
            Err(e) => {
                return Err(CoreError::array(
                    &self.path,
                    key,
                    format!(
                        "unreadable ({}); expected dtype {} and shape {}",
                        npy_error(&e.to_string()),
                        std::any::type_name::<T>(),
                        shape_text(shape)
                    ),
                ))
            }
        };
        check_shape(&self.path, key, a.shape(), shape)?;
        Ok(a)
    }

    /// Read a floating-point array as `float32`: a `float64` array (what numpy writes by
    /// default) is converted. Errors are those of a `float32` read.
    pub fn f32(&mut self, key: &str, shape: &[Dim]) -> Result<ArrayD<f32>> {
        match self.read::<f32>(key, shape) {
            Ok(a) => Ok(a),
            Err(e) => match self.read::<f64>(key, shape) {
                Ok(a) => Ok(a.mapv(|v| v as f32)),
                Err(_) => Err(e),
            },
        }
    }

    /// The path of this archive.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// ndarray-npy's message in one line; a header its parser rejects is said so, without the
/// parser's source excerpt.
fn npy_error(e: &str) -> String {
    match e.find("error parsing header") {
        Some(i) => format!(
            "{}a malformed .npy header: not what numpy.save writes",
            crate::error::one_line(&e[..i])
        ),
        None => crate::error::one_line(e),
    }
}

/// Check `got` against `want`.
pub fn check_shape(path: &Path, key: &str, got: &[usize], want: &[Dim]) -> Result<()> {
    let ok = got.len() == want.len()
        && got
            .iter()
            .zip(want)
            .all(|(g, w)| w.map(|w| w == *g).unwrap_or(true));
    if ok {
        Ok(())
    } else {
        Err(CoreError::array(
            path,
            key,
            format!(
                "shape {:?} does not match the expected {}",
                got,
                shape_text(want)
            ),
        ))
    }
}

/// Convenience: read one array from a file.
/// A `.npy` member's header claims (shape x item size) against the bytes the member holds,
/// before `ndarray-npy` allocates for them: a 300-byte member claiming shape (10^10, 20, 3)
/// is refused with both numbers. A member that is missing or unreadable is left to the read.
fn check_member_size(path: &Path, key: &str, name: &str) -> Result<()> {
    use std::io::Read;
    let Ok(f) = File::open(path) else {
        return Ok(());
    };
    let Ok(mut z) = zip::ZipArchive::new(f) else {
        return Ok(());
    };
    let Ok(mut m) = z.by_name(name) else {
        return Ok(());
    };
    let size = m.size();
    let mut head = [0u8; 12];
    if m.read_exact(&mut head[..10]).is_err() || &head[..6] != b"\x93NUMPY" {
        return Ok(());
    }
    let (hlen, pre) = if head[6] == 1 {
        (u64::from(u16::from_le_bytes([head[8], head[9]])), 10u64)
    } else {
        if m.read_exact(&mut head[10..12]).is_err() {
            return Ok(());
        }
        (
            u64::from(u32::from_le_bytes([head[8], head[9], head[10], head[11]])),
            12u64,
        )
    };
    if hlen > 1 << 20 || pre + hlen > size {
        return Err(CoreError::array(
            path,
            key,
            format!("its .npy header claims {hlen} bytes of header in a member of {size} bytes; the file is damaged: write it again with numpy.savez"),
        ));
    }
    let mut h = vec![0u8; hlen as usize];
    if m.read_exact(&mut h).is_err() {
        return Ok(());
    }
    let h = String::from_utf8_lossy(&h);
    let item: u64 = h
        .split("'descr'")
        .nth(1)
        .and_then(|r| r.split('\'').nth(1))
        .and_then(|d| d.trim_start_matches(['<', '>', '|', '=']).get(1..))
        .and_then(|n| n.parse().ok())
        .unwrap_or(1);
    let Some(dims) = h.split("'shape'").nth(1).and_then(|r| {
        r.split_once('(')?
            .1
            .split_once(')')
            .map(|x| x.0.to_string())
    }) else {
        return Ok(());
    };
    let mut n: u64 = 1;
    let mut parsed = Vec::new();
    for d in dims.split(',').map(str::trim).filter(|d| !d.is_empty()) {
        let Ok(d) = d.parse::<u64>() else {
            return Ok(());
        };
        n = n.saturating_mul(d);
        parsed.push(d.to_string());
    }
    let dims = parsed.join(", ");
    let claimed = n.saturating_mul(item.max(1));
    if claimed > size - pre - hlen {
        return Err(CoreError::array(
            path,
            key,
            format!(
                "its .npy header claims shape ({dims}) = {claimed} bytes, but the member holds {} bytes of data; the file is damaged or truncated: write it again with numpy.savez",
                size - pre - hlen
            ),
        ));
    }
    Ok(())
}

/// Visit a `uint8` / `bool` array `(F, H, W)` of an npz archive one frame `(H, W)` at a time,
/// without holding the whole array: the member is inflated as a stream into one frame buffer
/// (a 20 s human mask of 12 cameras is ~470 MB unpacked, 1 % of it set). `range` gets the
/// array's shape `[F, H, W]` and returns the frames `[from, to)` to visit (or an error of the
/// caller's type); `visit(f, frame)` gets each as `H * W` bytes in C order. Returns the shape.
pub fn for_each_u8_frame<E: From<CoreError>>(
    path: &Path,
    key: &str,
    range: impl FnOnce([usize; 3]) -> std::result::Result<(usize, usize), E>,
    mut visit: impl FnMut(usize, &[u8]),
) -> std::result::Result<[usize; 3], E> {
    use std::io::Read;
    let bad = |m: String| E::from(CoreError::array(path, key, m));
    let f = File::open(path).map_err(|e| E::from(CoreError::io(path, e)))?;
    let mut z = zip::ZipArchive::new(f).map_err(|e| {
        E::from(CoreError::Invalid(format!(
            "{}: not a readable .npz archive ({e}); write it with numpy.savez",
            path.display()
        )))
    })?;
    let name = format!("{key}.npy");
    let keys: Vec<String> = z
        .file_names()
        .map(|n| n.strip_suffix(".npy").unwrap_or(n).to_string())
        .collect();
    let mut m = z
        .by_name(&name)
        .map_err(|_| bad(format!("missing (keys present: {})", keys.join(", "))))?;
    let mut head = [0u8; 10];
    m.read_exact(&mut head)
        .map_err(|e| bad(format!("unreadable .npy header ({e})")))?;
    if &head[..6] != b"\x93NUMPY" {
        return Err(bad(
            "not a .npy member (no NUMPY magic); write it with numpy.savez".into(),
        ));
    }
    let hlen = if head[6] == 1 {
        usize::from(u16::from_le_bytes([head[8], head[9]]))
    } else {
        let mut more = [0u8; 2];
        m.read_exact(&mut more)
            .map_err(|e| bad(format!("unreadable .npy header ({e})")))?;
        u32::from_le_bytes([head[8], head[9], more[0], more[1]]) as usize
    };
    if hlen > 1 << 20 {
        return Err(bad(format!(
            "its .npy header claims {hlen} bytes; the file is damaged"
        )));
    }
    let mut h = vec![0u8; hlen];
    m.read_exact(&mut h)
        .map_err(|e| bad(format!("unreadable .npy header ({e})")))?;
    let h = String::from_utf8_lossy(&h);
    let descr = h
        .split("'descr'")
        .nth(1)
        .and_then(|r| r.split('\'').nth(1))
        .unwrap_or("");
    if !matches!(descr, "|u1" | "<u1" | ">u1" | "u1" | "|b1" | "b1") {
        return Err(bad(format!(
            "dtype `{descr}`, expected uint8 or bool (0 = not set); write it with .astype(np.uint8)"
        )));
    }
    if h.contains("'fortran_order': True") {
        return Err(bad(
            "stored in Fortran order; write it with np.ascontiguousarray".into(),
        ));
    }
    let dims: Vec<usize> = h
        .split("'shape'")
        .nth(1)
        .and_then(|r| {
            r.split_once('(')?
                .1
                .split_once(')')
                .map(|x| x.0.to_string())
        })
        .map(|d| {
            d.split(',')
                .map(str::trim)
                .filter(|d| !d.is_empty())
                .map(|d| d.parse::<usize>().unwrap_or(usize::MAX))
                .collect()
        })
        .unwrap_or_default();
    let [nf, nh, nw] = dims[..] else {
        return Err(bad(format!(
            "shape ({}) does not match the expected (frames, height, width)",
            dims.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )));
    };
    let frame = nh
        .checked_mul(nw)
        .filter(|&n| n < 1 << 30)
        .ok_or_else(|| bad(format!("frames of {nh} x {nw} cells; the file is damaged")))?;
    let shape = [nf, nh, nw];
    let (from, to) = range(shape)?;
    let to = to.min(nf);
    let mut buf = vec![0u8; frame];
    for f in 0..to {
        m.read_exact(&mut buf).map_err(|e| {
            bad(format!(
                "frame {f} of {nf} cannot be read ({e}); the file is damaged or truncated: write it again"
            ))
        })?;
        if f >= from {
            visit(f, &buf);
        }
    }
    Ok(shape)
}

pub fn read_one<T: ReadableElement>(path: &Path, key: &str, shape: &[Dim]) -> Result<ArrayD<T>> {
    NpzIn::open(path)?.read(key, shape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// A member whose header claims far more data than it holds is refused before any
    /// allocation (a 2.4 TB claim here), naming the key and both sizes.
    /// A mask streamed frame by frame equals the array read whole, over the asked range; a
    /// wrong dtype or a missing key is refused naming the file and the key.
    #[test]
    fn u8_frames_stream_equals_the_whole_array() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.npz");
        let m = Array3::<u8>::from_shape_fn((7, 5, 9), |(f, r, c)| {
            ((f * 31 + r * 7 + c) % 3 == 0) as u8
        });
        let mut z = NpzOut::new();
        z.compression(Compression::Fast)
            .add("mask", m.clone())
            .add("x", Array3::<f32>::zeros((2, 2, 2)));
        z.write(&p).unwrap();
        let mut seen = Vec::new();
        let shape = for_each_u8_frame::<CoreError>(
            &p,
            "mask",
            |sh| {
                assert_eq!(sh, [7, 5, 9]);
                Ok((2, 6))
            },
            |f, cells| {
                let want: Vec<u8> = m.index_axis(ndarray::Axis(0), f).iter().copied().collect();
                assert_eq!(cells, &want[..], "frame {f}");
                seen.push(f);
            },
        )
        .unwrap();
        assert_eq!(shape, [7, 5, 9]);
        assert_eq!(seen, vec![2, 3, 4, 5]);
        let e = for_each_u8_frame::<CoreError>(&p, "x", |_| Ok((0, 1)), |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("m.npz") && e.contains("`x`") && e.contains("dtype `<f4`, expected uint8"),
            "{e}"
        );
        let e = for_each_u8_frame::<CoreError>(&p, "masks", |_| Ok((0, 1)), |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing (keys present: mask, x)"), "{e}");
    }

    #[test]
    fn header_claims_beyond_the_data_are_refused() {
        use std::io::Write;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.npz");
        let mut z = zip::ZipWriter::new(File::create(&p).unwrap());
        let opts = zip::write::SimpleFileOptions::default();
        z.start_file("dog.npy", opts).unwrap();
        let mut header =
            "{'descr': '<f4', 'fortran_order': False, 'shape': (10000000000, 20, 3), }".to_string();
        while !(10 + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&[0u8; 240]);
        z.write_all(&bytes).unwrap();
        z.finish().unwrap();
        let e = NpzIn::open(&p)
            .unwrap()
            .f32("dog", &[None, Some(20), Some(3)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("`dog`") || e.contains("dog"), "{e}");
        assert!(
            e.contains("claims shape (10000000000, 20, 3) = 2400000000000 bytes, but the member holds 240 bytes"),
            "{e}"
        );
    }

    #[test]
    fn write_read_and_shape_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("k.npz");
        let mut a = Array3::<f32>::zeros((4, 20, 3));
        a[[1, 2, 0]] = f32::NAN;
        a[[3, 19, 2]] = 2.5;
        let mut out = NpzOut::new();
        out.add("dog", a.clone());
        out.add("labels", ndarray::Array1::<u8>::from(vec![1, 2, 3, 4]));
        out.write(&p).unwrap();
        let mut r = NpzIn::open(&p).unwrap();
        let b = r.f32("dog", &[None, Some(20), Some(3)]).unwrap();
        assert_eq!(b.shape(), &[4, 20, 3]);
        assert!(b[[1, 2, 0]].is_nan());
        assert_eq!(b[[3, 19, 2]], 2.5);
        let e = r.f32("dog", &[None, Some(24), Some(3)]).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{}: array `dog`: shape [4, 20, 3] does not match the expected (*, 24, 3)",
                p.display()
            )
        );
        let e = r.f32("body", &[None]).unwrap_err();
        assert!(
            e.to_string()
                .contains("missing (keys present: dog, labels)"),
            "{e}"
        );
        let e = r.f32("labels", &[None]).unwrap_err();
        assert!(e.to_string().contains("unreadable"), "{e}");
    }
}
