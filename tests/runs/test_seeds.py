"""``--num-seeds``: S seeds in one program train exactly like S single-seed runs.

The config is tests/runs/test_checkpoint.py's ``tiny_config()`` (== test_train_loop's
``learn_config()``), so with the persistent compilation cache the single-seed update is the
program those modules compile; the seeded update is compiled once here and served from the
cache to train.py's in-process run below.

Tolerance: seed k of the seeded program runs the same operations as the single-seed run of
seed ``cfg.seed + k``, inside a ``lax.map`` over the seeds; XLA may fuse and order the float
reductions of the two programs differently, so values agree to float32 rounding (seen: <= 5e-6
after 3 updates), not bit for bit. Integer state (PRNG keys, step counters, actions) must agree exactly. Two
seeds sharing a key, or a seed taking another's key, differ by O(1) and fail.
"""

import csv
import dataclasses
import json
import os
import re
import shutil
import sys

import jax
import numpy as np
import pytest

from rspt_jax.rl.config import validate
from rspt_jax.rl.loop import make_train
from rspt_jax.runs import checkpoint as ckpt
from rspt_jax.runs import export, runfiles, seeds
from rspt_jax.runs import policy_export as pe

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_checkpoint import TINY_FLAGS, _main, tiny_config

# tiny_config()'s update runs for longer than it compiles here (tests/conftest.py, _optimized_module)
pytestmark = pytest.mark.optimized

NUM_UPDATES = 3
RTOL = ATOL = 2e-5


def _host(tree):
    return jax.tree_util.tree_map(np.asarray, jax.device_get(tree))


def _run(init, step, key, n):
    runner = jax.jit(init)(key)
    history = []
    for _ in range(n):
        runner, m = step(runner)
        history.append(_host(m))
    return _host(runner), history


@pytest.fixture(scope="module")
def runs():
    """(cfg of 2 seeds, [single-seed (runner, metrics) per seed], seeded (runner, metrics), the
    untrained state of seed 0)."""
    cfg = dataclasses.replace(tiny_config(), num_seeds=2)
    _, init1, update1 = make_train(seeds.seed_config(cfg, 0))
    step1 = jax.jit(update1, donate_argnums=0)
    singles = [_run(init1, step1, jax.random.PRNGKey(s), NUM_UPDATES) for s in seeds.seed_values(cfg)]
    _, init, update = seeds.make_seeded_train(cfg)
    seeded = _run(init, jax.jit(update, donate_argnums=0), seeds.init_keys(cfg), NUM_UPDATES)
    return cfg, singles, seeded, _host(jax.jit(init1)(jax.random.PRNGKey(0)))


def _assert_tree_close(a, b, what):
    for (path, x), y in zip(jax.tree_util.tree_flatten_with_path(a)[0], jax.tree_util.tree_leaves(b), strict=True):
        name = f"{what}{jax.tree_util.keystr(path)}"
        assert x.shape == y.shape and x.dtype == y.dtype, name
        if x.dtype.kind == "f":
            np.testing.assert_allclose(x, y, rtol=RTOL, atol=ATOL, err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


def test_each_seed_equals_its_single_seed_run(runs):
    cfg, singles, (runner, history), fresh = runs
    assert seeds.num_seeds_of(runner) == 2 and seeds.seed_values(cfg) == (0, 1)
    for k, (single, single_history) in enumerate(singles):
        mine = seeds.seed_runner(runner, k)
        # the whole runner state: parameters, optimiser states, envs, perception, key, counters
        _assert_tree_close(single, mine, f"seed {k} runner")
        for u, (m1, ms) in enumerate(zip(single_history, history)):
            assert set(m1) == set(ms)
            for name in m1:
                np.testing.assert_allclose(ms[name][k], m1[name], rtol=RTOL, atol=ATOL,
                                           err_msg=f"seed {k} update {u + 1} {name}")
        assert seeds.split_metrics(history[-1], 2)[k] == pytest.approx(
            {n: float(v) for n, v in single_history[-1].items()}, rel=RTOL, abs=ATOL)
    # not vacuous: the two seeds are different runs, and training moved the parameters
    a, b = (jax.tree_util.tree_leaves(s[0].tracker.params) for s in singles)
    assert max(float(np.max(np.abs(x - y))) for x, y in zip(a, b)) > 1e-2
    moved = [float(np.max(np.abs(x - y))) for x, y in zip(
        jax.tree_util.tree_leaves(singles[0][0].tracker.params), jax.tree_util.tree_leaves(fresh.tracker.params))]
    assert max(moved) > 1e-4


def _conv_groups(update, runner) -> set[int]:
    """The ``feature_group_count`` of every convolution in ``update``'s StableHLO (lowered only)."""
    text = jax.jit(update).lower(runner).as_text(debug_info=False)
    convs = [line for line in text.splitlines() if "stablehlo.convolution" in line]
    assert convs, "the update has no convolution: the test config lost its map CNN"
    return {int(m.group(1)) if (m := re.search(r"feature_group_count = (\d+)", c)) else 1 for c in convs}


def test_seeded_update_has_no_grouped_convolution():
    """Seeds are mapped, not vmapped: a vmapped update gives each convolution per-seed weights,
    i.e. a grouped convolution (``feature_group_count`` = seeds), whose gradient is the slow path
    on a GPU (rspt_jax/runs/seeds.py). The vmapped variant is lowered too, so the check can fail."""
    cfg = dataclasses.replace(tiny_config(), num_seeds=2)
    _, init, update = seeds.make_seeded_train(cfg)  # train.py's program
    runner = jax.eval_shape(init, seeds.init_keys(cfg))
    assert _conv_groups(update, runner) == {1}
    _, init1, update1 = make_train(seeds.seed_config(cfg, 0))
    assert _conv_groups(seeds.over_seeds(init1, update1, vmap=True)[1], runner) == {2}


def test_seed_config_and_checks():
    cfg = dataclasses.replace(tiny_config(), seed=5, num_seeds=3)
    assert seeds.seed_values(cfg) == (5, 6, 7)
    assert seeds.seed_config(cfg, 2) == dataclasses.replace(tiny_config(), seed=7)
    np.testing.assert_array_equal(seeds.init_keys(cfg)[1], jax.random.PRNGKey(6))
    np.testing.assert_array_equal(seeds.init_keys(tiny_config()), jax.random.PRNGKey(0))
    with pytest.raises(IndexError):
        seeds.seed_config(cfg, 3)
    validate(cfg, 1)
    with pytest.raises(ValueError, match="--num-seeds 3 runs on one device"):
        validate(cfg, 2)
    with pytest.raises(ValueError, match="--num-seeds must be >= 1"):
        validate(dataclasses.replace(cfg, num_seeds=0), 1)


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_train_py_num_seeds_end_to_end_and_resume(runs, tmp_path, capsys):
    """train.py --num-seeds 2: per-seed csv rows (equal to the single-seed runs), TensorBoard and
    last metrics per seed, one checkpoint of both seeds that resumes, one policy export per seed
    that eval / deploy load by its folder."""
    cfg, singles, (runner, _), _ = runs
    main = _main()
    flags = TINY_FLAGS + ["--num-seeds", "2", "--runs-dir", str(tmp_path), "--name", "s", "--checkpoint-every", "1",
                          "--no-progress"]
    assert main(flags + ["--max-updates", "2"]) == 0, capsys.readouterr().err[-4000:]
    run_dir = str(tmp_path / "s")
    assert ckpt.load_config(run_dir) == cfg, "the flags must spell the fixture's config (else this test compiles)"
    assert main(["--resume", run_dir, "--max-updates", "1", "--no-progress"]) == 0, capsys.readouterr().err[-4000:]
    out = capsys.readouterr().out
    assert "resumed" in out and "update 3/" in out and "2 seeds: sps summed" in out, out

    rows = _rows(os.path.join(run_dir, "metrics.csv"))
    assert [(int(r["update"]), int(r["seed"])) for r in rows] == [(u, s) for u in (1, 2, 3) for s in (0, 1)]
    assert list(rows[0])[:4] == ["update", "seed", "env_steps", "env_steps_per_s"]
    for r in rows:  # each seed's row is its single-seed run's update (the resumed one too)
        single = singles[int(r["seed"])][1][int(r["update"]) - 1]
        assert float(r["env_steps"]) == int(r["update"]) * cfg.steps_per_update
        for name, v in single.items():
            np.testing.assert_allclose(float(r[name]), float(v), rtol=RTOL, atol=ATOL, err_msg=f"{r['seed']} {name}")
    assert not os.path.exists(os.path.join(run_dir, runfiles.POLICY_DIR))
    for k, s in enumerate(seeds.seed_values(cfg)):
        seed_dir = os.path.join(run_dir, f"seed{s}")
        assert any(f.startswith("events.out.tfevents") for f in os.listdir(seed_dir))
        with open(os.path.join(seed_dir, "last_metrics.json")) as f:
            assert json.load(f)["episodes"] >= 0
        # the export is a single-seed one of that seed, equal to the state after 3 updates
        cfg_k, params, update = ckpt.load_trained(seed_dir)
        assert cfg_k == seeds.seed_config(cfg, k) and update == 3
        _assert_tree_close(_host(seeds.seed_runner(runner, k).tracker.params), _host(params["tracker"]), "export")
        assert ckpt.load_trained(os.path.join(seed_dir, runfiles.POLICY_DIR))[2] == 3
    # the checkpoint holds both seeds; a damaged export falls back to it
    with open(os.path.join(run_dir, "seed1", runfiles.POLICY_DIR, runfiles.PARAMS_FILE), "r+b") as fh:
        fh.truncate(10)
    cfg_1, params_1, _ = ckpt.load_trained(os.path.join(run_dir, "seed1"))
    assert cfg_1.seed == 1
    _assert_tree_close(_host(seeds.seed_runner(runner, 1).tracker.params), _host(params_1["tracker"]), "fallback")
    assert export.main([run_dir]) == 0  # rewrites both exports from the checkpoint
    assert pe.load_policy(os.path.join(run_dir, "seed1"), check=True)[2]["update"] == 3
    # the run directory holds two policies: eval takes each seed's folder, load_trained refuses it
    with pytest.raises(ckpt.CheckpointError, match="several seeds"):
        ckpt.load_trained(run_dir)
    from rspt_jax.evaluate import eval_cli, evaluate

    assert eval_cli._expand_seeds([run_dir]) == [os.path.join(run_dir, "seed0"), os.path.join(run_dir, "seed1")]
    assert evaluate.run_label(os.path.join(run_dir, "seed1")) == "s/seed1"
    # copied back without its checkpoints (docs/gpu/train_rows.sh): still every seed's policy
    bare = str(tmp_path / "bare")
    shutil.copytree(run_dir, bare, ignore=shutil.ignore_patterns(runfiles.CKPT_DIR))
    assert eval_cli._expand_seeds([bare]) == [os.path.join(bare, "seed0"), os.path.join(bare, "seed1")]
    assert ckpt.load_trained(os.path.join(bare, "seed1"))[0].seed == 1


def test_bench_train_stage_over_seeds(runs, monkeypatch):
    """``bench --stages train --num-seeds 2`` times the seeded update (here of the fixture's tiny
    config, so the program comes from the compilation cache) and records its seed count."""
    from rspt_jax.bench import bench as B
    from rspt_jax.bench import bench_stages as BS

    cfg = runs[0]
    monkeypatch.setattr(BS, "TrainConfig", lambda **kw: dataclasses.replace(cfg, seed=kw["seed"], num_seeds=kw["num_seeds"]))
    args = BS.BenchArgs(stages=("train",), num_envs=(cfg.num_envs,), steps=cfg.rollout_steps, repeats=1, num_seeds=2)
    row = BS.time_train_stage("train", cfg.num_envs, cfg.env.camera.height, args)
    assert row["num_seeds"] == 2 and row["checksum_finite"] and row["sps_median"] > 0
    assert B.main(["--num-seeds", "0"]) == 2
