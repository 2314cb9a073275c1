"""`ipmg tables` end to end on a tiny synthetic dataset (tiny models: checks the plumbing,
the files and the numbers' form; the orderings need the small config, see results/)."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import torch
from conftest import ipet_bin

from ipmg.tables import cli_main

torch.set_num_threads(1)

EVAL = """[eval]
channels = 16
epochs = 2
emb_channels = 16
emb_dim = 16
emb_epochs = 2
repeats = 2
"""
BASE = """[seq2seq]
width = 32
heads = 2
enc_layers = 1
dec_layers = 1
ffn = 64
epochs = 1
[dit]
width = 32
heads = 2
layers = 1
ffn = 64
epochs = 1
sample_steps = 3
[kmeans]
iters = 3
[eval]
val_stride = 20
"""
SETS = [
    f"--set={k}"
    for k in (
        "data.window=60",
        "data.stride=20",
        "petvae.epochs=1",
        "body.epochs=1",
        "hand.epochs=1",
        "transl.epochs=1",
        "gpt.epochs=1",
        "petvae.codebook=64",
    )
]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tables")
    ds = root / "ds"
    # 5 sessions per dog so that the per-dog 80/20 split has validation sessions
    subprocess.run(
        [
            ipet_bin(),
            "-q",
            "synth",
            "--out",
            str(ds),
            "--sessions",
            "65",
            "--seconds",
            "4",
            "--cameras",
            "2",
            "--fps",
            "30",
            "--seed",
            "3",
        ],
        check=True,
    )
    (root / "eval.toml").write_text(EVAL)
    (root / "base.toml").write_text(BASE)
    out = root / "run"
    args = [
        "--data",
        str(ds),
        "--out",
        str(out),
        "--config",
        "small",
        "--eval-config",
        str(root / "eval.toml"),
        "--baseline-config",
        str(root / "base.toml"),
        "--threads",
        "1",
        *SETS,
    ]
    assert cli_main(args) == 0
    return root, out, args


def test_tables_files_and_numbers(tiny):
    _root, out, _args = tiny
    rep = json.loads((out / "tables.json").read_text())
    assert rep["seeds"] == 2 and rep["dogs"] == 13
    assert rep["val_windows"] == 13 * 4  # 120 frames, windows of 60 at stride 20
    rows = rep["rows"]
    assert set(rows) == {
        "seq2seq",
        "dit",
        "ipmg_no_petvae",
        "ipmg",
        "ipmg_body_only",
        "ipmg_hand_only",
        "ipmg_no_audio",
        "petvae",
        "petvae_no_bone",
    }
    for key, row in rows.items():
        metrics = (
            ("fid_s", "fid_k", "mpjpe_mm", "vel_mm")
            if key.startswith("petvae")
            else ("fid_k", "fid_s", "rprec_hand", "rprec_body", "div_k", "div_s")
        )
        for m in metrics:
            cell = row[m]
            assert len(cell["values"]) == 2 and np.isfinite(cell["values"]).all(), (key, m)
            assert cell["mean"] == pytest.approx(np.mean(cell["values"]))
            assert cell["ci95"] >= 0
        if not key.startswith("petvae"):
            assert 0 <= row["rprec_hand"]["mean"] <= 1 and row["fid_k"]["mean"] >= 0
    # seq2seq is greedy: both seeds share the samples, so its FIDs have no spread
    assert rows["seq2seq"]["fid_s"]["ci95"] == 0.0
    assert len(rep["checks"]) == 15
    # 4 s sessions hold no command with a whole 4 s response window: no reaction table, said so
    assert "no scorable command events" in rep["reaction_note"]
    md = (out / "tables.md").read_text()
    for title in ("Table 3", "Table 4", "Table 5", "Table 8", "The paper's orderings"):
        assert title in md
    assert "| IPMG (w/o PetVAE) |" in md and "| Body+Hand |" in md and "| PetVAE (w/o bone) |" in md
    with np.load(out / "samples" / "ipmg.npz") as z:
        assert z["dog"].shape == (2, 52, 60, 20, 3)
    ev = json.loads((out / "evaluator.json").read_text())
    assert 0.0 <= ev["val_identity_accuracy"] <= 1.0
    run = json.loads((out / "run.json").read_text())
    assert run["ipmg_config"]["data"]["window"] == 60


def test_resume_reuses_everything(tiny):
    _root, out, args = tiny
    before = json.loads((out / "tables.json").read_text())["rows"]
    mtime = (out / "models" / "ipmg" / "model.pt").stat().st_mtime
    assert cli_main([*args, "--resume", "--tables", "3"]) == 0
    after = json.loads((out / "tables.json").read_text())
    assert (out / "models" / "ipmg" / "model.pt").stat().st_mtime == mtime
    assert after["rows"]["ipmg"] == before["ipmg"]
    assert list(after["tables"]) == ["3"]


def test_bad_arguments(tiny, tmp_path, capsys):
    _root, _out, args = tiny
    assert cli_main([*args, "--tables", "9"]) == 2
    assert "choose from 3,4,5,8,R" in capsys.readouterr().err
    bad = list(args)
    bad[bad.index("--eval-config") + 1] = str(tmp_path / "missing.toml")
    assert cli_main(bad) == 1
    assert "no such config" in capsys.readouterr().err
