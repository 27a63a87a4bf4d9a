"""Device-loop census of one training update, without running it
(:func:`rspt_jax.bench.profile.loop_census`): every ``scan`` / ``while`` of the update's
jaxpr with how many times its body runs per update, by stage.

Why: on a GPU each iteration of a device loop outside a CUDA-graph command buffer is a host
round trip (the predicate goes to the host, which then launches the body's kernels). An
H200 profile of the update (docs/bench/profiles/) counted 26 k small copies (``memcpy32_post``), 96 k
kernels and a wall time 125 ms above the kernel time; this says which loops make them.

    PYTHONPATH=$PWD python docs/gpu/loops.py --num-envs 8192 --json out.json

The update's only ``while`` loops are MJX's constraint solver's, counted at its bound
``opt.iterations`` (the scene's arena.xml).
"""

import argparse
import json

import jax


def main():
    from cost import config_args, train_config  # docs/gpu/cost.py, beside this script

    a = config_args(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]), 8192).parse_args()
    from rspt_jax.bench.profile import loop_census
    from rspt_jax.rl.loop import make_train_parts
    from rspt_jax.sim.model import build_model

    cfg = train_config(a)
    parts = make_train_parts(cfg)
    runner = jax.eval_shape(parts["init"], jax.random.PRNGKey(0))
    trips = cfg.env.solver_iterations or int(build_model()[0].opt.iterations)
    rows = loop_census(jax.make_jaxpr(parts["update"])(runner).jaxpr, while_trips=trips)
    out = [{"stage": s, "kind": k, "detail": d, "iterations": n} for (s, k, d), n in sorted(rows.items())]
    total = {k: sum(r["iterations"] for r in out if r["kind"] == k) for k in ("scan", "while")}
    for r in out:
        print(f"{r['stage']:>18} {r['kind']:>5} {r['detail']:>12} {r['iterations']:>8}")
    print(json.dumps(total))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"num_envs": a.num_envs, "rollout_steps": a.rollout_steps, "sets": a.sets,
                       "while_trips": trips, "total": total, "loops": out}, f, indent=1)


if __name__ == "__main__":
    main()
