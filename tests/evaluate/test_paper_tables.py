"""The paper's table numbers, as its LaTeX source numbers them (its tables in order: 1 baselines,
2 ablations, 3 ground-truth inputs, 4 noisy inputs, 5 real world), not
by an order of their own."""

import os
import subprocess
import sys

from rspt_jax.evaluate import metrics

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def test_eval_names_the_papers_tables_by_their_numbers():
    assert "as in the paper's Table 1." in metrics.__doc__  # "263/428/0.72" is a cell of its Table 1
    with open(os.path.join(REPO, "rspt_jax", "evaluate", "evaluate.py")) as f:
        first = f.readline()
    assert "(paper Table 1 / Table 4)" in first, first
    env = {**os.environ, "PYTHONPATH": REPO, "JAX_PLATFORMS": "cpu", "COLUMNS": "200"}
    out = subprocess.run([sys.executable, "eval.py", "--help"], cwd=REPO, env=env, capture_output=True, check=False,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "depth+pose (Table 4)" in " ".join(out.stdout.split()), out.stdout
