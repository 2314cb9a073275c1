//! Offline graph optimisation, cached: ONNX Runtime's graph optimiser (constant folding, op
//! fusion, the NCHWc layout of the convolutions) costs more than loading the graph itself — a
//! medium bundle's nine models took ~0.15 s to optimise against ~0.05 s to load pre-optimised,
//! a third of a 10 s clip's whole generation. The first time a model is opened its optimised
//! graph is written (ONNX Runtime's `optimized_model_filepath`) to
//! `$XDG_CACHE_HOME/ipet/ort/<runtime>-<cpu>/<sha256>.onnx` (else `~/.cache/...`), and later
//! opens load that file with the optimiser off.
//!
//! The key is the source file's SHA-256 (checked against the manifest before use, see
//! [`crate::verify`]), the ONNX Runtime library's file name (its version) and the CPU's vector
//! width (the NCHWc block size depends on AVX-512), so an optimised graph is never used with
//! another model, runtime or CPU kind. The cache is an optimisation only: a read-only or absent
//! home, or a cached file that does not load, falls back to optimising at open. Not used with
//! CUDA (the fused CPU kernels do not all exist there).

use std::path::{Path, PathBuf};

/// The CPU kind an optimised graph is valid for.
fn cpu_tag() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "x86_64-avx512";
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            return "x86_64-avx2";
        }
        "x86_64"
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH
    }
}

/// The cache folder for optimised graphs of the runtime at `library`, or `None` without a home.
pub fn folder(library: &Path) -> Option<PathBuf> {
    if std::env::var_os("IPET_NO_ORT_CACHE").is_some() {
        return None;
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    let lib = library.file_name()?.to_string_lossy().into_owned();
    Some(
        base.join("ipet")
            .join("ort")
            .join(format!("{lib}-{}", cpu_tag())),
    )
}

/// Where the optimised graph of the model file with SHA-256 `sha` lives in `folder`.
pub fn entry(folder: &Path, sha: &str) -> Option<PathBuf> {
    // a hash is 64 hex digits; anything else (a hand-edited manifest) is not a file name
    if sha.len() != 64 || !sha.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    Some(folder.join(format!("{sha}.onnx")))
}

/// A fresh temporary name beside `entry` for ONNX Runtime to write into (renamed over
/// `entry` once the session is committed, so a reader never sees half a file).
pub fn temp_for(entry: &Path) -> PathBuf {
    let n = std::process::id();
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    entry.with_extension(format!("tmp{n}-{t}.onnx"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_are_keyed_by_a_well_formed_hash_only() {
        let f = Path::new("/c");
        let sha = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";
        assert_eq!(entry(f, sha), Some(PathBuf::from(format!("/c/{sha}.onnx"))));
        assert_eq!(entry(f, "../../etc/passwd"), None);
        assert_eq!(entry(f, &"g".repeat(64)), None);
        let t = temp_for(&f.join("x.onnx"));
        assert_eq!(t.parent(), Some(f));
        assert_ne!(t, f.join("x.onnx"));
    }
}
