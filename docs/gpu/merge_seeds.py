"""Joins single-seed runs of one config into the folder of one multi-seed run.

    python docs/gpu/merge_seeds.py OUT RUN_SEED0 RUN_SEED1 ... [--move] [--expect RUN:RECIPE]

Each RUN is a finished ``train.py`` run folder of one seed (``last_metrics.json`` and
``policy/`` in it, as ``docs/gpu/train_rows.sh`` brings them back). Their configs must be equal
but for ``seed``, and the seeds consecutive. OUT gets what ``train.py --num-seeds S`` would
have written for evaluation to read: ``config.json`` with ``num_seeds = S`` and the smallest
seed, and one ``seed<s>/`` per run holding that run's files (policy export, metrics, log,
TensorBoard events). Seed ``k`` of a multi-seed run is the single-seed run of seed
``cfg.seed + k`` (``rspt_jax/runs/seeds.py``), so the joined folder is that run's folder, up to
float rounding of the batched program.

``--expect RUN:RECIPE`` (e.g. ``vist:mixed``) checks that the runs are the paper driver's run RUN
under that training recipe (``experiments.run_flags``, with the runs' own scale and seeds), field
by field, before anything is written; a family file given by another path to the same content
(a device's copy of the source tree) counts as the same and the joined config names it as the
driver does, so the folder reads the same on every machine. Where OUT is ``EXP/runs/RUN`` (the
driver's layout), EXP's recipe is checked and, for its first run, recorded (``EXP/recipe.json``), so
that ``experiments paper --out EXP --recipe RECIPE --no-train`` evaluates the joined runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys

from rspt_jax.evaluate import experiments
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import seeds
from rspt_jax.runs.config_codec import save_config
from rspt_jax.runs.runfiles import CONFIG_FILE
from rspt_jax.sim import scenes


def _config(run: str):
    if not os.path.exists(os.path.join(run, "last_metrics.json")):
        sys.exit(f"{run}: not a finished run folder (no last_metrics.json)")
    return ckpt.load_config(run)


def _fields(x, prefix=""):
    if dataclasses.is_dataclass(x):
        return {k: v for f in dataclasses.fields(x) for k, v in _fields(getattr(x, f.name), f"{prefix}{f.name}.").items()}
    return {prefix[:-1]: x}


def _same_family(a: str, b: str) -> bool:
    pa, pb = scenes.family_path(a), scenes.family_path(b)
    if not (os.path.isfile(pa) and os.path.isfile(pb)):
        return pa == pb
    with open(pa, "rb") as fa, open(pb, "rb") as fb:
        return fa.read() == fb.read()


def expected(merged, run: str, recipe: str, out: str):
    """``merged`` checked against the driver's run ``run`` under ``recipe`` (module docstring):
    the driver's config (its family's name), or SystemExit listing the fields that differ."""
    from rspt_jax.runs import cli

    try:
        flags = experiments.run_flags(run, recipe, os.path.dirname(os.path.dirname(os.path.abspath(out))))
    except (KeyError, ValueError) as e:
        sys.exit(f"--expect {run}:{recipe}: {e}")
    want = cli.parse([*flags, "--num-seeds", str(merged.num_seeds), "--num-envs", str(merged.num_envs),
                      "--total-env-steps", str(merged.total_env_steps), "--seed", str(merged.seed)])[0]
    have, need = _fields(merged), _fields(want)
    bad = [k for k in sorted(set(have) | set(need)) if have.get(k) != need.get(k)
           and not (k == "env.family" and _same_family(have[k], need[k]))]
    if bad:
        sys.exit(f"not the driver's {run} under --recipe {recipe}: " + "; ".join(
            f"{k} is {have.get(k)!r}, the driver's {need.get(k)!r}" for k in bad[:6])
            + (f" (and {len(bad) - 6} more)" if len(bad) > 6 else ""))
    return dataclasses.replace(merged, env=dataclasses.replace(merged.env, family=want.env.family))


def merge(out: str, runs: list[str], move: bool = False, expect: str = ""):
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
    exp = os.path.dirname(os.path.dirname(os.path.abspath(out)))
    in_driver = os.path.basename(os.path.dirname(os.path.abspath(out))) == "runs"
    if expect:
        run, _, recipe = expect.partition(":")
        recipe = recipe or "paper"
        merged = expected(merged, run, recipe, out)
        held = experiments.recorded_recipe(exp) if in_driver else None
        if held is not None and held != recipe:
            sys.exit(f"{exp} holds runs of the {held!r} recipe, not {recipe!r}: join these into another folder")
    if os.path.exists(out):
        sys.exit(f"{out} exists; give a new folder")
    if expect and in_driver:
        experiments.record_recipe(exp, recipe)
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
    p.add_argument("--expect", default="", metavar="RUN:RECIPE",
                   help="check that the runs are the paper driver's RUN under RECIPE (e.g. vist:mixed)")
    a = p.parse_args(argv)
    cfg = merge(a.out, a.runs, a.move, a.expect)
    print(f"{a.out}: {cfg.num_seeds} seeds from seed {cfg.seed}")


if __name__ == "__main__":
    main()
