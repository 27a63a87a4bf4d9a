"""Several independent seeds of one training config in one compiled program.

``TrainConfig.num_seeds = S > 1`` trains S runs side by side: :func:`make_seeded_train` turns
``make_train``'s ``init`` / ``update`` into ones over a leading seed axis, so every leaf of the
runner state (env states, parameters, optimiser states, PRNG key, counters) and of the metrics
gains a leading ``(S,)`` dimension, and one jitted program steps all S runs, one seed after the
other (``lax.map``), in one call.

Seed ``k`` (0-based) is the run ``seed_config(cfg, k)`` trains alone: config seed
``cfg.seed + k``, init key ``jax.random.PRNGKey(cfg.seed + k)``; nothing is shared between
seeds, so its results equal that single-seed run's up to float rounding (see
tests/runs/test_seeds.py for the tolerance).

Why a map and not ``vmap``: vmapping the update over seeds gives every convolution per-seed
weights, which XLA writes as a grouped convolution (``feature_group_count = S``; all 42 of the
RSPT update's), and a grouped convolution's gradient is slow on a GPU. Measured on an H200 at
2048 envs: a vmapped 3-seed RSPT run made 5,390 env steps/s summed over its seeds, one seed alone
about 150,000 (BENCHMARKS.md). The map costs S times one seed's update, no more;
:func:`over_seeds` keeps ``vmap`` as an option for benchmarks.

With ``num_seeds == 1`` every function here is the single-seed one (no seed axis), so a run of
one seed is exactly today's run.
"""

from __future__ import annotations

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.rl.config import TrainConfig
from rspt_jax.rl.distill import make_distill
from rspt_jax.rl.loop import RunnerState, make_train

SEED_DIR = "seed{}"  # per-seed sub-folder of a multi-seed run directory, by seed value


def seed_values(cfg: TrainConfig) -> tuple[int, ...]:
    """The seeds of a run: ``(cfg.seed, cfg.seed + 1, ..., cfg.seed + num_seeds - 1)``."""
    return tuple(cfg.seed + k for k in range(cfg.num_seeds))


def seed_config(cfg: TrainConfig, k: int) -> TrainConfig:
    """The single-seed config of seed ``k`` (0-based) of ``cfg``: seed ``cfg.seed + k``."""
    if not 0 <= k < cfg.num_seeds:
        raise IndexError(f"seed index {k} out of range for num_seeds={cfg.num_seeds}")
    return dataclasses.replace(cfg, seed=cfg.seed + k, num_seeds=1)


def init_keys(cfg: TrainConfig) -> jax.Array:
    """What ``init`` of :func:`make_seeded_train` takes: ``PRNGKey(cfg.seed)`` for one seed,
    else the ``(S, 2)`` stack of ``PRNGKey(seed)`` over :func:`seed_values`."""
    if cfg.num_seeds == 1:
        return jax.random.PRNGKey(cfg.seed)
    return jnp.stack([jax.random.PRNGKey(s) for s in seed_values(cfg)])


def make_seeded_train(cfg: TrainConfig, shards: int = 1):
    """The run's program (:func:`make_program`) over ``cfg.num_seeds`` seeds: ``(system, init(keys),
    update(runner))``.

    One seed: ``make_program(cfg, shards)`` itself (``shards``: blocks of envs learning draws
    apart, ``loop.make_train_parts``). Several: ``update`` is the single-seed update
    mapped over the leading seed axis (:func:`over_seeds`); ``init`` (call it with :func:`init_keys`) runs the
    single-seed init once per seed with ``lax.map`` and stacks the states: it runs once, and a
    vmapped one batches the QR decompositions of the networks' orthogonal initialisers, which
    deadlocks XLA's CPU runtime when two such LAPACK calls run at once on a small thread pool
    (seen on 2 cores). Jit both as usual (``jax.jit(update, donate_argnums=0)``). ``system`` is
    the single-seed one (all seeds share the static config, only keys differ).
    """
    if cfg.num_seeds == 1:
        return make_program(cfg, shards)  # (several seeds run on one device: no blocks)
    system, init, update = make_program(seed_config(cfg, 0))
    return (system, *over_seeds(init, update))


def make_program(cfg: TrainConfig, shards: int = 1):
    """The single-seed ``(system, init, update)`` of a run: ``loop.make_train``'s (PPO), or for a
    method that imitates a teacher (``MethodSpec.teacher``: TS) ``distill.make_distill``'s."""
    return (make_distill if cfg.spec.teacher else make_train)(cfg, shards)


def over_seeds(init, *steps, vmap: bool = False):
    """``(init, *steps)`` of a single-seed program over a leading seed axis: ``init(keys)`` and
    each ``step(runner)`` by ``lax.map``, one seed after the other (see the module docstring);
    ``vmap=True`` vmaps the steps instead (for comparing the two in a benchmark)."""
    over = jax.vmap if vmap else (lambda f: lambda x: jax.lax.map(f, x))
    return (lambda keys: jax.lax.map(init, keys), *(over(f) for f in steps))


def num_seeds_of(runner: RunnerState) -> int | None:
    """S of a seed-stacked runner, None for a single-seed one (``update`` is a scalar there)."""
    shape = np.shape(runner.update)
    return shape[0] if shape else None


def seed_runner(runner: RunnerState, k: int) -> RunnerState:
    """Seed ``k``'s runner state out of a seed-stacked one (a single-seed runner as ``init`` of
    ``seed_config(cfg, k)`` would make it)."""
    return jax.tree_util.tree_map(lambda x: x[k], runner)


def one_seed(runner: RunnerState) -> RunnerState:
    """Seed 0 of a seed-stacked runner; a single-seed runner as it is."""
    return runner if num_seeds_of(runner) is None else seed_runner(runner, 0)


def counter(x) -> float:
    """A per-run counter (``runner.update``, ``runner.env_steps``) as one number: seeds of a
    seed-stacked runner are stepped together, so they all hold the same count."""
    return float(np.asarray(jax.device_get(x)).reshape(-1)[0])


def split_metrics(metrics: dict, num_seeds: int) -> list[dict[str, float]]:
    """Host metrics of one update as one ``{name: float}`` dict per seed (``num_seeds == 1``:
    the metrics are scalars, one dict)."""
    host = jax.device_get(metrics)
    if num_seeds == 1:
        return [{k: float(v) for k, v in host.items()}]
    return [{k: float(np.asarray(v)[i]) for k, v in host.items()} for i in range(num_seeds)]


def seed_folders(run_dir: str, cfg) -> list[str]:
    """Where each seed's TensorBoard events and ``last_metrics.json`` go, in seed order: the run
    directory itself for one seed, ``run_dir/seed<s>/`` for several."""
    if cfg.num_seeds == 1:
        return [run_dir]
    return [os.path.join(run_dir, SEED_DIR.format(s)) for s in seed_values(cfg)]
