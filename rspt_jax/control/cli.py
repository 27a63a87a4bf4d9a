"""Command line of ``train.py``: the whole :class:`TrainConfig` tree (tyro) plus run options.

Every config field is a flag; nested configs use dotted prefixes::

    python train.py --small                                  # CPU-sized smoke run (~2-4 min on a laptop CPU)
    python train.py --num-envs 2048                          # default scale (GPU)
    python train.py --env.family garage --tracker-ppo.lr 1e-4 --perception.pose-noise.enabled
    python train.py --method vist --no-adversarial --env.target-mode navigate
    python train.py --resume runs/<name>                     # continue a run (its saved config)
    python train.py --num-seeds 3                            # seeds 0, 1, 2 in one compiled program
    python train.py --help                                   # every flag with its doc

``--small`` and ``--resume`` replace the *defaults* (the preset, or the saved config); other flags
still override them, e.g. ``--resume runs/x --total-env-steps 1e8`` trains a finished run longer.

Bad values fail before anything is compiled, with one line that says what to change (exit 2).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import Annotated

import tyro

from rspt_jax.control.loop import TrainConfig, validate
from rspt_jax.control.ppo import PPOConfig
from rspt_jax.sim import scenes
from rspt_jax.sim.camera import CameraConfig


@dataclasses.dataclass(frozen=True)
class RunArgs:
    """Run options (not part of the saved config)."""

    name: str | None = None
    """run name; the run lives in RUNS_DIR/NAME (default: method-family-sSEED-YYYYmmdd-HHMMSS)."""
    runs_dir: str = "runs"
    """parent folder of the run directories."""
    resume: str | None = None
    """a run directory (runs/<name>) to continue from its latest checkpoint, with its saved config."""
    checkpoint_every: int = 50
    """save a checkpoint every N updates (also on Ctrl-C and at the end; the last 3 are kept)."""
    log_every: int = 1
    """write TensorBoard / CSV metrics every N updates."""
    max_updates: int | None = None
    """stop after this many updates in this invocation (a checkpoint is saved; --resume continues)."""
    no_progress: bool = False
    """no progress bar (print one line every --log-every updates instead)."""
    small: bool = False
    """CPU-sized preset: 8 envs x 16 steps, 32x32 camera, 2,048 env steps = 16 updates (flags still override)."""


@dataclasses.dataclass(frozen=True)
class Args:
    train: Annotated[TrainConfig, tyro.conf.arg(name="")]
    run: Annotated[RunArgs, tyro.conf.arg(name="")] = RunArgs()


def small_config() -> TrainConfig:
    """The ``--small`` preset: a run a CPU finishes in minutes (adversarial RSPT, tiny batch)."""
    base = TrainConfig()
    ppo_small = PPOConfig(num_epochs=2, num_minibatches=2)
    return dataclasses.replace(
        base,
        env=dataclasses.replace(base.env, camera=CameraConfig(height=32, width=32)),
        num_envs=8, rollout_steps=16, total_env_steps=2_048, predictor_batch=64,
        tracker_ppo=ppo_small, target_ppo=ppo_small)


class UsageError(ValueError):
    """A bad command line (exit 2, one line)."""


def check(cfg: TrainConfig, run: RunArgs, num_devices: int) -> None:
    """All checks that can run before compiling. Raises ValueError with what to change."""
    validate(cfg, num_devices)
    # unknown / broken scene family -> FamilyError (a ValueError) naming file and field
    scenes.load_family(cfg.env.family, {"box": cfg.env.num_box_slots, "cylinder": cfg.env.num_cylinder_slots})
    if cfg.env.camera.height < 1 or cfg.env.camera.width < 1:
        raise ValueError("--env.camera.height and --env.camera.width must be positive")
    if run.checkpoint_every < 1 or run.log_every < 1:
        raise ValueError("--checkpoint-every and --log-every must be >= 1")
    if run.max_updates is not None and run.max_updates < 1:
        raise ValueError("--max-updates must be >= 1 (or leave it out)")


def default_name(cfg: TrainConfig) -> str:
    fam = cfg.env.family.replace("/", "_").removesuffix(".toml")
    return f"{cfg.method}-{fam}-s{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def parse(argv: list[str] | None = None) -> tuple[TrainConfig, RunArgs]:
    """Parses the command line into ``(TrainConfig, RunArgs)`` (no validation; see :func:`check`).

    Raises:
      UsageError: ``--resume`` of a directory that is not a run (CheckpointError message).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--small", action="store_true")
    pre.add_argument("--resume", default=None)
    known, _ = pre.parse_known_args(argv)
    if known.resume is not None:
        from rspt_jax.control.checkpoint import CheckpointError, load_config

        try:
            default_cfg = load_config(known.resume)
        except CheckpointError as e:
            raise UsageError(str(e)) from e
    elif known.small:
        default_cfg = small_config()
    else:
        default_cfg = TrainConfig()
    args = tyro.cli(Args, args=argv, default=Args(train=default_cfg), prog="train.py",
                    description=__doc__.split("\n\n")[0])
    return args.train, args.run
