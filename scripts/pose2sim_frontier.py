"""Why issue 16's real reprojection bar is not met: per-point estimators on Pose2Sim's trial.

The bar asks, on the same (frame, marker, camera) detections of the raw `pose/` folders, for a
reprojection median <= Pose2Sim's and a p90 <= aniposelib `triangulate_optim`'s at once. This
script fits every (frame, marker) by least squares on every subset of its views (batched
Gauss-Newton, the OpenCV camera model of `bench_pose2sim.project`, from ipet's robust point)
and scores, with `bench_pose2sim.reprojection` (the bench's own metric):

- `all views`: least squares on every view;
- `truncated k`: the subset minimising the truncated quadratic cost `sum min(e, k sigma)^2`
  over all views (the robust stage's MSAC objective, minimised exactly), sigma = the clip's
  noise as `ipet triangulate` estimates it;
- `oracle`: the subset with the most residuals under the two bar values themselves (an
  estimator aimed at the metric, not a method: it shows whether the bar's box is empty).

Usage: python scripts/pose2sim_frontier.py [--ipet BIN] [--out DIR]. Prints a table.
"""

from __future__ import annotations

import argparse
import itertools
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_pose2sim as B

TRIAL = B.DATA / "S00_P00_T01_BalancingTrial"
CALIB = B.DATA / "Calib_qualisys.toml"


def fit_subsets(
    cams: list[dict], obs: np.ndarray, ok: np.ndarray, x0: np.ndarray, iters: int = 12
) -> np.ndarray:
    """Least-squares points (N, 3) of N problems: `obs` (N, C, 2) px, `ok` (N, C) the views
    used, `x0` (N, 3) start; Gauss-Newton with a forward-difference Jacobian, all at once."""
    x = x0.copy()
    h = 1e-6
    for _ in range(iters):
        r = np.stack([B.project(c, x) for c in cams], 1) - obs  # (N, C, 2)
        jac = np.empty((*r.shape, 3))  # (N, C, 2, 3)
        for a in range(3):
            xa = x.copy()
            xa[:, a] += h
            ra = np.stack([B.project(c, xa) for c in cams], 1) - obs
            jac[..., a] = (ra - r) / h
        w = ok[..., None, None].astype(float)
        jj = np.einsum("ncki,ncko->nio", jac * w, jac)  # (N, 3, 3)
        jr = np.einsum("ncki,nck->ni", jac * w, np.nan_to_num(r))  # (N, 3)
        step = np.linalg.solve(jj + 1e-12 * np.eye(3), jr[..., None])[..., 0]
        x -= step
    return x


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ipet", default=str(B.ROOT / "target" / "release" / "ipet"))
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    work = a.out or Path(tempfile.mkdtemp(prefix="pose2sim-frontier-"))
    work.mkdir(parents=True, exist_ok=True)
    skel = work / "body25b.toml"
    skel.write_text(B.skeleton_toml())
    cams = B.cameras(CALIB)
    folders = sorted((TRIAL / "pose").glob("cam*_json"))
    session = work / "session"

    def run(*args: str) -> str:
        return subprocess.run(
            [a.ipet, "-q", *args], check=True, capture_output=True, text=True
        ).stdout

    if not (session / "keypoints2d").is_dir():
        pairs = [f"{c['name']}={f}" for c, f in zip(cams, folders, strict=True)]
        run("import", str(session), "--calibration", str(CALIB), "--format", "openpose",
            "--keypoints", "body25b", "--skeleton", str(skel), "--fps", "60", *pairs)  # fmt: skip
    names = list(B.PARENTS)
    trc_names, trc = B.read_trc(next((TRIAL / "pose-3d").glob("*_0-100.trc")))
    idx = [
        names.index(next(k for k in names if B.TRC_NAME.get(k, k) == m))
        for m in trc_names
    ]
    dets = [B.detections(f, [names[i] for i in idx]) for f in folders]

    def triangulate(stages: list[str]) -> tuple[np.ndarray, dict]:
        run("triangulate", str(session), "--skeleton", str(skel), *stages)
        z = np.load(session / "triangulated" / "body25b.npz")
        rep = tomllib.loads(
            (session / "triangulated" / "body25b_report.toml").read_text()
        )
        return z["points"][:, idx].astype(np.float64), rep

    default, _ = triangulate([])
    robust, rep = triangulate(["--stages", "robust"])
    sigma = float(rep["robust"]["estimated_noise_px"])
    frames = min(len(robust), len(trc), *(len(d) for d in dets))
    dets = [d[:frames] for d in dets]
    obs = np.stack([d[..., :2] for d in dets], 2)  # (F, J, C, 2)
    have = np.stack([d[..., 2] > 0 for d in dets], 2)  # (F, J, C)
    theirs = trc[:frames]
    common = np.isfinite(theirs[..., 0]) & np.isfinite(robust[:frames, :, 0])

    def score(pts: np.ndarray) -> tuple[float, float]:
        e = B.reprojection(cams, dets, pts, common & np.isfinite(pts[..., 0]))
        return float(np.median(e)), float(np.percentile(e, 90))

    # every (point, subset of its views with at least two)
    fj = np.argwhere(common & (have.sum(-1) >= 2))
    probs, owner = [], []
    for n, (f, j) in enumerate(fj):
        views = np.flatnonzero(have[f, j])
        for k in range(2, len(views) + 1):
            for sub in itertools.combinations(views, k):
                m = np.zeros(len(cams), bool)
                m[list(sub)] = True
                probs.append(m)
                owner.append(n)
    mask = np.array(probs)
    owner = np.array(owner)
    o = obs[fj[:, 0], fj[:, 1]][owner]
    x = fit_subsets(cams, o, mask, robust[fj[:, 0], fj[:, 1]][owner])
    e = np.linalg.norm(np.stack([B.project(c, x) for c in cams], 1) - o, axis=-1)
    valid = have[fj[:, 0], fj[:, 1]][owner]
    e = np.where(valid, e, 0.0)  # (P, C), views the point lacks count 0
    n_sub = mask.sum(1)

    def choose(cost: np.ndarray) -> np.ndarray:
        """Per point the subset of least `cost` (ties: more views), as (F, J, 3) points."""
        out = np.full((frames, len(idx), 3), np.nan)
        key = np.lexsort((-n_sub, cost, owner))
        first = key[np.r_[True, owner[key][1:] != owner[key][:-1]]]
        out[fj[owner[first], 0], fj[owner[first], 1]] = x[first]
        return out

    p2s_med, _ = score(theirs)
    rows = [
        ("ipet default", score(default)),
        ("ipet robust stage", score(robust)),
        ("Pose2Sim", score(theirs)),
        ("all views", score(choose(-n_sub.astype(float)))),
    ]
    for k in (2.0, 2.448, 3.0, 4.0):
        c = k * sigma
        rows.append(
            (f"truncated {k} sigma", score(choose((np.minimum(e, c) ** 2).sum(1))))
        )
    ani = B.aniposelib_optim(session, names, frames)
    if ani is not None:
        rows.insert(3, ("aniposelib optim", score(ani[0][:, idx])))
        ani_p90 = rows[3][1][1]
    else:
        ani_p90 = 27.53  # measured with aniposelib 0.8.0 (scripts/bench_pose2sim.py)
    hits = (e < p2s_med).sum(1) + (e < ani_p90).sum(1)
    rows.append(
        ("oracle (the bar's values)", score(choose(-hits + 1e-9 * (e**2).sum(1))))
    )
    print(
        f"pose2sim trial, raw pose/ folders, {frames} frames; noise sigma {sigma:.2f} px; "
        f"bar: median <= {p2s_med:.2f}, p90 <= {ani_p90:.2f} px"
    )
    for label, (med, p90) in rows:
        box = "in the box" if med <= p2s_med and p90 <= ani_p90 else ""
        print(f"  {label:<26} median {med:6.2f} px  p90 {p90:6.2f} px  {box}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
