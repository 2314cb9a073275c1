"""Configuration: TOML files under ``python-train/configs/`` merged over :data:`DEFAULTS`.

Every key of a config file must exist in :data:`DEFAULTS` (typos are errors) and have the type
of its default (an integer where the default is one, true / false for flags; a float key also
takes an integer). Overrides from the command line: ``--set gpt.layers=2 --set
ablation.no_audio=true`` (values parsed as TOML).

The resolved config is a nested dict (written to a run's ``config.toml`` and saved in every
checkpoint). The models are built from its typed view, :class:`ModelConfig` (nanoGPT's
``GPTConfig``): one frozen dataclass per model section (:class:`PetVAEConfig`,
:class:`TokenizerConfig` for body / translation, :class:`HandConfig`, :class:`GPTConfig`,
:class:`AudioConfig`, :class:`AblationConfig`) and the token layout the sections give,
:class:`TokenLayout` (stream lengths, prefix, generation order, vocabulary offsets), which the
GPT and the bundle manifest (``ipmg.export``) both read. The dataclass defaults are the
defaults of :data:`DEFAULTS`.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import tomllib

from .features import audio_frames, window_rate

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"

#: the four tokenizer sections, in training order
TOKENIZERS = ("petvae", "body", "hand", "transl")


class ConfigError(ValueError):
    """An invalid config file or value (one line naming the file and the key)."""


# --- typed model sections ---------------------------------------------------------------


@dataclass(frozen=True)
class TokenizerConfig:
    """One 1D-conv VQ-VAE (``[body]``, ``[transl]``; base of ``[petvae]`` and ``[hand]``)."""

    base: int = 128  # channels of the first stage
    mults: tuple[int, ...] = (1, 2, 4, 4)  # channel multiplier per stage
    down: tuple[int, ...] = (
        2,
        2,
        1,
        1,
    )  # temporal downsampling per stage; product = frames per token
    res_blocks: int = 2  # residual blocks per stage
    code_dim: int = 128
    codebook: int = 512
    ema_decay: float = 0.99
    dead_threshold: float = (
        1.0  # EMA usage per batch below which a code is reset to an encoder output
    )
    epochs: int = 100
    lr: float = 2e-4
    batch: int = 64
    beta: float = 0.02  # commitment weight
    beta_warmup_epochs: int = 50  # beta grows linearly over these epochs

    @property
    def downsampling(self) -> int:
        """Frames per token: the product of ``down``."""
        out = 1
        for d in self.down:
            out *= int(d)
        return out

    def tokens(self, window: int) -> int:
        """Tokens of a window of ``window`` frames."""
        return int(window) // self.downsampling

    @classmethod
    def from_dict(cls, d: dict) -> Any:
        """The section of a resolved config (lists become tuples)."""
        return cls(
            **{
                f.name: tuple(d[f.name]) if isinstance(d[f.name], list) else d[f.name]
                for f in fields(cls)
            }
        )


@dataclass(frozen=True)
class PetVAEConfig(TokenizerConfig):
    """``[petvae]``: the dog-motion tokenizer with the Bone Length Regressor.

    ``frame``: ``"canonical"`` = the pose as the window's canonical frame sees it (the dog's
    heading is part of every code); ``"dog"`` = per frame in the dog's own heading (TailBase ->
    Withers) plus the heading as its own (cos, sin) channel, composed back inside the decoder.
    ``size_norm``: the encoder sees the pose scaled to the training dogs' mean size (sum of the
    19 bone lengths, ``ref_size``) and the decoder returns that size; callers scale back to the
    dog's own size (its bone lengths: the paper's Bone Length Regressor conditioning)."""

    codebook: int = 1024
    bone_loss: bool = True
    bone_weight: float = 1.0
    frame: str = "canonical"  # canonical | dog
    size_norm: bool = False


@dataclass(frozen=True)
class TranslConfig(TokenizerConfig):
    """``[transl]``: the dog's floor position (withers x, y in m, canonical frame), coded as
    ``frame = "pelvis"``: relative to the human pelvis of the same frame (the paper's relative
    translation), or ``"window"``: in the window's canonical frame itself (origin = the human
    pelvis at the window's first frame). With ``pelvis`` a dog that stays where it is while the
    human walks away must generate the human's displacement with the opposite sign, token by
    token; a small error glides the dog after the human (stay fidelity -0.11 on the fresh set).
    With ``window`` staying is a constant code and following is the GPT's job."""

    frame: str = "pelvis"  # pelvis | window
    # Gaussian smoothing of the decoded translation over time, sigma in frames (0 = off): the
    # VQ decoder's output carries quantisation noise at the token rate (decoded withers
    # acceleration 6 m/s^2 against 0.4 in the data); sigma 2 (67 ms at 30 fps) halves the
    # speed error and leaves the position error as it is. Inside the exported decoder graph.
    smooth_frames: float = 0.0
    # The dog moves along its heading: the decoded withers floor velocity is projected onto the
    # decoded pose's heading (TailBase -> Withers) and integrated from the window's first frame.
    # The two streams are sampled apart, so without it a generated dog slides sideways (lateral
    # withers speed 0.71 body lengths/s on the fresh set; 0.00 in the ground truth, where a
    # quadruped's body travels along its spine) and the behaviour classifier calls the slide a
    # jump or a walk. Applied after decoding, in python and in `ipet generate` alike.
    along_heading: bool = False


@dataclass(frozen=True)
class HandConfig(TokenizerConfig):
    """``[hand]``: one tokenizer shared by both hands; ``both`` = one stream with both hands
    (the 525 layout)."""

    both: bool = False


@dataclass(frozen=True)
class AudioConfig:
    """``[audio]``: the features the GPT cross-attends to."""

    features: str = (
        "logmel"  # logmel (built in) | precomputed (e.g. MERT embeddings, see INTERFACES.md)
    )
    feature_dim: int = 80  # 80 for logmel; the D of the precomputed (frames, D) arrays
    feature_file: str = (
        "audio_features.npy"  # precomputed: per session <session>/<feature_file>, (frames, D)
    )
    feature_rate: float = 75.0  # precomputed: frames per second of the file (MERT-v1: 75)
    window_rate: float = (
        0.0  # precomputed: rate the window's features are resampled to (0 = feature_rate)
    )
    pool: int = 4  # average-pool the projected features over this many feature frames
    dropout: float = 0.1  # probability of replacing a clip's audio with silence in training
    # "linear": one linear layer per feature frame (a 53 ms slice cannot tell words apart;
    # the bundles before 2026-12-18); "conv": plus residual temporal convolutions before and
    # after the pooling (receptive field ~0.5 s, a spoken command word), zero-initialised so a
    # fine-tune from a "linear" model starts from the same function
    encoder: str = "linear"

    @property
    def window_rate_hz(self) -> float:
        """Rate (Hz) of the precomputed feature frames the model sees (``features.window_rate``)."""
        return window_rate({"window_rate": self.window_rate, "feature_rate": self.feature_rate})

    @classmethod
    def from_dict(cls, d: dict) -> AudioConfig:
        return cls(**{f.name: d[f.name] for f in fields(cls)})


@dataclass(frozen=True)
class GPTConfig:
    """``[gpt]``: the prefix-LM (:class:`ipmg.models.gpt.IPMG`) and its training / sampling."""

    layers: int = 6
    heads: int = 8
    width: int = 512
    ffn: int = 2048
    dropout: float = 0.1
    epochs: int = 100
    lr: float = 2e-4
    batch: int = 32
    weight_decay: float = 0.01
    top_k: int = 50
    temperature: float = 1.0
    # "absolute": a learned embedding per sequence position (bundles before 2026-12-17);
    # "time": every token carries the time of its frames (a sinusoid of the frame time plus a
    # learned stream embedding) and attention is biased by time distance (ALiBi-style slopes per
    # head, one head unbiased), also towards the audio: a generated token at time t finds the
    # human tokens and the audio at t without having to learn the alignment from data.
    positions: str = "absolute"
    # token embeddings from the tokenizers' codebook vectors (a learned projection per stream
    # plus a per-code residual) and output heads tied to them: codes of similar poses start
    # with similar embeddings and logits, and copying a token is one attention hop away
    code_embeddings: bool = False
    # T2M-GPT's corruption of the teacher-forced inputs: in training, each window replaces a
    # fraction tau ~ U(0, corrupt) of its generated input tokens (translation and pet) with
    # random codes; the targets stay. The model cannot lean on its own past alone (at sampling
    # time that past is its own, imperfect), so it learns to read the human and the audio.
    corrupt: float = 0.0
    # classifier-free guidance (Ho & Salimans 2022), training side: each window has its human
    # prefix replaced by BOS tokens and its audio by silence with this probability, so one
    # model is also the unconditional dog-motion LM
    cond_drop: float = 0.0
    # sampling with guidance w: logits l_u + w (l_c - l_u) from the conditional (l_c) and the
    # null-condition (l_u) pass; 1 = plain conditional sampling (needs cond_drop > 0 when != 1)
    guidance: float = 1.0
    # loss weight of the generated tokens whose frames lie in a command's response window
    # [start, end + 4 s] (session.toml `commands`); 1 = every token alike. The reactions are a
    # few percent of the tokens, so the plain mean lets copying the dog's past dominate.
    response_weight: float = 1.0
    # probability that a training window loses only its human prefix (BOS tokens) and keeps
    # its audio: the model must read the voice when the hands and body say nothing
    drop_human: float = 0.0
    # weight of the auxiliary command loss (0 = off): linear heads on the final hidden states
    # name the command word (:data:`ipmg.models.gpt.COMMAND_WORDS`, or none) being given at
    # each human token's time and in effect at each generated pet token's time (its response
    # window), and one on the audio memory names the word being spoken. It tells the model
    # what in its inputs is a command; the heads are not exported.
    command_aux: float = 0.0

    @property
    def head_dim(self) -> int:
        return self.width // self.heads

    @classmethod
    def from_dict(cls, d: dict) -> GPTConfig:
        return cls(**{f.name: d[f.name] for f in fields(cls)})


@dataclass(frozen=True)
class AblationConfig:
    """``[ablation]``: the GPT ablations of Tables 4 and 8."""

    no_audio: bool = False
    body_only: bool = False
    hand_only: bool = False

    @classmethod
    def from_dict(cls, d: dict) -> AblationConfig:
        return cls(**{f.name: d[f.name] for f in fields(cls)})


#: the legacy dict keys of a :class:`TokenLayout` (``vocab_layout`` returned this dict before)
_LAYOUT_KEYS = (
    "tokens_per_stream",
    "stream_tokens",
    "pet_per_transl",
    "prefix_streams",
    "prefix_len",
    "generated",
    "seq_len",
    "offsets",
    "sizes",
    "bos",
    "vocab",
)


@dataclass(frozen=True)
class TokenLayout:
    """The token sequence of one window (``ipmg.models.gpt``; manifest ``tokens``).

    ``[prefix streams][BOS][transl_0 pet_0 .. pet_{r-1} transl_1 ...]``: the prefix is the
    human streams (``hand_left``, ``hand_right`` or the joint ``hands``, then ``body``; the
    body-only / hand-only ablations drop the others), the generated part ``pet_per_transl``
    = r pet tokens after each translation token (r = 1: the 375 layout ``transl_t pet_t``;
    r = 2: the 525 layout). One global vocabulary: hand codes at ``offsets["hand"]``, then
    body, translation, pet, then ``bos``. ``layout["prefix_len"]``-style item access is kept
    for scripts written against the dict this replaced."""

    name: str  # "375" | "525"
    tokens_per_stream: int  # pet tokens per window
    stream_tokens: dict[str, int]  # tokens per window of every stream (prefix, transl, pet)
    pet_per_transl: int
    prefix_streams: list[str]
    prefix_len: int
    generated: list[str]  # one step of the generated part: ["transl", "pet", ...]
    seq_len: int  # prefix + BOS + generated
    offsets: dict[str, int]  # global id of code 0 of each vocabulary: hand, body, transl, pet
    sizes: dict[str, int]  # codebook sizes: hand, body, transl, pet
    bos: int
    vocab: int
    joint_hands: bool  # both hands in one stream (``hand.both``)
    pet_downsampling: int  # frames per pet token
    transl_downsampling: int  # frames per translation token

    @classmethod
    def build(
        cls,
        name: str,
        window: int,
        petvae: TokenizerConfig,
        body: TokenizerConfig,
        hand: HandConfig,
        transl: TokenizerConfig,
        ablation: AblationConfig,
    ) -> TokenLayout:
        vh, vb, vt, vp = hand.codebook, body.codebook, transl.codebook, petvae.codebook
        n_h, n_b, n_t, n_p = (
            hand.tokens(window),
            body.tokens(window),
            transl.tokens(window),
            petvae.tokens(window),
        )
        hands = ["hands"] if hand.both else ["hand_left", "hand_right"]
        if ablation.body_only:
            prefix = ["body"]
        elif ablation.hand_only:
            prefix = hands
        else:
            prefix = hands + ["body"]
        counts = {s: (n_b if s == "body" else n_h) for s in prefix}
        p = sum(counts.values())
        r = n_p // n_t
        bos = vh + vb + vt + vp
        return cls(
            name=str(name),
            tokens_per_stream=n_p,
            stream_tokens={**counts, "transl": n_t, "pet": n_p},
            pet_per_transl=r,
            prefix_streams=prefix,
            prefix_len=p,
            generated=["transl"] + ["pet"] * r,
            seq_len=p + 1 + n_t + n_p,
            offsets={"hand": 0, "body": vh, "transl": vh + vb, "pet": vh + vb + vt},
            sizes={"hand": vh, "body": vb, "transl": vt, "pet": vp},
            bos=bos,
            vocab=bos + 1,
            joint_hands=bool(hand.both),
            pet_downsampling=petvae.downsampling,
            transl_downsampling=transl.downsampling,
        )

    @property
    def n_transl(self) -> int:
        return self.stream_tokens["transl"]

    def generated_positions(self) -> tuple[list[int], list[int]]:
        """Sequence positions of ``transl_t`` (t < n_transl) and ``pet_j`` (j < n_pet); the
        logits predicting a token are those of the position before it."""
        p, r = self.prefix_len, self.pet_per_transl
        pt = [p + 1 + t * (1 + r) for t in range(self.n_transl)]
        pp = [pt[j // r] + 1 + j % r for j in range(self.n_transl * r)]
        return pt, pp

    def position_times(self, window: int) -> tuple[list[float], list[int]]:
        """Per sequence position: the centre time of its frames (in frames of the window) and
        its stream index (``prefix_streams`` in order, then BOS, ``transl``, ``pet``). A stream of
        n tokens over the window's T frames puts token k at (k + 0.5) T / n; BOS sits at 0."""

        def centre(k: int, n: int) -> float:
            return (k + 0.5) * window / n

        times: list[float] = []
        streams: list[int] = []
        for si, name in enumerate(self.prefix_streams):
            n = self.stream_tokens[name]
            times += [centre(k, n) for k in range(n)]
            streams += [si] * n
        ns = len(self.prefix_streams)
        times.append(0.0)
        streams.append(ns)
        n_t, n_p, r = self.n_transl, self.stream_tokens["pet"], self.pet_per_transl
        for t in range(n_t):
            times.append(centre(t, n_t))
            streams.append(ns + 1)
            for j in range(t * r, t * r + r):
                times.append(centre(j, n_p))
                streams.append(ns + 2)
        assert len(times) == self.seq_len
        return times, streams

    def __getitem__(self, key: str) -> Any:
        if key not in _LAYOUT_KEYS:
            raise KeyError(key)
        return getattr(self, key)

    def to_dict(self) -> dict[str, Any]:
        """The layout as the dict of :data:`_LAYOUT_KEYS` (copies)."""
        return {k: copy.copy(getattr(self, k)) for k in _LAYOUT_KEYS}

    def manifest(self) -> dict[str, Any]:
        """The bundle manifest's ``tokens`` section (docs/FORMATS.md, "Model bundle")."""
        r = self.pet_per_transl
        gen_desc = (
            "interleaved transl_t, pet_t for t in 0..N"
            if r == 1
            else f"transl_t then pet_{r}t..pet_{r}t+{r - 1} for t in 0..{self.n_transl}"
        )
        return {
            "layout": [f"{s}[0..{self.stream_tokens[s]})" for s in self.prefix_streams]
            + ["bos", gen_desc],
            "name": self.name,
            "prefix_streams": list(self.prefix_streams),
            "stream_tokens": dict(self.stream_tokens),
            "generated": list(self.generated),
            "pet_per_transl": r,
            "prefix_len": self.prefix_len,
            "seq_len": self.seq_len,
            "offsets": dict(self.offsets),
            "sizes": dict(self.sizes),
            "bos": self.bos,
            "vocab": self.vocab,
            "mask": "query i sees key j iff j <= i or (i < prefix_len and j < prefix_len)",
            "heads": "the logits of a position predict the next token of `generated` (repeated): logits_transl where the next token is a translation token, logits_pet where it is a pet token",
        }


@dataclass(frozen=True)
class ModelConfig:
    """Everything the models of :class:`ipmg.system.System` are built from (and the bundle
    manifest is written from): the typed view of a resolved config dict."""

    name: str
    window: int  # T frames at 30 fps
    petvae: PetVAEConfig
    body: TokenizerConfig
    hand: HandConfig
    transl: TranslConfig
    gpt: GPTConfig
    audio: AudioConfig
    ablation: AblationConfig
    layout: TokenLayout
    audio_frames: int  # audio feature frames per window (``features.audio_frames``)

    @property
    def use_audio(self) -> bool:
        return not self.ablation.no_audio

    def tokenizer(self, name: str) -> TokenizerConfig:
        """The section of tokenizer ``name`` (one of :data:`TOKENIZERS`)."""
        if name not in TOKENIZERS:
            raise KeyError(f"unknown tokenizer {name!r}; tokenizers: {', '.join(TOKENIZERS)}")
        return getattr(self, name)

    @classmethod
    def from_dict(cls, cfg: dict) -> ModelConfig:
        """From a resolved config (:func:`load_config` / :func:`from_dict`)."""
        window = cfg["data"]["window"]
        petvae = PetVAEConfig.from_dict(cfg["petvae"])
        body = TokenizerConfig.from_dict(cfg["body"])
        hand = HandConfig.from_dict(cfg["hand"])
        transl = TranslConfig.from_dict(cfg["transl"])
        ablation = AblationConfig.from_dict(cfg["ablation"])
        return cls(
            name=cfg["name"],
            window=window,
            petvae=petvae,
            body=body,
            hand=hand,
            transl=transl,
            gpt=GPTConfig.from_dict(cfg["gpt"]),
            audio=AudioConfig.from_dict(cfg["audio"]),
            ablation=ablation,
            layout=TokenLayout.build(
                cfg.get("layout", "375"), window, petvae, body, hand, transl, ablation
            ),
            audio_frames=audio_frames(cfg),
        )


def model_config(cfg: dict) -> ModelConfig:
    """The typed view of a resolved config dict (:meth:`ModelConfig.from_dict`)."""
    return ModelConfig.from_dict(cfg)


def _plain(section: Any) -> dict:
    """A dataclass instance -> dict with lists (TOML / checkpoint form)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(section).items()}


# --- the config dict --------------------------------------------------------------------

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
    "petvae": _plain(PetVAEConfig()),
    "body": _plain(TokenizerConfig()),
    "hand": _plain(HandConfig()),
    "transl": _plain(TranslConfig()),
    "audio": _plain(AudioConfig()),
    "gpt": _plain(GPTConfig()),
    "ablation": _plain(AblationConfig()),
    "train": {
        "amp": False,  # bf16 autocast on CUDA
        "workers": 0,
        "log_every": 20,
    },
}


def _type_error(key: str, default: Any, v: Any) -> str | None:
    """Why ``v`` cannot replace ``default`` at ``key`` (None when it can)."""
    if key == "layout" and isinstance(v, int) and not isinstance(v, bool):
        return None  # `--set layout=525` parses as an integer (apply_layout makes it a string)
    if isinstance(default, bool):
        ok, want = isinstance(v, bool), "true or false"
    elif isinstance(default, int):
        ok, want = isinstance(v, int) and not isinstance(v, bool), "an integer"
    elif isinstance(default, float):
        ok, want = isinstance(v, (int, float)) and not isinstance(v, bool), "a number"
    elif isinstance(default, str):
        ok, want = isinstance(v, str), "a string"
    elif isinstance(default, list):
        ok, want = (
            isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool) for x in v),
            "a list of integers",
        )
    else:
        return None
    return None if ok else f"config key `{key}` must be {want}, got {v!r}"


def _merge(base: dict, over: dict, path: str = "") -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        key = f"{path}{k}"
        if k not in base:
            raise ConfigError(f"unknown config key `{key}`; known keys: {', '.join(sorted(base))}")
        if isinstance(base[k], dict):
            if not isinstance(v, dict):
                raise ConfigError(f"config key `{key}` must be a table")
            out[k] = _merge(base[k], v, key + ".")
        else:
            err = _type_error(key, base[k], v)
            if err:
                raise ConfigError(err)
            out[k] = v
    return out


def parse_override(s: str) -> dict:
    """``a.b=value`` -> ``{"a": {"b": value}}`` (value parsed as TOML, else a string)."""
    if "=" not in s:
        raise ConfigError(f"--set {s!r}: expected KEY=VALUE, e.g. gpt.layers=2")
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
            raise ConfigError(f"{path}: invalid TOML: {e}") from e
    try:
        cfg = _merge(DEFAULTS, raw)
        for o in overrides or []:
            cfg = _merge(cfg, parse_override(o))
    except ValueError as e:
        raise ConfigError(f"{path}: {e}") from e
    cfg = apply_layout(cfg)
    validate(cfg)
    return cfg


def load_section_config(name: str | Path, prefix: str) -> dict:
    """``configs/<prefix>_<name>.toml`` (or a path) as a dict: the evaluator (``eval``) and
    baseline (``baseline``) configs of ``ipmg eval`` / ``ipmg tables``."""
    p = Path(name)
    if not p.exists():
        p = CONFIG_DIR / f"{prefix}_{name}.toml"
    if not p.exists():
        raise ConfigError(f"{p}: no such config; use `small`, `paper` or a TOML path")
    with open(p, "rb") as f:
        try:
            return tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{p}: invalid TOML: {e}") from e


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


def downsampling(cfg: dict, name: str) -> int:
    """Frames per token of tokenizer ``name`` (:attr:`TokenizerConfig.downsampling`)."""
    down = 1
    for d in cfg[name]["down"]:
        down *= int(d)
    return down


def tokens_per_window(cfg: dict, name: str) -> int:
    return cfg["data"]["window"] // downsampling(cfg, name)


def validate(cfg: dict) -> None:
    t = int(cfg["data"]["window"])
    for name in TOKENIZERS:
        c = cfg[name]
        if len(c["mults"]) != len(c["down"]):
            raise ConfigError(f"`{name}.mults` and `{name}.down` must have the same length")
        d = downsampling(cfg, name)
        if t % d:
            raise ConfigError(
                f"`data.window` = {t} is not divisible by the `{name}` downsampling {d}"
            )
    if cfg["ablation"]["body_only"] and cfg["ablation"]["hand_only"]:
        raise ConfigError("`ablation.body_only` and `ablation.hand_only` exclude each other")
    n = {k: tokens_per_window(cfg, k) for k in TOKENIZERS}
    if cfg["layout"] == "375":
        if len(set(n.values())) != 1 or cfg["hand"]["both"]:
            raise ConfigError(
                '`layout = "375"`: all tokenizers must give the same number of tokens per window (same downsampling product) and `hand.both` must be false; use `layout = "525"` for the other layout'
            )
    elif cfg["layout"] == "525":
        if not (n["petvae"] == n["body"] == n["hand"] == 2 * n["transl"]):
            raise ConfigError(
                f'`layout = "525"`: tokens per window must be hands = body = pet = 2 x translation, got {n}'
            )
    else:
        raise ConfigError(f'`layout` must be "375" or "525", got {cfg["layout"]!r}')
    if cfg["gpt"]["width"] % cfg["gpt"]["heads"]:
        raise ConfigError("`gpt.width` must be divisible by `gpt.heads`")
    if not 0.0 <= float(cfg["gpt"]["corrupt"]) < 1.0:
        raise ConfigError(f"`gpt.corrupt` must be in [0, 1), got {cfg['gpt']['corrupt']!r}")
    for key, lo, hi in (
        ("cond_drop", 0.0, 1.0),
        ("guidance", 0.0, 20.0),
        ("drop_human", 0.0, 1.0),
        ("command_aux", 0.0, 100.0),
    ):
        v = float(cfg["gpt"][key])
        if not (lo <= v < hi):
            raise ConfigError(f"`gpt.{key}` must be in [{lo:g}, {hi:g}), got {cfg['gpt'][key]!r}")
    rw = float(cfg["gpt"]["response_weight"])
    if not (1.0 <= rw <= 100.0):
        raise ConfigError(f"`gpt.response_weight` must be in [1, 100], got {rw!r}")
    if cfg["gpt"]["positions"] not in ("absolute", "time"):
        raise ConfigError(
            f'`gpt.positions` must be "absolute" or "time", got {cfg["gpt"]["positions"]!r}'
        )
    a = cfg["audio"]
    if a["encoder"] not in ("linear", "conv"):
        raise ConfigError(f'`audio.encoder` must be "linear" or "conv", got {a["encoder"]!r}')
    if a["features"] not in ("logmel", "precomputed"):
        raise ConfigError(
            f"`audio.features` must be `logmel` or `precomputed`, got {a['features']!r}"
        )
    if a["features"] == "logmel" and int(a["feature_dim"]) != 80:
        raise ConfigError(
            '`audio.feature_dim` must be 80 (mel bands) with `audio.features = "logmel"`'
        )
    if a["features"] == "precomputed" and not (
        float(a["feature_rate"]) > 0 and float(a["window_rate"]) >= 0
    ):
        raise ConfigError("`audio.feature_rate` must be > 0 and `audio.window_rate` >= 0")
    if cfg["transl"]["frame"] not in ("pelvis", "window"):
        raise ConfigError(
            f'`transl.frame` must be "pelvis" or "window", got {cfg["transl"]["frame"]!r}'
        )
    if cfg["petvae"]["frame"] not in ("canonical", "dog"):
        raise ConfigError(
            f'`petvae.frame` must be "canonical" or "dog", got {cfg["petvae"]["frame"]!r}'
        )
    if cfg["data"]["source"] not in ("gt", "triangulated"):
        raise ConfigError("`data.source` must be `gt` or `triangulated`")
