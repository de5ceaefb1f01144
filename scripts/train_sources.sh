#!/usr/bin/env bash
# The models of issue 13 (docs/results.md, "Leave one source out"): one per source trained without it,
# and the shipped `unet-sources`, trained on every source; every one from scratch with the same recipe
# (a fine-tune from the Bandai-only model would keep Bandai's normalisation, whose height spread is
# a tenth of LAFAN1's, and the no-bandai model must not start from Bandai weights anyway).
# The Xsens take is validation only, in every run: its reference (the suit's own root) slides the
# planted feet, and a network trained with it generalises worse to every source it never saw
# (docs/results.md, "What makes a held-out network weak").  So the model held out from LAFAN1 is
# `bandai-cmu`, and the model held out from the Xsens take is `unet-sources` itself.  Every model has
# two stages (`stage2`), as the shipped one, trained with every training take (`--keep-raised`), and
# since session 22 a third (`stage3`) without the two LAFAN1 training takes that stand on something
# (`stride train` leaves them out by default; docs/results.md, "What makes a held-out network weak"),
# and since session 23 a fourth (`stage4`) for `no-bandai-no-xsens` and `no-xsens`: 25 more minutes,
# seed 4 (fresh windows).  Each later stage replaced the earlier only where the default on the sources
# its network never saw was at least as good (docs/results.md, "A fourth stage"): the fourth of
# `no-cmu-no-xsens` was not (CMU-on-CC 6.969 → 6.973 %), so its network stays at stage 3.
# `bandai-cmu`, whose training holds no LAFAN1 take, has no third stage (one with the fourth stage's
# recipe, tried in session 24, made LAFAN1 worse: 1.90 → 1.98 %; nor did a fifth of `no-bandai-no-xsens` help).
# Two runs at a time, one core each, each stopped by its time limit (the cosine anneal ends there); each
# stage runs in the slot of the stage it starts from.
#   M=/tmp/more-rigs/more-rigs   # more-rigs.tar.xz unpacked; DATA: Bandai unpacked
#   stride prepare bandai=$DATA/dataset lafan1=$M/lafan1 lafan1=$M/lafan1-segments \
#     cmu-iclone=$M/cmu-iclone xsens=$M/xsens-locomotion -o cache/all
#   bash scripts/train_sources.sh    # runs/sources/{no-bandai-no-xsens,bandai-cmu,no-cmu-no-xsens,no-xsens}{,-2}
#                                    # and {no-bandai-no-xsens,no-cmu-no-xsens,no-xsens}-3, {no-bandai-no-xsens,no-xsens}-4
# (The earlier set, trained with the Xsens take, `no-bandai`, `no-lafan1`, `no-cmu-iclone`, `all`, `all-2`,
# was made by this script's previous version, in git history.)
set -u
export STRIDE_THREADS=1
COMMON="--cache cache/all --width 16 --contacts --rig 1 --source-balance 0.5 --windows-per-epoch 200000 \
  --val-windows 10000 --epochs 1000 --no-progress --keep-raised"
run() {  # NAME MINUTES ANNEAL ARGS...
  local name=$1 minutes=$2 anneal=$3; shift 3
  mkdir -p runs/sources/$name
  nice -n 5 stride train $COMMON --time-limit $minutes --anneal $anneal --out runs/sources/$name "$@" \
    > runs/sources/$name/log.txt 2>&1
}
stage2() {  # NAME HOLDOUT: the second stage, as unet-sources had: 35 more minutes from the first
  # stage's weights and normalisation, a lower learning rate annealed to 5 % over the last 15
  run $1-2 35 15 --lr 0.0003 --holdout $2 --init runs/sources/$1/best.pt
}
stage3() {  # NAME HOLDOUT MINUTES ANNEAL: the third stage (session 22), from the second's last weights, at
  # its learning rate, without the training takes that stand on something
  run $1-3 $3 $4 --lr 0.0003 --holdout $2 --init runs/sources/$1-2/last.pt --no-keep-raised
}
stage4() {  # NAME HOLDOUT: the fourth stage (session 23), 25 minutes from the third's last weights, a new seed
  run $1-4 25 10 --lr 0.0003 --holdout $2 --init runs/sources/$1-3/last.pt --no-keep-raised --seed 4
}
(  # slot A
  run no-bandai-no-xsens 25 10 --lr 0.001 --holdout bandai,xsens
  run bandai-cmu 30 12 --lr 0.001 --holdout lafan1,xsens
  stage2 no-bandai-no-xsens bandai,xsens
  stage2 bandai-cmu lafan1,xsens
  stage3 no-bandai-no-xsens bandai,xsens 25 10
  stage4 no-bandai-no-xsens bandai,xsens
) &
(  # slot B
  run no-cmu-no-xsens 25 10 --lr 0.001 --holdout cmu-iclone,xsens
  run no-xsens 30 12 --lr 0.001 --holdout xsens
  stage2 no-xsens xsens                       # no-xsens-2 (shipped as unet-sources until session 22)
  stage2 no-cmu-no-xsens cmu-iclone,xsens
  stage3 no-cmu-no-xsens cmu-iclone,xsens 22 9
  stage3 no-xsens xsens 25 10                 # no-xsens-3
  stage4 no-xsens xsens                       # no-xsens-4, shipped as unet-sources
) &
wait
