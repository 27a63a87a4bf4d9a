"""The map issue's variants as recipes: each variant's seeds together, on the validation families.

A variant is a training recipe; its seeds are draws of it. Per variant: each seed's mean SR, the
mean over seeds with a 95 % bootstrap interval that resamples both the seeds and the episodes
(`experiments.bootstrap_stats`, as the paper tables' intervals), and the difference to each row
of `BASES`: HEAD's recipe, VT+Rule, the hiding-target recipe and the mixed game (the chosen one). Every row met the same 200 episodes (docs/validation/README.md), so the
episode picks are shared by all rows of a draw; each row's seeds are drawn on their own
(`experiments.seed_draws`, keyed by the row's name). With three seeds the interval is conditional
on few draws of a spread that is large (map dropout's seeds span 0.40): read it as "these seeds".

The map's effect is paired seed by seed: each seed's map-seen evaluation against its own with the
map replaced by zeros (seen − zeros) and by the map of no information, every cell unobserved
(seen − unknown: what a tracker sees before its first frame, and what map dropout trains on), for
the variants whose every seed was evaluated both ways. The two blanks can disagree (a policy may
read all-zeros as "all free"), so a map helps only where it beats both.

    python docs/validation/variants.py        # -> docs/validation/variants.{json,md}
    python docs/validation/variants.py --bed  # the same in the hiding-target bed -> variants_bed.{json,md}
    python docs/validation/variants.py --metric ar   # accumulated reward instead of SR -> variants_ar.{json,md}

AR is what SR cannot show once a recipe's SR nears 1: how well the tracker holds the ideal distance
and angle, step by step (the tracker's reward, max(1 − Δρ/ρ_scale − |Δθ|/θ_scale, −1) a step, summed
over the episode: rspt_jax/sim/env.py).
"""

import argparse
import json
import os
import sys
from dataclasses import dataclass

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))

from rspt_jax.evaluate import experiments as X  # noqa: E402
from rspt_jax.evaluate import protocols  # noqa: E402
from rspt_jax.evaluate.eval_cli import ablation_label, overrides_tag  # noqa: E402
from rspt_jax.evaluate.evaluate import EvalSpec  # noqa: E402
from rspt_jax.evaluate.paired import read_episodes  # noqa: E402

sys.path.insert(0, HERE)
from runs import EVALUATED, HEAD, HIDE, MIXHIDE, RULE, VARIANTS as RECIPES  # noqa: E402

@dataclass(frozen=True)
class Setting:
    """Where the recipes are evaluated: the episodes files' names and rows, and each policy's folders."""

    name: str  #: output stem (docs/validation/NAME.{json,md})
    title: str  #: what the table's first line says the setting is
    where: str  #: the runs.Evaluated field with each policy's runs.Folders
    files: dict[str, str]  #: runs.Folders field (seen, zeros, unknown) -> eval.py's per-episode file in it
    suffix: str = ""  #: what eval.py's rows get after the ablation's label (the ``--set`` overrides)


def _files(stem: str, after: str = "") -> dict[str, str]:
    """eval.py's per-episode files of table ``stem`` with the map seen and blanked (the ablation's tag
    goes before ``after``, the overrides' part of the name)."""
    return {"seen": f"{stem}{after}_episodes.csv", "zeros": f"{stem}_ablate_map-zero{after}_episodes.csv",
            "unknown": f"{stem}_ablate_map-unknown{after}_episodes.csv"}


# cluttered_v2's hiding target under open_v1, as docs/validation/bed_runs.sh sets it
_HIDE = protocols.target_overrides("cluttered_v2")
SETTINGS = {
    "validation": Setting("variants", "the four validation families, cluttered_v2", "validation",
                          _files("eval_cluttered_v2")),
    "bed": Setting("variants_bed", "the hiding-target bed: flexible_room and flexible_room_mid, open_v1 with "
                   "cluttered_v2's hiding target, each run's own detector (`rspt_dimp_s0`: the DiMP-like one)", "bed",
                   _files("eval", "_set_" + overrides_tag(_HIDE)), ablation_label(EvalSpec(overrides=_HIDE))),
}
#: the blanks: (name in the outputs, the runs.Folders field, eval.py's ablation tag)
BLANKS = (("zeros", "zeros", "zero"), ("unknown", "unknown", "unknown"))
#: the rows every recipe is set against (−), and their names in the markdown's header: the default
#: config, the rule follower, and the chosen recipe (RSPT against the hiding target)
BASES = {HEAD: "HEAD", RULE: "VT+Rule", HIDE: "hiding target", MIXHIDE: "mixed game"}


#: eval.py's per-episode columns (reward, length, success): the metric's index
COLUMN = {"ar": 0, "sr": 2}
METRIC = {"sr": "SR", "ar": "AR"}


def success(folder: str, row: str, file: str, metric: str = "sr") -> dict[str, np.ndarray]:
    """family -> (episodes,) success (or ``metric``: "ar", accumulated reward) of one row."""
    eps = read_episodes([os.path.join(HERE, folder, file)])
    if row not in eps:
        raise SystemExit(f"{folder}/{file}: no row {row!r} (rows: {', '.join(sorted(eps))})")
    return {f: x[:, COLUMN[metric]] for f, x in eps[row].items()}


def stack(per_seed: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """family -> (seeds, episodes)."""
    fams = list(per_seed[0])
    return {f: np.stack([s[f] for s in per_seed]) for f in fams}


mean_sr = X.family_mean  # the tables' Mean


def seeds_of(setting: Setting) -> dict[str, list]:
    """variant -> its seeds (runs.Evaluated) evaluated in ``setting``; a variant with none is left out."""
    out = {v: [e for e in EVALUATED if e.variant == v and getattr(e, setting.where) is not None] for v in RECIPES}
    return {v: seeds for v, seeds in out.items() if seeds}


def table(setting: Setting, metric: str = "sr") -> list[str]:
    """Writes docs/validation/<setting.name>.{json,md} (``metric`` "ar": <setting.name>_ar.{json,md},
    accumulated reward in place of SR); returns the markdown's lines."""
    variants = seeds_of(setting)
    seen = {v: stack([success(getattr(e, setting.where).seen, e.row + setting.suffix, setting.files["seen"], metric)
                      for e in seeds])
            for v, seeds in variants.items()}
    fams = list(seen[RULE])
    for v, x in seen.items():
        if list(x) != fams or any(x[f].shape[1] != seen[RULE][f].shape[1] for f in fams):
            raise SystemExit(f"{v}: other families or episode counts than VT+Rule's")
    picks = X.episode_draws({f: seen[RULE][f].shape[1] for f in fams})
    boot = X.mean_draws(seen, picks)
    rows = {}
    for v, seeds in variants.items():
        x = seen[v]
        per_seed = [float(np.mean([x[f][s].mean() for f in fams])) for s in range(len(seeds))]
        row = {"seeds": [e.row for e in seeds], "per_seed": per_seed, "mean": mean_sr(x),
               "interval": X.interval(boot[v])}
        for base in BASES:
            if base != v and base in seen:
                d = boot[v] - boot[base]
                row[f"minus {base}"] = {"value": row["mean"] - mean_sr(seen[base]), "interval": X.interval(d)}
        for blank, field, tag in BLANKS:
            folders = [getattr(getattr(e, setting.where), field) for e in seeds]
            if None in folders:
                continue
            other = stack([success(d, f"{e.row} (ablate map:{tag}){setting.suffix}", setting.files[field], metric)
                           for d, e in zip(folders, seeds)])
            diff = {f: x[f] - other[f] for f in fams}  # seed by seed, episode by episode
            # zeros keep the draws' name of before the second blank (their intervals unchanged)
            dtag = v + (" (map)" if blank == "zeros" else f" (map {blank})")
            dboot = X.mean_draws({dtag: diff}, picks)[dtag]
            row[blank] = mean_sr(other)
            row[f"seen minus {blank}"] = {"value": mean_sr(diff), "interval": X.interval(dboot)}
        rows[v] = row
    out = {"setting": setting.title, "metric": metric, "families": fams, "episodes": {f: int(seen[RULE][f].shape[1]) for f in fams},
           "draws": X.BOOT_DRAWS, "level": 0.95, "rows": rows}
    if setting.where != "validation" and metric == "sr":
        out["against validation"] = against_validation(setting)
    stem = setting.name + ("" if metric == "sr" else f"_{metric}")
    with open(os.path.join(HERE, stem + ".json"), "w") as f:
        json.dump(out, f, indent=1)

    dec = 2 if metric == "sr" else 0

    def cell(d, fmt=f"+.{dec}f"):
        lo, hi = d["interval"]
        return f"{d['value']:{fmt}} [{lo:{fmt}}, {hi:{fmt}}]"

    flag = ("" if setting.name == "variants" else " --bed") + ("" if metric == "sr" else f" --metric {metric}")
    m = METRIC[metric]
    lines = [f"`python docs/validation/variants.py{flag}`: {setting.title}, {m} (95 % bootstrap over seeds and episodes; "
             "seen − zeros and seen − unknown paired seed by seed; unknown: the map of no information)", "",
             f"| variant | seeds' {m} | Mean {m} | " + "".join(f"− {b} | " for b in BASES.values())
             + "map zeros | seen − zeros | map unknown | seen − unknown |",
             "|" + " --- |" * (7 + len(BASES))]
    for v, r in rows.items():
        mean = cell({"value": r["mean"], "interval": r["interval"]}, f".{dec}f")
        lines.append(f"| {v} | {', '.join(f'{s:.{dec}f}' for s in r['per_seed'])} | {mean} | "
                     + " | ".join(cell(r[f"minus {b}"]) if f"minus {b}" in r else "–" for b in BASES) + " | "
                     + " | ".join(f"{r[b]:.{dec}f} | {cell(r[f'seen minus {b}'])}" if b in r else "– | –"
                                  for b, *_ in BLANKS) + " |")
    if "against validation" in out:
        a = out["against validation"]
        lines += ["", f"Each trained run's mean SR (map seen) here against its validation SR: {a['runs']} runs, "
                  f"Pearson r {a['pearson_r']:.2f}, {a['within_0.10']} of them within 0.10, the largest gap "
                  f"{a['largest_gap']['gap']:+.2f} ({a['largest_gap']['run']})."]
    with open(os.path.join(HERE, stem + ".md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return lines


def against_validation(setting: Setting) -> dict:
    """Each trained run evaluated in ``setting``: its mean SR there and on the validation families
    (map seen), their Pearson correlation and how many lie within 0.10 of each other."""
    val = SETTINGS["validation"]
    runs = {e.row: (mean_sr(success(getattr(e, setting.where).seen, e.row + setting.suffix, setting.files["seen"])),
                    mean_sr(success(e.validation.seen, e.row, val.files["seen"])))
            for e in EVALUATED if e.run is not None and getattr(e, setting.where) is not None}
    here, there = np.array(list(runs.values())).T
    gap = here - there
    worst = int(np.argmax(np.abs(gap)))
    return {"sr": {r: {"here": a, "validation": b} for r, (a, b) in runs.items()}, "runs": len(runs),
            "pearson_r": float(np.corrcoef(here, there)[0, 1]), "within_0.10": int(np.sum(np.abs(gap) <= 0.10 + 1e-9)),
            "largest_gap": {"run": list(runs)[worst], "gap": float(gap[worst])}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bed", action="store_true", help="the recipes in the hiding-target bed (bed_runs.sh) instead "
                    "of on the validation families: docs/validation/variants_bed.{json,md}")
    ap.add_argument("--metric", choices=sorted(COLUMN), default="sr", help="sr (success rate, the default) or "
                    "ar (accumulated reward): docs/validation/<name>_ar.{json,md}")
    ns = ap.parse_args()
    print("\n".join(table(SETTINGS["bed" if ns.bed else "validation"], ns.metric)))


if __name__ == "__main__":
    main()
