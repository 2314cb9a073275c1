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

Positions (``gpt.positions``). ``"absolute"``: a learned embedding per sequence position (the
bundles trained before ``"time"`` existed). ``"time"``: position i carries the centre time t_i
(frames) of the frames its token codes, :meth:`ipmg.config.TokenLayout.position_times`; its
embedding is ``W sin/cos(2 pi t_i / period_k)`` (periods from 2 tokens to 4 windows) plus a
learned embedding of its stream, and every attention logit gets ``-m_h |t_i - t_j|`` (ALiBi with
per-head slopes m_h from 4 /s down to 0.1 /s and 0 for the last head; the same towards the audio
frame times in the cross-attention). A generated token at time t so starts out looking at the
human tokens and the audio of time t, which the learned absolute embeddings had to discover
from a few thousand windows (val next-token accuracy 0.015 after 270 steps, where copying the
previous pet token scores 0.41).

Code embeddings (``gpt.code_embeddings``): the embedding of code k of a vocabulary is
``e_k + P c_k``, c_k its (centred, unit-spread) codebook vector from the tokenizer and P a learned
projection per vocabulary; the output heads are tied to these embeddings
(``logits = h . (e_k + P c_k) + b_k``). Codes of similar poses start with similar embeddings
and logits, so what is learnt for one code carries over to its neighbours.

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

#: the vocabularies in the order of their offsets
KINDS = ("hand", "body", "transl", "pet")

#: frames per second of the windows (``data.window`` frames at 30 fps)
FPS = 30.0

#: the command words of the auxiliary command loss (``gpt.command_aux``): class k + 1 is
#: ``COMMAND_WORDS[k]``, class 0 no command (the words of ``ipet synth``'s trainer; another
#: word in a session's commands counts as none)
COMMAND_WORDS = ("sit", "stay", "shake", "turn around", "down", "jump", "come", "fetch")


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
        """x (B, S, C), past (B, H, Tp, dh), bias (S, Tp + S) or (H, S, Tp + S) -> (B, S, C),
        present k, v."""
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

    def forward(self, x, k, v, bias=None):
        """x (B, S, C), k/v (B, H, A, dh), bias None or (H, S, A) -> (B, S, C)."""
        b, s, _ = x.shape
        q = self.q(x).reshape(b, s, self.h, self.dh).transpose(1, 2)  # (B, H, S, dh)
        att = (q @ k.transpose(-1, -2)) * (1.0 / math.sqrt(self.dh))  # (B, H, S, A)
        if bias is not None:
            att = att + bias  # (B, H, S, A)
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

    def forward(self, x, past_k, past_v, bias, ck, cv, cbias=None):
        h, k, v = self.attn(self.ln1(x), past_k, past_v, bias)  # (B, S, C), (B, H, T, dh) x 2
        x = x + self.drop(h)  # (B, S, C)
        if self.cross is not None:
            x = x + self.drop(self.cross(self.ln2(x), ck, cv, cbias))  # (B, S, C)
        x = x + self.mlp(self.ln3(x))  # (B, S, C)
        return x, k, v


class TemporalBlock(nn.Module):
    """Residual temporal convolution over a (B, C, M) sequence: ``x + W2 gelu(W1 * x)`` with
    kernel 5, 'same' padding; W2 starts at zero (the block starts as the identity)."""

    def __init__(self, width: int, kernel: int = 5):
        super().__init__()
        self.c1 = nn.Conv1d(width, width, kernel, padding=kernel // 2)
        self.c2 = nn.Conv1d(width, width, kernel, padding=kernel // 2)
        nn.init.zeros_(self.c2.weight)
        nn.init.zeros_(self.c2.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.c2(F.gelu(self.c1(x)))  # (B, C, M)


class AudioProjection(nn.Module):
    """Log-mel (or MERT) features (B, M, F) -> audio memory (B, M // pool, width).

    Normalise per feature with the training statistics, a linear layer, average pooling over
    ``pool`` frames (floor), plus a learned position embedding. ``encoder = "conv"`` adds two
    residual temporal blocks (kernel 5) at the feature rate before the pooling and one after
    it: at 75 Hz and pool 4 a receptive field of 2 x 2 x 4 + 4 x 4 = 32 feature frames
    (0.43 s), about one spoken command word."""

    def __init__(
        self, feature_dim: int, width: int, pool: int, max_len: int, encoder: str = "linear"
    ):
        super().__init__()
        self.register_buffer("mean", torch.zeros(feature_dim))
        self.register_buffer("std", torch.ones(feature_dim))
        self.linear = nn.Linear(feature_dim, width)
        self.pool = pool
        self.pos = nn.Parameter(torch.zeros(max_len, width))
        nn.init.normal_(self.pos, std=0.02)
        self.temporal = None
        self.temporal_post = None
        if encoder == "conv":
            self.temporal = nn.Sequential(TemporalBlock(width), TemporalBlock(width))
            self.temporal_post = TemporalBlock(width)

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        x = self.linear((feats - self.mean) / self.std)  # (B, M, C)
        x = x.transpose(1, 2)  # (B, C, M)
        if self.temporal is not None:
            x = self.temporal(x)  # (B, C, M)
        if self.pool > 1:
            x = F.avg_pool1d(x, self.pool, self.pool)  # (B, C, A), A = M // pool
        if self.temporal_post is not None:
            x = self.temporal_post(x)  # (B, C, A)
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
        self.time_positions = g.positions == "time"
        if self.time_positions:
            times, streams = self.layout.position_times(config.window)
            t = torch.tensor(times, dtype=torch.float32)  # (L,) frame time of each position
            self.register_buffer("pos_frames", t, persistent=False)
            self.register_buffer(
                "pos_features",
                time_features(
                    t, self.width, 2.0 * self.layout.pet_downsampling, 4.0 * config.window
                ),
                persistent=False,
            )  # (L, C)
            self.register_buffer(
                "pos_stream", torch.tensor(streams, dtype=torch.long), persistent=False
            )  # (L,)
            self.register_buffer(
                "slopes", alibi_slopes(self.heads) / FPS, persistent=False
            )  # (H,) per frame
            self.time_proj = nn.Linear(self.width, self.width, bias=False)
            self.stream = nn.Embedding(int(max(streams)) + 1, self.width)
            # audio memory frame a covers frames [a, a + 1) * window / A of the window
            self.audio_frame_len = config.window / max(1, config.audio_frames // config.audio.pool)
        else:
            self.pos = nn.Parameter(torch.zeros(self.layout.seq_len, self.width))
            nn.init.normal_(self.pos, std=0.02)
        self.blocks = nn.ModuleList(
            [
                Block(self.width, self.heads, g.ffn, g.dropout, self.use_audio)
                for _ in range(self.nl)
            ]
        )
        self.ln = nn.LayerNorm(self.width)
        self.code_embeddings = g.code_embeddings
        if self.code_embeddings:
            # codebook vectors of each vocabulary (set from the tokenizers before training:
            # :meth:`set_code_vectors`), projected to the model width
            dims = {
                "hand": config.hand.code_dim,
                "body": config.body.code_dim,
                "transl": config.transl.code_dim,
                "pet": config.petvae.code_dim,
            }
            self.code_proj = nn.ModuleDict()
            for kind in KINDS:
                self.register_buffer(
                    f"code_vec_{kind}", torch.zeros(self.layout.sizes[kind], dims[kind])
                )  # (V_kind, D_kind)
                self.code_proj[kind] = nn.Linear(dims[kind], self.width, bias=False)
            self.bias_transl = nn.Parameter(torch.zeros(self.layout.sizes["transl"]))
            self.bias_pet = nn.Parameter(torch.zeros(self.layout.sizes["pet"]))
        else:
            self.head_transl = nn.Linear(self.width, self.layout.sizes["transl"])
            self.head_pet = nn.Linear(self.width, self.layout.sizes["pet"])
        self.drop = nn.Dropout(g.dropout)
        if self.use_audio:
            a = config.audio
            max_len = config.audio_frames // a.pool + 16
            self.audio = AudioProjection(a.feature_dim, self.width, a.pool, max_len, a.encoder)
        else:
            self.audio = None
        times, _ = self.layout.position_times(config.window)
        self.register_buffer(
            "aux_frames",
            torch.tensor([min(config.window - 1, int(t)) for t in times], dtype=torch.long),
            persistent=False,
        )  # (L,) the frame each position's command label is read at
        self.command_head = None
        self.audio_command_head = None
        if g.command_aux > 0:
            self.command_head = nn.Linear(self.width, len(COMMAND_WORDS) + 1)
            if self.use_audio:
                self.audio_command_head = nn.Linear(self.width, len(COMMAND_WORDS) + 1)
        self.apply(self._init)

    @staticmethod
    def _init(m):
        if isinstance(m, (nn.Linear, nn.Embedding)):
            nn.init.normal_(m.weight, std=0.02)
            if isinstance(m, nn.Linear) and m.bias is not None:
                nn.init.zeros_(m.bias)

    @torch.no_grad()
    def set_code_vectors(self, codebooks: dict[str, torch.Tensor]) -> None:
        """Codebooks (V_kind, D_kind) of ``hand``, ``body``, ``transl``, ``pet`` -> the code
        vectors of the embeddings, centred and scaled to unit mean spread per vocabulary. A
        vocabulary missing from ``codebooks`` (or of another shape) gets zero vectors: its
        codes keep their learned embeddings only."""
        for kind in KINDS:
            buf = getattr(self, f"code_vec_{kind}")
            e = codebooks.get(kind)
            if e is None or tuple(e.shape) != tuple(buf.shape):
                buf.zero_()
                continue
            e = e.to(buf) - e.to(buf).mean(0)
            buf.copy_(e / e.std().clamp_min(1e-6))

    def embedding_table(self) -> torch.Tensor:
        """The (V, C) token embeddings: per-id embeddings, plus the projected code vectors
        with ``code_embeddings`` (vocabularies in offset order, BOS last)."""
        if not self.code_embeddings:
            return self.tok.weight
        parts = [self.code_proj[k](getattr(self, f"code_vec_{k}")) for k in KINDS]  # (V_k, C)
        parts.append(torch.zeros_like(self.tok.weight[:1]))  # BOS
        return self.tok.weight + torch.cat(parts)  # (V, C)

    def logits(self, x: torch.Tensor, table: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Final hidden states (B, S, C) -> logits_transl (B, S, Vt), logits_pet (B, S, Vp)."""
        if not self.code_embeddings:
            return self.head_transl(x), self.head_pet(x)
        off, sz = self.layout.offsets, self.layout.sizes
        wt = table[off["transl"] : off["transl"] + sz["transl"]]  # (Vt, C)
        wp = table[off["pet"] : off["pet"] + sz["pet"]]  # (Vp, C)
        return F.linear(x, wt, self.bias_transl), F.linear(x, wp, self.bias_pet)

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

    def time_bias(self, past_len, s, audio_len=None):
        """ALiBi-style time-distance biases of new positions past..past+S-1 (``positions =
        "time"``): self-attention (H, S, T) = -slope_h |t_i - t_j|, and towards the audio memory
        (H, S, A) = -slope_h |t_i - t_a| (t in frames; slopes per frame, the last head 0)."""
        tq = self.pos_frames[past_len : past_len + s]  # (S,)
        tk = self.pos_frames[: past_len + s]  # (T,)
        sl = self.slopes[:, None, None]  # (H, 1, 1)
        self_b = -sl * (tq[:, None] - tk[None, :]).abs()  # (H, S, T)
        if audio_len is None:
            return self_b, None
        ta = (
            torch.arange(audio_len, device=tq.device, dtype=tq.dtype) + 0.5
        ) * self.audio_frame_len
        return self_b, -sl * (tq[:, None] - ta[None, :]).abs()  # (H, S, A)

    def step(self, tokens, past_k, past_v, cross_k=None, cross_v=None):
        """tokens (B, S) global ids; past (L, B, H, Tp, dh) -> logits_transl (B, S, Vt),
        logits_pet (B, S, Vp), present_k, present_v (L, B, H, Tp + S, dh)."""
        x, table, ks, vs = self.trunk(tokens, past_k, past_v, cross_k, cross_v)  # (B, S, C)
        lt, lp = self.logits(x, table)  # (B, S, Vt), (B, S, Vp)
        return lt, lp, ks, vs

    def trunk(self, tokens, past_k, past_v, cross_k=None, cross_v=None):
        """The blocks of :meth:`step`: final (normalised) hidden states (B, S, C), the
        embedding table (V, C), present_k, present_v (L, B, H, Tp + S, dh)."""
        s = tokens.shape[1]
        past_len = past_k.shape[3]
        bias = self.mask_bias(past_len, s, tokens.device)  # (S, T)
        cbias = None
        if self.time_positions:
            pos = self.time_proj(self.pos_features[past_len : past_len + s])  # (S, C)
            pos = pos + self.stream(self.pos_stream[past_len : past_len + s])  # (S, C)
            audio_len = cross_k.shape[3] if cross_k is not None else None
            tb, cbias = self.time_bias(past_len, s, audio_len)  # (H, S, T), (H, S, A) | None
            bias = bias + tb  # (H, S, T)
        else:
            pos = self.pos[past_len : past_len + s]  # (S, C)
        table = self.embedding_table()  # (V, C)
        x = self.drop(F.embedding(tokens, table) + pos)  # (B, S, C)
        ks, vs = [], []
        for i, blk in enumerate(self.blocks):
            ck = cross_k[i] if cross_k is not None else None  # (B, H, A, dh)
            cv = cross_v[i] if cross_v is not None else None
            x, k, v = blk(
                x, past_k[i], past_v[i], bias, ck, cv, cbias
            )  # (B, S, C), (B, H, T, dh) x 2
            ks.append(k)
            vs.append(v)
        x = self.ln(x)  # (B, S, C)
        return x, table, torch.stack(ks), torch.stack(vs)

    def forward(self, tokens: torch.Tensor, audio_feats: torch.Tensor | None = None):
        """Full-sequence forward for training: tokens (B, L), audio features (B, M, F)."""
        lt, lp, _x, _mem = self.forward_hidden(tokens, audio_feats)
        return lt, lp

    def forward_hidden(self, tokens: torch.Tensor, audio_feats: torch.Tensor | None = None):
        """:meth:`forward` plus the final hidden states (B, L, C) and the audio memory
        (B, A, C) (None without audio)."""
        past_k, past_v = self.empty_past(tokens.shape[0], tokens.device)
        ck = cv = mem = None
        if self.use_audio:
            mem = self.audio(audio_feats)  # (B, A, C)
            ck, cv = self.cross_memory(mem)  # (L, B, H, A, dh) each
        x, table, _, _ = self.trunk(tokens, past_k, past_v, ck, cv)  # (B, L, C)
        lt, lp = self.logits(x, table)  # (B, L, Vt), (B, L, Vp)
        return lt, lp, x, mem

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
        if "null_prefix" in codes:
            tokens = self.nulled(tokens, codes["null_prefix"])  # (B, L)
        pt, pp = self.layout.generated_positions()
        tau = self.config.gpt.corrupt
        if self.training and tau > 0:
            tokens = self.corrupted(tokens, pt, pp, tau)  # (B, L)
        lt, lp, hid, mem = self.forward_hidden(tokens, audio_feats)  # (B, L, V*), (B, L, C)
        it = torch.as_tensor(pt, device=tokens.device) - 1  # (Nt,) positions predicting transl
        ip = torch.as_tensor(pp, device=tokens.device) - 1  # (Np,) positions predicting pet
        w_p = token_mask.float()  # (B, Np)
        w_t = codes.get("token_mask_transl", token_mask).float()  # (B, Nt)
        lt_t = lt[:, it].reshape(-1, lt.shape[-1])  # (B * Nt, Vt)
        lp_p = lp[:, ip].reshape(-1, lp.shape[-1])  # (B * Np, Vp)
        ce_t = F.cross_entropy(lt_t, codes["transl"].reshape(-1), reduction="none")  # (B * Nt,)
        ce_p = F.cross_entropy(lp_p, codes["pet"].reshape(-1), reduction="none")  # (B * Np,)
        # loss weights: the mask times the response weights (a weighted mean)
        lw_p = w_p * codes["token_weight"] if "token_weight" in codes else w_p  # (B, Np)
        lw_t = (
            w_t * codes["token_weight_transl"] if "token_weight_transl" in codes else w_t
        )  # (B, Nt)
        l_t = (ce_t * lw_t.reshape(-1)).sum() / lw_t.sum().clamp_min(1.0)
        l_p = (ce_p * lw_p.reshape(-1)).sum() / lw_p.sum().clamp_min(1.0)
        st, sp = w_t.sum().clamp_min(1.0), w_p.sum().clamp_min(1.0)
        with torch.no_grad():
            acc_p = ((lp[:, ip].argmax(-1) == codes["pet"]).float() * w_p).sum() / sp
            acc_t = ((lt[:, it].argmax(-1) == codes["transl"]).float() * w_t).sum() / st
        parts = {
            "ce_transl": l_t.detach(),
            "ce_pet": l_p.detach(),
            "acc_pet": acc_p,
            "acc_transl": acc_t,
        }
        total = l_t + l_p
        if self.command_head is not None and "cmd_now" in codes:
            l_c, cparts = self.command_loss(codes, hid, mem, pp)
            total = total + self.config.gpt.command_aux * l_c
            parts.update(cparts)
        return total, parts

    def command_loss(self, codes: dict, hid: torch.Tensor, mem, pp: list[int]):
        """The auxiliary command loss (``gpt.command_aux``). ``codes`` holds per-frame command
        classes (B, T): ``cmd_now`` (the word being given, every modality), ``cmd_now_voice``
        / ``cmd_now_gesture`` (only the commands the voice / the hands give), ``cmd_resp*``
        likewise over the response windows, and ``audio_off`` (B,) bool (the window's audio was
        replaced by silence). A window whose audio is off is labelled with the hand commands
        only, one without its human prefix with the voice commands only, one with neither is
        left out. CE of ``command_head`` at the prefix positions against ``cmd_now*`` and at the
        positions that predict a pet token against ``cmd_resp*``; CE of
        ``audio_command_head`` at the audio memory frames against ``cmd_now_voice``."""
        b = hid.shape[0]
        dev = hid.device
        null = codes.get("null_prefix", torch.zeros(b, dtype=torch.bool, device=dev))  # (B,)
        off = codes.get("audio_off", torch.zeros(b, dtype=torch.bool, device=dev))  # (B,)
        if not self.use_audio:
            off = torch.ones_like(off)

        def pick(stem: str) -> torch.Tensor:  # (B, T) labels under each row's conditions
            lab = torch.where(off[:, None], codes[f"{stem}_gesture"], codes[stem])
            return torch.where(null[:, None], codes[f"{stem}_voice"], lab).long()

        keep = ~(null & off)  # (B,)
        p = self.prefix_len
        ip = torch.as_tensor(pp, device=dev) - 1  # (Np,) positions predicting pet
        fr_pre = self.aux_frames[:p]  # (P,)
        fr_pet = self.aux_frames[torch.as_tensor(pp, device=dev)]  # (Np,)
        y_pre = pick("cmd_now")[:, fr_pre]  # (B, P)
        y_pet = pick("cmd_resp")[:, fr_pet]  # (B, Np)
        logits = self.command_head(torch.cat([hid[:, :p], hid[:, ip]], dim=1))  # (B, P+Np, K+1)
        y = torch.cat([y_pre, y_pet], dim=1)  # (B, P + Np)
        w = keep[:, None].float().expand_as(y)  # (B, P + Np)
        ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1), reduction="none")
        loss = (ce * w.reshape(-1)).sum() / w.sum().clamp_min(1.0)
        out = {"ce_command": loss.detach()}
        with torch.no_grad():
            hit = (logits[:, p:].argmax(-1) == y_pet) & (y_pet > 0)  # (B, Np)
            out["acc_command_pet"] = (hit.float() * w[:, p:]).sum() / (
                ((y_pet > 0).float() * w[:, p:]).sum().clamp_min(1.0)
            )
        if self.audio_command_head is not None and mem is not None:
            a = mem.shape[1]
            t = codes["cmd_now_voice"].shape[1]
            fr = ((torch.arange(a, device=dev) + 0.5) * t / a).long().clamp_max(t - 1)  # (A,)
            ya = codes["cmd_now_voice"][:, fr].long()  # (B, A)
            la = self.audio_command_head(mem)  # (B, A, K+1)
            wa = (~off)[:, None].float().expand_as(ya)  # (B, A)
            cea = F.cross_entropy(la.reshape(-1, la.shape[-1]), ya.reshape(-1), reduction="none")
            la_loss = (cea * wa.reshape(-1)).sum() / wa.sum().clamp_min(1.0)
            loss = loss + la_loss
            out["ce_command_audio"] = la_loss.detach()
        return loss, out

    def nulled(self, tokens: torch.Tensor, null: torch.Tensor) -> torch.Tensor:
        """tokens (B, L), null (B,) bool -> a copy whose prefix (human tokens) is all BOS in the
        rows of ``null``: the null condition of classifier-free guidance."""
        p = self.prefix_len
        out = tokens.clone()
        out[:, :p] = torch.where(
            null[:, None], torch.full_like(out[:, :p], self.layout.bos), out[:, :p]
        )
        return out

    def corrupted(self, tokens: torch.Tensor, pt: list[int], pp: list[int], tau: float):
        """tokens (B, L) -> a copy with a fraction ~ U(0, tau) per window of the generated
        translation / pet tokens replaced by random codes of their vocabulary (inputs only)."""
        off, sz = self.layout.offsets, self.layout.sizes
        out = tokens.clone()
        b = tokens.shape[0]
        frac = torch.rand(b, 1, device=tokens.device) * tau  # (B, 1)
        for pos, kind in ((pt, "transl"), (pp, "pet")):
            idx = torch.as_tensor(pos, device=tokens.device)  # (N,)
            hit = torch.rand(b, len(pos), device=tokens.device) < frac  # (B, N)
            rnd = torch.randint(0, sz[kind], (b, len(pos)), device=tokens.device) + off[kind]
            out[:, idx] = torch.where(hit, rnd, out[:, idx])  # (B, N)
        return out

    @torch.no_grad()
    def sample(
        self,
        codes: dict[str, torch.Tensor],
        audio_feats=None,
        top_k: int = 50,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        guidance: float = 1.0,
        null_audio: torch.Tensor | None = None,
    ):
        """KV-cached sampling: returns ``transl`` (B, n_transl) and ``pet`` (B, n_pet) codes
        (local ids), in the layout's order (``generated``, repeated).

        ``top_k = 1`` is greedy decoding (argmax, ties to the lowest id). ``guidance`` w != 1:
        classifier-free guidance, each step's logits ``l_u + w (l_c - l_u)`` from the
        conditional batch and a null-condition batch (prefix all BOS, audio ``null_audio``,
        the silence features; a model trained with ``gpt.cond_drop`` > 0)."""
        off = self.layout.offsets
        order = self.layout.generated
        total = self.layout.n_transl * len(order)
        pre = self.prefix_tokens(codes)  # (B, P + 1)
        b = pre.shape[0]
        guided = guidance != 1.0
        if guided:
            pre = torch.cat([pre, torch.full_like(pre, self.layout.bos)])  # (2B, P + 1)
            if self.use_audio:
                if null_audio is None:
                    raise ValueError("guided sampling needs null_audio (the silence features)")
                audio_feats = torch.cat([audio_feats, null_audio])  # (2B, M, F)
        past_k, past_v = self.empty_past(pre.shape[0], pre.device)
        ck = cv = None
        if self.use_audio:
            ck, cv = self.cross_memory(self.audio(audio_feats))  # (L, B', H, A, dh) each

        def mix(lg: torch.Tensor) -> torch.Tensor:  # (B', V) -> (B, V)
            if not guided:
                return lg
            return lg[b:] + guidance * (lg[:b] - lg[b:])

        # logits (B', P + 1, V*), past (L, B', H, P + 1, dh); B' = 2B when guided
        lt, lp, past_k, past_v = self.step(pre, past_k, past_v, ck, cv)
        out_t, out_p = [], []
        logits = mix(lt[:, -1])  # (B, Vt)
        for i in range(total):
            c = sample_logits(logits, top_k, temperature, generator)  # (B,)
            is_t = order[i % len(order)] == "transl"
            (out_t if is_t else out_p).append(c)
            tok = (c + (off["transl"] if is_t else off["pet"]))[:, None]  # (B, 1)
            if i == total - 1:
                break
            if guided:
                tok = torch.cat([tok, tok])  # (2B, 1)
            lt, lp, past_k, past_v = self.step(tok, past_k, past_v, ck, cv)  # (B', 1, V*)
            nxt = order[(i + 1) % len(order)]
            logits = mix(lt[:, -1] if nxt == "transl" else lp[:, -1])
        return torch.stack(out_t, 1), torch.stack(out_p, 1)  # (B, Nt), (B, Np)


def time_features(t: torch.Tensor, width: int, p_min: float, p_max: float) -> torch.Tensor:
    """Sinusoids of the frame time t (L,) -> (L, width): sin and cos at ``width / 2`` periods
    spaced geometrically from ``p_min`` to ``p_max`` frames."""
    half = width // 2
    k = torch.arange(half, dtype=torch.float32) / max(1, half - 1)
    period = p_min * (p_max / p_min) ** k  # (width / 2,) frames
    ang = 2.0 * math.pi * t[:, None] / period[None, :]  # (L, width / 2)
    out = torch.zeros(t.shape[0], width)
    out[:, 0 : 2 * half : 2] = torch.sin(ang)
    out[:, 1 : 2 * half : 2] = torch.cos(ang)
    return out


def alibi_slopes(heads: int) -> torch.Tensor:
    """Time-distance penalty per head (per second): geometric from 4 /s (a head that sees about
    +-0.25 s) down to 0.1 /s (about +-10 s), and 0 for the last head (no bias), so every
    generated token has a local view of the human and the audio and a global one."""
    if heads == 1:
        return torch.zeros(1)
    n = heads - 1
    k = torch.arange(n, dtype=torch.float32) / max(1, n - 1)
    return torch.cat([4.0 * (0.025**k), torch.zeros(1)])  # (H,)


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
