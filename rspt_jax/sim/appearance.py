"""What the scene looks like: colours, textures and semantic classes of every geom.

The depth camera returns, per pixel, the z-depth and the id of the geom it hits
(:func:`rspt_jax.sim.camera.render_depth`). This module turns those into a colour image and a
semantic-class image, so that methods that learn from appearance (the end-to-end trackers,
Object Mask) meet the appearance and layout shifts of the paper's unseen scenes.

A family file describes its look (``scenes/families/*.toml``)::

    [appearance]
    floor = ["#7d7a72", "#5b5850"]   # palettes: one colour is drawn per episode
    wall = ["#c8c2b4"]
    sky = "#9fc4e8"                  # what a ray that hits nothing within range sees
    target = ["#c0392b"]             # the target's own appearance
    jitter = 0.15                    # per-episode, per-geom, per-channel brightness jitter (0-0.5)
    texture = [0.5, 2.0]             # checker period range, m (one period per geom per episode)

    [[groups]]
    label = "car"                    # a class of CLASSES: its code in the object-mask image
    colors = ["#2e86c1", "#cb4335"]  # this group's palette (default: the family's wall palette)

Every field is optional (:data:`DEFAULT_LOOK`). A group whose palette holds the target's
colours makes distractors. The training family randomises (large palettes, jitter); each unseen
family keeps its own palettes.

The look of an episode is a pure function of its layout (:func:`layout_key`: a PRNG key made of
the spawn pose's bits), so it needs no state: every render of one episode sees the same colours
and a new layout brings new ones. Colour of a pixel: the albedo of the geom hit, darkened by 30 %
on the odd squares of a 3-D checker of the geom's period at the world point hit (squares
centred on the multiples of the period) (so surfaces
carry texture and motion parallax); the sky colour where nothing is hit.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

#: semantic classes of the object-mask image, by code (shared by every family: a "car" is 6 in
#: urban_road and in garage); code 0 = nothing within range
CLASSES = ("nothing", "floor", "wall", "target", "crate", "pillar", "car", "building", "post", "tree",
           "hedge", "bench", "rock", "barrier", "bush", "cone")
CHECKER_DARKEN = 0.3


class AppearanceError(ValueError):
    """A malformed [appearance] table or group colour / label (the message names the field)."""


@dataclasses.dataclass(frozen=True)
class Look:
    """The [appearance] table of a family (colours as (r, g, b) floats in [0, 1]).

    Attributes:
      floor / wall / target: palettes (tuples of colours); one colour per episode.
      sky: colour of rays that hit nothing within range.
      jitter: per-episode, per-geom, per-channel multiplicative jitter, uniform in +-jitter.
      texture: (lo, hi) checker period, m, uniform per geom and episode.
    """

    floor: tuple[tuple[float, float, float], ...] = ((0.49, 0.48, 0.45),)
    wall: tuple[tuple[float, float, float], ...] = ((0.78, 0.76, 0.71),)
    sky: tuple[float, float, float] = (0.62, 0.77, 0.91)
    target: tuple[tuple[float, float, float], ...] = ((0.75, 0.22, 0.17),)
    jitter: float = 0.0
    texture: tuple[float, float] = (1.0, 1.0)


DEFAULT_LOOK = Look()
_LOOK_KEYS = {f.name for f in dataclasses.fields(Look)}


def parse_color(v, where: str) -> tuple[float, float, float]:
    """``"#rrggbb"`` -> (r, g, b) in [0, 1]."""
    if not (isinstance(v, str) and len(v) == 7 and v[0] == "#"):
        raise AppearanceError(f"field '{where}': expected a colour \"#rrggbb\", got {v!r}")
    try:
        return tuple(int(v[i:i + 2], 16) / 255.0 for i in (1, 3, 5))
    except ValueError:
        raise AppearanceError(f"field '{where}': expected a colour \"#rrggbb\", got {v!r}") from None


def parse_palette(v, where: str) -> tuple[tuple[float, float, float], ...]:
    if isinstance(v, str):
        v = [v]
    if not (isinstance(v, list) and v):
        raise AppearanceError(f"field '{where}': expected a non-empty list of colours \"#rrggbb\", got {v!r}")
    return tuple(parse_color(c, f"{where}[{i}]") for i, c in enumerate(v))


def parse_label(v, where: str) -> int:
    """A group's ``label`` -> its code in :data:`CLASSES`."""
    if v not in CLASSES[4:]:
        raise AppearanceError(f"field '{where}': unknown class {v!r}; classes: {', '.join(CLASSES[4:])}")
    return CLASSES.index(v)


def parse_look(raw, where: str = "appearance") -> Look:
    """The [appearance] table (missing: :data:`DEFAULT_LOOK`)."""
    if raw is None:
        return DEFAULT_LOOK
    if not isinstance(raw, dict):
        raise AppearanceError(f"field '{where}': must be a table")
    for k in raw:
        if k not in _LOOK_KEYS:
            raise AppearanceError(f"field '{where}.{k}': unknown key (allowed: {', '.join(sorted(_LOOK_KEYS))})")
    d = DEFAULT_LOOK
    jitter = raw.get("jitter", d.jitter)
    if not (isinstance(jitter, (int, float)) and not isinstance(jitter, bool) and 0.0 <= jitter <= 0.5):
        raise AppearanceError(f"field '{where}.jitter': must be a number in [0, 0.5], got {jitter!r}")
    tex = raw.get("texture", list(d.texture))
    tex = [tex, tex] if isinstance(tex, (int, float)) and not isinstance(tex, bool) else tex
    if not (isinstance(tex, list) and len(tex) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                             and 0.05 <= x <= 100.0 for x in tex) and tex[0] <= tex[1]):
        raise AppearanceError(f"field '{where}.texture': expected a period or [lo, hi] in [0.05, 100] m, got {tex!r}")
    return Look(
        floor=parse_palette(raw["floor"], f"{where}.floor") if "floor" in raw else d.floor,
        wall=parse_palette(raw["wall"], f"{where}.wall") if "wall" in raw else d.wall,
        sky=parse_color(raw["sky"], f"{where}.sky") if "sky" in raw else d.sky,
        target=parse_palette(raw["target"], f"{where}.target") if "target" in raw else d.target,
        jitter=float(jitter), texture=(float(tex[0]), float(tex[1])))


# ---------------------------------------------------------------------------------------
# Per-episode draw (jittable)


@struct.dataclass
class SceneLook:
    """One episode's appearance, indexed by geom id (one env; batch dims lead when vmapped).

    Attributes:
      rgb: (G, 3) float32 albedo in [0, 1] of every geom of the model.
      period: (G,) float32 checker period, m.
      label: (G,) int32 class code (:data:`CLASSES`).
      sky: (3,) float32 colour of no hit.
    """

    rgb: jax.Array
    period: jax.Array
    label: jax.Array
    sky: jax.Array


@dataclasses.dataclass(frozen=True)
class LookTable:
    """Static per-geom palette assignment of one (family, model): which palette each geom draws
    from (built once in Python by :func:`look_table`).

    Attributes:
      palettes: (P, K, 3) float32, every palette padded to K colours by repeating.
      sizes: (P,) int32 colours per palette.
      geom_palette: (G,) int32 palette of each geom.
      geom_label: (G,) int32 class code of each geom.
      look: the family's :class:`Look` (jitter, texture, sky).
    """

    palettes: np.ndarray
    sizes: np.ndarray
    geom_palette: np.ndarray
    geom_label: np.ndarray
    look: Look


def look_table(look: Look, groups, slot_groups: dict[str, list[int]], idx, num_geoms: int) -> LookTable:
    """The palette and class of every geom of a model.

    Args:
      look: the family's :class:`Look`.
      groups: the family's groups (each with ``shape``, ``colors`` (palette or ()), ``label`` code).
      slot_groups: {"box": group index per obstacle box slot (-1: padding), "cylinder": ...}.
      idx: the model's ``ModelIndex``.
      num_geoms: G.
    """
    pals = [look.floor, look.wall, look.target] + [tuple(g.colors) or look.wall for g in groups]
    k = max(len(p) for p in pals)
    palettes = np.asarray([[p[i % len(p)] for i in range(k)] for p in pals], np.float32)
    geom_palette = np.ones(num_geoms, np.int32)  # walls and anything else: the wall palette
    geom_label = np.full(num_geoms, CLASSES.index("wall"), np.int32)
    geom_palette[idx.floor], geom_label[idx.floor] = 0, CLASSES.index("floor")
    geom_palette[idx.target_geom], geom_label[idx.target_geom] = 2, CLASSES.index("target")
    nw = len(idx.boxes) - len(slot_groups["box"])
    for shape, ids in (("box", idx.boxes[nw:]), ("cylinder", idx.cylinders)):
        for gid, gi in zip(ids, slot_groups[shape]):
            if gi >= 0:
                geom_palette[gid] = 3 + gi
                geom_label[gid] = groups[gi].label
    return LookTable(palettes=palettes, sizes=np.asarray([len(p) for p in pals], np.int32),
                     geom_palette=geom_palette, geom_label=geom_label, look=look)


def layout_key(tracker_pose: jax.Array) -> jax.Array:
    """The PRNG key of an episode's look, from the bits of its spawn pose (3,) float32: the look
    is a function of the layout, the same at every step of the episode."""
    bits = jax.lax.bitcast_convert_type(tracker_pose.astype(jnp.float32), jnp.uint32)
    key = jax.random.PRNGKey(0)
    for i in range(3):
        key = jax.random.fold_in(key, bits[i])
    return key


def sample_look(key: jax.Array, table: LookTable) -> SceneLook:
    """One episode's look: a palette colour per geom, jittered, and a checker period per geom.
    Geoms that share a palette draw their colours independently (one car blue, the next red);
    the floor, walls and target draw theirs like every other geom."""
    g = table.geom_palette.shape[0]
    u = jax.random.uniform(key, (g, 5))
    sizes = jnp.asarray(table.sizes)[table.geom_palette]
    pick = jnp.minimum(jnp.floor(u[:, 0] * sizes), sizes - 1).astype(jnp.int32)
    rgb = jnp.asarray(table.palettes)[table.geom_palette, pick]
    rgb = jnp.clip(rgb * (1.0 + table.look.jitter * (2.0 * u[:, 1:4] - 1.0)), 0.0, 1.0)
    lo, hi = table.look.texture
    return SceneLook(rgb=rgb.astype(jnp.float32), period=(lo + u[:, 4] * (hi - lo)).astype(jnp.float32),
                     label=jnp.asarray(table.geom_label), sky=jnp.asarray(table.look.sky, jnp.float32))


def shade(points: jax.Array, period: jax.Array) -> jax.Array:
    """The checker factor (1 or 1 - CHECKER_DARKEN) at world points (..., 3) with periods (...)."""
    # squares centred on the lattice points: the floor (z = 0) lies mid-square, not on an edge
    cell = jnp.floor(points / period[..., None] + 0.5).astype(jnp.int32)
    odd = jnp.sum(cell, axis=-1) % 2
    return 1.0 - CHECKER_DARKEN * odd.astype(jnp.float32)


def color_image(depth: jax.Array, hit_id: jax.Array, look: SceneLook, origin: jax.Array,
                dirs: jax.Array) -> jax.Array:
    """The colour image (H, W, 3) float32 in [0, 1] of one render.

    Args:
      depth: (H, W) z-depth, m (0: no hit); hit_id: (H, W) geom ids (-1: no hit).
      look: the episode's :class:`SceneLook`.
      origin: (3,) camera position in the world, m.
      dirs: (H, W, 3) world-frame ray directions with forward component 1
        (``camera.world_directions`` reshaped), so ``origin + depth * dirs`` is the point hit.
    """
    hit = hit_id >= 0
    gid = jnp.where(hit, hit_id, 0)
    points = origin + depth[..., None] * dirs
    rgb = look.rgb[gid] * shade(points, look.period[gid])[..., None]
    return jnp.where(hit[..., None], rgb, look.sky)


def label_image(hit_id: jax.Array, look: SceneLook) -> jax.Array:
    """(H, W) int32 class codes (:data:`CLASSES`; 0 where nothing is hit)."""
    return jnp.where(hit_id >= 0, look.label[jnp.maximum(hit_id, 0)], 0)
