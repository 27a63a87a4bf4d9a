"""train.py's resume hints: one command line (``train_cli._resume_command``) in every message
that tells how to resume (non-finite stop, out of memory, interrupt). Nothing here compiles."""

import inspect

from rspt_jax.rl.config import TrainConfig
from rspt_jax.runs import train_cli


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
