#!/usr/bin/env bash
# The committed example report (reports/example): the paper's eight shapes, sculpted in the clay world
# by the pipeline and by the oracle (ci preset, seed 0), scored offline, with SIMULATED raters (no
# survey has been run yet; the report says so in its title and methods). Re-running resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
S=.venv/bin/sculpt
runs=${1:-runs/example}
model=pipeline/action_model/checkpoints/cluster-dm-frozen-ci.pt
for shape in X line flower column pyramid airplane chair pottery; do
  for source in pipeline oracle; do
    dir=$runs/$shape-$source
    if [[ -f $dir/trial.json ]] && grep -q '"status": "done"' "$dir/trial.json"; then continue; fi
    rm -rf "$dir"
    if [[ $source == pipeline ]]; then
      "$S" run --prompt "$shape" --preset ci --seed 0 --out "$dir" --action-model "$model"
    else
      "$S" oracle --prompt "$shape" --preset ci --seed 0 --out "$dir"
    fi
  done
done
"$S" score "$runs"/*/
"$S" report --scores "$runs" --synthetic-raters 25 --seed 0 --bootstrap 2000 --out reports/example --force \
  --title "Example report: the eight paper shapes in the clay world (ci preset) with SIMULATED raters"
