//! Bundle integrity: the SHA-256 of every model file a backend opens is checked against the
//! manifest's `files` table (`ipmg export` writes it) before the file is used, so a damaged or
//! replaced `gpt_step.onnx` is refused instead of sampling plausible wrong motion.
//!
//! Hashing a medium bundle's ~30 MB costs ~0.1 s, a third of a 10 s clip's generation, so a
//! verified file is remembered by `(canonical path, size, modification time, expected hash)` in
//! `$XDG_CACHE_HOME/ipet/verified-bundles.tsv` (else `~/.cache/ipet/...`); a file whose size or
//! modification time changed is hashed again. The cache is an optimisation only: when it
//! cannot be read or written, every file is hashed.

use crate::error::{GenError, Result};
use crate::manifest::Manifest;
use sha2::{Digest, Sha256};
use std::collections::HashSet;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

/// `size \t mtime_ns \t sha256 \t path` lines of files verified before.
fn cache_path() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("ipet").join("verified-bundles.tsv"))
}

/// The cache key of a file: its canonical path, size and modification time (ns).
fn stamp(path: &Path) -> Option<(String, u64, u128)> {
    let meta = std::fs::metadata(path).ok()?;
    let mtime = meta
        .modified()
        .ok()?
        .duration_since(UNIX_EPOCH)
        .ok()?
        .as_nanos();
    let canon = std::fs::canonicalize(path).ok()?;
    Some((canon.to_string_lossy().into_owned(), meta.len(), mtime))
}

fn line_of(path: &str, size: u64, mtime: u128, sha: &str) -> String {
    format!("{size}\t{mtime}\t{sha}\t{path}")
}

/// SHA-256 of a file, lower-case hex.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// Check the files `names` of `bundle` against the manifest's hashes. A bundle without a `files`
/// table (exported before it existed) is refused, as is a file the table does not list.
pub fn verify_files(bundle: &Path, man: &Manifest, names: &[String]) -> Result<()> {
    let manifest = bundle.join("manifest.json");
    if man.files.is_empty() {
        return Err(GenError::bundle(
            &manifest,
            "no `files` table with the models' SHA-256 hashes; re-export the bundle with `ipmg export`",
        ));
    }
    let cache = cache_path();
    let known: HashSet<String> = cache
        .as_ref()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .map(|t| t.lines().map(str::to_string).collect())
        .unwrap_or_default();
    let mut new_lines = Vec::new();
    for name in names {
        let path = bundle.join(name);
        if !path.exists() {
            // a missing file: the backend that opens it says so, with its own hint
            continue;
        }
        let Some(want) = man.files.get(name) else {
            return Err(GenError::bundle(
                &manifest,
                format!("`files` has no hash for {name}; re-export the bundle with `ipmg export`"),
            ));
        };
        let st = stamp(&path);
        if let Some((p, size, mtime)) = &st {
            if known.contains(&line_of(p, *size, *mtime, want)) {
                continue;
            }
        }
        let got = sha256_file(&path)
            .map_err(|e| GenError::bundle(&path, format!("cannot read ({e})")))?;
        if &got != want {
            return Err(GenError::bundle(
                &path,
                format!(
                    "SHA-256 {got} does not match the manifest's {want}: the file is damaged or \
                     not the one exported with this manifest; copy the bundle again or re-export \
                     it with `ipmg export`"
                ),
            ));
        }
        if let Some((p, size, mtime)) = st {
            new_lines.push(line_of(&p, size, mtime, want));
        }
    }
    if let (Some(cache), false) = (cache, new_lines.is_empty()) {
        // best effort: a read-only home only costs the hashing next time
        let mut lines: Vec<String> = known.into_iter().collect();
        lines.extend(new_lines);
        lines.sort();
        let keep = lines.len().saturating_sub(4096);
        let text = lines[keep..].join("\n") + "\n";
        if let Some(dir) = cache.parent() {
            let _ = std::fs::create_dir_all(dir);
        }
        let _ = ipet_core::fsutil::write_string_atomic(&cache, &text);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_a_known_string() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.txt");
        std::fs::write(&p, b"abc").unwrap();
        assert_eq!(
            sha256_file(&p).unwrap(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
