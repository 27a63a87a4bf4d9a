"""Ground-truth views of the scene for the target's policy and the "with GT" variants.

The adversarial target of AD-VAT+ sees the ground truth: the relative poses of both agents
and a local occupancy map rasterised exactly from the layout (no sensing). Same grid
convention as the tracker's map: 40 x 40 cells of 0.5 m over ego x, y in [-10, 10] m,
indexed [i, j] with i along ego x, j along ego y.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rspt_jax.sim.scenes import Layout


def cell_centres(cells: int = 40, cell_m: float = 0.5) -> jax.Array:
    """(cells, cells, 2) ego-frame centres of the local map cells, m."""
    c = (jnp.arange(cells) + 0.5) * cell_m - cells * cell_m / 2
    gx, gy = jnp.meshgrid(c, c, indexing="ij")
    return jnp.stack([gx, gy], -1)


def occupancy_at(layout: Layout, xy: jax.Array) -> jax.Array:
    """1.0 where world points ``xy`` (..., 2) lie inside an active obstacle footprint."""
    flat = xy.reshape(-1, 1, 2)
    rel = flat - layout.box_pos[None, :, :2]
    c, s = jnp.cos(layout.box_yaw), jnp.sin(layout.box_yaw)
    lx = c * rel[..., 0] + s * rel[..., 1]
    ly = -s * rel[..., 0] + c * rel[..., 1]
    in_box = (jnp.abs(lx) <= layout.box_half[:, 0]) & (jnp.abs(ly) <= layout.box_half[:, 1]) & layout.box_active
    rc = flat - layout.cyl_pos[None, :, :2]
    in_cyl = (jnp.sum(rc * rc, -1) <= layout.cyl_size[:, 0] ** 2) & layout.cyl_active
    occ = in_box.any(-1) | in_cyl.any(-1)
    return occ.reshape(xy.shape[:-1]).astype(jnp.float32)


def local_map(layout: Layout, pose: jax.Array, cells: int = 40, cell_m: float = 0.5) -> jax.Array:
    """(cells, cells, 1) exact occupancy around ``pose`` (3,) in its ego frame (one env)."""
    ego = cell_centres(cells, cell_m)
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    world = jnp.stack([pose[0] + c * ego[..., 0] - s * ego[..., 1],
                       pose[1] + s * ego[..., 0] + c * ego[..., 1]], -1)
    return occupancy_at(layout, world)[..., None]


def relative_pose(a: jax.Array, b: jax.Array) -> jax.Array:
    """Pose of b (3,) seen from a (3,): [x, y, cos dyaw, sin dyaw, distance] (5,)."""
    d = b[:2] - a[:2]
    c, s = jnp.cos(a[2]), jnp.sin(a[2])
    x = c * d[0] + s * d[1]
    y = -s * d[0] + c * d[1]
    dyaw = b[2] - a[2]
    return jnp.stack([x, y, jnp.cos(dyaw), jnp.sin(dyaw), jnp.sqrt(x * x + y * y)])
