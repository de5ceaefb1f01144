"""Which rig differences move the prediction, and by how much (diagnosis).

    python scripts/rig_diagnosis.py CLIPS_DIR cache/bandai/manifest.json [--method unet] [--clips 12]

Each alteration rebuilds real Bandai test clips on a different rig — same motion, other bone
offsets — and reports how far the predicted end position moves from the unaltered rig's
prediction (% of the path; predictions scaled back by leg length as stride does) and the
change of the mean predicted CM height (cm).
"""
import argparse
import json
from pathlib import Path

import numpy as np

from stride.features import load_clip
from stride.io import read_bvh
from stride.prediction.core import Runner, predict_method
from stride.skeleton.rigs import move_joint, scale_bones


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("clips")
    ap.add_argument("manifest")
    ap.add_argument("--method", default="unet")
    ap.add_argument("--clips-max", type=int, default=12)
    ap.add_argument("--out", default="docs/results/rig_diagnosis.json")
    args = ap.parse_args()

    LEGS = ("LowerLeg", "Foot", "Toes")


    ALTERATIONS = {
        "uniform scale 0.8": lambda m: scale_bones(m, [""], 0.8),
        "uniform scale 1.25": lambda m: scale_bones(m, [""], 1.25),
        "root joint moved 8 cm": lambda m: move_joint(m, "Hips", np.array([0.0, 8.0, 3.0])),
        "shoulders 1.6x wider": lambda m: scale_bones(m, ["Shoulder_", "UpperArm_"], 1.6),
        "arms 1.2x longer": lambda m: scale_bones(m, ["LowerArm", "Hand"], 1.2),
        "arms 0.85x": lambda m: scale_bones(m, ["LowerArm", "Hand"], 0.85),
        "legs 1.15x longer": lambda m: scale_bones(m, LEGS, 1.15),
        "hips 1.4x wider": lambda m: scale_bones(m, ["UpperLeg_"], 1.4),
        "spine 1.2x, neck 0.7x": lambda m: scale_bones(scale_bones(m, ["Chest", "Neck"], 1.2), ["Head"], 0.7),
    }

    manifest = json.loads(Path(args.manifest).read_text())
    files = {p.name: p for p in Path(args.clips).rglob("*.bvh")}
    test = [c["name"] for c in manifest["clips"] if c["split"] == "test" and c["name"] in files
            and c["content"] in ("walk", "run", "walk-turn-left", "walk-turn-right", "walk-left", "walk-back")]
    names = sorted(np.random.default_rng(0).choice(test, min(args.clips_max, len(test)), replace=False))
    runner = None if args.method == "foot-locking" else Runner("unet" if args.method == "fusion" else args.method)
    rows = {k: [] for k in ALTERATIONS}
    for name in names:
        m = read_bvh(files[name])
        base = predict_method(load_clip(m), args.method, runner)
        path = np.linalg.norm(np.diff(base.reference_com[:, [0, 2]], axis=0), axis=1).sum()
        for label, alter in ALTERATIONS.items():
            alt = predict_method(load_clip(alter(m)), args.method, runner)
            s = alt.clip.leg / base.clip.leg  # compare at the original body size
            end = (alt.com[-1] - alt.com[0]) / s - (base.com[-1] - base.com[0])
            rows[label].append((100 * np.linalg.norm(end[[0, 2]]) / max(path, 1e-9),
                                float(np.mean(alt.com[:, 1] / s - base.com[:, 1]))))
    out = {"method": args.method, "clips": names, "alterations": {}}
    print(f"{len(names)} Bandai test clips, method {args.method}: change of the predicted end position (% of path)")
    for label, r in rows.items():
        r = np.array(r)
        out["alterations"][label] = {"end_shift_pct_mean": float(r[:, 0].mean()), "end_shift_pct_max": float(r[:, 0].max()),
                                     "height_change_cm": float(r[:, 1].mean())}
        print(f"  {label:24s} mean {r[:, 0].mean():6.2f} %  max {r[:, 0].max():6.2f} %  height {r[:, 1].mean():+6.2f} cm")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
