"""Prints a sha256 of the StableHLO of the training update of a few methods: a refactoring that
only moves code (renames modules, splits files, registers methods) must leave these digests equal.

    PYTHONPATH=$PWD JAX_PLATFORMS=cpu python tests/hlo_digest.py [rspt vist e2e rspt:kf ...]

Each update is lowered (``jax.jit(update, donate_argnums=0).lower(...)``, as ``jit_on_devices``
does on one device) on abstract inputs (``jax.eval_shape`` of ``init``): nothing is compiled nor
run. The text is taken without location info (``as_text(debug_info=False)``, and any ``loc(...)``
left is stripped), so file and module paths do not enter the digest; the program does. Config:
the ``--small`` preset at 4 envs x 8 steps; ``METHOD:KIND`` picks the predictor kind too.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402

from rspt_jax.rl.loop import make_train  # noqa: E402
from rspt_jax.runs.cli import small_config  # noqa: E402

METHODS = ("rspt", "vist", "e2e")
_LOC = re.compile(r"\s*loc\([^()]*(\([^()]*\)[^()]*)*\)")


def update_text(method: str, num_envs: int = 4, rollout_steps: int = 8) -> str:
    method, _, kind = method.partition(":")
    cfg = dataclasses.replace(small_config(), method=method, num_envs=num_envs, rollout_steps=rollout_steps,
                              predictor_batch=16)
    if kind:
        cfg = dataclasses.replace(cfg, predictor=dataclasses.replace(cfg.predictor, kind=kind))
    _, init, update = make_train(cfg)
    runner = jax.eval_shape(init, jax.random.PRNGKey(0))
    text = jax.jit(update, donate_argnums=0).lower(runner).as_text(debug_info=False)
    return _LOC.sub("", text)


def digest(method: str) -> str:
    return hashlib.sha256(update_text(method).encode()).hexdigest()


if __name__ == "__main__":
    for m in sys.argv[1:] or METHODS:
        print(f"{m:8s} {digest(m)}", flush=True)
