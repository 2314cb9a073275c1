"""Readers for the ipet session layout (see docs/FORMATS.md)."""

from __future__ import annotations

import wave
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib

from .camera import Camera, read_calibration

KEYPOINTS2D = {"dog": 20, "body": 24, "hands": 42}


def _toml(path: Path) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


def read_wav(path: str | Path) -> tuple[np.ndarray, int]:
    """16-bit PCM WAV -> (float32 samples in [-1, 1], sample rate)."""
    with wave.open(str(path), "rb") as w:
        n = w.getnframes()
        sr = w.getframerate()
        ch = w.getnchannels()
        width = w.getsampwidth()
        raw = w.readframes(n)
    if width != 2:
        raise ValueError(f"{path}: expected 16-bit PCM, got {8 * width}-bit")
    x = np.frombuffer(raw, dtype="<i2").astype(np.float32) / 32768.0
    if ch > 1:
        x = x.reshape(-1, ch).mean(axis=1)
    return x, sr


@dataclass
class Session:
    """One session folder."""

    root: Path
    info: dict
    cameras: list[Camera] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return float(self.info["fps"])

    @property
    def frames(self) -> int:
        return int(self.info["frames"])

    def keypoints2d(self, camera: str) -> dict[str, np.ndarray]:
        """Per-camera detections: dog (F,20,3), body (F,24,3), hands (F,42,3): x, y, score."""
        path = self.root / "keypoints2d" / f"{camera}.npz"
        with np.load(path) as z:
            out = {k: z[k] for k in KEYPOINTS2D}
        for k, j in KEYPOINTS2D.items():
            if out[k].shape != (self.frames, j, 3):
                raise ValueError(
                    f"{path}: array `{k}` has shape {out[k].shape}, expected ({self.frames}, {j}, 3)"
                )
        return out

    def mask(self, camera: str) -> tuple[np.ndarray, int]:
        """Human mask (F, ceil(H/s), ceil(W/s)) uint8 and its scale s, from either layout
        (docs/FORMATS.md): ``mask``, or ``mask_bits`` packed with ``np.packbits`` + ``width``."""
        with np.load(self.root / "masks" / f"{camera}.npz") as z:
            if "mask_bits" in z.files:
                m = np.unpackbits(z["mask_bits"], axis=-1, count=int(z["width"][0]))
            else:
                m = z["mask"]
            return m, int(z["scale"][0])

    def gt(self, name: str) -> dict[str, np.ndarray]:
        """Ground truth archive, e.g. ``gt("dog")`` or ``gt("observations/cam01")``."""
        with np.load(self.root / "gt" / f"{name}.npz") as z:
            return {k: z[k] for k in z.files}

    def audio(self) -> tuple[np.ndarray, int]:
        return read_wav(self.root / self.info["audio"]["file"])


def load_session(root: str | Path) -> Session:
    root = Path(root)
    info = _toml(root / "session.toml")
    return Session(root=root, info=info, cameras=read_calibration(root / "calibration.toml"))


@dataclass
class Dataset:
    root: Path
    info: dict

    def session_ids(self, split: str | None = None) -> list[str]:
        return [s["id"] for s in self.info["sessions"] if split is None or s["split"] == split]

    def session(self, sid: str) -> Session:
        return load_session(self.root / "sessions" / sid)


def load_dataset(root: str | Path) -> Dataset:
    root = Path(root)
    return Dataset(root=root, info=_toml(root / "dataset.toml"))
