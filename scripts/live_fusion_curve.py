"""The default method live: error against delay D of the streamed fusion next to the streamed
u-net, and the offline fusion, on Bandai test clips and on the other rigs.

    python scripts/live_fusion_curve.py CLIPS_DIR cache/bandai/manifest.json ../shared/data/other-rigs

Streams each clip through :class:`stride.prediction.streaming.StreamingPredictor` (default window
stride, capped at D + 1) with ``method="fusion"`` and ``"unet"``; writes ``--out`` (JSON).
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from latency_curves import clip_metrics, summary, test_clips  # noqa: E402

from stride.evaluation import metrics as M  # noqa: E402
from stride.features import load_clip  # noqa: E402
from stride.nn.files import DEFAULT_MODEL  # noqa: E402
from stride.prediction.core import Runner, predict_method  # noqa: E402
from stride.prediction.streaming import StreamingPredictor  # noqa: E402

DELAYS = (0, 4, 8, 16, 32, 64)


def stream(runner, clip, delay: int, method: str) -> np.ndarray:
    sp = StreamingPredictor(runner, delay=delay, method=method, start=clip.com[0])
    est = sp.push_all(clip.joints, clip.lumbar)
    return np.array([e.com for e in est])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("clips")
    ap.add_argument("manifest")
    ap.add_argument("other_rigs")
    ap.add_argument("--clips-max", type=int, default=60)
    ap.add_argument("--out", default="docs/results/live_fusion.json")
    ap.add_argument("--model", default=DEFAULT_MODEL, help=f"the network of both (default {DEFAULT_MODEL})")
    args = ap.parse_args()
    runner = Runner(args.model, threads=1)
    rows = {(m, d): [] for m in ("fusion", "unet") for d in DELAYS} | {("offline fusion", None): []}
    for path in test_clips(args.clips, args.manifest, args.clips_max):
        clip = load_clip(path)
        if clip.n_frames < 2 * runner.window:
            continue
        for m, d in rows:
            com = predict_method(clip, "fusion", runner, step=1).com if d is None else stream(runner, clip, d, m)
            rows[(m, d)].append(clip_metrics(clip, com))
    rigs = {(m, d): [] for m, d in rows}
    for path in sorted(Path(args.other_rigs).glob("*.bvh")):
        clip = load_clip(path)
        if M.path_length(clip.com)[-1] < 100.0:
            continue
        for m, d in rigs:
            com = predict_method(clip, "fusion", runner, step=1).com if d is None else stream(runner, clip, d, m)
            rigs[(m, d)].append(M.end_drift(com, clip.com)[1])
    out = {"model": args.model, "clips": len(rows[("fusion", 0)]), "rig_clips": len(rigs[("fusion", 0)]), "rows": []}
    for (m, d), r in rows.items():
        s = summary(r)
        row = {"method": m, "delay": d, "cum_err_2m": s["cum_err_2m"], "cum_err_5m": s["cum_err_5m"],
               "other_rigs_end_drift_pct": float(np.mean(rigs[(m, d)]))}
        out["rows"].append(row)
        print(f"{m:15s} D {str(d):>4s}: Bandai cum 5 m {row['cum_err_5m']:6.2f} cm; other rigs drift "
              f"{row['other_rigs_end_drift_pct']:5.2f} %")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
