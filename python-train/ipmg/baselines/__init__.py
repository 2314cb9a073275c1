"""Baselines of §6.3 and the ablation configs of Tables 3, 4, 5 and 8.

- :class:`Seq2SeqBaseline` — encoder-decoder transformer, continuous chunk tokens, greedy;
- :class:`DiTBaseline` — diffusion transformer, adaLN-Zero, classifier-free guidance, DDIM;
- :mod:`.kmeans` — the pet tokenizer that replaces PetVAE in "IPMG (w/o PetVAE)";
- :mod:`.variants` — every table row as a model kind plus config overrides.
"""

from __future__ import annotations

from .common import BaselineError
from .dit import DiTBaseline
from .seq2seq import Seq2SeqBaseline

__all__ = ["BaselineError", "DiTBaseline", "Seq2SeqBaseline"]
