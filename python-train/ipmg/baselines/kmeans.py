"""The pet tokenizer of "IPMG (w/o PetVAE)" (Table 3).

What replaces PetVAE: a *non-learned-decoder* quantizer. The pet pose (T, 20, 3) (relative
to the withers ground point, as PetVAE sees it) is cut into chunks of ``down`` frames (the
PetVAE's temporal downsampling, so the GPT's token layout is unchanged), each chunk is
standardised with the training statistics and flattened (down x 60 values), and k-means
(k-means++ initialisation, Lloyd iterations, ``codebook`` = PetVAE codebook size) gives the
codes. Decoding looks the centroid up and un-standardises it: no convolutional decoder, no
temporal smoothing across chunks, no Bone Length Regressor (bone lengths are measured on the
decoded pose). Everything else of IPMG — the human and translation tokenizers, the GPT, its
training and sampling — is the full model's.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..features import DOG_PARENTS, WITHERS


class KMeansPetTokenizer(nn.Module):
    """Drop-in for ``System.petvae``: ``encode({"pet": (B,T,20,3)}) -> (B, T/down)``,
    ``decode(codes) -> (pet (B,T,20,3), bones (B,20))``."""

    def __init__(self, codebook: int, down: int) -> None:
        super().__init__()
        self.codebook, self.down = int(codebook), int(down)
        self.register_buffer("centroids", torch.zeros(self.codebook, self.down * 60))
        self.register_buffer("mean", torch.zeros(60))
        self.register_buffer("std", torch.ones(60))

    def _chunks(self, pet: torch.Tensor) -> torch.Tensor:
        b, t = pet.shape[:2]
        if t % self.down:
            raise ValueError(
                f"window length {t} is not a multiple of the pet downsampling {self.down}"
            )
        x = (pet.reshape(b, t, 60) - self.mean) / self.std  # (B, T, 60)
        return x.reshape(b, t // self.down, self.down * 60)  # (B, N, down*60)

    @torch.no_grad()
    def fit(
        self, pet: np.ndarray, mask: np.ndarray, iters: int = 25, seed: int = 0
    ) -> dict[str, float]:
        """k-means on the valid chunks of training pet poses (N, T, 20, 3); returns stats."""
        p = torch.as_tensor(np.asarray(pet, np.float32))
        m = torch.as_tensor(np.asarray(mask) > 0)
        flat = p.reshape(-1, 60)[m.reshape(-1)]
        self.mean.copy_(flat.mean(0))
        self.std.copy_(flat.std(0).clamp_min(1e-4))
        ok = m.reshape(m.shape[0], -1, self.down).all(-1)
        x = self._chunks(p)[ok]  # (M, down*60)
        if x.shape[0] < self.codebook:
            raise ValueError(
                f"k-means pet tokenizer: {x.shape[0]} training chunks < codebook {self.codebook}; use more data or a smaller petvae.codebook"
            )
        g = torch.Generator().manual_seed(seed)
        # k-means++ seeding
        c = torch.empty(self.codebook, x.shape[1])
        c[0] = x[torch.randint(x.shape[0], (1,), generator=g)]
        d2 = ((x - c[0]) ** 2).sum(1)
        for k in range(1, self.codebook):
            c[k] = x[torch.multinomial(d2 / d2.sum(), 1, generator=g)]
            d2 = torch.minimum(d2, ((x - c[k]) ** 2).sum(1))
        for _ in range(iters):
            assign = torch.cdist(x, c).argmin(1)
            sums = torch.zeros_like(c).index_add_(0, assign, x)
            cnt = torch.bincount(assign, minlength=self.codebook).float()
            empty = cnt == 0
            c = torch.where(empty[:, None], c, sums / cnt.clamp_min(1)[:, None])
        self.centroids.copy_(c)
        assign = torch.cdist(x, c).argmin(1)
        inertia = float(((x - c[assign]) ** 2).sum(1).mean())
        return {
            "chunks": int(x.shape[0]),
            "inertia": inertia,
            "codes_used": int(torch.unique(assign).numel()),
        }

    @torch.no_grad()
    def encode(self, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
        x = self._chunks(inputs["pet"].to(self.centroids.dtype))  # (B, N, down*60)
        b, n, d = x.shape
        return torch.cdist(x.reshape(b * n, d), self.centroids).argmin(1).reshape(b, n)  # (B, N)

    @torch.no_grad()
    def decode(self, codes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, n = codes.shape
        x = self.centroids[codes].reshape(b, n * self.down, 60) * self.std + self.mean  # (B, T, 60)
        pet = x.reshape(b, n * self.down, 20, 3)  # (B, T, 20, 3)
        par = torch.tensor([q if q >= 0 else i for i, q in enumerate(DOG_PARENTS)])
        bones = (pet - pet[:, :, par]).norm(dim=-1)  # (B, T, 20)
        bl = bones.median(dim=1).values * (torch.arange(20) != WITHERS)  # (B, 20)
        return pet, bl

    def rescale(self, pet: torch.Tensor, size: torch.Tensor | None) -> torch.Tensor:
        """The centroids are poses of the training dogs as they were: no size to restore."""
        return pet
