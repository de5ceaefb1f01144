"""Accuracy against streaming delay D and window stride k, and against the offline window step.

    python scripts/latency_curves.py CLIPS_DIR cache/bandai/manifest.json [--model unet] [--clips-max 60]

Each test clip is streamed through :class:`stride.prediction.streaming.StreamingPredictor` (the live
predictor itself, one push per frame) for every D and k, and predicted offline for every step;
prints and writes (``--out``) the cumulative error at 2 m and 5 m, end drift and σ_f per setting.
"""
import argparse
import json
from pathlib import Path

import numpy as np

from stride.evaluation import metrics as M
from stride.features import load_clip
from stride.nn.dataset import split_clips
from stride.prediction.core import Runner, predict_clip
from stride.prediction.streaming import StreamingPredictor

DELAYS = (0, 4, 8, 16, 24, 32, 48, 64)
STRIDES = (1, 4, 8, 16)
STEPS = (1, 2, 4, 8, 16, 32)


def stream_clip(runner, clip, delay: int, stride: int) -> np.ndarray:
    """``(frames, 3)`` CM estimates of the clip streamed frame by frame."""
    sp = StreamingPredictor(runner, delay=delay, stride=stride, start=clip.com[0])
    est = sp.push_all(clip.joints, clip.lumbar)
    return np.array([e.com for e in est])


def clip_metrics(clip, cm: np.ndarray) -> dict:
    joints = clip.joints - clip.joints[:, :1] + (cm - clip.com_offset)[:, None]
    return M.evaluate_clip(joints, clip.joints, cm, clip.com)


def summary(rows: list[dict]) -> dict:
    agg = M.aggregate_over_clips([{k: x for k, x in c.items() if k not in ("per_frame", "n_frames")} for c in rows])
    t1 = M.table1([c["per_frame"] for c in rows])
    return {"cum_err_2m": agg.get("cum_err_2m"), "cum_err_5m": agg.get("cum_err_5m"),
            "end_drift_pct": agg.get("end_drift_pct"), "sigma_f": t1["sigma_f"], "sigma_v": t1["sigma_v"]}


def test_clips(clips_dir: str, manifest_path: str, count: int) -> list[Path]:
    test = sorted(c["name"] for c in split_clips(manifest_path, "test"))
    files = {p.name: p for p in Path(clips_dir).rglob("*.bvh")}
    names = [n for n in test if n in files]
    names = sorted(np.random.default_rng(0).choice(names, min(count, len(names)), replace=False))
    return [files[n] for n in names]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("clips")
    ap.add_argument("manifest")
    ap.add_argument("--model", default="unet")
    ap.add_argument("--clips-max", type=int, default=60)
    ap.add_argument("--out", default="docs/results/latency_curves.json")
    args = ap.parse_args()
    runner = Runner(args.model, threads=1)
    T = runner.window
    settings = [(d, k) for k in STRIDES for d in DELAYS if k <= d + 1]
    rows = {s: [] for s in settings} | {("step", st): [] for st in STEPS}
    for path in test_clips(args.clips, args.manifest, args.clips_max):
        clip = load_clip(path)
        if clip.n_frames < 2 * T:
            continue
        for d, k in settings:
            rows[(d, k)].append(clip_metrics(clip, stream_clip(runner, clip, d, k)))
        for st in STEPS:
            tr = predict_clip(clip, runner, step=st)
            rows[("step", st)].append(clip_metrics(clip, tr.com))
    n = len(rows[settings[0]])
    out = {"model": args.model, "clips": n, "streaming": {}, "step": {}}
    print(f"{n} test clips (≥ {2 * T} frames), model {args.model}")
    for key, r in rows.items():
        s = summary(r)
        if key[0] == "step":
            out["step"][str(key[1])] = s
            label = f"offline step {key[1]:2d}"
        else:
            out["streaming"].setdefault(str(key[1]), {})[str(key[0])] = s
            label = f"stream D {key[0]:2d} k {key[1]:2d}"
        print(f"{label}: cum 2 m {s['cum_err_2m']:6.2f} cm, 5 m {s['cum_err_5m']:6.2f} cm, "
              f"drift {s['end_drift_pct']:5.2f} %, σ_f {s['sigma_f']:.3f}")
    out["delay"] = out["streaming"]["1"]  # a window every frame (the tables of earlier sessions)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
