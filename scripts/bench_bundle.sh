#!/usr/bin/env bash
# Bundle adjustment, ipet vs aniposelib, side by side on anipose's mouse-outdoor fixture
# (12 cameras, 176,868 points; tests/fixtures/anipose, BSD-2-Clause).
#   aniposelib: CameraGroup.bundle_adjust_iter on every 10th point (17,687), as in the issue;
#   ipet:       triangulate::bundle::bundle_adjust (default parameters) on all points.
# Every calibration is scored by both tools' measures: ipet's plain median (polished DLT, per
# observation) and aniposelib's average_error(median=True) (DLT, median of per-point means).
#
# Usage: scripts/bench_bundle.sh            (the aniposelib side takes about 10 minutes)
#        SKIP_ANIPOSELIB=1 scripts/bench_bundle.sh   (ipet only)
#        TABLE_ONLY=1 scripts/bench_bundle.sh        (reprint the table of the last run)
# Outputs: target/bench-bundle/{aniposelib,ipet}.toml (the refined calibrations) and *.txt.
# The Python side runs in a venv under target/bench-venv with the versions pinned below
# (checked to install and run with Python 3.11 on x86_64 Linux).
set -euo pipefail
cd "$(dirname "$0")/.."
F=tests/fixtures/anipose
CALIB=$F/calib__mouse-outdoor__calibration_right_4_10_2026_adjusted.toml
POINTS=$F/calib__mouse-outdoor__points_right_4_10_2026_sub.npz
VENV=target/bench-venv
OUT=target/bench-bundle
PY_PINS=(
  aniposelib==0.8.0 opencv-contrib-python==5.1.0.95 numpy==2.4.6 scipy==1.17.1
  numba==0.68.1 llvmlite==0.50.0 jax==0.10.2 jaxlib==0.10.2 ml_dtypes==0.7.0
  opt_einsum==3.4.0 pandas==3.1.2 python-dateutil==4.0.0 tzdata==2026.6 toml==0.10.2
  tqdm==4.70.1
)
mkdir -p "$OUT"
echo "machine: $(nproc) cores, $(uname -m)"

cargo build --release -q -p triangulate --example bench_bundle
IPET=target/release/examples/bench_bundle

kv() { awk -v k="$1" '$1 == k { print $2 }' "$2"; }

if [ -n "${TABLE_ONLY:-}" ]; then
  :
elif [ -z "${SKIP_ANIPOSELIB:-}" ]; then
  if ! "$VENV/bin/python" -c "import aniposelib" 2>/dev/null; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q "${PY_PINS[@]}"
  fi
  echo "aniposelib: bundle_adjust_iter on every 10th point (about 10 minutes) ..."
  "$VENV/bin/python" scripts/bench_bundle_aniposelib.py "$CALIB" "$POINTS" \
    "$OUT/aniposelib.toml" 2>/dev/null | tee "$OUT/aniposelib.txt"
  COMPARE=(--compare "$OUT/aniposelib.toml")
else
  COMPARE=()
fi

if [ -z "${TABLE_ONLY:-}" ]; then
  echo "ipet: bundle_adjust on all points ..."
  "$IPET" "$CALIB" "$POINTS" --out "$OUT/ipet.toml" "${COMPARE[@]}" 2>/dev/null \
    | tee "$OUT/ipet.txt"
  if [ -n "${SKIP_ANIPOSELIB:-}" ]; then
    exit 0
  fi
  "$VENV/bin/python" scripts/bench_bundle_aniposelib.py "$CALIB" "$POINTS" \
    --score "$OUT/ipet.toml" 2>/dev/null | tee "$OUT/ipet_scored_by_aniposelib.txt"
fi

A=$OUT/aniposelib.txt
I=$OUT/ipet.txt
S=$OUT/ipet_scored_by_aniposelib.txt
# ipet's scores of aniposelib's result: "compare PATH median_all_px X median_sub10_px Y".
CMP_ALL=$(awk '$1 == "compare" { print $4 }' "$I")
CMP_SUB=$(awk '$1 == "compare" { print $6 }' "$I")
TA=$(kv seconds "$A")
TI=$(kv ipet_seconds "$I")
row() { printf '%-46s %12s %12s %12s\n' "$@"; }
echo
row "" "input" "aniposelib" "ipet"
row "points given to the bundle adjustment" "" "$(kv points_subset "$A")" "$(kv points_input "$I")"
row "wall time of the bundle adjustment (s)" "" "$TA" "$TI"
row "median, aniposelib measure, every 10th (px)" "$(kv before_subset_median_point_px "$A")" \
  "$(kv after_subset_median_point_px "$A")" "$(kv score_subset_median_point_px "$S")"
row "median, aniposelib measure, all points (px)" "$(kv before_all_median_point_px "$A")" \
  "$(kv after_all_median_point_px "$A")" "$(kv score_all_median_point_px "$S")"
row "median, ipet measure, every 10th (px)" "$(kv plain_median_sub10_px "$I")" \
  "$CMP_SUB" "$(kv ipet_median_sub10_px "$I")"
row "median, ipet measure, all points (px)" "$(kv plain_median_all_px "$I")" \
  "$CMP_ALL" "$(kv ipet_median_all_px "$I")"
echo
awk -v a="$TA" -v i="$TI" 'BEGIN { printf "time ratio ipet / aniposelib: %.4f (%.0fx faster, on 10x the points)\n", i / a, a / i }'
