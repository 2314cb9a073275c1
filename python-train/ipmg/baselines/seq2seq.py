"""Seq2Seq-Transformer baseline (§6.3): a standard encoder-decoder transformer.

The encoder reads the human condition tokens (hand, body and audio, ``chunk`` frames per
token); the decoder autoregressively predicts the next dog-motion token, where a "motion
token" here is the continuous chunk of ``chunk`` normalised canonical dog poses (chunk x 60
values) — no codebook, no PetVAE. Training: teacher forcing with masked MSE. Sampling:
greedy (deterministic) rollout, so the seed does not change its output.
"""

from __future__ import annotations

import pickle
import warnings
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

DEFAULTS: dict[str, Any] = {
    "width": 256,
    "heads": 4,
    "enc_layers": 3,
    "dec_layers": 3,
    "ffn": 1024,
    "dropout": 0.1,
    "chunk": 4,
    "streams": ["hand", "body", "audio"],
    "epochs": 100,
    "lr": 3e-4,
    "batch": 32,
    "weight_decay": 0.01,
}


class Seq2SeqNet(nn.Module):
    def __init__(self, dims: dict[str, int], cfg: dict[str, Any], max_tokens: int) -> None:
        super().__init__()
        w, c = int(cfg["width"]), int(cfg["chunk"])
        self.chunk = c
        self.cond = Conditioner(dims, tuple(cfg["streams"]), c, w)
        self.inp = nn.Linear(60 * c, w)
        self.start = nn.Parameter(torch.zeros(w))
        with warnings.catch_warnings():  # "enable_nested_tensor ... norm_first": harmless
            warnings.simplefilter("ignore", UserWarning)
            self.tf = self._transformer(w, cfg)
        self.out = nn.Linear(w, 60 * c)
        self.register_buffer("pos", sinusoid(max_tokens + 1, w), persistent=False)

    @staticmethod
    def _transformer(w: int, cfg: dict[str, Any]) -> nn.Transformer:
        return nn.Transformer(
            d_model=w,
            nhead=int(cfg["heads"]),
            num_encoder_layers=int(cfg["enc_layers"]),
            num_decoder_layers=int(cfg["dec_layers"]),
            dim_feedforward=int(cfg["ffn"]),
            dropout=float(cfg["dropout"]),
            batch_first=True,
            norm_first=True,
        )

    def encode(self, streams: dict[str, torch.Tensor], pad: torch.Tensor) -> torch.Tensor:
        """Human streams (N, T, D_k), pad (N, S) -> memory (N, S, W)."""
        src = self.cond(streams)  # (N, S, W)
        src = src + self.pos[: src.shape[1]]  # (N, S, W)
        return self.tf.encoder(src, src_key_padding_mask=pad)  # (N, S, W)

    def decode(self, memory: torch.Tensor, prev: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        """prev (N, S, 60c): the tokens before each position (prev[:, 0] is ignored: start)."""
        n, s, _ = prev.shape
        tgt = torch.cat([self.start.expand(n, 1, -1), self.inp(prev[:, 1:])], 1) + self.pos[:s]
        # tgt (N, S, W); causal (S, S) additive mask
        causal = nn.Transformer.generate_square_subsequent_mask(s, dtype=tgt.dtype)
        h = self.tf.decoder(
            tgt, memory, tgt_mask=causal, tgt_is_causal=True, memory_key_padding_mask=pad
        )  # (N, S, W)
        return self.out(h)  # (N, S, 60c)


class Seq2SeqBaseline:
    """Fit on window arrays, sample canonical dog motion (N, T, 20, 3)."""

    name = "seq2seq"

    def __init__(self, cfg: dict[str, Any] | None = None) -> None:
        unknown = sorted(set(cfg or {}) - set(DEFAULTS))
        if unknown:
            raise BaselineError(f"unknown seq2seq settings {unknown}; known: {sorted(DEFAULTS)}")
        self.cfg = dict(DEFAULTS, **(cfg or {}))
        self.net: Seq2SeqNet | None = None
        self.norms: dict[str, Standardiser] = {}
        self.history: list[float] = []

    def _tensors(self, w: dict[str, np.ndarray]) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        st = human_streams(w)
        mask = torch.from_numpy(np.asarray(w["mask"]) > 0)
        return {
            k: self.norms[k].fwd(torch.from_numpy(v)) * mask[..., None] for k, v in st.items()
        }, mask

    def fit(self, w: dict[str, np.ndarray], seed: int = 0, log: Any = None) -> Seq2SeqBaseline:
        torch.manual_seed(seed)
        d, self.norms = prepare_training(w, self.cfg)
        n, t, c, streams, mask, y, pad = d.n, d.t, d.chunk, d.streams, d.mask, d.dog, d.pad
        yc = chunk(y, c)
        self.net = Seq2SeqNet(d.dims, self.cfg, t // c)
        net = self.net

        def loss(idx: torch.Tensor, _g: torch.Generator) -> torch.Tensor:
            mem = net.encode({k: v[idx] for k, v in streams.items()}, pad[idx])  # (n, S, W)
            prev = torch.cat([torch.zeros_like(yc[idx, :1]), yc[idx, :-1]], 1)  # (n, S, 60c)
            pred = unchunk(net.decode(mem, prev, pad[idx]), c)  # (n, T, 60)
            return masked_mse(pred, y[idx], mask[idx])

        self.history = train_loop(net, n, self.cfg, seed, loss, log, "seq2seq")
        return self

    @torch.no_grad()
    def sample(self, w: dict[str, np.ndarray], seed: int = 0, batch: int = 64) -> np.ndarray:
        if self.net is None:
            raise BaselineError("seq2seq: sample() before fit() or load()")
        net = self.net.eval()
        streams, mask = self._tensors(w)
        n, t = mask.shape
        c = net.chunk
        check_window(t, c)
        out = []
        for s0 in range(0, n, batch):
            sl = slice(s0, s0 + batch)
            pad = ~chunk(mask[sl, :, None].float(), c).any(-1)  # (b, S)
            mem = net.encode({k: v[sl] for k, v in streams.items()}, pad)  # (b, S, W)
            b, steps = mem.shape[0], t // c
            prev = torch.zeros(b, 1, 60 * c)  # (b, 1, 60c): the start slot
            for _ in range(steps):
                nxt = net.decode(mem, prev, pad)[:, -1:]  # (b, 1, 60c)
                prev = torch.cat([prev, nxt], 1)  # (b, s + 1, 60c)
            y = unchunk(prev[:, 1:], c)  # (b, T, 60)
            out.append(self.norms["dog"].inv(y).reshape(b, t, 20, 3).numpy())
        return np.concatenate(out).astype(np.float32)

    def save(self, path: str | Path) -> None:
        if self.net is None:
            raise BaselineError("seq2seq: save() before fit()")
        _save(path, self.name, self.cfg, self.net, self.norms, self.history)

    @staticmethod
    def load(path: str | Path) -> Seq2SeqBaseline:
        st = _load(path, "seq2seq")
        b = Seq2SeqBaseline(st["cfg"])
        b.norms = {k: Standardiser(m, s) for k, (m, s) in st["norms"].items()}
        b.net = Seq2SeqNet(st["dims"], b.cfg, st["max_tokens"])
        b.net.load_state_dict(st["state"])
        b.history = st["history"]
        b.net.eval()
        return b


def _save(
    path: str | Path,
    kind: str,
    cfg: dict,
    net: nn.Module,
    norms: dict[str, Standardiser],
    history: list[float],
) -> None:
    dims = {k: int(v.mean.numel()) for k, v in norms.items() if k != "dog"}
    max_tokens = int(net.pos.shape[0]) - (1 if kind == "seq2seq" else 0)  # type: ignore[union-attr]
    state = {
        "kind": kind,
        "cfg": cfg,
        "state": net.state_dict(),
        "norms": {k: (v.mean, v.std) for k, v in norms.items()},
        "dims": dims,
        "max_tokens": max_tokens,
        "history": history,
    }
    tmp = Path(str(path) + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def _load(path: str | Path, kind: str) -> dict:
    try:
        st = torch.load(path, map_location="cpu", weights_only=False)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError) as e:
        raise BaselineError(f"{path}: cannot read the checkpoint ({e})") from e
    if not isinstance(st, dict) or st.get("kind") != kind:
        raise BaselineError(
            f"{path}: not a {kind} baseline checkpoint; train one with `ipmg tables`"
        )
    return st
