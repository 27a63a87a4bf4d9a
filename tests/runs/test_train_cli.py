"""train.py's resume hints: one command line (``train_cli._resume_command``) in every message
that tells how to resume (non-finite stop, out of memory, interrupt); --init-from's networks.
Nothing here compiles."""

import inspect
import os

import pytest

from rspt_jax.rl.config import TrainConfig
from rspt_jax.runs import train_cli

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def test_resume_command_spells_the_command():
    assert train_cli._resume_command("train.py", "runs/a") == "python train.py --resume runs/a"
    assert train_cli._resume_command("rspt-train", "runs/a") == "rspt-train --resume runs/a"


def test_messages_keep_their_text():
    assert train_cli._last("runs/a", 8) == "runs/a/checkpoints/8 (resume with: python train.py --resume runs/a)"
    assert train_cli._last("runs/a", None, "rspt-train") == "none (start again)"
    msg = train_cli._nonfinite_message(5, "loss", TrainConfig(), "runs/a", 4, "rspt-train")
    assert msg.startswith("rspt-train: non-finite values at update 5 (loss); stopped without saving this state. "
                          "Resume from the last good checkpoint (runs/a/checkpoints/4) with a lower learning rate: "
                          "rspt-train --resume runs/a --tracker-ppo.learning-rate "), msg


def test_every_resume_hint_is_the_one_command(monkeypatch):
    monkeypatch.setattr(train_cli, "_resume_command", lambda prog, run_dir: f"<RESUME {prog} {run_dir}>")
    assert "<RESUME train.py runs/a>" in train_cli._last("runs/a", 8)
    assert "<RESUME p runs/a> --tracker-ppo" in train_cli._nonfinite_message(5, "loss", TrainConfig(), "runs/a", 4, "p")
    # the interrupt messages of train() print resume_hint, made by the same function
    src = inspect.getsource(train_cli)
    assert src.count("--resume {run_dir}") == 1 and "resume_hint = _resume_command(prog, run_dir)" in src


def test_init_from_starts_a_run_from_another_runs_networks():
    """--init-from (AD-VAT+'s curriculum): the fresh runner's three networks are the trained run's,
    every seed from a single-seed run; a run of other network shapes is refused in one line.
    Abstract (jax.eval_shape of init): nothing is compiled."""
    import dataclasses

    import jax
    import numpy as np

    from rspt_jax.runs import checkpoint as ckpt
    from rspt_jax.runs import seeds as S
    from rspt_jax.runs.train_cli import networks_from

    path = os.path.join(REPO, "docs", "runs", "gpu_rspt")
    cfg = dataclasses.replace(ckpt.load_config(path), num_envs=2, num_seeds=2)
    _, init, _ = S.make_seeded_train(cfg)
    fresh = jax.eval_shape(init, S.init_keys(cfg))
    got = networks_from(cfg, fresh, path)
    _, want, _ = ckpt.load_trained(path)
    for part in ("tracker", "target", "predictor"):
        for g, w in zip(jax.tree_util.tree_leaves(getattr(got, part).params), jax.tree_util.tree_leaves(want[part])):
            assert g.shape == (2, *w.shape)
            np.testing.assert_array_equal(np.asarray(g[1]), w)
    assert got.tracker.opt_state is fresh.tracker.opt_state  # optimisers stay fresh
    other = dataclasses.replace(cfg, tracker_net=dataclasses.replace(cfg.tracker_net, mlp_features=(16,)))
    _, init2, _ = S.make_seeded_train(other)
    with pytest.raises(ckpt.CheckpointError, match="--init-from .* tracker network does not fit"):
        networks_from(other, jax.eval_shape(init2, S.init_keys(other)), path)
