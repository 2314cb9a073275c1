"""``ipmg tables``: regenerate Tables 3, 4, 5 and 8 of the paper on an ipet dataset.

One command trains everything a table needs into a run folder, samples every model on the
validation windows with several seeds, scores the samples with the evaluator
(:mod:`ipmg.evaluation`) and writes ``tables.md`` + ``tables.json`` (mean and 95 % CI per
metric, per-seed values, and a check of the paper's orderings).

Run folder::

    RUN/run.json              argv, git revision, data, configs (IPMG, evaluator, baselines)
    RUN/evaluator.pt          the evaluator's networks (identity classifier, contrastive pairs)
    RUN/evaluator.json        its own numbers: identity accuracy on val, GT R-precision
RUN/behaviour.pt          the behaviour classifier of the reaction table (ipmg.evaluation.reaction)
RUN/reaction.json         per row: the full reaction report (per word, per modality, per event)
    RUN/models/ipmg/          the full IPMG run (``ipmg train`` layout)
    RUN/models/<row>.pt       GPT of each ablation / k-means variant, seq2seq, dit; PetVAE w/o bone
    RUN/samples/<row>.npz     generated canonical dog motion ``dog`` (seeds, N, T, 20, 3)
    RUN/tables.json, RUN/tables.md

Steps already done (their file exists) are reused with ``--resume``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .baselines import DiTBaseline, Seq2SeqBaseline
from .baselines.kmeans import KMeansPetTokenizer
from .baselines.variants import TABLES, VARIANTS, apply_overrides
from .config import load_config, load_section_config, model_config
from .evaluation import EvalConfig, Evaluator, eval_clips, mpjpe, summarise, velocity_error
from .evaluation.metrics import frechet_distance
from .runutil import Dist, Logger, git_revision, write_json, write_text

__all__ = [
    "Tables",
    "TablesError",
    "cli_main",
    "eval_clips",
    "load_section_config",
    "markdown",
    "orderings",
    "reaction_cells",
]

#: column order and Markdown headers of the generation tables
COLUMNS = [
    ("fid_k", "FID_k ↓"),
    ("fid_s", "FID_s ↓"),
    ("rprec_hand", "R-Prec hand ↑"),
    ("rprec_body", "R-Prec body ↑"),
    ("div_k", "Div_k ↑"),
    ("div_s", "Div_s ↑"),
]
COLUMNS_5 = [("fid_s", "FID ↓"), ("mpjpe_mm", "MPJPE (mm) ↓"), ("vel_mm", "Vel. Err. (mm/frame) ↓")]

TITLES = {
    "3": "Table 3: comparison with baseline architectures",
    "4": "Table 4: ablation on input modalities",
    "5": "Table 5: ablation on the PetVAE bone constraint (reconstruction of the val windows)",
    "8": "Table 8: audio modality ablation",
    "R": "Reaction to commands (command following, ipmg.evaluation.reaction)",
}
#: columns of the reaction table: overall fidelity, per modality, dominant-behaviour agreement
COLUMNS_R = [
    ("fidelity", "Fidelity ↑"),
    ("fidelity_voice", "voice only ↑"),
    ("fidelity_gesture", "gesture only ↑"),
    ("fidelity_both", "both ↑"),
    ("agreement", "Agreement ↑"),
]


class TablesError(ValueError):
    pass


def _log(msg: str) -> None:
    print(f"[ipmg tables {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _savez(path: Path, **arrays: np.ndarray) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


class Tables:
    """The whole ``ipmg tables`` pipeline (see the module docstring)."""

    def __init__(
        self,
        data: Path,
        out: Path,
        config: str,
        eval_config: str | None,
        baseline_config: str | None,
        seeds: int | None,
        device: str,
        resume: bool,
        tables: list[str],
        overrides: list[str] | None = None,
    ) -> None:
        self.data, self.out, self.device, self.resume = Path(data), Path(out), device, resume
        self.tables = tables
        self.cfg = load_config(config, overrides)
        ec = load_section_config(eval_config or config, "eval")
        self.eval_cfg_raw = ec.get("eval", ec)
        self.bcfg = load_section_config(baseline_config or config, "baseline")
        self.seeds = int(seeds if seeds is not None else self.eval_cfg_raw.get("repeats", 3))
        self.eval_stride = int(
            self.bcfg.get("eval", {}).get("val_stride", self.cfg["data"]["stride"])
        )
        (self.out / "models").mkdir(parents=True, exist_ok=True)
        (self.out / "samples").mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ data
    def load(self) -> None:
        from .data import load_dataset
        from .windows import load_windows

        d = self.cfg["data"]
        ds = load_dataset(self.data)
        self.dog_ids = sorted({s["dog"] for s in ds.info["sessions"]})
        self.dog_index = {k: i for i, k in enumerate(self.dog_ids)}
        _log(
            f"loading windows from {self.data} (T={d['window']}, train stride {d['stride']}, val stride {self.eval_stride})"
        )
        self.train_w = load_windows(self.data, "train", d["window"], d["stride"], d["source"])
        try:
            self.val_w = load_windows(self.data, "val", d["window"], self.eval_stride, d["source"])
        except ValueError as e:
            raise TablesError(
                f"{self.data / 'dataset.toml'}: no validation sessions ({e}); generate at least 5 sessions per dog (ipet synth) so the 80/20 split has a val part"
            ) from e
        pool = int(self.eval_cfg_raw.get("pool", 32))
        if len(self.val_w) < pool:
            raise TablesError(
                f"{self.data}: {len(self.val_w)} validation windows < R-precision pool {pool}; use more or longer val sessions, or a smaller `val_stride`"
            )
        _log(
            f"{len(self.train_w)} train windows, {len(self.val_w)} val windows, {len(self.dog_ids)} dogs"
        )
        self.val_clips = eval_clips(self.val_w, self.dog_index)

    # ------------------------------------------------------------------ evaluator
    def evaluator(self) -> Evaluator:
        path = self.out / "evaluator.pt"
        if self.resume and path.exists():
            _log("evaluator: reusing evaluator.pt")
            return Evaluator.load(path)
        raw = dict(self.eval_cfg_raw)
        raw["n_classes"] = int(raw.get("n_classes") or len(self.dog_ids))
        if raw["n_classes"] < len(self.dog_ids):
            raise TablesError(
                f"eval config: n_classes = {raw['n_classes']} < {len(self.dog_ids)} dogs in {self.data / 'dataset.toml'}"
            )
        from dataclasses import fields

        unknown = sorted(set(raw) - {f.name for f in fields(EvalConfig)})
        if unknown:
            raise TablesError(f"eval config: unknown settings {unknown}")
        cfg = EvalConfig(**raw)
        _log(
            f"evaluator: training identity classifier ({cfg.channels} ch, {cfg.epochs} epochs) and contrastive pairs ({cfg.emb_epochs} epochs)"
        )
        t0 = time.time()
        ev = Evaluator.fit(eval_clips(self.train_w, self.dog_index), cfg)
        ev.save(path)
        acc = float(
            (ev.classify(self.val_clips.dog, self.val_clips.mask) == self.val_clips.dog_id).mean()
        )
        gt = ev.score_runs(
            [self.val_clips.dog] * self.seeds, self.val_clips, list(range(self.seeds))
        )
        info = {
            "seconds": round(time.time() - t0, 1),
            "val_identity_accuracy": acc,
            "chance": 1.0 / len(self.dog_ids),
            "val_gt_metrics": gt,
            "history_last": {k: v[-1] for k, v in ev.history.items()},
        }
        write_json(self.out / "evaluator.json", info)
        _log(
            f"evaluator: val identity accuracy {acc:.3f}; GT R-precision hand {gt['rprec_hand']['mean']:.3f} body {gt['rprec_body']['mean']:.3f}"
        )
        return ev

    def behaviour_classifier(self) -> Any:
        from .evaluation.reaction import BehaviourClassifier, fit_classifier

        path = self.out / "behaviour.pt"
        if self.resume and path.exists():
            _log("reaction: reusing behaviour.pt")
            return BehaviourClassifier.load(path)
        t0 = time.time()
        clf = fit_classifier(self.train_w, self.val_w)
        clf.save(path)
        _log(
            f"reaction: behaviour classifier val frame accuracy {clf.info['val_accuracy']:.3f} (majority {clf.info['val_majority_rate']:.3f}, {time.time() - t0:.0f} s)"
        )
        return clf

    # ------------------------------------------------------------------ models
    def full_ipmg(self) -> Any:
        from .system import load_system
        from .train import train

        run = self.out / "models" / "ipmg"
        if not (self.resume and (run / "model.pt").exists()):
            _log("ipmg: training the full model (ipmg train)")
            train(self.cfg, self.data, run, self.device, quiet=True)
        return load_system(run, self.device)

    def gpt_variant(self, key: str, full: Any, pet_tok: KMeansPetTokenizer | None = None) -> Any:
        """A System with the full run's tokenizers (or ``pet_tok``) and a GPT retrained under the variant's config."""
        from .system import System
        from .train import encode_all, set_stats, train_gpt

        cfg = apply_overrides(self.cfg, VARIANTS[key].overrides)
        sysm = System(cfg).to(self.device)
        set_stats(sysm, self.train_w)
        for name in ("petvae", "body", "hand", "transl"):
            getattr(sysm, name).load_state_dict(getattr(full, name).state_dict())
        if pet_tok is not None:
            sysm.petvae = pet_tok.to(self.device)
        path = self.out / "models" / f"{key}.pt"
        if self.resume and path.exists():
            _log(f"{key}: reusing {path.name}")
            sysm.gpt.load_state_dict(
                torch.load(path, map_location=self.device, weights_only=False)["gpt"]
            )
            sysm.eval()
            return sysm
        _log(f"{key}: training the GPT ({cfg['gpt']['epochs']} epochs)")
        torch.manual_seed(cfg["seed"])
        codes = encode_all(sysm, self.train_w, self.device)
        last = train_gpt(
            sysm,
            codes,
            self.train_w.arrays["mel"],
            cfg,
            self.device,
            Dist(self.device),
            Logger(None, quiet=True),
        )
        state = {"gpt": sysm.gpt.state_dict(), "config": cfg, "train": last}
        if pet_tok is not None:
            state["kmeans"] = pet_tok.state_dict()
        tmp = path.with_name(f".{path.name}.tmp")
        torch.save(state, tmp)
        tmp.replace(path)
        sysm.eval()
        return sysm

    def kmeans_tokenizer(self) -> KMeansPetTokenizer:
        pv = model_config(self.cfg).petvae
        km = KMeansPetTokenizer(pv.codebook, pv.downsampling)
        path = self.out / "models" / "ipmg_no_petvae.pt"
        if self.resume and path.exists():
            km.load_state_dict(torch.load(path, map_location="cpu", weights_only=False)["kmeans"])
            return km
        kc = self.bcfg.get("kmeans", {})
        stats = km.fit(
            self.train_w.arrays["pet"],
            self.train_w.arrays["mask"],
            int(kc.get("iters", 25)),
            self.cfg["seed"],
        )
        _log(f"ipmg_no_petvae: k-means pet tokenizer {stats}")
        return km

    def baseline(self, key: str) -> Seq2SeqBaseline | DiTBaseline:
        cls = Seq2SeqBaseline if key == "seq2seq" else DiTBaseline
        path = self.out / "models" / f"{key}.pt"
        if self.resume and path.exists():
            _log(f"{key}: reusing {path.name}")
            return cls.load(path)
        b = cls(self.bcfg.get(key, {}))
        _log(f"{key}: training ({b.cfg['epochs']} epochs)")
        b.fit(self.train_w.arrays, self.cfg["seed"])
        b.save(path)
        return b

    def petvae_no_bone(self) -> Any:
        from .system import load_system
        from .train import train

        run = self.out / "models" / "petvae_no_bone"
        if not (self.resume and (run / "model.pt").exists()):
            _log("petvae_no_bone: training PetVAE with petvae.bone_loss = false")
            train(
                apply_overrides(self.cfg, VARIANTS["petvae_no_bone"].overrides),
                self.data,
                run,
                self.device,
                stages=("petvae",),
                quiet=True,
            )
        return load_system(run, self.device)

    # ------------------------------------------------------------------ sampling
    def samples(self, key: str, make: Any) -> np.ndarray:
        """(seeds, N, T, 20, 3) canonical dog motion of row ``key`` on the val windows."""
        path = self.out / "samples" / f"{key}.npz"
        if self.resume and path.exists():
            with np.load(path) as z:
                if z["dog"].shape[0] >= self.seeds:
                    return z["dog"][: self.seeds]
        model = make()
        t0 = time.time()
        if isinstance(model, Seq2SeqBaseline):
            one = model.sample(self.val_w.arrays, 0)  # greedy: identical for every seed
            dog = np.stack([one] * self.seeds)
        elif isinstance(model, DiTBaseline):
            dog = np.stack([model.sample(self.val_w.arrays, s) for s in range(self.seeds)])
        else:
            dog = np.stack(
                [
                    model.generate(self.val_w.arrays, samples=1, seed=s)["dog"][:, 0]
                    for s in range(self.seeds)
                ]
            )
        _log(f"{key}: sampled {self.seeds} x {dog.shape[1]} windows in {time.time() - t0:.1f} s")
        _savez(path, dog=dog.astype(np.float32))
        return dog

    # ------------------------------------------------------------------ tables
    def run(self, only: list[str] | None = None) -> dict:
        """Everything; with ``only`` (row keys) just train and sample those rows (no scoring),
        so that several processes can fill one run folder before a final ``--resume``."""
        t_start = time.time()
        self.load()
        need = {k for t in self.tables for k in TABLES[t]}
        if only is not None:
            need &= set(only)
        ev = self.evaluator() if only is None else None
        cache: dict[str, Any] = {}

        def full() -> Any:
            if "ipmg" not in cache:
                cache["ipmg"] = self.full_ipmg()
            return cache["ipmg"]

        makers = {
            "ipmg": full,
            "ipmg_no_petvae": lambda: self.gpt_variant(
                "ipmg_no_petvae", full(), self.kmeans_tokenizer()
            ),
            "ipmg_body_only": lambda: self.gpt_variant("ipmg_body_only", full()),
            "ipmg_hand_only": lambda: self.gpt_variant("ipmg_hand_only", full()),
            "ipmg_no_audio": lambda: self.gpt_variant("ipmg_no_audio", full()),
            "seq2seq": lambda: self.baseline("seq2seq"),
            "dit": lambda: self.baseline("dit"),
        }
        results: dict[str, dict] = {}
        reactions: dict[str, dict] = {}
        seeds = list(range(self.seeds))
        clf, gt_reaction, reaction_note = None, None, None
        if ev is not None and "R" in self.tables:
            from .evaluation.reaction import ReactionError

            clf = self.behaviour_classifier()
            try:
                gt_reaction = self.reaction(clf, None)
            except ReactionError as e:
                clf, reaction_note = None, f"reaction table skipped: {e}"
                _log(reaction_note)
        for key in [k for k in makers if k in need]:
            dog = self.samples(key, makers[key])
            if ev is None:
                continue
            results[key] = ev.score_runs(list(dog), self.val_clips, seeds)
            _log(f"{key}: " + ", ".join(f"{m} {results[key][m]['mean']:.3f}" for m, _ in COLUMNS))
            if clf is not None and key in TABLES["R"]:
                reactions[key] = self.reaction(clf, dog)
                results[key].update(reaction_cells(reactions[key]))
                _log(
                    f"{key}: reaction fidelity {reactions[key]['fidelity']:.3f}, agreement {reactions[key]['agreement']:.3f}"
                )
        if ev is None:
            if "petvae_no_bone" in need:
                self.petvae_no_bone()
            _log(
                f"trained and sampled {sorted(need)} ({time.time() - t_start:.0f} s); score them with --resume"
            )
            return {}
        if "5" in self.tables:
            results["petvae"] = self.reconstruction(ev, full().petvae)
            results["petvae_no_bone"] = self.reconstruction(ev, self.petvae_no_bone().petvae)
        gt = ev.score_runs([self.val_clips.dog] * self.seeds, self.val_clips, seeds)
        report = {
            "data": str(self.data),
            "config": self.cfg["name"],
            "seeds": self.seeds,
            "val_windows": len(self.val_w),
            "window": int(self.cfg["data"]["window"]),
            "train_windows": len(self.train_w),
            "dogs": len(self.dog_ids),
            "seconds": round(time.time() - t_start, 1),
            "reference_gt": gt,
            "rows": results,
            "tables": {t: TABLES[t] for t in self.tables},
            "checks": orderings(results, self.tables),
        }
        if reaction_note:
            report["reaction_note"] = reaction_note
        if reactions and gt_reaction is not None:
            gt_rep = gt_reaction
            report["reaction"] = {
                "classifier": gt_rep["classifier"],
                "events": gt_rep["events"],
                "control_moments": gt_rep["control_moments"],
                "gt_per_word": gt_rep["per_word"],
                "gt_base_rate": gt_rep["base_rate_gt"],
            }
            write_json(self.out / "reaction.json", {"gt": gt_rep, **reactions})
        write_json(self.out / "tables.json", report)
        write_text(self.out / "tables.md", markdown(report))
        _log(f"wrote {self.out / 'tables.md'} and tables.json ({report['seconds']:.0f} s)")
        return report

    def reaction(self, clf: Any, dog: np.ndarray | None) -> dict:
        """Reaction report (:func:`ipmg.evaluation.reaction.score_tracks`) of samples ``dog``
        (seeds, N, T, 20, 3) on the val windows; None: the ground truth alone."""
        from .evaluation.reaction import score_tracks, window_tracks

        return score_tracks(clf, window_tracks(self.val_w, self.data, dog))

    @torch.no_grad()
    def reconstruction(self, ev: Evaluator, petvae: Any) -> dict:
        """Table 5 numbers of a pet tokenizer on the val windows: FID_s / FID_k of the
        reconstructed dog motion (true translation added back), pet MPJPE and velocity
        error (mm); CI by bootstrap over the val windows, one resample per seed."""
        a = self.val_w.arrays
        pet_rec = []
        for i in range(0, len(self.val_w), 64):
            pet = torch.as_tensor(a["pet"][i : i + 64], device=self.device)
            bones = torch.as_tensor(a["bones"][i : i + 64], device=self.device)  # (b, 20)
            size = bones.sum(-1)  # (b,) the dog's own size
            pet_rec.append(petvae.reconstruct(pet, size)[0].cpu().numpy())
        rec = np.concatenate(pet_rec)
        dog_rec = rec + (a["dog"] - a["pet"])
        m = a["mask"] > 0
        fs_r, fs_g = ev.static_features(dog_rec, m), ev.static_features(a["dog"], m)
        fk_r, fk_g = ev.kinetic(dog_rec, m), ev.kinetic(a["dog"], m)
        runs = []
        n = len(self.val_w)
        for s in range(self.seeds):
            idx = np.arange(n) if s == 0 else np.random.default_rng(1000 + s).integers(0, n, n)
            runs.append(
                {
                    "fid_s": frechet_distance(fs_r[idx], fs_g[idx]),
                    "fid_k": frechet_distance(fk_r[idx], fk_g[idx]),
                    "mpjpe_mm": 1000 * mpjpe(rec[idx], a["pet"][idx], m[idx]),
                    "vel_mm": 1000 * velocity_error(rec[idx], a["pet"][idx], m[idx]),
                }
            )
        return summarise(runs)


def reaction_cells(rep: dict) -> dict:
    """Cells of the reaction table from a report: {"fidelity": {"mean", "ci95", "values"}, ...};
    per-modality cells are the mean over seeds (CI 0 where only the mean is known)."""
    cells = {
        "fidelity": {
            "mean": rep["fidelity"],
            "ci95": rep["fidelity_ci95"],
            "values": rep["fidelity_per_seed"],
        },
        "agreement": {"mean": rep["agreement"], "ci95": rep["agreement_ci95"]},
    }
    for m in ("voice", "gesture", "both"):
        cell = rep["per_modality"].get(m)
        cells[f"fidelity_{m}"] = {
            "mean": float(cell["fidelity"]) if cell else float("nan"),
            "ci95": 0.0,
        }
    return cells


def orderings(rows: dict[str, dict], tables: list[str]) -> list[dict]:
    """The paper's claims as checks on the means: ``better`` has the lower FID (or error);
    for the reaction table (higher is better) IPMG has a higher fidelity than every other row."""
    claims: list[tuple[str, str, str, str]] = []
    if "3" in tables:
        for m in ("fid_k", "fid_s"):
            claims += [
                ("3", m, "ipmg", "seq2seq"),
                ("3", m, "seq2seq", "dit"),
                ("3", m, "ipmg", "ipmg_no_petvae"),
            ]
    if "4" in tables:
        claims += [
            ("4", m, "ipmg", o)
            for m in ("fid_k", "fid_s")
            for o in ("ipmg_body_only", "ipmg_hand_only")
        ]
    if "5" in tables:
        claims += [("5", m, "petvae", "petvae_no_bone") for m in ("fid_s", "mpjpe_mm", "vel_mm")]
    if "8" in tables:
        claims += [("8", m, "ipmg", "ipmg_no_audio") for m in ("fid_k", "fid_s")]
    if "R" in tables:
        claims += [("R", "fidelity", "ipmg", o) for o in TABLES["R"] if o != "ipmg"]
    out = []
    for table, metric, better, worse in claims:
        if (
            better not in rows
            or worse not in rows
            or metric not in rows[better]
            or metric not in rows[worse]
        ):
            continue
        b, w = rows[better][metric], rows[worse][metric]
        gap = w["mean"] - b["mean"]
        if table == "R":  # higher is better
            gap = -gap
        out.append(
            {
                "table": table,
                "metric": metric,
                "better": better,
                "worse": worse,
                "holds": bool(gap > 0),
                "significant": bool(gap > b["ci95"] + w["ci95"]),
                "values": [b["mean"], w["mean"]],
            }
        )
    return out


def _fmt(cell: dict, digits: int = 2) -> str:
    m, c = cell["mean"], cell["ci95"]
    return f"{m:.{digits}f} ± {c:.{digits}f}"


def markdown(rep: dict) -> str:
    lines = [
        "# InterPetMoGen tables on ipet data",
        "",
        (
            f"Data `{rep['data']}` ({rep['dogs']} dogs, {rep['train_windows']} train / {rep['val_windows']} val windows of {rep.get('window', 300)} frames), "
            f"config `{rep['config']}`, {rep['seeds']} seeds; mean ± 95 % CI half-width over seeds (Student t). "
            "Generated on the val windows' human motion and audio; FIDs against the val ground truth."
        ),
        "",
    ]
    rows = rep["rows"]
    for t, keys in rep["tables"].items():
        if t == "R" and "reaction" not in rep:
            lines += [f"## {TITLES[t]}", "", rep.get("reaction_note", "not measured"), ""]
            continue
        cols = COLUMNS_5 if t == "5" else (COLUMNS_R if t == "R" else COLUMNS)
        lines += [
            f"## {TITLES[t]}",
            "",
            "| | " + " | ".join(h for _, h in cols) + " |",
            "|---" * (len(cols) + 1) + "|",
        ]
        for k in keys:
            if k not in rows:
                continue
            label = (
                "PetVAE"
                if k == "petvae"
                else (
                    "Body+Hand"
                    if (t == "4" and k == "ipmg")
                    else ("IPMG (Full)" if (t == "8" and k == "ipmg") else VARIANTS[k].label)
                )
            )
            lines.append(f"| {label} | " + " | ".join(_fmt(rows[k][m]) for m, _ in cols) + " |")
        if t == "3":
            gt = rep["reference_gt"]
            lines.append(
                "| *val ground truth* | 0 | 0 | "
                + " | ".join(_fmt(gt[m]) for m in ("rprec_hand", "rprec_body", "div_k", "div_s"))
                + " |"
            )
        if t == "R" and "reaction" in rep:
            r = rep["reaction"]
            c = r["classifier"]
            lines += [
                "",
                f"Fidelity: sum over the {r['events']} val command events of (generated carried out - generated base rate) / the same for the ground-truth dog "
                f"(1 = reacts like the real dog, 0 = no more than at the {r['control_moments']} control moments); agreement: dominant behaviour in the response window equals the ground truth's. "
                f"Behaviour classifier: val frame accuracy {c.get('val_accuracy', float('nan')):.3f} (majority class {c.get('val_majority_rate', float('nan')):.3f}). "
                "Ground truth per command (carried out / at control): "
                + ", ".join(
                    f"{w} {v['gt']:.2f} / {v['gt_control']:.2f} (n={v['n']})"
                    for w, v in r["gt_per_word"].items()
                )
                + ". Per-word rates of every row: reaction.json.",
            ]
        lines.append("")
    lines += [
        "## The paper's orderings",
        "",
        "| table | metric | claim | holds | beyond CI |",
        "|---|---|---|---|---|",
    ]
    for c in rep["checks"]:
        rel = ">" if c["table"] == "R" else "<"
        lines.append(
            f"| {c['table']} | {c['metric']} | {c['better']} ({c['values'][0]:.2f}) {rel} {c['worse']} ({c['values'][1]:.2f}) | "
            f"{'yes' if c['holds'] else '**no**'} | {'yes' if c['significant'] else 'no'} |"
        )
    lines.append("")
    return "\n".join(lines)


def cli_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="ipmg tables",
        description="Regenerate Tables 3, 4, 5 and 8 of the paper (Markdown + JSON) on an ipet dataset.",
        epilog="Example: ipmg tables --data data --out runs/tables --config small --seeds 3",
    )
    p.add_argument(
        "--data", required=True, help="dataset folder (dataset.toml), e.g. from `ipet synth`"
    )
    p.add_argument("--out", required=True, help="run folder to write")
    p.add_argument("--config", default="small", help="small | paper | a TOML path (IPMG config)")
    p.add_argument(
        "--eval-config", default=None, help="evaluator config (default configs/eval_<config>.toml)"
    )
    p.add_argument(
        "--baseline-config",
        default=None,
        help="baseline config (default configs/baseline_<config>.toml)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="sampling seeds per model (default: the eval config's `repeats`)",
    )
    p.add_argument(
        "--tables",
        default="3,4,5,8,R",
        help="comma-separated subset of 3,4,5,8,R (R: reaction to commands)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="IPMG config override, e.g. gpt.epochs=5",
    )
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument(
        "--resume",
        action="store_true",
        help="reuse the models, samples and evaluator already in --out",
    )
    p.add_argument(
        "--only",
        default=None,
        help="comma-separated rows to train and sample without scoring (parallel runs into one --out, then --resume)",
    )
    a = p.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    tables = [t.strip() for t in a.tables.split(",") if t.strip()]
    bad = [t for t in tables if t not in TABLES]
    if bad:
        print(
            f"error: --tables {a.tables}: unknown table(s) {bad}; choose from 3,4,5,8,R",
            file=sys.stderr,
        )
        return 2
    try:
        tb = Tables(
            Path(a.data),
            Path(a.out),
            a.config,
            a.eval_config,
            a.baseline_config,
            a.seeds,
            a.device,
            a.resume,
            tables,
            a.set,
        )
        write_json(
            tb.out / "run.json",
            {
                "argv": ["ipmg", "tables", *argv],
                "git": git_revision(),
                "data": str(a.data),
                "ipmg_config": tb.cfg,
                "eval_config": tb.eval_cfg_raw,
                "baseline_config": tb.bcfg,
                "seeds": tb.seeds,
                "torch": torch.__version__,
            },
        )
        only = None if a.only is None else [r.strip() for r in a.only.split(",") if r.strip()]
        unknown = sorted(set(only or []) - set(VARIANTS))
        if unknown:
            raise TablesError(f"--only: unknown rows {unknown}; rows: {', '.join(VARIANTS)}")
        rep = tb.run(only)
        if only is not None:
            return 0
    except (TablesError, FileNotFoundError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(markdown(rep))
    bad_checks = [c for c in rep["checks"] if not c["holds"]]
    if bad_checks:
        print(
            f"note: {len(bad_checks)} of the paper's orderings do not hold on this data (see tables.md)",
            file=sys.stderr,
        )
    return 0


main = cli_main  # the name `ipmg.cli` dispatches to


if __name__ == "__main__":
    sys.exit(cli_main(sys.argv[1:]))
