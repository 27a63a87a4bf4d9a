"""Controllers behind one interface (rspt_jax/evaluate/controllers.py): a new one is a
register() call, and evaluate.py runs it with no change of its own."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.evaluate import controllers as C
from rspt_jax.evaluate import evaluate as E
from rspt_jax.sim import actions

CFG = E.tiny_config(camera=16, episode_length=6)


def test_the_tables_kinds_are_the_registry():
    assert E.KINDS == tuple(C.CONTROLLERS) and set(E.BASELINES) == {"rule", "planner"}
    assert E.BASELINE_LABELS == {"rule": "VT+Rule", "planner": "VT+Planner"}
    assert C.get("policy").trained and not C.get("rule").trained
    assert C.get("rule").needs_bbox and not C.get("planner").needs_bbox
    with pytest.raises(ValueError, match="registered already"):
        C.register(C.get("rule"))
    with pytest.raises(ValueError, match="must be one of"):
        C.get("nope")


def test_a_toy_controller_registered_in_a_test_runs_through_evaluate():
    """A controller that counts its steps in its memory and turns left on even steps, right on
    odd ones: registered here, evaluated by evaluate_family, its actions and memory come back."""

    def build(sys, sample):
        def init(n):
            return jnp.zeros(n, jnp.int32)

        def act(params, ctrl, percept, det, env_state, key):
            assert params is None and det is not None  # a baseline that asked for the bbox
            a = jnp.where(ctrl % 2 == 0, actions.TURN_LEFT, actions.TURN_RIGHT).astype(jnp.int32)
            return ctrl + 1, a

        return init, act

    toy = C.register(C.Controller("toy", "Toy", trained=False, needs_bbox=True, build=build,
                                  reaches=lambda cfg: {"depth": False, "pose": False}))
    try:
        m = E.Method(kind="toy", label=toy.label, cfg=CFG)
        res = E.evaluate_family(m, "garage", E.EvalSpec(episodes=2, record=1))
        acts = np.asarray(res.trace.action)[:, 0]
        expect = np.where(np.arange(len(acts)) % 2 == 0, actions.TURN_LEFT, actions.TURN_RIGHT)
        np.testing.assert_array_equal(acts, expect)
        assert E.noise_reaches(m) == {"depth": False, "pose": False}
        # turning on the spot: the tracker stays where it spawned
        pose = np.asarray(res.trace.tracker_pose)[:, 0]
        assert np.abs(pose[:, :2] - pose[0, :2]).max() < 0.05
    finally:
        C.CONTROLLERS.pop("toy")
    assert "toy" not in C.CONTROLLERS and jax is not None


def test_no_noise_why_is_a_function_of_the_config():
    """Why a noise switch cannot reach a method comes from its controller, for its config: eval.py's
    message has no per-method case of its own (a toy controller's reason reaches it unchanged)."""
    import dataclasses

    from rspt_jax.cli_style import UsageError
    from rspt_jax.evaluate import eval_cli as EC
    from rspt_jax.rl import config

    cfg = config.TrainConfig()
    policy = C.get("policy").no_noise_why
    assert policy(dataclasses.replace(cfg, method="e2e")) == (
        "reads only its policy image (rendered at the true pose), no pose estimate")
    assert policy(dataclasses.replace(cfg, method="vist", gt_target=True)) == (
        "sees the ground-truth target and no depth-based map or predictor")
    assert policy(dataclasses.replace(cfg, method="seg_vt")) == policy(cfg)  # reads Vis_t: not image-only

    def message(m, where, **flags):
        with pytest.raises(UsageError) as e:
            EC._check_noise(m, flags.get("depth", False), flags.get("pose", False), flags.get("table", False), where)
        return str(e.value)

    assert message(E.baseline("rule", cfg), "VT+Rule", depth=True) == (
        "--depth-noise cannot change VT+Rule: VT+Rule steers on the bbox of the target mask only; drop "
        "--depth-noise for it or evaluate --method planner / a checkpoint")
    e2e = E.Method("policy", "e2e_run", dataclasses.replace(cfg, method="e2e"), tracker_params={})
    assert message(e2e, "runs/e2e", table=True) == (
        "--noise-table cannot change e2e_run: runs/e2e reads only its policy image (rendered at the true pose), "
        "no pose estimate; drop --noise-table for it")
    gt = E.Method("policy", "gt", dataclasses.replace(cfg, method="vist", gt_target=True), tracker_params={})
    assert message(gt, "runs/gt", depth=True) == (
        "--depth-noise cannot change gt: runs/gt sees the ground-truth target and no depth-based map or predictor; "
        "drop --depth-noise for it")

    toy = C.register(C.Controller("toy", "Toy", trained=False, needs_bbox=False, build=None,
                                  reaches=lambda c: {"depth": False, "pose": c.gt_target},
                                  no_noise_why=lambda c: f"reads camera {c.env.camera.width} px only"))
    try:
        assert message(E.Method("toy", "Toy", cfg), "Toy", depth=True).startswith(
            f"--depth-noise cannot change Toy: Toy reads camera {cfg.env.camera.width} px only; drop --depth-noise")
    finally:
        C.CONTROLLERS.pop("toy")
