"""Issue 14 §7: how close `gpt_step` is to the memory-bandwidth floor of this machine.

One KV-cached sampling step multiplies each new token's activations (batch 2: the conditional
and the unconditional row of classifier-free guidance) by every weight matrix of the GPT once.
At batch 2 that is a matrix-vector product: two multiply-adds per weight loaded, far below what
the cores can compute per byte, so a step cannot be faster than streaming its weights from
wherever they live. A bundle whose weights do not fit in the last-level cache (paper size:
~97 MB of `gpt_step` against this machine's 32 MB L3) streams them from DRAM every step:

    step_floor = weight_bytes / dram_read_bandwidth,   sampling_floor = steps x step_floor

This script measures both sides in one run: the float weights in `gpt_step.onnx` (its
initialisers), the DRAM read bandwidth (a multithreaded sum over a 1 GiB array, the threads of
`ipet generate`), and ONNX Runtime's own step time at the bundle's sizes (past lengths from the
prefix to the end of a window, batch 2). It prints the floor next to the measured time.

Usage: python scripts/bench_step_roofline.py [BUNDLE ...] [--threads 2] [--steps 150]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def weight_bytes(onnx_path: Path) -> int:
    """Bytes of the float initialisers of an ONNX graph (what a step reads once)."""
    import onnx
    from onnx import numpy_helper

    m = onnx.load(str(onnx_path))
    return sum(
        numpy_helper.to_array(t).nbytes
        for t in m.graph.initializer
        if t.data_type in (onnx.TensorProto.FLOAT, onnx.TensorProto.FLOAT16)
    )


def dram_read_gbs(threads: int, gib: float = 1.0, reps: int = 5) -> float:
    """Best of `reps` multithreaded sums over `gib` GiB of float32 (GB/s read)."""
    import torch

    torch.set_num_threads(threads)
    x = torch.ones(int(gib * 2**30 / 4), dtype=torch.float32)
    x.sum()
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        x.sum()
        best = min(best, time.perf_counter() - t0)
    return x.numel() * 4 / best / 1e9


def step_seconds(
    bundle: Path, threads: int, steps: int, graph: Path | None = None
) -> float:
    """ONNX Runtime seconds per gpt_step (or `graph`, a variant of it) at batch 2, past
    lengths spread over a window."""
    import onnxruntime as ort

    man = json.loads((bundle / "manifest.json").read_text())
    spec = {i["name"]: i for i in man["models"]["gpt_step"]["inputs"]}
    g = man["gpt"]
    layers, heads, width = g["layers"], g["heads"], g["width"]
    dh = width // heads
    seq = man["tokens"]["seq_len"]
    prefix = man["tokens"]["prefix_len"] + 1
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(
        str(graph or bundle / "gpt_step.onnx"), so, providers=["CPUExecutionProvider"]
    )
    rng = np.random.default_rng(0)
    audio = (
        250  # memory frames of a 10 s window after pooling (order of magnitude; cheap)
    )

    def feed(past: int) -> dict[str, np.ndarray]:
        f = {
            "tokens": np.zeros((2, 1), np.int64),
            "past_k": rng.standard_normal(
                (layers, 2, heads, past, dh), dtype=np.float32
            ),
            "past_v": rng.standard_normal(
                (layers, 2, heads, past, dh), dtype=np.float32
            ),
            "cross_k": rng.standard_normal(
                (layers, 2, heads, audio, dh), dtype=np.float32
            ),
            "cross_v": rng.standard_normal(
                (layers, 2, heads, audio, dh), dtype=np.float32
            ),
        }
        return {k: v for k, v in f.items() if k in spec}

    pasts = np.linspace(prefix, seq - 1, 6).astype(int)
    feeds = [feed(int(p)) for p in pasts]
    for f in feeds:
        sess.run(None, f)
    n = max(1, steps // len(feeds))
    t0 = time.perf_counter()
    for f in feeds:
        for _ in range(n):
            sess.run(None, f)
    return (time.perf_counter() - t0) / (n * len(feeds))


def l3_bytes() -> int | None:
    """The last-level cache size from sysfs (Linux), None when unknown."""
    caches = sorted(Path("/sys/devices/system/cpu/cpu0/cache").glob("index*"))
    for c in reversed(caches):
        try:
            txt = (c / "size").read_text().strip()
        except OSError:
            continue
        units = {"K": 2**10, "M": 2**20, "G": 2**30}
        return int(txt[:-1]) * units[txt[-1]] if txt[-1] in units else int(txt)
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "bundles",
        nargs="*",
        type=Path,
        default=[
            ROOT / "models" / "ipmg-medium",
            ROOT / "target" / "bench-gen-e2e" / "paper",
        ],
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--steps", type=int, default=150, help="sampling steps of a 10 s window"
    )
    ap.add_argument(
        "--int8",
        action="store_true",
        help="also time gpt_step with int8 weights (onnxruntime dynamic quantisation, a temp file)",
    )
    a = ap.parse_args()
    bw = dram_read_gbs(a.threads)
    l3 = l3_bytes()
    print(
        f"DRAM read bandwidth ({a.threads} threads, 1 GiB sum): {bw:.1f} GB/s; last-level cache "
        + (f"{l3 / 2**20:.0f} MiB" if l3 else "unknown")
        + " (weights that fit are served from it: the DRAM floor does not bind)"
    )
    print(
        "| bundle | gpt_step weights (MB) | fit in LLC | floor per step (ms) | measured per step (ms) | measured / floor | sampling floor (s) | sampling measured (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for b in a.bundles:
        if not (b / "gpt_step.onnx").is_file():
            print(
                f"error: {b / 'gpt_step.onnx'}: not found; pass a bundle folder",
                file=sys.stderr,
            )
            return 2
        wb = weight_bytes(b / "gpt_step.onnx")
        floor = wb / (bw * 1e9)
        meas = step_seconds(b, a.threads, a.steps)
        print(
            f"| {b.name} | {wb / 1e6:.1f} | {'?' if l3 is None else ('yes' if wb < l3 else 'no')} | {floor * 1e3:.2f} | {meas * 1e3:.2f} | {meas / floor:.1f} | "
            f"{a.steps * floor:.2f} | {a.steps * meas:.2f} |"
        )
        if a.int8:
            import tempfile

            from onnxruntime.quantization import QuantType, quantize_dynamic

            with tempfile.TemporaryDirectory() as tmp:
                q = Path(tmp) / "gpt_step_int8.onnx"
                quantize_dynamic(
                    str(b / "gpt_step.onnx"), str(q), weight_type=QuantType.QInt8
                )
                qb = q.stat().st_size
                mq = step_seconds(b, a.threads, a.steps, q)
            print(
                f"| {b.name} int8 weights | {qb / 1e6:.1f} (file) | {'?' if l3 is None else ('yes' if qb < l3 else 'no')} | "
                f"{qb / (bw * 1e9) * 1e3:.2f} | {mq * 1e3:.2f} | {mq / (qb / (bw * 1e9)):.1f} | "
                f"{a.steps * qb / (bw * 1e9):.2f} | {a.steps * mq:.2f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
