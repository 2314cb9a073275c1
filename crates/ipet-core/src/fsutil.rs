//! Atomic file writes: write to a temporary file in the destination folder, then rename.
//!
//! A crash or an error half-way never leaves a truncated output behind.

use crate::error::{CoreError, Result};
use std::io::Write;
use std::path::Path;

/// Create the parent folder of `path` if needed.
pub fn ensure_parent(path: &Path) -> Result<()> {
    if let Some(parent) = path.parent() {
        if !parent.as_os_str().is_empty() {
            std::fs::create_dir_all(parent).map_err(|e| CoreError::io(parent, e))?;
        }
    }
    Ok(())
}

/// Write `path` atomically by calling `write` on a temporary file next to it.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut std::fs::File) -> std::io::Result<()>,
{
    ensure_parent(path)?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".ipet-tmp-")
        .tempfile_in(dir)
        .map_err(|e| CoreError::io(dir, e))?;
    write(tmp.as_file_mut()).map_err(|e| CoreError::io(path, e))?;
    tmp.as_file_mut()
        .flush()
        .map_err(|e| CoreError::io(path, e))?;
    // tempfile creates 0600; outputs are ordinary files (0644, as a plain create would give
    // with the usual umask).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = tmp
            .as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644));
    }
    tmp.persist(path)
        .map_err(|e| CoreError::io(path, e.error))?;
    Ok(())
}

/// Write a string to `path` atomically.
pub fn write_string_atomic(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, |f| f.write_all(text.as_bytes()))
}

/// Read a UTF-8 file with an error that names it.
pub fn read_string(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| CoreError::io(path, e))
}
