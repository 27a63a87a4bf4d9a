import math

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.perception import history as hi

_push = jax.jit(hi.push_history)
_read = jax.jit(hi.history_readout)


def _to_ego(pose, p):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = np.asarray(p, np.float64) - np.asarray(pose[:2], np.float64)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def _to_world(pose, p):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.stack([c * p[..., 0] - s * p[..., 1] + pose[0], s * p[..., 0] + c * p[..., 1] + pose[1]], -1)


def test_readout_follows_the_tracker_oldest_first():
    h = hi.init_history(4)
    target_world = np.array([[1.0, 2.0], [1.5, 2.0], [2.0, 2.5], [2.5, 3.0], [3.0, 3.0]])
    poses = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.1], [0.4, 0.1, 0.3], [0.5, 0.3, 0.6], [0.6, 0.5, 1.0]])
    found = [True, True, False, True, True]
    for p_w, pose, f in zip(target_world, poses, found):
        h = _push(h, jnp.asarray(_to_ego(pose, p_w), jnp.float32), jnp.bool_(f), jnp.asarray(pose, jnp.float32))
    pos, mask = _read(h, jnp.asarray(poses[-1]))
    np.testing.assert_array_equal(np.asarray(mask), [True, False, True, True])
    expect = _to_ego(poses[-1], target_world[1:])
    expect[1] = 0.0
    np.testing.assert_allclose(np.asarray(pos), expect, atol=1e-5)
    # the last row is this step's relative position
    np.testing.assert_allclose(np.asarray(pos[-1]), _to_ego(poses[-1], target_world[-1]), atol=1e-5)


def test_matches_per_step_reexpression_and_reset():
    rng = np.random.default_rng(0)
    h = hi.init_history(10)
    ego_buf = []
    pose_prev = None
    for t in range(14):
        pose = np.array([0.1 * t, -0.05 * t, 0.2 * math.sin(t)])
        if pose_prev is not None:
            ego_buf = [_to_ego(pose, _to_world(pose_prev, p)) for p in ego_buf]
        rel = rng.uniform(-3, 3, 2)
        h = _push(h, jnp.asarray(rel, jnp.float32), jnp.bool_(True), jnp.asarray(pose, jnp.float32))
        ego_buf = (ego_buf + [rel])[-10:]
        pose_prev = pose
    pos, mask = _read(h, jnp.asarray(pose_prev, jnp.float32))
    assert bool(mask.all())
    np.testing.assert_allclose(np.asarray(pos), np.stack(ego_buf), atol=1e-4)
    fresh = hi.init_history(10)
    assert not bool(fresh.mask.any()) and fresh.pos_world.shape == (10, 2)
    assert float(jnp.abs(fresh.pos_world).sum()) == 0.0


def test_vmapped_envs():
    batch = jax.tree.map(lambda x: jnp.stack([x] * 3), hi.init_history(5))
    push = jax.jit(jax.vmap(hi.push_history))
    rel = jnp.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    poses = jnp.array([[0.0, 0.0, 0.0], [1.0, 1.0, math.pi / 2], [0.0, 0.0, math.pi]])
    batch = push(batch, rel, jnp.array([True, False, True]), poses)
    np.testing.assert_allclose(np.asarray(batch.pos_world[:, -1]), [[1, 0], [0, 0], [-3, 0]], atol=1e-6)
    np.testing.assert_array_equal(np.asarray(batch.mask[:, -1]), [True, False, True])
