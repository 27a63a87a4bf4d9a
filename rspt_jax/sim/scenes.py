"""Scene families as data, and the jittable layout generator.

A *family* is one TOML file in ``scenes/families/`` (or any path): the arena, the spawn
rules and a list of obstacle *groups*, each with a shape, a count range, a placement
pattern and size statistics. ``load_family`` parses and validates a file (every error
names the file and the field); ``sample_layout(key, family, slots)`` turns a PRNG key into
one :class:`Layout` (per-slot pose, size and active flag, plus the spawn poses), and is
jittable and vmappable over keys. Every reset draws a new layout.

Placement patterns (``placement`` of a group):
- ``uniform``: centres uniform over the arena (inside the walls, minus the margin).
- ``grid``: a regular grid of ``spacing`` metres over the arena, each point kept with
  probability ``keep`` and jittered by ``jitter`` metres (pillars, building blocks, tree rows).
- ``rows``: lines parallel to x at the ``rows`` y-coordinates, objects spaced ``spacing[0]``
  metres along x with ``jitter`` (parked cars, street posts, hedges).

Spawn: the tracker is placed uniformly (arena shrunk by ``spawn.margin`` and the spawn
distance), with a uniform heading; the target stands ``spawn.distance`` metres straight
ahead, in the middle of the visible fan. Obstacles are kept clear of both agents and of
the line of sight between them by ``spawn.clearance`` metres plus the obstacle's
footprint radius: a uniform obstacle tries ``spawn.tries`` candidate centres and is parked
(inactive) if all of them conflict; grid and row obstacles that conflict are parked.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import os
import tomllib
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from rspt_jax.sim import appearance


def _scenes_dir() -> str:
    """The folder of the MJCF arena and the family files: ``rspt_jax/scenes`` of an installed package
    (a wheel or ``pip install .``; setup.py copies the repository's ``scenes/`` there), else the
    ``scenes/`` beside the package (a source checkout, an editable install)."""
    pkg = str(importlib.resources.files("rspt_jax"))
    for d in (os.path.join(pkg, "scenes"), os.path.join(os.path.dirname(pkg), "scenes")):
        if os.path.isfile(os.path.join(d, "arena.xml")):
            return d
    return os.path.join(pkg, "scenes")  # missing: the error names the packaged location


SCENES_DIR = _scenes_dir()
FAMILIES_DIR = os.path.join(SCENES_DIR, "families")
TRAIN_FAMILY = "flexible_room"
UNSEEN_FAMILIES = ("urban_city", "urban_road", "garage", "garage_plus", "garden", "snow_forest")

SHAPES = ("box", "cylinder")
PLACEMENTS = ("uniform", "grid", "rows")
YAWS = ("random", "aligned", "zero")
PARK_Z = -50.0  # parked slots sit far below the floor: no ray or contact reaches them


class FamilyError(ValueError):
    """A scene-family file is malformed or impossible. The message names file and field."""


@dataclasses.dataclass(frozen=True)
class Group:
    """One group of obstacles of a family.

    Attributes:
      shape: "box" (upright, yawed) or "cylinder" (upright).
      count: (min, max) number of obstacles drawn per episode (uniform placement), or the
        maximum number of grid/row points used (grid, rows). Slots reserved = max.
      placement: "uniform" | "grid" | "rows" (see module docstring).
      size_x: (lo, hi) full extent along the obstacle's own x in m (cylinders: diameter).
      size_y: (lo, hi) full extent along its own y in m (ignored for cylinders).
      height: (lo, hi) height in m.
      yaw: "random" (uniform), "aligned" (0 or 90 deg) or "zero".
      spacing: (dx, dy) grid spacing in m; for rows, dx is the spacing along the row.
      jitter: uniform jitter of grid/row positions in m (+-jitter).
      keep: probability that a grid/row point holds an obstacle.
      rows: y-coordinates of the rows (rows placement).
      region: (xmin, xmax, ymin, ymax) in m where the group lives; default the whole arena.
      colors: the group's palette, (r, g, b) in [0, 1] each (file: ``["#rrggbb", ...]``); empty:
        the family's wall palette (see :mod:`rspt_jax.sim.appearance`).
      label: class code in ``appearance.CLASSES`` (file: a class name; default "crate" for boxes,
        "pillar" for cylinders), what the object-mask image shows.
    """

    shape: str
    count: tuple[int, int]
    placement: str = "uniform"
    size_x: tuple[float, float] = (0.3, 3.0)
    size_y: tuple[float, float] = (0.3, 3.0)
    height: tuple[float, float] = (0.3, 3.0)
    yaw: str = "random"
    spacing: tuple[float, float] = (6.0, 6.0)
    jitter: float = 0.0
    keep: float = 1.0
    rows: tuple[float, ...] = ()
    region: tuple[float, float, float, float] | None = None
    colors: tuple[tuple[float, float, float], ...] = ()
    label: int = appearance.CLASSES.index("crate")


@dataclasses.dataclass(frozen=True)
class Family:
    """A scene family: arena, spawn rules and obstacle groups (parsed from one TOML file).

    Attributes:
      name: family name (file stem unless given).
      path: file it was loaded from.
      split: "train" or "unseen".
      description: one line for humans.
      arena: (size_x, size_y) full extent of the playable area in m, centred on the origin.
      walls: whether the four walls enclose the arena.
      wall_height: m. wall_thickness: m.
      spawn_distance: tracker-target distance at spawn, m (rho* = 2.5 m, gym-unrealcv).
      spawn_margin: agents spawn at least this far inside the arena edge, m.
      spawn_clearance: free space kept around both agents and their line of sight, m.
      spawn_tries: candidate centres tried per uniform obstacle before it is parked.
      groups: obstacle groups.
      look: colours and textures (the file's ``[appearance]`` table; :mod:`rspt_jax.sim.appearance`).
    """

    name: str
    path: str
    split: str
    description: str
    arena: tuple[float, float]
    walls: bool
    wall_height: float
    wall_thickness: float
    spawn_distance: float
    spawn_margin: float
    spawn_clearance: float
    spawn_tries: int
    groups: tuple[Group, ...]
    look: appearance.Look = appearance.DEFAULT_LOOK

    def slot_counts(self) -> dict[str, int]:
        """Obstacle slots this family needs, per shape."""
        out = {s: 0 for s in SHAPES}
        for g in self.groups:
            out[g.shape] += _group_slots(g, self)
        return out

    def slot_groups(self, num_box_slots: int, num_cylinder_slots: int) -> dict[str, list[int]]:
        """The group index of every obstacle slot, per shape (-1: padding), in the order
        :func:`sample_layout` fills the slots."""
        out: dict[str, list[int]] = {s: [] for s in SHAPES}
        for i, g in enumerate(self.groups):
            out[g.shape] += [i] * _group_slots(g, self)
        n = {"box": num_box_slots, "cylinder": num_cylinder_slots}
        return {s: v + [-1] * (n[s] - len(v)) for s, v in out.items()}


@struct.dataclass
class Layout:
    """One scene layout (one env); batch dims lead when vmapped.

    Attributes:
      box_pos: (NB, 3) float32 box centres in world frame, m (walls first: slots 0-3).
      box_half: (NB, 3) float32 half extents along the box's own axes, m.
      box_yaw: (NB,) float32 yaw of each box, rad.
      box_active: (NB,) bool; inactive boxes are parked at z = PARK_Z.
      cyl_pos: (NC, 3) float32 cylinder centres, m (z = half height).
      cyl_size: (NC, 2) float32 [radius, half height], m.
      cyl_active: (NC,) bool.
      tracker_pose: (3,) float32 spawn pose [x, y, yaw] of the tracker.
      target_pose: (3,) float32 spawn pose [x, y, yaw] of the target.
    """

    box_pos: jax.Array
    box_half: jax.Array
    box_yaw: jax.Array
    box_active: jax.Array
    cyl_pos: jax.Array
    cyl_size: jax.Array
    cyl_active: jax.Array
    tracker_pose: jax.Array
    target_pose: jax.Array


NUM_WALLS = 4

_TOP_KEYS = {"name", "split", "description", "arena", "spawn", "groups", "allow_empty", "appearance"}

# Accepted ranges (inclusive) of every number of a family file; a value outside, NaN or inf fails at load.
ARENA_SIZE_M = (2.0, 500.0)       # arena.size, each side
WALL_HEIGHT_M = (0.1, 20.0)       # arena.wall_height
WALL_THICKNESS_M = (0.01, 5.0)    # arena.wall_thickness
SPAWN_DISTANCE_M = (0.7, 20.0)    # spawn.distance
SPAWN_MARGIN_M = (0.3, 50.0)      # spawn.margin
SPAWN_CLEARANCE_M = (0.3, 20.0)   # spawn.clearance
SPAWN_TRIES = (1, 64)             # spawn.tries (an integer)
COUNT = (0, 256)                  # groups[i].count, each end (integers)
SIZE_M = (0.01, 50.0)             # groups[i].size_x, size_y, height
SPACING_M = (0.1, 500.0)          # groups[i].spacing, each
JITTER_M = (0.0, 10.0)            # groups[i].jitter; for grid / rows also <= half the spacing
KEEP = (0.0, 1.0)                 # groups[i].keep
COORD_M = (-1000.0, 1000.0)       # groups[i].rows and region coordinates (also inside the arena)
MAX_GROUP_POINTS = 10_000         # grid / row points of one group
MAX_LAYOUT_BYTES = 1 << 20        # what drawing one layout allocates per environment (estimate)
_ARENA_KEYS = {"size", "walls", "wall_height", "wall_thickness"}
_SPAWN_KEYS = {"distance", "margin", "clearance", "tries"}
_GROUP_KEYS = {f.name for f in dataclasses.fields(Group)}


def family_path(name_or_path: str) -> str:
    """Resolves a family name or a path to a TOML file. A name is a shipped file's path under
    ``scenes/families`` without ``.toml`` (``garage``, ``curriculum/flexible_room_mid``), so that a
    run's config names its family the same way on every machine; anything else is a path."""
    if not name_or_path.endswith(".toml"):
        shipped = os.path.join(FAMILIES_DIR, name_or_path + ".toml")
        if os.path.sep not in name_or_path or os.path.isfile(shipped):
            return shipped
    return name_or_path


def available_families() -> list[str]:
    """Names of the families shipped in ``scenes/families``."""
    return sorted(f[:-5] for f in os.listdir(FAMILIES_DIR) if f.endswith(".toml"))


def load_family(name_or_path: str, slots: dict[str, int] | None = None) -> Family:
    """Loads and validates a family file.

    Args:
      name_or_path: a shipped family name or a path to a TOML file.
      slots: optional {"box": NB_obstacles, "cylinder": NC} slot budget to check against.

    Raises:
      FamilyError: unknown or missing file, unknown key, bad value, more obstacles than
        slots, or a spawn area that cannot be cleared; the message names file and field.
    """
    path = family_path(name_or_path)
    if not os.path.exists(path):
        raise FamilyError(
            f"scene family {name_or_path!r}: no file {path}. Known families: "
            f"{', '.join(available_families())}; or pass the path of a .toml file.")
    if os.path.isdir(path):
        raise FamilyError(f"scene family {name_or_path!r}: {path} is a folder, not a family file: pass the path of "
                          "one .toml file in it, or a family name")
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise FamilyError(f"{path}: not valid TOML ({e})") from e
    except UnicodeDecodeError as e:
        raise FamilyError(f"{path}: not a text file (byte {e.start} is not UTF-8): a family is a TOML file "
                          "(see scenes/families/*.toml)") from None
    except OSError as e:
        raise FamilyError(f"{path}: cannot be read ({e.strerror or type(e).__name__})") from None
    fam = _parse_family(raw, path)
    _validate(fam, slots)
    return fam


def _err(path: str, field: str, msg: str) -> FamilyError:
    return FamilyError(f"{path}: field '{field}': {msg}")


def _check_keys(d: dict, allowed: set, path: str, where: str) -> None:
    if not isinstance(d, dict):
        raise _err(path, where, "must be a table")
    for k in d:
        if k not in allowed:
            raise _err(path, f"{where}.{k}" if where else k,
                       f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _in_range(x: float, lohi, path: str, field: str, what: str = "") -> float:
    lo, hi = lohi
    if not math.isfinite(x):
        raise _err(path, field, f"must be a finite number, got {x}")
    if not lo <= x <= hi:
        raise _err(path, field, f"{what}must be in [{lo:g}, {hi:g}], got {x:g}")
    return float(x)


def _pair(v: Any, path: str, field: str, lohi, ordered: bool = True) -> tuple[float, float]:
    if _is_num(v):
        v = [v, v]
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(_is_num(x) for x in v)):
        raise _err(path, field, f"expected a number or [lo, hi], got {v!r}")
    lo, hi = (_in_range(float(x), lohi, path, field) for x in v)
    if ordered and lo > hi:
        raise _err(path, field, f"lo {lo} > hi {hi}")
    return lo, hi


def _num(d: dict, key: str, default: float, path: str, field: str, lohi) -> float:
    v = d.get(key, default)
    if not _is_num(v):
        raise _err(path, field, f"expected a number, got {v!r}")
    return _in_range(float(v), lohi, path, field)


def _int(v: Any, path: str, field: str, lohi, what: str) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise _err(path, field, f"expected {what}, got {v!r}")
    if not lohi[0] <= v <= lohi[1]:
        raise _err(path, field, f"must be in [{lohi[0]}, {lohi[1]}], got {v}")
    return v


def _coords(v: Any, n: int | None, path: str, field: str, what: str) -> tuple[float, ...]:
    if not (isinstance(v, list) and (n is None or len(v) == n) and all(_is_num(r) for r in v)):
        raise _err(path, field, f"expected {what}, got {v!r}")
    return tuple(_in_range(float(r), COORD_M, path, field) for r in v)


def _parse_group(g: dict, path: str, where: str) -> Group:
    _check_keys(g, _GROUP_KEYS, path, where)
    shape = g.get("shape")
    if shape not in SHAPES:
        raise _err(path, f"{where}.shape", f"must be one of {SHAPES}, got {shape!r}")
    placement = g.get("placement", "uniform")
    if placement not in PLACEMENTS:
        raise _err(path, f"{where}.placement", f"must be one of {PLACEMENTS}, got {placement!r}")
    yaw = g.get("yaw", "random")
    if yaw not in YAWS:
        raise _err(path, f"{where}.yaw", f"must be one of {YAWS}, got {yaw!r}")
    count = g.get("count")
    count = [count, count] if isinstance(count, int) and not isinstance(count, bool) else count
    if not (isinstance(count, list) and len(count) == 2):
        raise _err(path, f"{where}.count", f"expected an integer or [min, max], got {count!r}")
    count = [_int(c, path, f"{where}.count", COUNT, "an integer or [min, max]") for c in count]
    if count[0] > count[1]:
        raise _err(path, f"{where}.count", f"need min <= max, got {count}")
    rows = _coords(g.get("rows", []), None, path, f"{where}.rows", "a list of numbers")
    if placement == "rows" and not rows:
        raise _err(path, f"{where}.rows", "rows placement needs at least one row")
    region = g.get("region")
    if region is not None:
        region = _coords(region, 4, path, f"{where}.region", "[xmin, xmax, ymin, ymax]")
        if not (region[0] < region[1] and region[2] < region[3]):
            raise _err(path, f"{where}.region", f"expected [xmin, xmax, ymin, ymax], got {list(region)}")
    spacing = _pair(g.get("spacing", [6.0, 6.0]), path, f"{where}.spacing", SPACING_M, ordered=False)
    jitter = _num(g, "jitter", 0.0, path, f"{where}.jitter", JITTER_M)
    if placement != "uniform":
        half = min(spacing) / 2 if placement == "grid" else spacing[0] / 2
        if jitter > half:
            raise _err(path, f"{where}.jitter", f"{jitter:g} m is more than half the spacing ({half:g} m): "
                       "points would leave their cells")
    return Group(
        shape=shape,
        count=(count[0], count[1]),
        placement=placement,
        size_x=_pair(g.get("size_x", [0.3, 3.0]), path, f"{where}.size_x", SIZE_M),
        size_y=_pair(g.get("size_y", [0.3, 3.0]), path, f"{where}.size_y", SIZE_M),
        height=_pair(g.get("height", [0.3, 3.0]), path, f"{where}.height", SIZE_M),
        yaw=yaw,
        spacing=spacing,
        jitter=jitter,
        keep=_num(g, "keep", 1.0, path, f"{where}.keep", KEEP),
        rows=rows,
        region=region,
        colors=_appearance(path, appearance.parse_palette, g["colors"], f"{where}.colors") if "colors" in g else (),
        label=_appearance(path, appearance.parse_label, g.get("label", "crate" if shape == "box" else "pillar"),
                          f"{where}.label"),
    )


def _appearance(path: str, parse, value, where: str):
    try:
        return parse(value, where)
    except appearance.AppearanceError as e:
        raise FamilyError(f"{path}: {e}") from None


def _parse_family(raw: dict, path: str) -> Family:
    if not raw:
        raise FamilyError(f"{path}: the file is empty: a family needs [[groups]] tables (or allow_empty = true for "
                          "an empty room); [arena] and [spawn] are optional (without [arena]: a walled 26 x 26 m "
                          "room); see scenes/families/*.toml")
    _check_keys(raw, _TOP_KEYS, path, "")
    arena = raw.get("arena", {})
    _check_keys(arena, _ARENA_KEYS, path, "arena")
    spawn = raw.get("spawn", {})
    _check_keys(spawn, _SPAWN_KEYS, path, "spawn")
    size = _pair(arena.get("size", [26.0, 26.0]), path, "arena.size", ARENA_SIZE_M, ordered=False)
    allow_empty = raw.get("allow_empty", False)
    if not isinstance(allow_empty, bool):
        raise _err(path, "allow_empty", f"expected true or false, got {allow_empty!r}")
    groups_raw = raw.get("groups", [])
    if not isinstance(groups_raw, list):
        raise _err(path, "groups", "must be an array of tables ([[groups]])")
    if not groups_raw and not allow_empty:
        raise _err(path, "groups", "no obstacle groups ([[groups]] tables): add at least one, or set "
                   "allow_empty = true at the top for an empty room")
    groups = [_parse_group(g, path, f"groups[{i}]") for i, g in enumerate(groups_raw)]
    split = raw.get("split", "unseen")
    if split not in ("train", "unseen"):
        raise _err(path, "split", f"must be 'train' or 'unseen', got {split!r}")
    walls = arena.get("walls", True)
    if not isinstance(walls, bool):
        raise _err(path, "arena.walls", f"expected true or false, got {walls!r}")
    return Family(
        name=str(raw.get("name", os.path.splitext(os.path.basename(path))[0])),
        path=path,
        split=split,
        description=str(raw.get("description", "")),
        arena=size,
        walls=walls,
        wall_height=_num(arena, "wall_height", 2.5, path, "arena.wall_height", WALL_HEIGHT_M),
        wall_thickness=_num(arena, "wall_thickness", 0.2, path, "arena.wall_thickness", WALL_THICKNESS_M),
        spawn_distance=_num(spawn, "distance", 2.5, path, "spawn.distance", SPAWN_DISTANCE_M),
        spawn_margin=_num(spawn, "margin", 1.0, path, "spawn.margin", SPAWN_MARGIN_M),
        spawn_clearance=_num(spawn, "clearance", 0.8, path, "spawn.clearance", SPAWN_CLEARANCE_M),
        spawn_tries=_int(spawn.get("tries", 8), path, "spawn.tries", SPAWN_TRIES, "a positive integer"),
        groups=tuple(groups),
        look=_appearance(path, appearance.parse_look, raw.get("appearance"), "appearance"),
    )


def layout_bytes(fam: Family) -> int:
    """Estimate of what drawing one layout of ``fam`` allocates per environment, bytes (the uniform
    draws of every slot and the grid / row point lists with their shuffle)."""
    total = 0
    for g in fam.groups:
        total += _group_slots(g, fam) * (8 + 2 * fam.spawn_tries)
        if g.placement != "uniform":
            total += 3 * _group_points(g, fam)
    return 4 * total


def _group_points(g: Group, fam: Family) -> int:
    """Number of candidate grid/row points of a group (static)."""
    x0, x1, y0, y1 = _region(g, fam)
    nx = max(int(math.floor((x1 - x0) / g.spacing[0])) + 1, 1)
    if g.placement == "grid":
        ny = max(int(math.floor((y1 - y0) / g.spacing[1])) + 1, 1)
        return nx * ny
    return nx * len(g.rows)


def _group_slots(g: Group, fam: Family) -> int:
    if g.placement == "uniform":
        return g.count[1]
    return min(g.count[1], _group_points(g, fam))


def _region(g: Group, fam: Family) -> tuple[float, float, float, float]:
    hx, hy = fam.arena[0] / 2, fam.arena[1] / 2
    return g.region if g.region is not None else (-hx, hx, -hy, hy)


def _validate(fam: Family, slots: dict[str, int] | None) -> None:
    hx, hy = fam.arena[0] / 2, fam.arena[1] / 2
    inner = min(hx, hy) - fam.spawn_margin - fam.spawn_distance
    if inner <= 0:
        raise _err(fam.path, "spawn",
                   f"the spawn area cannot be cleared: arena half-size {min(hx, hy)} m leaves no room "
                   f"for margin {fam.spawn_margin} m + distance {fam.spawn_distance} m")
    if fam.spawn_clearance * 2 > min(fam.arena):
        raise _err(fam.path, "spawn.clearance", f"{fam.spawn_clearance} m clearance does not fit the arena")
    for i, g in enumerate(fam.groups):
        if g.placement != "uniform" and _group_points(g, fam) > MAX_GROUP_POINTS:
            raise _err(fam.path, f"groups[{i}].spacing",
                       f"{g.spacing} m gives {_group_points(g, fam)} {g.placement} points (at most "
                       f"{MAX_GROUP_POINTS}): raise the spacing or shrink the region")
    need = layout_bytes(fam)
    if need > MAX_LAYOUT_BYTES:
        raise _err(fam.path, "groups",
                   f"drawing one layout would need {need / 2**20:.1f} MiB per environment (at most "
                   f"{MAX_LAYOUT_BYTES / 2**20:g} MiB): lower spawn.tries ({fam.spawn_tries}) or the counts")
    for i, g in enumerate(fam.groups):
        x0, x1, y0, y1 = _region(g, fam)
        if x0 < -hx - 1e-6 or x1 > hx + 1e-6 or y0 < -hy - 1e-6 or y1 > hy + 1e-6:
            raise _err(fam.path, f"groups[{i}].region", f"{(x0, x1, y0, y1)} leaves the arena {fam.arena}")
        if g.placement == "rows" and any(not (y0 <= r <= y1) for r in g.rows):
            raise _err(fam.path, f"groups[{i}].rows", f"rows {g.rows} must lie inside y range [{y0}, {y1}]")
    if slots is not None:
        need = fam.slot_counts()
        for shape in SHAPES:
            if need[shape] > slots[shape]:
                raise _err(fam.path, "groups",
                           f"needs {need[shape]} {shape} slots but the environment has {slots[shape]}: "
                           f"lower the counts or raise EnvConfig.num_{shape}_slots")


# ---------------------------------------------------------------------------------------
# Sampling (jittable)


def _lerp(u, lohi):
    """Maps uniform [0, 1) samples to [lo, hi)."""
    return lohi[0] + u * (lohi[1] - lohi[0])


def _seg_dist(p, a, b):
    """Distance from points p (..., 2) to segment ab (2,)."""
    ab = b - a
    t = jnp.clip(jnp.sum((p - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab), 1e-9), 0.0, 1.0)
    return jnp.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _sample_group(key, g: Group, fam: Family, a, b):
    """Samples the slots of one group. Returns pos (n,3), half (n,3), yaw (n,), active (n,)."""
    n = _group_slots(g, fam)
    tries = fam.spawn_tries
    # one draw per group (each PRNG call costs compile time): columns are
    # [size_x, size_y, height, yaw, keep, jitter_x, jitter_y, count, x_1..x_tries, y_1..y_tries]
    u = jax.random.uniform(key, (n, 8 + 2 * tries))
    sx = _lerp(u[:, 0], g.size_x)
    sy = sx if g.shape == "cylinder" else _lerp(u[:, 1], g.size_y)
    h = _lerp(u[:, 2], g.height)
    if g.yaw == "random" and g.shape == "box":
        yaw = _lerp(u[:, 3], (-jnp.pi, jnp.pi))
    elif g.yaw == "aligned" and g.shape == "box":
        yaw = (u[:, 3] < 0.5).astype(jnp.float32) * (jnp.pi / 2)
    else:
        yaw = jnp.zeros((n,))
    half_xy = jnp.stack([sx, sy], -1) / 2
    if g.shape == "box":
        foot = jnp.linalg.norm(half_xy, axis=-1)
    else:
        foot = sx / 2
    radius = foot + fam.spawn_clearance
    x0, x1, y0, y1 = _region(g, fam)
    if g.placement == "uniform":
        # keep centres inside the region by the footprint (walls enclose the arena)
        cx = x0 + foot + u[:, 8:8 + tries].T * jnp.maximum(x1 - x0 - 2 * foot, 0.0)
        cy = y0 + foot + u[:, 8 + tries:].T * jnp.maximum(y1 - y0 - 2 * foot, 0.0)
        cand = jnp.stack([cx, cy], -1)  # (tries, n, 2)
        ok = _seg_dist(cand, a, b) > radius
        first = jnp.argmax(ok, axis=0)
        xy = jnp.take_along_axis(cand, first[None, :, None], axis=0)[0]
        count = g.count[0] + jnp.floor(u[0, 7] * (g.count[1] - g.count[0] + 1))
        active = ok.any(axis=0) & (jnp.arange(n) < count)
    else:
        nx = max(int(math.floor((x1 - x0) / g.spacing[0])) + 1, 1)
        xs = x0 + (x1 - x0 - (nx - 1) * g.spacing[0]) / 2 + g.spacing[0] * jnp.arange(nx)
        if g.placement == "grid":
            ny = max(int(math.floor((y1 - y0) / g.spacing[1])) + 1, 1)
            ys = y0 + (y1 - y0 - (ny - 1) * g.spacing[1]) / 2 + g.spacing[1] * jnp.arange(ny)
        else:
            ys = jnp.asarray(g.rows)
        gx, gy = jnp.meshgrid(xs, ys, indexing="ij")
        pts = jnp.stack([gx.ravel(), gy.ravel()], -1)
        # a random subset of the points when there are more points than slots
        if pts.shape[0] > n:
            pts = pts[jax.random.permutation(jax.random.fold_in(key, 1), pts.shape[0])[:n]]
        xy = pts + g.jitter * (2 * u[:, 5:7] - 1)
        active = (u[:, 4] < g.keep) & (_seg_dist(xy, a, b) > radius)
    pos = jnp.concatenate([xy, (h / 2)[:, None]], -1)
    half = jnp.concatenate([half_xy, (h / 2)[:, None]], -1)
    return pos, half, yaw, active


def _walls(fam: Family):
    hx, hy = fam.arena[0] / 2, fam.arena[1] / 2
    t, hh = fam.wall_thickness / 2, fam.wall_height / 2
    pos = jnp.array([[0.0, -hy - t, hh], [0.0, hy + t, hh], [-hx - t, 0.0, hh], [hx + t, 0.0, hh]])
    half = jnp.array([[hx + 2 * t, t, hh], [hx + 2 * t, t, hh], [t, hy + 2 * t, hh], [t, hy + 2 * t, hh]])
    active = jnp.full((NUM_WALLS,), fam.walls)
    return pos, half, jnp.zeros((NUM_WALLS,)), active


def _pad(arrays, n, fill_pos):
    """Pads (pos, half, yaw, active) of k slots to n slots with parked, inactive slots."""
    pos, half, yaw, active = arrays
    k = pos.shape[0]
    if k > n:
        raise ValueError(f"{k} obstacles for {n} slots")
    pad = n - k
    pos = jnp.concatenate([pos, jnp.broadcast_to(fill_pos, (pad, 3))], 0)
    half = jnp.concatenate([half, jnp.full((pad, 3), 0.1)], 0)
    yaw = jnp.concatenate([yaw, jnp.zeros((pad,))], 0)
    active = jnp.concatenate([active, jnp.zeros((pad,), bool)], 0)
    return pos, half, yaw, active


def _park(pos, active):
    """Moves inactive slots below the floor, spread out so they never overlap."""
    idx = jnp.arange(pos.shape[0], dtype=jnp.float32)
    parked = jnp.stack([200.0 + 10.0 * idx, jnp.full_like(idx, 200.0), jnp.full_like(idx, PARK_Z)], -1)
    return jnp.where(active[:, None], pos, parked)


def sample_spawn(key, fam: Family):
    """Tracker pose uniform in the spawn area, target spawn_distance straight ahead."""
    hx, hy = fam.arena[0] / 2, fam.arena[1] / 2
    m = fam.spawn_margin + fam.spawn_distance
    u = jax.random.uniform(key, (3,))
    x = _lerp(u[0], (-hx + m, hx - m))
    y = _lerp(u[1], (-hy + m, hy - m))
    yaw = _lerp(u[2], (-jnp.pi, jnp.pi))
    tracker = jnp.stack([x, y, yaw])
    d = fam.spawn_distance
    target = jnp.stack([x + d * jnp.cos(yaw), y + d * jnp.sin(yaw), yaw])
    return tracker, target


def sample_layout(key: jax.Array, fam: Family, num_box_slots: int, num_cylinder_slots: int) -> Layout:
    """Draws one layout of ``fam`` (jittable; vmap over keys for a batch).

    Args:
      key: PRNG key.
      fam: the family (static).
      num_box_slots: obstacle box slots NB_obs (walls come on top: NB = 4 + NB_obs).
      num_cylinder_slots: cylinder slots NC.
    """
    k_spawn, k_groups = jax.random.split(key)
    tracker, target = sample_spawn(k_spawn, fam)
    a, b = tracker[:2], target[:2]
    parts = {s: [] for s in SHAPES}
    gkeys = jax.random.split(k_groups, max(len(fam.groups), 1))
    for gk, g in zip(gkeys, fam.groups):
        parts[g.shape].append(_sample_group(gk, g, fam, a, b))

    def cat(lst, n):
        if lst:
            arrs = tuple(jnp.concatenate([p[i] for p in lst], 0) for i in range(4))
        else:
            arrs = (jnp.zeros((0, 3)), jnp.zeros((0, 3)), jnp.zeros((0,)), jnp.zeros((0,), bool))
        return _pad(arrs, n, jnp.zeros(3))

    bpos, bhalf, byaw, bact = cat(parts["box"], num_box_slots)
    wpos, whalf, wyaw, wact = _walls(fam)
    bpos = jnp.concatenate([wpos, bpos], 0)
    bhalf = jnp.concatenate([whalf, bhalf], 0)
    byaw = jnp.concatenate([wyaw, byaw], 0)
    bact = jnp.concatenate([wact, bact], 0)
    cpos, chalf, _, cact = cat(parts["cylinder"], num_cylinder_slots)
    f32 = lambda x: x.astype(jnp.float32)  # noqa: E731
    return Layout(
        box_pos=f32(_park(bpos, bact)),
        box_half=f32(bhalf),
        box_yaw=f32(byaw),
        box_active=bact,
        cyl_pos=f32(_park(cpos, cact)),
        cyl_size=f32(jnp.stack([chalf[:, 0], chalf[:, 2]], -1)),
        cyl_active=cact,
        tracker_pose=f32(tracker),
        target_pose=f32(target),
    )


def make_layout(num_box_slots: int, num_cylinder_slots: int, tracker_pose, target_pose,
                boxes=(), cylinders=(), arena: tuple[float, float] | None = None,
                wall_height: float = 3.0, wall_thickness: float = 0.2) -> Layout:
    """A hand-made layout (tests, examples, replaying a real scene).

    Args:
      num_box_slots / num_cylinder_slots: the env's slot counts.
      tracker_pose, target_pose: [x, y, yaw] spawn poses.
      boxes: sequence of (x, y, yaw, size_x, size_y, height) in m / rad (full sizes).
      cylinders: sequence of (x, y, radius, height) in m.
      arena: (size_x, size_y) of a walled arena, or None for no walls.
    """
    import numpy as np

    fam_walls = arena is not None
    ax, ay = arena if fam_walls else (10.0, 10.0)
    fam = Family(name="custom", path="<make_layout>", split="unseen", description="", arena=(ax, ay),
                 walls=fam_walls, wall_height=wall_height, wall_thickness=wall_thickness,
                 spawn_distance=2.5, spawn_margin=1.0, spawn_clearance=0.8, spawn_tries=1, groups=())
    wpos, whalf, wyaw, wact = (np.asarray(a) for a in _walls(fam))
    nb, nc = len(boxes), len(cylinders)
    if nb > num_box_slots or nc > num_cylinder_slots:
        raise ValueError(f"{nb} boxes / {nc} cylinders for {num_box_slots} / {num_cylinder_slots} slots")
    bpos = np.zeros((num_box_slots, 3), np.float32)
    bhalf = np.full((num_box_slots, 3), 0.1, np.float32)
    byaw = np.zeros((num_box_slots,), np.float32)
    bact = np.zeros((num_box_slots,), bool)
    for i, (x, y, yaw, sx, sy, h) in enumerate(boxes):
        bpos[i] = (x, y, h / 2)
        bhalf[i] = (sx / 2, sy / 2, h / 2)
        byaw[i] = yaw
        bact[i] = True
    cpos = np.zeros((num_cylinder_slots, 3), np.float32)
    csize = np.full((num_cylinder_slots, 2), 0.1, np.float32)
    cact = np.zeros((num_cylinder_slots,), bool)
    for i, (x, y, r, h) in enumerate(cylinders):
        cpos[i] = (x, y, h / 2)
        csize[i] = (r, h / 2)
        cact[i] = True
    bact = np.concatenate([wact, bact])
    return Layout(
        box_pos=_park(jnp.asarray(np.concatenate([wpos, bpos]), jnp.float32), jnp.asarray(bact)),
        box_half=jnp.asarray(np.concatenate([whalf, bhalf]), jnp.float32),
        box_yaw=jnp.asarray(np.concatenate([wyaw, byaw]), jnp.float32),
        box_active=jnp.asarray(bact),
        cyl_pos=_park(jnp.asarray(cpos), jnp.asarray(cact)),
        cyl_size=jnp.asarray(csize),
        cyl_active=jnp.asarray(cact),
        tracker_pose=jnp.asarray(tracker_pose, jnp.float32),
        target_pose=jnp.asarray(target_pose, jnp.float32),
    )
