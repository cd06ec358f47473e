#!/usr/bin/env bash
# The README's pictures, remade from runs: the eight paper shapes as each sculptor leaves them (the view
# after the last placement above the final view), from `sculpt bench shapes --preset default` (its trials,
# seed 0, in runs/bench-shapes/default), and the world demo's final view at the default preset.
#   bash scripts/readme_images.sh [BENCH_DIR]      (default runs/bench-shapes/default)
set -euo pipefail
cd "$(dirname "$0")/.."
bench=${1:-runs/bench-shapes/default}
py=.venv/bin/python
shapes=(x line flower column pyramid airplane chair pottery)
for source in oracle pipeline; do
  trials=()
  for s in "${shapes[@]}"; do trials+=("$bench/$s-$source-s0"); done
  "$py" scripts/montage.py "docs/images/shapes_${source}_default.png" "${trials[@]}" --before --columns 4 --tile 240
done
rm -rf runs/readme-demo
.venv/bin/sculpt world demo --out runs/readme-demo --preset default --seed 0
cp runs/readme-demo/final/view_iso_512.png docs/images/demo_final_iso.png
echo "README pictures written to docs/images/"
