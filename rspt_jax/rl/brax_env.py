"""A Brax view of the sensing environment: the single-agent task (the tracker learns, the target
follows its scripted navigation), as a ``brax.envs.base.Env``, for Brax's own trainers.

    from brax.training.agents.ppo import train as ppo
    from rspt_jax.rl.brax_env import BraxTrackingEnv

    env = BraxTrackingEnv()                       # TrainConfig() defaults, flexible_room
    make_policy, params, metrics = ppo.train(environment=env, num_timesteps=1_000_000,
                                             num_envs=512, episode_length=500, ...)

One Brax step is one :func:`rspt_jax.sensing.sensing.step` of one env (physics, render, perception),
so what a Brax agent sees is what our tracker sees without the trajectory prediction
(the inputs of the paper's VisT+RS):

- ``obs``: (5 + S·S·2,) float32, ``[Vis_t (5), M⁰_t flattened (S, S, 2)]`` (S = 40 cells);
- ``action``: (7,) float32 preferences over the discrete actions of
  :mod:`rspt_jax.sim.actions` (the paper's action space); the env takes the argmax. Brax's PPO
  samples continuous actions (tanh-normal), so its sampled preferences make a stochastic
  discrete policy;
- ``reward``: the tracker's reward r0 (paper Eq. 3); ``done``: the target lost for
  ``lost_steps`` steps, or the episode's time limit;
- ``pipeline_state``: the :class:`rspt_jax.sensing.sensing.SenseState` (batch of one env);
  ``info["rng"]``: the key of the perception noise models; ``metrics``: ``found`` (the target
  localised this step) and ``visible`` (inside the camera fan).

Brax 0.14's trainers call ``jax.device_put_replicated``, which JAX 0.10 removed (google/brax
issue 671, open): :func:`brax_compat` puts back a replacement built on ``jax.device_put`` (the
one JAX's pmap migration notes give) before you call them.

Episodes: the env itself does not reset (``sensing.step(..., auto_reset=False)``); Brax's
training wrappers do (``EpisodeWrapper`` cuts at ``episode_length``, ``AutoResetWrapper``
restarts a finished env from its *first* state, so each env keeps one layout per run, Brax's
convention; our own loop draws a new layout every episode).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from rspt_jax.rl.config import TrainConfig
from rspt_jax.sensing import sensing
from rspt_jax.sim import actions
from rspt_jax.sim.env import TrackingEnv


def brax_compat() -> None:
    """Makes Brax 0.14's trainers run on JAX >= 0.10 (idempotent; see the module docstring):
    ``jax.device_put_replicated(x, devices)`` = x stacked once per device, sharded over them."""
    try:
        jax.device_put_replicated  # noqa: B018
        return
    except AttributeError:
        pass
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    def device_put_replicated(x, devices):
        sharding = NamedSharding(Mesh(np.array(devices), ("d",)), PartitionSpec("d"))
        return jax.tree_util.tree_map(lambda y: jax.device_put(jnp.stack([y] * len(devices)), sharding), x)

    jax.device_put_replicated = device_put_replicated


class BraxTrackingEnv(Env):
    """The tracking task behind Brax's ``Env`` interface (see the module docstring).

    Args:
      cfg: a ``rspt_jax.rl.config.TrainConfig`` (default: ``TrainConfig()``); its env and
        perception configs are used, the target always navigates by script.
    """

    def __init__(self, cfg=None):
        cfg = cfg or TrainConfig()
        env_cfg = dataclasses.replace(cfg.env, target_mode="navigate")
        self._sensor = sensing.Sensor(TrackingEnv(env_cfg), cfg.perception, cfg.gt_target)
        self._cells = cfg.perception.gridmap.local_cells

    @property
    def sensor(self) -> sensing.Sensor:
        return self._sensor

    @property
    def observation_size(self) -> int:
        return 5 + self._cells * self._cells * 2

    @property
    def action_size(self) -> int:
        return actions.NUM_ACTIONS

    @property
    def backend(self) -> str:
        return "mjx"

    def observation(self, s: sensing.SenseState) -> jax.Array:
        """(observation_size,) ``[Vis_t, M⁰_t flattened]`` of a batch-of-one state."""
        p = s.percept
        return jnp.concatenate([p.vis[0].astype(jnp.float32), p.local_map[0].reshape(-1).astype(jnp.float32)])

    def _metrics(self, s: sensing.SenseState) -> dict:
        return {"found": s.percept.found[0].astype(jnp.float32), "visible": s.env.visible[0].astype(jnp.float32)}

    def reset(self, rng: jax.Array) -> State:
        k_env, k_p, k_next = jax.random.split(rng, 3)
        s = sensing.reset(self._sensor, k_env[None], k_p)
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=s, obs=self.observation(s), reward=zero, done=zero,
                     metrics=self._metrics(s), info={"rng": k_next})

    def step(self, state: State, action: jax.Array) -> State:
        rng, k = jax.random.split(state.info["rng"])
        a = jnp.argmax(action).astype(jnp.int32)
        both = jnp.stack([a, jnp.int32(actions.STOP)])[None]  # the target's action is unused (scripted)
        s, stepped = sensing.step(self._sensor, state.pipeline_state, both, k, auto_reset=False)
        done = (stepped.terminated | stepped.truncated)[0].astype(jnp.float32)
        return state.replace(pipeline_state=s, obs=self.observation(s), reward=stepped.reward[0, 0],
                             done=done, metrics={**state.metrics, **self._metrics(s)}, info={**state.info, "rng": rng})


def train_brax_ppo(env: BraxTrackingEnv, num_envs: int, unroll_length: int = 32, num_minibatches: int = 4,
                   num_epochs: int = 4, num_updates: int = 3, episode_length: int | None = None, seed: int = 0,
                   network_factory=None, **ppo_kwargs):
    """Brax's PPO (``brax.training.agents.ppo.train``) on ``env``, sized like our update: each
    update is one rollout of ``unroll_length`` steps of ``num_envs`` envs, ``num_epochs`` passes
    over it in ``num_minibatches`` minibatches; ``num_updates`` updates, each timed apart.

    Returns ``(make_policy, params, sps)``: Brax's policy factory and parameters, and per update
    the env steps per second Brax reports (``training/sps``; the first includes compiling).
    """
    from brax.training.agents.ppo import train as ppo

    brax_compat()
    if num_envs % num_minibatches:
        raise ValueError(f"num_envs {num_envs} must be divisible by num_minibatches {num_minibatches}")
    sps: list[float] = []

    def progress(_, metrics):
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    per_update = num_envs * unroll_length
    kw = {"network_factory": network_factory} if network_factory is not None else {}
    make_policy, params, _ = ppo.train(
        environment=env, num_timesteps=num_updates * per_update, num_envs=num_envs,
        episode_length=episode_length or env.sensor.env.cfg.episode_length, unroll_length=unroll_length,
        batch_size=num_envs // num_minibatches, num_minibatches=num_minibatches, num_updates_per_batch=num_epochs,
        num_evals=num_updates + 1, run_evals=False, seed=seed, progress_fn=progress, **kw, **ppo_kwargs)
    return make_policy, params, sps
