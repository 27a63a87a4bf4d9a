"""Training recipes: the train.py flags that every trained row of the paper driver shares, i.e. the
training scene and the target the tracker is trained against. One place defines each; the driver
(``experiments paper --recipe NAME``) puts a recipe's flags before each run's own, so a run that
names its own scene keeps it (AD-VAT's first stage: the empty room), and every run's config says
what it was trained with.

* ``paper`` -- the paper's description: FlexibleRoom+ (``flexible_room``) and the adversarial
  target of the asymmetric dueling mechanism ("the target is an end-to-end network, and its
  input is the grounded location of all agents"). No flags: train.py's defaults.
* ``hide`` -- the map issue's fourth screen (RESULTS.md): ``flexible_room_mid`` (about twice the
  obstacle cover) and, instead of the adversary, the scripted target that hides behind obstacles
  with ``cluttered_v2``'s settings (its goals, speeds and offsets; not its families or detector).
  It drops the adversary, so it cannot train a row that the adversary defines (AD-VAT, AD-VAT+:
  :data:`NEEDS_ADVERSARY`).
* ``mixed`` -- ``flexible_room_mid``, the adversary in half the episodes and that hiding target in
  the others, drawn per episode (``EnvConfig.target_mode="mixed"``); the adversary learns from its
  own episodes only.
"""

from __future__ import annotations

import dataclasses

from rspt_jax.evaluate import protocols

#: the training room with about twice flexible_room's obstacle cover (0.13 against 0.07); a shipped
#: name (scenes.family_path), so a run's config is the same on every machine
MID_ROOM = "curriculum/flexible_room_mid"

#: the driver's runs whose paper row is defined by training against the adversary (AD-VAT: "the
#: target learns to escape from the tracker"; AD-VAT+ is its second stage)
NEEDS_ADVERSARY = ("advat", "advat_plus")


def nav_flags(protocol: str = "cluttered_v2") -> tuple[str, ...]:
    """train.py flags of the navigating target of an evaluation protocol (goals, speeds, offsets)."""
    p = protocols.get(protocol)
    if p.nav_goal is None or p.nav_speed is None:
        raise ValueError(f"protocol {p.name} keeps the config's navigating target: it has none to train against")
    return ("--env.nav-goal", p.nav_goal, "--env.nav-speed", *map(str, p.nav_speed),
            "--env.nav-hide-prob", str(p.nav_hide_prob), "--env.nav-hide-offset", *map(str, p.nav_hide_offset))


@dataclasses.dataclass(frozen=True)
class Recipe:
    """One training recipe.

    Attributes:
      name: registry name (the driver's ``--recipe``; written beside the experiment's runs).
      description: one line for humans.
      flags: train.py flags put before each run's own.
      adversary: whether the tracker still trains against the adversarial target (in every
        episode, or in some: ``mixed``).
    """

    name: str
    description: str
    flags: tuple[str, ...]
    adversary: bool


RECIPES: dict[str, Recipe] = {
    "paper": Recipe("paper", "flexible_room, the adversarial target (the paper's training)", (), True),
    "hide": Recipe("hide", "flexible_room_mid, cluttered_v2's scripted hiding target instead of the adversary",
                   ("--env.family", MID_ROOM, "--no-adversarial", "--env.target-mode", "navigate", *nav_flags()),
                   False),
    "mixed": Recipe("mixed", "flexible_room_mid, the adversary in half the episodes and cluttered_v2's hiding "
                    "target in the others", ("--env.family", MID_ROOM, "--env.target-mode", "mixed",
                                             "--env.mixed-scripted-prob", "0.5", *nav_flags()), True),
}


def get(name: str) -> Recipe:
    """The recipe of a name (ValueError naming the known ones)."""
    if name not in RECIPES:
        raise ValueError(f"unknown recipe {name!r}: known {', '.join(RECIPES)}")
    return RECIPES[name]


def check_runs(recipe: Recipe, runs) -> None:
    """ValueError when ``recipe`` drops the adversary that one of ``runs`` is defined by."""
    bad = [r for r in runs if r in NEEDS_ADVERSARY]
    if bad and not recipe.adversary:
        raise ValueError(f"--recipe {recipe.name} trains without the adversary, which defines {', '.join(bad)}: "
                         "use --recipe mixed or paper, or leave their table out (--tables)")
