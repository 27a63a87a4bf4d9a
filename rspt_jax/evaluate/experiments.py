"""The paper's experiments as one resumable driver: train every row's runs, evaluate every cell,
write the tables with 95 % intervals.

    python -m rspt_jax.evaluate.experiments paper --out runs/paper --budget 540     # one short GPU call
    python -m rspt_jax.evaluate.experiments paper --out runs/paper --budget 540     # the next one goes on
    python -m rspt_jax.evaluate.experiments status --out runs/paper                 # what is done, what is left
    python -m rspt_jax.evaluate.experiments tables --out runs/paper                 # only (re)write the tables

What runs (``ROWS``): the paper's Table 1 (methods on the six unseen families), Table 2
(ablations VisT, VisT+RS, VisT+PT, RSPT(KF), RSPT), Table 3 (grounded inputs) and Table 4
(noise). A row is a trained run (``RUNS``: ``train.py`` flags, trained once with
``--num-seeds`` seeds and shared by every row that evaluates it) or a baseline, plus evaluation
switches (noise; an input ablation, ``EvalSpec.ablate``, in the diagnostic table of
:data:`DIAG_TABLES`, whose rows :data:`DIAG_ROWS` run only when ``--tables`` names it). Rows
whose method does not exist yet are listed with the reason
(``Row.missing``) and skipped, so the tables say what is absent instead of leaving it out.

Each call does as much as ``--budget`` seconds allow, in order, and stops cleanly:

1. **train**: ``python train.py <flags> --num-seeds S --name <run> --runs-dir OUT/runs`` for a
   run not started, ``python train.py --resume OUT/runs/<run>`` for one that has a checkpoint
   and is not finished (a run is finished when every seed folder holds ``last_metrics.json``).
   At the budget's end train.py gets SIGINT, saves a checkpoint and exits; the next call resumes.
2. **cells**: one process per (row, family) (``--jobs`` at a time, so that their compiles run in
   parallel), ``python -m rspt_jax.evaluate.experiments cell ...``: every seed of the row's run (or the
   baseline once) on the same ``--episodes`` episodes of the family (seed = the family's index
   in ``evaluate.FAMILY_ORDER``, as ``eval.py``'s default table), per-episode AR / EL / success to
   ``OUT/cells/<row>/<family>.json``. A cell whose file exists is skipped.
3. **tables**: ``OUT/paper_tables.json`` (table -> row -> family -> AR/EL/SR means, 95 %
   intervals, seeds, episodes, protocol, code version), ``paper_tables.md`` and the SR figures
   (:func:`plot_tables`: ``paper_tables_<table>_sr.png`` per table and ``paper_tables_sr.png``
   with all of them, each row's mean SR with its interval beside the paper's); written after
   every call, finished or not.

Intervals: one bootstrap shared by every row (2,000 draws, percentile intervals). Every seed of
every row meets the same episodes of a family, so each draw resamples each family's episodes
once, for all seeds and rows (stratified by family), and each row's seeds; a cell is the mean over
seeds of the episode mean, the Mean column the mean of the family means, and each row carries
the paired difference RSPT − row over the same draws. Baselines are deterministic and have one
"seed".

Protocol: ``--protocol`` (``rspt_jax.evaluate.protocols``; default ``cluttered_v2``: the denser
family files, a target that hides behind obstacles, a DiMP-like detector; ``open_v1``: the
scripted navigating target, a perfect detector, the families of ``scenes/families``) is written
into every cell, and the tables refuse to mix cells of different protocols. One experiment
folder holds one protocol.

Actions: the trained policies act greedily (the argmax of their logits) unless ``--sample``
(actions drawn from the policy, ``eval.py --sample``); the mode is written into every cell of a
trained row (``"actions": "greedy" | "sampled"``) and into the tables, which refuse to mix modes,
so one experiment folder holds one mode too. The paper does not say how its trackers choose
actions at test time; greedy is the default because it is the deterministic policy.

Training recipe: ``--recipe`` (``rspt_jax.evaluate.recipes``; default ``paper``: flexible_room and
the adversary, the paper's training) puts the recipe's train.py flags (training scene, target)
before every run's own, so every trained row shares it; ``OUT/recipe.json`` records it at the first
call and a later call with another recipe is refused (one experiment folder, one recipe; a folder
with runs and no record holds the ``paper`` recipe). The tables say which.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import zlib
from collections.abc import Callable, Sequence
from typing import Annotated, Union

import numpy as np
import tyro

from rspt_jax import __version__, enable_compilation_cache
from rspt_jax.cli_style import UsageError, check_choices, parse
from rspt_jax.evaluate import ablate as ablate_lib
from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import protocols
from rspt_jax.evaluate import recipes
from rspt_jax.evaluate.evaluate import family_label
from rspt_jax.methods import METHODS
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import seeds
from rspt_jax.sim import scenes

#: the default evaluation protocol of the cells (see the module docstring)
PROTOCOL = "cluttered_v2"
TABLES = {"table1": "Table 1: methods on the unseen families",
          "table2": "Table 2: ablations",
          "table3": "Table 3: grounded inputs",
          "table4": "Table 4: noise"}
#: tables that are not the paper's: diagnostics, filled only when ``--tables`` names them
DIAG_TABLES = {"diag_ablate": "Diagnostic: RSPT with one input ablated at evaluation"}
#: every table a row may belong to
ALL_TABLES = {**TABLES, **DIAG_TABLES}
BOOT_DRAWS = 2000


@dataclasses.dataclass(frozen=True)
class Row:
    """One row of one of the paper's tables (or of a diagnostic one).

    Attributes:
      table: key of :data:`ALL_TABLES`.
      label: the row's name in the table (the paper's where it has one).
      run: key of :data:`RUNS` (a trained row) or None.
      baseline: "rule" | "planner" (an untrained row) or None.
      depth_noise / pose_noise: evaluation noise switches (Table 4).
      missing: why the row cannot run yet ("" = it can).
      ablate: the trained tracker's inputs replaced at evaluation (``EvalSpec.ablate``: ``INPUT`` or
        ``INPUT:MODE``, :mod:`rspt_jax.evaluate.ablate`); () the plain observation.
    """

    table: str
    label: str
    run: str | None = None
    baseline: str | None = None
    depth_noise: bool = False
    pose_noise: bool = False
    missing: str = ""
    ablate: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        """File-system name of the row (unique over :data:`ALL_ROWS`)."""
        return "".join(c if c.isalnum() or c in "-_" else "_" for c in f"{self.table}_{self.label}")

    @property
    def evaluates(self) -> str:
        """What the row's cells evaluate (run or baseline, noise switches, ablation): rows that agree
        here (RSPT in Tables 1, 2 and 4) share their cells, evaluated once; an ablated row's cells
        are its own (``..._ablate_map-zero``)."""
        ablation = ablate_lib.parse(self.ablate)
        return (f"{self.run or self.baseline}" + "_depth" * self.depth_noise + "_pose" * self.pose_noise
                + ("_ablate_" + ablate_lib.tag(ablation) if ablation else ""))


#: the empty training room of AD-VAT's first stage
EMPTY_ROOM = "curriculum/flexible_room_empty"  # a shipped name (scenes.family_path)

#: trained runs: train.py flags (besides --num-seeds / --name / --runs-dir and the scale flags): one
#: run per registered method (rspt_jax/methods.py), named as it, and the paper's RSPT variants
RUNS: dict[str, tuple[str, ...]] = {
    **{name: ("--method", name) for name in METHODS},
    "rspt_kf": ("--method", "rspt", "--predictor.kind", "kf"),
    # AD-VAT's first stage: the empty training room (its appearance randomised as the full room's)
    "advat": ("--method", "advat", "--env.family", EMPTY_ROOM),
    # AD-VAT+: the second stage of the curriculum, AD-VAT's networks fine-tuned with obstacles
    # ("{advat}": that run's folder in the experiment, filled in by train_command)
    "advat_plus": ("--method", "advat", "--init-from", "{advat}"),
    # trained under the detector cluttered_v2 evaluates with (rspt_jax.evaluate.protocols)
    "rspt_dimp": ("--method", "rspt", "--perception.localize.detector.noise-enabled",
                  *(x for f in ("center_sigma_px", "scale_sigma", "miss_rate", "min_visible_fraction")
                    for x in (f"--perception.localize.detector.{f.replace('_', '-')}",
                              str(getattr(protocols.CLUTTERED_DETECTOR, f))))),
    "rspt_gt": ("--method", "rspt", "--gt-target", "--gt-occlusion"),
    # TS (rspt_jax/rl/distill.py): the teacher trained by RL against the adversarial target on the
    # grounded map and the true target position (in the camera fan); the RGB-D student imitating it
    "ts_teacher": ("--method", "ts_teacher", "--gt-target"),
    "ts": ("--method", "ts", "--teacher-from", "{ts_teacher}"),
}

#: runs that start from another run's networks ("{run}" among their flags: AD-VAT+ from AD-VAT, the
#: TS student from its teacher), and that run
RUN_NEEDS = {run: dep for run, flags in RUNS.items() for dep in RUNS if "{" + dep + "}" in flags}

ROWS: tuple[Row, ...] = (
    Row("table1", "VT+Rule", baseline="rule"),
    Row("table1", "VT+Planner", baseline="planner"),
    Row("table1", "Seg+VT+RL", run="seg_vt"),
    Row("table1", "AD-VAT", run="advat"),
    Row("table1", "AD-VAT+", run="advat_plus"),
    # the RGB-D student, evaluated as AD-VAT (its teacher is no row: it reads the ground truth)
    Row("table1", "TS", run="ts"),
    Row("table1", "VT+RL", run="vt_rl"),
    Row("table1", "RSPT", run="rspt"),
    # Table 1's RSPT is trained with the perfect detector (the paper's does not say otherwise);
    # this row is RSPT trained under the DiMP-like detector that cluttered_v2 evaluates with
    Row("table1", "RSPT (trained with the DiMP-like detector)", run="rspt_dimp"),
    Row("table2", "VisT", run="vist"),
    Row("table2", "VisT+RS", run="vist_rs"),
    Row("table2", "VisT+PT", run="vist_pt"),
    Row("table2", "RSPT(KF)", run="rspt_kf"),
    Row("table2", "RSPT", run="rspt"),
    Row("table3", "Object Mask", run="object_mask"),
    Row("table3", "Target Mask", run="target_mask"),
    # the true relative position while the target is visible (--gt-occlusion: hidden, not found)
    Row("table3", "RSPT with GT", run="rspt_gt"),
    Row("table3", "RSPT (Ours)", run="rspt"),
    Row("table4", "RSPT (clean)", run="rspt"),
    Row("table4", "RSPT (depth noise)", run="rspt", depth_noise=True),
    Row("table4", "RSPT (pose noise)", run="rspt", pose_noise=True),
    Row("table4", "RSPT (depth + pose noise)", run="rspt", depth_noise=True, pose_noise=True),
)

#: the diagnostic rows: RSPT with one input at a time replaced by a value of no information
#: (``rspt_jax.evaluate.ablate``; the predictor still reads the real map), and RSPT as it is
DIAG_ROWS: tuple[Row, ...] = (
    Row("diag_ablate", "RSPT", run="rspt"),
    Row("diag_ablate", "RSPT (map zero)", run="rspt", ablate=("map:zero",)),
    Row("diag_ablate", "RSPT (map unknown)", run="rspt", ablate=("map:unknown",)),
    Row("diag_ablate", "RSPT (prediction zero)", run="rspt", ablate=("pred:zero",)),
    Row("diag_ablate", "RSPT (prediction unknown)", run="rspt", ablate=("pred:unknown",)),
    Row("diag_ablate", "RSPT (Vis_t zero)", run="rspt", ablate=("vis:zero",)),
    Row("diag_ablate", "RSPT (Vis_t unknown)", run="rspt", ablate=("vis:unknown",)),
)
#: every row: the paper's, then the diagnostics
ALL_ROWS: tuple[Row, ...] = ROWS + DIAG_ROWS


# ----------------------------------------------------------------------------- statistics
def episode_draws(episodes: dict[str, int], draws: int = BOOT_DRAWS, seed: int = 0) -> dict[str, np.ndarray]:
    """The bootstrap's episode picks: family -> ``(draws, n_f)`` indices into that family's
    ``n_f`` episodes, drawn once and shared by every seed and every row (they all meet the same
    episodes), stratified by family (each family keeps its ``n_f``)."""
    rng = np.random.default_rng(seed)
    return {f: rng.integers(0, n, (draws, n)) for f, n in sorted(episodes.items())}


def seed_draws(num_seeds: int, label: str, draws: int = BOOT_DRAWS, seed: int = 0) -> np.ndarray:
    """``(draws, num_seeds)`` resampled seed indices of one row: a drawn seed is that trained
    policy in every family. Keyed by the row's label, so a row's interval does not depend on
    which other rows are in the tables."""
    rng = np.random.default_rng([seed, zlib.crc32(label.encode())])
    return rng.integers(0, num_seeds, (draws, num_seeds))


def bootstrap_stats(per_family: dict[str, np.ndarray], picks: dict[str, np.ndarray],
                    seeds: np.ndarray) -> dict[str, np.ndarray]:
    """Bootstrap replicates of one row's metric: family -> ``(draws,)`` (the mean over drawn seeds
    of the mean over drawn episodes), and ``"mean"`` -> the mean of the family replicates when
    every family of ``picks`` is present.

    per_family: family -> ``(seeds, episodes)`` values; picks: :func:`episode_draws`; seeds:
    :func:`seed_draws` of this row."""
    out = {}
    for fam, x in per_family.items():
        x = np.asarray(x, np.float64)
        if x.shape[1] != picks[fam].shape[1]:
            raise ValueError(f"{fam}: {x.shape[1]} episodes where the other rows have {picks[fam].shape[1]}; "
                             "every row of one experiment folder is evaluated on the same --episodes")
        if x.shape[0] != seeds.shape[1]:
            raise ValueError(f"{fam}: {x.shape[0]} seeds where the row's other cells have {seeds.shape[1]}")
        per_seed = x[:, picks[fam]].mean(axis=2).T  # (draws, seeds)
        out[fam] = np.take_along_axis(per_seed, seeds, axis=1).mean(axis=1)
    if set(per_family) == set(picks):
        out["mean"] = np.mean([out[f] for f in picks], axis=0)
    return out


def family_mean(per_family: dict[str, np.ndarray]) -> float:
    """The tables' Mean of one row: the mean over families of the mean over its seeds and episodes
    (family -> ``(seeds, episodes)``)."""
    return float(np.mean([np.mean(x) for x in per_family.values()]))


def mean_draws(rows: dict[str, dict[str, np.ndarray]], picks: dict[str, np.ndarray],
               keys: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """Row -> ``(draws,)`` bootstrap replicates of its Mean (:func:`bootstrap_stats`), the episode
    picks shared by every row and each row's seeds drawn by :func:`seed_draws` under its key
    (``keys[row]``, default the row's name): a difference of two rows' replicates is their paired
    difference over the same episodes. ``rows``: row -> family -> ``(seeds, episodes)``."""
    keys = keys or {}
    return {r: bootstrap_stats(x, picks, seed_draws(next(iter(x.values())).shape[0], keys.get(r, r)))["mean"]
            for r, x in rows.items()}


def interval(stats: np.ndarray, level: float = 0.95) -> list[float]:
    """Percentile interval of bootstrap replicates."""
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return [float(lo), float(hi)]


def bootstrap_interval(per_seed: Sequence[Sequence[float]], draws: int = BOOT_DRAWS, level: float = 0.95,
                       seed: int = 0) -> tuple[float, float, float]:
    """``(mean, low, high)`` of the mean over seeds of each seed's episode mean, for one family:
    the seeds resampled, and the episodes resampled once per draw and shared by every seed
    (seed ``s`` and seed ``t`` met the same episode ``i``). ``per_seed``: ``(seeds, episodes)``."""
    x = np.asarray(per_seed, np.float64)
    if x.ndim != 2 or x.size == 0:
        raise ValueError("bootstrap_interval needs (seeds, episodes) values of the same episodes for every seed")
    picks = episode_draws({"f": x.shape[1]}, draws, seed)
    stats = bootstrap_stats({"f": x}, picks, seed_draws(x.shape[0], "row", draws, seed))["f"]
    return float(x.mean()), *interval(stats, level)


# ----------------------------------------------------------------------------- state on disk
def run_dir(out: str, run: str) -> str:
    return os.path.join(out, "runs", run)


def cell_path(out: str, row: Row, family: str) -> str:
    return os.path.join(out, "cells", row.evaluates, f"{family_label(family)}.json")


def run_state(out: str, run: str) -> str:
    """"new" (no folder), "fresh" (a folder without a checkpoint: an interrupted start),
    "partial" (checkpointed, not finished) or "done" (every seed has ``last_metrics.json``; its
    checkpoints may be gone, as in a run trained elsewhere and copied back with its policy
    exports alone)."""
    d = run_dir(out, run)
    if not os.path.isdir(d):
        return "new"
    has_ckpt = ckpt.latest_step(d) is not None
    if not has_ckpt and not os.path.exists(os.path.join(d, "config.json")):
        return "fresh"
    cfg = ckpt.load_config(d)
    done = all(os.path.exists(os.path.join(f, "last_metrics.json")) for f in seeds.seed_folders(d, cfg))
    if done:  # a finished run brought back from a GPU holds its policy exports, not its checkpoints
        return "done"
    return "partial" if has_ckpt else "fresh"


def code_version() -> str:
    """The checkout's commit (``git describe``), or the package version outside a checkout."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        return subprocess.run(["git", "-C", here, "describe", "--always", "--dirty"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return f"rspt_jax {__version__}"


# ----------------------------------------------------------------------------- one cell
def evaluate_cell(out: str, row: Row, family: str, spec: E.EvalSpec, sample: bool = False,
                  families: Sequence[str] = ()) -> dict:
    """Evaluates one (row, family) cell in this process under ``spec`` (its protocol, episodes,
    seed and length; the noise switches and the ablation are the row's) and writes its JSON
    (returned).
    ``sample``: the trained policies' actions are drawn from the policy, not the argmax
    (recorded as the cell's ``actions``; a baseline's cell records None).
    ``families``: the table's families; a family given by path among them takes its seed from its
    place in that list, as in ``eval.py --families`` (so a table of validation families holds
    eval.py's episodes of the same list); a named family's seed is its own either way."""
    if row.missing:
        raise ValueError(f"row {row.label!r} cannot run: {row.missing}")
    spec = dataclasses.replace(spec.with_noise(row.depth_noise, row.pose_noise), ablate=tuple(row.ablate))
    seed_index = spec.family_seed(family, list(families) if family in families else None)
    if row.baseline:
        methods = [("baseline", E.baseline(row.baseline))]
    else:
        d = run_dir(out, row.run)
        folders = seeds.seed_folders(d, ckpt.load_config(d))
        methods = [(os.path.relpath(f, d), E.load_trained(f, sample=sample)) for f in folders]
    cell = {"row": row.label, "table": row.table, "run": row.run, "baseline": row.baseline, "family": family,
            "protocol": spec.protocol, "episodes": spec.episodes, "episode_length": spec.episode_length,
            "eval_seed": seed_index,
            "depth_noise": row.depth_noise, "pose_noise": row.pose_noise,
            "ablate": list(ablate_lib.names(spec.ablation)), "code": code_version(),
            "actions": None if row.baseline else actions_mode(sample), "seeds": {}}
    for name, m in methods:
        res = E.evaluate_family(m, family, spec, seed_index=seed_index)
        cell["seeds"][name] = {"ar": np.asarray(res.stats.reward, np.float64).tolist(),
                               "el": np.asarray(res.stats.length, np.float64).tolist(),
                               "sr": np.asarray(res.stats.success, np.float64).tolist(),
                               "source": m.source}  # the folder, update and digest it evaluated
    path = cell_path(out, row, family)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(cell, f)
    os.replace(tmp, path)  # a cell file is whole or absent
    return cell


def actions_mode(sample: bool) -> str:
    """How a trained policy picks its actions in a cell: "sampled" or "greedy"."""
    return "sampled" if sample else "greedy"


# ----------------------------------------------------------------------------- tables
def table_title(table: str, families: Sequence[str]) -> str:
    """The title of ``table``; Table 1 on other families than the six unseen ones names them
    ("Table 1: methods on warehouse, market, ...")."""
    labels = [family_label(f) for f in families]
    if labels == list(scenes.UNSEEN_FAMILIES):
        return ALL_TABLES[table]
    return ALL_TABLES[table].replace("the unseen families", ", ".join(labels))


def tables(out: str, families: Sequence[str], rows: Sequence[Row] = ROWS, protocol: str = PROTOCOL,
           draws: int = BOOT_DRAWS, sample: bool = False) -> dict:
    """Reads every cell under ``out`` and writes ``paper_tables.{json,md}`` and the SR chart.
    Missing cells are reported as such (``null``).

    Statistics: per family, the mean over seeds of each seed's episode mean; the Mean column is
    the mean of the family means. Intervals are percentile intervals of one bootstrap shared by
    every row: each draw resamples the episodes of each family once (every seed and every row
    met the same episodes) and each row's seeds; ``diff_to_rspt`` is the paired difference
    RSPT − row over the same draws. ``sample``: the action mode the trained rows' cells must have
    (:func:`actions_mode`)."""
    mode = actions_mode(sample)
    result: dict = {"protocol": protocol, "actions": mode, "recipe": recorded_recipe(out) or "paper",
                    "families": list(families), "bootstrap_draws": draws, "tables": {}}
    versions = set()
    cells: dict[str, dict[str, dict]] = {}  # row.evaluates -> family -> cell
    for row in rows:
        if row.missing or row.evaluates in cells:
            continue
        cells[row.evaluates] = {}
        for fam in families:
            p = cell_path(out, row, fam)
            if not os.path.exists(p):
                continue
            with open(p) as f:
                cell = json.load(f)
            if cell["protocol"] != protocol:
                raise ValueError(f"{p} was evaluated under protocol {cell['protocol']!r}, not {protocol!r}: "
                                 "pass --protocol " + cell["protocol"] + " or use another --out folder")
            # a baseline's cell has no mode (None); cells that predate the field were all greedy
            got = cell.get("actions", "greedy")
            if got is not None and got != mode:
                raise ValueError(f"{p} was evaluated with {got} actions, not {mode}: "
                                 + ("pass --sample" if got == "sampled" else "leave out --sample")
                                 + " or use another --out folder")
            # cells that predate the field were all plain
            if cell.get("ablate", []) != list(ablate_lib.names(ablate_lib.parse(row.ablate))):
                raise ValueError(f"{p} was evaluated with ablation {cell.get('ablate', [])}, not that of row "
                                 f"{row.label!r}; remove the cell to evaluate it again")
            versions.add(cell["code"])
            cells[row.evaluates][fam] = cell
    counts: dict[str, int] = {}
    for ev in cells.values():
        for fam, cell in ev.items():
            n = len(next(iter(cell["seeds"].values()))["sr"])
            if counts.setdefault(fam, n) != n:
                raise ValueError(f"{fam}: cells of {n} and {counts[fam]} episodes in {out}; every row of one "
                                 "experiment folder is evaluated on the same --episodes")
    picks = episode_draws({f: counts[f] for f in families if f in counts}, draws)
    boot: dict[str, dict[str, dict[str, np.ndarray]]] = {}  # evaluates -> metric -> family|"mean" -> draws
    point: dict[str, dict[str, dict[str, float]]] = {}
    for ev, by_fam in cells.items():
        boot[ev], point[ev] = {}, {}
        if not by_fam:
            continue
        names = sorted(next(iter(by_fam.values()))["seeds"])
        sd = seed_draws(len(names), ev, draws)
        for k in ("ar", "el", "sr"):
            x = {f: np.asarray([c["seeds"][s][k] for s in sorted(c["seeds"])], np.float64) for f, c in by_fam.items()}
            boot[ev][k] = bootstrap_stats(x, picks, sd)
            if len(picks) < len(families):  # a family nobody evaluated yet: no Mean column
                boot[ev][k].pop("mean", None)
            point[ev][k] = {f: float(v.mean()) for f, v in x.items()}
            if "mean" in boot[ev][k]:
                point[ev][k]["mean"] = float(np.mean([point[ev][k][f] for f in families]))
    ref = "rspt" if "rspt" in boot and boot["rspt"] else None
    for row in rows:
        t = result["tables"].setdefault(row.table, {"title": table_title(row.table, families), "rows": {}})
        entry: dict = {"run": row.run, "baseline": row.baseline, "depth_noise": row.depth_noise,
                       "pose_noise": row.pose_noise, "missing": row.missing or None, "families": {}}
        if row.ablate:  # a diagnostic row; the paper's rows are plain
            entry["ablate"] = list(ablate_lib.names(ablate_lib.parse(row.ablate)))
        ev = row.evaluates
        by_fam = cells.get(ev, {})
        for fam in [*families, "mean"]:
            have = fam in boot.get(ev, {}).get("sr", {})
            s = None
            if have:
                c = by_fam[fam] if fam != "mean" else next(iter(by_fam.values()))
                s = {"seeds": len(c["seeds"]), "episodes": c["episodes"] if fam != "mean" else sum(counts.values())}
                for k in ("ar", "el", "sr"):
                    s[k] = point[ev][k][fam]
                    s[f"{k}_ci95"] = interval(boot[ev][k][fam])
                if ref and ev != ref and fam in boot[ref]["sr"]:
                    s["diff_to_rspt"] = {k: {"value": point[ref][k][fam] - point[ev][k][fam],
                                             "ci95": interval(boot[ref][k][fam] - boot[ev][k][fam])}
                                         for k in ("ar", "el", "sr")}
            if fam == "mean":
                entry["mean"] = s
            else:
                entry["families"][fam] = s
        t["rows"][row.label] = entry
    result["code"] = sorted(versions)
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "paper_tables.json"), "w") as f:
        json.dump(result, f, indent=1)
    with open(os.path.join(out, "paper_tables.md"), "w") as f:
        f.write(markdown(result))
    plot_tables(result, out)
    return result


def markdown(result: dict) -> str:
    """The tables as Markdown: cells ``AR/EL/SR [SR low-high]``; '–' where not evaluated; the
    paired difference of mean SR to RSPT with its interval. A family given by path heads its column
    by its name (``warehouse`` for ``scenes/families/cluttered/holdout/warehouse.toml``)."""
    fams = result["families"]
    lines = [(f"Protocol `{result['protocol']}`; {result['actions']} actions; training recipe "
              f"`{result.get('recipe', 'paper')}`; code {', '.join(result['code']) or '-'}. Cells: AR/EL/SR "
              "[95 % interval of SR]; Mean: the mean of the family means; RSPT − row: paired difference of "
              "mean SR over the same episodes [95 %]; seeds x episodes per family in the last column."), ""]
    for t in result["tables"].values():
        lines += [f"### {t['title']}", "",
                  "| Method | " + " | ".join(family_label(f) for f in fams) + " | Mean | RSPT − row | seeds x episodes |",
                  "| --- | " + " | ".join("---" for _ in fams) + " | --- | --- | --- |"]
        for label, e in t["rows"].items():
            if e["missing"]:
                lines.append(f"| {label} | " + " | ".join("–" for _ in fams) + f" | – | – | {e['missing']} |")
                continue
            cells = [_cell(e["families"][f]) for f in fams] + [_cell(e["mean"]), _diff(e["mean"])]
            any_ = next((e["families"][f] for f in fams if e["families"][f]), None)
            size = f"{any_['seeds']} x {any_['episodes']}" if any_ else "not evaluated yet"
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {size} |")
        lines.append("")
    return "\n".join(lines)


def _cell(s: dict | None) -> str:
    if s is None:
        return "–"
    return f"{s['ar']:.0f}/{s['el']:.0f}/{s['sr']:.2f} [{s['sr_ci95'][0]:.2f}-{s['sr_ci95'][1]:.2f}]"


def _diff(s: dict | None) -> str:
    if s is None or "diff_to_rspt" not in s:
        return "–"
    d = s["diff_to_rspt"]["sr"]
    return f"{d['value']:+.2f} [{d['ci95'][0]:+.2f}, {d['ci95'][1]:+.2f}]"


# ----------------------------------------------------------------------------- the SR figures
#: the paper's SR columns (its Tables 1-4: UrbanCity, UrbanRoad, Garage, Garage+, Garden, SnowForest,
#: Mean), by the families of these tables
PAPER_COLUMNS = (*scenes.UNSEEN_FAMILIES, "mean")
_RSPT_PAPER = (1.00, 1.00, 0.80, 0.73, 0.72, 0.80, 0.84)
#: the paper's SR of each row of :data:`ROWS`, by (table, row label): (the paper's name of the row, its SR
#: in the order of :data:`PAPER_COLUMNS`), transcribed by hand from the paper's Tables 1-4. The paper's
#: numbers come from its UE4 scenes, not from the families here: the figures set them beside ours,
#: they are no reference our intervals should cover. "RSPT (trained with the DiMP-like detector)" is no row of the paper: it stands beside the
#: paper's RSPT, whose video tracker is DiMP.
PAPER_SR: dict[tuple[str, str], tuple[str, tuple[float, ...]]] = {
    ("table1", "VT+Rule"): ("VT + Rule", (0.72, 0.75, 0.74, 0.67, 0.61, 0.43, 0.65)),
    ("table1", "VT+Planner"): ("VT + Planner", (0.84, 0.84, 0.70, 0.66, 0.74, 0.46, 0.71)),
    ("table1", "Seg+VT+RL"): ("Seg + VT + RL", (0.83, 0.91, 0.65, 0.63, 0.67, 0.59, 0.71)),
    ("table1", "AD-VAT"): ("AD-VAT", (0.88, 0.60, 0.20, 0.10, 0.16, 0.44, 0.39)),
    ("table1", "AD-VAT+"): ("AD-VAT+", (0.94, 0.80, 0.60, 0.40, 0.16, 0.44, 0.55)),
    ("table1", "TS"): ("TS", (0.94, 0.84, 0.89, 0.78, 0.02, 0.63, 0.68)),
    ("table1", "VT+RL"): ("VT + RL", (1.00, 0.94, 0.70, 0.56, 0.56, 0.38, 0.69)),
    ("table1", "RSPT"): ("RSPT (Ours)", _RSPT_PAPER),
    ("table1", "RSPT (trained with the DiMP-like detector)"): ("RSPT (Ours)", _RSPT_PAPER),
    ("table2", "VisT"): ("VisT", (0.66, 0.33, 0.48, 0.40, 0.34, 0.53, 0.45)),
    ("table2", "VisT+RS"): ("VisT + RS", (1.00, 1.00, 0.76, 0.69, 0.70, 0.60, 0.79)),
    ("table2", "VisT+PT"): ("VisT + PT", (1.00, 0.80, 0.78, 0.63, 0.68, 0.61, 0.75)),
    ("table2", "RSPT(KF)"): ("RSPT (KF)", (1.00, 1.00, 0.70, 0.71, 0.68, 0.65, 0.79)),
    ("table2", "RSPT"): ("RSPT (MDN-RNN)", _RSPT_PAPER),
    ("table3", "Object Mask"): ("Object Mask", (0.98, 0.94, 0.52, 0.64, 0.38, 0.01, 0.57)),
    ("table3", "Target Mask"): ("Target Mask", (1.00, 0.96, 0.84, 0.66, 0.98, 0.83, 0.87)),
    ("table3", "RSPT with GT"): ("RSPT with GT", (1.00, 1.00, 0.90, 0.84, 1.00, 1.00, 0.93)),
    ("table3", "RSPT (Ours)"): ("RSPT (Ours)", _RSPT_PAPER),
    ("table4", "RSPT (clean)"): ("Clean Input", _RSPT_PAPER),
    ("table4", "RSPT (depth noise)"): ("Depth", (1.00, 0.82, 0.73, 0.68, 0.69, 0.62, 0.75)),
    ("table4", "RSPT (pose noise)"): ("Pose", (1.00, 1.00, 0.77, 0.64, 0.70, 0.78, 0.81)),
    ("table4", "RSPT (depth + pose noise)"): ("Depth + Pose", (1.00, 0.81, 0.62, 0.66, 0.64, 0.57, 0.71)),
}


def paper_sr(table: str, label: str, column: str = "mean") -> tuple[str, float] | None:
    """``(the paper's row name, its SR in column)`` of row ``label`` of ``table`` (a family of
    :data:`PAPER_COLUMNS` or "mean"), or None: no such row in the paper (a diagnostic row) or no
    such column."""
    got = PAPER_SR.get((table, label))
    if got is None or family_label(column) not in PAPER_COLUMNS:
        return None
    return got[0], got[1][PAPER_COLUMNS.index(family_label(column))]


def figure_path(out: str, table: str | None = None) -> str:
    """The SR figure of ``table`` (``paper_tables_<table>_sr.png``), or of every table in one
    (``paper_tables_sr.png``)."""
    return os.path.join(out, f"paper_tables_{table}_sr.png" if table else "paper_tables_sr.png")


def _draw_table(ax, key: str, t: dict, result: dict) -> dict:
    """One table's panel: per row, our mean SR with its 95 % interval beside the paper's. Returns
    what it drew: ``{"rows": labels, "sr": ours or None, "paper": the paper's or None}``."""
    import textwrap

    labels, ours, lo, hi, paper, notes = [], [], [], [], [], []
    n_fam = len(result["families"])
    for label, e in t["rows"].items():
        m = e.get("mean")
        have = [f for f, s in e["families"].items() if s]
        size = e["families"][have[0]] if have else None
        tick = "\n".join(textwrap.wrap(label, 16))
        labels.append(tick + (f"\n{size['seeds']} x {size['episodes']}" if size else ""))
        ours.append(m["sr"] if m else None)
        lo.append(m["sr_ci95"][0] if m else None)
        hi.append(m["sr_ci95"][1] if m else None)
        p = paper_sr(key, label)
        paper.append(p[1] if p else None)
        notes.append("missing" if e.get("missing") else
                     "" if m else f"{len(have)}/{n_fam} families" if have else "not evaluated")
    x = np.arange(len(labels))
    w = 0.38
    got = [i for i, v in enumerate(ours) if v is not None]
    if got:
        ax.bar(x[got] - w / 2, [ours[i] for i in got], w, color="tab:blue", label="this repo: mean SR, 95 % interval",
               yerr=np.array([[ours[i] - lo[i] for i in got], [hi[i] - ours[i] for i in got]]), capsize=3,
               error_kw={"elinewidth": 1})
        for i in got:
            ax.text(x[i] - w / 2, hi[i] + 0.02, f"{ours[i]:.2f}", ha="center", va="bottom", fontsize=6.5)
    have_p = [i for i, v in enumerate(paper) if v is not None]
    if have_p:
        ax.bar(x[have_p] + w / 2, [paper[i] for i in have_p], w, color="0.72", edgecolor="0.45", hatch="//",
               label="paper (its UE4 scenes)")
        rows = list(t["rows"])
        for i in have_p:
            name = paper_sr(key, rows[i])[0]
            ax.text(x[i] + w / 2, paper[i] + 0.02, f"{paper[i]:.2f}", ha="center", va="bottom", fontsize=6.5,
                    color="0.3")
            # the paper's name of the row (the DiMP-trained RSPT stands beside the paper's RSPT)
            ax.text(x[i] + w / 2, paper[i] / 2, name, rotation=90, ha="center", va="center", fontsize=6,
                    color="0.2", bbox={"boxstyle": "square,pad=0.1", "fc": "0.85", "ec": "none"})
    for i, note in enumerate(notes):
        if note:
            ax.text(x[i] - w / 2, 0.02, note, rotation=90, ha="center", va="bottom", fontsize=6.5, color="tab:red")
        if paper[i] is None:
            ax.text(x[i] + w / 2, 0.02, "no paper row", rotation=90, ha="center", va="bottom", fontsize=6.5,
                    color="0.4")
    ax.set_xticks(x, labels, fontsize=6.5)
    ax.set_xlim(-0.6, len(labels) - 0.4)
    ax.set_ylim(0, 1.28)  # room for the legend above SR 1 and its label
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.set_ylabel(f"mean SR ({n_fam} families)", fontsize=8)
    ax.set_title(f"{t['title']} (protocol {result['protocol']}, {result['actions']} actions, "
                 f"training recipe {result.get('recipe', 'paper')})", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    if got or have_p:
        ax.legend(fontsize=7, loc="upper right", ncol=2, framealpha=0.8)
    return {"rows": list(t["rows"]), "sr": ours, "paper": paper}


def plot_tables(result: dict, out: str) -> dict[str, dict]:
    """The SR figures of the tables ``result`` (:func:`tables`' dict, as ``paper_tables.json``
    holds it; nothing is evaluated): one per table, :func:`figure_path` ``(out, table)``, and all
    of them in one, ``figure_path(out)``. Each row: our mean SR with its 95 % interval (seeds x
    episodes per family under its name; "not evaluated", "k/6 families" or "missing" where no
    mean exists) beside the paper's mean SR (:data:`PAPER_SR`; "no paper row" for rows the paper
    lacks). Returns table -> ``{"path", "rows", "sr", "paper"}``, what each figure shows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out, exist_ok=True)
    tabs = list(result["tables"].items())

    def width(t: dict) -> float:
        return max(6.0, 1.15 * len(t["rows"]) + 1.5)

    drawn: dict[str, dict] = {}
    for key, t in tabs:
        fig, ax = plt.subplots(figsize=(width(t), 3.6))
        drawn[key] = {"path": figure_path(out, key), **_draw_table(ax, key, t, result)}
        fig.tight_layout()
        fig.savefig(drawn[key]["path"], dpi=120)
        plt.close(fig)
    if tabs:
        fig, axes = plt.subplots(len(tabs), 1, figsize=(max(width(t) for _, t in tabs), 3.6 * len(tabs)),
                                 squeeze=False)
        for ax, (key, t) in zip(axes[:, 0], tabs):
            _draw_table(ax, key, t, result)
        fig.tight_layout()
        fig.savefig(figure_path(out), dpi=110)
        plt.close(fig)
    return drawn


# ----------------------------------------------------------------------------- the driver
@dataclasses.dataclass(frozen=True)
class Plan:
    """What one ``paper`` call does (the scale of the runs and of the evaluation)."""

    out: str
    seeds: int = 3
    episodes: int = 50
    families: tuple[str, ...] = ()
    num_envs: int = 2048
    total_env_steps: int = 24_000_000
    train_extra: tuple[str, ...] = ()
    episode_length: int | None = None
    budget_s: float = 540.0
    jobs: int = 6
    tables: tuple[str, ...] = tuple(TABLES)
    protocol: str = PROTOCOL
    train: bool = True
    sample: bool = False
    recipe: str = "paper"

    @property
    def spec(self) -> E.EvalSpec:
        """The evaluation of every cell (the rows set the noise switches)."""
        return E.EvalSpec(protocol=self.protocol, episodes=self.episodes, episode_length=self.episode_length)

    def rows(self) -> list[Row]:
        return [r for r in ALL_ROWS if r.table in self.tables]

    def runs(self) -> list[str]:
        """The trained runs of the rows, each after the run it starts from (``RUN_NEEDS``: also one
        that no row evaluates, as TS's teacher)."""
        out: list[str] = []

        def add(run: str) -> None:
            if run in RUN_NEEDS:
                add(RUN_NEEDS[run])
            out.append(run)

        for r in self.rows():
            if r.run and not r.missing:
                add(r.run)
        return list(dict.fromkeys(out))


Runner = Callable[[list, float], int]


def _run_process(cmd: list, timeout_s: float) -> int:
    """Runs ``cmd``; at ``timeout_s`` sends SIGINT (train.py saves and exits), then SIGKILL 120 s
    later. Returns the exit code (130 = interrupted by us)."""
    p = subprocess.Popen(cmd)
    try:
        return p.wait(timeout=max(timeout_s, 1.0))
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        return 130


def run_flags(run: str, recipe: str = "paper", out: str = ".") -> list[str]:
    """train.py flags of one of :data:`RUNS` under a training recipe (``rspt_jax.evaluate.recipes``):
    the recipe's first, so that the run's own (AD-VAT's empty room) come after them and win; a run
    that starts from another (``{advat}``) gets that run's folder under ``out``. What the driver
    trains, and what a GPU script passes to train.py for one row::

        python -c "from rspt_jax.evaluate.experiments import run_flags; print(*run_flags('vist', 'mixed'))"
    """
    own = [f.format(**{r: run_dir(out, r) for r in RUNS}) if "{" in f else f for f in RUNS[run]]
    return list(recipes.get(recipe).flags) + own


def train_command(plan: Plan, run: str, state: str) -> list:
    """The train.py command line that starts or continues ``run`` (train.py's command from the
    package, ``python -m rspt_jax.runs.train_cli``, so an installed wheel drives it too)."""
    base = [sys.executable, "-m", "rspt_jax.runs.train_cli"]
    common = ["--no-progress", "--log-every", "10"]
    if state == "partial":
        return base + ["--resume", run_dir(plan.out, run)] + common
    return base + run_flags(run, plan.recipe, plan.out) + ["--num-seeds", str(plan.seeds), "--num-envs", str(plan.num_envs),
                                     "--total-env-steps", str(plan.total_env_steps), "--name", run,
                                     "--runs-dir", os.path.join(plan.out, "runs")] + list(plan.train_extra) + common


def cell_command(plan: Plan, row: Row, family: str) -> list:
    cmd = [sys.executable, "-m", "rspt_jax.evaluate.experiments", "cell", "--out", plan.out, "--row", row.key,
           "--family", family, *(["--families", *plan.families] if plan.families else []),
           "--episodes", str(plan.episodes), "--protocol", plan.protocol]
    return (cmd + (["--episode-length", str(plan.episode_length)] if plan.episode_length else [])
            + (["--sample"] if plan.sample else []))


RECIPE_FILE = "recipe.json"


def recorded_recipe(out: str) -> str | None:
    """The training recipe an experiment folder holds: ``OUT/recipe.json``'s, else "paper" where it
    has runs (folders from before the record), else None (nothing trained yet)."""
    path = os.path.join(out, RECIPE_FILE)
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)["recipe"]
    return "paper" if os.path.isdir(os.path.join(out, "runs")) else None


def claim_recipe(plan: Plan) -> None:
    """Checks the plan's recipe against its runs and its folder (ValueError that says what to do)
    and records it in ``OUT/recipe.json`` (with its flags)."""
    recipe = recipes.get(plan.recipe)
    recipes.check_runs(recipe, plan.runs())
    held = recorded_recipe(plan.out)
    if held is not None and held != recipe.name:
        raise ValueError(f"{plan.out} holds runs of the {held!r} recipe, not {recipe.name!r}: pass --recipe {held} "
                         "or use another --out folder")
    record_recipe(plan.out, recipe.name)


def record_recipe(out: str, name: str) -> None:
    """Writes ``OUT/recipe.json`` for recipe ``name`` (with its flags) where it is not yet written."""
    recipe = recipes.get(name)
    path = os.path.join(out, RECIPE_FILE)
    if not os.path.exists(path):
        os.makedirs(out, exist_ok=True)
        with open(path, "w") as f:
            json.dump({"recipe": recipe.name, "description": recipe.description, "flags": list(recipe.flags)}, f,
                      indent=1)


def drive(plan: Plan, run_cmd: Runner = _run_process, run_cells: Callable | None = None,
          clock: Callable[[], float] = time.monotonic, log=print) -> dict:
    """One ``paper`` call: train, then evaluate the cells whose runs are done, then the tables.
    Returns ``{"trained": [...], "cells": [...], "left": [...]}``. ValueError (before anything runs)
    for a recipe the folder or the runs refuse (:func:`claim_recipe`)."""
    import shutil

    claim_recipe(plan)
    t0 = clock()

    def left() -> float:
        return plan.budget_s - (clock() - t0)

    report: dict = {"trained": [], "cells": [], "left": []}
    for run in plan.runs():
        state = run_state(plan.out, run)
        if state == "done":
            continue
        need = RUN_NEEDS.get(run)
        if need is not None and run_state(plan.out, need) != "done":
            report["left"].append(f"train {run} (after {need})")
            continue
        if not plan.train:
            report["left"].append(f"train {run} ({state}; --no-train)")
            continue
        if left() < 60:
            report["left"].append(f"train {run}")
            continue
        if state == "fresh":  # interrupted before its first checkpoint: nothing to keep
            shutil.rmtree(run_dir(plan.out, run))
        log(f"[experiments] train {run} ({state}), {left():.0f} s left")
        rc = run_cmd(train_command(plan, run, "partial" if state == "partial" else "new"), left())
        report["trained"].append((run, rc))
        if run_state(plan.out, run) != "done":
            report["left"].append(f"train {run}")
    todo, seen = [], set()
    for r in plan.rows():
        for f in plan.families:
            if r.missing or (r.evaluates, f) in seen or os.path.exists(cell_path(plan.out, r, f)):
                continue
            seen.add((r.evaluates, f))
            if r.baseline or run_state(plan.out, r.run) == "done":
                todo.append((r, f))
            else:
                report["left"].append(f"cell {r.evaluates}/{f}")
    if todo and left() >= 60:
        log(f"[experiments] {len(todo)} cells, {plan.jobs} at a time, {left():.0f} s left")
        (run_cells or _run_cells)(plan, todo, left(), run_cmd)
    for r, f in todo:
        (report["cells"] if os.path.exists(cell_path(plan.out, r, f)) else report["left"]).append(f"{r.evaluates}/{f}")
    tables(plan.out, plan.families, plan.rows(), plan.protocol, sample=plan.sample)
    return report


def _run_cells(plan: Plan, todo: list, budget_s: float, run_cmd: Runner) -> None:
    """The cells as parallel processes, ``plan.jobs`` at a time, until ``budget_s``."""
    t0 = time.monotonic()
    pending = list(todo)
    active: list = []
    while pending or active:
        while pending and len(active) < plan.jobs and time.monotonic() - t0 < budget_s - 30:
            r, f = pending.pop(0)
            env = dict(os.environ, XLA_PYTHON_CLIENT_PREALLOCATE="false")
            active.append(subprocess.Popen(cell_command(plan, r, f), env=env))
        if time.monotonic() - t0 >= budget_s - 30:  # no new cell starts in the last 30 s
            pending = []
        for p in list(active):
            if p.poll() is not None:
                active.remove(p)
            elif time.monotonic() - t0 > budget_s:
                p.kill()
                p.wait()
                active.remove(p)
        time.sleep(0.5)


def status(out: str, families: Sequence[str]) -> list[str]:
    """One line per run and per row: what is done and what is left."""
    lines = [f"run {run}: {run_state(out, run)}" for run in RUNS]
    for r in ALL_ROWS:
        if r.missing:
            lines.append(f"{r.table} {r.label}: missing ({r.missing})")
            continue
        n = sum(os.path.exists(cell_path(out, r, f)) for f in families)
        lines.append(f"{r.table} {r.label}: {n}/{len(families)} cells")
    return lines


def table_rows(out: str, families: Sequence[str]) -> list[Row]:
    """The rows the ``tables`` subcommand writes: the paper's, and each diagnostic table of which a
    row of its own (not shared with the paper's) has a cell under ``out``."""
    own = {r.evaluates for r in ROWS}
    diag = {r.table for r in DIAG_ROWS
            if r.evaluates not in own and any(os.path.exists(cell_path(out, r, f)) for f in families)}
    return list(ROWS) + [r for r in DIAG_ROWS if r.table in diag]


def _row_by_key(key: str) -> Row:
    for r in ALL_ROWS:
        if r.key == key:
            return r
    print(f"experiments: error: unknown row {key!r}; rows: {', '.join(r.key for r in ALL_ROWS)}", file=sys.stderr)
    raise SystemExit(2)


def _unseen_families() -> tuple[str, ...]:
    return tuple(scenes.UNSEEN_FAMILIES)


@dataclasses.dataclass(frozen=True, kw_only=True)
class CommonArgs:
    """Options every subcommand takes.

    Attributes:
      out: experiment folder (runs/, cells/, paper_tables.*).
      families: families of the tables (default: the six unseen).
      episodes: episodes per family and seed.
      episode_length: override the episode length (tests).
      protocol: evaluation protocol (rspt_jax.evaluate.protocols); one per --out folder.
      sample: the trained policies' actions drawn from the policy instead of the greedy argmax;
        one mode per --out folder.
    """

    out: Annotated[str, tyro.conf.arg(metavar="DIR")]
    families: tuple[str, ...] = dataclasses.field(default_factory=_unseen_families)
    episodes: int = Plan.episodes
    episode_length: Annotated[int | None, tyro.conf.arg(metavar="STEPS")] = Plan.episode_length
    protocol: str = PROTOCOL
    sample: bool = False


@dataclasses.dataclass(frozen=True, kw_only=True)
class PaperArgs(CommonArgs):
    """Train and evaluate what the budget allows, then write the tables.

    Attributes:
      seeds: training seeds per trained row.
      num_envs: envs per seed.
      total_env_steps: env steps per seed.
      budget: seconds this call may take.
      jobs: evaluation processes at a time.
      tables: the tables to fill (table1 ... table4; diag_ablate, RSPT with one input ablated at
        evaluation, only when named).
      train_extra: further train.py flags for every run (last on the line: everything after it).
      train: train the runs that are not done (--no-train: evaluate only what is trained, e.g. on
        a CPU with the runs a GPU trained copied into OUT/runs/).
      recipe: the training recipe every run shares (rspt_jax.evaluate.recipes: paper, hide, mixed);
        one per --out folder.
    """

    seeds: int = Plan.seeds  # the defaults are Plan's (one place)
    num_envs: int = Plan.num_envs
    total_env_steps: int = Plan.total_env_steps
    budget: float = Plan.budget_s
    jobs: int = Plan.jobs
    tables: tuple[str, ...] = Plan.tables
    train_extra: Annotated[tuple[str, ...], tyro.conf.arg(metavar="FLAG ...")] = ()
    train: bool = Plan.train
    recipe: str = Plan.recipe


@dataclasses.dataclass(frozen=True, kw_only=True)
class StatusArgs(CommonArgs):
    """What is done and what is left."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class TablesArgs(CommonArgs):
    """Write the tables from the cells."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class CellArgs(CommonArgs):
    """Evaluate one (row, family) cell (the paper command runs these).

    Attributes:
      row: row key (see `status`).
      family: the family of the cell.
    """

    row: str
    family: str


#: the command line: one subcommand each
Command = Union[Annotated[PaperArgs, tyro.conf.subcommand("paper")],
                Annotated[StatusArgs, tyro.conf.subcommand("status")],
                Annotated[TablesArgs, tyro.conf.subcommand("tables")],
                Annotated[CellArgs, tyro.conf.subcommand("cell")]]


PROG = "python -m rspt_jax.evaluate.experiments"


def parse_args(argv: Sequence[str] | None = None):
    """The command line as a :data:`Command` (:class:`PaperArgs`, :class:`StatusArgs`, :class:`TablesArgs`, :class:`CellArgs`);
    UsageError (one line) for a bad one. ``--train-extra`` takes the rest of the line as it is."""
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--train-extra" in argv:
        i = argv.index("--train-extra")
        argv, extra = argv[:i], argv[i + 1:]
    ns = parse(Command, argv, PROG, __doc__.split("\n\n")[0])
    if extra:
        if not hasattr(ns, "train_extra"):
            raise UsageError("--train-extra belongs to the paper subcommand")
        ns = dataclasses.replace(ns, train_extra=tuple(extra))
    check_choices("--protocol", ns.protocol, sorted(protocols.PROTOCOLS))
    check_choices("--tables", getattr(ns, "tables", ()), ALL_TABLES)
    if hasattr(ns, "recipe"):
        check_choices("--recipe", ns.recipe, list(recipes.RECIPES))
    return ns


def main(argv: Sequence[str] | None = None) -> int:
    try:
        ns = parse_args(argv)
    except UsageError as e:
        print(f"experiments: error: {e}", file=sys.stderr)
        return 2
    cmd = type(ns).__name__.removesuffix("Args").lower()
    if ns.episodes < 1:
        print("experiments: error: --episodes must be >= 1", file=sys.stderr)
        return 2
    if cmd == "cell":
        enable_compilation_cache()
        spec = E.EvalSpec(protocol=ns.protocol, episodes=ns.episodes, episode_length=ns.episode_length)
        evaluate_cell(ns.out, _row_by_key(ns.row), ns.family, spec, ns.sample, ns.families)
        return 0
    if cmd == "status":
        print("\n".join(status(ns.out, ns.families)))
        return 0
    if cmd == "tables":
        print(markdown(tables(ns.out, ns.families, table_rows(ns.out, ns.families), protocol=ns.protocol,
                              sample=ns.sample)))
        return 0
    if ns.seeds < 1 or ns.num_envs < 1 or ns.total_env_steps < 1 or ns.jobs < 1 or ns.budget <= 0:
        print("experiments: error: --seeds, --num-envs, --total-env-steps, --jobs and --budget must be positive",
              file=sys.stderr)
        return 2
    plan = Plan(out=ns.out, seeds=ns.seeds, episodes=ns.episodes, families=tuple(ns.families), num_envs=ns.num_envs,
                total_env_steps=ns.total_env_steps, train_extra=tuple(ns.train_extra),
                episode_length=ns.episode_length, budget_s=ns.budget, jobs=ns.jobs, tables=tuple(ns.tables),
                protocol=ns.protocol, train=ns.train, sample=ns.sample, recipe=ns.recipe)
    try:
        report = drive(plan)
    except ValueError as e:  # a recipe the folder or the runs refuse (nothing ran), cells of another protocol
        print(f"experiments: error: {e}", file=sys.stderr)
        return 2
    print(f"[experiments] trained {report['trained']}; {len(report['cells'])} cells written; "
          f"{len(report['left'])} steps left" + (" (call again to go on)" if report["left"] else " (all done)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
