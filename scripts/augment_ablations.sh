#!/usr/bin/env bash
# What each augmentation does (issue 3): u-nets trained from scratch exactly like the `base`
# ablation (scripts/ablations.sh: width 16, seed 0, mirror + yaw 5 deg + proportions 15 %) but
# with one augmentation switched off or on, for 300k windows (3 epochs x 100k).  Compare each
# run's validation loss at epoch 3 with base's epoch 3 (same windows, same order):
#   python scripts/augment_table.py runs/ablations
set -euo pipefail
CACHE=${CACHE:-cache/bandai}
RUNS=${RUNS:-runs/ablations}
STRIDE=${STRIDE:-stride}
COMMON=(--cache "$CACHE" --width 16 --windows-per-epoch 100000 --val-windows 10000 --epochs 3 --no-progress)
declare -A ARGS=(
  [aug-no-mirror]="--no-mirror --yaw-deg 5 --proportions 0.15"
  [aug-no-yaw]="--yaw-deg 0 --proportions 0.15"
  [aug-no-proportions]="--yaw-deg 5 --proportions 0"
  [aug-rotation-noise]="--yaw-deg 5 --proportions 0.15 --rotation-noise-deg 3"
  [aug-rig]="--yaw-deg 5 --proportions 0.15 --rig 1"
)
ORDER=(aug-no-mirror aug-no-proportions aug-rig aug-no-yaw aug-rotation-noise)
mkdir -p "$RUNS"
for name in "${ORDER[@]}"; do
  # shellcheck disable=SC2086
  STRIDE_THREADS=${STRIDE_THREADS:-1} $STRIDE train "${COMMON[@]}" --out "$RUNS/$name" ${ARGS[$name]} \
    >> "$RUNS/$name.log" 2>&1
done
