#!/usr/bin/env bash
# ipet generate sampling speed on 2 CPU cores: one 10 s window (prefix pass + 150 sampled
# tokens: 75 translation + 75 pet, interleaved) with the paper-size GPT (6 blocks, width 512,
# 8 heads, FFN 2048, audio cross-attention; untrained weights, exported by python-train).
# Rust/ort with the KV cache vs recomputing the prefix at every step, vs PyTorch KV-cached
# sampling of the same model (python-train's GPT.sample), threads = 2; memory peak (max RSS)
# of each; the end-to-end `ipet generate` of a 60 s session with the committed small bundle.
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
: > "$OUT/results.jsonl"
for mode in kv recompute; do
  r=$(nice /usr/bin/time -f 'RSS %M' "$BIN/examples/bench_gpt" "$OUT/paper" $mode 2 "$REPS" 2> "$OUT/rss.txt")
  echo "${r%\}}, \"max_rss_kb\": $(grep -o 'RSS [0-9]*' "$OUT/rss.txt" | cut -d' ' -f2)}" >> "$OUT/results.jsonl"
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
"$PY" - "$OUT/results.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
by = {r["backend"]: r for r in rows}
print(f"{'backend':52} {'median s':>9} {'min s':>8} {'max RSS MB':>11}")
for r in rows:
    print(f"{r['backend']:52} {r['seconds_median']:9.3f} {r.get('seconds_min', float('nan')):8.3f} {r['max_rss_kb']/1024:11.0f}")
kv, rc, pt = by["rust-ort-kv"], by["rust-ort-recompute"], by["pytorch-kv"]
print()
print(f"paper-size GPT, prefix {kv['prefix']} tokens + {kv['sampled']} sampled, {kv['threads']} threads:")
print(f"  Rust KV cache: {kv['seconds_median']:.3f} s (target <= 1 s)")
print(f"  KV cache speed-up over recomputing the prefix: {rc['seconds_median']/kv['seconds_median']:.1f}x (target >= 4x)")
print(f"  Rust/ort vs PyTorch KV-cached sampling: {pt['seconds_median']/kv['seconds_median']:.2f}x faster")
PY
