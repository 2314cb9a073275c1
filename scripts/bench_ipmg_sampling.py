"""Sampling speed of the IPMG GPT on this machine (issue 8's workload, Python side).

One window: a 226-token prefix (hands L, R, body + BOS) and 150 sampled tokens (75
translation + 75 pet). Measures, for an untrained model of the given config:
- PyTorch, KV cache (`IPMG.sample`)          — the reference loop
- PyTorch, no cache (recompute the whole sequence for every token) — the peer for the cache
- onnxruntime, KV cache (`gpt_prefix` + `gpt_step`, 1 intra-op thread)
Prints seconds per window (median of --repeat) and the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import numpy as np
import torch
from ipmg.config import load_config
from ipmg.export import export_bundle
from ipmg.onnx_sample import OnnxBundle, _pick
from ipmg.system import System


def median_time(fn, repeat: int) -> float:
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="paper")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--no-recompute", action="store_true", help="skip the (slow) no-cache peer"
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = load_config(args.config)
    s = System(cfg).eval()
    g = s.gpt
    n = g.layout.tokens_per_stream
    rng = np.random.default_rng(0)
    codes = {
        k: torch.as_tensor(rng.integers(0, 128, (1, n)))
        for k in ("hand_left", "hand_right", "body")
    }
    mel = torch.as_tensor(rng.normal(-8, 2, (1, 1001, 80)).astype(np.float32))

    def torch_cached():
        g.sample(codes, mel, top_k=1)

    @torch.no_grad()
    def torch_recompute():
        seq = g.prefix_tokens(codes)
        off = g.layout.offsets
        for i in range(2 * n):
            lt, lp = g(seq, mel)
            logits = lt[:, -1] if i % 2 == 0 else lp[:, -1]
            c = logits.argmax(-1)
            seq = torch.cat(
                [seq, (c + (off["transl"] if i % 2 == 0 else off["pet"]))[:, None]], 1
            )

    with tempfile.TemporaryDirectory() as d:
        export_bundle(s, d, torchscript=False)
        ob = OnnxBundle(d, threads=args.threads)
        man = ob.manifest
        prefix = g.prefix_tokens(codes).numpy()
        feats = mel.numpy()

        def ort_cached():
            mem = ob.run("audio_proj", features=feats)["audio_memory"]
            out = ob.run("gpt_prefix", tokens=prefix, audio_memory=mem)
            pk, pv, ck, cv = (
                out["present_k"],
                out["present_v"],
                out["cross_k"],
                out["cross_v"],
            )
            logits = out["logits_transl"][:, -1]
            for i in range(2 * n):
                c = _pick(logits, 1, 1.0, rng)
                if i == 2 * n - 1:
                    break
                t = (c + man["tokens"]["offsets"]["transl" if i % 2 == 0 else "pet"])[
                    :, None
                ]
                o = ob.run(
                    "gpt_step", tokens=t, past_k=pk, past_v=pv, cross_k=ck, cross_v=cv
                )
                pk, pv = o["present_k"], o["present_v"]
                logits = (
                    o["logits_pet"][:, -1] if i % 2 == 0 else o["logits_transl"][:, -1]
                )

        t_cached = median_time(torch_cached, args.repeat)
        t_ort = median_time(ort_cached, args.repeat)
    t_full = (
        None
        if args.no_recompute
        else median_time(torch_recompute, max(1, args.repeat // 3))
    )
    params = sum(p.numel() for p in g.parameters())
    print(
        f"config {args.config}: GPT {g.nl} layers x {g.width} wide, {params / 1e6:.1f} M parameters, threads {args.threads}"
    )
    print(f"window: prefix {g.layout.prefix_len + 1} tokens, {2 * n} sampled tokens")
    print(f"torch KV cache      {t_cached:8.3f} s/window")
    if t_full is not None:
        print(
            f"torch recompute     {t_full:8.3f} s/window   (cache speed-up {t_full / t_cached:.1f}x)"
        )
    print(
        f"onnxruntime cache   {t_ort:8.3f} s/window   (vs torch cache {t_cached / t_ort:.2f}x)"
    )


if __name__ == "__main__":
    main()
