"""Helper of scripts/check_generate_reaction.sh: does generated dog motion react to "sit"?

For every "sit" / "down" command of the sessions, the withers height (keypoint 7, z) is
compared between the second before the command and the 4 s after it starts: a drop of more
than 5 cm (of the 0.25 s moving average) is a reaction. The same measure on the ground truth
dog (gt/dog.npz) and the behaviour model's `complied` flag give the reference rates. The
control: the same measure at every whole second t with no command starting in [t - 3 s, t + 4 s]
(the rate at which the withers drops anyway); a model that reacts to the
command drops more often after it than at the control moments.
Usage: python check_generate_reaction.py DATASET
"""

import json
import sys
import tomllib
from pathlib import Path

import numpy as np


def drop(z: np.ndarray, fps: float, start: float) -> float:
    k = max(1, int(0.25 * fps))
    zs = np.convolve(z, np.ones(k) / k, mode="same")
    a, s, e = int(max(0, start - 1.0) * fps), int(start * fps), int(min(len(z) / fps, start + 4.0) * fps)
    if s - a < 2 or e - s < 2:
        return float("nan")
    return float(np.median(zs[a:s]) - zs[s:e].min())


def main() -> None:
    root = Path(sys.argv[1])
    rows, controls = [], []
    for sdir in sorted((root / "sessions").iterdir()):
        info = tomllib.loads((sdir / "session.toml").read_text())
        gen = sdir / "generated" / "ipmg.npz"
        if not gen.exists():
            continue
        g = np.load(gen)
        gt = np.load(sdir / "gt" / "dog.npz")["keypoints"]
        fps = float(info["fps"])
        cmds = info.get("commands", [])
        dur = gt.shape[0] / fps
        for t in np.arange(1.0, dur - 4.0, 1.0):
            if all(not (t - 3.0 <= o["start"] <= t + 4.0) for o in cmds):
                controls.append({"gt_drop_m": drop(gt[:, 7, 2], fps, t),
                                 "gen_drop_m": [drop(g["keypoints"][i, :, 7, 2], fps, t) for i in range(g["keypoints"].shape[0])]})
        for c in cmds:
            if c["word"] not in ("sit", "down"):
                continue
            d_gt = drop(gt[:, 7, 2], fps, c["start"])
            d_gen = [drop(g["keypoints"][i, :, 7, 2], fps, c["start"]) for i in range(g["keypoints"].shape[0])]
            rows.append({"session": sdir.name, "word": c["word"], "complied": bool(c.get("complied", False)),
                         "gt_drop_m": d_gt, "gen_drop_m": d_gen})
    th = 0.05
    comp = [r for r in rows if r["complied"]]
    non = [r for r in rows if not r["complied"]]
    rate = lambda rs, key: float(np.mean([x > th for r in rs for x in (r[key] if isinstance(r[key], list) else [r[key]])])) if rs else float("nan")  # noqa: E731
    out = {"commands": len(rows), "complied": len(comp), "threshold_m": th,
           "gt_reaction_rate_complied": rate(comp, "gt_drop_m"),
           "generated_reaction_rate_complied": rate(comp, "gen_drop_m"),
           "generated_reaction_rate_not_complied": rate(non, "gen_drop_m"),
           "control_moments": len(controls),
           "gt_drop_rate_control": rate(controls, "gt_drop_m"),
           "generated_drop_rate_control": rate(controls, "gen_drop_m"),
           "rows": rows}
    (root / "reaction.json").write_text(json.dumps(out, indent=1))
    print(f"sit/down commands: {len(rows)} ({len(comp)} complied by the behaviour model)")
    print(f"withers drop > {th*100:.0f} cm within 4 s: ground truth {out['gt_reaction_rate_complied']:.2f} of complied commands; "
          f"generated {out['generated_reaction_rate_complied']:.2f} (complied) / {out['generated_reaction_rate_not_complied']:.2f} (not complied) of samples")
    print(f"control ({len(controls)} moments with no command from 3 s before to 4 s after): ground truth {out['gt_drop_rate_control']:.2f}, generated {out['generated_drop_rate_control']:.2f}")


if __name__ == "__main__":
    main()
