#!/usr/bin/env bash
# One device call: the whole training update of several code versions, in the same run on the
# same card (the speed issue's before/after table), each optionally with a jax.profiler trace.
#
# A spec file lists the versions, one per line: NAME COMMIT [VAR=VALUE ...] [extra bench args, e.g.
# --set K=V]; leading VAR=VALUE words (e.g. XLA_FLAGS=--xla_gpu_...) are set for that version only.
# Here (where git is), snapshot every version's rspt_jax/ and scenes/ under .variants/NAME/
# (kept out of git; carry .variants):
#   bash docs/gpu/variants.sh --make docs/gpu/s4_variants.txt
# On the GPU machine, after the wheel install, from the repository root:
#   PROFILE="v1_scopes v9_mapmax" NUM_ENVS="8192" bash docs/gpu/variants.sh docs/gpu/s4_variants.txt [NAME...]
# (no NAME: every line). Writes $OUT/rows.tgz (one bench JSON per version, re-packed after every
# version so that a cut call keeps what finished) and $OUT/profile.tgz (summaries + optimised HLO).
set -u
if [ "${1:-}" = "--make" ]; then
  grep -qxF '/.variants/' .git/info/exclude 2>/dev/null || echo '/.variants/' >> .git/info/exclude
  while read -r name commit _; do
    case "$name" in ''|'#'*) continue ;; esac
    rm -rf ".variants/$name" && mkdir -p ".variants/$name" && git archive "$commit" rspt_jax scenes | tar -x -C ".variants/$name"
  done < "$2"
  exit 0
fi
spec=$1; shift
export PYTHONUNBUFFERED=1
NUM_ENVS=${NUM_ENVS:-8192}
PROFILE=" ${PROFILE:-} "      # names of the variants to profile (jax.profiler trace of one update)
LIMIT=${LIMIT:-200}           # seconds per variant
STEPS=${STEPS:-32}
site=${SITE:-/tmp/site}
want=" $* "
rm -rf /tmp/rows /tmp/prof  # a warm machine keeps /tmp between calls: only this call's rows and profiles
mkdir -p /tmp/rows
while read -r name commit extra; do
  case "$name" in ''|'#'*) continue ;; esac
  if [ "$want" != "  " ]; then case "$want" in *" $name "*) ;; *) continue ;; esac; fi
  prof=()
  case "$PROFILE" in *" $name "*) prof=(--profile "/tmp/prof/$name") ;; esac
  envs=()
  read -r -a words <<< "$extra"
  while [ ${#words[@]} -gt 0 ] && [[ "${words[0]}" =~ ^[A-Z_][A-Z0-9_]*= ]]; do envs+=("${words[0]}"); words=("${words[@]:1}"); done
  extra="${words[*]}"
  echo "== $name ($commit) ${envs[*]} $extra"
  # shellcheck disable=SC2086
  # run from inside the snapshot: `python -m` puts the working directory first on sys.path, so from
  # the repository root every version would import the checkout's rspt_jax, not its own
  (cd ".variants/$name" && PYTHONPATH="$site" python -c "import rspt_jax, os; print('imports', os.path.relpath(rspt_jax.__file__))")
  (cd ".variants/$name" && env "${envs[@]}" PYTHONPATH="$site" timeout "$LIMIT" python -m rspt_jax.bench.bench --stages train \
    --num-envs $NUM_ENVS --depth-sizes 64 --steps "$STEPS" --no-floors --json "/tmp/rows/$name.json" "${prof[@]}" \
    $extra < /dev/null 2>&1 | grep -v "import warp\|import mujoco_warp")
  tar czf "$OUT/rows.tgz" -C /tmp/rows .
done < "$spec"
if [ -d /tmp/prof ]; then
  (cd /tmp/prof && tar czf "$OUT/profile.tgz" --exclude='trace_*' . && cat ./*/*.md)
fi
