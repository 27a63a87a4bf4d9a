"""Does how a run's training game ends tell how its tracker does on the validation families?

Every RSPT run trained against the adversary (in every episode) with a validation SR (docs/validation: the same 200
episodes of the four held-out families, map seen) beside the last tenth of its logged training updates: the tracker's success,
its reward per step, the two agents' policy entropies and the predictor's ADE. Then the rank
correlation (Spearman's rho, ties averaged) of each against the validation SR, and a permutation
p-value (two-sided, 20,000 shuffles of the SRs, seed 0).

    python docs/maps/ends_vs_validation.py      # -> docs/maps/ends_vs_validation.{json,md}
"""

import csv
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
V = os.path.join(ROOT, "docs", "validation")
sys.path.insert(0, ROOT)
sys.path.insert(0, V)
from runs import EVALUATED  # noqa: E402

from rspt_jax.evaluate.paired import read_episodes  # noqa: E402

def adversarial(run: str) -> bool:
    """Whether the run trained against the adversary in every episode (its config.json; every run
    of before the hiding-target screen did). The others have no target policy (so no target
    entropy) or play it in some episodes only (the mixed game): another training game, left out."""
    path = os.path.join(ROOT, run, "config.json")
    if not os.path.exists(path):  # a seed of a multi-seed run: the config is its parent's
        path = os.path.join(ROOT, os.path.dirname(run), "config.json")
    with open(path) as f:
        cfg = json.load(f)
    return bool(cfg.get("adversarial", True)) and cfg.get("env", {}).get("target_mode", "policy") == "policy"


#: run folder -> (episodes folder, its row name): every trained run the validation screen evaluated
#: that trained against the adversary
RUNS = {e.run: (e.validation.seen, e.row) for e in EVALUATED if e.run is not None and adversarial(e.run)}
COLS = ("episode/success", "step/reward_tracker", "tracker/entropy", "target/entropy", "predictor/ade")


def validation_sr(folder: str, row: str) -> float:
    eps = read_episodes([os.path.join(V, folder, "eval_cluttered_v2_episodes.csv")]).get(row, {})
    s = np.concatenate([x[:, 2] for x in eps.values()]) if eps else np.zeros(0)
    if len(s) != 200:
        raise SystemExit(f"{folder}: {len(s)} episodes of {row}, expected 200")
    return float(np.mean(s))


def train_end(run: str) -> dict:
    with open(os.path.join(ROOT, run, "metrics.csv")) as f:
        recs = list(csv.DictReader(f))
    last = recs[len(recs) - max(len(recs) // 10, 1):]
    return {c: float(np.mean([float(r[c]) for r in last])) for c in COLS}


def ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x), dtype=float)
    for v in np.unique(x):  # ties share their mean rank
        r[x == v] = r[x == v].mean()
    return r


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.corrcoef(ranks(x), ranks(y))[0, 1])


def main() -> None:
    rows = []
    for run, (folder, name) in RUNS.items():
        if not os.path.exists(os.path.join(ROOT, run, "metrics.csv")):
            raise SystemExit(f"{run}: no metrics.csv")
        rows.append(dict(run=run, validation_sr=validation_sr(folder, name), **train_end(run)))
    sr = np.array([r["validation_sr"] for r in rows])
    rng = np.random.default_rng(0)
    corr = {}
    for c in COLS:
        x = np.array([r[c] for r in rows])
        rho = spearman(x, sr)
        null = np.array([spearman(x, rng.permutation(sr)) for _ in range(20000)])
        corr[c] = dict(spearman=round(rho, 3), p_two_sided=round(float(np.mean(np.abs(null) >= abs(rho) - 1e-12)), 4))
    out = dict(command="python docs/maps/ends_vs_validation.py", last_fraction=0.1, n_runs=len(rows),
               rows=[{k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()} for r in rows],
               correlation_with_validation_sr=corr)
    with open(os.path.join(HERE, "ends_vs_validation.json"), "w") as f:
        json.dump(out, f, indent=1)
    head = "| run | validation SR | " + " | ".join(COLS) + " |"
    lines = [head, "| --- " * (len(COLS) + 2) + "|"]
    for r in sorted(rows, key=lambda r: -r["validation_sr"]):
        lines.append(f"| {r['run']} | {r['validation_sr']:.3f} | " + " | ".join(f"{r[c]:.3f}" for c in COLS) + " |")
    lines += ["", "| last-tenth quantity | Spearman rho with validation SR | permutation p |", "| --- | --- | --- |"]
    lines += [f"| {c} | {corr[c]['spearman']:+.3f} | {corr[c]['p_two_sided']:.4f} |" for c in COLS]
    with open(os.path.join(HERE, "ends_vs_validation.md"), "w") as f:
        f.write("`python docs/maps/ends_vs_validation.py`: each run's last tenth of training updates against its "
                "validation SR (map seen, 200 episodes).\n\n" + "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
