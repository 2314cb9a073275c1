"""Deterministic hand-made motion features: the kinetic features behind FID_k / Div_k."""

from __future__ import annotations

import numpy as np


def kinetic_features(
    motion: np.ndarray, mask: np.ndarray | None = None, fps: float = 30.0, up_axis: int = 2
) -> np.ndarray:
    """Per-joint kinetic features of (N, T, J, 3) motion in metres -> (N, 3 J).

    For every joint (in this order, joint-major): mean horizontal kinetic energy
    ``0.5 |v_xy|^2``, mean vertical kinetic energy ``0.5 v_z^2`` (m²/s², per unit mass) and
    mean acceleration energy ``|a|^2`` ((m/s²)²), with central finite differences at ``fps``.
    This follows the kinetic features of Bailando / AIST++ (horizontal and vertical kinetic
    energy and energy expenditure per joint). Frames outside ``mask`` (N, T) are ignored: a
    velocity needs both neighbours valid, an acceleration all three. A clip with fewer than 3
    valid frames gets zeros.
    """
    x = np.asarray(motion, dtype=np.float64)
    if x.ndim != 4 or x.shape[-1] != 3:
        raise ValueError(f"motion must be (N, T, J, 3), got {x.shape}")
    n, t, j, _ = x.shape
    m = np.ones((n, t), bool) if mask is None else np.asarray(mask, bool)
    if m.shape != (n, t):
        raise ValueError(f"mask must be {(n, t)}, got {m.shape}")
    dt = 1.0 / fps
    v = (x[:, 2:] - x[:, :-2]) / (2 * dt)  # (N, T-2, J, 3) at frames 1..T-2
    a = (x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]) / (dt * dt)
    ok = (m[:, 2:] & m[:, 1:-1] & m[:, :-2]).astype(np.float64)  # (N, T-2)
    cnt = np.maximum(ok.sum(axis=1), 1.0)[:, None]  # (N, 1)
    horiz = [k for k in range(3) if k != up_axis]
    ke_h = 0.5 * (v[..., horiz] ** 2).sum(-1)  # (N, T-2, J)
    ke_v = 0.5 * v[..., up_axis] ** 2
    ae = (a**2).sum(-1)
    feats = [(e * ok[:, :, None]).sum(axis=1) / cnt for e in (ke_h, ke_v, ae)]  # 3 x (N, J)
    return np.stack(feats, axis=2).reshape(n, 3 * j)
