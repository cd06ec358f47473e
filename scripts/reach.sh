#!/usr/bin/env bash
# The closed-loop sub-goal reach report (reports/reach/): did the pipeline's refinement actions move their
# cluster toward the sub-goal the reasoner asked for, and what could the best single action have done?
# Reads the trials of `sculpt bench shapes` (the pipeline with its learned models, and the same pipeline
# with the rules only, in WORK/rule), running them first where WORK holds none. Then, per trial folder:
# `sculpt train reach` (the distances and extents the trials logged; seconds), and with --search a replay
# of each trial that tries a grid of single actions at every grasp step (64 grasps, 12 presses) and, on
# the pipeline's trials, at every press step (16 grasps, 16 presses). Every search resumes where it
# stopped. On the 2-core VM at `default`: about 2 min a grasp step and 1 min a press step, two
# processes at once (about 35 min for the grasp steps, 25 for the press steps).
#
#   bash scripts/reach.sh                          # the committed run: default preset, seed 0
#   PRESET=ci bash scripts/reach.sh
set -euo pipefail
cd "$(dirname "$0")/.."
source .venv/bin/activate
export CLAYSCULPT_TAICHI_THREADS=1 OMP_NUM_THREADS=1

PRESET=${PRESET:-default}
WORK=${WORK:-runs/bench-shapes/$PRESET}
RUNS=${RUNS:-runs/reach/$PRESET}
OUT=${OUT:-reports/reach}
GRASP=(--set 'kinds=["grasp"]')
PRESS=(--set 'kinds=["press"]' --set turns=4 --set 'd_fractions=[0.6,0.9]'
       --set 'press_depths=[-0.004,-0.002,0.0,0.002]')

[[ -d $WORK/rule ]] || sculpt bench shapes --preset "$PRESET" --work "$WORK"
pipeline=("$WORK"/*-pipeline-s*)
rule=("$WORK"/rule/*-pipeline-s*)

sculpt train reach "${pipeline[@]}" --out "$RUNS/pipeline" --search "${GRASP[@]}" --quiet > /dev/null &
sculpt train reach "${rule[@]}" --out "$RUNS/rule" --search "${GRASP[@]}" --quiet > /dev/null &
wait
# the press steps: two processes on halves of the trials into one folder, then one call that reuses both
half=$(( (${#pipeline[@]} + 1) / 2 ))
sculpt train reach "${pipeline[@]:0:$half}" --out "$RUNS/press" --search "${PRESS[@]}" --quiet > /dev/null &
sculpt train reach "${pipeline[@]:$half}" --out "$RUNS/press" --search "${PRESS[@]}" --quiet > /dev/null &
wait
sculpt train reach "${pipeline[@]}" --out "$RUNS/press" --search "${PRESS[@]}" --quiet > /dev/null

mkdir -p "$OUT"
for part in pipeline rule press; do
    cp "$RUNS/$part/reach.json" "$OUT/reach-$PRESET-$part.json"
    cp "$RUNS/$part/search.json" "$OUT/search-$PRESET-$part.json"
    cp "$RUNS/$part/reach.md" "$OUT/reach-$PRESET-$part.md"
done
echo "reach reports in $OUT"
