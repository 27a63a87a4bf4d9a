#!/usr/bin/env bash
# Object Mask on the validation families with every object class it never saw in training (its
# training room has crates and pillars only) relabelled as a crate: each holdout family file with
# only its `label` fields changed, so its layouts, looks and episodes stay the same (checked below
# by sampling both files' layouts). eval.py evaluates a family file under cluttered_v2 only from
# that protocol's folder, so the relabelled files are written into scenes/families/cluttered/holdout/
# as relabel_<family>.toml for the run and removed after it.
#
#   bash docs/validation/relabel/run.sh [OUT_DIR]     # default docs/validation/relabel
set -eu
cd "$(git rev-parse --show-toplevel)"
H=scenes/families/cluttered/holdout; out=${1:-docs/validation/relabel}
trap 'rm -f $H/relabel_*.toml' EXIT
F=""
for f in warehouse market office construction; do
  sed -E '/^label = "(crate|pillar)"$/! s/^label = ".*"$/label = "crate"/' $H/$f.toml > $H/relabel_$f.toml
  F="$F $H/relabel_$f.toml"
done
python - $F <<'PY'
import sys
import jax
import numpy as np
from rspt_jax.sim import scenes
for path in sys.argv[1:]:
    a, b = scenes.load_family(path.replace("relabel_", "")), scenes.load_family(path)
    for k in range(20):
        la, lb = (jax.tree_util.tree_leaves(scenes.sample_layout(jax.random.PRNGKey(k), f, 128, 64)) for f in (a, b))
        if not all(np.array_equal(x, y) for x, y in zip(la, lb)):
            sys.exit(f"relabel: {path} samples other layouts than its family")
print("relabel: the relabelled families sample the same layouts (20 keys each)")
PY
for s in 0 1; do
  python eval.py --checkpoint docs/maps/runs/object_mask_mixed_s$s --protocol cluttered_v2 --families $F \
    --episodes 50 --out $out/object_mask_mixed_s$s
done
