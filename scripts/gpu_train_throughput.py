"""Training throughput of a config on this machine, extrapolated to its full schedule (issue 7,
"Scale"): trains every stage for ``--epochs`` epochs on a dataset, reads each stage's wall
time from the run's ``metrics.json``, and scales it to the config's epochs and to a dataset
of ``--target-windows`` training windows (default: the paper-scale synthetic set, 161 x 60 s
sessions at stride 50 with the per-dog 80/20 split, see ``scripts/gpu_train_throughput.sh``).

  python scripts/gpu_train_throughput.py --data DATA --config paper --device cuda --epochs 2 --out OUT

The first epoch carries the warm-up (CUDA context, autotuning, allocator), so the estimate is
conservative; run with more epochs for a tighter number. Prints a table and writes
``OUT/throughput.json``. The paper's times on one H100: VQ-VAEs ~30 min, GPT ~65 min.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ipmg.config import load_config
from ipmg.train import STAGES, train

#: the paper's reported training times on one H100 (minutes), §6 / Appendix A
PAPER_MINUTES = {"tokenizers": 30.0, "gpt": 65.0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--data", required=True)
    p.add_argument("--config", default="paper")
    p.add_argument("--device", default="cuda")
    p.add_argument("--epochs", type=int, default=2, help="epochs per stage to time")
    p.add_argument(
        "--target-windows",
        type=int,
        default=0,
        help="training windows of the dataset to extrapolate to (0 = this dataset's)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override (repeatable)",
    )
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    full = load_config(a.config, a.set)
    short = load_config(a.config, a.set + [f"{s}.epochs={a.epochs}" for s in STAGES])
    t0 = time.time()
    metrics = train(short, a.data, a.out, device=a.device, quiet=True)
    wall = time.time() - t0
    windows = int(metrics["train_windows"])
    scale = (a.target_windows or windows) / windows
    rows = {}
    for s in STAGES:
        secs = float(metrics.get(f"{s}_seconds", 0.0))
        per_epoch = secs / a.epochs
        rows[s] = {
            "seconds": secs,
            "seconds_per_epoch": per_epoch,
            "epochs": int(full[s]["epochs"]),
            "extrapolated_minutes": per_epoch * full[s]["epochs"] * scale / 60.0,
        }
    tok = sum(rows[s]["extrapolated_minutes"] for s in STAGES if s != "gpt")
    out = {
        "config": a.config,
        "device": a.device,
        "epochs_timed": a.epochs,
        "train_windows": windows,
        "target_windows": a.target_windows or windows,
        "wall_seconds": wall,
        "stages": rows,
        "extrapolated_minutes": {
            "tokenizers": tok,
            "gpt": rows["gpt"]["extrapolated_minutes"],
        },
        "paper_minutes": PAPER_MINUTES,
    }
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "throughput.json").write_text(json.dumps(out, indent=1) + "\n")
    print(
        f"{a.config} on {a.device}: {windows} train windows timed, extrapolated to {out['target_windows']}"
    )
    print(f"{'stage':8} {'s/epoch':>9} {'epochs':>7} {'minutes':>9}")
    for s, r in rows.items():
        print(
            f"{s:8} {r['seconds_per_epoch']:9.2f} {r['epochs']:7d} {r['extrapolated_minutes']:9.1f}"
        )
    print(
        f"tokenizers {tok:.1f} min (paper ~{PAPER_MINUTES['tokenizers']:.0f}), GPT {rows['gpt']['extrapolated_minutes']:.1f} min (paper ~{PAPER_MINUTES['gpt']:.0f})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
