"""Guards of the training loop: non-finite parameters or metrics, and out-of-memory errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.rl.loop import RunnerState


@jax.jit
def params_finite(runner: RunnerState) -> jax.Array:
    """() bool: every parameter of tracker, target and predictor is finite (one all-reduce)."""
    leaves = jax.tree_util.tree_leaves((runner.tracker.params, runner.target.params, runner.predictor.params))
    ok = jnp.bool_(True)
    for x in leaves:
        if jnp.issubdtype(x.dtype, jnp.inexact):
            ok = ok & jnp.all(jnp.isfinite(x))
    return ok


def nonfinite_metrics(metrics: dict) -> list[str]:
    """Names of metrics (host values) that are NaN or inf."""
    return sorted(k for k, v in metrics.items() if not np.all(np.isfinite(np.asarray(v))))


def is_oom(err: BaseException) -> bool:
    """True for an XLA out-of-memory error."""
    return "RESOURCE_EXHAUSTED" in str(err) or "Out of memory" in str(err)
