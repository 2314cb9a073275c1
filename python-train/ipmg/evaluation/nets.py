"""Feature networks of the evaluator (Appendix F and the R-precision embeddings)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _groups(c: int) -> int:
    for g in (32, 16, 8, 4, 2):
        if c % g == 0:
            return g
    return 1


class ResBlock1d(nn.Module):
    """conv3(stride) - GroupNorm - SiLU - conv3 - GroupNorm, plus a (strided 1x1) skip, SiLU."""

    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv1d(cin, cout, 3, stride, 1)
        self.norm1 = nn.GroupNorm(_groups(cout), cout)
        self.conv2 = nn.Conv1d(cout, cout, 3, 1, 1)
        self.norm2 = nn.GroupNorm(_groups(cout), cout)
        self.skip = (
            nn.Identity() if (cin == cout and stride == 1) else nn.Conv1d(cin, cout, 1, stride)
        )
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.silu(self.norm1(self.conv1(x)))
        h = self.norm2(self.conv2(h))
        return F.silu(h + self.skip(x))


class ConvResNet1d(nn.Module):
    """1D convolutional ResNet encoder with masked global average pooling.

    Input (B, T, D) and a (B, T) bool mask; output (B, channels). ``strides`` give the
    temporal downsampling of each residual block (default 1, 2, 2, 2: 8x).
    """

    def __init__(
        self,
        in_dim: int,
        channels: int = 512,
        blocks: int = 4,
        strides: tuple[int, ...] | None = None,
    ) -> None:
        super().__init__()
        strides = strides or tuple([1] + [2] * (blocks - 1))
        if len(strides) != blocks:
            raise ValueError(f"{blocks} blocks need {blocks} strides, got {strides}")
        self.stem = nn.Conv1d(in_dim, channels, 3, 1, 1)
        self.blocks = nn.ModuleList(ResBlock1d(channels, channels, s) for s in strides)
        self.out_dim = channels

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.stem(x.transpose(1, 2) * mask[:, None, :].to(x.dtype))
        m = mask[:, None, :].to(x.dtype)
        for b in self.blocks:
            h = b(h)
            if b.stride > 1:
                m = F.max_pool1d(m, b.stride, b.stride, ceil_mode=True)
            m = m[..., : h.shape[-1]]
        return (h * m).sum(-1) / m.sum(-1).clamp_min(1.0)


class DogIdentityClassifier(nn.Module):
    """Appendix F: (T, 60) normalised dog motion -> dog identity; penultimate features for FID_s."""

    def __init__(
        self, n_classes: int, in_dim: int = 60, channels: int = 512, blocks: int = 4
    ) -> None:
        super().__init__()
        self.encoder = ConvResNet1d(in_dim, channels, blocks)
        self.head = nn.Linear(channels, n_classes)

    def features(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.encoder(x, mask)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x, mask))


class Embedder(nn.Module):
    """Sequence -> unit-norm embedding (B, dim), for contrastive human/dog retrieval."""

    def __init__(self, in_dim: int, channels: int, blocks: int, dim: int) -> None:
        super().__init__()
        self.encoder = ConvResNet1d(in_dim, channels, blocks)
        self.proj = nn.Linear(channels, dim)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.proj(self.encoder(x, mask)), dim=-1)


def info_nce(a: torch.Tensor, b: torch.Tensor, temperature: float) -> torch.Tensor:
    """Symmetric InfoNCE (CLIP) loss of matching rows of unit-norm (B, D) embeddings."""
    logits = a @ b.t() / temperature
    target = torch.arange(a.shape[0], device=a.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.t(), target))
