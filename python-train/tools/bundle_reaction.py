"""Record a bundle's command following in its manifest and model card.

  python tools/bundle_reaction.py BUNDLE DATA [--seeds 3]

For a bundle exported before `ipmg train` ran its reaction check (models/ipmg-small): fits
the behaviour classifier on DATA's train split, samples the bundle's PyTorch system on the
val windows (stride T/2, `seeds` samples each) and scores them as `ipmg train` does
(:func:`ipmg.train.reaction_metrics`). Writes `metrics.reaction` into BUNDLE/manifest.json
(which `ipet generate` prints), BUNDLE/reaction.md, and a "Reaction to commands" section of
BUNDLE/MODEL_CARD.md. The bundle's model files (and their hashes) are not touched.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

import torch

from ipmg.runutil import strict_json
from ipmg.system import load_system
from ipmg.train import reaction_metrics
from ipmg.windows import load_windows


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundle", type=Path)
    ap.add_argument("data", type=Path)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    man_path = a.bundle / "manifest.json"
    man = json.loads(man_path.read_text())
    sysm = load_system(a.bundle)
    d = sysm.cfg["data"]
    tr = load_windows(a.data, "train", d["window"], d["stride"], d["source"])
    with tempfile.TemporaryDirectory() as tmp:
        rx = reaction_metrics(sysm, a.data, tr, Path(tmp), "cpu", seeds=a.seeds)
        if "skipped" in rx:
            print(f"{a.data}: reaction not scored: {rx['skipped']}", file=sys.stderr)
            return 2
        md = (Path(tmp) / "reaction.md").read_text()
    rx["data"] = f"{a.data}: val split"
    man.setdefault("metrics", {})["reaction"] = rx
    man_path.write_text(json.dumps(strict_json(man), indent=1, allow_nan=False) + "\n")
    (a.bundle / "reaction.md").write_text(md)
    card = a.bundle / "MODEL_CARD.md"
    text = card.read_text() if card.exists() else ""
    section = (
        "## Reaction to commands (validation sessions)\n\n"
        f"Recorded after export with `python tools/bundle_reaction.py` on `{a.data}` "
        f"(its val split; the behaviour classifier fit on its train split).\n\n"
        + md.split("\n", 2)[2].lstrip()
    )
    text = re.sub(r"## Reaction to commands.*?(?=\n## |\Z)", "", text, flags=re.DOTALL).rstrip()
    card.write_text(text + "\n\n" + section.rstrip() + "\n")
    print(
        f"{a.bundle}: fidelity {rx['fidelity']:.2f} ± {rx['fidelity_ci95']:.2f} "
        f"({rx['events']} events), written to manifest.json, reaction.md, MODEL_CARD.md"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
