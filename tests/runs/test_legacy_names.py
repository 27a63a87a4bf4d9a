"""``PPOConfig.lr`` became ``learning_rate`` (the predictor's name): configs saved by older runs
(config.json, a checkpoint's config, a policy export) and the old flags still read, so old runs
resume and evaluate with the learning rate they were trained with."""

import dataclasses
import json
import warnings

from rspt_jax.rl.config import TrainConfig
from rspt_jax.rl.ppo import PPOConfig
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import cli
from rspt_jax.runs import config_codec as codec


def _old_style(cfg: TrainConfig) -> dict:
    d = codec.config_to_dict(cfg)
    for section in ("tracker_ppo", "target_ppo"):
        d[section]["lr"] = d[section].pop("learning_rate")
    return d


def test_old_config_key_reads_as_learning_rate(tmp_path):
    cfg = dataclasses.replace(TrainConfig(), tracker_ppo=PPOConfig(learning_rate=1e-3),
                              target_ppo=PPOConfig(learning_rate=2e-3))
    old = _old_style(cfg)
    assert "learning_rate" not in old["tracker_ppo"] and old["tracker_ppo"]["lr"] == 1e-3
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "ignoring config keys" warning either
        back = codec.config_from_dict(old)
    assert back == cfg and back.tracker_ppo.learning_rate == 1e-3 and back.target_ppo.learning_rate == 2e-3
    # a run directory of an older version (what --resume and eval.py read when no checkpoint is readable)
    (tmp_path / "config.json").write_text(json.dumps(old))
    assert ckpt.load_config(str(tmp_path)) == cfg
    # written back in today's spelling
    assert "learning_rate" in codec.config_to_dict(back)["tracker_ppo"]


def test_old_flags_still_parse():
    cfg, _ = cli.parse(["--tracker-ppo.lr", "1e-4", "--target-ppo.lr=5e-4"])
    assert (cfg.tracker_ppo.learning_rate, cfg.target_ppo.learning_rate) == (1e-4, 5e-4)
    cfg, _ = cli.parse(["--tracker-ppo.learning-rate", "2e-4"])
    assert cfg.tracker_ppo.learning_rate == 2e-4


def test_every_committed_run_config_loads_and_needs_the_legacy_tables():
    """The committed runs (docs/runs, docs/results/runs) are evaluated from their saved configs,
    which use the old spellings: each loads without a warning, and at least one of them needs
    LEGACY_RENAMES (``lr``) and LEGACY_DEFAULTS (a field it lacks): docs/design.md, "Old run
    folders", keeps the tables for that reason."""
    import glob
    import os

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    paths = sorted(set(glob.glob(os.path.join(root, "docs", "runs", "**", "config.json"), recursive=True)
                       + glob.glob(os.path.join(root, "docs", "results", "runs", "**", "config.json"), recursive=True)))
    assert paths
    renamed = defaulted = 0
    for p in paths:
        with open(p) as f:
            d = json.load(f)
        renamed += any(isinstance(d.get(s), dict) and old in d[s] for (s, old) in codec.LEGACY_RENAMES)
        defaulted += any(isinstance(d.get(s), dict) and k not in d[s] for (s, k) in codec.LEGACY_DEFAULTS)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            cfg = codec.config_from_dict(d)
        assert isinstance(cfg, TrainConfig), p
    assert renamed and defaulted


def test_old_per_network_conv_fields_read_as_the_one_conv_config(tmp_path):
    """Runs saved when each network had its own ``conv_impl`` / ``conv_dtype`` load with those values
    as the run's ``conv`` (every map CNN follows it), without a warning; the old flags parse into it,
    and old flags that ask for two different convolutions are one line."""
    import pytest

    from rspt_jax.layers import ConvConfig

    cfg = dataclasses.replace(TrainConfig(), conv=ConvConfig("im2col", "bfloat16"))
    old = codec.config_to_dict(cfg)
    del old["conv"]
    for section in ("tracker_net", "target_net", "predictor", "teacher"):
        sec = old[section]["net"] if section == "teacher" else old[section]
        del sec["conv"]
        sec["conv_impl"] = "im2col"
        if section != "predictor":
            sec["conv_dtype"] = "bfloat16"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = codec.config_from_dict(old)
    assert back == cfg and back.target_net.conv == back.predictor.conv == ConvConfig("im2col", "bfloat16")
    got, _ = cli.parse(["--tracker-net.conv-impl", "im2col", "--target-net.conv-impl=im2col",
                        "--tracker-net.conv-dtype", "bfloat16"])
    assert got.conv == ConvConfig("im2col", "bfloat16") and got.predictor.conv.impl == "im2col"
    with pytest.raises(cli.UsageError, match="--conv.impl is one value"):
        cli.parse(["--tracker-net.conv-impl", "im2col", "--predictor.conv-impl", "lax"])


def test_a_shipped_family_named_by_another_machines_path_reads_as_its_name(tmp_path):
    """A run trained in another checkout records its shipped family by that checkout's absolute
    path (the committed mixed-game VisT and VT+RL runs do): it loads as the family's name, so the
    run evaluates here; a path to a family that is not shipped, or to a file that exists, stays."""
    import glob
    import os

    from rspt_jax.sim import scenes

    cfg = TrainConfig()
    d = codec.config_to_dict(cfg)
    elsewhere = "/nowhere/checkout/scenes/families/curriculum/flexible_room_mid.toml"
    d["env"]["family"] = elsewhere
    assert not os.path.exists(elsewhere)
    back = codec.config_from_dict(d)
    assert back.env.family == "curriculum/flexible_room_mid"
    assert os.path.isfile(scenes.family_path(back.env.family))
    for kept in ("/nowhere/checkout/scenes/families/no_such_family.toml", "/nowhere/mine.toml",
                 str(tmp_path / "scenes" / "families" / "mine.toml")):
        if kept.startswith(str(tmp_path)):
            os.makedirs(os.path.dirname(kept))
            open(kept, "w").close()
        d["env"]["family"] = kept
        assert codec.config_from_dict(d).env.family == kept
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    moved = 0
    for p in sorted(glob.glob(os.path.join(root, "docs", "results", "mixed", "runs", "*", "seed*", "policy",
                                           "config.json"))):
        with open(p) as f:
            fam = json.load(f)["env"]["family"]
        # a path of another checkout (it may exist here too, as .old/head's copy of the tree does)
        moved += os.path.isabs(fam) and os.path.commonpath([fam, scenes.FAMILIES_DIR]) != scenes.FAMILIES_DIR
        assert os.path.isfile(scenes.family_path(ckpt.load_config(os.path.dirname(p)).env.family)), p
    assert moved
