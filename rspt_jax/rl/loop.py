"""The training loop: ``make_train(config) -> (init, update)`` in the PureJaxRL manner.

One call of ``update(runner) -> (runner, metrics)`` is one jitted program that
1. rolls all environments forward ``rollout_steps`` control steps with ``lax.scan``:
   physics, depth rays, perception (localisation, grid map, history), trajectory
   prediction, both policies acting, rewards, auto-reset with new layouts;
2. computes GAE and runs PPO epochs x minibatches for the tracker and - with asymmetric
   dueling (AD-VAT+) - for the adversarial target, each with its own optax optimizer;
3. cuts (map, history, future) windows out of the rollout and takes a supervised NLL step
   of the trajectory predictor (MDN-RNN or regression; the Kalman filter has no parameters).

Method variants (paper ablations) are config: ``method`` picks what the tracker sees
(``vist``: Vis_t only; ``vist_rs``: + map; ``vist_pt``: + predicted trajectory; ``rspt``:
all), ``predictor.kind`` the predictor (``mdn`` | ``kf`` | ``regression``), ``gt_target``
replaces the localised target by the ground truth ("RSPT with GT"), and ``adversarial=False``
trains against the scripted target of ``env.target_mode``. ``env.target_mode="mixed"`` plays
both games in one batch, env by env: each episode's target is either the adversary or the
scripted navigating target (``EnvConfig.mixed_scripted_prob``); the tracker learns from every
episode, the adversary only from its own (:func:`agent_batch`).

The env batch can be sharded over devices: put the runner state with
:func:`shard_runner`; jit then partitions every stage over the env axis and the PPO and
predictor losses (means over the global batch) average their gradients across devices.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from flax.training.train_state import TrainState

from rspt_jax.perception import pipeline as perception
from rspt_jax.perception.gridmap import unknown_map
from rspt_jax.predict import (
    PREDICTORS,
    init_train_state,
    make_predictor,
    make_update,
    sample_windows,
)
from rspt_jax.predict.trainer import PredictorTrainState
from rspt_jax.rl import act as act_lib
from rspt_jax.rl import ppo
from rspt_jax.rl.config import TrainConfig
from rspt_jax.rl.networks import TargetNet, TrackerNet, TrackerObs
from rspt_jax.sensing import sensing
from rspt_jax.sensing.sensing import Observation, estimated_target_world
from rspt_jax.sim.env import EnvState, TrackingEnv


@struct.dataclass
class StepRecord:
    """What the rollout keeps of one step, leaves (T, N, ...).

    Attributes:
      obs: observation the actions were taken from.
      action: (T, N, 2) int32 [tracker, target].
      log_prob: (T, N, 2) float32 behaviour log-probabilities.
      value: (T, N, 2) float32 behaviour values.
      reward: (T, N, 2) float32 [r0, r1].
      terminated / truncated: (T, N) bool, the step ended the episode (lost / time limit).
      target_world: (T, N, 2) true target position at the observation, m.
      tracker_pose: (T, N, 3) true tracker pose at the observation.
      est_world: (T, N, 2) localised target position in the world (via the pose estimate).
      found: (T, N) bool target localised at the observation.
      local_map: (T, N, 40, 40, 2) tracker map at the observation (predictor input; also the
        tracker's map input, which ``obs.tracker.local_map`` leaves out (None) so that the
        rollout stores the maps once: see :func:`tracker_batch_obs`).
      episode_return: (T, N, 2) episode return when the step ended an episode.
      episode_length: (T, N) int32 episode length when the step ended an episode.
      map_blank: (T, N) bool the tracker read the map of no information instead of ``local_map``
        at this step (``TrainConfig.map_dropout``); None without map dropout.
      target_scripted: (T, N) bool the step's episode has the scripted target, not the adversary
        (``env.target_mode="mixed"``, ``TargetScript.scripted``); None in every other mode.
    """

    obs: Observation
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    target_world: jax.Array
    tracker_pose: jax.Array
    est_world: jax.Array
    found: jax.Array
    local_map: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array
    map_blank: jax.Array | None = None
    target_scripted: jax.Array | None = None


@struct.dataclass
class RunnerState:
    """Everything that changes during training (the checkpointed state).

    Attributes:
      env: (N,) environment states.
      percept_state: (N,) perception memories.
      percept: (N,) latest percepts (map, vis, history).
      tracker: tracker policy TrainState. target: target policy TrainState.
      predictor: predictor parameters and optimiser state.
      key: PRNG key.
      update: () int32 updates done.
      env_steps: () int32-like total env steps done (float32 to avoid overflow).
      teacher: the frozen teacher's tracker parameters of a method that imitates one
        (``MethodSpec.teacher``, :mod:`rspt_jax.rl.distill`); None for every other method (then
        the state has no such leaves).
    """

    env: EnvState
    percept_state: perception.PerceptionState
    percept: perception.Percept
    tracker: TrainState
    target: TrainState
    predictor: PredictorTrainState
    key: jax.Array
    update: jax.Array
    env_steps: jax.Array
    teacher: Any = None

    @property
    def sense(self) -> sensing.SenseState:
        """The envs with their perception (:class:`rspt_jax.sensing.sensing.SenseState`)."""
        return sensing.SenseState(env=self.env, percept_state=self.percept_state, percept=self.percept)


@dataclasses.dataclass(frozen=True)
class System:
    """The pieces ``make_train`` wires together (static; built once per config).

    Attributes:
      cfg: the training config. env: the environment. predictor: the trajectory predictor.
      tracker_net / target_net: flax modules.
    """

    cfg: TrainConfig
    env: TrackingEnv
    predictor: Any
    tracker_net: TrackerNet
    target_net: TargetNet

    @property
    def sensor(self) -> sensing.Sensor:
        """The sensing environment of the run: its env, perception config and ``gt_target``."""
        return sensing.Sensor(env=self.env, perception=self.cfg.perception, gt_target=self.cfg.gt_target,
                              gt_occlusion=self.cfg.gt_occlusion, image=self.cfg.image, box=self.cfg.spec.box,
                              gt_map=self.cfg.spec.gt_map)


def build_system(cfg: TrainConfig) -> System:
    env = TrackingEnv(cfg.env)
    # tracker_net's input switches are derived from cfg.method (TrainConfig.__post_init__)
    return System(cfg=cfg, env=env, predictor=make_predictor(cfg.predictor),
                  tracker_net=TrackerNet(cfg.tracker_net), target_net=TargetNet(cfg.target_net))


# ----------------------------------------------------------------------------- observation
def observe(sys: System, predictor_params, percept: perception.Percept, env_state: EnvState) -> Observation:
    """Both agents' observations for a batch (N,) of envs, under the run's method switches
    (:func:`rspt_jax.sensing.sensing.observe`)."""
    return sensing.observe(sys.predictor if sys.cfg.use_pred else None, predictor_params, percept, env_state,
                           use_map=sys.cfg.use_map)


def tracker_batch_obs(cfg: TrainConfig, rec: StepRecord) -> TrackerObs:
    """The tracker's observations of a rollout, with the map put back from ``rec.local_map``
    (the rollout stores each map once) as the tracker read it: blanked where ``rec.map_blank``."""
    local_map = rec.local_map if cfg.use_map else None
    if local_map is not None and rec.map_blank is not None:
        local_map = blank_maps(local_map, rec.map_blank)
    return rec.obs.tracker.replace(local_map=local_map)


def step_keys(step_key: jax.Array, map_dropout: bool) -> tuple:
    """A rollout step's keys ``(tracker's action, target's action, sensing, map dropout)``: one
    split of ``step_key``, in 4 with map dropout (the draw gets a key of its own), else in 3 and the
    last None (the default program draws nothing more)."""
    keys = jax.random.split(step_key, 4 if map_dropout else 3)
    return tuple(keys) if map_dropout else (*keys, None)


def map_dropout_key(step_key: jax.Array) -> jax.Array:
    """The key of a rollout step's map-dropout draw (:func:`step_keys`), independent of its acting
    and sensing keys."""
    return step_keys(step_key, True)[3]


def blank_maps(local_map: jax.Array, blank: jax.Array) -> jax.Array:
    """``local_map`` (..., L, L, 2) with the maps where ``blank`` (...) replaced by the map of no
    information (``gridmap.unknown_map``)."""
    return jnp.where(blank[..., None, None, None], unknown_map(local_map), local_map)


def agent_batch(rec: StepRecord, last_value: jax.Array, i: int, obs, pcfg: ppo.PPOConfig) -> ppo.Transition:
    """Agent ``i``'s (0 tracker, 1 target) PPO batch of a rollout: GAE of its rewards and values
    (:func:`ppo.compute_gae`), the truncated steps masked out, and for the target also the steps of
    episodes whose target was scripted (``rec.target_scripted``: its actions were not taken
    there). Episode boundaries cut the GAE traces, so no scripted episode's reward reaches an
    adversary episode's advantage."""
    with jax.named_scope("gae"):
        adv, ret = ppo.compute_gae(rec.reward[..., i], rec.value[..., i], rec.terminated, rec.truncated,
                                   last_value, pcfg.gamma, pcfg.gae_lambda)
    mask = 1.0 - rec.truncated.astype(jnp.float32)
    if i == 1 and rec.target_scripted is not None:
        mask = mask * (1.0 - rec.target_scripted.astype(jnp.float32))
    return ppo.Transition(obs=obs, action=rec.action[..., i], log_prob=rec.log_prob[..., i],
                          value=rec.value[..., i], advantage=adv, returns=ret, mask=mask)


def episode_metrics(rec: StepRecord) -> dict[str, jax.Array]:
    """The rollout's episode and step metrics every update logs (the episodes that ended in it);
    with the mixed game also the share of them with the scripted target and the success rate of
    each kind (``episode/scripted``, ``episode/success_scripted``, ``episode/success_adversary``)."""
    done = (rec.terminated | rec.truncated).astype(jnp.float32)
    n_done = done.sum()
    mixed = {}
    if rec.target_scripted is not None:
        s = rec.target_scripted.astype(jnp.float32)
        ok = rec.truncated.astype(jnp.float32)
        mixed = {"episode/scripted": (done * s).sum() / jnp.maximum(n_done, 1),
                 "episode/success_scripted": (ok * s).sum() / jnp.maximum((done * s).sum(), 1),
                 "episode/success_adversary": (ok * (1 - s)).sum() / jnp.maximum((done * (1 - s)).sum(), 1)}
    return mixed | {
        "episodes": n_done,
        "episode/return_tracker": (rec.episode_return[..., 0] * done).sum() / jnp.maximum(n_done, 1),
        "episode/return_target": (rec.episode_return[..., 1] * done).sum() / jnp.maximum(n_done, 1),
        "episode/length": (rec.episode_length * done).sum() / jnp.maximum(n_done, 1),
        "episode/success": (rec.truncated.astype(jnp.float32)).sum() / jnp.maximum(n_done, 1),
        "step/reward_tracker": rec.reward[..., 0].mean(),
        "step/found": rec.found.astype(jnp.float32).mean(),
    }


# ----------------------------------------------------------------------------- init / update
def make_train(cfg: TrainConfig, shards: int = 1):
    """Returns ``(system, init(key) -> RunnerState, update(runner) -> (runner, metrics))``.

    ``update`` is pure; jit it (``jax.jit(update, donate_argnums=0)``). ``shards``: see
    :func:`make_train_parts`.
    """
    parts = make_train_parts(cfg, shards)
    return parts["system"], parts["init"], parts["update"]


def make_train_parts(cfg: TrainConfig, shards: int = 1, sensor_with: dict | None = None) -> dict:
    """The pieces of :func:`make_train`, plus ``rollout(runner) -> (runner, StepRecord)``
    (acting only: the benchmark's "policies" stage) and ``sensor``, the sensing environment the
    envs step.

    ``sensor_with``: fields of ``System.sensor`` replaced in that sensor (None: the system's as it
    is); the distillation of :mod:`rspt_jax.rl.distill` makes it observe what its teacher reads too.

    ``shards``: blocks of envs that learning draws apart (``ppo.ppo_update``'s ``shards``, and
    the predictor's windows, ``predict.sample_windows``); 1 (default) is the plain shuffle of the
    whole rollout. With the env batch sharded over D devices (:func:`jit_on_devices`), D blocks
    (:func:`learn_shards`, what train.py passes) let each device learn from its own envs'
    transitions, only the gradients summed across devices: no device gathers the others' rollout,
    nor runs the whole batch's learning again."""
    sys = build_system(cfg)
    sensor = sys.sensor if sensor_with is None else dataclasses.replace(sys.sensor, **sensor_with)
    n = cfg.num_envs

    def init(key) -> RunnerState:
        k_env, k_p, k_tr, k_tg, k_pred, k_run = jax.random.split(key, 6)
        sense = sensing.reset(sensor, jax.random.split(k_env, n), k_p)
        pred_state = init_train_state(cfg.predictor, sys.predictor, k_pred)
        obs = observe(sys, pred_state.params, sense.percept, sense.env)
        one = jax.tree_util.tree_map(lambda x: x[:1], obs)
        tr_params = sys.tracker_net.init(k_tr, one.tracker)
        tg_params = sys.target_net.init(k_tg, one.target)
        runner = RunnerState(
            env=sense.env, percept_state=sense.percept_state, percept=sense.percept,
            tracker=ppo.create_train_state(sys.tracker_net.apply, tr_params, cfg.tracker_ppo),
            target=ppo.create_train_state(sys.target_net.apply, tg_params, cfg.target_ppo),
            predictor=pred_state, key=k_run, update=jnp.int32(0), env_steps=jnp.float32(0))
        # Eagerly, one array can sit in several leaves (e.g. a value kept in both the perception
        # state and the percept); jit(update, donate_argnums=0) refuses to donate a buffer twice.
        return jax.tree_util.tree_map(jnp.copy, runner)

    def env_step(runner: RunnerState, key):
        k_a0, k_a1, k_p, k_drop = step_keys(key, cfg.map_dropout > 0)
        obs = observe(sys, runner.predictor.params, runner.percept, runner.env)
        acting, blank = obs, None
        if k_drop is not None:  # static: without dropout the program draws nothing more
            blank = jax.random.bernoulli(k_drop, cfg.map_dropout, (n,))
            acting = obs.replace(tracker=obs.tracker.replace(local_map=blank_maps(obs.tracker.local_map, blank)))
        with jax.named_scope("policies"):
            acted = act_lib.act(act_lib.Policies(sys.tracker_net, runner.tracker.params, sys.target_net,
                                                 runner.target.params), acting, k_a0, k_a1)
        a0, a1 = acted.tracker, acted.target
        action = jnp.stack([a0.action, a1.action], -1)
        es = runner.env
        est_world = estimated_target_world(runner.percept)
        sense, stepped = sensing.step(sensor, runner.sense, action, k_p)
        record = StepRecord(
            obs=obs.replace(tracker=obs.tracker.replace(local_map=None)), action=action,
            log_prob=jnp.stack([a0.log_prob, a1.log_prob], -1), value=jnp.stack([a0.value, a1.value], -1),
            reward=stepped.reward, terminated=stepped.terminated, truncated=stepped.truncated,
            target_world=es.data.qpos[:, 3:5], tracker_pose=es.data.qpos[:, 0:3], est_world=est_world,
            found=runner.percept.found, local_map=runner.percept.local_map,
            episode_return=stepped.episode_return, episode_length=stepped.t, map_blank=blank,
            target_scripted=es.script.scripted)
        return runner.replace(env=sense.env, percept_state=sense.percept_state, percept=sense.percept), record

    def predictor_step(pred_state, rec: StepRecord, key):
        # nothing to learn for a predictor without parameters (the Kalman filter), nor for a tracker
        # that never reads the prediction
        # (VisT, VisT+RS, the image methods): their rollouts then need not keep the predictor's maps
        if not PREDICTORS[cfg.predictor.kind].trainable or not cfg.use_pred:
            return pred_state, {}
        done = rec.terminated | rec.truncated
        # with several devices each block of envs gives its share of the windows (as PPO's minibatches)
        batch = sample_windows(key, cfg.predictor_batch, rec.target_world, rec.tracker_pose, rec.local_map, done,
                               cfg.predictor.history_len, cfg.predictor.future_len, history_world=rec.est_world,
                               history_valid=rec.found, shards=shards)
        with jax.named_scope("predictor_update"):
            return predictor_update(pred_state, batch)

    predictor_update = make_update(cfg.predictor, sys.predictor)

    def update(runner: RunnerState):
        key, k_roll, k_tr, k_tg, k_pred = jax.random.split(runner.key, 5)
        runner, rec = jax.lax.scan(env_step, runner, jax.random.split(k_roll, cfg.rollout_steps))
        last = observe(sys, runner.predictor.params, runner.percept, runner.env)
        _, lv0 = sys.tracker_net.apply(runner.tracker.params, last.tracker)
        _, lv1 = sys.target_net.apply(runner.target.params, last.target)
        tr_batch = agent_batch(rec, lv0, 0, tracker_batch_obs(cfg, rec), cfg.tracker_ppo)
        with jax.named_scope("ppo_tracker"):
            tracker, tr_metrics = ppo.ppo_update(runner.tracker, tr_batch, k_tr, sys.tracker_net.apply,
                                                 cfg.tracker_ppo, shards=shards)
        metrics = {f"tracker/{k}": v for k, v in tr_metrics.items()}
        target = runner.target
        if cfg.adversarial:
            tg_batch = agent_batch(rec, lv1, 1, rec.obs.target, cfg.target_ppo)
            with jax.named_scope("ppo_target"):
                target, tg_metrics = ppo.ppo_update(runner.target, tg_batch, k_tg, sys.target_net.apply,
                                                    cfg.target_ppo, shards=shards)
            metrics.update({f"target/{k}": v for k, v in tg_metrics.items()})
        predictor, p_metrics = predictor_step(runner.predictor, rec, k_pred)
        metrics.update({f"predictor/{k}": v for k, v in p_metrics.items()})
        metrics.update(episode_metrics(rec))
        runner = runner.replace(tracker=tracker, target=target, predictor=predictor, key=key,
                                update=runner.update + 1,
                                env_steps=runner.env_steps + jnp.float32(cfg.steps_per_update))
        return runner, metrics

    def rollout(runner: RunnerState):
        key, k_roll = jax.random.split(runner.key)
        runner, rec = jax.lax.scan(env_step, runner.replace(key=key), jax.random.split(k_roll, cfg.rollout_steps))
        return runner, rec

    return {"system": sys, "init": init, "update": update, "rollout": rollout, "sensor": sensor}


def shard_runner(runner: RunnerState, mesh) -> RunnerState:
    """Places the env-batched parts of ``runner`` along the mesh's ``"envs"`` axis and
    replicates the rest (parameters, optimiser states, key). Empty arrays (MJX's unused
    fields of shape (N, 0, ...)) are replicated: XLA returns them so, and an input placed
    otherwise would make the second update compile a second program."""
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    batched = NamedSharding(mesh, P("envs"))
    replicated = NamedSharding(mesh, P())
    put_b = lambda t: jax.tree_util.tree_map(  # noqa: E731
        lambda x: jax.device_put(x, replicated if x.size == 0 else batched), t)
    put_r = lambda t: jax.tree_util.tree_map(lambda x: jax.device_put(x, replicated), t)  # noqa: E731
    return runner.replace(env=put_b(runner.env), percept_state=put_b(runner.percept_state),
                          percept=put_b(runner.percept), tracker=put_r(runner.tracker),
                          target=put_r(runner.target), predictor=put_r(runner.predictor),
                          key=put_r(runner.key), update=put_r(runner.update), env_steps=put_r(runner.env_steps),
                          teacher=put_r(runner.teacher))


def jit_one_device(fn):
    """``jit(fn)`` with its runner argument donated: the program :func:`jit_on_devices` gives on one
    device (also compiled ahead of time by train.py, ``train_cli._UpdateAhead``)."""
    return jax.jit(fn, donate_argnums=0)


def jit_on_devices(fn, runner: RunnerState, devices=None, shards: int | None = None):
    """``(runner, jit(fn))`` for the devices (default ``jax.devices()``, every host's; train.py's
    and the benchmark's update).

    ``fn(runner) -> (runner, out)`` (the update, or the rollout), jitted with the runner donated;
    with several devices the runner's env batch is sharded over them (:func:`shard_runner`), and
    the update hands the runner back at the shardings it took, so one program serves every
    update (tests/rl/test_sharded.py). ``shards``: the learning blocks ``fn`` was built
    with (``make_train_parts(cfg, shards)``); checked against the devices (several devices need
    one block each, :func:`learn_shards`), None: not checked."""
    devices = jax.devices() if devices is None else devices
    if shards is not None and len(devices) > 1 and shards != len(devices):
        raise ValueError(f"the update learns in {shards} block(s) but is placed on {len(devices)} devices: "
                         f"build it with shards=learn_shards(cfg, {len(devices)})")
    if len(devices) == 1:
        return runner, jit_one_device(fn)
    runner = shard_runner(runner, make_mesh(devices))
    shardings = jax.tree_util.tree_map(lambda x: x.sharding, runner)

    def kept(r):  # the runner comes back at the shardings it went in with (a compiled call needs that)
        new, out = fn(r)
        return jax.lax.with_sharding_constraint(new, shardings), out

    return runner, jax.jit(kept, donate_argnums=0)


def make_mesh(devices=None):
    """A 1-D mesh over the (local or global) devices, axis name ``"envs"``."""
    from jax.sharding import Mesh

    devices = np.asarray(jax.devices() if devices is None else devices)
    return Mesh(devices, ("envs",))
