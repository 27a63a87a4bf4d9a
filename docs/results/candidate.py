"""A candidate recipe on the six unseen families beside the paper tables' rows, same episodes.

The map issue chooses a recipe on the validation families (docs/validation/); only the recipe it
chose is evaluated on the six unseen ones, and only before it replaces RSPT's run in the paper's
tables is it compared there like this: its seeds' eval.py per-episode files (`--protocol
cluttered_v2`, 50 episodes, eval.py's default seeds, i.e. the episodes of docs/results/cells/)
against the cells of RSPT (the default config's three seeds), VisT, VT+RL and VT+Rule. Per row the
SR and AR of each family, the Mean with its 95 % bootstrap over seeds and episodes
(`experiments.bootstrap_stats`, as the tables' intervals: the episode picks shared by every row,
each row's seeds drawn on their own), the candidate − row difference over the same draws; and,
with `--zeros` / `--unknown`, the candidate's map effect paired seed by seed (seen − the map replaced
by zeros / by the map of no information).
``--extra LABEL FILE ROW [ROW ...]`` (repeatable) adds a row of eval.py per-episode rows, e.g. another
method trained under the same recipe.

    python docs/results/candidate.py --label LABEL --seen SEEN_EPISODES.csv --rows ROW [ROW ...] \\
        [--zeros ZEROS_EPISODES.csv] [--unknown UNKNOWN_EPISODES.csv] [--extra LABEL FILE ROW ...] --out DIR   # -> DIR/candidate.{json,md}
"""

import argparse
import json
import os
import shlex
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))

from rspt_jax.evaluate import experiments as X  # noqa: E402
from rspt_jax.evaluate.paired import read_episodes  # noqa: E402
from rspt_jax.sim.scenes import UNSEEN_FAMILIES  # noqa: E402

#: the paper tables' rows compared against: (name in the outputs, docs/results/cells/ folder)
CELLS = (("RSPT (default config)", "rspt"), ("VisT", "vist"), ("VT+RL", "vt_rl"), ("VT+Rule", "rule"))
FAMILIES = UNSEEN_FAMILIES  # the six, in the tables' order
#: eval.py's per-episode columns and the cells' keys of each metric
METRICS = {"sr": (2, "sr"), "ar": (0, "ar")}


def cells(folder: str, metric: str) -> dict[str, np.ndarray]:
    """family -> (seeds, episodes) of one paper-table row's cells."""
    out = {}
    for fam in FAMILIES:
        path = os.path.join(HERE, "cells", folder, f"{fam}.json")
        with open(path) as f:
            cell = json.load(f)
        if cell["protocol"] != "cluttered_v2" or cell.get("actions", "greedy") != "greedy":
            raise SystemExit(f"{path}: protocol {cell['protocol']}, actions {cell.get('actions')}; "
                             "the candidate is evaluated under cluttered_v2, greedy")
        # seeds in sorted order, as experiments.tables() reads them
        out[fam] = np.array([cell["seeds"][k][METRICS[metric][1]] for k in sorted(cell["seeds"])], np.float64)
    return out


def episodes(path: str, rows: list[str], metric: str) -> dict[str, np.ndarray]:
    """family -> (seeds, episodes) of ``rows`` (one seed each) in eval.py's per-episode file."""
    eps = read_episodes([path])
    missing = [r for r in rows if r not in eps]
    if missing:
        raise SystemExit(f"{path}: no row {missing[0]!r} (rows: {', '.join(sorted(eps))})")
    col = METRICS[metric][0]
    for r in rows:
        for fam in FAMILIES:
            n = len(eps[r].get(fam, ()))
            if n != 50:
                raise SystemExit(f"{path}: row {r!r} has {n} episodes of {fam}; the cells have 50 a family "
                                 "(eval.py --protocol cluttered_v2 --episodes 50, its default seeds)")
    return {fam: np.stack([eps[r][fam][:, col] for r in rows]) for fam in FAMILIES}


mean = X.family_mean  # the tables' Mean


#: the map blanks a candidate may be paired with (each its flag here): name -> eval.py's ablation
BLANKS = {"zeros": "map:zero", "unknown": "map:unknown"}


def compare(label: str, seen: dict[str, np.ndarray], zeros: dict[str, np.ndarray] | None,
            metric: str, extra: dict[str, dict[str, np.ndarray]] | None = None,
            unknown: dict[str, np.ndarray] | None = None) -> dict:
    rows = {label: seen, **(extra or {}), **{name: cells(folder, metric) for name, folder in CELLS}}
    # each row's seed draws keyed as experiments.tables() keys them (the cells' folder), so the
    # tables' rows get their intervals of paper_tables.json; the extra rows' by their label
    key = {label: label, **{name: folder for name, folder in CELLS}}
    picks = X.episode_draws({f: seen[f].shape[1] for f in FAMILIES})
    boot = X.mean_draws(rows, picks, key)
    out = {}
    for r, x in rows.items():
        out[r] = {"seeds": int(x[FAMILIES[0]].shape[0]), "families": {f: float(x[f].mean()) for f in FAMILIES},
                  "mean": mean(x), "interval": X.interval(boot[r])}
        if r != label:
            out[r]["candidate minus row"] = {"value": mean(seen) - mean(x), "interval": X.interval(boot[label] - boot[r])}
    for name, blank in (("zeros", zeros), ("unknown", unknown)):
        if blank is None:
            continue
        diff = {f: seen[f] - blank[f] for f in FAMILIES}
        dboot = X.mean_draws({label + " (map)": diff}, picks)[label + " (map)"]
        out[label][f"map {name}"] = {"families": {f: float(blank[f].mean()) for f in FAMILIES}, "mean": mean(blank)}
        out[label][f"seen minus {name}"] = {"value": mean(diff), "interval": X.interval(dboot)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--label", required=True, help="the candidate recipe's name in the outputs")
    ap.add_argument("--seen", required=True, help="eval.py per-episode file of its seeds, map seen")
    ap.add_argument("--rows", nargs="+", required=True, help="its seeds' row names in that file (and, with "
                    "' (ablate map:zero)' after them, in --zeros)")
    ap.add_argument("--zeros", help="eval.py per-episode file of its seeds with --ablate map (zeros)")
    ap.add_argument("--unknown", help="eval.py per-episode file of its seeds with --ablate map:unknown "
                    "(the map of no information; rows with ' (ablate map:unknown)' after them)")
    ap.add_argument("--extra", nargs="+", action="append", default=[], metavar="LABEL FILE ROW",
                    help="another row: its label, an eval.py per-episode file and its rows there (one per seed)")
    ap.add_argument("--out", required=True)
    ns = ap.parse_args()
    taken = {name for name, _ in CELLS} | {folder for _, folder in CELLS}
    for label in [ns.label] + [e[0] for e in ns.extra]:
        if label in taken:
            raise SystemExit(f"label {label!r} is the name of another row: give it another")
        taken.add(label)
    if any(len(e) < 3 for e in ns.extra):
        raise SystemExit("--extra takes LABEL FILE ROW [ROW ...]")
    res = {"label": ns.label, "protocol": "cluttered_v2", "families": list(FAMILIES), "level": 0.95,
           "draws": X.BOOT_DRAWS, "files": {"seen": ns.seen, "zeros": ns.zeros, **({"unknown": ns.unknown} if ns.unknown else {})}, "rows_in_files": ns.rows,
           **({"extra": [{"label": e[0], "file": e[1], "rows": e[2:]} for e in ns.extra]} if ns.extra else {}),
           "command": "python docs/results/candidate.py " + shlex.join(sys.argv[1:])}
    lines = [f"`{res['command']}`", "",
             "Six unseen families, cluttered_v2, 50 episodes each, the same episodes for every row; "
             "95 % bootstrap over seeds and episodes.", ""]
    for metric in METRICS:
        seen = episodes(ns.seen, ns.rows, metric)
        blanks = {name: episodes(path, [f"{r} (ablate {BLANKS[name]})" for r in ns.rows], metric) if path else None
                  for name, path in (("zeros", ns.zeros), ("unknown", ns.unknown))}
        extra = {e[0]: episodes(e[1], e[2:], metric) for e in ns.extra}
        res[metric] = compare(ns.label, seen, blanks["zeros"], metric, extra, blanks["unknown"])
        dec = 2 if metric == "sr" else 0
        lines += [f"| row ({metric.upper()}) | seeds | " + " | ".join(FAMILIES) + f" | Mean | {ns.label} − row |",
                  "| --- | ---: | " + " | ".join("---" for _ in FAMILIES) + " | --- | --- |"]
        for r, v in res[metric].items():
            lo, hi = v["interval"]
            d = v.get("candidate minus row")
            dcell = f"{d['value']:+.{dec}f} [{d['interval'][0]:+.{dec}f}, {d['interval'][1]:+.{dec}f}]" if d else "–"
            lines.append(f"| {r} | {v['seeds']} | " + " | ".join(f"{v['families'][f]:.{dec}f}" for f in FAMILIES)
                         + f" | {v['mean']:.{dec}f} [{lo:.{dec}f}, {hi:.{dec}f}] | {dcell} |")
            for name in BLANKS:
                if f"map {name}" not in v:
                    continue
                z, e = v[f"map {name}"], v[f"seen minus {name}"]
                lines.append(f"| {r}, map {name} | {v['seeds']} | " + " | ".join(f"{z['families'][f]:.{dec}f}" for f in FAMILIES)
                             + f" | {z['mean']:.{dec}f} | seen − {name} {e['value']:+.{dec}f} "
                             f"[{e['interval'][0]:+.{dec}f}, {e['interval'][1]:+.{dec}f}] |")
        lines.append("")
    os.makedirs(ns.out, exist_ok=True)
    with open(os.path.join(ns.out, "candidate.json"), "w") as f:
        json.dump(res, f, indent=1)
    with open(os.path.join(ns.out, "candidate.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
