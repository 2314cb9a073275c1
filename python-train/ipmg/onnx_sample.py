"""Sampling through the exported ONNX bundle with onnxruntime — the reference for the Rust
``ipet generate`` loop (same inputs, same token order) and the parity tests' second side."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .export import read_manifest


class OnnxBundle:
    def __init__(self, bundle: str | Path, threads: int = 1):
        import onnxruntime as ort

        self.root = Path(bundle)
        self.manifest = read_manifest(self.root)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.sess = {}
        for name, m in self.manifest["models"].items():
            self.sess[name] = ort.InferenceSession(
                str(self.root / m["onnx"]), opts, providers=["CPUExecutionProvider"]
            )

    def run(self, name: str, **inputs) -> dict[str, np.ndarray]:
        outs = [o["name"] for o in self.manifest["models"][name]["outputs"]]
        res = self.sess[name].run(outs, inputs)
        return dict(zip(outs, res))

    def human_codes(self, a: dict) -> dict[str, np.ndarray]:
        f = lambda k: np.ascontiguousarray(a[k], dtype=np.float32)
        body = self.run("body_encoder", rotations=f("body_rot"), positions=f("body_pos"))["codes"]
        if "hands" in self.manifest["tokens"]["prefix_streams"]:
            return {
                "hands": self.run("hand_encoder", rotations=f("hand_rot"), positions=f("hand_pos"))[
                    "codes"
                ],
                "body": body,
            }
        hl = self.run(
            "hand_encoder", rotations=f("hand_rot")[:, :, 0], positions=f("hand_pos")[:, :, 0]
        )["codes"]
        hr = self.run(
            "hand_encoder", rotations=f("hand_rot")[:, :, 1], positions=f("hand_pos")[:, :, 1]
        )["codes"]
        return {"hand_left": hl, "hand_right": hr, "body": body}

    def generate(
        self, a: dict, top_k: int = 1, temperature: float = 1.0, seed: int = 0
    ) -> dict[str, np.ndarray]:
        """Greedy (top_k 1) or top-k sampling with numpy's PCG64(seed); returns codes and the
        decoded ``pet`` (B,T,20,3), ``transl`` (B,T,2), ``bone_lengths`` (B,20)."""
        man = self.manifest
        tok = man["tokens"]
        n = man["tokens_per_stream"]
        codes = self.human_codes(a)
        b = codes["body"].shape[0]
        parts = []
        for s in tok["prefix_streams"]:
            kind = "hand" if s.startswith("hand") else "body"
            parts.append(codes[s] + tok["offsets"][kind])
        parts.append(np.full((b, 1), tok["bos"], np.int64))
        prefix = np.concatenate(parts, axis=1).astype(np.int64)
        extra = {}
        if man["audio"]["enabled"]:
            mem = self.run("audio_proj", features=np.ascontiguousarray(a["mel"], dtype=np.float32))[
                "audio_memory"
            ]
            out = self.run("gpt_prefix", tokens=prefix, audio_memory=mem)
            extra = {"cross_k": out["cross_k"], "cross_v": out["cross_v"]}
        else:
            out = self.run("gpt_prefix", tokens=prefix)
        pk, pv = out["present_k"], out["present_v"]
        logits = out["logits_transl"][:, -1]
        rng = np.random.default_rng(seed)
        order = tok.get("generated", ["transl", "pet"])
        total = tok.get("stream_tokens", {"transl": n})["transl"] * len(order)
        tc, pc = [], []
        for i in range(total):
            c = _pick(logits, top_k, temperature, rng)
            is_t = order[i % len(order)] == "transl"
            (tc if is_t else pc).append(c)
            if i == total - 1:
                break
            t = (c + tok["offsets"]["transl" if is_t else "pet"])[:, None].astype(np.int64)
            out = self.run("gpt_step", tokens=t, past_k=pk, past_v=pv, **extra)
            pk, pv = out["present_k"], out["present_v"]
            logits = (
                out["logits_transl"][:, -1]
                if order[(i + 1) % len(order)] == "transl"
                else out["logits_pet"][:, -1]
            )
        tcodes, pcodes = np.stack(tc, 1), np.stack(pc, 1)
        pet = self.run("pet_decoder", codes=pcodes)
        tr = self.run("transl_decoder", codes=tcodes)
        pose, bones = pet["pet"], pet["bone_lengths"]
        dog = man.get("dog", {})
        if dog.get("size_norm") and "bones" in a:
            # a ref_size dog -> the window's dog (System.generate does the same)
            size = np.asarray(a["bones"], np.float32).sum(-1)  # (B,)
            k = (size / np.float32(dog["ref_size"])).astype(np.float32)  # (B,)
            pose, bones = pose * k[:, None, None, None], bones * k[:, None]
        return {
            "transl_codes": tcodes,
            "pet_codes": pcodes,
            "pet": pose,
            "bone_lengths": bones,
            "transl": tr["transl"],
        }


def _pick(
    logits: np.ndarray, top_k: int, temperature: float, rng: np.random.Generator
) -> np.ndarray:
    if top_k == 1 or temperature <= 0:
        return logits.argmax(-1).astype(np.int64)
    out = np.empty(logits.shape[0], np.int64)
    for i, row in enumerate(logits.astype(np.float64) / temperature):
        idx = np.argsort(-row, kind="stable")[:top_k]
        p = np.exp(row[idx] - row[idx].max())
        out[i] = idx[rng.choice(len(idx), p=p / p.sum())]
    return out
