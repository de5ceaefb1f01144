"""Choose the fusion's stance weight: sweep it on Bandai validation clips and the other rigs.

The network runs once per clip; every setting re-fuses its trajectory.  Prints, per setting,
the mean cumulative error at 5 m, end drift (% of path) and idle excursion on the validation
clips, and the end drift on the other-rig clips that travel at least 1 m (issue 8's bar),
next to foot locking's.

    python scripts/fusion_sweep.py DATA/dataset cache/bandai/manifest.json ../shared/data/other-rigs \\
        --model runs/unet16-rig-contacts/best.pt --clips-max 80
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from stride.evaluation import metrics as M
from stride.evaluation.report import STATIONARY
from stride.nn.dataset import labels_from_name
from stride.features import load_clip
from stride.feet.footlock import foot_locking_v1
from stride.prediction.fusion import foot_support, fuse
from stride.prediction.core import Runner, Trajectory, predict_clip

SWEEP_BASE = {"lock": "v1", "standing_lock": "lock", "lock_bias": 1.0, "still_point": "network", "guide_tolerance": 0.0,
              "switch": None, "stance_handover": None, "feet_handover": None, "still_standing": None,
              "feet_confidence": None, "direction_check": None}
"""The fusion's defaults when this sweep was made (issue 8), stated so that the table stays the one it
chose from: the v1 lock, no lock bias, the still point by the network's own velocity, and none of the
later steps (docs/results.md, "Leave one source out", chose those)."""
OFF = {"calibrate_s": 0, "still_point": None, "bridge_flights": False}
SETTINGS = [
    ("network alone", None, {}),
    ("standing lock only (previous default)", 0.0, OFF),
    ("+ stance blend w 0.9, learned contacts", 0.9, OFF),
    ("+ speed calibration ±1 s", 0.9, {**OFF, "calibrate_s": 1.0}),
    ("+ still point (network's velocity)", 0.9, {"calibrate_s": 1.0, "bridge_flights": False}),
    ("+ flights bridged = default", 0.9, {}),
    ("default, still point by calibrated velocity", 0.9, {"still_point": "calibrated"}),
    ("default, still point by calibrated, no bridge", 0.9, {"still_point": "calibrated", "bridge_flights": False}),
    ("default, w 0.5", 0.5, {}),
    ("default, calibration tolerance 5 %", 0.9, {"tolerance": 0.05}),
    ("default, pose-based contacts", 0.9, {"learned": False}),
]
"""(label, stance weight or None for the network alone, other fuse() arguments; the rest
:data:`SWEEP_BASE`, then fuse()'s defaults)."""


def score(traj: Trajectory, clip) -> dict:
    r = M.evaluate_clip(traj.joints, clip.joints, traj.com, clip.com, fps=clip.fps)
    pred = M.align_start(traj.com, clip.com)
    r["excursion"] = float(np.linalg.norm((pred - pred[:1])[:, [0, 2]], axis=1).max())
    return r


def lock_bias(files, runner) -> float:
    """Σ |reference root step| / Σ |foot-locking root step| over the confident stance frames of
    ``files`` (the speed the planted feet miss: mocap feet creep while planted)."""
    num = den = 0.0
    for f in files:
        clip = load_clip(f)
        support, step, _, _ = foot_support(predict_clip(clip, runner, step=8))
        ref = np.diff(clip.joints[:, 0, [0, 2]], axis=0, prepend=clip.joints[:1, 0, [0, 2]])
        m = support >= 0
        num += np.linalg.norm(ref[m], axis=1).sum()
        den += np.linalg.norm(step[m], axis=1).sum()
    return num / den


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("manifest")
    ap.add_argument("other_rigs")
    ap.add_argument("--model", default="unet")
    ap.add_argument("--split", default="val")
    ap.add_argument("--clips-max", type=int, default=80)
    ap.add_argument("--json", help="write the table here")
    ap.add_argument("--fit-bias", type=int, default=0, metavar="N",
                    help="only measure the lock's speed bias on N training clips, and stop")
    args = ap.parse_args()
    runner = Runner(args.model, threads=1)
    names = [c["name"] for c in json.loads(Path(args.manifest).read_text())["clips"] if c["split"] == args.split]
    names = names[::max(1, len(names) // args.clips_max)][:args.clips_max]
    where = {p.name: p for p in Path(args.data).rglob("*.bvh")}
    if args.fit_bias:
        train = [c["name"] for c in json.loads(Path(args.manifest).read_text())["clips"] if c["split"] == "train"]
        train = train[::max(1, len(train) // args.fit_bias)][:args.fit_bias]
        print(f"lock speed bias on {len(train)} training clips: {lock_bias([where[n] for n in train], runner):.4f}")
        return
    sets = {"bandai": [where[n] for n in names],
            "rigs": sorted(Path(args.other_rigs).glob("*.bvh"))}
    rows: dict[str, dict[str, list]] = {}
    for which, files in sets.items():
        for f in files:
            clip = load_clip(f)
            path = M.path_length(clip.com)[-1]
            if which == "rigs" and path < 100:
                continue
            base = predict_clip(clip, runner, step=8)
            lock = foot_locking_v1(clip.joints - clip.joints[:, :1], clip.fps, floor=clip.floor, start=clip.joints[0, 0])
            trajs = {"foot-locking": Trajectory(com=lock + clip.com_offset, pelvis=lock, uncertainty=base.uncertainty,
                                                fps=clip.fps, clip=clip)}
            for label, w, kw in SETTINGS:
                trajs[label] = base if w is None else fuse(base, stance_weight=w, **{**SWEEP_BASE, **kw})
            idle = labels_from_name(f.name)[0] in STATIONARY
            for label, t in trajs.items():
                r = score(t, clip)
                row = rows.setdefault(label, {"cum5": [], "drift": [], "drift_cm": [], "idle": [], "rig_drift": []})
                if which == "bandai":
                    row["cum5"].append(r.get("cum_err_5m", np.nan))
                    row["drift"].append(r["end_drift_pct"])
                    row["drift_cm"].append(r["end_drift_cm"])
                    if idle:
                        row["idle"].append(r["excursion"])
                else:
                    row["rig_drift"].append(r["end_drift_pct"])
    lock_rigs = np.array(rows["foot-locking"]["rig_drift"])
    print(f"{len(sets['bandai'])} {args.split} clips, {len(lock_rigs)} other-rig clips >= 1 m; model {args.model}")
    print(f"{'setting':40s} {'cum5 cm':>8s} {'drift %':>8s} {'drift cm':>8s} {'idle cm':>8s} | {'rigs drift %':>12s} "
          f"{'beats lock':>10s}  per clip")
    table = {}
    for label, r in rows.items():
        rig = np.array(r["rig_drift"])
        table[label] = {"cum_err_5m": float(np.nanmean(r["cum5"])), "end_drift_pct": float(np.mean(r["drift"])),
                        "end_drift_cm": float(np.mean(r["drift_cm"])),
                        "idle_cm": float(np.mean(r["idle"])) if r["idle"] else None,
                        "rigs_end_drift_pct": float(rig.mean()), "rigs_beating_lock": int((rig < lock_rigs).sum()),
                        "rigs_per_clip": [round(float(v), 1) for v in rig]}
        t = table[label]
        print(f"{label:40s} {t['cum_err_5m']:8.1f} {t['end_drift_pct']:8.2f} {t['end_drift_cm']:8.1f} {t['idle_cm'] or 0:8.1f} | "
              f"{t['rigs_end_drift_pct']:12.1f} {t['rigs_beating_lock']:>6d}/{len(rig)}  {t['rigs_per_clip']}")
    if args.json:
        Path(args.json).write_text(json.dumps({"model": str(args.model), "clips": len(sets["bandai"]),
                                               "rig_clips": int(len(lock_rigs)), "settings": table}, indent=1))


if __name__ == "__main__":
    main()
