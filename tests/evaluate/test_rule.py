"""VT+Rule: the error -> action mapping, and a closed loop on a tiny kinematic simulation."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.evaluate import rule as R
from rspt_jax.sim import actions as A

CFG = R.RuleConfig()
CAM_HEIGHT = 0.8  # m, camera above the floor
TARGET_W, TARGET_H = 0.6, 1.7  # m


def project_bbox(rel_xy, cfg=CFG):
    """Pinhole bbox of an upright 0.6 m x 1.7 m target (a billboard facing the camera) at
    ego position ``rel_xy``; returns (bbox (4,), found)."""
    x, y = rel_xy[0], rel_xy[1]
    z = jnp.maximum(x, 1e-3)
    f, cx, cy = cfg.fx, cfg.image_width / 2, cfg.image_height / 2
    u0 = cx + f * (-y - TARGET_W / 2) / z
    u1 = cx + f * (-y + TARGET_W / 2) / z
    v0 = cy + f * (CAM_HEIGHT - TARGET_H) / z
    v1 = cy + f * CAM_HEIGHT / z
    box = jnp.stack([jnp.clip(u0, 0, cfg.image_width), jnp.clip(v0, 0, cfg.image_height),
                     jnp.clip(u1, 0, cfg.image_width), jnp.clip(v1, 0, cfg.image_height)])
    found = (x > 0.1) & (box[2] - box[0] > 0.5) & (box[3] - box[1] > 0.5)
    return box, found


_project = jax.jit(project_bbox)


def test_reference_height_from_pinhole():
    assert CFG.fx == pytest.approx(32.0)
    assert CFG.reference_height == pytest.approx(32.0 * 1.7 / 2.5)
    box, found = _project(jnp.array([2.5, 0.0]))
    assert bool(found)
    assert float(box[3] - box[1]) == pytest.approx(CFG.reference_height, rel=1e-5)
    errors = jax.jit(R.bbox_errors)
    np.testing.assert_allclose(errors(box), [0.0, 0.0], atol=1e-5)
    # the size error is the relative distance error
    assert float(errors(_project(jnp.array([5.0, 0.0]))[0])[1]) == pytest.approx(1.0, rel=1e-5)


_step = jax.jit(R.rule_action)


def _first_action(rel_xy):
    box, found = _project(jnp.array(rel_xy))
    assert bool(found)
    _, a = _step(R.rule_init(), box, found)
    return int(a)


@pytest.mark.parametrize(
    "rel_xy,expected",
    [
        ((6.0, 0.0), {A.FORWARD}),  # far, centred
        ((6.0, 4.0), {A.TURN_LEFT, A.LEFT_FORWARD}),  # far, far left
        ((6.0, -4.0), {A.TURN_RIGHT, A.RIGHT_FORWARD}),  # far, far right
        ((6.0, 1.2), {A.LEFT_FORWARD}),  # far, a little left
        ((1.5, 0.0), {A.BACKWARD}),  # too close
        ((0.7, 0.0), {A.BACKWARD}),  # so close the bbox is cut by the image
        ((2.5, 0.0), {A.STOP}),  # right place
        ((2.5, -0.8), {A.TURN_RIGHT}),  # right distance, off to the right
    ],
)
def test_mapping(rel_xy, expected):
    a = _first_action(rel_xy)
    assert a in expected, (rel_xy, A.ACTION_NAMES[a])


def test_lost_target_turns_to_last_seen_side():
    state = R.rule_init()
    box, found = _project(jnp.array([3.0, 1.0]))  # seen on the left
    state, _ = _step(state, box, found)
    state, a = _step(state, jnp.zeros(4), jnp.array(False))
    assert int(a) == A.TURN_LEFT
    assert not bool(state.prev_valid) and np.all(np.asarray(state.integral) == 0)
    box, found = _project(jnp.array([3.0, -1.0]))  # seen on the right
    state, _ = _step(state, box, found)
    _, a = _step(state, jnp.zeros(4), jnp.array(False))
    assert int(a) == A.TURN_RIGHT
    _, a = _step(R.rule_init(), jnp.zeros(4), jnp.array(False))  # never seen
    assert int(a) == A.TURN_LEFT


def test_batched_with_vmap():
    boxes, founds = jax.jit(jax.vmap(project_bbox))(jnp.array([[6.0, 0.0], [1.5, 0.0], [2.5, 0.0]]))
    states = jax.vmap(lambda _: R.rule_init())(jnp.arange(3))
    _, a = jax.jit(jax.vmap(R.rule_action))(states, boxes, founds)
    np.testing.assert_array_equal(a, [A.FORWARD, A.BACKWARD, A.STOP])


def test_closed_loop_centres_and_approaches():
    """Static target 6 m away at 30 deg; unicycle integrating the action table at 0.1 s."""
    table = jnp.asarray(A.ACTION_TABLE)
    target = 6.0 * jnp.array([math.cos(math.radians(30)), math.sin(math.radians(30))])

    def rel_of(pose):
        d = target - pose[:2]
        c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
        return jnp.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])

    def step(carry, _):
        pose, state = carry
        box, found = project_bbox(rel_of(pose))
        state, a = R.rule_action(state, box, found)
        v, w = table[a]
        yaw = pose[2] + 0.5 * w * 0.1
        pose = jnp.array([pose[0] + v * 0.1 * jnp.cos(yaw), pose[1] + v * 0.1 * jnp.sin(yaw), pose[2] + w * 0.1])
        return (pose, state), (rel_of(pose), a)

    run = jax.jit(lambda: jax.lax.scan(step, (jnp.zeros(3), R.rule_init()), None, length=100))
    _, (rels, acts) = run()
    rels = np.asarray(rels)
    dist = np.linalg.norm(rels, axis=1)
    bearing = np.degrees(np.arctan2(rels[:, 1], rels[:, 0]))
    assert abs(dist[-1] - 2.5) < 0.5, dist[-1]
    assert abs(bearing[-1]) < 8.0, bearing[-1]
    # settled: the last 20 steps stay at the expected place and the controller stops
    assert np.all(np.abs(dist[-20:] - 2.5) < 0.5) and np.all(np.abs(bearing[-20:]) < 8.0)
    assert int(acts[-1]) == A.STOP
