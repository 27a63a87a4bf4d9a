"""TrackingEnv: rewards, lost / truncation rules, kinematics, contacts, scripted targets.

Most tests read one 500-step rollout of BATCH hand-made scenarios (one per env of a single
vmapped batch, each with its own action schedule), so the policy env compiles once.
"""

import os
import sys

import jax
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sim_helpers as H

from rspt_jax.sim import actions as A
from rspt_jax.sim import scenes
from rspt_jax.sim.model import AGENT_RADIUS

T = 500
DT = 0.1
STOP = A.STOP


def polar(tracker, rho, theta_deg):
    """Target pose at distance rho and bearing theta from a tracker pose (deg in, rad out)."""
    x, y, yaw = tracker[0], tracker[1], np.deg2rad(tracker[2])
    a = yaw + np.deg2rad(theta_deg)
    return [x, y, yaw], [x + rho * np.cos(a), y + rho * np.sin(a), 0.0]


def deg(p):
    return [p[0], p[1], np.deg2rad(p[2])]


# (tracker pose, rho, theta deg) of the reward scenarios: in range, beyond 2.5 m of distance
# error, beyond 45 deg, r0 clipped, r1 clipped
REWARD_POSES = [((1.0, 2.0, 30.0), 2.5, 0.0),
                ((-3.0, 1.0, -100.0), 4.0, 20.0),
                ((0.0, 0.0, 170.0), 6.0, -60.0),
                ((2.0, -2.0, 45.0), 1.0, 50.0),
                ((0.0, 0.0, 0.0), 5.5, 10.0),
                ((0.0, 0.0, -60.0), 9.0, 170.0)]
# hand-computed [r0, r1] of REWARD_POSES (see the env.py docstring)
REWARD_EXPECTED = [(1.0, -1.0),
                   (1 - 1.5 / 2.5 - 20 / 45, -(1 - 1.5 / 2.5 - 20 / 45)),
                   (-1.0, 1.0 - (1.0 / 2.5 + 15 / 45)),
                   (1 - 1.5 / 2.5 - 50 / 45, -(1 - 1.5 / 2.5 - 50 / 45) - 5 / 45),
                   (1 - 3.0 / 2.5 - 10 / 45, -(1 - 3.0 / 2.5 - 10 / 45) - 0.5 / 2.5),
                   (-1.0, -1.0)]

# scenario name -> env index in the batch
S = {f"reward{i}": i for i in range(len(REWARD_POSES))}
S.update(lost_far=6, lost_periodic=7, lost_after_turn=8, backward=9, arc=10, box=11, rot_box=12,
         wall=13, cylinder=14, push_target=15)
BOX = (2.5, 0.0, 0.0, 1.0, 2.0, 1.5)  # face at x = 2
ROT_BOX = (2.5, 0.3, 0.5, 1.0, 3.0, 1.5)
CYL = (2.5, 0.15, 0.5, 2.0)
WALL_ARENA = (10.0, 10.0)


def scenarios():
    lays = [None] * H.BATCH
    acts = np.full((T, H.BATCH, 2), STOP, np.int32)
    for i, (tr, rho, th) in enumerate(REWARD_POSES):
        lays[i] = H.layout(*polar(tr, rho, th))
    lays[S["lost_far"]] = H.layout([0, 0, 0], [8.0, 0, 0])
    acts[:, S["lost_far"], 0] = A.TURN_LEFT
    lays[S["lost_periodic"]] = H.layout(deg([0, 0, 4.5]), [2.5, 0, 0])
    acts[:, S["lost_periodic"], 0] = A.TURN_LEFT
    lays[S["lost_after_turn"]] = H.layout(deg([0, 0, 4.5]), [2.5, 0, 0])
    acts[:8, S["lost_after_turn"], 0] = A.TURN_LEFT
    lays[S["backward"]] = H.layout(deg([0, 0, -30]), [6.0, -6.0, 0])
    acts[:20, S["backward"], 0] = A.BACKWARD
    lays[S["arc"]] = H.layout([0, 0, 0], [0.0, -6.0, 0])
    acts[:80, S["arc"], 0] = A.LEFT_FORWARD
    lays[S["box"]] = H.layout([0, 0, 0], [-5.0, 3.0, 0], boxes=[BOX])
    acts[:30, S["box"], 0] = A.FORWARD
    lays[S["rot_box"]] = H.layout([0, 0, 0], [-5.0, 3.0, 0], boxes=[ROT_BOX])
    acts[:30, S["rot_box"], 0] = A.FORWARD
    lays[S["wall"]] = H.layout(deg([3.0, 0.5, 20]), [-3.0, -3.0, 0], arena=WALL_ARENA)
    acts[:30, S["wall"], 0] = A.FORWARD
    lays[S["cylinder"]] = H.layout([0, 0, 0], [-5.0, 3.0, 0], cylinders=[CYL])
    acts[:30, S["cylinder"], 0] = A.FORWARD
    lays[S["push_target"]] = H.layout([0, 0, 0], [1.5, 0.0, 0])
    acts[:30, S["push_target"], 0] = A.FORWARD
    assert all(lay is not None for lay in lays)
    return lays, acts


@pytest.fixture(scope="module")
def policy():
    return H.get_env("policy", 16)


@pytest.fixture(scope="module")
def rollout(policy):
    return _rollout(policy)


#: the fastest solver setting that passes the contact tests (EnvConfig.solver_iterations)
FAST_SOLVER = dict(solver_iterations=1, ls_iterations=4)


@pytest.fixture(scope="module")
def fast_rollout():
    return _rollout(H.get_env("policy", 16, **FAST_SOLVER))


def _rollout(policy):
    lays, acts = scenarios()
    st = H.reset_batch(policy, lays)
    rec = {k: [] for k in ("qpos", "t", "lost", "visible", "terminated", "truncated", "reward", "ret")}
    q0 = np.asarray(st.data.qpos)
    states = {0: st}
    for k in range(T):
        st = policy.step(st, acts[k])
        for name, v in (("qpos", st.data.qpos), ("t", st.t), ("lost", st.lost), ("visible", st.visible),
                        ("terminated", st.terminated), ("truncated", st.truncated), ("reward", st.reward),
                        ("ret", st.episode_return)):
            rec[name].append(v)
        if k + 1 in (10, T):
            states[k + 1] = st
    rec = {k: np.stack(jax.device_get(v)) for k, v in rec.items()}
    rec["qpos"] = np.concatenate([q0[None], rec["qpos"]])  # qpos[k] = after k steps
    return rec, states, acts


def np_rewards(rho, theta):
    ang = np.abs(np.rad2deg(theta))
    derr = np.abs(rho - 2.5)
    r0 = np.maximum(1 - derr / 2.5 - ang / 45, -1)
    pen = np.maximum(derr - 2.5, 0) / 2.5 + np.maximum(ang - 45, 0) / 45
    return np.stack([r0, np.maximum(-r0 - pen, -1)], -1)


def np_polar(q):
    d = q[..., 3:5] - q[..., 0:2]
    return np.linalg.norm(d, axis=-1), H.wrap(np.arctan2(d[..., 1], d[..., 0]) - q[..., 2])


# ---------------------------------------------------------------------------- rewards


def test_expected_rewards_are_the_docstring_formula():
    for (tr, rho, th), exp in zip(REWARD_POSES, REWARD_EXPECTED):
        np.testing.assert_allclose(np_rewards(rho, np.deg2rad(th)), exp, atol=1e-6)


def test_rewards_at_hand_picked_poses(rollout):
    rec, _, _ = rollout
    for i, exp in enumerate(REWARD_EXPECTED):
        np.testing.assert_allclose(rec["reward"][0, i], exp, atol=1e-4, err_msg=f"pose {REWARD_POSES[i]}")
        # stopped agents: the reward stays the same every step and accumulates
        np.testing.assert_allclose(rec["reward"][:, i], np.broadcast_to(exp, (T, 2)), atol=1e-4)
        np.testing.assert_allclose(rec["ret"][-1, i], np.asarray(exp) * T, atol=2e-2)


def test_rewards_match_formula_along_the_rollout(rollout):
    rec, _, _ = rollout
    rho, theta = np_polar(rec["qpos"][1:].astype(np.float64))
    np.testing.assert_allclose(rec["reward"], np_rewards(rho, theta), atol=1e-3)
    np.testing.assert_allclose(rec["ret"], np.cumsum(rec["reward"], 0), atol=1e-2)


# ---------------------------------------------------------------------------- lost / truncation


def _expected_lost(visible):
    """Consecutive out-of-fan steps ending at each step (along axis 0)."""
    visible = np.asarray(visible)
    run = np.zeros(visible.shape, int)
    for k in range(len(visible)):
        run[k] = np.where(visible[k], 0, (run[k - 1] if k else 0) + 1)
    return run


def test_visibility_is_the_fan(rollout):
    rec, _, _ = rollout
    rho, theta = np_polar(rec["qpos"][1:].astype(np.float64))
    fan = (rho <= 7.5) & (np.abs(theta) <= np.deg2rad(45))
    clear = (np.abs(rho - 7.5) > 1e-3) & (np.abs(np.abs(theta) - np.deg2rad(45)) > 1e-3)
    np.testing.assert_array_equal(rec["visible"][clear], fan[clear])


def test_lost_rule_from_recorded_visibility(rollout):
    rec, _, _ = rollout
    run = _expected_lost(rec["visible"])
    np.testing.assert_array_equal(rec["lost"], run)
    np.testing.assert_array_equal(rec["terminated"], run >= 50)


def test_lost_turning_in_place_terminates_at_step_50(rollout):
    rec, _, _ = rollout
    for name, first in (("lost_far", 50), ("lost_after_turn", 54)):
        i = S[name]
        vis = rec["visible"][:, i]
        run = _expected_lost(vis)
        exp = int(np.argmax(run >= 50)) + 1  # step number (t) of the first termination
        assert exp == first, (name, exp)
        term = rec["terminated"][:, i]
        assert not term[:first - 1].any(), f"{name}: terminated before step {first}"
        assert term[first - 1], f"{name}: not terminated at step {first}"
        assert rec["t"][first - 1, i] == first
        assert not rec["truncated"][:, i].any()
    # lost_after_turn: visible for the first 4 steps, then out of the fan for good
    vis = rec["visible"][:, S["lost_after_turn"]]
    assert vis[:4].all() and not vis[4:].any()
    assert not rec["visible"][:, S["lost_far"]].any()


def test_turning_with_target_near_never_terminates(rollout):
    rec, _, _ = rollout
    i = S["lost_periodic"]
    vis = rec["visible"][:, i]
    assert vis.any() and not vis.all()
    assert _expected_lost(vis).max() < 50
    assert not rec["terminated"][:, i].any()
    assert rec["truncated"][T - 1, i] and not rec["truncated"][:T - 1, i].any()


def test_truncation_at_episode_length(rollout):
    rec, _, _ = rollout
    np.testing.assert_array_equal(rec["t"][:, 0], np.arange(1, T + 1))
    for name in ("reward0", "reward1", "reward4"):
        i = S[name]
        assert rec["visible"][:, i].all()
        assert not rec["terminated"][:, i].any()
        assert not rec["truncated"][:T - 1, i].any()
        assert rec["truncated"][T - 1, i]


def test_terminated_and_truncated_never_both(rollout):
    rec, _, _ = rollout
    assert not (rec["terminated"] & rec["truncated"]).any()
    # at t = T every env is done one way or the other
    assert (rec["terminated"][-1] | rec["truncated"][-1]).all()


# ---------------------------------------------------------------------------- kinematics


def test_forward_moves_0p15_m_per_step(rollout):
    rec, _, _ = rollout
    q = rec["qpos"][:, S["box"]].astype(np.float64)
    for k in range(5):  # free space before the box
        np.testing.assert_allclose(q[k + 1, :3] - q[k, :3], [0.15, 0.0, 0.0], atol=1e-4)


def test_backward_moves_0p1_m_per_step(rollout):
    rec, _, _ = rollout
    q = rec["qpos"][:, S["backward"]].astype(np.float64)
    yaw = np.deg2rad(-30)
    step = -0.1 * np.array([np.cos(yaw), np.sin(yaw)])
    for k in range(20):
        np.testing.assert_allclose(q[k + 1, :2] - q[k, :2], step, atol=1e-4)
        np.testing.assert_allclose(q[k + 1, 2], yaw, atol=1e-5)
    np.testing.assert_allclose(q[-1, :2], 20 * step, atol=1e-3)  # stops after the schedule


def test_turn_left_rotates_9_degrees_per_step(rollout):
    rec, _, _ = rollout
    q = rec["qpos"][:, S["lost_periodic"]].astype(np.float64)
    dyaw = H.wrap(np.diff(q[:, 2]))
    np.testing.assert_allclose(dyaw, np.deg2rad(9.0), atol=1e-5)
    np.testing.assert_allclose(q[:, :2], q[:1, :2].repeat(T + 1, 0), atol=1e-5)  # in place
    assert (np.abs(q[:, 2]) <= np.pi + 1e-6).all()  # yaw wrapped


def test_left_forward_follows_the_arc(rollout):
    rec, _, _ = rollout
    q = rec["qpos"][:81, S["arc"]].astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(np.diff(q[:, :2], axis=0), axis=1), 0.1, atol=1e-4)
    np.testing.assert_allclose(H.wrap(np.diff(q[:, 2])), np.deg2rad(4.5), atol=1e-5)
    radius = 1.0 / np.deg2rad(45.0)  # v / w
    # the positions lie on a circle of radius v / w to the left of the start pose; the
    # centre may sit up to half a step (0.05 m) along the start heading (Euler steps)
    x, y = q[:80, 0], q[:80, 1]
    M = np.stack([x, y, np.ones_like(x)], 1)
    a, b, c = np.linalg.lstsq(M, x * x + y * y, rcond=None)[0]
    centre = np.array([a / 2, b / 2])
    r_fit = np.sqrt(c + centre @ centre)
    np.testing.assert_allclose(r_fit, radius, rtol=2e-3)
    np.testing.assert_allclose(np.linalg.norm(q[:81, :2] - centre, axis=1), r_fit, atol=1e-3)
    np.testing.assert_allclose(centre, [0.0, radius], atol=0.06)
    half = q[40, :2]
    np.testing.assert_allclose(np.linalg.norm(half), 2 * radius, atol=0.01)  # half a turn: across
    assert abs(half[0]) < 0.11 and half[1] > 0  # to the left
    np.testing.assert_allclose(q[80, :2], [0.0, 0.0], atol=1e-3)  # full circle
    np.testing.assert_allclose(H.wrap(q[80, 2]), 0.0, atol=1e-4)
    np.testing.assert_allclose(q[-1], q[80], atol=1e-5)  # then stops


# ---------------------------------------------------------------------------- contacts


OBSTACLE_SDF = {
    "box": lambda p: H.box_sdf(p, np.array(BOX[:2]), np.array(BOX[3:5]) / 2, BOX[2]),
    "rot_box": lambda p: H.box_sdf(p, np.array(ROT_BOX[:2]), np.array(ROT_BOX[3:5]) / 2, ROT_BOX[2]),
    "cylinder": lambda p: H.circle_sdf(p, np.array(CYL[:2]), CYL[2]),
    "wall": lambda p: np.minimum(WALL_ARENA[0] / 2 - np.abs(p[..., 0]), WALL_ARENA[1] / 2 - np.abs(p[..., 1])),
}
MAX_STEP = 1.5 * DT  # the furthest an agent travels in one step


@pytest.mark.parametrize("which", ["rollout", "fast_rollout"])
def test_obstacles_stop_the_tracker(which, request):
    rec, _, _ = request.getfixturevalue(which)
    for name, sdf in OBSTACLE_SDF.items():
        q = rec["qpos"][:, S[name]].astype(np.float64)
        d = sdf(q[:, :2])
        assert d[:31].min() < AGENT_RADIUS + 0.05, f"{name}: the tracker never reached the obstacle"
        # after 30 steps of driving into it (and ever after): at the surface, not in it
        assert d[30:].min() >= AGENT_RADIUS - 0.02, f"{name}: tracker centre {d[30:].min():.3f} m from the surface"
        # never through, and any overshoot is less than one step's travel
        assert d.min() > AGENT_RADIUS - MAX_STEP, f"{name}: {d.min():.3f}"
    assert (rec["qpos"][:, S["box"], 0] < 2.0 - AGENT_RADIUS + MAX_STEP).all()
    assert (rec["qpos"][:, S["wall"], 0] < WALL_ARENA[0] / 2 - AGENT_RADIUS + MAX_STEP).all()
    # it slides along the rotated box and the wall instead of sticking
    assert np.ptp(rec["qpos"][15:31, S["rot_box"], 1]) > 0.5
    assert np.ptp(rec["qpos"][15:31, S["wall"], 1]) > 0.5


@pytest.mark.parametrize("which", ["rollout", "fast_rollout"])
def test_tracker_does_not_pass_through_target(which, request):
    rec, _, _ = request.getfixturevalue(which)
    q = rec["qpos"][:, S["push_target"]].astype(np.float64)
    dist = np.linalg.norm(q[:, 3:5] - q[:, 0:2], axis=1)
    assert dist[:31].min() < 2 * AGENT_RADIUS + 0.05  # they touched
    assert dist[30:].min() >= 2 * AGENT_RADIUS - 0.02, dist[30:].min()
    assert dist.min() > 2 * AGENT_RADIUS - MAX_STEP, dist.min()
    assert (q[:, 0] < q[:, 3]).all()


@pytest.mark.parametrize("which", ["rollout", "fast_rollout"])
def test_no_penetration_at_first_contact(which, request):
    rec, _, _ = request.getfixturevalue(which)
    for name, sdf in OBSTACLE_SDF.items():
        d = sdf(rec["qpos"][:, S[name], :2].astype(np.float64))
        assert d.min() >= AGENT_RADIUS - 0.02, f"{name}: tracker centre {d.min():.3f} m from the surface"
    q = rec["qpos"][:, S["push_target"]].astype(np.float64)
    assert np.linalg.norm(q[:, 3:5] - q[:, 0:2], axis=1).min() >= 2 * AGENT_RADIUS - 0.02


def test_solver_options_reach_the_model_and_change_the_contacts(policy, rollout, fast_rollout):
    """The arena's bounds by default; the fast setting is live: same free motion, different
    numbers once contacts act."""
    assert (policy.env.mj_model.opt.iterations, policy.env.mj_model.opt.ls_iterations) == (4, 8)
    fast = H.get_env("policy", 16, **FAST_SOLVER).env.mj_model.opt
    assert (fast.iterations, fast.ls_iterations) == (1, 4)
    q, qf = rollout[0]["qpos"], fast_rollout[0]["qpos"]
    np.testing.assert_array_equal(q[:3], qf[:3])  # no contact yet in the first steps
    assert np.abs(q - qf).max() > 1e-6


def test_agents_never_pass_through_in_dense_sampled_layouts(policy):
    """Random held actions of both agents in garage_plus and flexible_room layouts: no pair is
    lost to the broad phase (max_geom_pairs); overshoot stays below one step's travel."""
    lays = []
    for fam in ("garage_plus", "flexible_room"):
        _, lay = H.family_layouts(fam)
        lays += [H.index(lay, i) for i in range(H.BATCH // 2)]
    st = H.reset_batch(policy, lays, seed=3)
    rng = np.random.default_rng(0)
    lay = jax.tree_util.tree_map(np.asarray, st.layout)
    act = None
    worst = np.inf
    for k in range(300):
        if k % 6 == 0:
            act = rng.choice([0, 0, 0, 1, 4, 5], size=(H.BATCH, 2)).astype(np.int32)
        st = policy.step(st, act)
        q = np.asarray(st.data.qpos, np.float64)
        for off in (0, 3):
            p = q[:, None, off:off + 2]
            bd = np.where(lay.box_active, H.box_sdf(p, lay.box_pos[..., :2], lay.box_half[..., :2],
                                                    lay.box_yaw), np.inf)
            cd = np.where(lay.cyl_active, H.circle_sdf(p, lay.cyl_pos[..., :2], lay.cyl_size[..., 0]), np.inf)
            worst = min(worst, bd.min(), cd.min())
        agent_gap = np.linalg.norm(q[:, 3:5] - q[:, :2], axis=1).min()
        assert agent_gap > 2 * AGENT_RADIUS - (1.5 + 1.2) * DT, (k, agent_gap)
    assert worst > AGENT_RADIUS - MAX_STEP, worst


# ---------------------------------------------------------------------------- auto_reset


def _trees_equal(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y))
               for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))


def test_auto_reset(policy, rollout):
    _, states, _ = rollout
    env = policy.env
    # not done: unchanged (but the key)
    mid = states[10]
    assert not np.asarray(mid.done).any()
    out = policy.auto_reset(mid)
    assert _trees_equal(out.replace(key=mid.key), mid)
    # done (every env at t = T): a fresh episode with a new sampled layout
    end = states[T]
    assert np.asarray(end.done).all()
    out = policy.auto_reset(end)
    assert (np.asarray(out.t) == 0).all() and (np.asarray(out.lost) == 0).all()
    np.testing.assert_array_equal(out.terminated, end.terminated)
    np.testing.assert_array_equal(out.truncated, end.truncated)
    np.testing.assert_array_equal(out.reward, end.reward)
    np.testing.assert_array_equal(out.episode_return, 0.0)
    lay = jax.tree_util.tree_map(np.asarray, out.layout)
    np.testing.assert_array_equal(np.asarray(out.data.qpos), np.concatenate([lay.tracker_pose, lay.target_pose], 1))
    assert not np.allclose(lay.box_pos, np.asarray(end.layout.box_pos))
    assert lay.box_active[:, :4].all() and (lay.box_active[:, 4:].sum(1) > 0).all()  # flexible_room
    assert len(np.unique(np.round(lay.tracker_pose, 4), axis=0)) == H.BATCH  # all different
    assert not np.array_equal(np.asarray(out.key), np.asarray(end.key))
    nxt = policy.step(out, np.full((H.BATCH, 2), STOP, np.int32))
    assert (np.asarray(nxt.t) == 1).all()
    assert not np.asarray(nxt.terminated).any() and not np.asarray(nxt.truncated).any()
    assert np.asarray(nxt.visible).all()
    assert env.cfg.family == scenes.TRAIN_FAMILY


# ---------------------------------------------------------------------------- scripted targets


def _scripted_rollout(mode, steps=100):
    j = H.get_env(mode, 16)
    _, lay = H.family_layouts("flexible_room")
    # the initial state does not depend on target_mode: reuse the policy env's compiled reset
    st = H.reset_batch(H.get_env("policy", 16), [H.index(lay, i) for i in range(H.BATCH)], seed=7)
    qs = [np.asarray(st.data.qpos)]
    act = np.zeros((H.BATCH, 2), np.int32)
    act[:, 0] = STOP
    act[:, 1] = A.FORWARD  # ignored by scripted targets
    for _ in range(steps):
        st = j.step(st, act)
        qs.append(np.asarray(st.data.qpos))
    return np.stack(qs).astype(np.float64)


def _target_speeds(q):
    return np.linalg.norm(np.diff(q[:, :, 3:5], axis=0), axis=-1) / DT


@pytest.fixture(scope="module")
def scripted(policy):
    """Target trajectories of the two scripted modes (their step functions compile in parallel)."""
    H.family_layouts("flexible_room")
    nav, walk = H.in_threads([lambda: _scripted_rollout("navigate"), lambda: _scripted_rollout("random_walk")])
    return {"navigate": nav, "random_walk": walk}


def test_navigate_target_speed_and_travel(scripted):
    q = scripted["navigate"]
    v = _target_speeds(q)
    assert v.max() <= 1.2 + 1e-3, v.max()
    # it moves forward (never backward) along its heading
    d = np.diff(q[:, :, 3:5], axis=0)
    along = d[..., 0] * np.cos(q[:-1, :, 5]) + d[..., 1] * np.sin(q[:-1, :, 5])
    assert along.min() >= -1e-3
    net = np.linalg.norm(q[-1, :, 3:5] - q[0, :, 3:5], axis=-1)
    assert (net > 2.0).all(), net


def test_random_walk_target_moves(scripted):
    q = scripted["random_walk"]
    v = _target_speeds(q)
    assert v.max() <= 1.5 * 0.8 + 1e-3, v.max()
    w = np.abs(H.wrap(np.diff(q[:, :, 5], axis=0))) / DT
    assert w.max() <= np.deg2rad(90 * 0.8) + 1e-3
    path = v.sum(0) * DT
    assert (path + np.abs(H.wrap(q[-1, :, 5] - q[0, :, 5])) > 0).all()  # every target acts
    assert (path > 0.5).mean() >= 0.75, path
    # the motion of free steps is one of the scaled actions of the table
    table = A.ACTION_TABLE * 0.8
    dv = np.sqrt((v[..., None] - np.abs(table[:, 0])) ** 2 + (w[..., None] - np.abs(table[:, 1])) ** 2)
    assert (dv.min(-1) < 1e-2).mean() > 0.9
