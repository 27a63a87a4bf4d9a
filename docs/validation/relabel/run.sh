#!/usr/bin/env bash
# Object Mask on the validation families with every object class it never saw in training relabelled
# as a crate (the files here: the holdout families with only their `label` fields changed, so their
# layouts, looks and episodes are the same; checked by sampling). eval.py evaluates a family file under
# cluttered_v2 only from that protocol's folder, so the files are copied into
# scenes/families/cluttered/holdout/ as relabel_<family>.toml for the run and removed after it.
#
#   bash docs/validation/relabel/run.sh [OUT_DIR]     # default docs/validation/relabel
set -eu
cd "$(git rev-parse --show-toplevel)"
R=docs/validation/relabel; H=scenes/families/cluttered/holdout; out=${1:-$R}
trap 'rm -f $H/relabel_*.toml' EXIT
F=""
for f in warehouse market office construction; do cp $R/$f.toml $H/relabel_$f.toml; F="$F $H/relabel_$f.toml"; done
for s in 0 1; do
  python eval.py --checkpoint docs/maps/runs/object_mask_mixed_s$s --protocol cluttered_v2 --families $F \
    --episodes 50 --out $out/object_mask_mixed_s$s
done
