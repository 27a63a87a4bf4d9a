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
import dataclasses
import os
import shutil
import sys

from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import seeds
from rspt_jax.runs.config_codec import save_config
from rspt_jax.runs.runfiles import CONFIG_FILE


def _config(run: str):
    if not os.path.exists(os.path.join(run, "last_metrics.json")):
        sys.exit(f"{run}: not a finished run folder (no last_metrics.json)")
    return ckpt.load_config(run)


def merge(out: str, runs: list[str], move: bool = False):
    cfgs = [_config(r) for r in runs]
    if any(c.num_seeds != 1 for c in cfgs):
        sys.exit("every run must be of one seed (num_seeds 1)")
    order = sorted(range(len(runs)), key=lambda i: cfgs[i].seed)
    values = [cfgs[i].seed for i in order]
    if values != list(range(values[0], values[0] + len(values))):
        sys.exit(f"the seeds must be consecutive and distinct, got {values}")
    merged = dataclasses.replace(cfgs[order[0]], num_seeds=len(runs))
    for k, i in enumerate(order):  # seed k of the joined run must be this run (seeds.seed_config)
        if seeds.seed_config(merged, k) != cfgs[i]:
            sys.exit(f"{runs[i]}: its config differs from {runs[order[0]]}'s in more than the seed")
    if os.path.exists(out):
        sys.exit(f"{out} exists; give a new folder")
    os.makedirs(out)
    save_config(out, merged)
    for i in order:
        dest = os.path.join(out, seeds.SEED_DIR.format(cfgs[i].seed))
        (shutil.move if move else shutil.copytree)(runs[i], dest)
        os.remove(os.path.join(dest, CONFIG_FILE))  # the joined run's config says it
    return merged


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out")
    p.add_argument("runs", nargs="+")
    p.add_argument("--move", action="store_true", help="move the run folders instead of copying them")
    a = p.parse_args(argv)
    cfg = merge(a.out, a.runs, a.move)
    print(f"{a.out}: {cfg.num_seeds} seeds from seed {cfg.seed}")


if __name__ == "__main__":
    main()
