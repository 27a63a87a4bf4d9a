#!/usr/bin/env bash
# One device call: the stage benchmark (physics, depth with both casters, perception), the
# predictor's samples/s and the whole update with both casters (BENCHMARKS.md's stage tables).
# Run from the repository root on the GPU machine after the wheel install; writes to $OUT.
export PYTHONUNBUFFERED=1
B="python -m rspt_jax.bench.bench"
run() { local name=$1 limit=$2; shift 2; echo "== $name: $*"; timeout "$limit" $B "$@" --json "$OUT/$name.json" 2>&1 | tee "$OUT/$name.log"; }
run env 260 --stages physics depth --num-envs 256 2048 8192 --depth-sizes 32 64 --casters general prism --steps 50 --plot "$OUT/env.png"
run perception 80 --stages perception --num-envs 2048 8192 --depth-sizes 64 --casters general prism --steps 50 --no-floors
run predictor 90 --stages predictor --num-envs 2048 8192 --predictor mdn regression --no-floors
run train 150 --stages train --num-envs 8192 --depth-sizes 64 --casters general prism --steps 32 --no-floors
