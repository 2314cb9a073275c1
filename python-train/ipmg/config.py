"""Configuration: TOML files under ``python-train/configs/`` merged over :data:`DEFAULTS`.

Every key of a config file must exist in :data:`DEFAULTS` (typos are errors). Overrides from
the command line: ``--set gpt.layers=2 --set ablation.no_audio=true`` (values parsed as TOML).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import tomllib

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"

_TOKENIZER = {
    "base": 128,
    "mults": [1, 2, 4, 4],
    "down": [2, 2, 1, 1],  # per-stage temporal downsampling; product = tokens per frame ratio
    "res_blocks": 2,
    "code_dim": 128,
    "codebook": 512,
    "ema_decay": 0.99,
    "dead_threshold": 1.0,  # EMA of per-batch usage below which a code is reset to a random encoder output
    "epochs": 100,
    "lr": 2e-4,
    "batch": 64,
}

DEFAULTS: dict[str, Any] = {
    "name": "ipmg",
    "seed": 0,
    # token layout (python-train/README.md): "375" = 5 streams x 75 (4x everywhere, one stream
    # per hand); "525" = hands (both in one stream) 150 + body 150 + translation 75 + pet 150
    # (2x, 4x for the relative translation, §6.1); "525" sets the `down` lists and `hand.both`.
    "layout": "375",
    "data": {
        "window": 300,  # T frames at 30 fps
        "stride": 50,
        "source": "gt",  # gt | triangulated
    },
    # frame: "canonical" = the pose as the window's canonical frame sees it (the dog's heading is
    # part of every code); "dog" = per frame in the dog's own heading (TailBase -> Withers) plus
    # the heading as its own (cos, sin) channel, composed back inside the decoder graph
    # size_norm: the encoder sees the pose scaled to the training dogs' mean size (sum of the 19
    # bone lengths of the window, `ref_size`) and the decoder returns that size; callers scale
    # back to the dog's own size (its bone lengths, known from the capture: the paper's Bone
    # Length Regressor conditioning), so a code means a posture whatever the dog's size
    "petvae": dict(
        _TOKENIZER,
        codebook=1024,
        beta=0.02,
        beta_warmup_epochs=50,
        bone_loss=True,
        bone_weight=1.0,
        frame="canonical",
        size_norm=False,
    ),
    "body": dict(_TOKENIZER, beta=0.02, beta_warmup_epochs=50),
    "hand": dict(
        _TOKENIZER, beta=0.02, beta_warmup_epochs=50, both=False
    ),  # both: one stream with both hands (525 layout)
    "transl": dict(_TOKENIZER, beta=0.02, beta_warmup_epochs=50),
    "audio": {
        "features": "logmel",  # logmel (built in) | precomputed (e.g. MERT embeddings, see INTERFACES.md)
        "feature_dim": 80,  # 80 for logmel; the D of the precomputed (frames, D) arrays
        "feature_file": "audio_features.npy",  # precomputed: per session <session>/<feature_file>, (frames, D) float
        "feature_rate": 75.0,  # precomputed: frames per second of the file (MERT-v1: 75)
        "window_rate": 0.0,  # precomputed: rate the window's features are resampled to (0 = feature_rate)
        "pool": 4,  # average-pool the projected features over this many feature frames
        "dropout": 0.1,  # probability of replacing a clip's audio with silence in training
    },
    "gpt": {
        "layers": 6,
        "heads": 8,
        "width": 512,
        "ffn": 2048,
        "dropout": 0.1,
        "epochs": 100,
        "lr": 2e-4,
        "batch": 32,
        "weight_decay": 0.01,
        "top_k": 50,
        "temperature": 1.0,
    },
    "ablation": {
        "no_audio": False,
        "body_only": False,
        "hand_only": False,
    },
    "train": {
        "amp": False,  # bf16 autocast on CUDA
        "workers": 0,
        "log_every": 20,
    },
}


def _merge(base: dict, over: dict, path: str = "") -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        key = f"{path}{k}"
        if k not in base:
            raise ValueError(f"unknown config key `{key}`; known keys: {', '.join(sorted(base))}")
        if isinstance(base[k], dict):
            if not isinstance(v, dict):
                raise ValueError(f"config key `{key}` must be a table")  # noqa: TRY004
            out[k] = _merge(base[k], v, key + ".")
        else:
            out[k] = v
    return out


def parse_override(s: str) -> dict:
    """``a.b=value`` -> ``{"a": {"b": value}}`` (value parsed as TOML, else a string)."""
    if "=" not in s:
        raise ValueError(f"--set {s!r}: expected KEY=VALUE, e.g. gpt.layers=2")
    key, val = s.split("=", 1)
    try:
        value = tomllib.loads(f"v = {val}")["v"]
    except tomllib.TOMLDecodeError:
        value = val
    out: dict = {}
    cur = out
    parts = key.strip().split(".")
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
    cur[parts[-1]] = value
    return out


def resolve_path(name: str | Path) -> Path:
    p = Path(name)
    if p.exists():
        return p
    q = CONFIG_DIR / f"{name}.toml"
    if q.exists():
        return q
    raise FileNotFoundError(
        f"config {name}: no such file, and no {q}; use `paper`, `small` or a TOML path"
    )


def load_config(name: str | Path = "small", overrides: list[str] | None = None) -> dict:
    """Load a config by name (``paper``, ``small``) or path and apply ``--set`` overrides."""
    path = resolve_path(name)
    with open(path, "rb") as f:
        try:
            raw = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: invalid TOML: {e}") from e
    try:
        cfg = _merge(DEFAULTS, raw)
        for o in overrides or []:
            cfg = _merge(cfg, parse_override(o))
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from e
    cfg = apply_layout(cfg)
    validate(cfg)
    return cfg


#: what ``layout = "525"`` sets (2x temporal downsampling, 4x for the relative translation)
LAYOUT_525 = {
    "petvae": [2, 1, 1, 1],
    "body": [2, 1, 1, 1],
    "hand": [2, 1, 1, 1],
    "transl": [2, 2, 1, 1],
}


def apply_layout(cfg: dict) -> dict:
    """The ``layout = "525"`` preset: :data:`LAYOUT_525` downsampling (padded / cut to the
    number of stages) and ``hand.both = true``; ``"375"`` leaves the config as it is."""
    cfg = copy.deepcopy(cfg)
    cfg["layout"] = str(cfg.get("layout", "375"))  # `--set layout=525` parses as an integer
    if cfg["layout"] != "525":
        return cfg
    for name, down in LAYOUT_525.items():
        stages = len(cfg[name]["mults"])
        cfg[name]["down"] = (down + [1] * stages)[:stages]
    cfg["hand"]["both"] = True
    return cfg


def from_dict(d: dict) -> dict:
    cfg = apply_layout(_merge(DEFAULTS, d))
    validate(cfg)
    return cfg


def tokens_per_window(cfg: dict, name: str) -> int:
    down = 1
    for d in cfg[name]["down"]:
        down *= int(d)
    return cfg["data"]["window"] // down


def downsampling(cfg: dict, name: str) -> int:
    down = 1
    for d in cfg[name]["down"]:
        down *= int(d)
    return down


def validate(cfg: dict) -> None:
    t = int(cfg["data"]["window"])
    for name in ("petvae", "body", "hand", "transl"):
        c = cfg[name]
        if len(c["mults"]) != len(c["down"]):
            raise ValueError(f"`{name}.mults` and `{name}.down` must have the same length")
        d = downsampling(cfg, name)
        if t % d:
            raise ValueError(
                f"`data.window` = {t} is not divisible by the `{name}` downsampling {d}"
            )
    if cfg["ablation"]["body_only"] and cfg["ablation"]["hand_only"]:
        raise ValueError("`ablation.body_only` and `ablation.hand_only` exclude each other")
    n = {k: tokens_per_window(cfg, k) for k in ("petvae", "body", "hand", "transl")}
    if cfg["layout"] == "375":
        if len(set(n.values())) != 1 or cfg["hand"]["both"]:
            raise ValueError(
                '`layout = "375"`: all tokenizers must give the same number of tokens per window (same downsampling product) and `hand.both` must be false; use `layout = "525"` for the other layout'
            )
    elif cfg["layout"] == "525":
        if not (n["petvae"] == n["body"] == n["hand"] == 2 * n["transl"]):
            raise ValueError(
                f'`layout = "525"`: tokens per window must be hands = body = pet = 2 x translation, got {n}'
            )
    else:
        raise ValueError(f'`layout` must be "375" or "525", got {cfg["layout"]!r}')
    if cfg["gpt"]["width"] % cfg["gpt"]["heads"]:
        raise ValueError("`gpt.width` must be divisible by `gpt.heads`")
    a = cfg["audio"]
    if a["features"] not in ("logmel", "precomputed"):
        raise ValueError(
            f"`audio.features` must be `logmel` or `precomputed`, got {a['features']!r}"
        )
    if a["features"] == "logmel" and int(a["feature_dim"]) != 80:
        raise ValueError(
            '`audio.feature_dim` must be 80 (mel bands) with `audio.features = "logmel"`'
        )
    if a["features"] == "precomputed" and not (
        float(a["feature_rate"]) > 0 and float(a["window_rate"]) >= 0
    ):
        raise ValueError("`audio.feature_rate` must be > 0 and `audio.window_rate` >= 0")
    if cfg["petvae"]["frame"] not in ("canonical", "dog"):
        raise ValueError(
            f'`petvae.frame` must be "canonical" or "dog", got {cfg["petvae"]["frame"]!r}'
        )
    if cfg["data"]["source"] not in ("gt", "triangulated"):
        raise ValueError("`data.source` must be `gt` or `triangulated`")
