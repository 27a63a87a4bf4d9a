import dataclasses
import functools
import importlib.util
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.perception import camera_model as cm
from rspt_jax.perception import localize as loc

_spec = importlib.util.spec_from_file_location("perception_scene", pathlib.Path(__file__).with_name("_scene.py"))
scene = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scene)

K = cm.intrinsics(64, 64, 90.0)
TARGET = 7
RADIUS = 0.3
CFG = loc.LocalizeConfig()
NOISY = loc.LocalizeConfig(detector=loc.DetectorConfig(noise_enabled=True, center_sigma_px=1.5,
                                                       scale_sigma=0.2, miss_rate=0.3))

_localize_batch = jax.jit(jax.vmap(functools.partial(loc.localize, cfg=CFG), in_axes=(0, None, 0, 0, None)))
_source_noisy = jax.jit(jax.vmap(lambda key, d, i: loc.mask_bbox_source(key, d, i, TARGET, NOISY.detector),
                                 in_axes=(0, None, None)))
_update_vis = jax.jit(loc.update_vis)
_ct = jax.jit(loc.ct, static_argnums=3)
_mask_bbox = jax.jit(loc.mask_bbox)
_source = jax.jit(loc.mask_bbox_source, static_argnums=(3, 4))
_localize = jax.jit(loc.localize, static_argnums=(4, 5, 6))


def _target_scene(rho, bearing, walls=()):
    centre = (rho * math.cos(bearing), rho * math.sin(bearing))
    return scene.render((0.0, 0.0, 0.0), walls=walls, cylinders=[(*centre, RADIUS, 1.7, TARGET)]), centre


def test_clean_localisation_error_within_visible_fan():
    rng = np.random.default_rng(1)
    n = 96
    rho = rng.uniform(1.5, 7.5, n)
    bearing = rng.uniform(-math.radians(38), math.radians(38), n)
    depths, ids, truth = [], [], []
    for r, b in zip(rho, bearing):
        (d, i), c = _target_scene(r, b)
        depths.append(d)
        ids.append(i)
        truth.append(c)
    keys = jax.random.split(jax.random.key(0), n)
    p, found, det = _localize_batch(keys, K, jnp.asarray(np.stack(depths)), jnp.asarray(np.stack(ids)), TARGET)
    assert bool(jnp.all(found))
    err = np.linalg.norm(np.asarray(p) - np.asarray(truth), axis=1)
    # bbox edges are quantised to whole pixels (up to 0.5 px = 0.12 m of lateral error at
    # 7.5 m when both edges err the same way); measured: median 0.022 m, max 0.076 m
    assert np.median(err) < 0.04, np.median(err)
    assert err.max() < 0.1, err.max()


def test_mask_bbox_known_box():
    ids = np.full((64, 64), -1, np.int32)
    ids[10:20, 30:34] = TARGET
    bbox, count = _mask_bbox(jnp.asarray(ids), TARGET)
    np.testing.assert_array_equal(np.asarray(bbox), [30, 10, 34, 20])
    assert int(count) == 40
    bbox, count = _mask_bbox(jnp.asarray(ids), TARGET + 1)
    np.testing.assert_array_equal(np.asarray(bbox), [0, 0, 0, 0])
    assert int(count) == 0


def test_ct_median_survives_a_missing_centre_pixel():
    depth = np.zeros((64, 64), np.float32)
    depth[20:40, 28:36] = 4.0
    depth[29:31, 31:33] = 0.0  # the centre pixels miss
    depth[20:40, 35] = 9.0  # a background column inside the box
    p, ok = _ct(K, jnp.asarray(depth), jnp.array([28.0, 20.0, 36.0, 40.0]), CFG)
    assert bool(ok)
    np.testing.assert_allclose(np.asarray(p), [4.0 + RADIUS, 0.0], atol=1e-5)
    p, ok = _ct(K, jnp.zeros((64, 64)), jnp.array([28.0, 20.0, 36.0, 40.0]), CFG)
    assert not bool(ok)
    np.testing.assert_array_equal(np.asarray(p), [0.0, 0.0])


def test_not_found_when_occluded_and_vis_state():
    wall = [(2.0, -3.0, 2.0, 3.0, 3.0, 5)]
    (d_vis, i_vis), centre = _target_scene(4.0, 0.2)
    (d_occ, i_occ), _ = _target_scene(4.0, 0.2, walls=wall)
    keys = jax.random.split(jax.random.key(1), 2)
    p, found, _ = _localize_batch(keys, K, jnp.asarray(np.stack([d_vis, d_occ])),
                                  jnp.asarray(np.stack([i_vis, i_occ])), TARGET)
    assert bool(found[0]) and not bool(found[1])
    np.testing.assert_array_equal(np.asarray(p[1]), [0.0, 0.0])

    vis = loc.init_vis()
    pose = jnp.zeros(3)
    vis = _update_vis(vis, p[0], found[0], pose, pose)
    assert bool(vis.ever_seen) and float(vis.c_inv) == 0.0
    np.testing.assert_allclose(np.asarray(vis.p1_last), np.asarray(p[0]))
    seen_world = np.asarray(p[0])
    for step in range(1, 6):
        new_pose = jnp.array([0.3 * step, 0.1 * step, 0.15 * step])
        vis = _update_vis(vis, p[1], found[1], pose, new_pose)
        pose = new_pose
        assert float(vis.c_inv) == step
        np.testing.assert_array_equal(np.asarray(vis.p01), [0.0, 0.0])
        expect = np.asarray(cm.world_to_ego(pose, jnp.asarray(seen_world)))
        np.testing.assert_allclose(np.asarray(vis.p1_last), expect, atol=1e-5)
    v = np.asarray(loc.vis_vector(vis))
    assert v.shape == (5,)
    np.testing.assert_allclose(v, [0.0, 0.0, *expect, 5.0], atol=1e-5)
    vis = _update_vis(vis, p[0], found[0], pose, pose)
    assert float(vis.c_inv) == 0.0
    np.testing.assert_allclose(np.asarray(vis.p01), np.asarray(p[0]))


def test_never_seen_keeps_zero_last_position():
    vis = loc.init_vis()
    for step in range(3):
        vis = _update_vis(vis, jnp.array([5.0, 5.0]), jnp.bool_(False), jnp.zeros(3), jnp.array([1.0, 2.0, 0.5]))
    np.testing.assert_array_equal(np.asarray(vis.p1_last), [0.0, 0.0])
    assert float(vis.c_inv) == 3.0 and not bool(vis.ever_seen)


def test_detector_noise_statistics():
    (d, i), _ = _target_scene(3.0, 0.0)
    clean, count = _mask_bbox(jnp.asarray(i), TARGET)
    n = 4000
    det = _source_noisy(jax.random.split(jax.random.key(2), n), jnp.asarray(d), jnp.asarray(i))
    cfg = NOISY.detector
    box = np.asarray(det.bbox)
    c_clean = 0.5 * (np.asarray(clean[:2]) + np.asarray(clean[2:]))
    centre = 0.5 * (box[:, :2] + box[:, 2:])
    np.testing.assert_allclose(centre.mean(0), c_clean, atol=4 * cfg.center_sigma_px / math.sqrt(n))
    np.testing.assert_allclose(centre.std(0), cfg.center_sigma_px, rtol=0.06)
    size = box[:, 2:] - box[:, :2]
    rel = size / (np.asarray(clean[2:]) - np.asarray(clean[:2])) - 1.0
    np.testing.assert_allclose(rel.std(0), cfg.scale_sigma, rtol=0.06)
    miss = 1.0 - np.asarray(det.found).mean()
    assert abs(miss - cfg.miss_rate) < 4 * math.sqrt(cfg.miss_rate * (1 - cfg.miss_rate) / n)
    assert np.all(np.asarray(det.count) == int(count))


def test_noise_off_is_bit_identical_and_source_is_replaceable():
    (d, i), _ = _target_scene(5.0, -0.3)
    key = jax.random.key(3)
    off = loc.DetectorConfig(noise_enabled=False, center_sigma_px=3.0, miss_rate=0.9)
    p_clean, f_clean, det_clean = _localize(key, K, jnp.asarray(d), jnp.asarray(i), TARGET, CFG)
    p_off, f_off, det_off = _localize(jax.random.key(4), K, jnp.asarray(d), jnp.asarray(i), TARGET,
                                         loc.LocalizeConfig(detector=off))
    np.testing.assert_array_equal(np.asarray(p_clean), np.asarray(p_off))
    np.testing.assert_array_equal(np.asarray(det_clean.bbox), np.asarray(det_off.bbox))
    assert bool(f_clean) and bool(f_off)

    def fixed_box(key, depth, hit_id, target_geom_id, cfg):
        return loc.Detection(bbox=det_clean.bbox, found=jnp.bool_(True), count=jnp.int32(-1))

    p_ext, f_ext, _ = _localize(key, K, jnp.asarray(d), jnp.zeros((64, 64), jnp.int32), TARGET, CFG,
                                   source=fixed_box)
    np.testing.assert_array_equal(np.asarray(p_ext), np.asarray(p_clean))
    assert bool(f_ext)


def test_min_pixels_threshold():
    ids = np.full((64, 64), -1, np.int32)
    ids[30:32, 31] = TARGET
    depth = np.where(ids == TARGET, 9.0, 0.0).astype(np.float32)
    det = _source(jax.random.key(0), jnp.asarray(depth), jnp.asarray(ids), TARGET,
                               loc.DetectorConfig(min_pixels=3))
    assert not bool(det.found)
    det = _source(jax.random.key(0), jnp.asarray(depth), jnp.asarray(ids), TARGET,
                               loc.DetectorConfig(min_pixels=2))
    assert bool(det.found)


def test_bbox_mask_covers_the_pixels_inside_the_box():
    m = np.asarray(loc.bbox_mask(jnp.array([2.0, 1.0, 5.0, 3.0]), jnp.array(True), (4, 8)))
    want = np.zeros((4, 8), bool)
    want[1:3, 2:5] = True
    np.testing.assert_array_equal(m, want)
    assert not np.asarray(loc.bbox_mask(jnp.array([2.0, 1.0, 5.0, 3.0]), jnp.array(False), (4, 8))).any()


def _ct_reference(depth, bbox, center_fraction):
    """The median depth of CT over the whole image in float64 NumPy (the definition): pixels
    whose centres lie within the central patch, valid depth, the lower median."""
    h, w = depth.shape
    uc, vc = 0.5 * (bbox[0] + bbox[2]), 0.5 * (bbox[1] + bbox[3])
    half_u = max(0.5 * center_fraction * (bbox[2] - bbox[0]), 0.5)
    half_v = max(0.5 * center_fraction * (bbox[3] - bbox[1]), 0.5)
    v, u = np.arange(h) + 0.5, np.arange(w) + 0.5
    sel = (np.abs(v - vc) <= half_v)[:, None] & (np.abs(u - uc) <= half_u)[None, :] & (depth > 0)
    vals = np.sort(depth[sel])
    return (vals[(len(vals) - 1) // 2], True) if len(vals) else (0.0, False)


@pytest.mark.parametrize("size,center_fraction", [((64, 64), 0.5), ((48, 80), 0.3), ((16, 16), 1.0)])
def test_ct_window_median_equals_the_whole_image_median(size, center_fraction):
    """ct sorts only a window around the box centre; its depth equals the median over every
    pixel of the image for random boxes anywhere (edges, one pixel, the whole image)."""
    h, w = size
    rng = np.random.default_rng(h + w)
    cfg = dataclasses.replace(CFG, center_fraction=center_fraction, target_radius=0.0)
    k = jnp.asarray(cm.intrinsics(h, w, 90.0))
    boxes, depths = [], []
    for i in range(96):
        depth = rng.uniform(0.5, 9.0, (h, w)).astype(np.float32) * (rng.uniform(size=(h, w)) > 0.2)
        if i % 3 == 0:  # whole columns without depth, like a thin target over the sky
            depth[:, rng.integers(0, w, 5)] = 0.0
        if i % 4 == 0:
            bw, bh = w, h  # the whole image
        else:
            bw, bh = rng.integers(1, w + 1), rng.integers(1, h + 1)
        c0, r0 = rng.integers(0, w - bw + 1), rng.integers(0, h - bh + 1)
        boxes.append([c0, r0, c0 + bw, r0 + bh] if i % 5 else rng.uniform(0, [w, h, w, h]))
        depths.append(depth)
    boxes = np.asarray(boxes, np.float32)
    boxes[:, 2:] = np.maximum(boxes[:, 2:], boxes[:, :2] + 0.25)
    p, ok = jax.jit(jax.vmap(lambda d, b: loc.ct(k, d, b, cfg)))(jnp.asarray(np.stack(depths)), jnp.asarray(boxes))
    for i, (d, b) in enumerate(zip(depths, boxes)):
        ref, ref_ok = _ct_reference(d.astype(np.float64), b.astype(np.float64), center_fraction)
        assert bool(ok[i]) == ref_ok, i
        assert float(p[i, 0]) == pytest.approx(ref, rel=0, abs=0), (i, b)
