#!/usr/bin/env bash
# Training throughput of the `paper` config on one GPU, extrapolated to the paper-scale
# synthetic dataset (issue 7, "Scale"; the paper: VQ-VAEs ~30 min, GPT ~65 min on one H100).
#
#   scripts/gpu_train_throughput.sh prepare        # here: a 5 x 60 s dataset in .devdata/ (~30 MB, under the 64 MiB a device call carries)
#   scripts/gpu_train_throughput.sh run OUT        # on the GPU machine: 2 epochs per stage, bf16
#
# `prepare` needs the ipet binary; `run` needs only python3 with torch + numpy (python-train
# is put on PYTHONPATH, nothing is installed). The extrapolation target is 161 x 60 s sessions
# at stride 50 with the per-dog 80/20 split: 129 train sessions x 31 windows = 3999 windows.
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  prepare)
    grep -qx '/.devdata/' .git/info/exclude 2>/dev/null || echo '/.devdata/' >> .git/info/exclude
    rm -rf .devdata
    target/release/ipet -q synth --out .devdata --sessions 5 --seconds 60 --seed 5 --cameras 2
    rm -rf .devdata/sessions/*/keypoints2d .devdata/sessions/*/masks .devdata/sessions/*/gt/observations  # training reads gt/ + audio
    du -sh .devdata ;;
  run)
    out=${2:?usage: $0 run OUT}
    export PYTHONPATH=$PWD/python-train${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
    nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true
    python3 scripts/gpu_train_throughput.py --data .devdata --config paper --device cuda \
      --epochs 2 --target-windows 3999 --out "$out" ;;
  *) echo "usage: $0 prepare | run OUT" >&2; exit 2 ;;
esac
