"""The IPMG GPT: a prefix-LM over human tokens with audio cross-attention (§5.3, Appendix A).

Token layout of one window with N tokens per stream (N = T / downsampling), the default
375-token layout:

``[hand_L x N] [hand_R x N] [body x N] [BOS] [transl_0 pet_0 transl_1 pet_1 ... transl_{N-1} pet_{N-1}]``

The 525-token layout (``layout = "525"``): ``[hands x 150] [body x 150] [BOS]
[transl_0 pet_0 pet_1 transl_1 pet_2 pet_3 ...]`` (75 translation, 150 pet tokens; see
:class:`ipmg.config.TokenLayout`, the one place these numbers are computed). Body-only /
hand-only ablations drop the missing streams from the prefix. One global vocabulary: hand
codes at ``offsets["hand"]``, body at ``offsets["body"]``, translation at
``offsets["transl"]``, pet at ``offsets["pet"]``, then ``BOS``. The prefix (human tokens, length P)
attends bidirectionally within itself; every later token attends to the whole prefix and
causally to what follows it (coarse-to-fine: the translation of a step comes before its
pose). Mask rule for query position i and key position j: ``j <= i or (i < P and j < P)``.
Two heads: ``logits_transl`` predicts the translation code that follows BOS or a pet token,
``logits_pet`` predicts the pet code that follows a translation token. Loss CE(pet) +
CE(transl). Cross-attention to the projected audio in every block.

Shape comments: B batch, S new positions, Tp cached positions, T = Tp + S, L layers (or the
sequence length), H heads, dh head width, C model width, A audio memory length, M audio
feature frames, F feature size, P prefix length, Nt / Np translation / pet tokens, V* logits.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ..config import ModelConfig, TokenLayout


def vocab_layout(cfg: dict) -> TokenLayout:
    """The token layout of a resolved config (:class:`ipmg.config.TokenLayout`; written to the
    manifest). Streams may have different token counts (the 525-token layout: hands and body
    at 2x, translation at 4x, pet at 2x): the generated part is ``pet_per_transl`` = r pet
    tokens after each translation token, ``transl_t pet_{rt} .. pet_{rt+r-1}``; r = 1 is the
    375-token layout ``transl_t pet_t``."""
    return ModelConfig.from_dict(cfg).layout


def generated_positions(layout: TokenLayout) -> tuple[list[int], list[int]]:
    """Sequence positions of ``transl_t`` and ``pet_j`` (:meth:`TokenLayout.generated_positions`)."""
    return layout.generated_positions()


class SelfAttention(nn.Module):
    """Multi-head self-attention over new positions and the KV cache of the earlier ones."""

    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.h, self.dh = heads, width // heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, past_k, past_v, bias):
        """x (B, S, C), past (B, H, Tp, dh), bias (S, Tp + S) -> (B, S, C), present k, v."""
        b, s, _ = x.shape
        qkv = self.qkv(x).reshape(b, s, 3, self.h, self.dh)  # (B, S, 3, H, dh)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)  # (B, H, S, dh) each
        k = torch.cat([past_k, k], dim=2)  # (B, H, T, dh), T = Tp + S
        v = torch.cat([past_v, v], dim=2)  # (B, H, T, dh)
        att = (q @ k.transpose(-1, -2)) * (1.0 / math.sqrt(self.dh)) + bias  # (B, H, S, T)
        att = self.drop(torch.softmax(att, dim=-1))  # (B, H, S, T)
        y = (att @ v).transpose(1, 2).reshape(b, s, -1)  # (B, S, C)
        return self.proj(y), k, v


class CrossAttention(nn.Module):
    """Multi-head attention from the token positions to the audio memory."""

    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.h, self.dh = heads, width // heads
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(width, 2 * width)
        self.proj = nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)

    def memory(self, audio):
        """Audio memory (B, A, C) -> keys, values (B, H, A, dh) each."""
        b, a, _ = audio.shape
        kv = self.kv(audio).reshape(b, a, 2, self.h, self.dh)  # (B, A, 2, H, dh)
        k, v = kv.permute(2, 0, 3, 1, 4)  # (B, H, A, dh) each
        return k, v

    def forward(self, x, k, v):
        b, s, _ = x.shape
        q = self.q(x).reshape(b, s, self.h, self.dh).transpose(1, 2)  # (B, H, S, dh)
        att = (q @ k.transpose(-1, -2)) * (1.0 / math.sqrt(self.dh))  # (B, H, S, A)
        att = torch.softmax(att, dim=-1)  # (B, H, S, A)
        y = (self.drop(att) @ v).transpose(1, 2).reshape(b, s, -1)  # (B, S, C)
        return self.proj(y)


class Block(nn.Module):
    """Pre-norm transformer block: self-attention, audio cross-attention (unless the
    no-audio ablation), MLP."""

    def __init__(self, width: int, heads: int, ffn: int, dropout: float, cross: bool):
        super().__init__()
        self.ln1 = nn.LayerNorm(width)
        self.attn = SelfAttention(width, heads, dropout)
        self.cross = CrossAttention(width, heads, dropout) if cross else None
        self.ln2 = nn.LayerNorm(width) if cross else None
        self.ln3 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(
            nn.Linear(width, ffn), nn.GELU(), nn.Linear(ffn, width), nn.Dropout(dropout)
        )
        self.drop = nn.Dropout(dropout)

    def forward(self, x, past_k, past_v, bias, ck, cv):
        h, k, v = self.attn(self.ln1(x), past_k, past_v, bias)  # (B, S, C), (B, H, T, dh) x 2
        x = x + self.drop(h)  # (B, S, C)
        if self.cross is not None:
            x = x + self.drop(self.cross(self.ln2(x), ck, cv))  # (B, S, C)
        x = x + self.mlp(self.ln3(x))  # (B, S, C)
        return x, k, v


class AudioProjection(nn.Module):
    """Log-mel (or MERT) features (B, M, F) -> audio memory (B, M // pool, width).

    Normalise per feature with the training statistics, a linear layer, average pooling over
    ``pool`` frames (floor), plus a learned position embedding."""

    def __init__(self, feature_dim: int, width: int, pool: int, max_len: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(feature_dim))
        self.register_buffer("std", torch.ones(feature_dim))
        self.linear = nn.Linear(feature_dim, width)
        self.pool = pool
        self.pos = nn.Parameter(torch.zeros(max_len, width))
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        x = self.linear((feats - self.mean) / self.std)  # (B, M, C)
        if self.pool > 1:
            x = F.avg_pool1d(x.transpose(1, 2), self.pool, self.pool)  # (B, C, A), A = M // pool
            x = x.transpose(1, 2)  # (B, A, C)
        return x + self.pos[: x.shape[1]]  # (B, A, C)


class IPMG(nn.Module):
    """The GPT of :class:`ipmg.config.ModelConfig`: ``config.gpt`` (sizes), ``config.layout``
    (sequence and vocabulary), ``config.audio`` (the audio projection, unless
    ``ablation.no_audio``)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        g = config.gpt
        self.config = config
        self.layout = config.layout
        self.use_audio = config.use_audio
        self.width, self.heads, self.nl = g.width, g.heads, g.layers
        self.dh = g.head_dim
        self.prefix_len = self.layout.prefix_len
        self.tok = nn.Embedding(self.layout.vocab, self.width)
        self.pos = nn.Parameter(torch.zeros(self.layout.seq_len, self.width))
        nn.init.normal_(self.pos, std=0.02)
        self.blocks = nn.ModuleList(
            [
                Block(self.width, self.heads, g.ffn, g.dropout, self.use_audio)
                for _ in range(self.nl)
            ]
        )
        self.ln = nn.LayerNorm(self.width)
        self.head_transl = nn.Linear(self.width, self.layout.sizes["transl"])
        self.head_pet = nn.Linear(self.width, self.layout.sizes["pet"])
        self.drop = nn.Dropout(g.dropout)
        if self.use_audio:
            a = config.audio
            max_len = config.audio_frames // a.pool + 16
            self.audio = AudioProjection(a.feature_dim, self.width, a.pool, max_len)
        else:
            self.audio = None
        self.apply(self._init)

    @staticmethod
    def _init(m):
        if isinstance(m, (nn.Linear, nn.Embedding)):
            nn.init.normal_(m.weight, std=0.02)
            if isinstance(m, nn.Linear) and m.bias is not None:
                nn.init.zeros_(m.bias)

    def cross_memory(self, audio_mem: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Audio memory (B, A, C) -> cross keys/values (L, B, H, A, dh) each."""
        ks, vs = [], []
        for blk in self.blocks:
            k, v = blk.cross.memory(audio_mem)  # (B, H, A, dh) each
            ks.append(k)
            vs.append(v)
        return torch.stack(ks), torch.stack(vs)

    def empty_past(self, batch: int, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(self.nl, batch, self.heads, 0, self.dh, device=device)  # (L, B, H, 0, dh)
        return z, z.clone()

    def mask_bias(
        self, past_len: int | torch.Tensor, s: int | torch.Tensor, device
    ) -> torch.Tensor:
        """(S, past+S) additive mask for new positions past..past+S-1."""
        qp = torch.arange(s, device=device) + past_len  # (S,) query positions
        kp = torch.arange(s + past_len, device=device)  # (T,) key positions
        p = self.prefix_len
        ok = (kp[None, :] <= qp[:, None]) | ((qp[:, None] < p) & (kp[None, :] < p))  # (S, T)
        return torch.where(
            ok, torch.zeros((), device=device), torch.full((), float("-inf"), device=device)
        )

    def step(self, tokens, past_k, past_v, cross_k=None, cross_v=None):
        """tokens (B, S) global ids; past (L, B, H, Tp, dh) -> logits_transl (B, S, Vt),
        logits_pet (B, S, Vp), present_k, present_v (L, B, H, Tp + S, dh)."""
        s = tokens.shape[1]
        past_len = past_k.shape[3]
        x = self.tok(tokens) + self.pos[past_len : past_len + s]  # (B, S, C)
        x = self.drop(x)
        bias = self.mask_bias(past_len, s, tokens.device)  # (S, T)
        ks, vs = [], []
        for i, blk in enumerate(self.blocks):
            ck = cross_k[i] if cross_k is not None else None  # (B, H, A, dh)
            cv = cross_v[i] if cross_v is not None else None
            x, k, v = blk(x, past_k[i], past_v[i], bias, ck, cv)  # (B, S, C), (B, H, T, dh) x 2
            ks.append(k)
            vs.append(v)
        x = self.ln(x)  # (B, S, C)
        return self.head_transl(x), self.head_pet(x), torch.stack(ks), torch.stack(vs)

    def forward(self, tokens: torch.Tensor, audio_feats: torch.Tensor | None = None):
        """Full-sequence forward for training: tokens (B, L), audio features (B, M, F)."""
        past_k, past_v = self.empty_past(tokens.shape[0], tokens.device)
        ck = cv = None
        if self.use_audio:
            ck, cv = self.cross_memory(self.audio(audio_feats))  # (L, B, H, A, dh) each
        lt, lp, _, _ = self.step(tokens, past_k, past_v, ck, cv)  # (B, L, Vt), (B, L, Vp)
        return lt, lp

    # --- sequence assembly -------------------------------------------------------------
    def prefix_tokens(self, codes: dict[str, torch.Tensor]) -> torch.Tensor:
        """Codes per stream (B, N) local ids -> prefix + BOS (B, P + 1) global ids."""
        off = self.layout.offsets
        parts = []
        for name in self.layout.prefix_streams:
            kind = "hand" if name.startswith("hand") else "body"
            parts.append(codes[name] + off[kind])  # (B, N_stream)
        b = parts[0].shape[0]
        parts.append(torch.full((b, 1), self.layout.bos, dtype=torch.long, device=parts[0].device))
        return torch.cat(parts, dim=1)  # (B, P + 1)

    def full_tokens(self, codes: dict[str, torch.Tensor]) -> torch.Tensor:
        """Training sequence (B, seq_len) from prefix codes and ``transl``/``pet`` codes."""
        off = self.layout.offsets
        r = self.layout.pet_per_transl
        pre = self.prefix_tokens(codes)  # (B, P + 1)
        t = codes["transl"] + off["transl"]  # (B, Nt)
        p = (codes["pet"] + off["pet"]).reshape(t.shape[0], t.shape[1], r)  # (B, Nt, r)
        gen = torch.cat([t[:, :, None], p], dim=2).reshape(t.shape[0], -1)  # (B, Nt * (1 + r))
        return torch.cat([pre, gen], dim=1)  # (B, seq_len)

    def loss(self, codes: dict[str, torch.Tensor], audio_feats, token_mask: torch.Tensor):
        """CE(pet) + CE(transl) over valid tokens; returns (loss, metrics). ``token_mask``
        (B, n_pet) marks valid pet tokens; ``codes["token_mask_transl"]`` (B, n_transl) the valid
        translation tokens (default: ``token_mask``, the layouts with equal counts)."""
        tokens = self.full_tokens(codes)  # (B, L)
        lt, lp = self(tokens, audio_feats)  # (B, L, Vt), (B, L, Vp)
        pt, pp = self.layout.generated_positions()
        it = torch.as_tensor(pt, device=tokens.device) - 1  # (Nt,) positions predicting transl
        ip = torch.as_tensor(pp, device=tokens.device) - 1  # (Np,) positions predicting pet
        w_p = token_mask.float()  # (B, Np)
        w_t = codes.get("token_mask_transl", token_mask).float()  # (B, Nt)
        lt_t = lt[:, it].reshape(-1, lt.shape[-1])  # (B * Nt, Vt)
        lp_p = lp[:, ip].reshape(-1, lp.shape[-1])  # (B * Np, Vp)
        ce_t = F.cross_entropy(lt_t, codes["transl"].reshape(-1), reduction="none")  # (B * Nt,)
        ce_p = F.cross_entropy(lp_p, codes["pet"].reshape(-1), reduction="none")  # (B * Np,)
        st, sp = w_t.sum().clamp_min(1.0), w_p.sum().clamp_min(1.0)
        l_t = (ce_t * w_t.reshape(-1)).sum() / st
        l_p = (ce_p * w_p.reshape(-1)).sum() / sp
        with torch.no_grad():
            acc_p = ((lp[:, ip].argmax(-1) == codes["pet"]).float() * w_p).sum() / sp
            acc_t = ((lt[:, it].argmax(-1) == codes["transl"]).float() * w_t).sum() / st
        return l_t + l_p, {
            "ce_transl": l_t.detach(),
            "ce_pet": l_p.detach(),
            "acc_pet": acc_p,
            "acc_transl": acc_t,
        }

    @torch.no_grad()
    def sample(
        self,
        codes: dict[str, torch.Tensor],
        audio_feats=None,
        top_k: int = 50,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
    ):
        """KV-cached sampling: returns ``transl`` (B, n_transl) and ``pet`` (B, n_pet) codes
        (local ids), in the layout's order (``generated``, repeated).

        ``top_k = 1`` is greedy decoding (argmax, ties to the lowest id)."""
        off = self.layout.offsets
        order = self.layout.generated
        total = self.layout.n_transl * len(order)
        pre = self.prefix_tokens(codes)  # (B, P + 1)
        b = pre.shape[0]
        past_k, past_v = self.empty_past(b, pre.device)
        ck = cv = None
        if self.use_audio:
            ck, cv = self.cross_memory(self.audio(audio_feats))  # (L, B, H, A, dh) each
        # logits (B, P + 1, V*), past (L, B, H, P + 1, dh)
        lt, lp, past_k, past_v = self.step(pre, past_k, past_v, ck, cv)
        out_t, out_p = [], []
        logits = lt[:, -1]  # (B, Vt)
        for i in range(total):
            c = sample_logits(logits, top_k, temperature, generator)  # (B,)
            is_t = order[i % len(order)] == "transl"
            (out_t if is_t else out_p).append(c)
            tok = (c + (off["transl"] if is_t else off["pet"]))[:, None]  # (B, 1)
            if i == total - 1:
                break
            lt, lp, past_k, past_v = self.step(tok, past_k, past_v, ck, cv)  # (B, 1, V*)
            nxt = order[(i + 1) % len(order)]
            logits = lt[:, -1] if nxt == "transl" else lp[:, -1]
        return torch.stack(out_t, 1), torch.stack(out_p, 1)  # (B, Nt), (B, Np)


def sample_logits(
    logits: torch.Tensor, top_k: int, temperature: float, generator=None
) -> torch.Tensor:
    """Top-k / temperature sampling of (B, V) logits; top_k 1 = argmax."""
    if top_k == 1 or temperature <= 0:
        return logits.argmax(-1)
    k = min(top_k, logits.shape[-1])
    v, idx = torch.topk(logits / temperature, k, dim=-1)  # (B, k)
    probs = torch.softmax(v, dim=-1)  # (B, k)
    pick = torch.multinomial(probs, 1, generator=generator)  # (B, 1)
    return idx.gather(-1, pick)[:, 0]  # (B,)
