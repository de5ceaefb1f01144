#!/usr/bin/env bash
# The models of issue 13 (docs/results.md, "Leave one source out"): one trained on every source of
# cache/all, and one per source trained without it; every one from scratch with the same recipe
# (a fine-tune from the Bandai-only model would keep Bandai's normalisation, whose height spread is
# a tenth of LAFAN1's, and the no-bandai model must not start from Bandai weights anyway).
# Two runs at a time, one core each, each stopped by its time limit (the cosine anneal ends there).
#   M=/tmp/more-rigs/more-rigs   # more-rigs.tar.xz unpacked; DATA: Bandai unpacked
#   stride prepare bandai=$DATA/dataset lafan1=$M/lafan1 lafan1=$M/lafan1-segments \
#     cmu-iclone=$M/cmu-iclone xsens=$M/xsens-locomotion -o cache/all
#   bash scripts/train_sources.sh          # runs/sources/{all,no-bandai,no-lafan1,no-cmu-iclone,no-xsens}
set -u
export STRIDE_THREADS=1
COMMON="--cache cache/all --width 16 --contacts --rig 1 --source-balance 0.5 --windows-per-epoch 200000 \
  --val-windows 10000 --epochs 1000 --lr 0.001 --no-progress"
run() {  # NAME MINUTES ARGS...
  local name=$1 minutes=$2; shift 2
  mkdir -p runs/sources/$name
  nice -n 5 stride train $COMMON --time-limit $minutes --anneal $(( minutes * 2 / 5 )) --out runs/sources/$name "$@" \
    > runs/sources/$name/log.txt 2>&1
}
(  # slot A
  [ -n "${WAIT_PID:-}" ] && while kill -0 "$WAIT_PID" 2>/dev/null; do sleep 10; done  # a no-bandai run already going
  [ -n "${WAIT_PID:-}" ] || run no-bandai ${LONG_MIN:-40} --holdout bandai
  run no-xsens ${SHORT_MIN:-30} --holdout xsens
  run no-cmu-iclone ${SHORT_MIN:-30} --holdout cmu-iclone
) &
(  # slot B
  run all ${LONG_MIN:-40}
  run no-lafan1 ${SHORT_MIN:-30} --holdout lafan1
) &
wait
# Stage 2 of the model trained on every source (the one shipped): 35 more minutes from its
# weights and normalisation, a lower learning rate annealed to 5 % (run after the others):
#   stride train $COMMON --init runs/sources/all/best.pt --lr 0.0003 --time-limit 35 --anneal 15 --out runs/sources/all-2
