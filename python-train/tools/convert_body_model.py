"""Convert an official SMAL / SMPL / SMPL-X / MANO model .pkl to the npz schema ``ipet fit``
reads, without chumpy or scipy installed.

The official pickles (Python 2, protocol 2) hold chumpy ``Ch`` objects and a scipy sparse
``J_regressor``. This unpickler replaces those classes with small stand-ins that keep the
pickled state and turns them into numpy arrays: a ``Ch`` keeps its value in ``x``; a
``csc_matrix``/``csr_matrix`` is rebuilt densely from ``data``, ``indices``, ``indptr``.

    python tools/convert_body_model.py smal_CVPR2017.pkl smal.npz [--betas 20]

Writes ``v_template (V,3)``, ``f (M,3) int32``, ``J_regressor (J,V)``, ``weights (V,J)``,
``kintree_table (2,J) int32`` (root parent -1), ``shapedirs (V,3,B)`` and ``posedirs`` when
present (float64). SMAL/SMPL may not be redistributed: convert your own licensed copy.
"""

from __future__ import annotations

import argparse
import pickle
import sys
from typing import Any

import numpy as np


class _Stub:
    """Stand-in for chumpy / scipy classes: keeps the pickled state."""

    _kind = "ch"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._args = args
        self._state: Any = None

    def __setstate__(self, state: Any) -> None:
        self._state = state

    def array(self) -> np.ndarray:
        st = self._state
        if isinstance(st, tuple) and len(st) == 2 and isinstance(st[1], dict):
            st = st[1]
        if not isinstance(st, dict):
            # bad file content rather than a caller's wrong argument: ValueError, as below
            raise ValueError(f"cannot read a pickled {type(self).__name__}: state {type(st)}")  # noqa: TRY004
        if self._kind == "sparse":
            shape = tuple(st.get("_shape", st.get("shape")))
            data, ind, ptr = (np.asarray(st[k]) for k in ("data", "indices", "indptr"))
            out = np.zeros(shape)
            fmt = st.get("format", "csc")
            for i in range(len(ptr) - 1):
                for p in range(ptr[i], ptr[i + 1]):
                    if fmt == "csr":
                        out[i, ind[p]] += data[p]
                    else:
                        out[ind[p], i] += data[p]
            return out
        for key in ("x", "a", "_x"):
            v = st.get(key)
            if isinstance(v, np.ndarray):
                return v
            if isinstance(v, _Stub):
                return v.array()
        raise ValueError(
            f"cannot evaluate a derived chumpy object (keys {sorted(st)}); "
            "load it once with chumpy and save plain arrays"
        )


class _Sparse(_Stub):
    _kind = "sparse"


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if module.startswith("chumpy"):
            return type(name, (_Stub,), {})
        if module.startswith("scipy.sparse"):
            return type(name, (_Sparse,), {})
        return super().find_class(module, name)


def to_array(v: Any) -> np.ndarray:
    return v.array() if isinstance(v, _Stub) else np.asarray(v)


def convert(src: str, dst: str, betas: int | None = None) -> dict[str, np.ndarray]:
    with open(src, "rb") as fh:
        d = _Unpickler(fh, encoding="latin1").load()
    if not isinstance(d, dict) or "v_template" not in d:
        raise SystemExit(f"{src}: not a SMAL/SMPL model pickle (no v_template)")
    out: dict[str, np.ndarray] = {
        "v_template": to_array(d["v_template"]).astype(np.float64),
        "f": to_array(d["f"]).astype(np.int32),
        "J_regressor": to_array(d["J_regressor"]).astype(np.float64),
        "weights": to_array(d["weights"]).astype(np.float64),
    }
    kt = to_array(d["kintree_table"]).astype(np.int64)
    kt[kt >= 2**31 - 1] = -1
    kt[0, 0] = -1
    out["kintree_table"] = kt.astype(np.int32)
    if "shapedirs" in d:
        s = to_array(d["shapedirs"]).astype(np.float64)
        out["shapedirs"] = s[:, :, :betas] if betas else s
    if "posedirs" in d:
        out["posedirs"] = to_array(d["posedirs"]).astype(np.float64)
    v, j = out["v_template"].shape[0], out["kintree_table"].shape[1]
    if out["weights"].shape != (v, j) or out["J_regressor"].shape != (j, v):
        raise SystemExit(
            f"{src}: inconsistent shapes: weights {out['weights'].shape}, "
            f"J_regressor {out['J_regressor'].shape}, V={v}, J={j}"
        )
    np.savez_compressed(dst, **out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="official SMAL/SMPL .pkl -> ipet npz (no chumpy)")
    ap.add_argument("src")
    ap.add_argument("dst")
    ap.add_argument(
        "--betas", type=int, default=None, help="keep only the first N shape directions"
    )
    a = ap.parse_args(argv)
    out = convert(a.src, a.dst, a.betas)
    print(
        f"wrote {a.dst}: V={out['v_template'].shape[0]} J={out['kintree_table'].shape[1]} "
        f"B={out['shapedirs'].shape[2] if 'shapedirs' in out else 0}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
