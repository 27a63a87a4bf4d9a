"""Analytic depth + geom-id renderer for perception tests (numpy, float64).

Written from the shared camera conventions only (see rspt_jax.perception.camera_model),
independent of the code under test. A scene is a floor (id FLOOR at z = 0), vertical wall
segments ``(x0, y0, x1, y1, height, id)`` and upright cylinders ``(cx, cy, radius, height, id)``
standing on the floor, all in world coordinates.
"""

from __future__ import annotations

import math

import numpy as np

FLOOR = 0


def intrinsics_np(h: int, w: int, hfov_deg: float = 90.0) -> np.ndarray:
    f = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array([[f, 0, w / 2.0], [0, f, h / 2.0], [0, 0, 1.0]])


def render(pose, walls=(), cylinders=(), h: int = 64, w: int = 64, hfov_deg: float = 90.0,
           mount: float = 0.8, max_range: float = 10.0):
    """Z-depth (H, W) float32 and hit id (H, W) int32 seen from tracker ``pose`` (x, y, yaw)."""
    k = intrinsics_np(h, w, hfov_deg)
    v, u = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
    xn = (u - k[0, 2]) / k[0, 0]
    yn = (v - k[1, 2]) / k[1, 1]
    px, py, yaw = (float(a) for a in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    # horizontal world direction per unit z-depth: R(yaw) @ (1, -xn)
    dx = c * 1.0 - s * (-xn)
    dy = s * 1.0 + c * (-xn)
    best = np.full((h, w), np.inf)
    ids = np.full((h, w), -1, np.int64)

    def take(t, height_ok, gid):
        ok = (t > 1e-9) & height_ok & (t < best)
        best[ok] = t[ok]
        ids[ok] = gid

    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(yn > 0, mount / yn, np.inf)
    take(t_floor, np.isfinite(t_floor), FLOOR)
    for (x0, y0, x1, y1, hgt, gid) in walls:
        ex, ey = x1 - x0, y1 - y0
        # solve p + t d = q0 + s e
        det = dx * (-ey) - dy * (-ex)
        rx, ry = x0 - px, y0 - py
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (rx * (-ey) - ry * (-ex)) / det
            sp = (dx * ry - dy * rx) / det
        z = mount - yn * t
        take(np.where(np.abs(det) > 1e-12, t, np.inf), (sp >= 0) & (sp <= 1) & (z >= 0) & (z <= hgt), gid)
    for (cx, cy, r, hgt, gid) in cylinders:
        ox, oy = px - cx, py - cy
        a = dx * dx + dy * dy
        b = 2 * (ox * dx + oy * dy)
        cc = ox * ox + oy * oy - r * r
        disc = b * b - 4 * a * cc
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / (2 * a)
        z = mount - yn * t
        take(np.where(disc >= 0, t, np.inf), (z >= 0) & (z <= hgt), gid)
    length = best * np.sqrt(1 + xn * xn + yn * yn)
    hit = np.isfinite(best) & (length <= max_range)
    depth = np.where(hit, best, 0.0).astype(np.float32)
    return depth, np.where(hit, ids, -1).astype(np.int32)


def rotate_scene(walls, cylinders, angle):
    """The scene rotated by ``angle`` about the world origin."""
    c, s = math.cos(angle), math.sin(angle)
    rot = lambda x, y: (c * x - s * y, s * x + c * y)  # noqa: E731
    new_walls = [(*rot(x0, y0), *rot(x1, y1), hh, g) for (x0, y0, x1, y1, hh, g) in walls]
    new_cyl = [(*rot(cx, cy), r, hh, g) for (cx, cy, r, hh, g) in cylinders]
    return new_walls, new_cyl

