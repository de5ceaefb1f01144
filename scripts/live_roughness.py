"""How rough the live fusion's height is, with and without its smoothing (docs/results.md, "The live
height is smoothed over 2 frames").

    python scripts/live_roughness.py RUN.pkl... [--clips 40] [--delay 16]

For the first ``--clips`` clips of each stored run (``scripts/fusion_replay.py build``), streams the
clip through the live fusion (:func:`fusion_replay.live_com`, the run's own network) with the emitted
height smoothed (``height_sigma``, default :data:`stride.prediction.streaming.EMIT_SIGMA`) and with
``height_sigma=0`` (each frame its own fused height, as before the smoothing), and prints per run:

* the roughness of the CM height: the mean |second difference| per frame, cm/frame², after the first
  window, for both and for the offline fusion of the same network run;
* the height's mean absolute error against the reference CM, cm, for both;
* whether the horizontal path is the same to the bit (the smoothing leaves the steps as fused).
"""
from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fusion_replay import live_com  # noqa: E402

from stride.prediction import streaming  # noqa: E402
from stride.prediction.core import Runner  # noqa: E402
from stride.prediction.fusion import fuse  # noqa: E402


def roughness(com: np.ndarray, skip: int) -> float:
    """Mean |second difference| of the height of ``com`` ``(F, 3)`` after the first ``skip`` frames."""
    return float(np.abs(np.diff(com[skip:, 1], 2)).mean())


def run_figures(run: dict, clips: int, delay: int) -> dict:
    """The figures of one stored run (see the module doc)."""
    runner = Runner(run["model"], threads=1)
    out = {"raw": [], "smooth": [], "offline": [], "mae_raw": [], "mae_smooth": [], "same_xz": True}
    for r in run["clips"][:clips]:
        clip = r["traj"].clip
        coms = {key: live_com(runner, clip, delay, {}, height_sigma=sigma)
                for key, sigma in (("smooth", streaming.EMIT_SIGMA), ("raw", 0.0))}
        for key, com in coms.items():
            out[key].append(roughness(com, runner.window))
            out[f"mae_{key}"].append(float(np.abs(com[:, 1] - clip.com[:, 1]).mean()))
        out["offline"].append(roughness(fuse(r["traj"]).com, runner.window))
        out["same_xz"] &= bool(np.array_equal(coms["smooth"][:, [0, 2]], coms["raw"][:, [0, 2]]))
    return {k: (float(np.mean(v)) if isinstance(v, list) else v) for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--clips", type=int, default=40, help="the first N clips of each run (default 40)")
    ap.add_argument("--delay", type=int, default=streaming.DEFAULT_DELAY)
    args = ap.parse_args(argv)
    print(f"| run | live height roughness, cm/frame²: σ = 0 → σ = {streaming.EMIT_SIGMA:g} (offline) "
          "| height MAE, cm | horizontal path the same |\n|---|---|---|---|")
    for path in args.runs:
        run = pickle.loads(path.read_bytes())
        f = run_figures(run, args.clips, args.delay)
        print(f"| {run['source']} | {f['raw']:.3f} → {f['smooth']:.3f} ({f['offline']:.3f}) "
              f"| {f['mae_raw']:.2f} → {f['mae_smooth']:.2f} | {'yes' if f['same_xz'] else 'NO'} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
