#!/usr/bin/env bash
# Regenerate every number and figure in docs/results.md (about 25 minutes on 2 cores).
# Needs ../shared/data beside the repository and the shipped models in src/stride/models.
# The ablation rows also need the ablation runs (bash scripts/ablations.sh and
# scripts/augment_ablations.sh train them, about 1.5 hours on one core); without runs/ablations
# those tables keep their last values.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-data}
if [ ! -d "$DATA/dataset" ]; then
  mkdir -p "$DATA" && tar -xJf ../shared/data/bandai-namco-research-motion.tar.xz -C "$DATA"
fi
[ -f cache/bandai/manifest.json ] || stride prepare "$DATA/dataset" -o cache/bandai
stride evaluate "$DATA/dataset" --manifest cache/bandai/manifest.json --split test --cleanup \
  --methods fusion,unet,cnn,unet-rwi,foot-locking,lowest-joint --report docs/results/bandai-test --no-viewers \
  --title "Bandai test split" > /dev/null
stride evaluate ../shared/data/other-rigs --methods fusion,unet,cnn,foot-locking,lowest-joint \
  --report docs/results/other-rigs --title "Other rigs (never trained on)" > /dev/null
stride evaluate ../shared/data/fbx --methods fusion,unet,foot-locking,lowest-joint \
  --report docs/results/fbx --no-viewers --title "CMU FBX files (bind pose at frame 0)" > /dev/null
python scripts/fusion_sweep.py "$DATA/dataset" cache/bandai/manifest.json ../shared/data/other-rigs \
  --clips-max 80 --json docs/results/fusion_sweep.json
python scripts/retarget_experiment.py ../shared/data/other-rigs --out docs/results/retarget_experiment.json
python scripts/rig_diagnosis.py "$DATA/dataset" cache/bandai/manifest.json --clips-max 12 --out docs/results/rig_diagnosis.json
python scripts/rig_diagnosis.py "$DATA/dataset" cache/bandai/manifest.json --clips-max 12 --method fusion \
  --out docs/results/rig_diagnosis_fusion.json
python scripts/latency_curves.py "$DATA/dataset" cache/bandai/manifest.json --clips-max 60 --out docs/results/latency_curves.json
python scripts/model_cards.py docs/results/bandai-test/metrics.json
python benchmarks/eval_flight.py --model unet --data "$DATA"/dataset/*/data --manifest cache/bandai/manifest.json \
  --out docs/results/flight_cleanup.json
if [ -d runs/ablations/base ]; then
  SKIP_TRAIN=1 DATA="$DATA/dataset" bash scripts/ablations.sh > /dev/null
  stride evaluate ../shared/data/other-rigs --step 8 \
    --methods "base=runs/ablations/base/best.pt,no-arms=runs/ablations/no-arms/best.pt,legs-head=runs/ablations/legs-head/best.pt,no-arms-rig=runs/ablations/no-arms-rig/best.pt" \
    --report docs/results/input-subsets-rigs --title "Input subsets on the other rigs" > /dev/null
fi
stride bench --json docs/results/bench.json
python scripts/results_tables.py
