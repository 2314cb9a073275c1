"""The 525-token layout (`layout = "525"`, python-train/README.md): token arithmetic, the
modality-aware mask, the manifest layout, and the exported ONNX decoding in onnxruntime."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tiny import tiny_config

from ipmg.config import from_dict, load_config
from ipmg.export import export_bundle, read_manifest
from ipmg.models.gpt import generated_positions, vocab_layout
from ipmg.onnx_sample import OnnxBundle
from ipmg.system import System
from ipmg.train import encode_all, set_stats
from ipmg.windows import load_windows


def _tiny525() -> dict:
    c = tiny_config()
    c["layout"] = "525"
    return from_dict(c)


def test_paper_525_token_arithmetic() -> None:
    c = load_config("paper", ["layout=525"])
    assert (
        c["petvae"]["down"] == [2, 1, 1, 1]
        and c["transl"]["down"] == [2, 2, 1, 1]
        and c["hand"]["both"]
    )
    lay = vocab_layout(c)
    # hands 150 + body 150 (2x) + translation 75 (4x) + pet 150 (2x) = 525, plus BOS
    assert lay["stream_tokens"] == {"hands": 150, "body": 150, "transl": 75, "pet": 150}
    assert (
        lay["prefix_len"] == 300
        and lay["seq_len"] == 526
        and lay["generated"] == ["transl", "pet", "pet"]
    )
    pt, pp = generated_positions(lay)
    assert pt[:2] == [301, 304] and pp[:4] == [302, 303, 305, 306] and pp[-1] == 525
    assert sorted(pt + pp) == list(range(301, 526))
    lay375 = vocab_layout(load_config("paper"))
    assert (
        lay375["prefix_len"] == 225
        and lay375["seq_len"] == 376
        and lay375["generated"] == ["transl", "pet"]
    )


def test_525_model_mask_and_loss_positions() -> None:
    cfg = _tiny525()
    torch.manual_seed(0)
    s = System(cfg).eval()
    g = s.gpt
    lay = g.layout
    assert (
        lay["stream_tokens"] == {"hands": 60, "body": 60, "transl": 30, "pet": 60}
        and lay["seq_len"] == 211
    )
    b, p = 2, lay["prefix_len"]
    gen = torch.Generator().manual_seed(0)
    codes = {
        "hands": torch.randint(0, 32, (b, 60), generator=gen),
        "body": torch.randint(0, 32, (b, 60), generator=gen),
        "transl": torch.randint(0, 32, (b, 30), generator=gen),
        "pet": torch.randint(0, 48, (b, 60), generator=gen),
    }
    toks = g.full_tokens(codes)
    assert toks.shape == (b, 211)
    off = lay["offsets"]
    assert torch.equal(toks[:, p], torch.full((b,), lay["bos"]))
    assert torch.equal(toks[:, p + 1] - off["transl"], codes["transl"][:, 0])
    assert torch.equal(toks[:, p + 2 : p + 4] - off["pet"], codes["pet"][:, :2])
    assert torch.equal(toks[:, p + 4] - off["transl"], codes["transl"][:, 1])
    bias = g.mask_bias(0, lay["seq_len"], "cpu")
    assert bias[0, p - 1] == 0 and bias[p - 1, 0] == 0  # the prefix is bidirectional
    assert (
        bias[p + 5, p + 6] == float("-inf") and bias[p + 6, p + 5] == 0 and bias[p + 6, 0] == 0
    )  # the rest is causal
    mel = torch.randn(b, 401, 80, generator=gen)
    with torch.no_grad():
        lt, lp = g(toks, mel)
        t2 = toks.clone()
        t2[:, p + 3] = off["pet"] + (codes["pet"][:, 1] + 1) % 48
        lt2, _ = g(t2, mel)
    assert float((lt2[:, : p + 3] - lt[:, : p + 3]).abs().max()) == 0.0
    assert float((lt2[:, p + 3 :] - lt[:, p + 3 :]).abs().max()) > 1e-4
    tm = torch.ones(b, 60)
    tm[:, 40:] = 0
    loss, parts = g.loss({**codes, "token_mask_transl": tm[:, ::2]}, mel, tm)
    assert (
        torch.isfinite(loss)
        and 2.0 < float(parts["ce_pet"]) < 6.0
        and 2.0 < float(parts["ce_transl"]) < 6.0
    )
    # greedy sampling reproduces the argmax of a full forward at the generated positions
    t, pet = g.sample({k: codes[k] for k in ("hands", "body")}, mel, top_k=1)
    assert t.shape == (b, 30) and pet.shape == (b, 60)
    with torch.no_grad():
        lt, lp = g(
            g.full_tokens(
                {"hands": codes["hands"], "body": codes["body"], "transl": t, "pet": pet}
            ),
            mel,
        )
    pt, pp = generated_positions(lay)
    assert torch.equal(lt[:, torch.tensor(pt) - 1].argmax(-1), t) and torch.equal(
        lp[:, torch.tensor(pp) - 1].argmax(-1), pet
    )


def test_525_bundle_runs_in_onnxruntime_like_pytorch(tmp_path: Path, dataset: Path) -> None:
    cfg = _tiny525()
    torch.manual_seed(0)
    s = System(cfg).eval()
    w = load_windows(dataset, None, 120, 60)
    set_stats(s, w)
    man = export_bundle(s, tmp_path / "b", torchscript=False)
    assert read_manifest(tmp_path / "b")["tokens"]["seq_len"] == 211
    assert (
        man["tokens"]["prefix_streams"] == ["hands", "body"]
        and man["tokens"]["pet_per_transl"] == 2
    )
    assert man["tokens"]["stream_tokens"] == {"hands": 60, "body": 60, "transl": 30, "pet": 60}
    assert man["models"]["hand_encoder"]["inputs"][0]["shape"] == ["batch", "frames", 2, 15, 3]
    codes = encode_all(s, w, "cpu")
    assert codes["hands"].shape == (len(w), 60) and codes["token_mask_transl"].shape == (len(w), 30)
    ob = OnnxBundle(tmp_path / "b")
    a = w.arrays
    h = ob.human_codes(a)
    agree = float((h["hands"] == codes["hands"]).mean())
    assert agree > 0.95 and np.array_equal(h["body"], codes["body"]), (
        agree
    )  # VQ near-ties may flip in float32
    got = ob.generate(a, top_k=1)
    with torch.no_grad():
        tc, pc = s.gpt.sample(
            {k: torch.as_tensor(v) for k, v in h.items()}, torch.as_tensor(a["mel"]), top_k=1
        )
        ref = s.decode(pc, tc, torch.as_tensor(a["body_pos"]))
    assert np.array_equal(got["transl_codes"], tc.numpy()) and np.array_equal(
        got["pet_codes"], pc.numpy()
    )
    assert got["pet"].shape == (len(w), 120, 20, 3) and got["transl"].shape == (len(w), 120, 2)
    assert float(np.abs(got["pet"] - ref["pet"].numpy()).max()) < 1e-4
    assert float(np.abs(got["transl"] - ref["transl"].numpy()).max()) < 1e-4
