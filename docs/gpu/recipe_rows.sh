#!/usr/bin/env bash
# Paper rows' runs under a training recipe (rspt_jax/evaluate/recipes.py), one process at a time in
# one device call (docs/gpu/train_queue.sh: the compilation cache shared, at most 3 runs a call).
#
#   bash docs/gpu/recipe_rows.sh RECIPE BUDGET_S RUN:SEEDS [RUN:SEEDS ...]   # e.g. mixed 570 vist:0,1,2
#
# RUN is one of experiments.RUNS (vist, vt_rl, rspt, rspt_dimp, ...); each seed k trains
# RUN_RECIPE_s<k> with `experiments.run_flags(RUN, RECIPE)` (the recipe's scene and target, then the
# run's own flags), 24 M env steps at 2048 envs, `--seed k`, with the train.py of TREE (default
# .old/head: `git archive HEAD rspt_jax train.py scenes pyproject.toml`, docs/gpu/README.md). $OUT
# gets RUN_RECIPE_s<k>.{log,tgz} and jaxcache.tgz. Back here: unpack into docs/maps/runs/, then
# `bash docs/validation/evaluate_runs.sh NAME ...`. MIN_RUN_S (default 150) is passed on.
# A variant of the recipe, to screen on the validation families before it may become one:
# EXTRA="train.py flags" go after the run's own, TAG names it (RUN_RECIPE_TAG_s<k>), e.g.
#   EXTRA=--target-net.no-use-map TAG=tgpose bash docs/gpu/recipe_rows.sh mixed 570 rspt:0,1
# A run that starts from another (AD-VAT+ from AD-VAT, TS's student from its teacher:
# experiments.RUN_NEEDS) starts from that run's seed k of the same recipe and tag, trained earlier
# in the same call or brought along under TREE/runs/ (its folder copied there from docs/maps/runs/), e.g.
#   bash docs/gpu/recipe_rows.sh mixed 570 advat:0 advat_plus:0
# Run from the repository root after the wheel install.
set -u
[[ $# -ge 3 ]] || { echo "usage: bash docs/gpu/recipe_rows.sh RECIPE BUDGET_S RUN:SEEDS [RUN:SEEDS ...]"; exit 2; }
recipe=$1; budget=$2; shift 2
tree=${TREE:-.old/head}
[[ -d $tree ]] || { echo "recipe_rows.sh: no source tree $tree (make .old/head, docs/gpu/README.md)"; exit 2; }
specs=(); names=()
for item in "$@"; do
  run=${item%%:*}; seeds=${item#*:}
  [[ $seeds == "$item" ]] && seeds=0
  # the flags from the tree that trains them, so that they match its train.py
  flags=$(cd "$tree" && PYTHONPATH=$PWD:${PYTHONPATH:-} python3 -c "
import sys
from rspt_jax.evaluate.experiments import RUN_NEEDS, RUNS, run_flags
run, recipe = sys.argv[1:]
if run not in RUNS:
    sys.exit(f'unknown run {run!r}: known {\", \".join(RUNS)}')
print(RUN_NEEDS.get(run, '-'), *run_flags(run, recipe, '@@'))" "$run" "$recipe" 2>&1) || {
    msg=${flags##*$'\n'}; msg=${msg#ValueError: }
    [[ $msg == *run_flags* || $msg == *recipes* ]] && msg="$tree is older than the recipes: re-make .old/head at HEAD"
    echo "recipe_rows.sh: $msg"; exit 2; }
  [[ -n ${EXTRA:-} && -z ${TAG:-} ]] && { echo "recipe_rows.sh: EXTRA needs a TAG to name its runs by"; exit 2; }
  dep=${flags%% *}; flags=${flags#* }
  for k in ${seeds//,/ }; do
    own=$flags
    if [[ $dep != - ]]; then  # the run it starts from: this recipe's seed k of it, trained first
      from=${dep}_${recipe}${TAG:+_$TAG}_s$k
      [[ " ${names[*]:-} " == *" $from "* || -d $tree/runs/$from ]] || {
        echo "recipe_rows.sh: $run:$k starts from $from: put $dep:$k before it, or copy its run folder (docs/maps/runs/$from) into $tree/runs/"; exit 2; }
      own=${own//@@\/runs\/$dep/runs\/$from}
    fi
    names+=("${run}_${recipe}${TAG:+_$TAG}_s$k")
    specs+=("$tree:${run}_${recipe}${TAG:+_$TAG}_s$k $own ${EXTRA:-} --num-envs 2048 --total-env-steps 24000000 --seed $k")
  done
done
echo "card: $(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1); $(date -u +%FT%TZ)"
MIN_RUN_S=${MIN_RUN_S:-150} bash "$(dirname "$0")/train_queue.sh" "$budget" "${specs[@]}"
