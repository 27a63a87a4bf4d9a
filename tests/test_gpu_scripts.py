"""docs/gpu/recipe_rows.sh's run specs, with train_queue.sh replaced by a stub that records them:
what each run of a recipe is trained with, the runs that start from another included."""

import os
import shutil
import subprocess
import sys

import pytest

from rspt_jax.evaluate import experiments
from rspt_jax.runs import cli

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture()
def recipe_rows(tmp_path):
    """Runs a copy of recipe_rows.sh beside a train_queue.sh that writes its arguments, one a line;
    returns (rc, output, the specs it was handed)."""
    gpu = tmp_path / "gpu"
    gpu.mkdir()
    shutil.copy(os.path.join(REPO, "docs", "gpu", "recipe_rows.sh"), gpu)
    got = tmp_path / "specs.txt"
    (gpu / "train_queue.sh").write_text(f'shift; printf "%s\\n" "$@" > {got}\n')

    def call(*args, **env):
        path = os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"]
        res = subprocess.run(["bash", str(gpu / "recipe_rows.sh"), *args], cwd=REPO, capture_output=True,
                             text=True, env={**os.environ, "PATH": path, "TREE": ".", **env}, timeout=120)
        specs = got.read_text().splitlines() if got.exists() else []
        return res.returncode, res.stdout + res.stderr, specs
    return call


def _parsed(spec: str):
    """(run name, config) of one train_queue spec ``TREE:NAME flags...``."""
    head, *flags = spec.split()
    return head.split(":", 1)[1], cli.parse(flags)


def test_a_run_that_starts_from_another_starts_from_its_seed_of_the_same_recipe(recipe_rows):
    rc, out, specs = recipe_rows("mixed", "570", "advat:1", "advat_plus:1")
    assert rc == 0, out
    (first, _), (name, (cfg, run)) = (_parsed(s) for s in specs)
    assert (first, name) == ("advat_mixed_s1", "advat_plus_mixed_s1")
    assert run.init_from == "runs/advat_mixed_s1"
    want = cli.parse([*experiments.run_flags("advat_plus", "mixed"), "--num-envs", "2048",
                      "--total-env-steps", "24000000", "--seed", "1"])[0]
    assert cfg == want


def test_a_tagged_variant_chains_its_own_runs(recipe_rows):
    rc, out, specs = recipe_rows("mixed", "570", "ts_teacher:0", "ts:0", TAG="tgpose",
                                 EXTRA="--target-net.no-use-map")
    assert rc == 0, out
    name, (cfg, run) = _parsed(specs[1])
    assert name == "ts_mixed_tgpose_s0" and run.teacher_from == "runs/ts_teacher_mixed_tgpose_s0"
    assert not cfg.target_net.use_map


def test_a_run_whose_first_stage_is_missing_is_refused_in_one_line(recipe_rows):
    rc, out, specs = recipe_rows("mixed", "570", "advat:0", "advat_plus:1")
    assert rc == 2 and specs == []
    assert out.strip().splitlines() == [
        "recipe_rows.sh: advat_plus:1 starts from advat_mixed_s1: put advat:1 before it, or copy its run "
        "folder (docs/maps/runs/advat_mixed_s1) into ./runs/"]
