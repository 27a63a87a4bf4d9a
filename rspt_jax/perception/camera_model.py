"""Pinhole depth-camera model and planar (SE(2)) frame helpers.

Conventions (shared with the ray caster in ``rspt_jax.sim``):

* World frame: z up, floor at z = 0, yaw counter-clockwise from +x. A tracker pose is
  ``(x, y, yaw)`` in metres / radians.
* Tracker ("ego") frame: x forward, y left, z = height above the floor. A world point
  ``p`` maps to ego as ``R(-yaw) @ (p_xy - tracker_xy)``.
* Camera: mounted ``mount_height`` metres above the floor on the tracker, optical axis
  horizontal along the tracker heading. OpenCV axes: x_c right, y_c down, z_c forward.
  ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` with ``fx = fy = (W / 2) / tan(hfov / 2)``,
  ``cx = W / 2``, ``cy = H / 2``. Pixel (row r, col c) has centre ``(u, v) = (c + .5, r + .5)``.
* ``depth`` is z-depth (metres, float32, shape (H, W)); 0.0 marks "no hit within range".
* Back-projection: ``x_c = (u - cx) / fx * d``, ``y_c = (v - cy) / fy * d``, ``z_c = d``;
  ego ``x = z_c``, ``y = -x_c``, ``z = mount_height - y_c``.

Every image column lies in one vertical plane through the camera, so all pixels of a
column share one ego azimuth ``atan2(-(u - cx) / fx, 1)``; the grid map's free-space scan
relies on this.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp

from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.camera import intrinsics as sim_intrinsics


def intrinsics(height: int, width: int, hfov_deg: float) -> jax.Array:
    """Pinhole intrinsics ``K`` (3, 3) float32 for square pixels and a centred principal point.

    Args:
        height: image rows.
        width: image columns.
        hfov_deg: horizontal field of view, degrees.
    """
    return jnp.asarray(sim_intrinsics(CameraConfig(height=height, width=width, hfov_deg=hfov_deg)))


def pixel_centres(height: int, width: int) -> tuple[jax.Array, jax.Array]:
    """Pixel-centre coordinates ``(u, v)``, each (H, W) float32: ``u = c + 0.5``, ``v = r + 0.5``."""
    v, u = jnp.meshgrid(
        jnp.arange(height, dtype=jnp.float32) + 0.5,
        jnp.arange(width, dtype=jnp.float32) + 0.5,
        indexing="ij",
    )
    return u, v


def pixel_rays(k: jax.Array, height: int, width: int) -> jax.Array:
    """Ray direction of every pixel centre in the camera frame, scaled to unit z.

    Returns:
        (H, W, 3) float32 ``[(u - cx) / fx, (v - cy) / fy, 1]``; a point at z-depth ``d``
        on the ray is ``d * ray``.
    """
    u, v = pixel_centres(height, width)
    xn = (u - k[0, 2]) / k[0, 0]
    yn = (v - k[1, 2]) / k[1, 1]
    return jnp.stack([xn, yn, jnp.ones_like(xn)], axis=-1)


def backproject(k: jax.Array, depth: jax.Array, mount_height: float = 0.8) -> jax.Array:
    """Depth image to points in the ego frame.

    Args:
        k: (3, 3) intrinsics.
        depth: (H, W) z-depth in metres (0 = no hit; such pixels map to the camera centre
            ``(0, 0, mount_height)``, callers mask them with ``depth > 0``).
        mount_height: camera height above the floor, metres.

    Returns:
        (H, W, 3) float32 ego points ``(x forward, y left, z height above floor)``.
    """
    rays = pixel_rays(k, depth.shape[0], depth.shape[1])
    x = depth
    y = -rays[..., 0] * depth
    z = mount_height - rays[..., 1] * depth
    return jnp.stack([x, y, z], axis=-1)


def project(k: jax.Array, ego_points: jax.Array, mount_height: float = 0.8) -> tuple[jax.Array, jax.Array]:
    """Ego points to pixel coordinates; the inverse of :func:`backproject`.

    Args:
        k: (3, 3) intrinsics.
        ego_points: (..., 3) ego points (x forward, y left, z height above the floor).
        mount_height: camera height above the floor, metres.

    Returns:
        ``(uv, depth)``: (..., 2) continuous pixel coordinates ``(u, v)`` (pixel centres at
        half-integers) and (...,) z-depth; points with ``depth <= 0`` are behind the camera
        and their ``uv`` is meaningless.
    """
    d = ego_points[..., 0]
    x_c = -ego_points[..., 1]
    y_c = mount_height - ego_points[..., 2]
    safe = jnp.where(jnp.abs(d) > 1e-9, d, 1e-9)
    u = k[0, 0] * x_c / safe + k[0, 2]
    v = k[1, 1] * y_c / safe + k[1, 2]
    return jnp.stack([u, v], axis=-1), d


def rotation(yaw: jax.Array) -> jax.Array:
    """(..., 2, 2) planar rotation matrices ``R(yaw)`` (counter-clockwise)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)


def ego_to_world(pose: jax.Array, p_ego: jax.Array) -> jax.Array:
    """Ego xy points (..., 2) to world xy with tracker pose ``(x, y, yaw)`` (3,)."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    x = c * p_ego[..., 0] - s * p_ego[..., 1] + pose[0]
    y = s * p_ego[..., 0] + c * p_ego[..., 1] + pose[1]
    return jnp.stack([x, y], axis=-1)


def world_to_ego(pose: jax.Array, p_world: jax.Array) -> jax.Array:
    """World xy points (..., 2) to the ego frame of tracker pose ``(x, y, yaw)`` (3,)."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    dx = p_world[..., 0] - pose[0]
    dy = p_world[..., 1] - pose[1]
    return jnp.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def reexpress(p_ego_prev: jax.Array, pose_prev: jax.Array, pose_now: jax.Array) -> jax.Array:
    """Move ego xy points (..., 2) of pose ``pose_prev`` into the ego frame of ``pose_now``."""
    return world_to_ego(pose_now, ego_to_world(pose_prev, p_ego_prev))
