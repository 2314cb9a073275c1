"""Evaluation of generated dog motion (paper §6.2, Appendix F).

- :mod:`.metrics` — FID, diversity, R-precision, MPJPE, velocity error, 95 % CIs (NumPy);
- :mod:`.features` — kinetic features (FID_k / Div_k);
- :mod:`.nets` — the dog identity classifier (FID_s / Div_s) and the contrastive embedders
  (R-precision hand / body);
- :mod:`.evaluator` — trains those networks on real clips and scores generated sets
  (:func:`eval_clips`: windows -> clips);
- :func:`cli_main` — ``ipmg eval``.
"""

from __future__ import annotations

from .evaluator import METRICS, EvalClips, EvalConfig, EvalError, Evaluator, eval_clips, summarise
from .features import kinetic_features
from .metrics import diversity, frechet_distance, mean_ci95, mpjpe, r_precision, velocity_error

__all__ = [
    "METRICS",
    "EvalClips",
    "EvalConfig",
    "EvalError",
    "Evaluator",
    "cli_main",
    "diversity",
    "eval_clips",
    "frechet_distance",
    "kinetic_features",
    "mean_ci95",
    "mpjpe",
    "r_precision",
    "summarise",
    "velocity_error",
]


def cli_main(argv: list[str]) -> int:
    """``ipmg eval ...`` (see :mod:`.cli`)."""
    from .cli import main

    return main(argv)


def main(argv: list[str]) -> int:
    """Alias of :func:`cli_main` (the name ``ipmg.cli`` dispatches to)."""
    return cli_main(argv)
