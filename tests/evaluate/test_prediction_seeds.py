"""docs/prediction/seeds.py: one setting's seeds of the prediction experiment joined into one table,
and its refusal to join runs of different settings."""

import importlib.util
import json
import os

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
_spec = importlib.util.spec_from_file_location("pred_seeds", os.path.join(REPO, "docs", "prediction", "seeds.py"))
S = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(S)

FAMS = ["garage", "garden"]


def _write(d, seed, scale, **config):
    """A metrics.json as prediction.py writes it, the figures scaled by ``scale``."""
    avg = {m: {k: scale * (i + 1) * (j + 1) for j, k in enumerate(S.METRICS)} for i, m in enumerate(("mdn", "kf", "regression"))}
    rollouts = {f: {"turn_deg_median": 10.0 * scale, "turn_over_45": 0.1 * scale, "found_rate": 0.9}
                for f in ["flexible_room", *FAMS]}
    cfg = {"seed": seed, "families": FAMS, "train_family": "flexible_room", "future_len": 30, **config}
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "metrics.json"), "w") as fh:
        json.dump({"config": cfg, "average": avg, "rollouts": rollouts}, fh)
    return str(d)


def test_the_table_is_the_seeds_mean_and_range(tmp_path):
    dirs = [_write(tmp_path / f"s{k}", k, scale) for k, scale in enumerate((1.0, 2.0, 4.0))]
    out = str(tmp_path / "sum" / "summary")
    assert S.main(dirs + ["--out", out]) == 0
    s = json.load(open(out + ".json"))
    assert s["seeds"] == [0, 1, 2]
    for j, k in enumerate(S.METRICS):   # the KF's figure is 2 (j + 1) x scale
        cell = s["table"]["kf"][k]
        vals = [2 * (j + 1) * sc for sc in (1.0, 2.0, 4.0)]
        assert cell["mean"] == pytest.approx(np.mean(vals)) and (cell["min"], cell["max"]) == (min(vals), max(vals))
        # KF - MDN per seed: (2 - 1)(j + 1) x scale, positive where the MDN-RNN's figure is lower
        assert [d[k] for d in s["kf_minus_mdn"]] == pytest.approx([(j + 1) * sc for sc in (1.0, 2.0, 4.0)])
    assert s["bends"]["garage"]["turn_deg_median"] == pytest.approx(10.0 * 7 / 3)
    md = open(out + ".md").read()
    assert "| MDN-RNN |" in md and "| garage |" in md


def _refusal(capsys, argv):
    assert S.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(S.PROG + ": error: ") and "\n" not in err
    return err


def test_runs_of_other_flags_a_repeated_seed_or_bad_files_are_refused_in_one_line(tmp_path, capsys):
    a = _write(tmp_path / "a", 0, 1.0)
    out = ["--out", str(tmp_path / "x")]
    assert "future_len" in _refusal(capsys, [a, _write(tmp_path / "b", 1, 1.0, future_len=10)] + out)
    assert "nav_goal" in _refusal(capsys, [a, _write(tmp_path / "n", 1, 1.0, nav_goal="hide")] + out)  # a key only one has
    assert "repeat a seed" in _refusal(capsys, [a, _write(tmp_path / "c", 0, 2.0)] + out)
    assert "run the experiment" in _refusal(capsys, [a, str(tmp_path / "missing")] + out)
    for name, body in (("corrupt", b"{"), ("latin1", b"\xff\xfe"), ("list", b"[]"), ("other", b'{"config": {}}')):
        os.makedirs(tmp_path / name)
        (tmp_path / name / "metrics.json").write_bytes(body)
        _refusal(capsys, [a, str(tmp_path / name)] + out)
    old = _write(tmp_path / "old", 1, 1.0)   # written before path_bends: no turn figures
    m = json.load(open(os.path.join(old, "metrics.json")))
    for st in m["rollouts"].values():
        del st["turn_deg_median"]
    json.dump(m, open(os.path.join(old, "metrics.json"), "w"))
    assert "older prediction.py" in _refusal(capsys, [a, old] + out)
    assert "names a folder" in _refusal(capsys, [a, "--out", str(tmp_path) + "/"])
    assert "cannot write" in _refusal(capsys, [a, "--out", "/proc/no/such/summary"])
    assert not os.path.exists(tmp_path / "x.json")
