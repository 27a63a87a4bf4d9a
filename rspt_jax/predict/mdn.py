"""MDN-RNN trajectory predictor TP (paper §Structure-aware Trajectory Prediction, Eq. 1).

``tau^1_{t+1:t+F} = TP(E_map(M^0_t), E_traj(tau^1_{t-H+1:t}))``:

- ``MapEncoder`` (E_map, :mod:`rspt_jax.layers`, shared with the policy): a strided CNN over the
  tracker-centric 40 x 40 x 2 grid map (occupancy probability, observed mask) -> a feature
  vector; here with the occupancy centred (2 p - 1).
- ``SeqEncoder`` (E_traj, :mod:`rspt_jax.layers`): an LSTM over a masked sequence. Masking is done by input
  features: every step is fed ``[values * m, m]`` with m in {0, 1}, so invalid rows (which may
  hold garbage) cannot influence the output, yet the LSTM still sees *when* the target was
  missing (gaps and staleness of the last sighting), which skipping the carry update would
  hide. The policy reuses both encoders with its own parameters (the paper's E'_map,
  E'_traj).
- :class:`RecurrentDecoder`: an LSTM unrolled for F steps from a carry initialised by the
  context vector, the context (and a one-hot of the step index) fed at every step.
- :class:`MDNRNN`: for every future step K mixture logits, means and stds of (x, y). Means are
  offsets (scaled by ``pos_scale``) from the *anchor*, the most recent valid history position
  (0 when none is valid); history inputs are also expressed relative to the anchor, and the
  anchor itself is part of the context (the map is not translation invariant).
  std = min(std_min + softplus(raw), std_max) metres.

Also here: :class:`PredictorConfig` (shared by the MDN, Kalman-filter and regression
predictors) and the common :class:`Predictor` interface.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, ClassVar

import flax.linen as nn
import jax
import jax.numpy as jnp
from tyro.conf import Suppress

from rspt_jax.layers import ConvConfig, MapEncoder, SeqEncoder
from rspt_jax.predict import registry
from rspt_jax.predict.gmm import GMM
from rspt_jax.ranges import POS, Range


@dataclasses.dataclass(frozen=True)
class PredictorConfig:
    """Configuration of the trajectory predictor and of its supervised training.

    Attributes:
        kind: a registered predictor (:mod:`rspt_jax.predict.registry`): "mdn" (MDN-RNN, the
            paper's PT), "kf" (constant-velocity Kalman filter, the paper's RSPT(KF)) or
            "regression" (encoders + decoder, one fixed-std component; the paper's "simple
            regression").
        history_len: H, past positions fed to the predictor. Default 10 (docs/design.md; the paper
            leaves it open).
        future_len: F, predicted future steps. Default 10 (docs/design.md).
        num_components: K, mixture components per future step of the MDN. Default 5
            (docs/design.md). The KF and regression predictors always output K = 1.
        map_cells: side of the square grid map in cells. Default 40 (paper: 40 x 40, 0.5 m).
        map_in_channels: channels of the grid map. Default 2 (occupancy prob., observed mask).
        map_channels: output channels of the stride-2 3x3 convolutions of E_map.
            Default (16, 32, 32): 40 -> 20 -> 10 -> 5 cells; our choice, the paper gives none.
        map_features: size of the E_map feature vector. Default 128 (our choice).
        traj_hidden: LSTM size of E_traj. Default 64 (our choice).
        decoder_hidden: LSTM size of the decoder. Default 128 (our choice).
        pos_scale: metres per unit of network input/output position. Default 5 m (a quarter
            of the 20 m map width, so inputs are O(1)).
        std_min: lower bound of predicted stds, metres. Default 0.05 m (a tenth of a cell;
            keeps the NLL bounded on noise-free ground truth).
        std_max: upper bound of predicted stds, metres. Default 10 m (half the map width).
        regression_std: fixed std of the regression predictor's single component, metres.
            Default 0.5 m (one map cell); NLL with a fixed std is MSE / (2 std^2) + const.
        dt: control step, seconds. Default 0.1 s (docs/design.md, 10 Hz).
        kf_accel_std: KF process noise, std of the white-noise acceleration, m/s^2
            (filterpy ``Q_discrete_white_noise`` with var = kf_accel_std^2). Default 1.0
            (the target changes speed by up to ~1.2 m/s within about a second).
        kf_meas_std: KF measurement noise std of x and y, metres. Default 0.3 m (localisation
            from bbox + depth; our choice).
        kf_init_pos_std: KF prior std of the position (prior mean 0), metres. Default 10 m
            (the map half-width: uninformative).
        kf_init_vel_std: KF prior std of the velocity (prior mean 0), m/s. Default 1.5 m/s
            (about the fastest agent speed).
        learning_rate: Adam step size of the predictor's own optimizer. Default 3e-4 (our
            choice; the paper gives none).
        max_grad_norm: global-norm gradient clip. Default 1.0 (our choice).
        conv: how E_map computes its convolutions (``layers.ConvConfig``; set from
            ``TrainConfig.conv``, not a flag of its own; E_map computes in float32 whatever
            its dtype says).
    """

    kind: str = "mdn"
    history_len: int = 10
    future_len: int = 10
    num_components: int = 5
    map_cells: int = 40
    map_in_channels: int = 2
    map_channels: tuple[int, ...] = (16, 32, 32)
    map_features: int = 128
    traj_hidden: int = 64
    decoder_hidden: int = 128
    pos_scale: float = 5.0
    std_min: float = 0.05
    std_max: float = 10.0
    regression_std: float = 0.5
    dt: float = 0.1
    kf_accel_std: float = 1.0
    kf_meas_std: float = 0.3
    kf_init_pos_std: float = 10.0
    kf_init_vel_std: float = 1.5
    learning_rate: float = 3e-4
    max_grad_norm: float = 1.0
    conv: Suppress[ConvConfig] = ConvConfig()

    #: allowed values of the float fields and the ints that may be < 1 (rspt_jax.ranges; train.py checks them)
    RANGES: ClassVar[dict[str, Range]] = {k: POS for k in (
        "pos_scale", "std_min", "std_max", "regression_std", "dt", "kf_accel_std", "kf_meas_std", "kf_init_pos_std",
        "kf_init_vel_std", "learning_rate", "max_grad_norm")}

    def __post_init__(self):
        registry.get(self.kind)  # a registered kind (rspt_jax/predict/registry.py)


@dataclasses.dataclass(frozen=True)
class Predictor:
    """Common interface of the MDN, KF and regression trajectory predictors.

    Attributes:
        config: the :class:`PredictorConfig` it was built from.
        init: ``init(key) -> params`` (an empty dict for the KF); jitted.
        predict: ``predict(params, grid_map (B, 40, 40, 2), history (B, H, 2),
            history_mask (B, H) bool) -> GMM`` with batch (B,), F steps and K components
            (K = 1 for KF and regression). Pure and jittable.
    """

    config: PredictorConfig
    init: Callable[[jax.Array], Any]
    predict: Callable[[Any, jax.Array, jax.Array, jax.Array], GMM]


class RecurrentDecoder(nn.Module):
    """LSTM decoder unrolled ``steps`` times: context (B, C) -> outputs (B, steps, out_dim).

    The carry is initialised from the context (tanh dense layers); every step gets the
    context and a one-hot of its index as input; a linear head maps each hidden state to
    ``out_dim`` raw outputs.

    Attributes:
        steps: number of decoded steps (F).
        out_dim: raw outputs per step.
        hidden: LSTM size.
    """

    steps: int
    out_dim: int
    hidden: int = 128

    @nn.compact
    def __call__(self, context: jax.Array) -> jax.Array:
        b = context.shape[0]
        c0 = jnp.tanh(nn.Dense(self.hidden, name="init_c")(context))
        h0 = jnp.tanh(nn.Dense(self.hidden, name="init_h")(context))
        step_id = jnp.broadcast_to(jnp.eye(self.steps, dtype=context.dtype), (b, self.steps, self.steps))
        inputs = jnp.concatenate(
            [jnp.broadcast_to(context[:, None], (b, self.steps, context.shape[-1])), step_id], axis=-1)
        out = nn.RNN(nn.OptimizedLSTMCell(self.hidden), unroll=self.steps)(inputs, initial_carry=(c0, h0))
        return nn.Dense(self.out_dim, name="head")(out)


def last_valid(history: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Most recent valid row of each history: (anchor (B, 2), any_valid (B,) bool).

    The anchor is 0 where no row is valid.
    """
    m = mask.astype(bool)
    h = m.shape[-1]
    idx = h - 1 - jnp.argmax(m[..., ::-1], axis=-1)
    anchor = jnp.take_along_axis(history, idx[..., None, None], axis=-2)[..., 0, :]
    anyv = jnp.any(m, axis=-1)
    return jnp.where(anyv[..., None], anchor, 0.0), anyv


class ContextEncoder(nn.Module):
    """E_map and E_traj of TP, joined: (map, history, mask) -> (context (B, C), anchor (B, 2)).

    context = [E_map(map), E_traj((history - anchor)/pos_scale, mask), anchor/pos_scale,
    any_valid].
    """

    cfg: PredictorConfig

    @nn.compact
    def __call__(self, grid_map, history, mask):
        cfg = self.cfg
        anchor, anyv = last_valid(history, mask)
        rel = (history - anchor[:, None]) / cfg.pos_scale
        fm = MapEncoder(cfg.map_channels, cfg.map_features, ConvConfig(cfg.conv.impl), centre_occupancy=True,
                        name="E_map")(grid_map)
        ft = SeqEncoder(cfg.traj_hidden, name="E_traj")(rel, mask)
        ctx = jnp.concatenate(
            [fm, ft, anchor / cfg.pos_scale, anyv[:, None].astype(jnp.float32)], axis=-1)
        return ctx, anchor


class MDNRNN(nn.Module):
    """MDN-RNN TP: (map (B,S,S,2), history (B,H,2), mask (B,H)) -> GMM (B, F, K)."""

    cfg: PredictorConfig

    @nn.compact
    def __call__(self, grid_map, history, mask) -> GMM:
        cfg = self.cfg
        k, f = cfg.num_components, cfg.future_len
        ctx, anchor = ContextEncoder(cfg, name="encoder")(grid_map, history, mask)
        raw = RecurrentDecoder(f, 5 * k, cfg.decoder_hidden, name="decoder")(ctx)
        logits = raw[..., :k]
        mean = anchor[:, None, None] + cfg.pos_scale * raw[..., k:3 * k].reshape(raw.shape[:2] + (k, 2))
        std_raw = raw[..., 3 * k:].reshape(raw.shape[:2] + (k, 2))
        std = jnp.minimum(cfg.std_min + jax.nn.softplus(std_raw), cfg.std_max)
        return GMM(logits=logits, mean=mean, std=std)


def dummy_inputs(cfg: PredictorConfig, batch: int = 1):
    """Zero (map, history, mask) of the right shapes, for ``init``."""
    return (jnp.zeros((batch, cfg.map_cells, cfg.map_cells, cfg.map_in_channels), jnp.float32),
            jnp.zeros((batch, cfg.history_len, 2), jnp.float32),
            jnp.ones((batch, cfg.history_len), bool))


def make_module_predictor(cfg: PredictorConfig, module: nn.Module) -> Predictor:
    """Wrap a linen module mapping (map, history, mask) -> GMM as a :class:`Predictor`."""

    @jax.jit
    def init(key):
        return module.init(key, *dummy_inputs(cfg))

    def predict(params, grid_map, history, history_mask):
        return module.apply(params, grid_map, history, history_mask)

    return Predictor(config=cfg, init=init, predict=predict)


def make_mdn_predictor(cfg: PredictorConfig) -> Predictor:
    """The MDN-RNN predictor (K = cfg.num_components components per step)."""
    return make_module_predictor(cfg, MDNRNN(cfg))
