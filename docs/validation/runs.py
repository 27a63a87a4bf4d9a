"""Every policy the validation screen evaluated, in one list: `variants.py` groups it by recipe,
`docs/maps/ends_vs_validation.py` sets each trained run's training end beside its validation SR.

A new screen run is one line here (after `bash docs/validation/evaluate_runs.sh NAME`).
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Evaluated:
    """One policy's validation evaluations (docs/validation/README.md)."""

    row: str  #: its row name in the episodes files
    seen: str  #: folder under docs/validation with its map-seen episodes
    zeros: str | None  #: folder with its map-zeros episodes (`--ablate map:zero`), None if not run
    run: str | None  #: its training run's folder, from the repository root (None: nothing trained)
    variant: str | None  #: the recipe it is a seed of in variants.py (None: in no recipe's row)
    #: folder with its episodes under the map of no information (`--ablate map:unknown`), None if not run
    unknown: str | None = None

    @property
    def zeros_row(self) -> str | None:
        return f"{self.row} (ablate map:zero)" if self.zeros else None

    @property
    def unknown_row(self) -> str | None:
        return f"{self.row} (ablate map:unknown)" if self.unknown else None


def screen(name: str, variant: str, seeds=(0, 1, 2)) -> list[Evaluated]:
    """The seeds of a map-screen recipe, evaluated by evaluate_runs.sh into screen/NAME_sS/{seen,blank,unknown}."""
    return [Evaluated(f"{name}_s{s}", f"screen/{name}_s{s}/seen", f"screen/{name}_s{s}/blank",
                      f"docs/maps/runs/{name}_s{s}", variant, f"screen/{name}_s{s}/unknown") for s in seeds]


HEAD = "HEAD (default config)"
RULE = "VT+Rule"
#: the recipes, in the order variants.md lists them
VARIANTS = (HEAD, "map dropout 0.5", "flexible_room_mid", "the paper's map (target in it)",
            "drop rule (1 seed)", "DiMP-like detector (1 seed)", "older policy (1 run)", RULE)

EVALUATED = [
    Evaluated("rspt/seed0", "seen", "blank", "docs/results/runs/rspt/seed0", HEAD, "unknown"),
    Evaluated("rspt/seed1", "seen_head_seeds", "blank_head_seeds", "docs/results/runs/rspt/seed1", HEAD,
              "unknown_head_seeds"),
    Evaluated("rspt/seed2", "seen_head_seeds", "blank_head_seeds", "docs/results/runs/rspt/seed2", HEAD,
              "unknown_head_seeds"),
    Evaluated("rspt_drop_s0", "seen", "blank", "docs/maps/runs/rspt_drop_s0", "drop rule (1 seed)", "unknown"),
    Evaluated("rspt_dimp_s0", "seen", "blank", "docs/maps/runs/rspt_dimp_s0", "DiMP-like detector (1 seed)", "unknown"),
    Evaluated("rspt_dimp_drop_s0_partial", "seen", None, "docs/maps/runs/rspt_dimp_drop_s0_partial", None),
    Evaluated("gpu_rspt", "seen", "blank_older", "docs/runs/gpu_rspt", "older policy (1 run)", "unknown"),
    *screen("rspt_mapdrop", "map dropout 0.5"),
    *screen("rspt_mid", "flexible_room_mid"),
    *screen("rspt_paper_map", "the paper's map (target in it)"),
    Evaluated(RULE, "vt_rule", None, None, RULE),
]
