"""The map issue's variants as recipes: each variant's seeds together, on the validation families.

A variant is a training recipe; its seeds are draws of it. Per variant: each seed's mean SR, the
mean over seeds with a 95 % bootstrap interval that resamples both the seeds and the episodes
(`experiments.bootstrap_stats`, as the paper tables' intervals), and the difference to HEAD's
recipe and to VT+Rule. Every row met the same 200 episodes (docs/validation/README.md), so the
episode picks are shared by all rows of a draw; each row's seeds are drawn on their own
(`experiments.seed_draws`, keyed by the row's name). With three seeds the interval is conditional
on few draws of a spread that is large (map dropout's seeds span 0.40): read it as "these seeds".

The map's effect is paired seed by seed: each seed's map-seen evaluation against its own with the
map replaced by zeros (seen − zeros) and by the map of no information, every cell unobserved
(seen − unknown: what a tracker sees before its first frame, and what map dropout trains on), for
the variants whose every seed was evaluated both ways. The two blanks can disagree (a policy may
read all-zeros as "all free"), so a map helps only where it beats both.

    python docs/validation/variants.py        # -> docs/validation/variants.{json,md}
"""

import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))

from rspt_jax.evaluate import experiments as X  # noqa: E402
from rspt_jax.evaluate.paired import read_episodes  # noqa: E402

sys.path.insert(0, HERE)
from runs import EVALUATED, HEAD, RULE, VARIANTS as RECIPES  # noqa: E402

SEEN = "eval_cluttered_v2_episodes.csv"
ZERO = "eval_cluttered_v2_ablate_map-zero_episodes.csv"
UNKNOWN = "eval_cluttered_v2_ablate_map-unknown_episodes.csv"
#: the blanks: (name in the outputs, the Evaluated field with its folder, its row property, its file)
BLANKS = (("zeros", "zeros", "zeros_row", ZERO), ("unknown", "unknown", "unknown_row", UNKNOWN))


#: variant -> its seeds (runs.Evaluated)
VARIANTS = {v: [e for e in EVALUATED if e.variant == v] for v in RECIPES}
BASES = (HEAD, RULE)


def success(folder: str, row: str, file: str) -> dict[str, np.ndarray]:
    """family -> (episodes,) success of one row."""
    eps = read_episodes([os.path.join(HERE, folder, file)])
    if row not in eps:
        raise SystemExit(f"{folder}/{file}: no row {row!r} (rows: {', '.join(sorted(eps))})")
    return {f: x[:, 2] for f, x in eps[row].items()}


def stack(per_seed: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """family -> (seeds, episodes)."""
    fams = list(per_seed[0])
    return {f: np.stack([s[f] for s in per_seed]) for f in fams}


def mean_sr(x: dict[str, np.ndarray]) -> float:
    """The tables' Mean: the mean over families of the mean over seeds and episodes."""
    return float(np.mean([v.mean() for v in x.values()]))


def main() -> None:
    seen = {v: stack([success(e.seen, e.row, SEEN) for e in seeds]) for v, seeds in VARIANTS.items()}
    fams = list(seen[RULE])
    for v, x in seen.items():
        if list(x) != fams or any(x[f].shape[1] != seen[RULE][f].shape[1] for f in fams):
            raise SystemExit(f"{v}: other families or episode counts than VT+Rule's")
    picks = X.episode_draws({f: seen[RULE][f].shape[1] for f in fams})
    boot = {v: X.bootstrap_stats(x, picks, X.seed_draws(x[fams[0]].shape[0], v))["mean"] for v, x in seen.items()}
    rows = {}
    for v, seeds in VARIANTS.items():
        x = seen[v]
        per_seed = [float(np.mean([x[f][s].mean() for f in fams])) for s in range(len(seeds))]
        row = {"seeds": [e.row for e in seeds], "per_seed": per_seed, "mean": mean_sr(x),
               "interval": X.interval(boot[v])}
        for base in BASES:
            if base != v:
                d = boot[v] - boot[base]
                row[f"minus {base}"] = {"value": row["mean"] - mean_sr(seen[base]), "interval": X.interval(d)}
        for blank, field, row_of, file in BLANKS:
            if not all(getattr(e, field) is not None for e in seeds):
                continue
            other = stack([success(getattr(e, field), getattr(e, row_of), file) for e in seeds])
            diff = {f: x[f] - other[f] for f in fams}  # seed by seed, episode by episode
            # zeros keep the draws' name of before the second blank (their intervals unchanged)
            tag = v + (" (map)" if blank == "zeros" else f" (map {blank})")
            dboot = X.bootstrap_stats(diff, picks, X.seed_draws(len(seeds), tag))["mean"]
            row[blank] = mean_sr(other)
            row[f"seen minus {blank}"] = {"value": mean_sr(diff), "interval": X.interval(dboot)}
        rows[v] = row
    out = {"families": fams, "episodes": {f: int(seen[RULE][f].shape[1]) for f in fams},
           "draws": X.BOOT_DRAWS, "level": 0.95, "rows": rows}
    with open(os.path.join(HERE, "variants.json"), "w") as f:
        json.dump(out, f, indent=1)

    def cell(d, fmt="+.2f"):
        lo, hi = d["interval"]
        return f"{d['value']:{fmt}} [{lo:{fmt}}, {hi:{fmt}}]"

    lines = ["`python docs/validation/variants.py` (95 % bootstrap over seeds and episodes; "
             "seen − zeros and seen − unknown paired seed by seed; unknown: the map of no information)", "",
             "| variant | seeds' SR | Mean SR | − HEAD | − VT+Rule | map zeros | seen − zeros | map unknown | "
             "seen − unknown |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for v, r in rows.items():
        mean = cell({"value": r["mean"], "interval": r["interval"]}, ".2f")
        lines.append(f"| {v} | {', '.join(f'{s:.2f}' for s in r['per_seed'])} | {mean} | "
                     + " | ".join(cell(r[f"minus {b}"]) if f"minus {b}" in r else "–" for b in BASES) + " | "
                     + " | ".join(f"{r[b]:.2f} | {cell(r[f'seen minus {b}'])}" if b in r else "– | –"
                                  for b, *_ in BLANKS) + " |")
    with open(os.path.join(HERE, "variants.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
