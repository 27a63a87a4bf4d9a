#!/usr/bin/env bash
# Issue #15: the sharded training loop on the 2 GPUs of one host against one of them, same call.
# Run from the repository root of a 2-GPU machine (kind nvidia-h100-x2 or nvidia-h200-x2) after
# the wheel install; carry [".whl"]. Each row is a separate process under `timeout`; JSON and logs land in $OUT as they
# finish.
#   PART=a bash docs/gpu/multigpu.sh   # 2048 envs per GPU: 1 GPU x 2048, 2 GPUs x 2048 (4096 in all),
#                                      # then train.py --num-envs 4096 on both GPUs, resumed on one
#   PART=b bash docs/gpu/multigpu.sh   # 8192 envs per GPU: 1 GPU x 8192, 2 GPUs x 8192 (16384 in all)
# The benchmark's train stage shards the env batch over every visible device, as train.py does;
# CUDA_VISIBLE_DEVICES=0 gives the one-GPU rows. Scaling efficiency = SPS(2 GPUs) / (2 x SPS(1 GPU)).
set -u
export PYTHONUNBUFFERED=1
LIMIT=${LIMIT:-150}
nvidia-smi --query-gpu=index,name,memory.total --format=csv,noheader
row() {  # row NAME VISIBLE_DEVICES NUM_ENVS
  echo "== $1: GPUs $2, $3 envs in all"
  CUDA_VISIBLE_DEVICES=$2 timeout "$LIMIT" python -m rspt_jax.bench.bench --stages train --num-envs "$3" \
    --depth-sizes 64 --steps 32 --no-floors --json "$OUT/$1.json" < /dev/null 2>&1 | grep -v "import warp\|import mujoco_warp"
  echo "rc=${PIPESTATUS[0]}"
}
case "${PART:-a}" in
  a) row gpu1_2048 0 2048
     row gpu2_4096 0,1 4096
     mkdir -p "$OUT/runs"
     # the progress line and checkpoints of a sharded run, then its checkpoint resumed on one GPU
     CUDA_VISIBLE_DEVICES=0,1 timeout 200 python train.py --num-envs 4096 --total-env-steps $((4096 * 32 * 6)) \
       --checkpoint-every 3 --log-every 1 --name mg --runs-dir /tmp/mg_runs 2>&1 | grep -v warp | tee "$OUT/train_2gpu.log"
     CUDA_VISIBLE_DEVICES=0 timeout 150 python train.py --resume /tmp/mg_runs/mg --max-updates 1 --log-every 1 2>&1 \
       | grep -v warp | tee "$OUT/resume_1gpu.log"
     cp /tmp/mg_runs/mg/metrics.csv /tmp/mg_runs/mg/config.json "$OUT/runs/" 2>/dev/null ;;
  b) row gpu1_8192 0 8192
     row gpu2_16384 0,1 16384 ;;
  *) echo "usage: PART=a|b bash docs/gpu/multigpu.sh" >&2; exit 2 ;;
esac
python - "$OUT" <<'PY'
import glob, json, os, sys
rows = {}
for f in sorted(glob.glob(os.path.join(sys.argv[1], "gpu*.json"))):
    d = json.load(open(f))
    r = next((x for x in d.get("rows", d if isinstance(d, list) else []) if x.get("stage") == "train"), None)
    if r:
        rows[os.path.basename(f)[:-5]] = {"devices": r.get("devices"), "num_envs": r["num_envs"], "sps": r["sps_median"]}
for a, b in (("gpu1_2048", "gpu2_4096"), ("gpu1_8192", "gpu2_16384")):
    if a in rows and b in rows:
        print(f"{b}: {rows[b]['sps']:,.0f} env-steps/s, efficiency {rows[b]['sps'] / (2 * rows[a]['sps']):.3f}")
json.dump(rows, open(os.path.join(sys.argv[1], "scaling.json"), "w"), indent=1)
PY
