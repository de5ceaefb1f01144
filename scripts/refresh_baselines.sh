#!/usr/bin/env bash
# Fine-tune the shipped CNN and u-net RWI on the current cache (their first training used a
# cache made by older feature code), each from its shipped weights, on one core.
set -euo pipefail
CACHE=${CACHE:-cache/bandai}
STRIDE=${STRIDE:-stride}
COMMON=(--cache "$CACHE" --windows-per-epoch 200000 --val-windows 10000 --epochs 100 --yaw-deg 5 --proportions 0.15
        --no-progress)
STRIDE_THREADS=1 $STRIDE train --arch cnn "${COMMON[@]}" --out runs/cnn-v2 --init src/stride/models/cnn.pt \
  --time-limit "${CNN_MINUTES:-9}" >> runs/cnn-v2.log 2>&1
STRIDE_THREADS=1 $STRIDE train --width 16 --subset RWI --rig 1 --contacts "${COMMON[@]}" --out runs/unet16-rwi-v2 \
  --init src/stride/models/unet-rwi.pt --time-limit "${RWI_MINUTES:-11}" >> runs/unet16-rwi-v2.log 2>&1
# then a cosine-annealed stage each (the learning rate settles the end of the run)
STRIDE_THREADS=1 $STRIDE train --arch cnn "${COMMON[@]}" --out runs/cnn-v3 --init runs/cnn-v2/best.pt \
  --time-limit 7 --anneal 7 >> runs/cnn-v3.log 2>&1
STRIDE_THREADS=1 $STRIDE train --width 16 --subset RWI --rig 1 --contacts "${COMMON[@]}" --out runs/unet16-rwi-v3 \
  --init runs/unet16-rwi-v2/best.pt --time-limit 7 --anneal 7 >> runs/unet16-rwi-v3.log 2>&1
# and the u-net RWI two more epochs at a low fixed rate (its annealed stage had time for two epochs)
STRIDE_THREADS=1 $STRIDE train --width 16 --subset RWI --rig 1 --contacts "${COMMON[@]}" \
  --epochs 2 --lr 0.00005 --out runs/unet16-rwi-flat --init runs/unet16-rwi-v3/best.pt >> runs/unet16-rwi-flat.log 2>&1
