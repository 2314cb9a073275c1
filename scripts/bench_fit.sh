#!/usr/bin/env bash
# ipet fit vs a PyTorch reference fitter with SMALify's schedule (python-train/ipmg/smalify_ref.py:
# Adam, 4 stages of 150/400/600/800 iterations, temporal term) on the same built-in dog model
# and the same triangulated synthetic sessions, both on 2 threads: frames/s with the speed
# ratio, keypoint error to the input, error against ground truth, joint-angle errors.
# Writes target/bench-fit/bench_fit.png (per-frame errors).
# Usage: [IPET=path/to/ipet] scripts/bench_fit.sh [seconds-per-session] [sessions]
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-10}
N=${2:-2}
if [ -z "${IPET:-}" ]; then
  cargo build --release -q --bin ipet
  IPET=$PWD/target/release/ipet
fi
PY=${PY:-$PWD/.venv/bin/python}
OUT=target/bench-fit
rm -rf "$OUT"
mkdir -p "$OUT"
$IPET -q synth --out "$OUT/data" --sessions "$N" --seconds "$SECS" --seed 5
$IPET -q fit "$OUT/data/sessions/s0001" --export-model "$OUT/dog_model.npz" >/dev/null
for s in "$OUT"/data/sessions/s*; do
  $IPET -q --threads 2 triangulate "$s" >/dev/null
  $IPET -q --threads 2 fit "$s" >/dev/null
  (cd python-train && "$PY" -m ipmg.smalify_ref --model "../$OUT/dog_model.npz" \
      --input "../$s/triangulated/dog.npz" --gt "../$s/gt/dog.npz" --out "../$s/smalify_ref.npz" \
      --threads 2) > "$s/smalify_ref.json"
done
if ! "$PY" -c "import matplotlib" 2>/dev/null; then
  "$PY" -m pip install -q matplotlib 2>/dev/null || echo "matplotlib not available; no PNG"
fi
"$PY" scripts/bench_fit.py "$OUT" "$OUT"/data/sessions/s*
