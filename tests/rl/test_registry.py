"""The method and predictor registries (rspt_jax/methods.py, rspt_jax/predict/registry.py): a method
and a predictor added in this file, as README's "Extending" recipes do, train one update through
the real training program and evaluate; nothing else in the package names them.

The toy method reads the map and the prediction but not Vis_t (a combination no built-in method
has); the toy predictor is the constant-velocity filter under a new kind, without parameters.
Sizes: ``evaluate.tiny_config`` (16 x 16 camera, 2 envs x 4 steps, 30-step episodes).
"""

import dataclasses

import jax
import numpy as np
import pytest

from rspt_jax import methods
from rspt_jax.evaluate import evaluate as E
from rspt_jax.predict import kf_predict, registry
from rspt_jax.predict.mdn import Predictor
from rspt_jax.rl import config, loop

FAMILY = "garage"


def make_toy_predictor(cfg) -> Predictor:
    def predict(params, grid_map, history, history_mask):
        del params, grid_map
        return kf_predict(cfg, history, history_mask)

    return Predictor(config=cfg, init=lambda key: {}, predict=predict)


@pytest.fixture
def toy(monkeypatch):
    spec = methods.MethodSpec("toy", "Toy", vis=False, map=True, pred=True)
    monkeypatch.setitem(methods.METHODS, spec.name, spec)
    pred = registry.PredictorSpec("toy_cv", "Toy CV", make_toy_predictor, trainable=False, reads_map=False)
    monkeypatch.setitem(registry.PREDICTORS, pred.kind, pred)
    base = E.tiny_config()
    return dataclasses.replace(base, method="toy", predictor=dataclasses.replace(base.predictor, kind="toy_cv"))


def test_registered_method_trains_one_update_and_evaluates(toy):
    cfg = toy
    config.validate(cfg)
    assert "toy (Toy: map + prediction)" in methods.method_help()
    net = cfg.tracker_net
    assert (net.use_vis, net.use_map, net.use_pred, net.image_kind) == (False, True, True, "")
    # the map reaches it (depth and pose noise), its predictor reads no map
    assert cfg.noise_reaches == {"depth": True, "pose": True}

    _, init, update = loop.make_train(cfg)
    runner = jax.jit(init)(jax.random.PRNGKey(0))
    assert runner.predictor.params == {}
    new, metrics = jax.jit(update)(runner)
    assert int(new.update) == 1
    assert all(np.isfinite(np.asarray(v)).all() for v in metrics.values())
    assert not any(k.startswith("predictor/") for k in metrics)  # not trainable: no predictor step
    moved = jax.tree_util.tree_map(lambda a, b: not np.array_equal(np.asarray(a), np.asarray(b)),
                                   runner.tracker.params, new.tracker.params)
    assert any(jax.tree_util.tree_leaves(moved)), "the tracker did not train"

    res = E.evaluate_family(E.from_runner(cfg, new), FAMILY, E.EvalSpec(episodes=2))
    assert res.summary.num_episodes == 2
    assert 1 <= res.summary.el <= cfg.env.episode_length and np.isfinite(res.summary.ar)


def test_unregistered_names_are_refused():
    with pytest.raises(ValueError, match="--method must be one of"):
        config.validate(dataclasses.replace(E.tiny_config(), method="nope"))
    with pytest.raises(ValueError, match="kind must be one of"):
        dataclasses.replace(E.tiny_config().predictor, kind="nope")
