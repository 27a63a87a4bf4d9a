"""Constant-velocity Kalman filter predictor: the paper's RSPT(KF) ablation.

The paper replaces the MDN-RNN PT module (Eq. 1) by an off-the-shelf linear Kalman filter
that forecasts the target from its past positions only (no map). Here:

- state s = [x, y, vx, vy] (metres, m/s) in the *current* tracker frame — the history is
  already re-expressed in that frame, so the filter runs there;
- transition s' = A s with A = [[I, dt I], [0, I]], process noise Q = filterpy's
  ``Q_discrete_white_noise(dim=2, dt, var=kf_accel_std^2, block_size=2,
  order_by_dim=False)`` (piecewise white-noise acceleration);
- measurement z = [x, y] + N(0, kf_meas_std^2 I);
- prior at the oldest history row: mean 0, cov diag(kf_init_pos_std^2 (x2),
  kf_init_vel_std^2 (x2));
- row 0: update; rows 1..H-1: predict, then update if the row is valid (an invalid row is a
  predict-only step); the update uses the Joseph form (as filterpy does);
- forecast: F further predict steps from the filtered state at the current step; future
  step f is a one-component GMM with the predicted position mean and std
  sqrt(diag(P)[:2]) clipped to [std_min, std_max].

Everything is ``lax.scan`` over time and ``vmap`` over the batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rspt_jax.predict.gmm import GMM
from rspt_jax.predict.mdn import Predictor, PredictorConfig


def cv_model(cfg: PredictorConfig) -> tuple[jax.Array, ...]:
    """Matrices of the constant-velocity model: (A (4,4), Hm (2,4), Q (4,4), R (2,2),
    x0 (4,), P0 (4,4)), float32, state order [x, y, vx, vy]."""
    dt = cfg.dt
    i2 = jnp.eye(2, dtype=jnp.float32)
    z2 = jnp.zeros((2, 2), jnp.float32)
    a = jnp.block([[i2, dt * i2], [z2, i2]])
    hm = jnp.concatenate([i2, z2], axis=1)
    q1 = jnp.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]], jnp.float32) * cfg.kf_accel_std**2
    q = jnp.kron(q1, i2)
    r = cfg.kf_meas_std**2 * i2
    x0 = jnp.zeros(4, jnp.float32)
    p0 = jnp.diag(jnp.array([cfg.kf_init_pos_std**2] * 2 + [cfg.kf_init_vel_std**2] * 2,
                            jnp.float32))
    return a, hm, q, r, x0, p0


def kf_filter(cfg: PredictorConfig, history: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Filter one history: (history (H, 2), mask (H,)) -> (mean (4,), cov (4, 4)) at row H-1."""
    a, hm, q, r, x0, p0 = cv_model(cfg)
    eye4 = jnp.eye(4, dtype=jnp.float32)

    def step(carry, inp):
        x, p = carry
        z, valid, do_predict = inp
        x = jnp.where(do_predict, a @ x, x)
        p = jnp.where(do_predict, a @ p @ a.T + q, p)
        s = hm @ p @ hm.T + r
        gain = jnp.linalg.solve(s, hm @ p).T
        ikh = eye4 - gain @ hm
        xu = x + gain @ (z - hm @ x)
        pu = ikh @ p @ ikh.T + gain @ r @ gain.T
        x = jnp.where(valid, xu, x)
        p = jnp.where(valid, pu, p)
        return (x, p), None

    z = jnp.where(mask[:, None], history, 0.0).astype(jnp.float32)
    do_predict = jnp.arange(history.shape[0]) > 0
    (x, p), _ = jax.lax.scan(step, (x0, p0), (z, mask.astype(bool), do_predict))
    return x, p


def kf_forecast(cfg: PredictorConfig, x: jax.Array, p: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Predict F steps ahead: -> (means (F, 4), covs (F, 4, 4)) for steps t+1..t+F."""
    a, _, q, _, _, _ = cv_model(cfg)

    def step(carry, _):
        x, p = carry
        x = a @ x
        p = a @ p @ a.T + q
        return (x, p), (x, p)

    _, (xs, ps) = jax.lax.scan(step, (x, p), None, length=cfg.future_len)
    return xs, ps


def kf_predict(cfg: PredictorConfig, history: jax.Array, mask: jax.Array) -> GMM:
    """Batched KF prediction: history (B, H, 2), mask (B, H) -> GMM (B, F, K=1)."""

    def one(h, m):
        xs, ps = kf_forecast(cfg, *kf_filter(cfg, h, m))
        var = jnp.diagonal(ps, axis1=-2, axis2=-1)[:, :2]
        std = jnp.clip(jnp.sqrt(var), cfg.std_min, cfg.std_max)
        return xs[:, None, :2], std[:, None, :]

    mean, std = jax.vmap(one)(history, mask.astype(bool))
    return GMM(logits=jnp.zeros(mean.shape[:-1], jnp.float32), mean=mean, std=std)


def make_kf_predictor(cfg: PredictorConfig) -> Predictor:
    """The KF predictor: empty params, ignores the map."""

    def init(key):
        del key
        return {}

    def predict(params, grid_map, history, history_mask):
        del params, grid_map
        return kf_predict(cfg, history, history_mask)

    return Predictor(config=cfg, init=init, predict=predict)
