"""Command following: does the generated dog carry out the human's commands (paper §6.6,
Table 6 "responsiveness")?

Two parts.

**A behaviour classifier** (:class:`BehaviourClassifier`) trained on ground-truth dog motion
and its per-frame ``behaviour`` labels (``gt/dog.npz``: stand, walk, trot, gallop, sit, down,
shake, turn, jump, tug). Its input is invariant to where the dog is and which way it faces, and
to its size: per frame the keypoints relative to the withers ground point ``(x_w, y_w, 0)``,
rotated about z into the dog's heading (TailBase -> Withers on the floor), divided by the
clip's body length ``L`` (median Withers-TailBase distance, metres); plus the withers velocity
in the dog's frame in body lengths per second and the yaw rate (rad/s). A dilated 1-D
convolutional net (receptive field ~2 s at 30 fps) gives per-frame logits. Its own accuracy on
val ground truth is always reported beside the numbers it produces.

**Events and control moments.** Every command of ``session.toml`` with an observable
target is an *event* at its ``start`` (s); its *response window* is ``[start, end + 4 s]``
(the synthetic behaviour model perceives after a per-dog latency of ~0.3-1.3 s and every
response starts within 1 s of perception; real trainers allow a few seconds). A command is
*carried out* (:func:`carried_out`) when, in the response window,

- sit / down / shake / turn around: the classifier labels the target behaviour for at least
  0.5 s (jump: 0.2 s, a hop is ~0.4 s in the air), and it was *not* already going on (under
  half of the second before ``start``): the onset is the reaction;
- come: the withers-pelvis floor distance drops by at least max(0.5 m, 30 %) of its value
  at ``start``; fetch: it grows by as much (the dog runs out to the throw);
- stay: the dog keeps its place: no locomotion label (walk, trot, gallop, turn, jump) in 80 %
  of the frames after ``end`` and the withers stays within one body length of where it was at
  ``end``;
- "good dog" has no observable target and is not scored.

*Control moments* are whole seconds ``t`` of the same clips with no command starting in
``[t - 4 s, t + 5 s]``; each command word's predicate evaluated there (with a response window
of the same 4 s length) gives its base rate: how often the dog "does it" anyway.

**Fidelity** of a generator = sum over events of (generated carried out - generated base rate
of the word) / the same sum for the ground-truth dog. 1: the generated dog reacts as often as
the real one beyond chance; 0: no more than at random moments. **Agreement**: the fraction of
events where the generated dog's dominant behaviour in the response window (the classifier's
most frequent label) equals the ground-truth dog's.
"""

from __future__ import annotations

import math
import pickle
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..features import FPS, PELVIS, WITHERS, resample_motion

#: label names of ``gt/dog.npz`` ``behaviour`` (crates/synth/src/dog.rs ``behaviour::NAMES``)
BEHAVIOURS = ("stand", "walk", "trot", "gallop", "sit", "down", "shake", "turn", "jump", "tug")
B = {n: i for i, n in enumerate(BEHAVIOURS)}
TAIL = 6
UNKNOWN = 255
#: labels that mean the dog moves from its place
LOCOMOTION = (B["walk"], B["trot"], B["gallop"], B["turn"], B["jump"])

#: response window after the command's end (s); lead-in needed before its start (s)
RESPONSE_S = 4.0
LEAD_S = 1.0
#: control moments: no command starting in [t - CONTROL_BEFORE_S, t + CONTROL_AFTER_S]
CONTROL_BEFORE_S = 4.0
CONTROL_AFTER_S = RESPONSE_S + 1.0
#: a behaviour is carried out when labelled this long in the response window (s)
MIN_BEHAVIOUR_S = 0.5
MIN_JUMP_S = 0.2
#: "come": the floor distance drops by at least max(COME_MIN_M, COME_FRACTION x start distance)
COME_MIN_M = 0.5
COME_FRACTION = 0.3
#: "stay": at most this fraction of locomotion frames, displacement below one body length
STAY_MAX_MOVING = 0.2

#: command word -> ("label", target label) | ("come" | "fetch" | "stay", -)
TARGETS: dict[str, tuple[str, int]] = {
    "sit": ("label", B["sit"]),
    "down": ("label", B["down"]),
    "shake": ("label", B["shake"]),
    "turn around": ("label", B["turn"]),
    "jump": ("label", B["jump"]),
    "fetch": ("fetch", -1),
    "come": ("come", -1),
    "stay": ("stay", -1),
}
MODALITIES = ("voice", "gesture", "both")


class ReactionError(ValueError):
    pass


# ----------------------------------------------------------------------------- features
def dog_frame_features(kp: np.ndarray, fps: float = FPS) -> np.ndarray:
    """(N, T, 20, 3) dog keypoints (metres, z up, floor at z = 0) -> (N, T, 64) features:
    60 = keypoints relative to (x_w, y_w, 0) in the dog's heading frame / body length L,
    3 = withers velocity in the heading frame (L/s), 1 = yaw rate (rad/s). Invariant to a
    rotation about z and a translation on the floor; NaN -> 0."""
    kp = np.nan_to_num(np.asarray(kp, np.float64))
    n, t = kp.shape[:2]
    w = kp[:, :, WITHERS]  # (N,T,3)
    fwd = w[..., :2] - kp[:, :, TAIL, :2]  # (N,T,2)
    yaw = np.arctan2(fwd[..., 1], fwd[..., 0])  # (N,T)
    length = np.linalg.norm(kp[:, :, WITHERS] - kp[:, :, TAIL], axis=-1)  # (N,T)
    L = np.maximum(np.median(length, axis=1), 1e-3)[:, None, None]  # (N,1,1)
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]  # (N,T,1)
    rel = kp.copy()
    rel[..., :2] -= w[:, :, None, :2]
    x, y = rel[..., 0], rel[..., 1]
    local = np.stack([c * x + s * y, -s * x + c * y, rel[..., 2]], -1) / L[..., None]  # (N,T,20,3)
    dw = np.diff(w, axis=1, prepend=w[:, :1]) * fps  # (N,T,3) m/s
    dwx, dwy = dw[..., 0], dw[..., 1]
    vel = (
        np.stack(
            [c[..., 0] * dwx + s[..., 0] * dwy, -s[..., 0] * dwx + c[..., 0] * dwy, dw[..., 2]], -1
        )
        / L
    )  # (N,T,3)
    dyaw = np.diff(yaw, axis=1, prepend=yaw[:, :1])
    dyaw = (dyaw + np.pi) % (2 * np.pi) - np.pi
    out = np.concatenate([local.reshape(n, t, 60), vel, (dyaw * fps)[..., None]], -1)
    return np.clip(out, -50.0, 50.0).astype(np.float32)


class BehaviourNet(nn.Module):
    """Per-frame behaviour logits: (B, T, 64) -> (B, T, classes); dilated residual convs."""

    def __init__(
        self,
        cin: int = 64,
        ch: int = 64,
        classes: int = len(BEHAVIOURS),
        dilations: tuple[int, ...] = (1, 2, 4, 8),
    ) -> None:
        super().__init__()
        self.inp = nn.Conv1d(cin, ch, 3, padding=1)
        self.blocks = nn.ModuleList(nn.Conv1d(ch, ch, 3, padding=d, dilation=d) for d in dilations)
        self.norms = nn.ModuleList(nn.GroupNorm(8, ch) for _ in dilations)
        self.out = nn.Conv1d(ch, classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.inp(x.transpose(1, 2))  # (B,ch,T)
        for conv, norm in zip(self.blocks, self.norms):
            h = h + conv(F.silu(norm(h)))  # (B,ch,T)
        return self.out(F.silu(h)).transpose(1, 2)  # (B,T,classes)


@dataclass
class ClassifierConfig:
    channels: int = 48
    epochs: int = 12
    lr: float = 3e-3
    batch: int = 32
    #: at most this many training windows (a random subset; the classifier needs variety, not volume)
    max_windows: int = 600
    seed: int = 0


class BehaviourClassifier:
    """The behaviour classifier: feature normalisation + :class:`BehaviourNet`."""

    def __init__(self, cfg: ClassifierConfig | None = None) -> None:
        self.cfg = cfg or ClassifierConfig()
        self.net = BehaviourNet(ch=self.cfg.channels)
        self.mean = np.zeros(64, np.float32)
        self.std = np.ones(64, np.float32)
        self.info: dict[str, Any] = {}

    def _x(self, dogs: np.ndarray, fps: float) -> torch.Tensor:
        return torch.from_numpy((dog_frame_features(dogs, fps) - self.mean) / self.std)

    @classmethod
    def fit(
        cls,
        dogs: np.ndarray,
        labels: np.ndarray,
        cfg: ClassifierConfig | None = None,
        fps: float = FPS,
    ) -> BehaviourClassifier:
        """``dogs`` (N, T, 20, 3), ``labels`` (N, T) uint8 (255 = unknown / padding)."""
        self = cls(cfg)
        labels = np.asarray(labels)
        ok = labels != UNKNOWN
        if not ok.any():
            raise ReactionError(
                "no behaviour labels in the training windows (gt/dog.npz `behaviour`); the behaviour classifier needs ground truth"
            )
        if len(dogs) > self.cfg.max_windows:
            pick = np.sort(
                np.random.default_rng(self.cfg.seed).choice(
                    len(dogs), self.cfg.max_windows, replace=False
                )
            )
            dogs, labels, ok = dogs[pick], labels[pick], ok[pick]
        feats = dog_frame_features(dogs, fps)
        self.mean = feats[ok].mean(0)
        self.std = feats[ok].std(0) + 1e-3
        x = torch.from_numpy((feats - self.mean) / self.std)  # (N,T,64)
        y = torch.from_numpy(np.where(ok, labels, -100).astype(np.int64))  # (N,T)
        # class weights: sqrt of inverse frequency (rare commands like jump are a few frames)
        counts = np.bincount(labels[ok].astype(np.int64), minlength=len(BEHAVIOURS)).astype(
            np.float64
        )
        wts = np.where(counts > 0, 1.0 / np.sqrt(np.maximum(counts, 1.0)), 0.0)
        wts = wts / (wts[counts > 0].mean() if (counts > 0).any() else 1.0)
        weight = torch.tensor(wts, dtype=torch.float32)
        g = torch.Generator().manual_seed(self.cfg.seed)
        torch.manual_seed(self.cfg.seed)
        opt = torch.optim.AdamW(self.net.parameters(), lr=self.cfg.lr, weight_decay=1e-4)
        steps = max(1, math.ceil(len(x) / self.cfg.batch)) * self.cfg.epochs
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
        self.net.train()
        for _ in range(self.cfg.epochs):
            perm = torch.randperm(len(x), generator=g)
            for i in range(0, len(x), self.cfg.batch):
                idx = perm[i : i + self.cfg.batch]
                logits = self.net(x[idx])  # (b,T,C)
                loss = F.cross_entropy(
                    logits.reshape(-1, logits.shape[-1]),
                    y[idx].reshape(-1),
                    weight=weight,
                    ignore_index=-100,
                )
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
        self.net.eval()
        self.info["train_accuracy"] = self.accuracy(dogs, labels, fps)
        self.info["train_frames"] = int(ok.sum())
        return self

    @torch.no_grad()
    def predict(self, dogs: np.ndarray, fps: float = FPS) -> np.ndarray:
        """(N, T, 20, 3) -> (N, T) int64 labels (index into :data:`BEHAVIOURS`)."""
        self.net.eval()
        out = []
        x = self._x(np.asarray(dogs), fps)
        for i in range(0, len(x), 64):
            out.append(self.net(x[i : i + 64]).argmax(-1).numpy())
        return np.concatenate(out) if out else np.zeros(np.asarray(dogs).shape[:2], np.int64)

    def accuracy(self, dogs: np.ndarray, labels: np.ndarray, fps: float = FPS) -> float:
        """Frame accuracy over the labelled frames."""
        labels = np.asarray(labels)
        ok = labels != UNKNOWN
        if not ok.any():
            return float("nan")
        return float((self.predict(dogs, fps)[ok] == labels[ok]).mean())

    def save(self, path: str | Path) -> None:
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp")
        torch.save(
            {
                "config": asdict(self.cfg),
                "state": self.net.state_dict(),
                "mean": self.mean,
                "std": self.std,
                "info": self.info,
            },
            tmp,
        )
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> BehaviourClassifier:
        try:
            d = torch.load(path, map_location="cpu", weights_only=False)
            self = cls(ClassifierConfig(**d["config"]))
            self.net.load_state_dict(d["state"])
        except (
            OSError,
            KeyError,
            RuntimeError,
            TypeError,
            EOFError,
            ValueError,
            pickle.UnpicklingError,
        ) as e:
            raise ReactionError(
                f"{path}: not a behaviour classifier ({e}); train one with `ipmg eval reaction --data D --out DIR`"
            ) from e
        self.mean, self.std, self.info = d["mean"], d["std"], d.get("info", {})
        self.net.eval()
        return self


# ----------------------------------------------------------------------------- events
@dataclass
class Event:
    """One command in a track's time (s from the track's frame 0)."""

    word: str
    modality: str
    start: float
    end: float
    complied: bool
    session: str


@dataclass
class Track:
    """One clip to score: ground truth and generated dogs in the same frame as the human
    pelvis, all at :data:`FPS`. ``gen`` (S, T, 20, 3): S samples (seeds)."""

    name: str
    gt: np.ndarray  # (T,20,3)
    gen: np.ndarray | None  # (S,T,20,3)
    pelvis: np.ndarray  # (T,3)
    valid: np.ndarray  # (T,) bool
    events: list[Event] = field(default_factory=list)
    controls: list[float] = field(default_factory=list)


def control_moments(
    duration: float, valid_s: float, command_starts: Iterable[float], step: float = 1.0
) -> list[float]:
    """Whole seconds ``t`` in ``[LEAD_S, valid_s - RESPONSE_S]`` with no command start in
    ``[t - CONTROL_BEFORE_S, t + CONTROL_AFTER_S]`` (times relative to the clip; ``command_starts``
    in the same time, including commands outside the clip)."""
    starts = list(command_starts)
    out = []
    t = LEAD_S
    while t <= min(duration, valid_s) - RESPONSE_S:
        if all(not (t - CONTROL_BEFORE_S <= s <= t + CONTROL_AFTER_S) for s in starts):
            out.append(float(t))
        t += step
    return out


def _frames(a: float, b: float, n: int) -> slice:
    return slice(max(0, round(a * FPS)), min(n, round(b * FPS)))


def carried_out(
    word: str, start: float, end: float, labels: np.ndarray, dog: np.ndarray, pelvis: np.ndarray
) -> bool | None:
    """Whether ``word`` (command at [start, end] s) is carried out by a dog with per-frame
    ``labels`` (T,), keypoints ``dog`` (T, 20, 3) and the human ``pelvis`` (T, 3) at
    :data:`FPS` (module docstring); None when the word has no observable target."""
    if word not in TARGETS:
        return None
    kind, target = TARGETS[word]
    n = len(labels)
    resp = _frames(start, end + RESPONSE_S, n)
    if resp.stop - resp.start < 2:
        return None
    if kind == "label":
        need = (MIN_JUMP_S if target == B["jump"] else MIN_BEHAVIOUR_S) * FPS
        during = int((labels[resp] == target).sum())
        pre = labels[_frames(start - 1.0, start, n)]
        already = pre.size > 0 and (pre == target).mean() >= 0.5
        return bool(during >= need and not already)
    w = np.nan_to_num(dog[:, WITHERS])
    if kind in ("come", "fetch"):
        d = np.linalg.norm(w[:, :2] - pelvis[:, :2], axis=-1)
        i0 = min(max(0, round(start * FPS)), n - 1)
        change = d[i0] - d[resp].min() if kind == "come" else d[resp].max() - d[i0]
        return bool(change >= max(COME_MIN_M, COME_FRACTION * d[i0]))
    # stay: after the command's end, keep the place
    after = _frames(end, end + RESPONSE_S, n)
    if after.stop - after.start < 2:
        return None
    body = float(np.median(np.linalg.norm(np.nan_to_num(dog[:, WITHERS] - dog[:, TAIL]), axis=-1)))
    moving = np.isin(labels[after], LOCOMOTION).mean()
    disp = np.linalg.norm(w[after, :2] - w[after.start, :2], axis=-1).max()
    return bool(moving <= STAY_MAX_MOVING and disp < max(body, 1e-3))


def dominant(labels: np.ndarray, start: float, end: float) -> int:
    seg = labels[_frames(start, end + RESPONSE_S, len(labels))]
    return int(np.bincount(seg, minlength=len(BEHAVIOURS)).argmax()) if seg.size else -1


# ----------------------------------------------------------------------------- scoring
def _rates(hits: list[tuple[str, str, float]]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for word in sorted({w for w, _, _ in hits}):
        vals = [h for w, _, h in hits if w == word]
        out[word] = {"rate": float(np.mean(vals)), "n": len(vals)}
    return out


def score_tracks(clf: BehaviourClassifier, tracks: list[Track]) -> dict[str, Any]:
    """Reaction report of ``tracks`` (:func:`score_tracks` docs in the module docstring):
    per word and modality the carried-out rate of the generated samples, of the ground truth,
    and both at control moments; fidelity (overall, per modality, per seed) and agreement."""
    have_gen = any(t.gen is not None for t in tracks)
    seeds = max((t.gen.shape[0] for t in tracks if t.gen is not None), default=0)
    # labels per track: gt (T,), gen (S,T)
    gt_lab = [clf.predict(t.gt[None])[0] for t in tracks]
    gen_lab = [clf.predict(t.gen) if t.gen is not None else None for t in tracks]
    # control base rates per word: gt, gen per seed
    ctrl_gt: dict[str, list[float]] = {w: [] for w in TARGETS}
    ctrl_gen: dict[str, list[list[float]]] = {w: [[] for _ in range(seeds)] for w in TARGETS}
    for ti, t in enumerate(tracks):
        for c in t.controls:
            for word in TARGETS:
                h = carried_out(word, c, c, gt_lab[ti], t.gt, t.pelvis)
                if h is not None:
                    ctrl_gt[word].append(float(h))
                if gen_lab[ti] is not None:
                    for s in range(seeds):
                        h = carried_out(word, c, c, gen_lab[ti][s], t.gen[s], t.pelvis)
                        if h is not None:
                            ctrl_gen[word][s].append(float(h))
    base_gt = {w: float(np.mean(v)) if v else 0.0 for w, v in ctrl_gt.items()}
    base_gen = [
        {w: float(np.mean(v[s])) if v[s] else 0.0 for w, v in ctrl_gen.items()}
        for s in range(seeds)
    ]
    rows: list[dict[str, Any]] = []
    for ti, t in enumerate(tracks):
        for e in t.events:
            g = carried_out(e.word, e.start, e.end, gt_lab[ti], t.gt, t.pelvis)
            if g is None:
                continue
            row: dict[str, Any] = {
                "session": e.session,
                "track": t.name,
                "word": e.word,
                "modality": e.modality,
                "start": e.start,
                "end": e.end,
                "complied": e.complied,
                "gt": float(g),
                "gt_dominant": BEHAVIOURS[dominant(gt_lab[ti], e.start, e.end)],
            }
            if gen_lab[ti] is not None:
                hits = [
                    carried_out(e.word, e.start, e.end, gen_lab[ti][s], t.gen[s], t.pelvis)
                    for s in range(seeds)
                ]
                row["gen"] = [float(bool(h)) for h in hits]
                dom = [dominant(gen_lab[ti][s], e.start, e.end) for s in range(seeds)]
                row["gen_dominant"] = [BEHAVIOURS[d] for d in dom]
            rows.append(row)
    if not rows:
        raise ReactionError(
            "no scorable command events (sit, down, shake, turn around, jump, fetch, come, stay) with a full response window in these clips; use longer clips or sessions of the `commanding` / `calling` categories"
        )
    report: dict[str, Any] = {
        "classifier": dict(clf.info),
        "events": len(rows),
        "control_moments": sum(len(t.controls) for t in tracks),
        "seeds": seeds,
        "base_rate_gt": base_gt,
        "base_rate_gen": {w: float(np.mean([b[w] for b in base_gen])) for w in TARGETS}
        if seeds
        else {},
        "per_word": {},
        "per_modality": {},
    }

    def fidelity(sel: list[dict], s: int) -> float:
        num = sum(r["gen"][s] - base_gen[s][r["word"]] for r in sel)
        den = sum(r["gt"] - base_gt[r["word"]] for r in sel)
        return float(num / den) if den > 0 else float("nan")

    for key, groups in (
        ("per_word", sorted({r["word"] for r in rows})),
        ("per_modality", MODALITIES),
    ):
        for grp in groups:
            sel = [r for r in rows if (r["word"] if key == "per_word" else r["modality"]) == grp]
            if not sel:
                continue
            cell: dict[str, Any] = {"n": len(sel), "gt": float(np.mean([r["gt"] for r in sel]))}
            if key == "per_word":
                cell["gt_control"] = base_gt[grp]
            if have_gen:
                cell["gen"] = float(np.mean([np.mean(r["gen"]) for r in sel]))
                if key == "per_word":
                    cell["gen_control"] = report["base_rate_gen"][grp]
                per_seed = [fidelity(sel, s) for s in range(seeds)]
                cell["fidelity"] = float(np.mean(per_seed))
            report[key][grp] = cell
    if have_gen:
        per_seed = [fidelity(rows, s) for s in range(seeds)]
        report["fidelity_per_seed"] = per_seed
        report["fidelity"] = float(np.mean(per_seed))
        report["fidelity_ci95"] = _ci95(per_seed)
        agree = [
            np.mean([r["gen_dominant"][s] == r["gt_dominant"] for r in rows]) for s in range(seeds)
        ]
        report["agreement"] = float(np.mean(agree))
        report["agreement_ci95"] = _ci95([float(a) for a in agree])
    report["rows"] = rows
    return report


def per_session(report: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """The report's scored events grouped by session, in time order, each ``word``, ``start``,
    ``end`` (s), ``modality``, ``gt`` (the ground-truth dog carried it out: 0/1), ``gen`` (per
    sample 0/1) and the dominant behaviours: what ``ipet view`` draws under each command mark
    (``<session>/generated/<name>_reaction.json``, docs/FORMATS.md)."""
    out: dict[str, list[dict[str, Any]]] = {}
    for r in report.get("rows", []):
        ev = {
            k: r[k]
            for k in (
                "word",
                "start",
                "end",
                "modality",
                "gt",
                "gen",
                "gt_dominant",
                "gen_dominant",
            )
            if k in r
        }
        out.setdefault(r["session"], []).append(ev)
    for evs in out.values():
        evs.sort(key=lambda e: e["start"])
    return out


def _ci95(x: list[float]) -> float:
    from .metrics import mean_ci95

    return float(mean_ci95(np.asarray(x, np.float64))[1]) if len(x) > 1 else 0.0


# ----------------------------------------------------------------------------- tracks
def _session_commands(session_root: Path) -> list[dict]:
    import tomllib

    path = session_root / "session.toml"
    try:
        info = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ReactionError(f"{path}: cannot read the session's commands ({e})") from e
    return list(info.get("commands", []))


def _event(c: dict, offset: float, session: str) -> Event:
    return Event(
        str(c["word"]),
        str(c.get("modality", "both")),
        float(c["start"]) - offset,
        float(c["end"]) - offset,
        bool(c.get("complied", False)),
        session,
    )


def window_tracks(windows: Any, data: str | Path, gen: np.ndarray | None = None) -> list[Track]:
    """Tracks from :class:`ipmg.windows.Windows` (canonical frame, :data:`FPS`) and generated
    samples ``gen`` (S, N, T, 20, 3) for those windows. Each command is scored once, in the
    window that holds its response window with the longest lead-in (at least :data:`LEAD_S`);
    control moments are taken from every window."""
    from ..data import load_dataset

    ds = load_dataset(data)
    a = windows.arrays
    n, t = a["mask"].shape
    if gen is not None and (gen.ndim != 5 or gen.shape[1:] != (n, t, 20, 3)):
        raise ReactionError(
            f"generated dog motion has shape {tuple(gen.shape)}, expected (seeds, {n}, {t}, 20, 3) for the windows"
        )
    by_session: dict[str, list[int]] = {}
    for i, m in enumerate(windows.meta):
        by_session.setdefault(m["session"], []).append(i)
    tracks: list[Track | None] = [None] * n
    for sid, idx in by_session.items():
        cmds = _session_commands(ds.session(sid).root)
        for i in idx:
            m = windows.meta[i]
            off = m["start"] / FPS
            tracks[i] = Track(
                name=f"{sid}@{m['start']}",
                gt=a["dog"][i],
                gen=None if gen is None else gen[:, i],
                pelvis=a["body_pos"][i, :, PELVIS],
                valid=a["mask"][i] > 0,
                controls=control_moments(
                    t / FPS, m["frames"] / FPS, [float(c["start"]) - off for c in cmds]
                ),
            )
        for c in cmds:
            best, lead = None, -1.0
            for i in idx:
                m = windows.meta[i]
                off = m["start"] / FPS
                s, e = float(c["start"]) - off, float(c["end"]) - off
                if s >= LEAD_S and e + RESPONSE_S <= m["frames"] / FPS and s > lead:
                    best, lead = i, s
            if best is not None:
                tracks[best].events.append(_event(c, windows.meta[best]["start"] / FPS, sid))  # type: ignore[union-attr]
    return [tr for tr in tracks if tr is not None]


def session_tracks(data: str | Path, sessions: list[str], generated: str = "ipmg") -> list[Track]:
    """Tracks of whole sessions in world coordinates: ``gt/dog.npz`` ``keypoints``,
    ``gt/human.npz`` pelvis and ``generated/<generated>.npz`` ``keypoints`` ((S, F, 20, 3) or
    (F, 20, 3), written by ``ipet generate``), resampled to :data:`FPS`; sessions without
    the generated file are skipped."""
    from ..data import load_dataset

    ds = load_dataset(data)
    out = []
    for sid in sessions:
        s = ds.session(sid)
        path = s.root / "generated" / f"{generated}.npz"
        if not path.exists():
            continue
        with np.load(path) as z:
            if "keypoints" not in z.files:
                raise ReactionError(
                    f"{path}: no array `keypoints`; expected (samples, frames, 20, 3) from `ipet generate`"
                )
            g = z["keypoints"].astype(np.float32)
        g = g[None] if g.ndim == 3 else g
        d = s.gt("dog")["keypoints"]
        if g.ndim != 4 or g.shape[1:] != d.shape:
            raise ReactionError(
                f"{path}: `keypoints` has shape {g.shape}, expected (samples, {', '.join(map(str, d.shape))}) like gt/dog.npz"
            )
        pel = s.gt("human")["joints"][:, PELVIS]
        gt = resample_motion(d, s.fps)
        gen = np.stack([resample_motion(x, s.fps) for x in g])
        pel = resample_motion(pel, s.fps)
        cmds = _session_commands(s.root)
        dur = gt.shape[0] / FPS
        tr = Track(
            sid,
            gt,
            gen,
            pel,
            np.ones(gt.shape[0], bool),
            [],
            control_moments(dur, dur, [float(c["start"]) for c in cmds]),
        )
        tr.events = [
            _event(c, 0.0, sid)
            for c in cmds
            if float(c["start"]) >= LEAD_S and float(c["end"]) + RESPONSE_S <= dur
        ]
        out.append(tr)
    if not out:
        raise ReactionError(
            f"{data}: no session has generated/{generated}.npz; run `ipet generate --human <session>` first"
        )
    return out


def fit_classifier(
    train_windows: Any, val_windows: Any | None = None, cfg: ClassifierConfig | None = None
) -> BehaviourClassifier:
    """Train on the windows' ground-truth dogs and ``behaviour`` labels; records train and
    (with ``val_windows``) val frame accuracy and the majority-class rate in ``info``."""
    a = train_windows.arrays
    lab = np.where(a["mask"] > 0, a["behaviour"], UNKNOWN).astype(np.uint8)
    clf = BehaviourClassifier.fit(a["dog"], lab, cfg)
    if val_windows is not None:
        v = val_windows.arrays
        vl = np.where(v["mask"] > 0, v["behaviour"], UNKNOWN).astype(np.uint8)
        clf.info["val_accuracy"] = clf.accuracy(v["dog"], vl)
        ok = vl != UNKNOWN
        clf.info["val_majority_rate"] = (
            float(np.bincount(vl[ok].astype(np.int64)).max() / max(1, ok.sum()))
            if ok.any()
            else float("nan")
        )
    return clf


@torch.no_grad()
def posture_survival(
    clf: BehaviourClassifier, petvae: Any, windows: Any, batch: int = 64
) -> dict[str, float]:
    """Do postures survive the PetVAE? The classifier's frame accuracy on the windows' ground
    truth and on the same dogs passed through the PetVAE's codes (pose reconstructed, true
    translation added back, a ``size_norm`` pose scaled to the window's dog), and their ratio."""
    a = windows.arrays
    rec = []
    for i in range(0, len(windows), batch):
        pet = torch.as_tensor(a["pet"][i : i + batch])
        size = torch.as_tensor(a["bones"][i : i + batch]).sum(-1)  # (b,) the dog's own size
        rec.append(petvae.reconstruct(pet, size)[0].numpy())
    dog_rec = np.concatenate(rec) + (a["dog"] - a["pet"])  # (N,T,20,3) true translation added back
    lab = np.where(a["mask"] > 0, a["behaviour"], UNKNOWN).astype(np.uint8)
    orig, recon = clf.accuracy(a["dog"], lab), clf.accuracy(dog_rec, lab)
    return {
        "accuracy_gt": orig,
        "accuracy_petvae": recon,
        "ratio": recon / orig if orig > 0 else float("nan"),
    }


def markdown(report: dict[str, Any], title: str = "Reaction to commands") -> str:
    """Per-word and per-modality table of one report."""
    c = report["classifier"]
    lines = [
        f"## {title}",
        "",
        (
            f"{report['events']} command events, {report['control_moments']} control moments, {report['seeds']} samples each; "
            f"behaviour classifier val frame accuracy {c.get('val_accuracy', float('nan')):.3f} (majority class {c.get('val_majority_rate', float('nan')):.3f})."
        ),
        "",
    ]
    ps = report.get("posture_survival")
    if ps:
        lines += [
            f"Postures through the PetVAE: classifier accuracy {ps['accuracy_gt']:.3f} on ground truth, {ps['accuracy_petvae']:.3f} on the same dogs through the PetVAE's codes (ratio {ps['ratio']:.2f}).",
            "",
        ]
    if "fidelity" in report:
        lines += [
            f"**Fidelity {report['fidelity']:.2f} ± {report['fidelity_ci95']:.2f}**, agreement of the dominant behaviour {report['agreement']:.2f} ± {report['agreement_ci95']:.2f}.",
            "",
        ]
    lines += [
        "| command | events | generated | generated at control | ground truth | ground truth at control | fidelity |",
        "|---|---|---|---|---|---|---|",
    ]
    for w, cell in report["per_word"].items():
        lines.append(
            f"| {w} | {cell['n']} | {cell.get('gen', float('nan')):.2f} | {cell.get('gen_control', float('nan')):.2f} | {cell['gt']:.2f} | {cell['gt_control']:.2f} | {cell.get('fidelity', float('nan')):.2f} |"
        )
    lines += [
        "",
        "| modality | events | generated | ground truth | fidelity |",
        "|---|---|---|---|---|",
    ]
    for m, cell in report["per_modality"].items():
        lines.append(
            f"| {m} | {cell['n']} | {cell.get('gen', float('nan')):.2f} | {cell['gt']:.2f} | {cell.get('fidelity', float('nan')):.2f} |"
        )
    lines.append("")
    return "\n".join(lines)
