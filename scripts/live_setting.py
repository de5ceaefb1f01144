"""A fusion setting live: the default and a changed setting streamed side by side (and offline).

    python scripts/live_setting.py MODEL INPUTS... --set KEY=VALUE [--delay D] [--manifest M --split test]

Every clip of INPUTS that travels at least 1 m (``loso_eval``'s selection and loading) is streamed
frame by frame through :class:`stride.prediction.streaming.StreamingPredictor` at delay D (default
:data:`~stride.prediction.streaming.DEFAULT_DELAY`, the default window stride) with the fusion's
defaults and with ``--set`` (its ``fusion_settings``; values as ``scripts/fusion_replay.py`` reads
them), and fused offline both ways from one network run (window step 1).  Prints the mean end drift
(% of path) of the four; e.g. the feet handover live on LAFAN1 with the network held out from it:
``python scripts/live_setting.py docs/results/loso-networks/bandai-cmu.onnx $M/lafan1-segments
--set feet_handover=none``.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from fusion_replay import live_com, parse_settings
from loso_eval import eval_clip, select_files
from loso_table import LONG_CM
from stride.evaluation import metrics as M
from stride.prediction.core import Runner, predict_clip
from stride.prediction.fusion import fuse
from stride.prediction.streaming import DEFAULT_DELAY, STREAM_DECIDED


def clip_row(runner, clip, delay: int, settings: dict) -> dict[str, float]:
    """End drift (% of path) of one clip: live and offline, with the defaults and with ``settings``."""
    traj = predict_clip(clip, runner, step=1)
    row = {}
    for label, kw in (("default", {}), ("setting", settings)):
        row[f"live {label}"] = M.end_drift(live_com(runner, clip, delay, kw), clip.com)[1]
        row[f"offline {label}"] = M.end_drift(fuse(traj, **kw).com, clip.com)[1]
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="checkpoint, .onnx or shipped name (with a contact head)")
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", required=True,
                    help="a setting of the live fusion (fuse()'s keyword arguments)")
    ap.add_argument("--delay", type=int, default=DEFAULT_DELAY)
    ap.add_argument("--manifest")
    ap.add_argument("--split", default="test")
    args = ap.parse_args(argv)
    try:
        settings = parse_settings(args.set, reserved=STREAM_DECIDED)  # the stream sets those itself
    except ValueError as e:
        ap.error(str(e))
    runner = Runner(args.model, threads=1)
    rows = []
    for f in select_files(args.inputs, args.manifest, args.split):
        clip, _, _ = eval_clip(f)
        if M.path_length(clip.com)[-1] >= LONG_CM:
            rows.append(clip_row(runner, clip, args.delay, settings))
    if not rows:
        print("no clip travels 1 m", file=sys.stderr)
        return 1
    label = ", ".join(f"{k}={v}" for k, v in settings.items())
    for k in rows[0]:
        print(f"{k.replace('setting', label)}: {np.mean([r[k] for r in rows]):.2f} % ({len(rows)} clips ≥ 1 m, "
              f"D = {args.delay})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
