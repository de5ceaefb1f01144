"""Leave one source out (issue 13, docs/results.md "Leave one source out"): every clip of a source,
predicted by a model trained without that source, next to the pose-only baselines.

    python scripts/loso_eval.py SOURCE MODEL INPUTS... --out DIR [--manifest M --split test]

For each clip (window step 1, as ``stride evaluate``; a clip whose root jumps,
:func:`stride.features.trim_jumps`, from after the jump) the network runs once; the script writes
``DIR/SOURCE/{clip}.npz`` with the horizontal CM tracks (cm, 100 Hz, aligned at frame 0) of the
reference and of ``unet`` (the network alone), ``fusion`` (the default fuse), each of
:data:`VARIANTS`, ``foot-locking`` and ``lowest-joint``, the network's ensemble spread and learned
contact probabilities; and ``DIR/SOURCE/metrics.json`` with per-clip metrics of each method
(:func:`kept_metrics`: those of :func:`stride.evaluation.metrics.evaluate_clip` it keeps) and the
clip's path length.
``scripts/loso_table.py DIR`` makes the tables from them.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from loso_table import DEFAULT_FEET, NO_DIRECTION_CHECK, NO_FEET_CONFIDENCE, NO_FEET_HANDOVER
from stride.evaluation import metrics as M
from stride.features import DEFAULT_FPS, load_clip, trim_jumps
from stride.skeleton import FEET
from stride.prediction.core import Runner, expand_inputs, predict_clip, predict_method
from stride.prediction.fusion import FUSE_DEFAULTS, foot_support, fuse

METHODS = ("unet", "fusion", "foot-locking", "lowest-joint")
BASE = {"standing_lock": "lowest", "stance_weight": 0.9, "lock_bias": 1.0, "learned": True, "calibrate_s": 1.0,
        "switch": None, "stance_handover": None, "still_point": "network", "guide_tolerance": 0.0,
        "feet_handover": None, "still_standing": None, "feet_confidence": None, "direction_check": None,
        "limb_support": True}
"""Every variant states all of these (not the defaults of the day, which change).  ``limb_support``
is on in every variant, the earlier ones too: on the five sources' clips it moves only CMU-on-CC's
``001_14``, whose stored metrics were remade with it (``scripts/fusion_replay.py refresh``)."""


def _variant(**kw) -> dict:
    return {**BASE, **kw}


SWITCHES = {"off": None, "0.6-1": (0.6, 1.0), "0.8-1.2": (0.8, 1.2), "1-1.4": (1.0, 1.4)}
HANDOVERS = {"off": None, **{f"{a:g}-{a + w:g}": (a, round(a + w, 2))
                             for a in (0.2, 0.25, 0.3, 0.35, 0.4, 0.5) for w in (0.2, 0.3, 0.4)}}
GRID = {f"fusion, standing lowest, lock_bias 1.05, switch {s}, handover {h}": (s, h) for s in SWITCHES for h in HANDOVERS}
"""The grid of the switch and the stance handover: ``{variant: (switch, handover)}`` (keys of :data:`SWITCHES`
and :data:`HANDOVERS`)."""
GUIDE_TOLERANCES = (0.0, 0.02, 0.03, 0.05, 0.1, 0.2)
"""The tolerances of the still point's speed-calibrated guide measured (``still_point="calibrated"``)."""
CALIBRATED_SETTINGS = {"lock_bias": 1.05, "switch": (0.8, 1.2), "stance_handover": (0.25, 0.65),
                       "still_point": "calibrated", "guide_tolerance": 0.02}
"""The settings of ``loso_table.NO_FEET_HANDOVER``, the default chosen in session 7, on which the feet
handover is measured."""
FEET_R = ((0.1, 0.3), (0.15, 0.35), (0.2, 0.4))
FEET_K = ((-0.05, 0.0), (-0.03, 0.03), (0.0, 0.1))
"""The feet handover's ramps measured (``feet_handover=(r0, r1, k0, k1)``: R from r0 to r1, log k from k0 to k1)."""
STILL_STANDING = (10.0, 20.0, 40.0)
"""The network speeds (cm/s) under which a false flight on standing feet is standing, measured
(``still_standing``), with the feet handover chosen in session 9."""
FEET_VARIANTS = {f"{NO_FEET_HANDOVER}, feet handover {r0:g}-{r1:g} at log k {k0:g}-{k1:g}":
                 _variant(**CALIBRATED_SETTINGS, feet_handover=(r0, r1, k0, k1))
                 for r0, r1 in FEET_R for k0, k1 in FEET_K}
FEET_SETTINGS = {**CALIBRATED_SETTINGS, "feet_handover": (0.15, 0.35, -0.05, 0.0)}
"""The settings of ``loso_table.DEFAULT_FEET`` (session 9), on which the still standing is measured."""
STILL_STANDING_VARIANTS = {f"{DEFAULT_FEET}, still standing {v:g} cm/s": _variant(**FEET_SETTINGS, still_standing=v)
                           for v in STILL_STANDING}
STANDING_SETTINGS = {**FEET_SETTINGS, "still_standing": 40.0}
"""The settings of ``loso_table.NO_FEET_CONFIDENCE`` (session 9), on which the feet confidence is measured."""
CONFIDENCE_R = ((0.15, 0.35), (0.25, 0.45), (0.35, 0.55))
CONFIDENCE_K = ((-0.05, 0.0), (0.0, 0.1), (0.05, 0.15), (0.0, 0.2), (0.1, 0.2))
"""The feet confidence's ramps measured (``feet_confidence=(r0, r1, k0, k1)``, session 10)."""
FEET_CONFIDENCE_VARIANTS = {f"{NO_FEET_CONFIDENCE}, feet confidence {r0:g}-{r1:g} at log k {k0:g}-{k1:g}":
                            _variant(**STANDING_SETTINGS, feet_confidence=(r0, r1, k0, k1))
                            for r0, r1 in CONFIDENCE_R for k0, k1 in CONFIDENCE_K}
CONFIDENCE_SETTINGS = {**STANDING_SETTINGS, "feet_confidence": (0.25, 0.45, 0.0, 0.2)}
"""The settings of ``loso_table.NO_DIRECTION_CHECK`` (session 10), on which the direction check is measured."""
DIRECTION_WINDOWS = (0.25, 0.5, 0.75)
DIRECTION_ANGLES = ((20.0, 40.0), (30.0, 60.0))
DIRECTION_STRAIGHT = ((0.4, 0.7), (0.5, 0.8), (0.6, 0.9))
"""The direction check's settings measured (``direction_check=(window_s, deg0, deg1, straight0,
straight1)``, session 11)."""
DIRECTION_VARIANTS = {f"{NO_DIRECTION_CHECK}, direction check ±{w:g} s at {a0:g}-{a1:g} deg, straight {s0:g}-{s1:g}":
                      _variant(**CONFIDENCE_SETTINGS, direction_check=(w, a0, a1, s0, s1))
                      for w in DIRECTION_WINDOWS for a0, a1 in DIRECTION_ANGLES for s0, s1 in DIRECTION_STRAIGHT}
VARIANTS = {  # settings of the fusion measured across sources (fuse's keyword arguments)
    "fusion, before issue 13": _variant(standing_lock="lock"),
    "fusion, standing lowest": _variant(),
    **{f"fusion, standing lowest, lock_bias {b}": _variant(lock_bias=b) for b in (1.03, 1.05, 1.1)},
    **{f"fusion, standing lowest, lock_bias 1.05, switch {a:g}-{b:g}": _variant(lock_bias=1.05, switch=(a, b))
       for a, b in ((0.4, 0.8), (0.8, 1.2))},
    "fusion, standing lowest, stance 1": _variant(stance_weight=1.0),
    **{f"fusion, standing lowest, stance 1, lock_bias {b}": _variant(stance_weight=1.0, lock_bias=b)
       for b in (1.03, 1.05)},
    "fusion, standing lowest, stance 0.5": _variant(stance_weight=0.5),
    "fusion, standing lowest, no calibration": _variant(calibrate_s=0),
    **{f"fusion, standing lowest, pose contacts{n}": _variant(learned=False, **kw) for n, kw in (
        ("", {}), (", lock_bias 1.05", {"lock_bias": 1.05}), (", stance 1", {"stance_weight": 1.0}),
        (", stance 1, lock_bias 1.05", {"stance_weight": 1.0, "lock_bias": 1.05}))},
    **{name: _variant(lock_bias=1.05, switch=SWITCHES[s], stance_handover=HANDOVERS[h]) for name, (s, h) in GRID.items()},
    **{f"fusion, standing lowest, lock_bias 1.05, switch 0.8-1.2, handover 0.25-0.65, calibrated still point {t:g}":
       _variant(lock_bias=1.05, switch=(0.8, 1.2), stance_handover=(0.25, 0.65), still_point="calibrated",
                guide_tolerance=t) for t in GUIDE_TOLERANCES},
    **FEET_VARIANTS,
    **STILL_STANDING_VARIANTS,
    **FEET_CONFIDENCE_VARIANTS,
    **DIRECTION_VARIANTS,
}
"""The stance handover (``stance_handover``) is measured on a grid, with the switch off and at three
settings: ``scripts/handover_eval.py`` chooses both by leave one source out."""


def settings_key(kw: dict) -> tuple:
    """The fusion's full settings (``fuse``'s defaults completed by ``kw``), hashable: variants that
    name the same settings (the grid's "off" corners, the default) are fused once."""
    return tuple(sorted({**FUSE_DEFAULTS, **kw}.items()))


def tracks(clip, runner) -> dict:
    """``{method: Trajectory}`` of one canonical clip."""
    return method_tracks(predict_clip(clip, runner, step=1))


def method_tracks(traj, baselines=("foot-locking", "lowest-joint")) -> dict:
    """``{method: Trajectory}`` of one network trajectory (window step 1): the network alone, the
    default fusion and each of :data:`VARIANTS`, and the ``baselines`` on its clip."""
    pose_lock = foot_support(traj, learned=False)  # the same for every variant: computed once
    fused: dict[tuple, object] = {}
    out = {"unet": traj}
    for name, kw in {"fusion": {}, **VARIANTS}.items():
        key = settings_key(kw)
        if key not in fused:
            fused[key] = fuse(traj, pose_lock=pose_lock, **kw)
        out[name] = fused[key]
    for m in baselines:
        out[m] = predict_method(traj.clip, m, step=1)
    return out


def kept_metrics(traj, clip) -> dict[str, float]:
    """End drift (cm, % of path), cumulative error at 5 m (cm) and foot sliding of one prediction,
    computed as :func:`stride.evaluation.metrics.evaluate_clip` does, without the metrics not kept."""
    cm, pct = M.end_drift(traj.com, clip.com)
    feet = list(FEET)
    out = {"end_drift_cm": cm, "end_drift_pct": pct,
           "cum_err_5m": M.cumulative_error_vs_distance(traj.com, clip.com, (5,))[5],
           "foot_sliding": M.foot_sliding(traj.joints[:, feet], clip.joints[:, feet], clip.fps)}
    return {k: round(float(v), 4) for k, v in out.items()}


def eval_clip(path: Path):
    """``(clip, kept, n_frames)``: the canonical clip at 100 Hz as scored, from after a root jump
    (:func:`stride.features.trim_jumps`: the CMU clips' prepended T-pose), the frames kept and the
    file's frame count."""
    full = load_clip(path, fps=DEFAULT_FPS)
    clip, kept = trim_jumps(full)
    return clip, kept, full.n_frames


def select_files(inputs: list[str], manifest: str | None, split: str) -> list[Path]:
    """The motion files of ``inputs``; with ``manifest``, only its clips of ``split``."""
    files = expand_inputs(inputs)
    if manifest:
        keep = {c["name"] for c in json.loads(Path(manifest).read_text())["clips"] if c["split"] == split}
        files = [f for f in files if f.name in keep]
    return files


def evaluate(path: Path, runner, out_dir: Path) -> dict:
    clip, kept, n_frames = eval_clip(path)
    trajs = tracks(clip, runner)
    row = {"file": path.name, "path_cm": float(M.path_length(clip.com)[-1]), "frames": clip.n_frames,
           "methods": {}, **({"kept_frames": list(kept)} if kept != (0, n_frames) else {})}
    arrays = {"reference": clip.com.astype(np.float32)}
    for m, t in trajs.items():
        row["methods"][m] = kept_metrics(t, clip)
        arrays[m] = M.align_start(t.com, clip.com).astype(np.float32)
    arrays["uncertainty"] = trajs["unet"].uncertainty.astype(np.float32)
    if trajs["unet"].contact_prob is not None:
        arrays["contact_prob"] = trajs["unet"].contact_prob.astype(np.float32)
    np.savez_compressed(out_dir / f"{path.stem}.npz", **arrays)
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source")
    ap.add_argument("model", help="checkpoint (.pt with its .onnx beside it) or shipped name")
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--manifest")
    ap.add_argument("--split", default="test")
    args = ap.parse_args(argv)
    files = select_files(args.inputs, args.manifest, args.split)
    out_dir = Path(args.out) / args.source
    out_dir.mkdir(parents=True, exist_ok=True)
    runner = Runner(args.model, threads=1)
    rows = []
    for i, f in enumerate(files):
        try:
            rows.append(evaluate(f, runner, out_dir))
        except Exception as e:  # noqa: BLE001 - listed, never silently dropped
            rows.append({"file": f.name, "error": f"{type(e).__name__}: {e}"})
            print(f"{f}: {e}", file=sys.stderr)
    meta = {"source": args.source, "model": args.model, "clips": rows,
            "command": "python scripts/loso_eval.py " + " ".join(sys.argv[1:] if argv is None else argv)}
    (out_dir / "metrics.json").write_text(json.dumps(meta, default=float))
    print(f"{args.source}: {len(rows)} clips -> {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
