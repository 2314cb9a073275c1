"""PyTorch reference for the Rust parity tests of `ipet generate` (crates/ipmg-infer).

  python reference.py BUNDLE SESSION OUT.npz [--start 0]

Loads the bundle's PyTorch system (`model.pt`), builds the first window of the session with
python-train's own feature code (`ipmg.windows.session_motion`, `ipmg.features.make_window`),
runs greedy decoding (top-k 1) through `System.generate` and through the ONNX bundle
(`ipmg.onnx_sample.OnnxBundle`), and writes the window inputs, human codes, generated codes
and decoded dog motion (canonical and world) to OUT.npz.
"""

import sys

import numpy as np
import torch

from ipmg.data import load_session
from ipmg.features import make_window
from ipmg.onnx_sample import OnnxBundle
from ipmg.system import load_system
from ipmg.windows import session_motion


def main() -> None:
    bundle, session, out = sys.argv[1:4]
    start = int(sys.argv[5]) if len(sys.argv) > 5 and sys.argv[4] == "--start" else 0
    torch.set_num_threads(1)
    sysm = load_system(bundle)
    m, _ = session_motion(load_session(session))
    w = make_window(m, start, sysm.cfg["data"]["window"])
    arrays = {k: v[None] for k, v in w.items()}
    res = sysm.generate(arrays, samples=1, top_k=1, seed=0)
    # classifier-free guidance (w = 3): the same math whether or not the bundle was trained for it
    guided = sysm.generate(arrays, samples=1, top_k=1, seed=0, guidance=3.0)
    with torch.no_grad():
        t = {k: torch.from_numpy(np.ascontiguousarray(arrays[k])) for k in ("body_rot", "body_pos", "hand_rot", "hand_pos")}
        codes = {k: v.numpy() for k, v in sysm.human_codes(t).items()}
    onnx = OnnxBundle(bundle).generate(arrays, top_k=1)
    np.savez(
        out,
        body_rot=w["body_rot"], body_pos=w["body_pos"], hand_rot=w["hand_rot"], hand_pos=w["hand_pos"],
        mel=w["mel"], origin=w["origin"], heading=w["heading"],
        **{k: v[0].astype(np.int64) for k, v in codes.items()},  # hand_left, hand_right (or hands), body
        pet_codes=res["pet_codes"][0, 0].astype(np.int64), transl_codes=res["transl_codes"][0, 0].astype(np.int64),
        onnx_pet_codes=onnx["pet_codes"][0].astype(np.int64), onnx_transl_codes=onnx["transl_codes"][0].astype(np.int64),
        pet_codes_guided=guided["pet_codes"][0, 0].astype(np.int64),
        transl_codes_guided=guided["transl_codes"][0, 0].astype(np.int64),
        dog=res["dog"][0, 0].astype(np.float32), dog_world=res["dog_world"][0, 0].astype(np.float32),
    )


if __name__ == "__main__":
    main()
