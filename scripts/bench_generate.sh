#!/usr/bin/env bash
# ipet generate sampling speed on 2 CPU cores: one 10 s window (prefix pass + 150 sampled
# tokens: 75 translation + 75 pet, interleaved) with the paper-size GPT (6 blocks, width 512,
# 8 heads, FFN 2048, audio cross-attention; untrained weights, exported by python-train).
# Rust/ort with the KV cache vs recomputing the prefix at every step, vs PyTorch KV-cached
# sampling of the same model (python-train's GPT.sample), threads = 2; memory peak (max RSS)
# of each; the end-to-end `ipet generate` of a 60 s session with the committed small bundle;
# the same clip and session on the libtorch backend (`--features tch`) when the venv has torch;
# the same weights int8-quantized (`ipmg export --int8`) at 1 and 2 threads and their greedy
# agreement with fp32; the 525-token layout, and the issue's exact workload (a 300-token
# prefix + 150 sampled KV-cached steps, `BENCH_STEPS=150` of bench_gpt).
# Writes target/bench-gen/results.jsonl and prints a table with ratios.
# Usage: scripts/bench_generate.sh [reps]
set -euo pipefail
cd "$(dirname "$0")/.."
REPS=${1:-5}
PY=.venv/bin/python
OUT=target/bench-gen
mkdir -p "$OUT"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-target}
cargo build --release -q -p ipmg-infer --example bench_gpt
cargo build --release -q -p ipet
BIN=$CARGO_TARGET_DIR/release
if [ ! -f "$OUT/paper/manifest.json" ]; then
  "$PY" scripts/bench_generate.py export "$OUT/paper" 2>/dev/null
fi
# the same weights with the GPT prefix/step int8-quantized (ipmg export --int8)
if [ ! -f "$OUT/paper-int8/manifest.json" ]; then
  "$PY" scripts/bench_generate.py export "$OUT/paper-int8" --int8 2>/dev/null
fi
: > "$OUT/results.jsonl"
# the paper's other token layout: 300-token prefix (both hands 150 + body 150), 225 generated
for v in "paper-525 " "paper-525-int8 --int8"; do
  set -- $v
  if [ ! -f "$OUT/$1/manifest.json" ]; then
    "$PY" scripts/bench_generate.py export "$OUT/$1" --layout 525 ${2:-} 2>/dev/null
  fi
done
# bundle mode threads variant
for run in "paper kv 2 fp32" "paper recompute 2 fp32" "paper kv 1 fp32" "paper-int8 kv 1 int8" "paper-int8 kv 2 int8" "paper-525 kv 2 fp32-525" "paper-525-int8 kv 1 int8-525"; do
  set -- $run
  r=$(nice /usr/bin/time -f 'RSS %M' "$BIN/examples/bench_gpt" "$OUT/$1" "$2" "$3" "$REPS" 2> "$OUT/rss.txt")
  echo "${r%\}}, \"variant\": \"$4\", \"max_rss_kb\": $(grep -o 'RSS [0-9]*' "$OUT/rss.txt" | cut -d' ' -f2)}" >> "$OUT/results.jsonl"
done
r=$(nice /usr/bin/time -f 'RSS %M' "$PY" scripts/bench_generate.py torch "$OUT/paper" 2 "$REPS" 2> "$OUT/rss.txt" | tail -n 1)
echo "${r%\}}, \"max_rss_kb\": $(grep -o 'RSS [0-9]*' "$OUT/rss.txt" | cut -d' ' -f2)}" >> "$OUT/results.jsonl"
# end to end: 60 s synthetic session (60 fps), small bundle, 4 samples in one batch
rm -rf "$OUT/data"
"$BIN/ipet" -q synth --out "$OUT/data" --sessions 1 --seconds 60 --seed 9 --cameras 2
t0=$(date +%s.%N)
nice /usr/bin/time -f 'RSS %M' "$BIN/ipet" --threads 2 generate --model models/ipmg-small --human "$OUT/data/sessions/s0001" --samples 4 --seed 1 --out "$OUT/e2e.npz" 2> "$OUT/rss.txt"
t1=$(date +%s.%N)
echo "{\"backend\": \"ipet generate 60 s session, small bundle, 4 samples\", \"seconds_median\": $(echo "$t1 - $t0" | bc), \"max_rss_kb\": $(grep -o 'RSS [0-9]*' "$OUT/rss.txt" | cut -d' ' -f2)}" >> "$OUT/results.jsonl"
# int8 vs fp32 on the trained small bundle: greedy (top-k 1) tokens of the same session
if [ ! -f "$OUT/small-int8/manifest.json" ]; then
  "$PY" -m ipmg.cli export --run models/ipmg-small/model.pt --out "$OUT/small-int8" --no-torchscript --int8 >/dev/null
fi
for b in models/ipmg-small "$OUT/small-int8"; do
  "$BIN/ipet" -q --threads 2 generate --model "$b" --human "$OUT/data/sessions/s0001" --top-k 1 --out "$OUT/greedy-$(basename "$b").npz"
done
"$PY" - "$OUT/greedy-ipmg-small.npz" "$OUT/greedy-small-int8.npz" >> "$OUT/results.jsonl" <<'PY'
import json, sys
import numpy as np
a, b = (np.load(p) for p in sys.argv[1:3])
pet = float((a["tokens"] == b["tokens"]).mean())
tr = float((a["translation_tokens"] == b["translation_tokens"]).mean())
d = float(np.nanmean(np.linalg.norm(a["keypoints"] - b["keypoints"], axis=-1)) * 1000)
print(json.dumps({"backend": "int8 vs fp32 greedy, small bundle, 60 s", "seconds_median": 0.0, "max_rss_kb": 0,
                  "pet_token_agreement": pet, "transl_token_agreement": tr, "keypoint_diff_mm": d}))
PY
# the libtorch backend (cargo feature tch, against the venv's torch 2.13.0) on the same clip
# (TorchScript export of the same paper-size weights) and the same session; BENCH_TCH=0 skips
if [ "${BENCH_TCH:-1}" != 0 ] && "$PY" -c 'import torch' 2>/dev/null; then
  export LIBTORCH_USE_PYTORCH=1 PATH="$PWD/.venv/bin:$PATH"
  cargo build --release -q -p ipmg-infer --features tch --example bench_gpt
  cargo build --release -q -p ipet --features tch
  if [ ! -f "$OUT/paper-ts/gpt_step.ts" ]; then
    "$PY" -c 'import sys; from ipmg.export import export; export(sys.argv[1], sys.argv[2])' "$OUT/paper/model.pt" "$OUT/paper-ts" >/dev/null 2>&1
  fi
  r=$(nice /usr/bin/time -f 'RSS %M' "$BIN/examples/bench_gpt" "$OUT/paper-ts" kv 2 "$REPS" tch 2> "$OUT/rss.txt")
  echo "${r%\}}, \"max_rss_kb\": $(grep -o 'RSS [0-9]*' "$OUT/rss.txt" | cut -d' ' -f2)}" >> "$OUT/results.jsonl"
  t0=$(date +%s.%N)
  nice /usr/bin/time -f 'RSS %M' "$BIN/ipet" --threads 2 generate --backend tch --model models/ipmg-small --human "$OUT/data/sessions/s0001" --samples 4 --seed 1 --out "$OUT/e2e-tch.npz" 2> "$OUT/rss.txt"
  t1=$(date +%s.%N)
  echo "{\"backend\": \"ipet generate --backend tch, same session\", \"seconds_median\": $(echo "$t1 - $t0" | bc), \"max_rss_kb\": $(grep -o 'RSS [0-9]*' "$OUT/rss.txt" | cut -d' ' -f2)}" >> "$OUT/results.jsonl"
  # leave the default (ort-only) binaries in place; cargo keeps both builds, so this only relinks
  cargo build --release -q -p ipmg-infer --example bench_gpt
  cargo build --release -q -p ipet
fi
# the issue's exact workload: a 300-token prefix (525 layout) + 150 sampled KV-cached steps
for v in "paper-525 fp32" "paper-525-int8 int8"; do
  set -- $v
  line=$(BENCH_STEPS=150 "$BIN/examples/bench_gpt" "$OUT/$1" kv 2 "$REPS" 2>&1 >/dev/null | grep 'sampled steps')
  med=$(echo "$line" | sed -E 's/.*median ([0-9.]+) s.*/\1/')
  echo "{\"backend\": \"rust-ort-kv 301-token prefix + 150 steps, $2, 2 thr\", \"seconds_median\": $med, \"max_rss_kb\": 0}" >> "$OUT/results.jsonl"
done
"$PY" - "$OUT/results.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
by = {r["backend"]: r for r in rows}
def label(r):
    v = f" {r['variant']}, {r['threads']} thr" if "variant" in r else (f" {r['threads']} thr" if "threads" in r else "")
    return r["backend"] + v
print(f"{'backend':52} {'median s':>9} {'min s':>8} {'max RSS MB':>11}")
for r in rows:
    print(f"{label(r):52} {r['seconds_median']:9.3f} {r.get('seconds_min', float('nan')):8.3f} {r['max_rss_kb']/1024:11.0f}")
by = {label(r) if "variant" in r else r["backend"]: r for r in rows}
kv, rc, pt = by["rust-ort-kv fp32, 2 thr"], by["rust-ort-recompute fp32, 2 thr"], by["pytorch-kv"]
print()
print(f"paper-size GPT, prefix {kv['prefix']} tokens + {kv['sampled']} sampled, {kv['threads']} threads:")
print(f"  Rust KV cache: {kv['seconds_median']:.3f} s (target <= 1 s)")
for k in ("rust-ort-kv fp32, 1 thr", "rust-ort-kv int8, 1 thr", "rust-ort-kv int8, 2 thr", "rust-ort-kv fp32-525, 2 thr", "rust-ort-kv int8-525, 1 thr"):
    r = by[k]
    print(f"  {k}: prefix {r['prefix']} + {r['sampled']} sampled: {r['seconds_median']:.3f} s")
print(f"  KV cache speed-up over recomputing the prefix: {rc['seconds_median']/kv['seconds_median']:.1f}x (target >= 4x)")
print(f"  Rust/ort vs PyTorch KV-cached sampling: {pt['seconds_median']/kv['seconds_median']:.2f}x faster")
for k in ("rust-ort-kv 301-token prefix + 150 steps, fp32, 2 thr", "rust-ort-kv 301-token prefix + 150 steps, int8, 2 thr"):
    print(f"  {k}: {by[k]['seconds_median']:.3f} s (target <= 1 s)")
q = by["int8 vs fp32 greedy, small bundle, 60 s"]
print(f"  int8 vs fp32 (trained small bundle, greedy, 60 s session): pet tokens {100*q['pet_token_agreement']:.1f} % equal, translation {100*q['transl_token_agreement']:.1f} %, keypoints {q['keypoint_diff_mm']:.1f} mm apart")
if "rust-tch-kv" in by:
    tk = by["rust-tch-kv"]
    e_ort = by["ipet generate 60 s session, small bundle, 4 samples"]
    e_tch = by["ipet generate --backend tch, same session"]
    print(f"  Rust/tch (libtorch, TorchScript) KV cache: {tk['seconds_median']:.3f} s; ort is {tk['seconds_median']/kv['seconds_median']:.2f}x faster than tch")
    print(f"  end to end (60 s session, 4 samples): ort {e_ort['seconds_median']:.2f} s, tch {e_tch['seconds_median']:.2f} s (tch/ort {e_tch['seconds_median']/e_ort['seconds_median']:.2f}x)")
PY
