"""Training windows from an ipet dataset (§6.1): 30 fps, T frames, stride, canonical frame.

:func:`load_windows` is the loader part B (baselines, evaluation) and training share.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .data import Session, load_dataset
from .features import FPS, Motion, make_window, precomputed_window, resample_audio, resample_motion, window_starts

#: keys of the stacked arrays returned by :func:`load_windows` (B = windows)
ARRAY_KEYS = ("body_rot", "body_pos", "hand_rot", "hand_pos", "body_local", "root", "hand_local", "mask", "mel", "origin", "heading", "dog", "pet", "transl", "bones", "behaviour")


@dataclass
class Windows:
    """Stacked windows. ``arrays[k]`` has a leading axis B; ``meta[i]`` describes window i:
    ``session``, ``dog``, ``human``, ``category``, ``start`` (30 fps frame), ``frames`` (real
    frames in the window)."""

    arrays: dict[str, np.ndarray]
    meta: list[dict] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.meta)

    def subset(self, idx) -> "Windows":
        idx = np.asarray(idx)
        return Windows({k: v[idx] for k, v in self.arrays.items()}, [self.meta[i] for i in idx])


def _interp_nan(a: np.ndarray, path: Path) -> np.ndarray:
    """Fill NaN along time (axis 0) by linear interpolation per channel (edges held)."""
    flat = a.reshape(a.shape[0], -1).astype(np.float64)
    t = np.arange(a.shape[0])
    for c in range(flat.shape[1]):
        ok = np.isfinite(flat[:, c])
        if not ok.any():
            raise ValueError(f"{path}: channel {c} is NaN in every frame; re-run `ipet triangulate` or use --source gt")
        if not ok.all():
            flat[:, c] = np.interp(t, t[ok], flat[ok, c])
    return flat.reshape(a.shape).astype(np.float32)


def session_motion(s: Session, source: str = "gt", with_audio: bool = True) -> tuple[Motion, dict]:
    """A session as a 30 fps :class:`Motion` plus extras (``bones`` (20,), ``behaviour`` (F,))."""
    gt_dir = s.root / "gt"
    if not (gt_dir / "human.npz").exists():
        raise FileNotFoundError(f"{gt_dir / 'human.npz'}: missing; training needs the human motion (body rotations) of each session")
    h = s.gt("human")
    dog = None
    extras: dict[str, np.ndarray] = {}
    if source == "triangulated":
        path = s.root / "triangulated" / "dog.npz"
        if not path.exists():
            raise FileNotFoundError(f"{path}: missing; run `ipet triangulate {s.root}` or use --source gt")
        with np.load(path) as z:
            dog = _interp_nan(z["points"], path)
        body_path = s.root / "triangulated" / "body.npz"
        if body_path.exists():
            with np.load(body_path) as z:
                h["joints"] = _interp_nan(z["points"], body_path)
        hand_path = s.root / "triangulated" / "hands.npz"
        if hand_path.exists():
            with np.load(hand_path) as z:
                h["hands"] = _interp_nan(z["points"], hand_path)
    elif (gt_dir / "dog.npz").exists():
        d = s.gt("dog")
        dog = d["keypoints"]
        extras["bones"] = d["bone_lengths"].astype(np.float32)
        extras["behaviour"] = resample_motion(d["behaviour"], s.fps)
    fps = s.fps
    audio = None
    if with_audio:
        x, sr = s.audio()
        audio = resample_audio(x, sr)
    m = Motion(
        body_rot=resample_motion(h["local_rotations"], fps),
        body_pos=resample_motion(h["joints"], fps),
        hand_rot=resample_motion(h["hand_pose"], fps),
        hand_pos=resample_motion(h["hands"].reshape(-1, 2, 21, 3), fps),
        dog=None if dog is None else resample_motion(dog, fps),
        audio=audio,
    )
    if m.dog is not None and "bones" not in extras:
        from .features import bone_lengths

        extras["bones"] = np.median(bone_lengths(m.dog), axis=0).astype(np.float32)
    return m, extras


def load_windows(
    root: str | Path,
    split: str | None = "train",
    window: int = 300,
    stride: int = 50,
    source: str = "gt",
    sessions: list[str] | None = None,
    audio_features: str = "logmel",
    feature_file: str = "audio_features.npy",
    feature_rate: float = 75.0,
    window_rate: float = 0.0,
) -> Windows:
    """All windows of the sessions of ``split`` (``train`` | ``val`` | None = all), read from
    ``dataset.toml``. Arrays (B = windows, T = ``window``): ``body_rot`` (B,T,24,3),
    ``body_pos`` (B,T,24,3), ``hand_rot`` (B,T,2,15,3), ``hand_pos`` (B,T,2,21,3), ``mask``
    (B,T), ``mel`` (B,M,80) (with ``audio_features="precomputed"``: (B, round(T / 30 x R), D) from
    ``<session>/<feature_file>`` (frames, D) at ``feature_rate`` Hz, resampled to R =
    ``window_rate`` (0 = ``feature_rate``) by ``features.precomputed_window``), ``origin`` (B,3), ``heading`` (B,), ``dog``/``pet`` (B,T,20,3),
    ``transl`` (B,T,2), ``bones`` (B,20), ``behaviour`` (B,T) uint8 (255 = unknown/padding)."""
    ds = load_dataset(root)
    ids = sessions if sessions is not None else ds.session_ids(split)
    if not ids:
        raise ValueError(f"{Path(root) / 'dataset.toml'}: no sessions with split = {split!r}")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ARRAY_KEYS}
    meta: list[dict] = []
    for sid in ids:
        s = ds.session(sid)
        m, extras = session_motion(s, source, with_audio=audio_features == "logmel")
        if m.dog is None:
            raise ValueError(f"{s.root}: no dog motion (gt/dog.npz or triangulated/dog.npz); cannot train on it")
        beh = extras.get("behaviour")
        pre = None
        if audio_features == "precomputed":
            mp = s.root / feature_file
            if not mp.exists():
                raise FileNotFoundError(f"{mp}: missing; write per-session audio features ((frames, D) at audio.feature_rate = {feature_rate} Hz, python-train/INTERFACES.md) or set audio.features = \"logmel\"")
            pre = np.load(mp)
            if pre.ndim != 2 or not np.isfinite(pre).all():
                raise ValueError(f"{mp}: shape {pre.shape}, expected finite (frames, D) features; recompute them")
            pre = pre.astype(np.float32)
        elif audio_features != "logmel":
            raise ValueError(f"audio_features = {audio_features!r}: use \"logmel\" or \"precomputed\"")
        for st in window_starts(m.frames, window, stride):
            w = make_window(m, st, window)
            w["bones"] = extras["bones"]
            if pre is not None:
                w["mel"] = precomputed_window(pre, feature_rate, st, window, window_rate if window_rate > 0 else feature_rate)
            b = np.full(window, 255, np.uint8)
            if beh is not None:
                seg = beh[st : st + window]
                b[: seg.size] = seg
            w["behaviour"] = b
            for k in ARRAY_KEYS:
                cols[k].append(w[k])
            meta.append({"session": sid, "dog": s.info["dog"], "human": s.info["human"], "category": s.info["category"], "start": st, "frames": int(w["mask"].sum())})
    return Windows({k: np.stack(v) for k, v in cols.items()}, meta)


__all__ = ["Windows", "load_windows", "session_motion", "FPS"]
