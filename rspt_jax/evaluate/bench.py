"""Steps-per-second benchmark of the pipeline stages, on whatever device JAX sees, with
the floor each stage cannot beat on that device.

    python -m rspt_jax.evaluate.bench                       # all stages, default sizes
    python -m rspt_jax.evaluate.bench --stages physics depth --num-envs 256 2048 8192 \\
        --depth-sizes 32 64 --json bench.json --plot bench.png
    python -m rspt_jax.evaluate.bench --stages predictor --predictor mdn kf regression
    python -m rspt_jax.evaluate.bench --plot-from bench.json --plot bench.png   # no measuring

One env step = one 0.1 s control step of both agents. Each stage is a jitted
``lax.scan`` of ``--steps`` env steps over ``num_envs`` environments (tracker actions
random, target scripted); compile time is measured apart, a warm-up call is excluded,
then ``--repeats`` timed calls give the median and spread. Peak device memory is read
from the device's allocator where it reports one.

Stages (each env stage includes the ones before it):
- ``physics``: MJX physics, rewards, lost/truncation checks, auto-reset with new layouts.
- ``depth``: + the tracker's depth and hit-id image by the analytic ray caster
  (``--casters prism general`` compares the two casters of sim/camera.py).
- ``depth_mjx``: physics + the same image by vmapped ``mjx.ray`` (for comparison only; it
  skips cylinders, so it does less work than ``depth``).
- ``perception``: depth + target localisation, grid-map update and readout, history.
- ``policies``: the acting rollout of training: perception + MDN-RNN prediction + both
  policies (adversarial target); ``--steps`` is the rollout length.
- ``train``: the whole update of ``make_train``: rollout + GAE + PPO of both agents +
  predictor update.
- ``predictor`` (apart, in samples/s, not env steps/s): the trajectory predictor of
  ``--predictor`` kinds alone on random inputs of the training shapes: the forward pass
  ``predict(params, map, history, mask) -> GMM`` at batch ``num_envs`` (what the rollout
  runs per env step; ``--steps`` forwards per timed call) and the jitted supervised update
  (``predict.trainer.make_update`` with its optax optimizer) at ``--predictor-batch``
  windows (``TrainConfig.predictor_batch``, the windows the loop cuts per predictor update;
  ``--predictor-updates`` updates per timed call; the Kalman filter has no update).
- ``brax_ppo`` (apart, not in the default list): Brax's own PPO
  (``brax.training.agents.ppo.train``) on the Brax view of the env (``rspt_jax.brax_env``:
  tracker only, scripted target, Brax's default MLPs on ``[Vis_t, M0_t]``), each update one
  ``--steps`` rollout of every env and 4 epochs x 4 minibatches as ours; SPS from Brax's own
  ``training/sps`` of ``--repeats`` updates after the first (compiling) one. Beside ``train``
  it shows what our loop's single program gains over a generic trainer on the same env.

Floors: before the stages, small jitted micro-benchmarks (timed the same way) measure the
device's fp32 elementwise rate (ops/s), memory bandwidth (bytes/s) and matmul rate (FLOP/s,
fp32 at default precision; bf16 too off CPU); they go into the JSON header as ``rates``.
Each row then gets ``floor_sps = 1 / sum_i(work_i / rate_i)`` over the work one env step
(or one predictor sample) must do, counted from the configs (see :func:`env_stage_work`
and the ``*_per_step`` functions), and ``floor_basis``, which names each term's work and
rate. A floor is a lower bound on the time, so an upper bound on the SPS; "% of floor" is
how close the stage comes. ``--no-floors`` skips all this. Work per env step, by part:
physics: one env's ``mjx.Data`` bytes read + written per substep, over the bandwidth (a
loose lower bound: it ignores the solver's compute and intermediates); depth rays: pixels x
primitives x ``RAY_OPS_PER_TEST`` elementwise ops; grid map: bytes of the scatter (one cell
per pixel, one per free-space sample per image column) and of the readout gather; networks:
matmul FLOPs of the forward of both policies and the predictor; learning: 3 x those FLOPs x
PPO epochs per agent, plus the predictor update per env step.

``--plot PATH`` draws SPS against num_envs (log-log, one line per stage and depth, floors
dashed in the same colour) from the rows just measured; ``--plot-from JSON --plot PATH``
draws from a file written by ``--json`` (older files without floors too) and measures
nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import platform
import statistics
import sys
import time
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax import sensing
from rspt_jax.control import seeds
from rspt_jax.control.loop import TrainConfig
from rspt_jax.sim.camera import CASTERS, CameraConfig, resolve_caster, world_directions
from rspt_jax.sim.env import EnvConfig, EnvState, TrackingEnv


# ============================================================================= floors: model
# Elementwise ops of one ray-primitive test of the analytic caster (sim/camera.py), counted
# as the interval test at its heart: max of the entry distances, min of the exit distances,
# the compare of the two, the select of the hit distance, the running min over primitives,
# plus about three for the per-ray share of the footprint and height intervals. This is what
# the "prism" caster does per pixel and primitive (its per-column and per-row interval tests
# are W x P and H x P, small beside H x W x P); the "general" caster does several
# times more (three slabs per box, a quadratic and two caps per cylinder).
RAY_OPS_PER_TEST = 8

# Bytes of one world-grid cell of the occupancy map (perception/gridmap.py): float32
# log-odds + uint8 observation count.
GRID_CELL_BYTES = 5
# Bytes of one readout pixel channel written to the tracker-centric map (float32).
MAP_CHANNEL_BYTES = 4
# Bytes per pixel of the rendered images perception must read at least once: float32
# depth + int32 hit id.
IMAGE_PIXEL_BYTES = 8
# Forward + backward of a network costs about 3 forward passes (the backward pass does
# two matmuls per forward matmul: gradients of inputs and of weights).
FWD_BWD_FACTOR = 3

# Rates of the device (keys of ``measure_rates``), the unit of the work each one divides,
# and the short names used in ``floor_basis``.
RATE_UNITS = {"elementwise_ops_s": "op", "mem_bytes_s": "B", "matmul_f32_flop_s": "FLOP",
              "matmul_bf16_flop_s": "FLOP"}
RATE_SHORT = {"elementwise_ops_s": "elem", "mem_bytes_s": "mem", "matmul_f32_flop_s": "mm32",
              "matmul_bf16_flop_s": "mm16"}


class Work(NamedTuple):
    """One term of a floor: ``amount`` of work (in the unit of ``rate``) per env step or per
    sample, done at best at ``rates[rate]`` per second."""

    name: str
    amount: float
    rate: str


def ray_primitive_count(index) -> int:
    """Primitives the caster tests every pixel against: the floor plane, every box slot
    (walls included), every cylinder slot and the target (``index``: a ``ModelIndex``)."""
    return 1 + len(index.boxes) + len(index.cylinders) + 1


def ray_ops_per_step(height: int, width: int, num_primitives: int,
                     ops_per_test: int = RAY_OPS_PER_TEST) -> int:
    """Elementwise ops of one depth image: every pixel against every primitive."""
    return height * width * num_primitives * ops_per_test


def gridmap_bytes_per_step(height: int, width: int, gcfg, channels: int = 2) -> int:
    """Memory bytes one grid-map update + readout must move (``gcfg``: ``GridMapConfig``).

    Counted as in :func:`rspt_jax.perception.gridmap.update_map` / ``local_map``:
    - read the depth and hit-id images once (``IMAGE_PIXEL_BYTES`` per pixel);
    - hits: one cell read + written per pixel (``2 * GRID_CELL_BYTES``);
    - free space: one scan ray per image *column* (a column has one azimuth), sampled every
      ``free_step_m`` up to ``max_range``: ``ceil(max_range / free_step_m)`` cells read +
      written per column, whatever the free length (the samples are all computed and
      masked);
    - readout: ``local_cells^2 * readout_subsamples^2`` cells gathered, and
      ``local_cells^2 * channels`` float32 written.
    The implementation also zero-fills two count grids and makes a dense pass over the
    whole world grid (``world_cells^2`` cells); a sparse update would not, so that is left
    out of the floor.
    """
    free_samples = int(math.ceil(gcfg.max_range / gcfg.free_step_m))
    image = height * width * IMAGE_PIXEL_BYTES
    hits = height * width * 2 * GRID_CELL_BYTES
    free = width * free_samples * 2 * GRID_CELL_BYTES
    cells = gcfg.local_cells * gcfg.local_cells
    readout = cells * gcfg.readout_subsamples ** 2 * GRID_CELL_BYTES + cells * channels * MAP_CHANNEL_BYTES
    return image + hits + free + readout


def tree_nbytes(tree) -> int:
    """Sum of ``nbytes`` of the array leaves of a pytree."""
    return int(sum(getattr(x, "nbytes", 0) for x in jax.tree_util.tree_leaves(tree)))


def physics_bytes_per_step(data, substeps: int) -> int:
    """Bytes of one env's ``mjx.Data`` read and written once per physics substep.

    A loose lower bound: a physics step touches its whole state at least once in and once
    out, and really reads and writes intermediate arrays (contacts, Jacobians, the
    constraint solve) many times over; it ignores compute entirely.
    """
    return 2 * substeps * tree_nbytes(data)


def _sub_jaxprs(value):
    """Jaxprs found in an equation parameter (a jaxpr, closed jaxpr, or a tuple of them)."""
    if hasattr(value, "eqns"):
        return [value]
    if hasattr(value, "jaxpr") and hasattr(value.jaxpr, "eqns"):
        return [value.jaxpr]
    if isinstance(value, (tuple, list)):
        return [j for v in value for j in _sub_jaxprs(v)]
    return []


def jaxpr_matmul_flops(jaxpr) -> int:
    """FLOPs of the ``dot_general`` and ``conv_general_dilated`` equations of a jaxpr.

    A dot of batch b, contraction c and free sizes m, n costs ``2 b c m n`` (a Dense kernel
    (i, o) applied to one sample: ``2 i o``); a convolution ``2 * output elements *
    kernel elements per output feature`` (a kernel (kh, kw, ci, co): ``2 kh kw ci co`` per
    output pixel). ``scan`` bodies count ``length`` times (LSTM steps), ``cond`` its most
    expensive branch, ``while`` bodies once (trip count unknown), other nested jaxprs (jit,
    custom_jvp/vjp, remat) once. Elementwise work (activations, LSTM gates, softmax) is not
    counted: the floor of a network is its matmul work.
    """
    jaxpr = jaxpr.jaxpr if hasattr(jaxpr, "jaxpr") and hasattr(jaxpr.jaxpr, "eqns") else jaxpr
    total = 0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            lhs, rhs = eqn.invars[0].aval.shape, eqn.invars[1].aval.shape
            (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
            batch = math.prod(lhs[i] for i in lb)
            contract = math.prod(lhs[i] for i in lc)
            m = math.prod(lhs) // max(batch * contract, 1)
            n = math.prod(rhs) // max(batch * contract, 1)
            total += 2 * batch * contract * m * n
        elif name == "conv_general_dilated":
            out, rhs = eqn.outvars[0].aval.shape, eqn.invars[1].aval.shape
            out_features = rhs[eqn.params["dimension_numbers"].rhs_spec[0]]
            total += 2 * math.prod(out) * (math.prod(rhs) // out_features)
        else:
            subs = [j for v in eqn.params.values() for j in _sub_jaxprs(v)]
            if not subs:
                continue
            if name == "scan":
                total += eqn.params["length"] * sum(jaxpr_matmul_flops(j) for j in subs)
            elif name == "cond":
                total += max(jaxpr_matmul_flops(j) for j in subs)
            else:
                total += sum(jaxpr_matmul_flops(j) for j in subs)
    return total


def forward_flops(fn: Callable, *args) -> int:
    """Matmul FLOPs of ``fn(*args)`` (see :func:`jaxpr_matmul_flops`); ``args`` may be
    ``jax.ShapeDtypeStruct`` pytrees (nothing runs). Pass batch-1 inputs for per-sample
    figures."""
    return jaxpr_matmul_flops(jax.make_jaxpr(fn)(*args))


def ppo_flops_per_step(forward_flops_per_sample: float, num_epochs: int) -> float:
    """PPO learning FLOPs per env step of one agent: every transition goes forward and
    backward (``FWD_BWD_FACTOR`` forwards) once per epoch."""
    return FWD_BWD_FACTOR * forward_flops_per_sample * num_epochs


def predictor_update_flops_per_step(forward_flops_per_sample: float, batch: int,
                                    steps_per_update: int) -> float:
    """Predictor learning FLOPs per env step: one update of ``batch`` windows (forward +
    backward) per ``steps_per_update`` = num_envs x rollout_steps env steps."""
    return FWD_BWD_FACTOR * forward_flops_per_sample * batch / steps_per_update


# Cumulative parts of the env stages: each stage does the work of its own part and all
# parts before it (the order of the module docstring).
_STAGE_PARTS = {"physics": 1, "depth": 2, "depth_mjx": 2, "perception": 3, "policies": 4, "train": 5}


def env_stage_work(stage: str, physics_bytes: float, ray_ops: float = 0, grid_bytes: float = 0,
                   net_flops: float = 0, learn_flops: float = 0) -> list[Work]:
    """The floor terms of one env step of ``stage``.

    ``physics`` (mjx.Data bytes at the memory bandwidth); ``depth`` / ``depth_mjx`` + the
    ray tests (elementwise ops; ``depth_mjx`` gets the caster's count, it renders the same
    image); ``perception`` + the grid map (bytes); ``policies`` + forward FLOPs of both
    policies and the predictor (fp32 matmul rate); ``train`` + PPO and predictor learning
    FLOPs.
    """
    if stage not in _STAGE_PARTS:
        raise ValueError(f"no floor model for stage {stage!r}")
    parts = [Work("physics", physics_bytes, "mem_bytes_s"), Work("rays", ray_ops, "elementwise_ops_s"),
             Work("map", grid_bytes, "mem_bytes_s"), Work("nets", net_flops, "matmul_f32_flop_s"),
             Work("learn", learn_flops, "matmul_f32_flop_s")]
    return parts[:_STAGE_PARTS[stage]]


def floor_seconds(work: Sequence[Work], rates: dict) -> float | None:
    """Least time of the work: ``sum(amount / rates[rate])``; None if a rate is missing."""
    total = 0.0
    for w in work:
        r = rates.get(w.rate)
        if not r or not np.isfinite(r) or r <= 0:
            return None
        total += w.amount / r
    return total


def floor_sps(work: Sequence[Work], rates: dict) -> float | None:
    """The floor in steps (or samples) per second: ``1 / floor_seconds``."""
    t = floor_seconds(work, rates)
    return None if t is None or t <= 0 else 1.0 / t


def _si(x: float) -> str:
    for p, s in ((1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= p:
            return f"{x / p:.3g}{s}"
    return f"{x:.3g}"


def floor_basis(work: Sequence[Work], rates: dict) -> str:
    """A short account of the floor, e.g. ``physics 65.2kB@mem 12GB/s + rays 1.5Mop@elem
    40Gop/s``."""
    out = []
    for w in work:
        unit = RATE_UNITS[w.rate]
        r = rates.get(w.rate)
        rate = f"{_si(r)}{unit}/s" if r else "n/a"
        out.append(f"{w.name} {_si(w.amount)}{unit}@{RATE_SHORT[w.rate]} {rate}")
    return " + ".join(out)


# ============================================================================= floors: rates
@dataclasses.dataclass(frozen=True)
class RateSizes:
    """Sizes of the micro-benchmarks.

    Attributes:
      elementwise_elems: fp32 elements of the elementwise chain.
      elementwise_links: links of the chain ``x = max(x * a, b)`` (2 ops each, fused into
        one kernel; a multiply and a max cannot contract into one FMA, so this counts
        instructions like the caster's max/min/compare/select).
      copy_elems: fp32 elements of the bandwidth test ``y = x + 1`` (read + write).
      matmul_n: side of the square matmul.
      bf16: also time a bf16 matmul.
    """

    elementwise_elems: int
    elementwise_links: int
    copy_elems: int
    matmul_n: int
    bf16: bool


def default_rate_sizes(platform_name: str) -> RateSizes:
    """Large enough to reach the device's rates (the GPU sizes need ~3 GiB), small on CPU."""
    if platform_name == "cpu":
        return RateSizes(elementwise_elems=2 ** 20, elementwise_links=128, copy_elems=2 ** 24,
                         matmul_n=1024, bf16=False)
    return RateSizes(elementwise_elems=2 ** 26, elementwise_links=512, copy_elems=2 ** 28,
                     matmul_n=8192, bf16=True)


def _timed_repeats(call: Callable[[int], Any], repeats: int) -> tuple[Any, list[float]]:
    """One warm-up ``call(0)``, then ``repeats`` timed calls ``call(1)`` .. ``call(repeats)``,
    each waited for; returns the last call's result and the timed calls' seconds."""
    out = jax.block_until_ready(call(0))
    times = []
    for r in range(1, repeats + 1):
        t0 = time.perf_counter()
        out = jax.block_until_ready(call(r))
        times.append(time.perf_counter() - t0)
    return out, times


def _time_calls(fn: Callable, args: tuple, repeats: int) -> list[float]:
    """Compiles ``fn`` apart, runs one warm-up call, returns ``repeats`` timed calls (s)."""
    compiled = jax.jit(fn).lower(*args).compile()
    return _timed_repeats(lambda _: compiled(*args), repeats)[1]


def measure_rates(repeats: int = 5, sizes: RateSizes | None = None) -> dict:
    """The device's rates by micro-benchmarks (median of ``repeats`` timed calls each).

    Returns ``elementwise_ops_s`` (fp32 ops/s), ``mem_bytes_s`` (bytes read + written per
    second), ``matmul_f32_flop_s`` (fp32 inputs, default precision, as the networks run),
    ``matmul_bf16_flop_s`` (None where not timed) and ``rate_sizes``.
    """
    sizes = sizes or default_rate_sizes(jax.devices()[0].platform)
    out: dict[str, Any] = {}
    # Inputs are constants passed as arguments (not folded); their values do not change the
    # timing, and no PRNG program has to compile.

    links = sizes.elementwise_links

    def chain(x, a, b):
        for _ in range(links):
            x = jnp.maximum(x * a, b)
        return x

    x = jnp.full((sizes.elementwise_elems,), 1.5, jnp.float32)
    t = statistics.median(_time_calls(chain, (x, jnp.float32(0.9999), jnp.float32(0.5)), repeats))
    out["elementwise_ops_s"] = 2 * links * sizes.elementwise_elems / t
    del x

    y = jnp.zeros((sizes.copy_elems,), jnp.float32)
    t = statistics.median(_time_calls(lambda v: v + 1.0, (y,), repeats))
    out["mem_bytes_s"] = 2 * 4 * sizes.copy_elems / t
    del y

    n = sizes.matmul_n
    dtypes = [("matmul_f32_flop_s", jnp.float32)] + ([("matmul_bf16_flop_s", jnp.bfloat16)] if sizes.bf16 else [])
    out["matmul_bf16_flop_s"] = None
    for name, dt in dtypes:
        a = jnp.full((n, n), 0.5, dt)
        b = jnp.full((n, n), 0.25, dt)
        t = statistics.median(_time_calls(jnp.matmul, (a, b), repeats))
        out[name] = 2 * n ** 3 / t
        del a, b
    out["rate_sizes"] = dataclasses.asdict(sizes)
    return out


# ============================================================================= env stages
def _random_actions(key, n):
    return jax.random.randint(key, (n, 2), 0, 7)


def _env_scan(env: TrackingEnv, steps: int, measure: Callable) -> Callable:
    """A scan of env steps (random tracker actions) + auto-reset; ``measure(states)`` adds
    the stage's extra work and returns a scalar that keeps it from being optimised away."""
    def run(state: EnvState, key):
        def body(carry, k):
            s, acc = carry
            s = jax.vmap(env.step)(s, _random_actions(k, s.t.shape[0]))
            s = jax.vmap(env.auto_reset)(s)
            return (s, acc + measure(s)), None

        (state, acc), _ = jax.lax.scan(body, (state, jnp.float32(0)), jax.random.split(key, steps))
        return state, acc

    return run


def _stage_physics(env: TrackingEnv, steps: int) -> Callable:
    return _env_scan(env, steps, lambda s: s.reward[:, 0].sum())


def _stage_depth(env: TrackingEnv, steps: int) -> Callable:
    def measure(s):
        depth, ids = jax.vmap(env.render)(s)
        return depth.mean() + ids.mean()

    return _env_scan(env, steps, measure)


def _stage_depth_mjx(env: TrackingEnv, steps: int) -> Callable:
    from mujoco import mjx

    from rspt_jax.sim.model import apply_layout_mjx

    group = (1, 0, 0, 0, 0, 0)
    body_id = env.index.tracker_body

    def render_one(s: EnvState):
        model = apply_layout_mjx(env.mjx_model, s.layout, env.index)
        pose = s.data.qpos[0:3]
        dirs = world_directions(env.cfg.camera, pose[2])
        origin = jnp.stack([pose[0], pose[1], jnp.float32(env.cfg.camera.mount_height)])
        dist, gid = jax.vmap(lambda v: mjx.ray(model, s.data, origin, v, group, True, body_id))(dirs)
        return dist, gid

    def measure(s):
        dist, gid = jax.vmap(render_one)(s)
        return dist.mean() + gid.mean()

    return _env_scan(env, steps, measure)


def _stage_perception(env: TrackingEnv, steps: int) -> Callable:
    sensor = sensing.Sensor(env=env)  # the default perception config, localised target

    def run(state: EnvState, key):
        p = sensing.init_memory(sensor, state)

        def body(carry, k):
            s, p, acc = carry
            k_a, k_p = jax.random.split(k)
            # the sensing step of the training loop; it reads no percept, so none is carried
            nxt, _ = sensing.step(sensor, sensing.SenseState(env=s, percept_state=p, percept=None),
                                  _random_actions(k_a, s.t.shape[0]), k_p)
            percept = nxt.percept
            return (nxt.env, nxt.percept_state, acc + percept.local_map.mean() + percept.vis.mean()), None

        (state, _, acc), _ = jax.lax.scan(body, (state, p, jnp.float32(0)), jax.random.split(key, steps))
        return state, acc

    return run


STAGES = {
    "physics": (_stage_physics, False),
    "depth": (_stage_depth, True),
    "depth_mjx": (_stage_depth_mjx, True),
    "perception": (_stage_perception, True),
}
TRAIN_STAGES = ("policies", "train")


PREDICTOR_STAGE = "predictor"
BRAX_STAGE = "brax_ppo"  # Brax's own PPO on the Brax view of our env (rspt_jax/brax_env.py)
SAMPLES_UNIT = "samples/s"


@dataclasses.dataclass(frozen=True)
class BenchArgs:
    """Command-line arguments of the benchmark.

    Attributes:
      stages: stage names to time (see module docstring).
      num_envs: batch sizes (the predictor's forward batch too).
      depth_sizes: square image sizes for stages that render depth.
      steps: env steps per timed call (one jitted scan); predictor forwards per timed call.
      repeats: timed calls per configuration (after one warm-up).
      max_geom_pairs: collision-pair budgets to compare (physics-only stages).
      casters: depth casters to compare in the rendering stages ("auto", "prism", "general"; see
        rspt_jax/sim/camera.py).
      substeps: physics substeps per control step to compare (physics-only stages).
      family: scene family.
      seed: PRNG seed.
      json: path of the JSON output ('' = none).
      predictor: predictor kinds of the predictor stage ("mdn", "kf", "regression").
      predictor_batch: windows per predictor update (the training loop's predictor_batch).
      predictor_updates: predictor updates per timed call.
      floors: measure the device's rates and give each row its floor.
      plot: path of a PNG of SPS against num_envs ('' = none).
      plot_from: draw ``plot`` from this JSON (written by ``--json``) and measure nothing.
      profile: directory for a ``jax.profiler`` trace of one timed call of each train-stage row
        and its per-stage summary (rspt_jax/evaluate/profile.py; '' = none).
      sets: ``KEY=VALUE`` overrides of the train stages' TrainConfig (dotted field paths).
      num_seeds: seeds trained side by side in one program by the ``policies`` / ``train``
        stages (``TrainConfig.num_seeds``); their SPS is summed over seeds.
    """

    stages: tuple[str, ...] = ("physics", "depth", "perception", "policies", "train", PREDICTOR_STAGE)
    num_envs: tuple[int, ...] = (256, 1024, 2048, 4096, 8192)
    depth_sizes: tuple[int, ...] = (32, 64)
    steps: int = 50
    repeats: int = 3
    max_geom_pairs: tuple[int, ...] = (8,)
    casters: tuple[str, ...] = (CameraConfig().caster,)
    substeps: tuple[int, ...] = (EnvConfig().substeps,)
    family: str = "flexible_room"
    seed: int = 0
    json: str = ""
    predictor: tuple[str, ...] = ("mdn",)
    predictor_batch: tuple[int, ...] = (TrainConfig().predictor_batch,)
    predictor_updates: int = 5
    floors: bool = True
    plot: str = ""
    plot_from: str = ""
    profile: str = ""
    sets: tuple[str, ...] = ()
    num_seeds: int = 1


def _peak_bytes():
    try:
        stats = jax.devices()[0].memory_stats() or {}
    except Exception:  # noqa: BLE001 - some backends do not report
        return None
    return stats.get("peak_bytes_in_use")


def env_step_facts(env: TrackingEnv, pcfg=None) -> dict:
    """Work inputs of one env step of ``env``: ``physics_bytes`` (its mjx.Data, read and
    written per substep), ``ray_ops`` (its camera against its ray scene) and ``grid_bytes``
    (the grid map of ``pcfg``, default ``PerceptionConfig()`` as the perception stage)."""
    from mujoco import mjx

    from rspt_jax.perception import gridmap, pipeline

    pcfg = pcfg or pipeline.PerceptionConfig()
    cam = env.cfg.camera
    g = pcfg.gridmap
    channels = jax.eval_shape(lambda: gridmap.local_map(gridmap.init_map(g), jnp.zeros(3), g)).shape[-1]
    return {"physics_bytes": physics_bytes_per_step(mjx.make_data(env.mj_model), env.cfg.substeps),
            "ray_ops": ray_ops_per_step(cam.height, cam.width, ray_primitive_count(env.index)),
            "grid_bytes": gridmap_bytes_per_step(cam.height, cam.width, g, channels)}


def _batch1(tree):
    """ShapeDtypeStructs of ``tree`` with the leading (batch) dim set to 1."""
    return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct((1,) + tuple(x.shape[1:]), x.dtype), tree)


def _shapes(tree):
    return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), tree)


def train_network_flops(system, runner) -> dict:
    """Per-sample forward matmul FLOPs of the tracker net, the target net and the predictor,
    traced from the training loop's own observation (``loop.observe``) of ``runner``
    (arrays or ShapeDtypeStructs; nothing runs)."""
    from rspt_jax.control.loop import observe

    obs = _batch1(jax.eval_shape(lambda r: observe(system, r.predictor.params, r.percept, r.env), runner))
    pc = _batch1(runner.percept)
    return {
        "tracker": forward_flops(system.tracker_net.apply, _shapes(runner.tracker.params), obs.tracker),
        "target": forward_flops(system.target_net.apply, _shapes(runner.target.params), obs.target),
        "predictor": forward_flops(system.predictor.predict, _shapes(runner.predictor.params),
                                   pc.local_map, pc.history, pc.history_mask),
    }


def train_stage_work(stage: str, cfg: TrainConfig, facts: dict, nets: dict) -> list[Work]:
    """Floor terms of ``policies`` / ``train`` for the training config ``cfg``: nets = the
    forward of both policies (+ the predictor when the tracker uses it); learn = PPO of the
    tracker (+ the target when adversarial) + the predictor update (none for the KF)."""
    net = nets["tracker"] + nets["target"] + (nets["predictor"] if cfg.use_pred else 0)
    learn = ppo_flops_per_step(nets["tracker"], cfg.tracker_ppo.num_epochs)
    if cfg.adversarial:
        learn += ppo_flops_per_step(nets["target"], cfg.target_ppo.num_epochs)
    if cfg.predictor.kind != "kf":
        learn += predictor_update_flops_per_step(nets["predictor"], cfg.predictor_batch, cfg.steps_per_update)
    return env_stage_work(stage, facts["physics_bytes"], facts["ray_ops"], facts["grid_bytes"], net, learn)


def _row_caster(stage: str, size: int | None, caster: str) -> str | None:
    """The caster a row renders with: None without depth or with ``mjx.ray``."""
    return resolve_caster(caster) if size and stage != "depth_mjx" else None


def time_stage(stage: str, num_envs: int, size: int | None, args: BenchArgs,
               max_geom_pairs: int = 8, substeps: int = EnvConfig().substeps,
               caster: str = CameraConfig().caster) -> dict:
    """Compiles and times one stage; returns a result row (with its floor terms under
    ``"_work"``)."""
    cam = CameraConfig(height=size, width=size, caster=caster) if size else CameraConfig()
    env = TrackingEnv(EnvConfig(family=args.family, camera=cam, max_geom_pairs=max_geom_pairs,
                                substeps=substeps))
    make, _ = STAGES[stage]
    run = jax.jit(make(env, args.steps), donate_argnums=(0,))
    key = jax.random.PRNGKey(args.seed)
    state = env.reset_batch(key, num_envs)
    t0 = time.perf_counter()
    compiled = run.lower(state, key).compile()
    compile_s = time.perf_counter() - t0

    def call(r):
        nonlocal state
        state, acc = compiled(state, jax.random.fold_in(key, r) if r else key)
        return acc

    acc, times = _timed_repeats(call, args.repeats)
    sps = [num_envs * args.steps / t for t in times]
    facts = env_step_facts(env)
    return {
        "stage": stage, "num_envs": num_envs, "depth": size, "steps": args.steps,
        "max_geom_pairs": max_geom_pairs, "substeps": substeps, "caster": _row_caster(stage, size, caster),
        "compile_s": round(compile_s, 2), "sps_median": statistics.median(sps),
        "sps_min": min(sps), "sps_max": max(sps), "peak_bytes": _peak_bytes(),
        "checksum_finite": bool(np.isfinite(float(acc))),
        "_work": env_stage_work(stage, facts["physics_bytes"], facts["ray_ops"], facts["grid_bytes"]),
    }


def _parse_value(text: str, current: Any) -> Any:
    """``text`` as a value of the type of ``current`` (bool, int, float, str; None: a number if
    it reads as one, ``none`` for None, else the string)."""
    if text.lower() == "none":
        return None
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"expected true or false, got {text!r}")
        return text.lower() in ("true", "1")
    if isinstance(current, (int, float)) or current is None:
        for conv in ((int, float) if not isinstance(current, float) else (float,)):
            try:
                return conv(text)
            except ValueError:
                pass
        if current is not None:
            raise ValueError(f"expected a number, got {text!r}")
    return text


def apply_overrides(cfg: Any, sets: Sequence[str]) -> Any:
    """``cfg`` (a frozen dataclass tree) with ``KEY=VALUE`` overrides, KEY a dotted field path
    (``tracker_net.conv_impl=im2col``, ``env.substeps=2``); raises ValueError naming the key."""
    for item in sets:
        key, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        path = key.split(".")

        def replace(node, names):
            if not dataclasses.is_dataclass(node) or names[0] not in {f.name for f in dataclasses.fields(node)}:
                raise ValueError(f"--set {item!r}: no field {names[0]!r} in {type(node).__name__}")
            value = getattr(node, names[0])
            try:
                new = _parse_value(text, value) if len(names) == 1 else replace(value, names[1:])
            except ValueError as e:
                raise ValueError(f"--set {item!r}: {e}") from None if len(names) == 1 else e
            return dataclasses.replace(node, **{names[0]: new})

        cfg = replace(cfg, path)
    return cfg


def time_train_stage(stage: str, num_envs: int, size: int, args: BenchArgs,
                     caster: str = CameraConfig().caster) -> dict:
    """Times the acting rollout ("policies") or the whole update ("train") of make_train."""
    from rspt_jax.control.loop import make_train_parts

    cfg = TrainConfig(env=EnvConfig(family=args.family, target_mode="policy",
                                    camera=CameraConfig(height=size, width=size, caster=caster)),
                      num_envs=num_envs, rollout_steps=args.steps, seed=args.seed, num_seeds=args.num_seeds)
    cfg = apply_overrides(cfg, args.sets)
    parts = _over_seeds(make_train_parts(cfg), cfg.num_seeds)
    fn = parts["rollout"] if stage == "policies" else parts["update"]
    run = jax.jit(fn, donate_argnums=(0,))
    runner = jax.jit(parts["init"])(seeds.init_keys(cfg))
    work = train_stage_work(stage, cfg, env_step_facts(parts["system"].env, cfg.perception),
                            train_network_flops(parts["system"], seeds.one_seed(runner)))
    t0 = time.perf_counter()
    compiled = run.lower(runner).compile()
    compile_s = time.perf_counter() - t0

    def call(_):
        nonlocal runner
        runner, out = compiled(runner)
        return out

    out, times = _timed_repeats(call, args.repeats)
    sps = [cfg.num_seeds * num_envs * args.steps / t for t in times]  # summed over seeds
    profiled = None
    if args.profile:
        from rspt_jax.evaluate import profile

        tag = f"{stage}_{num_envs}_{size}_{resolve_caster(caster)}"
        try:
            summary = profile.profile_call(lambda: call(None), compiled.as_text(), args.profile, tag)
        except Exception as e:  # noqa: BLE001 - the timed row stands without its profile
            profiled = {"tag": tag, "error": f"{type(e).__name__}: {str(e)[:200]}"}
            print(f"# profile {tag} failed: {profiled['error']}", flush=True)
        else:
            profiled = {"tag": tag, "device_ms": summary["device_ms"], "wall_ms": summary["wall_ms"],
                        "stages": summary["stages"]}
    finite = all(bool(np.all(np.isfinite(np.asarray(x)))) for x in jax.tree_util.tree_leaves(out)
                 if np.asarray(x).dtype.kind == "f")
    return {"stage": stage, "num_envs": num_envs, "depth": size, "steps": args.steps, "max_geom_pairs": cfg.env.max_geom_pairs,
            "substeps": cfg.env.substeps, "caster": resolve_caster(caster), "compile_s": round(compile_s, 2), "sps_median": statistics.median(sps),
            "sps_min": min(sps), "sps_max": max(sps), "peak_bytes": _peak_bytes(), "checksum_finite": finite,
            "num_seeds": cfg.num_seeds, "_work": work, **({"sets": list(args.sets)} if args.sets else {}),
            **({"profile": profiled} if profiled else {})}


def _over_seeds(parts: dict, num_seeds: int) -> dict:
    """``make_train_parts`` with init / rollout / update over ``num_seeds`` seeds (one program;
    rspt_jax/control/seeds.py); the parts themselves for one seed."""
    if num_seeds == 1:
        return parts
    init, rollout, update = seeds.over_seeds(parts["init"], parts["rollout"], parts["update"])
    return {**parts, "init": init, "rollout": rollout, "update": update}


# ============================================================================= predictor stage
def prediction_batch_shapes(cfg, batch: int):
    """ShapeDtypeStructs of a :class:`PredictionBatch` of ``batch`` windows of ``cfg`` (a
    ``PredictorConfig``): map (B, map_cells, map_cells, map_in_channels), history (B, H, 2),
    history_mask (B, H) bool, future (B, F, 2), future_mask (B, F) bool."""
    from rspt_jax.predict import PredictionBatch

    f32, s, c = jnp.float32, cfg.map_cells, cfg.map_in_channels
    return PredictionBatch(map=jax.ShapeDtypeStruct((batch, s, s, c), f32),
                           history=jax.ShapeDtypeStruct((batch, cfg.history_len, 2), f32),
                           history_mask=jax.ShapeDtypeStruct((batch, cfg.history_len), jnp.bool_),
                           future=jax.ShapeDtypeStruct((batch, cfg.future_len, 2), f32),
                           future_mask=jax.ShapeDtypeStruct((batch, cfg.future_len), jnp.bool_))


def random_prediction_batch(cfg, batch: int, seed: int = 0):
    """Random windows of :func:`prediction_batch_shapes` (host NumPy RNG, so no PRNG program
    compiles): maps in [0, 1], positions ~ N(0, 3 m), masks valid with probability 0.8 (history)
    and 0.9 (future)."""
    from rspt_jax.predict import PredictionBatch

    rng = np.random.default_rng(seed)
    sh = prediction_batch_shapes(cfg, batch)
    pos = lambda x: jnp.asarray(3.0 * rng.standard_normal(x.shape, np.float32))  # noqa: E731
    return PredictionBatch(map=jnp.asarray(rng.random(sh.map.shape, np.float32)),
                           history=pos(sh.history),
                           history_mask=jnp.asarray(rng.random(sh.history_mask.shape) < 0.8),
                           future=pos(sh.future),
                           future_mask=jnp.asarray(rng.random(sh.future_mask.shape) < 0.9))


def random_params(shapes, seed: int = 0):
    """Parameters of the given shapes (from ``jax.eval_shape(init, key)``), drawn on the host
    like a LeCun-normal init: kernels ~ N(0, 1 / fan_in) with fan_in = all dims but the last,
    vectors (biases) 0. For timing only; the real init would compile a PRNG program."""
    rng = np.random.default_rng(seed)

    def fill(x):
        if len(x.shape) < 2:
            return jnp.zeros(x.shape, x.dtype)
        fan_in = math.prod(x.shape[:-1])
        return jnp.asarray((rng.standard_normal(x.shape) / math.sqrt(fan_in)).astype(x.dtype))

    return jax.tree_util.tree_map(fill, shapes)


def random_train_state(cfg, predictor, seed: int = 0):
    """A ``PredictorTrainState`` with :func:`random_params` and a fresh optimizer state of
    ``predict.trainer.make_optimizer``."""
    from rspt_jax.predict import PredictorTrainState, make_optimizer

    params = random_params(jax.eval_shape(predictor.init, jax.ShapeDtypeStruct((2,), jnp.uint32)), seed)
    return PredictorTrainState(params=params, opt_state=jax.jit(make_optimizer(cfg).init)(params),
                               step=jnp.zeros((), jnp.int32))


def predictor_forward_flops(predictor, params) -> int:
    """Per-sample forward matmul FLOPs of ``predictor`` (traced at batch 1)."""
    one = prediction_batch_shapes(predictor.config, 1)
    return forward_flops(predictor.predict, _shapes(params), one.map, one.history, one.history_mask)


def time_predictor_stage(cfg, mode: str, batch: int, args: BenchArgs) -> dict:
    """Times the predictor of ``cfg`` (a ``PredictorConfig``) with random parameters on
    random inputs of the training shapes (:func:`random_prediction_batch`); a row in
    samples/s, with its floor terms under ``"_work"``.

    ``mode="forward"``: a timed call is a jitted scan of ``args.steps`` calls of ``predict``
    at ``batch`` (as in the rollout's scan; each call's inputs are nudged by the previous
    output so nothing is hoisted); ``mode="update"``: a timed call is
    ``args.predictor_updates`` calls of the jitted supervised update (``make_update``, Adam +
    clipping; one per program, as in the training loop) on one batch of ``batch`` windows.
    """
    from rspt_jax.predict import make_predictor, make_update

    if mode not in ("forward", "update"):
        raise ValueError(f"mode must be 'forward' or 'update', got {mode!r}")
    predictor = make_predictor(cfg)
    state = random_train_state(cfg, predictor, args.seed)
    data = random_prediction_batch(cfg, batch, args.seed + 1)
    fwd = predictor_forward_flops(predictor, state.params)
    if mode == "forward":
        steps = args.steps

        def run(params, b):
            def body(acc, _):
                eps = 1e-6 * acc
                g = predictor.predict(params, b.map + eps, b.history + eps, b.history_mask)
                return acc + g.logits.mean() + g.mean.mean() + g.std.mean(), None

            acc, _ = jax.lax.scan(body, jnp.float32(0), None, length=steps)
            return acc

        lower = lambda: jax.jit(run).lower(state.params, data)  # noqa: E731
        work = [Work("predictor fwd", fwd, "matmul_f32_flop_s")]
    else:
        # One update per program, as in the training loop (a scan of updates runs ~8x slower
        # per update on XLA:CPU); a timed call dispatches ``predictor_updates`` of them.
        steps = args.predictor_updates
        update = make_update(cfg, predictor)

        def run(s, b):
            s, m = update(s, b)
            return s, m["nll"]

        lower = lambda: jax.jit(run, donate_argnums=(0,)).lower(state, data)  # noqa: E731
        work = [Work("predictor fwd+bwd", FWD_BWD_FACTOR * fwd, "matmul_f32_flop_s")]
    t0 = time.perf_counter()
    compiled = lower().compile()
    compile_s = time.perf_counter() - t0

    def call(_):
        nonlocal state
        if mode == "forward":
            return compiled(state.params, data)
        acc = jnp.float32(0)
        for _ in range(steps):
            state, nll = compiled(state, data)
            acc = acc + nll
        return acc

    acc, times = _timed_repeats(call, args.repeats)
    sps = [batch * steps / t for t in times]
    return {"stage": PREDICTOR_STAGE, "kind": cfg.kind, "mode": mode,
            "num_envs": batch if mode == "forward" else None, "batch": batch, "steps": steps,
            "unit": SAMPLES_UNIT, "compile_s": round(compile_s, 2), "sps_median": statistics.median(sps),
            "sps_min": min(sps), "sps_max": max(sps), "peak_bytes": _peak_bytes(),
            "checksum_finite": bool(np.isfinite(float(acc))), "_work": work}


def time_brax_stage(num_envs: int, size: int, args: BenchArgs) -> dict:
    """Env steps/s of Brax's PPO on the Brax view of the env (``--repeats`` timed updates after
    the first, which compiles): the row beside our ``train`` stage."""
    from rspt_jax.brax_env import BraxTrackingEnv, train_brax_ppo

    cfg = TrainConfig(env=EnvConfig(family=args.family, camera=CameraConfig(height=size, width=size)), seed=args.seed)
    t0 = time.perf_counter()
    _, _, sps = train_brax_ppo(BraxTrackingEnv(cfg), num_envs, unroll_length=args.steps, num_updates=args.repeats + 1,
                               seed=args.seed)
    timed = sps[1:] or sps
    return {"stage": BRAX_STAGE, "num_envs": num_envs, "depth": size, "steps": args.steps,
            "compile_s": round(time.perf_counter() - t0 - sum(num_envs * args.steps / x for x in timed), 2),
            "sps_median": statistics.median(timed), "sps_min": min(timed), "sps_max": max(timed),
            "peak_bytes": _peak_bytes(), "checksum_finite": True}


# ============================================================================= plot
def _row_x(row: dict):
    x = row.get("num_envs")
    return x if x else row.get("batch")


def _row_group(row: dict) -> tuple:
    if row.get("stage") == PREDICTOR_STAGE:
        return (PREDICTOR_STAGE, row.get("kind"), row.get("mode"))
    return (row.get("stage"), row.get("depth"), row.get("max_geom_pairs"), row.get("substeps"), row.get("caster"))


def _group_label(group: tuple, rows: list[dict]) -> str:
    if group[0] == PREDICTOR_STAGE:
        return f"predictor {group[1]} {group[2]}" + (" (x = batch)" if group[2] == "update" else "")
    stage, depth, pairs, sub, caster = group
    same = [r for r in rows if r.get("stage") == stage]
    label = stage + (f" {depth}x{depth}" if depth else "")
    if len({r.get("max_geom_pairs") for r in same}) > 1:
        label += f" pairs {pairs}"
    if len({r.get("substeps") for r in same}) > 1:
        label += f" sub {sub}"
    if len({r.get("caster") for r in same}) > 1:
        label += f" {caster}"
    return label


def plot_rows(rows: Sequence[dict], path: str, title: str = "") -> str:
    """Draws SPS against num_envs (log-log) to a PNG at ``path`` (matplotlib, Agg): one line
    per stage, depth and physics setting (predictor rows, in samples/s, in a panel of their
    own), each row's ``floor_sps`` dashed in the line's colour where present. Rows without a
    measured SPS (errors) are skipped; ValueError if none is left."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    good = [r for r in rows if r.get("sps_median") and _row_x(r)]
    if not good:
        raise ValueError("no rows with a measured SPS to plot")
    panels = [(u, [r for r in good if (r.get("unit") == SAMPLES_UNIT) == (u == SAMPLES_UNIT)])
              for u in ("env steps/s", SAMPLES_UNIT)]
    panels = [(u, rs) for u, rs in panels if rs]
    fig = Figure(figsize=(7.5 * len(panels), 5.5))
    FigureCanvasAgg(fig)
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (unit, rs) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        groups: dict[tuple, list[dict]] = {}
        for r in rs:
            groups.setdefault(_row_group(r), []).append(r)
        any_floor = False
        for j, (g, grs) in enumerate(groups.items()):
            grs = sorted(grs, key=_row_x)
            c = colours[j % len(colours)]
            ax.plot([_row_x(r) for r in grs], [r["sps_median"] for r in grs], "-o", color=c,
                    label=_group_label(g, rs))
            fl = [(_row_x(r), r["floor_sps"]) for r in grs if r.get("floor_sps")]
            if fl:
                any_floor = True
                ax.plot([x for x, _ in fl], [y for _, y in fl], "--x", color=c, alpha=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("num_envs" if unit != SAMPLES_UNIT else "batch (samples per call)")
        ax.set_ylabel(unit)
        ax.grid(True, which="both", alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if any_floor:
            handles.append(Line2D([], [], color="grey", ls="--", marker="x"))
            labels.append("floor (same colour)")
        ax.legend(handles, labels, fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _plot_title(header: dict) -> str:
    dev, plat = header.get("device", ""), header.get("platform", "")
    dev = f"{dev} ({plat})" if plat and plat != dev else dev
    return " ".join(str(x) for x in (dev, header.get("date", "")) if x)


# ============================================================================= CLI
def _load_rows(path: str) -> tuple[dict, list]:
    """(header, rows) of a JSON written by ``--json``; ValueError with the reason if not."""
    try:
        with open(path) as f:
            data = json.load(f)
    except OSError as e:
        raise ValueError(f"cannot read {path!r}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path!r} is not JSON: {e}") from None
    if not isinstance(data, dict) or not isinstance(data.get("rows"), list):
        raise ValueError(f"{path!r} has no 'rows' list: expected a file written by --json")
    return data.get("header") or {}, data["rows"]


def _finish_row(row: dict, rates: dict | None) -> dict:
    """Replaces the row's ``_work`` terms by ``floor_sps`` and ``floor_basis``."""
    work = row.pop("_work", None)
    if work is not None and rates:
        row["floor_sps"] = floor_sps(work, rates)
        row["floor_basis"] = floor_basis(work, rates)
    return row


def _print_row(tag: str, row: dict) -> None:
    peak = f"{row['peak_bytes'] / 2**20:9.0f}" if row.get("peak_bytes") else f"{'-':>9}"
    fl = row.get("floor_sps")
    floor = f"{fl:14,.0f}" if fl else f"{'-':>14}"
    pct = f"{100 * row['sps_median'] / fl:7.2f}" if fl else f"{'-':>7}"
    print(f"{tag} {row['sps_median']:12,.0f} {row['sps_min']:12,.0f} {row['sps_max']:12,.0f} {floor} {pct} "
          f"{row['compile_s']:9.1f} {peak}", flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    d = BenchArgs()
    p.add_argument("--stages", nargs="+", default=list(d.stages),
                   choices=list(STAGES) + list(TRAIN_STAGES) + [PREDICTOR_STAGE, BRAX_STAGE],
                   help="stages to time (see above); default: %(default)s")
    p.add_argument("--num-envs", nargs="+", type=int, default=list(d.num_envs),
                   help="env batch sizes (also the predictor's forward batch); default: %(default)s")
    p.add_argument("--depth-sizes", nargs="+", type=int, default=list(d.depth_sizes),
                   help="square image sizes of the rendering stages; default: %(default)s")
    p.add_argument("--steps", type=int, default=d.steps,
                   help="env steps (rollout length; predictor forwards) per timed call; default: %(default)s")
    p.add_argument("--repeats", type=int, default=d.repeats, help="timed calls after a warm-up; default: %(default)s")
    p.add_argument("--max-geom-pairs", nargs="+", type=int, default=list(d.max_geom_pairs),
                   help="physics stage only; -1 = all candidate pairs")
    p.add_argument("--substeps", nargs="+", type=int, default=list(d.substeps), help="physics stage only")
    p.add_argument("--casters", nargs="+", default=list(d.casters), choices=list(CASTERS),
                   help="depth casters of the rendering stages (prism: separable vertical-prism tests; "
                        "general: full 3-D test per ray; auto: prism on a GPU, general on the CPU); default: %(default)s")
    p.add_argument("--family", default=d.family, help="scene family; default: %(default)s")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--json", default=d.json, help="write header (device, rates) and rows to this JSON file (rewritten after every row)")
    p.add_argument("--predictor", nargs="+", default=list(d.predictor), choices=["mdn", "kf", "regression"],
                   help="predictor stage: PredictorConfig.kind(s) to time; default: %(default)s")
    p.add_argument("--predictor-batch", nargs="+", type=int, default=list(d.predictor_batch),
                   help="predictor stage: windows per supervised update (TrainConfig.predictor_batch, "
                        "the loop's minibatch); default: %(default)s")
    p.add_argument("--predictor-updates", type=int, default=d.predictor_updates,
                   help="predictor stage: updates per timed call; default: %(default)s")
    p.add_argument("--no-floors", dest="floors", action="store_false",
                   help="skip the device micro-benchmarks and the floor columns")
    p.add_argument("--plot", default=d.plot, help="write a PNG of SPS against num_envs (log-log, floors dashed)")
    p.add_argument("--plot-from", default=d.plot_from, metavar="JSON",
                   help="with --plot: draw from this --json file and measure nothing")
    p.add_argument("--profile", default=d.profile, metavar="DIR",
                   help="train stages: trace one more call of each row with jax.profiler and write its "
                        "per-stage summary (DIR/<row>.md, .json, optimised HLO) beside the trace")
    p.add_argument("--set", dest="sets", nargs="+", default=list(d.sets), metavar="KEY=VALUE",
                   help="train stages: override TrainConfig fields by dotted path, e.g. "
                        "tracker_net.conv_impl=im2col env.substeps=2")
    p.add_argument("--num-seeds", type=int, default=d.num_seeds,
                   help="policies / train stages: seeds in one program (vmapped), SPS summed over them; "
                        "default: %(default)s")
    ns = p.parse_args(argv)
    if ns.plot:
        out_dir = os.path.dirname(os.path.abspath(ns.plot))
        if not os.path.isdir(out_dir):
            p.error(f"--plot {ns.plot}: directory {out_dir} does not exist")
    if ns.plot_from:
        if not ns.plot:
            p.error("--plot-from needs --plot PATH (the PNG to write)")
        try:
            header, rows = _load_rows(ns.plot_from)
            plot_rows(rows, ns.plot, _plot_title(header))
        except ValueError as e:
            p.error(f"--plot-from: {e}")
        print(f"wrote {ns.plot}")
        return 0
    if (min(ns.num_envs) < 1 or ns.steps < 1 or ns.repeats < 1 or min(ns.predictor_batch) < 1
            or ns.predictor_updates < 1 or ns.num_seeds < 1):
        p.error("--num-envs, --steps, --repeats, --predictor-batch, --predictor-updates and --num-seeds must be positive")
    if min(ns.depth_sizes) < 1:
        p.error("--depth-sizes must be positive")
    args = BenchArgs(stages=tuple(ns.stages), num_envs=tuple(ns.num_envs), depth_sizes=tuple(ns.depth_sizes),
                     steps=ns.steps, repeats=ns.repeats, max_geom_pairs=tuple(ns.max_geom_pairs),
                     substeps=tuple(ns.substeps), casters=tuple(ns.casters), family=ns.family, seed=ns.seed, json=ns.json,
                     predictor=tuple(ns.predictor), predictor_batch=tuple(ns.predictor_batch),
                     predictor_updates=ns.predictor_updates, floors=ns.floors, plot=ns.plot,
                     profile=ns.profile, sets=tuple(ns.sets), num_seeds=ns.num_seeds)
    try:
        apply_overrides(TrainConfig(), args.sets)
    except ValueError as e:
        p.error(str(e))
    dev = jax.devices()[0]
    header = {"device": getattr(dev, "device_kind", str(dev)), "platform": dev.platform,
              "jax": jax.__version__, "python": platform.python_version(),
              "date": time.strftime("%Y-%m-%d"), "command": " ".join(sys.argv)}
    print(f"# {header['device']} ({header['platform']}), jax {header['jax']}, {header['date']}")
    rates = None
    if args.floors:
        try:
            rates = measure_rates()
        except Exception as e:  # noqa: BLE001 - e.g. out of memory: measure without floors
            print(f"# rates: micro-benchmarks failed ({type(e).__name__}: {str(e)[:200]}); no floors", flush=True)
        else:
            header["rates"] = rates
            bf16 = rates["matmul_bf16_flop_s"]
            print(f"# rates: fp32 elementwise {_si(rates['elementwise_ops_s'])}op/s, memory "
                  f"{_si(rates['mem_bytes_s'])}B/s, matmul fp32 {_si(rates['matmul_f32_flop_s'])}FLOP/s, "
                  f"bf16 {_si(bf16) + 'FLOP/s' if bf16 else '-'}", flush=True)
    print(f"{'stage':<12} {'envs':>6} {'depth':>5} {'pairs':>5} {'sub':>3} {'SPS median':>12} {'min':>12} "
          f"{'max':>12} {'floor':>14} {'% floor':>7} {'compile s':>9} {'peak MiB':>9}")
    rows = []

    def save() -> None:
        """Rewrites ``--json`` (to a temporary file, then renamed: a kill never leaves half a file)."""
        if args.json:
            tmp = args.json + ".tmp"
            with open(tmp, "w") as f:
                json.dump({"header": header, "rows": rows}, f, indent=2)
            os.replace(tmp, args.json)

    save()

    def record(tag: str, fn: Callable[[], dict], failed: dict) -> None:
        try:
            row = _finish_row(fn(), rates)
        except Exception as e:  # noqa: BLE001 - report and go on (e.g. out of memory)
            row = {**failed, "error": f"{type(e).__name__}: {str(e)[:200]}"}
            print(f"{tag} failed: {row['error']}", flush=True)
            rows.append(row)
            save()
            return
        rows.append(row)
        save()
        _print_row(tag, row)

    for stage in args.stages:
        if stage == PREDICTOR_STAGE:
            print(f"# {PREDICTOR_STAGE} rows: samples/s (not env steps/s); envs = batch; "
                  f"fwd at batch num_envs, upd at --predictor-batch", flush=True)
            for kind in args.predictor:
                pcfg = dataclasses.replace(TrainConfig().predictor, kind=kind)
                jobs = [("forward", n) for n in args.num_envs]
                jobs += [("update", b) for b in args.predictor_batch] if kind != "kf" else []
                for mode, b in jobs:
                    name = f"pred/{kind[:3]}/{'fwd' if mode == 'forward' else 'upd'}"
                    tag = f"{name:<12} {b:>6} {'-':>5} {'-':>5} {'-':>3}"
                    record(tag, functools.partial(time_predictor_stage, pcfg, mode, b, args),
                           {"stage": stage, "kind": kind, "mode": mode, "num_envs": b if mode == "forward" else None,
                            "batch": b, "unit": SAMPLES_UNIT})
            continue
        if stage == BRAX_STAGE:
            print(f"# {BRAX_STAGE} rows: brax.training.agents.ppo.train on rspt_jax.brax_env (Brax's MLPs, tracker "
                  f"only, scripted target); one update = --steps steps of every env, 4 epochs x 4 minibatches; "
                  f"SPS from Brax's training/sps, the first (compiling) update left out", flush=True)
            for size in args.depth_sizes:
                for n in args.num_envs:
                    tag = f"{stage:<12} {n:>6} {size:>5} {8:>5} {EnvConfig().substeps:>3}"
                    record(tag, functools.partial(time_brax_stage, n, size, args),
                           {"stage": stage, "num_envs": n, "depth": size})
            continue
        renders = stage in TRAIN_STAGES or STAGES[stage][1]
        sizes = args.depth_sizes if renders else (None,)
        physics = [(8, EnvConfig().substeps)] if renders else [(g, s) for g in args.max_geom_pairs for s in args.substeps]
        # casters by the one they resolve to on this backend ("auto" and "prism" are one on a GPU)
        casters = tuple(dict.fromkeys(resolve_caster(c) for c in args.casters)) \
            if renders and stage != "depth_mjx" else (CameraConfig().caster,)
        for size in sizes:
            for caster in casters:
                for mgp, sub in physics:
                    for n in args.num_envs:
                        name = stage + (f"/{caster[:3]}" if len(casters) > 1 else "")
                        tag = f"{name:<12} {n:>6} {size or '-':>5} {mgp:>5} {sub:>3}"
                        if stage in TRAIN_STAGES:
                            fn = functools.partial(time_train_stage, stage, n, size, args, caster)
                        else:
                            fn = functools.partial(time_stage, stage, n, size, args, mgp, sub, caster)
                        record(tag, fn, {"stage": stage, "num_envs": n, "depth": size, "max_geom_pairs": mgp,
                                         "substeps": sub, "caster": _row_caster(stage, size, caster)})
    save()
    if args.plot:
        try:
            plot_rows(rows, args.plot, _plot_title(header))
            print(f"wrote {args.plot}")
        except ValueError as e:
            print(f"no plot: {e}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
