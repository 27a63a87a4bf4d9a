"""GMM log-density, NLL, sampling, grid density and displacement metrics vs references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal, norm

from rspt_jax.predict import gmm as G


def _random_gmm(rng, lead, f, k, spread=3.0):
    logits = rng.normal(size=lead + (f, k)) * 2.0
    mean = rng.normal(size=lead + (f, k, 2)) * spread
    std = rng.uniform(0.1, 2.0, size=lead + (f, k, 2))
    return logits, mean, std


def _np_log_prob(logits, mean, std, xy):
    """Float64 reference: log sum_k w_k prod_d N(x_d; mu_kd, s_kd), naive."""
    w = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    z = (xy[..., None, :] - mean) / std
    dens = np.prod(np.exp(-0.5 * z**2) / (np.sqrt(2 * np.pi) * std), axis=-1)
    return np.log(np.sum(w * dens, axis=-1))


def _as_gmm(logits, mean, std):
    return G.GMM(logits=jnp.asarray(logits, jnp.float32), mean=jnp.asarray(mean, jnp.float32),
                 std=jnp.asarray(std, jnp.float32))


_log_prob = jax.jit(G.log_prob)
_nll = jax.jit(G.nll)
_density = jax.jit(G.density_on_grid, static_argnums=1)
_ade_fde = jax.jit(G.ade_fde)
_best_of_k = jax.jit(G.best_of_k_ade_fde)


@pytest.mark.parametrize("k", [1, 5])
def test_log_prob_and_nll_match_float64_numpy(k):
    rng = np.random.default_rng(k)
    logits, mean, std = _random_gmm(rng, (4, 3), 10, k)
    xy = rng.normal(size=(4, 3, 10, 2)) * 3.0
    ref = _np_log_prob(logits, mean, std, xy)
    got = np.asarray(_log_prob(_as_gmm(logits, mean, std), jnp.asarray(xy, jnp.float32)))
    # inputs are rounded to float32 before the JAX computation; compare on the same inputs
    ref32 = _np_log_prob(*(np.float32(a).astype(np.float64) for a in (logits, mean, std, xy)))
    np.testing.assert_allclose(got, ref32, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ref32, ref, rtol=1e-4)
    mask = rng.uniform(size=(4, 3, 10)) < 0.6
    xy_garbage = np.where(mask[..., None], xy, 1e6)
    got_nll = float(_nll(_as_gmm(logits, mean, std), jnp.asarray(xy_garbage, jnp.float32),
                         jnp.asarray(mask)))
    np.testing.assert_allclose(got_nll, -ref32[mask].mean(), rtol=1e-5)


def test_log_prob_single_component_matches_scipy():
    rng = np.random.default_rng(7)
    _, mean, std = _random_gmm(rng, (), 6, 1)
    xy = rng.normal(size=(6, 2))
    got = np.asarray(_log_prob(_as_gmm(np.zeros((6, 1)), mean, std), jnp.asarray(xy, jnp.float32)))
    ref = [multivariate_normal(mean[f, 0], np.diag(std[f, 0] ** 2)).logpdf(xy[f]) for f in range(6)]
    np.testing.assert_allclose(got, ref, rtol=1e-5)


def test_log_prob_is_stable_far_from_all_components():
    g = _as_gmm(np.zeros((1, 2)), np.zeros((1, 2, 2)), np.full((1, 2, 2), 0.05))
    lp = float(_log_prob(g, jnp.full((1, 2), 50.0))[0])
    ref = -0.5 * 2 * (50.0 / 0.05) ** 2 - 2 * np.log(0.05) - np.log(2 * np.pi)
    assert np.isfinite(lp)
    np.testing.assert_allclose(lp, ref, rtol=1e-5)


def test_nll_all_masked_is_zero():
    rng = np.random.default_rng(0)
    g = _as_gmm(*_random_gmm(rng, (2,), 10, 3))
    assert float(_nll(g, jnp.zeros((2, 10, 2)), jnp.zeros((2, 10), bool))) == 0.0


def test_sample_statistics_match_mixture():
    rng = np.random.default_rng(3)
    logits, mean, std = _random_gmm(rng, (2,), 3, 4, spread=2.0)
    g = _as_gmm(logits, mean, std)
    n = 200_000
    s = np.asarray(jax.jit(G.sample, static_argnums=2)(jax.random.key(0, impl="rbg"), g, n))
    assert s.shape == (n, 2, 3, 2)
    w = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    mix_mean = np.sum(w[..., None] * mean, axis=-2)
    mix_var = np.sum(w[..., None] * (std**2 + mean**2), axis=-2) - mix_mean**2
    np.testing.assert_allclose(s.mean(0), mix_mean, atol=0.03)
    np.testing.assert_allclose(s.std(0), np.sqrt(mix_var), rtol=0.02)
    np.testing.assert_allclose(np.asarray(G.mean_trajectory(g)), mix_mean, rtol=1e-5, atol=1e-6)


def test_mode_and_component_trajectories():
    logits = np.array([[[0.0, 3.0, 1.0], [2.0, 0.0, 1.0]]])
    mean = np.arange(12, dtype=np.float64).reshape(1, 2, 3, 2)
    g = _as_gmm(logits, mean, np.ones_like(mean))
    np.testing.assert_array_equal(np.asarray(G.mode(g)), [[mean[0, 0, 1], mean[0, 1, 0]]])
    ct = np.asarray(G.component_trajectories(g))
    assert ct.shape == (3, 1, 2, 2)
    np.testing.assert_array_equal(ct[2, 0], mean[0, :, 2])
    feats = np.asarray(G.as_features(g))
    assert feats.shape == (1, 2, 15)


def test_density_on_grid_cell_masses():
    # one component centred in cell (i=24, j=13): x = -10 + 24.25*0.5... cell centre
    cx, cy = -10 + 0.5 * 24 + 0.25, -10 + 0.5 * 13 + 0.25
    sx, sy = 0.7, 1.3
    g = _as_gmm(np.zeros((2, 1)), np.array([[[cx, cy]], [[cx + 3.0, cy]]]), np.array([[[sx, sy]]] * 2))
    d0 = np.asarray(_density(g, 0))
    assert d0.shape == (40, 40)
    edges = -10 + 0.5 * np.arange(41)
    mx = np.diff(norm.cdf(edges, cx, sx))
    my = np.diff(norm.cdf(edges, cy, sy))
    np.testing.assert_allclose(d0, np.outer(mx, my), atol=1e-6)
    assert np.unravel_index(np.argmax(d0), d0.shape) == (24, 13)
    d_all = np.asarray(_density(g))
    d1 = np.asarray(_density(g, 1))
    np.testing.assert_allclose(d_all, 0.5 * (d0 + d1), atol=1e-7)
    np.testing.assert_allclose(d_all.sum(), 1.0, atol=1e-4)


def test_ade_fde_known_answer():
    future = np.zeros((2, 3, 2))
    pred = np.zeros((2, 3, 2))
    pred[0, :, 0] = [1.0, 2.0, 3.0]
    pred[1, :, 1] = [4.0, 5.0, 100.0]
    mask = np.array([[True, True, True], [True, True, False]])
    ade, fde = _ade_fde(jnp.asarray(pred), jnp.asarray(future), jnp.asarray(mask))
    np.testing.assert_allclose(float(ade), (1 + 2 + 3 + 4 + 5) / 5)
    np.testing.assert_allclose(float(fde), 3.0)


def test_best_of_k_known_answer():
    future = np.zeros((2, 2, 2))
    cands = np.zeros((3, 2, 2, 2))
    cands[0, 0] = [[1, 0], [1, 0]]     # sample 0: ade 1, fde 1
    cands[1, 0] = [[0, 0], [3, 0]]     # sample 0: ade 1.5, fde 3
    cands[2, 0] = [[0.5, 0], [0, 2]]   # sample 0: ade 1.25, fde 2
    cands[:, 1] = [[[2, 0], [0, 0]], [[0, 1], [0, 4]], [[0, 3], [0, 0]]]
    mask = np.array([[True, True], [True, False]])
    made, mfde = _best_of_k(jnp.asarray(cands), jnp.asarray(future), jnp.asarray(mask))
    # sample 1 has only step 0 valid: per-candidate ade 2, 1, 3 -> 1; it has no valid step F
    np.testing.assert_allclose(float(made), (1.0 + 1.0) / 2)
    np.testing.assert_allclose(float(mfde), 1.0)
