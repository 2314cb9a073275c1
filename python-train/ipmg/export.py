"""``ipmg export``: the ONNX + TorchScript bundle that ``ipet generate`` runs.

The bundle folder (docs/FORMATS.md, "Model bundle (`ipmg export`)"):
``manifest.json``, one ``<model>.onnx`` and one ``<model>.ts`` (TorchScript, traced) per
model in :data:`MODELS`, and ``model.pt`` (the PyTorch system, for Python sampling and
re-export). All normalisation happens inside the graphs: encoders take canonical raw
features, decoders return metres.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import tempfile
import warnings
from dataclasses import asdict
from pathlib import Path

import torch
from torch import nn

from .features import (
    DOG_PARENTS,
    FEATURES_VERSION,
    FPS,
    LEFT_HIP,
    LEFT_SHOULDER,
    MEL,
    PELVIS,
    RIGHT_HIP,
    RIGHT_SHOULDER,
    SAMPLE_RATE,
    WITHERS,
    mel_frames,
)
from .runutil import strict_json
from .system import SILENCE, System, body_features, hand_features, load_system, save_system

BUNDLE_FORMAT = "ipmg-bundle"
BUNDLE_VERSION = 1
OPSET = 17


class BodyEncoder(nn.Module):
    def __init__(self, s: System):
        super().__init__()
        self.tok = s.body

    def forward(self, rotations, positions):
        return self.tok.encode(body_features(rotations, positions))


class HandEncoder(nn.Module):
    def __init__(self, s: System):
        super().__init__()
        self.tok = s.hand

    def forward(self, rotations, positions):
        return self.tok.encode(hand_features(rotations, positions))


class TranslEncoder(nn.Module):
    def __init__(self, s: System):
        super().__init__()
        self.tok = s.transl

    def forward(self, transl):
        return self.tok.encode({"transl": transl})


class TranslDecoder(nn.Module):
    def __init__(self, s: System):
        super().__init__()
        self.s = s

    def forward(self, codes):
        return self.s.decode_transl(codes)  # (B,T,2), with transl.smooth_frames


class PetEncoder(nn.Module):
    def __init__(self, s: System):
        super().__init__()
        self.tok = s.petvae

    def forward(self, pet):
        return self.tok.encode({"pet": pet})


class PetDecoder(nn.Module):
    def __init__(self, s: System):
        super().__init__()
        self.tok = s.petvae

    def forward(self, codes):
        return self.tok.decode(codes)


class AudioProj(nn.Module):
    def __init__(self, s: System):
        super().__init__()
        self.audio = s.gpt.audio

    def forward(self, features):
        return self.audio(features)


class GPTPrefix(nn.Module):
    """Prefix pass: empty past, the human prefix + BOS; also the audio cross keys/values."""

    def __init__(self, s: System):
        super().__init__()
        self.gpt = s.gpt

    def forward(self, tokens, audio_memory=None):
        b = tokens.shape[0]
        z = torch.zeros(
            self.gpt.nl,
            b,
            self.gpt.heads,
            0,
            self.gpt.dh,
            dtype=torch.float32,
            device=tokens.device,
        )
        if self.gpt.use_audio:
            ck, cv = self.gpt.cross_memory(audio_memory)
            lt, lp, k, v = self.gpt.step(tokens, z, z, ck, cv)
            return lt, lp, k, v, ck, cv
        lt, lp, k, v = self.gpt.step(tokens, z, z)
        return lt, lp, k, v


class GPTStep(nn.Module):
    def __init__(self, s: System):
        super().__init__()
        self.gpt = s.gpt

    def forward(self, tokens, past_k, past_v, cross_k=None, cross_v=None):
        return self.gpt.step(tokens, past_k, past_v, cross_k, cross_v)


def _spec(name: str, dtype: str, shape: list) -> dict:
    return {"name": name, "dtype": dtype, "shape": shape}


def model_specs(s: System) -> dict[str, dict]:
    """Every exported model: wrapper class, inputs, outputs (names, dtypes, symbolic shapes)."""
    mc = s.config
    g, lay = mc.gpt, mc.layout
    kv = [g.layers, "batch", g.heads, "past", g.head_dim]
    hands = [2] if lay.joint_hands else []  # the 525 layout encodes both hands at once
    specs: dict[str, dict] = {
        "body_encoder": {
            "cls": BodyEncoder,
            "inputs": [
                _spec("rotations", "float32", ["batch", "frames", 24, 3]),
                _spec("positions", "float32", ["batch", "frames", 24, 3]),
            ],
            "outputs": [_spec("codes", "int64", ["batch", "tokens"])],
        },
        "hand_encoder": {
            "cls": HandEncoder,
            "inputs": [
                _spec("rotations", "float32", ["batch", "frames"] + hands + [15, 3]),
                _spec("positions", "float32", ["batch", "frames"] + hands + [21, 3]),
            ],
            "outputs": [_spec("codes", "int64", ["batch", "tokens"])],
        },
        "transl_encoder": {
            "cls": TranslEncoder,
            "inputs": [_spec("transl", "float32", ["batch", "frames", 2])],
            "outputs": [_spec("codes", "int64", ["batch", "tokens"])],
        },
        "transl_decoder": {
            "cls": TranslDecoder,
            "inputs": [_spec("codes", "int64", ["batch", "tokens"])],
            "outputs": [_spec("transl", "float32", ["batch", "frames", 2])],
        },
        "pet_encoder": {
            "cls": PetEncoder,
            "inputs": [_spec("pet", "float32", ["batch", "frames", 20, 3])],
            "outputs": [_spec("codes", "int64", ["batch", "tokens"])],
        },
        "pet_decoder": {
            "cls": PetDecoder,
            "inputs": [_spec("codes", "int64", ["batch", "tokens"])],
            "outputs": [
                _spec("pet", "float32", ["batch", "frames", 20, 3]),
                _spec("bone_lengths", "float32", ["batch", 20]),
            ],
        },
    }
    logits = [
        _spec("logits_transl", "float32", ["batch", "seq", lay.sizes["transl"]]),
        _spec("logits_pet", "float32", ["batch", "seq", lay.sizes["pet"]]),
    ]
    present = [
        _spec("present_k", "float32", [g.layers, "batch", g.heads, "total", g.head_dim]),
        _spec("present_v", "float32", [g.layers, "batch", g.heads, "total", g.head_dim]),
    ]
    cross = [
        _spec("cross_k", "float32", [g.layers, "batch", g.heads, "audio", g.head_dim]),
        _spec("cross_v", "float32", [g.layers, "batch", g.heads, "audio", g.head_dim]),
    ]
    if mc.use_audio:
        specs["audio_proj"] = {
            "cls": AudioProj,
            "inputs": [_spec("features", "float32", ["batch", "mel_frames", mc.audio.feature_dim])],
            "outputs": [_spec("audio_memory", "float32", ["batch", "audio", g.width])],
        }
        specs["gpt_prefix"] = {
            "cls": GPTPrefix,
            "inputs": [
                _spec("tokens", "int64", ["batch", "seq"]),
                _spec("audio_memory", "float32", ["batch", "audio", g.width]),
            ],
            "outputs": logits + present + cross,
        }
        specs["gpt_step"] = {
            "cls": GPTStep,
            "inputs": [
                _spec("tokens", "int64", ["batch", "seq"]),
                _spec("past_k", "float32", kv),
                _spec("past_v", "float32", kv),
            ]
            + cross,
            "outputs": logits + present,
        }
    else:
        specs["gpt_prefix"] = {
            "cls": GPTPrefix,
            "inputs": [_spec("tokens", "int64", ["batch", "seq"])],
            "outputs": logits + present,
        }
        specs["gpt_step"] = {
            "cls": GPTStep,
            "inputs": [
                _spec("tokens", "int64", ["batch", "seq"]),
                _spec("past_k", "float32", kv),
                _spec("past_v", "float32", kv),
            ],
            "outputs": logits + present,
        }
    return specs


def example_inputs(
    s: System,
    name: str,
    batch: int = 2,
    frames: int | None = None,
    past: int = 3,
    seq: int | None = None,
    seed: int = 0,
) -> tuple[torch.Tensor, ...]:
    """Deterministic example inputs for a model (also used by the parity tests)."""
    gen = torch.Generator().manual_seed(seed)
    mc = s.config
    t = frames or mc.window
    n = t // mc.layout.pet_downsampling
    g = s.gpt
    lay = mc.layout

    def rnd(*shape, scale=0.3):
        return torch.randn(*shape, generator=gen) * scale

    def codes(v):
        return torch.randint(0, v, (batch, n), generator=gen)

    a = mc.audio_frames // mc.audio.pool
    if name == "body_encoder":
        return (rnd(batch, t, 24, 3), rnd(batch, t, 24, 3) + torch.tensor([0.0, 0.0, 1.0]))
    if name == "hand_encoder":
        hands = (2,) if lay.joint_hands else ()
        return (
            rnd(batch, t, *hands, 15, 3),
            rnd(batch, t, *hands, 21, 3) + torch.tensor([0.2, 0.0, 1.0]),
        )
    if name == "transl_encoder":
        return (rnd(batch, t, 2, scale=1.0),)
    if name == "pet_encoder":
        return (rnd(batch, t, 20, 3, scale=0.2),)
    if name == "transl_decoder":
        return (codes(lay.sizes["transl"]),)
    if name == "pet_decoder":
        return (codes(lay.sizes["pet"]),)
    if name == "audio_proj":
        return (rnd(batch, mc.audio_frames, mc.audio.feature_dim, scale=3.0) - 8.0,)
    mem = rnd(batch, a, g.width, scale=1.0)
    if name == "gpt_prefix":
        s_len = seq or lay.prefix_len + 1
        toks = torch.randint(0, lay.vocab, (batch, s_len), generator=gen)
        return (toks, mem) if g.use_audio else (toks,)
    if name == "gpt_step":
        s_len = seq or 1
        toks = torch.randint(0, lay.vocab, (batch, s_len), generator=gen)
        pk = rnd(g.nl, batch, g.heads, past, g.dh)
        pv = rnd(g.nl, batch, g.heads, past, g.dh)
        if g.use_audio:
            ck, cv = g.cross_memory(mem)
            return (toks, pk, pv, ck.detach(), cv.detach())
        return (toks, pk, pv)
    raise KeyError(name)


def _dynamic_axes(spec: dict) -> dict:
    out = {}
    for io in spec["inputs"] + spec["outputs"]:
        axes = {
            i: d
            for i, d in enumerate(io["shape"])
            if isinstance(d, str) and d not in ("layers", "heads", "head_dim")
        }
        if axes:
            out[io["name"]] = axes
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def manifest(s: System, specs: dict, extra: dict | None = None) -> dict:
    """The bundle's ``manifest.json`` (docs/FORMATS.md, "Model bundle"), written from the
    system's typed config :attr:`System.config` (:class:`ipmg.config.ModelConfig`: its token
    layout, GPT, audio and PetVAE sections) and its normalisation buffers."""
    mc = s.config
    lay, ac = mc.layout, mc.audio
    t = mc.window

    def stats(tok, features: str) -> dict:
        return {
            "features": features,
            "mean": [round(float(x), 7) for x in tok.mean],
            "std": [round(float(x), 7) for x in tok.std],
        }

    norm = {
        "body": stats(
            s.body,
            "6D rotations (first two rotation-matrix columns, column-major) of joints 1..23, then 23x3 positions of joints 1..23 minus the pelvis, then root (pelvis step x, step y, height)",
        ),
        "hand": stats(
            s.hand,
            "6D rotations of 15 finger joints, then 20x3 keypoints 1..20 minus the wrist"
            + (" (left hand, then right hand)" if lay.joint_hands else ""),
        ),
        "transl": stats(
            s.transl,
            "withers_xy (canonical)" if mc.transl.frame == "window" else "withers_xy - pelvis_xy",
        ),
        "pet": stats(s.petvae, "20x3 dog pose relative to (withers_x, withers_y, 0)"),
        "applied": "inside the ONNX graphs (encoders normalise, decoders denormalise); listed for reference",
    }
    audio = {
        "enabled": mc.use_audio,
        "features": ac.features,
        "sample_rate": SAMPLE_RATE,
        "n_fft": MEL["n_fft"],
        "hop": MEL["hop"],
        "n_mels": MEL["n_mels"],
        "fmin": MEL["fmin"],
        "fmax": MEL["fmax"],
        "log_floor": MEL["log_floor"],
        "log": "natural",
        "window": "hann_periodic",
        "center": True,
        "pad_mode": "constant_zero",
        "mel_scale": "slaney",
        "mel_norm": "slaney",
        "power": 2.0,
        "frames_per_window": mel_frames(t),
        "pool": ac.pool,
        "memory_len": mel_frames(t) // ac.pool,
        "dropout": ac.dropout,
        "silence_value": SILENCE,
        "missing_audio": "silence" if ac.dropout > 0 else "error",
    }
    if ac.features == "precomputed":
        n = mc.audio_frames
        audio.update(
            {
                "features": "precomputed",
                "feature_file": ac.feature_file,
                "feature_rate_hz": float(ac.feature_rate),
                "window_rate_hz": ac.window_rate_hz,
                "feature_dim": ac.feature_dim,
                "frames_per_window": n,
                "memory_len": n // ac.pool,
                "silence_value": 0.0,
            }
        )
        audio["resampling"] = (
            "python-train ipmg.features.precomputed_window: linear in time, 0 past the end"
        )
        for k in (
            "n_fft",
            "hop",
            "n_mels",
            "fmin",
            "fmax",
            "log_floor",
            "log",
            "window",
            "center",
            "pad_mode",
            "mel_scale",
            "mel_norm",
            "power",
        ):
            audio.pop(k, None)
        audio["missing_audio"] = "error"
    if mc.use_audio:
        audio["normalisation"] = {
            "mean": [round(float(x), 7) for x in s.gpt.audio.mean],
            "std": [round(float(x), 7) for x in s.gpt.audio.std],
        }
    models = {}
    for name, sp in specs.items():
        models[name] = {
            "onnx": f"{name}.onnx",
            "torchscript": f"{name}.ts",
            "inputs": sp["inputs"],
            "outputs": sp["outputs"],
        }
    m = {
        "format": BUNDLE_FORMAT,
        "version": BUNDLE_VERSION,
        "name": mc.name,
        "opset": OPSET,
        "features_version": FEATURES_VERSION,
        "features": {
            "encoder_inputs": "canonical (see canonical_frame): body_encoder rotations + positions (B,F,24,3), hand_encoder rotations (B,F,15,3) + positions (B,F,21,3) of one hand",
            "body": "inside body_encoder: rot = rotations[:, :, 1:] as 6D; pos = positions[:, :, 1:] - positions[:, :, 0]; root[t] = (pelvis_x[t] - pelvis_x[t-1], pelvis_y[t] - pelvis_y[t-1], pelvis_z[t]) with pelvis[-1] = 0, zeroed on padding frames (all coordinates exactly 0) and on the step into them",
            "hand": "inside hand_encoder: rot = rotations as 6D; pos = positions[:, :, 1:] - positions[:, :, 0] (wrist-relative)",
            "reference": "python-train ipmg.features.human_local (numpy), ipmg.system.body_features / hand_features (torch, exported)",
        },
        "fps": FPS,
        "window": t,
        "train_stride": s.cfg["data"]["stride"],
        "downsampling": lay.pet_downsampling,
        "tokens_per_stream": lay.tokens_per_stream,
        "canonical_frame": {
            "origin": "human pelvis (SMPL joint 0) of the window's first frame, z set to 0",
            "facing": "left = (J[1]-J[2]) + (J[16]-J[17]) on the floor; forward = (left_y, -left_x); heading = atan2(forward)",
            "transform": "x_canonical = Rz(-heading) (x_world - origin)",
            "joints": {
                "pelvis": PELVIS,
                "left_hip": LEFT_HIP,
                "right_hip": RIGHT_HIP,
                "left_shoulder": LEFT_SHOULDER,
                "right_shoulder": RIGHT_SHOULDER,
            },
            "padding": "windows shorter than `window` are zero-padded after canonicalisation",
        },
        "dog": {
            "keypoints": 20,
            "root": WITHERS,
            "parents": DOG_PARENTS,
            "combine": (
                "dog_canonical = pet + (transl, 0) per frame"
                if mc.transl.frame == "window"
                else "dog_canonical = pet + (pelvis_xy + transl, 0) per frame, pelvis = body positions[:, 0]"
            ),
            # what the translation decoder's output is: withers_xy - pelvis_xy ("pelvis") or
            # withers_xy in the window's canonical frame ("window")
            "transl_frame": mc.transl.frame,
            # sigma (frames) of the Gaussian smoothing inside transl_decoder (0 = none)
            "transl_smooth_frames": float(mc.transl.smooth_frames),
            # the decoded withers step is projected onto the pose's heading, summed from the
            # window's first frame (ipmg.system.along_heading; ipet generate does the same)
            "transl_along_heading": bool(mc.transl.along_heading),
            # pet_decoder output: with size_norm the pose of a dog whose bone lengths sum to
            # ref_size (m); scale it to the dog's own size (ipet generate: --dog / the session's dog)
            "pet_frame": mc.petvae.frame,
            "size_norm": bool(mc.petvae.size_norm),
            "ref_size": round(float(s.petvae.ref_size), 6),
        },
        "tokens": lay.manifest(),
        "gpt": {
            "layers": mc.gpt.layers,
            "heads": mc.gpt.heads,
            "head_dim": mc.gpt.head_dim,
            "width": mc.gpt.width,
            "max_positions": lay.seq_len,
        },
        "audio": audio,
        "sampling": {
            "top_k": mc.gpt.top_k,
            "temperature": mc.gpt.temperature,
            "guidance": mc.gpt.guidance,
        },
        "normalisation": norm,
        "models": models,
        "ablation": asdict(mc.ablation),
    }
    if extra:
        m.update(extra)
    return m


#: the ONNX models ``int8=True`` quantizes (the autoregressive loop; the tokenizers stay fp32)
INT8_MODELS = ("gpt_prefix", "gpt_step")


def quantize_int8(path: Path) -> None:
    """Dynamic int8 quantization of an ONNX file in place (onnxruntime.quantization: int8
    weights per output channel, activations quantized per call; MatMul / Gemm only)."""
    from onnxruntime.quantization import QuantType, quantize_dynamic

    q = path.with_suffix(".int8.onnx")
    log = logging.getLogger()
    level = log.level
    log.setLevel(logging.ERROR)  # its "consider pre-processing" advice is for conv nets
    try:
        quantize_dynamic(
            str(path),
            str(q),
            weight_type=QuantType.QInt8,
            per_channel=True,
            op_types_to_quantize=["MatMul", "Gemm"],
        )
    finally:
        log.setLevel(level)
    q.replace(path)


def export_bundle(
    sysm: System,
    out: str | Path,
    torchscript: bool = True,
    extra: dict | None = None,
    card_from: Path | None = None,
    int8: bool = False,
) -> dict:
    """Write the bundle atomically (a temporary sibling folder, then rename); returns the manifest.

    ``card_from``: a run folder whose metrics give MODEL_CARD.md (else an existing card is kept).
    ``int8``: quantize the ONNX files of :data:`INT8_MODELS` (:func:`quantize_int8`; ~2x faster
    sampling on CPU, tokens no longer exactly PyTorch's; the TorchScript files stay fp32)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp.chmod(0o755)
    sysm = sysm.cpu().eval()
    specs = model_specs(sysm)
    try:
        for name, sp in specs.items():
            mod = sp["cls"](sysm).eval()
            args = example_inputs(sysm, name)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.onnx.export(
                    mod,
                    args,
                    str(tmp / f"{name}.onnx"),
                    input_names=[i["name"] for i in sp["inputs"]],
                    output_names=[o["name"] for o in sp["outputs"]],
                    dynamic_axes=_dynamic_axes(sp),
                    opset_version=OPSET,
                    dynamo=False,
                )
                if int8 and name in INT8_MODELS:
                    quantize_int8(tmp / f"{name}.onnx")
                if torchscript:
                    with torch.no_grad():
                        ts = torch.jit.freeze(torch.jit.trace(mod, args, check_trace=False))
                    ts.save(str(tmp / f"{name}.ts"))
        save_system(sysm, tmp / "model.pt")
        man = manifest(sysm, specs, extra)
        if int8:
            man["quantized"] = {
                n: "int8 dynamic, per-channel weights (onnxruntime.quantization.quantize_dynamic, MatMul/Gemm)"
                for n in INT8_MODELS
            }
        card = None
        if card_from is not None and (card_from / "metrics.json").exists():
            from .model_card import render

            card = render(card_from, man)
        man["files"] = {p.name: _sha256(p) for p in sorted(tmp.iterdir()) if p.is_file()}
        (tmp / "manifest.json").write_text(
            json.dumps(strict_json(man), indent=1, allow_nan=False) + "\n"
        )
        if card is not None:
            (tmp / "MODEL_CARD.md").write_text(card)
            if (card_from / "log.jsonl").exists():
                from .plot import training_curves

                training_curves(card_from / "log.jsonl", tmp / "training.png")
        elif out.exists():
            for keep in ("MODEL_CARD.md", "training.png"):
                if (out / keep).exists():
                    shutil.copy2(out / keep, tmp / keep)
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            if old.exists():
                shutil.rmtree(old)
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return man


def export(run: str | Path, out: str | Path, torchscript: bool = True, int8: bool = False) -> dict:
    """Export a run folder (or a ``model.pt``) to a bundle folder (``int8``: see :func:`export_bundle`)."""
    sysm = load_system(run)
    extra = {}
    p = Path(run)
    metrics = p / "metrics.json" if p.is_dir() else None
    if metrics is not None and metrics.exists():
        extra["metrics"] = json.loads(metrics.read_text())
    return export_bundle(
        sysm, out, torchscript, extra, card_from=p if p.is_dir() else None, int8=int8
    )


def read_manifest(bundle: str | Path) -> dict:
    p = Path(bundle) / "manifest.json"
    if not p.exists():
        raise FileNotFoundError(f"{p}: missing; export a bundle with `ipmg export`")
    m = json.loads(p.read_text())
    if m.get("format") != BUNDLE_FORMAT or m.get("version") != BUNDLE_VERSION:
        raise ValueError(
            f"{p}: format {m.get('format')!r} version {m.get('version')!r}, expected {BUNDLE_FORMAT!r} version {BUNDLE_VERSION}; re-export with this ipmg"
        )
    fv = m.get("features_version", 1)
    if fv != FEATURES_VERSION:
        raise ValueError(
            f"{p}: features_version {fv} (canonical body/hand positions), this ipmg uses {FEATURES_VERSION} (pelvis-relative body + root, wrist-relative hands); retrain or re-export the bundle with `ipmg export`"
        )
    return m


__all__ = ["example_inputs", "export", "export_bundle", "model_specs", "read_manifest"]
