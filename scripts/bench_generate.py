"""Helper of scripts/bench_generate.sh: exports an untrained paper-size IPMG bundle and times
PyTorch KV-cached sampling of the same model (python-train's `GPT.sample`).

  python bench_generate.py export OUT [--int8] [--layout 525]   # paper config, random weights, no TorchScript
  python bench_generate.py torch BUNDLE THREADS REPS
"""

import json
import sys
import time

import numpy as np
import torch


def export(out: str, int8: bool = False, layout: str = "375") -> None:
    from ipmg.config import load_config
    from ipmg.export import export_bundle
    from ipmg.system import System

    torch.manual_seed(0)
    sysm = System(load_config("paper", [f"layout={layout}"])).eval()
    export_bundle(sysm, out, torchscript=False, int8=int8)
    n = sum(p.numel() for p in sysm.gpt.parameters())
    print(json.dumps({"bundle": out, "gpt_parameters": n}))


def bench(bundle: str, threads: int, reps: int) -> None:
    from ipmg.system import load_system

    torch.set_num_threads(threads)
    sysm = load_system(bundle).eval()
    g = sysm.gpt
    n = g.layout["tokens_per_stream"]
    sz = g.layout["sizes"]
    codes = {
        "hand_left": torch.tensor([[(i * 7 + 1) % sz["hand"] for i in range(n)]]),
        "hand_right": torch.tensor([[(i * 7 + 2) % sz["hand"] for i in range(n)]]),
        "body": torch.tensor([[(i * 7 + 3) % sz["body"] for i in range(n)]]),
    }
    mel = None
    if g.use_audio:
        from ipmg.features import mel_frames

        mel = torch.full((1, mel_frames(sysm.cfg["data"]["window"]), 80), -8.0)
    times = []
    with torch.inference_mode():
        for r in range(reps + 1):
            gen = torch.Generator().manual_seed(r)
            t0 = time.perf_counter()
            g.sample(codes, mel, top_k=50, temperature=1.0, generator=gen)
            if r > 0:
                times.append(time.perf_counter() - t0)
    print(
        json.dumps(
            {
                "backend": "pytorch-kv",
                "prefix": g.layout["prefix_len"] + 1,
                "sampled": 2 * n,
                "threads": threads,
                "seconds_median": float(np.median(times)),
                "seconds_min": float(min(times)),
            }
        )
    )


if __name__ == "__main__":
    if sys.argv[1] == "export":
        rest = sys.argv[3:]
        export(
            sys.argv[2],
            "--int8" in rest,
            rest[rest.index("--layout") + 1] if "--layout" in rest else "375",
        )
    else:
        bench(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
