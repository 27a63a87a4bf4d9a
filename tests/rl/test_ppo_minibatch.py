"""ppo_update gathers each minibatch by index; the reference below permutes a copy of the whole
batch first and splits it (the textbook PureJaxRL way). Same keys -> the same parameters."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.training.train_state import TrainState

from rspt_jax.rl import ppo


def _reference_update(state, batch, key, apply_fn, cfg):
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)
    n = flat.action.shape[0]

    def grad_step(state, mb):
        grads = jax.grad(lambda p: ppo.ppo_loss(apply_fn, p, mb, cfg)[0])(state.params)
        return state.apply_gradients(grads=grads), None

    def epoch(state, k):
        perm = jax.random.permutation(k, n)
        mbs = jax.tree_util.tree_map(
            lambda x: jnp.take(x, perm, axis=0).reshape((cfg.num_minibatches, -1) + x.shape[1:]), flat)
        return jax.lax.scan(grad_step, state, mbs)[0], None

    return jax.lax.scan(epoch, state, jax.random.split(key, cfg.num_epochs))[0]


def _random_batch(rng, t, n, a, obs):
    """A (t, n) Transition of random values with observations ``obs``."""
    return ppo.Transition(obs=obs, action=jnp.asarray(rng.integers(0, a, (t, n)), jnp.int32),
                          log_prob=jnp.asarray(rng.normal(size=(t, n)) - 1.5, jnp.float32),
                          value=jnp.asarray(rng.normal(size=(t, n)), jnp.float32),
                          advantage=jnp.asarray(rng.normal(size=(t, n)), jnp.float32),
                          returns=jnp.asarray(rng.normal(size=(t, n)), jnp.float32),
                          mask=jnp.asarray(rng.uniform(size=(t, n)) > 0.1, jnp.float32))


def test_index_gathered_minibatches_equal_a_permuted_copy():
    t, n, d, a = 8, 6, 3, 4
    rng = np.random.default_rng(0)
    obs = {"x": jnp.asarray(rng.normal(size=(t, n, d)), jnp.float32),
           "img": jnp.asarray(rng.integers(0, 2, (t, n, 5, 5, 1)), jnp.uint8)}
    batch = _random_batch(rng, t, n, a, obs)

    def apply_fn(params, o):
        h = jnp.concatenate([o["x"], o["img"].astype(jnp.float32).reshape(o["x"].shape[:-1] + (-1,))], -1)
        return h @ params["w"], (h @ params["v"])[..., 0]

    params = {"w": jnp.asarray(rng.normal(size=(d + 25, a)) * 0.1, jnp.float32),
              "v": jnp.asarray(rng.normal(size=(d + 25, 1)) * 0.1, jnp.float32)}
    cfg = ppo.PPOConfig(num_epochs=3, num_minibatches=4)
    state = TrainState.create(apply_fn=apply_fn, params=params, tx=ppo.make_optimizer(cfg))
    key = jax.random.PRNGKey(7)
    ours, _ = jax.jit(lambda s, b, k: ppo.ppo_update(s, b, k, apply_fn, cfg))(state, batch, key)
    ref = jax.jit(lambda s, b, k: _reference_update(s, b, k, apply_fn, cfg))(state, batch, key)
    assert optax.tree.norm(jax.tree_util.tree_map(lambda p, q: p - q, ours.params, params)) > 0
    for x, y in zip(jax.tree_util.tree_leaves(ours.params), jax.tree_util.tree_leaves(ref.params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _sharded_reference(state, batch, key, apply_fn, cfg, shards):
    """Blocks written out by hand: env ``s * N/S + j`` at step ``t`` is row ``t * N/S + j`` of
    block ``s``; a minibatch is the block rows its own permutation picks, as global flat indices
    ``t * N + s * N/S + j``, gathered from the plainly flattened batch."""
    t, n = batch.action.shape
    per = n // shards
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)
    rows = t * per
    mb = rows // cfg.num_minibatches

    def grad_step(state, idx):
        m = jax.tree_util.tree_map(lambda x: jnp.take(x, idx, axis=0), flat)
        grads = jax.grad(lambda p: ppo.ppo_loss(apply_fn, p, m, cfg)[0])(state.params)
        return state.apply_gradients(grads=grads), None

    def epoch(state, k):
        keys = jax.random.split(k, shards)
        glob = []
        for s in range(shards):
            r = jax.random.permutation(keys[s], rows)
            glob.append((r // per) * n + s * per + r % per)
        idx = jnp.stack([jnp.concatenate([g[i * mb:(i + 1) * mb] for g in glob]) for i in range(cfg.num_minibatches)])
        return jax.lax.scan(grad_step, state, idx)[0], None

    return jax.lax.scan(epoch, state, jax.random.split(key, cfg.num_epochs))[0]


def test_blocks_shuffled_apart_equal_their_written_out_minibatches():
    """ppo_update(shards=2): each block of N/2 envs shuffled on its own, a minibatch half from
    each (what train.py runs with the env axis over 2 devices) equals the hand-built minibatches."""
    t, n, d, a = 6, 8, 3, 4
    rng = np.random.default_rng(1)
    batch = _random_batch(rng, t, n, a, {"x": jnp.asarray(rng.normal(size=(t, n, d)), jnp.float32)})

    def apply_fn(params, o):
        return o["x"] @ params["w"], (o["x"] @ params["v"])[..., 0]

    params = {"w": jnp.asarray(rng.normal(size=(d, a)) * 0.1, jnp.float32),
              "v": jnp.asarray(rng.normal(size=(d, 1)) * 0.1, jnp.float32)}
    cfg = ppo.PPOConfig(num_epochs=2, num_minibatches=3)
    state = TrainState.create(apply_fn=apply_fn, params=params, tx=ppo.make_optimizer(cfg))
    key = jax.random.PRNGKey(3)
    ours, _ = jax.jit(lambda s, b, k: ppo.ppo_update(s, b, k, apply_fn, cfg, shards=2))(state, batch, key)
    ref = jax.jit(lambda s, b, k: _sharded_reference(s, b, k, apply_fn, cfg, 2))(state, batch, key)
    one, _ = jax.jit(lambda s, b, k: ppo.ppo_update(s, b, k, apply_fn, cfg))(state, batch, key)
    for x, y in zip(jax.tree_util.tree_leaves(ours.params), jax.tree_util.tree_leaves(ref.params)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-7)
    # not the single-block shuffle: the blocks really changed the minibatches
    assert not np.allclose(np.asarray(ours.params["w"]), np.asarray(one.params["w"]), atol=1e-6)
