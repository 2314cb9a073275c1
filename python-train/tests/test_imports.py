"""Module structure: every ``ipmg`` module imports on its own, the evaluator does not pull in
training (``ipmg.train``) or the tables (``ipmg.tables``), and no two modules import each
other (the run utilities live in ``ipmg.runutil``, the section configs in ``ipmg.config``)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "ipmg"


def _modules() -> list[str]:
    out = []
    for p in sorted(PKG.rglob("*.py")):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def _imports(module: str) -> set[str]:
    """``ipmg`` modules that ``module`` imports anywhere in its source (also inside
    functions), resolved to module names."""
    rel = Path(*module.split("."))
    path = PKG.parent / rel / "__init__.py"
    is_pkg = path.exists()
    if not is_pkg:
        path = PKG.parent / rel.with_suffix(".py")
    package = module if is_pkg else module.rsplit(".", 1)[0]
    known = set(_modules())
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "ipmg"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "ipmg":
                continue
            subs = {f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in known}
            out |= subs
            if len(subs) < len(node.names):  # names of the module itself, not only submodules
                out.add(mod)
    return {m for m in out if m in known and m != module}


#: run in a fresh interpreter: the heavy third-party packages once, then every ipmg module in a
#: forked child that has no ipmg module loaded yet (an import-order cycle fails there)
_ISOLATED = """
import os, sys, traceback
import numpy, torch, onnx, onnxruntime  # noqa: F401  (shared by all children, not ipmg)
bad = []
for m in sys.argv[1:]:
    pid = os.fork()
    if pid == 0:
        try:
            assert not [k for k in sys.modules if k.split(".")[0] == "ipmg"]
            __import__(m)
        except BaseException:
            traceback.print_exc()
            os._exit(1)
        os._exit(0)
    if os.waitpid(pid, 0)[1] != 0:
        bad.append(m)
print("failed:", bad)
sys.exit(1 if bad else 0)
"""


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_every_module_imports_in_isolation() -> None:
    p = subprocess.run(
        [sys.executable, "-c", _ISOLATED, *_modules()], capture_output=True, text=True, check=False
    )
    assert p.returncode == 0, (p.stdout + p.stderr)[-4000:]
    assert "failed: []" in p.stdout


def test_evaluation_does_not_import_training_or_tables() -> None:
    code = (
        "import sys, ipmg.evaluation, ipmg.evaluation.evaluator, ipmg.evaluation.cli, "
        "ipmg.evaluation.reaction\n"
        "bad = sorted(m for m in ('ipmg.train', 'ipmg.tables') if m in sys.modules)\n"
        "assert not bad, bad\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    # not even inside functions: the evaluator's code never reaches for training or the tables
    for m in _modules():
        if m.startswith("ipmg.evaluation"):
            assert not {"ipmg.train", "ipmg.tables"} & _imports(m), m


def test_no_import_cycles() -> None:
    """The graph of ``ipmg`` imports (module level and inside functions) has no cycle; a
    package counts as its ``__init__`` only."""
    graph = {m: _imports(m) for m in _modules()}
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle = path[path.index(n) :] + [n] if n in path else [m, n]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n, path + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
