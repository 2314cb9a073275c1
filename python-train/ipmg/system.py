"""The whole IPMG system: tokenizers + GPT, with tokenisation, sampling and decoding.

>>> sysm = load_system("runs/small")                     # a run folder (or models/ipmg-small/model.pt)
>>> out = sysm.generate(windows.arrays, samples=1, top_k=50, seed=0)
>>> out["dog_world"].shape                               # (B, samples, T, 20, 3)
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig, from_dict
from .features import HAND_WRIST, MEL, PELVIS, TAIL, WITHERS
from .models.gpt import IPMG
from .models.tokenizer import PetVAE, body_tokenizer, hand_tokenizer, transl_tokenizer

SILENCE = math.log(MEL["log_floor"])


def silence_value(cfg: dict) -> float:
    """The "no audio" feature value: ln(log_floor) for log-mel, 0 for precomputed features."""
    return SILENCE if cfg["audio"]["features"] == "logmel" else 0.0


def body_features(rot: torch.Tensor, pos: torch.Tensor) -> dict[str, torch.Tensor]:
    """Body tokenizer streams (features version 2) from canonical inputs: ``rot`` (B,T,24,3)
    local axis-angle, ``pos`` (B,T,24,3) canonical joints -> ``rot`` joints 1..23, ``pos``
    joints 1..23 minus the pelvis (B,T,23,3), ``root`` (B,T,3) pelvis step x, y and height.
    A frame is padding when all its joint coordinates are exactly 0 (the zero padding).
    Part of the exported ``body_encoder`` graph; numpy reference ``features.human_local``."""
    pel = pos[:, :, PELVIS]
    valid = (pos.abs().flatten(2).amax(-1) > 0).to(pos.dtype)
    prev = torch.cat([torch.zeros_like(pel[:, :1]), pel[:, :-1]], 1)
    vprev = torch.cat([torch.ones_like(valid[:, :1]), valid[:, :-1]], 1)
    step = (pel[..., :2] - prev[..., :2]) * (valid * vprev)[..., None]
    root = torch.cat([step, pel[..., 2:3] * valid[..., None]], -1)
    return {"rot": rot[:, :, 1:], "pos": (pos - pel[:, :, None])[:, :, 1:], "root": root}


def hand_features(rot: torch.Tensor, pos: torch.Tensor) -> dict[str, torch.Tensor]:
    """One hand's tokenizer streams: ``rot`` (B,T,15,3), ``pos`` keypoints 1..20 minus the
    wrist (B,T,20,3). With both hands (B,T,2,15,3) / (B,T,2,21,3): (B,T,30,3) / (B,T,40,3)."""
    local = (pos - pos[..., HAND_WRIST : HAND_WRIST + 1, :])[..., 1:, :]
    if rot.dim() == 5:
        return {"rot": rot.flatten(2, 3), "pos": local.flatten(2, 3)}
    return {"rot": rot, "pos": local}


def body_world(pos_local: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """Decoded body streams -> canonical joints (B,T,24,3): pelvis from the integrated root."""
    pel = torch.cat([torch.cumsum(root[..., :2], dim=1), root[..., 2:3]], -1)
    return torch.cat([pel[:, :, None], pos_local + pel[:, :, None]], 2)


def _t(a, device, dtype=torch.float32) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a), dtype=dtype, device=device)


def gaussian_smooth(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """(B, T, C) -> the same, each channel convolved over time with a normalised Gaussian of
    ``sigma`` frames (taps to +-3 sigma, edges replicated); ``sigma <= 0`` returns ``x``."""
    if sigma <= 0:
        return x
    r = max(1, round(3 * sigma))
    t = torch.arange(-r, r + 1, dtype=x.dtype, device=x.device)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    k = (k / k.sum()).view(1, 1, -1)  # (1,1,2r+1)
    b, n, c = x.shape
    y = x.permute(0, 2, 1).reshape(b * c, 1, n)  # (B*C,1,T)
    y = F.pad(y, (r, r), mode="replicate")
    y = F.conv1d(y, k)  # (B*C,1,T)
    return y.reshape(b, c, n).permute(0, 2, 1)


def along_heading(off: torch.Tensor, pet: torch.Tensor) -> torch.Tensor:
    """Withers floor positions ``off`` (B,T,2) m (world / canonical, not pose-relative) and the pose ``pet`` (B,T,20,3) -> positions
    (B,T,2) whose frame-to-frame step is the step of ``off`` projected onto the heading
    ``h = (Withers - TailBase)_xy / |.|`` averaged over the two frames, summed from ``off[:, 0]``:
    ``p_0 = o_0``, ``p_{t+1} = p_t + ((o_{t+1} - o_t) . h) h``. A frame pair without a heading
    (the two directions cancel, or zero length) does not move."""
    h = pet[..., WITHERS, :2] - pet[..., TAIL, :2]  # (B,T,2)
    h = h / h.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    hm = h[:, 1:] + h[:, :-1]  # (B,T-1,2)
    hm = hm / hm.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    step = off[:, 1:] - off[:, :-1]  # (B,T-1,2)
    step = (step * hm).sum(-1, keepdim=True) * hm  # (B,T-1,2) along the heading
    return torch.cat([off[:, :1], off[:, :1] + step.cumsum(1)], 1)  # (B,T,2)


class System(nn.Module):
    """The four tokenizers and the GPT of a resolved config dict ``cfg``, built from its typed
    view :attr:`config` (:class:`ipmg.config.ModelConfig`; re-derived when ``cfg`` is set)."""

    def __init__(self, cfg: dict):
        super().__init__()
        self.cfg = cfg
        mc = self.config
        self.petvae = PetVAE(mc.petvae)
        self.body = body_tokenizer(mc.body)
        self.hand = hand_tokenizer(mc.hand)
        self.transl = transl_tokenizer(mc.transl)
        self.gpt = IPMG(mc)

    @property
    def cfg(self) -> dict:
        """The resolved config dict (saved in checkpoints)."""
        return self._cfg

    @cfg.setter
    def cfg(self, cfg: dict) -> None:
        self._cfg = cfg
        self.config = ModelConfig.from_dict(cfg)

    # --- inputs of each tokenizer from window arrays (torch tensors) -------------------
    @staticmethod
    def body_inputs(a: dict) -> dict:
        return body_features(a["body_rot"], a["body_pos"])

    @staticmethod
    def hand_inputs(a: dict, side: int | None) -> dict:
        """One hand (``side`` 0 = left, 1 = right) or both (``side`` None, the joint-hands stream)."""
        if side is None:
            return hand_features(a["hand_rot"], a["hand_pos"])
        return hand_features(a["hand_rot"][:, :, side], a["hand_pos"][:, :, side])

    @torch.no_grad()
    def human_codes(self, a: dict) -> dict[str, torch.Tensor]:
        """Window arrays (torch) -> codes ``hand_left``, ``hand_right`` (or ``hands`` with
        ``hand.both``), ``body`` (B, N)."""
        body = self.body.encode(self.body_inputs(a))
        if self.config.layout.joint_hands:
            return {"hands": self.hand.encode(self.hand_inputs(a, None)), "body": body}
        return {
            "hand_left": self.hand.encode(self.hand_inputs(a, 0)),
            "hand_right": self.hand.encode(self.hand_inputs(a, 1)),
            "body": body,
        }

    @staticmethod
    def transl_input(a: dict, frame: str) -> dict:
        """The translation tokenizer's input from window arrays: ``transl`` (B,T,2) =
        withers_xy - pelvis_xy as the windows store it, plus pelvis_xy (``body_pos`` joint 0)
        with ``frame = "window"`` (``transl.frame``, :class:`ipmg.config.TranslConfig`)."""
        tr = a["transl"]
        if frame == "window":
            tr = tr + a["body_pos"][:, : tr.shape[1], 0, :2]
        return {"transl": tr}

    def transl_inputs(self, a: dict) -> dict:
        """:meth:`transl_input` in this system's ``transl.frame``."""
        return self.transl_input(a, self.config.transl.frame)

    def decode_transl(self, codes: torch.Tensor) -> torch.Tensor:
        """Translation codes (B, N) -> translation (B, T, 2) m in the tokenizer's frame,
        smoothed by ``transl.smooth_frames`` (:func:`gaussian_smooth`); the exported
        ``transl_decoder`` graph is this function."""
        tr = self.transl.denorm("transl", self.transl.decode_norm(codes)["transl"])
        return gaussian_smooth(tr, float(self.config.transl.smooth_frames))

    def transl_offset(self, transl: torch.Tensor, body_pos: torch.Tensor) -> torch.Tensor:
        """Decoded translation (B,T,2) -> the canonical withers floor position (B,T,2)."""
        if self.config.transl.frame == "window":
            return transl
        return transl + body_pos[:, : transl.shape[1], 0, :2]

    @torch.no_grad()
    def dog_codes(self, a: dict) -> dict[str, torch.Tensor]:
        return {
            "pet": self.petvae.encode({"pet": a["pet"]}),
            "transl": self.transl.encode(self.transl_inputs(a)),
        }

    @torch.no_grad()
    def decode(
        self,
        pet_codes: torch.Tensor,
        transl_codes: torch.Tensor,
        body_pos: torch.Tensor,
        size: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Codes (B, N) -> ``pet`` (B,T,20,3), ``bones`` (B,20), ``transl`` (B,T,2) (in the
        tokenizer's frame, ``transl.frame``), ``dog`` (B,T,20,3) canonical (pet + (pelvis_xy +
        transl, 0), or pet + (transl, 0) with ``transl.frame = "window"``). ``size`` (B,): the dog's size (sum
        of its bone lengths, m) that a ``petvae.size_norm`` PetVAE's reference-size pose is
        scaled to (``ipet generate`` does the same with the session dog's bone lengths)."""
        pet, bones = self.petvae.decode(pet_codes)
        pet = self.petvae.rescale(pet, size)
        bones = self.petvae.rescale(bones[:, None, :, None], size)[:, 0, :, 0]
        transl = self.decode_transl(transl_codes)
        dog = pet.clone()
        off = self.transl_offset(transl, body_pos)  # (B,T,2) withers floor position
        if self.config.transl.along_heading:
            w = off + pet[..., WITHERS, :2]  # (B,T,2) the withers itself (the pose's own xy too)
            moved = along_heading(w, pet) - w  # (B,T,2) the correction
            transl = transl + moved
            off = off + moved
        dog[..., :2] = dog[..., :2] + off[:, :, None, :]
        return {"pet": pet, "bones": bones, "transl": transl, "dog": dog}

    @torch.no_grad()
    def generate(
        self,
        arrays: dict,
        samples: int = 1,
        top_k: int | None = None,
        temperature: float | None = None,
        seed: int = 0,
        audio: bool = True,
        guidance: float | None = None,
    ) -> dict[str, np.ndarray]:
        """Sample dog motion for window arrays (numpy, as :func:`ipmg.windows.load_windows`).

        Returns numpy arrays with a (B, samples) leading shape: ``pet_codes``/``transl_codes``
        (N,), ``dog`` (T,20,3) canonical, ``dog_world`` (T,20,3) world (when ``origin`` and
        ``heading`` are given), ``transl`` (T,2), ``bones`` (20,). ``audio=False`` feeds
        silence (the audio-dropout path). ``guidance`` (default ``gpt.guidance``): classifier-free
        guidance weight (:meth:`ipmg.models.gpt.IPMG.sample`)."""
        self.eval()
        dev = next(self.parameters()).device
        g = self.config.gpt
        top_k = g.top_k if top_k is None else top_k
        temperature = g.temperature if temperature is None else temperature
        guidance = g.guidance if guidance is None else guidance
        a = {k: _t(arrays[k], dev) for k in ("body_rot", "body_pos", "hand_rot", "hand_pos")}
        b = a["body_pos"].shape[0]
        codes = self.human_codes(a)
        mel = None
        if self.gpt.use_audio:
            if audio:
                mel = _t(arrays["mel"], dev)
            else:
                mc = self.config
                mel = torch.full(
                    (b, mc.audio_frames, int(mc.audio.feature_dim)),
                    silence_value(self.cfg),
                    device=dev,
                )  # (B, M, F)
        rep = {k: v.repeat_interleave(samples, 0) for k, v in codes.items()}
        mel_r = None if mel is None else mel.repeat_interleave(samples, 0)
        gen = torch.Generator(device=dev)
        gen.manual_seed(seed)
        null = None if mel_r is None else torch.full_like(mel_r, silence_value(self.cfg))
        tc, pc = self.gpt.sample(
            rep,
            mel_r,
            top_k=top_k,
            temperature=temperature,
            generator=gen,
            guidance=guidance,
            null_audio=null,
        )
        size = (
            _t(arrays["bones"], dev).sum(-1).repeat_interleave(samples, 0)
            if "bones" in arrays
            else None
        )  # (B*samples,)
        dec = self.decode(pc, tc, a["body_pos"].repeat_interleave(samples, 0), size)
        out = {"pet_codes": pc, "transl_codes": tc, **dec}
        res = {
            k: v.cpu().numpy().reshape((b, samples) + tuple(v.shape[1:])) for k, v in out.items()
        }
        if "origin" in arrays and "heading" in arrays:
            from .features import from_canonical

            dw = np.empty_like(res["dog"])
            for i in range(b):
                dw[i] = from_canonical(
                    res["dog"][i],
                    np.asarray(arrays["origin"][i], np.float64),
                    float(arrays["heading"][i]),
                )
            res["dog_world"] = dw
        return res


def save_system(sysm: System, path: str | Path, extra: dict | None = None) -> None:
    """Atomic torch.save of config + state dict (+ extra, e.g. metrics)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save({"config": sysm.cfg, "state": sysm.state_dict(), "extra": extra or {}}, tmp)
    tmp.replace(path)


def load_system(path: str | Path, device: str = "cpu") -> System:
    """A run folder (``<run>/model.pt``), a bundle folder (``model.pt``) or a ``.pt`` file."""
    p = Path(path)
    if p.is_dir():
        p = p / "model.pt"
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such checkpoint; train with `ipmg train` first")
    ck = torch.load(p, map_location=device, weights_only=False)
    sysm = System(from_dict(ck["config"]))
    sysm.load_state_dict(ck["state"])
    sysm.to(device).eval()
    return sysm


__all__ = ["SILENCE", "System", "load_system", "save_system"]
