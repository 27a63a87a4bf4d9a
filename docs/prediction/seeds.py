"""Join several seeds of the trajectory-prediction experiment into one table.

    python docs/prediction/seeds.py --out docs/prediction/hide_f30/summary DIR_s0 DIR_s1 DIR_s2

Each DIR holds the ``metrics.json`` of one ``python -m rspt_jax.evaluate.prediction`` run (same
flags but ``--seed``; the script refuses runs whose configs differ in anything else). Writes
``<out>.json`` and ``<out>.md``: per method, the mean over seeds of the six-family averages with
the seeds' range, the MDN-RNN's lead over the KF seed by seed, and how much the held-out futures
bend (``path_bends`` in the rollout stats).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

METRICS = ("nll", "ade", "fde", "min_ade", "min_fde")
LABELS = {"mdn": "MDN-RNN", "kf": "KF (const. vel.)", "regression": "Regression"}


def load(dirs):
    runs = []
    for d in dirs:
        path = os.path.join(d, "metrics.json")
        try:
            with open(path) as fh:
                runs.append(json.load(fh))
        except (OSError, json.JSONDecodeError) as e:
            sys.exit(f"seeds.py: cannot read {path} ({e}); run the experiment with --out-dir {d} first")
    base = {k: v for k, v in runs[0]["config"].items() if k != "seed"}
    for d, r in zip(dirs, runs):
        other = {k: v for k, v in r["config"].items() if k != "seed"}
        if other != base:
            diff = sorted(k for k in base if base[k] != other.get(k))
            sys.exit(f"seeds.py: {d} was run with other flags than {dirs[0]} ({', '.join(diff)}); join one setting's seeds")
    seeds = [r["config"]["seed"] for r in runs]
    if len(set(seeds)) != len(seeds):
        sys.exit(f"seeds.py: the runs repeat a seed ({seeds}); each DIR must be another --seed")
    return runs


def summarise(runs) -> dict:
    fams = runs[0]["config"]["families"]
    methods = list(runs[0]["average"])
    table = {m: {k: {"mean": float(np.mean([r["average"][m][k] for r in runs])),
                     "min": float(np.min([r["average"][m][k] for r in runs])),
                     "max": float(np.max([r["average"][m][k] for r in runs]))} for k in METRICS}
             for m in methods}
    lead = [{k: r["average"]["kf"][k] - r["average"]["mdn"][k] for k in METRICS} for r in runs]
    bends = {f: {s: float(np.mean([r["rollouts"][f][s] for r in runs])) for s in ("turn_deg_median", "turn_over_45", "found_rate")}
             for f in (runs[0]["config"]["train_family"], *fams)}
    return {"seeds": [r["config"]["seed"] for r in runs], "config": {k: v for k, v in runs[0]["config"].items() if k != "seed"},
            "table": table, "kf_minus_mdn": lead, "bends": bends, "families": fams}


def markdown(s) -> str:
    n = len(s["seeds"])
    out = [f"Mean over {n} seeds ({', '.join(map(str, s['seeds']))}) of the unseen families' average; [min, max] over seeds.", "",
           "| method | " + " | ".join(("NLL", "ADE", "FDE", "minADE_5", "minFDE_5")) + " |", "|---|" + "---|" * len(METRICS)]
    for m, row in s["table"].items():
        out.append(f"| {LABELS.get(m, m)} | " + " | ".join(
            f"{row[k]['mean']:.3f} [{row[k]['min']:.3f}, {row[k]['max']:.3f}]" for k in METRICS) + " |")
    out += ["", "KF - MDN-RNN per seed (positive: the MDN-RNN is better):", "",
            "| seed | " + " | ".join(("NLL", "ADE", "FDE", "minADE_5", "minFDE_5")) + " |", "|---|" + "---|" * len(METRICS)]
    for seed, d in zip(s["seeds"], s["kf_minus_mdn"]):
        out.append(f"| {seed} | " + " | ".join(f"{d[k]:+.3f}" for k in METRICS) + " |")
    out += ["", "How the futures bend (mean over seeds): median turn between a future's first and last step, share above 45 deg, detection rate.", "",
            "| family | turn median (deg) | turn > 45 deg | found |", "|---|---|---|---|"]
    for f, b in s["bends"].items():
        out.append(f"| {f} | {b['turn_deg_median']:.1f} | {b['turn_over_45']:.2f} | {b['found_rate']:.2f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python docs/prediction/seeds.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", help="folders holding one seed's metrics.json each")
    ap.add_argument("--out", required=True, help="output path without extension (.json and .md are written)")
    a = ap.parse_args(argv)
    s = summarise(load(a.dirs))
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out + ".json", "w") as fh:
        json.dump(s, fh, indent=1)
    md = markdown(s)
    with open(a.out + ".md", "w") as fh:
        fh.write(md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
