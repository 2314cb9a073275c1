"""Shared plumbing of the §6.3 baselines: window arrays -> normalised per-frame tensors.

Inputs are the window dicts of :func:`ipmg.features.make_window` stacked over N windows:
``hand_rot`` (N,T,2,15,3), ``hand_pos`` (N,T,2,21,3), ``body_rot`` (N,T,24,3), ``body_pos``
(N,T,24,3), ``mel`` (N,M,80), ``mask`` (N,T) and, for training, ``dog`` (N,T,20,3) canonical
keypoints in metres. The baselines predict the whole canonical dog motion (pose and
trajectory together): there is no PetVAE and no translation tokenizer in them.

Human condition per frame: hand rotations + positions (216), body rotations without the root
row + positions (69 + 72), and the log-mel averaged onto the motion frames (80). Frames are
grouped into ``chunk`` consecutive frames per transformer token (4 = the tokenizers' 4x).

Shape comments (here and in the baselines): N windows, T frames, S = T / c tokens of c =
``chunk`` frames, D per-frame features, W model width, M log-mel frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


class BaselineError(ValueError):
    """Bad baseline input or config (message names the array / key and what to do)."""


def human_streams(w: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """(N,T,Dh) hand, (N,T,Db) body, (N,T,80) audio-at-frame condition streams, float32."""
    for k in ("hand_rot", "hand_pos", "body_rot", "body_pos", "mel", "mask"):
        if k not in w:
            raise BaselineError(
                f"window arrays lack `{k}`; build them with ipmg.features.make_window"
            )
    n, t = w["mask"].shape
    hand = np.concatenate([w["hand_rot"].reshape(n, t, -1), w["hand_pos"].reshape(n, t, -1)], -1)
    # (N, T, Db): body rotations without the root row, then positions
    body = np.concatenate(
        [w["body_rot"].reshape(n, t, -1)[:, :, 3:], w["body_pos"].reshape(n, t, -1)], -1
    )
    mel = torch.from_numpy(np.ascontiguousarray(w["mel"], np.float32)).transpose(1, 2)  # (N, 80, M)
    audio = F.adaptive_avg_pool1d(mel, t).transpose(1, 2).numpy()  # (N, T, 80)
    return {
        "hand": hand.astype(np.float32),
        "body": body.astype(np.float32),
        "audio": audio.astype(np.float32),
    }


@dataclass
class Standardiser:
    mean: torch.Tensor
    std: torch.Tensor

    @staticmethod
    def fit(x: np.ndarray, mask: np.ndarray) -> Standardiser:
        v = x[mask > 0].astype(np.float64)
        return Standardiser(
            torch.tensor(v.mean(0), dtype=torch.float32),
            torch.tensor(np.maximum(v.std(0), 1e-4), dtype=torch.float32),
        )

    def fwd(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def inv(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean


class Conditioner(nn.Module):
    """Per-frame human streams -> (N, T/chunk, width) tokens; ``use`` picks the streams."""

    def __init__(self, dims: dict[str, int], use: tuple[str, ...], chunk: int, width: int) -> None:
        super().__init__()
        self.use = use
        self.chunk = chunk
        d = sum(dims[k] for k in use)
        self.proj = nn.Sequential(nn.Linear(d * chunk, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, streams: dict[str, torch.Tensor]) -> torch.Tensor:
        x = torch.cat([streams[k] for k in self.use], -1)  # (N, T, D)
        n, t, d = x.shape
        return self.proj(x.reshape(n, t // self.chunk, self.chunk * d))  # (N, S, W)


def chunk(x: torch.Tensor, c: int) -> torch.Tensor:
    """(N, T, D) -> (N, T/c, c*D)."""
    n, t, d = x.shape
    return x.reshape(n, t // c, c * d)


def unchunk(x: torch.Tensor, c: int) -> torch.Tensor:
    """(N, T/c, c*D) -> (N, T, D)."""
    n, s, cd = x.shape
    return x.reshape(n, s * c, cd // c)


def sinusoid(n: int, dim: int) -> torch.Tensor:
    """Sinusoidal position table (n, dim)."""
    pos = torch.arange(n, dtype=torch.float32)[:, None]  # (n, 1)
    i = torch.arange(0, dim, 2, dtype=torch.float32)  # (dim / 2,)
    ang = pos / (10000 ** (i / dim))  # (n, dim / 2)
    out = torch.zeros(n, dim)
    out[:, 0::2] = torch.sin(ang)
    out[:, 1::2] = torch.cos(ang[:, : dim // 2])
    return out


def check_window(t: int, c: int) -> None:
    if t % c:
        raise BaselineError(
            f"window length {t} is not a multiple of the baseline chunk {c}; set `chunk` to a divisor"
        )


@dataclass
class Prepared:
    """Normalised training windows shared by the keypoint-regression baselines."""

    n: int
    t: int
    chunk: int
    dims: dict[str, int]
    streams: dict[str, torch.Tensor]
    mask: torch.Tensor
    dog: torch.Tensor
    pad: torch.Tensor


def prepare_training(
    w: dict[str, np.ndarray], cfg: dict[str, Any]
) -> tuple[Prepared, dict[str, Standardiser]]:
    """Fit the standardisers on `w` and return the normalised, masked tensors: human streams,
    the dog (N, T, 60), the frame mask and the per-chunk padding mask."""
    if "dog" not in w:
        raise BaselineError("training windows lack `dog` (N,T,20,3); the sessions need dog motion")
    n, t = w["mask"].shape
    c = int(cfg["chunk"])
    check_window(t, c)
    st = human_streams(w)
    m = np.asarray(w["mask"]) > 0
    norms = {k: Standardiser.fit(v, m) for k, v in st.items()}
    dog = np.asarray(w["dog"], np.float32).reshape(n, t, 60)  # (N, T, 60)
    norms["dog"] = Standardiser.fit(dog, m)
    mask = torch.from_numpy(m)
    streams = {k: norms[k].fwd(torch.from_numpy(v)) * mask[..., None] for k, v in st.items()}
    y = norms["dog"].fwd(torch.from_numpy(dog)) * mask[..., None]  # (N, T, 60)
    pad = ~chunk(mask[..., None].float(), c).any(-1)  # (N, S) True = all-padding token
    dims = {k: v.shape[-1] for k, v in st.items()}
    return Prepared(n, t, c, dims, streams, mask, y, pad), norms


def train_loop(
    model: nn.Module,
    n: int,
    cfg: dict[str, Any],
    seed: int,
    loss_fn: Any,
    log: Any = None,
    name: str = "baseline",
) -> list[float]:
    """AdamW + cosine schedule over ``cfg['epochs']`` epochs of shuffled minibatches."""
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.AdamW(
        model.parameters(), lr=float(cfg["lr"]), weight_decay=float(cfg.get("weight_decay", 0.01))
    )
    bs = int(cfg["batch"])
    epochs = int(cfg["epochs"])
    total = max(1, epochs * math.ceil(n / bs))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.5 * (1 + math.cos(math.pi * min(s, total) / total))
    )
    model.train()
    hist = []
    for ep in range(epochs):
        perm = torch.randperm(n, generator=gen)
        tot, cnt = 0.0, 0
        for s in range(0, n, bs):
            idx = perm[s : s + bs]
            loss = loss_fn(idx, gen)
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            sched.step()
            tot += float(loss.detach()) * idx.numel()
            cnt += idx.numel()
        hist.append(tot / max(cnt, 1))
        if log is not None:
            log(f"{name} epoch {ep + 1}/{epochs} loss {hist[-1]:.4f}")
    model.eval()
    return hist


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over valid frames; pred/target (N,T,D), mask (N,T)."""
    m = mask[..., None].to(pred.dtype)  # (N, T, 1)
    return ((pred - target) ** 2 * m).sum() / (m.sum() * pred.shape[-1]).clamp_min(1.0)
