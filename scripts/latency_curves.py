"""Accuracy against streaming delay D and offline window step, on the test split.

    python scripts/latency_curves.py CLIPS_DIR cache/bandai/manifest.json [--model unet] [--clips 60]

Streaming with delay D averages, for frame f, the windows that end by frame f + D (those a
live predictor has seen when it emits f); this script computes that from one pass of window
predictions per clip (checked against StreamingPredictor on the first clip) and reports the
cumulative error at 2 m (and 5 m where clips are long enough) and end drift per D and per step.
"""
import argparse
import json
from pathlib import Path

import numpy as np

from stride import metrics as M
from stride.features import frame_arrays, load_clip, targets_to_world, window_inputs
from stride.reconstruction import Runner, predict_clip
from stride.streaming import StreamingPredictor

ap = argparse.ArgumentParser()
ap.add_argument("clips")
ap.add_argument("manifest")
ap.add_argument("--model", default="unet")
ap.add_argument("--clips-max", type=int, default=60)
ap.add_argument("--out", default="docs/results/latency_curves.json")
args = ap.parse_args()

manifest = json.loads(Path(args.manifest).read_text())
test = sorted(c["name"] for c in manifest["clips"] if c["split"] == "test")
files = {p.name: p for p in Path(args.clips).rglob("*.bvh")}
names = [n for n in test if n in files]
rng = np.random.default_rng(0)
names = sorted(rng.choice(names, min(args.clips_max, len(names)), replace=False))
runner = Runner(args.model)
T = runner.window
DELAYS = (0, 4, 8, 16, 24, 32, 48, 63)
STEPS = (1, 2, 4, 8, 16, 32)


def integrate(clip, d_world, height):
    track = np.zeros((clip.n_frames, 3))
    d = d_world * clip.leg
    d[0] = 0
    track[:, [0, 2]] = clip.cm[0, [0, 2]] + np.cumsum(d, axis=0)
    track[:, 1] = height * clip.leg
    return track


rows = {("delay", D): [] for D in DELAYS} | {("step", s): [] for s in STEPS}
checked = False
for name in names:
    clip = load_clip(files[name])
    if clip.n_frames < 2 * T:
        continue
    a = frame_arrays(clip)
    n = clip.n_frames
    starts = np.arange(n - T + 1)
    y = np.concatenate([runner(window_inputs(a["pose"], a["heading"], starts[b:b + 512], T))[..., :3]
                        for b in range(0, len(starts), 512)]).astype(np.float64)
    world = targets_to_world(y, a["heading"][starts])
    for D in DELAYS:
        acc, cnt = np.zeros((n, 3)), np.zeros(n)
        for k in range(T):
            f = starts + k
            # windows a live predictor has seen when it emits f: those ending by f + D, or by
            # T - 1 for the first frames (emitted with the first window), all at the final flush
            ok = (starts + T - 1 <= np.maximum(f + D, T - 1)) | (f + D > n - 1)
            acc[f[ok]] += world[ok, k]
            cnt[f[ok]] += 1
        mean = acc / cnt[:, None]
        track = integrate(clip, mean[:, :2], mean[:, 2])
        if not checked and D == 16:
            sp = StreamingPredictor(runner, delay=D)
            est = [e for i in range(n) for e in sp.push(clip.joints[i], clip.lumbar[i])] + sp.flush()
            live = np.array([e.cm for e in est])
            assert np.abs(live - track).max() < 1e-4, np.abs(live - track).max()  # cm
            checked = True
        rows[("delay", D)].append(M.evaluate_clip(clip.joints - clip.joints[:, :1] + (track - clip.cm_offset)[:, None],
                                                  clip.joints, track, clip.cm))
    for st in STEPS:
        tr = predict_clip(clip, runner, step=st)
        rows[("step", st)].append(M.evaluate_clip(tr.joints, clip.joints, tr.cm, clip.cm))

out = {"model": args.model, "clips": len(rows[("delay", 0)]), "delay": {}, "step": {}}
print(f"{out['clips']} test clips (≥ {2 * T} frames), model {args.model}")
for (kind, v), r in rows.items():
    agg = M.aggregate_over_clips([{k: x for k, x in c.items() if k not in ("per_frame", "n_frames")} for c in r])
    t1 = M.table1([c["per_frame"] for c in r])
    out[kind][str(v)] = {"cum_err_2m": agg.get("cum_err_2m"), "cum_err_5m": agg.get("cum_err_5m"),
                         "end_drift_pct": agg.get("end_drift_pct"), "sigma_f": t1["sigma_f"], "sigma_v": t1["sigma_v"]}
    print(f"{kind:5s} {v:3d}: cum 2 m {agg.get('cum_err_2m'):6.2f} cm, 5 m {agg.get('cum_err_5m'):6.2f} cm, "
          f"drift {agg.get('end_drift_pct'):5.2f} %, σ_f {t1['sigma_f']:.3f}, σ_v {t1['sigma_v']:.2f}")
Path(args.out).parent.mkdir(parents=True, exist_ok=True)
Path(args.out).write_text(json.dumps(out, indent=1))
