"""Structure-aware trajectory prediction (paper §Structure-aware Trajectory Prediction, Eq. 1).

``tau^1_{t+1:t+F} = TP(E_map(M^0_t), E_traj(tau^1_{t-H+1:t}))``, behind one interface
(:class:`Predictor`, built by :func:`make_predictor`) with three registered kinds
(:mod:`rspt_jax.predict.registry`: what each reads, whether it learns):

- "mdn": the MDN-RNN of the paper (:mod:`rspt_jax.predict.mdn`), K components per step;
- "kf": constant-velocity Kalman filter, the paper's RSPT(KF) (:mod:`rspt_jax.predict.kalman`);
- "regression": same encoders, one fixed-std component (:mod:`rspt_jax.predict.regression`).

All output a :class:`GMM` (:mod:`rspt_jax.predict.gmm`); :mod:`rspt_jax.predict.trainer`
trains them by NLL and cuts training windows out of rollouts.
"""

from rspt_jax.predict import registry
from rspt_jax.predict.gmm import (GMM, ade_fde, as_features, best_of_k_ade_fde,
                                  component_trajectories, density_on_grid, log_prob,
                                  mean_trajectory, mode, nll, sample)
from rspt_jax.predict.kalman import kf_filter, kf_forecast, kf_predict, make_kf_predictor
from rspt_jax.predict.mdn import MDNRNN, Predictor, PredictorConfig, make_mdn_predictor
from rspt_jax.predict.regression import RegressionRNN, make_regression_predictor
from rspt_jax.predict.registry import PREDICTORS, PredictorSpec
from rspt_jax.predict.trainer import (PredictionBatch, PredictorTrainState, cut_windows,
                                      init_train_state, make_optimizer, make_update, metrics_of,
                                      sample_windows, to_tracker_frame)

# the predictors (README, "Extending": add a predictor)
registry.register(PredictorSpec("mdn", "MDN-RNN", make_mdn_predictor))
registry.register(PredictorSpec("kf", "KF (const. vel.)", make_kf_predictor, trainable=False, reads_map=False))
registry.register(PredictorSpec("regression", "Regression", make_regression_predictor))


def make_predictor(cfg: PredictorConfig) -> Predictor:
    """The predictor of kind ``cfg.kind`` (a registered one: :data:`PREDICTORS`)."""
    return registry.get(cfg.kind).make(cfg)


__all__ = [
    "GMM", "MDNRNN", "PREDICTORS", "PredictionBatch", "Predictor", "PredictorConfig", "PredictorSpec",
    "PredictorTrainState", "RegressionRNN", "ade_fde", "as_features",
    "best_of_k_ade_fde", "component_trajectories", "cut_windows", "density_on_grid",
    "init_train_state", "kf_filter", "kf_forecast", "kf_predict", "log_prob",
    "make_kf_predictor", "make_mdn_predictor", "make_optimizer", "make_predictor",
    "make_regression_predictor", "make_update", "mean_trajectory", "metrics_of", "mode",
    "nll", "sample", "sample_windows", "to_tracker_frame",
]
