"""Numbers of the evaluation metrics (paper §6.2) on arrays with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipmg.evaluation import (
    diversity,
    frechet_distance,
    kinetic_features,
    mean_ci95,
    mpjpe,
    r_precision,
    velocity_error,
)
from ipmg.evaluation.metrics import t975


def test_fid_of_a_set_with_itself_is_zero():
    x = np.random.default_rng(0).normal(size=(500, 16))
    assert frechet_distance(x, x) < 1e-9


def test_fid_matches_the_closed_form_for_gaussians():
    rng = np.random.default_rng(1)
    d, n = 8, 200_000
    mu = np.full(d, 0.5)  # |mu|^2 = 2
    a = rng.normal(size=(n, d))
    b = rng.normal(size=(n, d)) * 2.0 + mu  # sigma 2: trace term d (1 - 2)^2 = 8
    assert frechet_distance(a, b) == pytest.approx(2.0 + 8.0, rel=0.01)


def test_fid_grows_with_a_known_shift():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(2000, 12))
    fids = [frechet_distance(x, x + s) for s in (0.0, 0.5, 1.0, 2.0)]
    # a pure shift s in every dimension adds exactly 12 s^2
    assert fids == pytest.approx([0.0, 3.0, 12.0, 48.0], abs=1e-6)


def test_fid_rejects_mismatched_features():
    with pytest.raises(ValueError, match="feature sizes differ"):
        frechet_distance(
            np.zeros((4, 3)) + np.arange(3), np.random.default_rng(0).normal(size=(4, 5))
        )


def test_r_precision_of_identical_embeddings_is_one():
    e = np.random.default_rng(3).normal(size=(320, 32))
    assert r_precision(e, e, np.random.default_rng(0)) == 1.0


def test_r_precision_of_unrelated_embeddings_is_top3_over_32():
    rng = np.random.default_rng(4)
    n = 32 * 400
    m, c = rng.normal(size=(n, 16)), rng.normal(size=(n, 16))
    r = r_precision(m, c, np.random.default_rng(1))
    assert r == pytest.approx(3 / 32, abs=0.008)  # binomial sd over 12800 trials ~ 0.0026


def test_r_precision_drops_the_partial_batch():
    e = np.random.default_rng(5).normal(size=(40, 4))
    c = e.copy()
    # all 40 match, but only one batch of 32 is scored
    assert r_precision(e, c, np.random.default_rng(0), pool=32) == 1.0


def test_diversity_of_two_points_is_their_distance():
    f = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert diversity(f, np.random.default_rng(0), n_pairs=50) == pytest.approx(5.0)


def test_diversity_of_gaussian_samples():
    rng = np.random.default_rng(6)
    f = rng.normal(size=(5000, 2))
    # |x - y| for x, y ~ N(0, I2) is Rayleigh with sigma sqrt(2): mean sqrt(pi)
    assert diversity(f, np.random.default_rng(1), n_pairs=20000) == pytest.approx(
        math.sqrt(math.pi), rel=0.02
    )


def test_mean_ci95_uses_student_t():
    m, h = mean_ci95([1.0, 2.0, 3.0])
    assert m == 2.0
    assert h == pytest.approx(4.303 / math.sqrt(3), rel=1e-6)
    assert mean_ci95([7.0]) == (7.0, 0.0)
    assert t975(100) == 1.96


def test_mpjpe_and_velocity_error():
    rng = np.random.default_rng(7)
    gt = rng.normal(size=(3, 10, 20, 3))
    off = gt + np.array([0.003, 0.004, 0.0])
    assert mpjpe(off, gt) == pytest.approx(0.005)
    assert velocity_error(off, gt) == pytest.approx(0.0, abs=1e-12)
    drift = gt + np.arange(10)[None, :, None, None] * np.array([0.0, 0.0, 0.002])
    assert velocity_error(drift, gt) == pytest.approx(0.002)
    mask = np.ones((3, 10), bool)
    mask[:, 5:] = False
    bad = off.copy()
    bad[:, 5:] += 100.0  # padded frames do not count
    assert mpjpe(bad, gt, mask) == pytest.approx(0.005)


def test_kinetic_features_of_known_motions():
    t = np.arange(31) / 30.0
    motion = np.zeros((2, 31, 20, 3))
    motion[0, :, :, 0] = 2.0 * t[:, None]  # 2 m/s along x: horizontal KE 0.5 * 4 = 2
    motion[1, :, :, 2] = 0.5 * 9.81 * t[:, None] ** 2  # free fall along z: acceleration 9.81
    f = kinetic_features(motion, fps=30.0).reshape(2, 20, 3)
    assert f[0, :, 0] == pytest.approx(2.0)
    assert f[0, :, 1] == pytest.approx(0.0)
    assert f[0, :, 2] == pytest.approx(0.0, abs=1e-8)
    assert f[1, :, 2] == pytest.approx(9.81**2, rel=1e-9)
    # vertical KE of free fall: mean of 0.5 (g t)^2 over the central frames 1..29
    vz = 9.81 * t[1:-1]
    assert f[1, 0, 1] == pytest.approx(np.mean(0.5 * vz**2), rel=1e-9)


def test_kinetic_features_ignore_padding():
    t = np.arange(40) / 30.0
    motion = np.zeros((1, 40, 20, 3))
    motion[0, :, :, 0] = t[:, None]
    mask = np.ones((1, 40), bool)
    mask[0, 30:] = False
    motion[0, 30:] = 0.0  # zero padding, a jump back to the origin
    f = kinetic_features(motion, mask).reshape(20, 3)
    assert f[:, 0] == pytest.approx(0.5)
    assert f[:, 2] == pytest.approx(0.0, abs=1e-8)
