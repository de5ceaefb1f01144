#!/usr/bin/env bash
# The paper's ablations (issue 5) and the input subsets of issue 8 (no arms; legs and head
# only), each a u-net trained from scratch with the same budget:
# 400k training windows (4 epochs x 100k), width 16, mirror + yaw 5 deg + proportions 15 %,
# seed 0, one CPU core.  Only the named setting differs from `base`.  Resumable: rerunning
# continues unfinished runs and skips finished ones.  Then every model is evaluated on the
# Bandai test split (docs/results/ablations).
#
#   CACHE=cache/bandai DATA=/path/to/bandai/dataset bash scripts/ablations.sh
set -euo pipefail
CACHE=${CACHE:-cache/bandai}
DATA=${DATA:-data/dataset}
RUNS=${RUNS:-runs/ablations}
STRIDE=${STRIDE:-stride}
COMMON=(--cache "$CACHE" --width 16 --windows-per-epoch 100000 --val-windows 10000 --epochs 4
        --proportions 0.15 --yaw-deg 5 --no-progress)
declare -A ARGS=(
  [base]=""
  [root-target]="--target root"
  [vertical-displacement]="--vertical displacement"
  [kernel3]="--kernel 3"
  [window32]="--window 32"
  [window128]="--window 128"
  [rwi]="--subset RWI"
  [no-arms]="--drop-joints arms"
  [legs-head]="--drop-joints upper-body"
  [no-arms-rig]="--drop-joints arms --rig 1"
)
ORDER=(base root-target vertical-displacement kernel3 window32 window128 rwi no-arms legs-head no-arms-rig)
mkdir -p "$RUNS"
if [[ "${SKIP_TRAIN:-0}" != 1 ]]; then
  for name in "${ORDER[@]}"; do
    # shellcheck disable=SC2086
    STRIDE_THREADS=${STRIDE_THREADS:-1} $STRIDE train "${COMMON[@]}" --out "$RUNS/$name" ${ARGS[$name]} \
      >> "$RUNS/$name.log" 2>&1
  done
fi
methods=""
for name in "${ORDER[@]}"; do methods+="${methods:+,}$name=$RUNS/$name/best.pt"; done
$STRIDE evaluate "$DATA" --manifest "$CACHE/manifest.json" --split test --step 8 --methods "$methods" \
  --report docs/results/ablations --title "Ablations (equal budget: 400k training windows each)"
