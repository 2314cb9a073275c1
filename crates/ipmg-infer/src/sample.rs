//! Token layout (prefix streams, BOS, interleaved transl/pet) and the sampling loop (top-k,
//! temperature, seeded ChaCha8, KV cache), batched over N samples.

use crate::backend::{ArrI, Backend};
use crate::error::{GenError, Result};
use crate::manifest::Manifest;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Sampling options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleOptions {
    /// Keep the k most likely tokens (1 = greedy).
    pub top_k: usize,
    /// Softmax temperature (> 0).
    pub temperature: f32,
    /// Seed of the ChaCha8 stream (one stream per sample, derived from it).
    pub seed: u64,
    /// Use the KV cache (true) or recompute the whole prefix at every step (speed reference).
    pub kv_cache: bool,
    /// Classifier-free guidance weight w: each step samples from `l_u + w (l_c - l_u)`, l_c the
    /// logits given the human and the audio, l_u given the null condition (prefix all BOS,
    /// silent audio); 1 = plain conditional sampling. Needs a bundle trained with
    /// `gpt.cond_drop` > 0 (its manifest's `sampling.guidance`).
    pub guidance: f32,
}

impl Default for SampleOptions {
    fn default() -> Self {
        SampleOptions {
            top_k: 50,
            temperature: 1.0,
            seed: 0,
            kv_cache: true,
            guidance: 1.0,
        }
    }
}

/// Picks a token from `logits` (one segment's slice): greedy when `top_k <= 1`, else top-k
/// over `logits / temperature` and a draw from the softmax. Ties resolve to the lowest index
/// (as `torch.argmax`).
pub fn pick(logits: &[f32], top_k: usize, temperature: f32, rng: &mut ChaCha8Rng) -> usize {
    let argmax = || {
        let mut best = 0;
        for (i, v) in logits.iter().enumerate() {
            if *v > logits[best] {
                best = i;
            }
        }
        best
    };
    if top_k <= 1 || logits.len() <= 1 {
        return argmax();
    }
    let k = top_k.min(logits.len());
    let mut idx: Vec<usize> = (0..logits.len()).collect();
    idx.sort_by(|a, b| logits[*b].total_cmp(&logits[*a]).then(a.cmp(b)));
    idx.truncate(k);
    let t = f64::from(temperature.max(1e-6));
    let m = f64::from(logits[idx[0]]);
    let w: Vec<f64> = idx
        .iter()
        .map(|i| ((f64::from(logits[*i]) - m) / t).exp())
        .collect();
    let total: f64 = w.iter().sum();
    let mut u = rng.random::<f64>() * total;
    for (j, wj) in w.iter().enumerate() {
        if u < *wj {
            return idx[j];
        }
        u -= wj;
    }
    idx[k - 1]
}

/// What one window's generation produces, per sample (local codebook ids).
#[derive(Debug, Clone, PartialEq)]
pub struct Generated {
    /// Translation codes (N, translation tokens per window).
    pub translation: Vec<Vec<i64>>,
    /// Pet codes (N, pet tokens per window).
    pub pet: Vec<Vec<i64>>,
}

/// Human prefix codes of one window (local ids, shared by all samples), by stream name.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HumanTokens {
    /// Left hand codes.
    pub hand_left: Vec<i64>,
    /// Right hand codes.
    pub hand_right: Vec<i64>,
    /// Body codes.
    pub body: Vec<i64>,
    /// Codes of both hands in one stream (the 525-token layout; empty otherwise).
    pub hands: Vec<i64>,
}

/// The prefix (global ids): the manifest's prefix streams with their offsets, then BOS.
pub fn prefix_tokens(man: &Manifest, human: &HumanTokens) -> Result<Vec<i64>> {
    let t = &man.tokens;
    let mut out = Vec::with_capacity(t.prefix_len + 1);
    for s in &t.prefix_streams {
        let n = man.stream_len(s);
        let (src, off) = match s.as_str() {
            "hand_left" => (&human.hand_left, t.offsets.hand),
            "hand_right" => (&human.hand_right, t.offsets.hand),
            "hands" => (&human.hands, t.offsets.hand),
            _ => (&human.body, t.offsets.body),
        };
        if src.len() != n {
            return Err(GenError::Invalid(format!(
                "{s}: {} codes from the encoder, the layout needs {n}",
                src.len()
            )));
        }
        out.extend(src.iter().map(|c| c + off as i64));
    }
    out.push(t.bos);
    Ok(out)
}

/// Runs the autoregressive loop for one window over `samples` sequences in one batch:
/// prefix pass, then the generated tokens in the manifest's order (`transl_t` and its
/// `pet_per_transl` pet tokens, for every t) through the step model (KV cache) or by
/// recomputing the whole sequence with the prefix model (`kv_cache: false`).
/// `forced[i][slot]` (slot = [`Manifest::transl_step`] / [`Manifest::pet_step`]) replaces
/// the sampled code when `Some` (context from the previous window). RNG of sample i: `rngs[i]`.
///
/// With `opts.guidance` != 1 the batch is `2 * samples` rows: the conditional sequences, then
/// the same generated tokens after a null prefix (all BOS); `memory` must then hold the audio
/// of the first `samples` rows and silence in the others ([`guided`] says when).
#[allow(clippy::too_many_arguments)]
pub fn generate_window<B: Backend>(
    backend: &mut B,
    man: &Manifest,
    human: &HumanTokens,
    memory: Option<&B::Memory>,
    samples: usize,
    forced: &[Vec<Option<i64>>],
    opts: &SampleOptions,
    rngs: &mut [ChaCha8Rng],
) -> Result<Generated> {
    let prefix = prefix_tokens(man, human)?;
    let total = man.transl_tokens() + man.pet_tokens();
    let off = man.tokens.offsets;
    let w = opts.guidance;
    let rows = if guided(opts) { 2 * samples } else { samples };
    let mut seqs: Vec<Vec<i64>> = vec![prefix.clone(); samples];
    // the null condition of classifier-free guidance: the same length, all BOS
    seqs.extend(vec![vec![man.tokens.bos; prefix.len()]; rows - samples]);
    let mut out_t = vec![Vec::with_capacity(man.transl_tokens()); samples];
    let mut out_p = vec![Vec::with_capacity(man.pet_tokens()); samples];
    let l = prefix.len();
    let first = ArrI {
        shape: vec![rows, l],
        data: seqs.concat(),
    };
    let (mut logits, mut cache) = backend.prefix(&first, memory)?;
    let mut mixed: Vec<f32> = Vec::new();
    for i in 0..total {
        let is_t = man.is_transl_step(i);
        let (head, size, offset) = if is_t {
            (&logits.transl, man.tokens.sizes.transl, off.transl)
        } else {
            (&logits.pet, man.tokens.sizes.pet, off.pet)
        };
        if head.shape != [rows, size] {
            return Err(GenError::infer(
                "gpt",
                format!(
                    "{} logits of shape {:?}, expected [{rows}, {size}]",
                    if is_t { "transl" } else { "pet" },
                    head.shape
                ),
            ));
        }
        let mut step = Vec::with_capacity(rows);
        for b in 0..samples {
            let row = if rows > samples {
                // l_u + w (l_c - l_u)
                let (c, u) = (
                    &head.data[b * size..(b + 1) * size],
                    &head.data[(samples + b) * size..(samples + b + 1) * size],
                );
                mixed.clear();
                mixed.extend(c.iter().zip(u).map(|(c, u)| u + w * (c - u)));
                &mixed[..]
            } else {
                &head.data[b * size..(b + 1) * size]
            };
            let picked = pick(row, opts.top_k, opts.temperature, &mut rngs[b]) as i64;
            let code = forced
                .get(b)
                .and_then(|f| f.get(i))
                .copied()
                .flatten()
                .unwrap_or(picked);
            if is_t {
                out_t[b].push(code);
            } else {
                out_p[b].push(code);
            }
            step.push(code + offset as i64);
        }
        // the null-condition rows continue with the same tokens
        for b in samples..rows {
            step.push(step[b - samples]);
        }
        for (seq, t) in seqs.iter_mut().zip(&step) {
            seq.push(*t);
        }
        if i == total - 1 {
            break;
        }
        let (lg, next) = if opts.kv_cache {
            backend.step(
                &ArrI {
                    shape: vec![rows, 1],
                    data: step,
                },
                &cache,
            )?
        } else {
            let len = seqs[0].len();
            backend.prefix(
                &ArrI {
                    shape: vec![rows, len],
                    data: seqs.concat(),
                },
                memory,
            )?
        };
        logits = lg;
        cache = next;
    }
    Ok(Generated {
        translation: out_t,
        pet: out_p,
    })
}

/// True when `opts` asks for classifier-free guidance (a weight other than 1): the batch of
/// [`generate_window`] is then twice the samples, the audio memory silent in the second half.
pub fn guided(opts: &SampleOptions) -> bool {
    (opts.guidance - 1.0).abs() > 1e-6
}

/// One ChaCha8 stream per sample from a master seed.
pub fn sample_rngs(seed: u64, samples: usize) -> Vec<ChaCha8Rng> {
    (0..samples)
        .map(|i| {
            let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0x1b3a_9e37_79b9_7f4a);
            r.set_stream(i as u64);
            r
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn pick_greedy_topk_and_seed() {
        let mut r = sample_rngs(1, 1).remove(0);
        let l = [0.1, 3.0, 3.0, -1.0, 2.9];
        assert_eq!(pick(&l, 1, 1.0, &mut r), 1); // first of ties
                                                 // top-2 only ever returns indices 1 or 2
        let mut counts = [0usize; 5];
        for _ in 0..2000 {
            counts[pick(&l, 2, 1.0, &mut r)] += 1;
        }
        assert_eq!(counts[0] + counts[3] + counts[4], 0);
        assert!((counts[1] as f64 - 1000.0).abs() < 120.0, "{counts:?}");
        // temperature -> 0 approaches greedy
        let l2 = [0.0, 1.0, 0.5];
        let mut c = 0;
        for _ in 0..500 {
            c += usize::from(pick(&l2, 3, 0.01, &mut r) == 1);
        }
        assert_eq!(c, 500);
        // same seed, same draws; different streams differ
        let a: Vec<usize> = {
            let mut r = sample_rngs(7, 2);
            (0..50).map(|_| pick(&l, 5, 1.0, &mut r[1])).collect()
        };
        let b: Vec<usize> = {
            let mut r = sample_rngs(7, 2);
            (0..50).map(|_| pick(&l, 5, 1.0, &mut r[1])).collect()
        };
        let c0: Vec<usize> = {
            let mut r = sample_rngs(7, 2);
            (0..50).map(|_| pick(&l, 5, 1.0, &mut r[0])).collect()
        };
        assert_eq!(a, b);
        assert_ne!(a, c0);
    }
}
