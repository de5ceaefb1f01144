"""Feet on IMU suits (issue 13, item 6; docs/results.md "Feet on suits"): does stride's output slide
the feet more than the suit's own root?

    python scripts/suit_feet.py CLIPS... [--model M] [--json OUT]     (default: the default network)

For each clip, at the file's own rate: the foot joints (ankles, toes) of the suit's own motion,
of stride's default method written into the file with its root alone (``--no-clean-feet``,
:func:`stride.prediction.core.apply_to_motion`) and of the same output with the feet planted
(:func:`stride.feet.cleanup.clean_feet`, ``stride predict``'s default since session 26),
scored by :func:`stride.evaluation.metrics.planted_sliding` (a joint within 3 cm of its lowest
height is planted; mean horizontal speed there, cm per 1/100 s), with the end drift (% of the
suit root's path) of each output against the suit's root.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from stride import skeleton as sk
from stride.evaluation import metrics as M
from stride.feet.cleanup import clean_feet
from stride.features import DEFAULT_FPS, load_clip
from stride.io import read_motion
from stride.nn.files import DEFAULT_MODEL
from stride.prediction.core import apply_to_motion, expand_inputs, predict_method, shared_runner

FEET = list(sk.FEET)


def score(motion, ref_com) -> dict:
    """Planted sliding of a motion's feet and the end drift of its CM against ``ref_com`` (100 Hz)."""
    clip = load_clip(motion, fps=None)
    com = load_clip(motion, fps=DEFAULT_FPS).com
    n = min(len(com), len(ref_com))
    cm, pct = M.end_drift(com[:n], ref_com[:n])
    return {"planted_sliding": M.planted_sliding(clip.joints[:, FEET], clip.fps),
            "end_drift_cm": cm, "end_drift_pct": pct}


def evaluate(path: Path, model: str) -> dict:
    motion = read_motion(path)
    clip = load_clip(motion, fps=DEFAULT_FPS)
    traj = predict_method(clip, "fusion", shared_runner(model), step=1)
    out = apply_to_motion(traj, motion)
    return {"file": path.name, "path_cm": float(M.path_length(clip.com)[-1]),
            "suit": score(motion, clip.com), "stride": score(out, clip.com),
            "stride --clean-feet": score(clean_feet(out), clip.com)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--model", default=DEFAULT_MODEL)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    rows = [evaluate(f, args.model) for f in expand_inputs(args.inputs)]
    print("| clip | suit's root | stride, root only (--no-clean-feet) | stride (default: feet planted) | end drift %: root only / default |")
    print("|---|---|---|---|---|")
    for r in rows:
        s = [r[k]["planted_sliding"] for k in ("suit", "stride", "stride --clean-feet")]
        print(f"| {r['file']} | {s[0]:.3f} | {s[1]:.3f} | {s[2]:.3f} | "
              f"{r['stride']['end_drift_pct']:.1f} / {r['stride --clean-feet']['end_drift_pct']:.1f} |")
    mean = {k: float(np.mean([r[k]["planted_sliding"] for r in rows])) for k in ("suit", "stride", "stride --clean-feet")}
    print(f"| mean | {mean['suit']:.3f} | {mean['stride']:.3f} ({mean['stride'] / mean['suit']:.2f}×) | "
          f"{mean['stride --clean-feet']:.3f} ({mean['stride --clean-feet'] / mean['suit']:.2f}×) | |")
    if args.json:
        Path(args.json).write_text(json.dumps({"clips": rows, "mean": mean, "model": args.model,
                                               "command": "python scripts/suit_feet.py " + " ".join(
                                                   sys.argv[1:] if argv is None else argv)}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
