"""Join several seeds of the trajectory-prediction experiment into one table.

    python docs/prediction/seeds.py --out docs/prediction/hide_f30/summary DIR_s0 DIR_s1 DIR_s2

Each DIR holds the ``metrics.json`` of one ``python -m rspt_jax.evaluate.prediction`` run (same
flags but ``--seed``; the script refuses runs whose configs differ in anything else). Writes
``<out>.json`` and ``<out>.md``: per method, the mean over seeds of the unseen-family averages with
the seeds' range, the MDN-RNN's lead over the KF seed by seed, and how much the held-out futures
bend (``path_bends`` in the rollout stats).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from rspt_jax.evaluate.prediction import METRIC_LABELS, METRICS
from rspt_jax.predict import PREDICTORS

PROG = "python docs/prediction/seeds.py"
BENDS = ("turn_deg_median", "turn_over_45", "found_rate")


class Refused(Exception):
    """What the script cannot do, in one line."""


def _read(d):
    path = os.path.join(d, "metrics.json")
    if not os.path.exists(path):
        raise Refused(f"no {path}: run the experiment with --out-dir {d} first")
    try:
        with open(path, encoding="utf-8") as fh:
            r = json.load(fh)
    except (OSError, ValueError) as e:  # ValueError: bad JSON or bad UTF-8
        raise Refused(f"cannot read {path} ({type(e).__name__}: {e}); rerun the experiment into {d}") from None
    need = ("config", "average", "rollouts")
    if not isinstance(r, dict) or any(not isinstance(r.get(k), dict) for k in need):
        raise Refused(f"{path} is not the prediction experiment's metrics.json (it needs {', '.join(need)})")
    if any(s not in st for st in r["rollouts"].values() for s in BENDS):
        raise Refused(f"{path} comes from an older prediction.py (no path_bends in its rollouts): rerun it")
    return r


def load(dirs):
    runs = [_read(d) for d in dirs]
    base = {k: v for k, v in runs[0]["config"].items() if k != "seed"}
    for d, r in zip(dirs, runs):
        other = {k: v for k, v in r["config"].items() if k != "seed"}
        if other != base:
            diff = sorted(k for k in set(base) | set(other) if base.get(k) != other.get(k))
            raise Refused(f"{d} was run with other flags than {dirs[0]} ({', '.join(diff)}); join one setting's seeds")
    seeds = [r["config"].get("seed") for r in runs]
    if len(set(seeds)) != len(seeds):
        raise Refused(f"the runs repeat a seed ({seeds}); each DIR must be another --seed")
    return runs


def _mean(values):
    """Mean of the figures that are numbers (None: over no windows); None if none is."""
    xs = [v for v in values if v is not None]
    return float(np.mean(xs)) if xs else None


def _stats(values):
    xs = [v for v in values if v is not None]
    return {"mean": _mean(xs), "min": min(xs, default=None), "max": max(xs, default=None)}  # over the numbers


def _fmt(v, spec):
    return "n/a" if v is None else format(v, spec)


def summarise(runs) -> dict:
    fams = runs[0]["config"]["families"]
    methods = list(runs[0]["average"])
    table = {m: {k: _stats([r["average"][m][k] for r in runs]) for k in METRICS} for m in methods}
    lead = [{k: None if None in (r["average"]["kf"][k], r["average"]["mdn"][k]) else r["average"]["kf"][k] - r["average"]["mdn"][k]
             for k in METRICS} for r in runs]
    bends = {f: {s: _mean([r["rollouts"][f][s] for r in runs]) for s in BENDS}
             for f in (runs[0]["config"]["train_family"], *fams)}
    return {"seeds": [r["config"]["seed"] for r in runs], "config": {k: v for k, v in runs[0]["config"].items() if k != "seed"},
            "table": table, "kf_minus_mdn": lead, "bends": bends, "families": fams}


def markdown(s) -> str:
    n = len(s["seeds"])
    out = [f"Mean over {n} seeds ({', '.join(map(str, s['seeds']))}) of the unseen families' average; [min, max] over seeds.", "",
           "| method | " + " | ".join(METRIC_LABELS) + " |", "|---|" + "---|" * len(METRICS)]
    for m, row in s["table"].items():
        out.append(f"| {PREDICTORS[m].label if m in PREDICTORS else m} | " + " | ".join(
            "n/a" if row[k]["mean"] is None else f"{row[k]['mean']:.3f} [{row[k]['min']:.3f}, {row[k]['max']:.3f}]"
            for k in METRICS) + " |")
    out += ["", "KF - MDN-RNN per seed (positive: the MDN-RNN is better):", "",
            "| seed | " + " | ".join(METRIC_LABELS) + " |", "|---|" + "---|" * len(METRICS)]
    for seed, d in zip(s["seeds"], s["kf_minus_mdn"]):
        out.append(f"| {seed} | " + " | ".join(_fmt(d[k], "+.3f") for k in METRICS) + " |")
    out += ["", "How the futures bend (mean over seeds): median turn between a future's first and last step, share above 45 deg, detection rate.", "",
            "| family | turn median (deg) | turn > 45 deg | found |", "|---|---|---|---|"]
    for f, b in s["bends"].items():
        out.append(f"| {f} | {_fmt(b['turn_deg_median'], '.1f')} | {_fmt(b['turn_over_45'], '.2f')} | {_fmt(b['found_rate'], '.2f')} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", help="folders holding one seed's metrics.json each")
    ap.add_argument("--out", required=True, help="output path without extension (.json and .md are written)")
    a = ap.parse_args(argv)
    try:
        if not os.path.basename(a.out):
            raise Refused(f"--out {a.out} names a folder: give a path without extension, e.g. {a.out}summary")
        s = summarise(load(a.dirs))
        md = markdown(s)
        try:
            os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
            with open(a.out + ".json", "w") as fh:
                json.dump(s, fh, indent=1, allow_nan=False)
            with open(a.out + ".md", "w") as fh:
                fh.write(md + "\n")
        except OSError as e:
            raise Refused(f"cannot write {a.out}.json / .md ({e.strerror or e}); pass a writable --out") from None
    except Refused as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
