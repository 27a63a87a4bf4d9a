"""Constant-velocity Kalman filter predictor vs filterpy.kalman.KalmanFilter."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from rspt_jax.predict import PredictorConfig, kalman, make_predictor

# moderate prior stds keep the float32 covariances within the 1e-5 tolerance
CFG = PredictorConfig(kind="kf", kf_accel_std=1.0, kf_meas_std=0.3, kf_init_pos_std=2.0,
                      kf_init_vel_std=1.0)
H, F = CFG.history_len, CFG.future_len

_filter = jax.jit(functools.partial(kalman.kf_filter, CFG))
_forecast = jax.jit(functools.partial(kalman.kf_forecast, CFG))
_PRED = make_predictor(CFG)
_predict = jax.jit(_PRED.predict)


def _filterpy(zs, valid, cfg=CFG):
    kf = KalmanFilter(dim_x=4, dim_z=2)
    dt = cfg.dt
    kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], float)
    kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=cfg.kf_accel_std**2, block_size=2,
                                  order_by_dim=False)
    kf.R = np.eye(2) * cfg.kf_meas_std**2
    kf.x = np.zeros((4, 1))
    kf.P = np.diag([cfg.kf_init_pos_std**2] * 2 + [cfg.kf_init_vel_std**2] * 2)
    for h, (z, v) in enumerate(zip(zs, valid)):
        if h > 0:
            kf.predict()
        if v:
            kf.update(z)
    x, p = kf.x[:, 0].copy(), kf.P.copy()
    fut = []
    for _ in range(F):
        kf.predict()
        fut.append((kf.x[:, 0].copy(), kf.P.copy()))
    return x, p, fut


def _track(rng):
    p0 = rng.uniform(-4, 4, 2)
    v = rng.uniform(-1.5, 1.5, 2)
    acc = rng.normal(0, 0.5, (H, 2))
    vel = v + np.cumsum(acc, 0) * CFG.dt
    pos = p0 + np.cumsum(vel, 0) * CFG.dt
    return pos + rng.normal(0, 0.3, (H, 2))


@pytest.mark.parametrize("valid", [
    [True] * H,
    [True, False, True, True, False, False, True, True, False, True],
    [False] * (H - 1) + [True],
    [False] * H,
    [True] * (H - 1) + [False],
])
def test_filter_and_forecast_match_filterpy(valid):
    rng = np.random.default_rng(sum(valid))
    zs = _track(rng)
    valid = np.array(valid)
    x_ref, p_ref, fut_ref = _filterpy(zs, valid)
    garbage = np.where(valid[:, None], zs, 1e4)
    x, p = _filter(jnp.asarray(garbage, jnp.float32), jnp.asarray(valid))
    np.testing.assert_allclose(np.asarray(x), x_ref, atol=1e-5)
    np.testing.assert_allclose(np.asarray(p), p_ref, atol=1e-5)
    xs, ps = _forecast(x, p)
    np.testing.assert_allclose(np.asarray(xs), np.stack([f[0] for f in fut_ref]), atol=1e-5)
    np.testing.assert_allclose(np.asarray(ps), np.stack([f[1] for f in fut_ref]), atol=1e-5)


def test_predictor_gmm_batched_and_masked():
    rng = np.random.default_rng(11)
    b = 6
    hist = np.stack([_track(rng) for _ in range(b)]).astype(np.float32)
    mask = rng.uniform(size=(b, H)) < 0.7
    mask[0] = False          # all invalid
    mask[1] = False
    mask[1, -1] = True       # one valid step
    mask[2] = True
    mask[2, 0] = False       # H-1 valid
    maps = rng.uniform(size=(b, 40, 40, 2)).astype(np.float32)
    g = _predict({}, maps, hist, mask)
    assert g.logits.shape == (b, F, 1) and g.mean.shape == (b, F, 1, 2) and g.std.shape == (b, F, 1, 2)
    assert np.all(np.isfinite(np.asarray(g.mean))) and np.all(np.asarray(g.std) >= CFG.std_min)
    g2 = _predict({}, maps * 0.0, np.where(mask[..., None], hist, -777.0).astype(np.float32), mask)
    np.testing.assert_array_equal(np.asarray(g.mean), np.asarray(g2.mean))
    np.testing.assert_array_equal(np.asarray(g.std), np.asarray(g2.std))
    for i in range(b):
        _, _, fut = _filterpy(hist[i].astype(np.float64), mask[i])
        np.testing.assert_allclose(np.asarray(g.mean[i, :, 0]), [f[0][:2] for f in fut], atol=1e-4)
        ref_std = np.clip([np.sqrt(np.diag(f[1])[:2]) for f in fut], CFG.std_min, CFG.std_max)
        np.testing.assert_allclose(np.asarray(g.std[i, :, 0]), ref_std, atol=1e-5)
    # no measurement: prior mean 0 and growing prior std
    np.testing.assert_array_equal(np.asarray(g.mean[0]), 0.0)


def test_constant_velocity_is_extrapolated():
    v = np.array([1.0, -0.5])
    hist = (np.arange(-H + 1, 1)[:, None] * CFG.dt * v + np.array([2.0, 1.0]))[None]
    cfg = PredictorConfig(kind="kf", kf_meas_std=0.01, kf_accel_std=0.01)
    g = jax.jit(make_predictor(cfg).predict)({}, jnp.zeros((1, 40, 40, 2)), jnp.asarray(hist, jnp.float32),
                                             jnp.ones((1, H), bool))
    expect = np.array([2.0, 1.0]) + np.arange(1, F + 1)[:, None] * CFG.dt * v
    np.testing.assert_allclose(np.asarray(g.mean[0, :, 0]), expect, atol=0.02)


def test_update_runs_with_empty_params_and_reports_metrics():
    from rspt_jax.predict import PredictionBatch, init_train_state, make_update
    v = np.array([1.0, 0.5], np.float32)
    steps = np.arange(-H + 1, F + 1)[:, None] * CFG.dt * v
    traj = np.broadcast_to(steps, (3, H + F, 2)).astype(np.float32)
    batch = PredictionBatch(map=np.zeros((3, 40, 40, 2), np.float32), history=traj[:, :H],
                            history_mask=np.ones((3, H), bool), future=traj[:, H:],
                            future_mask=np.ones((3, F), bool))
    state = init_train_state(CFG, _PRED, jax.random.key(0, impl="rbg"))
    state, metrics = jax.jit(make_update(CFG, _PRED))(state, batch)
    assert state.params == {} and int(state.step) == 1
    _, _, fut = _filterpy(traj[0, :H].astype(np.float64), np.ones(H, bool))
    err = np.linalg.norm(np.stack([f[0][:2] for f in fut]) - traj[0, H:], axis=-1)
    np.testing.assert_allclose(float(metrics["ade"]), err.mean(), rtol=1e-4)
    np.testing.assert_allclose(float(metrics["fde"]), err[-1], rtol=1e-4)
    assert np.isfinite(float(metrics["nll"]))
