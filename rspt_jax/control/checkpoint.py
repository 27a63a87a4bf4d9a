"""Checkpoints of a training run (orbax): the RunnerState pytree, the config and the update count.

Layout of a run directory::

    runs/<name>/config.json          resolved TrainConfig (dataclasses.asdict), written at a fresh
                                     start and with every save (that of the latest checkpoint)
    runs/<name>/checkpoints/<step>/  one orbax checkpoint per saved update (last 3 kept):
        state/   the RunnerState arrays (StandardSave)
        config/  the TrainConfig as json (so a checkpoint alone rebuilds the run)
        meta/    {"update": int, "env_steps": float}
    runs/<name>/policy/              the trained networks alone, rewritten at every save (MBs, not
        config.json                  the GBs of the runner's world grids): what eval.py and the
        params.msgpack               deployment API need, and what comes back from a remote GPU
        meta.json                    (see :func:`export_policy`, :func:`load_policy`)

A run of several seeds (``--num-seeds S``, rspt_jax/control/seeds.py) keeps all seeds in each
checkpoint (every state leaf with a leading seed axis) and writes one single-seed export per
seed, ``runs/<name>/seed<s>/policy/`` (``s`` = the seed's value, its config's ``seed``) instead
of ``runs/<name>/policy/`` (see :func:`export_policies`, :func:`seed_run_of`).

:func:`restore` rebuilds the config from the checkpoint and restores into an abstract template
(``jax.eval_shape`` of ``init``, nothing is computed), so evaluation needs only the run dir.

PRNG keys may be raw ``uint32`` arrays (``jax_default_prng_impl=rbg`` or ``PRNGKey``) or typed
key arrays (``jax.random.key``); typed keys are stored as their ``key_data``.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import json
import os
import re
import sys
import types
import typing
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rspt_jax.control import seeds
from rspt_jax.control.loop import RunnerState, TrainConfig

MAX_TO_KEEP = 3
CKPT_DIR = "checkpoints"
CONFIG_FILE = "config.json"
POLICY_DIR = "policy"
PARAMS_FILE = "params.msgpack"
META_FILE = "meta.json"
POLICY_PARTS = ("tracker", "target", "predictor")


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable or does not fit the config; the message says what to do."""


# ----------------------------------------------------------------------------- config <-> json
def config_to_dict(cfg: TrainConfig) -> dict:
    """The resolved config as plain json-able data (``dataclasses.asdict``; tuples become lists)."""
    return dataclasses.asdict(cfg)


def _build(tp: Any, value: Any, where: str) -> Any:
    """Rebuilds a value of type hint ``tp`` from its json form."""
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _dataclass_from_dict(tp, value, where)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        if isinstance(value, dict):
            for arg in typing.get_args(tp):
                if dataclasses.is_dataclass(arg):
                    return _dataclass_from_dict(arg, value, where)
        if isinstance(value, list):
            for arg in typing.get_args(tp):
                if typing.get_origin(arg) in (tuple, list) or arg in (tuple, list):
                    return _build(arg, value, where)
        return value
    if origin is tuple or tp is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v, where) for v in value)
        if args and len(args) == len(value):
            return tuple(_build(a, v, where) for a, v in zip(args, value))
        return tuple(value)
    if origin is list:
        (arg,) = typing.get_args(tp) or (Any,)
        return [_build(arg, v, where) for v in value]
    if origin in (collections.abc.Sequence, typing.Sequence) and isinstance(value, list):
        (arg,) = typing.get_args(tp) or (Any,)
        return tuple(_build(arg, v, where) for v in value)
    if tp is float and isinstance(value, int):
        return float(value)
    return value


def _dataclass_from_dict(cls: type, d: dict, where: str) -> Any:
    if not isinstance(d, dict):
        raise CheckpointError(f"{where}: expected an object for {cls.__name__}, got {d!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(d) - names)
    if unknown:
        warnings.warn(f"{where}: ignoring config keys this version does not know: {unknown}")
    kwargs = {k: _build(hints[k], v, f"{where}.{k}") for k, v in d.items() if k in names}
    return cls(**kwargs)


# Fields added after runs were saved, with the value that reproduces those runs (a field
# missing from a saved config takes this, not today's default).
LEGACY_DEFAULTS = {("perception", "map_excludes_target"): False}


def config_from_dict(d: dict) -> TrainConfig:
    """Inverse of :func:`config_to_dict`. Fields missing from ``d`` take today's defaults,
    except those of :data:`LEGACY_DEFAULTS`, which take the value older runs were trained with."""
    d = dict(d)
    for (section, field), value in LEGACY_DEFAULTS.items():
        if isinstance(d.get(section), dict) and field not in d[section]:
            d[section] = {**d[section], field: value}
    return _dataclass_from_dict(TrainConfig, d, "config")


def save_config(run_dir: str, cfg: TrainConfig) -> str:
    """Writes ``run_dir/config.json``; returns its path."""
    os.makedirs(run_dir, exist_ok=True)
    path = os.path.join(run_dir, CONFIG_FILE)
    _atomic_write(path, json.dumps(config_to_dict(cfg), indent=2).encode())
    return path


def load_config(run_dir: str) -> TrainConfig:
    """The config of a run: from its latest checkpoint, else from ``config.json``."""
    mgr = _manager(run_dir, create=False) if os.path.isdir(_ckpt_dir(run_dir)) else None
    try:
        step = mgr.latest_step() if mgr is not None else None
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
        raise CheckpointError(f"{path} is not a valid config ({_one_line(e)}); restore it from the run's checkpoint "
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
        from jax._src.lax.lax import _convert_element_type  # no public way to set weak_type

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


# ----------------------------------------------------------------------------- manager
def _ckpt_dir(run_dir: str) -> str:
    return os.path.abspath(os.path.join(run_dir, CKPT_DIR))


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

    def __init__(self, run_dir: str, cfg: TrainConfig):
        self.run_dir = run_dir
        self.cfg = cfg
        if jax.process_index() == 0:
            remove_unfinished_saves(run_dir)
        self._mgr = _manager(run_dir)

    def save(self, runner: RunnerState) -> int:
        """Saves ``runner`` under its update count; returns that step."""
        import orbax.checkpoint as ocp

        step = int(seeds.counter(runner.update))
        if step in (self._mgr.all_steps() or []):
            return step
        meta = {"update": step, "env_steps": seeds.counter(runner.env_steps)}
        self._mgr.save(step, args=ocp.args.Composite(
            state=ocp.args.StandardSave(_to_saveable(runner)),
            config=ocp.args.JsonSave(config_to_dict(self.cfg)),
            meta=ocp.args.JsonSave(meta)), force=True)
        self._mgr.wait_until_finished()
        if jax.process_index() == 0:
            save_config(self.run_dir, self.cfg)
            export_policies(self.run_dir, self.cfg, runner)
        return step

    def latest_step(self) -> int | None:
        return self._mgr.latest_step()

    def close(self) -> None:
        self._mgr.wait_until_finished()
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
      CheckpointError: no checkpoint, an unreadable one, or one that does not fit ``cfg``.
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
        if step is None:
            step = steps[-1]
        elif step not in steps:
            raise CheckpointError(f"no checkpoint of update {step} in {run_dir}; saved updates: {steps}")
        where = os.path.join(_ckpt_dir(run_dir), str(step))
        if cfg is None:
            try:
                saved = mgr.restore(step, args=ocp.args.Composite(config=ocp.args.JsonRestore()))
                cfg = config_from_dict(saved["config"])
            except CheckpointError:
                raise
            except Exception as e:  # noqa: BLE001
                raise CheckpointError(
                    f"checkpoint {where} is corrupt (its config cannot be read: {type(e).__name__}: {e}). "
                    f"Delete that directory to resume from an earlier one (saved: {steps}), "
                    "or start a new run without --resume") from e
        if init is None:
            _, init, _ = seeds.make_seeded_train(cfg)
        abstract = jax.eval_shape(init, seeds.init_keys(cfg))
        try:
            out = mgr.restore(step, args=ocp.args.Composite(
                state=ocp.args.StandardRestore(_abstract_saveable(abstract))))
        except Exception as e:  # noqa: BLE001
            raise CheckpointError(
                f"checkpoint {where} could not be restored ({type(e).__name__}: {str(e)[:500]}). If the config "
                "changed array shapes (--num-envs, --num-seeds, camera, network sizes, method), resume with the saved config; "
                f"if the files are damaged, delete that directory to fall back to an earlier one (saved: {steps}) "
                "or start a new run without --resume") from e
    finally:
        mgr.close()
    state = _from_saveable(out["state"], abstract)
    return cfg, state


# ----------------------------------------------------------------------------- policy export
def _one_line(e: BaseException, limit: int = 300) -> str:
    return " ".join(f"{type(e).__name__}: {e}".split())[:limit]


def _atomic_write(path: str, data: bytes) -> None:
    """Writes ``data`` to ``path`` through a unique temporary file in the same folder (flushed
    and fsynced, then renamed), so a reader sees the old file or the new one, never a part."""
    import tempfile

    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path) or ".", prefix=os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def export_policy(out_dir: str, cfg: TrainConfig, runner: RunnerState) -> str:
    """Writes the trained networks of ``runner`` (tracker, target, predictor parameters), the
    config and the update count to ``out_dir``; returns ``out_dir``.

    ``params.msgpack`` alone holds all of it (one atomic file: parameters, ``meta`` with the
    update count, and the config as json); ``config.json`` and ``meta.json`` beside it are
    copies for people. It is all that :func:`load_policy`, ``eval.py --checkpoint`` and
    ``rspt_jax.evaluate.deploy.DeployedTracker.from_checkpoint`` need.
    """
    from flax import serialization

    os.makedirs(out_dir, exist_ok=True)
    meta = {"update": int(jax.device_get(runner.update)), "env_steps": float(jax.device_get(runner.env_steps))}
    config = json.dumps(config_to_dict(cfg), indent=2)
    blob = {k: serialization.to_state_dict(jax.device_get(getattr(runner, k).params)) for k in POLICY_PARTS}
    blob["meta"] = meta
    blob["config_json"] = config
    _atomic_write(os.path.join(out_dir, PARAMS_FILE), serialization.msgpack_serialize(blob))
    _atomic_write(os.path.join(out_dir, CONFIG_FILE), config.encode())
    _atomic_write(os.path.join(out_dir, META_FILE), json.dumps(meta).encode())
    return out_dir


def export_policies(run_dir: str, cfg: TrainConfig, runner: RunnerState, name: str = POLICY_DIR) -> list[str]:
    """The policy exports of a run: ``run_dir/<name>`` for one seed (:func:`export_policy`);
    for ``cfg.num_seeds > 1`` one single-seed export per seed, ``run_dir/seed<s>/<name>``, with
    that seed's config (``seeds.seed_config``). Returns the folders written."""
    if cfg.num_seeds == 1:
        return [export_policy(os.path.join(run_dir, name), cfg, runner)]
    nets = runner.replace(env=None, percept_state=None, percept=None)  # no copies of the envs' states
    return [export_policy(os.path.join(run_dir, seeds.SEED_DIR.format(s), name), seeds.seed_config(cfg, k),
                          seeds.seed_runner(nets, k))
            for k, s in enumerate(seeds.seed_values(cfg))]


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


def policy_dir(path: str) -> str | None:
    """The policy export of ``path`` (the export itself, or a run directory's ``policy/``), or None."""
    for d in (path, os.path.join(path, POLICY_DIR)):
        if os.path.isfile(os.path.join(d, PARAMS_FILE)):
            return d
    return None


def run_dir_of(path: str) -> str:
    """The run directory of ``path``: the parent of a ``runs/<name>/policy`` export, else ``path``."""
    path = os.path.abspath(path)
    if os.path.basename(path) == POLICY_DIR and policy_dir(path) == path:
        return os.path.dirname(path)
    return path


def _first_mismatch(want, got, where: str = "") -> str | None:
    """Key path and shapes of the first leaf where two nested dicts of arrays differ."""
    if isinstance(want, dict) or isinstance(got, dict):
        if not (isinstance(want, dict) and isinstance(got, dict)) or set(want) != set(got):
            keys_w = sorted(want) if isinstance(want, dict) else type(want).__name__
            keys_g = sorted(got) if isinstance(got, dict) else type(got).__name__
            return f"{where or '/'}: keys {keys_g} where {keys_w} were expected"
        for k in sorted(want):
            bad = _first_mismatch(want[k], got[k], f"{where}/{k}")
            if bad:
                return bad
        return None
    if tuple(np.shape(got)) != tuple(want.shape) or np.dtype(got.dtype) != np.dtype(want.dtype):
        return f"{where}: {np.dtype(got.dtype).name}{tuple(np.shape(got))} where {np.dtype(want.dtype).name}" \
               f"{tuple(want.shape)} was expected"
    return None


def load_policy(path: str, check: bool = False) -> tuple[TrainConfig, dict, dict]:
    """Loads a policy export: ``(config, params, meta)``.

    Args:
      path: a run directory (``runs/<name>``, whose ``policy/`` is read) or a policy export.
      check: compare every parameter's shape and dtype with what ``make_train(config)``
        initialises (only traced with ``jax.eval_shape``).

    Returns:
      the config, ``{"tracker": ..., "target": ..., "predictor": ...}`` parameter trees
      (numpy arrays), and ``{"update": int, "env_steps": float}``.

    Raises:
      CheckpointError: no export, an unreadable one, or parameters that do not fit the config.
    """
    from flax import serialization

    d = policy_dir(path)
    if d is None:
        raise CheckpointError(f"no policy export in {path} (expected {os.path.join(path, POLICY_DIR, PARAMS_FILE)}): "
                              "pass a run directory train.py has saved, or export one with "
                              "python -m rspt_jax.control.checkpoint export runs/<name>")
    run_dir = run_dir_of(d) if os.path.basename(os.path.abspath(d)) == POLICY_DIR else None
    try:
        with open(os.path.join(d, PARAMS_FILE), "rb") as f:
            blob = serialization.msgpack_restore(f.read())
        missing = [k for k in (*POLICY_PARTS, "meta", "config_json") if not isinstance(blob, dict) or k not in blob]
        if missing:
            raise ValueError(f"missing entries {missing}")
        cfg = config_from_dict(json.loads(blob["config_json"]))
        meta = {"update": int(blob["meta"]["update"]), "env_steps": float(blob["meta"]["env_steps"])}
    except CheckpointError:
        raise
    except Exception as e:  # noqa: BLE001
        again = (f"python -m rspt_jax.control.checkpoint export {run_dir}" if run_dir
                 else "python -m rspt_jax.control.checkpoint export runs/<name> --out DIR")
        raise CheckpointError(f"policy export {d} is corrupt ({_one_line(e)}): delete it and write it again "
                              f"from a checkpoint ({again})") from e
    params = {k: blob[k] for k in POLICY_PARTS}
    if check:
        from rspt_jax.control.loop import make_train

        abstract = jax.eval_shape(make_train(cfg)[1], jax.random.PRNGKey(0))
        for part in POLICY_PARTS:
            bad = _first_mismatch(serialization.to_state_dict(getattr(abstract, part).params), params[part], part)
            if bad:
                raise CheckpointError(f"policy export {d} does not fit its config ({bad}): it was written by another "
                                      "version of rspt_jax (network or observation shapes changed); evaluate it with "
                                      "that version")
    return cfg, params, meta


def load_trained(path: str) -> tuple[TrainConfig, dict, int]:
    """The networks of a run directory or a policy export: ``(config, params, update)``, with
    params as in :func:`load_policy`.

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
        except CheckpointError:
            if latest is None:
                raise
        else:
            if latest is None or meta["update"] == latest:
                return cfg, params, meta["update"]
    if seed_run is not None:
        run_dir, k = seed_run
        cfg, runner = restore(run_dir)
        cfg, runner = seeds.seed_config(cfg, k), seeds.seed_runner(runner, k)
    elif latest is not None and load_config(path).num_seeds > 1:
        raise CheckpointError(f"{path} trained several seeds, one policy each: pass one of {seed_dirs(path)}")
    else:
        cfg, runner = restore(path)
    return cfg, {k: getattr(runner, k).params for k in POLICY_PARTS}, int(jax.device_get(runner.update))


# ----------------------------------------------------------------------------- guards
@jax.jit
def params_finite(runner: RunnerState) -> jax.Array:
    """() bool: every parameter of tracker, target and predictor is finite (one all-reduce)."""
    leaves = jax.tree_util.tree_leaves((runner.tracker.params, runner.target.params, runner.predictor.params))
    ok = jnp.bool_(True)
    for x in leaves:
        if jnp.issubdtype(x.dtype, jnp.inexact):
            ok = ok & jnp.all(jnp.isfinite(x))
    return ok


def nonfinite_metrics(metrics: dict) -> list[str]:
    """Names of metrics (host values) that are NaN or inf."""
    return sorted(k for k, v in metrics.items() if not np.all(np.isfinite(np.asarray(v))))


def is_oom(err: BaseException) -> bool:
    """True for an XLA out-of-memory error."""
    return "RESOURCE_EXHAUSTED" in str(err) or "Out of memory" in str(err)


# ----------------------------------------------------------------------------- command line
def main(argv=None) -> int:
    """``python -m rspt_jax.control.checkpoint export runs/<name> [--step N] [--out DIR]``: writes
    the policy export of a saved checkpoint (default ``runs/<name>/policy``)."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m rspt_jax.control.checkpoint",
                                description="Export the trained networks of a run (small; for eval.py and deploy).")
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export", help="write runs/<name>/policy from a checkpoint")
    e.add_argument("run_dir")
    e.add_argument("--step", type=int, default=None, help="update to export (default: the latest)")
    e.add_argument("--out", default=None,
                   help="output directory (default: <run_dir>/policy, or <run_dir>/policy-<step> with --step; "
                        "a multi-seed run writes <dir>/seed<s>/policy[-<step>] per seed, <dir> = --out or <run_dir>)")
    ns = p.parse_args(argv)
    name = POLICY_DIR if ns.step is None else f"{POLICY_DIR}-{ns.step}"
    try:
        cfg, runner = restore(ns.run_dir, step=ns.step)
        if cfg.num_seeds == 1 and ns.out is not None:
            outs = [export_policy(ns.out, cfg, runner)]
        else:
            outs = export_policies(ns.out or ns.run_dir, cfg, runner, name)
    except (CheckpointError, OSError) as err:
        print(f"export: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print(f"wrote {', '.join(outs)} (update {int(seeds.counter(runner.update))})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
