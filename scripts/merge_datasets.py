"""Merge synthetic datasets into one training set: the first keeps its splits, the others
join as training sessions.

`ipmg train` reads one dataset folder (`dataset.toml` + `sessions/`). To train on more
sessions than one `ipet synth` run without changing the first set's train / val split (its
val sessions stay the ones a bundle was measured on), this writes a folder whose
`dataset.toml` is the first set's (plus a top-level `merged` list naming the others), followed by every dog, human and session of the others with
their ids prefixed (`x1-dog03`, `x1-s0001`, ...) and `split = "train"`; the session folders
are symbolic links (nothing is copied). The prefixed dogs are other individuals (another
seed), so a val dog of the first set is still unseen in training.

Usage: python scripts/merge_datasets.py --out DIR FIRST EXTRA [EXTRA ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
from pathlib import Path
from typing import Any


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"unsupported TOML value {v!r}")


def _table(name: str, row: dict[str, Any]) -> str:
    lines = [f"[[{name}]]"]
    for k, v in row.items():
        if isinstance(v, dict | list):
            raise TypeError(f"nested value {k} in a [[{name}]] entry")
        lines.append(f"{k} = {_value(v)}")
    return "\n".join(lines) + "\n"


def merge(out: Path, first: Path, extras: list[Path]) -> tuple[int, int]:
    """Writes `out` (module docstring); returns (sessions in all, of which train)."""
    text = (first / "dataset.toml").read_text()
    sets = [
        (extra, tomllib.loads((extra / "dataset.toml").read_text())) for extra in extras
    ]
    # a top-level key must come before the first table: what was merged, for model cards
    merged = [
        f"{e.name} (seed {x.get('seed', '?')}): {len(x['sessions'])} sessions, train"
        for e, x in sets
    ]
    blocks = [
        f"merged = [{', '.join(_value(m) for m in merged)}]\n",
        text.rstrip() + "\n",
    ]
    links = [
        (first / "sessions" / s["id"], s["id"]) for s in tomllib.loads(text)["sessions"]
    ]
    for k, (extra, x) in enumerate(sets, 1):
        p = f"x{k}-"
        blocks.append(
            f"\n# merged from {extra} (seed {x.get('seed', '?')}), every session train\n"
        )
        for d in x.get("dogs", []):
            blocks.append("\n" + _table("dogs", {**d, "id": p + d["id"]}))
        for h in x.get("humans", []):
            blocks.append("\n" + _table("humans", {**h, "id": p + h["id"]}))
        for s in x["sessions"]:
            row = {**s, "id": p + s["id"], "dog": p + s["dog"], "human": p + s["human"]}
            blocks.append("\n" + _table("sessions", {**row, "split": "train"}))
            links.append((extra / "sessions" / s["id"], row["id"]))
    (out / "sessions").mkdir(parents=True, exist_ok=False)
    for src, sid in links:
        os.symlink(src.resolve(), out / "sessions" / sid)
    tmp = out / "dataset.toml.tmp"
    tmp.write_text("".join(blocks))
    sessions = tomllib.loads(tmp.read_text())[
        "sessions"
    ]  # refuses a file that does not parse
    tmp.rename(out / "dataset.toml")
    return len(sessions), sum(s["split"] == "train" for s in sessions)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--out", required=True, type=Path, help="folder to create (must not exist)"
    )
    ap.add_argument("first", type=Path, help="dataset whose splits are kept")
    ap.add_argument(
        "extra", type=Path, nargs="+", help="datasets added as training sessions"
    )
    a = ap.parse_args()
    for d in [a.first, *a.extra]:
        if not (d / "dataset.toml").is_file():
            print(
                f"error: {d / 'dataset.toml'}: not found; pass folders written by ipet synth",
                file=sys.stderr,
            )
            return 2
    if a.out.exists():
        print(f"error: {a.out}: already exists; pass a new folder", file=sys.stderr)
        return 2
    n, n_train = merge(a.out, a.first, a.extra)
    print(f"{a.out}: {n} sessions ({n_train} train, {n - n_train} val)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
