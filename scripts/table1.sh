#!/usr/bin/env bash
# The committed Table 1 (reports/table1/): collect the grasp set at the default preset, then train and
# evaluate every row (four representations: the paper's Cluster, Full, Flow, and Context), one process
# per training seed (the 2-core VM runs two at once), then one last call that reuses every recorded
# result and writes the report. Every step resumes where it stopped. On the 2-core VM: about 15-20 min
# of collection and 1 h 50 min of training and evaluation.
#
#   bash scripts/table1.sh            # the committed run: 1000 tuples, seeds 0 and 1
#   SEEDS="0 1 2" bash scripts/table1.sh
#   # the committed reports/table1/augmented/ (symmetry augmentation, Context and Cluster only):
#   WORK=runs/table1-aug OUT=reports/table1/augmented EXTRA='--set actions.augment_rotate=true
#     --set actions.augment_mirror=true --set representations=["context","cluster"]' bash scripts/table1.sh
set -euo pipefail
cd "$(dirname "$0")/.."
source .venv/bin/activate
export CLAYSCULPT_TAICHI_THREADS=1 OMP_NUM_THREADS=1

DATA=${DATA:-runs/grasps-default}
WORK=${WORK:-runs/table1}
OUT=${OUT:-reports/table1}
SEEDS=${SEEDS:-"0 1"}
# Shorter than the config defaults (30 pre-training and 150 action epochs) so two seeds fit in about
# an hour on 2 cores; the report's config.json records what was used.
TRAIN=(--set pretrain.epochs=20 --set actions.epochs=60)
read -ra EXTRA_ARGS <<< "${EXTRA:-}"  # further --set overrides, split on whitespace
TRAIN+=("${EXTRA_ARGS[@]}")
mkdir -p runs/logs

for part in 0 1; do
  sculpt train collect --preset default --n 1000 --seed 0 --out "$DATA" --part "$part/2" --quiet \
    > "runs/logs/collect-default-$part.log" 2>&1 &
done
wait

for s in $SEEDS; do
  sculpt train table1 --data "$DATA" --work "$WORK" --out "$WORK/report-seed$s" --threads 1 --quiet \
    --set "seeds=[$s]" "${TRAIN[@]}" > "runs/logs/table1-seed$s.log" 2>&1 &
done
wait

seeds_json="[$(echo "$SEEDS" | tr ' ' ',')]"
sculpt train table1 --data "$DATA" --work "$WORK" --out "$OUT" --threads 1 --quiet \
  --set "seeds=$seeds_json" "${TRAIN[@]}"
