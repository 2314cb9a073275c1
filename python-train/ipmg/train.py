"""Training: the four tokenizers, then the GPT on their codes (``ipmg train``).

A run folder holds ``config.toml`` (the resolved config), ``run.json`` (git revision, command,
seed, device, data), ``metrics.json`` (per stage: final train loss, validation errors),
``log.jsonl`` (every logged step), ``checkpoints/<stage>.pt`` and ``model.pt`` (the whole
:class:`ipmg.system.System`).

CUDA: ``--device cuda`` and ``train.amp = true`` (bf16 autocast). Several GPUs (or CPU
processes, gloo): ``torchrun --nproc_per_node N -m ipmg.cli train ...`` (DDP; rank 0 writes the
run folder). Every rank builds the same initial model (same seed; the rank offsets the seed only
after that, for dropout), DDP averages the gradients, the EMA codebook statistics are
all-reduced inside the quantizer and, since the codebook initialisation and dead-code resets draw
encoder outputs of the rank's own batch, every tokenizer step ends by copying rank 0's buffers
to all ranks (:meth:`ipmg.runutil.Dist.sync_buffers`): the ranks hold bit-identical models
after every step, so the GPT stage encodes its data with the same codebooks on every rank. The
train losses in ``metrics.json`` are means over the ranks. Debugging hook:
``IPMG_DUMP_PARAMS=folder`` makes every rank write its final state to ``folder/rank<R>.pt``
(:func:`dump_state`; ``tests/test_distributed.py`` compares them).

Hyperparameters come from the typed view of the config (:func:`ipmg.config.model_config`); the
schedule, :class:`~ipmg.runutil.Dist`, the logger and the atomic writes from
:mod:`ipmg.runutil`.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .config import TokenizerConfig, model_config
from .features import BODY_WRISTS
from .models.gpt import KINDS
from .models.tokenizer import dog_bone_lengths
from .runutil import Dist, Logger, git_revision, one_cycle, seed_everything, write_json, write_text
from .system import SILENCE, System, body_world, save_system, silence_value
from .windows import Windows, load_windows

STAGES = ("petvae", "body", "hand", "transl", "gpt")


def _masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """pred/target (B, T, C), mask (B, T)."""
    err = (pred - target).pow(2).mean(-1)
    return (err * mask).sum() / mask.sum().clamp_min(1.0)


class TokenizerLoss(nn.Module):
    """Reconstruction loss of one tokenizer: MSE per head on normalised features + beta
    commitment (+ for the PetVAE: bone loss on the decoded pose and the regressor)."""

    def __init__(self, tok: nn.Module, name: str, config: TokenizerConfig):
        super().__init__()
        self.tok, self.name, self.config = tok, name, config

    def forward(
        self, inputs: dict, mask: torch.Tensor, beta: float, bones: torch.Tensor | None = None
    ):
        f, out, _codes, vq, _z = self.tok(inputs, mask)
        loss = torch.zeros((), device=mask.device)
        off = 0
        parts = {}
        for k, d in self.tok.dims.items():
            lk = _masked_mse(out[k], f[..., off : off + d], mask)
            parts[f"rec_{k}"] = lk.detach()
            loss = loss + lk
            off += d
        if self.name == "petvae" and getattr(self.tok, "frame", "canonical") == "dog":
            # the pose the way it is scored (canonical frame, heading composed back): a heading
            # error moves the tail and the hind paws by its angle times their distance
            scale_w = self.tok.window_scale(inputs["pet"])  # (B,)
            target = inputs["pet"] * scale_w[:, None, None, None]  # (B, T, 20, 3)
            scale = self.tok.std[:60].mean()  # mean per-coordinate spread of the local pose (m)
            err = (self.tok.compose(out) - target).flatten(2) / scale  # (B, T, 60)
            lc = _masked_mse(err, torch.zeros_like(err), mask)
            parts["rec_canonical"] = lc.detach()
            loss = loss + lc
        loss = loss + beta * vq["commit"]
        parts["commit"] = vq["commit"].detach()
        parts["perplexity"] = vq["perplexity"]
        c = self.config
        if self.name == "petvae" and c.bone_loss and bones is not None:
            # bone lengths do not depend on the frame
            pet = self.tok.denorm("pet", out["pet"])  # (B, T, 20, 3)
            bones = bones * self.tok.window_scale(inputs["pet"])[:, None]  # (B, 20) encoder's size
            bl = dog_bone_lengths(pet)
            lb = _masked_mse(bl, bones[:, None, :].expand_as(bl), mask)
            q = self.tok.vq.lookup(self.tok.vq.codes(_z.detach()))
            lr = F.mse_loss(self.tok.bones(q), bones)
            parts["bone"] = lb.detach()
            parts["bone_reg"] = lr.detach()
            loss = loss + c.bone_weight * (lb + lr) * 100.0  # bone lengths in m; x100 ~ cm scale
        return loss, parts


def tokenizer_inputs(
    name: str, a: dict, joint_hands: bool = False, transl_frame: str = "pelvis"
) -> list[tuple[dict, torch.Tensor]]:
    """Window arrays (torch) -> the tokenizer's input dicts (the hand tokenizer sees both hands,
    stacked along the batch axis, or with ``joint_hands`` (``hand.both``) both in one stream;
    the translation in ``transl_frame``, :meth:`System.transl_input`)."""
    if name == "petvae":
        return [({"pet": a["pet"]}, a["mask"])]
    if name == "transl":
        return [(System.transl_input(a, transl_frame), a["mask"])]
    if name == "body":
        return [(System.body_inputs(a), a["mask"])]
    if joint_hands:
        return [(System.hand_inputs(a, None), a["mask"])]
    left, right = System.hand_inputs(a, 0), System.hand_inputs(a, 1)
    both = {k: torch.cat([left[k], right[k]], 0) for k in left}
    return [(both, torch.cat([a["mask"], a["mask"]], 0))]


@torch.no_grad()
def set_stats(
    sysm: System, w: Windows, names: tuple[str, ...] = ("petvae", "body", "hand", "transl")
) -> dict:
    """Per-feature normalisation statistics from the training windows (valid frames only) for
    the tokenizers ``names`` (all four: also the PetVAE's reference size, the bone scale and
    the audio statistics)."""
    a = {k: torch.as_tensor(v) for k, v in w.arrays.items()}
    stats = {}
    full = len(names) == 4
    if full:
        sysm.petvae.ref_size.copy_(
            a["bones"].sum(-1).mean().clamp_min(1e-3)
        )  # before the features: they use it
    for name in names:
        tok = getattr(sysm, name)
        feats = []
        for inp, m in tokenizer_inputs(
            name, a, sysm.config.layout.joint_hands, sysm.config.transl.frame
        ):
            tok.mean.zero_()
            tok.std.fill_(1.0)
            feats.append(tok.features(inp).permute(0, 2, 1)[m > 0])
        f = torch.cat(feats)
        tok.mean.copy_(f.mean(0))
        tok.std.copy_(f.std(0).clamp_min(1e-3))
        stats[name] = {"mean": tok.mean.tolist(), "std": tok.std.tolist()}
    if not full:
        return stats
    sysm.petvae.bones.scale.copy_(a["bones"].mean(0).clamp_min(1e-3))
    if sysm.gpt.audio is not None:
        mel = a["mel"].reshape(-1, a["mel"].shape[-1])
        sysm.gpt.audio.mean.copy_(mel.mean(0))
        sysm.gpt.audio.std.copy_(mel.std(0).clamp_min(1e-3))
        stats["audio"] = {"mean": sysm.gpt.audio.mean.tolist(), "std": sysm.gpt.audio.std.tolist()}
    return stats


def _batches(n: int, batch: int, rng: np.random.Generator, dist: Dist, shuffle: bool = True):
    idx = rng.permutation(n) if shuffle else np.arange(n)
    idx = dist.shard(idx)
    for i in range(0, len(idx), batch):
        yield idx[i : i + batch]


def _to(a: dict, idx, device) -> dict:
    return {k: torch.as_tensor(v[idx], device=device) for k, v in a.items() if k != "behaviour"}


def _autocast(device: str, amp: bool):
    if amp and device.startswith("cuda"):
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def train_tokenizer(
    sysm: System, name: str, train_w: Windows, cfg: dict, device: str, dist: Dist, log: Logger
) -> dict:
    mc = model_config(cfg)
    c = mc.tokenizer(name)
    tok = getattr(sysm, name)
    model = dist.wrap(TokenizerLoss(tok, name, c).to(device))
    opt = torch.optim.AdamW(tok.parameters(), lr=c.lr, weight_decay=0.0)
    rng = np.random.default_rng(cfg["seed"] + STAGES.index(name))
    epochs = int(c.epochs)
    steps_per_epoch = max(1, -(-len(train_w) // c.batch))
    sched = one_cycle(opt, c.lr, epochs * steps_per_epoch)
    step = 0
    last: dict = {}
    tok.train()
    for ep in range(epochs):
        beta = c.beta * min(1.0, (ep + 1) / max(1, c.beta_warmup_epochs))
        for idx in _batches(len(train_w), c.batch, rng, dist):
            a = _to(train_w.arrays, idx, device)
            loss = torch.zeros((), device=device)
            parts: dict = {}
            for inp, m in tokenizer_inputs(name, a, mc.layout.joint_hands, mc.transl.frame):
                with _autocast(device, cfg["train"]["amp"]):
                    l, parts = model(inp, m, beta, a.get("bones"))
                loss = loss + l
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(tok.parameters(), 1.0)
            opt.step()
            dist.sync_buffers(tok)  # rank 0's codebooks everywhere (see Dist.sync_buffers)
            if step < epochs * steps_per_epoch:
                sched.step()
            step += 1
            last = {"loss": float(loss.detach()), **{k: float(v) for k, v in parts.items()}}
            if dist.main and step % cfg["train"]["log_every"] == 0:
                log({"stage": name, "epoch": ep, "step": step, "beta": beta, **last})
    tok.eval()
    return dist.mean_dict(last)


@torch.no_grad()
def tokenizer_errors(sysm: System, w: Windows, device: str, batch: int = 32) -> dict:
    """Validation reconstruction errors through the codes (mm): ``pet_mpjpe_mm``,
    ``pet_vel_mm`` (per-frame velocity error), ``body_local_mpjpe_mm`` (joints 1..23 relative
    to the pelvis), ``body_mpjpe_mm`` (24 joints in the window's canonical frame, i.e. world up
    to the window's rigid transform, the pelvis from the integrated ``root`` channel),
    ``body_root_mm`` (pelvis), ``hand_local_mpjpe_mm`` (keypoints 1..20 relative to the wrist),
    ``hand_mpjpe_mm`` (21 keypoints, canonical, the wrist taken from the decoded body),
    ``transl_mm``, ``bone_mm`` (regressor), and code usage per tokenizer."""
    sysm.eval()
    acc: dict[str, list[float]] = {}
    used: dict[str, set] = {k: set() for k in ("petvae", "body", "hand", "transl")}

    def add(k, err, mask):
        acc.setdefault(k, []).append(float((err * mask).sum()))
        acc.setdefault(k + "_n", []).append(float(mask.sum()))

    for i in range(0, len(w), batch):
        a = _to(w.arrays, np.arange(i, min(i + batch, len(w))), device)
        m = a["mask"]
        pc = sysm.petvae.encode({"pet": a["pet"]})
        pet, bones = sysm.petvae.decode(pc)
        size = a["bones"].sum(-1)  # (B,) the dog's own size (size_norm decodes at ref_size)
        pet, bones = (
            sysm.petvae.rescale(pet, size),
            sysm.petvae.rescale(bones[:, None, :, None], size)[:, 0, :, 0],
        )
        add("pet_mpjpe_mm", (pet - a["pet"]).norm(dim=-1).mean(-1) * 1000, m)
        vel = (pet[:, 1:] - pet[:, :-1]) - (a["pet"][:, 1:] - a["pet"][:, :-1])
        add("pet_vel_mm", vel.norm(dim=-1).mean(-1) * 1000, m[:, 1:] * m[:, :-1])
        add(
            "bone_mm",
            (bones - a["bones"]).abs().mean(-1, keepdim=True) * 1000,
            torch.ones_like(bones[:, :1]),
        )
        bc = sysm.body.encode(System.body_inputs(a))
        bdec = sysm.body.decode_norm(bc)
        blocal = sysm.body.denorm("pos", bdec["pos"])
        broot = sysm.body.denorm("root", bdec["root"])
        true_local = (a["body_pos"] - a["body_pos"][:, :, :1])[:, :, 1:]
        add("body_local_mpjpe_mm", (blocal - true_local).norm(dim=-1).mean(-1) * 1000, m)
        bworld = body_world(blocal, broot)
        add("body_mpjpe_mm", (bworld - a["body_pos"]).norm(dim=-1).mean(-1) * 1000, m)
        add("body_root_mm", (bworld[:, :, 0] - a["body_pos"][:, :, 0]).norm(dim=-1) * 1000, m)
        hands = []
        if sysm.config.layout.joint_hands:
            hc = sysm.hand.encode(System.hand_inputs(a, None))
            hl = sysm.hand.denorm("pos", sysm.hand.decode_norm(hc)["pos"])
            hands = [(0, hl[:, :, :20]), (1, hl[:, :, 20:])]
            used["hand"].update(hc.flatten().tolist())
        else:
            for side in (0, 1):
                hc = sysm.hand.encode(System.hand_inputs(a, side))
                hands.append((side, sysm.hand.denorm("pos", sysm.hand.decode_norm(hc)["pos"])))
                used["hand"].update(hc.flatten().tolist())
        for side, hl in hands:
            hp = a["hand_pos"][:, :, side]
            add(
                "hand_local_mpjpe_mm",
                (hl - (hp - hp[:, :, :1])[:, :, 1:]).norm(dim=-1).mean(-1) * 1000,
                m,
            )
            wrist = bworld[:, :, BODY_WRISTS[side]]
            hw = torch.cat([wrist[:, :, None], hl + wrist[:, :, None]], 2)
            add("hand_mpjpe_mm", (hw - hp).norm(dim=-1).mean(-1) * 1000, m)
        ti = sysm.transl_inputs(a)["transl"]
        tc = sysm.transl.encode({"transl": ti})
        tr = sysm.decode_transl(tc)
        add("transl_mm", (tr - ti).norm(dim=-1) * 1000, m)
        used["petvae"].update(pc.flatten().tolist())
        used["body"].update(bc.flatten().tolist())
        used["transl"].update(tc.flatten().tolist())
    out = {k: sum(acc[k]) / max(1.0, sum(acc[k + "_n"])) for k in acc if not k.endswith("_n")}
    for k, s in used.items():
        out[f"{k}_codes_used"] = len(s)
    return out


def mean_pose_baselines(train_w: Windows, val_w: Windows) -> dict:
    """MPJPE (mm) of predicting the training windows' mean pose for every validation frame,
    in the same frames as :func:`tokenizer_errors`: ``body_local_mean_pose_mm``,
    ``body_mean_pose_mm`` (mean canonical pose), ``hand_local_mean_pose_mm``,
    ``hand_mean_pose_mm``."""
    mt, mv = train_w.arrays["mask"] > 0, val_w.arrays["mask"] > 0
    out = {}
    for key, sub, name in [
        ("body_local", slice(1, None), "body_local"),
        ("body_pos", slice(None), "body"),
        ("hand_local", slice(1, None), "hand_local"),
        ("hand_pos", slice(None), "hand"),
    ]:
        tr, va = train_w.arrays[key][mt], val_w.arrays[key][mv]
        if key.startswith("hand"):
            tr, va = tr.reshape(-1, 21, 3), va.reshape(-1, 21, 3)
        mean = tr[:, sub].mean(0)
        out[f"{name}_mean_pose_mm"] = float(
            np.linalg.norm(va[:, sub] - mean, axis=-1).mean() * 1000
        )
    return out


@torch.no_grad()
def encode_all(sysm: System, w: Windows, device: str, batch: int = 64) -> dict[str, np.ndarray]:
    """Codes of every window: ``hand_left``, ``hand_right``, ``body``, ``transl``, ``pet`` (B, N)
    int64 and ``token_mask`` (B, N) (a token is valid when any of its frames is); with the
    525-token layout ``hands`` instead of the two hands and ``token_mask_transl`` (B, N / 2)."""
    sysm.eval()
    out: dict[str, list[np.ndarray]] = {}
    down = sysm.config.layout.pet_downsampling
    down_t = sysm.config.layout.transl_downsampling
    for i in range(0, len(w), batch):
        a = _to(w.arrays, np.arange(i, min(i + batch, len(w))), device)
        codes = {**sysm.human_codes(a), **sysm.dog_codes(a)}
        codes["token_mask"] = a["mask"].reshape(a["mask"].shape[0], -1, down).amax(-1)
        if down_t != down:
            codes["token_mask_transl"] = a["mask"].reshape(a["mask"].shape[0], -1, down_t).amax(-1)
        for k, v in codes.items():
            out.setdefault(k, []).append(v.cpu().numpy())
    return {k: np.concatenate(v) for k, v in out.items()}


def _window_commands(w: Windows, data: str | Path):
    """(window index, window meta, its session's ``session.toml`` commands) for every window;
    each session's file is read once."""
    from .data import load_dataset
    from .evaluation.reaction import _session_commands

    ds = load_dataset(data)
    cache: dict[str, list[dict]] = {}
    for i, m in enumerate(w.meta):
        sid = m["session"]
        if sid not in cache:
            cache[sid] = _session_commands(ds.session(sid).root)
        yield i, m, cache[sid]


def response_token_weights(w: Windows, data: str | Path, weight: float, layout) -> dict:
    """Loss weights of the generated tokens: ``weight`` for a token any of whose frames lies in
    a command's response window [start, end + RESPONSE_S] (the session's ``session.toml``
    commands), 1 elsewhere -> ``token_weight`` (B, Np) and ``token_weight_transl`` (B, Nt)
    float32."""
    from .evaluation.reaction import FPS, RESPONSE_S

    n, t = w.arrays["mask"].shape
    frames = np.ones((n, t), np.float32)  # (B, T)
    for i, m, cmds in _window_commands(w, data):
        for c in cmds:
            a = int(np.floor(float(c["start"]) * FPS)) - int(m["start"])
            b = int(np.ceil((float(c["end"]) + RESPONSE_S) * FPS)) - int(m["start"])
            a, b = max(0, a), min(t, b)
            if a < b:
                frames[i, a:b] = weight
    dp, dt = layout.pet_downsampling, layout.transl_downsampling
    return {
        "token_weight": frames.reshape(n, -1, dp).max(-1),
        "token_weight_transl": frames.reshape(n, -1, dt).max(-1),
    }


def command_labels(w: Windows, data: str | Path) -> dict:
    """Per-frame command classes of the windows for the auxiliary command loss
    (``gpt.command_aux``; :meth:`ipmg.models.gpt.IPMG.command_loss`): class k + 1 for
    :data:`~ipmg.models.gpt.COMMAND_WORDS` [k], 0 for none. ``cmd_now*`` over a command's
    [start, end], ``cmd_resp*`` over [start, end + RESPONSE_S]; the ``_voice`` / ``_gesture``
    variants hold only the commands given by voice / by hand (``modality`` voice or both /
    gesture or both) -> six (B, T) int8 arrays."""
    from .evaluation.reaction import FPS, RESPONSE_S
    from .models.gpt import COMMAND_WORDS

    n, t = w.arrays["mask"].shape
    keys = [f"{k}{m}" for k in ("cmd_now", "cmd_resp") for m in ("", "_voice", "_gesture")]
    out = {k: np.zeros((n, t), np.int8) for k in keys}  # (B, T) each
    for i, m, cmds in _window_commands(w, data):
        for c in cmds:
            word = str(c.get("word", ""))
            if word not in COMMAND_WORDS:
                continue
            cls = COMMAND_WORDS.index(word) + 1
            mod = str(c.get("modality", "both"))
            a = int(np.floor(float(c["start"]) * FPS)) - int(m["start"])
            for stem, end in (
                ("cmd_now", float(c["end"])),
                ("cmd_resp", float(c["end"]) + RESPONSE_S),
            ):
                b = int(np.ceil(end * FPS)) - int(m["start"])
                lo, hi = max(0, a), min(t, b)
                if lo >= hi:
                    continue
                out[stem][i, lo:hi] = cls
                if mod in ("voice", "both"):
                    out[f"{stem}_voice"][i, lo:hi] = cls
                if mod in ("gesture", "both"):
                    out[f"{stem}_gesture"][i, lo:hi] = cls
    return out


class GPTLoss(nn.Module):
    def __init__(self, gpt: nn.Module):
        super().__init__()
        self.gpt = gpt

    def forward(self, codes, mel, token_mask):
        return self.gpt.loss(codes, mel, token_mask)


def audio_options(cfg: dict) -> dict:
    """``load_windows`` keyword arguments for the config's audio features."""
    a = cfg["audio"]
    return {
        "audio_features": a["features"],
        "feature_file": a["feature_file"],
        "feature_rate": float(a["feature_rate"]),
        "window_rate": float(a["window_rate"]),
    }


def _gpt_batch(
    codes: dict,
    mel: np.ndarray | None,
    idx,
    device,
    drop: float,
    rng: np.random.Generator | None,
    silence: float = SILENCE,
):
    c = {k: torch.as_tensor(v[idx], device=device) for k, v in codes.items() if k != "token_mask"}
    tm = torch.as_tensor(codes["token_mask"][idx], device=device)
    m = None
    c["audio_off"] = torch.ones(len(idx), dtype=torch.bool, device=device)  # (B,)
    if mel is not None:
        m = torch.as_tensor(mel[idx], device=device).clone()
        c["audio_off"] = torch.zeros(len(idx), dtype=torch.bool, device=device)
        if rng is not None and drop > 0:
            d = torch.as_tensor(rng.random(len(idx)) < drop, device=device)
            m[d] = silence
            c["audio_off"] = d
    return c, m, tm


def train_gpt(
    sysm: System, codes: dict, mel: np.ndarray, cfg: dict, device: str, dist: Dist, log: Logger
) -> dict:
    g = model_config(cfg).gpt
    gpt = sysm.gpt
    if gpt.code_embeddings:
        # tokenizers without a VQ codebook (the k-means pet tokenizer of "w/o PetVAE") give
        # their codes learned embeddings only
        books = {}
        for k in KINDS:
            vq = getattr(getattr(sysm, "petvae" if k == "pet" else k), "vq", None)
            if vq is not None:
                books[k] = vq.embed
        gpt.set_code_vectors(books)
    model = dist.wrap(GPTLoss(gpt).to(device))
    decay = [p for n, p in gpt.named_parameters() if p.ndim >= 2 and "pos" not in n]
    no_decay = [p for n, p in gpt.named_parameters() if not (p.ndim >= 2 and "pos" not in n)]
    opt = torch.optim.AdamW(
        [
            {"params": decay, "weight_decay": g.weight_decay},
            {"params": no_decay, "weight_decay": 0.0},
        ],
        lr=g.lr,
        betas=(0.9, 0.99),
    )
    n = len(codes["pet"])
    rng = np.random.default_rng(cfg["seed"] + 4)
    epochs = int(g.epochs)
    spe = max(1, -(-n // g.batch))
    sched = one_cycle(opt, g.lr, epochs * spe)
    use_mel = mel if gpt.use_audio else None
    step = 0
    last: dict = {}
    gpt.train()
    for ep in range(epochs):
        for idx in _batches(n, g.batch, rng, dist):
            c, m, tm = _gpt_batch(
                codes, use_mel, idx, device, cfg["audio"]["dropout"], rng, silence_value(cfg)
            )
            if g.cond_drop > 0 or g.drop_human > 0:
                u = rng.random(len(idx))
                both = torch.as_tensor(u < g.cond_drop, device=device)  # (B,) human and audio
                human = torch.as_tensor(u >= 1.0 - g.drop_human, device=device)  # (B,) human only
                c["null_prefix"] = both | human
                if m is not None:
                    m[both] = silence_value(cfg)
                    c["audio_off"] = c["audio_off"] | both
            with _autocast(device, cfg["train"]["amp"]):
                loss, parts = model(c, m, tm)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(gpt.parameters(), 1.0)
            opt.step()
            if step < epochs * spe:
                sched.step()
            step += 1
            last = {"loss": float(loss.detach()), **{k: float(v) for k, v in parts.items()}}
            if dist.main and step % cfg["train"]["log_every"] == 0:
                log({"stage": "gpt", "epoch": ep, "step": step, **last})
    gpt.eval()
    return dist.mean_dict(last)


@torch.no_grad()
def gpt_errors(sysm: System, codes: dict, mel: np.ndarray, device: str, batch: int = 32) -> dict:
    """Validation CE and next-token accuracy (teacher forcing)."""
    sysm.eval()
    tot: dict[str, float] = {}
    n = 0
    use_mel = mel if sysm.gpt.use_audio else None
    for i in range(0, len(codes["pet"]), batch):
        idx = np.arange(i, min(i + batch, len(codes["pet"])))
        c, m, tm = _gpt_batch(codes, use_mel, idx, device, 0.0, None)
        _loss, parts = sysm.gpt.loss(c, m, tm)
        for k, v in parts.items():
            tot[k] = tot.get(k, 0.0) + float(v) * len(idx)
        n += len(idx)
    return {f"val_{k}": v / max(1, n) for k, v in tot.items()}


def _write_toml(path: Path, cfg: dict) -> None:
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    lines = [f"{k} = {val(v)}" for k, v in cfg.items() if not isinstance(v, dict)]
    for k, v in cfg.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
    write_text(path, "\n".join(lines) + "\n")


def train(
    cfg: dict,
    data: str | Path,
    out: str | Path,
    device: str = "cpu",
    stages: tuple[str, ...] = STAGES,
    init: str | Path | None = None,
    quiet: bool = False,
    finetune: bool = False,
) -> dict:
    """Train the stages in order into the run folder ``out``; returns the metrics.

    ``init`` starts from an existing run/bundle (e.g. train only ``gpt`` on frozen tokenizers);
    with ``finetune`` its GPT weights too (the architecture must be the same; training and
    sampling options such as ``gpt.cond_drop`` may differ), else a fresh GPT when the GPT
    config differs."""
    dist = Dist(device)
    device = dist.device
    seed_everything(cfg["seed"])  # the same initial model on every rank
    run = Path(out)
    if dist.main:
        (run / "checkpoints").mkdir(parents=True, exist_ok=True)
        _write_toml(run / "config.toml", cfg)
        write_json(
            run / "run.json",
            {
                "git": git_revision(),
                "argv": sys.argv,
                "data": str(data),
                "device": device,
                "world_size": dist.world,
                "seed": cfg["seed"],
                "torch": torch.__version__,
            },
        )
    log = Logger(run if dist.main else None, quiet)
    d = cfg["data"]
    tr = load_windows(data, "train", d["window"], d["stride"], d["source"], **audio_options(cfg))
    try:
        va = load_windows(data, "val", d["window"], d["window"], d["source"], **audio_options(cfg))
    except ValueError:
        va = tr
    if tr.arrays["mel"].shape[-1] != int(cfg["audio"]["feature_dim"]):
        raise ValueError(
            f"{data}: audio features have {tr.arrays['mel'].shape[-1]} dimensions, config audio.feature_dim = {cfg['audio']['feature_dim']}; set --set audio.feature_dim={tr.arrays['mel'].shape[-1]}"
        )
    if init is not None:
        from .system import load_system

        sysm = load_system(init, device)
        old_gpt = sysm.gpt
        same_gpt = (
            sysm.cfg["gpt"] == cfg["gpt"]
            and sysm.cfg["ablation"] == cfg["ablation"]
            and sysm.cfg["audio"].get("encoder", "linear") == cfg["audio"]["encoder"]
        )
        old_transl = sysm.cfg["transl"]
        sysm.cfg = cfg

        # smooth_frames is a decoding option: changing it keeps the tokenizer
        def tok_cfg(c: dict) -> dict:
            return {k: v for k, v in c.items() if k != "smooth_frames"}

        if "transl" in stages and tok_cfg(old_transl) != tok_cfg(cfg["transl"]):
            # another translation tokenizer (e.g. `transl.frame`): a fresh one with its own
            # statistics; the init's codes would mean another quantity
            from .models.tokenizer import transl_tokenizer

            sysm.transl = transl_tokenizer(sysm.config.transl).to(device)
            stats = set_stats(sysm, tr, ("transl",))
            if dist.main:
                write_json(run / "stats_transl.json", stats)
        elif old_transl.get("frame", "pelvis") != cfg["transl"]["frame"]:
            raise ValueError(
                f"{init}: its translation tokenizer codes transl.frame = {old_transl.get('frame', 'pelvis')!r}; "
                f"retrain it (--stages transl,gpt) for transl.frame = {cfg['transl']['frame']!r}"
            )
        if "gpt" in stages and not same_gpt:
            # another GPT config: a fresh GPT on the init's tokenizers and audio stats, or
            # (finetune) the init's GPT weights under the new training / sampling options
            from .models.gpt import IPMG

            sysm.gpt = IPMG(sysm.config).to(device)
            if finetune:
                try:
                    # modules the new options add (the audio encoder's temporal blocks, the
                    # command heads) start fresh; every weight the init has must fit
                    res = sysm.gpt.load_state_dict(old_gpt.state_dict(), strict=False)
                    new = ("audio.temporal", "command_head", "audio_command_head")
                    bad = [k for k in res.missing_keys if not k.startswith(new)]
                    bad += list(res.unexpected_keys)
                    if bad:
                        raise RuntimeError(f"weights that do not fit: {', '.join(bad[:4])}")
                except RuntimeError as e:
                    raise ValueError(
                        f"{init}: --finetune needs the same GPT architecture as the init ({str(e).splitlines()[0]})"
                    ) from e
            elif old_gpt.audio is not None and sysm.gpt.audio is not None:
                sysm.gpt.audio.mean.copy_(old_gpt.audio.mean)
                sysm.gpt.audio.std.copy_(old_gpt.audio.std)
    else:
        sysm = System(cfg).to(device)
        stats = set_stats(sysm, tr)
        if dist.main:
            write_json(run / "stats.json", stats)
    if dist.rank:
        seed_everything(
            cfg["seed"] + dist.rank
        )  # per-rank dropout (rank 0 keeps the single-process stream)
    metrics: dict = {
        "train_windows": len(tr),
        "val_windows": len(va),
        "train_sessions": len({m["session"] for m in tr.meta}),
        "val_sessions": len({m["session"] for m in va.meta}),
    }
    t0 = time.time()
    for name in ("petvae", "body", "hand", "transl"):
        if name in stages:
            ts = time.time()
            last = train_tokenizer(sysm, name, tr, cfg, device, dist, log)
            metrics[f"{name}_train"] = last
            metrics[f"{name}_seconds"] = round(time.time() - ts, 1)
            if dist.main:
                torch.save(getattr(sysm, name).state_dict(), run / "checkpoints" / f"{name}.pt")
    metrics["tokenizers_val"] = tokenizer_errors(sysm, va, device)
    metrics["tokenizers_val"].update(mean_pose_baselines(tr, va))
    if "gpt" in stages:
        ts = time.time()
        codes_tr = encode_all(sysm, tr, device)
        if model_config(cfg).gpt.response_weight != 1.0:
            codes_tr.update(
                response_token_weights(
                    tr, data, model_config(cfg).gpt.response_weight, sysm.config.layout
                )
            )
        if model_config(cfg).gpt.command_aux > 0:
            codes_tr.update(command_labels(tr, data))
        last = train_gpt(sysm, codes_tr, tr.arrays["mel"], cfg, device, dist, log)
        metrics["gpt_train"] = last
        metrics["gpt_seconds"] = round(time.time() - ts, 1)
        metrics["gpt_val"] = gpt_errors(
            sysm, encode_all(sysm, va, device), va.arrays["mel"], device
        )
        if dist.main:
            torch.save(sysm.gpt.state_dict(), run / "checkpoints" / "gpt.pt")
        if dist.main and va is not tr and reaction_enabled():
            ts = time.time()
            metrics["reaction"] = reaction_metrics(sysm, data, tr, run, device)
            metrics["reaction_seconds"] = round(time.time() - ts, 1)
    metrics["seconds"] = round(time.time() - t0, 1)
    if dist.main:
        save_system(sysm, run / "model.pt", {"metrics": metrics})
        write_json(run / "metrics.json", metrics)
        log(
            {
                "stage": "done",
                **{k: v for k, v in metrics.get("tokenizers_val", {}).items() if k.endswith("_mm")},
            }
        )
    dump = os.environ.get("IPMG_DUMP_PARAMS")
    if dump:
        dump_state(sysm, metrics, dist, dump)
    if dist.world > 1:
        torch.distributed.destroy_process_group()
    return metrics


def reaction_enabled() -> bool:
    """``IPMG_REACTION=0`` skips the reaction check at the end of ``ipmg train`` (tests)."""
    return os.environ.get("IPMG_REACTION", "1") != "0"


def reaction_metrics(
    sysm: System, data: str | Path, tr: Windows, run: Path, device: str, seeds: int = 3
) -> dict:
    """Command following of the trained model on the val sessions
    (:mod:`ipmg.evaluation.reaction`): a behaviour classifier fit on the train windows' ground
    truth, ``seeds`` samples per val window (stride T/2), fidelity and agreement; writes
    ``run/behaviour.pt``, ``run/reaction.json`` and ``run/reaction.md``. Data without
    behaviour labels or without scorable commands give ``{"skipped": reason}``."""
    from .evaluation import reaction as R

    d = sysm.cfg["data"]
    try:
        va = load_windows(
            data, "val", d["window"], d["window"] // 2, d["source"], **audio_options(sysm.cfg)
        )
        if not any(t.events for t in R.window_tracks(va, data, None)):
            raise R.ReactionError(
                "no val command has a whole response window inside a val window (sessions too short?)"
            )
        if not (tr.arrays["behaviour"] != R.UNKNOWN).any():
            raise R.ReactionError(
                "no behaviour labels in the train windows (gt/dog.npz `behaviour`)"
            )
        clf = R.fit_classifier(tr, va)
        gen = np.stack(
            [sysm.generate(va.arrays, samples=1, seed=s)["dog"][:, 0] for s in range(seeds)]
        )  # (S,N,T,20,3)
        rep = R.score_tracks(clf, R.window_tracks(va, data, gen))
        rep["posture_survival"] = R.posture_survival(clf, sysm.petvae, va)
    except (R.ReactionError, ValueError) as e:
        return {"skipped": str(e)}
    clf.save(run / "behaviour.pt")
    write_json(run / "reaction.json", rep)
    write_text(run / "reaction.md", R.markdown(rep))
    return {
        k: rep[k]
        for k in (
            "fidelity",
            "fidelity_ci95",
            "agreement",
            "agreement_ci95",
            "events",
            "control_moments",
            "seeds",
            "classifier",
            "per_word",
            "per_modality",
            "posture_survival",
        )
    }


def dump_state(sysm: System, metrics: dict, dist: Dist, folder: str | Path) -> Path:
    """Debugging hook (``IPMG_DUMP_PARAMS=folder``): every rank writes ``folder/rank<R>.pt``
    with ``state`` (the System's state dict on CPU: parameters and buffers, EMA codebooks
    included), ``metrics`` (this rank's), ``rank`` and ``world``, so that a test can check that
    the ranks of a torchrun job trained one model (``tests/test_distributed.py``)."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"rank{dist.rank}.pt"
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(
        {
            "state": {k: v.detach().cpu().clone() for k, v in sysm.state_dict().items()},
            "metrics": metrics,
            "rank": dist.rank,
            "world": dist.world,
        },
        tmp,
    )
    tmp.replace(path)
    return path
