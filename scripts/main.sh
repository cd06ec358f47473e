#!/usr/bin/env bash
# The main job on a fresh machine: set up, then a full text-to-3D trial of a paper shape at the ci
# preset (plan, place, refine with presses and grasps: the packaged model's, the rule's where the grasp check
# rejects them), the oracle sculptor's trial of
# the same shape (side by side: each trial is one process, the machine has two cores), scores of both,
# and a small report. Re-running resumes: finished trials are kept.
#   bash scripts/main.sh [OUT] [PROMPT]      (defaults: runs/main, X)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
out=${1:-runs/main}
prompt=${2:-X}
S=.venv/bin/sculpt
model=pipeline/action_model/checkpoints/cluster-dm-frozen-ci.pt
mkdir -p "$out"

trial() {  # trial DIR SUBCOMMAND ARGS...: run it, resume it if it was cut short, skip it if done
  local dir=$1; shift
  local cmd=$1; shift
  if [[ -f $dir/trial.json ]]; then
    if grep -q '"status": "done"' "$dir/trial.json"; then echo "$dir: done already"; return; fi
    "$S" "$cmd" --resume "$dir"
  else
    "$S" "$cmd" --out "$dir" "$@"
  fi
}

trial "$out/oracle" oracle --prompt "$prompt" --preset ci --seed 0 >"$out/oracle.log" 2>&1 &
oracle_pid=$!
trial "$out/pipeline" run --prompt "$prompt" --preset ci --seed 0 --action-model "$model"
if ! wait "$oracle_pid"; then
  echo "the oracle trial failed; its output:" >&2
  cat "$out/oracle.log" >&2
  exit 1
fi
tail -n 1 "$out/oracle.log"
"$S" score "$out/pipeline" "$out/oracle"
"$S" report --scores "$out/pipeline" "$out/oracle" --out "$out/report" --force \
  --title "claysculpt main job: '$prompt', pipeline and oracle (ci preset)"
echo "trials in $out/pipeline and $out/oracle; report: $out/report/report.html"
echo "final images: $out/pipeline/final/view_iso_512.png, $out/oracle/final/view_iso_512.png"
