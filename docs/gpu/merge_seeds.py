"""Joins single-seed runs of one config into the folder of one multi-seed run.

    python docs/gpu/merge_seeds.py OUT RUN_SEED0 RUN_SEED1 ... [--move]

Each RUN is a finished ``train.py`` run folder of one seed (``last_metrics.json`` and
``policy/`` in it, as ``docs/gpu/train_rows.sh`` brings them back). Their configs must be equal
but for ``seed``, and the seeds consecutive. OUT gets what ``train.py --num-seeds S`` would
have written for evaluation to read: ``config.json`` with ``num_seeds = S`` and the smallest
seed, and one ``seed<s>/`` per run holding that run's files (policy export, metrics, log,
TensorBoard events). Seed ``k`` of a multi-seed run is the single-seed run of seed
``cfg.seed + k`` (``rspt_jax/runs/seeds.py``), so the joined folder is that run's folder, up to
float rounding of the batched program.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys


def _config(run: str) -> dict:
    path = os.path.join(run, "config.json")
    if not os.path.exists(path) or not os.path.exists(os.path.join(run, "last_metrics.json")):
        sys.exit(f"{run}: not a finished run folder (needs config.json and last_metrics.json)")
    with open(path) as f:
        return json.load(f)


def merge(out: str, runs: list[str], move: bool = False) -> dict:
    cfgs = [_config(r) for r in runs]
    if any(c.get("num_seeds", 1) != 1 for c in cfgs):
        sys.exit("every run must be of one seed (num_seeds 1)")
    order = sorted(range(len(runs)), key=lambda i: cfgs[i]["seed"])
    seeds = [cfgs[i]["seed"] for i in order]
    if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        sys.exit(f"the seeds must be consecutive and distinct, got {seeds}")
    base = {k: v for k, v in cfgs[order[0]].items() if k != "seed"}
    for i in order[1:]:
        if {k: v for k, v in cfgs[i].items() if k != "seed"} != base:
            sys.exit(f"{runs[i]}: its config differs from {runs[order[0]]}'s in more than the seed")
    if os.path.exists(out):
        sys.exit(f"{out} exists; give a new folder")
    os.makedirs(out)
    merged = dict(cfgs[order[0]], num_seeds=len(runs))
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(merged, f, indent=2)
    for i in order:
        dest = os.path.join(out, f"seed{cfgs[i]['seed']}")
        (shutil.move if move else shutil.copytree)(runs[i], dest)
        os.remove(os.path.join(dest, "config.json"))  # the run's config is the joined one's seed
    return merged


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out")
    p.add_argument("runs", nargs="+")
    p.add_argument("--move", action="store_true", help="move the run folders instead of copying them")
    a = p.parse_args(argv)
    cfg = merge(a.out, a.runs, a.move)
    print(f"{a.out}: {cfg['num_seeds']} seeds from seed {cfg['seed']}")


if __name__ == "__main__":
    main()
