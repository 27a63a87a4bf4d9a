"""A trained run's own training game replayed on this machine: its tracker, its adversarial target
and its predictor (the policy export), sampled actions, its training config (family, detector, map
rule) at a smaller batch. On the CPU every image is rendered by the general caster, so a run whose
GPU training saw other images (``auto`` is the prism caster there) meets here what its evaluation
meets, in the game it was trained in. Its success here against its success at the end of its GPU
training (``docs/maps/train_ends.md``) says whether its training images were those of the CPU.

    python docs/maps/train_replay.py docs/runs/gpu_rspt docs/maps/runs/rspt_drop_s0 ... \\
        [--envs 128 --rollouts 32 --seed 0] --out docs/maps/train_replay.json

``--target-from RUN`` pits every tracker against RUN's adversary instead of its own (cross-play: how
strong each run's adversary is, and how robust each tracker). ``--map-blank`` has the tracker act on
the map of no information at every step of the game (``TrainConfig.map_dropout`` = 1, a value
train.py refuses; the predictor keeps the real map): does a tracker need its map in the game it was
trained in?
"""

import argparse
import dataclasses
import json
import os
import time

import jax
import numpy as np

from rspt_jax.rl.loop import make_train_parts
from rspt_jax.runs import policy_export as pe
from rspt_jax.runs.train_cli import networks_from


def map_mode(map_blank: bool) -> str:
    """A row's ``map`` field: what the tracker acted on."""
    return "no information" if map_blank else "seen"


def replay(run: str, envs: int, rollouts: int, seed: int, target_from: str | None = None,
           map_blank: bool = False) -> dict:
    cfg, _, meta = pe.load_policy(run)
    cfg = dataclasses.replace(cfg, num_envs=envs, num_seeds=1, map_dropout=1.0 if map_blank else cfg.map_dropout)
    parts = make_train_parts(cfg)
    runner = networks_from(cfg, jax.jit(parts["init"])(jax.random.PRNGKey(seed)), run)
    if target_from:  # another run's adversary against this run's tracker (its network must fit)
        runner = runner.replace(target=networks_from(cfg, runner, target_from).target)
    roll = jax.jit(parts["rollout"])
    done = success = found = reward = steps = 0.0
    t0 = time.time()
    for _ in range(rollouts):
        runner, rec = roll(runner)
        d = np.asarray(rec.terminated | rec.truncated)
        done += d.sum()
        success += np.asarray(rec.truncated).sum()
        found += np.asarray(rec.found).sum()
        reward += np.asarray(rec.reward[..., 0]).sum()
        steps += d.size
    return {"run": run, "target_from": target_from or run, "map": map_mode(map_blank),
            "caster": cfg.env.camera.caster, "backend": jax.default_backend(), "envs": envs,
            "steps_per_env": rollouts * cfg.rollout_steps, "episodes": int(done),
            "success": round(float(success / max(done, 1)), 3), "found": round(float(found / steps), 3),
            "reward_per_step": round(float(reward / steps), 3), "update": meta.get("update"),
            "seconds": round(time.time() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--rollouts", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--target-from", default=None, help="the adversary of this run instead of each run's own")
    ap.add_argument("--map-blank", action="store_true", help="the tracker acts on the map of no information throughout")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    rows = []
    if os.path.exists(args.out):
        with open(args.out) as f:
            redone = {(x, args.target_from or x, map_mode(args.map_blank)) for x in args.runs}
            rows = [r for r in json.load(f)["rows"]
                    if (r["run"], r.get("target_from", r["run"]), r.get("map", map_mode(False))) not in redone]
    for run in args.runs:
        rows.append(replay(run, args.envs, args.rollouts, args.seed, args.target_from, args.map_blank))
        print(rows[-1], flush=True)
        with open(args.out, "w") as f:
            json.dump({"command": "python docs/maps/train_replay.py RUN ... [--target-from RUN] [--map-blank] --envs {} --rollouts {} "
                       "--seed {} --out {}".format(args.envs, args.rollouts, args.seed, args.out), "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
