"""MODEL_CARD.md for a bundle exported from a run folder (data, config, metrics)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path


def _data_summary(data: str) -> str:
    p = Path(data) / "dataset.toml"
    if not p.exists():
        return f"`{data}` (not available when the card was written)"
    with open(p, "rb") as f:
        d = tomllib.load(f)
    ses = d.get("sessions", [])
    tr = sum(1 for s in ses if s.get("split") == "train")
    return f"`{d.get('name', '?')}` (seed {d.get('seed', '?')}): {len(ses)} sessions ({tr} train / {len(ses) - tr} val, per-dog split of dataset.toml), {len(d.get('dogs', []))} dogs, {len(d.get('humans', []))} humans"


def render(run: Path, manifest: dict) -> str:
    m = json.loads((run / "metrics.json").read_text())
    info = json.loads((run / "run.json").read_text()) if (run / "run.json").exists() else {}
    with open(run / "config.toml", "rb") as f:
        cfg = tomllib.load(f)
    tv = m.get("tokenizers_val", {})
    gv = m.get("gpt_val", {})
    g = cfg["gpt"]
    size = sum((run / "model.pt").stat().st_size for _ in [0]) / 1e6 if (run / "model.pt").exists() else 0.0
    lines = [
        f"# {manifest['name']} — IPMG model bundle",
        "",
        "Trained with `make train-small` (python-train, CPU). Format: docs/FORMATS.md, \"Model bundle\".",
        "",
        "## Data",
        "",
        f"- dataset: {_data_summary(info.get('data', ''))}; source `{cfg['data']['source']}`",
        f"- windows: {cfg['data']['window']} frames at 30 fps, stride {cfg['data']['stride']}: {m['train_windows']} train windows ({m['train_sessions']} sessions), {m['val_windows']} validation windows ({m['val_sessions']} sessions, non-overlapping)",
        "",
        "## Config",
        "",
        f"- `python-train/configs/{cfg['name']}.toml`, seed {cfg['seed']}, git `{info.get('git', 'unknown')}`, torch {info.get('torch', '?')}",
        f"- PetVAE: base {cfg['petvae']['base']}, mults {cfg['petvae']['mults']}, down {cfg['petvae']['down']}, codebook {cfg['petvae']['codebook']} x {cfg['petvae']['code_dim']}, {cfg['petvae']['epochs']} epochs, bone loss {cfg['petvae']['bone_loss']}",
        f"- body / hand / translation tokenizers: codebooks {cfg['body']['codebook']} / {cfg['hand']['codebook']} / {cfg['transl']['codebook']}, {cfg['body']['epochs']} / {cfg['hand']['epochs']} / {cfg['transl']['epochs']} epochs",
        f"- GPT: {g['layers']} layers, {g['heads']} heads, width {g['width']}, FFN {g['ffn']}, {g['epochs']} epochs, audio {'off' if cfg['ablation']['no_audio'] else 'log-mel cross-attention'} (audio dropout {cfg['audio']['dropout']})",
        f"- token layout: {manifest['tokens']['seq_len']} tokens per window ({manifest['tokens']['prefix_len']} human + BOS + {2 * manifest['tokens_per_stream']} generated)",
        "",
        "## Metrics (validation sessions)",
        "",
        "| metric | value |",
        "|---|---|",
    ]
    for k, label in [
        ("pet_mpjpe_mm", "PetVAE reconstruction MPJPE (mm)"),
        ("pet_vel_mm", "PetVAE velocity error (mm/frame)"),
        ("bone_mm", "Bone Length Regressor mean abs error (mm)"),
        ("transl_mm", "translation tokenizer error (mm)"),
        ("body_mpjpe_mm", "body tokenizer MPJPE (mm)"),
        ("hand_mpjpe_mm", "hand tokenizer MPJPE (mm)"),
    ]:
        if k in tv:
            lines.append(f"| {label} | {tv[k]:.1f} |")
    for k, label in [("val_ce_pet", "GPT cross-entropy, pet tokens (nats)"), ("val_ce_transl", "GPT cross-entropy, translation tokens"), ("val_acc_pet", "GPT next-token accuracy, pet"), ("val_acc_transl", "GPT next-token accuracy, translation")]:
        if k in gv:
            lines.append(f"| {label} | {gv[k]:.3f} |")
    lines += [
        "",
        f"Training time: {m.get('seconds', 0):.0f} s on the CPU of the build machine (tokenizers {sum(m.get(f'{k}_seconds', 0) for k in ('petvae', 'body', 'hand', 'transl')):.0f} s, GPT {m.get('gpt_seconds', 0):.0f} s); model.pt {size:.1f} MB.",
        "",
        "`training.png`: training loss against step, one panel per stage (left to right: PetVAE,",
        "body, hand, translation, GPT), y from 0 to the stage's maximum, grid lines at quarters.",
        "",
        "Limits: a small model on synthetic data, trained for minutes; the body and hand tokenizers",
        "encode canonical positions including the walking trajectory, so their MPJPE is large; the",
        "GPT fits its training windows (train next-token accuracy ~0.4) but barely generalises to the",
        "validation sessions (accuracy above). Use",
        "it for pipeline tests and demos, not as a reference for the paper's numbers (`ipmg tables`).",
        "",
    ]
    return "\n".join(lines)
