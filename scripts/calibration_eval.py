"""What ``stride calibrate`` does to the clips it was not fitted on, per source, on stored runs.

    python scripts/calibration_eval.py RUN.pkl... [--walks 1,3,5] [--draws 100] [--seed 0]

For each stored run of ``scripts/fusion_replay.py build`` (a source and the network held out from
it), the default fusion of every clip is computed once.  Then, ``--draws`` times, ``n`` calibration
walks are drawn from the source's straight clips (the reference travels at least 3 m, its end at
least :data:`stride.prediction.calibration.STRAIGHT` of its path from the start), and the factor
``stride calibrate`` would recommend from their displacements
(:func:`~stride.prediction.calibration.calibrate`: fitted on all, kept only where each walk scaled
by the others' factor ends nearer; with one walk, the factor as fitted) is applied
(:func:`~stride.prediction.calibration.scale_travel`) to the source's other clips.  Printed per
source and ``n``: the mean over draws of the mean end drift (% of path, clips >= 1 m,
``loso_table``'s rule), its 10th-90th percentiles over draws, the clips beyond lowest-joint + 1
point, how often a factor was recommended and the median factor; first, the same without
calibration.
"""
from __future__ import annotations

import argparse
import pickle
from pathlib import Path

import numpy as np

import loso_table as L
from stride.evaluation import metrics as M
from stride.prediction.calibration import STRAIGHT, CalibrationClip, calibrate, displacement, scale_travel
from stride.prediction.fusion import fuse

WALK_CM = 300.0
"""A calibration walk travels at least this far (cm, the reference's start to end)."""


def source_rows(run: dict) -> list[dict]:
    """Per clip of a stored run: the default's trajectory, the reference CM, the path (cm), lowest-joint's
    end drift (%) and whether the clip could serve as a calibration walk."""
    rows = []
    for r in run["clips"]:
        fused, ref = fuse(r["traj"]), r["traj"].clip.com
        travel = float(np.linalg.norm(displacement(ref)))
        rows.append({"fused": fused, "ref": ref, "path_cm": r["path_cm"], "lj_pct": r["lowest-joint"]["end_drift_pct"],
                     "walk": travel >= WALK_CM and travel >= STRAIGHT * r["path_cm"]})
    return rows


def drifts(rows: list[dict], s: float) -> np.ndarray:
    """End drift (% of path) of each clip's default scaled by ``s``."""
    return np.array([M.end_drift(scale_travel(r["fused"], s).com, r["ref"])[1] for r in rows])


def evaluate(rows: list[dict], n: int, draws: int, rng) -> dict | None:
    """Over ``draws`` draws of ``n`` walks: the mean end drift and the clips beyond lowest-joint + 1 of
    the other clips, with the factor ``stride calibrate`` recommends (:func:`calibrate`'s
    ``recommended``: 1 where the walks' leave-one-out says the factor does not carry over)."""
    walks = [i for i, r in enumerate(rows) if r["walk"]]
    if len(walks) <= n:
        return None
    means, beyond, scales = [], [], []
    for _ in range(draws):
        pick = set(rng.choice(walks, n, replace=False).tolist())
        clips = [CalibrationClip(str(i), displacement(rows[i]["fused"].com), displacement(rows[i]["ref"]), 1.0,
                                 rows[i]["path_cm"]) for i in sorted(pick)]
        got = calibrate(clips)
        s = got["speed_scale"] if got["recommended"] is None else got["recommended"]
        rest = [r for i, r in enumerate(rows) if i not in pick and r["path_cm"] >= L.LONG_CM]
        d = drifts(rest, s)
        means.append(d.mean())
        beyond.append(int(sum(x > r["lj_pct"] + 1.0 for x, r in zip(d, rest))))
        scales.append(s)
    return {"mean": float(np.mean(means)), "p10": float(np.percentile(means, 10)),
            "p90": float(np.percentile(means, 90)),
            "beyond": float(np.mean(beyond)), "applied": float(np.mean(np.array(scales) != 1.0)),
            "scale": float(np.median(scales)), "walks": len(walks)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--walks", default="1,3,5", help="calibration walks per draw, comma-separated")
    ap.add_argument("--draws", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    for path in args.runs:
        run = pickle.loads(path.read_bytes())
        rows = source_rows(run)
        long = [r for r in rows if r["path_cm"] >= L.LONG_CM]
        d = drifts(long, 1.0)
        beyond = sum(x > r["lj_pct"] + 1.0 for x, r in zip(d, long))
        cells = [f"{run['source']}: {len(long)} clips >= 1 m, {sum(r['walk'] for r in rows)} straight walks; "
                 f"the default {d.mean():.2f} % ({beyond} beyond lj+1)"]
        for n in map(int, args.walks.split(",")):
            e = evaluate(rows, n, args.draws, rng)
            cells.append(f"  {n} walk(s): " + ("too few straight walks" if e is None else
                         f"{e['mean']:.2f} % [{e['p10']:.2f}, {e['p90']:.2f}] ({e['beyond']:.1f} beyond lj+1), "
                         f"a factor recommended in {e['applied']:.0%} of the draws, median {e['scale']:.3f}"))
        print("\n".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
