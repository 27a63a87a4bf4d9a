"""Every policy the validation screen evaluated, in one list: `variants.py` groups it by recipe,
`docs/maps/ends_vs_validation.py` sets each trained run's training end beside its validation SR.

A new screen run is one line here (after `bash docs/validation/evaluate_runs.sh NAME`, and
`bed_runs.sh NAME` for its evaluation in the hiding-target bed).
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Folders:
    """Where one policy's evaluations of one setting are: folders under docs/validation holding
    eval.py's per-episode files, with the tracker's map seen, replaced by zeros (`--ablate
    map:zero`) and by the map of no information (`--ablate map:unknown`); None: not run."""

    seen: str
    zeros: str | None = None
    unknown: str | None = None


def three(folder: str) -> Folders:
    """The layout of evaluate_runs.sh and bed_runs.sh: FOLDER/{seen,blank,unknown}."""
    return Folders(f"{folder}/seen", f"{folder}/blank", f"{folder}/unknown")


@dataclass(frozen=True)
class Evaluated:
    """One policy's evaluations (docs/validation/README.md)."""

    row: str  #: its row name in the episodes files
    validation: Folders  #: on the four validation families (cluttered_v2's holdout/)
    run: str | None  #: its training run's folder, from the repository root (None: nothing trained)
    variant: str | None  #: the recipe it is a seed of in variants.py (None: in no recipe's row)
    #: in the hiding-target bed (the training rooms, cluttered_v2's hiding target; bed_runs.sh), None if not run
    bed: Folders | None = None


def screen(name: str, variant: str, seeds=(0, 1, 2), bed0: Folders | None = None,
           bed_seeds=(0, 1, 2), reads_map: bool = True) -> list[Evaluated]:
    """The seeds of a map-screen recipe, evaluated by evaluate_runs.sh into screen/NAME_sS/ and, for
    the seeds in ``bed_seeds``, by bed_runs.sh into screen/NAME_sS/bed/ (seed 0's bed: ``bed0`` where
    the first bed screen has it). ``reads_map`` False: a method without a map (VisT, VT+RL), which
    evaluate_runs.sh evaluates with its inputs only (seen/)."""
    def bed(s):
        return (bed0 if s == 0 and bed0 else three(f"screen/{name}_s{s}/bed")) if s in bed_seeds else None

    def validation(s):
        return three(f"screen/{name}_s{s}") if reads_map else Folders(f"screen/{name}_s{s}/seen")
    return [Evaluated(f"{name}_s{s}", validation(s), f"docs/maps/runs/{name}_s{s}", variant, bed(s)) for s in seeds]


HEAD = "HEAD (default config)"
RULE = "VT+Rule"
#: the recipes, in the order variants.md lists them
HIDE, HIDE_DIMP = "hiding target in flexible_room_mid", "hiding target in flexible_room_mid, DiMP-like"
#: VisT (no map, no prediction) under HIDE's recipe; and RSPT in the mixed game (the adversary in half
#: the episodes, HIDE's target in the others)
VIST_HIDE, MIXHIDE = "VisT, hiding target in flexible_room_mid", "mixed game: adversary + hiding target"
#: the paper's rows under the chosen recipe (the mixed game): rows, not variants
VIST_MIXED, VT_RL_MIXED = "VisT, mixed game", "VT+RL, mixed game"
SEG_VT_MIXED, OBJECT_MASK_MIXED = "Seg+VT+RL, mixed game", "Object Mask, mixed game"
VARIANTS = (HEAD, "map dropout 0.5", "flexible_room_mid", "the paper's map (target in it)", HIDE, HIDE_DIMP,
            MIXHIDE, VIST_HIDE, VIST_MIXED, VT_RL_MIXED, SEG_VT_MIXED, OBJECT_MASK_MIXED, "drop rule (1 seed)",
            "DiMP-like detector (1 seed)", "older policy (1 run)", RULE)

#: the first screen's policies in the bed: one eval.py call a condition, all in these folders
ROOMS_LEARNED, ROOMS_SCREEN = three("planner/rooms_hide_learned"), three("planner/rooms_hide_screen")

EVALUATED = [
    Evaluated("rspt/seed0", Folders("seen", "blank", "unknown"), "docs/results/runs/rspt/seed0", HEAD, ROOMS_LEARNED),
    Evaluated("rspt/seed1", Folders("seen_head_seeds", "blank_head_seeds", "unknown_head_seeds"),
              "docs/results/runs/rspt/seed1", HEAD),
    Evaluated("rspt/seed2", Folders("seen_head_seeds", "blank_head_seeds", "unknown_head_seeds"),
              "docs/results/runs/rspt/seed2", HEAD),
    Evaluated("rspt_drop_s0", Folders("seen", "blank", "unknown"), "docs/maps/runs/rspt_drop_s0", "drop rule (1 seed)"),
    Evaluated("rspt_dimp_s0", Folders("seen", "blank", "unknown"), "docs/maps/runs/rspt_dimp_s0",
              "DiMP-like detector (1 seed)", ROOMS_SCREEN),
    Evaluated("rspt_dimp_drop_s0_partial", Folders("seen"), "docs/maps/runs/rspt_dimp_drop_s0_partial", None),
    Evaluated("gpu_rspt", Folders("seen", "blank_older", "unknown"), "docs/runs/gpu_rspt", "older policy (1 run)",
              ROOMS_LEARNED),
    *screen("rspt_mapdrop", "map dropout 0.5", bed0=ROOMS_SCREEN),
    *screen("rspt_mid", "flexible_room_mid"),
    *screen("rspt_paper_map", "the paper's map (target in it)", bed0=ROOMS_SCREEN),
    # trained in the bed's second room against the bed's target: the bed is their training game, no
    # first look, so not run there
    *screen("rspt_hide_mid", HIDE, bed_seeds=()),
    *screen("rspt_hide_dimp_mid", HIDE_DIMP, bed_seeds=()),
    # partly trained against the bed's target in the bed's second room: not run there either
    *screen("rspt_mixhide_mid", MIXHIDE, bed_seeds=()),
    *screen("vist_hide_mid", VIST_HIDE, bed_seeds=(), reads_map=False),
    *screen("vist_mixed", VIST_MIXED, bed_seeds=(), reads_map=False),
    *screen("vt_rl_mixed", VT_RL_MIXED, bed_seeds=(), reads_map=False),
    *screen("seg_vt_mixed", SEG_VT_MIXED, bed_seeds=(), reads_map=False),
    *screen("object_mask_mixed", OBJECT_MASK_MIXED, seeds=(0, 1), bed_seeds=(), reads_map=False),
    Evaluated(RULE, Folders("vt_rule"), None, RULE, Folders("planner/rooms_hide")),
]
