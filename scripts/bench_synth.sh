#!/usr/bin/env bash
# Generation speed of `ipet synth` (frames/s, wall clock), at the default scale and at the
# paper's per-session scale (60 s at 60 fps). Usage: scripts/bench_synth.sh [paper_sessions]
# The full paper scale is 161 sessions; pass 161 to run it all (about 6.8 GB of output).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q --bin ipet
IPET=target/release/ipet
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
N=${1:-8}
run() {
  local name=$1; shift
  local t0=$(date +%s.%N)
  $IPET -q synth --out "$OUT/$name" "$@"
  local t1=$(date +%s.%N)
  local frames=$(grep -h '^frames' "$OUT/$name"/sessions/*/session.toml | awk '{s+=$3} END {print s}')
  local size=$(du -sh "$OUT/$name" | cut -f1)
  printf '%-34s %8d frames %8.2f s %10.0f frames/s  %s on disk\n' "$name ($*)" "$frames" "$(echo "$t1 - $t0" | bc)" "$(echo "$frames / ($t1 - $t0)" | bc -l)" "$size"
}
echo "machine: $(nproc) cores"
run default --sessions 2 --seconds 10
run default-videos --sessions 2 --seconds 10 --videos
run paper-scale-sessions --sessions "$N" --seconds 60
