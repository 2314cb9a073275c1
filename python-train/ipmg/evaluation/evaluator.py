"""The motion evaluator: trains its feature networks once on real clips, then scores
generated dog motion with FID_k, FID_s, Div_k, Div_s, R-precision (hand, body), each over
several seeds with a 95 % confidence interval.

Arrays (all NumPy):

- dog motion (N, T, 20, 3) in metres, normalised as the training data (30 fps);
- mask (N, T) bool: valid (not zero-padded) frames;
- hand (N, T, Dh) and body (N, T, Db): the human conditions the R-precision retrieves;
- dog_id (N,) int: identity class of each clip, 0..n_classes-1.
"""

from __future__ import annotations

import math
import pickle
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
import torch

from ..runutil import one_cycle
from .features import kinetic_features
from .metrics import diversity, frechet_distance, mean_ci95, r_precision
from .nets import DogIdentityClassifier, Embedder, info_nce

#: kinetic energies enter FID_k / Div_k as log(KIN_FLOOR + energy): jittery generations have
#: acceleration energies orders of magnitude above real motion, and raw energies would let a
#: single such clip dominate the Gaussian fit.
KIN_FLOOR = 1e-3

METRICS = ("fid_k", "fid_s", "rprec_hand", "rprec_body", "div_k", "div_s")


class EvalError(ValueError):
    """Invalid evaluator input (a message naming the array and what to do)."""


@dataclass
class EvalClips:
    """Real clips: what the evaluator trains on and the reference generated motion is scored against."""

    dog: np.ndarray
    mask: np.ndarray
    dog_id: np.ndarray
    hand: np.ndarray
    body: np.ndarray

    def __post_init__(self) -> None:
        self.dog = np.asarray(self.dog, np.float32)
        self.mask = np.asarray(self.mask, bool)
        self.dog_id = np.asarray(self.dog_id, np.int64)
        self.hand = np.asarray(self.hand, np.float32)
        self.body = np.asarray(self.body, np.float32)
        n, t = self.mask.shape if self.mask.ndim == 2 else (-1, -1)
        if self.dog.ndim != 4 or self.dog.shape[2:] != (20, 3) or self.dog.shape[:2] != (n, t):
            raise EvalError(
                f"dog must be (N, T, 20, 3) matching mask {self.mask.shape}, got {self.dog.shape}"
            )
        for name in ("hand", "body"):
            a = getattr(self, name)
            if a.ndim != 3 or a.shape[:2] != (n, t):
                raise EvalError(f"{name} must be (N={n}, T={t}, D), got {a.shape}")
        if self.dog_id.shape != (n,):
            raise EvalError(f"dog_id must be ({n},), got {self.dog_id.shape}")

    def __len__(self) -> int:
        return int(self.mask.shape[0])

    def subset(self, idx: np.ndarray) -> EvalClips:
        return EvalClips(
            self.dog[idx], self.mask[idx], self.dog_id[idx], self.hand[idx], self.body[idx]
        )

    def save(self, path: str | Path) -> None:
        np.savez_compressed(
            path, dog=self.dog, mask=self.mask, dog_id=self.dog_id, hand=self.hand, body=self.body
        )

    @staticmethod
    def load(path: str | Path) -> EvalClips:
        with np.load(path) as z:
            missing = [k for k in ("dog", "mask", "dog_id", "hand", "body") if k not in z.files]
            if missing:
                raise EvalError(f"{path}: missing arrays {missing}; write it with EvalClips.save")
            return EvalClips(z["dog"], z["mask"], z["dog_id"], z["hand"], z["body"])


def eval_clips(w: Any, dog_index: dict[str, int], dog: np.ndarray | None = None) -> EvalClips:
    """Windows (:class:`ipmg.windows.Windows`) -> :class:`EvalClips`; ``dog`` replaces the motion."""
    a = w.arrays
    n, t = a["mask"].shape
    hand = np.concatenate(
        [a["hand_rot"].reshape(n, t, -1), a["hand_pos"].reshape(n, t, -1)], -1
    )  # (N, T, Dh)
    body = np.concatenate(
        [a["body_rot"].reshape(n, t, -1)[:, :, 3:], a["body_pos"].reshape(n, t, -1)], -1
    )  # (N, T, Db)
    ids = np.array([dog_index[m["dog"]] for m in w.meta], np.int64)  # (N,)
    return EvalClips(a["dog"] if dog is None else dog, a["mask"] > 0, ids, hand, body)


@dataclass
class EvalConfig:
    """Evaluator sizes and training settings (configs/eval_small.toml, eval_paper.toml)."""

    n_classes: int = 12
    channels: int = 512  # Appendix F: 4 residual blocks, 512 channels
    blocks: int = 4
    epochs: int = 60
    batch: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    emb_channels: int = 256
    emb_blocks: int = 4
    emb_dim: int = 128
    emb_epochs: int = 60
    temperature: float = 0.1
    pool: int = 32  # R-precision: top-3 among pools of 32 (Guo et al. 2022)
    top_k: int = 3
    div_pairs: int = 300
    repeats: int = 5
    fps: float = 30.0
    seed: int = 0

    @staticmethod
    def from_toml(path: str | Path, **overrides: Any) -> EvalConfig:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
        raw = raw.get("eval", raw)
        known = {f.name for f in fields(EvalConfig)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise EvalError(f"{path}: unknown evaluator settings {unknown}; known: {sorted(known)}")
        raw.update({k: v for k, v in overrides.items() if v is not None})
        return EvalConfig(**raw)


@dataclass
class _Norm:
    mean: np.ndarray
    std: np.ndarray

    @staticmethod
    def fit(x: np.ndarray, mask: np.ndarray | None = None) -> _Norm:
        flat = x.reshape(-1, x.shape[-1]) if mask is None else x[mask]
        flat = flat.reshape(-1, x.shape[-1]).astype(np.float64)
        return _Norm(
            flat.mean(0).astype(np.float32), np.maximum(flat.std(0), 1e-6).astype(np.float32)
        )

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32)


def _seed_all(seed: int) -> torch.Generator:
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


@dataclass
class Evaluator:
    """Feature networks plus the normalisation statistics of the real training clips."""

    config: EvalConfig
    classifier: DogIdentityClassifier
    hand_enc: Embedder
    dog_enc_hand: Embedder
    body_enc: Embedder
    dog_enc_body: Embedder
    norms: dict[str, _Norm]
    history: dict[str, list[float]] = field(default_factory=dict)

    # ---------------------------------------------------------------- training
    @staticmethod
    def fit(train: EvalClips, config: EvalConfig, log: Any = None) -> Evaluator:
        """Train the identity classifier and the two contrastive pairs on real clips."""
        cfg = config
        if train.dog_id.min() < 0 or train.dog_id.max() >= cfg.n_classes:
            raise EvalError(
                f"dog_id values must lie in 0..{cfg.n_classes - 1} (n_classes), got {train.dog_id.min()}..{train.dog_id.max()}"
            )
        n, t = train.mask.shape
        dog = train.dog.reshape(n, t, 60)
        norms = {
            "dog": _Norm.fit(dog, train.mask),
            "hand": _Norm.fit(train.hand, train.mask),
            "body": _Norm.fit(train.body, train.mask),
        }
        kin = np.log(KIN_FLOOR + kinetic_features(train.dog, train.mask, cfg.fps))
        norms["kinetic"] = _Norm.fit(kin)
        gen = _seed_all(cfg.seed)
        clf = DogIdentityClassifier(cfg.n_classes, 60, cfg.channels, cfg.blocks)
        hist: dict[str, list[float]] = {}
        x = torch.from_numpy(norms["dog"](dog) * train.mask[..., None])
        m = torch.from_numpy(train.mask)
        y = torch.from_numpy(train.dog_id)
        hist["classifier_loss"] = _train(
            clf,
            cfg.epochs,
            cfg,
            gen,
            n,
            lambda idx: torch.nn.functional.cross_entropy(clf(x[idx], m[idx]), y[idx]),
            log,
            "classifier",
        )
        hand = torch.from_numpy(norms["hand"](train.hand) * train.mask[..., None])
        body = torch.from_numpy(norms["body"](train.body) * train.mask[..., None])
        encs = {}
        for name, cond in (("hand", hand), ("body", body)):
            ce = Embedder(cond.shape[-1], cfg.emb_channels, cfg.emb_blocks, cfg.emb_dim)
            de = Embedder(60, cfg.emb_channels, cfg.emb_blocks, cfg.emb_dim)
            pair = torch.nn.ModuleList([ce, de])

            def loss(
                idx: torch.Tensor, ce: Embedder = ce, de: Embedder = de, cond: torch.Tensor = cond
            ) -> torch.Tensor:
                return info_nce(de(x[idx], m[idx]), ce(cond[idx], m[idx]), cfg.temperature)

            hist[f"contrastive_{name}_loss"] = _train(
                pair, cfg.emb_epochs, cfg, gen, n, loss, log, f"contrastive-{name}"
            )
            encs[name] = (ce, de)
        ev = Evaluator(
            cfg,
            clf,
            encs["hand"][0],
            encs["hand"][1],
            encs["body"][0],
            encs["body"][1],
            norms,
            hist,
        )
        ev._eval_mode()
        return ev

    def _eval_mode(self) -> None:
        for mod in (
            self.classifier,
            self.hand_enc,
            self.dog_enc_hand,
            self.body_enc,
            self.dog_enc_body,
        ):
            mod.eval()
            for p in mod.parameters():
                p.requires_grad_(False)

    # ---------------------------------------------------------------- features
    @torch.no_grad()
    def _run(
        self, net: torch.nn.Module, x: np.ndarray, mask: np.ndarray, batch: int = 64
    ) -> np.ndarray:
        out = []
        for s in range(0, x.shape[0], batch):
            xb = torch.from_numpy(
                np.ascontiguousarray(x[s : s + batch] * mask[s : s + batch, :, None])
            )
            out.append(net(xb, torch.from_numpy(np.ascontiguousarray(mask[s : s + batch]))).numpy())
        return np.concatenate(out).astype(np.float64)

    def _dog_in(self, dog: np.ndarray, mask: np.ndarray) -> np.ndarray:
        n, t = mask.shape
        d = np.asarray(dog, np.float32)
        if d.shape != (n, t, 20, 3):
            raise EvalError(
                f"generated dog motion must be (N={n}, T={t}, 20, 3) like the reference, got {d.shape}"
            )
        if not np.isfinite(d[mask]).all():
            raise EvalError(
                "generated dog motion has NaN/inf in valid frames; check the generator's output"
            )
        return self.norms["dog"](d.reshape(n, t, 60))

    def static_features(self, dog: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Penultimate identity-classifier features (N, channels): FID_s / Div_s space."""
        return self._run(self.classifier.features, self._dog_in(dog, mask), mask)

    def kinetic(self, dog: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Log kinetic energies standardised by the real training clips' statistics (N, 60)."""
        k = np.log(KIN_FLOOR + kinetic_features(dog, mask, self.config.fps))
        return self.norms["kinetic"](k).astype(np.float64)

    def classify(self, dog: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Predicted identity class per clip (N,)."""
        return self._run(self.classifier, self._dog_in(dog, mask), mask).argmax(1)

    def embeddings(
        self, dog: np.ndarray, clips: EvalClips
    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{"hand"|"body": (dog embeddings, condition embeddings)} for R-precision."""
        x = self._dog_in(dog, clips.mask)
        m = clips.mask
        return {
            "hand": (
                self._run(self.dog_enc_hand, x, m),
                self._run(self.hand_enc, self.norms["hand"](clips.hand), m),
            ),
            "body": (
                self._run(self.dog_enc_body, x, m),
                self._run(self.body_enc, self.norms["body"](clips.body), m),
            ),
        }

    # ---------------------------------------------------------------- scoring
    def score(self, generated: np.ndarray, reference: EvalClips, seed: int = 0) -> dict[str, float]:
        """All six metrics of one generated set (N, T, 20, 3) for the reference clips' conditions.

        FIDs compare generated with reference motion; Div is the generated set's; R-precision
        retrieves each generated motion's own condition; ``seed`` drives the random pairs and pools.
        """
        rng = np.random.default_rng(seed)
        m = reference.mask
        self._dog_in(generated, m)  # shape and finiteness checks first
        gk, rk = self.kinetic(generated, m), self.kinetic(reference.dog, m)
        gs, rs = self.static_features(generated, m), self.static_features(reference.dog, m)
        emb = self.embeddings(generated, reference)
        c = self.config
        return {
            "fid_k": frechet_distance(gk, rk),
            "fid_s": frechet_distance(gs, rs),
            "rprec_hand": r_precision(*emb["hand"], rng, c.pool, c.top_k),
            "rprec_body": r_precision(*emb["body"], rng, c.pool, c.top_k),
            "div_k": diversity(gk, rng, c.div_pairs),
            "div_s": diversity(gs, rng, c.div_pairs),
        }

    def score_runs(
        self, generated: list[np.ndarray], reference: EvalClips, seeds: list[int] | None = None
    ) -> dict[str, dict[str, Any]]:
        """Score one generated set per seed; per metric {mean, ci95, values} over the runs."""
        seeds = seeds if seeds is not None else list(range(len(generated)))
        runs = [self.score(g, reference, s) for g, s in zip(generated, seeds, strict=True)]
        return summarise(runs)

    # ---------------------------------------------------------------- persistence
    def save(self, path: str | Path) -> None:
        state = {
            "config": asdict(self.config),
            "nets": {
                k: getattr(self, k).state_dict()
                for k in ("classifier", "hand_enc", "dog_enc_hand", "body_enc", "dog_enc_body")
            },
            "norms": {k: (v.mean, v.std) for k, v in self.norms.items()},
            "dims": {
                "hand": int(self.hand_enc.encoder.stem.in_channels),
                "body": int(self.body_enc.encoder.stem.in_channels),
            },
            "history": self.history,
        }
        tmp = Path(str(path) + ".tmp")
        torch.save(state, tmp)
        tmp.replace(path)

    @staticmethod
    def load(path: str | Path) -> Evaluator:
        try:
            st = torch.load(path, map_location="cpu", weights_only=False)
            cfg = EvalConfig(**st["config"])
        except (OSError, KeyError, TypeError, RuntimeError, EOFError, pickle.UnpicklingError) as e:
            raise EvalError(
                f"{path}: not an evaluator checkpoint ({e}); create it with `ipmg eval fit`"
            ) from e
        clf = DogIdentityClassifier(cfg.n_classes, 60, cfg.channels, cfg.blocks)
        he = Embedder(st["dims"]["hand"], cfg.emb_channels, cfg.emb_blocks, cfg.emb_dim)
        be = Embedder(st["dims"]["body"], cfg.emb_channels, cfg.emb_blocks, cfg.emb_dim)
        dh = Embedder(60, cfg.emb_channels, cfg.emb_blocks, cfg.emb_dim)
        db = Embedder(60, cfg.emb_channels, cfg.emb_blocks, cfg.emb_dim)
        for name, net in (
            ("classifier", clf),
            ("hand_enc", he),
            ("dog_enc_hand", dh),
            ("body_enc", be),
            ("dog_enc_body", db),
        ):
            net.load_state_dict(st["nets"][name])
        norms = {k: _Norm(np.asarray(a), np.asarray(b)) for k, (a, b) in st["norms"].items()}
        ev = Evaluator(cfg, clf, he, dh, be, db, norms, st.get("history", {}))
        ev._eval_mode()
        return ev


def summarise(runs: list[dict[str, float]]) -> dict[str, dict[str, Any]]:
    """Per metric: mean, 95 % CI half-width (Student t over runs) and the per-run values."""
    out: dict[str, dict[str, Any]] = {}
    for k in runs[0]:
        vals = [r[k] for r in runs]
        mean, ci = mean_ci95(vals)
        out[k] = {"mean": mean, "ci95": ci, "values": vals}
    return out


def _train(
    net: torch.nn.Module,
    epochs: int,
    cfg: EvalConfig,
    gen: torch.Generator,
    n: int,
    loss_fn: Any,
    log: Any,
    name: str,
) -> list[float]:
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = max(1, epochs * math.ceil(n / cfg.batch))
    sched = one_cycle(opt, cfg.lr, steps)
    net.train()
    losses = []
    for ep in range(epochs):
        perm = torch.randperm(n, generator=gen)
        tot, cnt = 0.0, 0
        for s in range(0, n, cfg.batch):
            idx = perm[s : s + cfg.batch]
            if idx.numel() < 2:
                continue
            loss = loss_fn(idx)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += float(loss.detach()) * idx.numel()
            cnt += idx.numel()
        losses.append(tot / max(cnt, 1))
        if log is not None:
            log(f"{name} epoch {ep + 1}/{epochs} loss {losses[-1]:.4f}")
    net.eval()
    return losses
