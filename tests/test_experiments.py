"""The experiment driver (rspt_jax/evaluate/experiments.py): intervals, resumable planning, one real cell."""

import json
import os

import numpy as np
import pytest

from rspt_jax.evaluate import experiments as X


# ----------------------------------------------------------------------------- intervals
def test_bootstrap_matches_the_normal_interval_of_one_seed():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, 1500)
    mean, lo, hi = X.bootstrap_interval([x])
    half = 1.959964 * x.std() / np.sqrt(len(x))  # float64 closed form of the mean's 95 % interval
    assert mean == pytest.approx(x.mean(), abs=1e-12)
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.1)
    assert lo < x.mean() < hi
    # unequal seeds take the loop; the same statistic
    m2, lo2, hi2 = X.bootstrap_interval([x[:700], x[700:]])
    assert m2 == pytest.approx((x[:700].mean() + x[700:].mean()) / 2, abs=1e-12) and lo2 < m2 < hi2


def test_bootstrap_over_seeds_carries_the_spread_between_seeds():
    rng = np.random.default_rng(2)
    seed_means = rng.normal(0.0, 1.0, 25)
    groups = [m + rng.normal(0.0, 0.1, 40) for m in seed_means]
    mean, lo, hi = X.bootstrap_interval(groups)
    g = np.array([v.mean() for v in groups])
    assert mean == pytest.approx(g.mean(), abs=1e-12)
    # resampling seeds: the interval of a mean of 25 seed means, not of 1,000 pooled episodes
    assert (hi - lo) / 2 == pytest.approx(1.959964 * g.std() / np.sqrt(len(g)), rel=0.2)
    pooled_half = 1.959964 * np.concatenate(groups).std() / np.sqrt(1000)
    assert (hi - lo) / 2 > 3 * pooled_half / 2


def test_rows_are_unique_and_shared_cells_are_the_same_evaluation():
    keys = [r.key for r in X.ROWS]
    assert len(keys) == len(set(keys))
    rspt = {r.table: r.evaluates for r in X.ROWS if r.run == "rspt" and not (r.depth_noise or r.pose_noise)}
    assert set(rspt) == {"table1", "table2", "table4"} and len(set(rspt.values())) == 1
    assert all(r.run in X.RUNS for r in X.ROWS if r.run)
    assert all(r.table in X.TABLES for r in X.ROWS)
    assert {r.label for r in X.ROWS if r.table == "table2"} == {"VisT", "VisT+RS", "VisT+PT", "RSPT(KF)", "RSPT"}


# ----------------------------------------------------------------------------- the driver
def _fake_cell(plan, row, family, sr):
    seeds = {"baseline": None} if row.baseline else {f"seed{s}": None for s in range(plan.seeds)}
    cell = {"protocol": X.PROTOCOL, "episodes": plan.episodes, "code": "test", "seeds": {
        s: {"ar": [10.0 * sr] * plan.episodes, "el": [500.0] * plan.episodes,
            "sr": [1.0] * int(sr * plan.episodes) + [0.0] * (plan.episodes - int(sr * plan.episodes))}
        for s in seeds}}
    path = X.cell_path(plan.out, row, family)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(cell, f)


def test_drive_trains_then_evaluates_then_skips_what_is_done(tmp_path, monkeypatch):
    plan = X.Plan(out=str(tmp_path), seeds=3, episodes=4, families=("garage", "garden"), tables=("table2", "table4"))
    states = {r: "new" for r in X.RUNS}
    monkeypatch.setattr(X, "run_state", lambda out, run: states[run])
    commands = []

    def run_cmd(cmd, timeout):
        commands.append(cmd)
        run = cmd[cmd.index("--name") + 1] if "--name" in cmd else os.path.basename(cmd[cmd.index("--resume") + 1])
        states[run] = "partial" if run == "rspt" and states[run] == "new" else "done"  # rspt needs two calls
        return 0

    evaluated = []

    def run_cells(plan, todo, budget, run_cmd):
        for r, f in todo:
            evaluated.append((r.evaluates, f))
            _fake_cell(plan, r, f, sr=0.5 if r.run == "vist" else 0.75)

    # call 1: every run of Tables 2 and 4 is started; rspt is not finished, so its cells wait
    rep = X.drive(plan, run_cmd, run_cells, log=lambda *_: None)
    started = [c[c.index("--name") + 1] for c in commands]
    assert started == ["vist", "vist_rs", "vist_pt", "rspt_kf", "rspt"]
    assert all(c[c.index("--num-seeds") + 1] == "3" for c in commands)
    assert ("rspt", "garage") not in evaluated and ("vist", "garage") in evaluated
    assert any(s.startswith("cell rspt") for s in rep["left"])

    # call 2: only rspt trains (resumed); its clean cell is shared by Table 2 and Table 4's clean row
    commands.clear()
    evaluated.clear()
    rep = X.drive(plan, run_cmd, run_cells, log=lambda *_: None)
    assert len(commands) == 1 and "--resume" in commands[0]
    assert sorted(evaluated) == sorted((e, f) for e in ("rspt", "rspt_depth", "rspt_pose", "rspt_depth_pose")
                                       for f in plan.families)
    assert rep["left"] == []

    # call 3: nothing left to do
    commands.clear()
    evaluated.clear()
    X.drive(plan, run_cmd, run_cells, log=lambda *_: None)
    assert commands == [] and evaluated == []

    with open(tmp_path / "paper_tables.json") as f:
        result = json.load(f)
    t2 = result["tables"]["table2"]["rows"]
    assert t2["VisT"]["families"]["garage"]["sr"] == pytest.approx(0.5)
    assert t2["RSPT"]["mean"]["sr"] == pytest.approx(0.75) and t2["RSPT"]["mean"]["seeds"] == 3
    lo, hi = t2["RSPT"]["families"]["garage"]["sr_ci95"]
    assert lo <= 0.75 <= hi
    assert result["tables"]["table4"]["rows"]["RSPT (clean)"]["families"] == t2["RSPT"]["families"]
    md = (tmp_path / "paper_tables.md").read_text()
    assert "### Table 2: ablations" in md and "| VisT |" in md
    assert (tmp_path / "paper_tables_sr.png").stat().st_size > 0


def test_tables_refuse_cells_of_another_protocol(tmp_path):
    row = next(r for r in X.ROWS if r.baseline == "rule")
    plan = X.Plan(out=str(tmp_path), episodes=2, families=("garage",))
    _fake_cell(plan, row, "garage", 0.5)
    path = X.cell_path(plan.out, row, "garage")
    with open(path) as f:
        cell = json.load(f)
    cell["protocol"] = "something_else"
    with open(path, "w") as f:
        json.dump(cell, f)
    with pytest.raises(ValueError, match="protocol"):
        X.tables(plan.out, plan.families, [row])


def test_train_command_is_a_valid_train_py_command_line(tmp_path):
    """The flags the driver passes parse under train.py's own parser (nothing is run)."""
    from rspt_jax.runs import cli

    plan = X.Plan(out=str(tmp_path), seeds=3, num_envs=128, total_env_steps=10_000)
    for run in X.RUNS:
        cmd = X.train_command(plan, run, "new")
        assert cmd[1:3] == ["-m", "rspt_jax.runs.train_cli"]
        cfg, run_args = cli.parse(cmd[3:])
        cli.check(cfg, run_args, 1)
        assert cfg.num_seeds == 3 and cfg.num_envs == 128 and run_args.name == run
        assert run_args.runs_dir == os.path.join(str(tmp_path), "runs")
    assert cli.parse(X.train_command(plan, "rspt_kf", "new")[3:])[0].predictor.kind == "kf"
    gt = cli.parse(X.train_command(plan, "rspt_gt", "new")[3:])[0]
    assert gt.gt_target and gt.gt_occlusion


# ----------------------------------------------------------------------------- one real cell
def test_a_cell_holds_what_evaluate_gives_on_the_tables_episodes(tmp_path):
    from rspt_jax.evaluate import evaluate as E

    row = next(r for r in X.ROWS if r.baseline == "rule")
    cell = X.evaluate_cell(str(tmp_path), row, "garage", episodes=2, episode_length=3)
    with open(X.cell_path(str(tmp_path), row, "garage")) as f:
        assert json.load(f) == cell
    ref = E.evaluate_family(E.baseline("rule"), "garage", 2, E.family_index("garage", ["garage"]),
                            episode_length=3)
    got = cell["seeds"]["baseline"]
    np.testing.assert_array_equal(got["ar"], np.asarray(ref.stats.reward, np.float64))
    np.testing.assert_array_equal(got["el"], np.asarray(ref.stats.length, np.float64))
    assert cell["protocol"] == X.PROTOCOL and cell["eval_seed"] == E.FAMILY_ORDER.index("garage")


def test_a_cell_under_another_protocol_evaluates_that_protocols_family_file(tmp_path, monkeypatch):
    """--protocol cluttered_v2: the cell evaluates the protocol's file of the family (the same
    seed), and records the protocol; the tables of that folder then need the same protocol."""
    from rspt_jax.evaluate import evaluate as E
    from rspt_jax.evaluate import protocols

    seen = []
    monkeypatch.setattr(E, "evaluate_family", lambda m, fam, n, seed, **kw: seen.append((fam, seed)) or _Fake(n))
    row = next(r for r in X.ROWS if r.baseline == "rule")
    cell = X.evaluate_cell(str(tmp_path), row, "garage", episodes=2, protocol="cluttered_v2")
    assert seen == [(protocols.family_path("cluttered_v2", "garage"), E.FAMILY_ORDER.index("garage"))]
    assert seen[0][0] != "garage" and cell["protocol"] == "cluttered_v2"
    with pytest.raises(ValueError, match="protocol"):
        X.tables(str(tmp_path), ("garage",), [row])
    assert X.tables(str(tmp_path), ("garage",), [row], protocol="cluttered_v2")["protocol"] == "cluttered_v2"


class _Fake:
    """What evaluate_family returns, as far as a cell reads it."""

    def __init__(self, n):
        self.stats = type("S", (), {"reward": np.zeros(n), "length": np.full(n, 3), "success": np.zeros(n, bool)})()
