"""Scale-out on CPU: ``torchrun --nproc_per_node 2`` (gloo) trains one model on both ranks,
and only rank 0 writes the run folder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch
from tiny import tiny_config

from ipmg.system import load_system
from ipmg.train import STAGES, _write_toml

RUN_FILES = {"config.toml", "run.json", "stats.json", "log.jsonl", "metrics.json", "model.pt"} | {
    f"checkpoints/{s}.pt" for s in STAGES
}


def test_torchrun_two_ranks_train_one_model(tmp_path: Path, dataset: Path) -> None:
    cfg = tiny_config()
    for name in ("petvae", "body", "hand", "transl"):
        cfg[name].update(epochs=2, batch=2)  # several steps per stage on each rank's shard
    cfg["gpt"].update(epochs=1, batch=2)
    cfg["train"]["log_every"] = 1
    config = tmp_path / "tiny.toml"
    _write_toml(config, cfg)
    run, dump = tmp_path / "run", tmp_path / "dump"
    env = {
        **os.environ,
        "IPMG_DUMP_PARAMS": str(dump),
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": str(Path(__file__).resolve().parents[1]),
    }
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "ipmg.cli",
        "train",
        "--config",
        str(config),
        "--data",
        str(dataset),
        "--out",
        str(run),
        "--threads",
        "1",
        "--quiet",
    ]
    t0 = time.time()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=False)
    seconds = time.time() - t0
    assert p.returncode == 0, p.stderr[-4000:]
    print(f"torchrun 2 ranks: {seconds:.1f} s", file=sys.stderr)

    # (a) both ranks hold the same model: every parameter and buffer (EMA codebooks included)
    r0 = torch.load(dump / "rank0.pt", weights_only=False)
    r1 = torch.load(dump / "rank1.pt", weights_only=False)
    assert (r0["rank"], r0["world"], r1["rank"], r1["world"]) == (0, 2, 1, 2)
    assert r0["state"].keys() == r1["state"].keys() and len(r0["state"]) > 100
    differ = [k for k in r0["state"] if not torch.equal(r0["state"][k], r1["state"][k])]
    assert differ == [], f"{len(differ)} tensors differ between the ranks: {differ[:8]}"
    timeless = lambda m: {k: v for k, v in m.items() if not k.endswith("seconds")}
    assert timeless(r0["metrics"]) == timeless(
        r1["metrics"]
    )  # validation errors, train losses averaged over ranks
    # rank 0 saved exactly what it trained
    saved = load_system(run).state_dict()
    assert saved.keys() == r0["state"].keys()
    assert all(torch.equal(saved[k].cpu(), r0["state"][k]) for k in saved)
    # training moved the codebooks away from the initial ones (the EMA updates ran)
    for name in ("petvae", "body", "hand", "transl"):
        assert bool(r0["state"][f"{name}.vq.initialised"])

    # (b) rank 0 alone wrote the run folder: exactly the expected files, each record once
    listing = {p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file()}
    assert listing == RUN_FILES, sorted(listing ^ RUN_FILES)
    assert json.loads((run / "run.json").read_text())["world_size"] == 2
    m = json.loads((run / "metrics.json").read_text())
    assert m == json.loads(json.dumps(r0["metrics"]))
    records = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    shard = m["train_windows"] // 2  # each rank trains on its strided half of every epoch
    assert shard >= 3, m["train_windows"]
    for name in STAGES:
        epochs, batch = cfg[name]["epochs"], cfg[name]["batch"]
        steps = [r["step"] for r in records if r.get("stage") == name]
        # one writer: steps 1..N once each, N = one rank's steps (half of a single process')
        assert steps == list(range(1, epochs * -(-shard // batch) + 1)), (name, steps)
    assert [r["stage"] for r in records].count("done") == 1
