#!/usr/bin/env bash
# A row's seeds in one device call, one process at a time with the compilation cache shared
# (docs/gpu/train_queue.sh, which says why this beats side by side and --num-seeds).
#
#   bash docs/gpu/train_seeds.sh NAME BUDGET_S SEEDS [train.py flags...]
#
# Trains NAME_seed<k> for k in SEEDS (e.g. "0 1 2") with `--seed k` and the flags. $OUT gets
# NAME_seed<k>.{log,tgz} and jaxcache.tgz (the call's new cache entries: add them to .jaxcache with
# `tar xzf <files_at>/jaxcache.tgz -C .jaxcache`). Back here,
# `python docs/gpu/merge_seeds.py docs/results/runs/NAME runs/NAME_seed0 ...` joins the seeds.
# Run from the repository root after the wheel install. CPU smoke test:
# `OUT=/tmp/o bash docs/gpu/train_seeds.sh smoke 900 "0 1" --small` (2 cores: seed 0 315 s on an
# empty cache, seed 1 105 s from it).
set -u
name=$1; budget=$2; seeds=$3; shift 3
specs=()
for k in $seeds; do specs+=("${name}_seed$k --seed $k $*"); done
bash "$(dirname "$0")/train_queue.sh" "$budget" "${specs[@]}"
