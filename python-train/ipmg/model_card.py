"""MODEL_CARD.md for a bundle exported from a run folder (data, config, metrics)."""

from __future__ import annotations

import json
from pathlib import Path

import tomllib


def _data_summary(data: str) -> str:
    p = Path(data) / "dataset.toml"
    if not p.exists():
        return f"`{data}` (not available when the card was written)"
    with open(p, "rb") as f:
        d = tomllib.load(f)
    ses = d.get("sessions", [])
    tr = sum(1 for s in ses if s.get("split") == "train")
    merged = "".join(f"; merged in: {m}" for m in d.get("merged", []))  # scripts/merge_datasets.py
    return f"`{d.get('name', '?')}` (seed {d.get('seed', '?')}{merged}): {len(ses)} sessions ({tr} train / {len(ses) - tr} val, per-dog split of dataset.toml), {len(d.get('dogs', []))} dogs, {len(d.get('humans', []))} humans"


def render(run: Path, manifest: dict) -> str:
    m = json.loads((run / "metrics.json").read_text())
    info = json.loads((run / "run.json").read_text()) if (run / "run.json").exists() else {}
    with open(run / "config.toml", "rb") as f:
        cfg = tomllib.load(f)
    tv = m.get("tokenizers_val", {})
    gv = m.get("gpt_val", {})
    g = cfg["gpt"]
    size = (
        sum((run / "model.pt").stat().st_size for _ in [0]) / 1e6
        if (run / "model.pt").exists()
        else 0.0
    )
    lines = [
        f"# {manifest['name']} — IPMG model bundle",
        "",
        f'Trained with `make train-{cfg["name"]}` (python-train, CPU). Format: docs/FORMATS.md, "Model bundle".',
        "",
        "## Data",
        "",
        f"- dataset: {_data_summary(info.get('data', ''))}; source `{cfg['data']['source']}`",
        f"- windows: {cfg['data']['window']} frames at 30 fps, stride {cfg['data']['stride']}: {m['train_windows']} train windows ({m['train_sessions']} sessions), {m['val_windows']} validation windows ({m['val_sessions']} sessions, non-overlapping)",
        "",
        "## Config",
        "",
        f"- `python-train/configs/{cfg['name']}.toml`, seed {cfg['seed']}, git `{info.get('git', 'unknown')}`, torch {info.get('torch', '?')}",
        f"- PetVAE: base {cfg['petvae']['base']}, mults {cfg['petvae']['mults']}, down {cfg['petvae']['down']}, codebook {cfg['petvae']['codebook']} x {cfg['petvae']['code_dim']}, {cfg['petvae']['epochs']} epochs, bone loss {cfg['petvae']['bone_loss']}, frame `{cfg['petvae'].get('frame', 'canonical')}`, size normalised {cfg['petvae'].get('size_norm', False)}",
        f"- body / hand / translation tokenizers: codebooks {cfg['body']['codebook']} / {cfg['hand']['codebook']} / {cfg['transl']['codebook']}, {cfg['body']['epochs']} / {cfg['hand']['epochs']} / {cfg['transl']['epochs']} epochs",
        f"- GPT: {g['layers']} layers, {g['heads']} heads, width {g['width']}, FFN {g['ffn']}, {g['epochs']} epochs, audio {'off' if cfg['ablation']['no_audio'] else cfg['audio']['features'] + ' cross-attention'} (audio dropout {cfg['audio']['dropout']})",
        f"- token layout `{cfg.get('layout', '375')}`: {manifest['tokens']['seq_len']} tokens per window ({manifest['tokens']['prefix_len']} human + BOS + {manifest['tokens']['seq_len'] - manifest['tokens']['prefix_len'] - 1} generated); tokenizer features version {manifest.get('features_version', 1)} (pelvis-relative body + root trajectory, wrist-relative hands)",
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
    ]:
        if k in tv:
            lines.append(f"| {label} | {tv[k]:.1f} |")
    for k, base, label in [
        (
            "body_local_mpjpe_mm",
            "body_local_mean_pose_mm",
            "body tokenizer MPJPE, pelvis-relative, joints 1..23 (mm)",
        ),
        (
            "body_mpjpe_mm",
            "body_mean_pose_mm",
            "body tokenizer MPJPE, world (canonical frame, pelvis from the integrated root) (mm)",
        ),
        ("body_root_mm", None, "body tokenizer pelvis trajectory error (mm)"),
        (
            "hand_local_mpjpe_mm",
            "hand_local_mean_pose_mm",
            "hand tokenizer MPJPE, wrist-relative, keypoints 1..20 (mm)",
        ),
        (
            "hand_mpjpe_mm",
            "hand_mean_pose_mm",
            "hand tokenizer MPJPE, world (wrist from the decoded body) (mm)",
        ),
    ]:
        if k in tv:
            ref = f" (mean pose: {tv[base]:.1f})" if base and base in tv else ""
            lines.append(f"| {label} | {tv[k]:.1f}{ref} |")
    for k, label in [
        ("val_ce_pet", "GPT cross-entropy, pet tokens (nats)"),
        ("val_ce_transl", "GPT cross-entropy, translation tokens"),
        ("val_acc_pet", "GPT next-token accuracy, pet"),
        ("val_acc_transl", "GPT next-token accuracy, translation"),
    ]:
        if k in gv:
            lines.append(f"| {label} | {gv[k]:.3f} |")
    rx = m.get("reaction", {})
    if "fidelity" in rx:
        c = rx["classifier"]
        lines += [
            "",
            "## Reaction to commands (validation sessions)",
            "",
            (
                f"**Fidelity {rx['fidelity']:.2f} ± {rx['fidelity_ci95']:.2f}** (1 = carries out the commands as often as the ground-truth dog beyond its base rate, 0 = no more than at random moments), "
                f"agreement of the dominant behaviour with the ground truth {rx['agreement']:.2f} ± {rx['agreement_ci95']:.2f}; {rx['events']} command events, {rx['seeds']} samples each, "
                f"{rx['control_moments']} control moments (`ipmg eval reaction`, behaviour classifier val frame accuracy {c.get('val_accuracy', float('nan')):.3f})."
            ),
            "",
            "| command | events | generated | generated at control | ground truth | ground truth at control |",
            "|---|---|---|---|---|---|",
        ]
        for w, cell in rx["per_word"].items():
            lines.append(
                f"| {w} | {cell['n']} | {cell.get('gen', float('nan')):.2f} | {cell.get('gen_control', float('nan')):.2f} | {cell['gt']:.2f} | {cell['gt_control']:.2f} |"
            )
        lines += ["", "| modality | events | fidelity |", "|---|---|---|"]
        for mod, cell in rx["per_modality"].items():
            lines.append(f"| {mod} | {cell['n']} | {cell.get('fidelity', float('nan')):.2f} |")
        ps = rx.get("posture_survival")
        if ps:
            lines += [
                "",
                f"Postures through the PetVAE: the behaviour classifier labels val ground truth at {ps['accuracy_gt']:.3f} frame accuracy and the same dogs reconstructed from their PetVAE codes at {ps['accuracy_petvae']:.3f} (ratio {ps['ratio']:.2f}).",
            ]
        fresh = run / "fresh" / "reaction.json"
        if fresh.exists():
            fr = json.loads(fresh.read_text())
            lines += [
                "",
                f"On a freshly generated synthetic set of another seed (`make train-{cfg['name']}`: `fresh/`, {fr['events']} events): **fidelity {fr['fidelity']:.2f} ± {fr['fidelity_ci95']:.2f}**, agreement {fr['agreement']:.2f} ± {fr['agreement_ci95']:.2f}.",
            ]
            fps = fr.get("posture_survival")
            if fps:
                lines[-1] += (
                    f" Postures through the PetVAE there: classifier accuracy {fps['accuracy_gt']:.3f} on ground truth, {fps['accuracy_petvae']:.3f} reconstructed (ratio {fps['ratio']:.2f})."
                )
    elif "skipped" in rx:
        lines += ["", f"Reaction to commands: not measured ({rx['skipped']})."]
    lines += [
        "",
        f"Training time: {m.get('seconds', 0):.0f} s on the CPU of the build machine (tokenizers {sum(m.get(f'{k}_seconds', 0) for k in ('petvae', 'body', 'hand', 'transl')):.0f} s, GPT {m.get('gpt_seconds', 0):.0f} s); model.pt {size:.1f} MB.",
        "",
        *([f"How this bundle was trained: {m['note']}.", ""] if m.get("note") else []),
        "`training.png`: training loss against step, one panel per stage (left to right: PetVAE,",
        "body, hand, translation, GPT), y from 0 to the stage's maximum, grid lines at quarters.",
        "",
        "Mean pose: the training windows' mean pose predicted for every validation frame, in the",
        "same frame as the row (the number a tokenizer has to beat to carry any motion).",
        "",
        f"Limits: a `{cfg['name']}` model on synthetic data, trained on a CPU; the GPT fits its training windows (train next-token accuracy {m.get('gpt_train', {}).get('acc_pet', 0.0):.2f} pet / {m.get('gpt_train', {}).get('acc_transl', 0.0):.2f} translation)",
        "and generalises weakly to the validation sessions (accuracy above). Use",
        "it for pipeline tests and demos, not as a reference for the paper's numbers (`ipmg tables`).",
        "",
    ]
    return "\n".join(lines)
