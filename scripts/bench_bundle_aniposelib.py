#!/usr/bin/env python3
"""aniposelib side of scripts/bench_bundle.sh: bundle adjustment of an anipose calibration.

Usage: bench_bundle_aniposelib.py CALIBRATION.toml POINTS.npz OUT.toml [--every 10] [--seed 0]
       bench_bundle_aniposelib.py CALIBRATION.toml POINTS.npz --score OTHER.toml [--every 10]

Loads the calibration with aniposelib.cameras.CameraGroup.load and the (C, N, 2) array `p2d`,
runs `cgroup.bundle_adjust_iter(p2d[:, ::every])` with aniposelib's defaults, and prints
`key value` lines: median reprojection errors before and after (aniposelib's own
`triangulate` + `reprojection_error`), on the subset and on all points, and the wall time.
The refined calibration is written to OUT.toml (`cgroup.dump`), so that ipet can score it with
the same measure as its own result. With `--score OTHER.toml` nothing is adjusted: OTHER.toml
(e.g. ipet's result) is scored with aniposelib's measures instead.

Camera order: `CameraGroup.load` sorts the `[cam_N]` keys as text (cam_0, cam_1, cam_10, ...),
while the rows of `p2d` follow the numeric order; the cameras are put back into numeric order
(by name) before anything else.

Two medians are printed for each case:
- `median_point`: aniposelib's `average_error(median=True)` definition, the median over points of
  the mean error over the point's views (`reprojection_error(..., mean=True)`);
- `median_obs`: the median over all observations (what ipet's `reprojection_median` reports).
"""

import argparse
import time

import numpy as np
import toml
from aniposelib.cameras import CameraGroup


def load_numeric(path):
    """CameraGroup with the cameras in numeric [cam_N] order."""
    table = toml.load(path)
    keys = sorted((k for k in table if k.startswith("cam_")), key=lambda k: int(k[4:]))
    names = [table[k]["name"] for k in keys]
    cgroup = CameraGroup.load(path)
    return cgroup.subset_cameras_names(names)


def medians(cgroup, p2d):
    """(median over points of the per-point mean error, median over observations), pixels."""
    p3d = cgroup.triangulate(p2d)
    per_point = cgroup.reprojection_error(p3d, p2d, mean=True)
    full = np.linalg.norm(cgroup.reprojection_error(p3d, p2d, mean=False), axis=2)
    return float(np.nanmedian(per_point)), float(np.nanmedian(full))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("calibration")
    ap.add_argument("points")
    ap.add_argument("out", nargs="?")
    ap.add_argument(
        "--score", help="only score this calibration with aniposelib's measures"
    )
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    np.random.seed(args.seed)
    p2d = np.load(args.points)["p2d"].astype("float64")
    if args.score:
        other = load_numeric(args.score)
        sub = p2d[:, :: args.every]
        for name, arr in (("subset", sub), ("all", p2d)):
            mp, mo = medians(other, arr)
            print(f"score_{name}_median_point_px {mp:.3f}")
            print(f"score_{name}_median_obs_px {mo:.3f}")
        return
    if not args.out:
        ap.error("OUT.toml is required unless --score is given")
    cgroup = load_numeric(args.calibration)
    assert p2d.shape[0] == len(cgroup.cameras), (p2d.shape, len(cgroup.cameras))
    sub = p2d[:, :: args.every]
    print(f"points_all {p2d.shape[1]}")
    print(f"points_subset {sub.shape[1]}")

    mp, mo = medians(cgroup, sub)
    print(f"before_subset_median_point_px {mp:.3f}")
    print(f"before_subset_median_obs_px {mo:.3f}")
    mp, mo = medians(cgroup, p2d)
    print(f"before_all_median_point_px {mp:.3f}")
    print(f"before_all_median_obs_px {mo:.3f}", flush=True)

    t0 = time.perf_counter()
    returned = cgroup.bundle_adjust_iter(sub)
    seconds = time.perf_counter() - t0
    print(f"bundle_adjust_iter_returned_px {float(returned):.3f}")
    print(f"seconds {seconds:.3f}")

    mp, mo = medians(cgroup, sub)
    print(f"after_subset_median_point_px {mp:.3f}")
    print(f"after_subset_median_obs_px {mo:.3f}")
    mp, mo = medians(cgroup, p2d)
    print(f"after_all_median_point_px {mp:.3f}")
    print(f"after_all_median_obs_px {mo:.3f}")
    cgroup.dump(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
