#!/usr/bin/env bash
# Several training runs side by side on one GPU (one process each), each brought back small by
# docs/gpu/train_rows.sh, with the GPU's utilisation sampled every 15 s into $OUT/dmon.txt.
#
#   bash docs/gpu/train_side.sh LIMIT_S "NAME_A train.py flags..." "NAME_B train.py flags..." [...]
#
# Each process gets 0.9 / N of the GPU's memory (XLA_PYTHON_CLIENT_MEM_FRACTION) and
# `timeout -s INT LIMIT_S` (a cut run still saves its checkpoint and policy exports). A run's
# spec may start with `DIR:` (e.g. `.old/048d717:NAME ...`) to train with the train.py of another
# source tree (a `git archive` of an older commit, carried into the call), whose runs/ then live
# there. Run from the repository root after the wheel install (PYTHONPATH holds the wheels only).
#
# Compile once per kind of card: the processes share JAX's persistent compilation cache in
# .jaxcache/ (carry it when it exists: a cache made on another card, jax version or program is
# not used, its entries simply miss), and the call packs the entries it wrote into
# $OUT/jaxcache.tgz (as train_queue.sh does: the whole cache outgrows a returned file's 16 MiB);
# back here, add them to the cache you carry: `tar xzf <files_at>/jaxcache.tgz -C .jaxcache`
# (ignored by git) for the next call.
# A call returns at most 8 files from $OUT: N runs give 2 N + 2 (logs, archives, dmon.txt,
# jaxcache.tgz), so three runs leave no room for anything else the command writes there.
set -u
mkdir -p .jaxcache
stamp=$(mktemp)  # cache entries newer than this file are the call's own
export JAX_COMPILATION_CACHE_DIR=$PWD/.jaxcache
limit=$1; shift
n=$#
root=$PWD
frac=$(python3 -c "print(round(0.9 / $n, 3))")
mkdir -p "$OUT"
(nvidia-smi dmon -s um -d 15 > "$OUT/dmon.txt" 2>&1 &)
for spec in "$@"; do
  dir=.; first=${spec%% *}
  if [[ $first == *:* ]]; then dir=${first%%:*}; spec=${spec#*:}; fi
  ( cd "$dir" && XLA_PYTHON_CLIENT_MEM_FRACTION=$frac bash "$root/docs/gpu/train_rows.sh" ${spec%% *} "$limit" ${spec#* } \
      > "$OUT/${spec%% *}.stdout" 2>&1; tail -3 "$OUT/${spec%% *}.stdout"; rm -f "$OUT/${spec%% *}.stdout" ) &
done
wait
pkill -f "nvidia-smi dmon" || true
( cd .jaxcache && find . -type f -newer "$stamp" -print0 | tar czf "$OUT/jaxcache.tgz" --null -T - ) \
  && echo "train_side: jaxcache.tgz: $(du -h "$OUT/jaxcache.tgz" | cut -f1) of new entries"
ls -la "$OUT"
