#!/usr/bin/env bash
# One device call: the whole training update of several code versions, in the same run on the
# same card (the speed issue's before/after table), with a jax.profiler trace of the first.
#
# Each version is a snapshot of a commit's rspt_jax/ and scenes/ under .variants/<name>/, made
# here with `bash docs/gpu/variants.sh --make NAME COMMIT` (.variants/ is kept out of git; carry it).
# On the GPU machine, after the wheel install, from the repository root:
#   PROFILE="v1_scopes v4_slots" NUM_ENVS="8192" bash docs/gpu/variants.sh v1_scopes v2_dedupe ...
# Writes $OUT/<name>.json (bench rows) and $OUT/profile.tgz (summaries + optimised HLO).
set -u
if [ "${1:-}" = "--make" ]; then
  mkdir -p ".variants/$2" && git archive "$3" rspt_jax scenes | tar -x -C ".variants/$2"
  grep -qxF '/.variants/' .git/info/exclude 2>/dev/null || echo '/.variants/' >> .git/info/exclude
  exit 0
fi
export PYTHONUNBUFFERED=1
NUM_ENVS=${NUM_ENVS:-8192}
PROFILE=" ${PROFILE:-} "      # names of the variants to profile (jax.profiler trace of one update)
LIMIT=${LIMIT:-200}           # seconds per variant
STEPS=${STEPS:-32}
site=${SITE:-/tmp/site}
for v in "$@"; do
  prof=()
  case "$PROFILE" in *" $v "*) prof=(--profile "/tmp/prof/$v") ;; esac
  echo "== $v"
  # shellcheck disable=SC2086
  PYTHONPATH="$site:$PWD/.variants/$v" timeout "$LIMIT" python -m rspt_jax.evaluate.bench --stages train \
    --num-envs $NUM_ENVS --depth-sizes 64 --steps "$STEPS" --no-floors --json "$OUT/$v.json" "${prof[@]}" 2>&1 \
    | grep -v "import warp\|import mujoco_warp"
done
if [ -d /tmp/prof ]; then
  (cd /tmp/prof && tar czf "$OUT/profile.tgz" --exclude='trace_*' . && cat ./*/*.md)
fi
