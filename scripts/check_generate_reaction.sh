#!/usr/bin/env bash
# End-to-end reaction check of `ipet generate`: synthetic validation sessions (commanding
# and free-form), 4 samples each with models/ipmg-small, then the rate at which the generated
# withers height drops after "sit"/"down" against the ground truth. Writes
# target/react/data/reaction.json.  Usage: scripts/check_generate_reaction.sh [sessions] [seconds]
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-40}
SECS=${2:-60}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-target}
cargo build --release -q -p ipet
IPET=$CARGO_TARGET_DIR/release/ipet
D=target/react/data
rm -rf "$D"
"$IPET" -q synth --out "$D" --sessions "$N" --seconds "$SECS" --seed 77 --cameras 2
for s in "$D"/sessions/s*; do
  if grep -q 'word = "\(sit\|down\)"' "$s/session.toml"; then
    "$IPET" -q --threads 2 generate --model models/ipmg-small --human "$s" --samples 4 --seed 3
  fi
done
.venv/bin/python scripts/check_generate_reaction.py "$D"
