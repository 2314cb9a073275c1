"""OpenCV pinhole + 5-coefficient distortion, in NumPy, independent of the Rust code.

Reads anipose ``calibration.toml`` (cameras ordered by the number N of ``[cam_N]``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomllib


def rodrigues(rvec: np.ndarray) -> np.ndarray:
    """Rotation vector -> 3x3 rotation matrix."""
    rvec = np.asarray(rvec, dtype=np.float64)
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-15:
        return np.eye(3)
    k = rvec / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


@dataclass
class Camera:
    name: str
    size: tuple[int, int]
    matrix: np.ndarray  # (3, 3)
    dist: np.ndarray  # (5,)
    rvec: np.ndarray  # (3,)
    tvec: np.ndarray  # (3,)

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> pixels (..., 2); NaN behind the camera."""
        pts = np.asarray(points, dtype=np.float64)
        r = rodrigues(self.rvec)
        c = pts @ r.T + self.tvec
        z = c[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            x = c[..., 0] / z
            y = c[..., 1] / z
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        fx, s, cx = self.matrix[0]
        fy, cy = self.matrix[1, 1], self.matrix[1, 2]
        u = fx * xd + s * yd + cx
        v = fy * yd + cy
        out = np.stack([u, v], axis=-1)
        out[z <= 0] = np.nan
        return out


def read_calibration(path: str | Path) -> list[Camera]:
    """Read an anipose calibration.toml; cameras sorted by N of [cam_N] numerically."""
    with open(path, "rb") as f:
        data = tomllib.load(f)
    keyed = []
    for key, t in data.items():
        if not key.startswith("cam_"):
            continue
        n = int(key[4:])
        d = list(t["distortions"]) + [0.0] * (5 - len(t["distortions"]))
        keyed.append(
            (
                n,
                Camera(
                    name=str(t.get("name", key)),
                    size=(int(t["size"][0]), int(t["size"][1])),
                    matrix=np.array(t["matrix"], dtype=np.float64),
                    dist=np.array(d, dtype=np.float64),
                    rvec=np.array(t["rotation"], dtype=np.float64),
                    tvec=np.array(t["translation"], dtype=np.float64),
                ),
            )
        )
    keyed.sort(key=lambda x: x[0])
    return [c for _, c in keyed]
