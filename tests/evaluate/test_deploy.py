"""Deployment API: same actions as the simulator's policy on recorded frames; no MJX import."""

import os
import subprocess
import sys

import jax
import numpy as np

from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate.deploy import DeployedTracker

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FAMILY = "garage"
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_helpers import POLICY_CFG, tiny_runner  # noqa: E402


def test_deploy_module_imports_no_mjx():
    code = ("import sys; import rspt_jax.evaluate.deploy; "
            "print(sorted(m for m in sys.modules if m == 'mujoco.mjx' or m.startswith('mujoco.mjx.') "
            "or m == 'rspt_jax.sim.env' or m == 'rspt_jax.rl.loop'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
                         env=dict(os.environ, JAX_PLATFORMS="cpu"))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def test_deployed_tracker_replays_the_simulator_actions():
    runner = tiny_runner()
    res = E.evaluate_family(E.from_runner(POLICY_CFG, runner), FAMILY, 2, E.family_index(FAMILY, [FAMILY]), record=1)
    tr = res.trace
    _, sys_, _, _ = E.prepare(E.from_runner(POLICY_CFG, runner), FAMILY, record=1)
    K = np.asarray(sys_.env.K)
    tracker = DeployedTracker.from_runner(POLICY_CFG, runner)
    T = tr.action.shape[0]
    seen = set()
    for e in range(tr.action.shape[1]):
        tracker.reset(tr.tracker_pose[0, e])
        for t in range(T):
            bbox = tr.bbox[t, e] if tr.det_found[t, e] else None
            a = tracker.act(tr.depth[t, e], bbox, tr.tracker_pose[t, e], K)
            p = tracker.last_percept
            np.testing.assert_allclose(np.asarray(p.vis[:2]), tr.target_est[t, e], atol=1e-5)
            np.testing.assert_allclose(np.asarray(p.local_map), tr.local_map[t, e], atol=1e-5)
            assert a == int(tr.action[t, e]), (e, t, a, int(tr.action[t, e]))
            seen.add(a)
    assert len(seen) > 1  # not a constant policy: the comparison means something
    assert tr.det_found.any()  # frames with a detection were replayed


def test_from_checkpoint_of_an_export_acts_like_the_runner(tmp_path):
    """A policy export on disk gives the tracker the runner gives: same parameters, same
    actions and logits on the same frames."""
    from rspt_jax.runs import policy_export as pe
    from rspt_jax.sim.camera import intrinsics

    runner = tiny_runner()
    pe.export_policy(str(tmp_path / "policy"), POLICY_CFG, runner)
    loaded = DeployedTracker.from_checkpoint(str(tmp_path))
    direct = DeployedTracker.from_runner(POLICY_CFG, runner)
    for a, b in zip(jax.tree_util.tree_leaves(loaded.tracker_params), jax.tree_util.tree_leaves(direct.tracker_params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    cam = POLICY_CFG.env.camera
    K = intrinsics(cam)
    rng = np.random.default_rng(0)
    for t in range(3):
        depth = rng.uniform(0.5, 8.0, (cam.height, cam.width)).astype(np.float32)
        bbox = None if t == 1 else np.array([4.0, 5.0, 9.0, 12.0], np.float32)
        pose = np.array([0.3 * t, -0.2 * t, 0.1 * t], np.float32)
        assert loaded.act(depth, bbox, pose, K) == direct.act(depth, bbox, pose, K)
        np.testing.assert_allclose(np.asarray(loaded.last_logits), np.asarray(direct.last_logits), atol=1e-6)
