"""Every row of Tables 3, 4, 5 and 8 as a model kind plus overrides of the IPMG config.

The ablations are configs of part A's model (``ipmg.config`` keys), applied over the
resolved ``small`` / ``paper`` config:

============================  =========  ==================================================
row                           kind       what changes
============================  =========  ==================================================
Seq2Seq-Transformer           seq2seq    :mod:`ipmg.baselines.seq2seq`
Diffusion-Transformer (DiT)   dit        :mod:`ipmg.baselines.dit`
IPMG (w/o PetVAE)             kmeans     pet tokens from :mod:`ipmg.baselines.kmeans`; GPT retrained
IPMG (full)                   ipmg       the config as is (``ipmg train``)
IPMG body only                ipmg_gpt   ``ablation.body_only = true`` (GPT retrained)
IPMG hand only                ipmg_gpt   ``ablation.hand_only = true`` (GPT retrained)
IPMG (w/o audio)              ipmg_gpt   ``ablation.no_audio = true`` (GPT retrained)
PetVAE (w/o bone)             petvae     ``petvae.bone_loss = false`` (PetVAE retrained)
============================  =========  ==================================================

GPT ablations reuse the full run's four tokenizers, so a row differs from the full model in
exactly the one thing it ablates.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Variant:
    key: str
    label: str
    kind: str  # seq2seq | dit | kmeans | ipmg | ipmg_gpt | petvae
    overrides: dict[str, Any] = field(default_factory=dict)


VARIANTS: dict[str, Variant] = {
    v.key: v
    for v in (
        Variant("seq2seq", "seq2seq-Transf.", "seq2seq"),
        Variant("dit", "Diffusion-Transf.", "dit"),
        Variant("ipmg_no_petvae", "IPMG (w/o PetVAE)", "kmeans"),
        Variant("ipmg", "IPMG (Ours)", "ipmg"),
        Variant("ipmg_body_only", "Body", "ipmg_gpt", {"ablation": {"body_only": True}}),
        Variant("ipmg_hand_only", "Hand", "ipmg_gpt", {"ablation": {"hand_only": True}}),
        Variant("ipmg_no_audio", "IPMG (w/o Audio)", "ipmg_gpt", {"ablation": {"no_audio": True}}),
        Variant("petvae_no_bone", "PetVAE (w/o bone)", "petvae", {"petvae": {"bone_loss": False}}),
    )
}

#: rows of each paper table (keys of VARIANTS; "petvae" = the full run's PetVAE)
TABLES: dict[str, list[str]] = {
    "3": ["seq2seq", "dit", "ipmg_no_petvae", "ipmg"],
    "4": ["ipmg_body_only", "ipmg_hand_only", "ipmg"],
    "5": ["petvae_no_bone", "petvae"],
    "8": ["ipmg_no_audio", "ipmg"],
    # command following (ipmg.evaluation.reaction): every generating row
    "R": [
        "seq2seq",
        "dit",
        "ipmg_no_petvae",
        "ipmg",
        "ipmg_body_only",
        "ipmg_hand_only",
        "ipmg_no_audio",
    ],
}


def apply_overrides(cfg: dict, over: dict) -> dict:
    """Deep-merge ``over`` into a copy of the resolved IPMG config; unknown keys are errors."""
    out = copy.deepcopy(cfg)
    for k, v in over.items():
        if k not in out:
            raise KeyError(f"unknown IPMG config key `{k}` in a variant override")
        out[k] = apply_overrides(out[k], v) if isinstance(v, dict) else v
    return out
