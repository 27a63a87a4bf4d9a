"""Per-step Gaussian mixtures over future target positions, and their metrics.

The trajectory predictor TP of RSPT (paper §Structure-aware Trajectory Prediction, Eq. 1,
``tau^1_{t+1:t+F} = TP(E_map(M^0_t), E_traj(tau^1_{t-H+1:t}))``) outputs, for each future
step f = 1..F, the weights, means and (diagonal) standard deviations of K Gaussian "cores"
over the relative coordinates (x, y) of the target in the current tracker frame. This
module holds that output (:class:`GMM`) and everything computed from it:

- :func:`log_prob` / :func:`nll`: the MDN training loss, the negative log-likelihood
  ``-log sum_k pi_{f,k} N(xy_f; mu_{f,k}, diag(sigma_{f,k}^2))`` (log-sum-exp, stable);
- :func:`sample`, :func:`mode`, :func:`mean_trajectory`, :func:`component_trajectories`;
- :func:`density_on_grid`: the probability mass of the predicted distribution in each cell
  of the 40 x 40 tracker-centric map (the green area of the paper's Fig. 5);
- :func:`ade_fde`, :func:`best_of_k_ade_fde`: displacement errors;
- :func:`as_features`: the mixture flattened per step, the input of the policy's E'_traj.

Every function works on arbitrary leading batch dimensions ``...``; K = 1 (Kalman filter,
regression) is an ordinary mixture with one component.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

LOG_2PI = math.log(2.0 * math.pi)
DEFAULT_STD_MIN = 1e-3
"""Lower clip of the std in :func:`log_prob` (m); keeps the density finite."""
DEFAULT_STD_MAX = 1e3
"""Upper clip of the std in :func:`log_prob` (m)."""


@struct.dataclass
class GMM:
    """Independent per-step 2-D Gaussian mixtures with diagonal covariance.

    Fields (``...`` = batch dims, F future steps, K components, all float32):
        logits: (..., F, K) unnormalised log mixture weights; the weights are
            ``softmax(logits, -1)``.
        mean: (..., F, K, 2) component means (x, y) in the current tracker frame, metres.
        std: (..., F, K, 2) component standard deviations of x and y, metres (> 0).
    """

    logits: jax.Array
    mean: jax.Array
    std: jax.Array

    @property
    def weights(self) -> jax.Array:
        """Mixture weights (..., F, K), summing to 1 over K."""
        return jax.nn.softmax(self.logits, axis=-1)

    @property
    def num_components(self) -> int:
        """K."""
        return self.logits.shape[-1]

    @property
    def num_steps(self) -> int:
        """F."""
        return self.logits.shape[-2]


def component_log_prob(gmm: GMM, xy: jax.Array, std_min: float = DEFAULT_STD_MIN,
                       std_max: float = DEFAULT_STD_MAX) -> jax.Array:
    """Log density of each component, (..., F, K), at ``xy`` (..., F, 2); std clipped."""
    std = jnp.clip(gmm.std, std_min, std_max)
    z = (xy[..., None, :] - gmm.mean) / std
    return -0.5 * jnp.sum(z * z, axis=-1) - jnp.sum(jnp.log(std), axis=-1) - LOG_2PI


def log_prob(gmm: GMM, xy: jax.Array, std_min: float = DEFAULT_STD_MIN,
             std_max: float = DEFAULT_STD_MAX) -> jax.Array:
    """Log mixture density (..., F) of the positions ``xy`` (..., F, 2), in log(1/m^2).

    ``log sum_k softmax(logits)_k N(xy; mean_k, diag(std_k^2))`` by log-sum-exp, with the
    std clipped to [std_min, std_max] metres.
    """
    log_w = jax.nn.log_softmax(gmm.logits, axis=-1)
    return jax.nn.logsumexp(log_w + component_log_prob(gmm, xy, std_min, std_max), axis=-1)


def nll(gmm: GMM, future: jax.Array, future_mask: jax.Array,
        std_min: float = DEFAULT_STD_MIN, std_max: float = DEFAULT_STD_MAX) -> jax.Array:
    """Masked mean negative log-likelihood (scalar) over all valid (sample, step) pairs.

    Args:
        future: (..., F, 2) ground-truth future positions.
        future_mask: (..., F) bool/{0,1}; invalid steps contribute nothing (their positions
            may be garbage). Returns 0 when no step is valid.
    """
    m = future_mask.astype(jnp.float32)
    lp = log_prob(gmm, jnp.where(m[..., None] > 0, future, 0.0), std_min, std_max)
    return -jnp.sum(jnp.where(m > 0, lp, 0.0)) / jnp.maximum(jnp.sum(m), 1.0)


def sample(key: jax.Array, gmm: GMM, n: int) -> jax.Array:
    """Draw ``n`` trajectories, (n, ..., F, 2).

    The mixture is per step: at every future step a component is drawn independently from
    that step's weights, then a Gaussian sample from it. Consecutive points of one sampled
    trajectory therefore need not come from the same component (the model says nothing
    about the correlation between steps).
    """
    k_cat, k_norm = jax.random.split(key)
    shape = (n,) + gmm.logits.shape[:-1]
    comp = jax.random.categorical(k_cat, gmm.logits, axis=-1, shape=shape)
    idx = comp[..., None, None]
    mean = jnp.take_along_axis(jnp.broadcast_to(gmm.mean, (n,) + gmm.mean.shape), idx, axis=-2)
    std = jnp.take_along_axis(jnp.broadcast_to(gmm.std, (n,) + gmm.std.shape), idx, axis=-2)
    eps = jax.random.normal(k_norm, shape + (2,), dtype=gmm.mean.dtype)
    return mean[..., 0, :] + std[..., 0, :] * eps


def mode(gmm: GMM) -> jax.Array:
    """Per step, the mean of the heaviest component, (..., F, 2) (the usual MDN "mode")."""
    k = jnp.argmax(gmm.logits, axis=-1)
    return jnp.take_along_axis(gmm.mean, k[..., None, None], axis=-2)[..., 0, :]


def mean_trajectory(gmm: GMM) -> jax.Array:
    """Per step, the mixture mean ``sum_k w_k mean_k``, (..., F, 2)."""
    return jnp.sum(gmm.weights[..., None] * gmm.mean, axis=-2)


def component_trajectories(gmm: GMM) -> jax.Array:
    """The K component means as K candidate trajectories, (K, ..., F, 2).

    Component k at step f and at step f+1 are not linked by the model; this is only the
    natural way to obtain K candidates for :func:`best_of_k_ade_fde`.
    """
    return jnp.moveaxis(gmm.mean, -2, 0)


def as_features(gmm: GMM) -> jax.Array:
    """Per-step features (..., F, 5K): [weights (K), mean x, y (2K), std x, y (2K)]."""
    lead = gmm.mean.shape[:-2]
    return jnp.concatenate(
        [gmm.weights, gmm.mean.reshape(lead + (-1,)), gmm.std.reshape(lead + (-1,))], axis=-1)


def density_on_grid(gmm: GMM, step: int | None = None, n_cells: int = 40,
                    cell_size: float = 0.5, origin: float = -10.0) -> jax.Array:
    """Probability mass of the predicted position in each map cell, (..., n_cells, n_cells).

    Cell [i, j] covers ego x in [origin + i*cell_size, origin + (i+1)*cell_size) and ego y
    likewise with j (the grid-map convention). The mass of a diagonal Gaussian in a cell is
    exact (product of normal-CDF differences), so narrow components are not missed.

    Args:
        gmm: mixture with batch dims ``...`` and F steps.
        step: future step index in [0, F) to show, or None for the average over all F steps
            (each step's distribution weighted 1/F: the whole predicted trajectory).
    Returns:
        float32 masses in [0, 1]; they sum to at most 1 (less where mass falls off the map).
    """
    edges = origin + cell_size * jnp.arange(n_cells + 1, dtype=jnp.float32)

    def axis_mass(mu, sd):
        cdf = jax.scipy.special.ndtr((edges - mu[..., None]) / sd[..., None])
        return cdf[..., 1:] - cdf[..., :-1]

    mx = axis_mass(gmm.mean[..., 0], gmm.std[..., 0])
    my = axis_mass(gmm.mean[..., 1], gmm.std[..., 1])
    per_step = jnp.einsum("...k,...ki,...kj->...ij", gmm.weights, mx, my)
    if step is None:
        return jnp.mean(per_step, axis=-3)
    return per_step[..., step, :, :]


def _masked_errors(pred, future, mask):
    err = jnp.linalg.norm(pred - future, axis=-1)
    m = mask.astype(bool)
    return jnp.where(m, err, 0.0), m


def ade_fde(pred: jax.Array, future: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Average and final displacement error (metres) of one trajectory per sample.

    Args:
        pred, future: (..., F, 2).
        mask: (..., F) validity of the future steps.
    Returns:
        ade: mean Euclidean error over all valid (sample, step) pairs.
        fde: mean error at the last step F over the samples whose step F is valid (a
            future cut by an episode end does not count towards FDE).
        Both 0 when nothing is valid.
    """
    err, m = _masked_errors(pred, future, mask)
    ade = jnp.sum(err) / jnp.maximum(jnp.sum(m), 1)
    fde = jnp.sum(err[..., -1]) / jnp.maximum(jnp.sum(m[..., -1]), 1)
    return ade, fde


def best_of_k_ade_fde(candidates: jax.Array, future: jax.Array,
                      mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """minADE / minFDE over S candidate trajectories per sample.

    Args:
        candidates: (S, ..., F, 2), e.g. :func:`sample` output or
            :func:`component_trajectories`.
        future: (..., F, 2); mask: (..., F).
    Returns:
        min_ade: mean over samples with >= 1 valid step of min_s (per-sample ADE of s).
        min_fde: mean over samples whose step F is valid of min_s (error of s at step F).
    """
    err, m = _masked_errors(candidates, future[None], mask[None])
    n_valid = jnp.sum(m[0], axis=-1)
    per_ade = jnp.min(jnp.sum(err, axis=-1), axis=0) / jnp.maximum(n_valid, 1)
    has = n_valid > 0
    min_ade = jnp.sum(jnp.where(has, per_ade, 0.0)) / jnp.maximum(jnp.sum(has), 1)
    last = m[0][..., -1]
    per_fde = jnp.min(err[..., -1], axis=0)
    min_fde = jnp.sum(jnp.where(last, per_fde, 0.0)) / jnp.maximum(jnp.sum(last), 1)
    return min_ade, min_fde
