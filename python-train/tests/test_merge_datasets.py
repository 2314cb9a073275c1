"""scripts/merge_datasets.py: one training set from several `ipet synth` runs (the first's
splits kept, the others' sessions as train), readable by the training code."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import ROOT, ipet_bin

from ipmg.data import load_dataset
from ipmg.model_card import _data_summary


def _merge_module():
    spec = importlib.util.spec_from_file_location(
        "merge_datasets", ROOT / "scripts" / "merge_datasets.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_merged_set_keeps_splits_and_adds_train_sessions(dataset: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    subprocess.run(
        [
            ipet_bin(),
            "-q",
            "synth",
            "--out",
            str(other),
            "--sessions",
            "2",
            "--seconds",
            "4",
            "--seed",
            "6",
        ],
        check=True,
    )
    out = tmp_path / "merged"
    n, n_train = _merge_module().merge(out, dataset, [other])
    first, extra, merged = load_dataset(dataset), load_dataset(other), load_dataset(out)
    assert n == len(first.session_ids()) + 2
    assert n_train == len(first.session_ids("train")) + 2
    # the first set's sessions keep their splits; the others join as train under new ids
    assert merged.session_ids("val") == first.session_ids("val")
    assert merged.session_ids("train") == first.session_ids("train") + [
        "x1-" + s for s in extra.session_ids()
    ]
    rows = {s["id"]: s for s in merged.info["sessions"]}
    for s in extra.info["sessions"]:
        assert rows["x1-" + s["id"]]["dog"] == "x1-" + s["dog"]
    dog_ids = [d["id"] for d in merged.info["dogs"]]
    assert len(dog_ids) == len(set(dog_ids)) == len(first.info["dogs"]) + len(extra.info["dogs"])
    # the sessions are the same files (links), read through the training code
    a = extra.session(extra.session_ids()[0]).gt("dog")
    b = merged.session("x1-" + extra.session_ids()[0]).gt("dog")
    np.testing.assert_array_equal(a["keypoints"], b["keypoints"])
    assert "merged in: other (seed 6): 2 sessions, train" in _data_summary(str(out))


def test_merge_refuses_an_existing_folder_and_a_missing_dataset(
    dataset: Path, tmp_path: Path
) -> None:
    script = str(ROOT / "scripts" / "merge_datasets.py")
    r = subprocess.run(
        [sys.executable, script, "--out", str(tmp_path), str(dataset), str(dataset)],
        check=False,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "already exists" in r.stderr
    r = subprocess.run(
        [
            sys.executable,
            script,
            "--out",
            str(tmp_path / "m"),
            str(dataset),
            str(tmp_path / "nope"),
        ],
        check=False,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "nope/dataset.toml: not found" in r.stderr
    assert not (tmp_path / "m").exists()
