"""The benchmark's floors: the work one env step (or predictor sample) must do, counted from
the configs, and the device's rates measured by micro-benchmarks (``python -m
rspt_jax.bench.bench`` puts both into every row; see its docstring)."""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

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
# log-odds + int32 episode stamp.
GRID_CELL_BYTES = 8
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
    The implementation also zero-fills one evidence window and passes over the whole window
    (``gridmap.window_cells``, the cells ``max_range`` spans around the pose) to gather it and
    write it back; a sparse update would not, so that is left out of the floor.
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


