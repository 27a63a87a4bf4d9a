"""Regression trajectory predictor (the paper's "simple regression" alternative to MDN-RNN).

Same E_map / E_traj encoders and recurrent decoder as the MDN-RNN of Eq. 1, but the decoder
emits one position per future step: a single-component GMM (K = 1) with a fixed std
``cfg.regression_std``. Its NLL is ``|xy - mean|^2 / (2 std^2) + const``, so training it with
:func:`rspt_jax.predict.gmm.nll` is training it by mean squared error. The paper notes that
regression "can only model the average distribution of the trajectories".
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from rspt_jax.predict.gmm import GMM
from rspt_jax.predict.mdn import (ContextEncoder, Predictor, PredictorConfig, RecurrentDecoder,
                                  make_module_predictor)


class RegressionRNN(nn.Module):
    """(map (B,S,S,2), history (B,H,2), mask (B,H)) -> GMM (B, F, 1) with fixed std."""

    cfg: PredictorConfig

    @nn.compact
    def __call__(self, grid_map, history, mask) -> GMM:
        cfg = self.cfg
        ctx, anchor = ContextEncoder(cfg, name="encoder")(grid_map, history, mask)
        raw = RecurrentDecoder(cfg.future_len, 2, cfg.decoder_hidden, name="decoder")(ctx)
        mean = (anchor[:, None] + cfg.pos_scale * raw)[..., None, :]
        return GMM(logits=jnp.zeros(mean.shape[:-1], jnp.float32), mean=mean,
                   std=jnp.full(mean.shape, cfg.regression_std, jnp.float32))


def make_regression_predictor(cfg: PredictorConfig) -> Predictor:
    """The regression predictor (K = 1, fixed std)."""
    return make_module_predictor(cfg, RegressionRNN(cfg))
