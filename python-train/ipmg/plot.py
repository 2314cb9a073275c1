"""A dependency-free PNG of the training curves (numpy rasteriser + zlib PNG writer)."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np

COLOURS = {
    "petvae": (214, 39, 40),
    "body": (31, 119, 180),
    "hand": (44, 160, 44),
    "transl": (148, 103, 189),
    "gpt": (255, 127, 14),
}


def write_png(path: Path, img: np.ndarray) -> None:
    """(H, W, 3) uint8 -> PNG (atomic)."""
    h, w, _ = img.shape
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(h))

    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    data = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw, 9))
        + chunk(b"IEND", b"")
    )
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def _line(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, c) -> None:
    n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
    xs = np.linspace(x0, x1, n).round().astype(int)
    ys = np.linspace(y0, y1, n).round().astype(int)
    ok = (xs >= 0) & (xs < img.shape[1]) & (ys >= 0) & (ys < img.shape[0])
    for d in (0, 1):
        img[np.clip(ys[ok] + d, 0, img.shape[0] - 1), xs[ok]] = c


def training_curves(log: Path, out: Path, panel: tuple[int, int] = (240, 180)) -> None:
    """One panel per stage (left to right: petvae, body, hand, transl, gpt): training loss
    against step, y from 0 to the stage's maximum, grid lines at quarters."""
    recs = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    stages = [s for s in COLOURS if any(r.get("stage") == s for r in recs)]
    pw, ph = panel
    img = np.full((ph, pw * max(1, len(stages)), 3), 255, np.uint8)
    for i, s in enumerate(stages):
        pts = [(r["step"], r["loss"]) for r in recs if r.get("stage") == s and "loss" in r]
        x0, m = i * pw + 10, 10
        for q in range(5):
            y = m + (ph - 2 * m) * q / 4
            img[int(y), x0 : x0 + pw - 20] = 220
        img[m : ph - m, x0] = 0
        img[ph - m, x0 : x0 + pw - 20] = 0
        if len(pts) < 2:
            continue
        st = np.array([p[0] for p in pts], float)
        lo = np.array([p[1] for p in pts], float)
        sx = (pw - 20) / max(1.0, st.max())
        sy = (ph - 2 * m) / max(1e-9, lo.max())
        for (a, b), (c, d) in zip(zip(st[:-1], lo[:-1]), zip(st[1:], lo[1:])):
            _line(img, x0 + a * sx, ph - m - b * sy, x0 + c * sx, ph - m - d * sy, COLOURS[s])
    write_png(out, img)
