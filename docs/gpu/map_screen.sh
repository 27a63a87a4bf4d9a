#!/usr/bin/env bash
# The map issue's screens: RSPT retrained at HEAD with one change each, seed 0, 24 M env steps at
# 2048 envs, against the committed HEAD seed 0 (docs/results/runs/rspt); evaluated back here on the
# validation families (docs/validation/README.md).
#
#   bash docs/gpu/map_screen.sh ROUND [BUDGET_S]   # after the wheel install; carry .whl, .old/head
#                                                  # (and .jaxcache when a call brought one back)
# Round 1 (run on an H200, 2026-12-24, side by side: docs/gpu/train_side.sh; the runs were cut at
# 14.7 M steps, rspt_drop_s0 and rspt_dimp_s0 were then trained again one at a time):
#   rspt_drop_s0       the grid map's `drop` rule for the target's box (the older policy's rule)
#   rspt_dimp_s0       trained under the DiMP-like detector (experiments.RUNS["rspt_dimp"])
#   rspt_dimp_drop_s0  both
# Round 2 (one at a time, docs/gpu/train_queue.sh; ~190 s a run on an H200):
#   caster_check.json      last, in the ~120 s left: the prism caster HEAD's GPU runs render with ("auto")
#                          against the general one of the older run, on this GPU, through the whole
#                          sensing and one update (docs/maps/equivalence.py; on the CPU the two agree
#                          bit for bit there, docs/maps/equivalence.json, and the older run's program
#                          equals HEAD's with its flags)
#   rspt_general_drop_s0   the older run's program at HEAD: drop rule, general caster, 24 / 16 slots
#                          (docs/maps/equivalence.json): the older policy again, or chance?
#   rspt_drop_s1           the drop rule's second seed: with rspt_drop_s0 (0.62), the older policy
#                          (0.73) and the run above, how far apart one program's runs land
# Rounds 3-5 (two runs a call, planned at ~200 s a run; but a program not in the cache takes ~180 s
# to start, so round 3's second run was cut at 9.2 M steps: two new programs do not fit one call):
#   3: rspt_mapdrop_s0        map dropout: the tracker's map is the map of no information at half
#                             its training steps (--map-dropout 0.5)
#      rspt_paper_map_s0      the paper's map: the target's pixels enter it like any obstacle's
#                             (--perception.no-map-excludes-target), perfect detector
#   4: rspt_dense_s0          trained in flexible_room_dense (floor cover 0.19 against 0.07; its
#                             rollout step is ~1.4x the work by XLA's count: docs/maps/cost_dense.json)
#      rspt_dimp_drop_s0      drop + the DiMP-like detector, to its 24 M steps
#   5: rspt_dimp_drop_mapdrop_s0  drop + DiMP-like detector + map dropout
#      rspt_dimp_paper_map_s0     the paper's map under the DiMP-like detector
# Round 6 (carry .jaxcache from round 3's call and rspt_paper_map_s0's program is a cache hit; tried
# once, 2026-12-24: the device was taken back mid-call and nothing came back):
#      rspt_paper_map_s0          round 3's, again to 24 M
#      rspt_dimp_mapdrop_s0       the DiMP-like detector + map dropout (hold rule)
# Round 7 (rspt_mapdrop_s0 led the validation screen, 0.79 mean SR against HEAD s0's 0.52): its
# seeds 1 and 2, the same program (a cache hit with round 3's .jaxcache). They scored 0.39 and 0.59:
# one seed per variant cannot choose a recipe (RESULTS.md), so the rounds from here train 3 seeds.
# Rounds 8-10: two variants, three seeds each, in three calls; each call carries the last one's
# .jaxcache. A program not in the cache takes ~180 s to start on an H200, one in it ~34 s
# (BENCHMARKS.md), and 24 M steps take ~170 s: so one new program and one cached run a call.
#   8: rspt_mid_s0, rspt_mid_s1   trained in flexible_room_mid (floor cover 0.13, the validation
#                                 families' 0.04-0.14 near their top; flexible_room's 0.07): in the
#                                 training room itself the map is worth nothing to the trackers
#                                 (docs/maps/training_room/), so training may never need it
#   9: rspt_mid_s2, rspt_paper_map_s0   the paper's map (the target's pixels enter it), new program
#   10: rspt_paper_map_s1, rspt_paper_map_s2
# Rounds 11-13 (8-10 gave three seeds of each variant within 0.52-0.64: RESULTS.md):
#   11: rspt_dimp_s1, rspt_dimp_s2   the DiMP-like detector in training, seeds 1 and 2 (seed 0, 0.61,
#                                    was the one variant whose map's harm went away)
#   12: rspt_tgpose_s0, rspt_tgpose_s1   the paper's adversary: the target sees the grounded poses
#                                    and no map (--target-net.no-use-map; also the speed issue's
#                                    adversary lever: its env-steps/s against HEAD's in the logs)
#   13: rspt_tgpose_s2, then the headline at 8192 envs, HEAD's code and 048d717's, one after the
#       other in the time left ($OUT/headline_8192_{head,048d717}.json; carry .old/048d717 too)
# Rounds 14-16 (in their own training game no tracker needs its map to keep the adversary, only for
# a little reward a step: docs/maps/train_replay_map.json; and the map's harm needs the imperfect
# detector): a training game where keeping the target needs the map, the scripted target that hides
# behind obstacles (cluttered_v2's target settings, not its families, detector or scenes) in
# flexible_room_mid, instead of the adversary; with the perfect detector and with the DiMP-like one.
# Both ideas' seed 0 in one call (two new programs: ~250 s each from the compile-ahead's start-up,
# BENCHMARKS.md), then seeds 1 and 2 of the one that leads:
#   14: rspt_hide_mid_s0, rspt_hide_dimp_mid_s0
#   15: rspt_hide_mid_s1, rspt_hide_mid_s2
#   16: rspt_hide_dimp_mid_s1, rspt_hide_dimp_mid_s2
#   17: rspt_hide_mid_s1, rspt_hide_dimp_mid_s1 (seed 1 of both, when the device lends before the
#       first look at seed 0 has said which leads; then seed 2 of the leader or of both)
#   18: rspt_hide_mid_s2, rspt_hide_dimp_mid_s2
# Rounds 19-20 (the hiding-target recipe, perfect detector, led on the validation families: RESULTS.md):
# the rows without a map or a prediction under the same recipe, three seeds a call (no adversary
# to train, so a run of 24 M steps takes ~170 s; no headline after three runs: a call returns 8 files):
#   19: vist_hide_mid_s0, s1, s2 (--method vist)
#   20: vt_rl_hide_mid_s0, s1, s2 (--method vt_rl)
# Rounds 21-22 (the hiding-target recipe drops the paper's adversary): the mixed game, the paper's
# adversary in half the episodes and cluttered_v2's hiding target in the others, drawn per episode
# (--env.target-mode mixed, EnvConfig.mixed_scripted_prob 0.5), flexible_room_mid, perfect
# detector; the adversary learns from its own episodes only. Two runs a call (the adversary is
# trained again, ~205 s a run):
#   21: rspt_mixhide_mid_s0, rspt_mixhide_mid_s1
#   22: rspt_mixhide_mid_s2
# In rounds 8-22 a run is started only with 205 s left (MIN_RUN_S, train_queue.sh), and the time
# left after the runs goes to the speed issue's headline (`bench --stages train` at 2048 envs,
# $OUT/headline_2048_head.json) when at least 100 s remain.
#
# .old/head is `git archive HEAD rspt_jax train.py scenes pyproject.toml` (docs/gpu/README.md), so
# the runs train the committed code whatever the working tree holds.
set -u
[[ $# -ge 1 ]] || { echo "usage: bash docs/gpu/map_screen.sh ROUND [BUDGET_S]   (ROUND 1-22; the header says what each trains)"; exit 2; }
round=$1; budget=${2:-570}
here=$(dirname "$0")
start=$(date +%s)
B="--num-envs 2048 --total-env-steps 24000000 --seed 0"
# the DiMP-like detector's training flags: experiments.RUNS["rspt_dimp"] without its --method
D=$(python3 -c "from rspt_jax.evaluate.experiments import RUNS; f = list(RUNS['rspt_dimp']); i = f.index('--method'); print(' '.join(f[:i] + f[i + 2:]))") || exit
DROP="--perception.gridmap.exclusion drop"
OLDRUN="$DROP --env.camera.caster general --env.num-box-slots 24 --env.num-cylinder-slots 16"
PAPER="--perception.no-map-excludes-target"
MDROP="--map-dropout 0.5"
DENSE="--env.family scenes/families/curriculum/flexible_room_dense.toml"
MID="--env.family scenes/families/curriculum/flexible_room_mid.toml"
TGPOSE="--target-net.no-use-map"
# cluttered_v2's scripted hiding target as training's target (its settings from the protocol, one source)
NAV=$(python3 -c "from rspt_jax.evaluate.recipes import nav_flags; print(*nav_flags())") || exit
HIDE="--no-adversarial --env.target-mode navigate $NAV"
MIXHIDE="--env.target-mode mixed --env.mixed-scripted-prob 0.5 $NAV"  # the adversary in the other half
S1="${B%--seed 0} --seed 1"; S2="${B%--seed 0} --seed 2"
echo "card: $(nvidia-smi --query-gpu=name --format=csv,noheader | head -1); $(date -u +%FT%TZ)"
left() { echo $(( budget - ($(date +%s) - start) )); }
case $round in
  1) bash "$here/train_side.sh" "$budget" ".old/head:rspt_drop_s0 $B $DROP" ".old/head:rspt_dimp_s0 $B $D" \
       ".old/head:rspt_dimp_drop_s0 $B $D $DROP" ;;
  2) bash "$here/train_queue.sh" "$(( budget - 120 ))" ".old/head:rspt_general_drop_s0 $B $OLDRUN" \
       ".old/head:rspt_drop_s1 ${B%--seed 0} --seed 1 $DROP"
     mkdir -p /tmp/caster "$OUT"  # then the caster check, in the time left (the runs first: they matter more)
     (( $(left) > 40 )) || { echo "map_screen: no time left for the caster check"; exit 0; }
     ( cd .old/head && export PYTHONPATH=$PWD
       timeout $(( $(left) / 2 )) python "$OLDPWD/docs/maps/equivalence.py" dump --out /tmp/caster/general.npz &&
       timeout $(( $(left) - 10 )) python "$OLDPWD/docs/maps/equivalence.py" dump --caster auto --out /tmp/caster/auto.npz &&
       python "$OLDPWD/docs/maps/equivalence.py" compare /tmp/caster/general.npz /tmp/caster/auto.npz \
         --out "$OUT/caster_check.json" ) 2>&1 | grep -v "^agree " | tail -20 ;;
  3) bash "$here/train_queue.sh" "$budget" ".old/head:rspt_mapdrop_s0 $B $MDROP" ".old/head:rspt_paper_map_s0 $B $PAPER" ;;
  4) bash "$here/train_queue.sh" "$budget" ".old/head:rspt_dense_s0 $B $DENSE" ".old/head:rspt_dimp_drop_s0 $B $D $DROP" ;;
  5) bash "$here/train_queue.sh" "$budget" ".old/head:rspt_dimp_drop_mapdrop_s0 $B $D $DROP $MDROP" \
       ".old/head:rspt_dimp_paper_map_s0 $B $D $PAPER" ;;
  6) bash "$here/train_queue.sh" "$budget" ".old/head:rspt_paper_map_s0 $B $PAPER" \
       ".old/head:rspt_dimp_mapdrop_s0 $B $D $MDROP" ;;
  7) bash "$here/train_queue.sh" "$budget" ".old/head:rspt_mapdrop_s1 $S1 $MDROP" ".old/head:rspt_mapdrop_s2 $S2 $MDROP" ;;
  8|9|10|11|12|13|14|15|16|17|18|19|20|21|22)
     case $round in
       8) runs=(".old/head:rspt_mid_s0 $B $MID" ".old/head:rspt_mid_s1 $S1 $MID") ;;
       9) runs=(".old/head:rspt_mid_s2 $S2 $MID" ".old/head:rspt_paper_map_s0 $B $PAPER") ;;
       10) runs=(".old/head:rspt_paper_map_s1 $S1 $PAPER" ".old/head:rspt_paper_map_s2 $S2 $PAPER") ;;
       11) runs=(".old/head:rspt_dimp_s1 $S1 $D" ".old/head:rspt_dimp_s2 $S2 $D") ;;
       12) runs=(".old/head:rspt_tgpose_s0 $B $TGPOSE" ".old/head:rspt_tgpose_s1 $S1 $TGPOSE") ;;
       13) runs=(".old/head:rspt_tgpose_s2 $S2 $TGPOSE") ;;
       14) runs=(".old/head:rspt_hide_mid_s0 $B $MID $HIDE" ".old/head:rspt_hide_dimp_mid_s0 $B $MID $HIDE $D") ;;
       15) runs=(".old/head:rspt_hide_mid_s1 $S1 $MID $HIDE" ".old/head:rspt_hide_mid_s2 $S2 $MID $HIDE") ;;
       16) runs=(".old/head:rspt_hide_dimp_mid_s1 $S1 $MID $HIDE $D" ".old/head:rspt_hide_dimp_mid_s2 $S2 $MID $HIDE $D") ;;
       17) runs=(".old/head:rspt_hide_mid_s1 $S1 $MID $HIDE" ".old/head:rspt_hide_dimp_mid_s1 $S1 $MID $HIDE $D") ;;
       18) runs=(".old/head:rspt_hide_mid_s2 $S2 $MID $HIDE" ".old/head:rspt_hide_dimp_mid_s2 $S2 $MID $HIDE $D") ;;
       19|20) m=$([[ $round == 19 ]] && echo vist || echo vt_rl)
           runs=(".old/head:${m}_hide_mid_s0 --method $m $B $MID $HIDE" ".old/head:${m}_hide_mid_s1 --method $m $S1 $MID $HIDE"
                 ".old/head:${m}_hide_mid_s2 --method $m $S2 $MID $HIDE") ;;
      21) runs=(".old/head:rspt_mixhide_mid_s0 $B $MID $MIXHIDE" ".old/head:rspt_mixhide_mid_s1 $S1 $MID $MIXHIDE") ;;
      22) runs=(".old/head:rspt_mixhide_mid_s2 $S2 $MID $MIXHIDE") ;;
     esac
     # a run is started with at least MIN_RUN_S left: ~205 s for RSPT, ~150 s for the map-less rows
     MIN_RUN_S=$( (( round == 19 || round == 20 )) && echo 150 || echo 205 ) bash "$here/train_queue.sh" "$(( budget - 10 ))" "${runs[@]}"
     (( ${#runs[@]} <= 2 )) || exit 0  # 3 runs + call output + cache: the call's 8 files
     # then the speed issue's headline in the time left, TREE:BENCH_MODULE:ENVS each (048d717's bench
     # module was rspt_jax.evaluate.bench); round 13 times HEAD's code against 048d717's at 8192 envs
     heads=(head:rspt_jax.bench.bench:2048)
     [[ $round == 13 ]] && heads=(head:rspt_jax.bench.bench:8192 048d717:rspt_jax.evaluate.bench:8192)
     for h in "${heads[@]}"; do
       IFS=: read -r tree module envs <<< "$h"
       (( $(left) >= 100 )) || { echo "map_screen: no time left for the headline of .old/$tree"; break; }
       echo "map_screen: the headline at $envs envs, .old/$tree, in the $(left) s left"
       ( cd ".old/$tree" && PYTHONPATH=$PWD:$PYTHONPATH JAX_COMPILATION_CACHE_DIR=$OLDPWD/.jaxcache \
           timeout -s INT $(( $(left) - 5 )) python -m "$module" --stages train --num-envs "$envs" --depth-sizes 64 \
           --steps 32 --no-floors --json "$OUT/headline_${envs}_$tree.json" 2>&1 | grep -v -i warp | tail -3 )
     done ;;
  *) echo "map_screen.sh: unknown round '$round' (1 to 22)"; exit 2 ;;
esac
