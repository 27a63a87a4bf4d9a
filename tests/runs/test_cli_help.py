"""``train.py --help``: every flag has its help text; values derived from ``--method`` are not flags;
the committed runs' config.json files still load."""

import dataclasses
import glob
import json
import os
import re

import pytest

from rspt_jax import ranges
from rspt_jax.methods import METHODS
from rspt_jax.rl.config import TrainConfig
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import cli
from rspt_jax.runs import config_codec as codec

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DERIVED = ("--tracker-net.use-map", "--tracker-net.use-pred", "--tracker-net.num-actions",
           "--target-net.num-actions", "--tracker-net.use-vis", "--tracker-net.use-box", "--tracker-net.image-kind",
           "--tracker-net.image-frames",
           # every map CNN's copy of the run's one conv config (--conv.impl / --conv.dtype)
           *(f"--{net}.conv.{k}" for net in ("tracker-net", "target-net", "predictor") for k in ("impl", "dtype")))


def help_text(monkeypatch, capsys) -> str:
    monkeypatch.setenv("COLUMNS", "80")  # one column of boxes (a wide terminal puts them side by side)
    with pytest.raises(SystemExit) as e:
        cli.parse(["--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def flag_help(text: str) -> dict[str, str]:
    """{flag: its help text without the ``(default: ...)`` tyro appends}. An entry is one or more
    lines starting with a flag (its names) and the lines indented deeper under them (its help);
    tyro's box characters (a terminal) or plain text (a pipe) read the same."""
    entries: dict[str, list[str]] = {}
    current, indent = None, 0
    for raw in text.splitlines():
        body = raw.rstrip().removesuffix("│").removeprefix("│").rstrip()
        stripped = body.lstrip()
        depth = len(body) - len(stripped)
        if current is not None and stripped and depth > indent:  # (a help line may start with a flag)
            entries[current].append(stripped)
        elif re.fullmatch(r"-h|--[a-z][a-z0-9.-]*", stripped.split(",")[0].split(" ")[0]):
            if current is None or entries[current]:
                current, indent = stripped.split(",")[0].split(" ")[0], depth
                entries[current] = []
        else:
            current = None
    out = {}
    for name, lines in entries.items():
        joined = re.sub(r"\s+", " ", " ".join(lines))
        out[name] = re.sub(r"\(default: [^)]*\)\s*$", "", joined).strip()
    return out


def test_every_train_flag_has_help(monkeypatch, capsys):
    helps = flag_help(help_text(monkeypatch, capsys))
    # the reading above sees every flag: one per leaf of the config tree, plus the run options
    # (the teacher's config, TrainConfig.teacher, is --teacher-from's: no flags)
    leaves = [p for p, *_ in ranges.leaves(TrainConfig()) if not p.startswith("teacher.")]
    assert len(helps) > 100 and {"--method", "--tracker-ppo.learning-rate", "--target-net.dist-scale", "--small"} <= set(helps)
    for path in leaves:
        if cli.flag(path) not in DERIVED:
            assert cli.flag(path) in helps, f"{cli.flag(path)} missing from train.py --help"
    empty = sorted(k for k, v in helps.items() if not v)
    assert not empty, f"flags without help text: {empty}"


def test_ppo_and_net_help_keeps_units_and_sources(monkeypatch, capsys):
    helps = flag_help(help_text(monkeypatch, capsys))
    assert "PureJaxRL" in helps["--tracker-ppo.gamma"] and "discount" in helps["--target-ppo.gamma"]
    assert "2.5 m" in helps["--target-net.dist-scale"]
    assert "(16, 32, 32)" in helps["--tracker-net.conv-features"]


def test_values_derived_from_the_method_are_not_flags(monkeypatch, capsys):
    helps = flag_help(help_text(monkeypatch, capsys))
    assert not set(DERIVED) & set(helps)
    assert not any(h.startswith("--teacher.") for h in helps) and "--teacher-from" in helps
    assert {"--conv.impl", "--conv.dtype"} <= set(helps)
    for bad in (["--tracker-net.no-use-map"], ["--tracker-net.use-pred"], ["--tracker-net.num-actions", "5"]):
        with pytest.raises(cli.UsageError, match="Unrecognized options"):  # one line, exit 2 from train.py
            cli.parse(bad)
    for method in METHODS:
        cfg, _ = cli.parse(["--method", method])
        assert (cfg.tracker_net.use_map, cfg.tracker_net.use_pred) == (cfg.use_map, cfg.use_pred)
        assert cfg.tracker_net.use_vis == cfg.use_vis
        assert cfg.tracker_net.image_kind == (cfg.image.kind if cfg.image else "")
        # also when built in code, and after dataclasses.replace of the method
        assert TrainConfig(method=method).tracker_net == cfg.tracker_net
        other = dataclasses.replace(TrainConfig(), method=method)
        assert (other.tracker_net.use_map, other.tracker_net.use_pred) == (other.use_map, other.use_pred)


COMMITTED = sorted(glob.glob(os.path.join(REPO, "docs", "runs", "*", "config.json"))
                   + glob.glob(os.path.join(REPO, "docs", "runs", "*", "policy", "config.json")))


@pytest.mark.parametrize("path", COMMITTED, ids=lambda p: os.path.relpath(p, REPO))
def test_committed_run_configs_still_load(path):
    with open(path) as f:
        d = json.load(f)
    cfg = codec.config_from_dict(d)
    assert cfg.method == d["method"] and cfg.num_envs == d["num_envs"]
    assert cfg.tracker_ppo.learning_rate == d["tracker_ppo"]["lr"] and cfg.env.family == d["env"]["family"]
    assert (cfg.tracker_net.use_map, cfg.tracker_net.use_pred) == (cfg.use_map, cfg.use_pred)
    assert codec.config_from_dict(json.loads(json.dumps(codec.config_to_dict(cfg)))) == cfg
    # the folder's own loader (a policy export or a run without checkpoints reads config.json)
    assert ckpt.load_config(os.path.dirname(path)) == cfg


def test_committed_run_configs_exist():
    assert len(COMMITTED) >= 3
