"""Shared fixtures: a small synthetic dataset written by the Rust `ipet synth`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

# one intra-op thread: the CI machine has 2 shared cores and tiny models (spinning threads cost more)
torch.set_num_threads(1)
sys.path.insert(0, str(Path(__file__).resolve().parent))

ROOT = Path(__file__).resolve().parents[2]


def ipet_bin() -> str:
    env = os.environ.get("IPET_BIN")
    if env:
        return env
    exe = ROOT / "target" / "release" / "ipet"
    if not exe.exists():
        subprocess.run(["cargo", "build", "--release", "--bin", "ipet"], cwd=ROOT, check=True)
    return str(exe)


@pytest.fixture(scope="session")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "ds"
    subprocess.run(
        [
            ipet_bin(),
            "-q",
            "synth",
            "--out",
            str(out),
            "--sessions",
            "3",
            "--seconds",
            "8",
            "--seed",
            "5",
        ],
        check=True,
    )
    return out
