"""docs/gpu/merge_seeds.py: single-seed runs from the device joined into the driver's multi-seed
folder, and --expect's check that they are the driver's run under a recipe."""

import importlib.util
import json
import os
import shutil

import pytest

from rspt_jax.evaluate import experiments as X
from rspt_jax.evaluate import recipes
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import cli
from rspt_jax.runs.config_codec import save_config
from rspt_jax.sim import scenes

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
_spec = importlib.util.spec_from_file_location("merge_seeds", os.path.join(REPO, "docs", "gpu", "merge_seeds.py"))
M = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(M)


def _runs(tmp_path, run="vist", recipe="mixed", family=None, seeds=(0, 1, 2)):
    """Finished one-seed run folders as train_rows.sh brings them back, trained from a copy of the
    source tree (their family file given by the copy's absolute path)."""
    copy = tmp_path / "device_tree" / "curriculum"
    copy.mkdir(parents=True, exist_ok=True)
    src = scenes.family_path(recipes.MID_ROOM)
    shutil.copy(src, copy / os.path.basename(src))
    out = []
    for k in seeds:
        flags = X.run_flags(run, recipe) + ["--num-envs", "2048", "--total-env-steps", "24000000", "--seed", str(k)]
        flags += ["--env.family", family or str(copy / os.path.basename(src))]
        d = tmp_path / f"{run}_{recipe}_s{k}"
        d.mkdir()
        save_config(str(d), cli.parse(flags)[0])
        (d / "last_metrics.json").write_text(json.dumps({"success": 0.9}))
        (d / "policy").mkdir()
        out.append(str(d))
    return out


def test_expect_accepts_the_drivers_run_and_names_its_family_as_the_driver_does(tmp_path):
    runs = _runs(tmp_path)
    assert os.path.isabs(ckpt.load_config(runs[0]).env.family)
    out = tmp_path / "exp" / "runs" / "vist"
    M.main([str(out), *runs[::-1], "--expect", "vist:mixed"])
    cfg = ckpt.load_config(str(out))
    assert cfg.num_seeds == 3 and cfg.seed == 0 and cfg.method == "vist"
    assert cfg.env.family == recipes.MID_ROOM and cfg.env.target_mode == "mixed"
    assert sorted(os.listdir(out)) == ["config.json", "seed0", "seed1", "seed2"]
    assert os.path.exists(out / "seed1" / "last_metrics.json")
    # the experiment folder now holds the mixed recipe: the driver evaluates it under that one only
    assert X.recorded_recipe(str(tmp_path / "exp")) == "mixed"
    with pytest.raises(SystemExit, match="holds runs of the 'mixed' recipe"):
        M.main([str(tmp_path / "exp" / "runs" / "vist_paper"), *_runs(tmp_path / "p", recipe="paper", family=scenes.family_path(scenes.TRAIN_FAMILY)),
                "--expect", "vist:paper"])
    X.claim_recipe(X.Plan(out=str(tmp_path / "exp"), tables=("table2",), recipe="mixed"))
    with pytest.raises(ValueError, match="--recipe mixed"):
        X.claim_recipe(X.Plan(out=str(tmp_path / "exp"), tables=("table2",), recipe="paper"))


def test_expect_refuses_another_run_recipe_or_family_and_writes_nothing(tmp_path):
    runs = _runs(tmp_path)
    out = tmp_path / "exp" / "runs" / "x"
    with pytest.raises(SystemExit, match="method is 'vist', the driver's 'vt_rl'"):
        M.main([str(out), *runs, "--expect", "vt_rl:mixed"])
    with pytest.raises(SystemExit, match="env.target_mode is 'mixed', the driver's 'policy'"):
        M.main([str(out), *runs, "--expect", "vist:paper"])
    with pytest.raises(SystemExit, match="unknown recipe"):
        M.main([str(out), *runs, "--expect", "vist:nope"])
    dense = _runs(tmp_path / "d", family=scenes.family_path("curriculum/flexible_room_dense"))
    with pytest.raises(SystemExit, match="env.family"):
        M.main([str(out), *dense, "--expect", "vist:mixed"])
    assert not out.exists()
    M.main([str(out), *dense])  # without --expect only the seeds are checked
    assert ckpt.load_config(str(out)).env.family.endswith("flexible_room_dense.toml")
