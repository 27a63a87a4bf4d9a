"""Scene statistics (rspt_jax.evaluate.scene_stats): the coverage against exact areas, the
blocked-segment test against MuJoCo's mj_ray on sampled cluttered layouts, the step
fractions of a rollout with the target behind a wall (occluded and blocked) and in the open
(neither), and the command line's JSON.

Compiles: one VT+Rule rollout (32 px camera, 40 steps, standing target, 2 hand-made envs)
and the CLI's rule rollout (16 px, 12 steps, cluttered garage).
"""

import dataclasses
import json
import math

import jax
import mujoco
import numpy as np

from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate import protocols
from rspt_jax.evaluate import scene_stats as S
from rspt_jax.sim import actions, scenes
from rspt_jax.sim.env import TrackingEnv
from rspt_jax.sim.model import apply_layout_mujoco, build_model

NB, NC = 8, 4


def _layout(boxes=(), cylinders=(), arena=(10.0, 10.0), tracker=(0.0, 0.0, 0.0), target=(4.0, 0.0, 0.0)):
    return scenes.make_layout(NB, NC, tracker, target, boxes=boxes, cylinders=cylinders, arena=arena)


def test_coverage_equals_exact_area_of_disjoint_footprints():
    boxes = [(-2.0, -2.0, 0.3, 2.0, 1.0, 1.0), (2.5, 2.0, -1.0, 1.5, 0.8, 2.0), (-3.0, 3.0, 0.0, 1.0, 3.0, 1.0)]
    cyls = [(2.0, -2.5, 0.7, 2.0), (0.0, 0.5, 0.4, 1.0)]
    lay = _layout(boxes, cyls)
    exact = (sum(b[3] * b[4] for b in boxes) + sum(math.pi * c[2] ** 2 for c in cyls)) / 100.0
    got = S.coverage(lay, (10.0, 10.0), cell_m=0.01)
    assert abs(got - exact) < 2e-3, (got, exact)
    assert S.coverage(_layout(), (10.0, 10.0)) == 0.0  # walls are not floor coverage


def _mj_blocked(m, d, idx, a, b):
    """mj_ray 5 cm above the floor from a towards b (target moved away): an obstacle or wall
    closer than |b - a|."""
    vec = np.array([b[0] - a[0], b[1] - a[1], 0.0])
    L = float(np.linalg.norm(vec))
    gid = np.zeros(1, np.int32)
    t = mujoco.mj_ray(m, d, np.array([a[0], a[1], 0.05]), vec / L, np.array([1, 0, 0, 0, 0, 0], np.uint8), 1,
                      idx.tracker_body, gid)
    return 0 <= t <= L


def test_segment_blocked_matches_mj_ray_on_cluttered_layouts():
    rng = np.random.default_rng(0)
    n_checked = n_blocked = 0
    for name in ("garden", "urban_city"):  # walls / open, boxes of random and aligned yaw, cylinders
        fam = scenes.load_family(protocols.family_path("cluttered_v2", name))
        slots = fam.slot_counts()
        m, idx = build_model(slots["box"], slots["cylinder"])
        lays = jax.device_get(jax.vmap(lambda k, fam=fam, slots=slots: scenes.sample_layout(
            k, fam, slots["box"], slots["cylinder"]))(jax.random.split(jax.random.PRNGKey(1), 3)))
        hx, hy = fam.arena[0] / 2, fam.arena[1] / 2
        for i in range(3):
            lay = jax.tree_util.tree_map(lambda x, i=i: x[i], lays)
            apply_layout_mujoco(m, lay, idx)
            d = mujoco.MjData(m)
            for _ in range(90):
                a = rng.uniform([-hx, -hy], [hx, hy])
                b = a + rng.uniform(0.5, 7.5) * np.array([math.cos(t := rng.uniform(-np.pi, np.pi)), math.sin(t)])
                if np.any(np.abs(b) > [hx, hy]) or S.inside_obstacles(lay, np.stack([a, b]), walls=True).any():
                    continue
                d.qpos[:] = [a[0], a[1], 0.0, 500.0, 500.0, 0.0]
                mujoco.mj_forward(m, d)
                ref = _mj_blocked(m, d, idx, a, b)
                assert S.segment_blocked(lay, a, b) == ref, (name, i, a, b)
                n_checked += 1
                n_blocked += ref
    assert n_checked > 250 and 0.1 < n_blocked / n_checked < 0.9, (n_checked, n_blocked)


def test_fractions_target_behind_wall_vs_open_floor():
    """A target standing 4 m ahead behind a 3 m tall wall: occluded inside the fan and the
    straight path blocked at the first step; in the open: neither, ever."""
    cfg = E.tiny_config(camera=32, episode_length=40)  # 32 px: the target at 4 m covers > 4 px
    env = TrackingEnv(E.eval_config(cfg, "garage").env)
    nb, nc = env.slots["box"], env.slots["cylinder"]
    wall = scenes.make_layout(nb, nc, (0.0, 0.0, 0.0), (4.0, 0.0, 0.0), boxes=[(2.0, 0.0, 0.0, 0.4, 3.0, 3.0)],
                              arena=(10.0, 10.0))
    open_ = scenes.make_layout(nb, nc, (0.0, 0.0, 0.0), (4.0, 0.0, 0.0), arena=(10.0, 10.0))
    lays = jax.tree_util.tree_map(lambda *x: np.stack(x), wall, open_)
    state0 = jax.vmap(env.reset_with_layout)(jax.random.split(jax.random.PRNGKey(0), 2), lays)
    spec = E.EvalSpec(episodes=2, record=2, target_mode="policy", target_action=actions.STOP)
    res = E.evaluate_family(E.baseline("rule", cfg), "garage", spec, seed_index=0, env_state0=state0)
    tr = res.trace
    one = lambda x, e: jax.tree_util.tree_map(lambda a: a[:, e:e + 1], x)
    lay = lambda e: jax.tree_util.tree_map(lambda a: a[e:e + 1], res.layouts)
    f_wall = S.trace_fractions(one(tr, 0), lay(0), res.target_geom_id)
    f_open = S.trace_fractions(one(tr, 1), lay(1), res.target_geom_id)
    assert f_wall["occluded_in_fan"] > 0 and f_wall["blocked"] > 0 and f_wall["missed_in_fan"] > 0, f_wall
    assert f_open["occluded_in_fan"] == 0 and f_open["blocked"] == 0 and f_open["missed_in_fan"] == 0, f_open
    # by hand: step 0 is in the fan, hidden and blocked behind the wall
    assert np.sum(tr.hit_id[0, 0] == res.target_geom_id) == 0 and np.sum(tr.hit_id[0, 1] == res.target_geom_id) > 0
    assert S.segment_blocked(S._index(res.layouts, 0), tr.tracker_pose[0, 0], tr.target_pose[0, 0])
    np.testing.assert_array_equal(S.valid_steps(np.array([[0, 0], [1, 0], [0, 1], [1, 0]], bool)),
                                  np.array([[1, 1], [1, 1], [0, 1], [0, 0]], bool))


def test_cli_writes_json_with_command_and_rows(tmp_path):
    out = tmp_path / "stats.json"
    rc = S.main(["--protocol", "cluttered_v2", "--families", "garage", "--episodes", "2", "--layouts", "2",
                 "--episode-length", "12", "--camera", "16", "--out", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["command"].startswith("python -m rspt_jax.evaluate.scene_stats --protocol cluttered_v2")
    assert doc["commit"] and doc["date"]
    (row,) = doc["protocols"]["cluttered_v2"]["families"]
    assert set(row) == {f.name for f in dataclasses.fields(S.SceneStats)}
    assert row["family"] == "garage" and row["episodes"] == 2 and 0 < row["steps"] <= 24
    assert 0.1 < row["coverage"] < 0.5 and 0 <= row["sr"] <= 1
