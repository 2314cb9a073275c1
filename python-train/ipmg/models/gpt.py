"""The IPMG GPT: a prefix-LM over human tokens with audio cross-attention (§5.3, Appendix A).

Token layout of one window with N tokens per stream (N = T / downsampling), the default
375-token layout:

``[hand_L x N] [hand_R x N] [body x N] [BOS] [transl_0 pet_0 transl_1 pet_1 ... transl_{N-1} pet_{N-1}]``

The 525-token layout (``layout = "525"``): ``[hands x 150] [body x 150] [BOS]
[transl_0 pet_0 pet_1 transl_1 pet_2 pet_3 ...]`` (75 translation, 150 pet tokens; see
:func:`vocab_layout`). Body-only / hand-only ablations drop the missing streams from the prefix. One global
vocabulary: hand codes at ``offset.hand``, body at ``offset.body``, translation at
``offset.transl``, pet at ``offset.pet``, then ``BOS``. The prefix (human tokens, length P)
attends bidirectionally within itself; every later token attends to the whole prefix and
causally to what follows it (coarse-to-fine: the translation of a step comes before its
pose). Mask rule for query position i and key position j: ``j <= i or (i < P and j < P)``.
Two heads: ``logits_transl`` predicts the translation code that follows BOS or a pet token,
``logits_pet`` predicts the pet code that follows a translation token. Loss CE(pet) +
CE(transl). Cross-attention to the projected audio in every block.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def vocab_layout(cfg: dict) -> dict:
    """Offsets, sizes and the token layout for a config (written to the manifest).

    Streams may have different token counts (the 525-token layout: hands and body at 2x,
    translation at 4x, pet at 2x): the generated part is ``pet_per_transl`` = r pet tokens
    after each translation token, ``transl_t pet_{rt} .. pet_{rt+r-1}``; r = 1 is the
    375-token layout ``transl_t pet_t``."""
    from ..config import tokens_per_window

    vh, vb = cfg["hand"]["codebook"], cfg["body"]["codebook"]
    vt, vp = cfg["transl"]["codebook"], cfg["petvae"]["codebook"]
    off = {"hand": 0, "body": vh, "transl": vh + vb, "pet": vh + vb + vt}
    bos = vh + vb + vt + vp
    n_h, n_b = tokens_per_window(cfg, "hand"), tokens_per_window(cfg, "body")
    n_t, n_p = tokens_per_window(cfg, "transl"), tokens_per_window(cfg, "petvae")
    hands = ["hands"] if cfg["hand"].get("both", False) else ["hand_left", "hand_right"]
    ab = cfg["ablation"]
    if ab["body_only"]:
        prefix = ["body"]
    elif ab["hand_only"]:
        prefix = hands
    else:
        prefix = hands + ["body"]
    counts = {s: (n_b if s == "body" else n_h) for s in prefix}
    p = sum(counts.values())
    r = n_p // n_t
    return {
        "tokens_per_stream": n_p,
        "stream_tokens": {**counts, "transl": n_t, "pet": n_p},
        "pet_per_transl": r,
        "prefix_streams": prefix,
        "prefix_len": p,
        "generated": ["transl"] + ["pet"] * r,
        "seq_len": p + 1 + n_t + n_p,
        "offsets": off,
        "sizes": {"hand": vh, "body": vb, "transl": vt, "pet": vp},
        "bos": bos,
        "vocab": bos + 1,
    }


def generated_positions(layout: dict) -> tuple[list[int], list[int]]:
    """Sequence positions of ``transl_t`` (t < n_transl) and ``pet_j`` (j < n_pet); the logits
    predicting a token are those of the position before it."""
    p, r = layout["prefix_len"], layout["pet_per_transl"]
    n_t = layout["stream_tokens"]["transl"]
    pt = [p + 1 + t * (1 + r) for t in range(n_t)]
    pp = [pt[j // r] + 1 + j % r for j in range(n_t * r)]
    return pt, pp


class SelfAttention(nn.Module):
    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.h, self.dh = heads, width // heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, past_k, past_v, bias):
        b, s, _ = x.shape
        q, k, v = self.qkv(x).reshape(b, s, 3, self.h, self.dh).permute(2, 0, 3, 1, 4)
        k = torch.cat([past_k, k], dim=2)
        v = torch.cat([past_v, v], dim=2)
        att = (q @ k.transpose(-1, -2)) * (1.0 / math.sqrt(self.dh)) + bias
        att = self.drop(torch.softmax(att, dim=-1))
        y = (att @ v).transpose(1, 2).reshape(b, s, -1)
        return self.proj(y), k, v


class CrossAttention(nn.Module):
    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.h, self.dh = heads, width // heads
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(width, 2 * width)
        self.proj = nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)

    def memory(self, audio):
        b, a, _ = audio.shape
        k, v = self.kv(audio).reshape(b, a, 2, self.h, self.dh).permute(2, 0, 3, 1, 4)
        return k, v

    def forward(self, x, k, v):
        b, s, _ = x.shape
        q = self.q(x).reshape(b, s, self.h, self.dh).transpose(1, 2)
        att = torch.softmax((q @ k.transpose(-1, -2)) * (1.0 / math.sqrt(self.dh)), dim=-1)
        y = (self.drop(att) @ v).transpose(1, 2).reshape(b, s, -1)
        return self.proj(y)


class Block(nn.Module):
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
        h, k, v = self.attn(self.ln1(x), past_k, past_v, bias)
        x = x + self.drop(h)
        if self.cross is not None:
            x = x + self.drop(self.cross(self.ln2(x), ck, cv))
        x = x + self.mlp(self.ln3(x))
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
        x = self.linear((feats - self.mean) / self.std)
        if self.pool > 1:
            x = F.avg_pool1d(x.transpose(1, 2), self.pool, self.pool).transpose(1, 2)
        return x + self.pos[: x.shape[1]]


class IPMG(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        g = cfg["gpt"]
        self.layout = vocab_layout(cfg)
        self.use_audio = not cfg["ablation"]["no_audio"]
        self.width, self.heads, self.nl = g["width"], g["heads"], g["layers"]
        self.dh = self.width // self.heads
        self.prefix_len = self.layout["prefix_len"]
        self.tok = nn.Embedding(self.layout["vocab"], self.width)
        self.pos = nn.Parameter(torch.zeros(self.layout["seq_len"], self.width))
        nn.init.normal_(self.pos, std=0.02)
        self.blocks = nn.ModuleList(
            [
                Block(self.width, self.heads, g["ffn"], g["dropout"], self.use_audio)
                for _ in range(self.nl)
            ]
        )
        self.ln = nn.LayerNorm(self.width)
        self.head_transl = nn.Linear(self.width, self.layout["sizes"]["transl"])
        self.head_pet = nn.Linear(self.width, self.layout["sizes"]["pet"])
        self.drop = nn.Dropout(g["dropout"])
        if self.use_audio:
            from ..features import audio_frames

            a = cfg["audio"]
            max_len = audio_frames(cfg) // a["pool"] + 16
            self.audio = AudioProjection(a["feature_dim"], self.width, a["pool"], max_len)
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
        """Audio memory (B, A, W) -> cross keys/values (L, B, H, A, dh) each."""
        ks, vs = [], []
        for blk in self.blocks:
            k, v = blk.cross.memory(audio_mem)
            ks.append(k)
            vs.append(v)
        return torch.stack(ks), torch.stack(vs)

    def empty_past(self, batch: int, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(self.nl, batch, self.heads, 0, self.dh, device=device)
        return z, z.clone()

    def mask_bias(
        self, past_len: int | torch.Tensor, s: int | torch.Tensor, device
    ) -> torch.Tensor:
        """(S, past+S) additive mask for new positions past..past+S-1."""
        qp = torch.arange(s, device=device) + past_len
        kp = torch.arange(s + past_len, device=device)
        p = self.prefix_len
        ok = (kp[None, :] <= qp[:, None]) | ((qp[:, None] < p) & (kp[None, :] < p))
        return torch.where(
            ok, torch.zeros((), device=device), torch.full((), float("-inf"), device=device)
        )

    def step(self, tokens, past_k, past_v, cross_k=None, cross_v=None):
        """tokens (B, S) global ids; past (L, B, H, Tp, dh) -> logits_transl (B, S, Vt),
        logits_pet (B, S, Vp), present_k, present_v (L, B, H, Tp + S, dh)."""
        s = tokens.shape[1]
        past_len = past_k.shape[3]
        x = self.tok(tokens) + self.pos[past_len : past_len + s]
        x = self.drop(x)
        bias = self.mask_bias(past_len, s, tokens.device)
        ks, vs = [], []
        for i, blk in enumerate(self.blocks):
            ck = cross_k[i] if cross_k is not None else None
            cv = cross_v[i] if cross_v is not None else None
            x, k, v = blk(x, past_k[i], past_v[i], bias, ck, cv)
            ks.append(k)
            vs.append(v)
        x = self.ln(x)
        return self.head_transl(x), self.head_pet(x), torch.stack(ks), torch.stack(vs)

    def forward(self, tokens: torch.Tensor, audio_feats: torch.Tensor | None = None):
        """Full-sequence forward for training: tokens (B, L), audio features (B, M, F)."""
        past_k, past_v = self.empty_past(tokens.shape[0], tokens.device)
        ck = cv = None
        if self.use_audio:
            ck, cv = self.cross_memory(self.audio(audio_feats))
        lt, lp, _, _ = self.step(tokens, past_k, past_v, ck, cv)
        return lt, lp

    # --- sequence assembly -------------------------------------------------------------
    def prefix_tokens(self, codes: dict[str, torch.Tensor]) -> torch.Tensor:
        """Codes per stream (B, N) local ids -> prefix + BOS (B, P + 1) global ids."""
        off = self.layout["offsets"]
        parts = []
        for name in self.layout["prefix_streams"]:
            kind = "hand" if name.startswith("hand") else "body"
            parts.append(codes[name] + off[kind])
        b = parts[0].shape[0]
        parts.append(
            torch.full((b, 1), self.layout["bos"], dtype=torch.long, device=parts[0].device)
        )
        return torch.cat(parts, dim=1)

    def full_tokens(self, codes: dict[str, torch.Tensor]) -> torch.Tensor:
        """Training sequence (B, seq_len) from prefix codes and ``transl``/``pet`` codes."""
        off = self.layout["offsets"]
        r = self.layout["pet_per_transl"]
        pre = self.prefix_tokens(codes)
        t = codes["transl"] + off["transl"]
        p = (codes["pet"] + off["pet"]).reshape(t.shape[0], t.shape[1], r)
        gen = torch.cat([t[:, :, None], p], dim=2).reshape(t.shape[0], -1)
        return torch.cat([pre, gen], dim=1)

    def loss(self, codes: dict[str, torch.Tensor], audio_feats, token_mask: torch.Tensor):
        """CE(pet) + CE(transl) over valid tokens; returns (loss, metrics). ``token_mask``
        (B, n_pet) marks valid pet tokens; ``codes["token_mask_transl"]`` (B, n_transl) the valid
        translation tokens (default: ``token_mask``, the layouts with equal counts)."""
        tokens = self.full_tokens(codes)
        lt, lp = self(tokens, audio_feats)
        pt, pp = generated_positions(self.layout)
        it = torch.as_tensor(pt, device=tokens.device) - 1
        ip = torch.as_tensor(pp, device=tokens.device) - 1
        w_p = token_mask.float()
        w_t = codes.get("token_mask_transl", token_mask).float()
        ce_t = F.cross_entropy(
            lt[:, it].reshape(-1, lt.shape[-1]), codes["transl"].reshape(-1), reduction="none"
        )
        ce_p = F.cross_entropy(
            lp[:, ip].reshape(-1, lp.shape[-1]), codes["pet"].reshape(-1), reduction="none"
        )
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
        off = self.layout["offsets"]
        order = self.layout["generated"]
        total = self.layout["stream_tokens"]["transl"] * len(order)
        pre = self.prefix_tokens(codes)
        b = pre.shape[0]
        past_k, past_v = self.empty_past(b, pre.device)
        ck = cv = None
        if self.use_audio:
            ck, cv = self.cross_memory(self.audio(audio_feats))
        lt, lp, past_k, past_v = self.step(pre, past_k, past_v, ck, cv)
        out_t, out_p = [], []
        logits = lt[:, -1]
        for i in range(total):
            c = sample_logits(logits, top_k, temperature, generator)
            is_t = order[i % len(order)] == "transl"
            (out_t if is_t else out_p).append(c)
            tok = (c + (off["transl"] if is_t else off["pet"]))[:, None]
            if i == total - 1:
                break
            lt, lp, past_k, past_v = self.step(tok, past_k, past_v, ck, cv)
            nxt = order[(i + 1) % len(order)]
            logits = lt[:, -1] if nxt == "transl" else lp[:, -1]
        return torch.stack(out_t, 1), torch.stack(out_p, 1)


def sample_logits(
    logits: torch.Tensor, top_k: int, temperature: float, generator=None
) -> torch.Tensor:
    """Top-k / temperature sampling of (B, V) logits; top_k 1 = argmax."""
    if top_k == 1 or temperature <= 0:
        return logits.argmax(-1)
    k = min(top_k, logits.shape[-1])
    v, idx = torch.topk(logits / temperature, k, dim=-1)
    probs = torch.softmax(v, dim=-1)
    pick = torch.multinomial(probs, 1, generator=generator)
    return idx.gather(-1, pick)[:, 0]
