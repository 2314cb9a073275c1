"""``ipmg train | eval | export | tables`` (console script ``ipmg``, or ``python -m ipmg.cli``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EPILOG = """examples:
  ipmg train --config small --data data --out runs/small
  ipmg train --config paper --data data --out runs/paper --device cuda --set train.amp=true
  torchrun --nproc_per_node 4 -m ipmg.cli train --config paper --data data --out runs/paper --device cuda
  ipmg train --config small --data data --out runs/noaudio --init runs/small --stages gpt --set ablation.no_audio=true
  ipmg export --run runs/small --out models/ipmg-small
  ipmg eval ...     (ipmg.evaluation)
  ipmg tables ...   (ipmg.tables)
"""


def _train(args: argparse.Namespace) -> int:
    from .config import load_config
    from .train import STAGES, train

    overrides = list(args.set or [])
    if args.source:
        overrides.append(f'data.source="{args.source}"')
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    cfg = load_config(args.config, overrides)
    stages = tuple(s.strip() for s in args.stages.split(",")) if args.stages else STAGES
    bad = [s for s in stages if s not in STAGES]
    if bad:
        raise ValueError(f"--stages: unknown stage(s) {', '.join(bad)}; use {', '.join(STAGES)}")
    if not (Path(args.data) / "dataset.toml").exists():
        raise FileNotFoundError(
            f"{Path(args.data) / 'dataset.toml'}: missing; make a dataset with `ipet synth --out {args.data}`"
        )
    import torch

    torch.set_num_threads(args.threads) if args.threads else None
    metrics = train(
        cfg,
        args.data,
        args.out,
        device=args.device,
        stages=stages,
        init=args.init,
        finetune=args.finetune,
        quiet=args.quiet,
    )
    print(json.dumps(metrics.get("tokenizers_val", {}), indent=1))
    if "gpt_val" in metrics:
        print(json.dumps(metrics["gpt_val"], indent=1))
    print(f"run folder: {args.out}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from .export import export

    man = export(args.run, args.out, torchscript=not args.no_torchscript, int8=args.int8)
    q = ", GPT int8" if args.int8 else ""
    print(
        f"bundle: {args.out} ({len(man['models'])} models, {man['tokens']['seq_len']} tokens per window{q})"
    )
    return 0


def _delegate(module: str, argv: list[str]) -> int:
    import importlib

    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name == module:
            print(f"error: {module} is not installed in this checkout", file=sys.stderr)
            return 2
        raise
    return int(mod.main(argv) or 0)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("eval", "tables"):
        return _delegate("ipmg.evaluation" if argv[0] == "eval" else "ipmg.tables", argv[1:])
    p = argparse.ArgumentParser(
        prog="ipmg",
        description="InterPetMoGen training side of ipet",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser(
        "train",
        help="train the tokenizers and the GPT into a run folder",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    t.add_argument("--config", default="small", help="paper | small | path to a TOML file")
    t.add_argument("--data", required=True, help="dataset folder (dataset.toml)")
    t.add_argument("--out", required=True, help="run folder to write")
    t.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N")
    t.add_argument(
        "--source",
        choices=["gt", "triangulated"],
        help="dog motion from gt/ (default) or triangulated/",
    )
    t.add_argument("--seed", type=int)
    t.add_argument("--stages", help="comma list of petvae,body,hand,transl,gpt (default: all)")
    t.add_argument(
        "--init",
        help="start from this run folder / bundle (e.g. --stages gpt on frozen tokenizers)",
    )
    t.add_argument(
        "--finetune",
        action="store_true",
        help="with --init: start the GPT from the init's weights (same architecture)",
    )
    t.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="config override, e.g. gpt.layers=2 (repeatable)",
    )
    t.add_argument("--threads", type=int, help="torch CPU threads")
    t.add_argument("-q", "--quiet", action="store_true")
    e = sub.add_parser(
        "export", help="export a run to an ONNX + TorchScript bundle with manifest.json"
    )
    e.add_argument("--run", required=True, help="run folder or model.pt")
    e.add_argument("--out", required=True, help="bundle folder to write (replaced atomically)")
    e.add_argument("--no-torchscript", action="store_true")
    e.add_argument(
        "--int8",
        action="store_true",
        help="int8-quantize the GPT prefix/step ONNX files (faster CPU sampling; tokens then differ slightly from PyTorch)",
    )
    sub.add_parser("eval", help="evaluation metrics (ipmg.evaluation)")
    sub.add_parser("tables", help="the paper's tables on our data (ipmg.tables)")
    args = p.parse_args(argv)
    try:
        return _train(args) if args.cmd == "train" else _export(args)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
