import dataclasses
import importlib.util
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.perception import camera_model as cm
from rspt_jax.perception import pipeline

_spec = importlib.util.spec_from_file_location("perception_scene", pathlib.Path(__file__).with_name("_scene.py"))
scene = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scene)

TARGET_ID = 7


def _frame_map(cfg, detection=None):
    depth, ids = scene.render((0.0, 0.0, 0.0), walls=[(4.0, -30.0, 4.0, 30.0, 3.0, 5)],
                              cylinders=[(2.0, 0.0, 0.3, 1.6, TARGET_ID)])
    state = pipeline.init(cfg, jnp.zeros(3))
    _, percept = pipeline.step(cfg, jnp.asarray(cm.intrinsics(64, 64, 90.0)), TARGET_ID, state,
                               jax.random.PRNGKey(0), jnp.asarray(depth), jnp.asarray(ids), jnp.zeros(3),
                               detection)
    return np.asarray(percept.local_map), bool(percept.found)


def test_the_target_leaves_no_occupied_cells_in_the_map():
    """The detected target's box is kept out of the map (default), with the simulated
    detector and with an external detection; the switch off puts it back."""
    cell = int(math.floor((1.75 + 10.0) / 0.5)), int(math.floor(10.0 / 0.5))
    on = pipeline.PerceptionConfig()
    off = dataclasses.replace(on, map_excludes_target=False)
    for cfg, det, occupied in ((on, None, False), (on, (jnp.array([2.3, 0.0]), jnp.array(True)), False),
                               (off, None, True)):
        m, found = _frame_map(cfg, det)
        assert found
        assert m[cell + (1,)] == 1
        assert (m[cell + (0,)] > 0.5) == occupied, (cfg.map_excludes_target, det is None, m[cell + (0,)])


# ----------------------------------------------------------------------------- noise reaching the detector
def _hidden_target_frame(dist: float, edge: float):
    """A target at ``dist`` m partly hidden behind a wall whose edge is at y = ``edge`` halfway,
    a far wall behind: ``(depth, ids)`` of the analytic renderer (float64 geometry)."""
    walls = [(dist / 2, edge, dist / 2, -3.0, 3.0, 3), (dist + 4.0, -20.0, dist + 4.0, 20.0, 3.0, 5)]
    return scene.render((0.0, 0.0, 0.0), walls=walls, cylinders=[(dist, 0.0, 0.3, 1.7, TARGET_ID)])


def _steps(cfg, depth, ids, n=64):
    """``n`` single perception steps of one frame, each with its own key: (found (n,), p01 (n, 2))."""
    K = jnp.asarray(cm.intrinsics(64, 64, 90.0))
    state = pipeline.init(cfg, jnp.zeros(3))

    def one(k):
        _, p = pipeline.step(cfg, K, TARGET_ID, state, k, jnp.asarray(depth), jnp.asarray(ids), jnp.zeros(3))
        return p.found, p.vis[:2]

    found, p01 = jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(3), n))
    return np.asarray(found), np.asarray(p01)


def test_depth_noise_does_not_reach_the_detector():
    """The DiMP-like detector stands for a video tracker on the RGB image: whether it reports a
    partly hidden target is the frame's, not the depth sensor's. Read on the noisy depth, the
    visible fraction of a thin target crosses the threshold (the ICL-NUIM pixel shift mixes the
    background's depths into its silhouette): a target at 5 m showing a quarter would be reported
    in about one frame of nine, a half-hidden one at 7 m lost in nearly every frame. CT's depth is
    the noisy one."""
    from rspt_jax.perception import localize, noise

    det = localize.DetectorConfig(min_visible_fraction=0.35)  # no jitter / misses: deterministic
    clean = pipeline.PerceptionConfig(localize=localize.LocalizeConfig(detector=det))
    noisy = dataclasses.replace(clean, depth_noise=noise.DepthNoiseConfig(enabled=True))
    for dist, edge, expect in ((5.0, 0.1, False), (7.0, 0.0, True), (3.0, 0.0, True), (5.0, None, True)):
        depth, ids = _hidden_target_frame(dist, edge) if edge is not None else scene.render(
            (0.0, 0.0, 0.0), walls=[(9.0, -20.0, 9.0, 20.0, 3.0, 5)], cylinders=[(dist, 0.0, 0.3, 1.7, TARGET_ID)])
        f_clean, p_clean = _steps(clean, depth, ids)
        f_noisy, p_noisy = _steps(noisy, depth, ids)
        assert (f_clean == expect).all(), (dist, edge)
        assert (f_noisy == expect).all(), (dist, edge, f_noisy.mean())
        if expect:  # localised from the noisy depth: positions scatter around the clean one
            assert np.abs(p_noisy[:, 0] - p_clean[:, 0]).max() > 0.0
            assert abs(np.median(p_noisy[:, 0]) - p_clean[0, 0]) < 0.5


@pytest.mark.optimized  # 4,000 perception steps: runs for longer than it compiles
def test_noise_models_draw_independently():
    """Depth noise, pose noise and detector jitter of one step come from independent keys: over
    many steps their draws are uncorrelated (float64 statistics of the per-key draws)."""
    from rspt_jax.perception import localize, noise

    det = localize.DetectorConfig(noise_enabled=True, miss_rate=0.0)
    cfg = pipeline.PerceptionConfig(localize=localize.LocalizeConfig(detector=det),
                                    depth_noise=noise.DepthNoiseConfig(enabled=True, shift_sigma_px=0.0,
                                                                       disparity_sigma=3.0),
                                    pose_noise=noise.PoseNoiseConfig(enabled=True))
    depth, ids = scene.render((0.0, 0.0, 0.0), walls=[(4.0, -30.0, 4.0, 30.0, 3.0, 5)],
                              cylinders=[(2.0, 0.0, 0.3, 1.7, TARGET_ID)])
    K = jnp.asarray(cm.intrinsics(64, 64, 90.0))
    state = pipeline.init(cfg, jnp.zeros(3))
    wall_px = (20, 5)  # a pixel on the far wall
    assert ids[wall_px] == 5

    def one(k):
        _, p, d = pipeline.step(cfg, K, TARGET_ID, state, k, jnp.asarray(depth), jnp.asarray(ids), jnp.zeros(3),
                                keep_detection=True)
        noisy = pipeline.noisy_depth(cfg, k, jnp.asarray(depth))
        return noisy[wall_px], p.pose_est, 0.5 * (d.bbox[0] + d.bbox[2])

    n = 4000
    zd, pose, u = (np.asarray(x, np.float64) for x in
                   jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(11), n)))
    draws = np.stack([zd, pose[:, 0], pose[:, 1], pose[:, 2], u], 1)
    assert np.all(draws.std(0) > 0)
    r = np.corrcoef(draws.T)
    off = r[~np.eye(len(r), dtype=bool)]
    assert np.abs(off).max() < 4.0 / math.sqrt(n), np.round(r, 3)
