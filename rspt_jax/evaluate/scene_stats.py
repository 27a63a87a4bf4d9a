"""Scene statistics of an evaluation protocol: how cluttered a family is and how often its
target hides or the way to it is blocked.

    python -m rspt_jax.evaluate.scene_stats --families garage garden --episodes 8
    python -m rspt_jax.evaluate.scene_stats --protocol cluttered_v2 --episodes 8 --out docs/protocol/x.json

Per family (all host-side float64 NumPy on layouts and on a VT+Rule rollout's
:class:`~rspt_jax.evaluate.evaluate.Trace`):

* ``coverage``: the fraction of the arena floor (``Family.arena``, walls excluded) covered by
  the footprints of the active obstacles, measured on a regular raster of
  ``coverage_cell_m`` cells (cell centres inside a footprint count; overlaps count once),
  averaged over the sampled layouts;
* ``occluded_in_fan``: the fraction of steps with the target inside the visible fan (the env's
  ``in_fan``: rho <= fan radius, |theta| <= half angle) but not one pixel of it in the hit-id
  image (occluded by an obstacle, or outside the image);
* ``missed_in_fan``: the fraction of steps with the target inside the fan and the detector
  reporting it not found (occlusion, too few pixels, detector misses);
* ``blocked``: the fraction of steps where the straight segment between the tracker's and the
  target's centres crosses the footprint of an active obstacle or wall (2-D: every obstacle
  stands on the floor, so this is the segment a ray just above the floor would follow);
* ``sr`` / ``ar`` / ``el``: the VT+Rule episodes' metrics of the same rollout.

Step fractions count each episode's steps up to and including its first ``done``.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import subprocess
import sys
from collections.abc import Sequence

import numpy as np

from rspt_jax import enable_compilation_cache
from rspt_jax.cli_style import UsageError, check_choices, parse
from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import protocols
from rspt_jax.evaluate.protocols import DEFAULT as DEFAULT_PROTOCOL
from rspt_jax.rl import config
from rspt_jax.sim import scenes

COVERAGE_CELL_M = 0.05  # m, raster cell of the coverage estimate


# ----------------------------------------------------------------------------- geometry (float64 NumPy)
def _obstacles(layout):
    """Active footprints of one (unbatched) layout: boxes (k, 5) [x, y, yaw, half_x, half_y]
    and cylinders (m, 3) [x, y, radius], walls included (slots 0-3)."""
    bact = np.asarray(layout.box_active, bool)
    bp = np.asarray(layout.box_pos, np.float64)[bact]
    bh = np.asarray(layout.box_half, np.float64)[bact]
    by = np.asarray(layout.box_yaw, np.float64)[bact]
    boxes = np.concatenate([bp[:, :2], by[:, None], bh[:, :2]], -1) if bp.size else np.zeros((0, 5))
    cact = np.asarray(layout.cyl_active, bool)
    cp = np.asarray(layout.cyl_pos, np.float64)[cact]
    cs = np.asarray(layout.cyl_size, np.float64)[cact]
    cyls = np.concatenate([cp[:, :2], cs[:, :1]], -1) if cp.size else np.zeros((0, 3))
    return boxes, cyls


def inside_obstacles(layout, xy: np.ndarray, walls: bool = False) -> np.ndarray:
    """(...,) bool: points ``xy`` (..., 2) inside the footprint of an active obstacle (walls
    only with ``walls``)."""
    boxes, cyls = _obstacles(layout)
    if not walls:
        first = int(np.sum(np.asarray(layout.box_active, bool)[: scenes.NUM_WALLS]))
        boxes = boxes[first:]
    p = np.asarray(xy, np.float64)
    out = np.zeros(p.shape[:-1], bool)
    for x, y, yaw, hx, hy in boxes:
        dx, dy = p[..., 0] - x, p[..., 1] - y
        c, s = math.cos(yaw), math.sin(yaw)
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        out |= (np.abs(lx) <= hx) & (np.abs(ly) <= hy)
    for x, y, r in cyls:
        out |= (p[..., 0] - x) ** 2 + (p[..., 1] - y) ** 2 <= r * r
    return out


def coverage(layout, arena: tuple[float, float], cell_m: float = COVERAGE_CELL_M) -> float:
    """Fraction of the arena floor ``arena`` = (size_x, size_y), centred on the origin, covered
    by active obstacle footprints (walls excluded), on a raster of ``cell_m`` cells."""
    nx, ny = max(round(arena[0] / cell_m), 1), max(round(arena[1] / cell_m), 1)
    xs = -arena[0] / 2 + (np.arange(nx) + 0.5) * arena[0] / nx
    ys = -arena[1] / 2 + (np.arange(ny) + 0.5) * arena[1] / ny
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return float(np.mean(inside_obstacles(layout, np.stack([gx, gy], -1))))


def segment_blocked(layout, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the 2-D segment a -> b crosses the footprint of an active obstacle or wall
    (Liang-Barsky clipping in each box's frame; distance to the segment for cylinders)."""
    boxes, cyls = _obstacles(layout)
    a, b = np.asarray(a, np.float64)[:2], np.asarray(b, np.float64)[:2]
    for x, y, yaw, hx, hy in boxes:
        c, s = math.cos(yaw), math.sin(yaw)
        p0 = np.array([c * (a[0] - x) + s * (a[1] - y), -s * (a[0] - x) + c * (a[1] - y)])
        p1 = np.array([c * (b[0] - x) + s * (b[1] - y), -s * (b[0] - x) + c * (b[1] - y)])
        d = p1 - p0
        t0, t1, ok = 0.0, 1.0, True
        for k, h in ((0, hx), (1, hy)):
            if abs(d[k]) < 1e-12:
                if abs(p0[k]) > h:
                    ok = False
                    break
                continue
            ta, tb = (-h - p0[k]) / d[k], (h - p0[k]) / d[k]
            t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
            if t0 > t1:
                ok = False
                break
        if ok:
            return True
    ab = b - a
    L2 = float(ab @ ab)
    for x, y, r in cyls:
        q = np.array([x, y])
        t = 0.0 if L2 < 1e-18 else min(max(float((q - a) @ ab) / L2, 0.0), 1.0)
        if np.linalg.norm(a + t * ab - q) <= r:
            return True
    return False


def in_fan(tracker_pose: np.ndarray, target_pose: np.ndarray, fan_radius: float, fan_half_angle_deg: float):
    """(...,) bool, the target inside the visible fan (same rule as ``rspt_jax.sim.env.in_fan``)."""
    tr, tg = np.asarray(tracker_pose, np.float64), np.asarray(target_pose, np.float64)
    d = tg[..., :2] - tr[..., :2]
    rho = np.hypot(d[..., 0], d[..., 1])
    theta = (np.arctan2(d[..., 1], d[..., 0]) - tr[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return (rho <= fan_radius) & (np.abs(theta) <= np.deg2rad(fan_half_angle_deg))


# ----------------------------------------------------------------------------- statistics of a rollout
@dataclasses.dataclass(frozen=True)
class SceneStats:
    """Scene statistics of one family under one protocol (see the module docstring).

    Attributes:
      family: family label.
      layouts: number of layouts behind ``coverage``.
      coverage: mean fraction of the arena floor covered by obstacles (0-1).
      coverage_std: its standard deviation over the layouts.
      episodes: traced episodes behind the step fractions.
      steps: steps counted (each episode up to its first done).
      occluded_in_fan: fraction of steps with the target in the fan and no pixel of it visible.
      missed_in_fan: fraction of steps with the target in the fan and the detector not finding it.
      blocked: fraction of steps with the straight tracker-target segment crossing an obstacle.
      sr / ar / el: success rate, mean accumulated reward, mean episode length of the rollout
        (NaN where no rollout ran).
    """

    family: str
    layouts: int
    coverage: float
    coverage_std: float
    episodes: int
    steps: int
    occluded_in_fan: float
    missed_in_fan: float
    blocked: float
    sr: float = math.nan
    ar: float = math.nan
    el: float = math.nan


def valid_steps(done: np.ndarray) -> np.ndarray:
    """(T, R) bool: steps up to and including each column's first ``done``."""
    done = np.asarray(done, bool)
    before = np.cumsum(done, axis=0) - done  # dones strictly before t
    return before == 0


def trace_fractions(trace, layouts, target_geom_id: int, fan_radius: float = 7.5,
                    fan_half_angle_deg: float = 45.0) -> dict:
    """Step counts of a host :class:`~rspt_jax.evaluate.evaluate.Trace` (leaves (T, R, ...))
    and its R layouts: ``steps``, ``occluded_in_fan``, ``missed_in_fan``, ``blocked``
    (fractions of the valid steps)."""
    valid = valid_steps(trace.done)
    fan = in_fan(trace.tracker_pose, trace.target_pose, fan_radius, fan_half_angle_deg)
    pixels = np.sum(np.asarray(trace.hit_id) == target_geom_id, axis=(-2, -1))
    occluded = fan & (pixels == 0)
    missed = fan & ~np.asarray(trace.det_found, bool)
    T, R = valid.shape
    blocked = np.zeros((T, R), bool)
    for e in range(R):
        lay = _index(layouts, e)
        for t in range(T):
            if valid[t, e]:
                blocked[t, e] = segment_blocked(lay, trace.tracker_pose[t, e], trace.target_pose[t, e])
    n = int(valid.sum())
    frac = (lambda m: float(np.sum(m & valid)) / n) if n else (lambda m: math.nan)
    return {"steps": n, "occluded_in_fan": frac(occluded), "missed_in_fan": frac(missed), "blocked": frac(blocked)}


def _index(tree, i):
    import jax

    return jax.tree_util.tree_map(lambda x: np.asarray(x)[i], tree)


def layout_coverage(family: str, num_layouts: int, seed: int = 0, cell_m: float = COVERAGE_CELL_M):
    """(mean, std) coverage of ``num_layouts`` layouts of ``family`` (name or path) drawn by
    :func:`rspt_jax.sim.scenes.sample_layout` with the family's own slot budget."""
    import jax

    fam = scenes.load_family(family)
    slots = fam.slot_counts()
    keys = jax.random.split(jax.random.PRNGKey(seed), num_layouts)
    lays = jax.device_get(jax.jit(jax.vmap(lambda k: scenes.sample_layout(k, fam, slots["box"], slots["cylinder"])))(keys))
    cov = np.array([coverage(_index(lays, i), fam.arena, cell_m) for i in range(num_layouts)])
    return float(cov.mean()), float(cov.std())


def family_stats(family: str, episodes: int, seed_index: int, protocol: str = "open_v1", num_layouts: int = 64,
                 episode_length: int | None = None, camera: int | None = None) -> SceneStats:
    """Scene statistics of one family under ``protocol``: coverage over ``num_layouts``
    sampled layouts, step fractions and SR over ``episodes`` VT+Rule episodes (all traced)."""
    proto = protocols.get(protocol)
    path = protocols.family_path(proto, family)
    method = protocols.apply_method(E.baseline("rule", config.default_config(camera=camera)), proto)
    cov, cov_std = layout_coverage(path, num_layouts, seed_index)
    spec = E.EvalSpec(protocol=proto.name, episodes=episodes, episode_length=episode_length, record=episodes)
    res = E.evaluate_family(method, path, spec, seed_index=seed_index)
    env = method.cfg.env
    fr = trace_fractions(res.trace, res.layouts, res.target_geom_id, env.fan_radius, env.fan_half_angle_deg)
    s = res.summary
    return SceneStats(family=E.family_label(path), layouts=num_layouts, coverage=cov, coverage_std=cov_std,
                      episodes=episodes, sr=float(s.sr), ar=float(s.ar), el=float(s.el), **fr)


# ----------------------------------------------------------------------------- command line
def _commit() -> str:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10, check=False)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10, check=False).stdout.strip()
        return out.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def to_markdown(rows: Sequence[SceneStats], protocol: str) -> str:
    head = (f"protocol `{protocol}`\n\n| family | coverage | occluded in fan | missed in fan | blocked | "
            "VT+Rule SR | AR | EL | episodes |\n|---|---|---|---|---|---|---|---|---|\n")
    body = "".join(f"| {r.family} | {r.coverage:.3f} | {r.occluded_in_fan:.3f} | {r.missed_in_fan:.3f} | "
                   f"{r.blocked:.3f} | {r.sr:.2f} | {r.ar:.0f} | {r.el:.0f} | {r.episodes} |\n" for r in rows)
    if rows:
        mean = lambda f: float(np.mean([getattr(r, f) for r in rows]))
        body += (f"| Mean | {mean('coverage'):.3f} | {mean('occluded_in_fan'):.3f} | {mean('missed_in_fan'):.3f} | "
                 f"{mean('blocked'):.3f} | {mean('sr'):.2f} | {mean('ar'):.0f} | {mean('el'):.0f} | |\n")
    return head + body


@dataclasses.dataclass(frozen=True)
class SceneStatsArgs:
    """Scene statistics of the unseen families under evaluation protocols (one JSON of rows).

    Attributes:
      protocol: evaluation protocol(s) (rspt_jax.evaluate.protocols).
      families: unseen family names (each protocol maps a name to its own file).
      episodes: VT+Rule episodes per family, all traced.
      layouts: sampled layouts per family for the coverage.
      seed: base seed (family i uses seed + i, as eval.py).
      episode_length: override the episode length (default: the config's).
      camera: square camera size (default 64).
      out: JSON file to write (rows, command, date, commit).
    """

    protocol: tuple[str, ...] = (DEFAULT_PROTOCOL,)
    families: tuple[str, ...] = tuple(scenes.UNSEEN_FAMILIES)
    episodes: int = 8
    layouts: int = 64
    seed: int = 0
    episode_length: int | None = None
    camera: int | None = None
    out: str | None = None


PROG = "python -m rspt_jax.evaluate.scene_stats"


def main(argv: Sequence[str] | None = None) -> int:
    try:
        ns = parse(SceneStatsArgs, argv, PROG, " ".join(__doc__.split("\n\n")[0].split()))
        check_choices("--protocol", ns.protocol, sorted(protocols.PROTOCOLS))
        if ns.episodes < 1 or ns.layouts < 1:
            raise UsageError("--episodes and --layouts must be >= 1")
    except UsageError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2

    enable_compilation_cache()
    doc = {"command": "python -m rspt_jax.evaluate.scene_stats " + " ".join(argv if argv is not None else sys.argv[1:]),
           "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
           "commit": _commit(), "episodes": ns.episodes, "layouts": ns.layouts, "seed": ns.seed,
           "episode_length": ns.episode_length, "protocols": {}}
    import jax

    doc["backend"] = jax.default_backend()
    for name in ns.protocol:
        rows = []
        for fam in ns.families:
            r = family_stats(fam, ns.episodes, ns.seed + E.family_index(fam, ns.families), name, ns.layouts,
                             ns.episode_length, ns.camera)
            print(f"  {name:<14} {r.family:<12} cov {r.coverage:.3f} occl {r.occluded_in_fan:.3f} "
                  f"miss {r.missed_in_fan:.3f} blocked {r.blocked:.3f} SR {r.sr:.2f}", flush=True)
            rows.append(r)
        print(to_markdown(rows, name))
        doc["protocols"][name] = {"families": [dataclasses.asdict(r) for r in rows],
                                  "mean_sr": float(np.mean([r.sr for r in rows]))}
        if ns.out:  # written after every protocol: a run cut short keeps what it finished
            os.makedirs(os.path.dirname(os.path.abspath(ns.out)), exist_ok=True)
            with open(ns.out, "w") as f:
                json.dump(doc, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
