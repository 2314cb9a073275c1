#!/usr/bin/env python3
"""Checks the crate layering of the ipet workspace (run by `make lint`).

The rules (ARCHITECTURE.md, "Crate graph"):

1. `ipet-core` is at the bottom: it depends on no other workspace crate.
2. `synth` (the synthetic capture generator) depends only on `ipet-core`.
3. Stage crates (`capture-sync`, `ipet-import`, `triangulate`, `smal-fit`, `ipmg-infer`,
   `viewer`) sit beside each other: at run time (normal and build dependencies) they depend
   only on `ipet-core`. Stages talk through files, never through each other's code, and the
   synthetic generator is only ever a dev-dependency (tests, examples, benches).
4. The `ipet` binary is on top and may depend on every crate; no crate depends on it.

Reads `cargo metadata --no-deps`; prints every violation and exits 1 when there is one.
"""

from __future__ import annotations

import json
import subprocess
import sys

CORE = "ipet-core"
GENERATOR = "synth"
STAGES = {
    "capture-sync",
    "ipet-import",
    "triangulate",
    "smal-fit",
    "ipmg-infer",
    "viewer",
}
BINARY = "ipet"


def main() -> int:
    meta = json.loads(
        subprocess.run(
            ["cargo", "metadata", "--format-version", "1", "--no-deps"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    )
    members = {p["name"]: p for p in meta["packages"]}
    known = {CORE, GENERATOR, BINARY} | STAGES
    errors: list[str] = []
    for name in sorted(set(members) - known):
        errors.append(
            f"{name}: a workspace crate scripts/check_layering.py does not know; "
            "add it to CORE/STAGES there (and to ARCHITECTURE.md's crate graph)"
        )
    for name, pkg in sorted(members.items()):
        for dep in pkg["dependencies"]:
            target = dep["name"]
            if target not in members:
                continue
            kind = dep["kind"] or "normal"  # null = [dependencies]
            where = f"{pkg['manifest_path']}: [{'dependencies' if kind == 'normal' else kind + '-dependencies'}]"
            if target == BINARY:
                errors.append(
                    f"{where} has `{BINARY}`: nothing may depend on the binary"
                )
            elif name == CORE:
                errors.append(
                    f"{where} has `{target}`: ipet-core depends on no workspace crate"
                )
            elif name == GENERATOR and kind != "dev" and target != CORE:
                errors.append(
                    f"{where} has `{target}`: synth depends only on ipet-core"
                )
            elif name in STAGES and kind != "dev" and target != CORE:
                why = (
                    "the synthetic generator is a dev-dependency only"
                    if target == GENERATOR
                    else "stage crates talk through files, not through each other"
                )
                errors.append(
                    f"{where} has `{target}`: {why}; move it to [dev-dependencies]"
                )
    if errors:
        for e in errors:
            print(f"layering: {e}", file=sys.stderr)
        return 1
    stages = ", ".join(sorted(STAGES & set(members)))
    print(f"layering ok: {CORE} <- {GENERATOR}; {CORE} <- {{{stages}}} <- {BINARY}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
