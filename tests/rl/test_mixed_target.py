"""The mixed game (``EnvConfig.target_mode="mixed"``): each episode's target is either the
adversary or the navigating target, drawn at its reset; the adversary learns from its own
episodes only.

What is checked, with the pure modes as the reference (same keys, same actions):
* an episode whose target is the adversary moves exactly as under ``target_mode="policy"``, one
  whose target is scripted exactly as under ``"navigate"`` (the scripted share's draw takes a key
  of its own), up to each env's first reset;
* the share is redrawn at every reset, near ``mixed_scripted_prob``;
* in the training loop the target's PPO batch masks the scripted episodes' steps (and only
  those, besides the truncated ones); with every episode scripted the target does not learn;
* the config refuses the mixed game without the adversary.

Compiles: three jitted scans of step + auto-reset (policy, navigate, mixed; 16 x 16 camera, no
rendering), one small RSPT rollout and one PPO update of the target network.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.rl import ppo
from rspt_jax.rl.config import validate
from rspt_jax.rl.loop import agent_batch, episode_metrics, make_train_parts
from rspt_jax.runs.cli import small_config
from rspt_jax.sim.actions import NUM_ACTIONS
from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.env import EnvConfig, TrackingEnv

N, T = 48, 40
BASE = EnvConfig(camera=CameraConfig(height=16, width=16), episode_length=15, nav_goal="hide")


def _play(target_mode: str, **kw):
    """N envs for T steps under random actions of both agents (the same for every mode):
    tracker and target positions (T, N, 4), done flags (T, N) and the scripted flags (T, N) of the
    episode each step belongs to (None outside the mixed game)."""
    env = TrackingEnv(dataclasses.replace(BASE, target_mode=target_mode, **kw))
    actions = jax.random.randint(jax.random.PRNGKey(7), (T, N, 2), 0, NUM_ACTIONS)

    def body(state, a):
        scripted = state.script.scripted
        state = jax.vmap(env.step)(state, a)
        out = (state.data.qpos[:, jnp.array([0, 1, 3, 4])], state.done, scripted)
        return jax.vmap(env.auto_reset)(state), out

    @jax.jit
    def run(key):
        state = jax.vmap(env.reset)(jax.random.split(key, N))
        return jax.lax.scan(body, state, actions)[1]

    return jax.tree_util.tree_map(np.asarray, run(jax.random.PRNGKey(0)))


@pytest.fixture(scope="module")
def games():
    return {mode: _play(mode) for mode in ("policy", "navigate", "mixed")}


def _first_episode(done):
    """(T, N) bool: the steps of each env's first episode (its last step included)."""
    ended_before = np.cumsum(done, 0) - done
    return ended_before == 0


def test_each_episode_is_one_of_the_pure_games(games):
    pos, done, scripted = games["mixed"]
    assert scripted.shape == (T, N)
    first = _first_episode(done)
    kind = scripted[0]  # the first episode's kind, per env
    assert 0 < kind.sum() < N  # both kinds among 48 envs at 0.5
    assert np.all(scripted[first] == np.broadcast_to(kind, (T, N))[first])  # fixed within an episode
    for mode, envs in (("navigate", kind), ("policy", ~kind)):
        ref = games[mode][0]
        steps = first & envs[None]
        np.testing.assert_allclose(pos[steps], ref[steps], atol=1e-5)
    # and the two pure games differ there, so the comparison above can fail
    assert np.abs(games["navigate"][0] - games["policy"][0])[first].max() > 0.1


def test_the_kind_is_redrawn_at_every_reset(games):
    _, done, scripted = games["mixed"]
    starts = np.concatenate([np.ones((1, N), bool), done[:-1]], 0)  # the first step of each episode
    kinds = scripted[starts]
    assert kinds.size >= 2 * N  # episodes of 15 steps in 40: about three per env
    assert 0.35 < kinds.mean() < 0.65
    changed = (scripted[1:] != scripted[:-1])
    assert changed.any() and np.all(done[:-1][changed])  # the kind changes only across a reset


def test_the_pure_modes_have_no_scripted_leaf():
    for mode in ("policy", "navigate"):
        state = TrackingEnv(dataclasses.replace(BASE, target_mode=mode)).reset(jax.random.PRNGKey(0))
        assert state.script.scripted is None


@pytest.fixture(scope="module")
def rollout():
    base = small_config()  # RSPT: map, MDN prediction, adversarial target
    cfg = dataclasses.replace(base, num_envs=8, rollout_steps=16, predictor_batch=8,
                              env=dataclasses.replace(base.env, target_mode="mixed", nav_goal="hide",
                                                      episode_length=6, camera=CameraConfig(height=16, width=16)))
    validate(cfg)
    parts = make_train_parts(cfg)
    runner = jax.jit(parts["init"])(jax.random.PRNGKey(3))
    runner, rec = jax.jit(parts["rollout"])(runner)
    return cfg, parts["system"], runner, rec


def test_the_adversary_learns_only_from_its_own_episodes(rollout):
    cfg, sys, runner, rec = rollout
    scripted = np.asarray(rec.target_scripted)
    assert 0 < scripted.mean() < 1
    last = jnp.zeros(cfg.num_envs)
    target = agent_batch(rec, last, 1, rec.obs.target, cfg.target_ppo)
    tracker = agent_batch(rec, last, 0, rec.obs.tracker, cfg.tracker_ppo)
    untruncated = 1.0 - np.asarray(rec.truncated, np.float32)
    np.testing.assert_array_equal(np.asarray(target.mask), untruncated * (1.0 - scripted))
    np.testing.assert_array_equal(np.asarray(tracker.mask), untruncated)  # the tracker: every episode

    metrics = jax.tree_util.tree_map(float, episode_metrics(rec))
    done = np.asarray(rec.terminated | rec.truncated)
    assert metrics["episode/scripted"] == pytest.approx(scripted[done].mean(), abs=1e-6)

    # every step scripted: the target's update changes nothing (its loss has no transition)
    none = target.replace(mask=jnp.zeros_like(target.mask))
    state, m = ppo.ppo_update(runner.target, none, jax.random.PRNGKey(0), sys.target_net.apply, cfg.target_ppo)
    moved = jax.tree_util.tree_map(lambda a, b: float(jnp.abs(a - b).max()), state.params, runner.target.params)
    assert max(jax.tree_util.tree_leaves(moved)) == 0.0
    state, _ = ppo.ppo_update(runner.target, target, jax.random.PRNGKey(0), sys.target_net.apply, cfg.target_ppo)
    moved = jax.tree_util.tree_map(lambda a, b: float(jnp.abs(a - b).max()), state.params, runner.target.params)
    assert max(jax.tree_util.tree_leaves(moved)) > 0.0  # and its own episodes do move it


def test_the_mixed_game_needs_the_adversary():
    base = small_config()
    cfg = dataclasses.replace(base, adversarial=False, env=dataclasses.replace(base.env, target_mode="mixed"))
    with pytest.raises(ValueError, match="needs the adversary"):
        validate(cfg)
    with pytest.raises(ValueError, match="mixed_scripted_prob"):
        EnvConfig(target_mode="mixed", mixed_scripted_prob=1.5)
