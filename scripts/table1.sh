#!/usr/bin/env bash
# The committed Table 1 (reports/table1/): collect the mixed dataset at the ci preset (large grasps,
# small grasps, presses; each grasp's d a fraction of the selected cluster's own extent), then train and
# evaluate every row (the DMs with the dm-profile head: the paper's DM plus extent profiles and d
# relative to the swept clay, pipeline/action_model/geometry.py) (four representations: the paper's Cluster,
# Full, Flow, and Context; a grasp model and a press model each), one process per training seed (the
# 2-core VM runs two at once), one last call that reuses every recorded result and writes the report,
# the same rows on sub-goals a hidden grasp makes, the change distributions and the identifiability
# reference. Every step resumes where it stopped. On the 2-core VM: about 11 min of collection and
# 1.5-2 h of training and evaluation.
#
#   bash scripts/table1.sh            # the committed run: 1000 tuples, seeds 0 and 1
#   SEEDS="0 1 2" bash scripts/table1.sh
# The superseded table of 2026-12-14 (large grasps at default) has its own commands in
# reports/table1/2026-12-14-default-large-grasps/README.md.
set -euo pipefail
cd "$(dirname "$0")/.."
source .venv/bin/activate
export CLAYSCULPT_TAICHI_THREADS=1 OMP_NUM_THREADS=1

PRESET=${PRESET:-ci}
DATA=${DATA:-runs/grasps-mixc-$PRESET}
WORK=${WORK:-runs/table1-mixc}
MODEL=${MODEL:-dm-profile}
OUT=${OUT:-reports/table1}
SEEDS=${SEEDS:-"0 1"}
# the step mix: 35% small grasps (d at 85-100% of the cluster's extent), 30% presses, the rest large
# grasps (35-85%)
MIX=(--set small_grasp_share=0.35 --set press_share=0.3 --set width_of=cluster)
# Shorter than the config defaults (30 pre-training and 150 action epochs) so two seeds fit in about
# an hour on 2 cores; the report's config.json records what was used.
TRAIN=(--set model=$MODEL --set pretrain.epochs=20 --set actions.epochs=60 --set goals.preset=$PRESET
       --set 'primitives=["grasp","press"]')
read -ra EXTRA_ARGS <<< "${EXTRA:-}"  # further --set overrides, split on whitespace
TRAIN+=("${EXTRA_ARGS[@]}")
mkdir -p runs/logs

for part in 0 1; do
  sculpt train collect --preset "$PRESET" --n 1000 --seed 0 --out "$DATA" --part "$part/2" --quiet "${MIX[@]}" \
    > "runs/logs/collect-mixc-$part.log" 2>&1 &
done
wait

seeds_json="[$(echo "$SEEDS" | tr ' ' ',')]"
for subgoal in modification grasp; do
  for s in $SEEDS; do
    sculpt train table1 --data "$DATA" --work "$WORK" --out "$WORK/report-$subgoal-seed$s" --threads 1 --quiet \
      --set "seeds=[$s]" --set "goals.subgoal=$subgoal" "${TRAIN[@]}" > "runs/logs/table1-$subgoal-seed$s.log" 2>&1 &
  done
  wait
  dest=$OUT; [[ $subgoal == grasp ]] && dest=$OUT/grasp-subgoals
  sculpt train table1 --data "$DATA" --work "$WORK" --out "$dest" --threads 1 --quiet \
    --set "seeds=$seeds_json" --set "goals.subgoal=$subgoal" "${TRAIN[@]}"
done

sculpt train changes --data "$DATA" --out "$OUT/changes" --set floor_episodes=8 | tail -n 1 > /dev/null
# the reference on the whole clay (identifiability-KIND.json) and on what the Cluster representation sees (the
# selected cluster and its re-perceived region after; the same clay region after), each with the Table 1 ratio
# it would support with the table's learned x, y, z
for kind in grasp small large; do
  sculpt train identifiability --data "$DATA" --split test --kind "$kind" --results "$OUT/results.json" \
    | tail -n 1 > "$OUT/identifiability-$kind.json"
  for view in cluster region; do
    sculpt train identifiability --data "$DATA" --split test --kind "$kind" --view "$view" \
      --results "$OUT/results.json" | tail -n 1 > "$OUT/identifiability-$view-$kind.json"
  done
done
