"""The SMALify-schedule reference fitter and the chumpy-free .pkl converter."""

from __future__ import annotations

import pickle
import sys
import types
from pathlib import Path

import numpy as np
import torch

from ipmg import smalify_ref

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import convert_body_model


def _chain_model(path: Path) -> None:
    # A 4-joint chain with joint keypoints and one shape direction (uniform scale).
    jt = np.array([[0, 0, 0.5], [0.2, 0, 0.5], [0.4, 0, 0.5], [0.4, 0, 0.2]], float)
    js = (jt - jt[0])[:, :, None] * 0.1
    np.savez(
        path,
        v_template=jt,
        f=np.zeros((1, 3), np.int32),
        weights=np.eye(4),
        kintree_table=np.array([[-1, 0, 1, 2], [0, 1, 2, 3]], np.int32),
        shapedirs=js,
        J_template=jt,
        J_shapedirs=js,
        kp_joint=np.arange(4, dtype=np.int32),
        prior_sigma=np.array([-1, 0.5, 0.5, 0.5]),
    )


def test_reference_fitter_recovers_a_posed_chain(tmp_path: Path) -> None:
    p = tmp_path / "chain.npz"
    _chain_model(p)
    m = smalify_ref.load_model(str(p))
    f = 6
    poses = torch.zeros(f, 4, 3, dtype=torch.float64)
    poses[:, 0, 2] = torch.linspace(0.0, 0.5, f)
    poses[:, 2, 1] = 0.4
    trans = torch.tensor([[0.1 * i, 0.0, 0.0] for i in range(f)], dtype=torch.float64)
    y = smalify_ref.keypoints(m, poses, trans, torch.tensor([1.0], dtype=torch.float64)).numpy()
    # SMALify's schedule shortened 5x to keep the test fast.
    stages = [(it // 5, w, full) for it, w, full in smalify_ref.STAGES]
    res = smalify_ref.fit(m, y, np.ones(y.shape[:2]), temporal=0.01, lr=0.05, stages=stages)
    assert np.nanmean(res["error"]) < 0.005


def test_converter_reads_chumpy_and_scipy_pickles_without_them(tmp_path: Path) -> None:
    # Fake `chumpy.ch.Ch` and `scipy.sparse._csc.csc_matrix` classes pickle their state the
    # way the real ones do; the converter must read them with neither module importable.
    ch = types.ModuleType("chumpy.ch")
    sp = types.ModuleType("scipy.sparse._csc")

    class Ch:
        def __init__(self, x: np.ndarray) -> None:
            self.x = x

    class csc_matrix:
        def __init__(self, dense: np.ndarray) -> None:
            nz = [
                (r, c) for c in range(dense.shape[1]) for r in range(dense.shape[0]) if dense[r, c]
            ]
            self.data = np.array([dense[r, c] for r, c in nz])
            self.indices = np.array([r for r, _ in nz])
            self.indptr = np.searchsorted([c for _, c in nz], np.arange(dense.shape[1] + 1))
            self._shape = dense.shape
            self.format = "csc"

    Ch.__module__, csc_matrix.__module__ = "chumpy.ch", "scipy.sparse._csc"
    Ch.__qualname__, csc_matrix.__qualname__ = "Ch", "csc_matrix"
    ch.Ch, sp.csc_matrix = Ch, csc_matrix
    fakes = {"chumpy": types.ModuleType("chumpy"), "chumpy.ch": ch, "scipy.sparse._csc": sp}
    if "scipy" not in sys.modules:
        fakes["scipy"] = types.ModuleType("scipy")
        fakes["scipy.sparse"] = types.ModuleType("scipy.sparse")
    sys.modules.update(fakes)
    v = np.random.default_rng(0).normal(size=(5, 3))
    reg = np.zeros((2, 5))
    reg[0, 1], reg[1, 3], reg[1, 4] = 1.0, 0.25, 0.75
    d = {
        "v_template": Ch(v),
        "f": np.array([[0, 1, 2]]),
        "J_regressor": csc_matrix(reg),
        "weights": np.tile([0.3, 0.7], (5, 1)),
        "kintree_table": np.array([[2**32 - 1, 0], [0, 1]]),
        "shapedirs": Ch(np.ones((5, 3, 4))),
    }
    src = tmp_path / "model.pkl"
    try:
        src.write_bytes(pickle.dumps(d, protocol=2))
    finally:
        for name in fakes:
            del sys.modules[name]
    out = convert_body_model.convert(str(src), str(tmp_path / "m.npz"), betas=2)
    z = np.load(tmp_path / "m.npz")
    assert np.array_equal(z["v_template"], v)
    assert np.array_equal(z["J_regressor"], reg)
    assert z["kintree_table"].tolist() == [[-1, 0], [0, 1]]
    assert out["shapedirs"].shape == (5, 3, 2)
