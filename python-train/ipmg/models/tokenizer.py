"""1D convolutional VQ-VAE tokenizers (Appendix A): PetVAE, body/hand and translation.

Architecture (all configurable): input projection, ``len(mults)`` stages of ``res_blocks``
residual blocks (RMSNorm over channels, SiLU, kernel-3 convs) with channels ``base * mult``
and a strided conv (kernel 2d, stride d) after stage i when ``down[i] = d > 1``; a single EMA
vector quantizer with dead-code reset; a symmetric decoder (nearest upsampling + conv) with
one output head per stream. The PetVAE adds the Bone Length Regressor.

Inputs and outputs are in the model's *raw* units (canonical metres, axis-angle); the
per-feature normalisation statistics are buffers of the model, so exported graphs take raw
features and return raw motion.

Shape comments: B batch, T frames, C channels, D code size, N tokens (T / downsampling),
J joints / keypoints.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..config import HandConfig, PetVAEConfig, TokenizerConfig
from ..features import DOG_PARENTS, WITHERS


class RMSNorm(nn.Module):
    """RMS normalisation over the channel axis of (B, C, T)."""

    def __init__(self, ch: int, eps: float = 1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(ch))
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (
            x
            * torch.rsqrt(x.pow(2).mean(dim=1, keepdim=True) + self.eps)
            * self.weight[None, :, None]
        )  # (B, C, T)


class ResBlock(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.n1 = RMSNorm(cin)
        self.c1 = nn.Conv1d(cin, cout, 3, padding=1)
        self.n2 = RMSNorm(cout)
        self.c2 = nn.Conv1d(cout, cout, 3, padding=1)
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.c1(F.silu(self.n1(x)))  # (B, Cout, T)
        h = self.c2(F.silu(self.n2(h)))  # (B, Cout, T)
        return self.skip(x) + h  # (B, Cout, T)


class Encoder(nn.Module):
    def __init__(
        self, cin: int, base: int, mults: list[int], down: list[int], res_blocks: int, code_dim: int
    ):
        super().__init__()
        chs = [base * m for m in mults]
        self.inp = nn.Conv1d(cin, chs[0], 3, padding=1)
        layers: list[nn.Module] = []
        c = chs[0]
        for ch, d in zip(chs, down):
            for _ in range(res_blocks):
                layers.append(ResBlock(c, ch))
                c = ch
            if d > 1:
                layers.append(nn.Conv1d(c, c, 2 * d, stride=d, padding=d // 2))
        self.body = nn.Sequential(*layers)
        self.norm = RMSNorm(c)
        self.out = nn.Conv1d(c, code_dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.body(self.inp(x))  # (B, C, N)
        return self.out(F.silu(self.norm(h)))  # (B, D, N)


class Upsample(nn.Module):
    def __init__(self, ch: int, factor: int):
        super().__init__()
        self.factor = factor
        self.conv = nn.Conv1d(ch, ch, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(torch.repeat_interleave(x, self.factor, dim=2))  # (B, C, T * factor)


class Decoder(nn.Module):
    def __init__(
        self,
        heads: dict[str, int],
        base: int,
        mults: list[int],
        down: list[int],
        res_blocks: int,
        code_dim: int,
    ):
        super().__init__()
        chs = [base * m for m in mults]
        c = chs[-1]
        self.inp = nn.Conv1d(code_dim, c, 3, padding=1)
        layers: list[nn.Module] = []
        for ch, d in zip(reversed(chs), reversed(down)):
            for _ in range(res_blocks):
                layers.append(ResBlock(c, ch))
                c = ch
            if d > 1:
                layers.append(Upsample(c, d))
        self.body = nn.Sequential(*layers)
        self.heads = nn.ModuleDict(
            {
                k: nn.Sequential(RMSNorm(c), nn.SiLU(), nn.Conv1d(c, dim, 3, padding=1))
                for k, dim in heads.items()
            }
        )

    def forward(self, q: torch.Tensor) -> dict[str, torch.Tensor]:
        h = self.body(self.inp(q))  # (B, C, T)
        return {k: head(h) for k, head in self.heads.items()}  # (B, C_k, T) per head


class EMAQuantizer(nn.Module):
    """Single-codebook vector quantizer with EMA updates and dead-code reset."""

    def __init__(
        self,
        codebook: int,
        dim: int,
        decay: float = 0.99,
        dead_threshold: float = 1e-3,
        eps: float = 1e-5,
    ):
        super().__init__()
        self.k, self.dim, self.decay, self.dead, self.eps = (
            codebook,
            dim,
            decay,
            dead_threshold,
            eps,
        )
        embed = torch.randn(codebook, dim) * 0.1
        self.register_buffer("embed", embed)
        self.register_buffer("ema_count", torch.ones(codebook))
        self.register_buffer("ema_sum", embed.clone())
        self.register_buffer("initialised", torch.zeros((), dtype=torch.bool))

    def codes(self, z: torch.Tensor) -> torch.Tensor:
        """(B, D, N) -> (B, N) int64 nearest codes."""
        flat = z.permute(0, 2, 1)  # (B, N, D)
        d = (
            flat.pow(2).sum(-1, keepdim=True)
            - 2.0 * flat @ self.embed.t()
            + self.embed.pow(2).sum(-1)[None, None, :]
        )  # (B, N, K)
        return d.argmin(dim=-1)  # (B, N)

    def lookup(self, codes: torch.Tensor) -> torch.Tensor:
        """(B, N) -> (B, D, N)."""
        return F.embedding(codes, self.embed).permute(0, 2, 1)  # (B, D, N)

    @torch.no_grad()
    def _update(self, flat: torch.Tensor, codes: torch.Tensor) -> None:
        onehot = F.one_hot(codes, self.k).to(flat.dtype)  # (M, K) for M valid vectors
        count = onehot.sum(0)  # (K,)
        total = onehot.t() @ flat  # (K, D)
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            torch.distributed.all_reduce(count)
            torch.distributed.all_reduce(total)
        if not bool(self.initialised):
            # data-dependent init: random encoder outputs
            idx = torch.randint(0, flat.shape[0], (self.k,), device=flat.device)
            self.embed.copy_(flat[idx])
            self.ema_sum.copy_(flat[idx])
            self.ema_count.fill_(1.0)
            self.initialised.fill_(True)
            return
        self.ema_count.mul_(self.decay).add_(count, alpha=1 - self.decay)
        self.ema_sum.mul_(self.decay).add_(total, alpha=1 - self.decay)
        n = self.ema_count.sum()
        smoothed = (self.ema_count + self.eps) / (n + self.k * self.eps) * n  # (K,)
        self.embed.copy_(self.ema_sum / smoothed[:, None])  # (K, D)
        dead = self.ema_count < self.dead  # (K,)
        nd = int(dead.sum())
        if nd:
            idx = torch.randint(0, flat.shape[0], (nd,), device=flat.device)
            new = flat[idx]  # (nd, D)
            self.embed[dead] = new
            self.ema_sum[dead] = new
            self.ema_count[dead] = 1.0

    def forward(
        self, z: torch.Tensor, weight: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """z (B, D, N) -> straight-through quantized (B, D, N), codes (B, N), losses.

        ``weight`` (B, N) marks valid tokens for the EMA statistics and the commitment loss."""
        codes = self.codes(z)  # (B, N)
        q = self.lookup(codes)  # (B, D, N)
        flat = z.permute(0, 2, 1).reshape(-1, self.dim)  # (B * N, D)
        w = (
            torch.ones(flat.shape[0], device=z.device)
            if weight is None
            else weight.reshape(-1).to(z.dtype)
        )  # (B * N,)
        if self.training:
            keep = w > 0
            if bool(keep.any()):
                self._update(flat[keep].detach().float(), codes.reshape(-1)[keep])
            q = self.lookup(codes)
        err = (z - q.detach()).pow(2).mean(1).reshape(-1)  # (B * N,)
        commit = (err * w).sum() / w.sum().clamp_min(1.0)
        used = torch.bincount(codes.reshape(-1), minlength=self.k).float()  # (K,)
        p = used / used.sum().clamp_min(1.0)  # (K,)
        perplexity = torch.exp(-(p * torch.log(p + 1e-10)).sum())
        return z + (q - z).detach(), codes, {"commit": commit, "perplexity": perplexity.detach()}


def rot6d(aa: torch.Tensor) -> torch.Tensor:
    """Axis-angle (..., 3) -> first two columns of the rotation matrix (..., 6) (Rodrigues)."""
    theta = torch.sqrt((aa * aa).sum(-1, keepdim=True) + 1e-12)  # (..., 1)
    k = aa / theta  # (..., 3) unit axis
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    c = torch.cos(theta[..., 0])
    s = torch.sin(theta[..., 0])
    v = 1.0 - c
    r00 = c + kx * kx * v
    r10 = kz * s + kx * ky * v
    r20 = -ky * s + kx * kz * v
    r01 = kx * ky * v - kz * s
    r11 = c + ky * ky * v
    r21 = kx * s + ky * kz * v
    return torch.stack([r00, r10, r20, r01, r11, r21], dim=-1)  # (..., 6)


class VQTokenizer(nn.Module):
    """Encoder + EMA VQ + decoder over named input streams.

    ``streams`` maps a stream name to its flattened feature size; ``kinds`` says per stream
    whether it is ``"rot"`` (axis-angle (..., J, 3), converted to 6D) or ``"pos"`` (raw).
    Each stream is one decoder head. Normalisation: ``(x - mean) / std`` per feature.
    """

    def __init__(self, streams: dict[str, tuple[str, tuple[int, ...]]], cfg: TokenizerConfig):
        super().__init__()
        self.streams = streams
        dims = {k: _feat_dim(kind, shape) for k, (kind, shape) in streams.items()}
        self.dims = dims
        cin = sum(dims.values())
        self.register_buffer("mean", torch.zeros(cin))
        self.register_buffer("std", torch.ones(cin))
        self.encoder = Encoder(
            cin, cfg.base, list(cfg.mults), list(cfg.down), cfg.res_blocks, cfg.code_dim
        )
        self.vq = EMAQuantizer(cfg.codebook, cfg.code_dim, cfg.ema_decay, cfg.dead_threshold)
        self.decoder = Decoder(
            dims, cfg.base, list(cfg.mults), list(cfg.down), cfg.res_blocks, cfg.code_dim
        )
        self.down = cfg.downsampling

    def features(self, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Raw streams (B, T, ...) -> normalised features (B, C, T)."""
        parts = []
        for k, (kind, _shape) in self.streams.items():
            x = inputs[k]
            if kind == "rot":
                x = rot6d(x)  # (B, T, J, 6)
            parts.append(x.reshape(x.shape[0], x.shape[1], -1))  # (B, T, C_k)
        f = torch.cat(parts, dim=-1)  # (B, T, C)
        f = (f - self.mean) / self.std
        return f.permute(0, 2, 1)  # (B, C, T)

    def split(self, out: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Decoder heads (B, C_k, T) normalised -> per stream (B, T, C_k) normalised."""
        return {k: v.permute(0, 2, 1) for k, v in out.items()}

    def denorm(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Normalised head output (B, T, C_k) -> raw (B, T, *shape) (rot streams stay 6D)."""
        off = 0
        for k in self.streams:
            if k == name:
                break
            off += self.dims[k]
        d = self.dims[name]
        y = x * self.std[off : off + d] + self.mean[off : off + d]  # (B, T, C_k)
        kind, shape = self.streams[name]
        if kind == "rot":
            return y.reshape(y.shape[0], y.shape[1], shape[0], 6)
        return y.reshape((y.shape[0], y.shape[1]) + tuple(shape))

    def encode(self, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Raw streams -> codes (B, T/down) int64."""
        return self.vq.codes(self.encoder(self.features(inputs)))

    def decode_norm(self, codes: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.split(self.decoder(self.vq.lookup(codes)))  # (B, T, C_k) per stream

    def forward(self, inputs: dict[str, torch.Tensor], mask: torch.Tensor | None = None):
        """Raw streams, frame mask (B, T) -> features (B, T, C), decoded streams (B, T, C_k)
        normalised, codes (B, N), VQ losses, encoder output (B, D, N)."""
        f = self.features(inputs)  # (B, C, T)
        z = self.encoder(f)  # (B, D, N)
        tok_w = None
        if mask is not None:
            tok_w = mask.reshape(mask.shape[0], -1, self.down).amax(-1)  # (B, N) valid tokens
        q, codes, vq = self.vq(z, tok_w)  # (B, D, N), (B, N)
        out = self.split(self.decoder(q))  # (B, T, C_k) per stream
        return f.permute(0, 2, 1), out, codes, vq, z


def _feat_dim(kind: str, shape: tuple[int, ...]) -> int:
    n = 1
    for s in shape:
        n *= s
    return n // 3 * 6 if kind == "rot" else n


class BoneRegressor(nn.Module):
    """Bone Length Regressor: masked mean of the quantized latent -> 20 bone lengths (m)."""

    def __init__(self, code_dim: int, hidden: int = 256):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(code_dim, hidden), nn.SiLU(), nn.Linear(hidden, 20))
        self.register_buffer("scale", torch.ones(20))

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        h = q.mean(dim=2)  # (B, D)
        out = F.softplus(self.mlp(h)) * self.scale  # (B, 20)
        root = torch.ones(20, device=q.device)  # (20,)
        root[WITHERS] = 0.0
        return out * root


def body_tokenizer(cfg: TokenizerConfig) -> VQTokenizer:
    """SMPL body (``ipmg.system.body_features``): local rotations of joints 1..23
    (axis-angle), joints 1..23 relative to the pelvis, and the pelvis trajectory channel
    ``root`` (step x, step y, height) — three decoder heads."""
    return VQTokenizer(
        {"rot": ("rot", (23, 3)), "pos": ("pos", (23, 3)), "root": ("pos", (3,))}, cfg
    )


def hand_tokenizer(cfg: HandConfig) -> VQTokenizer:
    """MANO hand (``ipmg.system.hand_features``): 15 finger rotations and keypoints 1..20
    relative to the wrist; one hand at a time (shared by left and right), or both hands in
    one stream when ``hand.both`` (the 525-token layout)."""
    k = 2 if cfg.both else 1
    return VQTokenizer({"rot": ("rot", (15 * k, 3)), "pos": ("pos", (20 * k, 3))}, cfg)


def transl_tokenizer(cfg: TokenizerConfig) -> VQTokenizer:
    """Pet-human relative translation (T, 2)."""
    return VQTokenizer({"transl": ("pos", (2,))}, cfg)


class PetVAE(VQTokenizer):
    """The dog-motion tokenizer: (T, 20, 3) pose -> codes, with the Bone Length Regressor.

    Input and output are always the pet pose of the canonical frame (relative to the withers
    ground point). With ``petvae.frame = "dog"`` the encoder first turns each frame into the
    dog's own heading (:func:`pet_to_dog_frame`) and adds the heading as a (cos, sin) stream;
    the decoder predicts both and composes them back (:func:`pet_from_dog_frame`), so a code
    means a posture whatever way the dog faces, and the exported graphs keep their interface."""

    def __init__(self, cfg: PetVAEConfig):
        streams: dict[str, tuple[str, tuple[int, ...]]] = {"pet": ("pos", (20, 3))}
        if cfg.frame == "dog":
            streams["heading"] = ("pos", (2,))
        super().__init__(streams, cfg)
        self.frame = cfg.frame
        self.size_norm = bool(cfg.size_norm)
        self.bones = BoneRegressor(cfg.code_dim)
        #: size_norm: the mean dog size of the training windows (sum of 19 bone lengths, m)
        self.register_buffer("ref_size", torch.ones(()))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # type: ignore[no-untyped-def]
        # checkpoints from before `size_norm` have no ref_size (their PetVAE never uses it)
        state_dict.setdefault(prefix + "ref_size", torch.ones(()))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def window_scale(self, pet: torch.Tensor) -> torch.Tensor:
        """(B, T, 20, 3) pet pose -> (B,) factor ``ref_size / size`` that brings each window's
        dog to the reference size (1 without ``size_norm``). ``size`` = mean over the frames
        that are not padding of the sum of the keypoint-to-parent distances."""
        if not self.size_norm:
            return torch.ones(pet.shape[0], device=pet.device, dtype=pet.dtype)
        per_frame = dog_bone_lengths(pet).sum(-1)  # (B, T)
        valid = (per_frame > 1e-4).to(pet.dtype)  # (B, T); padding frames are all-zero poses
        size = (per_frame * valid).sum(-1) / valid.sum(-1).clamp_min(1.0)  # (B,)
        return self.ref_size / size.clamp_min(1e-3)

    def features(self, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
        pet = inputs["pet"]
        if self.size_norm:
            pet = pet * self.window_scale(pet)[:, None, None, None]  # (B, T, 20, 3) at ref_size
        if self.frame == "dog":
            local, heading = pet_to_dog_frame(pet)  # (B, T, 20, 3), (B, T, 2)
            return super().features({"pet": local, "heading": heading})
        return super().features({"pet": pet})

    def compose(self, out: dict[str, torch.Tensor]) -> torch.Tensor:
        """Normalised decoder heads -> canonical pet pose (B, T, 20, 3) m."""
        pet = self.denorm("pet", out["pet"])  # (B, T, 20, 3)
        if self.frame == "dog":
            pet = pet_from_dog_frame(pet, self.denorm("heading", out["heading"]))  # (B, T, 20, 3)
        return pet

    def decode(self, codes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """codes (B, N) -> pet pose (B, T, 20, 3) m and bone lengths (B, 20) m (with
        ``size_norm``: of a dog of the reference size ``ref_size``; see :meth:`rescale`)."""
        q = self.vq.lookup(codes)  # (B, D, N)
        return self.compose(self.split(self.decoder(q))), self.bones(q)

    @torch.no_grad()
    def reconstruct(
        self, pet: torch.Tensor, size: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Pet pose (B, T, 20, 3) through its codes -> the reconstructed pose and bone lengths
        (B, 20) of a dog of ``size`` (B,) m (sum of its bone lengths; see :meth:`rescale`)."""
        rec, bones = self.decode(self.encode({"pet": pet}))  # (B, T, 20, 3), (B, 20)
        return self.rescale(rec, size), self.rescale(bones[:, None, :, None], size)[:, 0, :, 0]

    def rescale(self, pet: torch.Tensor, size: torch.Tensor | None) -> torch.Tensor:
        """Decoded pose (B, T, 20, 3) -> the pose of a dog of ``size`` (B,) m (sum of its 19
        bone lengths); unchanged without ``size_norm`` or without a size."""
        if not self.size_norm or size is None:
            return pet
        return pet * (size / self.ref_size)[:, None, None, None]  # (B, T, 20, 3)


#: AnimalPose index of the tail base (the heading is TailBase -> Withers on the floor)
TAIL = 6


def pet_to_dog_frame(pet: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Canonical pet pose (..., 20, 3) -> the pose rotated about z into the dog's heading
    (..., 20, 3) and the heading (cos, sin) (..., 2). No trigonometry (exports to any opset);
    an all-zero (padding) frame gives zeros."""
    v = pet[..., WITHERS, :2] - pet[..., TAIL, :2]  # (..., 2)
    h = v * torch.rsqrt((v * v).sum(-1, keepdim=True) + 1e-8)  # (..., 2) unit heading
    c, s = h[..., 0:1], h[..., 1:2]  # (..., 1) broadcast over the 20 keypoints
    x, y, z = pet[..., 0], pet[..., 1], pet[..., 2]  # (..., 20)
    return torch.stack([c * x + s * y, -s * x + c * y, z], -1), h  # (..., 20, 3), (..., 2)


def pet_from_dog_frame(local: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`pet_to_dog_frame`: (..., 20, 3), (..., 2) (any length) -> (..., 20, 3)."""
    h = heading * torch.rsqrt((heading * heading).sum(-1, keepdim=True) + 1e-8)  # (..., 2)
    c, s = h[..., 0:1], h[..., 1:2]  # (..., 1)
    x, y, z = local[..., 0], local[..., 1], local[..., 2]  # (..., 20)
    return torch.stack([c * x - s * y, s * x + c * y, z], -1)  # (..., 20, 3)


def dog_bone_lengths(kp: torch.Tensor) -> torch.Tensor:
    """(..., 20, 3) -> (..., 20) keypoint-to-parent distances (0 for the withers)."""
    par = [p if p >= 0 else i for i, p in enumerate(DOG_PARENTS)]
    d = kp - kp[..., par, :]  # (..., 20, 3)
    dist = torch.sqrt((d * d).sum(-1) + 1e-12)  # (..., 20)
    return dist * (torch.arange(20, device=kp.device) != WITHERS)  # (..., 20), 0 at the withers
