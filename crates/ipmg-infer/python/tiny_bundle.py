"""An untrained bundle of the `small` config with a given token layout, for the Rust tests of
layouts the committed bundle does not have (crates/ipmg-infer/tests/parity.rs).

  python tiny_bundle.py LAYOUT OUT [KEY=VALUE ...]   # LAYOUT: 375 | 525; seed 0, ONNX only

KEY=VALUE: config overrides as `ipmg train --set` takes them (e.g. `transl.frame="window"`).
"""

import sys

import torch

from ipmg.config import load_config
from ipmg.export import export_bundle
from ipmg.system import System


def main() -> None:
    layout, out = sys.argv[1:3]
    torch.manual_seed(0)
    sysm = System(load_config("small", [f"layout={layout}", *sys.argv[3:]])).eval()
    export_bundle(sysm, out, torchscript=False)


if __name__ == "__main__":
    main()
