#!/usr/bin/env bash
# One device call: the training update's env steps/s and peak device memory of RSPT and of the four
# comparison methods on the policy image (seg_vt, e2e, object_mask, target_mask), one process each.
# Run from the repository root after the wheel install; writes $OUT/bench_<method>.json and .log.
#   NUM_ENVS=8192 METHODS="rspt e2e" bash docs/gpu/methods_bench.sh
export PYTHONUNBUFFERED=1
NUM_ENVS=${NUM_ENVS:-8192}
for m in ${METHODS:-seg_vt e2e object_mask target_mask rspt}; do
  echo "== $m ($NUM_ENVS envs)"
  # shellcheck disable=SC2086
  timeout "${LIMIT:-150}" python -m rspt_jax.bench.bench --stages train --num-envs $NUM_ENVS --no-floors \
    --repeats 2 --steps 32 --set method="$m" --json "$OUT/bench_$m.json" > "$OUT/bench_$m.log" 2>&1
  echo "rc=$?"; grep -v -i warn "$OUT/bench_$m.log" | tail -n 4
done
