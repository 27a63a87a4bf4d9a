#!/usr/bin/env bash
# The validation of new screen runs, as for the first screen (README.md here): each run of
# docs/maps/runs/NAME evaluated on the four held-out families with its map seen and blanked (zeros,
# as the first screen; and the map of no information, `map:unknown`, which a run trained with
# --map-dropout met in training), then paired against HEAD s0, the older policy and VT+Rule (map
# seen) and against itself blanked (the map's effect).
#
#   bash docs/validation/evaluate_runs.sh NAME [NAME ...]     # e.g. rspt_general_drop_s0
#
# Writes docs/validation/screen/NAME/{seen,blank,unknown}/ (eval.py's tables and per-episode files) and
# docs/validation/screen/NAME/{paired_seen,paired_map}/paired.{json,md}. A run whose method reads no
# map (VisT, VT+RL: the run's config.json) is evaluated with its inputs only (seen, paired_seen): the
# map ablations have nothing to blank there. CPU: about 3 minutes of
# evaluation per run and condition on 2 cores (the holdout families' 200 episodes).
# EPISODES (default 50) and SCREEN (default docs/validation/screen) change the size and the folder,
# for a try of the commands: with other than 50 episodes there is no pairing with the committed
# tables (other episodes), only with the run's own blanked map.
set -eu
cd "$(git rev-parse --show-toplevel)"
H=scenes/families/cluttered/holdout
F="$H/warehouse.toml $H/market.toml $H/office.toml $H/construction.toml"
V=docs/validation
for name in "$@"; do
  run=docs/maps/runs/$name
  [[ -d $run ]] || { echo "evaluate_runs.sh: no run $run (unpack its NAME.tgz there first)"; exit 2; }
  if cut -d, -f1 $V/seen/eval_cluttered_v2_episodes.csv | grep -qx "$name"; then
    echo "evaluate_runs.sh: $name is evaluated in $V/seen already (the first screen's table)"; exit 2
  fi
  out=${SCREEN:-$V/screen}/$name
  python eval.py --checkpoint "$run" --protocol cluttered_v2 --families $F --episodes "${EPISODES:-50}" --out "$out/seen"
  reads_map=$(python -c "import sys; from rspt_jax.runs.checkpoint import load_config; print(int(load_config(sys.argv[1]).use_map))" "$run")
  if (( reads_map )); then
    python eval.py --checkpoint "$run" --protocol cluttered_v2 --families $F --episodes "${EPISODES:-50}" --ablate map --out "$out/blank"
    python eval.py --checkpoint "$run" --protocol cluttered_v2 --families $F --episodes "${EPISODES:-50}" --ablate map:unknown --out "$out/unknown"
  fi
  if [[ ${EPISODES:-50} == 50 ]]; then
    python -m rspt_jax.evaluate.paired --files "$out/seen/eval_cluttered_v2_episodes.csv" \
      $V/seen/eval_cluttered_v2_episodes.csv $V/vt_rule/eval_cluttered_v2_episodes.csv \
      --base "$name" --rows rspt/seed0 gpu_rspt VT+Rule --out "$out/paired_seen"
  fi
  (( reads_map )) || continue
  python -m rspt_jax.evaluate.paired --files "$out/seen/eval_cluttered_v2_episodes.csv" \
    "$out/blank/eval_cluttered_v2_ablate_map-zero_episodes.csv" "$out/unknown/eval_cluttered_v2_ablate_map-unknown_episodes.csv" \
    --base "$name" --rows "$name (ablate map:zero)" "$name (ablate map:unknown)" --out "$out/paired_map"
done
