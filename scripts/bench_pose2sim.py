"""ipet against Pose2Sim on Pose2Sim's own real demo trial (issue 16's bar): the same OpenPose
BODY_25B detections (4 cameras, 60 fps), imported with `ipet import` and triangulated with
`ipet triangulate` (defaults), scored beside Pose2Sim's published unfiltered TRC.

Per method, on the 21 markers of the TRC: coverage of (frame, marker) entries, reprojection
error (px) over every (frame, marker, camera) detection with score > 0 where *both* methods
have a 3D point (the same entries), and the per-clip std of the limb lengths (thigh, shank,
upper arm, forearm; m).

With a Python that has aniposelib (target/bench-venv, made by scripts/bench_triangulate.sh) a
third row is aniposelib `triangulate_optim` on the same imported detections, and every figure
is over the entries all three have.

Usage: python scripts/bench_pose2sim.py [--trial DIR] [--calib FILE] [--ipet BIN] [--folder
pose-associated|pose] [--out DIR]. Prints a table and one JSON line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "pose2sim"

# BODY_25B as ipet joints (OpenPose's names), with a tree for the refine's bones.
PARENTS = {
    "LHip": "",
    "RHip": "LHip",
    "LKnee": "LHip",
    "LAnkle": "LKnee",
    "LBigToe": "LAnkle",
    "LSmallToe": "LBigToe",
    "LHeel": "LAnkle",
    "RKnee": "RHip",
    "RAnkle": "RKnee",
    "RBigToe": "RAnkle",
    "RSmallToe": "RBigToe",
    "RHeel": "RAnkle",
    "UpperNeck": "LHip",
    "LShoulder": "UpperNeck",
    "RShoulder": "UpperNeck",
    "LElbow": "LShoulder",
    "RElbow": "RShoulder",
    "LWrist": "LElbow",
    "RWrist": "RElbow",
    "HeadTop": "UpperNeck",
    "Nose": "UpperNeck",
    "LEye": "Nose",
    "REye": "Nose",
    "LEar": "LEye",
    "REar": "REye",
}
# Pose2Sim's TRC names for BODY_25B's neck and head top
TRC_NAME = {"UpperNeck": "Neck", "HeadTop": "Head"}
LIMBS = [
    ("RHip", "RKnee"),
    ("LHip", "LKnee"),
    ("RKnee", "RAnkle"),
    ("LKnee", "LAnkle"),
    ("RShoulder", "RElbow"),
    ("LShoulder", "LElbow"),
    ("RElbow", "RWrist"),
    ("LElbow", "LWrist"),
]


def skeleton_toml() -> str:
    names = list(PARENTS)
    sym = [
        [n, "R" + n[1:]] for n in names if n.startswith("L") and "R" + n[1:] in PARENTS
    ]
    return (
        'name = "body25b"\n'
        f"joints = {json.dumps(names)}\n"
        f"parents = {json.dumps([PARENTS[n] for n in names])}\n"
        f"symmetric = {json.dumps(sym)}\n"
    )


def read_trc(path: Path) -> tuple[list[str], np.ndarray]:
    """Marker names and (F, M, 3) points in the calibration's frame: Pose2Sim writes its
    Y-up TRC as (X, Y, Z) = world (Y, Z, X), i.e. world = (Z, X, Y) of the columns."""
    lines = path.read_text().splitlines()
    names = [n for n in lines[3].split("\t")[2:] if n]
    rows = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    a = np.array(
        [[float(v) if v else np.nan for v in r[2 : 2 + 3 * len(names)]] for r in rows]
    )
    trc = a.reshape(len(rows), len(names), 3)
    return names, trc[..., [2, 0, 1]]


def cameras(calib: Path) -> list[dict]:
    t = tomllib.loads(calib.read_text())
    out = []
    for k, c in t.items():
        if k == "metadata" or not isinstance(c, dict):
            continue
        out.append(
            {
                "name": c.get("name", k),
                "K": np.array(c["matrix"], float),
                "d": np.array(
                    list(c["distortions"]) + [0.0] * (5 - len(c["distortions"]))
                ),
                "r": np.array(c["rotation"], float),
                "t": np.array(c["translation"], float),
            }
        )
    return out


def rodrigues(r: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(r)
    if th < 1e-15:
        return np.eye(3)
    k = r / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def project(cam: dict, x: np.ndarray) -> np.ndarray:
    """(..., 3) world -> (..., 2) distorted pixels (OpenCV model)."""
    xc = x @ rodrigues(cam["r"]).T + cam["t"]
    p = xc[..., :2] / xc[..., 2:3]
    k1, k2, p1, p2, k3 = cam["d"]
    r2 = (p**2).sum(-1)
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = (
        p[..., 0] * radial
        + 2 * p1 * p[..., 0] * p[..., 1]
        + p2 * (r2 + 2 * p[..., 0] ** 2)
    )
    yd = (
        p[..., 1] * radial
        + p1 * (r2 + 2 * p[..., 1] ** 2)
        + 2 * p2 * p[..., 0] * p[..., 1]
    )
    K = cam["K"]
    return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], -1)


def detections(folder: Path, names: list[str]) -> np.ndarray:
    """(F, J, 3) people[0] of an OpenPose JSON folder in `names` order (NaN / 0 missing)."""
    files = sorted(folder.glob("*.json"))
    out = np.full((len(files), len(names), 3), np.nan)
    out[..., 2] = 0
    order = list(PARENTS)
    body25b = [
        "Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow",
        "LWrist", "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "UpperNeck",
        "HeadTop", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
    ]  # fmt: skip
    assert sorted(order) == sorted(body25b)
    for f, p in enumerate(files):
        people = json.loads(p.read_text()).get("people", [])
        if not people or not people[0].get("pose_keypoints_2d"):
            continue
        a = np.array(people[0]["pose_keypoints_2d"], float).reshape(-1, 3)
        for j, n in enumerate(names):
            x, y, s = a[body25b.index(n)]
            if s > 0:
                out[f, j] = (x, y, s)
    return out


def reprojection(cams, dets, pts, common) -> np.ndarray:
    """Errors (px) of every detection with score > 0 at the `common` (F, J) entries."""
    errs = []
    for c, cam in enumerate(cams):
        q = project(cam, np.nan_to_num(pts))
        e = np.linalg.norm(q - dets[c][..., :2], axis=-1)
        ok = common & (dets[c][..., 2] > 0)
        errs.append(e[ok])
    return np.concatenate(errs)


def limb_std(pts: np.ndarray, names: list[str]) -> dict:
    out = {}
    for a, b in LIMBS:
        d = np.linalg.norm(pts[:, names.index(a)] - pts[:, names.index(b)], axis=-1)
        d = d[np.isfinite(d)]
        out[f"{a}-{b}"] = (
            (float(np.mean(d)), float(np.std(d))) if d.size else (np.nan, np.nan)
        )
    return out


def aniposelib_optim(
    session: Path, names: list[str], frames: int
) -> tuple[np.ndarray, float] | None:
    """aniposelib's `triangulate_optim` (bone constraints from PARENTS, scores, default
    DLT init) on the very detections `ipet import` wrote (so only the triangulation differs),
    when this Python has aniposelib (e.g. target/bench-venv of scripts/bench_triangulate.sh);
    (F, J, 3) points and seconds, else None."""
    try:
        from aniposelib.cameras import CameraGroup
    except ImportError:
        return None
    cg = CameraGroup.load(str(session / "calibration.toml"))
    p2d, sc = [], []
    for n in cg.get_names():
        a = np.load(session / "keypoints2d" / f"{n}.npz")["body25b"].astype(np.float64)
        a = a[:frames]
        s = np.nan_to_num(a[..., 2])
        xy = a[..., :2].copy()
        xy[~(s > 0)] = np.nan
        p2d.append(xy)
        sc.append(s)
    bones = [
        [c, names.index(p)] for c, p in enumerate(PARENTS.values()) if p
    ]  # child, parent
    t = time.perf_counter()
    p3 = cg.triangulate_optim(
        np.stack(p2d), constraints=bones, scores=np.stack(sc), init_progress=False
    )
    return p3, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trial", type=Path, default=DATA / "S00_P00_T01_BalancingTrial")
    ap.add_argument("--calib", type=Path, default=DATA / "Calib_qualisys.toml")
    ap.add_argument("--ipet", default=str(ROOT / "target" / "release" / "ipet"))
    ap.add_argument(
        "--folder", default="pose-associated", choices=["pose-associated", "pose"]
    )
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument(
        "--stages",
        default=None,
        help="ipet triangulate --stages (default: its default)",
    )
    ap.add_argument(
        "--args",
        default="",
        help="more ipet triangulate arguments, one string (e.g. '--threshold 30')",
    )
    a = ap.parse_args()
    work = a.out or Path(tempfile.mkdtemp(prefix="bench-pose2sim-"))
    work.mkdir(parents=True, exist_ok=True)
    skel = work / "body25b.toml"
    skel.write_text(skeleton_toml())
    cams = cameras(a.calib)
    folders = sorted((a.trial / a.folder).glob("cam*_json"))
    session = work / "session"
    pairs = [f"{c['name']}={f}" for c, f in zip(cams, folders)]
    t0 = time.perf_counter()
    run = lambda *args: subprocess.run(
        [a.ipet, "-q", *args], check=True, capture_output=True, text=True
    )
    if session.exists():
        import shutil

        shutil.rmtree(session)
    run("import", str(session), "--calibration", str(a.calib), "--format", "openpose",
        "--keypoints", "body25b", "--skeleton", str(skel), "--fps", "60", *pairs)  # fmt: skip
    t1 = time.perf_counter()
    tri = subprocess.run(
        [a.ipet, "triangulate", str(session), "--skeleton", str(skel),
         *(["--stages", a.stages] if a.stages else []), *a.args.split()],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    t2 = time.perf_counter()
    z = np.load(session / "triangulated" / "body25b.npz")
    names = list(PARENTS)
    ipet_pts = z["points"].astype(np.float64)
    source = z["source"]
    trc_names, trc = read_trc(next((a.trial / "pose-3d").glob("*_0-100.trc")))
    idx = [
        names.index(next(k for k in names if TRC_NAME.get(k, k) == m))
        for m in trc_names
    ]
    ours = ipet_pts[:, idx]
    dets = [detections(f, [names[i] for i in idx]) for f in folders]
    frames = min(len(ours), len(trc), *(len(d) for d in dets))
    ours, theirs = ours[:frames], trc[:frames]
    dets = [d[:frames] for d in dets]
    have_o, have_t = np.isfinite(ours[..., 0]), np.isfinite(theirs[..., 0])
    common = have_o & have_t
    sub = [names[i] for i in idx]
    rows = [("ipet", ours, have_o), ("Pose2Sim", theirs, have_t)]
    ani = aniposelib_optim(session, names, frames)
    if ani is not None:
        pts = ani[0][:, idx]
        have_a = np.isfinite(pts[..., 0])
        common &= have_a
        rows.append(("aniposelib", pts, have_a))
    res = {}
    for label, pts, have in rows:
        e = reprojection(cams, dets, pts, common)
        res[label] = {
            "coverage": float(have.mean()),
            "reproj_median_px": float(np.median(e)),
            "reproj_p90_px": float(np.percentile(e, 90)),
            "limbs": limb_std(pts, sub),
        }
    fr = (
        np.bincount(source[:frames, idx].ravel(), minlength=4)
        / source[:frames, idx].size
    )
    res["ipet"]["sources"] = dict(
        zip(["missing", "measured", "smoothed", "filled"], fr.tolist())
    )
    res["ipet"]["seconds"] = {"import": t1 - t0, "triangulate": t2 - t1}
    if ani is not None:
        res["aniposelib"]["seconds"] = {"triangulate_optim": ani[1]}
    res["ipet"]["console"] = [ln for ln in tri.stdout.splitlines() if "robust:" in ln]
    res["entries_compared"] = int(common.sum())
    print(
        f"pose2sim {a.trial.name} ({a.folder}), {frames} frames, 4 cameras, 21 markers"
    )
    for label, *_ in rows:
        r = res[label]
        stds = [s for _m, s in r["limbs"].values()]
        print(
            f"  {label:<9} coverage {r['coverage']:.3f}  reprojection median {r['reproj_median_px']:.2f} px"
            f"  p90 {r['reproj_p90_px']:.2f} px  limb-length std mean {1000 * np.nanmean(stds):.1f} mm"
        )
    print("  ipet " + "; ".join(res["ipet"]["console"]).strip())
    print(json.dumps(res))


if __name__ == "__main__":
    sys.exit(main())
