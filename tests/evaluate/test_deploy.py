"""Deployment API: same actions as the simulator's policy on recorded frames; no MJX import."""

import os
import subprocess
import sys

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
            "or m == 'rspt_jax.sim.env' or m == 'rspt_jax.control.loop'))")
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
