"""The hiding navigating target (EnvConfig.nav_goal="hide"): its goals lie just behind an
obstacle near the target as seen from the tracker (checked with the NumPy segment test of
rspt_jax.evaluate.scene_stats, independent of the env's JAX), at the configured distance
from that obstacle, never behind a far one; uniform goals on the same layout rarely do;
the default config draws the same goals as before the option existed.

Compiles: three jitted vmapped resets (hide, hide with spread, uniform), 64 envs.
"""

import dataclasses
import math

import jax
import numpy as np
import pytest

from rspt_jax.evaluate import scene_stats as S
from rspt_jax.sim import scenes
from rspt_jax.sim.env import EnvConfig, TrackingEnv
from rspt_jax.sim.model import AGENT_RADIUS

N = 64
TRACKER, TARGET = (0.0, 0.0, 0.0), (2.5, 0.0, 0.0)
# (x, y, yaw, size_x, size_y, height): two near the target, one far (> nav_hide_radius)
BOXES = [(4.5, 1.5, 0.0, 0.8, 0.8, 3.0), (3.0, -3.0, 0.5, 2.0, 0.6, 1.5), (-6.0, 6.5, 0.0, 1.0, 1.0, 2.0)]
CYLS = [(5.0, -1.5, 0.4, 2.0)]
BASE = EnvConfig(family="garage", num_box_slots=24, num_cylinder_slots=4, target_mode="navigate", nav_hide_prob=1.0, nav_hide_spread_deg=0.0,
                 nav_hide_offset=(0.3, 0.9))


def _goals(cfg):
    env = TrackingEnv(cfg)
    lay = scenes.make_layout(env.slots["box"], env.slots["cylinder"], TRACKER, TARGET, boxes=BOXES, cylinders=CYLS,
                             arena=None)  # no walls: only the obstacles block
    lays = jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (N,) + np.shape(x)), lay)
    st = jax.jit(jax.vmap(env.reset_with_layout))(jax.random.split(jax.random.PRNGKey(0), N), lays)
    return np.asarray(st.script.goal, np.float64), lay


def test_hide_goals_lie_behind_near_obstacles():
    goals, lay = _goals(dataclasses.replace(BASE, nav_goal="hide"))
    near = [(b[0], b[1], math.hypot(b[3], b[4]) / 2) for b in BOXES[:2]] + [(c[0], c[1], c[2]) for c in CYLS]
    for g in goals:
        assert S.segment_blocked(lay, TRACKER[:2], g)  # the obstacle stands between tracker and goal
        # on the ray from the tracker through one near obstacle's centre, at footprint + agent + offset
        ok = []
        for x, y, foot in near:
            r = math.hypot(g[0] - x, g[1] - y)
            ang = math.atan2(g[1] - y, g[0] - x) - math.atan2(y - TRACKER[1], x - TRACKER[0])
            ok.append(foot + AGENT_RADIUS + 0.3 - 1e-4 <= r <= foot + AGENT_RADIUS + 0.9 + 1e-4
                      and abs((ang + math.pi) % (2 * math.pi) - math.pi) < 1e-4)
        assert sum(ok) >= 1, g
        assert math.hypot(g[0] + 6.0, g[1] - 6.5) > 2.0  # never behind the far box
    assert len({tuple(np.round(g, 3)) for g in goals}) > 10  # obstacles and offsets vary


def test_spread_turns_off_the_line_and_uniform_goals_rarely_hide():
    spread, lay = _goals(dataclasses.replace(BASE, nav_goal="hide", nav_hide_spread_deg=30.0))
    uniform, _ = _goals(dataclasses.replace(BASE, nav_goal="uniform"))
    blocked = lambda gs: np.mean([S.segment_blocked(lay, TRACKER[:2], g) for g in gs])
    assert blocked(spread) > 0.6 and blocked(uniform) < 0.3, (blocked(spread), blocked(uniform))
    # uniform goals fill the spawn area of the family (garage: 28 m arena, 1 m margin)
    assert np.all(np.abs(uniform) <= 13.0 + 1e-5) and np.ptp(uniform[:, 0]) > 15.0


def test_default_goal_draw_is_unchanged():
    """The default ("uniform") reset draws 5 uniforms from the reset key: goal, speed, walk."""
    cfg = EnvConfig(family="garage", num_box_slots=24, num_cylinder_slots=4)
    goals, _ = _goals(cfg)
    for i, key in enumerate(jax.random.split(jax.random.PRNGKey(0), N)[:4]):
        k_draw, _ = jax.random.split(key)
        u = np.asarray(jax.random.uniform(k_draw, (5,)), np.float64)
        np.testing.assert_allclose(goals[i], -13.0 + u[:2] * 26.0, atol=1e-5)


def test_bad_nav_goal_is_rejected():
    with pytest.raises(ValueError, match="nav_goal"):
        EnvConfig(nav_goal="sideways")
    with pytest.raises(ValueError, match="nav_hide_prob"):
        EnvConfig(nav_hide_prob=1.5)


def test_a_family_without_obstacles_hides_nowhere_and_goes_to_its_uniform_goals():
    """AD-VAT's empty room under a recipe whose scripted target hides: every goal is the one the
    same draws give without hiding (the arena's interior), none fails to build."""
    cfg = EnvConfig(family="curriculum/flexible_room_empty", target_mode="navigate", nav_goal="hide",
                    nav_hide_prob=1.0)
    env = TrackingEnv(cfg)
    assert env.slots["cylinder"] == 0 and env.sample_layout(jax.random.PRNGKey(0)).box_pos[scenes.NUM_WALLS:].size == 0
    keys = jax.random.split(jax.random.PRNGKey(3), 16)
    st = jax.jit(jax.vmap(env.reset))(keys)
    goals = np.asarray(st.script.goal, np.float64)
    half, m = env._arena_half, env.family.spawn_margin
    for key, g in zip(keys, goals):
        u = np.asarray(jax.random.uniform(jax.random.split(jax.random.split(key)[1])[0], (9,)), np.float64)
        np.testing.assert_allclose(g, -half + m + u[:2] * 2 * (half - m), atol=1e-4)
