#!/usr/bin/env bash
# Several training runs in one device call, one process at a time, sharing JAX's persistent
# compilation cache: the way that fits most training into a call (one RSPT process at 2048 envs
# keeps an H200 busy; side by side, docs/gpu/train_side.sh, made 0.85 of it summed and compiled
# every process at once: BENCHMARKS.md, "Runs per call").
#
#   bash docs/gpu/train_queue.sh BUDGET_S "NAME_A train.py flags..." "NAME_B train.py flags..." [...]
#
# Each run goes through docs/gpu/train_rows.sh under the time left of BUDGET_S (so the last may be
# cut: it still saves and says at which update; resume it in a later call); a run's spec may start
# with `DIR:` (e.g. `.old/048d717:NAME ...`) to train with the train.py of another source tree, as
# in train_side.sh. $OUT gets NAME.{log,tgz} per run and jaxcache.tgz: the cache entries this call
# wrote (the whole cache, carried in plus new, outgrew the 16 MiB a returned file may have once it
# held both cards' programs). Back here, add them to the cache you carry:
# `tar xzf <files_at>/jaxcache.tgz -C .jaxcache` (docs/gpu/README.md). A call returns at most 8
# files, so at most 3 runs a call. MIN_RUN_S (default 60)
# is the least time left in which a run is started: set it to a run's expected length (~205 s for
# RSPT at 24 M steps from a warm cache on an H200) so that a run which would be cut is skipped
# and the call's time goes to what follows it instead.
# Run from the repository root after the wheel install.
set -u
budget=$1; shift
root=$PWD
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p .jaxcache "$OUT"
stamp=$(mktemp)  # cache entries newer than this file are the call's own
export JAX_COMPILATION_CACHE_DIR=$root/.jaxcache
end=$(( $(date +%s) + budget ))
for spec in "$@"; do
  dir=.; first=${spec%% *}
  if [[ $first == *:* ]]; then dir=${first%%:*}; spec=${spec#*:}; fi
  name=${spec%% *}; flags=${spec#* }; [[ $flags == "$spec" ]] && flags=""
  left=$(( end - $(date +%s) - 15 ))  # 15 s for packing the run and the cache
  if (( left < ${MIN_RUN_S:-60} )); then echo "train_queue: no time left for $name (${left} s left, MIN_RUN_S ${MIN_RUN_S:-60})"; break; fi
  echo "train_queue: $name under ${left} s ($(date -u +%T))"
  ( cd "$dir" && bash "$here/train_rows.sh" "$name" "$left" $flags > /dev/null; tail -2 "$OUT/$name.log" )
done
( cd "$root/.jaxcache" && find . -type f -newer "$stamp" -print0 | tar czf "$OUT/jaxcache.tgz" --null -T - ) \
  && echo "train_queue: done ($(date -u +%T)); jaxcache.tgz: $(du -h "$OUT/jaxcache.tgz" | cut -f1) of new entries"
rm -f "$stamp"
# (what runs after this script in the same call, e.g. map_screen.sh's headline bench, writes its cache
# entries after the packing: they do not come back)
