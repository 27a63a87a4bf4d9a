"""Checkpoints of a training run (orbax): the RunnerState pytree, the config and the update count.

The config's json form is :mod:`rspt_jax.runs.config_codec`, the policy export
:mod:`rspt_jax.runs.policy_export`, the file names :mod:`rspt_jax.runs.runfiles`, its command
line :mod:`rspt_jax.runs.export`.

Layout of a run directory::

    runs/<name>/config.json          resolved TrainConfig (dataclasses.asdict), written at a fresh
                                     start and with every save (that of the latest checkpoint)
    runs/<name>/checkpoints/<step>/  one orbax checkpoint per saved update (last 3 kept):
        state/   the RunnerState arrays (StandardSave)
        config/  the TrainConfig as json (so a checkpoint alone rebuilds the run)
        meta/    {"update": int, "env_steps": float}
        digest.json  the sha256 of every file above, written last (``runfiles.write_digest``)
    runs/<name>/checkpoints/<step>.damaged/  a checkpoint that failed its digest, set aside by the
                                     resume that fell back to an earlier one
    runs/<name>/run_options.json     train.py's run options, kept on --resume (``cli.KEPT_RUN_OPTIONS``)
    runs/<name>/policy/              the trained networks alone, rewritten at every save (MBs, not
        config.json                  the GBs of the runner's world grids): what eval.py and the
        params.msgpack               deployment API need, and what comes back from a remote GPU
        meta.json                    (see ``policy_export``)

A run of several seeds (``--num-seeds S``, rspt_jax/runs/seeds.py) keeps all seeds in each
checkpoint (every state leaf with a leading seed axis) and writes one single-seed export per
seed, ``runs/<name>/seed<s>/policy/`` (``s`` = the seed's value, its config's ``seed``) instead
of ``runs/<name>/policy/`` (see ``policy_export.export_policies``).

:func:`restore` rebuilds the config from the checkpoint and restores into an abstract template
(``jax.eval_shape`` of ``init``, nothing is computed), so evaluation needs only the run dir;
:func:`load_trained` takes a run's networks from its policy export, else from its checkpoint.
It checks the checkpoint's digest first: a checkpoint whose files do not match is skipped (one
line names the file) for the newest one that verifies; if none does, CheckpointError. A
checkpoint written before digests loads with one line saying it cannot be verified.

PRNG keys may be raw ``uint32`` arrays (``jax_default_prng_impl=rbg`` or ``PRNGKey``) or typed
key arrays (``jax.random.key``); typed keys are stored as their ``key_data``.
"""

from __future__ import annotations

import json
import os
import re
import sys

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.rl.config import TrainConfig
from rspt_jax.rl.loop import RunnerState
from rspt_jax.runs import seeds
from rspt_jax.runs.config_codec import config_from_dict, config_to_dict, save_config
from rspt_jax.runs.policy_export import (
    export_policies,
    load_policy,
    policy_dir,
    run_dir_of,
)
from rspt_jax.runs.runfiles import (
    CKPT_DIR,
    CONFIG_FILE,
    POLICY_PARTS,
    DIGEST_FILE,
    CheckpointError,
    digest_problem,
    has_digest,
    one_line,
    say_unverified,
    write_cause,
    write_digest,
)

MAX_TO_KEEP = 3


def load_config(run_dir: str) -> TrainConfig:
    """The config of a run: from its latest checkpoint whose config matches its digest, else from ``config.json``."""
    if not os.path.exists(run_dir):
        raise CheckpointError(f"{run_dir} does not exist: pass the directory train.py created, "
                              "e.g. --resume runs/<name>")
    mgr = _manager(run_dir, create=False) if os.path.isdir(_ckpt_dir(run_dir)) else None
    try:
        # the newest checkpoint whose config verifies (an unverifiable one counts: nothing to check)
        def config_ok(s):
            return not has_digest(_step_dir(run_dir, s)) or digest_problem(_step_dir(run_dir, s), "config") is None

        step = next((s for s in sorted(mgr.all_steps(), reverse=True) if config_ok(s)), None) \
            if mgr is not None else None
        if step is not None:
            try:
                import orbax.checkpoint as ocp

                out = mgr.restore(step, args=ocp.args.Composite(config=ocp.args.JsonRestore()))
                return config_from_dict(out["config"])
            except CheckpointError:
                raise
            except Exception:  # noqa: BLE001 - fall back to config.json
                pass
    finally:
        if mgr is not None:
            mgr.close()
    path = os.path.join(run_dir, CONFIG_FILE)
    if not os.path.exists(path):
        raise CheckpointError(f"{run_dir} is not a run directory (no {CONFIG_FILE} and no readable checkpoint): "
                              "pass the directory train.py created, e.g. --resume runs/<name>")
    try:
        with open(path) as f:
            return config_from_dict(json.load(f))
    except (json.JSONDecodeError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path} is not a valid config ({one_line(e)}); restore it from the run's checkpoint "
                              "or start a new run") from e


# ----------------------------------------------------------------------------- tree <-> stored dict
# Stored as a flat {readable leaf path: array} dict: orbax refuses zero-size arrays (MJX data has
# some, e.g. ``act``), so those are left out and rebuilt from the template; typed PRNG keys are
# stored as their uint32 key data.
def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _leaf_names(tree) -> list[str]:
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]
    names = [re.sub(r"[^A-Za-z0-9_]+", "_", p).strip("_") or "leaf" for p in paths]
    if len(set(names)) != len(names):  # never expected; fall back to positions
        names = [f"leaf{i:05d}_{n}" for i, n in enumerate(names)]
    return names


def _to_saveable(tree) -> dict:
    leaves = jax.tree_util.tree_leaves(tree)
    out = {}
    for name, x in zip(_leaf_names(tree), leaves):
        if _is_key(x):
            x = jax.random.key_data(x)
        if np.prod(np.shape(x)) > 0:
            out[name] = x
    return out


def _abstract_saveable(abstract) -> dict:
    out = {}
    for name, x in zip(_leaf_names(abstract), jax.tree_util.tree_leaves(abstract)):
        if _is_key(x):
            x = jax.eval_shape(jax.random.key_data, x)
        if np.prod(x.shape) > 0:
            sharding = getattr(x, "sharding", None)
            if sharding is None:
                sharding = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
            out[name] = jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding)
    return out


def _weak(x):
    try:
        from jax._src.lax.lax import (
            _convert_element_type,  # no public way to set weak_type
        )

        return _convert_element_type(x, x.dtype, weak_type=True)
    except Exception:  # noqa: BLE001 - only costs a recompile
        return x


def _uncommitted(x):
    """``x`` as a fresh run's arrays are: on the default device but not bound to it. orbax returns
    arrays committed to a device, and jit compiles (and caches on disk) a separate program for
    committed inputs, so a resumed run would compile the update again (and once more for the mixed
    state after its first step)."""
    if isinstance(x, jax.Array) and getattr(x, "committed", False) and len(x.sharding.device_set) == 1:
        return jax.device_put(np.asarray(x))
    return x


def _from_saveable(restored: dict, abstract):
    restored = {k: _uncommitted(v) for k, v in restored.items()}
    leaves = []
    for name, t in zip(_leaf_names(abstract), jax.tree_util.tree_leaves(abstract)):
        if _is_key(t):
            data = restored[name] if name in restored else jnp.zeros(jax.eval_shape(jax.random.key_data, t).shape,
                                                                      jnp.uint32)
            leaves.append(jax.random.wrap_key_data(data, impl=t.dtype._impl))  # noqa: SLF001
        else:
            x = restored[name] if name in restored else jnp.zeros(t.shape, t.dtype)
            # keep weak types (e.g. TrainState.step): a changed input type would recompile update
            leaves.append(_weak(x) if getattr(t, "weak_type", False) else x)
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(abstract), leaves)


def _restore_state(mgr, step: int, saveable: dict) -> dict:
    """The saved state of ``step`` in ``saveable``'s layout (orbax's error if it does not fit)."""
    import orbax.checkpoint as ocp

    return mgr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(saveable)))["state"]


# ----------------------------------------------------------------------------- manager
def _ckpt_dir(run_dir: str) -> str:
    return os.path.abspath(os.path.join(run_dir, CKPT_DIR))


def _step_dir(run_dir: str, step: int) -> str:
    return os.path.join(_ckpt_dir(run_dir), str(step))


DAMAGED_MARK = ".damaged"  # checkpoints/<step>.damaged: set aside by a resume (orbax lists no such step)


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class _HeldErrors:
    """Holds back the error records of orbax's logger (absl) from creation to :meth:`close`, which
    emits them (``emit``) or drops them (the save failed and says why itself)."""

    def __init__(self):
        import logging

        self.records: list = []
        self.logger = logging.getLogger("absl")
        self.logger.addFilter(self._hold)

    def _hold(self, record) -> bool:
        import logging

        if record.levelno >= logging.ERROR:
            self.records.append(record)
            return False
        return True

    def close(self, emit: bool) -> None:
        self.logger.removeFilter(self._hold)
        for r in self.records if emit else ():
            self.logger.handle(r)


class SaveError(RuntimeError):
    """A checkpoint could not be written (full disk, no permission ...); its partial files are removed.

    Attributes: ``step`` the update being saved, ``cause`` why (a few words, ``runfiles.write_cause``),
    ``saved`` whether the checkpoint itself is complete (only the files written after it failed)."""

    def __init__(self, step: int, cause: str, saved: bool):
        super().__init__(f"could not save update {step} ({cause})")
        self.step, self.cause, self.saved = step, cause, saved


def _manager(run_dir: str, create: bool = True):
    import orbax.checkpoint as ocp

    opts = ocp.CheckpointManagerOptions(max_to_keep=MAX_TO_KEEP, create=create,
                                        enable_async_checkpointing=False)
    return ocp.CheckpointManager(_ckpt_dir(run_dir), options=opts)


TMP_MARK = ".orbax-checkpoint-tmp"  # orbax names an unfinished save <step>.orbax-checkpoint-tmp[-<time>]


def remove_unfinished_saves(run_dir: str) -> list[str]:
    """Deletes what an interrupted save left in ``run_dir/checkpoints`` (orbax's temporary step
    folders, never listed as checkpoints); returns their names."""
    import shutil

    d = _ckpt_dir(run_dir)
    gone = sorted(n for n in (os.listdir(d) if os.path.isdir(d) else []) if TMP_MARK in n)
    for n in gone:
        shutil.rmtree(os.path.join(d, n), ignore_errors=True)
    return gone


class Checkpointer:
    """Saves the runner state of one run (synchronously: ``update`` donates its input buffers,
    so nothing may still read them after :meth:`save` returns). Keeps the last 3.

    The writer of a run directory: on creation it removes what an interrupted save left
    behind, and every save also rewrites ``config.json`` (so the folder's config is always the
    one of its latest checkpoint, also after a resume with overrides)."""

    def __init__(self, run_dir: str, cfg: TrainConfig, resumed_at: int | None = None):
        self.run_dir = run_dir
        self.cfg = cfg
        if jax.process_index() == 0:
            remove_unfinished_saves(run_dir)
        self._mgr = _manager(run_dir)
        if resumed_at is not None and jax.process_index() == 0:
            # checkpoints after the restored one failed their digest (restore fell back past them):
            # set aside, so the updates trained again are saved in their place
            for s in [s for s in self._mgr.all_steps() if s > resumed_at]:
                d = _step_dir(run_dir, s)
                aside = d + DAMAGED_MARK if not os.path.exists(d + DAMAGED_MARK) else f"{d}{DAMAGED_MARK}-{os.getpid()}"
                os.replace(d, aside)
                _say(f"set {d} aside as {os.path.basename(d)}{DAMAGED_MARK} (it failed its digest; update {s} is "
                     "trained again); delete it once you no longer need it")
            self._mgr.reload()

    def save(self, runner: RunnerState) -> int:
        """Saves ``runner`` under its update count; returns that step."""
        import orbax.checkpoint as ocp

        step = int(seeds.counter(runner.update))
        if step in (self._mgr.all_steps() or []):
            return step
        meta = {"update": step, "env_steps": seeds.counter(runner.env_steps)}
        saved = False
        held = _HeldErrors()  # a failing write: orbax logs each thread's traceback; SaveError says it in one line
        # ... and its writes still under way end in asyncio's "exception was never retrieved" records and
        # "Event loop is closed" errors, during the save or later (timing): dropped (kept after a failure)
        _quiet_closed_loop()
        import logging

        logging.getLogger("asyncio").addFilter(_unretrieved)
        try:
            self._mgr.save(step, args=ocp.args.Composite(
                state=ocp.args.StandardSave(_to_saveable(runner)),
                config=ocp.args.JsonSave(config_to_dict(self.cfg)),
                meta=ocp.args.JsonSave(meta)), force=True)
            self._mgr.wait_until_finished()
            if jax.process_index() == 0:
                write_digest(_step_dir(self.run_dir, step))  # last: a checkpoint with a digest is complete
                saved = True
                save_config(self.run_dir, self.cfg)
                export_policies(self.run_dir, self.cfg, runner)
        except Exception as e:  # noqa: BLE001 - a full disk, no permission ...: remove what is partial
            held.close(emit=False)
            if jax.process_index() == 0:
                self._remove_partial(step, saved)
            raise SaveError(step, write_cause(e), saved) from e
        held.close(emit=True)
        logging.getLogger("asyncio").removeFilter(_unretrieved)
        return step

    def _remove_partial(self, step: int, saved: bool) -> None:
        import shutil

        remove_unfinished_saves(self.run_dir)
        d = _step_dir(self.run_dir, step)
        if not saved and os.path.isdir(d):
            shutil.rmtree(d, ignore_errors=True)
        try:
            self._mgr.reload()
        except Exception:  # noqa: BLE001 - the run stops anyway
            pass

    def latest_step(self) -> int | None:
        return self._mgr.latest_step()

    def close(self) -> None:
        try:
            self._mgr.wait_until_finished()
        finally:
            self._mgr.close()


def latest_step(run_dir: str) -> int | None:
    """The newest saved update of a run, or None."""
    if not os.path.isdir(_ckpt_dir(run_dir)):
        return None
    mgr = _manager(run_dir, create=False)
    try:
        return mgr.latest_step()
    finally:
        mgr.close()


def _short(e: BaseException) -> str:
    """An orbax / TensorStore error in one line, without the TensorStore spec it appends."""
    return one_line(RuntimeError(str(e).split("See full TensorStore details")[0].rstrip(" .")), 300) \
        .removeprefix("RuntimeError: ")


def _quiet_closed_loop() -> None:
    """After a failed read, TensorStore's callbacks of the reads still under way call into orbax's
    closed event loop: each prints a "RuntimeError: Event loop is closed" traceback (hundreds) through
    ``sys.unraisablehook``, and orbax's read coroutines that failed with the first one print theirs
    ("Exception ignored in: <coroutine object _read_array_index_and_device_put>", with TensorStore's
    spec: 1,300 lines) when they are collected. Those alone are dropped (the failed restore says its
    one line); every other unraisable error is reported as before."""
    previous = sys.unraisablehook
    if getattr(previous, "_rspt_quiet", False):
        return

    def hook(args):
        if isinstance(args.exc_value, RuntimeError) and str(args.exc_value) == "Event loop is closed":
            return
        if getattr(args.object, "__name__", "") in _ORBAX_READS:
            return
        previous(args)

    hook._rspt_quiet = True
    sys.unraisablehook = hook


#: orbax's coroutines that read one array of a restore (their failures after the first are collected late)
_ORBAX_READS = ("_read_array_index_and_device_put",)


def _unretrieved(record) -> bool:
    """A logging filter: False for asyncio's "... exception was never retrieved" records (with the
    traceback of each TensorStore read a failed restore left behind)."""
    return "exception was never retrieved" not in str(record.msg)


def _verified_step(run_dir: str, steps: list[int], step: int | None) -> int:
    """``step`` (default: the newest of ``steps``) if its files match its digest; else, without a
    ``step`` asked for, the newest that does (one line says which file failed and which update is
    restored instead). A checkpoint without a digest is taken with one line saying so.

    Raises CheckpointError when the asked-for step, or every step, fails its digest."""
    bad = []
    for s in ([step] if step is not None else sorted(steps, reverse=True)):
        d = _step_dir(run_dir, s)
        if not has_digest(d):
            say_unverified(f"checkpoint {d}", cut=any(has_digest(_step_dir(run_dir, t)) for t in steps if t != s))
            problem = None
        else:
            problem = digest_problem(d)
        if problem is None:
            if bad:
                _say(f"checkpoint {'; '.join(bad)}: falling back to update {s}, the newest checkpoint that verifies")
            return s
        bad.append(f"{d} is damaged ({problem})")
    if step is not None:
        raise CheckpointError(f"checkpoint {bad[0]}: restore another update (saved: {steps})")
    raise CheckpointError(f"no checkpoint of {run_dir} verifies: {'; '.join(bad)}. Copy the run again from where "
                          "it trained")


def _changed_fields(saved: dict, given: dict, where: str = "") -> list[tuple[str, object, object]]:
    """``(dotted field, saved value, given value)`` of every leaf where two config dicts differ."""
    out = []
    for k in sorted(set(saved) | set(given)):
        a, b = saved.get(k), given.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _changed_fields(a, b, f"{where}{k}.")
        elif a != b:
            out.append((f"{where}{k}", a, b))
    return out


def restore(run_dir: str, cfg: TrainConfig | None = None, step: int | None = None,
            init=None) -> tuple[TrainConfig, RunnerState]:
    """Restores a run: ``(config, runner)``.

    Args:
      run_dir: the run directory (``runs/<name>``).
      cfg: config to restore into (default: the one saved with the checkpoint). Fields that
        change array shapes (num_envs, camera, network sizes ...) must match the saved run.
      step: update to restore (default: the latest).
      init: ``init(key) -> RunnerState`` of ``seeds.make_seeded_train(cfg)`` (``make_train``'s
        for one seed; default: built here); only traced with ``jax.eval_shape``.

    Raises:
      CheckpointError: no checkpoint, an unreadable one, one that does not fit ``cfg``, or none
        that matches its digest (``step`` given: that one does not).
    """
    import orbax.checkpoint as ocp

    if not os.path.isdir(_ckpt_dir(run_dir)):
        raise CheckpointError(
            f"no checkpoints in {run_dir} (expected {_ckpt_dir(run_dir)}): pass the directory of a run "
            "train.py has saved (runs/<name>), or start a new run without --resume")
    mgr = _manager(run_dir, create=False)
    try:
        steps = sorted(mgr.all_steps())
        if not steps:
            raise CheckpointError(f"{_ckpt_dir(run_dir)} holds no complete checkpoint (the run stopped before "
                                  "its first save?): start a new run without --resume")
        if step is not None and step not in steps:
            raise CheckpointError(f"no checkpoint of update {step} in {run_dir}; saved updates: {steps}")
        step = _verified_step(run_dir, steps, step)
        where = _step_dir(run_dir, step)
        changed = []  # (field, saved, given) where the given config is not the saved one
        saved_cfg = None
        if cfg is not None:
            try:
                saved = mgr.restore(step, args=ocp.args.Composite(config=ocp.args.JsonRestore()))["config"]
                saved_cfg = config_from_dict(saved)
                changed = _changed_fields(config_to_dict(saved_cfg), config_to_dict(cfg))
            except Exception:  # noqa: BLE001 - only words a message
                pass
        if cfg is None:
            try:
                saved = mgr.restore(step, args=ocp.args.Composite(config=ocp.args.JsonRestore()))
                cfg = config_from_dict(saved["config"])
            except CheckpointError:
                raise
            except Exception as e:  # noqa: BLE001
                raise CheckpointError(
                    f"checkpoint {where} is corrupt (its config cannot be read: {one_line(e, 160)}): move that "
                    f"directory aside to fall back to an earlier one (saved: {steps})") from e
        abstract = _abstract_state(cfg, init)
        same_shapes = None  # whether the saved config's state has the given one's shapes (None: not known)
        if changed and saved_cfg is not None:
            try:
                same_shapes = _shapes(abstract) == _shapes(_abstract_state(saved_cfg))
            except Exception:  # noqa: BLE001 - a saved config that no longer builds: orbax tells
                pass
            if same_shapes is False:
                # caught before orbax reads: its failed reads print tracebacks at exit (asyncio, GC)
                raise CheckpointError(_other_shapes_message(where, changed))
        _quiet_closed_loop()
        import logging

        logging.getLogger("asyncio").addFilter(_unretrieved)  # kept if the restore fails: its reads end later
        try:
            restored = _restore_state(mgr, step, _abstract_saveable(abstract))
            logging.getLogger("asyncio").removeFilter(_unretrieved)
        except Exception as e:  # noqa: BLE001
            if changed and same_shapes is None:  # the arrays of another config, as far as is known
                raise CheckpointError(_other_shapes_message(where, changed)) from e
            raise CheckpointError(
                f"checkpoint {where} could not be restored ({_short(e)}). If an older rspt_jax wrote it (its "
                "state's layout differs), use that version; if its files are damaged, move that directory "
                f"aside to fall back to an earlier one (saved: {steps})") from e
    finally:
        mgr.close()
    state = _from_saveable(restored, abstract)
    return cfg, state


def _shapes(tree) -> list:
    """(path, shape, dtype) of every leaf of an abstract pytree, in order."""
    return [(jax.tree_util.keystr(k), tuple(v.shape), str(v.dtype))
            for k, v in jax.tree_util.tree_leaves_with_path(tree)]


def _abstract_state(cfg, init=None):
    """The abstract RunnerState ``cfg``'s program makes (``init``: its ``init``, default built here;
    only traced with ``jax.eval_shape``)."""
    if init is None:
        _, init, _ = seeds.make_seeded_train(cfg)
    return jax.eval_shape(init, seeds.init_keys(cfg))


def _other_shapes_message(where: str, changed: list) -> str:
    diff = ", ".join(f"{k} {a} there, {b} here" for k, a, b in changed[:3])
    return (f"checkpoint {where} could not be restored into this config: it was saved with another "
            f"{'/'.join(k for k, _, _ in changed[:3])} ({diff}), and a resume keeps the saved array shapes "
            "(--num-envs, --num-seeds, camera, network sizes, method): drop the flags that change them "
            "(the checkpoint is fine)")


def seed_run_of(path: str) -> tuple[str, int] | None:
    """``(run directory, seed index)`` of one seed's folder of a multi-seed run
    (``runs/<name>/seed<s>`` or its ``policy/`` export), else None."""
    d = run_dir_of(path)
    m = re.fullmatch(r"seed(\d+)", os.path.basename(d))
    parent = os.path.dirname(d)
    if m is None or not os.path.isfile(os.path.join(parent, CONFIG_FILE)):
        return None
    try:
        cfg = load_config(parent)
    except CheckpointError:
        return None
    k = int(m.group(1)) - cfg.seed
    return (parent, k) if cfg.num_seeds > 1 and 0 <= k < cfg.num_seeds else None


def seed_dirs(run_dir: str) -> list[str]:
    """The per-seed folders ``run_dir/seed<s>`` of a multi-seed run (each loadable like a run
    directory by :func:`load_trained` and ``eval.py --checkpoint``); [] for a single-seed run."""
    cfg = load_config(run_dir)
    return [os.path.join(run_dir, seeds.SEED_DIR.format(s)) for s in seeds.seed_values(cfg)] \
        if cfg.num_seeds > 1 else []


def source_of(folder: str, update: int) -> dict:
    """What a table records of the networks it evaluated: ``{"path": the policy export or checkpoint
    folder (relative to the working directory when inside it, so a table committed with a repository
    names no machine's folders; else absolute), "update": the update it holds, "digest": the sha256
    of its digest.json (which pins every file it lists; None for one written before digests)}``."""
    import hashlib

    full = os.path.abspath(folder)
    rel = os.path.relpath(full)
    path = full if rel == ".." or rel.startswith(".." + os.sep) else rel
    digest = os.path.join(folder, DIGEST_FILE)
    if not os.path.isfile(digest):
        return {"path": path, "update": int(update), "digest": None}
    with open(digest, "rb") as f:
        return {"path": path, "update": int(update), "digest": hashlib.sha256(f.read()).hexdigest()}


def load_trained(path: str, source: dict | None = None) -> tuple[TrainConfig, dict, int]:
    """The networks of a run directory or a policy export: ``(config, params, update)``, with
    params as in :func:`rspt_jax.runs.policy_export.load_policy`; ``source`` (a dict) is filled with
    where they came from (:func:`source_of`: the export or the checkpoint, its update and digest).

    A run directory's ``policy/`` export is used when it holds the newest saved update (it
    is rewritten at every save; a stale or damaged one is skipped and the latest checkpoint
    restored instead). A bare export (no checkpoints beside it) is used as it is. One seed's
    folder of a multi-seed run (``runs/<name>/seed<s>``) works the same way, with the run's
    checkpoints; the run directory itself holds several policies and is refused.

    Raises:
      CheckpointError: nothing loadable at ``path``, or a multi-seed run directory.
    """
    seed_run = seed_run_of(path)
    latest = latest_step(seed_run[0] if seed_run else path)
    if policy_dir(path) is not None:
        try:
            cfg, params, meta = load_policy(path, check=True)
        except CheckpointError as e:
            if latest is None:
                raise
            print(f"{e}; loading the networks from the run's latest checkpoint instead", file=sys.stderr, flush=True)
        else:
            if latest is None or meta["update"] == latest:
                if source is not None:
                    source.update(source_of(policy_dir(path), meta["update"]))
                return cfg, params, meta["update"]
    run_dir = path
    if seed_run is not None:
        run_dir, k = seed_run
        cfg, runner = restore(run_dir)
        cfg, runner = seeds.seed_config(cfg, k), seeds.seed_runner(runner, k)
    elif latest is not None and load_config(path).num_seeds > 1:
        raise CheckpointError(f"{path} trained several seeds, one policy each: pass one of {seed_dirs(path)}")
    else:
        cfg, runner = restore(path)
    update = int(seeds.counter(runner.update))
    if source is not None:
        source.update(source_of(_step_dir(run_dir, update), update))
    return cfg, {k: getattr(runner, k).params for k in POLICY_PARTS}, update
