"""MDN-RNN and regression predictors: shapes, std bounds, masking, encoders."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.layers import MapEncoder, SeqEncoder
from rspt_jax.predict import (PredictionBatch, PredictorConfig, PredictorTrainState, make_optimizer, make_predictor,
                              make_update)



def _key(seed):
    """RBG keys: on CPU, XLA compiles threefry-based initialisers several times slower."""
    return jax.random.key(seed, impl="rbg")


SMALL = dict(map_channels=(8, 16), map_features=32, traj_hidden=32, decoder_hidden=32)
B = 5


@pytest.fixture(scope="module", params=["mdn", "regression"])
def model(request):
    cfg = PredictorConfig(kind=request.param, num_components=3, **SMALL)
    pred = make_predictor(cfg)
    return cfg, pred.init(_key(0)), jax.jit(pred.predict)


def _inputs(cfg, seed=0):
    rng = np.random.default_rng(seed)
    maps = rng.uniform(size=(B, 40, 40, 2)).astype(np.float32)
    hist = rng.normal(size=(B, cfg.history_len, 2)).astype(np.float32) * 3
    mask = np.ones((B, cfg.history_len), bool)
    mask[0] = False                      # all invalid
    mask[1, :-1] = False                 # only the current step
    mask[2, 0] = False                   # H-1 valid
    mask[3, [2, 5, 6]] = False           # holes in the middle
    mask[4, -2:] = False                 # target not seen for the last two steps
    return maps, hist, mask


def test_shapes_and_std_bounds(model):
    cfg, params, predict = model
    maps, hist, mask = _inputs(cfg)
    g = predict(params, maps, hist, mask)
    k = 1 if cfg.kind == "regression" else cfg.num_components
    assert g.logits.shape == (B, cfg.future_len, k)
    assert g.mean.shape == g.std.shape == (B, cfg.future_len, k, 2)
    for a in (g.logits, g.mean, g.std):
        assert np.all(np.isfinite(np.asarray(a)))
    std = np.asarray(g.std)
    assert np.all(std >= cfg.std_min) and np.all(std <= cfg.std_max)
    if cfg.kind == "regression":
        np.testing.assert_array_equal(std, cfg.regression_std)


def test_garbage_in_invalid_rows_is_ignored(model):
    cfg, params, predict = model
    maps, hist, mask = _inputs(cfg)
    g = predict(params, maps, hist, mask)
    garbage = np.where(mask[..., None], hist, np.float32(1e5))
    g2 = predict(params, maps, garbage, mask)
    for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(g2)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # a change in a valid row does change the prediction (the test can fail)
    moved = hist.copy()
    moved[2, 4] += 1.0
    g3 = predict(params, maps, moved, mask)
    assert not np.allclose(np.asarray(g.mean[2]), np.asarray(g3.mean[2]))
    np.testing.assert_array_equal(np.asarray(g.mean[1]), np.asarray(g3.mean[1]))
    # and the map matters
    g4 = predict(params, maps[::-1], hist, mask)
    assert not np.allclose(np.asarray(g.mean), np.asarray(g4.mean))


def test_encoders_handle_leading_dims_and_have_own_params():
    enc = MapEncoder(conv_features=(4, 8), features=16, centre_occupancy=True)
    x = np.random.default_rng(0).uniform(size=(2, 3, 40, 40, 2)).astype(np.float32)
    init, apply = jax.jit(enc.init), jax.jit(enc.apply)
    p1, p2 = init(_key(1), x), init(_key(2), x)
    y = apply(p1, x)
    assert y.shape == (2, 3, 16)
    np.testing.assert_allclose(np.asarray(apply(p1, x[1, 2])), np.asarray(y[1, 2]), atol=1e-5)
    assert not np.allclose(np.asarray(y), np.asarray(apply(p2, x)))

    tenc = SeqEncoder(features=8)
    tinit, tapply = jax.jit(tenc.init), jax.jit(tenc.apply)
    seq = np.random.default_rng(1).normal(size=(4, 10, 15)).astype(np.float32)
    pt = tinit(_key(0), seq)
    assert tapply(pt, seq).shape == (4, 8)
    mask = np.broadcast_to(np.arange(10) >= 3, (4, 10))
    ptm = tinit(_key(0), seq, mask)
    out = tapply(ptm, seq, mask)
    garbage = seq.copy()
    garbage[:, :3] = 99.0
    out2 = tapply(ptm, garbage, mask)
    np.testing.assert_array_equal(np.asarray(out), np.asarray(out2))


def test_config_rejects_unknown_kind():
    with pytest.raises(ValueError):
        PredictorConfig(kind="transformer")


def _straight_line_batch(key, cfg, b):
    """Constant-velocity targets: p(t + s) = p0 + v * s * dt; random holes in the history."""
    k_p, k_v, k_m = jax.random.split(key, 3)
    p0 = jax.random.uniform(k_p, (b, 1, 2), minval=-5.0, maxval=5.0)
    v = jax.random.uniform(k_v, (b, 1, 2), minval=-1.5, maxval=1.5)
    hs = (jnp.arange(cfg.history_len) - (cfg.history_len - 1))[None, :, None] * cfg.dt
    fs = jnp.arange(1, cfg.future_len + 1)[None, :, None] * cfg.dt
    hmask = jax.random.uniform(k_m, (b, cfg.history_len)) < 0.8
    hmask = hmask.at[:, -1].set(True)
    return PredictionBatch(map=jnp.zeros((b, 40, 40, 2)), history=p0 + v * hs,
                           history_mask=hmask, future=p0 + v * fs,
                           future_mask=jnp.ones((b, cfg.future_len), bool))


def _train(cfg, params, steps, batch_size):
    """Adam on fresh synthetic batches; each step's metrics are of unseen data (pre-update)."""
    update = make_update(cfg, make_predictor(cfg))
    opt = make_optimizer(cfg)

    @jax.jit
    def run(params, key):
        state = PredictorTrainState(params=params, opt_state=opt.init(params), step=jnp.int32(0))

        def body(state, k):
            return update(state, _straight_line_batch(k, cfg, batch_size))

        return jax.lax.scan(body, state, jax.random.split(key, steps))[1]

    return jax.tree.map(np.asarray, run(params, _key(42)))


@pytest.mark.optimized  # hundreds of Adam steps: runs for longer than it compiles
def test_training_on_straight_lines_reduces_nll_and_ade(model):
    cfg, params, _ = model
    cfg = dataclasses.replace(cfg, learning_rate=3e-3)
    metrics = _train(cfg, params, steps=160, batch_size=32)
    assert np.all(np.isfinite(metrics["nll"]))
    first = {k: v[:5].mean() for k, v in metrics.items()}
    last = {k: v[-10:].mean() for k, v in metrics.items()}
    assert last["nll"] < first["nll"] - 1.5
    if cfg.kind == "mdn":
        assert last["nll"] < 0.0
    assert first["ade"] > 0.5
    assert last["ade"] < 0.2
    assert last["fde"] < 0.4
