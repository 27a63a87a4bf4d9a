"""The run's config as json: :class:`~rspt_jax.rl.config.TrainConfig` <-> plain data, the
``config.json`` of a run directory, and the compatibility rules that let configs of older runs
load (fields added since, with the value those runs had; fields renamed since).

The on-disk form is ``dataclasses.asdict(cfg)`` (tuples as lists), written by :func:`save_config`,
inside every orbax checkpoint (``config/``) and inside every policy export (``params.msgpack``).
"""

from __future__ import annotations

import collections.abc
import dataclasses
import json
import os
import types
import typing
import warnings
from collections.abc import Sequence
from typing import Any

from rspt_jax.rl.config import TrainConfig
from rspt_jax.sim import scenes
from rspt_jax.runs.runfiles import CONFIG_FILE, CheckpointError, atomic_write


def parse_value(text: str, current: Any) -> Any:
    """``text`` as a value of the type of ``current`` (bool, int, float, str; None: a number if
    it reads as one, ``none`` for None, else the string; a tuple: comma-separated values, as many
    as it holds, each of its element's type, e.g. ``env.nav_speed=0.8,1.5``; an empty tuple: any
    number of them)."""
    if text.lower() == "none":
        return None
    if isinstance(current, tuple):
        parts = [p.strip() for p in text.split(",")] if text.strip() else []
        if not current:  # an empty default: any number of values, each a number if it reads as one
            return tuple(parse_value(p, None) for p in parts)
        if len(parts) != len(current):
            raise ValueError(f"expected {len(current)} comma-separated values, got {text!r}")
        return tuple(parse_value(p, c) for p, c in zip(parts, current))
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"expected true or false, got {text!r}")
        return text.lower() in ("true", "1")
    if isinstance(current, (int, float)) or current is None:
        for conv in ((int, float) if not isinstance(current, float) else (float,)):
            try:
                return conv(text)
            except ValueError:
                pass
        if current is not None:
            raise ValueError(f"expected a number, got {text!r}")
    return text


def apply_overrides(cfg: Any, sets: Sequence[str]) -> Any:
    """``cfg`` (a frozen dataclass tree) with ``KEY=VALUE`` overrides, KEY a dotted field path
    (``conv.impl=im2col``, ``env.substeps=2``; ``--set`` of the benchmark and of eval.py); raises
    ValueError naming the key."""
    for item in sets:
        key, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        path = key.split(".")

        def replace(node, names):
            if not dataclasses.is_dataclass(node) or names[0] not in {f.name for f in dataclasses.fields(node)}:
                raise ValueError(f"--set {item!r}: no field {names[0]!r} in {type(node).__name__}")
            value = getattr(node, names[0])
            if len(names) > 1:
                return dataclasses.replace(node, **{names[0]: replace(value, names[1:])})
            try:
                new = parse_value(text, value)
            except ValueError as e:
                raise ValueError(f"--set {item!r}: {e}") from None
            return dataclasses.replace(node, **{names[0]: new})

        cfg = replace(cfg, path)
    return cfg


def config_key(cfg) -> str:
    """A config (any frozen config dataclass) as one string, equal for configs equal up to tuple /
    list (a config parsed from flags or read back from JSON): the key of the in-process caches of
    built programs (``train_cli._programs``, ``evaluate.compiled``)."""
    return json.dumps(dataclasses.asdict(cfg), sort_keys=True, default=repr)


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


# Fields renamed since runs were saved: (section, old name) -> new name. A saved config with the
# old name loads (its value under the new name), so older runs resume and evaluate.
LEGACY_RENAMES = {("tracker_ppo", "lr"): "learning_rate", ("target_ppo", "lr"): "learning_rate"}


# The per-network conv fields of older runs, now the one ``conv`` section (``layers.ConvConfig``):
# (section, old field) -> ConvConfig field. The tracker's values become the run's ``conv``; the
# other networks' copies are dropped (the convolution's formulation changes no parameter).
LEGACY_CONV = {("tracker_net", "conv_impl"): "impl", ("tracker_net", "conv_dtype"): "dtype",
               ("target_net", "conv_impl"): None, ("target_net", "conv_dtype"): None,
               ("predictor", "conv_impl"): None}


def _legacy_conv(d: dict) -> dict:
    conv = {}
    for (section, old), new in LEGACY_CONV.items():
        if isinstance(d.get(section), dict) and old in d[section]:
            sec = dict(d[section])
            value = sec.pop(old)
            if new is not None:
                conv[new] = value
            d[section] = sec
    teacher = d.get("teacher")
    if isinstance(teacher, dict) and isinstance(teacher.get("net"), dict):  # a student's copy of its teacher's net
        d["teacher"] = {**teacher, "net": {k: v for k, v in teacher["net"].items() if k not in ("conv_impl", "conv_dtype")}}
    if conv and "conv" not in d:
        d["conv"] = conv
    return d


def _portable_family(d: dict) -> dict:
    """``d`` with an ``env.family`` that is the absolute path of a shipped family on another
    machine (``/elsewhere/scenes/families/curriculum/flexible_room_mid.toml``, no such file here)
    read as that family's name (``curriculum/flexible_room_mid``), when this checkout ships it."""
    env = d.get("env")
    fam = env.get("family") if isinstance(env, dict) else None
    if not (isinstance(fam, str) and os.path.isabs(fam) and fam.endswith(".toml")) or os.path.exists(fam):
        return d
    marker = "/scenes/families/"
    if marker not in fam:
        return d
    name = fam.rsplit(marker, 1)[1][: -len(".toml")]
    if not os.path.isfile(scenes.family_path(name)):  # the one rule of what a name stands for
        return d
    return {**d, "env": {**env, "family": name}}


def config_from_dict(d: dict) -> TrainConfig:
    """Inverse of :func:`config_to_dict`. Fields missing from ``d`` take today's defaults,
    except those of :data:`LEGACY_DEFAULTS`, which take the value older runs were trained with;
    the old names of :data:`LEGACY_RENAMES` are read as their new ones, the old per-network
    conv fields as the run's ``conv`` (:data:`LEGACY_CONV`), and a shipped family named by
    another machine's absolute path as its name (:func:`_portable_family`)."""
    d = _portable_family(_legacy_conv(dict(d)))
    for (section, old), new in LEGACY_RENAMES.items():
        if isinstance(d.get(section), dict) and old in d[section]:
            sec = dict(d[section])
            value = sec.pop(old)
            sec.setdefault(new, value)
            d[section] = sec
    for (section, field), value in LEGACY_DEFAULTS.items():
        if isinstance(d.get(section), dict) and field not in d[section]:
            d[section] = {**d[section], field: value}
    return _dataclass_from_dict(TrainConfig, d, "config")


def save_config(run_dir: str, cfg: TrainConfig) -> str:
    """Writes ``run_dir/config.json``; returns its path."""
    os.makedirs(run_dir, exist_ok=True)
    path = os.path.join(run_dir, CONFIG_FILE)
    atomic_write(path, json.dumps(config_to_dict(cfg), indent=2).encode())
    return path
