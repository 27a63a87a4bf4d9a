"""CI smoke test of an installed wheel, run from outside the repository (see .ci/run).

Checks that ``rspt_jax`` comes from the installed package (not a checkout), that its packaged
scene files work (every shipped family loads, and one layout of each is built into the MuJoCo
arena and stepped), and that the installed commands work: ``rspt-train --small`` trains (the
README's first command; 1.5 minutes on a 2-core CPU, up to 3.5 when the cores are shared, mostly
compiling), ``rspt-eval`` evaluates one family from that run's checkpoint with two short episodes
(under a minute), and every console script answers ``--help``; about 3 minutes in all. Timings go
to stdout (``SMOKE_SKIP_TRAIN=1`` skips the two runs).
"""

import importlib.metadata
import json
import os
import subprocess
import sys
import tempfile
import time

import jax
import mujoco

import rspt_jax
from rspt_jax.sim import model, scenes

repo = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else None
where = os.path.dirname(os.path.abspath(rspt_jax.__file__))
assert repo is None or not where.startswith(repo + os.sep), f"rspt_jax imported from the checkout: {where}"
assert repo is None or not os.path.exists("train.py"), "run from outside the checkout"
assert scenes.SCENES_DIR == os.path.join(where, "scenes"), scenes.SCENES_DIR
names = scenes.available_families()
assert {scenes.TRAIN_FAMILY, *scenes.UNSEEN_FAMILIES} <= set(names), names
for i, name in enumerate(names):
    fam = scenes.load_family(name)
    slots = fam.slot_counts()
    m, idx = model.build_model(slots["box"], slots["cylinder"])
    layout = scenes.sample_layout(jax.random.key(i), fam, slots["box"], slots["cylinder"])
    model.apply_layout_mujoco(m, layout, idx)
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, nstep=5)
    print(f"{name}: {slots['box']} box + {slots['cylinder']} cylinder slots, {m.ngeom} geoms, ncon {d.ncon}")
from rspt_jax.evaluate import protocols  # noqa: E402

for pname in sorted(protocols.PROTOCOLS):  # every protocol's family files are in the package too
    for name in scenes.UNSEEN_FAMILIES:
        path = protocols.family_path(pname, name)
        assert path == name or path.startswith(where + os.sep), path
        scenes.load_family(path)
print(f"wheel smoke ok: {len(names)} families from {scenes.SCENES_DIR}, protocols {sorted(protocols.PROTOCOLS)}")

# ----------------------------------------------------------------------------- the installed commands
BIN = os.path.dirname(sys.executable)
# every console script the installed package declares (pyproject.toml [project.scripts])
SCRIPTS = sorted(ep.name for ep in importlib.metadata.entry_points(group="console_scripts")
                 if ep.value.startswith("rspt_jax."))
assert {"rspt-train", "rspt-eval"} <= set(SCRIPTS), SCRIPTS


def cmd(name: str, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    t0 = time.perf_counter()
    out = subprocess.run([os.path.join(BIN, name), *args], capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{name} {' '.join(args)}: exit {out.returncode}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    print(f"{name} {' '.join(args)}: {time.perf_counter() - t0:.0f} s")
    return out


for name in SCRIPTS:
    assert "usage:" in cmd(name, "--help").stdout, name

if os.environ.get("SMOKE_SKIP_TRAIN") != "1":
    tmp = tempfile.mkdtemp(prefix="rspt_smoke_", dir=os.getcwd())  # .ci/run removes its folder
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(tmp, "jax_cache"))  # cold, and left behind
    cmd("rspt-train", "--small", "--runs-dir", tmp, "--name", "smoke", "--no-progress")
    run_dir = os.path.join(tmp, "smoke")
    assert os.path.isfile(os.path.join(run_dir, "policy", "config.json")), os.listdir(run_dir)
    cmd("rspt-eval", "--checkpoint", run_dir, "--families", "garage", "--episodes", "2", "--episode-length", "20",
        "--out", os.path.join(tmp, "eval"))
    with open(os.path.join(tmp, "eval", "eval.json")) as f:
        table = json.load(f)
    assert "garage" in json.dumps(table), table
    print(f"wheel smoke ok: rspt-train and rspt-eval in {tmp}")
