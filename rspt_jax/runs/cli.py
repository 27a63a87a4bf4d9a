"""Command line of ``train.py``: the whole :class:`TrainConfig` tree (tyro) plus run options.

Every config field is a flag; nested configs use dotted prefixes::

    python train.py --small                                  # CPU-sized smoke run (~2-4 min on a laptop CPU)
    python train.py --num-envs 2048                          # default scale (GPU)
    python train.py --env.family garage --tracker-ppo.learning-rate 1e-4 --perception.pose-noise.enabled
    python train.py --method vist --no-adversarial --env.target-mode navigate
    python train.py --resume runs/<name>                     # continue a run (its saved config)
    python train.py --num-seeds 3                            # seeds 0, 1, 2 in one compiled program
    python train.py --help                                   # every flag with its doc

``--small`` and ``--resume`` replace the *defaults* (the preset, or the saved config); other flags
still override them, e.g. ``--resume runs/x --total-env-steps 1e8`` trains a finished run longer.
``--resume`` also keeps the run options of :data:`KEPT_RUN_OPTIONS` (checkpoint cadence, logging,
devices; ``runs/<name>/run_options.json``) unless they are given again, so ``--resume runs/x``
alone continues the run as it was started.

Bad values fail before anything is compiled, with one line that says what to change (exit 2).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from typing import Annotated

import tyro

from rspt_jax import cli_style, methods, ranges
from rspt_jax.cli_style import UsageError  # a bad command line (exit 2, one line)
from rspt_jax.rl.config import TeacherConfig, TrainConfig, validate
from rspt_jax.rl.ppo import PPOConfig
from rspt_jax.runs.checkpoint import CheckpointError, latest_step, load_config
from rspt_jax.runs.config_codec import LEGACY_CONV, LEGACY_RENAMES
from rspt_jax.runs.runfiles import CONFIG_FILE, RUN_OPTIONS_FILE, atomic_write
from rspt_jax.sim import scenes
from rspt_jax.sim.camera import CameraConfig
from rspt_jax.sim.env import resolve_slots


@dataclasses.dataclass(frozen=True)
class RunArgs:
    """Run options (not part of the saved config; those of KEPT_RUN_OPTIONS continue on --resume)."""

    name: str | None = None
    """run name; the run lives in RUNS_DIR/NAME (default: method-family-sSEED-YYYYmmdd-HHMMSS)."""
    runs_dir: str = "runs"
    """parent folder of the run directories."""
    resume: str | None = None
    """a run directory (runs/<name>) to continue from its latest checkpoint, with its saved config."""
    checkpoint_every: int = 50
    """save a checkpoint every N updates (also on Ctrl-C and at the end; the last 3 are kept; kept on --resume)."""
    log_every: int = 1
    """write TensorBoard / CSV metrics every N updates (kept on --resume)."""
    max_updates: int | None = None
    """stop after this many updates in this invocation (a checkpoint is saved; --resume continues)."""
    no_progress: bool = False
    """no progress bar (print one line every --log-every updates instead; kept on --resume)."""
    devices: int | None = None
    """shard the env batch over the first N devices (default: all; a resumed run keeps the number it trained on)."""
    init_from: str | None = None
    """a trained run (or policy export) whose networks a fresh run starts from, with fresh optimisers
    (the two-stage curriculum: AD-VAT+ is AD-VAT's run fine-tuned with obstacles); several seeds:
    seed s starts from that run's seed s. Ignored by --resume (the checkpoint holds the networks)."""
    teacher_from: str | None = None
    """the trained teacher run (or policy export) of a method that imitates one (--method ts: a
    --method ts_teacher run): its tracker is the frozen teacher, its target the student's opponent;
    several seeds: seed s from that run's seed s. Only for a fresh run (a checkpoint holds its teacher)."""
    small: bool = False
    """CPU-sized preset: 8 envs x 16 steps, 32x32 camera, 2,048 env steps = 16 updates (flags still override)."""


# the run options a resumed run continues with, unless its command line gives them again
KEPT_RUN_OPTIONS = ("checkpoint_every", "log_every", "no_progress", "devices")


def save_run_options(run_dir: str, run: RunArgs) -> None:
    """Writes the kept run options of ``run`` to ``run_dir/run_options.json`` (atomically)."""
    import json


    os.makedirs(run_dir, exist_ok=True)
    atomic_write(os.path.join(run_dir, RUN_OPTIONS_FILE),
                 json.dumps({k: getattr(run, k) for k in KEPT_RUN_OPTIONS}, indent=2).encode())


def load_run_options(run_dir: str) -> dict:
    """The kept run options of a run (``{}`` for a run saved before they were kept, or an unreadable file)."""
    import json


    try:
        with open(os.path.join(run_dir, RUN_OPTIONS_FILE)) as f:
            saved = json.load(f)
    except (OSError, ValueError):
        return {}
    defaults = RunArgs()
    out = {}
    for k in KEPT_RUN_OPTIONS:  # only values of the field's type (a hand-edited file cannot break parsing)
        v = saved.get(k) if isinstance(saved, dict) else None
        want = bool if isinstance(getattr(defaults, k), bool) else int
        if isinstance(v, want) and (want is bool or not isinstance(v, bool)):
            out[k] = v
    return out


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




def flag(path: str) -> str:
    """The command-line flag of a config field path, e.g. ``tracker_ppo.learning_rate`` -> ``--tracker-ppo.learning-rate``."""
    return "--" + path.replace("_", "-")


def check_values(cfg: TrainConfig) -> None:
    """Every number of ``cfg`` is finite and in the range its config class declares beside the
    field (:mod:`rspt_jax.ranges`), and the (min, max) pairs are ordered: raises ValueError naming
    the flag, the value and the allowed range."""
    ranges.check(cfg, flag)
    for path, (lo, hi) in (("env.nav_speed", cfg.env.nav_speed), ("env.walk_hold", cfg.env.walk_hold)):
        if lo > hi:
            raise ValueError(f"{flag(path)} is (min, max): got min {lo} > max {hi}")
    if cfg.predictor.std_min >= cfg.predictor.std_max:
        raise ValueError(f"--predictor.std-min {cfg.predictor.std_min} must be below --predictor.std-max "
                         f"{cfg.predictor.std_max}")


def check(cfg: TrainConfig, run: RunArgs, num_devices: int) -> None:
    """All checks that can run before compiling. Raises ValueError with what to change."""
    check_values(cfg)
    if run.devices is not None and not 1 <= run.devices <= num_devices:
        raise ValueError(f"--devices must be in [1, {num_devices}] (the devices here), got {run.devices}")
    validate(cfg, num_devices if run.devices is None else run.devices)
    # unknown / broken scene family -> FamilyError (a ValueError) naming file and field
    scenes.load_family(cfg.env.family, resolve_slots(cfg.env))
    if cfg.env.camera.height < 1 or cfg.env.camera.width < 1:
        raise ValueError("--env.camera.height and --env.camera.width must be positive")
    if run.checkpoint_every < 1 or run.log_every < 1:
        raise ValueError("--checkpoint-every and --log-every must be >= 1")
    if run.max_updates is not None and run.max_updates < 1:
        raise ValueError("--max-updates must be >= 1 (or leave it out)")
    check_teacher(cfg, run)


def check_teacher(cfg: TrainConfig, run: RunArgs) -> None:
    """``--teacher-from`` goes with a fresh run of a method that imitates a teacher, and such a run
    needs it (files are read later, by :func:`with_teacher`). Raises ValueError (one line)."""
    want = cfg.spec.teacher
    if run.teacher_from is not None:
        if not want:
            raise ValueError(f"--teacher-from is for a method that imitates a teacher ("
                             f"{', '.join(m.name for m in methods.METHODS.values() if m.teacher)}); --method "
                             f"{cfg.method} is trained by RL: drop --teacher-from")
        if run.resume is not None:
            raise ValueError("--teacher-from starts a run; a resumed run keeps the teacher its checkpoints hold: "
                             "drop --teacher-from")
    elif want and run.resume is None and not cfg.teacher.method:
        raise ValueError(f"--method {cfg.method} imitates a trained --method {want} run: pass --teacher-from RUN_DIR "
                         f"(train it first: python train.py --method {want} --gt-target)")


def with_teacher(cfg: TrainConfig, run: RunArgs) -> TrainConfig:
    """``cfg`` with the teacher of ``--teacher-from`` (nothing to do without it): the teacher run's
    method, ground-truth switches and tracker network (``TrainConfig.teacher``), and its target
    network (the student plays against that run's target). Its parameters are loaded with the
    runner (``train_cli.teacher_from``).

    Raises:
      ValueError: one line, for a folder that is no run, or a run of another method."""
    path = run.teacher_from
    if path is None:
        return cfg
    want = cfg.spec.teacher
    train_it = f"python train.py --method {want} --gt-target"
    if not os.path.isdir(path):
        raise UsageError(f"--teacher-from {path}: no such run directory (train the teacher first: {train_it})")
    if not os.path.exists(os.path.join(path, CONFIG_FILE)) and latest_step(path) is None:
        raise UsageError(f"--teacher-from {path} is not a run directory (no {CONFIG_FILE}): pass the teacher's run "
                         f"folder (runs/<name>, made by {train_it}) or its policy export")
    try:
        tcfg = load_config(path)
    except CheckpointError as e:
        raise UsageError(f"--teacher-from {path}: {e}") from e
    if tcfg.method != want:
        raise UsageError(f"--teacher-from {path} is a --method {tcfg.method} run; --method {cfg.method} imitates a "
                         f"--method {want} run")
    teacher = TeacherConfig(method=tcfg.method, gt_target=tcfg.gt_target, gt_occlusion=tcfg.gt_occlusion,
                            net=tcfg.tracker_net, run=os.path.abspath(path))
    out = dataclasses.replace(cfg, teacher=teacher, target_net=tcfg.target_net)
    validate(out)
    return out


def default_name(cfg: TrainConfig) -> str:
    fam = cfg.env.family.replace("/", "_").removesuffix(".toml")
    return f"{cfg.method}-{fam}-s{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def legacy_flags(argv: list[str]) -> list[str]:
    """``argv`` with the flags of renamed config fields (``config_codec.LEGACY_RENAMES``, e.g.
    ``--tracker-ppo.lr``) spelled as today's (``--tracker-ppo.learning-rate``), and the old
    per-network conv flags (``--tracker-net.conv-impl``, ...: ``config_codec.LEGACY_CONV``) as
    the one ``--conv.impl`` / ``--conv.dtype``; UsageError where they ask for different values."""
    renamed = {flag(f"{section}.{old}"): flag(f"{section}.{new}") for (section, old), new in LEGACY_RENAMES.items()}
    renamed.update({flag(f"{section}.{old}"): flag(f"conv.{old.removeprefix('conv_')}") for section, old in LEGACY_CONV})
    out = []
    for a in argv:
        name, eq, value = a.partition("=")
        out.append(renamed[name] + eq + value if name in renamed else a)
    for field in ("impl", "dtype"):
        name = flag(f"conv.{field}")
        values = {out[i + 1] for i, a in enumerate(out[:-1]) if a == name} | {
            a.partition("=")[2] for a in out if a.startswith(name + "=")}
        if len(values) > 1:
            raise UsageError(f"{name} is one value for every map CNN (the tracker's, the target's, the predictor's), "
                             f"got {sorted(values)}: pass {name} once")
    return out


def parse(argv: list[str] | None = None, prog: str = "train.py") -> tuple[TrainConfig, RunArgs]:
    """Parses the command line into ``(TrainConfig, RunArgs)`` (no validation; see :func:`check`);
    ``prog`` is the command's name in ``--help``.

    Raises:
      UsageError: flags that do not parse (one line), ``--resume`` of a directory that is not a run
        (CheckpointError message).
      SystemExit(0): after ``--help``.
    """
    argv = legacy_flags(list(sys.argv[1:] if argv is None else argv))
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--small", action="store_true")
    pre.add_argument("--resume", default=None)
    known, _ = pre.parse_known_args(argv)
    if known.resume is not None:
        try:
            default_cfg = load_config(known.resume)
        except CheckpointError as e:
            raise UsageError(str(e)) from e
        default_run = RunArgs(**load_run_options(known.resume))
    elif known.small:
        default_cfg = small_config()
    else:
        default_cfg = TrainConfig()
    if known.resume is None:
        default_run = RunArgs()
    args = cli_style.parse(Args, argv, prog, __doc__.split("\n\n")[0], default=Args(train=default_cfg, run=default_run))
    return args.train, args.run


def placed(run: RunArgs, num_devices: int, say=print) -> RunArgs:
    """``run`` with ``devices`` set to the number of devices the run uses here: the one asked for
    (a resumed run: the one it trained on), else all. A resumed run that trained on more devices than
    there are here goes on with all of them, and one that trained on fewer keeps its number; each
    says so in one line (more devices: more learning blocks, other minibatches)."""
    n = num_devices if run.devices is None else run.devices
    if run.resume is not None and n > num_devices:
        say(f"note: {run.resume} trained on {n} devices, {num_devices} here: resuming on {num_devices} (each device "
            f"learns from its own envs: other minibatches than on {n}); --devices N chooses")
        n = num_devices
    elif run.resume is not None and n < num_devices:
        say(f"note: resuming {run.resume} on {n} of the {num_devices} devices here (the run's --devices); --devices "
            f"{num_devices} uses them all")
    return dataclasses.replace(run, devices=n)


def resolve_run_dir(cfg: TrainConfig, run: RunArgs) -> str:
    """The run directory this invocation may write, or UsageError (before anything is written).

    ``--resume DIR`` needs a saved checkpoint in DIR (a policy export or a run stopped before its first
    save has none: nothing to continue). Without ``--resume`` the directory must not exist yet or be
    empty, so no earlier run, export or copied folder is ever overwritten or appended to.
    """
    if run.resume is not None:
        run_dir = run.resume.rstrip("/") or "/"
        if latest_step(run_dir) is None:
            raise UsageError(f"{run_dir} holds no checkpoint to resume (a policy export, or a run stopped before "
                             "its first save): start a new run under another --name (nothing in it was changed)")
        return run_dir
    run_dir = os.path.join(run.runs_dir, run.name or default_name(cfg))
    if os.path.isdir(run_dir) and os.listdir(run_dir):
        if latest_step(run_dir) is not None:
            raise UsageError(f"{run_dir} already holds checkpoints: pass --resume {run_dir} to continue it, "
                             "or pick another --name")
        raise UsageError(f"{run_dir} already exists and holds no checkpoint to resume: pick another --name "
                         "(or delete that folder to start it again)")
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise UsageError(f"{run_dir} is a file, not a run directory: pick another --name")
    return run_dir
