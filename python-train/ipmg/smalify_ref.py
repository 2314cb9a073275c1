"""PyTorch reference fitter with SMALify's optimisation schedule (the speed/accuracy peer of
``ipet fit``).

SMALify (Biggs et al.) fits SMAL to keypoints with Adam in 4 stages of 150 / 400 / 600 / 800
iterations over all frames at once, a shape shared by the sequence, pose and shape priors
whose weights fall from stage to stage, and a temporal term between neighbouring frames.
This module does the same on any model in the SMAL/SMPL npz schema with ipet's joint
keypoint map (``ipet fit --export-model dog_model.npz`` writes the built-in dog), with the
same robust keypoint loss as ``ipet fit`` (Cauchy, confidence weighted). Each frame starts
from a weighted Kabsch alignment, as ``ipet fit`` does.

    python -m ipmg.smalify_ref --model dog_model.npz --input s0001/triangulated/dog.npz \\
        --gt s0001/gt/dog.npz --out ref.npz --threads 2
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import numpy as np
import torch

STAGES: list[tuple[int, float, bool]] = [
    # (iterations, pose-prior weight, optimise joints and shape)
    (150, 10.0, False),
    (400, 3.0, True),
    (600, 1.0, True),
    (800, 0.5, True),
]


@dataclass
class Model:
    parents: list[int]
    j_template: torch.Tensor  # (J, 3)
    j_shapedirs: torch.Tensor  # (J, 3, B)
    kp_joint: list[int]
    prior_inv_sigma: torch.Tensor  # (J,) 1/sigma, 0 for no prior


def load_model(path: str) -> Model:
    z = np.load(path)
    if "J_template" not in z or "kp_joint" not in z:
        raise ValueError(
            f"{path}: needs J_template and kp_joint (write it with ipet fit --export-model)"
        )
    kp = [int(x) for x in z["kp_joint"]]
    if min(kp) < 0:
        raise ValueError(f"{path}: vertex keypoints are not supported by the reference fitter")
    sig = z["prior_sigma"].astype(np.float64) if "prior_sigma" in z else np.full(len(kp), 0.6)
    inv = np.where(sig > 0, 1.0 / np.where(sig > 0, sig, 1.0), 0.0)
    return Model(
        parents=[int(p) for p in z["kintree_table"][0]],
        j_template=torch.tensor(z["J_template"], dtype=torch.float64),
        j_shapedirs=torch.tensor(z["J_shapedirs"], dtype=torch.float64),
        kp_joint=kp,
        prior_inv_sigma=torch.tensor(inv, dtype=torch.float64),
    )


def rodrigues(w: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 3, 3)."""
    th = torch.sqrt((w * w).sum(-1, keepdim=True) + 1e-16)
    k = w / th
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    z = torch.zeros_like(kx)
    kmat = torch.stack([z, -kz, ky, kz, z, -kx, -ky, kx, z], -1).reshape(*w.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=w.dtype).expand_as(kmat)
    s = torch.sin(th)[..., None]
    c = torch.cos(th)[..., None]
    return eye + s * kmat + (1 - c) * (kmat @ kmat)


def keypoints(
    m: Model, poses: torch.Tensor, trans: torch.Tensor, betas: torch.Tensor
) -> torch.Tensor:
    """poses (F, J, 3), trans (F, 3), betas (B,) -> keypoints (F, K, 3)."""
    joints = m.j_template + (m.j_shapedirs @ betas)  # (J, 3)
    rl = rodrigues(poses)  # (F, J, 3, 3)
    rw: list[torch.Tensor] = []
    o: list[torch.Tensor] = []
    for j, p in enumerate(m.parents):
        if p < 0:
            rw.append(rl[:, j])
            o.append(joints[j].expand(poses.shape[0], 3) + trans)
        else:
            rw.append(rw[p] @ rl[:, j])
            o.append(o[p] + (rw[p] @ (joints[j] - joints[p]))[..., :])
    pos = torch.stack(o, 1)  # (F, J, 3)
    return pos[:, m.kp_joint]


def kabsch_init(m: Model, y: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame root rotation (axis-angle) and translation from a weighted Kabsch fit."""
    f = y.shape[0]
    nj = len(m.parents)
    with torch.no_grad():
        rest = keypoints(
            m,
            torch.zeros(1, nj, 3, dtype=torch.float64),
            torch.zeros(1, 3, dtype=torch.float64),
            torch.zeros(m.j_shapedirs.shape[2], dtype=torch.float64),
        )[0].numpy()
    j0 = m.j_template[0].numpy()
    rots = np.zeros((f, 3))
    trans = np.zeros((f, 3))
    for i in range(f):
        w = c[i]
        ok = w > 0
        if ok.sum() < 3:
            if i > 0:
                rots[i], trans[i] = rots[i - 1], trans[i - 1]
            continue
        q, p, ww = rest[ok], y[i, ok], w[ok]
        cq = (ww[:, None] * q).sum(0) / ww.sum()
        cp = (ww[:, None] * p).sum(0) / ww.sum()
        h = ((p - cp) * ww[:, None]).T @ (q - cq)
        u, _, vt = np.linalg.svd(h)
        d = np.sign(np.linalg.det(u @ vt))
        r = u @ np.diag([1.0, 1.0, d]) @ vt
        ang = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
        ax = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        n = np.linalg.norm(ax)
        rots[i] = ax / n * ang if n > 1e-12 else np.zeros(3)
        trans[i] = cp - r @ cq + r @ j0 - j0
    return rots, trans


def fit(
    m: Model,
    y: np.ndarray,
    c: np.ndarray,
    fps: float = 60.0,
    robust: float = 0.04,
    sigma: float = 0.01,
    temporal: float = 1.0,
    lr: float = 0.02,
    stages: list[tuple[int, float, bool]] | None = None,
) -> dict[str, np.ndarray]:
    """Fit all frames jointly with SMALify's 4-stage Adam schedule."""
    f, _k, _ = y.shape
    nj = len(m.parents)
    nb = m.j_shapedirs.shape[2]
    valid = np.isfinite(y).all(-1) & (c > 0)
    cw = torch.tensor(np.where(valid, c, 0.0), dtype=torch.float64)
    yt = torch.tensor(np.where(valid[..., None], y, 0.0), dtype=torch.float64)
    r0, t0 = kabsch_init(m, np.where(valid[..., None], y, 0.0), np.where(valid, c, 0.0))
    root = torch.tensor(r0, dtype=torch.float64, requires_grad=True)
    trans = torch.tensor(t0, dtype=torch.float64, requires_grad=True)
    body = torch.zeros(f, nj - 1, 3, dtype=torch.float64, requires_grad=True)
    betas = torch.zeros(nb, dtype=torch.float64, requires_grad=True)
    w_rot = temporal * (fps / 10.0) ** 2
    w_tr = temporal * (fps / 4.0) ** 2
    s2 = robust * robust
    for iters, prior_w, full in stages or STAGES:
        params = [root, trans] + ([body, betas] if full else [])
        opt = torch.optim.Adam(params, lr=lr)
        for _ in range(iters):
            opt.zero_grad()
            poses = torch.cat([root[:, None], body], 1)
            kp = keypoints(m, poses, trans, betas)
            e2 = ((kp - yt) ** 2).sum(-1)
            loss = (cw * s2 * torch.log1p(e2 / s2)).sum() / sigma**2
            loss = loss + prior_w * ((body * m.prior_inv_sigma[1:, None]) ** 2).sum()
            loss = loss + (betas**2).sum()
            if f > 1:
                loss = loss + w_rot * ((poses[1:] - poses[:-1]) ** 2).sum()
                loss = loss + w_tr * ((trans[1:] - trans[:-1]) ** 2).sum()
            loss.backward()
            opt.step()
    with torch.no_grad():
        poses = torch.cat([root[:, None], body], 1)
        kp = keypoints(m, poses, trans, betas).numpy()
    err = np.linalg.norm(kp - np.where(valid[..., None], y, np.nan), axis=-1)
    return {
        "poses": poses.detach().numpy(),
        "trans": trans.detach().numpy(),
        "betas": betas.detach().numpy(),
        "keypoints": kp,
        "error": np.nanmean(err, axis=1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="SMAL-schema npz (ipet fit --export-model)")
    ap.add_argument("--input", required=True, help="npz with points (F,K,3) and score (F,K)")
    ap.add_argument("--gt", help="gt/dog.npz for the error against ground truth")
    ap.add_argument("--out", help="write poses, trans, betas, keypoints, error here")
    ap.add_argument("--fps", type=float, default=60.0)
    ap.add_argument("--frames", type=int, default=0, help="fit only the first N frames (0 = all)")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    m = load_model(a.model)
    z = np.load(a.input)
    y = z["points"] if "points" in z else z["keypoints"]
    c = z["score"] if "score" in z else np.ones(y.shape[:2])
    if a.frames:
        y, c = y[: a.frames], c[: a.frames]
    c = np.nan_to_num(c.astype(np.float64), nan=0.0)
    t = time.perf_counter()
    res = fit(m, y.astype(np.float64), c, fps=a.fps)
    secs = time.perf_counter() - t
    out = {
        "frames": int(y.shape[0]),
        "seconds": secs,
        "frames_per_second": y.shape[0] / secs,
        "keypoint_error_mm": float(np.nanmean(res["error"]) * 1000),
    }
    if a.gt:
        g = np.load(a.gt)["keypoints"][: y.shape[0]]
        out["fit_gt_error_mm"] = float(
            np.nanmean(np.linalg.norm(res["keypoints"] - g, axis=-1)) * 1000
        )
    if a.out:
        np.savez_compressed(a.out, **res)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
