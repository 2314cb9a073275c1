//! Locating and loading ONNX Runtime (`libonnxruntime.so` from the PyPI `onnxruntime` wheel).
//!
//! Order: `ORT_DYLIB_PATH`; else `.venv/lib/python3*/site-packages/onnxruntime/capi/` of the
//! current directory or any ancestor of it, of the executable, or of this crate's source tree.
//! A missing library is an error that says how to install it; ort is never allowed to panic
//! on a failed dlopen because the path is checked and loaded through `ort::init_from` first.

use crate::error::{GenError, Result};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

static ENV: OnceLock<std::result::Result<ort::environment::Environment, String>> = OnceLock::new();

const HOWTO: &str = "install it with `make setup-python` (pip installs the onnxruntime wheel into .venv) \
or `pip install onnxruntime==1.32.0` and set ORT_DYLIB_PATH=<site-packages>/onnxruntime/capi/libonnxruntime.so.1.32.0";

fn find_in_venv(root: &Path) -> Option<PathBuf> {
    let lib = root.join(".venv").join("lib");
    let rd = std::fs::read_dir(&lib).ok()?;
    let mut pys: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("python3"))
        })
        .collect();
    pys.sort();
    for py in pys {
        let capi = py.join("site-packages/onnxruntime/capi");
        let Ok(rd) = std::fs::read_dir(&capi) else {
            continue;
        };
        let mut libs: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                    n.starts_with("libonnxruntime.so") || n == "libonnxruntime.dylib"
                })
            })
            .collect();
        // the versioned file (libonnxruntime.so.1.32.0) sorts last
        libs.sort();
        if let Some(p) = libs.pop() {
            return Some(p);
        }
    }
    None
}

/// The ONNX Runtime shared library that will be loaded, or an error saying how to install it.
pub fn locate_library() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        if p.is_file() {
            return Ok(p);
        }
        return Err(GenError::Runtime(format!(
            "ORT_DYLIB_PATH={}: no such file; {HOWTO}",
            p.display()
        )));
    }
    let mut starts: Vec<PathBuf> = Vec::new();
    if let Ok(d) = std::env::current_dir() {
        starts.push(d);
    }
    if let Ok(e) = std::env::current_exe() {
        if let Some(d) = e.parent() {
            starts.push(d.to_path_buf());
        }
    }
    starts.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    for s in starts {
        for anc in s.ancestors() {
            if let Some(p) = find_in_venv(anc) {
                return Ok(p);
            }
        }
    }
    Err(GenError::Runtime(format!(
        "ONNX Runtime library not found (ORT_DYLIB_PATH unset, no .venv with onnxruntime above the current folder); {HOWTO}"
    )))
}

/// The process-wide ONNX Runtime environment (loaded once).
pub fn environment() -> Result<&'static ort::environment::Environment> {
    let r = ENV.get_or_init(|| {
        let path = locate_library().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path).map_err(|e| {
            format!(
                "{}: cannot load ONNX Runtime ({e}); {HOWTO}",
                path.display()
            )
        })?;
        builder.with_name("ipet-generate").build().map_err(|e| {
            format!(
                "{}: cannot create the ONNX Runtime environment: {e}",
                path.display()
            )
        })
    });
    r.as_ref().map_err(|e| GenError::Runtime(e.clone()))
}
