"""Experiment: does retargeting the pose onto the canonical proportions help?

For every other-rig clip, the end-of-clip drift (% of path) of the u-net alone and of the
speed-calibrated fusion, with the network fed the clip's own proportions and the retargeted
pose (bone directions kept, lengths of the Bandai rig: stride.features.retarget_pose).

    python scripts/retarget_experiment.py ../shared/data/other-rigs [--model unet]
"""
import argparse
import json
from pathlib import Path

import numpy as np

from stride.evaluation import metrics as M
from stride.features import load_clip
from stride.prediction.fusion import fuse
from stride.prediction.core import Runner, predict_clip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("clips")
    ap.add_argument("--model", default="unet")
    ap.add_argument("--out", default="docs/results/retarget_experiment.json")
    args = ap.parse_args()
    runner = Runner(args.model, threads=1)
    rows = []
    for f in sorted(Path(args.clips).glob("*.bvh")):
        clip = load_clip(f)
        row = {"clip": f.name, "path_m": float(M.path_length(clip.com)[-1] / 100)}
        for retarget in (False, True):
            traj = predict_clip(clip, runner, step=8, retarget=retarget)
            for label, t in (("unet", traj), ("fusion", fuse(traj))):
                r = M.evaluate_clip(t.joints, clip.joints, t.com, clip.com, fps=clip.fps)
                row[label + (" retargeted" if retarget else "")] = float(r["end_drift_pct"])
        rows.append(row)
    keys = ["unet", "unet retargeted", "fusion", "fusion retargeted"]
    print(f"{'clip':34s} {'path m':>6s} " + " ".join(f"{k:>17s}" for k in keys))
    for r in rows:
        print(f"{r['clip'][:34]:34s} {r['path_m']:6.2f} " + " ".join(f"{r[k]:17.1f}" for k in keys))
    long = [r for r in rows if r["path_m"] >= 1.0]
    means = {k: float(np.mean([r[k] for r in long])) for k in keys}
    print(f"{'mean over clips >= 1 m':34s} {'':6s} " + " ".join(f"{means[k]:17.1f}" for k in keys))
    Path(args.out).write_text(json.dumps({"model": args.model, "clips": rows, "mean_over_clips_1m": means}, indent=1))


if __name__ == "__main__":
    main()
