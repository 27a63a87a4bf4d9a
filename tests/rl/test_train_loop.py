"""A short CPU training run learns: the tracker's mean per-step reward rises.

Scripted navigating target (no adversary), VisT tracker (small net), KF predictor (no MDN
compile). One jitted ``update`` for the module; tests/runs/test_checkpoint.py uses the same
config so the persistent compilation cache serves both.
"""

import jax
import numpy as np
import pytest

from rspt_jax.predict import PredictorConfig
from rspt_jax.rl.config import TrainConfig
from rspt_jax.rl.loop import make_train
from rspt_jax.rl.ppo import PPOConfig
from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.env import EnvConfig

# tiny_config()'s update runs for longer than it compiles here (tests/conftest.py, _optimized_module)
pytestmark = pytest.mark.optimized

NUM_UPDATES = 80
WINDOW = 10


def learn_config() -> TrainConfig:
    # == test_checkpoint.tiny_config() (shared compiled program)
    p = PPOConfig(learning_rate=1e-3, ent_coef=0.01, num_epochs=4, num_minibatches=4)
    return TrainConfig(env=EnvConfig(target_mode="navigate", camera=CameraConfig(height=16, width=16)),
                       method="vist", adversarial=False, predictor=PredictorConfig(kind="kf"),
                       num_envs=32, rollout_steps=16, predictor_batch=16, tracker_ppo=p, target_ppo=p,
                       seed=0)


@pytest.fixture(scope="module")
def curve():
    cfg = learn_config()
    _, init, update = make_train(cfg)
    step = jax.jit(update, donate_argnums=0)
    runner = jax.jit(init)(jax.random.PRNGKey(cfg.seed))
    history = []
    for _ in range(NUM_UPDATES):
        runner, m = step(runner)
        history.append({k: float(v) for k, v in jax.device_get(m).items()})
    return cfg, runner, history


def test_metrics_are_finite_and_counted(curve):
    cfg, runner, history = curve
    assert int(runner.update) == NUM_UPDATES
    assert float(runner.env_steps) == NUM_UPDATES * cfg.steps_per_update
    for m in history:
        assert all(np.isfinite(v) for v in m.values()), m
    assert "target/total_loss" not in history[0]  # scripted target: no target PPO
    assert sum(m["episodes"] for m in history) > 0


def test_tracker_reward_improves(curve):
    _, _, history = curve
    r = np.array([m["step/reward_tracker"] for m in history])
    first, last = r[:WINDOW].mean(), r[-WINDOW:].mean()
    print("reward/step per update:", np.round(r, 2).tolist())
    print(f"reward/step first {WINDOW}: {first:.3f}  last {WINDOW}: {last:.3f}")
    assert last > first + 0.15, (first, last, np.round(r, 3).tolist())
    # the policy sharpens (entropy of the 7-way categorical falls from ~ln 7 = 1.95)
    ent = np.array([m["tracker/entropy"] for m in history])
    assert ent[-WINDOW:].mean() < ent[:WINDOW].mean() - 0.05
