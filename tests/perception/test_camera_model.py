import importlib.util
import math
import pathlib

import jax.numpy as jnp
import numpy as np

from rspt_jax.perception import camera_model as cm

_spec = importlib.util.spec_from_file_location("perception_scene", pathlib.Path(__file__).with_name("_scene.py"))
scene = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scene)

K = cm.intrinsics(64, 64, 90.0)


def test_intrinsics_values():
    np.testing.assert_allclose(np.asarray(K), [[32, 0, 32], [0, 32, 32], [0, 0, 1]], rtol=1e-6)
    k2 = cm.intrinsics(48, 80, 60.0)
    f = 40 / math.tan(math.radians(30))
    np.testing.assert_allclose(np.asarray(k2), [[f, 0, 40], [0, f, 24], [0, 0, 1]], rtol=1e-6)


def test_pixel_rays_known_pixels():
    rays = np.asarray(cm.pixel_rays(K, 64, 64))
    assert rays.shape == (64, 64, 3)
    np.testing.assert_allclose(rays[0, 0], [-31.5 / 32, -31.5 / 32, 1.0], rtol=1e-6)
    np.testing.assert_allclose(rays[63, 40], [8.5 / 32, 31.5 / 32, 1.0], rtol=1e-6)


def test_backproject_wall_and_floor():
    depth, ids = scene.render((0.0, 0.0, 0.0), walls=[(3.0, -20, 3.0, 20, 5.0, 5)])
    pts = np.asarray(cm.backproject(K, jnp.asarray(depth)))
    wall = ids == 5
    floor = ids == scene.FLOOR
    assert wall.sum() > 1000 and floor.sum() > 100
    np.testing.assert_allclose(depth[wall], 3.0, rtol=1e-6)
    np.testing.assert_allclose(pts[wall][:, 0], 3.0, rtol=1e-6)
    np.testing.assert_allclose(pts[floor][:, 2], 0.0, atol=1e-5)
    # top-left wall pixel: left of the axis (y > 0) and above the camera
    np.testing.assert_allclose(pts[0, 0], [3.0, 3 * 31.5 / 32, 0.8 + 3 * 31.5 / 32], rtol=1e-5)
    # floor rows: z-depth = 0.8 / ((v - cy) / fy)
    r = 60
    np.testing.assert_allclose(depth[r, 10], 0.8 / ((r + 0.5 - 32) / 32), rtol=1e-6)


def test_project_inverts_backproject():
    rng = np.random.default_rng(0)
    depth = jnp.asarray(rng.uniform(0.5, 9.0, (64, 64)).astype(np.float32))
    pts = cm.backproject(K, depth)
    uv, d = cm.project(K, pts)
    u, v = cm.pixel_centres(64, 64)
    np.testing.assert_allclose(np.asarray(d), np.asarray(depth), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(uv[..., 0]), np.asarray(u), atol=1e-3)
    np.testing.assert_allclose(np.asarray(uv[..., 1]), np.asarray(v), atol=1e-3)


def test_se2_known_answers():
    pose = jnp.array([1.0, 2.0, math.pi / 2])
    # a point 3 m ahead of a tracker facing +y is at world (1, 5)
    np.testing.assert_allclose(np.asarray(cm.ego_to_world(pose, jnp.array([3.0, 0.0]))), [1, 5], atol=1e-6)
    np.testing.assert_allclose(np.asarray(cm.world_to_ego(pose, jnp.array([0.0, 2.0]))), [0, 1], atol=1e-6)
    prev = jnp.array([0.0, 0.0, 0.0])
    fwd = jnp.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(np.asarray(cm.reexpress(jnp.array([3.0, 0.0]), prev, fwd)), [2, 0], atol=1e-6)
    left = jnp.array([0.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(np.asarray(cm.reexpress(jnp.array([3.0, 0.0]), prev, left)), [0, -3], atol=1e-6)
    rot = np.asarray(cm.rotation(jnp.float32(0.3)))
    np.testing.assert_allclose(rot @ rot.T, np.eye(2), atol=1e-6)
