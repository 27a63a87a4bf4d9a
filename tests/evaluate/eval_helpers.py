"""Shared by test_evaluate.py and test_deploy.py: one tiny policy config, one runner."""

import functools

import jax

from rspt_jax.evaluate import evaluate as E
from rspt_jax.rl import loop

POLICY_CFG = E.tiny_config(episode_length=30)


@functools.cache
def tiny_runner():
    """``make_train(cfg)[1](key)`` with the policy head's kernel scaled up, so the greedy
    action depends visibly on the observation (a fresh head outputs near-uniform logits)."""
    _, init, _ = loop.make_train(POLICY_CFG)
    runner = jax.jit(init)(jax.random.PRNGKey(0))
    params = jax.tree_util.tree_map(lambda x: x, runner.tracker.params)
    head = params["params"]["head"]["policy"]
    head["kernel"] = head["kernel"] * 300.0
    return runner.replace(tracker=runner.tracker.replace(params=params))
