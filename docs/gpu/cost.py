"""XLA's own account of one training update, without running it: FLOPs, bytes accessed and
memory of the compiled program (``jit(update).lower(runner).compile()``'s ``cost_analysis()``
and ``memory_analysis()``), on whatever backend JAX sees (the CPU where no GPU is lent).

    PYTHONPATH=$PWD python docs/gpu/cost.py --num-envs 2048 --json out.json

XLA's ``cost_analysis()`` counts every loop body once (a scan of 100 matmuls counts as one), so
its FLOPs and bytes compare only versions with the same loops; ``traffic`` (where the code has
``rspt_jax.bench.profile.hlo_traffic``) counts each instruction's bytes as often as its loops
run, by stage, and the collectives of a sharded update (``--devices N``: N forced CPU devices,
the env batch sharded as train.py does).

Works with any checkout of the code that has ``rspt_jax.rl.loop.make_train_parts`` (point
``PYTHONPATH`` at it), so two versions can be compared with the same script.
"""

import argparse
import json
import os
import sys
import time

_dev = [i for i, a in enumerate(sys.argv) if a == "--devices" or a.startswith("--devices=")]
if _dev:  # forced host devices must be set before JAX starts
    _a = sys.argv[_dev[0]]
    _n = _a.split("=", 1)[1] if "=" in _a else sys.argv[_dev[0] + 1]
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={_n}").strip()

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
    from rspt_jax.rl.config import TrainConfig
    from rspt_jax.sim.camera import CameraConfig
    from rspt_jax.sim.env import EnvConfig

    cfg = TrainConfig(env=EnvConfig(target_mode="policy", camera=CameraConfig(height=a.depth, width=a.depth)),
                      num_envs=a.num_envs, rollout_steps=a.rollout_steps)
    if a.sets:
        from rspt_jax.bench.bench_stages import apply_overrides

        cfg = apply_overrides(cfg, a.sets)
    return cfg


def main():
    p = config_args(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]), 2048)
    p.add_argument("--num-seeds", type=int, default=1, help="seeds in one program (train.py --num-seeds)")
    p.add_argument("--hlo", default="", help="also write the optimised HLO text here (gzip if it ends in .gz)")
    p.add_argument("--devices", type=int, default=1,
                   help="the env batch sharded over this many (forced CPU) devices, as train.py does")
    a = p.parse_args()
    from rspt_jax.rl.loop import make_train_parts
    try:
        from rspt_jax.bench.profile import hlo_traffic
    except ImportError:  # a snapshot older than the HLO walk
        hlo_traffic = None

    cfg = train_config(a)
    parts = make_train_parts(cfg)
    if a.num_seeds > 1:
        from rspt_jax.runs import seeds

        init, _, update = seeds.over_seeds(parts["init"], parts["rollout"], parts["update"])
        parts = {**parts, "init": lambda k: init(jax.random.split(k, a.num_seeds)), "update": update}
    t0 = time.perf_counter()
    if a.devices > 1:  # train.py's placement needs real arrays (their shardings)
        from rspt_jax.rl.config import learn_shards
        from rspt_jax.rl.loop import jit_on_devices

        shards = learn_shards(cfg, a.devices)  # one learning block per device, as train.py
        parts = make_train_parts(cfg, shards)
        runner, update = jit_on_devices(parts["update"], jax.jit(parts["init"])(jax.random.PRNGKey(0)), shards=shards)
    else:
        runner, update = jax.eval_shape(parts["init"], jax.random.PRNGKey(0)), jax.jit(parts["update"], donate_argnums=0)
    compiled = update.lower(runner).compile()
    compile_s = time.perf_counter() - t0
    # MJX's solver loop has no trip count XLA knows: count it at its bound (as docs/gpu/loops.py)
    from rspt_jax.sim.model import build_model

    trips = cfg.env.solver_iterations or int(build_model()[0].opt.iterations)
    if a.hlo:
        import gzip

        with (gzip.open if a.hlo.endswith(".gz") else open)(a.hlo, "wt") as fh:
            fh.write(compiled.as_text())
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    mem = compiled.memory_analysis()
    row = {"code": os.path.basename(os.environ.get("PYTHONPATH", "").rstrip("/")), "sets": a.sets, "backend": jax.default_backend(), "num_envs": a.num_envs,
           "rollout_steps": a.rollout_steps, "depth": a.depth, "num_seeds": a.num_seeds, "compile_s": round(compile_s, 1),
           "flops": cost.get("flops"), "bytes_accessed": cost.get("bytes accessed"),
           "transcendentals": cost.get("transcendentals"),
           "temp_bytes": getattr(mem, "temp_size_in_bytes", None),
           "argument_bytes": getattr(mem, "argument_size_in_bytes", None),
           "output_bytes": getattr(mem, "output_size_in_bytes", None), "devices": a.devices,
           # XLA's counts above take every loop body once; this walk of the optimised HLO counts
           # each as often as it runs (rspt_jax.bench.profile.hlo_traffic)
           "while_trips": trips,
           "traffic": hlo_traffic(compiled.as_text(), unknown_trips=trips, top=25) if hlo_traffic else None}
    print(json.dumps({k: v for k, v in row.items() if k != "traffic"}))
    t = row["traffic"] or {"bytes": 0.0, "by_stage": {}, "collectives": {}}
    print(f"loops counted: {t['bytes'] / 1e9:.1f} GB per update; by stage (GB): "
          + ", ".join(f"{k} {v / 1e9:.1f}" for k, v in sorted(t["by_stage"].items(), key=lambda kv: -kv[1])))
    if t["collectives"]:
        print("collectives per update: " + ", ".join(f"{k} {v['calls']:.0f} calls {v['bytes'] / 1e6:.1f} MB"
                                                     for k, v in t["collectives"].items()))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(row, f, indent=1)


if __name__ == "__main__":
    main()
