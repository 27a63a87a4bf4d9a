"""Deployment API: same actions as the simulator's policy on recorded frames (RSPT, the image
methods a robot can feed, VT+RL's box); no MJX import; clear refusals of what a robot lacks."""

import dataclasses
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.evaluate import evaluate as E
from rspt_jax.evaluate.deploy import DeployedTracker
from rspt_jax.rl.networks import TrackerNet, TrackerObs
from rspt_jax.sensing import sensing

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
    spec = E.EvalSpec(episodes=2, record=1)
    res = E.evaluate_family(E.from_runner(POLICY_CFG, runner), FAMILY, spec)
    tr = res.trace
    _, sys_, _, _ = E.prepare(E.from_runner(POLICY_CFG, runner), FAMILY, spec)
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


# ----------------------------------------------------------------------------- image and box methods
def _method_cfg(method: str):
    """A tiny run config of ``method``: 16 x 16 camera, 8 x 8 policy image of 3 frames (AD-VAT's
    stack), small image CNN."""
    cfg = E.tiny_config(camera=16, episode_length=20, method=method)
    net = dataclasses.replace(cfg.tracker_net, image_conv_features=(4, 8), image_features=16, image_rnn_features=8)
    return dataclasses.replace(cfg, image_size=8, image_frames=3, tracker_net=net)


def _init_params(cfg):
    """Fresh tracker parameters with the policy head scaled up (as ``tiny_runner``): the greedy
    action then depends visibly on the observation."""
    image = cfg.image
    obs = TrackerObs(vis=jnp.zeros((1, 5)), local_map=None, pred=None,
                     image=None if image is None else jnp.zeros((1, image.size, image.size, image.channels), jnp.uint8),
                     box=jnp.zeros((1, 5)) if cfg.spec.box else None)
    params = TrackerNet(cfg.tracker_net).init(jax.random.PRNGKey(1), obs)
    head = params["params"]["head"]["policy"]
    head["kernel"] = head["kernel"] * 300.0
    return params


def _with_pose(es, pose):
    """One env state with the tracker at ``pose`` (3,) (what the colour of a frame reads)."""
    return es.replace(data=es.data.replace(qpos=es.data.qpos.at[0:3].set(pose)))


@pytest.mark.parametrize("method", ["seg_vt", "advat", "vt_rl"])
def test_deployed_image_and_box_methods_replay_the_simulator_actions(method):
    """Seg+VT+RL (segmentation + depth image, Vis_t), AD-VAT (RGB-D frame stack) and VT+RL (the
    image-space box): a DeployedTracker fed, frame by frame, the simulator's depth, detector box,
    pose and the robot's per-pixel input (a perfect segmenter's classes, the colour frame) builds
    the simulator's policy image and takes the evaluation rollout's actions."""
    cfg = _method_cfg(method)
    m = E.Method(kind="policy", label=method, cfg=cfg, tracker_params=_init_params(cfg), predictor_params={})
    seed = E.family_index(FAMILY, [FAMILY])
    spec = E.EvalSpec(episodes=2, record=2)
    _, sys_, reset, _ = E.prepare(m, FAMILY, spec)
    es0 = reset(jax.random.split(jax.random.split(jax.random.PRNGKey(seed))[0], 2))
    tr = E.evaluate_family(m, FAMILY, spec, env_state0=es0).trace
    env, sensor = sys_.env, sys_.sensor
    K = np.asarray(env.K)
    tracker = DeployedTracker(cfg, m.tracker_params, {})
    assert tracker.image_input == {"seg_vt": "seg", "advat": "rgb", "vt_rl": None}[method]
    frames = jax.jit(jax.vmap(lambda es, pose, d, h: sensing.policy_image(sensor, d, h, _with_pose(es, pose)),
                              in_axes=(None, 0, 0, 0)))
    seg_of = jax.jit(jax.vmap(lambda h: sensing.segmentation(env, h)))
    rgb_of = jax.jit(jax.vmap(lambda es, pose, d, h: env.color(_with_pose(es, pose), d, h), in_axes=(None, 0, 0, 0)))
    T = tr.action.shape[0]
    seen = set()
    for e in range(tr.action.shape[1]):
        es = jax.tree_util.tree_map(lambda x: x[e], es0)
        pose, depth, hit = tr.tracker_pose[:, e], tr.depth[:, e], tr.hit_id[:, e]
        pixels = {}
        if tracker.image_input == "seg":
            pixels = {"seg": np.asarray(seg_of(hit))}
        elif tracker.image_input == "rgb":
            pixels = {"rgb": np.asarray(rgb_of(es, pose, depth, hit))}
        if cfg.image is not None:  # the simulator's image of each frame, and its frame stack
            sim_frames = np.asarray(frames(es, pose, depth, hit))
            k = cfg.image.frames
            padded = np.concatenate([np.zeros((k - 1,) + sim_frames.shape[1:], np.uint8), sim_frames])
        tracker.reset(pose[0])
        for t in range(T):
            bbox = tr.bbox[t, e] if tr.det_found[t, e] else None
            a = tracker.act(depth[t], bbox, pose[t], K, **{n: v[t] for n, v in pixels.items()})
            p = tracker.last_percept
            if cfg.image is not None:
                # the colour is computed in another program than the rollout's (float rounding):
                # its block means may round to a neighbouring uint8; classes and depth are exact
                got, want = np.asarray(p.image, np.int32), np.concatenate(padded[t:t + k], -1).astype(np.int32)
                if cfg.image.kind == "rgbd":
                    np.testing.assert_array_equal(got[..., 3::4], want[..., 3::4])  # depth
                    np.testing.assert_allclose(got, want, atol=1)
                else:
                    np.testing.assert_array_equal(got, want)
            if cfg.spec.box:
                assert bool(p.box[4]) == bool(tr.det_found[t, e])
            assert a == int(tr.action[t, e]), (method, e, t, a, int(tr.action[t, e]))
            seen.add(a)
    assert len(seen) > 1  # not a constant policy: the comparison means something
    assert tr.det_found.any()  # frames with a detection were replayed


@pytest.mark.parametrize("method, why", [("target_mask", "true target mask"), ("e2e", "true target mask"),
                                         ("object_mask", "true label of every object")])
def test_methods_reading_the_true_masks_are_refused(method, why):
    with pytest.raises(ValueError, match=why):
        DeployedTracker(_method_cfg(method), None)


def test_every_image_kind_is_deployable_or_refused():
    from rspt_jax.evaluate import deploy

    assert set(deploy.ROBOT_IMAGE_INPUTS) | set(deploy.NOT_DEPLOYABLE) == set(sensing.IMAGE_KINDS)
    assert not set(deploy.ROBOT_IMAGE_INPUTS) & set(deploy.NOT_DEPLOYABLE)


def test_act_asks_for_the_methods_per_pixel_input():
    cam = 16
    depth, K = np.ones((cam, cam), np.float32), np.eye(3, dtype=np.float32)
    seg_vt = DeployedTracker(_method_cfg("seg_vt"), None)
    with pytest.raises(ValueError, match="needs seg="):
        seg_vt.act(depth, None, np.zeros(3), K)
    with pytest.raises(ValueError, match="does not read rgb="):
        seg_vt.act(depth, None, np.zeros(3), K, seg=np.zeros((cam, cam), np.uint8), rgb=np.zeros((cam, cam, 3)))
    with pytest.raises(ValueError, match="does not read seg="):
        DeployedTracker(POLICY_CFG, None).act(depth, None, np.zeros(3), K, seg=np.zeros((cam, cam), np.uint8))
