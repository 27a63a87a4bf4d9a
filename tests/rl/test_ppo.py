"""PPO tests: GAE against brax and an n-step reference, the loss against numpy, updates."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.agents.ppo.losses import compute_gae as brax_compute_gae

from rspt_jax.rl.ppo import (
    PPOConfig,
    Transition,
    categorical_entropy,
    compute_gae,
    compute_gae_bootstrapped,
    create_train_state,
    ppo_loss,
    ppo_update,
    sample_action,
)


def _random_rollout(seed, T=17, N=6, p_term=0.1, p_trunc=0.1):
    rng = np.random.default_rng(seed)
    rewards = rng.normal(size=(T, N)).astype(np.float32)
    values = rng.normal(size=(T, N)).astype(np.float32)
    last_value = rng.normal(size=(N,)).astype(np.float32)
    u = rng.uniform(size=(T, N))
    term = (u < p_term).astype(np.float32)
    trunc = ((u >= p_term) & (u < p_term + p_trunc)).astype(np.float32)
    return rewards, values, term, trunc, last_value


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("lam", [0.0, 0.95, 1.0])
def test_gae_matches_brax(seed, lam):
    gamma = 0.97
    r, v, term, trunc, last_v = _random_rollout(seed)
    assert term.sum() > 0 and trunc.sum() > 0
    adv, ret = compute_gae(jnp.asarray(r), jnp.asarray(v), jnp.asarray(term) > 0,
                           jnp.asarray(trunc) > 0, jnp.asarray(last_v), gamma, lam)
    vs, _ = brax_compute_gae(truncation=jnp.asarray(trunc), termination=jnp.asarray(term),
                             rewards=jnp.asarray(r), values=jnp.asarray(v),
                             bootstrap_value=jnp.asarray(last_v), lambda_=lam, discount=gamma)
    np.testing.assert_allclose(ret, vs, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(adv, np.asarray(vs) - v, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(adv)[trunc > 0], 0.0)


def _lambda_return_reference(r, v, nv, term, trunc, gamma, lam):
    """Lambda-return as the (1 - lam)-weighted mix of n-step returns inside each episode."""
    T, N = r.shape
    out = np.zeros((T, N), np.float64)
    for n in range(N):
        for t in range(T):
            end = t
            while end < T - 1 and not (term[end, n] or trunc[end, n]):
                end += 1
            m = end - t + 1
            g = []
            for k in range(1, m + 1):
                s = t + k - 1
                disc = sum(gamma ** i * r[t + i, n] for i in range(k))
                boot = 0.0 if term[s, n] else gamma ** k * nv[s, n]
                g.append(disc + boot)
            lr = sum((1 - lam) * lam ** (k - 1) * g[k - 1] for k in range(1, m))
            out[t, n] = lr + lam ** (m - 1) * g[m - 1]
    return out


@pytest.mark.parametrize("seed", range(3))
def test_gae_bootstrapped_matches_nstep_reference(seed):
    gamma, lam = 0.9, 0.8
    r, v, term, trunc, _ = _random_rollout(seed, T=12, N=4, p_term=0.15, p_trunc=0.15)
    # Contract: next_values[t] = values[t + 1] unless step t is done (pre-reset obs value).
    done = (term + trunc) > 0
    nv = np.concatenate([v[1:], np.zeros_like(v[:1])], 0)
    fresh = np.random.default_rng(seed + 100).normal(size=r.shape).astype(np.float32)
    nv[done] = fresh[done]
    nv[-1] = fresh[-1]
    adv, ret = compute_gae_bootstrapped(jnp.asarray(r), jnp.asarray(v), jnp.asarray(nv),
                                        jnp.asarray(term), jnp.asarray(trunc), gamma, lam)
    ref = _lambda_return_reference(r, v, nv, term, trunc, gamma, lam)
    np.testing.assert_allclose(ret, ref, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(adv, ref - v, rtol=1e-4, atol=1e-4)


def test_gae_bootstrapped_equals_brax_without_truncation():
    gamma, lam = 0.99, 0.95
    r, v, term, _, last_v = _random_rollout(7, p_trunc=0.0)
    nv = np.concatenate([v[1:], last_v[None]], 0)
    zeros = np.zeros_like(term)
    adv, ret = compute_gae_bootstrapped(r, v, nv, term, zeros, gamma, lam)
    vs, _ = brax_compute_gae(zeros, term, r, v, last_v, lam, gamma)
    np.testing.assert_allclose(ret, vs, rtol=1e-5, atol=1e-5)


def _table_apply(params, obs):
    """Logits and values are parameters per sample; ``obs`` only supplies the batch shape."""
    del obs
    return params["logits"], params["value"]


def _np_log_softmax(x):
    x = x - x.max(-1, keepdims=True)
    return x - np.log(np.exp(x).sum(-1, keepdims=True))


def _tiny_batch():
    logits = np.log(np.array([[0.5, 0.25, 0.25],
                              [0.2, 0.3, 0.5],
                              [0.6, 0.3, 0.1],
                              [1 / 3, 1 / 3, 1 / 3]], np.float32))
    action = np.array([0, 2, 1, 1], np.int32)
    ratio = np.array([0.5, 1.1, 1.5, 0.7], np.float32)
    new_logp = _np_log_softmax(logits)[np.arange(4), action]
    old_logp = new_logp - np.log(ratio)
    value = np.array([0.0, 1.0, -1.0, 0.5], np.float32)
    old_value = np.array([0.5, 1.05, -1.0, 0.0], np.float32)
    adv = np.array([1.0, -1.0, 2.0, -0.5], np.float32)
    ret = np.array([1.0, 0.0, 0.0, 1.0], np.float32)
    params = {"logits": jnp.asarray(logits), "value": jnp.asarray(value)}
    batch = Transition(obs=jnp.zeros((4, 1)), action=jnp.asarray(action),
                       log_prob=jnp.asarray(old_logp), value=jnp.asarray(old_value),
                       advantage=jnp.asarray(adv), returns=jnp.asarray(ret),
                       mask=jnp.ones(4))
    return params, batch, dict(logits=logits, ratio=ratio, value=value, old_value=old_value,
                               adv=adv, ret=ret)


@pytest.mark.parametrize("normalize", [False, True])
@pytest.mark.parametrize("clip_value", [False, True])
def test_ppo_loss_matches_numpy(normalize, clip_value):
    cfg = PPOConfig(normalize_advantages=normalize, clip_value=clip_value, clip_eps=0.2,
                    value_clip_eps=0.2, vf_coef=0.5, ent_coef=0.01)
    params, batch, d = _tiny_batch()
    loss, m = jax.jit(lambda p, b: ppo_loss(_table_apply, p, b, cfg))(params, batch)

    adv = d["adv"].astype(np.float64)
    if normalize:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    ratio = d["ratio"].astype(np.float64)
    surr = np.minimum(ratio * adv, np.clip(ratio, 0.8, 1.2) * adv)
    pg = -surr.mean()
    err = (d["value"] - d["ret"]) ** 2
    if clip_value:
        vc = d["old_value"] + np.clip(d["value"] - d["old_value"], -0.2, 0.2)
        err = np.maximum(err, (vc - d["ret"]) ** 2)
    vl = 0.5 * err.mean()
    p = np.exp(_np_log_softmax(d["logits"].astype(np.float64)))
    ent = -(p * np.log(p)).sum(-1)
    assert abs(ent[0] - 1.5 * np.log(2.0)) < 1e-6 and abs(ent[3] - np.log(3.0)) < 1e-6
    ent = ent.mean()
    np.testing.assert_allclose(m["policy_loss"], pg, rtol=1e-5)
    np.testing.assert_allclose(m["value_loss"], vl, rtol=1e-5)
    np.testing.assert_allclose(m["entropy"], ent, rtol=1e-5)
    np.testing.assert_allclose(loss, pg + 0.5 * vl - 0.01 * ent, rtol=1e-5)
    np.testing.assert_allclose(m["approx_kl"], np.mean(ratio - 1 - np.log(ratio)), rtol=1e-5)
    np.testing.assert_allclose(m["clip_frac"], 0.75, rtol=1e-6)  # 0.5, 1.5, 0.7 outside


def test_ppo_loss_clipping_gradients():
    """Where the clipped branch is the minimum the surrogate has no gradient."""
    cfg = PPOConfig(normalize_advantages=False, clip_value=False, ent_coef=0.0, vf_coef=0.0)
    params, batch, _ = _tiny_batch()
    g = jax.jit(jax.grad(lambda p: ppo_loss(_table_apply, p, batch, cfg)[0]))(params)
    gl = np.abs(np.asarray(g["logits"])).sum(-1)
    # sample 0: ratio 0.5, A > 0 -> unclipped (min picks 0.5 A): gradient
    # sample 1: ratio 1.1 inside the range: gradient
    # sample 2: ratio 1.5, A > 0 -> clipped at 1.2: no gradient
    # sample 3: ratio 0.7, A < 0 -> clipped at 0.8: no gradient
    assert gl[0] > 1e-3 and gl[1] > 1e-3
    assert gl[2] == 0.0 and gl[3] == 0.0
    # Unclipped gradient of -mean(r A) wrt the taken logit: -(A r (1 - p_a)) / B.
    np.testing.assert_allclose(g["logits"][1, 2], -(-1.0 * 1.1 * (1 - 0.5)) / 4, rtol=1e-5)


def test_ppo_loss_mask_drops_samples():
    cfg = PPOConfig()
    params, batch, _ = _tiny_batch()
    masked = batch.replace(mask=jnp.array([1.0, 1.0, 0.0, 1.0]))
    keep = np.array([0, 1, 3])
    sub = jax.tree_util.tree_map(lambda x: x[keep], batch)
    sub_params = jax.tree_util.tree_map(lambda x: x[keep], params)
    loss_fn = jax.jit(lambda p, b: ppo_loss(_table_apply, p, b, cfg))
    l_mask, m_mask = loss_fn(params, masked)
    l_sub, m_sub = loss_fn(sub_params, sub)
    np.testing.assert_allclose(l_mask, l_sub, rtol=1e-5)
    for k in m_sub:
        np.testing.assert_allclose(m_mask[k], m_sub[k], rtol=1e-5, atol=1e-7)


@functools.partial(jax.jit, static_argnames=("T", "N", "rewarded"))
def _bandit_batch(key, logits, T=8, N=16, rewarded=2):
    """One-step episodes on a 4-armed bandit; obs is a pytree of two dummy leaves."""
    logits_b = jnp.broadcast_to(logits, (T, N, logits.shape[-1]))
    action, logp = sample_action(key, logits_b)
    reward = (action == rewarded).astype(jnp.float32)
    value = jnp.zeros((T, N))
    done = jnp.ones((T, N), bool)
    adv, ret = compute_gae(reward, value, done, jnp.zeros((T, N), bool), jnp.zeros(N),
                           0.99, 0.95)
    obs = {"a": jnp.zeros((T, N, 3)), "b": (jnp.ones((T, N)),)}
    return Transition(obs=obs, action=action, log_prob=logp, value=value, advantage=adv,
                      returns=ret, mask=jnp.ones((T, N)))


def _bandit_apply(params, obs):
    lead = obs["b"][0].shape
    logits = jnp.broadcast_to(params["logits"], lead + params["logits"].shape)
    return logits, jnp.broadcast_to(params["v"], lead) + 0.0 * obs["a"].sum(-1)


def test_ppo_update_bandit_increases_rewarded_action():
    cfg = PPOConfig(learning_rate=1e-2)
    params = {"logits": jnp.zeros(4), "v": jnp.zeros(())}
    state = create_train_state(_bandit_apply, params, cfg)
    batch = _bandit_batch(jax.random.PRNGKey(0), params["logits"])
    new_state, metrics = jax.jit(
        lambda s, b, k: ppo_update(s, b, k, _bandit_apply, cfg))(state, batch,
                                                                  jax.random.PRNGKey(1))
    p_old = jax.nn.softmax(params["logits"])[2]
    p_new = jax.nn.softmax(new_state.params["logits"])[2]
    assert p_new > p_old + 0.02
    assert int(new_state.step) == cfg.num_epochs * cfg.num_minibatches
    assert set(metrics) == {"total_loss", "policy_loss", "value_loss", "entropy",
                            "approx_kl", "clip_frac", "grad_norm"}
    assert all(np.isfinite(np.asarray(x)) and np.ndim(x) == 0 for x in metrics.values())
    assert float(metrics["approx_kl"]) > 0.0
    np.testing.assert_allclose(categorical_entropy(jnp.zeros(4)), np.log(4.0), rtol=1e-6)


def test_ppo_update_rejects_uneven_minibatches():
    cfg = PPOConfig(num_minibatches=3)
    params = {"logits": jnp.zeros(4), "v": jnp.zeros(())}
    state = create_train_state(_bandit_apply, params, cfg)
    batch = _bandit_batch(jax.random.PRNGKey(0), params["logits"], T=2, N=4)
    with pytest.raises(ValueError):
        ppo_update(state, batch, jax.random.PRNGKey(1), _bandit_apply, cfg)


def test_ppo_update_axis_name_averages_gradients():
    """Two identical shards under a named vmap axis == one unsharded update (full-batch
    minibatches make the shuffle irrelevant); different shards stay synchronised."""
    cfg = PPOConfig(learning_rate=1e-2, num_epochs=2, num_minibatches=1)
    params = {"logits": jnp.zeros(4), "v": jnp.zeros(())}
    state = create_train_state(_bandit_apply, params, cfg)
    b1 = _bandit_batch(jax.random.PRNGKey(0), params["logits"], T=4, N=8)
    b2 = _bandit_batch(jax.random.PRNGKey(5), params["logits"], T=4, N=8)
    key = jax.random.PRNGKey(2)

    @jax.jit
    def sharded(batches):
        return jax.vmap(lambda b: ppo_update(state, b, key, _bandit_apply, cfg, "dev"),
                        axis_name="dev")(batches)

    stack = lambda *xs: jnp.stack(xs)  # noqa: E731
    same, _ = sharded(jax.tree_util.tree_map(stack, b1, b1))
    single, _ = jax.jit(lambda b: ppo_update(state, b, key, _bandit_apply, cfg))(b1)
    np.testing.assert_allclose(same.params["logits"][0], single.params["logits"], rtol=1e-5,
                               atol=1e-7)
    np.testing.assert_allclose(same.params["logits"][1], single.params["logits"], rtol=1e-5,
                               atol=1e-7)
    diff, _ = sharded(jax.tree_util.tree_map(stack, b1, b2))
    np.testing.assert_array_equal(diff.params["logits"][0], diff.params["logits"][1])
    assert not np.allclose(diff.params["logits"][0], single.params["logits"])
