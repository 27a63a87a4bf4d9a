"""The grid map's windowed update with lazily cleared episodes (perception/gridmap.py) against
the dense update it replaced (kept here as the reference: every world cell visited every frame,
a reset zero-fills the grid, ``n_obs`` counts the frames that touched a cell). Same frames,
poses, exclusion masks and resets: the readouts must be bit-identical, and so must the
log-odds and the observed set of every cell."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.perception import camera_model as cm
from rspt_jax.perception import gridmap as gm

K = cm.intrinsics(64, 64, 90.0)


def _dense_update(logodds, n_obs, depth, pose, k, cfg, exclude):
    """The dense update the windowed one replaced (every cell of the grid, each frame), on
    (logodds, n_obs)."""
    h, w = depth.shape
    size = cfg.world_cells * cfg.world_cells
    rays = cm.pixel_rays(k, h, w)
    xn, yn = rays[..., 0], rays[..., 1]
    horiz = jnp.sqrt(1.0 + xn * xn)
    pts = cm.backproject(k, depth, cfg.mount_height)
    valid = depth > 0
    hdist = depth * horiz
    in_band = valid & (pts[..., 2] >= cfg.z_min) & (pts[..., 2] <= cfg.z_max) & (hdist <= cfg.max_range)
    hit_idx, _ = gm.world_cell_index(cm.ego_to_world(pose, pts[..., :2]), cfg)
    slope = -yn / horiz
    exit_up = (cfg.z_max - cfg.mount_height) / jnp.where(slope > 0, slope, 1.0)
    exit_down = (cfg.z_min - cfg.mount_height) / jnp.where(slope < 0, slope, -1.0)
    band_exit = jnp.where(slope > 0, exit_up, jnp.where(slope < 0, exit_down, jnp.inf))
    no_hit_len = cfg.max_range * horiz / jnp.sqrt(1.0 + xn * xn + yn * yn)
    extent = jnp.minimum(jnp.minimum(jnp.where(valid, hdist, no_hit_len), band_exit), cfg.max_range)
    free_len = jnp.minimum(jnp.min(jnp.where(in_band, hdist, jnp.inf), axis=0), jnp.max(extent, axis=0))
    s = cfg.free_step_m * jnp.arange(int(math.ceil(cfg.max_range / cfg.free_step_m)), dtype=jnp.float32)
    dir_col = jnp.stack([jnp.ones_like(xn[0]), -xn[0]], -1) / horiz[0][:, None]
    free_idx, _ = gm.world_cell_index(cm.ego_to_world(pose, s[None, :, None] * dir_col[:, None, :]), cfg)
    hit, seen_free = gm.frame_evidence_counts(hit_idx, in_band, exclude, free_idx, s[None, :] < free_len[:, None],
                                              size, cfg.min_hits)
    delta = jnp.where(hit, cfg.l_hit, jnp.where(seen_free, cfg.l_miss, 0.0)).astype(jnp.float32)
    touched = (hit | seen_free).astype(jnp.uint8)
    logodds = jnp.clip(logodds + delta.reshape(logodds.shape), cfg.l_min, cfg.l_max)
    n_obs = n_obs + jnp.where(n_obs < 255, touched.reshape(n_obs.shape), 0).astype(jnp.uint8)
    return logodds, n_obs


def _dense_read(logodds, n_obs, pose, cfg):
    """The previous ``gridmap.local_map`` on (logodds, n_obs)."""
    n, m = cfg.local_cells, cfg.readout_subsamples
    offsets = cfg.local_cell_m * ((jnp.arange(m, dtype=jnp.float32) + 0.5) / m - 0.5)
    axis = (gm.local_cell_centres(cfg)[:, None] + offsets[None, :]).ravel()
    ex, ey = jnp.meshgrid(axis, axis, indexing="ij")
    idx, inside = gm.world_cell_index(cm.ego_to_world(pose, jnp.stack([ex, ey], -1)), cfg)
    safe = jnp.where(inside, idx, 0)
    obs = inside & (n_obs.ravel()[safe] > 0)
    lo = jnp.where(obs, logodds.ravel()[safe], -jnp.inf).reshape(n, m, n, m)
    cell_obs = jnp.any(obs.reshape(n, m, n, m), axis=(1, 3))
    cell_lo = jnp.max(lo, axis=(1, 3))
    prob = jnp.where(cell_obs, jax.nn.sigmoid(jnp.where(cell_obs, cell_lo, 0.0)), 0.5)
    return jnp.stack([prob, cell_obs.astype(jnp.float32)], -1)


def _run(cfg, depths, poses, excludes, resets):
    """Both implementations over T frames of E envs; ``resets`` (T, E): the env's memory is reset
    before the frame (dense: zero-filled; windowed: ``reset_map``)."""
    def dense(carry, xs):
        lo, nobs = carry
        d, p, ex, r = xs
        lo, nobs = jnp.where(r, 0.0, lo), jnp.where(r, jnp.uint8(0), nobs)
        lo, nobs = _dense_update(lo, nobs, d, p, K, cfg, ex)
        return (lo, nobs), (_dense_read(lo, nobs, p, cfg), lo, nobs > 0)

    def windowed(state, xs):
        d, p, ex, r = xs
        state = jax.lax.cond(r, gm.reset_map, lambda s: s, state)
        state = gm.update_map(state, d, p, K, cfg, ex)
        return state, (gm.local_map(state, p, cfg), state.logodds, gm.observed(state))

    def one_env(d, p, ex, r):
        g0 = gm.init_map(cfg)
        _, ref = jax.lax.scan(dense, (g0.logodds, jnp.zeros(g0.logodds.shape, jnp.uint8)), (d, p, ex, r))
        _, got = jax.lax.scan(windowed, g0, (d, p, ex, r))
        return ref, got

    return jax.jit(jax.vmap(one_env, in_axes=1))(depths, poses, excludes, resets)


@pytest.mark.parametrize("cfg", [
    gm.GridMapConfig(world_cells=160),                     # the pipeline's grid: window 83 of 160 cells
    gm.GridMapConfig(world_cells=96, min_hits=2),          # the counting rule; window clamped at every edge
    gm.GridMapConfig(world_cells=48, world_cell_m=0.5),    # a grid smaller than the window: the whole grid
], ids=["default160", "counts96", "small48"])
def test_windowed_lazy_map_equals_the_dense_update(cfg):
    rng = np.random.default_rng(cfg.world_cells)
    T, E = 24, 4
    half_m = 0.5 * cfg.world_cells * cfg.world_cell_m
    # random frames: depths up to 12 m with holes; poses wandering over the grid, its edges and
    # a little beyond (so windows clamp and points leave the grid)
    depths = rng.uniform(0.3, 12.0, (T, E, 64, 64)).astype(np.float32)
    depths[rng.uniform(size=depths.shape) < 0.15] = 0.0
    xy = np.cumsum(rng.normal(0, 1.5, (T, E, 2)), 0) + rng.uniform(-half_m, half_m, (1, E, 2))
    xy[:, 0] = np.linspace(-half_m - 2, half_m + 2, T)[:, None]  # env 0 sweeps across the grid and off it
    poses = np.concatenate([xy, rng.uniform(-math.pi, math.pi, (T, E, 1))], -1).astype(np.float32)
    excludes = rng.uniform(size=(T, E, 64, 64)) < 0.1
    resets = rng.uniform(size=(T, E)) < 0.15
    resets[0] = False
    (ref_read, ref_lo, ref_obs), (got_read, got_lo, got_obs) = _run(
        cfg, jnp.asarray(depths), jnp.asarray(poses), jnp.asarray(excludes), jnp.asarray(resets))
    ref_obs, got_obs = np.asarray(ref_obs), np.asarray(got_obs)
    np.testing.assert_array_equal(got_obs, ref_obs)
    np.testing.assert_array_equal(np.asarray(got_lo)[got_obs], np.asarray(ref_lo)[ref_obs])
    np.testing.assert_array_equal(np.asarray(got_read), np.asarray(ref_read))
    # the frames did reach the map and the resets cleared it
    assert ref_obs.sum() > 1000 and np.asarray(ref_read)[..., 1].mean() > 0.05
    assert resets.sum() >= 5


def test_window_holds_every_cell_a_frame_reaches():
    """The window's half-width covers ``max_range`` with a cell to spare: one frame from the
    empty grid gives the dense update's grid, every cell of it."""
    cfg = gm.GridMapConfig(world_cells=160)
    win, half = gm.window_cells(cfg)
    assert (win, half) == (83, 41) and half * cfg.world_cell_m > cfg.max_range
    rng = np.random.default_rng(1)
    depth = jnp.asarray(rng.uniform(0.3, 12.0, (64, 64)).astype(np.float32))
    pose = jnp.array([3.3, -2.1, 0.7])
    state, (lo, nobs) = jax.jit(lambda d, p: (
        gm.update_map(gm.init_map(cfg), d, p, K, cfg),
        _dense_update(jnp.zeros((160, 160)), jnp.zeros((160, 160), jnp.uint8), d, p, K, cfg, None)))(depth, pose)
    np.testing.assert_array_equal(np.asarray(gm.observed(state)), np.asarray(nobs) > 0)
    np.testing.assert_array_equal(np.asarray(state.logodds), np.asarray(lo))


def test_reset_where_with_lazily_cleared_grids_reads_as_zero_filled_ones():
    """sensing.reset_where over a batch where only some envs finished: lazily cleared grids
    (``init_memory(..., reuse=)``'s route: the same arrays, epoch moved on) read, env by env, as
    the zero-filled ones of a dense reset, and the unfinished envs keep their maps."""
    from rspt_jax import sensing

    cfg = gm.GridMapConfig(world_cells=96)
    rng = np.random.default_rng(5)
    E = 6
    depths = jnp.asarray(rng.uniform(0.3, 12.0, (2, E, 64, 64)).astype(np.float32))
    poses = jnp.asarray(np.concatenate([rng.uniform(-8, 8, (2, E, 2)), rng.uniform(-3, 3, (2, E, 1))], -1),
                        jnp.float32)
    done = jnp.asarray([True, False, True, False, False, True])
    upd = jax.vmap(lambda g, d, p: gm.update_map(g, d, p, K, cfg))
    read = jax.vmap(lambda g, p: gm.local_map(g, p, cfg))

    @jax.jit
    def both(depths, poses):
        maps = upd(jax.vmap(lambda _: gm.init_map(cfg))(jnp.arange(E)), depths[0], poses[0])
        lazy = sensing.reset_where(done, gm.reset_map(maps), maps)
        dense = sensing.reset_where(done, jax.vmap(lambda _: gm.init_map(cfg))(jnp.arange(E)), maps)
        return [(read(g, poses[1]), read(upd(g, depths[1], poses[1]), poses[1]), gm.observed(g)) for g in (lazy, dense)]

    (lazy_now, lazy_next, lazy_obs), (dense_now, dense_next, dense_obs) = both(depths, poses)
    np.testing.assert_array_equal(np.asarray(lazy_obs), np.asarray(dense_obs))
    np.testing.assert_array_equal(np.asarray(lazy_now), np.asarray(dense_now))
    np.testing.assert_array_equal(np.asarray(lazy_next), np.asarray(dense_next))
    obs = np.asarray(lazy_obs).sum((1, 2))
    assert (obs[np.asarray(done)] == 0).all() and (obs[~np.asarray(done)] > 100).all()
