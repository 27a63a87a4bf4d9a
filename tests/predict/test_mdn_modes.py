"""The MDN-RNN represents a two-mode future and reads the map to pick the mode.

One synthetic task: a target walks along ego +x, then veers left or right by 1.5 m over the
10 predicted steps. With a wall along one side of the map it always veers to the other side;
with an empty map it veers either way (50/50). A model that ignores the map, or that has a single
mode, cannot fit both; the reference is the data-generating rule itself.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.predict import (
    PredictionBatch,
    PredictorConfig,
    PredictorTrainState,
    make_optimizer,
    make_predictor,
    make_update,
)

CFG = PredictorConfig(kind="mdn", num_components=3, map_channels=(8, 16), map_features=32, traj_hidden=32,
                      decoder_hidden=32, learning_rate=5e-3)
VEER = 0.15  # m of lateral offset per future step (1.5 m at step 10)


def _maps(side):
    """(b, 40, 40, 2) maps: side +1 = a wall on the left (ego y > 2 m, j >= 24), -1 on the right, 0 none."""
    j = jnp.arange(40)
    wall = jnp.broadcast_to((j >= 24)[None, :], (40, 40)).astype(jnp.float32)
    occ = jnp.where(side[:, None, None] > 0, wall, jnp.where(side[:, None, None] < 0, wall[:, ::-1], 0.0))
    return jnp.stack([occ, jnp.ones_like(occ)], -1)


def _batch(key, b):
    k_side, k_dir = jax.random.split(key)
    side = jax.random.randint(k_side, (b,), -1, 2)  # -1, 0, +1 equally often
    coin = jnp.where(jax.random.uniform(k_dir, (b,)) < 0.5, 1.0, -1.0)
    veer = jnp.where(side == 0, coin, -side.astype(jnp.float32))  # away from the wall, else either way
    hs = (jnp.arange(CFG.history_len) - (CFG.history_len - 1)) * CFG.dt
    fs = jnp.arange(1, CFG.future_len + 1)
    hist = jnp.broadcast_to(jnp.stack([hs, jnp.zeros_like(hs)], -1), (b, CFG.history_len, 2))
    fut = jnp.stack([jnp.broadcast_to(fs * CFG.dt, (b, CFG.future_len)), veer[:, None] * VEER * fs], -1)
    return PredictionBatch(map=_maps(side), history=hist, history_mask=jnp.ones((b, CFG.history_len), bool),
                           future=fut, future_mask=jnp.ones((b, CFG.future_len), bool))


@pytest.mark.optimized  # hundreds of Adam steps: runs for longer than it compiles
def test_mdn_fits_two_modes_and_uses_the_map():
    pred = make_predictor(CFG)
    update = make_update(CFG, pred)
    opt = make_optimizer(CFG)

    @jax.jit
    def fit(key):
        params = pred.init(jax.random.key(0, impl="rbg"))
        state = PredictorTrainState(params=params, opt_state=opt.init(params), step=jnp.int32(0))
        state, _ = jax.lax.scan(lambda s, k: update(s, _batch(k, 64)), state, jax.random.split(key, 600))
        hist = _batch(key, 3)
        return pred.predict(state.params, _maps(jnp.array([0, 1, -1])), hist.history, hist.history_mask)

    gmm = jax.tree.map(np.asarray, fit(jax.random.key(1, impl="rbg")))
    w, y = np.asarray(jax.nn.softmax(gmm.logits[:, -1], -1)), gmm.mean[:, -1, :, 1]  # last step: (3, K)
    target = VEER * CFG.future_len
    # empty map: two modes at +-1.5 m, about half the mass each
    assert w[0][y[0] > target / 2].sum() > 0.3 and w[0][y[0] < -target / 2].sum() > 0.3, (w[0], y[0])
    assert w[0][np.abs(np.abs(y[0]) - target) < 0.3].sum() > 0.9, (w[0], y[0])
    # a wall on the left: veers right, most mass there (the empty map gives about half; and the mirror image)
    assert w[1][y[1] < -target / 2].sum() > 0.75, (w[1], y[1])
    assert w[2][y[2] > target / 2].sum() > 0.75, (w[2], y[2])
