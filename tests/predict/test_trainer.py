"""Cutting prediction windows out of rollouts: frames and masks on a hand-made series."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.predict import cut_windows, to_tracker_frame

T, N, H, F = 6, 2, 3, 2
_cut = jax.jit(functools.partial(cut_windows, history_len=H, future_len=F))


def _series():
    s = np.arange(T, dtype=np.float32)
    target = np.zeros((T, N, 2), np.float32)
    target[:, 0] = np.stack([s, np.ones(T)], -1)       # env 0: (s, 1)
    target[:, 1] = np.stack([s, s], -1)                 # env 1: (s, s)
    pose = np.zeros((T, N, 3), np.float32)
    pose[3:, 0] = [10.0, 0.0, np.pi / 2]                # env 0: new episode from step 3
    pose[:, 1] = [1.0, 2.0, np.pi]
    done = np.zeros((T, N), bool)
    done[2, 0] = True                                   # step 2 is the last of env 0's episode
    maps = (10 * s[:, None] + np.arange(N)[None]).astype(np.float32)
    maps = np.broadcast_to(maps[:, :, None, None, None], (T, N, 40, 40, 2)).copy()
    return target, pose, done, maps


def test_masks_frames_and_order_exactly():
    target, pose, done, maps = _series()
    b = _cut(jnp.asarray(target), jnp.asarray(pose), jnp.asarray(maps), jnp.asarray(done))
    assert b.map.shape == (T * N, 40, 40, 2) and b.history.shape == (T * N, H, 2)
    assert b.future.shape == (T * N, F, 2)
    np.testing.assert_array_equal(np.asarray(b.map[:, 0, 0, 0]).reshape(T, N), maps[:, :, 0, 0, 0])
    t_, f_ = True, False
    hmask_env0 = [[f_, f_, t_], [f_, t_, t_], [t_, t_, t_], [f_, f_, t_], [f_, t_, t_], [t_, t_, t_]]
    fmask_env0 = [[t_, t_], [t_, f_], [f_, f_], [t_, t_], [t_, f_], [f_, f_]]
    hmask_env1 = [[f_, f_, t_], [f_, t_, t_]] + [[t_, t_, t_]] * 4
    fmask_env1 = [[t_, t_]] * 4 + [[t_, f_], [f_, f_]]
    hm = np.asarray(b.history_mask).reshape(T, N, H)
    fm = np.asarray(b.future_mask).reshape(T, N, F)
    np.testing.assert_array_equal(hm[:, 0], hmask_env0)
    np.testing.assert_array_equal(fm[:, 0], fmask_env0)
    np.testing.assert_array_equal(hm[:, 1], hmask_env1)
    np.testing.assert_array_equal(fm[:, 1], fmask_env1)
    hist = np.asarray(b.history).reshape(T, N, H, 2)
    fut = np.asarray(b.future).reshape(T, N, F, 2)
    # env 0, t = 4: tracker at (10, 0) facing world +y; targets (3,1), (4,1) | (5,1)
    np.testing.assert_allclose(hist[4, 0], [[0, 0], [1, 7], [1, 6]], atol=1e-5)
    np.testing.assert_allclose(fut[4, 0], [[1, 5], [0, 0]], atol=1e-5)
    # env 0, t = 1: identity pose; targets (0,1), (1,1) | (2,1), step 3 in the next episode
    np.testing.assert_allclose(hist[1, 0], [[0, 0], [0, 1], [1, 1]], atol=1e-6)
    np.testing.assert_allclose(fut[1, 0], [[2, 1], [0, 0]], atol=1e-6)
    # env 1, t = 3: tracker at (1, 2) facing world -x; targets (1,1),(2,2),(3,3) | (4,4),(5,5)
    np.testing.assert_allclose(hist[3, 1], [[0, 1], [-1, 0], [-2, -1]], atol=1e-5)
    np.testing.assert_allclose(fut[3, 1], [[-3, -2], [-4, -3]], atol=1e-5)


def test_observed_history_and_visibility():
    target, pose, done, maps = _series()
    observed = target + np.array([0.0, 0.5], np.float32)
    seen = np.ones((T, N), bool)
    seen[4, 1] = False
    b = _cut(jnp.asarray(target), jnp.asarray(pose), jnp.asarray(maps), jnp.asarray(done),
             history_world=jnp.asarray(observed), history_valid=jnp.asarray(seen))
    hm = np.asarray(b.history_mask).reshape(T, N, H)
    np.testing.assert_array_equal(hm[4, 1], [True, True, False])
    np.testing.assert_array_equal(hm[5, 1], [True, False, True])
    hist = np.asarray(b.history).reshape(T, N, H, 2)
    fut = np.asarray(b.future).reshape(T, N, F, 2)
    # env 1 faces world -x: a +0.5 world-y offset is -0.5 along ego y
    np.testing.assert_allclose(hist[3, 1], [[0, 0.5], [-1, -0.5], [-2, -1.5]], atol=1e-5)
    np.testing.assert_allclose(fut[3, 1], [[-3, -2], [-4, -3]], atol=1e-5)
    np.testing.assert_array_equal(hist[4, 1, 2], [0, 0])


def test_to_tracker_frame_round_trip():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(7, 2)).astype(np.float32) * 5
    pose = np.concatenate([rng.normal(size=(7, 2)), rng.uniform(-np.pi, np.pi, (7, 1))], -1)
    rel = np.asarray(to_tracker_frame(jnp.asarray(pts), jnp.asarray(pose, jnp.float32)))
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    back = pose[:, :2] + np.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], -1)
    np.testing.assert_allclose(back, pts, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=-1), np.linalg.norm(pts - pose[:, :2], axis=-1),
                               rtol=1e-5)


def test_sample_windows_draws_each_block_from_its_own_envs():
    """shards=1 is cut_windows + one draw without replacement; shards=2 fills each half of the
    batch with distinct windows of its own half of the envs (the map of window (t, n) holds
    1000 n + t, so a window tells where it was cut)."""
    from rspt_jax.predict.trainer import cut_windows, sample_windows

    t, n, size = 6, 8, 12
    rng = np.random.default_rng(0)
    tw = jnp.asarray(rng.normal(size=(t, n, 2)), jnp.float32)
    tp = jnp.asarray(rng.normal(size=(t, n, 3)), jnp.float32)
    code = 1000.0 * np.arange(n)[None, :] + np.arange(t)[:, None]
    maps = jnp.asarray(np.broadcast_to(code[:, :, None, None, None], (t, n, 2, 2, 1)), jnp.float32)
    done = jnp.asarray(rng.uniform(size=(t, n)) < 0.2)
    key = jax.random.PRNGKey(4)
    one = sample_windows(key, size, tw, tp, maps, done, 3, 2)
    all_w = cut_windows(tw, tp, maps, done, 3, 2)
    idx = jax.random.choice(key, t * n, (size,), replace=False)
    for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(all_w)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[np.asarray(idx)])
    two = sample_windows(key, size, tw, tp, maps, done, 3, 2, shards=2)
    cut = np.asarray(two.map[:, 0, 0, 0])
    env, step = cut // 1000, cut % 1000
    assert np.all(env[: size // 2] < n // 2) and np.all(env[size // 2:] >= n // 2)
    assert len(set(cut[: size // 2])) == size // 2 and len(set(cut[size // 2:])) == size // 2
    # each window is the one cut_windows makes at its (t, n)
    for i in range(size):
        j = int(step[i]) * n + int(env[i])
        for a, b in zip(jax.tree_util.tree_leaves(two), jax.tree_util.tree_leaves(all_w)):
            np.testing.assert_array_equal(np.asarray(a)[i], np.asarray(b)[j])
    with pytest.raises(ValueError, match="split into 2 blocks"):
        sample_windows(key, size + 1, tw, tp, maps, done, 3, 2, shards=2)
