#!/usr/bin/env bash
# End-to-end reaction check of `ipet generate` (the Rust path, whole sessions): synthetic
# sessions of a seed no bundle was trained on, 4 samples each, then `ipmg eval reaction
# --sessions`: per command word and modality the rate at which the generated dog carries the
# command out against the ground-truth dog and both at control moments, and the fidelity
# (python-train/ipmg/evaluation/reaction.py). The behaviour classifier is trained on another
# synthetic set (seed 78). Writes target/react/reaction.{json,md}.
# Usage: scripts/check_generate_reaction.sh [bundle] [sessions] [seconds]
set -euo pipefail
cd "$(dirname "$0")/.."
MODEL=${1:-models/ipmg-small}
N=${2:-40}
SECS=${3:-60}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-target}
cargo build --release -q -p ipet
IPET=$CARGO_TARGET_DIR/release/ipet
R=target/react
rm -rf "$R"
"$IPET" -q synth --out "$R/data" --sessions "$N" --seconds "$SECS" --seed 77 --cameras 2 --fps 30
"$IPET" -q synth --out "$R/classifier-data" --sessions 65 --seconds 30 --seed 78 --cameras 2 --fps 30
for s in "$R"/data/sessions/s*; do
  if grep -q '^\[\[commands\]\]' "$s/session.toml"; then
    "$IPET" -q --threads 2 generate --model "$MODEL" --human "$s" --samples 4 --seed 3
  fi
done
.venv/bin/ipmg eval reaction --data "$R/data" --train-data "$R/classifier-data" --sessions --split all --out "$R" --threads 2
