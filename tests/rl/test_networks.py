"""Tracker/target network tests: shapes, ablation switches, parameter counts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.rl.networks import (
    TargetNet,
    TargetNetConfig,
    TargetObs,
    TrackerNet,
    TrackerNetConfig,
    TrackerObs,
    flatten_prediction,
    param_count,
)

F, K, A = 10, 5, 7
ABLATIONS = {"VisT": (False, False), "VisT+RS": (True, False), "VisT+PT": (False, True),
             "RSPT": (True, True)}


def _tracker_obs(seed, lead):
    rng = np.random.default_rng(seed)
    f32 = np.float32
    return TrackerObs(vis=jnp.asarray(rng.normal(size=lead + (5,)), f32),
                      local_map=jnp.asarray(rng.uniform(size=lead + (40, 40, 2)), f32),
                      pred=jnp.asarray(rng.normal(size=lead + (F, 5 * K)), f32))


def _expected_tracker_params(use_map, use_pred):
    """Hand count for the default architecture."""
    conv = (3 * 3 * 2 * 16 + 16) + (3 * 3 * 16 * 32 + 32) + (3 * 3 * 32 * 32 + 32)
    map_enc = conv + 5 * 5 * 32 * 128 + 128  # 40 -> 20 -> 10 -> 5 cells
    lstm = 4 * (5 * K * 64 + 64 * 64 + 64)
    d_in = 5 + 128 * use_map + 64 * use_pred
    head = (d_in * 256 + 256) + (256 * 256 + 256) + (256 * A + A) + (256 + 1)
    return head + map_enc * use_map + lstm * use_pred


def _random_params(net, obs, seed):
    """Random parameters of ``net``'s structure (scaled by 1/sqrt(fan-in)), drawn with numpy:
    compiling flax's per-parameter initialisers costs seconds on CPU. The real ``init`` is
    exercised in ``test_tracker_init_and_lead_dims``."""
    shapes = jax.eval_shape(net.init, jax.random.PRNGKey(0), obs)
    leaves, treedef = jax.tree_util.tree_flatten(shapes)
    sizes = [int(np.prod(s.shape)) for s in leaves]
    flat = np.random.default_rng(seed).normal(size=sum(sizes)).astype(np.float32)
    chunks = np.split(flat, np.cumsum(sizes)[:-1])
    return treedef.unflatten([
        jnp.asarray(c.reshape(s.shape) / np.sqrt(np.prod(s.shape[:-1]) or 10.0))
        for c, s in zip(chunks, leaves)])


@pytest.fixture(scope="module")
def tracker_variants():
    obs = _tracker_obs(0, (2,))
    out = {}
    for name, (use_map, use_pred) in ABLATIONS.items():
        net = TrackerNet(TrackerNetConfig(use_map=use_map, use_pred=use_pred))
        out[name] = (net, _random_params(net, obs, 1))
    return out


@pytest.mark.parametrize("name", list(ABLATIONS))
def test_tracker_shapes_and_param_count(name):
    net = TrackerNet(TrackerNetConfig(*ABLATIONS[name]))
    key = jax.random.PRNGKey(1)
    for lead in [(), (4,), (2, 3)]:
        obs = _tracker_obs(2, lead)
        variables = jax.eval_shape(net.init, key, obs)
        logits, value = jax.eval_shape(net.apply, variables, obs)
        assert logits.shape == lead + (A,) and value.shape == lead
    n = param_count(variables)
    print(f"TrackerNet {name}: {n} params")
    assert n == _expected_tracker_params(*ABLATIONS[name])


def test_tracker_init_and_lead_dims():
    """Real (orthogonal) init; unbatched, batched and doubly batched inputs agree."""
    net = TrackerNet(TrackerNetConfig())
    obs = _tracker_obs(2, (2, 3))
    variables = jax.jit(net.init)(jax.random.PRNGKey(1), obs)

    @jax.jit
    def all_leads(v, o):
        single = net.apply(v, jax.tree_util.tree_map(lambda x: x[1, 2], o))
        return net.apply(v, o), single

    (logits, value), (l1, v1) = all_leads(variables, obs)
    assert logits.shape == (2, 3, A) and value.shape == (2, 3) and l1.shape == (A,)
    assert np.all(np.isfinite(logits)) and np.all(np.isfinite(value))
    np.testing.assert_allclose(l1, logits[1, 2], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v1, value[1, 2], rtol=1e-5, atol=1e-6)
    # Policy head initialised small (orthogonal 0.01): near-uniform initial policy.
    assert np.abs(np.asarray(logits)).max() < 0.5


@pytest.mark.parametrize("name", list(ABLATIONS))
def test_tracker_ablation_switches_remove_inputs(tracker_variants, name):
    net, variables = tracker_variants[name]
    use_map, use_pred = ABLATIONS[name]
    obs = _tracker_obs(3, (2,))

    def f(o):
        logits, value = net.apply(variables, o)
        return jnp.sum(logits * jnp.arange(A)) + jnp.sum(value), logits

    g, logits = jax.jit(jax.grad(f, has_aux=True))(obs)
    assert np.abs(g.vis).sum() > 0
    assert (np.abs(g.local_map).sum() > 0) == use_map
    assert (np.abs(g.pred).sum() > 0) == use_pred
    if not use_map:
        np.testing.assert_array_equal(g.local_map, 0.0)
    if not use_pred:
        np.testing.assert_array_equal(g.pred, 0.0)
    # Switched-off inputs may be absent altogether.
    stripped = obs.replace(local_map=obs.local_map if use_map else None,
                           pred=obs.pred if use_pred else None)
    np.testing.assert_allclose(jax.jit(net.apply)(variables, stripped)[0], logits,
                               rtol=1e-5, atol=1e-6)


def test_tracker_vmap_matches_batch(tracker_variants):
    net, variables = tracker_variants["RSPT"]
    obs = _tracker_obs(4, (2,))
    lb, vb = jax.jit(net.apply)(variables, obs)
    lv, vv = jax.jit(jax.vmap(lambda o: net.apply(variables, o)))(obs)
    np.testing.assert_allclose(lb, lv, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(vb, vv, rtol=1e-5, atol=1e-6)


def test_tracker_c_inv_is_scaled(tracker_variants):
    """C_inv enters divided by c_inv_scale: scaling it by 2 equals halving the scale."""
    net, variables = tracker_variants["VisT"]
    obs = _tracker_obs(5, (3,))
    obs = obs.replace(vis=obs.vis.at[:, 4].set(jnp.array([0.0, 20.0, 50.0])))
    half = TrackerNet(TrackerNetConfig(use_map=False, use_pred=False, c_inv_scale=25.0))
    doubled = obs.replace(vis=obs.vis.at[:, 4].multiply(2.0))
    np.testing.assert_allclose(jax.jit(net.apply)(variables, doubled)[0],
                               jax.jit(half.apply)(variables, obs)[0], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("channels", [1, 2])
def test_target_net_shapes_and_param_count(channels):
    net = TargetNet(TargetNetConfig())
    obs = TargetObs(rel_pose=jnp.zeros((2, 3, 10)), local_map=jnp.zeros((2, 3, 40, 40, channels)))
    variables = jax.eval_shape(net.init, jax.random.PRNGKey(7), obs)
    logits, value = jax.eval_shape(net.apply, variables, obs)
    assert logits.shape == (2, 3, A) and value.shape == (2, 3)
    n = param_count(variables)
    print(f"TargetNet (C={channels}): {n} params")
    conv = (3 * 3 * channels * 16 + 16) + (3 * 3 * 16 * 32 + 32) + (3 * 3 * 32 * 32 + 32)
    head = ((10 + 128) * 256 + 256) + (256 * 256 + 256) + (256 * A + A) + 257
    assert n == conv + 800 * 128 + 128 + head


@pytest.mark.parametrize("use_map", [True, False])
def test_target_net_gradients(use_map):
    net = TargetNet(TargetNetConfig(use_map=use_map))
    rng = np.random.default_rng(6)
    obs = TargetObs(rel_pose=jnp.asarray(rng.normal(size=(3, 10)), jnp.float32),
                    local_map=jnp.asarray(rng.uniform(size=(3, 40, 40, 1)), jnp.float32))
    variables = _random_params(net, obs, 7)

    def f(o):
        logits, value = net.apply(variables, o)
        return jnp.sum(logits[..., 0]) + jnp.sum(value), (logits, value)

    g, (logits, value) = jax.jit(jax.grad(f, has_aux=True))(obs)
    assert logits.shape == (3, A) and value.shape == (3,)
    assert np.all(np.isfinite(logits)) and np.abs(g.rel_pose).sum() > 0
    if use_map:
        assert np.abs(g.local_map).sum() > 0
    else:
        np.testing.assert_array_equal(g.local_map, 0.0)


def test_flatten_prediction_layout():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(2, F, K)).astype(np.float32)
    mean = rng.normal(size=(2, F, K, 2)).astype(np.float32)
    std = rng.uniform(0.1, 1.0, size=(2, F, K, 2)).astype(np.float32)
    flat = np.asarray(flatten_prediction(logits, mean, std))
    assert flat.shape == (2, F, 5 * K)
    w = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    np.testing.assert_allclose(flat[..., :K], w, rtol=1e-5)
    np.testing.assert_array_equal(flat[1, 3, K:K + 2], mean[1, 3, 0])
    np.testing.assert_array_equal(flat[1, 3, K + 2:K + 4], mean[1, 3, 1])
    np.testing.assert_array_equal(flat[0, 9, 3 * K:3 * K + 2], std[0, 9, 0])
