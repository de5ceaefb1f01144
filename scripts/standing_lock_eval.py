"""The standing lock of the rig-relative lock (``foot-locking-v2``, the foot-locking baseline of
sessions 14–16), chosen by leave one source out (docs/results.md, "A standing lock for foot locking").

    python scripts/standing_lock_eval.py RUN.pkl... [--json OUT]

RUN.pkl: runs stored by ``scripts/fusion_replay.py build`` (their clips and lowest-joint metrics; the
network's output is not used). For each ``standing_speed`` of :func:`stride.feet.footlock.foot_locking_v2`
(``None``: no standing lock; ``math.inf``: no speed test, both feet down is enough) it prints per run
the mean end drift of foot locking over the clips >= 1 m (% of path), the mean end offset of the
shorter clips (cm) and how many of those end more than 0.5 cm further off than lowest-joint locking;
then, per held-out run, the speed the other runs choose (the lowest mean of their means >= 1 m) and
what it gives there.
"""
from __future__ import annotations

import argparse
import json
import math
import pickle
from pathlib import Path

import numpy as np

import loso_table as L
from stride.evaluation import metrics as M
from stride.feet.footlock import foot_locking_v2

SPEEDS = (None, 0.3, 0.5, 1.0, 1.5, 2.0, math.inf)


def end_offsets(clip, standing_speed) -> tuple[float, float]:
    """(cm, % of path) at the end of ``clip`` under the rig-relative lock with ``standing_speed``."""
    rel = clip.joints - clip.joints[:, :1]
    pelvis = foot_locking_v2(rel, clip.fps, clip.floor, clip.joints[0, 0], standing_speed=standing_speed)
    return M.end_drift(pelvis + clip.com_offset, clip.com)


def run_rows(run: dict) -> dict:
    """Per standing speed (its ``str``): [mean % over clips >= 1 m, mean cm of the shorter clips or None,
    shorter clips beyond lowest-joint + 0.5 cm]; under ``"lowest-joint"`` the same for it."""
    long_, short, lj_long, lj_short = {s: [] for s in SPEEDS}, {s: [] for s in SPEEDS}, [], []
    for r in run["clips"]:
        clip, is_long = r["traj"].clip, r["path_cm"] >= L.LONG_CM
        (lj_long if is_long else lj_short).append(r["lowest-joint"]["end_drift_pct" if is_long else "end_drift_cm"])
        for s in SPEEDS:
            cm, pct = end_offsets(clip, s)
            (long_ if is_long else short)[s].append(pct if is_long else cm)
    mean = lambda x: float(np.mean(x)) if x else None  # noqa: E731
    rows = {str(s): [mean(long_[s]), mean(short[s]), int(sum(a > b + 0.5 for a, b in zip(short[s], lj_short)))]
            for s in SPEEDS}
    rows["lowest-joint"] = [mean(lj_long), mean(lj_short), 0]
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    out = {}
    for p in args.runs:
        run = pickle.loads(p.read_bytes())
        out[run["source"]] = run_rows(run)
    fmt = lambda v: "–" if v is None else f"{v:.2f}"  # noqa: E731
    for source, rows in out.items():
        print(source, "; ".join(f"{k}: {fmt(a)} % · {fmt(b)} cm ({c} short beyond lj+0.5)" for k, (a, b, c) in rows.items()))
    chosen = {}
    for source in out:
        others = [o for o in out if o != source]
        score = {str(s): np.mean([out[o][str(s)][0] for o in others]) for s in SPEEDS}
        best = min(score, key=score.get)
        chosen[source] = best
        a, b, _ = out[source][best]
        print(f"held out {source}: the others choose {best}; there {fmt(a)} % · {fmt(b)} cm "
              f"(none: {fmt(out[source]['None'][0])} % · {fmt(out[source]['None'][1])} cm)")
    if args.json:
        args.json.write_text(json.dumps({"runs": out, "chosen": chosen}, indent=1))


if __name__ == "__main__":
    main()
