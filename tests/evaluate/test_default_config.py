"""``config.default_config(camera)``: the default config with an N-pixel camera, the one place the
baselines' commands (``eval.py --camera``, ``scene_stats --camera``, viz's rollout GIF) make it.
Nothing here compiles."""

import dataclasses

import pytest

from rspt_jax.evaluate import eval_cli, scene_stats, viz
from rspt_jax.evaluate import evaluate as E
from rspt_jax.rl import config


def test_default_config_sets_only_the_camera_size():
    base = config.TrainConfig()
    assert config.default_config() == base and config.default_config(None) == base
    cfg = config.default_config(camera=24)
    assert (cfg.env.camera.height, cfg.env.camera.width) == (24, 24)
    assert cfg.env.camera == dataclasses.replace(base.env.camera, height=24, width=24)
    assert dataclasses.replace(cfg, env=base.env) == base
    assert dataclasses.replace(cfg.env, camera=base.env.camera) == base.env


class _Stop(Exception):
    pass


@pytest.fixture
def spy(monkeypatch):
    """Records the ``camera`` of every ``config.default_config`` call; evaluation stops at once."""
    calls = []
    real = config.default_config

    def recording(camera=None):
        calls.append(camera)
        return real(camera=camera)

    def stop(method, *a, **k):
        calls.append(method.cfg.env.camera.height)
        raise _Stop

    monkeypatch.setattr(config, "default_config", recording)
    monkeypatch.setattr(E, "evaluate_family", stop)
    return calls


def test_the_baseline_commands_take_it(spy, monkeypatch):
    monkeypatch.setattr(scene_stats, "layout_coverage", lambda *a: (0.0, 0.0))
    methods = eval_cli.load_methods(eval_cli.parse_args(["--method", "rule", "planner", "--camera", "8"]))
    assert spy == [8] and {m.cfg.env.camera.height for m in methods} == {8}
    spy.clear()
    eval_cli.load_methods(eval_cli.parse_args(["--method", "rule"]))
    assert spy == [None]
    spy.clear()
    with pytest.raises(_Stop):
        scene_stats.family_stats("garage", 1, 0, num_layouts=1, camera=12)
    assert spy == [12, 12]
    spy.clear()
    with pytest.raises(_Stop):
        viz.rollout_gif("unused.gif", family="garage", size=16)
    assert spy == [16, 16]
