#!/usr/bin/env bash
# One device call: a 24 M-step RSPT run at 2048 envs, the
# 50-episode baselines on the six unseen families beside it, then the trained policy's
# 50-episode table (one process per family, so that their compiles run in parallel).
# Run from the repository root after the wheel install; writes $OUT/results.tgz.
# CPU smoke test: TRAIN="--small" EPISODES=2 EVAL="--episode-length 20" FAMS="garage urban_city" OUT=/tmp/o bash docs/gpu/train_eval.sh
export PYTHONUNBUFFERED=1
read -r -a FAMS <<< "${FAMS:-urban_city urban_road garage garage_plus garden snow_forest}"
TRAIN=${TRAIN:---num-envs 2048 --total-env-steps 24000000}
EPISODES=${EPISODES:-50}
EVAL=${EVAL:-}
REPRO=${REPRO:-}  # a committed policy export (e.g. docs/runs/gpu_rspt): its table is re-evaluated during training
mkdir -p runs/logs
# shellcheck disable=SC2086
XLA_PYTHON_CLIENT_MEM_FRACTION=0.5 timeout -s INT -k 30 380 python train.py $TRAIN --name gpu_rspt \
  --no-progress --log-every 5 > runs/logs/train.log 2>&1 &
train=$!
export XLA_PYTHON_CLIENT_PREALLOCATE=false
for i in "${!FAMS[@]}"; do
  # shellcheck disable=SC2086
  timeout 300 python eval.py --method rule planner --families "${FAMS[$i]}" --seed "$i" --episodes "$EPISODES" \
    $EVAL --out "runs/eval_baselines/${FAMS[$i]}" > "runs/logs/baselines_${FAMS[$i]}.log" 2>&1 &
  if [ -n "$REPRO" ]; then
    # shellcheck disable=SC2086
    timeout 300 python eval.py --checkpoint "$REPRO" --families "${FAMS[$i]}" --seed "$i" --episodes "$EPISODES" \
      $EVAL --out "runs/eval_repro/${FAMS[$i]}" > "runs/logs/repro_${FAMS[$i]}.log" 2>&1 &
  fi
done
wait $train; echo "train rc=$?"; tail -n 3 runs/logs/train.log
# what has finished comes back even if the call is cut during the trained policy's evaluation
tar czf "$OUT/results.tgz" --exclude='checkpoints' runs
for i in "${!FAMS[@]}"; do
  r=0; [ "$i" = 0 ] && r=1
  # shellcheck disable=SC2086
  timeout 150 python eval.py --checkpoint runs/gpu_rspt --families "${FAMS[$i]}" --seed "$i" --episodes "$EPISODES" \
    $EVAL --render $r --out "runs/eval_rspt/${FAMS[$i]}" > "runs/logs/rspt_${FAMS[$i]}.log" 2>&1 &
done
wait; echo "evals done"; tail -n 4 runs/logs/*.log
tar czf "$OUT/results.tgz" --exclude='checkpoints' runs
ls -la "$OUT"
