//! Timing of the sampling loop for scripts/bench_generate.sh: one window (prefix pass + all
//! translation/pet tokens, top-k 50) on a bundle, with the KV cache or recomputing the
//! prefix at every step, on ONNX Runtime (default) or libtorch (`tch`, needs the cargo
//! feature `tch` and the bundle's TorchScript files). Prints one JSON line.
//!
//!   cargo run --release -p ipmg-infer --example bench_gpt -- BUNDLE kv|recompute THREADS REPS [ort|tch]

use ipmg_infer::backend::{ArrF, Backend};
use ipmg_infer::sample::{generate_window, sample_rngs, HumanTokens, SampleOptions};
use ipmg_infer::{Manifest, OrtBackend, OrtOptions};
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        return Err("usage: bench_gpt BUNDLE kv|recompute THREADS REPS [ort|tch]".into());
    }
    let bundle = PathBuf::from(&a[1]);
    let kv = a[2] == "kv";
    let threads: usize = a[3].parse()?;
    let reps: usize = a[4].parse()?;
    let man = Manifest::read(&bundle)?;
    match a.get(5).map(String::as_str).unwrap_or("ort") {
        "ort" => {
            let mut be = OrtBackend::open(
                &bundle,
                &man,
                OrtOptions {
                    threads,
                    cuda: false,
                    step_rows: 0,
                },
            )?;
            bench(&mut be, &man, "ort", kv, threads, reps)
        }
        #[cfg(feature = "tch")]
        "tch" => {
            let mut be = ipmg_infer::TchBackend::open(
                &bundle,
                &man,
                ipmg_infer::TchOptions {
                    threads,
                    cuda: false,
                },
            )?;
            bench(&mut be, &man, "tch", kv, threads, reps)
        }
        other => {
            Err(format!("backend `{other}`: ort, or tch in a build with --features tch").into())
        }
    }
}

fn bench<B: Backend>(
    be: &mut B,
    man: &Manifest,
    name: &str,
    kv: bool,
    threads: usize,
    reps: usize,
) -> Result<(), Box<dyn std::error::Error>> {
    let codes = |s: &str, k: usize, v: usize| {
        (0..man.stream_len(s))
            .map(|i| ((i * 7 + k) % v) as i64)
            .collect::<Vec<_>>()
    };
    let h = HumanTokens {
        hand_left: codes("hand_left", 1, man.tokens.sizes.hand),
        hand_right: codes("hand_right", 2, man.tokens.sizes.hand),
        body: codes("body", 3, man.tokens.sizes.body),
        hands: codes("hands", 4, man.tokens.sizes.hand),
    };
    let memory = if man.audio.enabled {
        let m = man.audio.frames_per_window;
        let data = (0..m * man.audio.n_mels)
            .map(|i| -8.0 + ((i % 13) as f32) * 0.3)
            .collect();
        Some(be.audio(&ArrF {
            shape: vec![1, m, man.audio.n_mels],
            data,
        })?)
    } else {
        None
    };
    let opts = SampleOptions {
        top_k: 50,
        temperature: 1.0,
        seed: 0,
        kv_cache: kv,
        guidance: 1.0,
    };
    let mut times = Vec::new();
    for r in 0..reps + 1 {
        let mut rngs = sample_rngs(r as u64, 1);
        let t0 = Instant::now();
        let g = generate_window(be, man, &h, memory.as_ref(), 1, &[], &opts, &mut rngs)?;
        let dt = t0.elapsed().as_secs_f64();
        assert_eq!(g.pet[0].len(), man.pet_tokens());
        if r > 0 {
            times.push(dt); // the first run warms the runtime up
        }
    }
    times.sort_by(f64::total_cmp);
    // The prefix pass alone (the rest of a window is the sampled steps).
    let prefix_tokens = ipmg_infer::backend::ArrI {
        shape: vec![1, man.tokens.prefix_len + 1],
        data: (0..man.tokens.prefix_len as i64 + 1)
            .map(|i| i % 100)
            .collect(),
    };
    let mut pt = Vec::new();
    for _ in 0..reps.max(1) {
        let t0 = Instant::now();
        be.prefix(&prefix_tokens, memory.as_ref())?;
        pt.push(t0.elapsed().as_secs_f64());
    }
    pt.sort_by(f64::total_cmp);
    eprintln!("prefix pass alone: median {:.4} s", pt[pt.len() / 2]);
    // BENCH_STEPS=N: the prefix pass plus exactly N KV-cached steps, each sampling (top-k 50)
    // from the head the layout's order asks for: a fixed-size workload ("N sampled tokens
    // after a prefix of prefix_len tokens") whatever the layout generates per window.
    if let Some(steps) = std::env::var("BENCH_STEPS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        let off = man.tokens.offsets;
        let mut rng = sample_rngs(7, 1).remove(0);
        let mut ts = Vec::new();
        for _ in 0..reps.max(1) {
            let t0 = Instant::now();
            let (mut lg, mut cache) = be.prefix(&prefix_tokens, memory.as_ref())?;
            for i in 0..steps {
                let is_t = man.is_transl_step(i);
                let (row, o) = if is_t {
                    (&lg.transl.data, off.transl)
                } else {
                    (&lg.pet.data, off.pet)
                };
                let c = ipmg_infer::sample::pick(row, 50, 1.0, &mut rng) as i64;
                let tok = ipmg_infer::backend::ArrI {
                    shape: vec![1, 1],
                    data: vec![c + o as i64],
                };
                (lg, cache) = be.step(&tok, &cache)?;
            }
            ts.push(t0.elapsed().as_secs_f64());
        }
        ts.sort_by(f64::total_cmp);
        eprintln!(
            "prefix {} + {steps} sampled steps: median {:.4} s, min {:.4} s",
            man.tokens.prefix_len + 1,
            ts[ts.len() / 2],
            ts[0]
        );
    }
    println!(
        "{{\"backend\": \"rust-{name}-{}\", \"prefix\": {}, \"sampled\": {}, \"threads\": {threads}, \"seconds_median\": {:.4}, \"seconds_min\": {:.4}}}",
        if kv { "kv" } else { "recompute" },
        man.tokens.prefix_len + 1,
        man.transl_tokens() + man.pet_tokens(),
        times[times.len() / 2],
        times[0]
    );
    Ok(())
}
