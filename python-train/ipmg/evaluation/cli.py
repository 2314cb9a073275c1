"""``ipmg eval``: train the evaluator, or score a trained IPMG run / generated motion.

    ipmg eval fit   --data D --out runs/eval [--config small|paper|FILE]
    ipmg eval score --evaluator runs/eval/evaluator.pt --data D --run runs/small [--seeds 3]
    ipmg eval score --evaluator runs/eval/evaluator.pt --data D --generated gen.npz
    ipmg eval reaction --data D --run runs/small --out runs/reaction [--classifier behaviour.pt]
    ipmg eval reaction --data D --sessions --classifier runs/reaction/behaviour.pt --split all

Scores are computed on the validation windows of ``D`` (T and stride from ``--config``'s
IPMG config, val stride ``--val-stride``). ``--generated`` is an npz with ``dog``
(S, N, T, 20, 3) or (N, T, 20, 3): canonical dog motion for those N windows in
:func:`ipmg.windows.load_windows` order, S seeds.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch

from ..config import load_config, load_section_config
from ..runutil import write_json, write_text
from .evaluator import METRICS, EvalConfig, EvalError, Evaluator, eval_clips


def _windows(data: str, split: str, config: str, val_stride: int | None):
    from ..data import load_dataset
    from ..windows import load_windows

    cfg = load_config(config)
    d = cfg["data"]
    stride = d["stride"] if (split == "train" or val_stride is None) else val_stride
    w = load_windows(data, split, d["window"], stride, d["source"])
    dogs = sorted({s["dog"] for s in load_dataset(data).info["sessions"]})
    return w, {k: i for i, k in enumerate(dogs)}


def _eval_config(name: str, n_dogs: int) -> EvalConfig:
    raw = load_section_config(name, "eval")
    raw = dict(raw.get("eval", raw))
    known = {f.name for f in fields(EvalConfig)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise EvalError(f"eval config {name}: unknown settings {unknown}; known: {sorted(known)}")
    raw["n_classes"] = int(raw.get("n_classes") or n_dogs)
    return EvalConfig(**raw)


def _print(summary: dict, file=sys.stdout) -> None:
    for k in METRICS:
        if k in summary:
            print(f"{k:>11}  {summary[k]['mean']:10.4f} ± {summary[k]['ci95']:.4f}", file=file)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="ipmg eval",
        description="Motion evaluator: FID_k, FID_s, R-precision hand/body, Div_k, Div_s (paper §6.2, Appendix F).",
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser(
        "fit", help="train the identity classifier and the contrastive embedders on the train split"
    )
    f.add_argument("--data", required=True)
    f.add_argument("--out", required=True, help="folder for evaluator.pt and evaluator.json")
    f.add_argument(
        "--config",
        default="small",
        help="small | paper | FILE: IPMG config (windows) and configs/eval_<config>.toml",
    )
    f.add_argument("--eval-config", default=None)
    f.add_argument("--threads", type=int, default=None)
    s = sub.add_parser("score", help="score an IPMG run or generated motion on the val windows")
    s.add_argument("--evaluator", required=True, help="evaluator.pt from `ipmg eval fit`")
    s.add_argument("--data", required=True)
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--run", help="IPMG run folder or model.pt (sampled with --seeds seeds)")
    g.add_argument("--generated", help="npz with `dog` (S, N, T, 20, 3) or (N, T, 20, 3)")
    s.add_argument("--config", default="small")
    s.add_argument("--val-stride", type=int, default=50)
    s.add_argument("--seeds", type=int, default=None, help="default: the evaluator's `repeats`")
    s.add_argument("--out", default=None, help="write the metrics JSON here")
    s.add_argument("--threads", type=int, default=None)
    r = sub.add_parser(
        "reaction",
        help="command following: does the generated dog carry out the commands? (fidelity, per word and modality)",
    )
    r.add_argument("--data", required=True, help="dataset whose --split sessions are scored")
    r.add_argument(
        "--out",
        default=None,
        help="folder for reaction.json, reaction.md (and behaviour.pt when trained here)",
    )
    r.add_argument(
        "--classifier",
        default=None,
        help="behaviour.pt from an earlier run; default: train one on --train-data's train split",
    )
    r.add_argument(
        "--train-data",
        default=None,
        help="dataset the behaviour classifier is trained on (default --data)",
    )
    rg = r.add_mutually_exclusive_group(required=True)
    rg.add_argument(
        "--run", help="IPMG run folder or model.pt, sampled on the windows with --seeds seeds"
    )
    rg.add_argument(
        "--generated", help="npz with `dog` (S, N, T, 20, 3): canonical dog motion for the windows"
    )
    rg.add_argument(
        "--sessions",
        action="store_true",
        help="score generated/<--name>.npz of each session (from `ipet generate`)",
    )
    rg.add_argument(
        "--gt-only",
        action="store_true",
        help="only the ground-truth rates (classifier check, base rates)",
    )
    r.add_argument("--name", default="ipmg", help="with --sessions: generated/<name>.npz")
    r.add_argument("--split", default="val", choices=("val", "train", "all"))
    r.add_argument("--config", default="small", help="IPMG config giving the window length T")
    r.add_argument("--val-stride", type=int, default=50)
    r.add_argument(
        "--guidance",
        type=float,
        help="classifier-free guidance weight of --run sampling (default: the run's gpt.guidance)",
    )
    r.add_argument("--seeds", type=int, default=3)
    r.add_argument("--threads", type=int, default=None)
    a = p.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    try:
        if a.cmd == "fit":
            return _fit(a)
        if a.cmd == "reaction":
            return _reaction(a)
        return _score(a)
    except (EvalError, FileNotFoundError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


def _fit(a: argparse.Namespace) -> int:
    tr, idx = _windows(a.data, "train", a.config, None)
    cfg = _eval_config(a.eval_config or a.config, len(idx))
    ev = Evaluator.fit(eval_clips(tr, idx), cfg, log=lambda m: print(m, file=sys.stderr))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ev.save(out / "evaluator.pt")
    info: dict = {"train_windows": len(tr), "n_classes": cfg.n_classes}
    try:
        va, _ = _windows(a.data, "val", a.config, 50)
        vc = eval_clips(va, idx)
        info["val_identity_accuracy"] = float((ev.classify(vc.dog, vc.mask) == vc.dog_id).mean())
        info["val_gt_metrics"] = ev.score_runs([vc.dog] * cfg.repeats, vc)
        _print(info["val_gt_metrics"])
    except ValueError as e:
        info["val"] = f"no validation windows: {e}"
    write_json(out / "evaluator.json", info)
    print(
        f"wrote {out / 'evaluator.pt'}; val identity accuracy {info.get('val_identity_accuracy', float('nan')):.3f}"
    )
    return 0


def _score(a: argparse.Namespace) -> int:
    ev = Evaluator.load(a.evaluator)
    va, idx = _windows(a.data, "val", a.config, a.val_stride)
    ref = eval_clips(va, idx)
    seeds = a.seeds or ev.config.repeats
    if a.run:
        from ..system import load_system

        sysm = load_system(a.run)
        gens = [sysm.generate(va.arrays, samples=1, seed=s)["dog"][:, 0] for s in range(seeds)]
    else:
        with np.load(a.generated) as z:
            if "dog" not in z.files:
                raise EvalError(
                    f"{a.generated}: no array `dog`; expected (S, N, T, 20, 3) canonical dog motion"
                )
            d = z["dog"]
        d = d[None] if d.ndim == 4 else d
        if d.ndim != 5 or d.shape[1:] != ref.dog.shape:
            raise EvalError(
                f"{a.generated}: `dog` has shape {d.shape}, expected (S, {', '.join(map(str, ref.dog.shape))}) for the val windows"
            )
        gens = list(d)
        seeds = len(gens)
    summary = ev.score_runs(gens, ref, list(range(seeds)))
    _print(summary)
    if a.out:
        write_json(Path(a.out), {"seeds": seeds, "val_windows": len(va), "metrics": summary})
    return 0


def _reaction(a: argparse.Namespace) -> int:
    from ..data import load_dataset
    from ..windows import load_windows
    from . import reaction as R

    out = Path(a.out) if a.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    cfg = load_config(a.config)
    d = cfg["data"]
    if a.classifier:
        clf = R.BehaviourClassifier.load(a.classifier)
    else:
        src = a.train_data or a.data
        print(f"training the behaviour classifier on {src} (train split)", file=sys.stderr)
        tr = load_windows(src, "train", d["window"], d["stride"], "gt")
        try:
            va = load_windows(src, "val", d["window"], a.val_stride, "gt")
        except ValueError:
            va = None
        clf = R.fit_classifier(tr, va)
        if out:
            clf.save(out / "behaviour.pt")
    split = None if a.split == "all" else a.split
    if a.sessions:
        tracks = R.session_tracks(a.data, load_dataset(a.data).session_ids(split), a.name)
    else:
        w = load_windows(a.data, split, d["window"], a.val_stride, "gt")
        gen = None
        if a.run:
            from ..system import load_system

            sysm = load_system(a.run)
            gen = np.stack(
                [
                    sysm.generate(w.arrays, samples=1, seed=s, guidance=a.guidance)["dog"][:, 0]
                    for s in range(a.seeds)
                ]
            )
        elif a.generated:
            with np.load(a.generated) as z:
                if "dog" not in z.files:
                    raise EvalError(
                        f"{a.generated}: no array `dog`; expected (S, N, T, 20, 3) canonical dog motion"
                    )
                gen = z["dog"]
            gen = gen[None] if gen.ndim == 4 else gen
        tracks = R.window_tracks(w, a.data, gen)
    rep = R.score_tracks(clf, tracks)
    if a.run:
        rep["posture_survival"] = R.posture_survival(clf, sysm.petvae, w)
    md = R.markdown(rep)
    print(md)
    if out:
        write_json(out / "reaction.json", rep)
        write_text(out / "reaction.md", md)
    if a.sessions:
        # per session, beside the generated file: the viewer's timeline reads it
        ds = load_dataset(a.data)
        for sid, events in R.per_session(rep).items():
            path = ds.session(sid).root / "generated" / f"{a.name}_reaction.json"
            write_json(
                path,
                {
                    "name": a.name,
                    "classifier_val_accuracy": rep["classifier"].get("val_accuracy"),
                    "events": events,
                },
            )
            print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
