"""Steps-per-second benchmark of the pipeline stages, on whatever device JAX sees.

    python -m rspt_jax.evaluate.bench                       # all stages, default sizes
    python -m rspt_jax.evaluate.bench --stages physics depth --num-envs 256 2048 8192 \\
        --depth-sizes 32 64 --json bench.json

One env step = one 0.1 s control step of both agents. Each stage is a jitted
``lax.scan`` of ``--steps`` env steps over ``num_envs`` environments (tracker actions
random, target scripted); compile time is measured apart, a warm-up call is excluded,
then ``--repeats`` timed calls give the median and spread. Peak device memory is read
from the device's allocator where it reports one.

Stages (each includes the ones before it):
- ``physics``: MJX physics, rewards, lost/truncation checks, auto-reset with new layouts.
- ``depth``: + the tracker's depth and hit-id image by the analytic ray caster.
- ``depth_mjx``: physics + the same image by vmapped ``mjx.ray`` (for comparison only; it
  skips cylinders, so it does less work than ``depth``).
- ``perception``: depth + target localisation, grid-map update and readout, history.
- ``policies``: the acting rollout of training: perception + MDN-RNN prediction + both
  policies (adversarial target); ``--steps`` is the rollout length.
- ``train``: the whole update of ``make_train``: rollout + GAE + PPO of both agents +
  predictor update.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import statistics
import sys
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.sim.camera import CameraConfig, pixel_directions
from rspt_jax.sim.env import EnvConfig, EnvState, TrackingEnv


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

    ego = jnp.asarray(pixel_directions(env.cfg.camera)).reshape(-1, 3)
    group = (1, 0, 0, 0, 0, 0)
    body_id = env.index.tracker_body

    def render_one(s: EnvState):
        model = apply_layout_mjx(env.mjx_model, s.layout, env.index)
        pose = s.data.qpos[0:3]
        c, sn = jnp.cos(pose[2]), jnp.sin(pose[2])
        dirs = jnp.stack([c * ego[:, 0] - sn * ego[:, 1], sn * ego[:, 0] + c * ego[:, 1], ego[:, 2]], -1)
        origin = jnp.stack([pose[0], pose[1], jnp.float32(env.cfg.camera.mount_height)])
        dist, gid = jax.vmap(lambda v: mjx.ray(model, s.data, origin, v, group, True, body_id))(dirs)
        return dist, gid

    def measure(s):
        dist, gid = jax.vmap(render_one)(s)
        return dist.mean() + gid.mean()

    return _env_scan(env, steps, measure)


def _stage_perception(env: TrackingEnv, steps: int) -> Callable:
    from rspt_jax.perception import pipeline

    pcfg = pipeline.PerceptionConfig()

    def run(state: EnvState, key):
        p = jax.vmap(lambda s: pipeline.init(pcfg, s.data.qpos[0:3]))(state)

        def body(carry, k):
            s, p, acc = carry
            k_a, k_p = jax.random.split(k)
            s = jax.vmap(env.step)(s, _random_actions(k_a, s.t.shape[0]))
            done = s.done
            s = jax.vmap(env.auto_reset)(s)
            fresh = jax.vmap(lambda x: pipeline.init(pcfg, x.data.qpos[0:3]))(s)
            p = jax.tree_util.tree_map(lambda a, b: jnp.where(done.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), fresh, p)
            depth, ids = jax.vmap(env.render)(s)
            p, percept = jax.vmap(lambda pp, d, i, x, kk: pipeline.step(pcfg, env.K, env.target_geom_id, pp, kk, d, i,
                                                                       x.data.qpos[0:3]))(
                p, depth, ids, s, jax.random.split(k_p, s.t.shape[0]))
            return (s, p, acc + percept.local_map.mean() + percept.vis.mean()), None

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


@dataclasses.dataclass(frozen=True)
class BenchArgs:
    """Command-line arguments of the benchmark.

    Attributes:
      stages: stage names to time (see module docstring).
      num_envs: batch sizes.
      depth_sizes: square image sizes for stages that render depth.
      steps: env steps per timed call (one jitted scan).
      repeats: timed calls per configuration (after one warm-up).
      max_geom_pairs: collision-pair budgets to compare (physics-only stages).
      substeps: physics substeps per control step to compare (physics-only stages).
      family: scene family.
      seed: PRNG seed.
      json: path of the JSON output ('' = none).
    """

    stages: tuple[str, ...] = ("physics", "depth", "perception", "policies", "train")
    num_envs: tuple[int, ...] = (256, 2048, 8192)
    depth_sizes: tuple[int, ...] = (32, 64)
    steps: int = 50
    repeats: int = 3
    max_geom_pairs: tuple[int, ...] = (8,)
    substeps: tuple[int, ...] = (EnvConfig().substeps,)
    family: str = "flexible_room"
    seed: int = 0
    json: str = ""


def _peak_bytes():
    try:
        stats = jax.devices()[0].memory_stats() or {}
    except Exception:  # noqa: BLE001 - some backends do not report
        return None
    return stats.get("peak_bytes_in_use")


def time_stage(stage: str, num_envs: int, size: int | None, args: BenchArgs,
               max_geom_pairs: int = 8, substeps: int = EnvConfig().substeps) -> dict:
    """Compiles and times one stage; returns a result row."""
    cam = CameraConfig(height=size, width=size) if size else CameraConfig()
    env = TrackingEnv(EnvConfig(family=args.family, camera=cam, max_geom_pairs=max_geom_pairs,
                                substeps=substeps))
    make, _ = STAGES[stage]
    run = jax.jit(make(env, args.steps), donate_argnums=(0,))
    key = jax.random.PRNGKey(args.seed)
    state = env.reset_batch(key, num_envs)
    t0 = time.perf_counter()
    compiled = run.lower(state, key).compile()
    compile_s = time.perf_counter() - t0
    state, acc = compiled(state, key)
    jax.block_until_ready(acc)
    times = []
    for r in range(args.repeats):
        k = jax.random.fold_in(key, r + 1)
        t0 = time.perf_counter()
        state, acc = compiled(state, k)
        jax.block_until_ready(acc)
        times.append(time.perf_counter() - t0)
    sps = [num_envs * args.steps / t for t in times]
    return {
        "stage": stage, "num_envs": num_envs, "depth": size, "steps": args.steps,
        "max_geom_pairs": max_geom_pairs, "substeps": substeps,
        "compile_s": round(compile_s, 2), "sps_median": statistics.median(sps),
        "sps_min": min(sps), "sps_max": max(sps), "peak_bytes": _peak_bytes(),
        "checksum_finite": bool(np.isfinite(float(acc))),
    }


def time_train_stage(stage: str, num_envs: int, size: int, args: BenchArgs) -> dict:
    """Times the acting rollout ("policies") or the whole update ("train") of make_train."""
    from rspt_jax.control.loop import TrainConfig, make_train_parts

    cfg = TrainConfig(env=EnvConfig(family=args.family, target_mode="policy",
                                    camera=CameraConfig(height=size, width=size)),
                      num_envs=num_envs, rollout_steps=args.steps, seed=args.seed)
    parts = make_train_parts(cfg)
    fn = parts["rollout"] if stage == "policies" else parts["update"]
    run = jax.jit(fn, donate_argnums=(0,))
    runner = jax.jit(parts["init"])(jax.random.PRNGKey(args.seed))
    t0 = time.perf_counter()
    compiled = run.lower(runner).compile()
    compile_s = time.perf_counter() - t0
    runner, out = compiled(runner)
    jax.block_until_ready(out)
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        runner, out = compiled(runner)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    sps = [num_envs * args.steps / t for t in times]
    finite = all(bool(np.all(np.isfinite(np.asarray(x)))) for x in jax.tree_util.tree_leaves(out)
                 if np.asarray(x).dtype.kind == "f")
    return {"stage": stage, "num_envs": num_envs, "depth": size, "steps": args.steps, "max_geom_pairs": cfg.env.max_geom_pairs,
            "substeps": cfg.env.substeps, "compile_s": round(compile_s, 2), "sps_median": statistics.median(sps),
            "sps_min": min(sps), "sps_max": max(sps), "peak_bytes": _peak_bytes(), "checksum_finite": finite}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    d = BenchArgs()
    p.add_argument("--stages", nargs="+", default=list(d.stages), choices=list(STAGES) + list(TRAIN_STAGES))
    p.add_argument("--num-envs", nargs="+", type=int, default=list(d.num_envs))
    p.add_argument("--depth-sizes", nargs="+", type=int, default=list(d.depth_sizes))
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--repeats", type=int, default=d.repeats)
    p.add_argument("--max-geom-pairs", nargs="+", type=int, default=list(d.max_geom_pairs),
                   help="physics stage only; -1 = all candidate pairs")
    p.add_argument("--substeps", nargs="+", type=int, default=list(d.substeps), help="physics stage only")
    p.add_argument("--family", default=d.family)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--json", default=d.json)
    ns = p.parse_args(argv)
    if min(ns.num_envs) < 1 or ns.steps < 1 or ns.repeats < 1:
        p.error("--num-envs, --steps and --repeats must be positive")
    args = BenchArgs(stages=tuple(ns.stages), num_envs=tuple(ns.num_envs), depth_sizes=tuple(ns.depth_sizes),
                     steps=ns.steps, repeats=ns.repeats, max_geom_pairs=tuple(ns.max_geom_pairs),
                     substeps=tuple(ns.substeps), family=ns.family, seed=ns.seed, json=ns.json)
    dev = jax.devices()[0]
    header = {"device": getattr(dev, "device_kind", str(dev)), "platform": dev.platform,
              "jax": jax.__version__, "python": platform.python_version(),
              "date": time.strftime("%Y-%m-%d"), "command": " ".join(sys.argv)}
    print(f"# {header['device']} ({header['platform']}), jax {header['jax']}, {header['date']}")
    print(f"{'stage':<10} {'envs':>6} {'depth':>5} {'pairs':>5} {'sub':>3} {'SPS median':>12} {'min':>12} "
          f"{'max':>12} {'compile s':>9} {'peak MiB':>9}")
    rows = []
    for stage in args.stages:
        renders = stage in TRAIN_STAGES or STAGES[stage][1]
        sizes = args.depth_sizes if renders else (None,)
        physics = [(8, EnvConfig().substeps)] if renders else [(g, s) for g in args.max_geom_pairs for s in args.substeps]
        for size in sizes:
            for mgp, sub in physics:
                for n in args.num_envs:
                    tag = f"{stage:<10} {n:>6} {size or '-':>5} {mgp:>5} {sub:>3}"
                    try:
                        if stage in TRAIN_STAGES:
                            row = time_train_stage(stage, n, size, args)
                        else:
                            row = time_stage(stage, n, size, args, mgp, sub)
                    except Exception as e:  # noqa: BLE001 - report and go on (e.g. out of memory)
                        row = {"stage": stage, "num_envs": n, "depth": size, "max_geom_pairs": mgp,
                               "substeps": sub, "error": f"{type(e).__name__}: {str(e)[:200]}"}
                        print(f"{tag} failed: {row['error']}", flush=True)
                        rows.append(row)
                        continue
                    rows.append(row)
                    peak = f"{row['peak_bytes'] / 2**20:9.0f}" if row["peak_bytes"] else f"{'-':>9}"
                    print(f"{tag} {row['sps_median']:12,.0f} {row['sps_min']:12,.0f} "
                          f"{row['sps_max']:12,.0f} {row['compile_s']:9.1f} {peak}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"header": header, "rows": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
