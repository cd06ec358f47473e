#!/usr/bin/env bash
# Policies from the same states (reports/reach/policies-PRESET.*): at every press step of the shapes bench's
# trials, the trial is replayed to the state before the step and each policy's press for the reasoner's
# 'flatten' sub-goal is made there and measured as the trial's own was (`sculpt train reach --search` with the
# grid off and its sources on): the packaged press model, the checkpoints in MODELS, the press rule and
# Table 1's Random. About 10-20 s a step on the 2-core VM with four models; resumable.
#
#   bash scripts/policies.sh                                   # ci and default, the packaged model alone
#   MODELS="runs/press-relabel/flatten/best.pt ..." bash scripts/policies.sh
#   PRESETS=ci RULE_TRIALS=0 bash scripts/policies.sh         # one preset; the pipeline's trials only
#
# The committed run (session 15): WORK_ROOT=runs/bench-shapes-m (session 13's bench trials, those of
# bench/results/shapes-*.json), MODELS = the relabeled press models of seeds 0 and 1 and Table 1's seed-1
# press row (reports/reach/README.md, section 3), RULE_TRIALS=0 at default.
set -euo pipefail
cd "$(dirname "$0")/.."
source .venv/bin/activate
export CLAYSCULPT_TAICHI_THREADS=1 OMP_NUM_THREADS=1

PRESETS=${PRESETS:-ci default}
OUT=${OUT:-reports/reach}
RUNS=${RUNS:-runs/policies}
RULE_TRIALS=${RULE_TRIALS:-1}
models="\"pipeline/action_model/checkpoints/press-ci.pt\""
for m in ${MODELS:-}; do models="$models,\"$m\""; done
SOURCES=(--set 'kinds=["press"]' --set turns=0 --set press_turns=0 --set rules=true --set random=1
         --set "models=[$models]")

for preset in $PRESETS; do
  work=${WORK_ROOT:-runs/bench-shapes}/$preset
  [[ -d $work/rule ]] || sculpt bench shapes --preset "$preset" --work "$work"
  trials=("$work"/*-pipeline-s*)
  [[ $RULE_TRIALS == 1 ]] && trials+=("$work"/rule/*-pipeline-s*)
  sculpt train reach "${trials[@]}" --out "$RUNS/$preset" --search "${SOURCES[@]}" --quiet > /dev/null &
done
wait
mkdir -p "$OUT"
for preset in $PRESETS; do
  cp "$RUNS/$preset/search.json" "$OUT/policies-$preset.json"
  cp "$RUNS/$preset/reach.md" "$OUT/policies-$preset.md"
done
echo "policy reports in $OUT"
