"""The benchmark's plot: SPS against num_envs, one line per stage configuration."""

from __future__ import annotations

from typing import Sequence

from rspt_jax.bench.bench_stages import PREDICTOR_STAGE, SAMPLES_UNIT


# ============================================================================= plot
def _row_x(row: dict):
    x = row.get("num_envs")
    return x if x else row.get("batch")


def _row_group(row: dict) -> tuple:
    if row.get("stage") == PREDICTOR_STAGE:
        return (PREDICTOR_STAGE, row.get("kind"), row.get("mode"))
    return (row.get("stage"), row.get("depth"), row.get("max_geom_pairs"), row.get("substeps"), row.get("caster"))


def _group_label(group: tuple, rows: list[dict]) -> str:
    if group[0] == PREDICTOR_STAGE:
        return f"predictor {group[1]} {group[2]}" + (" (x = batch)" if group[2] == "update" else "")
    stage, depth, pairs, sub, caster = group
    same = [r for r in rows if r.get("stage") == stage]
    label = stage + (f" {depth}x{depth}" if depth else "")
    if len({r.get("max_geom_pairs") for r in same}) > 1:
        label += f" pairs {pairs}"
    if len({r.get("substeps") for r in same}) > 1:
        label += f" sub {sub}"
    if len({r.get("caster") for r in same}) > 1:
        label += f" {caster}"
    return label


def plot_rows(rows: Sequence[dict], path: str, title: str = "") -> str:
    """Draws SPS against num_envs (log-log) to a PNG at ``path`` (matplotlib, Agg): one line
    per stage, depth and physics setting (predictor rows, in samples/s, in a panel of their
    own), each row's ``floor_sps`` dashed in the line's colour where present. Rows without a
    measured SPS (errors) are skipped; ValueError if none is left."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    good = [r for r in rows if r.get("sps_median") and _row_x(r)]
    if not good:
        raise ValueError("no rows with a measured SPS to plot")
    panels = [(u, [r for r in good if (r.get("unit") == SAMPLES_UNIT) == (u == SAMPLES_UNIT)])
              for u in ("env steps/s", SAMPLES_UNIT)]
    panels = [(u, rs) for u, rs in panels if rs]
    fig = Figure(figsize=(7.5 * len(panels), 5.5))
    FigureCanvasAgg(fig)
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (unit, rs) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        groups: dict[tuple, list[dict]] = {}
        for r in rs:
            groups.setdefault(_row_group(r), []).append(r)
        any_floor = False
        for j, (g, grs) in enumerate(groups.items()):
            grs = sorted(grs, key=_row_x)
            c = colours[j % len(colours)]
            ax.plot([_row_x(r) for r in grs], [r["sps_median"] for r in grs], "-o", color=c,
                    label=_group_label(g, rs))
            fl = [(_row_x(r), r["floor_sps"]) for r in grs if r.get("floor_sps")]
            if fl:
                any_floor = True
                ax.plot([x for x, _ in fl], [y for _, y in fl], "--x", color=c, alpha=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("num_envs" if unit != SAMPLES_UNIT else "batch (samples per call)")
        ax.set_ylabel(unit)
        ax.grid(True, which="both", alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if any_floor:
            handles.append(Line2D([], [], color="grey", ls="--", marker="x"))
            labels.append("floor (same colour)")
        ax.legend(handles, labels, fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _plot_title(header: dict) -> str:
    dev, plat = header.get("device", ""), header.get("platform", "")
    dev = f"{dev} ({plat})" if plat and plat != dev else dev
    return " ".join(str(x) for x in (dev, header.get("date", "")) if x)


