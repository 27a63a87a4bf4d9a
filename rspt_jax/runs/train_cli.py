"""Train the RSPT tracker (and the adversarial target) end to end in JAX: the ``train.py`` command.

Installed as ``rspt-train`` (and ``python -m rspt_jax.runs.train_cli``); ``train.py`` in a
checkout is a shim of this module. The flags are :mod:`rspt_jax.runs.cli`'s.

    python train.py --small                 # newcomer run on a CPU (minutes)
    python train.py --num-envs 2048         # default scale, one GPU (all local GPUs if several)
    python train.py --resume runs/<name>    # continue after Ctrl-C / preemption
    python train.py --help                  # every flag

Writes ``runs/<name>/``: ``config.json`` (resolved config), ``metrics.csv``, TensorBoard events
(``tensorboard --logdir runs``) and ``checkpoints/`` (orbax, last 3; evaluate with
``python eval.py --checkpoint runs/<name>``). An existing non-empty folder is never written by a
new run (``--resume`` one that holds checkpoints); on resume the log rows after the restored
update are dropped, so a crash or ``kill -9`` leaves every update logged once.

Several seeds in one program: ``--num-seeds S`` trains seeds ``--seed``, ``--seed`` + 1, ...
side by side (one compiled update over the seeds, one seed after the other; each seed equals
its single-seed run). ``metrics.csv`` then has one row per update and seed with a ``seed``
column, TensorBoard events and ``last_metrics.json`` go to ``runs/<name>/seed<s>/``, each
checkpoint holds all seeds, and each seed's policy export is ``runs/<name>/seed<s>/policy/`` (``eval.py
--checkpoint runs/<name>/seed<s>``; ``runs/<name>`` evaluates every seed). The progress line's
SPS is summed over seeds, its return and success are means over seeds.

Several local devices: the env batch is sharded over all of them (``--num-envs`` must be a
multiple of the device count). Several hosts: set ``RSPT_DISTRIBUTED=1`` and launch one process
per host with the usual ``jax.distributed`` environment (coordinator address, process count and
id, e.g. from SLURM or ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES`` / ``JAX_PROCESS_ID``);
``jax.distributed.initialize()`` is called first and the mesh spans every host's devices. Only
process 0 writes logs; all processes take part in checkpointing (untested: no multi-host here).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time

from rspt_jax import enable_compilation_cache
from rspt_jax.rl.config import learn_shards
from rspt_jax.rl.loop import jit_on_devices, jit_one_device
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import cli, guards, seeds
from rspt_jax.runs.config_codec import config_key, save_config
from rspt_jax.runs.runfiles import CKPT_DIR, check_writable, has_digest, write_cause
from rspt_jax.runs.runlog import RunLog


def _command(prog: str) -> str:
    """How a user runs this command again: ``python train.py`` or the console script's name."""
    return f"python {prog}" if prog.endswith(".py") else prog


def _resume_command(prog: str, run_dir: str) -> str:
    """The command line that resumes ``run_dir``, as the messages print it (``python train.py
    --resume runs/<name>``)."""
    return f"{_command(prog)} --resume {run_dir}"


def main(argv: list[str] | None = None, prog: str = "train.py") -> int:
    """Parses, checks and trains (exit status: 0 done, 2 bad command line, 3 out of device memory,
    4 non-finite values, 130 interrupted by Ctrl-C, 143 by SIGTERM). ``prog`` names the command in its messages."""
    if os.environ.get("RSPT_DISTRIBUTED") == "1":
        import jax

        jax.distributed.initialize()
    import jax

    # Recompiling the update takes minutes: keep compiled programs across runs
    enable_compilation_cache()

    try:
        cfg, run = cli.parse(argv, prog=prog)
        notes: list[str] = []
        run = cli.placed(run, jax.device_count(), say=notes.append)
        cli.check(cfg, run, jax.device_count())
        cfg = cli.with_teacher(cfg, run)  # --teacher-from: the teacher run's config (its params: initial_state)
        run_dir = cli.resolve_run_dir(cfg, run)
    except ValueError as e:  # includes FamilyError and UsageError
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    try:  # before anything compiles: a folder that cannot be written fails now, not at the first save
        for d in (run_dir, os.path.join(run_dir, CKPT_DIR)) if run.resume is not None else (run_dir,):
            check_writable(d)
    except OSError as e:
        print(f"{prog}: error: cannot write to {d} ({write_cause(e)}): make it writable"
              + (", then resume" if run.resume is not None else " or pass another --runs-dir")
              + " (nothing was changed)", file=sys.stderr)
        return 2
    for line in notes:
        print(line, file=sys.stderr)
    return train(cfg, run, run_dir, prog)


def _fmt(v: float) -> str:
    return f"{v:.4g}"


class Interrupts:
    """SIGINT / SIGTERM while training (a context manager, installed before anything is built so a
    Ctrl-C during initialisation or compiling is seen too). First signal: ``requested`` is set and
    the loop stops after the current update (with a save). Second: KeyboardInterrupt, deferred
    to the end of a save in progress (``saving``) so a checkpoint is never left half written.
    ``code`` is the exit status of the first signal: 130 for SIGINT, 143 for SIGTERM (128 + its number)."""

    def __init__(self):
        self.requested = False
        self.saving = False
        self._abort = False
        self.code = 128 + signal.SIGINT

    def _on_signal(self, signum, frame):
        if not self.requested:
            self.requested = True
            self.code = 128 + int(signum)
            print("\nCtrl-C/SIGTERM: stopping after this update with a save (press Ctrl-C again to abort "
                  "without saving)", file=sys.stderr)
        elif self.saving:
            self._abort = True
        else:
            raise KeyboardInterrupt

    def saved(self) -> None:
        """Ends a save: a second signal that came during it aborts now (once: the abort is taken)."""
        self.saving = False
        if self._abort:
            self._abort = False
            raise KeyboardInterrupt

    def __enter__(self):
        self._old = (signal.signal(signal.SIGINT, self._on_signal), signal.signal(signal.SIGTERM, self._on_signal))
        return self

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self._old[0])
        signal.signal(signal.SIGTERM, self._old[1])
        return False


def initial_state(cfg, run_dir: str, resuming: bool, init, init_from: str | None = None,
                  teacher: str | None = None):
    """The runner to start from: restored from the run's latest checkpoint, or fresh from the seed
    (with ``init_from``: its networks replaced by that run's, :func:`networks_from`; with ``teacher``:
    the frozen teacher and the target from that run, :func:`teacher_from`). Both are placed alike
    (``checkpoint.restore`` returns arrays as ``init`` makes them), so a resumed run reuses the fresh
    run's compiled update."""
    import jax

    if resuming:
        return ckpt.restore(run_dir, cfg=cfg, init=init)[1]
    runner = jax.jit(init)(seeds.init_keys(cfg))
    if init_from is not None:
        runner = networks_from(cfg, runner, init_from)
    return runner if teacher is None else teacher_from(cfg, runner, teacher)


def _trained_params(cfg, path: str) -> dict:
    """The three networks' parameters of the trained run at ``path``, for each seed of ``cfg``
    (stacked on a leading seed axis for several): seed ``s`` from ``path/seed<s>`` when ``path``
    trained several seeds, else every seed from ``path``."""
    import jax
    import jax.numpy as jnp

    folders = [path]
    if cfg.num_seeds > 1:
        per_seed = [os.path.join(path, seeds.SEED_DIR.format(s)) for s in seeds.seed_values(cfg)]
        folders = per_seed if all(os.path.isdir(f) for f in per_seed) else [path] * cfg.num_seeds
    loaded = [ckpt.load_trained(f)[1] for f in folders]
    return loaded[0] if cfg.num_seeds == 1 else jax.tree_util.tree_map(lambda *x: jnp.stack(x), *loaded)


def _fitted(like, params, why: str):
    """``params`` cast to the arrays of ``like`` (the fresh runner's), or CheckpointError ``why``
    when the trees or shapes differ."""
    import jax
    import jax.numpy as jnp

    want = jax.tree_util.tree_map(lambda a: (a.shape, a.dtype), like)
    got = jax.tree_util.tree_map(lambda a: (tuple(a.shape), a.dtype), params)
    if jax.tree_util.tree_structure(want) != jax.tree_util.tree_structure(got) or jax.tree_util.tree_leaves(
            want) != jax.tree_util.tree_leaves(got):
        raise ckpt.CheckpointError(why)
    return jax.tree_util.tree_map(lambda new, old: jnp.asarray(new, old.dtype), params, like)


def networks_from(cfg, runner, path: str):
    """``runner`` with the tracker's, target's and predictor's parameters of the trained run at
    ``path`` (its optimisers, envs and counters stay fresh). Several seeds: seed ``s`` from
    ``path/seed<s>`` when ``path`` trained several seeds, else every seed from ``path``.

    Raises:
      CheckpointError: nothing loadable at ``path``, or networks of other shapes."""
    params = _trained_params(cfg, path)
    parts = {}
    for part in ("tracker", "target", "predictor"):
        state = getattr(runner, part)
        parts[part] = state.replace(params=_fitted(
            state.params, params[part], f"--init-from {path}: its {part} network does not fit this run's config "
            "(another method, camera or network size); start from a run of the same method and sizes"))
    return runner.replace(**parts)


def teacher_from(cfg, runner, path: str):
    """``runner`` of a method that imitates a teacher, with the frozen teacher (``runner.teacher``:
    the tracker parameters of the trained teacher run at ``path``) and that run's target policy
    (``runner.target``, the student's opponent); seeds as :func:`networks_from`.

    Raises:
      CheckpointError: nothing loadable at ``path``, or networks of other shapes than its config's."""
    params = _trained_params(cfg, path)
    why = (f"--teacher-from {path}: its {{}} network does not fit its config (a policy export of another "
           "version?); train the teacher again")
    teacher = _fitted(runner.teacher, params["tracker"], why.format("tracker"))
    target = runner.target.replace(params=_fitted(runner.target.params, params["target"], why.format("target")))
    return runner.replace(teacher=teacher, target=target)


def _rows(cfg, runner, per_seed: list[dict], sps: float, u: int) -> list[dict]:
    """The metrics.csv rows of update ``u``: one, or with several seeds one per seed (long format,
    a ``seed`` column after ``update``; ``env_steps`` and ``env_steps_per_s`` are the seed's own)."""
    env_steps, now = float(seeds.counter(runner.env_steps)), time.time()
    if cfg.num_seeds == 1:
        return [{"update": u, "env_steps": env_steps, "env_steps_per_s": sps, "wall_time": now, **per_seed[0]}]
    return [{"update": u, "seed": s, "env_steps": env_steps, "env_steps_per_s": sps / cfg.num_seeds,
             "wall_time": now, **m} for s, m in zip(seeds.seed_values(cfg), per_seed)]


def _mean_over_seeds(per_seed: list[dict]) -> dict:
    return {k: sum(m[k] for m in per_seed) / len(per_seed) for k in per_seed[0]}


def _nonfinite_message(u: int, what: str, cfg, run_dir: str, last_saved, prog: str = "train.py",
                       resumed: bool = False) -> str:
    lower = (f"--tracker-ppo.learning-rate {cfg.tracker_ppo.learning_rate / 3:.2g} "
             f"--target-ppo.learning-rate {cfg.target_ppo.learning_rate / 3:.2g}")
    if resumed and last_saved is not None:  # the first update after the restore: suspect the restored bytes

        where = f"{run_dir}/checkpoints/{last_saved}"
        how = ("its files match their digest, so they are as saved" if has_digest(where)
               else "it has no digest, so its bytes cannot be verified")
        return (f"{prog}: non-finite values at update {u} ({what}), the first update after resuming from {where}: "
                f"that checkpoint may be damaged ({how}). Move it aside to resume from the one before it, or "
                f"resume it with a lower learning rate: {_resume_command(prog, run_dir)} {lower}")
    if last_saved is None:
        return (f"{prog}: non-finite values at update {u} ({what}) before the first checkpoint; nothing was "
                f"saved. Start a new run under another --name with a lower learning rate, e.g. {lower}")
    return (f"{prog}: non-finite values at update {u} ({what}); stopped without saving this state. Resume from "
            f"the last good checkpoint ({run_dir}/checkpoints/{last_saved}) with a lower learning rate: "
            f"{_resume_command(prog, run_dir)} {lower}")


_PROGRAMS: dict = {}  # (the config as JSON, shards) -> seeds.make_seeded_train's (system, init, update)


def _programs(cfg, shards: int):
    """``(key, seeds.make_seeded_train(cfg, shards))``, built once per config in a process (``key``
    also keys the update compiled ahead, :class:`_UpdateAhead`): a later run of
    the same config in the same process (a resume after an interrupt, another run of a notebook or
    a driver, the tests) hands JAX the same ``init`` and ``update`` functions, whose traced, lowered
    and compiled programs JAX keeps in memory, instead of tracing them again (seconds each). Keyed
    by ``config_codec.config_key`` (a config parsed from flags may hold lists); the last four are kept."""
    key = (config_key(cfg), shards)
    if key not in _PROGRAMS:
        _keep(_PROGRAMS, key, seeds.make_seeded_train(cfg, shards))
    return key, _PROGRAMS[key]


def _keep(cache: dict, key, value, most: int = 4) -> None:
    """``cache[key] = value``, the oldest entries dropped so that at most ``most`` are kept."""
    while len(cache) >= most:
        cache.pop(next(iter(cache)))
    cache[key] = value


_COMPILED: dict = {}  # _PROGRAMS' keys -> the update compiled ahead (jax Compiled), reused by later runs


class _UpdateAhead:
    """A fresh run's update compiled in a background thread while ``init`` compiles and runs:
    start-up then takes the longer of the two instead of their sum (XLA compiles
    with the GIL released). The program is the one ``jit_on_devices`` gives on one device
    (``loop.jit_one_device(update)``, lowered at the abstract state ``init`` makes), so it
    is the same compiled program and the same persistent-cache entry. :meth:`take` waits for it
    (signals stay handled) and returns a step function that runs it; if it failed to compile, or
    the runner does not match its argument types, the jitted ``fallback`` is used instead, which
    compiles (and raises) as before. With ``compile_now`` False (a resume: no init compiles, so
    nothing to overlap) only an update compiled earlier in this process for the same key is taken."""

    def __init__(self, key, init, update, keys, compile_now: bool = True):
        import threading

        import jax

        self._key, self._out = key, _COMPILED.get(key)
        self._thread = None
        if self._out is not None or not compile_now:
            return

        def work():
            try:
                self._out = jit_one_device(update).lower(jax.eval_shape(init, keys)).compile()
            except Exception:  # noqa: BLE001 - the fallback compiles again where its errors are handled
                self._out = None

        self._thread = threading.Thread(target=work, name="compile-update", daemon=True)
        self._thread.start()

    def take(self, fallback):
        while self._thread is not None and self._thread.is_alive():
            self._thread.join(0.2)  # a short wait, so a second Ctrl-C is not held up by the compile
        compiled = self._out
        if compiled is None:
            return fallback
        _keep(_COMPILED, self._key, compiled)
        return _AheadStep(compiled, fallback)


class _AheadStep:
    """The update step :meth:`_UpdateAhead.take` returns: the compiled-ahead program, until a
    call's argument types differ from ``init``'s (a TypeError, raised before any buffer is
    donated); from then on the jitted ``fallback``."""

    def __init__(self, compiled, fallback):
        self._compiled, self._fallback, self._use_compiled = compiled, fallback, True

    def __call__(self, runner):
        if self._use_compiled:
            try:
                return self._compiled(runner)
            except TypeError:
                self._use_compiled = False
        return self._fallback(runner)


def train(cfg, run, run_dir: str, prog: str = "train.py") -> int:
    import jax
    from tqdm import tqdm

    lead = jax.process_index() == 0
    resuming = run.resume is not None
    resume_hint = _resume_command(prog, run_dir)
    runner = saver = log = bar = done = last_saved = metrics = per_seed = None
    failed = False  # a write failed: closing the files must not raise over its message
    # a fresh run's folder (new or empty, cli.resolve_run_dir) that ends before its first checkpoint
    # (interrupted, a failed first save, out of memory) is removed, so the same command starts it again
    fresh = None if resuming or not lead else os.path.isdir(run_dir)
    discard = False
    devices = jax.devices()[:run.devices] if run.devices else jax.devices()
    with Interrupts() as stop:
        try:
            # one block of envs per device where the env batch is sharded (loop.make_train_parts)
            shards = learn_shards(cfg, len(devices))
            key, (_, init, update) = _programs(cfg, shards)
            # compiled ahead for a fresh run only (a resume compiles no init: its restore is read into
            # init's abstract state); a resume takes one compiled earlier in this process
            ahead = _UpdateAhead(key, init, update, seeds.init_keys(cfg),
                                 compile_now=not resuming) if len(devices) == 1 else None
            try:
                runner = initial_state(cfg, run_dir, resuming, init, run.init_from, run.teacher_from)
            except ckpt.CheckpointError as e:  # a resume may also start over; --init-from / --teacher-from not
                again = resuming and "--resume" not in str(e) and "the checkpoint is fine" not in str(e)
                print(f"{prog}: error: {e}" + ("; or start a new run without --resume" if again else ""),
                      file=sys.stderr)
                return 2
            if resuming:
                print(f"resumed {run_dir} at update {int(seeds.counter(runner.update))}")
            runner, step_fn = jit_on_devices(update, runner, devices, shards=shards)  # sharded over several devices

            start = int(seeds.counter(runner.update))
            end = cfg.num_updates if run.max_updates is None else min(cfg.num_updates, start + run.max_updates)
            if start >= end:
                print(f"{run_dir} is already at update {start} of {cfg.num_updates}; raise --total-env-steps to go on")
                return 0
            if stop.requested:
                print("interrupted before the first update: " + (f"{run_dir} is unchanged" if resuming
                                                                 else "nothing was written"), file=sys.stderr)
                return stop.code
            if lead:
                if not resuming:  # a resume's config.json is rewritten with its first checkpoint
                    save_config(run_dir, cfg)
                cli.save_run_options(run_dir, run)  # what a plain --resume continues with
                log = RunLog(run_dir, start, seeds.seed_folders(run_dir, cfg))
            saver = ckpt.Checkpointer(run_dir, cfg, resumed_at=start if resuming else None)
            last_saved = saver.latest_step()

            def save(r) -> int:
                nonlocal last_saved
                stop.saving = True
                if log is not None:
                    log.flush()  # every row up to this checkpoint is on disk before the checkpoint is
                last_saved = saver.save(r)  # before a deferred second Ctrl-C aborts: this update is saved
                stop.saved()
                return last_saved

            bar = tqdm(total=end, initial=start, unit="upd", disable=run.no_progress or not lead, dynamic_ncols=True)
            if start == 0 and lead:
                print(f"compiling the update ({cfg.num_envs} envs x {cfg.rollout_steps} steps); "
                      "this takes a while the first time", file=sys.stderr)
            if ahead is not None:
                step_fn = ahead.take(step_fn)
            t_prev = time.perf_counter()
            for i in range(start, end):
                try:
                    runner, metrics = step_fn(runner)
                    per_seed = seeds.split_metrics(metrics, cfg.num_seeds)
                    metrics = per_seed[0] if cfg.num_seeds == 1 else _mean_over_seeds(per_seed)
                    finite = bool(guards.params_finite(runner))
                except jax.errors.JaxRuntimeError as e:
                    if guards.is_oom(e):
                        discard = last_saved is None
                        print(f"\n{prog}: out of device memory with --num-envs {cfg.num_envs}: lower --num-envs "
                              f"(e.g. {max(cfg.num_envs // 2, 1)}) or --rollout-steps; last checkpoint: "
                              f"{_last(run_dir, last_saved, prog)}", file=sys.stderr)
                        return 3
                    raise
                bad = sorted({k for m in per_seed for k in guards.nonfinite_metrics(m)})
                if bad or not finite:
                    print("\n" + _nonfinite_message(i + 1, ", ".join(bad) if bad else "parameters", cfg, run_dir,
                                                    last_saved, prog, resumed=resuming and i == start), file=sys.stderr)
                    return 4
                now = time.perf_counter()
                sps = cfg.num_seeds * cfg.steps_per_update / max(now - t_prev, 1e-9)  # summed over seeds
                t_prev = now
                u = i + 1
                done = (u, _rows(cfg, runner, per_seed, sps, u))
                must_save = u % run.checkpoint_every == 0 or u == end or stop.requested
                if lead:
                    bar.update(1)
                    bar.set_postfix(sps=f"{sps:.0f}", ret=_fmt(metrics["episode/return_tracker"]),
                                    succ=_fmt(metrics["episode/success"]), r=_fmt(metrics["step/reward_tracker"]))
                    if u % run.log_every == 0 or must_save:  # every checkpoint has its row
                        log.write(*done)
                        if run.no_progress:
                            print(f"update {u}/{end} env_steps {done[1][0]['env_steps']:.0f} sps {sps:.0f} "
                                  f"return {_fmt(metrics['episode/return_tracker'])} "
                                  f"success {_fmt(metrics['episode/success'])} "
                                  f"reward/step {_fmt(metrics['step/reward_tracker'])}"
                                  + (f" ({cfg.num_seeds} seeds: sps summed, others mean)" if cfg.num_seeds > 1
                                     else ""), flush=True)
                if must_save:
                    last_saved = save(runner)
                if stop.requested:
                    print(f"interrupted; resume with: {resume_hint}", file=sys.stderr)
                    return stop.code
        except KeyboardInterrupt:
            # second Ctrl-C: save only a finished update whose buffers are still alive (with its row)
            alive = runner is not None and saver is not None and \
                not any(getattr(x, "is_deleted", lambda: False)() for x in jax.tree_util.tree_leaves(runner))
            if alive and done is not None and done[0] == int(seeds.counter(runner.update)) > (last_saved or 0):
                try:
                    if log is not None and log.last_update < done[0]:
                        log.write(*done)
                    last_saved = save(runner)
                except KeyboardInterrupt:  # yet another Ctrl-C, deferred to the end of this save: it is done
                    pass
                except (ckpt.SaveError, OSError) as e:
                    if not isinstance(e, ckpt.SaveError) and not _is_write_failure(e):
                        raise
                    failed = True
                    discard = last_saved is None and not (isinstance(e, ckpt.SaveError) and e.saved)
                    print("\n" + _write_failed_message(e, run_dir, last_saved, prog), file=sys.stderr)
                    return 2
            discard = last_saved is None
            print(f"\ninterrupted; resume with: {resume_hint}" if last_saved is not None
                  else f"\ninterrupted before the first checkpoint: removed {run_dir} (nothing to resume); start "
                  "again with the same command", file=sys.stderr)
            return stop.code
        except (ckpt.SaveError, OSError) as e:  # a full disk, a folder made read-only while training ...
            if not isinstance(e, ckpt.SaveError) and not _is_write_failure(e):
                raise
            failed = True
            discard = last_saved is None and not (isinstance(e, ckpt.SaveError) and e.saved)
            print("\n" + _write_failed_message(e, run_dir, last_saved, prog), file=sys.stderr)
            return 2
        finally:
            for part in (bar, saver, log):
                if part is not None:
                    try:
                        part.close()
                    except Exception:  # noqa: BLE001 - after a failed write the files may not close either
                        if not failed:
                            raise
            if discard and fresh is not None:
                _remove_unsaved(run_dir, keep_folder=fresh)
    if lead:
        print(f"done: {end} updates, {int(seeds.counter(runner.env_steps))} env steps"
              + (f" per seed ({cfg.num_seeds} seeds)" if cfg.num_seeds > 1 else "") + f"; run dir {run_dir}")
        for folder, m in zip(seeds.seed_folders(run_dir, cfg), per_seed):
            with open(os.path.join(folder, "last_metrics.json"), "w") as f:
                json.dump(m, f, indent=2)
    return 0


def _write_failed_message(e: BaseException, run_dir: str, last_saved, prog: str = "train.py") -> str:
    """One line for a save or log write that failed: the cause, the last good checkpoint, how to resume."""

    if isinstance(e, ckpt.SaveError):
        if e.saved:  # the checkpoint is complete; what failed is written again by the next save
            what = (f"update {e.step} is saved, but its policy export or config.json could not be written to "
                    f"{run_dir} ({e.cause})")
            last_saved = e.step
        else:
            what = f"could not save update {e.step} in {run_dir} ({e.cause}); the partial save was removed"
    else:
        where = f": {e.filename}" if getattr(e, "filename", None) else ""
        what = f"could not write to {run_dir} ({write_cause(e)}{where})"
    if last_saved is None:
        return (f"{prog}: error: {what}. No checkpoint was saved yet: removed {run_dir}; start again with the same "
                "command once the folder can be written")
    return (f"{prog}: error: {what}. Last good checkpoint: {run_dir}/checkpoints/{last_saved}; once the folder can be "
            f"written, resume with: {_resume_command(prog, run_dir)}")


def _remove_unsaved(run_dir: str, keep_folder: bool) -> None:
    """Removes what a fresh run wrote before its first checkpoint (``keep_folder``: the folder was
    there, empty, before the run: it stays, empty)."""
    import shutil

    shutil.rmtree(run_dir, ignore_errors=True)
    if keep_folder:
        os.makedirs(run_dir, exist_ok=True)


def _is_write_failure(e: OSError) -> bool:
    """A full disk, a quota, or a file or folder that may not be written."""
    import errno

    return e.errno in (errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS)


def _last(run_dir: str, step, prog: str = "train.py") -> str:
    return f"{run_dir}/checkpoints/{step} (resume with: {_resume_command(prog, run_dir)})" if step is not None \
        else "none (start again)"


def console_main() -> int:
    """The ``rspt-train`` console script."""
    return main(prog="rspt-train")


if __name__ == "__main__":
    sys.exit(main(prog="python -m rspt_jax.runs.train_cli"))
