"""The trajectory-prediction experiment: scripted follower and a tiny end-to-end run."""

import json
import math

import numpy as np
import pytest

from rspt_jax.evaluate import prediction as E
from rspt_jax.sim import actions as A


def _act(x, y):
    return int(E.follower_action(np.array([x, y], np.float32)))


def test_follower_straight_ahead():
    assert _act(5.0, 0.0) == A.FORWARD            # far ahead -> forward
    assert _act(1.0, 0.0) == A.BACKWARD           # too close -> backward
    assert _act(2.0, 0.1) == A.STOP               # in the 1.5-2.5 m band, aligned -> stop


def test_follower_turns_towards_the_target():
    assert _act(4.0, 2.0) == A.LEFT_FORWARD       # far, ~27 deg left -> arc left
    assert _act(4.0, -2.0) == A.RIGHT_FORWARD
    assert _act(0.5, 3.0) == A.TURN_LEFT          # ~80 deg left -> turn in place
    assert _act(-2.0, -0.5) == A.TURN_RIGHT       # behind, slightly right
    assert _act(1.0, 0.8) == A.TURN_LEFT          # close and off-axis: turn, don't back up


def test_follower_is_batched():
    rel = np.array([[5.0, 0.0], [1.0, 0.0], [0.5, 3.0]], np.float32)
    np.testing.assert_array_equal(np.asarray(E.follower_action(rel)),
                                  [A.FORWARD, A.BACKWARD, A.TURN_LEFT])


def test_path_bends_measures_the_turn_between_a_futures_first_and_last_step():
    straight = np.stack([np.arange(5.0) * 0.1, np.zeros(5)], -1)            # along x
    corner = np.array([[0, 0], [0.1, 0], [0.2, 0], [0.2, 0.1], [0.2, 0.2]])  # x, then y: 90 deg
    back = np.array([[0, 0], [0.1, 0], [0.15, 0], [0.1, 0], [0.0, 0]])       # reverses: 180 deg
    still = np.zeros((5, 2))                                                 # not moving: left out
    out = E.path_bends(np.stack([straight, corner, back, still]).astype(np.float32))
    assert out["turn_deg_median"] == pytest.approx(90.0, abs=1e-3)          # of 0, 90, 180
    assert out["turn_over_45"] == pytest.approx(2 / 3)
    assert out["turn_windows"] == 3
    assert E.path_bends(still[None])["turn_deg_median"] is None        # nothing moves
    assert E.path_bends(corner[None, :2].astype(np.float32))["turn_deg_median"] is None  # F = 2: no bend to see


@pytest.mark.slow
def test_tiny_end_to_end(tmp_path):
    cfg = E.ExperimentConfig(num_envs=2, train_envs=3, steps=40, train_updates=20, batch=32, nav_goal="hide",
                             families=("garage",), eval_chunk=128, log_every=10)
    res = E.run(cfg, out_dir=str(tmp_path), log=lambda s: None)
    fam = res["families"]["garage"]
    for m in E.METHODS:
        assert fam[m]["n"] > 0
        for k in E.METRICS:
            assert math.isfinite(fam[m][k]), (m, k, fam[m][k])
            assert math.isfinite(res["average"][m][k])
        assert fam[m]["ade"] >= 0 and fam[m]["min_fde"] >= 0
    # single-component predictors: the best of the component means is the mode
    for m in ("kf", "regression"):
        assert fam[m]["min_fde_comp"] == pytest.approx(fam[m]["fde"], rel=1e-5)
    with open(tmp_path / "metrics.json") as fh:
        saved = json.load(fh)
    assert set(saved["families"]["garage"]) == set(E.METHODS)
    # the record says what the rollouts ran with: the training family, the camera, the map's rule
    assert saved["env_config"]["nav_goal"] == "hide"
    # the training rollout has --train-envs envs, the held-out ones --num-envs (one window per env and step)
    assert saved["rollouts"][cfg.train_family]["windows"] == 3 * cfg.steps
    assert saved["rollouts"]["garage"]["windows"] == 2 * cfg.steps
    for st in saved["rollouts"].values():  # how the futures bend, for every rollout
        assert st["turn_windows"] >= 0 and {"turn_deg_median", "turn_over_45"} <= set(st)
    assert saved["env_config"]["family"] == cfg.train_family and saved["env_config"]["camera"]["height"] == cfg.camera
    assert saved["perception_config"]["history_length"] == cfg.history_len
    assert "map_excludes_target" in saved["perception_config"]
    assert "| MDN-RNN |" in res["markdown"]


@pytest.mark.parametrize("flags, says", [(["--nav-goal", "behind"], "--nav-goal"),
                                         (["--train-envs", "0"], "--train-envs must be at least 1"),
                                         (["--families"], "--families is empty"),
                                         (["--out-dir", "/proc/no/such/dir"], "cannot write --out-dir")])
def test_bad_flags_get_one_line_before_anything_runs(flags, says, capsys):
    argv = ["--num-envs", "1", "--steps", "45", "--train-updates", "2", "--families", "garage"]  # tiny, should a check go
    assert E.main(argv + ["--out-dir", "/nonexistent/never-written"] * ("--out-dir" not in flags) + flags) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and "\n" not in err and err.startswith(E.PROG)


def test_the_config_checks_its_sizes_without_the_command_line():
    for bad in ({"num_envs": 0}, {"train_envs": 0}, {"future_len": 0}, {"nav_goal": "behind"}, {"families": ()}):
        with pytest.raises(ValueError):
            E.ExperimentConfig(**bad)
