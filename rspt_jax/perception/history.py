"""History of the target's relative positions (input of the trajectory predictor).

The last ``H`` control steps are kept oldest first (row ``H - 1`` is the latest), one row
per step whether or not the target was found, so the time axis stays regular: row ``k``
is step ``t - H + 1 + k``. A found step stores the estimate, a missed step stores zeros
with mask False (the predictor sees the gap; the last estimate is not repeated).

Positions are stored in the world frame, placed with the pose estimate of their own step,
and read out in the frame of the current pose estimate. This equals re-expressing a
tracker-frame buffer every step with the consecutive pose estimates (the SE(2) compositions
telescope) without accumulating rounding, and costs one transform per readout.
With H = 10 a shift register is as cheap as a ring buffer and needs no head index.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rspt_jax.perception.camera_model import ego_to_world, world_to_ego


@struct.dataclass
class HistoryState:
    """Target position history of one env.

    Attributes:
        pos_world: (H, 2) float32 world xy of the target estimates, metres, oldest first;
            zeros where the mask is False.
        mask: (H,) bool, the row holds an estimate.
    """

    pos_world: jax.Array
    mask: jax.Array


def init_history(length: int = 10) -> HistoryState:
    """Empty history of ``length`` rows (default H = 10, docs/design.md); also the reset."""
    return HistoryState(pos_world=jnp.zeros((length, 2), jnp.float32), mask=jnp.zeros(length, bool))


def push_history(hist: HistoryState, pos_ego: jax.Array, found: jax.Array, pose: jax.Array) -> HistoryState:
    """Append this step's estimate, dropping the oldest row.

    Args:
        hist: the history.
        pos_ego: (2,) target estimate in the ego frame of ``pose``.
        found: () bool, the estimate is valid.
        pose: (3,) tracker pose estimate (x, y, yaw) of this step.
    """
    row = jnp.where(found, ego_to_world(pose, pos_ego), 0.0).astype(jnp.float32)
    return HistoryState(
        pos_world=jnp.concatenate([hist.pos_world[1:], row[None]], axis=0),
        mask=jnp.concatenate([hist.mask[1:], jnp.asarray(found, bool)[None]]),
    )


def history_readout(hist: HistoryState, pose: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The history in the ego frame of ``pose`` (3,): ``(positions (H, 2), mask (H,))``, oldest
    first; masked rows are zeros."""
    rel = world_to_ego(pose, hist.pos_world)
    return jnp.where(hist.mask[:, None], rel, 0.0).astype(jnp.float32), hist.mask
