#!/usr/bin/env bash
# Regenerate every number and figure in docs/results.md (about 15 minutes on 2 cores).
# Needs ../shared/data beside the repository and the shipped models in src/stride/models.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-data}
if [ ! -d "$DATA/dataset" ]; then
  mkdir -p "$DATA" && tar -xJf ../shared/data/bandai-namco-research-motion.tar.xz -C "$DATA"
fi
[ -f cache/bandai/manifest.json ] || stride prepare "$DATA/dataset" -o cache/bandai
stride evaluate "$DATA/dataset" --manifest cache/bandai/manifest.json --split test --cleanup \
  --methods fusion,unet,cnn,unet-rwi,foot-locking --report docs/results/bandai-test --title "Bandai test split" > /dev/null
stride evaluate ../shared/data/other-rigs --methods fusion,unet,cnn,foot-locking \
  --report docs/results/other-rigs --title "Other rigs (never trained on)" > /dev/null
python scripts/latency_curves.py "$DATA/dataset" cache/bandai/manifest.json --clips-max 60 --out docs/results/latency_curves.json
python scripts/rig_diagnosis.py "$DATA/dataset" cache/bandai/manifest.json --clips-max 12 --out docs/results/rig_diagnosis.json
python scripts/model_cards.py docs/results/bandai-test/metrics.json
python benchmarks/eval_flight.py --model unet --data "$DATA"/dataset/*/data --manifest cache/bandai/manifest.json \
  --out docs/results/flight_cleanup.json
stride bench --json docs/results/bench.json
