"""Plain helpers shared by the tests of rspt_jax.sim (no fixtures: importlib mode, no conftest).

Compiled objects (envs, their jitted vmapped step / render / reset, the per-family layout
samplers) are cached at module level so that every test module of a pytest run shares one
compile per distinct configuration.
"""

from __future__ import annotations

import dataclasses
import functools
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from rspt_jax.sim import scenes
from rspt_jax.sim.camera import CameraConfig, pixel_directions
from rspt_jax.sim.env import EnvConfig, TrackingEnv, make_mujoco_reference

NB, NC = 24, 16  # the slot budget that holds every shipped family (EnvConfig's default: the family's)
BATCH = 16  # every vmapped env call uses this batch size (one compile per function)
NUM_LAYOUTS = 1000  # layouts sampled per family
FAMILIES = (scenes.TRAIN_FAMILY,) + tuple(scenes.UNSEEN_FAMILIES)


# ---------------------------------------------------------------------------- envs


@dataclasses.dataclass
class Jitted:
    env: TrackingEnv
    reset_with_layout: callable
    step: callable
    render: callable
    auto_reset: callable


@functools.cache
def get_env(target_mode: str = "policy", cam: int = 16, **env_kw) -> Jitted:
    """One env per (target_mode, square camera size, further EnvConfig fields), with jitted
    vmapped functions."""
    env = TrackingEnv(EnvConfig(target_mode=target_mode, camera=CameraConfig(height=cam, width=cam),
                                num_box_slots=NB, num_cylinder_slots=NC, **env_kw))
    return Jitted(env=env,
                  reset_with_layout=jax.jit(jax.vmap(env.reset_with_layout)),
                  step=jax.jit(jax.vmap(env.step)),
                  render=jax.jit(jax.vmap(env.render)),
                  auto_reset=jax.jit(jax.vmap(env.auto_reset)))


def stack(layouts, batch: int = BATCH):
    """Stacks single layouts into a batch of ``batch`` (padding with the last one)."""
    layouts = list(layouts)
    assert 0 < len(layouts) <= batch
    layouts = layouts + [layouts[-1]] * (batch - len(layouts))
    return jax.tree_util.tree_map(lambda *x: jnp.stack([jnp.asarray(a) for a in x]), *layouts)


def index(tree, i):
    """Element i of a batched pytree."""
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def reset_batch(j: Jitted, layouts, seed: int = 0):
    """Resets BATCH envs on the given (<= BATCH) layouts; returns the batched state."""
    keys = jax.random.split(jax.random.PRNGKey(seed), BATCH)
    return j.reset_with_layout(keys, stack(layouts))


def layout(tracker, target, boxes=(), cylinders=(), arena=None):
    """A hand-made layout with the default slot budget."""
    return scenes.make_layout(NB, NC, tracker, target, boxes=boxes, cylinders=cylinders, arena=arena)


# ---------------------------------------------------------------------------- layouts


@functools.cache
def sampler(family: str):
    fam = scenes.load_family(family, {"box": NB, "cylinder": NC})
    return fam, jax.jit(jax.vmap(lambda k: scenes.sample_layout(k, fam, NB, NC)))


def layout_keys(n: int = NUM_LAYOUTS, seed: int = 0):
    return jax.random.split(jax.random.PRNGKey(seed), n)


@functools.cache
def family_layouts(family: str):
    """(Family, NUM_LAYOUTS sampled layouts as a Layout of NumPy arrays), seed 0."""
    fam, fn = sampler(family)
    lay = fn(layout_keys())
    return fam, jax.tree_util.tree_map(np.asarray, lay)


def all_family_layouts():
    """Samples every family, compiling the samplers in two threads (XLA compiles release the GIL)."""
    with ThreadPoolExecutor(2) as ex:
        list(ex.map(family_layouts, FAMILIES))
    return {f: family_layouts(f) for f in FAMILIES}


def in_threads(fns):
    """Runs the zero-argument callables in two threads; returns their results in order."""
    with ThreadPoolExecutor(2) as ex:
        return [f.result() for f in [ex.submit(fn) for fn in fns]]


def group_slices(fam: scenes.Family):
    """[(group, shape, slice into box_* or cyl_* arrays)] in sampling order (walls first)."""
    off = {"box": scenes.NUM_WALLS, "cylinder": 0}
    out = []
    for g in fam.groups:
        n = scenes._group_slots(g, fam)
        out.append((g, g.shape, slice(off[g.shape], off[g.shape] + n)))
        off[g.shape] += n
    return out, off


# ---------------------------------------------------------------------------- 2-D geometry (NumPy)


def box_sdf(p, pos, half, yaw):
    """Signed distance from points p (..., 2) to oriented rectangles; broadcasts.

    pos (..., 2) centres, half (..., 2) half extents, yaw (...,). Negative inside.
    """
    rel = p - pos
    c, s = np.cos(yaw), np.sin(yaw)
    lx = c * rel[..., 0] + s * rel[..., 1]
    ly = -s * rel[..., 0] + c * rel[..., 1]
    qx = np.abs(lx) - half[..., 0]
    qy = np.abs(ly) - half[..., 1]
    outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
    inside = np.minimum(np.maximum(qx, qy), 0)
    return outside + inside


def circle_sdf(p, centre, radius):
    return np.linalg.norm(p - centre, axis=-1) - radius


def segment_hits_box(a, b, pos, half, yaw):
    """Whether segments ab (..., 2) intersect oriented rectangles (exact, Liang-Barsky)."""
    c, s = np.cos(yaw), np.sin(yaw)

    def local(p):
        rel = p - pos
        return c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]

    ax, ay = local(a)
    bx, by = local(b)
    t0 = np.zeros(np.broadcast(ax, bx).shape)
    t1 = np.ones_like(t0)
    ok = np.ones(t0.shape, bool)
    for o, d, h in ((ax, bx - ax, half[..., 0]), (ay, by - ay, half[..., 1])):
        o, d, h = np.broadcast_arrays(o, d, h)
        par = np.abs(d) < 1e-12
        ok &= ~(par & (np.abs(o) > h))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (-h - o) / d
            tb = (h - o) / d
        lo = np.where(par, -np.inf, np.minimum(ta, tb))
        hi = np.where(par, np.inf, np.maximum(ta, tb))
        t0 = np.maximum(t0, lo)
        t1 = np.minimum(t1, hi)
    return ok & (t0 <= t1)


def segment_circle_dist(a, b, centre, radius):
    """Distance from segments ab to circles (negative: the segment enters the circle)."""
    ab = b - a
    t = np.clip(np.sum((centre - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0, 1)
    closest = a + t[..., None] * ab
    return np.linalg.norm(centre - closest, axis=-1) - radius


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


# ---------------------------------------------------------------------------- mj_ray reference


def mj_ray_image(env: TrackingEnv, state):
    """Reference depth (z-depth, 0 = none) and hit ids of one (unbatched) env via mujoco.mj_ray."""
    m, d = make_mujoco_reference(env, state)
    cam = env.cfg.camera
    ego = pixel_directions(cam).reshape(-1, 3).astype(np.float64)
    x, y, yaw = (float(v) for v in np.asarray(state.data.qpos)[:3])
    origin = np.array([x, y, cam.mount_height], np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
    gid = np.zeros(1, np.int32)
    depth = np.zeros(len(ego))
    ids = np.full(len(ego), -1, np.int32)
    for i, e in enumerate(ego):
        vec = np.array([c * e[0] - s * e[1], s * e[0] + c * e[1], e[2]], np.float64)
        t = mujoco.mj_ray(m, d, origin, vec, group, 1, env.index.tracker_body, gid)
        if gid[0] >= 0 and t >= 0 and t * np.linalg.norm(vec) <= cam.max_range:
            depth[i] = t
            ids[i] = gid[0]
    return depth.reshape(cam.height, cam.width), ids.reshape(cam.height, cam.width)
