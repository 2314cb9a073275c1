//! Helpers shared by the parity tests (`parity.rs`: ort vs PyTorch, `tch_parity.rs`: ort vs
//! libtorch): the committed bundle and a synthetic session with ground truth.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The committed model bundle (whatever `ipmg export` last wrote there).
pub fn bundle() -> PathBuf {
    root().join("models/ipmg-small")
}

/// A synthetic 10 s session at 60 fps (seed 4) under `dir`; returns its folder.
pub fn session(dir: &Path) -> PathBuf {
    session_of(dir, 10.0, 4)
}

/// A synthetic session of `seconds` at 60 fps with `seed` under `dir`; returns its folder.
pub fn session_of(dir: &Path, seconds: f64, seed: u64) -> PathBuf {
    let cfg = synth::generate::SynthConfig {
        out: dir.to_path_buf(),
        sessions: 1,
        seconds,
        fps: 60.0,
        seed,
        cameras: 2,
        ..Default::default()
    };
    synth::generate::generate_dataset(&cfg, &|_| {}).unwrap();
    dir.join("sessions/s0001")
}

/// The ort backend on `bundle` with one intra-op thread, no CUDA.
pub fn open_ort(bundle: &Path, man: &ipmg_infer::Manifest) -> ipmg_infer::OrtBackend {
    ipmg_infer::OrtBackend::open(
        bundle,
        man,
        ipmg_infer::OrtOptions {
            threads: 1,
            cuda: false,
            step_rows: 0,
        },
    )
    .unwrap()
}
