#!/usr/bin/env bash
# The cheap first look at a new screen run (before its validation, evaluate_runs.sh): the hiding-target
# bed of RESULTS.md ("The map against a hiding target in the training rooms"), i.e. the training
# rooms flexible_room and flexible_room_mid under open_v1 with cluttered_v2's scripted hiding target
# (the run's own detector), 50 episodes a room, the map seen, zeros and the map of no information;
# then paired against HEAD s0, the older policy and VT+Rule there (map seen), and against itself blanked.
#
#   bash docs/validation/bed_runs.sh NAME [NAME ...]     # a run in docs/maps/runs/NAME
#
# Writes docs/validation/screen/NAME/bed/{seen,blank,unknown}/ (eval.py's tables and per-episode
# files) and docs/validation/screen/NAME/bed/{paired_seen,paired_map}/paired.{json,md}. CPU: about
# 4 minutes per run and condition on 2 cores. EPISODES (default 50) and SCREEN (default
# docs/validation/screen) change the size and the folder (with other than 50 episodes, no pairing
# with the committed tables: other episodes).
set -eu
cd "$(git rev-parse --show-toplevel)"
R="scenes/families/flexible_room.toml scenes/families/curriculum/flexible_room_mid.toml"
# cluttered_v2's target as --set overrides (protocols.target_overrides: the README's HIDE), the row
# label eval.py gives them and its file-name part
IFS=$'\t' read -r HIDE LABEL TAG < <(python3 -c "
from rspt_jax.evaluate import protocols, eval_cli
from rspt_jax.evaluate.evaluate import EvalSpec
o = protocols.target_overrides('cluttered_v2')
print(' '.join(o), eval_cli.ablation_label(EvalSpec(overrides=o)), eval_cli.overrides_tag(o), sep='\t')")
[[ -n ${TAG:-} ]] || { echo "bed_runs.sh: cannot read cluttered_v2's target from rspt_jax (installed?)"; exit 2; }
P=docs/validation/planner
for name in "$@"; do
  run=docs/maps/runs/$name
  [[ -d $run ]] || { echo "bed_runs.sh: no run $run (unpack its NAME.tgz there first)"; exit 2; }
  out=${SCREEN:-docs/validation/screen}/$name/bed
  args=(--checkpoint "$run" --protocol open_v1 --families $R --episodes "${EPISODES:-50}" --set $HIDE)
  python eval.py "${args[@]}" --out "$out/seen"
  python eval.py "${args[@]}" --ablate map --out "$out/blank"
  python eval.py "${args[@]}" --ablate map:unknown --out "$out/unknown"
  seen=$out/seen/eval_set_${TAG}_episodes.csv
  if [[ ${EPISODES:-50} == 50 ]]; then
    python -m rspt_jax.evaluate.paired --files "$seen" $P/rooms_hide_learned/seen/eval_set_${TAG}_episodes.csv \
      $P/rooms_hide/eval_set_${TAG}_episodes.csv --base "$name$LABEL" \
      --rows "rspt/seed0$LABEL" "gpu_rspt$LABEL" "VT+Rule$LABEL" --metric sr --out "$out/paired_seen"
  fi
  python -m rspt_jax.evaluate.paired --files "$seen" "$out/blank/eval_ablate_map-zero_set_${TAG}_episodes.csv" \
    "$out/unknown/eval_ablate_map-unknown_set_${TAG}_episodes.csv" --base "$name$LABEL" \
    --rows "$name (ablate map:zero)$LABEL" "$name (ablate map:unknown)$LABEL" --metric sr --out "$out/paired_map"
done
