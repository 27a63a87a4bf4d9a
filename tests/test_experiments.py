"""The experiment driver (rspt_jax/evaluate/experiments.py): intervals, resumable planning, one real cell."""

import dataclasses
import json
import os
from types import SimpleNamespace

import numpy as np
import pytest

from rspt_jax.evaluate import experiments as X
from rspt_jax.sim import scenes


# ----------------------------------------------------------------------------- intervals
def test_bootstrap_matches_the_normal_interval_of_one_seed():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, 1500)
    mean, lo, hi = X.bootstrap_interval([x])
    half = 1.959964 * x.std() / np.sqrt(len(x))  # float64 closed form of the mean's 95 % interval
    assert mean == pytest.approx(x.mean(), abs=1e-12)
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.1)
    assert lo < x.mean() < hi
    # seeds that met other episodes (other counts) cannot share the episode draws
    with pytest.raises(ValueError):
        X.bootstrap_interval([x[:700], x[700:]])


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


def _independent_episode_interval(x, draws, rng):
    """The rejected scheme, as a reference the coverage test must catch: seeds resampled, then
    each drawn seed's episodes resampled on their own (as if seeds met other episodes)."""
    s, n = x.shape
    picks = rng.integers(0, s, (draws, s))
    eps = rng.integers(0, n, (draws, s, n))
    stats = x[picks[..., None], eps].mean(axis=(1, 2))
    return np.quantile(stats, [0.025, 0.975])


def test_shared_episode_bootstrap_covers_the_true_mean_and_the_independent_one_does_not():
    """Synthetic rows with a known mean: every seed meets the same 50 episodes, whose difficulty
    (shared by the seeds) dominates the spread, as in the tables (the same layouts for every
    seed). The interval must cover the true mean (0) about 95 % of the time; resampling each
    seed's episodes independently pretends 3 x 50 independent episodes and covers far less."""
    rng = np.random.default_rng(7)
    trials, seeds, n, draws = 300, 3, 50, 1000
    hits_shared = hits_indep = 0
    for t in range(trials):
        difficulty = rng.normal(0.0, 1.0, n)                      # shared by the seeds
        x = difficulty[None] + rng.normal(0.0, 0.3, (seeds, n))   # per-seed noise
        _, lo, hi = X.bootstrap_interval(x, draws=draws, seed=t)
        hits_shared += lo <= 0.0 <= hi
        lo, hi = _independent_episode_interval(x, draws, rng)
        hits_indep += lo <= 0.0 <= hi
    assert hits_shared / trials >= 0.90, hits_shared / trials
    assert hits_indep / trials <= 0.85, hits_indep / trials


def test_paired_difference_shares_the_episode_draws(tmp_path):
    """Two rows on the same episodes, one a shifted copy of the other: the paired difference is
    exactly the shift in every draw (its interval has no width) because both rows resample the
    same episodes (the seeds agree here, so resampling each row's seeds on its own changes
    nothing); the Mean column is the mean of the family means with unequal counts per family."""
    rng = np.random.default_rng(3)
    rspt = next(r for r in X.ROWS if r.run == "rspt" and r.table == "table2")
    vist = next(r for r in X.ROWS if r.run == "vist" and r.table == "table2")
    fams, counts = ("garage", "garden"), {"garage": 6, "garden": 10}
    base = {f: np.repeat(rng.uniform(0, 100, (1, counts[f])), 3, axis=0) for f in fams}
    for row, shift in ((rspt, 0.0), (vist, -5.0)):
        for f in fams:
            cell = {"protocol": X.PROTOCOL, "episodes": counts[f], "code": "test", "seeds": {
                f"seed{s}": {"ar": (base[f][s] + shift).tolist(), "el": [500.0] * counts[f],
                             "sr": [1.0] * counts[f]} for s in range(3)}}
            path = X.cell_path(str(tmp_path), row, f)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "w") as fh:
                json.dump(cell, fh)
    res = X.tables(str(tmp_path), fams, [rspt, vist], draws=300)
    rows = res["tables"]["table2"]["rows"]
    m = rows["VisT"]["mean"]
    assert m["ar"] == pytest.approx(np.mean([base[f].mean() for f in fams]) - 5.0)
    d = m["diff_to_rspt"]["ar"]
    assert d["value"] == pytest.approx(5.0) and d["ci95"] == pytest.approx([5.0, 5.0])
    assert "diff_to_rspt" not in rows["RSPT"]["mean"]
    lo, hi = m["ar_ci95"]
    assert hi - lo > 1.0  # the row's own interval still carries the episodes' spread


def test_mean_draws_are_the_tables_draws_and_pair_rows_over_the_same_episodes():
    """The scripts' helper (docs/results/candidate.py, docs/validation/variants.py) gives the rows'
    Mean replicates of :func:`bootstrap_stats` under each row's key, so a shifted copy differs from
    its original by the shift in every draw (seeds identical across the rows' own seed draws)."""
    rng = np.random.default_rng(5)
    fams = ("garage", "garden")
    a = {f: np.repeat(rng.uniform(0, 1, (1, n)), 3, axis=0) for f, n in zip(fams, (6, 10))}
    b = {f: x - 0.25 for f, x in a.items()}
    picks = X.episode_draws({f: x.shape[1] for f, x in a.items()})
    draws = X.mean_draws({"a": a, "b": b}, picks, {"b": "key of b"})
    np.testing.assert_allclose(draws["a"] - draws["b"], 0.25, atol=1e-12)
    ref = X.bootstrap_stats(b, picks, X.seed_draws(3, "key of b"))["mean"]
    np.testing.assert_array_equal(draws["b"], ref)
    assert X.family_mean(a) == pytest.approx(np.mean([a[f].mean() for f in fams]))


def test_rows_are_unique_and_shared_cells_are_the_same_evaluation():
    keys = [r.key for r in X.ROWS]
    assert len(keys) == len(set(keys))
    rspt = {r.table: r.evaluates for r in X.ROWS if r.run == "rspt" and not (r.depth_noise or r.pose_noise)}
    assert set(rspt) == {"table1", "table2", "table3", "table4"} and len(set(rspt.values())) == 1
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


def test_no_train_evaluates_what_is_trained_and_lists_the_rest(tmp_path, monkeypatch):
    plan = X.Plan(out=str(tmp_path), seeds=3, episodes=4, families=("garage",), tables=("table2",), train=False)
    monkeypatch.setattr(X, "run_state", lambda out, run: "done" if run == "vist" else "new")
    evaluated = []
    rep = X.drive(plan, lambda cmd, t: pytest.fail(f"trained {cmd}"),
                  lambda plan, todo, budget, run_cmd: evaluated.extend(r.evaluates for r, f in todo), log=lambda *_: None)
    assert evaluated == ["vist"]
    assert "train rspt (new; --no-train)" in rep["left"] and "cell rspt/garage" in rep["left"]


def test_a_run_brought_back_without_checkpoints_is_done(tmp_path):
    """A GPU run copied back as config + per-seed policy exports + last_metrics.json (no
    checkpoints: GBs of world grids) counts as trained."""
    d = tmp_path / "runs" / "vist"
    assert X.run_state(str(tmp_path), "vist") == "new"
    d.mkdir(parents=True)
    assert X.run_state(str(tmp_path), "vist") == "fresh"
    from rspt_jax.runs.config_codec import save_config
    from rspt_jax.evaluate.evaluate import tiny_config
    import dataclasses

    cfg = dataclasses.replace(tiny_config(), num_seeds=2)
    save_config(str(d), cfg)
    for s in (0, 1):
        (d / f"seed{s}").mkdir()
    (d / "seed0" / "last_metrics.json").write_text("{}")
    assert X.run_state(str(tmp_path), "vist") == "fresh"  # seed 1 unfinished, nothing to resume
    (d / "seed1" / "last_metrics.json").write_text("{}")
    assert X.run_state(str(tmp_path), "vist") == "done"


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


def test_a_recipe_reaches_every_run_and_a_runs_own_scene_wins(tmp_path):
    """--recipe puts its flags before each run's: under "mixed" every run trains in the recipe's room
    against the mixed game, AD-VAT's first stage still in its empty room; under "hide" without the
    adversary; the flags parse and pass train.py's checks."""
    from rspt_jax.evaluate import recipes
    from rspt_jax.runs import cli

    for name in ("mixed", "hide"):
        plan = X.Plan(out=str(tmp_path), seeds=1, num_envs=128, total_env_steps=10_000, recipe=name)
        for run in ("rspt", "vist", "vt_rl", "rspt_dimp", "advat"):
            if run in recipes.NEEDS_ADVERSARY and name == "hide":
                continue
            cfg, run_args = cli.parse(X.train_command(plan, run, "new")[3:])
            cli.check(cfg, run_args, 1)
            assert cfg.env.nav_goal == "hide" and cfg.env.nav_speed == (0.8, 1.5)
            assert cfg.env.target_mode == ("mixed" if name == "mixed" else "navigate")
            assert cfg.adversarial == (name == "mixed")
            assert cfg.env.family == (X.EMPTY_ROOM if run == "advat" else recipes.MID_ROOM)
        rspt_dimp = cli.parse(X.train_command(plan, "rspt_dimp", "new")[3:])[0]
        assert rspt_dimp.perception.localize.detector.noise_enabled  # the run's own flags are kept
    paper = cli.parse(X.train_command(X.Plan(out=str(tmp_path)), "rspt", "new")[3:])[0]
    assert paper.env.target_mode == "policy" and paper.env.family == scenes.TRAIN_FAMILY


def test_one_folder_holds_one_recipe_and_hide_refuses_the_adversarial_rows(tmp_path, monkeypatch):
    states, started, run_cmd = _fake_training(monkeypatch, "")
    out = str(tmp_path / "exp")
    with pytest.raises(ValueError, match="advat"):
        X.drive(X.Plan(out=out, families=("garage",), tables=("table1",), recipe="hide"), run_cmd,
                lambda *a: None, log=lambda *_: None)
    assert not started and not os.path.exists(out)  # refused before anything ran or was written
    plan = X.Plan(out=out, families=("garage",), tables=("table2",), recipe="mixed")
    X.drive(plan, run_cmd, lambda *a: None, log=lambda *_: None)
    with open(os.path.join(out, "recipe.json")) as f:
        assert json.load(f)["recipe"] == "mixed"
    with open(os.path.join(out, "paper_tables.json")) as f:
        assert json.load(f)["recipe"] == "mixed"
    with pytest.raises(ValueError, match="--recipe mixed"):
        X.drive(dataclasses.replace(plan, recipe="paper"), run_cmd, lambda *a: None, log=lambda *_: None)
    os.makedirs(tmp_path / "old" / "runs")  # a folder from before the record: the paper's recipe
    assert X.recorded_recipe(str(tmp_path / "old")) == "paper"
    assert X.main(["paper", "--out", out, "--recipe", "hide", "--no-train"]) == 2


# ----------------------------------------------------------------------------- one real cell
def test_a_cell_holds_what_evaluate_gives_on_the_tables_episodes(tmp_path):
    from rspt_jax.evaluate import evaluate as E

    row = next(r for r in X.ROWS if r.baseline == "rule")
    spec = E.EvalSpec(protocol="open_v1", episodes=2, episode_length=3)
    cell = X.evaluate_cell(str(tmp_path), row, "garage", spec)
    with open(X.cell_path(str(tmp_path), row, "garage")) as f:
        assert json.load(f) == cell
    ref = E.evaluate_family(E.baseline("rule"), "garage", spec)
    got = cell["seeds"]["baseline"]
    np.testing.assert_array_equal(got["ar"], np.asarray(ref.stats.reward, np.float64))
    np.testing.assert_array_equal(got["el"], np.asarray(ref.stats.length, np.float64))
    assert cell["protocol"] == "open_v1" and cell["eval_seed"] == E.FAMILY_ORDER.index("garage")


def test_a_cell_under_another_protocol_evaluates_that_protocols_family_file(tmp_path, monkeypatch):
    """--protocol cluttered_v2: the cell evaluates the protocol's file of the family (the same
    seed), and records the protocol; the tables of that folder then need the same protocol."""
    from rspt_jax.evaluate import evaluate as E
    from rspt_jax.evaluate import protocols

    seen = []
    monkeypatch.setattr(E, "evaluate_family", lambda m, fam, spec, seed_index: seen.append(
        (spec.family_path(fam), seed_index)) or _Fake(spec.episodes))
    row = next(r for r in X.ROWS if r.baseline == "rule")
    cell = X.evaluate_cell(str(tmp_path), row, "garage", E.EvalSpec(protocol="cluttered_v2", episodes=2))
    assert seen == [(protocols.family_path("cluttered_v2", "garage"), E.FAMILY_ORDER.index("garage"))]
    assert seen[0][0] != "garage" and cell["protocol"] == "cluttered_v2"
    with pytest.raises(ValueError, match="protocol"):
        X.tables(str(tmp_path), ("garage",), [row], protocol="open_v1")
    assert X.PROTOCOL == "cluttered_v2"  # the paper's tables are measured under the hard protocol
    assert X.tables(str(tmp_path), ("garage",), [row], protocol="cluttered_v2")["protocol"] == "cluttered_v2"


def test_a_validation_familys_cell_has_eval_pys_seed_for_the_same_list(tmp_path, monkeypatch):
    """Families given by path take their seed from their place in the table's list, as eval.py
    --families gives them (so the driver's cells of validation families are eval.py's episodes);
    the list reaches the cell processes through cell_command; a named family keeps its own seed.
    The tables head such a family's column by its name, and Table 1's title names the families."""
    from rspt_jax.evaluate import evaluate as E

    hold = [f"scenes/families/cluttered/holdout/{n}.toml" for n in ("warehouse", "market", "office")]
    seen = []
    monkeypatch.setattr(E, "evaluate_family", lambda m, fam, spec, seed_index: seen.append(seed_index)
                        or _Fake(spec.episodes))
    row = next(r for r in X.ROWS if r.baseline == "rule")
    plan = X.Plan(out=str(tmp_path), families=tuple(hold), episodes=2)
    for fam in hold:
        ns = X.parse_args(X.cell_command(plan, row, fam)[3:])
        X.evaluate_cell(ns.out, row, ns.family, E.EvalSpec(protocol=ns.protocol, episodes=ns.episodes), False,
                        ns.families)
    spec = E.EvalSpec()
    assert seen == [spec.family_seed(f, hold) for f in hold] == [len(E.FAMILY_ORDER) + i for i in range(3)]
    md = X.markdown(X.tables(str(tmp_path), hold, [row]))
    assert "| Method | warehouse | market | office | Mean |" in md and ".toml" not in md
    assert "### Table 1: methods on warehouse, market, office" in md
    assert X.table_title("table1", X.scenes.UNSEEN_FAMILIES) == X.TABLES["table1"]
    X.evaluate_cell(str(tmp_path), row, "garage", E.EvalSpec(episodes=2), families=hold)
    assert seen[-1] == E.FAMILY_ORDER.index("garage")
    assert "--families" not in X.cell_command(X.Plan(out=str(tmp_path)), row, "garage")


class _Fake:
    """What evaluate_family returns, as far as a cell reads it."""

    def __init__(self, n):
        self.stats = type("S", (), {"reward": np.zeros(n), "length": np.full(n, 3), "success": np.zeros(n, bool)})()


def _fake_training(monkeypatch, slow: str):
    """Runs that "train" without training: ``run_cmd`` marks the run it is asked for done, except
    ``slow``, which needs a second call (partial after the first). Returns (states, started, run_cmd)."""
    states = {r: "new" for r in X.RUNS}
    monkeypatch.setattr(X, "run_state", lambda out, run: states[run])
    started = []

    def run_cmd(cmd, timeout):
        run = cmd[cmd.index("--name") + 1]
        started.append(run)
        states[run] = "partial" if run == slow and states[run] == "new" else "done"
        return 0

    return states, started, run_cmd


def test_advat_plus_starts_from_advat_once_advat_is_done(tmp_path, monkeypatch):
    """AD-VAT+ is AD-VAT's run fine-tuned with obstacles: its train.py command starts from that
    run's folder (--init-from), and it is not started before AD-VAT is done."""
    plan = X.Plan(out=str(tmp_path), seeds=3, episodes=2, families=("garage",), tables=("table1",))
    cmd = X.train_command(plan, "advat_plus", "new")
    assert cmd[cmd.index("--init-from") + 1] == X.run_dir(plan.out, "advat")
    assert "--env.family" not in cmd and cmd[cmd.index("--method") + 1] == "advat"
    assert "--env.family" in X.train_command(plan, "advat", "new")  # the first stage: the empty room
    states, started, run_cmd = _fake_training(monkeypatch, "advat")
    rep = X.drive(plan, run_cmd, lambda *a: None, log=lambda *_: None)
    assert "advat" in started and "advat_plus" not in started and "train advat_plus (after advat)" in rep["left"]
    states["advat"] = "done"
    started.clear()
    X.drive(plan, run_cmd, lambda *a: None, log=lambda *_: None)
    assert started == ["advat_plus"]


def test_the_action_mode_reaches_the_policies_and_the_cells_and_folders_hold_one_mode(tmp_path, monkeypatch):
    """--sample: the trained row's policies are loaded sampling (evaluate.load_trained's flag), the
    cell records "sampled", the tables of that folder refuse greedy and say the mode; the driver's
    cell command passes the flag on. A baseline's cell has no mode and fits either."""
    from rspt_jax.evaluate import evaluate as E

    got = []
    monkeypatch.setattr(X.ckpt, "load_config", lambda d: None)
    monkeypatch.setattr(X.seeds, "seed_folders", lambda d, cfg: [os.path.join(d, "seed0"), os.path.join(d, "seed1")])
    monkeypatch.setattr(E, "load_trained", lambda f, sample=False: got.append(sample) or SimpleNamespace(source=None))
    monkeypatch.setattr(E, "evaluate_family", lambda m, fam, spec, seed_index: _Fake(spec.episodes))
    rspt = next(r for r in X.ROWS if r.run == "rspt" and r.table == "table2")
    rule = next(r for r in X.ROWS if r.baseline == "rule")
    two = E.EvalSpec(protocol=X.PROTOCOL, episodes=2)
    cell = X.evaluate_cell(str(tmp_path), rspt, "garage", two, sample=True)
    assert got == [True, True] and cell["actions"] == "sampled"
    assert X.evaluate_cell(str(tmp_path), rule, "garage", two, sample=True)["actions"] is None
    with pytest.raises(ValueError, match="sampled actions, not greedy"):
        X.tables(str(tmp_path), ("garage",), [rspt, rule])
    res = X.tables(str(tmp_path), ("garage",), [rspt, rule], sample=True)
    assert res["actions"] == "sampled" and "sampled actions" in X.markdown(res)
    X.evaluate_cell(str(tmp_path), rspt, "garage", two)
    assert got[-1] is False and X.tables(str(tmp_path), ("garage",), [rspt, rule])["actions"] == "greedy"
    plan = X.Plan(out=str(tmp_path), sample=True)
    assert X.cell_command(plan, rspt, "garage")[-1] == "--sample"
    assert "--sample" not in X.cell_command(X.Plan(out=str(tmp_path)), rspt, "garage")
    assert X.parse_args(["cell", "--out", "o", "--row", rspt.key, "--family", "garage", "--sample"]).sample


def test_ts_student_trains_after_its_teacher_and_fills_table_1(tmp_path, monkeypatch):
    """TS: the teacher run (no row evaluates it: it reads the ground truth) is trained first, then the
    RGB-D student from it (--teacher-from); Table 1's TS row evaluates the student, and status lists both."""
    row = next(r for r in X.ROWS if r.label == "TS")
    assert row.table == "table1" and row.run == "ts" and not row.missing
    assert X.RUN_NEEDS["ts"] == "ts_teacher" and not any(r.run == "ts_teacher" for r in X.ROWS)
    plan = X.Plan(out=str(tmp_path), seeds=3, episodes=2, families=("garage",), tables=("table1",))
    runs = plan.runs()
    assert runs.index("ts_teacher") < runs.index("ts") and runs.index("advat") < runs.index("advat_plus")
    cmd = X.train_command(plan, "ts", "new")
    assert cmd[cmd.index("--teacher-from") + 1] == X.run_dir(plan.out, "ts_teacher")
    assert cmd[cmd.index("--method") + 1] == "ts" and "--env.family" not in cmd  # the training family
    teacher = X.train_command(plan, "ts_teacher", "new")
    assert teacher[teacher.index("--method") + 1] == "ts_teacher" and "--gt-target" in teacher
    assert "--gt-occlusion" not in teacher and "--no-adversarial" not in teacher  # RL against the adversary
    states, started, run_cmd = _fake_training(monkeypatch, "ts_teacher")
    rep = X.drive(plan, run_cmd, lambda *a: None, log=lambda *_: None)
    assert "ts_teacher" in started and "ts" not in started and "train ts (after ts_teacher)" in rep["left"]
    states.update({r: "done" for r in states if r != "ts"})
    started.clear()
    X.drive(plan, run_cmd, lambda *a: None, log=lambda *_: None)
    assert started == ["ts"]
    monkeypatch.undo()
    lines = X.status(str(tmp_path), ("garage",))
    assert "run ts_teacher: new" in lines and "run ts: new" in lines and "table1 TS: 0/1 cells" in lines
    assert not any("missing" in line for line in lines)
