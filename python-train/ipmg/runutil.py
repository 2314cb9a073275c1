"""Run utilities shared by training (:mod:`ipmg.train`), the evaluator
(:mod:`ipmg.evaluation`) and the tables (:mod:`ipmg.tables`): the one-cycle schedule, the
torchrun environment (:class:`Dist`), the JSON-lines logger, atomic file writes and the git
revision of a run.

This module imports no other ``ipmg`` module, so that any of them can use it without an
import cycle.
"""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

#: OneCycleLR needs pct_start * total_steps != 1 (it divides by the warm-up length minus one):
#: tiny runs (a few windows, one epoch) get a schedule of at least this many steps, of which
#: they use the first part.
MIN_SCHEDULE_STEPS = 20


def one_cycle(
    opt: torch.optim.Optimizer, lr: float, steps: int
) -> torch.optim.lr_scheduler.OneCycleLR:
    """The one-cycle schedule of every stage (10 % warm-up), over at least
    :data:`MIN_SCHEDULE_STEPS` steps."""
    return torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=lr, total_steps=max(MIN_SCHEDULE_STEPS, steps), pct_start=0.1
    )


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def git_revision() -> str:
    """``git rev-parse HEAD`` of the checkout (``-dirty`` when python-train has changes), or
    ``unknown`` outside a git checkout."""
    try:
        root = Path(__file__).resolve().parents[2]
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "python-train"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        if rev.returncode != 0:
            return "unknown"
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# --- atomic writes ------------------------------------------------------------------------


def _jsonable(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"Object of type {type(o).__name__} is not JSON serializable")


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file in the same folder (unique per
    writer), then a rename, so readers see the old file or the whole new one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "x") as f:
            f.write(text)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def strict_json(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, inf) replaced by None: strict JSON (RFC 8259
    has no NaN), which serde_json and browsers read; e.g. a command word's fidelity when the
    ground-truth dog never carried it out is undefined, not a number."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    return obj


def write_json(path: str | Path, obj: Any) -> None:
    """``obj`` as indented JSON (NumPy scalars and arrays as numbers and lists), written
    atomically (:func:`write_text`)."""
    write_text(path, json.dumps(obj, indent=2, default=_jsonable) + "\n")


# --- distributed training -----------------------------------------------------------------


class Dist:
    """torchrun environment (WORLD_SIZE/RANK/LOCAL_RANK); a no-op for one process."""

    def __init__(self, device: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local = int(os.environ.get("LOCAL_RANK", "0"))
        self.device = device
        if self.world > 1:
            backend = "nccl" if device.startswith("cuda") else "gloo"
            torch.distributed.init_process_group(backend)
            if device.startswith("cuda"):
                torch.cuda.set_device(self.local)
                self.device = f"cuda:{self.local}"

    @property
    def main(self) -> bool:
        return self.rank == 0

    def wrap(self, m: nn.Module) -> nn.Module:
        if self.world > 1:
            ids = [self.local] if self.device.startswith("cuda") else None
            return nn.parallel.DistributedDataParallel(
                m, device_ids=ids, find_unused_parameters=True
            )
        return m

    def shard(self, idx: np.ndarray) -> np.ndarray:
        """This rank's strided share; every rank gets the same count (collectives stay in step)."""
        if self.world == 1:
            return idx
        n = len(idx) // self.world * self.world
        return idx[:n][self.rank :: self.world]

    def mean(self, x: float) -> float:
        if self.world == 1:
            return x
        t = torch.tensor([x], device=self.device)  # (1,)
        torch.distributed.all_reduce(t)
        return float(t) / self.world

    def mean_dict(self, d: dict[str, float]) -> dict[str, float]:
        """Mean over the ranks of each value (every rank passes the same keys); one all-reduce."""
        if self.world == 1 or not d:
            return d
        keys = sorted(d)
        t = torch.tensor(
            [float(d[k]) for k in keys], dtype=torch.float64, device=self.device
        )  # (K,)
        torch.distributed.all_reduce(t)
        return {k: float(v) / self.world for k, v in zip(keys, t.tolist())}

    @torch.no_grad()
    def sync_buffers(self, m: nn.Module) -> None:
        """Copy rank 0's buffers of ``m`` to every rank, one broadcast per dtype. The EMA
        quantizer all-reduces its statistics, but its data-dependent initialisation and its
        dead-code resets pick encoder outputs of this rank's batch with this rank's generator;
        without this the codebooks of the ranks drift apart."""
        if self.world == 1:
            return
        groups: dict[torch.dtype, list[torch.Tensor]] = {}
        for b in m.buffers():
            groups.setdefault(torch.uint8 if b.dtype == torch.bool else b.dtype, []).append(b)
        for dtype, bufs in groups.items():
            flat = torch.cat([b.reshape(-1).to(dtype) for b in bufs])  # (sum of numels,)
            torch.distributed.broadcast(flat, 0)
            off = 0
            for b in bufs:
                b.copy_(flat[off : off + b.numel()].view(b.shape).to(b.dtype))
                off += b.numel()


class Logger:
    """Training log: one JSON object per line in ``run/log.jsonl`` (when ``run`` is given)
    and on stderr (unless ``quiet``); floats rounded to 6 digits, ``t`` = seconds since start."""

    def __init__(self, run: Path | None, quiet: bool = False):
        self.run, self.quiet = run, quiet
        self.t0 = time.time()

    def __call__(self, rec: dict) -> None:
        rec = {
            "t": round(time.time() - self.t0, 2),
            **{
                k: (round(float(v), 6) if isinstance(v, (float, torch.Tensor, np.floating)) else v)
                for k, v in rec.items()
            },
        }
        if self.run is not None:
            with open(self.run / "log.jsonl", "a") as f:
                f.write(json.dumps(rec) + "\n")
        if not self.quiet:
            print(" ".join(f"{k}={v}" for k, v in rec.items()), file=sys.stderr, flush=True)


__all__ = [
    "MIN_SCHEDULE_STEPS",
    "Dist",
    "Logger",
    "git_revision",
    "one_cycle",
    "seed_everything",
    "write_json",
    "write_text",
]
