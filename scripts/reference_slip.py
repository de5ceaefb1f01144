"""How far a source's own reference lets its planted feet slip: how closely a method that keeps the
feet planted can follow that reference (issue 13; docs/results.md, "How far each reference lets its
feet slip").

    python scripts/reference_slip.py SOURCE INPUTS... [--manifest M --split test] [--json OUT]

For each clip that travels at least 1 m (``loso_eval``'s selection and loading), the foot lock of
the ``foot-locking`` baseline (:func:`stride.feet.footlock.lock_relative`, on the pose alone) picks
the supporting foot joint of every frame; the reference's own root then says how far that joint
moves in the world (|reference pelvis step − lock step|).  The slip is that distance summed over
the supported frames, in % of the clip's CM path.  Heels and toes roll, so it is never 0 (LAFAN1's
median is about 5 %); where the reference root itself slides (a suit's root, a retargeted rig) it
is several times that.  ``--json`` merges the source's per-clip slips into OUT
(``{source: {clip: %}}``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from loso_eval import eval_clip, select_files
from loso_table import LONG_CM
from stride.evaluation import metrics as M
from stride.feet.footlock import lock_relative


def slip_pct(clip) -> float:
    """The slip of one canonical clip's reference (% of its CM path)."""
    rel = clip.joints - clip.joints[:, :1]
    support, lock_step, _, _ = lock_relative(rel, clip.fps, leg=clip.leg)
    root = np.diff(clip.joints[:, 0, [0, 2]], axis=0, prepend=clip.joints[:1, 0, [0, 2]])
    slip = np.linalg.norm(root - lock_step, axis=1)[support >= 0]
    return float(100.0 * slip.sum() / M.path_length(clip.com)[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source")
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--manifest")
    ap.add_argument("--split", default="test")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    slips = {}
    for f in select_files(args.inputs, args.manifest, args.split):
        try:
            clip, _, _ = eval_clip(f)
        except Exception as e:  # noqa: BLE001 - listed, as loso_eval.py does
            print(f"{f}: {e}", file=sys.stderr)
            continue
        if M.path_length(clip.com)[-1] >= LONG_CM:
            slips[f.name] = round(slip_pct(clip), 3)
    if not slips:
        print(f"{args.source}: no clip travels 1 m", file=sys.stderr)
        return 1
    v = np.array(list(slips.values()))
    print(f"{args.source}: {len(v)} clips ≥ 1 m, reference slip median {np.median(v):.1f} %, mean {v.mean():.1f} % of the path")
    if args.json:
        out = json.loads(args.json.read_text()) if args.json.exists() else {}
        out[args.source] = slips
        args.json.write_text(json.dumps(out, indent=0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
