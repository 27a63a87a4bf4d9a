"""XLA's own account of one training update, without running it: FLOPs, bytes accessed and
memory of the compiled program (``jit(update).lower(runner).compile()``'s ``cost_analysis()``
and ``memory_analysis()``), on whatever backend JAX sees (the CPU where no GPU is lent).

    PYTHONPATH=.variants/<name> python docs/gpu/cost.py --num-envs 2048 --json out.json

Works with any version of the code that has ``rspt_jax.control.loop.make_train_parts``, so a
snapshot of each commit (docs/gpu/variants.sh --make) can be compared with the same script.
"""

import argparse
import json
import os
import time

import jax


def config_args(p: argparse.ArgumentParser, num_envs: int) -> argparse.ArgumentParser:
    """The update's size and overrides (shared with docs/gpu/loops.py)."""
    p.add_argument("--num-envs", type=int, default=num_envs)
    p.add_argument("--rollout-steps", type=int, default=32)
    p.add_argument("--depth", type=int, default=64)
    p.add_argument("--json", default="")
    p.add_argument("--set", dest="sets", nargs="*", default=[], metavar="KEY=VALUE",
                   help="TrainConfig overrides (as the benchmark's --set)")
    return p


def train_config(a):
    """The TrainConfig of the parsed :func:`config_args` (the benchmark's train stage)."""
    from rspt_jax.control.loop import TrainConfig
    from rspt_jax.sim.camera import CameraConfig
    from rspt_jax.sim.env import EnvConfig

    cfg = TrainConfig(env=EnvConfig(target_mode="policy", camera=CameraConfig(height=a.depth, width=a.depth)),
                      num_envs=a.num_envs, rollout_steps=a.rollout_steps)
    if a.sets:
        from rspt_jax.evaluate.bench_stages import apply_overrides

        cfg = apply_overrides(cfg, a.sets)
    return cfg


def main():
    p = config_args(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]), 2048)
    p.add_argument("--num-seeds", type=int, default=1, help="seeds in one program (train.py --num-seeds)")
    a = p.parse_args()
    from rspt_jax.control.loop import make_train_parts

    cfg = train_config(a)
    parts = make_train_parts(cfg)
    if a.num_seeds > 1:
        from rspt_jax.control import seeds

        init, _, update = seeds.over_seeds(parts["init"], parts["rollout"], parts["update"])
        parts = {**parts, "init": lambda k: init(jax.random.split(k, a.num_seeds)), "update": update}
    runner = jax.eval_shape(parts["init"], jax.random.PRNGKey(0))
    t0 = time.perf_counter()
    compiled = jax.jit(parts["update"], donate_argnums=0).lower(runner).compile()
    compile_s = time.perf_counter() - t0
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    mem = compiled.memory_analysis()
    row = {"code": os.path.basename(os.environ.get("PYTHONPATH", "").rstrip("/")), "sets": a.sets, "backend": jax.default_backend(), "num_envs": a.num_envs,
           "rollout_steps": a.rollout_steps, "depth": a.depth, "num_seeds": a.num_seeds, "compile_s": round(compile_s, 1),
           "flops": cost.get("flops"), "bytes_accessed": cost.get("bytes accessed"),
           "transcendentals": cost.get("transcendentals"),
           "temp_bytes": getattr(mem, "temp_size_in_bytes", None),
           "argument_bytes": getattr(mem, "argument_size_in_bytes", None),
           "output_bytes": getattr(mem, "output_size_in_bytes", None)}
    print(json.dumps(row))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(row, f, indent=1)


if __name__ == "__main__":
    main()
