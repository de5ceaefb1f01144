#!/usr/bin/env bash
# The models of issue 13 (docs/results.md, "Leave one source out"): one trained on every source of
# cache/all, and one per source trained without it.  Two runs at a time, one core each.
#   M=/tmp/more-rigs/more-rigs   # more-rigs.tar.xz unpacked; DATA: Bandai unpacked
#   stride prepare bandai=$DATA/dataset lafan1=$M/lafan1 lafan1=$M/lafan1-segments \
#     cmu-iclone=$M/cmu-iclone xsens=$M/xsens-locomotion -o cache/all
#   bash scripts/train_sources.sh          # runs/sources/{all,no-bandai,no-lafan1,no-cmu-iclone,no-xsens}
set -u
export STRIDE_THREADS=1
COMMON="--cache cache/all --width 16 --contacts --rig 1 --source-balance 0.5 --windows-per-epoch 200000 \
  --val-windows 10000 --epochs 1000 --no-progress"
FINE="--init src/stride/models/unet.pt --lr 0.0005 --time-limit ${FINE_MIN:-25} --anneal 10"
run() {  # NAME ARGS...
  local name=$1; shift
  mkdir -p runs/sources/$name
  nice -n 5 stride train $COMMON --out runs/sources/$name "$@" > runs/sources/$name/log.txt 2>&1
}
(  # slot A: the one trained from scratch (it must not start from Bandai-trained weights), then -xsens
  run no-bandai --holdout bandai --lr 0.001 --time-limit ${SCRATCH_MIN:-40} --anneal 15
  run no-xsens --holdout xsens $FINE
) &
(  # slot B
  run all $FINE --time-limit ${ALL_MIN:-30}
  run no-lafan1 --holdout lafan1 $FINE
  run no-cmu-iclone --holdout cmu-iclone $FINE
) &
wait
