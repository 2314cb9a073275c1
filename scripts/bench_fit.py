"""Summarise scripts/bench_fit.sh: ipet fit vs the SMALify-schedule PyTorch reference."""

import json
import sys
import tomllib
from pathlib import Path

import numpy as np

out = Path(sys.argv[1])
rows = []
for s in map(Path, sys.argv[2:]):
    rep = tomllib.loads((s / "fit" / "dog_report.toml").read_text())
    ref = json.loads((s / "smalify_ref.json").read_text())
    tri = np.load(s / "triangulated" / "dog.npz")["points"]
    gt = np.load(s / "gt" / "dog.npz")["keypoints"]
    tri_gt = float(np.nanmean(np.linalg.norm(tri - gt, axis=-1)) * 1000)
    rows.append((s.name, rep, ref, tri_gt))
print(
    f"{'session':8} {'frames':>6} | {'ipet f/s':>9} {'ref f/s':>8} {'speed x':>8} | "
    f"{'tri-gt mm':>9} | {'ipet->in':>8} {'ref->in':>8} | {'ipet-gt':>8} {'ref-gt':>8} | {'bone deg':>8} {'torso':>6}"
)
for name, rep, ref, tri_gt in rows:
    print(
        f"{name:8} {rep['frames']:6d} | {rep['frames_per_second']:9.0f} {ref['frames_per_second']:8.1f} "
        f"{rep['frames_per_second'] / ref['frames_per_second']:8.0f} | {tri_gt:9.2f} | "
        f"{rep['keypoint_error_mm']:8.2f} {ref['keypoint_error_mm']:8.2f} | "
        f"{rep['fit_gt_error_mm']:8.2f} {ref['fit_gt_error_mm']:8.2f} | "
        f"{rep['bone_direction_error_deg']:8.2f} {rep['torso_orientation_error_deg']:6.2f}"
    )
m = lambda k: float(np.mean([r[1][k] for r in rows]))
mr = lambda k: float(np.mean([r[2][k] for r in rows]))
tri = float(np.mean([r[3] for r in rows]))
print(
    f"\nmean: ipet {m('frames_per_second'):.0f} frames/s vs reference {mr('frames_per_second'):.1f} "
    f"-> speed ratio {m('frames_per_second') / mr('frames_per_second'):.0f}x (target >= 100 frames/s)"
)
print(
    f"keypoint error to the triangulated input: ipet {m('keypoint_error_mm'):.2f} mm, reference "
    f"{mr('keypoint_error_mm'):.2f} mm; triangulation vs gt {tri:.2f} mm -> ipet ratio "
    f"{m('keypoint_error_mm') / tri:.2f} (target <= 1.5)"
)
print(
    f"fitted keypoints vs gt: ipet {m('fit_gt_error_mm'):.2f} mm, reference {mr('fit_gt_error_mm'):.2f} mm"
)
try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    sys.exit(0)
name = rows[0][0]
s = Path(sys.argv[2])
fit = np.load(s / "fit" / "dog.npz")
ref = np.load(s / "smalify_ref.npz")
gt = np.load(s / "gt" / "dog.npz")["keypoints"]
tri = np.load(s / "triangulated" / "dog.npz")["points"]
fps = float(fit["fps"][0])
t = np.arange(gt.shape[0]) / fps
fig, ax = plt.subplots(figsize=(10, 4))
ax.plot(
    t,
    np.nanmean(np.linalg.norm(tri - gt, axis=-1), 1) * 1000,
    label="triangulated vs gt",
    lw=0.8,
)
ax.plot(
    t,
    np.linalg.norm(fit["keypoints"] - gt, axis=-1).mean(1) * 1000,
    label="ipet fit vs gt",
    lw=0.8,
)
ax.plot(
    t,
    np.linalg.norm(ref["keypoints"] - gt, axis=-1).mean(1) * 1000,
    label="SMALify-schedule ref vs gt",
    lw=0.8,
)
ax.set_xlabel("time (s)")
ax.set_ylabel("mean keypoint error (mm)")
ax.set_title(f"{name}: built-in dog model, {gt.shape[0]} frames")
ax.legend()
fig.tight_layout()
fig.savefig(out / "bench_fit.png", dpi=110)
print(f"wrote {out / 'bench_fit.png'}")
