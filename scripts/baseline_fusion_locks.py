"""The fusion with each foot lock on the same network trajectory, for the "Baselines on every source"
table (docs/results.md): ``fusion`` (the default, ``lock="relative"``) and ``fusion-v1``
(``stride.prediction.fusion.fuse(..., lock="v1")``, the cm-threshold state machine, the default
before).  ``stride evaluate`` has no method for the second, so this runs the network once per clip
(window step 1, as ``stride evaluate``), fuses it both ways and writes ``metrics.json`` in the format
of ``stride evaluate`` (per-clip rows included) into REPORT:

    python scripts/baseline_fusion_locks.py INPUTS... --report REPORT [--manifest M --split test]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from stride.evaluation import metrics as M
from stride.evaluation.report import summarise_records
from stride.features import DEFAULT_FPS, load_clip
from stride.io import read_motion
from stride.nn.dataset import labels_from_name
from stride.prediction.core import (
    expand_inputs,
    method_model,
    predict_clip,
    shared_runner,
)
from stride.prediction.fusion import fuse

VARIANTS = {"fusion": {}, "fusion-v1": {"lock": "v1"}}


def evaluate(path, runner, step: int = 1) -> dict:
    motion = read_motion(path)
    clip = load_clip(motion, fps=DEFAULT_FPS)
    out = {"file": Path(path).name, "path": str(path), "content": labels_from_name(Path(path).name)[0],
           "path_cm": float(M.path_length(clip.com)[-1]), "frames": clip.n_frames, "methods": {}}
    traj = predict_clip(clip, runner, step=step)
    for label, kw in VARIANTS.items():
        t = fuse(traj, **kw)
        r = M.evaluate_clip(t.joints, clip.joints, t.com, clip.com, fps=clip.fps)
        pred = M.align_start(t.com, clip.com)
        r["max_excursion_cm"] = float(np.linalg.norm((pred - pred[:1])[:, [0, 2]], axis=1).max())
        out["methods"][label] = r
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--report", required=True)
    ap.add_argument("--manifest")
    ap.add_argument("--split", default="test")
    ap.add_argument("--step", type=int, default=1)
    args = ap.parse_args()
    files = expand_inputs(args.inputs)
    if args.manifest:
        keep = {c["name"] for c in json.loads(Path(args.manifest).read_text())["clips"] if c["split"] == args.split}
        files = [f for f in files if f.name in keep]
    runner = shared_runner(str(method_model("fusion", None)))
    records = []
    for i, f in enumerate(files):
        try:
            records.append(evaluate(f, runner, args.step))
        except Exception as e:  # noqa: BLE001 - reported like stride evaluate's failed clips
            records.append({"file": str(f), "error": f"{type(e).__name__}: {e}"})
        print(f"{i + 1}/{len(files)} {Path(f).name}", flush=True)
    summary = summarise_records(records, list(VARIANTS))
    summary["command"] = "python scripts/baseline_fusion_locks.py " + " ".join(
        args.inputs + ["--report", args.report] + (["--manifest", args.manifest, "--split", args.split]
                                                   if args.manifest else []))
    Path(args.report).mkdir(parents=True, exist_ok=True)
    (Path(args.report) / "metrics.json").write_text(json.dumps(summary, indent=1, default=float))


if __name__ == "__main__":
    main()
