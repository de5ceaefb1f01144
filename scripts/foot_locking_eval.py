"""The foot-locking baseline chosen by leave one source out (docs/results.md, "A stronger
foot-locking baseline"), on the stored runs of ``scripts/fusion_replay.py build``:

    python scripts/fusion_replay.py build ...   # the six runs of docs/results.md, "Where the remaining misses come from"
    python scripts/foot_locking_eval.py /tmp/rp/r_{b60,lafan1,cmu,xsens,other,bt}.pkl
    python scripts/foot_locking_eval.py RUNS... --update docs/results/loso/*/metrics.json ...

The candidates need no network: the rig-relative lock (``foot-locking-v2``, the baseline until
session 16), lowest-joint locking, and lowest-joint locking whose flights end
(:func:`stride.feet.footlock.foot_locking`) at the lock's own constants and on a grid of its landing
speed and longest flight.  Per source (clips ≥ 1 m: mean / median end drift, % of path; clips
< 1 m: mean end offset, cm) and, for each source, the candidate with the best mean of the other
sources' means (a run of the Bandai test split is reported, never used to choose).  Then the bar
of issue 13 that the baseline moves: the default's clips ≥ 1 m more than 1 point beyond the better
of the network alone and foot locking, with each baseline.

``--update METRICS.json...`` rewrites ``scripts/loso_eval.py``'s per-clip metrics of runs made before
session 17 (the same clips as the stored run of their source): their ``foot-locking`` becomes
``foot-locking-v2`` (checked against the rig-relative lock recomputed) and ``foot-locking`` is the
lock of today, so the tables of ``scripts/results_tables.py`` compare the default with it.
"""
from __future__ import annotations

import argparse
import itertools
import json
import pickle
from pathlib import Path

import numpy as np

from loso_eval import kept_metrics
from stride.evaluation import metrics as M
from stride.prediction.core import predict_method
from stride.feet import footlock as F
from stride.prediction.fusion import fuse
from stride.skeleton import PELVIS

LONG_CM, MARGIN_PT = 100.0, 1.0
IN_DISTRIBUTION = "bandai-test"
LANDING = (0.9, 1.2, 1.5)
FLIGHT = (0.1, 0.2, 0.3)
STRUCTURE = ("foot-locking-v2", "lowest-joint", "foot-locking")
"""The three locks, each at its own constants: the choice that is made."""
GRID = {f"foot-locking, landing {v:g}, flight {f:g} s": {"landing_speed": v, "max_flight_s": f}
        for v, f in itertools.product(LANDING, FLIGHT) if (v, f) != (F.LANDING_SPEED_LEG_S, F.MAX_FLIGHT_S)}
"""The lock's two constants varied around its own (1.2 leg lengths/s, 0.1 s): how much they matter."""


def locks(rel: np.ndarray, fps: float) -> dict[str, np.ndarray]:
    """``{candidate: pelvis (F, 3) cm}`` of one clip's pelvis-relative joints ``(F, 20, 3)``."""
    out = {"foot-locking-v2": F.foot_locking_v2(rel, fps), "lowest-joint": F.lowest_joint_locking(rel, fps),
           "foot-locking": F.foot_locking(rel, fps)}
    for name, kw in GRID.items():
        out[name] = F.foot_locking(rel, fps, **kw)
    return out


def clip_rows(run: dict) -> list[dict]:
    """Per clip of a stored run: its path, the end drift ``(cm, %)`` of every candidate, of the network
    alone and of the default fusion."""
    rows = []
    for r in run["clips"]:
        traj = r["traj"]
        clip = traj.clip
        drift = {}
        for name, pelvis in locks(clip.joints - clip.joints[:, :1], clip.fps).items():
            pelvis = pelvis - pelvis[0] + clip.joints[0, PELVIS]
            drift[name] = M.end_drift(pelvis + clip.com_offset, clip.com)
        drift["unet"] = M.end_drift(traj.com, clip.com)
        drift["default"] = M.end_drift(fuse(traj).com, clip.com)
        rows.append({"path_cm": r["path_cm"], "drift": drift})
    return rows


def summary(rows: list[dict], name: str) -> tuple[float, float, float]:
    """(mean %, median % over clips ≥ 1 m, mean cm over clips < 1 m) of one candidate."""
    pct = [r["drift"][name][1] for r in rows if r["path_cm"] >= LONG_CM]
    cm = [r["drift"][name][0] for r in rows if r["path_cm"] < LONG_CM]
    return (float(np.mean(pct)) if pct else np.nan, float(np.median(pct)) if pct else np.nan,
            float(np.mean(cm)) if cm else np.nan)


def beyond_parts(rows: list[dict], lock: str) -> int:
    """Clips ≥ 1 m where the default ends more than 1 point beyond the better of the network and ``lock``."""
    return sum(r["drift"]["default"][1] > min(r["drift"]["unet"][1], r["drift"][lock][1]) + MARGIN_PT
               for r in rows if r["path_cm"] >= LONG_CM)


def report(by_source: dict[str, list[dict]]) -> None:
    names = list(STRUCTURE) + list(GRID)
    chosen = [s for s in by_source if s != IN_DISTRIBUTION]
    stats = {s: {n: summary(rows, n) for n in names} for s, rows in by_source.items()}
    print("| candidate | " + " | ".join(by_source) + " | mean of the sources |")
    print("|---|" + "---|" * (len(by_source) + 1))
    for n in names:
        cells = [f"{stats[s][n][0]:.2f} / {stats[s][n][1]:.2f}" + ("" if np.isnan(stats[s][n][2])
                 else f" · {stats[s][n][2]:.1f} cm") for s in by_source]
        print(f"| {n} | " + " | ".join(cells) + f" | {np.mean([stats[s][n][0] for s in chosen]):.2f} |")
    for label, pool in (("the three locks", STRUCTURE), ("the locks and the grid", names)):
        print(f"\nLeave one source out, among {label}:")
        picks = []
        for s in chosen:
            best = min(pool, key=lambda n: np.mean([stats[o][n][0] for o in chosen if o != s]))
            picks.append(stats[s][best][0])
            print(f"  {s}: {best} -> {stats[s][best][0]:.2f} % (foot-locking-v2 {stats[s]['foot-locking-v2'][0]:.2f} %)")
        print(f"  mean of the held-out rows {np.mean(picks):.2f} % "
              f"(foot-locking-v2 {np.mean([stats[s]['foot-locking-v2'][0] for s in chosen]):.2f} %)")
    print("\nThe default's clips ≥ 1 m more than 1 point beyond the better of the network and the lock:")
    for lock in ("foot-locking-v2", "foot-locking"):
        counts = {s: beyond_parts(rows, lock) for s, rows in by_source.items()}
        print(f"  {lock}: " + ", ".join(f"{s} {c}" for s, c in counts.items())
              + f"; the sources {sum(counts[s] for s in chosen)}")


def update(path: Path, runs: dict[str, dict]) -> None:
    """Rewrite one ``metrics.json`` of ``scripts/loso_eval.py``: ``foot-locking-v2`` and ``foot-locking``
    of every clip that lacks ``foot-locking-v2``, from the stored run of its source (matched by file
    name); its stored ``foot-locking`` must be one of the two (a check that the run is of the same clip)."""
    d = json.loads(path.read_text())
    if d["source"] not in runs:
        raise SystemExit(f"{path}: no stored run of source {d['source']!r} among the runs given")
    clips = {r["file"]: r["traj"].clip for r in runs[d["source"]]["clips"]}
    n = 0
    for row in d["clips"]:
        methods = row.get("methods")
        if not methods or "foot-locking-v2" in methods:
            continue
        if row["file"] not in clips:
            raise SystemExit(f"{path}: {row['file']} is not in the stored run of {d['source']}")
        clip = clips[row["file"]]
        v2 = kept_metrics(predict_method(clip, "foot-locking-v2", step=1), clip)
        today = kept_metrics(predict_method(clip, "foot-locking", step=1), clip)
        stored = methods["foot-locking"]["end_drift_cm"]
        # a run made before session 17 stored the rig-relative lock as foot-locking, a later one today's
        if min(abs(v2["end_drift_cm"] - stored), abs(today["end_drift_cm"] - stored)) > 1e-3:
            raise SystemExit(f"{path}: {row['file']}: the stored foot-locking ({stored} cm) is neither the "
                             f"rig-relative lock ({v2['end_drift_cm']} cm) nor today's ({today['end_drift_cm']} cm): "
                             "a different clip or lock")
        methods["foot-locking-v2"], methods["foot-locking"] = v2, today
        n += 1
    path.write_text(json.dumps(d, default=float))  # as loso_eval.py writes it
    print(f"{path}: {n} clips updated")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="stored runs of scripts/fusion_replay.py build")
    ap.add_argument("--update", nargs="+", type=Path, metavar="METRICS.json",
                    help="rewrite these loso_eval.py metrics with today's foot-locking (and the earlier as foot-locking-v2)")
    args = ap.parse_args(argv)
    runs = {}
    for p in args.runs:
        run = pickle.loads(p.read_bytes())
        runs[run["source"]] = run
    if args.update:
        for path in args.update:
            update(path, runs)
        return 0
    report({s: clip_rows(run) for s, run in runs.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
