#!/usr/bin/env bash
# IPMG GPT sampling speed (python-train side): torch KV cache vs recompute vs onnxruntime.
# Usage: scripts/bench_ipmg_sampling.sh [paper|small] [threads] [--no-recompute]
set -euo pipefail
cd "$(dirname "$0")/.."
exec nice -n 10 .venv/bin/python scripts/bench_ipmg_sampling.py --config "${1:-paper}" --threads "${2:-1}" --repeat 3 "${@:3}"
