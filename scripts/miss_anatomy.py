"""Where the default's misses come from: the clips ≥ 1 m it ends more than 1 point (% of path) beyond
lowest-joint locking, on stored network runs (``scripts/fusion_replay.py build``).

    python scripts/miss_anatomy.py RUN.pkl... [--speed]

Per miss: the largest error along the path of the default and of lowest-joint locking (cm; a
larger one for lowest-joint means its nearer end is luck), and the second (100 frames) in which the
default's error grows most towards its end error: that growth as a share of the end error, the body's
turn in that second (degrees, from the pose's heading) and the error each of the default, lowest-joint
locking and the network alone adds in it (cm).  With ``--speed``, per run instead: the median over
its clips ≥ 1 m of each method's horizontal path length over the reference's (below 1: the method
travels too little).  docs/results.md, "Where the remaining misses come from".
"""
from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import loso_table as L  # noqa: E402
from loso_eval import kept_metrics  # noqa: E402
from stride.evaluation import metrics as M  # noqa: E402
from stride.prediction.core import predict_method  # noqa: E402
from stride.prediction.fusion import fuse  # noqa: E402


def worst_second(err: np.ndarray, frames: int) -> tuple[int, float]:
    """``(start, share)``: the window of ``frames`` frames in which the error ``(F, 2)`` cm grows most
    along the direction of the end error, and that growth over the end error's length."""
    end = err[-1]
    along = err @ (end / max(np.linalg.norm(end), 1e-9))
    frames = min(frames, len(err) - 1)
    growth = along[frames:] - along[:-frames]
    start = int(np.argmax(growth))
    return start, float(growth[start] / max(along[-1], 1e-9))


def anatomy(row: dict, fused) -> dict:
    """The figures of one stored clip (see the module doc); ``fused``: the default on it."""
    traj = row["traj"]
    clip = traj.clip
    ref = clip.com[:, [0, 2]]
    paths = {"default": fused.com[:, [0, 2]], "lowest-joint": predict_method(clip, "lowest-joint").com[:, [0, 2]],
             "network": traj.com[:, [0, 2]]}
    err = {k: p - ref for k, p in paths.items()}
    second = round(clip.fps)
    a, share = worst_second(err["default"], second)
    b = min(a + second, clip.n_frames - 1)
    heading = np.unwrap(clip.heading)
    return {"max_default": float(np.linalg.norm(err["default"], axis=1).max()),
            "max_lowest": float(np.linalg.norm(err["lowest-joint"], axis=1).max()),
            "second": (a, b), "share": share, "turn_deg": float(np.degrees(heading[b] - heading[a])),
            "added": {k: float(np.linalg.norm(e[b] - e[a])) for k, e in err.items()}}


def path_ratios(row: dict) -> dict[str, float]:
    """Each method's horizontal path length over the reference's on one stored clip."""
    traj = row["traj"]
    clip = traj.clip
    ref = max(float(M.path_length(clip.com)[-1]), 1e-9)
    paths = {"default": fuse(traj).com, "network": traj.com, "lowest-joint": predict_method(clip, "lowest-joint").com}
    return {k: float(M.path_length(p)[-1]) / ref for k, p in paths.items()}


def speed_table(paths: list[Path]) -> None:
    print("| source (clips ≥ 1 m) | default | network alone | lowest-joint |\n|---|---|---|---|")
    for path in paths:
        run = pickle.loads(path.read_bytes())
        ratios = [path_ratios(row) for row in run["clips"] if row["path_cm"] >= L.LONG_CM]
        cells = " | ".join(f"{np.median([r[k] for r in ratios]):.3f}" for k in ("default", "network", "lowest-joint"))
        print(f"| {run['source']} ({len(ratios)}) | {cells} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="RUN.pkl files of scripts/fusion_replay.py build")
    ap.add_argument("--speed", action="store_true", help="the median path length of each method over the reference's")
    args = ap.parse_args(argv)
    if args.speed:
        speed_table(args.runs)
        return 0
    misses = lucky = burst = 0
    print("| source | clip | default % | lowest-joint % | largest error, default / lowest-joint cm | "
          "worst second | share of the end error | turn ° | added there: default / lowest-joint / network cm |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path in args.runs:
        run = pickle.loads(path.read_bytes())
        for row in run["clips"]:
            if row["path_cm"] < L.LONG_CM:
                continue
            fused = fuse(row["traj"])
            own = kept_metrics(fused, row["traj"].clip)["end_drift_pct"]
            lowest = row["lowest-joint"]["end_drift_pct"]
            if own <= lowest + L.PCT_MARGIN:
                continue
            x = anatomy(row, fused)
            misses += 1
            lucky += x["max_lowest"] > x["max_default"]
            burst += x["share"] > 0.5
            added = " / ".join(f"{x['added'][k]:.1f}" for k in ("default", "lowest-joint", "network"))
            print(f"| {run['source']} | `{row['file']}` | {own:.2f} | {lowest:.2f} | {x['max_default']:.0f} / "
                  f"{x['max_lowest']:.0f} | {x['second'][0]}–{x['second'][1]} | {x['share']:.2f} | {x['turn_deg']:+.0f} | {added} |")
    print(f"\n{misses} misses; on {burst} more than half of the end error is added within one second; "
          f"on {lucky} lowest-joint's largest error along the path is the larger")
    return 0


if __name__ == "__main__":
    sys.exit(main())
