"""The §6.3 baselines and the k-means pet tokenizer on small synthetic windows."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ipmg.baselines import BaselineError, DiTBaseline, Seq2SeqBaseline
from ipmg.baselines.kmeans import KMeansPetTokenizer
from ipmg.baselines.variants import TABLES, VARIANTS, apply_overrides

torch.set_num_threads(1)
T = 32


def windows(n: int, seed: int) -> dict[str, np.ndarray]:
    """Window arrays shaped like ipmg.windows.load_windows; the dog's height follows the
    right wrist's height, so the condition determines the motion."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    amp = rng.uniform(-1, 1, n)
    signal = amp[:, None] * np.sin(2 * np.pi * 1.5 * t)[None]  # (n, T)
    hand_pos = rng.normal(0, 0.01, (n, T, 2, 21, 3)).astype(np.float32)
    hand_pos[:, :, 1, :, 2] += signal[:, :, None]  # the right hand rises and falls
    base = np.random.default_rng(9).normal(0, 0.2, (20, 3))
    dog = np.broadcast_to(base, (n, T, 20, 3)).copy()
    dog[..., 2] += 0.3 * signal[:, :, None]
    return {
        "hand_rot": rng.normal(0, 0.1, (n, T, 2, 15, 3)).astype(np.float32),
        "hand_pos": hand_pos,
        "body_rot": rng.normal(0, 0.1, (n, T, 24, 3)).astype(np.float32),
        "body_pos": rng.normal(0, 0.1, (n, T, 24, 3)).astype(np.float32),
        "mel": rng.normal(0, 1, (n, 3 * T, 80)).astype(np.float32),
        "mask": np.ones((n, T), np.float32),
        "dog": dog.astype(np.float32),
    }


SMALL = {"width": 64, "heads": 2, "ffn": 128, "dropout": 0.0, "lr": 3e-3, "batch": 16}


@pytest.fixture(scope="module")
def data():
    return windows(96, 0), windows(32, 1)


def _err(pred: np.ndarray, w: dict) -> float:
    return float(np.abs(pred - w["dog"]).mean())


def _mean_err(train: dict, val: dict) -> float:
    return _err(np.broadcast_to(train["dog"].mean(0, keepdims=True), val["dog"].shape), val)


def test_seq2seq_learns_the_condition_and_is_deterministic(data, tmp_path):
    tr, va = data
    b = Seq2SeqBaseline(dict(SMALL, enc_layers=1, dec_layers=1, epochs=25)).fit(tr, seed=0)
    assert b.history[-1] < 0.5 * b.history[0]
    y = b.sample(va, seed=0)
    assert y.shape == (32, T, 20, 3)
    # better than predicting the training mean motion (which ignores the hand)
    assert _err(y, va) < 0.7 * _mean_err(tr, va)
    assert np.array_equal(y, b.sample(va, seed=7))  # greedy: the seed does not matter
    b.save(tmp_path / "s.pt")
    assert np.array_equal(y, Seq2SeqBaseline.load(tmp_path / "s.pt").sample(va, seed=0))


def test_dit_learns_the_condition_and_samples_vary_with_the_seed(data, tmp_path):
    tr, va = data
    b = DiTBaseline(
        dict(SMALL, layers=2, epochs=40, diffusion_steps=100, sample_steps=10, guidance=1.5)
    ).fit(tr, seed=0)
    assert b.history[-1] < 0.5 * b.history[0]
    y0, y1 = b.sample(va, seed=0), b.sample(va, seed=1)
    assert y0.shape == (32, T, 20, 3) and np.isfinite(y0).all()
    assert _err(y0, va) < 0.8 * _mean_err(tr, va)
    assert not np.array_equal(y0, y1)
    assert np.array_equal(y0, b.sample(va, seed=0))
    b.save(tmp_path / "d.pt")
    assert np.array_equal(y0, DiTBaseline.load(tmp_path / "d.pt").sample(va, seed=0))


def test_baseline_errors(data, tmp_path):
    tr, _ = data
    with pytest.raises(BaselineError, match="unknown seq2seq settings"):
        Seq2SeqBaseline({"widht": 3})
    with pytest.raises(BaselineError, match="not a multiple"):
        DiTBaseline(dict(SMALL, layers=1, epochs=1, chunk=5)).fit(tr)
    with pytest.raises(BaselineError, match="lack `dog`"):
        Seq2SeqBaseline(dict(SMALL, enc_layers=1, dec_layers=1, epochs=1)).fit(
            {k: v for k, v in tr.items() if k != "dog"}
        )
    (tmp_path / "x.pt").write_bytes(b"junk")
    with pytest.raises(BaselineError, match="cannot read"):
        DiTBaseline.load(tmp_path / "x.pt")


def test_kmeans_pet_tokenizer_recovers_a_finite_codebook():
    rng = np.random.default_rng(0)
    k, down = 8, 4
    chunks = rng.normal(0, 0.3, (k, down, 20, 3)).astype(np.float32)
    codes = rng.integers(0, k, (40, 8))
    pet = chunks[codes].reshape(40, 8 * down, 20, 3)
    tok = KMeansPetTokenizer(k, down)
    stats = tok.fit(pet, np.ones((40, 32)), iters=20, seed=0)
    assert stats["codes_used"] == k
    c = tok.encode({"pet": torch.from_numpy(pet)})
    rec, bones = tok.decode(c)
    assert rec.shape == (40, 32, 20, 3) and bones.shape == (40, 20)
    assert float((rec - torch.from_numpy(pet)).abs().max()) < 1e-4  # every chunk is a centroid
    assert float(bones[:, 7].abs().max()) == 0.0  # withers: no bone
    with pytest.raises(ValueError, match="smaller petvae.codebook"):
        KMeansPetTokenizer(1000, down).fit(pet, np.ones((40, 32)))


def test_variants_cover_the_tables():
    assert TABLES["3"] == ["seq2seq", "dit", "ipmg_no_petvae", "ipmg"]
    for keys in TABLES.values():
        assert all(k in VARIANTS or k == "petvae" for k in keys)
    cfg = {"ablation": {"no_audio": False, "body_only": False}, "gpt": {"layers": 6}}
    out = apply_overrides(cfg, VARIANTS["ipmg_no_audio"].overrides)
    assert out["ablation"]["no_audio"] is True and cfg["ablation"]["no_audio"] is False
    with pytest.raises(KeyError, match="unknown IPMG config key"):
        apply_overrides(cfg, {"gtp": {}})
