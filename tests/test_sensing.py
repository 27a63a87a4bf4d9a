"""The sensing environment (rspt_jax/sensing/sensing.py) against its pieces composed by hand.

The reference below is written out of the primitives (``TrackingEnv.reset / step /
auto_reset / render``, ``perception.init / step``) in the order the training loop ran them
before the sensing layer existed: env step, auto-reset, perception memory cleared where the
episode ended, render, perceive with ``split(key, N)``. Sensing must give the same arrays
bit for bit, with and without the auto-reset. Episodes of 2 steps make the auto-reset happen
inside the 4 steps; 2 envs, a 16 x 16 camera.

The loop, evaluation and prediction tests (tests/rl, tests/evaluate) keep pinning what
their callers compute; tests/evaluate/test_deploy.py that the deployment API (which imports
the observation types) imports no MJX.
"""

import ast
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.perception import gridmap
from rspt_jax.perception import pipeline as perception
from rspt_jax.sensing import sensing
from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.env import EnvConfig, TrackingEnv

N, STEPS = 2, 4
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _sensor() -> sensing.Sensor:
    env = TrackingEnv(EnvConfig(target_mode="navigate", episode_length=2, camera=CameraConfig(height=16, width=16)))
    return sensing.Sensor(env=env, perception=perception.PerceptionConfig())


def _reference(sensor: sensing.Sensor, auto_reset: bool):
    """``run(env_keys, k_p, keys, actions)``: (N,)-batched first state and the scan of steps."""
    env, pcfg = sensor.env, sensor.perception

    def perceive_all(p_state, es, key):
        def one(p, s, k):
            depth, hit_id = env.render(s)
            return perception.step(pcfg, env.K, env.target_geom_id, p, k, depth, hit_id, s.data.qpos[0:3])

        return jax.vmap(one)(p_state, es, jax.random.split(key, N))

    def fresh(es):
        return jax.vmap(lambda s: perception.init(pcfg, s.data.qpos[0:3]))(es)

    def run(env_keys, k_p, keys, actions):
        es = jax.vmap(env.reset)(env_keys)
        p_state, percept = perceive_all(fresh(es), es, k_p)

        def body(carry, xs):
            es, p_state = carry
            key, action = xs
            stepped = jax.vmap(env.step)(es, action)
            if auto_reset:
                es = jax.vmap(env.auto_reset)(stepped)
                d = stepped.done
                p_state = jax.tree_util.tree_map(
                    lambda a, b: jnp.where(d.reshape((N,) + (1,) * (a.ndim - 1)), a, b), fresh(es), p_state)
            else:
                es = stepped
            p_state, percept = perceive_all(p_state, es, key)
            return (es, p_state), (es, p_state, percept, stepped)

        _, steps = jax.lax.scan(body, (es, p_state), (keys, actions))
        return (es, p_state, percept), steps

    return run


def _sensing(sensor: sensing.Sensor, auto_reset: bool):
    def run(env_keys, k_p, keys, actions):
        state = sensing.reset(sensor, env_keys, k_p)

        def body(state, xs):
            key, action = xs
            nxt, stepped = sensing.step(sensor, state, action, key, auto_reset=auto_reset)
            return nxt, (nxt.env, nxt.percept_state, nxt.percept, stepped)

        _, steps = jax.lax.scan(body, state, (keys, actions))
        return (state.env, state.percept_state, state.percept), steps

    return run


def _inputs():
    k = jax.random.PRNGKey(11)
    k_env, k_p, k_steps, k_act = jax.random.split(k, 4)
    actions = jax.random.randint(k_act, (STEPS, N, 2), 0, 7)
    return jax.random.split(k_env, N), k_p, jax.random.split(k_steps, STEPS), actions


def _as_read(tree):
    """Grid maps as they read (``gridmap.observed`` and the log-odds of the observed cells), so that
    a lazily cleared grid (``gridmap.reset_map``) and a zero-filled one compare equal."""
    def canon(g):
        obs = gridmap.observed(g)
        return g.replace(logodds=jnp.where(obs, g.logodds, 0.0), stamp=jnp.where(obs, 0, -1),
                         epoch=jnp.zeros_like(g.epoch))

    return jax.tree_util.tree_map(lambda x: canon(x) if isinstance(x, gridmap.GridMapState) else x, tree,
                                  is_leaf=lambda x: isinstance(x, gridmap.GridMapState))


def _assert_same(a, b):
    a, b = _as_read(a), _as_read(b)
    la, ta = jax.tree_util.tree_flatten_with_path(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for (path, x), y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=jax.tree_util.keystr(path))


@pytest.mark.parametrize("auto_reset", [True, False])
def test_step_is_the_primitives_composed_by_hand(auto_reset):
    sensor = _sensor()
    args = _inputs()
    # one program: both paths side by side (one compile per case)
    got, want = jax.jit(lambda *a: (_sensing(sensor, auto_reset)(*a), _reference(sensor, auto_reset)(*a)))(*args)
    _assert_same(got, want)
    stepped = got[1][3]
    done = np.asarray(stepped.done)
    t_after = np.asarray(got[1][0].t)
    if auto_reset:
        assert done[1].all() and done[3].all() and not done[0].any()  # episodes of 2 steps
        # the finished episode's last frame is kept in ``stepped``; the state goes on fresh
        np.testing.assert_array_equal(np.asarray(stepped.t[1]), [2, 2])
        np.testing.assert_array_equal(t_after[1], [0, 0])
        # a fresh episode's history is empty but for the first frame's detection
        assert np.asarray(got[1][2].history_mask[1])[:, :-1].sum() == 0
    else:
        np.testing.assert_array_equal(t_after[:, 0], [1, 2, 3, 4])


def test_reset_where_takes_fresh_rows_where_done():
    done = jnp.array([True, False, True])
    fresh = {"a": jnp.ones((3, 2, 2)), "b": jnp.full((3,), 7)}
    old = {"a": jnp.zeros((3, 2, 2)), "b": jnp.zeros((3,), jnp.int32)}
    out = sensing.reset_where(done, fresh, old)
    np.testing.assert_array_equal(out["a"][:, 0, 0], [1, 0, 1])
    np.testing.assert_array_equal(out["b"], [7, 0, 7])


def _rspt_imports(path: str) -> set[str]:
    tree = ast.parse(open(os.path.join(ROOT, path)).read())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            mods.add(node.module + "".join(f".{a.name}" for a in node.names if node.module == "rspt_jax"))
        elif isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
    return {m for m in mods if m.startswith("rspt_jax")}


def test_layers_sensing_sits_below_rl_and_observation_below_everything():
    """docs/design.md: sim -> perception -> predict -> sensing -> rl -> runs -> evaluate -> bench
    (every module: tests/test_layering.py)."""
    above = ("rspt_jax.rl", "rspt_jax.runs", "rspt_jax.evaluate", "rspt_jax.bench")
    assert not [m for m in _rspt_imports("rspt_jax/sensing/sensing.py") if m.startswith(above)]
    assert _rspt_imports("rspt_jax/sensing/observation.py") == set()
    for lower in ("sim", "perception", "predict"):
        for name in os.listdir(os.path.join(ROOT, "rspt_jax", lower)):
            if name.endswith(".py"):
                assert not [m for m in _rspt_imports(f"rspt_jax/{lower}/{name}") if m.startswith("rspt_jax.sensing")], name


def test_step_keeps_the_profiler_stage_scopes():
    """rspt_jax/bench/profile.py maps kernels to stages by these named scopes: each names
    ops of the lowered step (render and perception run under vmap: ``vmap(render)/...``)."""
    import re

    from rspt_jax.bench.profile import STAGES

    sensor = _sensor()
    env_keys, k_p, keys, actions = _inputs()
    state = jax.eval_shape(lambda: sensing.reset(sensor, env_keys, k_p))
    text = jax.jit(lambda s, a, k: sensing.step(sensor, s, a, k)).lower(state, actions[0], keys[0]).as_text(
        debug_info=True)
    parts = {re.sub(r"^vmap\((.*)\)$", r"\1", part)
             for name in re.findall(r'loc\("([^"]*)"', text) for part in name.split("/")}
    scopes = ("physics", "reset", "render", "perception")
    assert set(scopes) <= set(STAGES)
    assert set(scopes) <= parts, sorted(set(scopes) - parts)


def test_gt_occlusion_withholds_a_hidden_target():
    """--gt-target --gt-occlusion: the true position while a target pixel is in the image; a
    target in the fan but behind a wall is not found (without --gt-occlusion it is)."""
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "sim"))
    import sim_helpers as H

    j = H.get_env("policy", 16)
    wall = (2.0, 0.0, 0.0, 0.4, 3.0, 3.0)  # x, y, yaw, size_x, size_y, height: across the line of sight
    hidden = H.layout(tracker=(0.0, 0.0, 0.0), target=(4.0, 0.0, 0.0), boxes=[wall])
    seen = H.layout(tracker=(0.0, 0.0, 0.0), target=(4.0, 0.0, 0.0))
    state = H.reset_batch(j, [hidden, seen])
    _, hit_id = j.render(state)
    gid = j.env.target_geom_id
    for i, visible in ((0, False), (1, True)):
        s = H.index(state, i)
        rel, found = sensing.gt_detection(j.env.cfg, s)
        assert bool(found)  # in the fan either way
        np.testing.assert_allclose(np.asarray(rel), [4.0, 0.0], atol=1e-4)
        _, found_occ = sensing.gt_detection(j.env.cfg, s, hit_id[i], gid)
        assert bool(found_occ) is visible, i
        assert bool(np.any(np.asarray(hit_id[i]) == gid)) is visible
    # and through the sensing step's perception: the flag reaches what the policy sees
    for occ, expect in ((True, [False, True]), (False, [True, True])):
        sensor = sensing.Sensor(env=j.env, gt_target=True, gt_occlusion=occ)
        p = sensing.init_memory(sensor, state)
        _, percept = jax.jit(lambda p, s, k, sensor=sensor: sensing.perceive_batch(sensor, p, s, k))(
            p, state, jax.random.PRNGKey(0))
        assert [bool(f) for f in np.asarray(percept.found)[:2]] == expect, occ



def _old_detections(sensor: sensing.Sensor, frame, key, noisy: bool = False):
    """Evaluation's detections before the sensing step kept them: the box source run a second time
    on the kept frame, with sensing's key convention re-derived (env ``i``: ``split(key, N)[i]``,
    then the perception stage's detector key ``split(k, 3)[2]``). ``noisy``: on the depth the
    perception stage saw instead (its depth noise), as its localisation did."""
    from rspt_jax.perception import localize

    depth, hit_id = frame
    cfg = sensor.perception.localize.detector

    def one(k, d, h):
        if noisy:
            d = perception.noisy_depth(sensor.perception, k, d)
        return localize.mask_bbox_source(jax.random.split(k, 3)[2], d, h, sensor.env.target_geom_id, cfg)

    return jax.vmap(one)(jax.random.split(key, depth.shape[0]), depth, hit_id)


def _detection_sensors():
    from rspt_jax.evaluate import protocols
    from rspt_jax.perception import localize, noise

    base = _sensor()
    assert not base.perception.depth_noise.enabled
    dimp = protocols.CLUTTERED_DETECTOR  # min_visible_fraction > 0: the detector reads depth
    # a threshold the strong depth noise below moves frames across (a fraction about 1 unoccluded)
    strict = localize.DetectorConfig(min_visible_fraction=1.0)
    assert localize.source_reads_depth(dimp) and localize.source_reads_depth(strict)
    assert not localize.source_reads_depth(localize.DetectorConfig(noise_enabled=True))

    def sensor(detector, depth_noise=noise.DepthNoiseConfig(), **kw):
        return sensing.Sensor(env=base.env, perception=perception.PerceptionConfig(
            localize=localize.LocalizeConfig(detector=detector), depth_noise=depth_noise), **kw)

    return {
        "dimp": sensor(dimp),
        "strict_depth_noise": sensor(strict, noise.DepthNoiseConfig(enabled=True, disparity_sigma=20.0)),
        "gt_occlusion": sensor(dimp, gt_target=True, gt_occlusion=True),
    }


# the detection the localisation used (dimp; strict_depth_noise: the detector reads the noise-free
# frame, which the strong depth noise would change; gt_occlusion: the pipeline localises nothing). A jittering detector that does not read depth gives the same box from
# noisy and clean depth, so such a case could not tell the two paths apart; it is not run.
@pytest.mark.parametrize("name", ["dimp", "strict_depth_noise", "gt_occlusion"])
def test_kept_detection_is_the_frames_detection_bit_for_bit(name):
    """``keep_frame`` keeps, beside the frame, the detector's box of it (``SenseState.detection``):
    the same arrays evaluation computed by running the box source again on the frame, under the
    noise switches and with the ground-truth target."""
    sensor = _detection_sensors()[name]
    env_keys, k_p, keys, actions = _inputs()

    def run(env_keys, k_p, keys, actions):
        state = sensing.start(sensor, jax.vmap(sensor.env.reset)(env_keys), k_p, keep_frame=True)

        def body(state, xs):
            key, action = xs
            nxt, _ = sensing.step(sensor, state, action, key, keep_frame=True)
            return nxt, (nxt.detection, _old_detections(sensor, nxt.frame, key),
                         _old_detections(sensor, nxt.frame, key, noisy=True).found, nxt.percept.found)

        _, steps = jax.lax.scan(body, state, (keys, actions))
        return (state.detection, _old_detections(sensor, state.frame, k_p)), steps

    (det0, old0), (dets, olds, noisy_found, found) = jax.jit(run)(env_keys, k_p, keys, actions)
    _assert_same(det0, old0)
    _assert_same(dets, olds)
    kept, noisy_found, found = (np.asarray(x) for x in (dets.found, noisy_found, found))
    assert kept.any(), "the target is never detected: the comparison shows nothing"
    if name == "strict_depth_noise":
        assert (noisy_found != kept).any(), "the depth noise never changes the detection: nothing is shown"
    if name != "gt_occlusion":  # the percept is localised from the detector's box of the frame
        assert not (found & ~kept).any()
    if name == "strict_depth_noise":  # the depth noise does not reach the detector (an RGB tracker)
        assert (found != noisy_found).any()


def test_without_keep_frame_nothing_is_kept():
    sensor = _sensor()
    env_keys, k_p, keys, actions = _inputs()
    state = jax.eval_shape(lambda: sensing.reset(sensor, env_keys, k_p))
    assert state.frame is None and state.detection is None
    nxt, _ = jax.eval_shape(lambda s: sensing.step(sensor, s, actions[0], keys[0]), state)
    assert nxt.frame is None and nxt.detection is None
