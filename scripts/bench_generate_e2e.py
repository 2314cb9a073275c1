"""Issue 14 §7: `ipet generate` end to end on a 10 s clip (the whole process: loading the
models, features, sampling, decoding, writing), against PyTorch doing the same in one process
(python-train: `load_system`, the window's features, `System.generate` with KV-cached
sampling, writing an npz), for the committed medium bundle and an untrained paper-size bundle
(the paper config's sizes; speed does not depend on the weights), 2 threads each, one sample,
the bundle's guidance.

Per bundle: ipet with its caches warm (the normal case after the first run), ipet with the
optimised-graph cache off (`IPET_NO_ORT_CACHE=1`: every model optimised at open, as on a first
run), PyTorch end to end, and ipet's per-phase split (`-v`). Medians of REPS runs, all in one
run of this script so the ratios compare like with like.

Usage: python scripts/bench_generate_e2e.py [--reps 5] [--out target/bench-gen-e2e]
Writes OUT/results.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = ROOT / ".venv" / "bin" / "python"
BIN = ROOT / "target" / "release" / "ipet"

TORCH_E2E = r"""
import sys, time
t0 = time.perf_counter()
import numpy as np, torch
torch.set_num_threads(int(sys.argv[3]))
from ipmg.system import load_system
from ipmg.windows import load_windows
sysm = load_system(sys.argv[1]).eval()
w = load_windows(sys.argv[2], None, 300, 150, "gt")
out = sysm.generate({k: v[:1] for k, v in w.arrays.items()}, samples=1, seed=0)
np.savez(sys.argv[4], dog=out["dog_world"] if "dog_world" in out else out["dog"])
print(time.perf_counter() - t0)
"""


def timed(cmd: list[str], env: dict | None = None) -> tuple[float, str]:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    return time.perf_counter() - t0, r.stdout + r.stderr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "target" / "bench-gen-e2e")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    data = out / "data"
    if not (data / "sessions" / "s0001" / "gt" / "human.npz").exists():
        subprocess.run([str(BIN), "-q", "synth", "--out", str(data), "--sessions", "1",
                        "--seconds", "10", "--seed", "9", "--cameras", "2"], check=True)  # fmt: skip
    session = data / "sessions" / "s0001"
    paper = out / "paper"
    if not (paper / "manifest.json").exists():
        subprocess.run([str(PY), str(ROOT / "scripts" / "bench_generate.py"), "export", str(paper)],
                       check=True, capture_output=True)  # fmt: skip
    bundles = {"medium": ROOT / "models" / "ipmg-medium", "paper-size": paper}
    th = str(a.threads)
    env_nocache = {**os.environ, "IPET_NO_ORT_CACHE": "1"}
    res: dict[str, dict] = {}
    for name, b in bundles.items():
        gen = [str(BIN), "-v", "--threads", th, "generate", "--model", str(b),
               "--human", str(session), "--out", str(out / f"{name}.npz")]  # fmt: skip
        timed(gen)  # fills the verification and optimised-graph caches
        warm, cold, torch_s, phases = [], [], [], []
        for _ in range(a.reps):
            s, log = timed(gen)
            warm.append(s)
            m = re.search(r"timings \(s\): (.*); total", log)
            if m:
                phases.append(
                    {
                        k: float(v)
                        for k, v in (p.rsplit(" ", 1) for p in m.group(1).split(", "))
                    }
                )
            cold.append(timed(gen, env_nocache)[0])
            torch_s.append(
                timed([str(PY), "-c", TORCH_E2E, str(b), str(data), th, str(out / f"{name}-torch.npz")])[0]
            )  # fmt: skip
        med = statistics.median
        res[name] = {
            "ipet_seconds": med(warm),
            "ipet_no_graph_cache_seconds": med(cold),
            "pytorch_seconds": med(torch_s),
            "ipet_phases": {k: med([p[k] for p in phases]) for k in phases[0]}
            if phases
            else {},
        }
    (out / "results.json").write_text(json.dumps(res, indent=1))
    bars = {"medium": 0.3, "paper-size": 0.8}
    print(
        f"ipet generate, 10 s clip at 60 fps, 1 sample, {th} threads, median of {a.reps} (whole process)"
    )
    print(
        f"{'bundle':<11} {'ipet':>8} {'no cache':>9} {'PyTorch':>8} {'PyTorch/ipet':>13} {'bar':>6}"
    )
    for name, r in res.items():
        print(f"{name:<11} {r['ipet_seconds']:8.3f} {r['ipet_no_graph_cache_seconds']:9.3f} "
              f"{r['pytorch_seconds']:8.3f} {r['pytorch_seconds'] / r['ipet_seconds']:12.1f}x {bars[name]:6.2f}")  # fmt: skip
        print(
            "   ipet phases (s): "
            + ", ".join(f"{k} {v:.3f}" for k, v in r["ipet_phases"].items())
        )
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
