"""The Brax view of the sensing environment (rspt_jax/rl/brax_env.py): the same step as
rspt_jax.sensing.sensing, and Brax's own PPO trains on it."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.evaluate import evaluate as E
from rspt_jax.rl.brax_env import BraxTrackingEnv, train_brax_ppo
from rspt_jax.sensing import sensing
from rspt_jax.sim import actions

CFG = E.tiny_config(camera=16, episode_length=12)


@functools.cache
def _env():
    return BraxTrackingEnv(CFG)


def test_a_brax_step_is_one_sensing_step():
    env = _env()
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert state.obs.shape == (env.observation_size,) and env.action_size == actions.NUM_ACTIONS
    pref = jnp.zeros(actions.NUM_ACTIONS).at[actions.LEFT_FORWARD].set(1.0)
    step = jax.jit(env.step)
    nxt = step(state, pref)
    # the same step through sensing directly, with the key the Brax env hands to perception
    _, k = jax.random.split(state.info["rng"])
    ref, stepped = jax.jit(lambda s, k: sensing.step(env.sensor, s, jnp.array([[actions.LEFT_FORWARD, actions.STOP]]),
                                                     k, auto_reset=False))(state.pipeline_state, k)
    np.testing.assert_array_equal(np.asarray(nxt.obs), np.asarray(env.observation(ref)))
    assert float(nxt.reward) == float(stepped.reward[0, 0])
    np.testing.assert_array_equal(np.asarray(nxt.pipeline_state.env.data.qpos), np.asarray(ref.env.data.qpos))
    # the observation is Vis_t and the tracker-centric map, and the tracker moved forward-left
    p = ref.percept
    np.testing.assert_array_equal(np.asarray(nxt.obs[:5]), np.asarray(p.vis[0]))
    np.testing.assert_array_equal(np.asarray(nxt.obs[5:]).reshape(p.local_map.shape[1:]), np.asarray(p.local_map[0]))
    q0, q1 = np.asarray(state.pipeline_state.env.data.qpos[0]), np.asarray(nxt.pipeline_state.env.data.qpos[0])
    assert q1[2] > q0[2] and np.linalg.norm(q1[:2] - q0[:2]) > 0.05
    # another preference picks another action: the argmax is what moves the tracker
    back = step(state, jnp.zeros(actions.NUM_ACTIONS).at[actions.BACKWARD].set(1.0))
    assert not np.allclose(np.asarray(back.pipeline_state.env.data.qpos), np.asarray(nxt.pipeline_state.env.data.qpos))


def test_brax_ppo_trains_on_it():
    """Brax's own PPO (brax.training.agents.ppo.train, through train_brax_ppo as the benchmark
    runs it) trains on the env: an SPS per update, finite parameters, a policy that acts on the
    env's observations."""
    from brax.training.agents.ppo import networks as ppo_networks

    factory = functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=(16,),
                                value_hidden_layer_sizes=(16,))
    make_policy, params, sps = train_brax_ppo(_env(), num_envs=2, unroll_length=4, num_minibatches=2, num_epochs=1,
                                              num_updates=2, episode_length=8, network_factory=factory)
    assert len(sps) == 2 and all(np.isfinite(sps)) and min(sps) > 0
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(params))
    policy = make_policy(params, deterministic=True)
    state = jax.jit(_env().reset)(jax.random.PRNGKey(1))
    act, _ = policy(state.obs[None], jax.random.PRNGKey(2))
    assert act.shape == (1, actions.NUM_ACTIONS)
