"""Training windows from an ipet dataset (§6.1): 30 fps, T frames, stride, canonical frame.

:func:`load_windows` is the loader part B (baselines, evaluation) and training share.

Cache: the windows of one call (log-mels, canonical frames) are built once and kept in
``<data>/.ipmg-cache/windows-<args>-<files>.npz`` (uncompressed npz: the arrays, the meta as
JSON and the full cache key). ``<args>`` hashes the arguments (split or session list, window,
stride, source, audio options), a format version and the source of ``windows.py``,
``features.py`` and ``data.py``; ``<files>`` hashes ``dataset.toml`` and every session's
``session.toml``, ``gt/*.npz``, audio file, ``triangulated/*.npz`` and precomputed feature file
(size and mtime in ns). Touching or replacing any of them builds a new entry (the stale
entries of the same arguments are deleted). Files are written to a temporary name and renamed,
so concurrent writers (torchrun ranks) never see a partial file; an entry that cannot be read
or whose key does not match is rebuilt with a warning, never trusted. Building prints one line
on stderr. ``IPMG_CACHE=0`` disables the cache (no reads, no writes); a read-only dataset
folder only loses the cache (a warning). ``rm -r <data>/.ipmg-cache`` clears it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
import uuid
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib

from .data import Dataset, Session, load_dataset
from .features import (
    FPS,
    Motion,
    make_window,
    precomputed_window,
    resample_audio,
    resample_motion,
    window_starts,
)

#: keys of the stacked arrays returned by :func:`load_windows` (B = windows)
ARRAY_KEYS = (
    "body_rot",
    "body_pos",
    "hand_rot",
    "hand_pos",
    "body_local",
    "root",
    "hand_local",
    "mask",
    "mel",
    "origin",
    "heading",
    "dog",
    "pet",
    "transl",
    "bones",
    "behaviour",
)

#: folder of the window cache inside the dataset folder
CACHE_DIR = ".ipmg-cache"
#: bump when the cache file layout changes
CACHE_VERSION = 1
#: modules whose source decides the windows; editing one invalidates every cache entry
_CODE_FILES = ("windows.py", "features.py", "data.py")


@dataclass
class Windows:
    """Stacked windows. ``arrays[k]`` has a leading axis B; ``meta[i]`` describes window i:
    ``session``, ``dog``, ``human``, ``category``, ``start`` (30 fps frame), ``frames`` (real
    frames in the window)."""

    arrays: dict[str, np.ndarray]
    meta: list[dict] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.meta)

    def subset(self, idx) -> Windows:
        idx = np.asarray(idx)
        return Windows({k: v[idx] for k, v in self.arrays.items()}, [self.meta[i] for i in idx])


def _interp_nan(a: np.ndarray, path: Path) -> np.ndarray:
    """Fill NaN along time (axis 0) by linear interpolation per channel (edges held)."""
    flat = a.reshape(a.shape[0], -1).astype(np.float64)
    t = np.arange(a.shape[0])
    for c in range(flat.shape[1]):
        ok = np.isfinite(flat[:, c])
        if not ok.any():
            raise ValueError(
                f"{path}: channel {c} is NaN in every frame; re-run `ipet triangulate` or use --source gt"
            )
        if not ok.all():
            flat[:, c] = np.interp(t, t[ok], flat[ok, c])
    return flat.reshape(a.shape).astype(np.float32)


def session_motion(s: Session, source: str = "gt", with_audio: bool = True) -> tuple[Motion, dict]:
    """A session as a 30 fps :class:`Motion` plus extras (``bones`` (20,), ``behaviour`` (F,))."""
    gt_dir = s.root / "gt"
    if not (gt_dir / "human.npz").exists():
        raise FileNotFoundError(
            f"{gt_dir / 'human.npz'}: missing; training needs the human motion (body rotations) of each session"
        )
    h = s.gt("human")
    dog = None
    extras: dict[str, np.ndarray] = {}
    if source == "triangulated":
        path = s.root / "triangulated" / "dog.npz"
        if not path.exists():
            raise FileNotFoundError(
                f"{path}: missing; run `ipet triangulate {s.root}` or use --source gt"
            )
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
    ids = list(sessions) if sessions is not None else ds.session_ids(split)
    if not ids:
        raise ValueError(f"{Path(root) / 'dataset.toml'}: no sessions with split = {split!r}")
    if audio_features not in ("logmel", "precomputed"):
        raise ValueError(f'audio_features = {audio_features!r}: use "logmel" or "precomputed"')
    opts = {
        "window": int(window),
        "stride": int(stride),
        "source": source,
        "audio_features": audio_features,
        "feature_file": feature_file,
        "feature_rate": float(feature_rate),
        "window_rate": float(window_rate),
    }
    if not cache_enabled():
        return _build_windows(ds, ids, **opts)
    args = {"version": CACHE_VERSION, "code": _code_hash(), "split": split, "sessions": ids, **opts}
    path, key = _cache_path(ds, args)
    hit = _read_cache(path, key)
    if hit is not None:
        return hit
    t0 = time.time()
    w = _build_windows(ds, ids, **opts)
    where = f"cached in {path}" if _write_cache(path, key, w) else "not cached"
    print(
        f"ipmg: built {len(w)} windows ({split}, {len(ids)} sessions) in {time.time() - t0:.1f} s, {where}",
        file=sys.stderr,
        flush=True,
    )
    return w


def _build_windows(
    ds: Dataset,
    ids: list[str],
    window: int,
    stride: int,
    source: str,
    audio_features: str,
    feature_file: str,
    feature_rate: float,
    window_rate: float,
) -> Windows:
    """:func:`load_windows` without the cache."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ARRAY_KEYS}
    meta: list[dict] = []
    for sid in ids:
        s = ds.session(sid)
        m, extras = session_motion(s, source, with_audio=audio_features == "logmel")
        if m.dog is None:
            raise ValueError(
                f"{s.root}: no dog motion (gt/dog.npz or triangulated/dog.npz); cannot train on it"
            )
        beh = extras.get("behaviour")
        pre = None
        if audio_features == "precomputed":
            mp = s.root / feature_file
            if not mp.exists():
                raise FileNotFoundError(
                    f'{mp}: missing; write per-session audio features ((frames, D) at audio.feature_rate = {feature_rate} Hz, python-train/INTERFACES.md) or set audio.features = "logmel"'
                )
            pre = np.load(mp)
            if pre.ndim != 2 or not np.isfinite(pre).all():
                raise ValueError(
                    f"{mp}: shape {pre.shape}, expected finite (frames, D) features; recompute them"
                )
            pre = pre.astype(np.float32)
        for st in window_starts(m.frames, window, stride):
            w = make_window(m, st, window)
            w["bones"] = extras["bones"]
            if pre is not None:
                w["mel"] = precomputed_window(
                    pre, feature_rate, st, window, window_rate if window_rate > 0 else feature_rate
                )
            b = np.full(window, 255, np.uint8)
            if beh is not None:
                seg = beh[st : st + window]
                b[: seg.size] = seg
            w["behaviour"] = b
            for k in ARRAY_KEYS:
                cols[k].append(w[k])
            meta.append(
                {
                    "session": sid,
                    "dog": s.info["dog"],
                    "human": s.info["human"],
                    "category": s.info["category"],
                    "start": int(st),
                    "frames": int(w["mask"].sum()),
                }
            )
    # through JSON, as the cache stores it: a cached and a fresh load give equal meta of equal types
    return Windows({k: np.stack(v) for k, v in cols.items()}, json.loads(json.dumps(meta)))


def cache_enabled() -> bool:
    """False when the environment sets ``IPMG_CACHE=0``."""
    return os.environ.get("IPMG_CACHE", "1").strip() != "0"


def _code_hash() -> str:
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in _CODE_FILES:
        h.update(name.encode() + b"\0" + (here / name).read_bytes() + b"\0")
    return h.hexdigest()


def _stat(path: Path, rel: str) -> list:
    """[relative name, size, mtime ns] of a file, or [name, None, None] when it is missing."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return [rel, None, None]
    return [rel, st.st_size, st.st_mtime_ns]


def _session_files(root: Path, sid: str, feature_file: str | None) -> list[list]:
    """Size and mtime of every file of session ``sid`` that :func:`session_motion` may read,
    and of ``feature_file`` (precomputed audio features) unless None."""
    s = root / "sessions" / sid
    rel = lambda p: p.relative_to(root).as_posix()
    out = [_stat(s / "session.toml", rel(s / "session.toml"))]
    try:
        with open(s / "session.toml", "rb") as f:
            audio = tomllib.load(f).get("audio", {}).get("file")
    except (OSError, tomllib.TOMLDecodeError):
        audio = None
    for p in [*sorted((s / "gt").glob("*.npz")), *sorted((s / "triangulated").glob("*.npz"))]:
        out.append(_stat(p, rel(p)))
    if isinstance(audio, str):
        out.append(_stat(s / audio, rel(s / audio)))
    if feature_file is not None:
        out.append(_stat(s / feature_file, rel(s / feature_file)))
    return out


def _cache_path(ds: Dataset, args: dict) -> tuple[Path, str]:
    """The cache file of one :func:`load_windows` call and its full key (JSON)."""
    files = [_stat(ds.root / "dataset.toml", "dataset.toml")]
    for sid in args["sessions"]:
        files += _session_files(
            ds.root, sid, args["feature_file"] if args["audio_features"] == "precomputed" else None
        )
    a = json.dumps(args, sort_keys=True)
    f = json.dumps(files)
    name = f"windows-{hashlib.sha256(a.encode()).hexdigest()[:16]}-{hashlib.sha256(f.encode()).hexdigest()[:16]}.npz"
    return ds.root / CACHE_DIR / name, json.dumps(
        {"args": json.loads(a), "files": files}, sort_keys=True
    )


def _read_cache(path: Path, key: str) -> Windows | None:
    """The cached windows, or None when there are none; a damaged or mismatched entry warns and
    reads as None (it is then rebuilt and replaced)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["__key__"]) != key:
                raise ValueError("its key does not match the request")
            meta = json.loads(str(z["__meta__"]))
            arrays = {k: z[k] for k in ARRAY_KEYS}  # reading a member checks its zip CRC
        if not isinstance(meta, list) or any(v.shape[:1] != (len(meta),) for v in arrays.values()):
            raise ValueError(f"{len(meta)} meta records do not match the arrays' leading axis")
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as e:
        warnings.warn(
            f"{path}: unreadable window cache ({type(e).__name__}: {e}); rebuilding it",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    return Windows(arrays, meta)


def _write_cache(path: Path, key: str, w: Windows) -> bool:
    """Write ``w`` to ``path`` atomically (temporary file + rename) and delete the stale entries
    of the same arguments; a folder that cannot be written only warns (returns False)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        ignore = path.parent / ".gitignore"
        if not ignore.exists():
            ignore.write_text("# ipmg window cache (ipmg/windows.py); safe to delete\n*\n")
        with open(tmp, "wb") as f:
            np.savez(f, __key__=np.array(key), __meta__=np.array(json.dumps(w.meta)), **w.arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        args_part = path.name.rsplit("-", 1)[0]
        for old in path.parent.glob(f"{args_part}-*.npz"):
            if old.name != path.name:
                old.unlink(missing_ok=True)
    except OSError as e:
        warnings.warn(
            f"{path}: cannot write the window cache ({e}); continuing without it",
            RuntimeWarning,
            stacklevel=3,
        )
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        return False
    return True


__all__ = ["CACHE_DIR", "FPS", "Windows", "cache_enabled", "load_windows", "session_motion"]
