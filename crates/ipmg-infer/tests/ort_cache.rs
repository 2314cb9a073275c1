//! The optimised-graph cache (`ipmg_infer::ort_cache`): the first open writes one optimised
//! graph per eagerly opened model, a second open loads them and generates exactly the same
//! motion, a damaged cached graph is replaced rather than used, and generation without the
//! cache is identical. One test in its own binary: it sets `XDG_CACHE_HOME` for the process.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use ipmg_infer::human::{read_input, validate};
use ipmg_infer::pipeline::{generate, GenerateOptions};
use ipmg_infer::sample::SampleOptions;
use ipmg_infer::Manifest;
use std::path::{Path, PathBuf};

mod common;

fn cached_graphs(cache: &Path) -> Vec<PathBuf> {
    let root = cache.join("ipet/ort");
    let mut out = Vec::new();
    for d in std::fs::read_dir(&root).into_iter().flatten().flatten() {
        for f in std::fs::read_dir(d.path()).into_iter().flatten().flatten() {
            out.push(f.path());
        }
    }
    out.sort();
    out
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn cached_optimised_graphs_generate_the_same_motion() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    std::env::set_var("XDG_CACHE_HOME", &cache);
    std::env::remove_var("IPET_NO_ORT_CACHE");
    let b = common::bundle();
    let man = Manifest::read(&b).unwrap();
    let s = common::session(&tmp.path().join("d"));
    let mut motion = read_input(&s, None).unwrap().motion;
    validate(&mut motion, 1.0).unwrap();
    let opts = GenerateOptions {
        samples: 2,
        sample: SampleOptions {
            top_k: 20,
            temperature: 1.0,
            seed: 5,
            kv_cache: true,
            guidance: 2.0,
        },
    };
    let run = || {
        let mut be = common::open_ort(&b, &man);
        generate(&mut be, &man, &motion, None, &opts, |_, _| {}).unwrap()
    };

    let first = run();
    let graphs = cached_graphs(&cache);
    // every model the loop opens (the context encoders are opened only from a second window)
    assert_eq!(graphs.len(), man.required_models().len(), "{graphs:?}");
    for g in &graphs {
        let name = g.file_name().unwrap().to_string_lossy();
        assert!(name.len() == 64 + 5 && name.ends_with(".onnx"), "{name}");
        assert!(man.files.values().any(|sha| name.starts_with(sha.as_str())));
        assert!(std::fs::metadata(g).unwrap().len() > 1000);
    }
    let second = run();
    assert_eq!(first.tokens, second.tokens);
    assert_eq!(first.translation_tokens, second.translation_tokens);
    let diff = max_diff(&first.keypoints, &second.keypoints);
    assert!(diff < 1e-9, "keypoints differ by {diff} m");

    // a damaged cached graph is not used: it is optimised again and rewritten
    std::fs::write(&graphs[0], b"not an onnx graph").unwrap();
    let third = run();
    assert_eq!(first.tokens, third.tokens);
    assert!(std::fs::metadata(&graphs[0]).unwrap().len() > 1000);

    // without the cache: the same motion
    std::env::set_var("IPET_NO_ORT_CACHE", "1");
    let plain = run();
    std::env::remove_var("IPET_NO_ORT_CACHE");
    assert_eq!(first.tokens, plain.tokens);
    let diff = max_diff(&first.keypoints, &plain.keypoints);
    assert!(
        diff < 1e-6,
        "cached vs optimised at open differ by {diff} m"
    );
}
