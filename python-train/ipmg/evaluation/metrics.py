"""Array metrics of §6.2 / Appendix F: FID, diversity, R-precision, MPJPE, velocity error, CIs.

Everything here is NumPy on plain arrays, float64 internally, and deterministic given the
``rng`` passed in. No SciPy: the matrix square root in the Fréchet distance uses symmetric
eigendecompositions.
"""

from __future__ import annotations

import math

import numpy as np

# Two-sided 95 % Student-t quantiles t_{0.975, df} for df = 1..30; 1.96 beyond.
_T975 = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
]  # fmt: skip


def t975(df: int) -> float:
    """Student-t 97.5 % quantile for ``df`` degrees of freedom (normal value above 30)."""
    if df < 1:
        return float("nan")
    return _T975[df - 1] if df <= len(_T975) else 1.96


def mean_ci95(values: list[float] | np.ndarray) -> tuple[float, float]:
    """Mean and half-width of the 95 % confidence interval of the mean (Student t).

    One value gives a half-width of 0 (no spread measurable); empty input gives NaN.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size == 1:
        return float(v[0]), 0.0
    sd = float(v.std(ddof=1))
    return float(v.mean()), t975(v.size - 1) * sd / math.sqrt(v.size)


def _sqrtm_psd(a: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh((a + a.T) / 2)
    return (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T


def gaussian_stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and covariance (D, D) (ddof 1, as in the FID reference code) of (N, D) features."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"features must be (N >= 2, D), got shape {x.shape}")
    return x.mean(axis=0), np.cov(x, rowvar=False).reshape(x.shape[1], x.shape[1])


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Fréchet distance between Gaussians fitted to feature sets a (N, D) and b (M, D).

    ``||mu_a - mu_b||^2 + tr(S_a) + tr(S_b) - 2 tr((S_a^1/2 S_b S_a^1/2)^1/2)``; exact for PSD
    covariances (no SciPy ``sqrtm`` and its complex round-off).
    """
    mu_a, s_a = gaussian_stats(a)
    mu_b, s_b = gaussian_stats(b)
    if mu_a.shape != mu_b.shape:
        raise ValueError(f"feature sizes differ: {mu_a.shape[0]} vs {mu_b.shape[0]}")
    ra = _sqrtm_psd(s_a)
    cross = np.trace(_sqrtm_psd(ra @ s_b @ ra))
    d = float(np.sum((mu_a - mu_b) ** 2) + np.trace(s_a) + np.trace(s_b) - 2.0 * cross)
    return max(d, 0.0)


def diversity(feats: np.ndarray, rng: np.random.Generator, n_pairs: int = 300) -> float:
    """Mean Euclidean distance between ``n_pairs`` random pairs of distinct samples (Guo et al.).

    With fewer than ``n_pairs`` samples, pairs are drawn with replacement (i != j always).
    """
    f = np.asarray(feats, dtype=np.float64)
    n = f.shape[0]
    if n < 2:
        raise ValueError(f"diversity needs at least 2 samples, got {n}")
    i = rng.integers(0, n, size=n_pairs)
    j = (i + rng.integers(1, n, size=n_pairs)) % n  # uniform over j != i
    return float(np.linalg.norm(f[i] - f[j], axis=1).mean())


def r_precision(
    motion_emb: np.ndarray,
    cond_emb: np.ndarray,
    rng: np.random.Generator,
    pool: int = 32,
    top_k: int = 3,
) -> float:
    """Top-k retrieval precision of the matching condition among ``pool`` candidates.

    Row i of ``motion_emb`` (N, D) matches row i of ``cond_emb`` (N, D). As in Guo et al.
    (2022), the samples are shuffled and cut into batches of ``pool``; inside a batch every
    motion ranks the batch's conditions by Euclidean distance and counts a hit when its own
    condition is among the ``top_k`` nearest. Identical embeddings give 1.0; unrelated ones
    give ``top_k / pool`` in expectation. A trailing partial batch is dropped (as Guo et al.);
    with fewer than ``pool`` samples the whole set is one batch.
    """
    m = np.asarray(motion_emb, dtype=np.float64)
    c = np.asarray(cond_emb, dtype=np.float64)
    if m.shape != c.shape or m.ndim != 2:
        raise ValueError(f"embeddings must have equal (N, D) shapes, got {m.shape} and {c.shape}")
    n = m.shape[0]
    order = rng.permutation(n)
    size = min(pool, n)
    hits = 0
    total = 0
    for s in range(0, n - size + 1, size):
        idx = order[s : s + size]
        d = np.linalg.norm(m[idx, None, :] - c[None, idx, :], axis=2)  # (size, size)
        # rank of the true pair: number of candidates strictly closer (ties favour no one)
        true = d[np.arange(size), np.arange(size)]
        rank = (d < true[:, None]).sum(axis=1)
        hits += int((rank < top_k).sum())
        total += size
    return hits / total


def mpjpe(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean per-joint position error of (N, T, J, 3) arrays in their unit; ``mask`` (N, T) bool."""
    e = np.linalg.norm(
        np.asarray(pred, np.float64) - np.asarray(gt, np.float64), axis=-1
    )  # (N,T,J)
    if mask is None:
        return float(e.mean())
    m = np.asarray(mask, bool)
    return float(e[m].mean())


def velocity_error(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean per-joint error of frame-to-frame displacement (unit per frame), (N, T, J, 3) arrays.

    A velocity counts where both of its frames are valid in ``mask`` (N, T).
    """
    vp = np.diff(np.asarray(pred, np.float64), axis=1)
    vg = np.diff(np.asarray(gt, np.float64), axis=1)
    e = np.linalg.norm(vp - vg, axis=-1)  # (N, T-1, J)
    if mask is None:
        return float(e.mean())
    m = np.asarray(mask, bool)
    m = m[:, 1:] & m[:, :-1]
    return float(e[m].mean())
