"""ONNX / TorchScript export: parity with PyTorch (1e-4), dynamic shapes, the manifest, and
greedy decoding through onnxruntime giving exactly PyTorch's tokens."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from tiny import tiny_config

from ipmg.export import example_inputs, export_bundle, model_specs, read_manifest
from ipmg.models.gpt import KINDS
from ipmg.onnx_sample import OnnxBundle
from ipmg.system import System, load_system
from ipmg.train import set_stats
from ipmg.windows import load_windows


@pytest.fixture(
    scope="module",
    params=[
        {},
        {"no_audio": True},
        {"pet_dog_frame": True, "time_gpt": True},
        {"pet_dog_frame": True, "time_gpt": True, "conv_audio": True},
    ],
    ids=["audio", "no_audio", "pet_dog_frame_size_norm_time_gpt", "conv_audio_command_aux"],
)
def bundle(request, tmp_path_factory, dataset: Path) -> tuple[Path, System]:
    torch.manual_seed(0)
    ab = dict(request.param)
    dog_frame = ab.pop("pet_dog_frame", False)
    conv = ab.pop("conv_audio", False)
    cfg = tiny_config(**ab)
    if dog_frame:  # the PetVAE of small / medium: dog heading frame, size-normalised
        cfg["petvae"]["frame"], cfg["petvae"]["size_norm"] = "dog", True
    if conv:  # the medium bundle's GPT: temporal audio encoder, command heads (not exported)
        cfg["audio"]["encoder"], cfg["gpt"]["command_aux"] = "conv", 1.0
    s = System(cfg).eval()
    if conv:  # trained blocks are not the identity they start as
        with torch.no_grad():
            for blk in [*s.gpt.audio.temporal, s.gpt.audio.temporal_post]:
                torch.nn.init.normal_(blk.c2.weight, std=0.05)
    set_stats(s, load_windows(dataset, None, 120, 60))
    if s.gpt.code_embeddings:
        s.gpt.set_code_vectors(
            {k: getattr(s, "petvae" if k == "pet" else k).vq.embed for k in KINDS}
        )
    out = tmp_path_factory.mktemp("bundle") / "b"
    export_bundle(s, out)
    return out, s


def _close(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.float64) - b.astype(np.float64)).max()) if a.size else 0.0


def test_every_model_matches_pytorch_at_several_shapes(bundle) -> None:
    out, s = bundle
    ob = OnnxBundle(out)
    for name, sp in model_specs(s).items():
        ts = torch.jit.load(str(out / f"{name}.ts"))
        for kw in (
            {"batch": 2},
            {"batch": 1, "frames": 60, "past": 0},
            {"batch": 3, "past": 9, "seq": 4},
        ):
            if name == "gpt_prefix" and "seq" in kw:
                kw = {"batch": 1, "seq": 7}
            args = example_inputs(s, name, **kw)
            with torch.no_grad():
                ref = sp["cls"](s).eval()(*args)
                tso = ts(*args)
            ref = ref if isinstance(ref, tuple) else (ref,)
            tso = tso if isinstance(tso, tuple) else (tso,)
            got = ob.sess[name].run(
                None, {i["name"]: a.numpy() for i, a in zip(sp["inputs"], args)}
            )
            assert len(got) == len(ref) == len(sp["outputs"])
            for g, r, t, o in zip(got, ref, tso, sp["outputs"]):
                assert g.shape == tuple(r.shape), (name, o["name"])
                assert _close(g, r.numpy()) < 1e-4, (name, kw, o["name"])
                assert _close(t.numpy(), r.numpy()) < 1e-4, (name, kw, o["name"])
                if o["dtype"] == "int64":
                    assert np.array_equal(g, r.numpy()), (name, o["name"])


def test_manifest_matches_the_onnx_signatures_and_hashes(bundle) -> None:
    out, s = bundle
    man = read_manifest(out)
    assert (
        man["tokens"]["seq_len"] == s.gpt.layout["seq_len"]
        and man["tokens"]["bos"] == s.gpt.layout["bos"]
    )
    assert (
        man["audio"]["frames_per_window"] == 401
        and man["audio"]["hop"] == 160
        and man["audio"]["n_fft"] == 400
    )
    assert man["audio"]["enabled"] == s.gpt.use_audio
    for name, m in man["models"].items():
        g = onnx.load(str(out / m["onnx"])).graph
        assert [i.name for i in g.input] == [i["name"] for i in m["inputs"]], name
        assert [o.name for o in g.output] == [o["name"] for o in m["outputs"]], name
        for vi, spec in zip(list(g.input) + list(g.output), m["inputs"] + m["outputs"]):
            dims = vi.type.tensor_type.shape.dim
            assert len(dims) == len(spec["shape"]), (name, spec["name"])
            for d, want in zip(dims, spec["shape"]):
                if isinstance(want, int):
                    assert d.dim_value == want, (name, spec["name"])
                else:
                    assert d.dim_param, (name, spec["name"], "should be dynamic")
    for f, h in man["files"].items():
        assert hashlib.sha256((out / f).read_bytes()).hexdigest() == h, f
    bad = json.loads((out / "manifest.json").read_text())
    bad["version"] = 99
    (out.parent / "bad").mkdir(exist_ok=True)
    (out.parent / "bad" / "manifest.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="version 99, expected 'ipmg-bundle' version 1"):
        read_manifest(out.parent / "bad")


def test_greedy_tokens_identical_through_onnxruntime(bundle, dataset: Path) -> None:
    out, _s = bundle
    w = load_windows(dataset, None, 120, 60)
    ref = load_system(out).generate(w.arrays, samples=1, top_k=1)
    got = OnnxBundle(out).generate(w.arrays, top_k=1)
    assert np.array_equal(got["transl_codes"], ref["transl_codes"][:, 0])
    assert np.array_equal(got["pet_codes"], ref["pet_codes"][:, 0])
    assert _close(got["pet"], ref["pet"][:, 0]) < 1e-4
    assert _close(got["transl"], ref["transl"][:, 0]) < 1e-4
    assert _close(got["bone_lengths"], ref["bones"][:, 0]) < 1e-4
