#!/usr/bin/env bash
# Benchmark of `ipet render` / `ipet view` on the machine's adapter (lavapipe in CI):
#   1. headless 1280x720 frame, two layers: a lit mesh (fit/dog.npz) + skeletons (gt) —
#      median of N frames (target <= 30 ms on lavapipe);
#   2. load time of a 60 s session (3600 frames at 60 fps, 12 cameras, audio);
#   3. interactive frame time of `ipet view` under Xvfb (median between drawn frames).
# Usage: scripts/bench_render.sh [N]   (env IPET=target/release/ipet, OUT=target/bench-render)
set -euo pipefail
N=${1:-60}
IPET=${IPET:-target/release/ipet}
OUT=${OUT:-target/bench-render}
rm -rf "$OUT"
mkdir -p "$OUT"
S="$OUT/data/sessions/s0001"
echo "== synthetic 60 s session"
nice "$IPET" -q synth --out "$OUT/data" --sessions 1 --seconds 60 --seed 1
cargo run --release -q -p viewer --example capsule_fit -- "$S"

echo "== headless frame, 1280x720, mesh + skeletons, $N frames"
"$IPET" render "$S" --layers gt,fit --frames 1800 --size 1280x720 --bench "$N" \
  --out "$OUT/bench.png" | tee "$OUT/headless.txt"
med=$(sed -n 's/^frame time: median \([0-9.]*\) ms.*/\1/p' "$OUT/headless.txt")
load=$(sed -n 's/^loaded .* in \([0-9.]*\) s:.*/\1/p' "$OUT/headless.txt")

echo "== interactive frame time under Xvfb (120 frames)"
inter="n/a"
if command -v Xvfb >/dev/null 2>&1; then
  Xvfb :93 -screen 0 1400x900x24 -nolisten tcp >/dev/null 2>&1 &
  XPID=$!
  trap 'kill $XPID 2>/dev/null || true' EXIT
  for _ in $(seq 50); do [ -e /tmp/.X11-unix/X93 ] && break; sleep 0.1; done
  mkdir -p "$OUT/xdg" && chmod 700 "$OUT/xdg"
  DISPLAY=:93 XDG_RUNTIME_DIR="$OUT/xdg" IPET_VIEWER_CONFIG="$OUT/viewer.toml" \
    "$IPET" view "$S" --layers gt,fit --screenshot-after 120 --screenshot "$OUT/view.png" \
    --exit --window 1280x800 | tee "$OUT/view.txt"
  inter=$(sed -n 's/.*interactive frame time median \([0-9.]*\) ms.*/\1/p' "$OUT/view.txt")
  kill $XPID 2>/dev/null || true
else
  echo "Xvfb not found (apt-get install xvfb); skipping the interactive measurement"
fi

echo
echo "== summary ($(sed -n 's/^adapter: //p' "$OUT/headless.txt" | head -1))"
printf '%-44s %10s %10s %8s\n' measurement value target ratio
printf '%-44s %8s ms %8s ms %8s\n' "headless 1280x720 frame, mesh + skeletons" "$med" 30 \
  "$(awk -v a="$med" 'BEGIN{printf "%.2f", a/30}')"
printf '%-44s %8s s\n' "load a 60 s session (3600 frames)" "$load"
printf '%-44s %8s ms\n' "interactive frame under Xvfb (1280x800)" "$inter"
echo "images: $OUT/bench.png $OUT/view.png"
