"""VT+Planner: A* against networkx on the same 8-connected graph, and the action rule."""

import math

import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest

from rspt_jax.evaluate import planner as P
from rspt_jax.sim import actions as A

SQRT2 = math.sqrt(2.0)


def _nx_graph(blocked: np.ndarray) -> nx.Graph:
    """8-connected graph of free cells, diagonal only when both side cells are free."""
    h, w = blocked.shape
    g = nx.Graph()
    for i in range(h):
        for j in range(w):
            if blocked[i, j]:
                continue
            g.add_node((i, j))
            for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
                a, b = i + di, j + dj
                if not (0 <= a < h and 0 <= b < w) or blocked[a, b]:
                    continue
                if di and dj and (blocked[i + di, j] or blocked[i, j + dj]):
                    continue
                g.add_edge((i, j), (a, b), weight=SQRT2 if (di and dj) else 1.0)
    return g


def _nx_cost(blocked, start, goal):
    g = _nx_graph(blocked)
    s, t = tuple(start), tuple(goal)
    if s not in g or t not in g:
        return math.inf
    try:
        return nx.astar_path_length(
            g, s, t, heuristic=lambda a, b: max(abs(a[0] - b[0]), abs(a[1] - b[1])) + (SQRT2 - 1)
            * min(abs(a[0] - b[0]), abs(a[1] - b[1])), weight="weight")
    except nx.NetworkXNoPath:
        return math.inf


def _random_cases(num, shape, seed):
    rng = np.random.default_rng(seed)
    grids, starts, goals = [], [], []
    for k in range(num):
        density = rng.uniform(0.05, 0.45)
        blocked = rng.random(shape) < density
        start = rng.integers(0, shape, size=2)
        goal = rng.integers(0, shape, size=2)
        if k % 5 != 4:  # mostly free endpoints; every 5th may have a blocked end
            blocked[tuple(start)] = False
            blocked[tuple(goal)] = False
        grids.append(blocked)
        starts.append(start)
        goals.append(goal)
    # a goal walled in by a ring of obstacles: unreachable
    walled = np.zeros(shape, bool)
    walled[3:8, 3:8] = True
    walled[4:7, 4:7] = False
    grids.append(walled)
    starts.append(np.array([shape[0] - 1, shape[1] - 1]))
    goals.append(np.array([5, 5]))
    # a diagonal gap only: two blocked columns, open at (5, 6) and (6, 7); crossing needs
    # the diagonal (5, 6) -> (6, 7), which cuts the corners (6, 6) and (5, 7): forbidden
    pinch = np.zeros(shape, bool)
    pinch[:, 6:8] = True
    pinch[5, 6] = False
    pinch[6, 7] = False
    grids.append(pinch)
    starts.append(np.array([0, 0]))
    goals.append(np.array([0, shape[1] - 1]))
    return np.stack(grids), np.stack(starts).astype(np.int32), np.stack(goals).astype(np.int32)


_batched_astar = jax.jit(jax.vmap(P.astar))


def _check_path(blocked, start, goal, cost, path, length):
    assert length >= 1
    cells = path[:length]
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == tuple(goal)
    assert np.all(path[length:] == goal)
    total = 0.0
    for a, b in zip(cells[:-1], cells[1:]):
        d = b - a
        assert np.max(np.abs(d)) == 1, "consecutive cells must be 8-neighbours"
        assert not blocked[tuple(b)]
        if d[0] and d[1]:
            assert not blocked[a[0] + d[0], a[1]] and not blocked[a[0], a[1] + d[1]], "corner cut"
            total += SQRT2
        else:
            total += 1.0
    assert not blocked[tuple(cells[0])]
    assert total == pytest.approx(cost, rel=1e-5, abs=1e-5)


@pytest.mark.parametrize("shape,seed", [((40, 40), 0), ((13, 17), 1)])
def test_astar_matches_networkx(shape, seed):
    blocked, starts, goals = _random_cases(20, shape, seed)
    res = _batched_astar(jnp.asarray(blocked), jnp.asarray(starts), jnp.asarray(goals))
    costs, found = np.asarray(res.cost), np.asarray(res.found)
    paths, lengths = np.asarray(res.path), np.asarray(res.length)
    n_unreachable = 0
    for k in range(len(blocked)):
        ref = _nx_cost(blocked[k], starts[k], goals[k])
        if math.isinf(ref):
            n_unreachable += 1
            assert not found[k] and math.isinf(costs[k]) and lengths[k] == 0
            assert np.all(paths[k] == starts[k])
        else:
            assert found[k]
            assert costs[k] == pytest.approx(ref, rel=1e-5, abs=1e-5)
            _check_path(blocked[k], starts[k], goals[k], costs[k], paths[k], lengths[k])
    assert n_unreachable >= 2  # the walled case, the pinch case, maybe more
    assert not found[-1] and not found[-2]


def test_astar_known_answers():
    """Open grid, start == goal, blocked goal and blocked start, in one batch."""
    blocked = np.zeros((4, 5, 6), bool)
    blocked[2, 4, 5] = True
    blocked[3, 0, 0] = True
    starts = np.array([[2, 2], [0, 0], [0, 0], [0, 0]], np.int32)
    goals = np.array([[2, 2], [4, 5], [4, 5], [4, 5]], np.int32)
    r = _batched_astar(jnp.asarray(blocked), jnp.asarray(starts), jnp.asarray(goals))
    np.testing.assert_array_equal(r.found, [True, True, False, False])
    np.testing.assert_allclose(r.cost[:2], [0.0, 4 * SQRT2 + 1], rtol=1e-6)
    assert np.all(np.isinf(r.cost[2:]))
    np.testing.assert_array_equal(r.length, [1, 6, 0, 0])


def _open_map(shape=(40, 40)):
    m = np.zeros(shape + (2,), np.float32)
    m[..., 0] = 0.05
    m[..., 1] = 1.0
    return m


def _box(m, x0, x1, y0, y1, cfg=P.PlannerConfig()):
    """Mark the cells whose centres lie in the ego box [x0, x1] x [y0, y1] occupied."""
    c = np.asarray(P.cell_centres(cfg, m.shape[:2]))
    inside = (c[..., 0] >= x0) & (c[..., 0] <= x1) & (c[..., 1] >= y0) & (c[..., 1] <= y1)
    m[inside, 0] = 0.95
    return m


_act = jax.jit(P.planner_action)


@pytest.mark.parametrize(
    "target,expected",
    [
        ((6.0, 0.0), {A.FORWARD}),
        ((2.5, 0.0), {A.STOP}),
        ((2.5, 0.8), {A.TURN_LEFT}),  # at distance, off to the left: face it
        ((1.0, 0.0), {A.BACKWARD}),
        ((0.5, 5.0), {A.TURN_LEFT}),
        ((0.5, -5.0), {A.TURN_RIGHT}),
        ((6.0, 2.5), {A.LEFT_FORWARD}),
        ((6.0, -2.5), {A.RIGHT_FORWARD}),
    ],
)
def test_planner_action_open_map(target, expected):
    a = int(_act(jnp.asarray(_open_map()), jnp.array(target), jnp.array(True)))
    assert a in expected, (target, A.ACTION_NAMES[a])


def test_planner_goes_around_a_wall():
    # wall 1 m ahead spanning y in [-3, 1]: the short way round is on the left
    m = _box(_open_map(), 1.5, 2.0, -3.0, 1.0)
    a = int(_act(jnp.asarray(m), jnp.array([7.0, 0.0]), jnp.array(True)))
    assert a in {A.LEFT_FORWARD, A.TURN_LEFT}, A.ACTION_NAMES[a]
    # mirrored wall: go right
    m = _box(_open_map(), 1.5, 2.0, -1.0, 3.0)
    a = int(_act(jnp.asarray(m), jnp.array([7.0, 0.0]), jnp.array(True)))
    assert a in {A.RIGHT_FORWARD, A.TURN_RIGHT}, A.ACTION_NAMES[a]


def test_planner_lost_target_turns_to_last_side():
    m = jnp.asarray(_open_map())
    lost = jnp.array(False)
    # remembered outside the fan: turn towards it
    assert int(_act(m, jnp.array([1.0, 3.0]), lost)) == A.TURN_LEFT
    assert int(_act(m, jnp.array([1.0, -3.0]), lost)) == A.TURN_RIGHT
    # remembered ahead (occluded) and far: approach it as if seen
    assert int(_act(m, jnp.array([6.0, 0.0]), lost)) == A.FORWARD
    # remembered ahead at the goal: spin to search, on the given side
    assert int(_act(m, jnp.array([2.5, 0.1]), lost)) == A.TURN_LEFT
    act_side = jax.jit(lambda m, t, f, side: P.planner_action(m, t, f, P.PlannerConfig(), side))
    assert int(act_side(m, jnp.array([2.5, 0.1]), lost, jnp.array(-1.0))) == A.TURN_RIGHT
    assert int(act_side(m, jnp.array([2.5, 0.1]), lost, jnp.array(1.0))) == A.TURN_LEFT


def test_dead_reckon_known_answers():
    # turning right by 9 deg moves a static point counter-clockwise in the ego frame
    th = math.radians(9.0)
    got = P.dead_reckon(jnp.array([3.0, -1.0]), A.TURN_RIGHT, 0.1)
    np.testing.assert_allclose(got, [3 * math.cos(th) + math.sin(th), 3 * math.sin(th) - math.cos(th)], rtol=1e-5)
    np.testing.assert_allclose(P.dead_reckon(jnp.array([3.0, -1.0]), A.FORWARD, 0.1), [2.85, -1.0], rtol=1e-6)
    np.testing.assert_allclose(P.dead_reckon(jnp.array([3.0, -1.0]), A.BACKWARD, 0.1), [3.1, -1.0], rtol=1e-6)


def _rasterise(pose, boxes, cfg, shape=(40, 40)):
    """Ego map of world axis-aligned boxes (x0, x1, y0, y1) seen from pose (x, y, yaw):
    a cell is occupied when its centre is within half a cell of a box (cells touching it)."""
    c = P.cell_centres(cfg, shape)
    cos, sin = jnp.cos(pose[2]), jnp.sin(pose[2])
    wx = pose[0] + cos * c[..., 0] - sin * c[..., 1]
    wy = pose[1] + sin * c[..., 0] + cos * c[..., 1]
    occ = jnp.zeros(shape, bool)
    for x0, x1, y0, y1 in boxes:
        h = 0.5 * cfg.cell_size
        occ = occ | ((wx >= x0 - h) & (wx <= x1 + h) & (wy >= y0 - h) & (wy <= y1 + h))
    return jnp.stack([jnp.where(occ, 0.95, 0.05), jnp.ones(shape)], axis=-1).astype(jnp.float32)


def test_planner_closed_loop_reaches_goal_around_obstacle():
    """Static target 8 m ahead behind a wall: the tracker drives around it (never into it)
    and ends within 0.5 m of 2.5 m from the target. The detection drops out for steps
    10-19 (``planner_step`` then works from its dead-reckoned memory)."""
    cfg = P.PlannerConfig()
    target = jnp.array([8.0, 0.0])
    boxes = ((3.0, 3.6, -2.5, 0.8),)
    table = jnp.asarray(A.ACTION_TABLE)

    def step(carry, t):
        pose, mem = carry
        d = target - pose[:2]
        c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
        rel = jnp.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        found = (t < 10) | (t >= 20)
        mem, a = P.planner_step(mem, _rasterise(pose, boxes, cfg), jnp.where(found, rel, 0.0), found, cfg)
        v, w = table[a]
        yaw = pose[2] + 0.5 * w * 0.1
        new = jnp.array([pose[0] + v * 0.1 * jnp.cos(yaw), pose[1] + v * 0.1 * jnp.sin(yaw), pose[2] + w * 0.1])
        return (new, mem), (new, a, mem.last_target_xy, rel)

    run = jax.jit(lambda p: jax.lax.scan(step, (p, P.planner_init(cfg)), jnp.arange(120)))
    _, (traj, acts, mem, rel) = run(jnp.zeros(3))
    traj, mem, rel = np.asarray(traj), np.asarray(mem), np.asarray(rel)
    # the dead-reckoned memory at the end of the dropout matches the true position
    np.testing.assert_allclose(mem[19], rel[20], atol=1e-3)
    for x0, x1, y0, y1 in boxes:
        inside = (traj[:, 0] > x0 - 0.2) & (traj[:, 0] < x1 + 0.2) & (traj[:, 1] > y0 - 0.2) & (traj[:, 1] < y1 + 0.2)
        assert not inside.any(), "drove into the wall"
    dist = np.linalg.norm(traj[-1, :2] - np.asarray(target))
    assert abs(dist - 2.5) < 0.5, dist


def test_dead_reckon_follows_the_mjx_env():
    """The planner's memory of a static target, moved through the tracker's own actions, stays
    where MJX puts the target in the tracker's frame: 16 envs, each with its own random action
    sequence of 30 steps (all seven actions), open arena, target standing still far ahead."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "sim"))
    import sim_helpers as H

    from rspt_jax.sim import groundtruth

    j = H.get_env("policy", 16)
    lay = H.layout(tracker=(-6.0, 0.0, 0.0), target=(6.0, -1.0, 0.0))
    state = H.reset_batch(j, [lay] * H.BATCH)
    seq = np.random.default_rng(0).integers(0, A.NUM_ACTIONS, (30, H.BATCH))
    rel = jax.vmap(groundtruth.relative_pose)(state.data.qpos[:, 0:3], state.data.qpos[:, 3:6])[:, :2]
    mem = rel
    reckon = jax.jit(jax.vmap(lambda p, a: P.dead_reckon(p, a, j.env.cfg.control_dt)))
    worst = 0.0
    for t in range(seq.shape[0]):
        a = jnp.asarray(seq[t], jnp.int32)
        state = j.step(state, jnp.stack([a, jnp.full_like(a, A.STOP)], -1))
        mem = reckon(mem, a)
        true = jax.vmap(groundtruth.relative_pose)(state.data.qpos[:, 0:3], state.data.qpos[:, 3:6])[:, :2]
        worst = max(worst, float(jnp.abs(mem - true).max()))
    assert not bool(state.done.any()), "an env ended: the scenario is not the open one intended"
    # the env integrates the same (v, w) in substeps; the midpoint rule agrees to millimetres
    assert worst < 0.01, worst
    moved = float(jnp.abs(true - rel).max())
    assert moved > 2.0, moved  # the check is not trivially satisfied by a tracker standing still
