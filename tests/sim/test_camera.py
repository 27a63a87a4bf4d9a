"""The ray-cast depth camera against MuJoCo's mj_ray and against hand-computed scenes."""

import dataclasses
import os
import sys

import jax
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sim_helpers as H

from rspt_jax.sim import camera
from rspt_jax.sim.camera import CameraConfig, resolve_caster
from rspt_jax.sim.env import TrackingEnv

ENVS_PER_FAMILY = 2


@pytest.fixture(scope="module")
def cam16():
    return H.get_env("policy", 16)


@pytest.fixture(scope="module")
def cam64():
    return H.get_env("policy", 64)


def _render(j, layouts, seed=0):
    state = H.reset_batch(j, layouts, seed)
    depth, ids = j.render(state)
    return state, np.asarray(depth), np.asarray(ids)


# ---------------------------------------------------------------------------- vs mj_ray


@pytest.fixture(scope="module")
def random_scenes(cam16):
    """2 sampled layouts of each of the 7 families (14 envs), rendered in one call."""
    lays = []
    sampled = H.all_family_layouts()
    for fam in H.FAMILIES:
        _, lay = sampled[fam]
        lays += [H.index(lay, i) for i in range(ENVS_PER_FAMILY)]
    return _render(cam16, lays), len(lays)


def test_matches_mj_ray_on_every_family(cam16, random_scenes):
    (state, depth, ids), n = random_scenes
    env = cam16.env
    seen = set()
    for i in range(n):
        ref_d, ref_i = H.mj_ray_image(env, H.index(state, i))
        fam = H.FAMILIES[i // ENVS_PER_FAMILY]
        bad = ids[i] != ref_i
        assert not bad.any(), f"{fam} env {i}: {bad.sum()} pixel ids differ: {ids[i][bad]} vs {ref_i[bad]}"
        np.testing.assert_allclose(depth[i], ref_d, atol=1e-3, err_msg=f"{fam} env {i}")
        seen |= set(np.unique(ids[i]).tolist())
    # the comparison covered floor, walls or obstacles of both shapes, and the target
    idx = env.index
    assert idx.floor in seen and env.target_geom_id in seen
    assert seen & set(idx.boxes[4:]) and seen & set(idx.cylinders) and seen & set(idx.boxes[:4])


def test_prism_caster_equals_general_caster(cam16, random_scenes):
    """The separable vertical-prism caster gives the general (full 3-D) caster's image (the
    default on the CPU, which the tests above hold to mj_ray)."""
    (state, depth, ids), n = random_scenes
    env = cam16.env
    if resolve_caster(env.cfg.camera.caster) != "general":  # on an accelerator "auto" is prism
        general = TrackingEnv(dataclasses.replace(env.cfg, camera=dataclasses.replace(env.cfg.camera, caster="general")))
        depth, ids = (np.asarray(x) for x in jax.jit(jax.vmap(general.render))(state))
    prism = TrackingEnv(dataclasses.replace(env.cfg, camera=dataclasses.replace(env.cfg.camera, caster="prism")))
    p_depth, p_ids = jax.jit(jax.vmap(prism.render))(state)
    assert p_depth.dtype == np.float32 and p_ids.dtype == np.int32
    p_depth, p_ids = np.asarray(p_depth), np.asarray(p_ids)
    assert (ids[:n] >= 0).mean() > 0.5  # mostly hits: a real comparison
    np.testing.assert_array_equal(ids[:n], p_ids[:n])
    np.testing.assert_allclose(depth[:n], p_depth[:n], rtol=1e-5, atol=1e-5)


def test_auto_caster_is_prism_on_accelerators_general_on_cpu():
    assert CameraConfig().caster == "auto"
    assert resolve_caster("auto", "gpu") == "prism" and resolve_caster("auto", "tpu") == "prism"
    assert resolve_caster("auto", "cpu") == "general"
    assert resolve_caster("general", "gpu") == "general" and resolve_caster("prism", "cpu") == "prism"


def test_unknown_caster_is_rejected():
    with pytest.raises(ValueError, match="caster"):
        CameraConfig(caster="raytrace")


def test_matches_mj_ray_64x64(cam64):
    _, lay = H.family_layouts("flexible_room")
    state, depth, ids = _render(cam64, [H.index(lay, 2)])
    ref_d, ref_i = H.mj_ray_image(cam64.env, H.index(state, 0))
    bad = ids[0] != ref_i
    assert not bad.any(), f"{bad.sum()} pixel ids differ"
    np.testing.assert_allclose(depth[0], ref_d, atol=1e-3)
    assert len(np.unique(ids[0])) >= 4  # not a trivial image


# ---------------------------------------------------------------------------- hand-made scenes

FAR_TARGET = [-6.0, 0.0, 0.0]  # behind the tracker: never in the picture


def _centre(a, cam=16):
    h = cam // 2
    return a[h - 1:h + 1, h - 1:h + 1]


@pytest.mark.parametrize("cam", [16, 64])
def test_box_three_metres_ahead(cam16, cam64, cam):
    j = cam16 if cam == 16 else cam64
    box = (3.5, 0.0, 0.0, 1.0, 2.0, 2.5)  # face at x = 3
    _state, depth, ids = _render(j, [H.layout([0, 0, 0], FAR_TARGET, boxes=[box])])
    box_id = j.env.index.boxes[4]
    np.testing.assert_allclose(_centre(depth[0], cam), 3.0, atol=1e-5)
    assert (_centre(ids[0], cam) == box_id).all()
    # every pixel on the box face reads the same z-depth
    np.testing.assert_allclose(depth[0][ids[0] == box_id], 3.0, atol=1e-4)


def _floor_only(cfg: CameraConfig, floor_id):
    """Analytic image of an empty floor seen from the origin facing +x."""
    d = camera.pixel_directions(cfg).astype(np.float64)
    down = d[..., 2] < 0
    t = np.where(down, cfg.mount_height / np.where(down, -d[..., 2], 1.0), np.inf)
    ok = t * np.linalg.norm(d, axis=-1) <= cfg.max_range
    return np.where(ok, t, 0.0), np.where(ok, floor_id, -1), t


def test_no_hit_beyond_range(cam64):
    env = cam64.env
    cfg = env.cfg.camera
    lays = [H.layout([0, 0, 0], FAR_TARGET),  # empty floor
            H.layout([0, 0, 0], FAR_TARGET, boxes=[(12.5, 0.0, 0.0, 1.0, 30.0, 3.0)]),  # wall 12 m ahead
            H.layout([0, 0, 0], FAR_TARGET, boxes=[(9.5, 0.0, 0.0, 1.0, 30.0, 3.0)])]  # 9 m ahead
    _, depth, ids = _render(cam64, lays)
    exp_d, exp_i, t = _floor_only(cfg, env.index.floor)
    # the max_range cut is Euclidean: some floor pixels have z-depth < 10 m but are out of range
    assert ((t <= cfg.max_range) & (exp_i == -1)).any()
    for k in (0, 1):
        np.testing.assert_array_equal(ids[k], exp_i)
        np.testing.assert_allclose(depth[k], exp_d, atol=1e-4)
    top = slice(0, cfg.height // 2)  # rays above the horizon
    assert (ids[1][top] == -1).all() and (depth[1][top] == 0).all()
    # the same wall within range is seen (so the test above can fail)
    assert (ids[2][top] == env.index.boxes[4]).any()


def test_target_pixels_carry_target_geom_id(cam16, cam64):
    for j, cam in ((cam16, 16), (cam64, 64)):
        env = j.env
        _, depth, ids = _render(j, [H.layout([0, 0, 0], [2.5, 0.0, 1.0])])
        assert env.target_geom_id == env.index.target_geom
        assert (_centre(ids[0], cam) == env.target_geom_id).all()
        c = _centre(depth[0], cam)
        assert ((c > 2.19) & (c < 2.3)).all()  # front of the 0.3 m radius cylinder at 2.5 m
        mask = ids[0] == env.target_geom_id
        assert mask.sum() > 4 and (depth[0][mask] > 2.19).all() and (depth[0][mask] < 2.5).all()


@pytest.mark.parametrize("h,w,hfov", [(16, 16, 90.0), (64, 64, 90.0), (12, 20, 60.0)])
def test_intrinsics(h, w, hfov):
    cfg = CameraConfig(height=h, width=w, hfov_deg=hfov)
    f = (w / 2) / np.tan(np.deg2rad(hfov) / 2)
    K = camera.intrinsics(cfg)
    np.testing.assert_allclose(K, [[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]], rtol=1e-6)
    # pixel_directions are K^-1 (u, v, 1) of the pixel centres in ego axes (x fwd, y left, z up)
    d = camera.pixel_directions(cfg)
    assert d.shape == (h, w, 3)
    np.testing.assert_allclose(d[..., 0], 1.0)
    cam_xyz = np.stack([-d[..., 1], -d[..., 2], d[..., 0]], -1)  # OpenCV x right, y down, z fwd
    uv1 = cam_xyz @ K.T.astype(np.float64)
    uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    np.testing.assert_allclose(uv1[..., 0], uu, atol=1e-4)
    np.testing.assert_allclose(uv1[..., 1], vv, atol=1e-4)


def test_env_K(cam16, cam64):
    for j, n in ((cam16, 16), (cam64, 64)):
        np.testing.assert_allclose(j.env.K, [[n / 2, 0, n / 2], [0, n / 2, n / 2], [0, 0, 1]], rtol=1e-6)


def _rotate_scene(angle, shift, boxes, cylinders, tracker, target):
    c, s = np.cos(angle), np.sin(angle)

    def p(x, y):
        return c * x - s * y + shift[0], s * x + c * y + shift[1]

    rb = [(*p(x, y), yaw + angle, sx, sy, h) for x, y, yaw, sx, sy, h in boxes]
    rc = [(*p(x, y), r, h) for x, y, r, h in cylinders]
    return rb, rc, [*p(*tracker[:2]), tracker[2] + angle], [*p(*target[:2]), target[2] + angle]


def test_rotated_tracker_sees_rotated_scene(cam16, cam64):
    boxes = [(3.5, 0.0, 0.0, 1.0, 2.0, 2.5), (4.0, 2.5, 0.6, 1.5, 0.5, 1.0), (5.0, -3.0, -0.3, 2.0, 2.0, 3.0)]
    cylinders = [(2.0, -1.2, 0.4, 1.5), (6.0, 1.0, 1.0, 4.0)]
    tracker, target = [0.0, 0.0, 0.0], [2.2, 1.0, 0.0]
    for j in (cam16, cam64):
        lays = [H.layout(tracker, target, boxes, cylinders)]
        for angle, shift in ((np.pi / 2, (0.0, 0.0)), (np.deg2rad(37.0), (3.0, -2.0)), (-2.5, (-4.0, 5.5))):
            rb, rc, tr, ta = _rotate_scene(angle, shift, boxes, cylinders, tracker, target)
            lays.append(H.layout(tr, ta, rb, rc))
        _, depth, ids = _render(j, lays)
        assert len(np.unique(ids[0])) >= 6  # floor, three boxes, a cylinder, the target
        for k in range(1, len(lays)):
            np.testing.assert_allclose(depth[k], depth[0], atol=1e-4)
            np.testing.assert_array_equal(ids[k], ids[0])
