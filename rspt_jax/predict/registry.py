"""The trajectory predictors, by kind (``PredictorConfig.kind``): each one declares what it reads and
whether it learns.

A :class:`PredictorSpec` names the function that builds the predictor from its config and says
whether it has parameters trained by NLL (``trainable``: the training program's predictor step runs
for it) and whether it reads the grid map (``reads_map``: depth noise reaches a policy through its
prediction). The training program, evaluation, the benchmark and the prediction experiment read
these entries, never a kind's name. Adding a predictor is one :func:`register` call in
``rspt_jax/predict/__init__.py`` (README, "Extending").

This module imports nothing of the package (``PredictorConfig`` checks its ``kind`` here).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable


@dataclasses.dataclass(frozen=True)
class PredictorSpec:
    """One predictor kind.

    Attributes:
      kind: the ``--predictor.kind`` value.
      label: its name in tables and figures.
      make: ``make(PredictorConfig) -> Predictor`` (``rspt_jax.predict.mdn.Predictor``).
      trainable: has parameters learnt by NLL (else ``init`` gives ``{}`` and nothing is trained).
      reads_map: reads the grid map (besides the target's history).
    """

    kind: str
    label: str
    make: Callable[[Any], Any]
    trainable: bool = True
    reads_map: bool = True


#: the registered predictors, by kind
PREDICTORS: dict[str, PredictorSpec] = {}


def register(spec: PredictorSpec) -> PredictorSpec:
    """Adds (or replaces) the predictor ``spec.kind``; returns ``spec``."""
    PREDICTORS[spec.kind] = spec
    return spec


def get(kind: str) -> PredictorSpec:
    """The predictor ``kind``; ValueError naming the registered ones otherwise."""
    if kind not in PREDICTORS:
        raise ValueError(f"kind must be one of {tuple(PREDICTORS)}, got {kind!r}")
    return PREDICTORS[kind]
