"""CI smoke test of an installed wheel, run from outside the repository (see .ci/run).

Checks that ``rspt_jax`` comes from the installed package (not a checkout) and that its packaged
scene files work: every shipped family loads, and one layout of each is built into the MuJoCo
arena and stepped. train.py and eval.py live at the repository root, not in the package, so they
are not run here.
"""

import os
import sys

import jax
import mujoco

import rspt_jax
from rspt_jax.sim import model, scenes

repo = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else None
where = os.path.dirname(os.path.abspath(rspt_jax.__file__))
assert repo is None or not where.startswith(repo + os.sep), f"rspt_jax imported from the checkout: {where}"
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
