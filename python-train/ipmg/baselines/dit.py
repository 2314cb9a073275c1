"""Diffusion-Transformer (DiT) baseline (§6.3) with classifier-free guidance.

The whole canonical dog motion (T, 60), normalised and grouped into ``chunk``-frame tokens,
is denoised by a transformer whose blocks are modulated by the diffusion time through
adaLN-Zero (Peebles & Xie 2023). The human condition tokens (hand, body, audio; the same
chunking) are added to the motion tokens of the same time span. Training predicts x0
(as MDM) under a cosine noise schedule of ``diffusion_steps``; the condition is replaced by a
learned null token with probability ``cond_drop``. Sampling: deterministic DDIM with
``sample_steps`` steps from seeded Gaussian noise and guidance
``x0 = x0_uncond + guidance * (x0_cond - x0_uncond)``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .common import (
    BaselineError,
    Conditioner,
    Standardiser,
    check_window,
    chunk,
    human_streams,
    masked_mse,
    prepare_training,
    sinusoid,
    train_loop,
    unchunk,
)
from .seq2seq import _load, _save

DEFAULTS: dict[str, Any] = {
    "width": 256,
    "heads": 4,
    "layers": 6,
    "ffn": 1024,
    "dropout": 0.1,
    "chunk": 4,
    "streams": ["hand", "body", "audio"],
    "diffusion_steps": 1000,
    "sample_steps": 50,
    "guidance": 2.5,
    "cond_drop": 0.1,
    "epochs": 100,
    "lr": 3e-4,
    "batch": 32,
    "weight_decay": 0.01,
}


def cosine_alpha_bar(steps: int) -> torch.Tensor:
    """alpha_bar(t) for t = 0..steps (Nichol & Dhariwal), clipped away from 0."""
    s = 0.008
    t = torch.arange(steps + 1, dtype=torch.float64) / steps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    return (f / f[0]).clamp(1e-5, 1.0).float()


class DiTBlock(nn.Module):
    def __init__(self, w: int, heads: int, ffn: int, dropout: float) -> None:
        super().__init__()
        self.n1 = nn.LayerNorm(w, elementwise_affine=False)
        self.attn = nn.MultiheadAttention(w, heads, dropout=dropout, batch_first=True)
        self.n2 = nn.LayerNorm(w, elementwise_affine=False)
        self.mlp = nn.Sequential(
            nn.Linear(w, ffn), nn.GELU(), nn.Dropout(dropout), nn.Linear(ffn, w)
        )
        self.ada = nn.Linear(w, 6 * w)
        nn.init.zeros_(self.ada.weight)
        nn.init.zeros_(self.ada.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        """x (N, S, W) tokens, c (N, W) time embedding, pad (N, S) -> (N, S, W)."""
        s1, b1, g1, s2, b2, g2 = self.ada(c)[:, None].chunk(6, -1)  # (N, 1, W) each
        h = self.n1(x) * (1 + s1) + b1  # (N, S, W)
        x = x + g1 * self.attn(h, h, h, key_padding_mask=pad, need_weights=False)[0]  # (N, S, W)
        h = self.n2(x) * (1 + s2) + b2  # (N, S, W)
        return x + g2 * self.mlp(h)  # (N, S, W)


class DiTNet(nn.Module):
    def __init__(self, dims: dict[str, int], cfg: dict[str, Any], max_tokens: int) -> None:
        super().__init__()
        w, c = int(cfg["width"]), int(cfg["chunk"])
        self.chunk = c
        self.width = w
        self.cond = Conditioner(dims, tuple(cfg["streams"]), c, w)
        self.null = nn.Parameter(torch.zeros(w))
        self.inp = nn.Linear(60 * c, w)
        self.temb = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        self.blocks = nn.ModuleList(
            DiTBlock(w, int(cfg["heads"]), int(cfg["ffn"]), float(cfg["dropout"]))
            for _ in range(int(cfg["layers"]))
        )
        self.nf = nn.LayerNorm(w, elementwise_affine=False)
        self.ada_f = nn.Linear(w, 2 * w)
        nn.init.zeros_(self.ada_f.weight)
        nn.init.zeros_(self.ada_f.bias)
        self.out = nn.Linear(w, 60 * c)
        self.register_buffer("pos", sinusoid(max_tokens, w), persistent=False)

    def time_embedding(self, t: torch.Tensor) -> torch.Tensor:
        """Diffusion steps (N,) -> (N, W)."""
        half = self.width // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
        a = t.float()[:, None] * freqs[None]  # (N, W / 2)
        return self.temb(torch.cat([torch.sin(a), torch.cos(a)], -1))  # (N, W)

    def forward(
        self,
        xt: torch.Tensor,
        t: torch.Tensor,
        cond: torch.Tensor,
        drop: torch.Tensor,
        pad: torch.Tensor,
    ) -> torch.Tensor:
        """xt (N,S,60c) noisy tokens, t (N,) steps, cond (N,S,w), drop (N,) bool -> x0 (N,S,60c)."""
        cond = torch.where(drop[:, None, None], self.null.expand_as(cond), cond)  # (N, S, W)
        h = self.inp(xt) + cond + self.pos[: xt.shape[1]]  # (N, S, W)
        c = self.time_embedding(t)  # (N, W)
        for b in self.blocks:
            h = b(h, c, pad)  # (N, S, W)
        sh, sc = self.ada_f(c)[:, None].chunk(2, -1)  # (N, 1, W) each
        return self.out(self.nf(h) * (1 + sc) + sh)  # (N, S, 60c)


class DiTBaseline:
    """Fit on window arrays, sample canonical dog motion (N, T, 20, 3)."""

    name = "dit"

    def __init__(self, cfg: dict[str, Any] | None = None) -> None:
        unknown = sorted(set(cfg or {}) - set(DEFAULTS))
        if unknown:
            raise BaselineError(f"unknown dit settings {unknown}; known: {sorted(DEFAULTS)}")
        self.cfg = dict(DEFAULTS, **(cfg or {}))
        self.net: DiTNet | None = None
        self.norms: dict[str, Standardiser] = {}
        self.history: list[float] = []
        self.alpha_bar = cosine_alpha_bar(int(self.cfg["diffusion_steps"]))

    def _tensors(self, w: dict[str, np.ndarray]) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        st = human_streams(w)
        mask = torch.from_numpy(np.asarray(w["mask"]) > 0)
        return {
            k: self.norms[k].fwd(torch.from_numpy(v)) * mask[..., None] for k, v in st.items()
        }, mask

    def fit(self, w: dict[str, np.ndarray], seed: int = 0, log: Any = None) -> DiTBaseline:
        torch.manual_seed(seed)
        d, self.norms = prepare_training(w, self.cfg)
        n, t, c, streams, mask, y, pad = d.n, d.t, d.chunk, d.streams, d.mask, d.dog, d.pad
        x0 = chunk(y, c)
        self.net = DiTNet(d.dims, self.cfg, t // c)
        net = self.net
        steps = int(self.cfg["diffusion_steps"])
        ab = self.alpha_bar
        p_drop = float(self.cfg["cond_drop"])

        def loss(idx: torch.Tensor, g: torch.Generator) -> torch.Tensor:
            b = idx.numel()
            tt = torch.randint(1, steps + 1, (b,), generator=g)  # (b,)
            noise = torch.randn(x0[idx].shape, generator=g)  # (b, S, 60c)
            a = ab[tt][:, None, None]  # (b, 1, 1)
            xt = a.sqrt() * x0[idx] + (1 - a).sqrt() * noise  # (b, S, 60c)
            drop = torch.rand(b, generator=g) < p_drop  # (b,)
            cond = net.cond({k: v[idx] for k, v in streams.items()})  # (b, S, W)
            pred = unchunk(net(xt, tt, cond, drop, pad[idx]), c)  # (b, T, 60)
            return masked_mse(pred, y[idx], mask[idx])

        self.history = train_loop(net, n, self.cfg, seed, loss, log, "dit")
        return self

    @torch.no_grad()
    def sample(self, w: dict[str, np.ndarray], seed: int = 0, batch: int = 64) -> np.ndarray:
        if self.net is None:
            raise BaselineError("dit: sample() before fit() or load()")
        net = self.net.eval()
        streams, mask = self._tensors(w)
        n, t = mask.shape
        c = net.chunk
        check_window(t, c)
        steps = int(self.cfg["diffusion_steps"])
        k = max(1, min(int(self.cfg["sample_steps"]), steps))
        sched = torch.linspace(steps, 0, k + 1).round().long()
        ab = torch.cat([torch.ones(1), self.alpha_bar[1:]])  # ab[0] = 1: clean
        gsc = float(self.cfg["guidance"])
        g = torch.Generator().manual_seed(seed)
        out = []
        for s0 in range(0, n, batch):
            sl = slice(s0, s0 + batch)
            pad = ~chunk(mask[sl, :, None].float(), c).any(-1)  # (b, S)
            cond = net.cond({kk: v[sl] for kk, v in streams.items()})  # (b, S, W)
            b, s = cond.shape[:2]
            x = torch.randn(b, s, 60 * c, generator=g)  # (b, S, 60c)
            on = torch.zeros(b, dtype=torch.bool)
            for i in range(k):
                t_now, t_next = int(sched[i]), int(sched[i + 1])
                tt = torch.full((b,), t_now, dtype=torch.long)
                x0c = net(x, tt, cond, on, pad)  # (b, S, 60c) conditional
                x0u = net(x, tt, cond, ~on, pad)  # (b, S, 60c) unconditional
                x0 = x0u + gsc * (x0c - x0u)
                a_now, a_next = ab[t_now], ab[t_next]
                eps = (x - a_now.sqrt() * x0) / (1 - a_now).sqrt().clamp_min(1e-6)  # (b, S, 60c)
                x = a_next.sqrt() * x0 + (1 - a_next).sqrt() * eps  # (b, S, 60c)
            y = unchunk(x, c)  # (b, T, 60)
            out.append(self.norms["dog"].inv(y).reshape(b, t, 20, 3).numpy())
        return np.concatenate(out).astype(np.float32)

    def save(self, path: str | Path) -> None:
        if self.net is None:
            raise BaselineError("dit: save() before fit()")
        _save(path, self.name, self.cfg, self.net, self.norms, self.history)

    @staticmethod
    def load(path: str | Path) -> DiTBaseline:
        st = _load(path, "dit")
        b = DiTBaseline(st["cfg"])
        b.norms = {k: Standardiser(m, s) for k, (m, s) in st["norms"].items()}
        b.net = DiTNet(st["dims"], b.cfg, st["max_tokens"])
        b.net.load_state_dict(st["state"])
        b.history = st["history"]
        b.net.eval()
        return b
