"""The evaluator on synthetic clips whose identity and condition dependence are known."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ipmg.evaluation import EvalClips, EvalConfig, EvalError, Evaluator

T = 64


def make_clips(n: int, seed: int) -> EvalClips:
    """4 dogs that differ in size; the dog bobs at the frequency the hand signals and
    walks along x at the speed the body leans."""
    rng = np.random.default_rng(seed)
    base = np.random.default_rng(99).normal(size=(20, 3)) * 0.2
    t = np.arange(T) / 30.0
    ids = rng.integers(0, 4, n)
    freq = rng.uniform(0.5, 3.0, n)
    speed = rng.uniform(-1.0, 1.0, n)
    scale = np.array([0.6, 0.8, 1.0, 1.2])[ids]
    dog = scale[:, None, None, None] * base[None, None] + np.zeros((n, T, 20, 3))
    dog[..., 2] += 0.05 * np.sin(2 * np.pi * freq[:, None, None] * t[None, :, None])
    dog[..., 0] += speed[:, None, None] * t[None, :, None]
    dog += rng.normal(0, 0.002, dog.shape)
    hand = np.sin(2 * np.pi * freq[:, None, None] * t[None, :, None]) * np.ones(
        (1, 1, 6)
    ) + rng.normal(0, 0.1, (n, T, 6))
    body = speed[:, None, None] * np.ones((n, T, 5)) + rng.normal(0, 0.1, (n, T, 5))
    mask = np.ones((n, T), bool)
    mask[: n // 4, 48:] = False  # some padded clips
    dog[: n // 4, 48:] = 0.0
    return EvalClips(dog, mask, ids, hand, body)


@pytest.fixture(scope="module")
def fitted():
    torch.set_num_threads(1)  # more threads only contend on a busy 2-core machine
    cfg = EvalConfig(
        n_classes=4,
        channels=32,
        blocks=4,
        epochs=20,
        batch=16,
        lr=3e-3,
        emb_channels=32,
        emb_dim=32,
        emb_epochs=20,
        repeats=3,
    )
    return Evaluator.fit(make_clips(160, 0), cfg), make_clips(96, 1)


def test_identity_classifier_separates_the_dogs(fitted):
    ev, val = fitted
    acc = (ev.classify(val.dog, val.mask) == val.dog_id).mean()
    assert acc >= 0.9


def test_metrics_of_ground_truth(fitted):
    ev, val = fitted
    s = ev.score(val.dog, val, seed=0)
    assert s["fid_k"] == pytest.approx(0.0, abs=1e-6)
    assert s["fid_s"] == pytest.approx(0.0, abs=1e-6)
    # the contrastive embeddings retrieve the right condition far above chance (3/32)
    assert s["rprec_hand"] >= 0.6
    assert s["rprec_body"] >= 0.35
    assert s["div_k"] > 0 and s["div_s"] > 0


def test_metrics_see_wrong_motion(fitted):
    ev, val = fitted
    ref = ev.score(val.dog, val, 0)
    q = len(val) // 4  # the first quarter is padded: shuffle within equal masks
    r = np.random.default_rng(3)
    shuffled = val.dog[np.concatenate([r.permutation(q), q + r.permutation(len(val) - q)])]
    sh = ev.score(shuffled, val, 0)
    # same motions, other conditions: the distributions match, retrieval falls to chance
    assert sh["fid_s"] == pytest.approx(0.0, abs=1e-6)
    assert sh["fid_k"] == pytest.approx(0.0, abs=1e-6)
    assert sh["rprec_hand"] < 0.35 and sh["rprec_body"] < 0.35
    still = np.repeat(val.dog[:, :1], T, axis=1)  # frozen dog: no kinetic energy
    st = ev.score(still, val, 0)
    assert st["fid_k"] > 1.0 and st["div_k"] < ref["div_k"]
    small = val.dog * 0.7  # every dog shrunk: identity features move
    assert ev.score(small, val, 0)["fid_s"] > 10 * ev.score(val.dog + 0.0005, val, 0)["fid_s"]


def test_score_runs_gives_ci_over_seeds(fitted):
    ev, val = fitted
    out = ev.score_runs([val.dog] * 3, val, [0, 1, 2])
    assert set(out) == {"fid_k", "fid_s", "rprec_hand", "rprec_body", "div_k", "div_s"}
    assert len(out["div_s"]["values"]) == 3
    assert out["fid_s"]["ci95"] == pytest.approx(0.0, abs=1e-9)
    assert out["div_s"]["ci95"] > 0  # random pairs differ per seed


def test_features_are_deterministic_and_survive_save_load(fitted, tmp_path):
    ev, val = fitted
    a = ev.static_features(val.dog, val.mask)
    assert np.array_equal(a, ev.static_features(val.dog, val.mask))
    ev.save(tmp_path / "ev.pt")
    ev2 = Evaluator.load(tmp_path / "ev.pt")
    assert np.array_equal(a, ev2.static_features(val.dog, val.mask))
    assert ev2.score(val.dog, val, 5) == ev.score(val.dog, val, 5)


def test_bad_inputs_are_reported(fitted, tmp_path):
    ev, val = fitted
    with pytest.raises(EvalError, match=r"\(N=96, T=64, 20, 3\)"):
        ev.score(val.dog[:, :10], val)
    nan = val.dog.copy()
    nan[0, 0, 0, 0] = np.nan
    with pytest.raises(EvalError, match="NaN"):
        ev.score(nan, val)
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(EvalError, match="ipmg eval fit"):
        Evaluator.load(tmp_path / "junk.pt")
