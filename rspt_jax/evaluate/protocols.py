"""Named evaluation protocols: which family files the unseen scenes use, how the scripted
target behaves and what the detector does. One place defines each; every table says which.

* ``open_v1`` -- the protocol of every table before issue 12: the families of
  ``scenes/families/*.toml``, the navigating target with uniform goals at 0.5-1.2 m/s, and
  whatever detector the evaluated config has (the perfect mask box by default). Applying it
  changes nothing, so older tables stay reproducible.
* ``cluttered_v2`` -- denser namesakes of the six unseen families
  (``scenes/families/cluttered/*.toml``), a target whose goals lie mostly just behind an
  obstacle as seen from the tracker (``EnvConfig.nav_goal="hide"``) at up to the tracker's top
  speed, and a DiMP-like detector: misses when too small a share of the target is visible,
  box jitter and random misses (:class:`~rspt_jax.perception.localize.DetectorConfig`).

Use::

    from rspt_jax.evaluate import protocols
    p = protocols.get("cluttered_v2")
    path = protocols.family_path(p, "garage")         # the family file this protocol uses
    spec = evaluate.EvalSpec(protocol="cluttered_v2", episodes=50)
    evaluate.evaluate_family(method, "garage", spec)   # the same file; eval_config applies p

A protocol's family files are always evaluated under it: ``evaluate.eval_config`` applies
:func:`of_family` of the family it is given (``apply_method`` beforehand is then optional and
idempotent). ``eval.py --protocol NAME`` maps the family names to the protocol's files; the
seed of a family stays that of its name (``evaluate.family_index`` goes by the file stem)
under every protocol.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

from rspt_jax.perception.localize import DetectorConfig
from rspt_jax.sim import scenes
from rspt_jax.sim.env import EnvConfig

DEFAULT = "open_v1"


@dataclasses.dataclass(frozen=True)
class Protocol:
    """One evaluation protocol.

    Attributes:
      name: registry name (written beside every table evaluated under it).
      description: one line for humans.
      family_dir: folder of the family files an unseen family name maps to (``<dir>/<name>.toml``);
        None: the shipped ``scenes/families`` (names resolve as everywhere else).
      nav_goal: ``EnvConfig.nav_goal`` of the navigating target ("uniform" | "hide"); None keeps
        the evaluated config's.
      nav_speed: (min, max) cruise speed of the navigating target, m/s; None keeps the config's.
      nav_hide_prob: ``EnvConfig.nav_hide_prob``: share of goals behind an obstacle (0-1).
      nav_hide_offset: ``EnvConfig.nav_hide_offset``: (min, max) m beyond footprint + agent radius.
      nav_hide_spread_deg: ``EnvConfig.nav_hide_spread_deg``: deg of turn off the tracker->obstacle line.
      nav_hide_radius: ``EnvConfig.nav_hide_radius``: m, hiding places lie this close to the target.
      detector: the detector evaluated under this protocol (its camera fields ``hfov_deg`` and
        ``camera_height`` are replaced by the evaluated camera's); None keeps the config's.
    """

    name: str
    description: str
    family_dir: str | None = None
    nav_goal: str | None = None
    nav_speed: tuple[float, float] | None = None
    nav_hide_prob: float = 0.8
    nav_hide_offset: tuple[float, float] = (0.3, 1.5)
    nav_hide_spread_deg: float = 30.0
    nav_hide_radius: float = 5.0
    detector: DetectorConfig | None = None

    @property
    def is_identity(self) -> bool:
        """Applying it changes no config and no family (``open_v1``)."""
        return self.family_dir is None and self.nav_goal is None and self.nav_speed is None and self.detector is None


CLUTTERED_DIR = os.path.join(scenes.FAMILIES_DIR, "cluttered")

# The DiMP-like detector of cluttered_v2: a target of which less than a third shows is lost,
# boxes jitter by 1 px and 10 %, 5 % of frames are missed (the defaults of DetectorConfig).
CLUTTERED_DETECTOR = DetectorConfig(noise_enabled=True, center_sigma_px=1.0, scale_sigma=0.1, miss_rate=0.05,
                                    min_visible_fraction=0.35)

PROTOCOLS: dict[str, Protocol] = {
    "open_v1": Protocol(
        name="open_v1",
        description="scenes/families/*.toml, uniform-goal target at 0.5-1.2 m/s, the config's detector"),
    "cluttered_v2": Protocol(
        name="cluttered_v2",
        description="scenes/families/cluttered/*.toml, target hiding behind obstacles at 0.8-1.5 m/s, "
                    "DiMP-like detector (misses under 35 % visible, jitter, 5 % misses)",
        family_dir=CLUTTERED_DIR, nav_goal="hide", nav_speed=(0.8, 1.5), nav_hide_prob=0.9,
        nav_hide_offset=(0.2, 1.0), detector=CLUTTERED_DETECTOR),
}


#: a protocol's subfolder of held-out families: evaluated under the protocol (by path), in no table
#: and not among :func:`families` (no training, tuning or paper row touches them; e.g. the check
#: of a fix on a family it was not designed on)
HOLDOUT = "holdout"


def of_family(family: str) -> Protocol:
    """The protocol a family file belongs to: the one whose ``family_dir`` holds it, or whose
    ``family_dir/holdout/`` holds it (:data:`HOLDOUT`), else ``open_v1``.
    :func:`rspt_jax.evaluate.evaluate.eval_config` applies it, so a protocol's families are
    always evaluated under that protocol, whoever asks for them."""
    if os.path.sep in family or family.endswith(".toml"):
        folder = os.path.dirname(os.path.abspath(family))
        if os.path.basename(folder) == HOLDOUT:
            folder = os.path.dirname(folder)
        for p in PROTOCOLS.values():
            if p.family_dir is not None and os.path.abspath(p.family_dir) == folder:
                return p
    return PROTOCOLS[DEFAULT]


def _check_registry() -> None:
    dirs = [os.path.abspath(p.family_dir) for p in PROTOCOLS.values() if p.family_dir is not None]
    if len(set(dirs)) != len(dirs) or os.path.abspath(scenes.FAMILIES_DIR) in dirs:
        raise AssertionError("each protocol needs a family folder of its own (not scenes/families)")
    if not PROTOCOLS[DEFAULT].is_identity:
        raise AssertionError(f"{DEFAULT} must change nothing (older tables)")


_check_registry()


def get(name: str | Protocol) -> Protocol:
    """The protocol of a name (a :class:`Protocol` passes through)."""
    if isinstance(name, Protocol):
        return name
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}: known {', '.join(sorted(PROTOCOLS))}")
    return PROTOCOLS[name]


def family_path(protocol: str | Protocol, family: str) -> str:
    """The family file ``family`` stands for under ``protocol``: a name maps into the
    protocol's ``family_dir``; a path (or any name under ``open_v1``) is returned unchanged."""
    p = get(protocol)
    if p.family_dir is None or os.path.sep in family or family.endswith(".toml"):
        return family
    path = os.path.join(p.family_dir, family + ".toml")
    if not os.path.exists(path):
        raise scenes.FamilyError(f"protocol {p.name!r} has no family {family!r} (no file {path}); its families: "
                                 f"{', '.join(families(p))}")
    return path


def family_paths(protocol: str | Protocol, names: Sequence[str]) -> list[str]:
    return [family_path(protocol, f) for f in names]


def families(protocol: str | Protocol) -> list[str]:
    """The family names a protocol defines (its folder's file stems, or the shipped ones)."""
    p = get(protocol)
    if p.family_dir is None:
        return scenes.available_families()
    return sorted(f[:-5] for f in os.listdir(p.family_dir) if f.endswith(".toml"))


def apply_config(cfg, protocol: str | Protocol):
    """``cfg`` (a ``TrainConfig``) under ``protocol``: the navigating target's goals and speed,
    the detector (camera fields from ``cfg.env.camera``) and, where the protocol has its own
    families, the obstacle slots left to each family (None: its own need). Identity for
    ``open_v1``."""
    p = get(protocol)
    if p.is_identity:
        return cfg
    env = cfg.env
    if p.family_dir is not None:
        env = dataclasses.replace(env, num_box_slots=None, num_cylinder_slots=None)
    if p.nav_goal is not None:
        env = dataclasses.replace(env, nav_goal=p.nav_goal, nav_hide_prob=p.nav_hide_prob,
                                  nav_hide_offset=tuple(p.nav_hide_offset), nav_hide_spread_deg=p.nav_hide_spread_deg,
                                  nav_hide_radius=p.nav_hide_radius)
    if p.nav_speed is not None:
        env = dataclasses.replace(env, nav_speed=tuple(p.nav_speed))
    per = cfg.perception
    if p.detector is not None:
        det = dataclasses.replace(p.detector, hfov_deg=env.camera.hfov_deg, camera_height=env.camera.mount_height)
        per = dataclasses.replace(per, localize=dataclasses.replace(per.localize, detector=det))
    return dataclasses.replace(cfg, env=env, perception=per)


def target_overrides(protocol: str | Protocol) -> tuple[str, ...]:
    """The protocol's scripted target as ``eval.py --set`` overrides (``KEY=VALUE``, tuples
    comma-separated): its goal rule, speed, share of goals behind obstacles and their offset, and
    the hiding spread and radius where they differ from ``EnvConfig``'s. They give an evaluation
    under another protocol this one's target, e.g. cluttered_v2's hiding target in the training
    rooms under ``open_v1`` (``docs/validation/bed_runs.sh``). Empty for a protocol that keeps the
    config's target."""
    p = get(protocol)
    if p.nav_goal is None:
        return ()
    def fmt(v):
        return ",".join(str(x) for x in v) if isinstance(v, tuple) else str(v)
    out = [f"env.nav_goal={p.nav_goal}"] + ([f"env.nav_speed={fmt(tuple(p.nav_speed))}"] if p.nav_speed else [])
    out += [f"env.nav_hide_prob={p.nav_hide_prob}", f"env.nav_hide_offset={fmt(tuple(p.nav_hide_offset))}"]
    default = EnvConfig()
    out += [f"env.{k}={getattr(p, k)}" for k in ("nav_hide_spread_deg", "nav_hide_radius")
            if getattr(p, k) != getattr(default, k)]
    return tuple(out)


def apply_method(method, protocol: str | Protocol):
    """An evaluation ``Method`` with its config under ``protocol`` (see :func:`apply_config`)."""
    return dataclasses.replace(method, cfg=apply_config(method.cfg, protocol))
