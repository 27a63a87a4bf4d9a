"""The holdout tables' cells against eval.py's evaluation of the same runs on the same episodes.

The driver's cells of `docs/results/mixed_holdout/` (`experiments paper --families FILE ...`) and the
validation screen's eval.py files (`docs/validation/`, `eval.py --families FILE ...`) hold the same
episodes of the same policies by two code paths and two processes. Per row and seed this counts the
episodes whose success and length agree, and sets each family's SR beside the other's; a difference
is a greedy policy flipping a chaotic episode on the last bits of XLA's CPU floats, not a different
episode (the reset seeds are the same).

    python docs/results/mixed_holdout/agreement.py    # -> docs/results/mixed_holdout/agreement.{json,md}
"""

import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(HERE)))
sys.path.insert(0, ROOT)

from rspt_jax.evaluate.paired import read_episodes  # noqa: E402

FAMILIES = ("warehouse", "market", "office", "construction")
#: (row label, cells folder, the seed keys of its cells, eval.py episode files (one per seed), their method)
ROWS = (
    ("VT+Rule", "rule", ("baseline",), ("docs/validation/vt_rule",), "VT+Rule"),
    ("VT+Planner", "planner", ("baseline",), ("docs/validation/planner/dimp",), "VT+Planner"),
    *((label, run, ("seed0", "seed1", "seed2"),
       tuple(f"docs/validation/screen/{name}_s{s}/seen" for s in range(3)), None)
      for label, run, name in (("VT+RL", "vt_rl", "vt_rl_mixed"), ("Seg+VT+RL", "seg_vt", "seg_vt_mixed"),
                               ("VisT", "vist", "vist_mixed"), ("RSPT", "rspt", "rspt_mixhide_mid"))),
)


def episodes(folder: str, family: str, method: str | None) -> list[tuple[int, int]]:
    """(success, length) per episode of one family in an eval.py folder (its only method if None),
    read by the paired comparison's reader (``paired.read_episodes``)."""
    by_label = read_episodes([os.path.join(ROOT, folder, "eval_cluttered_v2_episodes.csv")])
    if method is None:
        if len(by_label) != 1:
            raise SystemExit(f"agreement: {folder} holds {sorted(by_label)}: name the method")
        (method,) = by_label
    return [(int(r[2]), int(r[1])) for r in by_label[method][family]]


def cell(run: str, family: str, seed: str) -> list[tuple[int, int]]:
    with open(os.path.join(HERE, "cells", run, f"{family}.json")) as f:
        s = json.load(f)["seeds"][seed]
    return [(int(a), int(b)) for a, b in zip(s["sr"], s["el"])]


def main() -> None:
    out = {"rows": {}}
    lines = ["| row | episodes with the same success and length | family SRs, cells / eval.py (where they differ) |",
             "| --- | --- | --- |"]
    for label, run, seeds, folders, method in ROWS:
        same = total = 0
        differ = []
        for seed, folder in zip(seeds, folders):
            for fam in FAMILIES:
                a, b = cell(run, fam, seed), episodes(folder, fam, method)
                if len(a) != len(b):
                    raise SystemExit(f"agreement: {run} {fam} {seed}: {len(a)} cell episodes, {len(b)} in {folder}")
                same += sum(x == y for x, y in zip(a, b))
                total += len(a)
                sr = (sum(x[0] for x in a) / len(a), sum(y[0] for y in b) / len(b))
                if sr[0] != sr[1]:
                    differ.append(f"{fam} {seed}: {sr[0]:.2f} / {sr[1]:.2f}")
        out["rows"][label] = {"same": same, "episodes": total, "sr_differs": differ}
        lines.append(f"| {label} | {same}/{total} | {'; '.join(differ) or 'none'} |")
    with open(os.path.join(HERE, "agreement.json"), "w") as f:
        json.dump(out, f, indent=1)
    with open(os.path.join(HERE, "agreement.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
