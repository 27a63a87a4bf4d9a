"""Supervised training of the trajectory predictor, and training windows cut from rollouts.

The MDN-RNN TP of Eq. 1 is trained by the negative log-likelihood of the real future target
positions collected in the RL rollouts (docs/design.md), with its own Adam optimizer and global
gradient-norm clipping. The regression predictor is trained by the same NLL (with its fixed
std, that is MSE); the KF predictor has no parameters, its "update" only reports metrics.

:func:`cut_windows` turns a rollout into :class:`PredictionBatch` windows: for every step t
and env n, the H positions up to t and the F positions after t, all expressed in the tracker
frame at step t and masked at episode boundaries and at the ends of the rollout.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from rspt_jax.predict import gmm as gmm_lib
from rspt_jax.predict.mdn import Predictor, PredictorConfig


@struct.dataclass
class PredictionBatch:
    """Supervised examples for the trajectory predictor (B examples, float32 unless noted).

    Fields:
        map: (B, 40, 40, 2) tracker-centric grid map at the current step t.
        history: (B, H, 2) target positions at t-H+1..t (oldest first) in the tracker frame
            at t, metres.
        history_mask: (B, H) bool, which history rows are valid.
        future: (B, F, 2) ground-truth target positions at t+1..t+F in the tracker frame at
            t, metres.
        future_mask: (B, F) bool, which future rows are valid.
    """

    map: jax.Array
    history: jax.Array
    history_mask: jax.Array
    future: jax.Array
    future_mask: jax.Array


@struct.dataclass
class PredictorTrainState:
    """Parameters and optimizer state of the predictor.

    Fields:
        params: predictor parameters (pytree; an empty dict for the KF).
        opt_state: optax state of :func:`make_optimizer`.
        step: () int32, number of updates done.
    """

    params: Any
    opt_state: Any
    step: jax.Array


def make_optimizer(cfg: PredictorConfig) -> optax.GradientTransformation:
    """Adam(cfg.learning_rate) after clipping the global gradient norm to cfg.max_grad_norm."""
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.learning_rate))


def init_train_state(cfg: PredictorConfig, predictor: Predictor, key: jax.Array) -> PredictorTrainState:
    """Fresh parameters and optimizer state."""
    params = predictor.init(key)
    return PredictorTrainState(params=params, opt_state=make_optimizer(cfg).init(params),
                               step=jnp.zeros((), jnp.int32))


def predict_batch(predictor: Predictor, params: Any, batch: PredictionBatch) -> gmm_lib.GMM:
    """The predictor's GMM (B, F, K) for a batch."""
    return predictor.predict(params, batch.map, batch.history, batch.history_mask)


def metrics_of(gmm: gmm_lib.GMM, batch: PredictionBatch) -> dict[str, jax.Array]:
    """Scalar metrics of a prediction against the batch's future.

    nll: masked mean NLL per (example, valid step), log(1/m^2) units negated.
    ade, fde: displacement errors (m) of :func:`gmm.mode` (see :func:`gmm.ade_fde`).
    min_ade, min_fde: best of the K component trajectories.
    """
    ade, fde = gmm_lib.ade_fde(gmm_lib.mode(gmm), batch.future, batch.future_mask)
    min_ade, min_fde = gmm_lib.best_of_k_ade_fde(gmm_lib.component_trajectories(gmm),
                                                 batch.future, batch.future_mask)
    return {"nll": gmm_lib.nll(gmm, batch.future, batch.future_mask), "ade": ade, "fde": fde,
            "min_ade": min_ade, "min_fde": min_fde}


def make_update(cfg: PredictorConfig, predictor: Predictor) -> Callable[
        [PredictorTrainState, PredictionBatch], tuple[PredictorTrainState, dict[str, jax.Array]]]:
    """``update(state, batch) -> (state, metrics)``: one Adam step on the masked NLL.

    Metrics (of the parameters before the step): those of :func:`metrics_of` and
    ``grad_norm`` (before clipping). Pure; jit it (or call it inside a jitted loop).
    """
    opt = make_optimizer(cfg)

    def loss(params, batch):
        g = predict_batch(predictor, params, batch)
        return gmm_lib.nll(g, batch.future, batch.future_mask), g

    def update(state: PredictorTrainState, batch: PredictionBatch):
        (_, g), grads = jax.value_and_grad(loss, has_aux=True)(state.params, batch)
        updates, opt_state = opt.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        metrics = metrics_of(jax.lax.stop_gradient(g), batch)
        metrics["grad_norm"] = optax.tree.norm(grads)
        return PredictorTrainState(params=params, opt_state=opt_state, step=state.step + 1), metrics

    return update


def to_tracker_frame(points: jax.Array, pose: jax.Array) -> jax.Array:
    """World points (..., 2) -> tracker frame (x forward, y left) of ``pose`` (..., 3).

    ``pose`` = (x, y, yaw) of the tracker in the world, yaw in radians counter-clockwise
    from world +x. Returns ``R(-yaw) (points - pose[:2])``.
    """
    d = points - pose[..., :2]
    c, s = jnp.cos(pose[..., 2]), jnp.sin(pose[..., 2])
    return jnp.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def cut_windows(target_world: jax.Array, tracker_pose: jax.Array, maps: jax.Array,
                done: jax.Array, history_len: int, future_len: int,
                history_world: jax.Array | None = None,
                history_valid: jax.Array | None = None) -> PredictionBatch:
    """Cut one window per (step, env) out of a rollout of T steps and N envs.

    Args:
        target_world: (T, N, 2) ground-truth target positions in the world frame, metres,
            at steps 0..T-1.
        tracker_pose: (T, N, 3) tracker poses (x, y, yaw) in the world at the same steps.
        maps: (T, N, S, S, C) the tracker-centric map at each step.
        done: (T, N) bool; ``done[t, n]`` means step t is the *last* step of an episode of
            env n, so step t+1 starts a new one (the usual auto-reset rollout convention:
            the transition taken at t ended the episode).
        history_len, future_len: H and F.
        history_world: optional (T, N, 2) world positions to use for the history instead
            of ``target_world`` (e.g. the localised, noisy positions the predictor sees at
            run time). The future is always ``target_world``.
        history_valid: optional (T, N) bool, which history positions are observed (e.g. the
            target was detected); default all True.

    Returns:
        A :class:`PredictionBatch` of B = T*N windows, ordered t-major (b = t*N + n).
        For window (t, n):
          history[h] = history_world[t-H+1+h, n], future[f] = target_world[t+1+f, n],
          both mapped by :func:`to_tracker_frame` with ``tracker_pose[t, n]``;
          a row at step s is valid iff 0 <= s < T, s is in the same episode as t
          (no ``done`` at any step in [min(s,t), max(s,t)) ), and, for history rows,
          ``history_valid[s, n]``. Invalid rows hold 0. map = maps[t, n].
        Steps before the rollout (a history reaching into the previous rollout) and after
        it (a future beyond T-1) are simply masked.
    """
    t_len, n_env = done.shape
    if history_world is None:
        history_world = target_world
    if history_valid is None:
        history_valid = jnp.ones((t_len, n_env), bool)
    done_i = done.astype(jnp.int32)
    episode = jnp.cumsum(done_i, axis=0) - done_i
    offsets = jnp.arange(-(history_len - 1), future_len + 1)
    steps = jnp.arange(t_len)[:, None] + offsets[None, :]
    in_range = (steps >= 0) & (steps < t_len)
    sc = jnp.clip(steps, 0, t_len - 1)
    same = episode[sc] == episode[:, None, :]
    valid = in_range[..., None] & same
    pose = tracker_pose[:, None]
    hist = to_tracker_frame(history_world[sc[:, :history_len]], pose)
    fut = to_tracker_frame(target_world[sc[:, history_len:]], pose)
    hmask = valid[:, :history_len] & history_valid[sc[:, :history_len]].astype(bool)
    fmask = valid[:, history_len:]
    hist = jnp.where(hmask[..., None], hist, 0.0)
    fut = jnp.where(fmask[..., None], fut, 0.0)

    def flat(x):
        x = jnp.swapaxes(x, 1, 2)
        return x.reshape((t_len * n_env,) + x.shape[2:])

    return PredictionBatch(map=maps.reshape((t_len * n_env,) + maps.shape[2:]),
                           history=flat(hist), history_mask=flat(hmask),
                           future=flat(fut), future_mask=flat(fmask))


def sample_windows(key: jax.Array, size: int, target_world: jax.Array, tracker_pose: jax.Array,
                   maps: jax.Array, done: jax.Array, history_len: int, future_len: int,
                   history_world: jax.Array | None = None, history_valid: jax.Array | None = None,
                   shards: int = 1) -> PredictionBatch:
    """``size`` distinct windows of :func:`cut_windows` (same arguments, (T, N, ...)), drawn
    with ``key``. With ``shards`` S > 1 the N envs are S blocks of N / S and each block gives
    ``size / S`` of its own windows (keys ``split(key, S)``; block s fills rows
    [s size / S, (s+1) size / S)): where the env axis is sharded over S devices, no device
    reads another's rollout (``ppo.ppo_update``'s ``shards`` likewise)."""
    def one(tw, tp, m, d, hw, hv, k, n):
        w = cut_windows(tw, tp, m, d, history_len, future_len, history_world=hw, history_valid=hv)
        idx = jax.random.choice(k, w.future_mask.shape[0], (n,), replace=False)
        return jax.tree_util.tree_map(lambda x: x[idx], w)

    if size % shards or done.shape[1] % shards:
        raise ValueError(f"sample_windows: {size} windows and {done.shape[1]} envs must both split into {shards} blocks")
    args = (target_world, tracker_pose, maps, done, history_world, history_valid)  # None: cut_windows' defaults
    if shards == 1:
        return one(*args, key, size)
    blocks = [None if x is None else jnp.swapaxes(x.reshape((x.shape[0], shards, -1) + x.shape[2:]), 0, 1)
              for x in args]
    out = jax.vmap(lambda *a: one(*a, size // shards))(*blocks, jax.random.split(key, shards))
    return jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), out)
