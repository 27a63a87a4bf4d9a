import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from rspt_jax.perception import camera_model as cm
from rspt_jax.perception import gridmap as gm
from rspt_jax.perception import noise as nz

DEPTH_ON = nz.DepthNoiseConfig(enabled=True)
POSE_ON = nz.PoseNoiseConfig(enabled=True)
_shift = jax.jit(nz.gaussian_pixel_shift, static_argnums=(2, 3))
_disp = jax.jit(nz.disparity_noise, static_argnums=2)
_poses = jax.jit(jax.vmap(nz.noisy_pose, in_axes=(0, None, None)), static_argnums=2)
BF_Q = DEPTH_ON.baseline_m * DEPTH_ON.focal_px / DEPTH_ON.disparity_quantum_px


def _ramp(n=128, axis=1, slope=0.05):
    idx = np.arange(n, dtype=np.float32)
    d = 2.0 + slope * idx
    return jnp.asarray(np.tile(d[None, :], (n, 1)) if axis == 1 else np.tile(d[:, None], (1, n)))


def test_icl_nuim_constant():
    # ICL-NUIM: z_cm' = 35130 / round(35130 / z_cm + N(0, 1/36))  <=>  bf / q = 351.3 m
    np.testing.assert_allclose(BF_Q, 351.3, rtol=1e-9)


def test_pixel_shift_std_bilinear_and_nearest():
    sigma = DEPTH_ON.shift_sigma_px
    for axis in (1, 0):
        depth = _ramp(axis=axis)
        out = np.asarray(_shift(jax.random.key(axis), depth, sigma, "bilinear"))
        err = (out - np.asarray(depth)) / 0.05
        inner = err[8:-8, 8:-8]
        assert abs(inner.mean()) < 4 * sigma / math.sqrt(inner.size)
        np.testing.assert_allclose(inner.std(), sigma, rtol=0.03)
    # nearest: the shift is rounded to whole pixels
    depth = _ramp()
    err = ((np.asarray(_shift(jax.random.key(5), depth, sigma, "nearest")) - np.asarray(depth)) / 0.05)[8:-8, 8:-8]
    np.testing.assert_allclose(err, np.round(err), atol=1e-3)
    k = np.arange(-6, 7)
    p = stats.norm.cdf(k + 0.5, scale=sigma) - stats.norm.cdf(k - 0.5, scale=sigma)
    np.testing.assert_allclose(err.std(), math.sqrt((p * k * k).sum()), rtol=0.04)


def test_pixel_shift_never_blends_with_no_hit():
    depth = np.zeros((64, 64), np.float32)
    depth[:, 32:] = 4.0
    out = np.asarray(_shift(jax.random.key(2), jnp.asarray(depth), 0.8, "bilinear"))
    # a pixel is no hit (exactly 0) or the hits' 4 m blended with weights summing to 1, which float32
    # rounds to 4 m within a few ulp (3.9999998 with SSE4.2 code): 1e-5 relative. A no-hit neighbour
    # blended in with any weight above 1e-5 pulls the value below that (half a weight: 2 m).
    hit = out != 0.0
    np.testing.assert_allclose(out[hit], 4.0, rtol=1e-5, atol=0)
    assert np.isclose(out[:, 36:], 4.0, rtol=1e-5, atol=0).mean() > 0.99 and (out[:, :28] == 0.0).all()


def test_disparity_noise_std_and_quantisation():
    rng = np.random.default_rng(0)
    z = jnp.asarray(rng.uniform(1.0, 8.0, (128, 128)).astype(np.float32))
    q = BF_Q / np.asarray(z, np.float64)
    for sigma in (0.0, DEPTH_ON.disparity_sigma, 2.0):
        cfg = dataclasses.replace(DEPTH_ON, disparity_sigma=sigma)
        out = np.asarray(_disp(jax.random.key(3), z, cfg), np.float64).ravel()
        ok = out > 0  # beyond the 10 m range reads "no hit"
        assert ok.mean() > 0.999
        q_out = BF_Q / out[ok]
        # integer disparity steps of 1/8 px
        np.testing.assert_allclose(q_out, np.round(q_out), atol=1e-3)
        err = q_out - q.ravel()[ok]
        # rounding error is uniform and independent of the Gaussian: var = sigma^2 + 1/12
        np.testing.assert_allclose(err.std(), math.sqrt(sigma**2 + 1 / 12), rtol=0.03)
        assert abs(err.mean()) < 4 * math.sqrt(sigma**2 + 1 / 12) / 128
        if sigma == 0.0:
            assert np.abs(err).max() <= 0.5 + 1e-3
    # depth error grows with z^2: std(z') ~ z^2 / (b f / q) * std(err)
    far = np.asarray(_disp(jax.random.key(4), jnp.full((128, 128), 8.0), dataclasses.replace(DEPTH_ON, disparity_sigma=2.0)))
    near = np.asarray(_disp(jax.random.key(4), jnp.full((128, 128), 2.0), dataclasses.replace(DEPTH_ON, disparity_sigma=2.0)))
    np.testing.assert_allclose(far.std() / near.std(), 16.0, rtol=0.1)


def test_no_hit_stays_no_hit_and_full_model_runs():
    depth = np.array(_ramp(64))
    depth[:10] = 0.0
    out = np.asarray(jax.jit(nz.add_depth_noise, static_argnums=2)(jax.random.key(0), jnp.asarray(depth), DEPTH_ON))
    assert (out[:8] == 0).all()
    assert (out[12:] > 0).all()
    assert 0.0 < np.abs(out[12:] - depth[12:]).mean() < 0.1


def test_pose_noise_statistics():
    n = 20000
    pose = jnp.array([1.0, -2.0, 0.5])
    out = np.asarray(_poses(jax.random.split(jax.random.key(7), n), pose, POSE_ON))
    sig = np.array([POSE_ON.sigma_xy, POSE_ON.sigma_xy, math.radians(POSE_ON.sigma_yaw_deg)])
    np.testing.assert_allclose(out.mean(0), np.asarray(pose), atol=4 * sig.max() / math.sqrt(n))
    assert np.all(np.abs(out.mean(0) - np.asarray(pose)) < 4 * sig / math.sqrt(n))
    np.testing.assert_allclose(out.std(0), sig, rtol=0.03)
    assert abs(np.corrcoef(out[:, 0], out[:, 1])[0, 1]) < 0.03


def _pipeline(key, depth, pose, depth_cfg, pose_cfg):
    k_d, k_p = jax.random.split(key)
    d = nz.add_depth_noise(k_d, depth, depth_cfg)
    p = nz.noisy_pose(k_p, pose, pose_cfg)
    cfg = gm.GridMapConfig(world_cells=64, world_cell_m=0.5)
    state = gm.update_map(gm.init_map(cfg), d, p, cm.intrinsics(32, 32, 90.0), cfg)
    return d, p, gm.local_map(state, p, cfg)


_pipe = jax.jit(_pipeline, static_argnums=(3, 4))


def test_switched_off_or_zero_sigma_is_bit_identical():
    rng = np.random.default_rng(1)
    depth = jnp.asarray(np.where(rng.uniform(size=(32, 32)) < 0.2, 0.0, rng.uniform(0.5, 9.0, (32, 32))).astype(np.float32))
    pose = jnp.array([0.3, -1.2, 0.7])
    clean = _pipe(jax.random.key(0), depth, pose, nz.DepthNoiseConfig(), nz.PoseNoiseConfig())
    off = _pipe(jax.random.key(1), depth, pose, nz.DepthNoiseConfig(enabled=False, shift_sigma_px=2.0),
                nz.PoseNoiseConfig(enabled=False, sigma_xy=3.0))
    for a, b in zip(clean, off):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(clean[0]), np.asarray(depth))
    # enabled with sigma 0: the pose and the pixel shift are exact identities
    zero_pose = _poses(jax.random.split(jax.random.key(2), 4), pose,
                       nz.PoseNoiseConfig(enabled=True, sigma_xy=0.0, sigma_yaw_deg=0.0))
    np.testing.assert_array_equal(np.asarray(zero_pose), np.tile(np.asarray(pose), (4, 1)))
    for mode in ("bilinear", "nearest"):
        np.testing.assert_array_equal(np.asarray(_shift(jax.random.key(3), depth, 0.0, mode)), np.asarray(depth))
