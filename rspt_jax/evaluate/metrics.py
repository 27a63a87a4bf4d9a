"""Evaluation metrics of the paper: Accumulated Reward, Episode Length, Success Rate.

Per episode (paper, section "Evaluation Metric"):

* **AR** -- the sum of the tracker reward r0 over the steps of the episode;
* **EL** -- the number of steps until termination (lost target or truncation), at most
  ``max_length`` = 500; the step on which the episode terminates counts, and so does its
  reward;
* **success** -- ``EL >= max_length``: the episode ran to the truncation limit, i.e. the
  target was never lost. (An episode whose loss falls exactly on step 500 also counts as a
  success: at that point its length is indistinguishable from a truncated one, as in the
  paper's definition "its length reaches the maximum of 500 steps".)

Per scene family, ``summarize`` gives the means (and standard deviations) over episodes;
SR is the mean of the success flags. The paper's "Mean" column is the unweighted mean of
the family means (``mean_over_families``). Tables map ``method -> family -> Summary`` and
render to Markdown, CSV and JSON in plain Python; a cell reads "AR/EL/SR", e.g.
"263/428/0.72", as in the paper's Table 1.

Three ways in:

* ``stats_from_rewards(rewards, valid)`` -- padded per-episode records, shape (E, T);
* ``stats_from_steps(rewards, done)`` -- per-step arrays of a batched rollout, shape
  (T, N), each env running one episode (steps after its first ``done`` are ignored);
* ``EpisodeAccumulator`` -- the same as ``stats_from_steps`` but folded step by step inside
  ``lax.scan`` (``accumulator_init`` / ``accumulator_update`` / ``accumulator_stats``), so
  the rollout never has to keep its (T, N) rewards.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

MAX_EPISODE_LENGTH = 500
MEAN_COLUMN = "Mean"


@struct.dataclass
class EpisodeStats:
    """Per-episode results of a batch of E episodes (any leading shape works the same).

    Attributes:
        reward: (E,) float32, accumulated tracker reward r0 (AR), unitless.
        length: (E,) int32, steps until termination (EL), in control steps.
        success: (E,) bool, True when ``length >= max_length`` (target never lost).
    """

    reward: jax.Array
    length: jax.Array
    success: jax.Array


@struct.dataclass
class EpisodeAccumulator:
    """Running per-env episode statistics, carried through ``lax.scan``.

    Each env records its first episode only: steps after the env's first ``done`` are
    ignored (the env auto-resets, but its next episode is not evaluated).

    Attributes:
        reward: (N,) float32, sum of r0 over the recorded steps so far.
        length: (N,) int32, number of recorded steps so far.
        finished: (N,) bool, True once the env's first episode has terminated.
    """

    reward: jax.Array
    length: jax.Array
    finished: jax.Array


def stats_from_rewards(
    rewards: jax.Array, valid: jax.Array, max_length: int = MAX_EPISODE_LENGTH
) -> EpisodeStats:
    """Episode statistics from padded records.

    Args:
        rewards: (E, T) float, per-step tracker reward r0 of each episode.
        valid: (E, T) bool or {0, 1}, True for the steps that belong to the episode (a
            prefix of each row; padding after termination is False).
        max_length: episode length that counts as success (500 in the paper).

    Returns:
        ``EpisodeStats`` with shape (E,) fields.
    """
    valid = jnp.asarray(valid).astype(bool)
    rewards = jnp.asarray(rewards, jnp.float32)
    reward = jnp.sum(jnp.where(valid, rewards, 0.0), axis=-1)
    length = jnp.sum(valid, axis=-1).astype(jnp.int32)
    return EpisodeStats(reward=reward, length=length, success=length >= max_length)


def stats_from_steps(
    rewards: jax.Array, done: jax.Array, max_length: int = MAX_EPISODE_LENGTH
) -> EpisodeStats:
    """Episode statistics from the per-step arrays of a batched rollout.

    Each env is taken to run one episode starting at step 0; the episode ends at the env's
    first ``done`` (that step included) or at the end of the rollout if it never ends.

    Args:
        rewards: (T, N) float, tracker reward r0 at each step of each env.
        done: (T, N) bool, True on the step an episode terminates (lost or truncated).
        max_length: episode length that counts as success.

    Returns:
        ``EpisodeStats`` with shape (N,) fields.
    """
    done = jnp.asarray(done).astype(jnp.int32)
    dones_before = jnp.cumsum(done, axis=0) - done
    valid = dones_before == 0
    return stats_from_rewards(jnp.swapaxes(rewards, 0, 1), jnp.swapaxes(valid, 0, 1), max_length)


def accumulator_init(num_envs: int) -> EpisodeAccumulator:
    """An empty accumulator for ``num_envs`` environments."""
    return EpisodeAccumulator(
        reward=jnp.zeros((num_envs,), jnp.float32),
        length=jnp.zeros((num_envs,), jnp.int32),
        finished=jnp.zeros((num_envs,), bool),
    )


def accumulator_update(acc: EpisodeAccumulator, reward: jax.Array, done: jax.Array) -> EpisodeAccumulator:
    """Record one step of every env (jittable, for the body of ``lax.scan``).

    Args:
        acc: the running statistics.
        reward: (N,) float, tracker reward r0 of this step.
        done: (N,) bool, True where this step terminated the episode.

    Returns:
        The updated accumulator; envs already finished are left unchanged.
    """
    active = ~acc.finished
    return EpisodeAccumulator(
        reward=acc.reward + jnp.where(active, jnp.asarray(reward, jnp.float32), 0.0),
        length=acc.length + active.astype(jnp.int32),
        finished=acc.finished | (active & jnp.asarray(done).astype(bool)),
    )


def accumulator_stats(acc: EpisodeAccumulator, max_length: int = MAX_EPISODE_LENGTH) -> EpisodeStats:
    """Episode statistics of the recorded episodes (unfinished ones count as they stand)."""
    return EpisodeStats(reward=acc.reward, length=acc.length, success=acc.length >= max_length)


@dataclasses.dataclass(frozen=True)
class Summary:
    """Aggregate of a set of episodes (one table cell), plain Python floats.

    Attributes:
        ar: mean accumulated reward.
        ar_std: standard deviation of the accumulated reward (population, ddof=0).
        el: mean episode length, steps.
        el_std: standard deviation of the episode length, steps.
        sr: success rate in [0, 1].
        sr_std: standard deviation of the success flag.
        num_episodes: number of episodes aggregated.
    """

    ar: float
    ar_std: float
    el: float
    el_std: float
    sr: float
    sr_std: float
    num_episodes: int

    def as_dict(self) -> dict:
        """Plain ``dict`` of the fields."""
        return dataclasses.asdict(self)


def summarize(stats: EpisodeStats) -> Summary:
    """Means and standard deviations over the episodes of ``stats`` (host side)."""
    reward = np.asarray(stats.reward, np.float64).reshape(-1)
    length = np.asarray(stats.length, np.float64).reshape(-1)
    success = np.asarray(stats.success, np.float64).reshape(-1)
    if reward.size == 0:
        raise ValueError("summarize needs at least one episode")
    return Summary(
        ar=float(reward.mean()),
        ar_std=float(reward.std()),
        el=float(length.mean()),
        el_std=float(length.std()),
        sr=float(success.mean()),
        sr_std=float(success.std()),
        num_episodes=int(reward.size),
    )


def mean_over_families(summaries: Sequence[Summary]) -> Summary:
    """The paper's "Mean" column: unweighted mean of the family means.

    Standard deviations are the root mean of the family variances (the typical
    within-family spread); ``num_episodes`` is the total.
    """
    if not summaries:
        raise ValueError("mean_over_families needs at least one family")

    def mean(name: str) -> float:
        return float(np.mean([getattr(s, name) for s in summaries]))

    def rms(name: str) -> float:
        return float(math.sqrt(np.mean([getattr(s, name) ** 2 for s in summaries])))

    return Summary(
        ar=mean("ar"),
        ar_std=rms("ar_std"),
        el=mean("el"),
        el_std=rms("el_std"),
        sr=mean("sr"),
        sr_std=rms("sr_std"),
        num_episodes=int(sum(s.num_episodes for s in summaries)),
    )


Table = Mapping[str, Mapping[str, Summary]]
"""Results table: ``method -> family -> Summary`` (insertion order is display order)."""


def table_from_stats(stats: Mapping[str, Mapping[str, EpisodeStats]]) -> dict[str, dict[str, Summary]]:
    """``summarize`` every (method, family) entry of ``method -> family -> EpisodeStats``."""
    return {m: {f: summarize(s) for f, s in fams.items()} for m, fams in stats.items()}


def format_cell(summary: Summary | None, with_std: bool = False) -> str:
    """Paper-style cell "AR/EL/SR", e.g. "263/428/0.72"; "-" for a missing cell.

    With ``with_std`` each number carries its standard deviation: "263±12/428±30/0.72±0.45".
    """
    if summary is None:
        return "-"
    if with_std:
        return (
            f"{summary.ar:.0f}±{summary.ar_std:.0f}/{summary.el:.0f}±{summary.el_std:.0f}/"
            f"{summary.sr:.2f}±{summary.sr_std:.2f}"
        )
    return f"{summary.ar:.0f}/{summary.el:.0f}/{summary.sr:.2f}"


def table_families(table: Table) -> list[str]:
    """Family names in first-seen order over the methods of ``table``."""
    families: list[str] = []
    for fams in table.values():
        for f in fams:
            if f not in families and f != MEAN_COLUMN:
                families.append(f)
    return families


def _columns(table: Table, families: Sequence[str] | None) -> list[str]:
    return list(families) if families is not None else table_families(table)


def _row(fams: Mapping[str, Summary], families: Sequence[str], with_mean: bool) -> list[Summary | None]:
    cells = [fams.get(f) for f in families]
    if with_mean:
        present = [c for c in cells if c is not None]
        cells.append(mean_over_families(present) if len(present) == len(cells) and present else None)
    return cells


def to_markdown(
    table: Table, families: Sequence[str] | None = None, with_mean: bool = True, with_std: bool = False
) -> str:
    """Markdown table: one row per method, one column per family, plus "Mean".

    Args:
        table: ``method -> family -> Summary``.
        families: column order; default all families in first-seen order.
        with_mean: add the "Mean" column (left "-" for a method missing a family).
        with_std: cells with standard deviations (see ``format_cell``).
    """
    cols = _columns(table, families)
    header = ["Method", *cols] + ([MEAN_COLUMN] if with_mean else [])
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    for method, fams in table.items():
        cells = [format_cell(c, with_std) for c in _row(fams, cols, with_mean)]
        lines.append("| " + " | ".join([method, *cells]) + " |")
    return "\n".join(lines) + "\n"


def to_csv(
    table: Table, families: Sequence[str] | None = None, with_mean: bool = True, long: bool = False
) -> str:
    """CSV text of the table.

    Wide (default): header ``method,<families...>,Mean``, cells "AR/EL/SR" as in
    ``format_cell``. Long (``long=True``): one numeric row per (method, family), columns
    ``method,family`` and the ``Summary`` fields; the "Mean" column appears as family "Mean".
    """
    cols = _columns(table, families)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    names = [*cols] + ([MEAN_COLUMN] if with_mean else [])
    if long:
        fields = [f.name for f in dataclasses.fields(Summary)]
        writer.writerow(["method", "family", *fields])
        for method, fams in table.items():
            for name, cell in zip(names, _row(fams, cols, with_mean)):
                if cell is not None:
                    writer.writerow([method, name, *(getattr(cell, f) for f in fields)])
    else:
        writer.writerow(["method", *names])
        for method, fams in table.items():
            writer.writerow([method, *(format_cell(c) for c in _row(fams, cols, with_mean))])
    return buf.getvalue()


def to_json(table: Table, families: Sequence[str] | None = None, with_mean: bool = True, indent: int = 2) -> str:
    """JSON text: ``{"families": [...], "methods": {method: {family: {fields..., "cell": str}}}}``.

    Missing cells are omitted; "Mean" is included (when complete) under the name "Mean".
    """
    cols = _columns(table, families)
    names = [*cols] + ([MEAN_COLUMN] if with_mean else [])
    methods = {}
    for method, fams in table.items():
        methods[method] = {
            name: {**cell.as_dict(), "cell": format_cell(cell)}
            for name, cell in zip(names, _row(fams, cols, with_mean))
            if cell is not None
        }
    return json.dumps({"families": cols, "methods": methods}, indent=indent, ensure_ascii=False)


_FLOAT_FIELDS = ("ar", "ar_std", "el", "el_std", "sr", "sr_std")


def from_json(text: str) -> dict[str, dict[str, Summary]]:
    """The table of a :func:`to_json` text (its "Mean" cells dropped: they follow from the rest).

    Raises:
        ValueError: the text is not such a table.
    """
    try:
        d = json.loads(text)
        order = {f: i for i, f in enumerate(d.get("families", []))}
        table = {}
        for m, fams in d["methods"].items():
            names = sorted((f for f in fams if f != MEAN_COLUMN), key=lambda f: order.get(f, len(order)))
            table[str(m)] = {str(f): Summary(**{k: float(fams[f][k]) for k in _FLOAT_FIELDS},
                                             num_episodes=int(fams[f]["num_episodes"])) for f in names}
        return table
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError, ValueError) as e:
        raise ValueError(f"not an eval table ({type(e).__name__}: {e})") from None


def merge_tables(tables: Sequence[Table]) -> dict[str, dict[str, Summary]]:
    """One table from several (e.g. one per family, run as parallel processes); methods and
    families keep their first-seen order.

    Raises:
        ValueError: two tables hold the same (method, family) cell.
    """
    out: dict[str, dict[str, Summary]] = {}
    for t in tables:
        for m, fams in t.items():
            row = out.setdefault(m, {})
            for f, cell in fams.items():
                if f in row:
                    raise ValueError(f"two tables hold the cell ({m}, {f})")
                row[f] = cell
    return out
