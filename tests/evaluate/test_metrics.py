"""Metrics on hand-made episode records with known answers."""

import csv
import io
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rspt_jax.evaluate import metrics as M


def _records():
    """Three episodes of a 6-step budget (max_length = 6 for the test).

    ep0: runs the full 6 steps, reward 1 each   -> AR 6,   EL 6, success
    ep1: lost after 3 steps, rewards .5,.5,-1   -> AR 0,   EL 3, fail
    ep2: lost after 1 step, reward .25          -> AR .25, EL 1, fail
    """
    rewards = np.array(
        [
            [1, 1, 1, 1, 1, 1],
            [0.5, 0.5, -1, 9, 9, 9],
            [0.25, 7, 7, 7, 7, 7],
        ],
        np.float32,
    )
    valid = np.array([[1] * 6, [1, 1, 1, 0, 0, 0], [1, 0, 0, 0, 0, 0]], bool)
    return rewards, valid


def test_stats_from_rewards_known_answers():
    rewards, valid = _records()
    s = M.stats_from_rewards(rewards, valid, max_length=6)
    np.testing.assert_allclose(s.reward, [6.0, 0.0, 0.25])
    np.testing.assert_array_equal(s.length, [6, 3, 1])
    np.testing.assert_array_equal(s.success, [True, False, False])


def test_stats_from_steps_ignores_after_first_done():
    rewards, valid = _records()
    done = np.zeros((3, 6), bool)
    done[0, 5] = True
    done[1, 2] = True
    done[1, 4] = True  # second episode after auto-reset: ignored
    done[2, 0] = True
    s = M.stats_from_steps(rewards.T, done.T, max_length=6)
    np.testing.assert_allclose(s.reward, [6.0, 0.0, 0.25])
    np.testing.assert_array_equal(s.length, [6, 3, 1])
    np.testing.assert_array_equal(s.success, [True, False, False])


def test_accumulator_in_scan_matches_stats_from_steps():
    key = jax.random.PRNGKey(0)
    t, n = 40, 16
    k1, k2 = jax.random.split(key)
    rewards = jax.random.uniform(k1, (t, n), minval=-1.0, maxval=1.0)
    done = jax.random.bernoulli(k2, 0.05, (t, n))

    @jax.jit
    def run(rewards, done):
        def body(acc, x):
            return M.accumulator_update(acc, *x), None

        acc, _ = jax.lax.scan(body, M.accumulator_init(n), (rewards, done))
        return M.accumulator_stats(acc, max_length=t)

    got = run(rewards, done)
    ref = M.stats_from_steps(rewards, done, max_length=t)
    # independent float64 reference by explicit loops
    r, d = np.asarray(rewards, np.float64), np.asarray(done)
    for e in range(n):
        first = np.flatnonzero(d[:, e])
        el = first[0] + 1 if first.size else t
        assert int(got.length[e]) == el == int(ref.length[e])
        np.testing.assert_allclose(float(got.reward[e]), r[:el, e].sum(), rtol=1e-5, atol=1e-5)
        assert bool(got.success[e]) == (el >= t)
    np.testing.assert_allclose(got.reward, ref.reward, rtol=1e-5, atol=1e-5)


def test_summarize_and_mean_column():
    rewards, valid = _records()
    s = M.summarize(M.stats_from_rewards(rewards, valid, max_length=6))
    assert s.num_episodes == 3
    assert s.ar == pytest.approx(6.25 / 3)
    assert s.el == pytest.approx(10 / 3)
    assert s.sr == pytest.approx(1 / 3)
    assert s.el_std == pytest.approx(np.std([6, 3, 1]))
    a = M.Summary(ar=300, ar_std=3, el=500, el_std=0, sr=1.0, sr_std=0, num_episodes=50)
    b = M.Summary(ar=200, ar_std=4, el=400, el_std=0, sr=0.5, sr_std=0.5, num_episodes=50)
    m = M.mean_over_families([a, b])
    assert (m.ar, m.el, m.sr, m.num_episodes) == (250, 450, 0.75, 100)
    assert m.ar_std == pytest.approx(np.sqrt((9 + 16) / 2))


def test_format_cell_matches_paper_style():
    s = M.Summary(ar=263.4, ar_std=12.2, el=428.2, el_std=30.0, sr=0.72, sr_std=0.449, num_episodes=50)
    assert M.format_cell(s) == "263/428/0.72"
    assert M.format_cell(s, with_std=True) == "263±12/428±30/0.72±0.45"
    assert M.format_cell(None) == "-"


def _table():
    def cell(ar, el, sr):
        return M.Summary(ar=ar, ar_std=0.0, el=el, el_std=0.0, sr=sr, sr_std=0.0, num_episodes=50)

    return {
        "RSPT": {"garden": cell(283, 444, 0.72), "snow_forest": cell(248, 410, 0.80)},
        "VT+Rule": {"garden": cell(100, 300, 0.20)},
    }


def test_markdown_table():
    md = M.to_markdown(_table())
    lines = md.strip().split("\n")
    assert lines[0] == "| Method | garden | snow_forest | Mean |"
    assert lines[2] == "| RSPT | 283/444/0.72 | 248/410/0.80 | 266/427/0.76 |"
    assert lines[3] == "| VT+Rule | 100/300/0.20 | - | - |"


def test_csv_wide_and_long():
    rows = list(csv.reader(io.StringIO(M.to_csv(_table()))))
    assert rows[0] == ["method", "garden", "snow_forest", "Mean"]
    assert rows[1] == ["RSPT", "283/444/0.72", "248/410/0.80", "266/427/0.76"]
    assert rows[2] == ["VT+Rule", "100/300/0.20", "-", "-"]
    long = list(csv.DictReader(io.StringIO(M.to_csv(_table(), long=True))))
    assert [(r["method"], r["family"]) for r in long] == [
        ("RSPT", "garden"), ("RSPT", "snow_forest"), ("RSPT", "Mean"), ("VT+Rule", "garden")]
    assert float(long[2]["ar"]) == pytest.approx(265.5)


def test_json_roundtrip():
    data = json.loads(M.to_json(_table()))
    assert data["families"] == ["garden", "snow_forest"]
    assert data["methods"]["RSPT"]["Mean"]["cell"] == "266/427/0.76"
    assert data["methods"]["RSPT"]["garden"]["el"] == 444
    assert "snow_forest" not in data["methods"]["VT+Rule"]


def test_table_from_stats():
    rewards, valid = _records()
    table = M.table_from_stats({"m": {"f": M.stats_from_rewards(jnp.asarray(rewards), valid, max_length=6)}})
    assert M.format_cell(table["m"]["f"]) == "2/3/0.33"


def test_from_json_inverts_to_json_and_merge_joins_per_family_tables():
    t = _table()
    assert M.from_json(M.to_json(t)) == t
    per_family = [{m: {f: c} for m, fams in t.items() for f, c in fams.items() if f == fam}
                  for fam in ("garden", "snow_forest")]
    merged = M.merge_tables([M.from_json(M.to_json(p)) for p in per_family])
    assert merged == t
    assert M.to_markdown(merged) == M.to_markdown(t)
    with pytest.raises(ValueError, match="RSPT, garden"):
        M.merge_tables([t, per_family[0]])
    with pytest.raises(ValueError, match="not an eval table"):
        M.from_json('{"rows": []}')
    bad = json.loads(M.to_json(t))
    bad["methods"]["RSPT"]["garden"]["ar"] = "many"
    with pytest.raises(ValueError, match="not an eval table"):
        M.from_json(json.dumps(bad))
