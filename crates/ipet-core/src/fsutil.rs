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

/// The OS error inside one of `tempfile`'s (which appends `at path "<random name>"`, a name
/// the user never chose): the message names the folder instead.
fn os_error(e: std::io::Error) -> std::io::Error {
    let inner = e
        .get_ref()
        .and_then(|i| i.source())
        .and_then(|s| s.downcast_ref::<std::io::Error>());
    match inner {
        Some(i) => match i.raw_os_error() {
            Some(code) => std::io::Error::from_raw_os_error(code),
            None => std::io::Error::new(i.kind(), i.to_string()),
        },
        None => e,
    }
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
        .map_err(|e| CoreError::io(dir, os_error(e)))?;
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

/// The temporary sibling a multi-file output folder is built in: `<parent>/.<name>.partial`
/// (hidden, so nothing mistakes it for the output). A leftover one of an interrupted run is
/// removed first.
pub fn partial_dir(dest: &Path) -> Result<std::path::PathBuf> {
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let parent = match dest.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let tmp = parent.join(format!(".{name}.partial"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| CoreError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| CoreError::io(&tmp, e))?;
    Ok(tmp)
}

/// Put the complete folder `tmp` in the place of `dest`: an existing `dest` is moved aside,
/// `tmp` renamed to `dest`, the old one removed. `dest` is at every moment either the old
/// complete folder or the new complete one (or, for an instant between two renames, absent).
pub fn replace_dir(tmp: &Path, dest: &Path) -> Result<()> {
    let old = dest.with_file_name(format!(
        ".{}.old",
        dest.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    ));
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| CoreError::io(&old, e))?;
    }
    let had = dest.exists();
    if had {
        std::fs::rename(dest, &old).map_err(|e| CoreError::io(dest, e))?;
    }
    if let Err(e) = std::fs::rename(tmp, dest) {
        if had {
            let _ = std::fs::rename(&old, dest);
        }
        return Err(CoreError::io(dest, e));
    }
    if had {
        std::fs::remove_dir_all(&old).map_err(|e| CoreError::io(&old, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn replace_dir_swaps_whole_folders() {
        let d = tempfile::tempdir().unwrap();
        let dest = d.path().join("synced");
        std::fs::create_dir_all(&dest).unwrap();
        std::fs::write(dest.join("cam01.mp4"), "old").unwrap();
        std::fs::write(dest.join("cam09.mp4"), "old only").unwrap();
        let tmp = partial_dir(&dest).unwrap();
        assert_eq!(tmp, d.path().join(".synced.partial"));
        std::fs::write(tmp.join("cam01.mp4"), "new").unwrap();
        replace_dir(&tmp, &dest).unwrap();
        assert_eq!(
            std::fs::read_to_string(dest.join("cam01.mp4")).unwrap(),
            "new"
        );
        assert!(
            !dest.join("cam09.mp4").exists(),
            "no file of the old run is mixed in"
        );
        assert!(!tmp.exists());
        assert!(!d.path().join(".synced.old").exists());
        // a leftover partial folder of an interrupted run is cleared
        let t2 = partial_dir(&dest).unwrap();
        std::fs::write(t2.join("half.mp4"), "x").unwrap();
        let t3 = partial_dir(&dest).unwrap();
        assert!(!t3.join("half.mp4").exists());
    }
}
