"""train.py's cold start, one source tree against another: seconds from launch to the first
update's progress line with no persistent compilation cache (RSPT_NO_JAX_CACHE=1), one process
per tree, the trees taking turns. Made for the update compiled in a background thread while
init compiles and runs (train_cli._UpdateAhead): run it with the tree before that change
(`git archive` into .old/, docs/gpu/README.md) and this checkout.

    python docs/gpu/compile_ahead.py --trees .old/048d717 . --num-envs 128 --repeats 1 \\
        --out docs/bench/X.json     # CPU or GPU: whatever backend JAX finds

Each row: the tree, the seconds to the first progress line, and that line (its metrics must
agree between the trees: one program).
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time


def first_line_seconds(tree: str, num_envs: int) -> tuple[float, str]:
    env = dict(os.environ, RSPT_NO_JAX_CACHE="1", PYTHONUNBUFFERED="1",
               PYTHONPATH=os.path.abspath(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with tempfile.TemporaryDirectory() as runs:
        cmd = [sys.executable, "train.py", "--num-envs", str(num_envs), "--max-updates", "1", "--no-progress",
               "--runs-dir", runs, "--name", "cold"]
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for line in p.stdout:
            if line.startswith("update 1/"):
                t = time.perf_counter() - t0
                p.wait()
                return t, line.strip()
        p.wait()
        raise SystemExit(f"{tree}: train.py ended (rc {p.returncode}) without a progress line")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trees", nargs="+", required=True)
    ap.add_argument("--num-envs", type=int, default=128)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", required=True)
    ns = ap.parse_args()
    import jax

    rows = []
    for r in range(ns.repeats):
        for tree in ns.trees:
            s, line = first_line_seconds(tree, ns.num_envs)
            rows.append(dict(tree=tree, repeat=r, seconds_to_first_update_line=round(s, 1), line=line))
            print(json.dumps(rows[-1]), flush=True)
    out = dict(command="python docs/gpu/compile_ahead.py " + " ".join(sys.argv[1:]),
               backend=jax.default_backend(), device=str(jax.devices()[0].device_kind),
               cpus=os.cpu_count(), machine=platform.processor() or platform.machine(),
               date=time.strftime("%Y-%m-%d", time.gmtime()), num_envs=ns.num_envs, rows=rows)
    with open(ns.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
