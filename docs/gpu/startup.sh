#!/usr/bin/env bash
# Start-up time of `python train.py` on the device: seconds from launch to each progress line,
# cold (an empty persistent compilation cache) and then warm (the same cache, a new run name).
# Run from the repository root after the wheel install; writes $OUT/startup_<kind>.log.
#   NUM_ENVS=2048 KINDS="cold warm" bash docs/gpu/startup.sh
export PYTHONUNBUFFERED=1
NUM_ENVS=${NUM_ENVS:-2048}
LIMIT=${LIMIT:-240}
cache=$(mktemp -d)
for kind in ${KINDS:-cold warm}; do
  echo "== startup $kind ($NUM_ENVS envs)"
  t0=$(date +%s.%N)
  JAX_COMPILATION_CACHE_DIR=$cache timeout "$LIMIT" python train.py --num-envs "$NUM_ENVS" \
    --total-env-steps $((NUM_ENVS * 32 * 2)) --log-every 1 --no-progress --name "startup_$kind" \
    --runs-dir /tmp/startup_runs 2>&1 | T0=$t0 python -u -c "
import os, sys, time
t0 = float(os.environ['T0'])
for line in sys.stdin:
    if 'warp' not in line:
        print(f'{time.time() - t0:7.1f}s  {line}', end='', flush=True)
" | tee "$OUT/startup_$kind.log"
done
