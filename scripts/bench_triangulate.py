"""Side-by-side: aniposelib triangulate / triangulate_ransac / triangulate_optim vs ipet's
stages on the same synthetic sessions (same masked detections, same cameras).

Usage: python bench_triangulate.py <session-dir> [--optim-frames 300] [--ransac-points 300]
Prints one JSON object per method on stdout.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np


def mpjpe(est: np.ndarray, gt: np.ndarray) -> dict:
    ok = np.isfinite(est[..., 0]) & np.isfinite(gt[..., 0])
    e = np.linalg.norm(est[ok] - gt[ok], axis=-1) * 1000.0
    cov = ok.sum() / np.isfinite(gt[..., 0]).sum()
    if e.size == 0:
        return {
            "mean_mm": float("nan"),
            "median_mm": float("nan"),
            "p95_mm": float("nan"),
            "coverage": 0.0,
        }
    return {
        "mean_mm": float(e.mean()),
        "median_mm": float(np.median(e)),
        "p95_mm": float(np.percentile(e, 95)),
        "coverage": float(cov),
    }


def load(session: Path, names: list[str], min_score: float):
    info = tomllib.loads((session / "session.toml").read_text())
    dets, scores = [], []
    for n in names:
        d = np.load(session / "keypoints2d" / f"{n}.npz")["dog"].astype(np.float64)
        mz = session / "masks" / f"{n}.npz"
        if mz.exists():
            z = np.load(mz)
            # ipet writes the cells packed eight to a byte (docs/FORMATS.md); numpy users one byte
            if "mask_bits" in z.files:
                m = np.unpackbits(z["mask_bits"], axis=-1, count=int(z["width"][0]))
            else:
                m = z["mask"]
            s = int(z["scale"][0])
            x, y = d[..., 0], d[..., 1]
            ok = np.isfinite(x)
            c = np.floor((np.nan_to_num(x) + 0.5) / s).astype(int)
            r = np.floor((np.nan_to_num(y) + 0.5) / s).astype(int)
            inside = ok & (r >= 0) & (c >= 0) & (r < m.shape[1]) & (c < m.shape[2])
            f_idx = np.broadcast_to(np.arange(d.shape[0])[:, None], x.shape)
            hit = np.zeros_like(ok)
            hit[inside] = m[f_idx[inside], r[inside], c[inside]] != 0
            d[hit] = np.nan
            d[hit, 2] = 0
        low = ~(d[..., 2] >= min_score)
        d[low, :2] = np.nan
        dets.append(d[..., :2])
        scores.append(np.nan_to_num(d[..., 2]))
    gt = np.load(session / "gt" / "dog.npz")["keypoints"].astype(np.float64)
    return info, np.stack(dets), np.stack(scores), gt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("session", type=Path)
    ap.add_argument("--optim-frames", type=int, default=300)
    ap.add_argument("--ransac-points", type=int, default=300)
    ap.add_argument("--ipet", default="target/release/ipet")
    ap.add_argument(
        "--ipet-reps", type=int, default=5, help="ipet runs per stage set (median time)"
    )
    a = ap.parse_args()
    from aniposelib.cameras import CameraGroup

    cg = CameraGroup.load(str(a.session / "calibration.toml"))
    names = cg.get_names()
    _info, p2d, sc, gt = load(a.session, names, 0.05)
    C, F, J, _ = p2d.shape
    out = []

    # ipet, all stages, same session.
    tri_out = Path(a.session) / "triangulated" / "bench_dog.npz"

    def tri_cmd(stages: str) -> list[str]:
        """`ipet triangulate` of the session with `stages`, 2 threads, to `tri_out`."""
        return [a.ipet, "-q", "--threads", "2", "triangulate", str(a.session),
                "--stages", stages, "--out", str(tri_out)]  # fmt: skip

    # a 600-frame run takes tens of milliseconds: the median of --ipet-reps runs (aniposelib's
    # runs take seconds to minutes and are timed once)
    for stages in ["dlt", "robust", "robust,rts", "robust,rts,refine"]:
        runs, walls = [], []
        for _ in range(a.ipet_reps):
            t = time.perf_counter()
            subprocess.run(
                tri_cmd(stages),
                check=True,
            )
            walls.append(time.perf_counter() - t)
            rep = tomllib.loads(tri_out.with_name("bench_dog_report.toml").read_text())
            runs.append(sum(s["seconds"] for s in rep["stage"]))
        secs = float(np.median(runs))
        est = np.load(tri_out)["points"].astype(np.float64)
        # whole process (start, read, every stage, write): the first run is the cold one
        out.append(
            {
                "method": f"ipet {stages}",
                "frames": F,
                "seconds": secs,
                "fps": F / secs,
                **mpjpe(est, gt),
                "process_cold_s": walls[0],
                "process_fps_cold": F / walls[0],
                "process_fps_warm": F / float(np.median(walls[1:] or walls)),
                "optim_subset": mpjpe(est[: a.optim_frames], gt[: a.optim_frames]),
            }
        )

    # aniposelib triangulate (DLT).
    flat = p2d.reshape(C, F * J, 2)
    t = time.perf_counter()
    p3 = cg.triangulate(flat, undistort=True, progress=False)
    secs = time.perf_counter() - t
    out.append(
        {
            "method": "aniposelib triangulate",
            "frames": F,
            "seconds": secs,
            "fps": F / secs,
            **mpjpe(p3.reshape(F, J, 3), gt),
        }
    )

    # aniposelib triangulate_ransac on a subset of points (it is slow).
    rng = np.random.default_rng(0)
    nviews = np.isfinite(flat[..., 0]).sum(axis=0)
    cand = np.flatnonzero(nviews >= 2)
    pick = np.sort(
        rng.choice(cand, size=min(a.ransac_points, cand.size), replace=False)
    )
    t = time.perf_counter()
    p3r, _, _, _ = cg.triangulate_ransac(
        flat[:, pick], undistort=True, min_cams=2, progress=False
    )
    secs = time.perf_counter() - t
    est = np.full((F * J, 3), np.nan)
    est[pick] = p3r
    gt_flat = gt.reshape(F * J, 3)
    out.append(
        {
            "method": "aniposelib triangulate_ransac",
            "points": int(pick.size),
            "seconds": secs,
            "points_per_s": pick.size / secs,
            "fps": pick.size / J / secs,
            **mpjpe(est[pick][None], gt_flat[pick][None]),
        }
    )
    # ipet robust on the same points (from the run above).
    subprocess.run(
        tri_cmd("robust"),
        check=True,
    )
    est_rob = np.load(tri_out)["points"].reshape(F * J, 3).astype(np.float64)
    out.append(
        {
            "method": "ipet robust (same points)",
            "points": int(pick.size),
            **mpjpe(est_rob[pick][None], gt_flat[pick][None]),
        }
    )

    # aniposelib triangulate_optim with the skeleton's bones as constraints, first K frames.
    parents = [5, 0, 0, 1, 2, 7, 7, -1, 5, 5, 6, 6, 8, 9, 10, 11, 12, 13, 14, 15]
    bones = [[c, p] for c, p in enumerate(parents) if p >= 0]
    K = min(a.optim_frames, F)
    t = time.perf_counter()
    p3o = cg.triangulate_optim(
        p2d[:, :K],
        constraints=bones,
        scores=sc[:, :K],
        init_ransac=False,
        init_progress=False,
    )
    secs = time.perf_counter() - t
    out.append(
        {
            "method": "aniposelib triangulate_optim",
            "frames": K,
            "seconds": secs,
            "fps": K / secs,
            **mpjpe(p3o, gt[:K]),
        }
    )
    for o in out:
        print(json.dumps(o))


if __name__ == "__main__":
    sys.exit(main())
