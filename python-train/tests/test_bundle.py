"""The committed bundle models/ipmg-small: complete, consistent with its ONNX graphs, trained,
and decoded identically by onnxruntime and PyTorch."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import onnx
import pytest

from ipmg.export import read_manifest
from ipmg.onnx_sample import OnnxBundle
from ipmg.system import load_system
from ipmg.train import tokenizer_errors
from ipmg.windows import load_windows

BUNDLE = Path(__file__).resolve().parents[2] / "models" / "ipmg-small"


def test_manifest_files_and_signatures() -> None:
    man = read_manifest(BUNDLE)
    assert man["window"] == 300 and man["fps"] == 30.0 and man["tokens_per_stream"] == 75
    assert man["tokens"]["prefix_len"] == 225 and man["tokens"]["seq_len"] == 376
    assert man["audio"]["frames_per_window"] == 1001 and man["audio"]["n_mels"] == 80
    for f, h in man["files"].items():
        assert hashlib.sha256((BUNDLE / f).read_bytes()).hexdigest() == h, f
    for name, m in man["models"].items():
        assert (BUNDLE / m["torchscript"]).exists(), name
        g = onnx.load(str(BUNDLE / m["onnx"])).graph
        assert [i.name for i in g.input] == [i["name"] for i in m["inputs"]], name
        assert [o.name for o in g.output] == [o["name"] for o in m["outputs"]], name
    assert (BUNDLE / "MODEL_CARD.md").exists()


@pytest.fixture(scope="module")
def windows(dataset: Path):
    return load_windows(dataset, None, 300, 300)


def test_trained_tokenizers_reconstruct_unseen_sessions(windows) -> None:
    man = read_manifest(BUNDLE)
    assert man.get("metrics", {}).get("gpt_val"), (
        "the committed bundle must be a trained run (ipmg export --run)"
    )
    err = tokenizer_errors(load_system(BUNDLE), windows, "cpu")
    a = windows.arrays
    m = a["mask"] > 0

    def mean_pose_mm(x: np.ndarray) -> float:
        return float(np.linalg.norm(x - x.mean(0), axis=-1).mean() * 1000)

    # sessions of another seed than the training data; the codes must carry the motion:
    # clearly better than predicting the mean pose / mean offset of these very windows
    assert err["pet_mpjpe_mm"] < 0.85 * mean_pose_mm(a["pet"][m]) and err["pet_mpjpe_mm"] < 100.0, (
        err
    )
    assert err["transl_mm"] < 0.5 * mean_pose_mm(a["transl"][m]), err
    assert err["bone_mm"] < 25.0, err


def test_greedy_generation_identical_in_onnxruntime_and_pytorch(windows) -> None:
    ref = load_system(BUNDLE).generate(windows.arrays, samples=1, top_k=1)
    got = OnnxBundle(BUNDLE).generate(windows.arrays, top_k=1)
    assert np.array_equal(got["transl_codes"], ref["transl_codes"][:, 0])
    assert np.array_equal(got["pet_codes"], ref["pet_codes"][:, 0])
    assert float(np.abs(got["pet"] - ref["pet"][:, 0]).max()) < 1e-4
    assert float(np.abs(got["transl"] - ref["transl"][:, 0]).max()) < 1e-4


def test_int8_export_quantizes_the_gpt_and_keeps_most_greedy_tokens(
    windows, tmp_path: Path
) -> None:
    from ipmg.export import INT8_MODELS, export

    out = tmp_path / "int8"
    man = export(BUNDLE / "model.pt", out, torchscript=False, int8=True)
    assert sorted(man["quantized"]) == sorted(INT8_MODELS)
    for name in INT8_MODELS:
        ops = {n.op_type for n in onnx.load(str(out / f"{name}.onnx")).graph.node}
        assert {"DynamicQuantizeLinear", "MatMulInteger"} <= ops, (name, ops)
        assert (out / f"{name}.onnx").stat().st_size < 0.5 * (
            BUNDLE / f"{name}.onnx"
        ).stat().st_size
    # the tokenizers stay float32 and bit-identical
    assert man["files"]["pet_decoder.onnx"] == read_manifest(BUNDLE)["files"]["pet_decoder.onnx"]
    ref = OnnxBundle(BUNDLE).generate(windows.arrays, top_k=1)
    got = OnnxBundle(out).generate(windows.arrays, top_k=1)
    # greedy decoding compounds every flipped argmax, so compare the first tokens of each window
    # (before any divergence) and the overall agreement
    first = float((got["pet_codes"][:, :8] == ref["pet_codes"][:, :8]).mean())
    assert first > 0.6, first
    assert float((got["transl_codes"] == ref["transl_codes"]).mean()) > 0.3
