"""XLA's account (FLOPs, bytes accessed) of the sensing step's perception reset: does the
per-step ``where``-select of fresh perception memories (the 160x160 world grid of every env)
cost a dense pass of its own, or does XLA fuse it into the map update that reads the grid?

    python docs/gpu/reset_cost.py --num-envs 512 --json docs/bench/<date>_cpu_reset_cost.json

Compiles five programs of N envs (not run): ``perceive`` (perceive_batch of the old memories),
``reset+perceive`` (the same after ``reset_where(done, init_memory(...), old)``: zero-filled
grids), ``lazyreset+perceive`` (after ``init_memory(..., reuse=old)``: the grids cleared lazily,
as ``sensing.step`` does), ``step`` (sensing.step with auto-reset) and
``step_noreset`` (auto_reset=False).
"""

import argparse
import json

import jax
import jax.numpy as jnp

from rspt_jax.sensing import sensing
from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.env import EnvConfig, TrackingEnv


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--num-envs", type=int, default=512)
    p.add_argument("--depth", type=int, default=64)
    p.add_argument("--json", default="")
    a = p.parse_args()
    n = a.num_envs
    sensor = sensing.Sensor(env=TrackingEnv(EnvConfig(target_mode="policy",
                                                      camera=CameraConfig(height=a.depth, width=a.depth))))
    state = jax.eval_shape(lambda k: sensing.reset(sensor, jax.random.split(k, n), k), jax.random.PRNGKey(0))
    done = jax.ShapeDtypeStruct((n,), jnp.bool_)
    key = jax.eval_shape(lambda: jax.random.PRNGKey(0))
    act = jnp.zeros((n, 2), jnp.int32)
    programs = {
        "perceive": lambda s, d, k: sensing.perceive_batch(sensor, s.percept_state, s.env, k),
        "reset+perceive": lambda s, d, k: sensing.perceive_batch(
            sensor, sensing.reset_where(d, sensing.init_memory(sensor, s.env), s.percept_state), s.env, k),
        "lazyreset+perceive": lambda s, d, k: sensing.perceive_batch(
            sensor, sensing.reset_where(d, sensing.init_memory(sensor, s.env, reuse=s.percept_state),
                                        s.percept_state), s.env, k),
        "step": lambda s, d, k: sensing.step(sensor, s, act, k),
        "step_noreset": lambda s, d, k: sensing.step(sensor, s, act, k, auto_reset=False),
    }
    rows = {}
    for name, f in programs.items():
        c = jax.jit(f).lower(state, done, key).compile()
        ca = c.cost_analysis()
        ca = ca[0] if isinstance(ca, list) else ca
        rows[name] = {"bytes_accessed": ca.get("bytes accessed", 0.0), "flops": ca.get("flops", 0.0),
                      "temp_bytes": c.memory_analysis().temp_size_in_bytes}
        print(f"{name:16s} {rows[name]['bytes_accessed'] / 1e9:8.3f} GB  {rows[name]['flops'] / 1e9:8.3f} GFLOP",
              flush=True)
    grid = n * 160 * 160 * 8  # logodds float32 + stamp int32 per cell
    out = {"backend": jax.default_backend(), "num_envs": n, "depth": a.depth, "programs": rows,
           "grid_bytes_one_pass": grid,
           "reset_extra_bytes": rows["reset+perceive"]["bytes_accessed"] - rows["perceive"]["bytes_accessed"],
           "lazy_reset_extra_bytes": rows["lazyreset+perceive"]["bytes_accessed"] - rows["perceive"]["bytes_accessed"]}
    print(f"one read of every grid: {grid / 1e9:.3f} GB; the reset adds {out['reset_extra_bytes'] / 1e9:.3f} GB "
          f"(zero-filled), {out['lazy_reset_extra_bytes'] / 1e9:.3f} GB (lazy)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
