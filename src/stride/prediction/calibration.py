"""One speed factor for one rig or suit: ``stride calibrate`` and ``--speed-scale``.

On a source stride has not seen, the default's path can be a few per cent short or long on every
clip alike: in the leave-one-source-out runs, Bandai held out and CMU-on-CC travel 3.5 % too little
(docs/results.md, "Calibrating the speed for one rig").  No cue in the pose alone tells that apart
per clip, but a few straight walks whose travel is known do, once per rig: clips with a real root
(an optical take, or a suit's own root on a straight walk), or the distance walked, measured in the
room.  :func:`fit_speed_scale` fits one factor s to them, and ``predict(..., speed_scale=s)``
(``stride predict`` and ``stride relay --speed-scale``) multiplies every horizontal root step by it
(:func:`scale_travel`); heights are kept.

All positions: canonical frame, cm, Y up; displacements are horizontal ``(X, Z)``.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

MIN_TRAVEL_CM = 100.0
"""A calibration clip must travel at least this far (cm, start to end): shorter ones say little."""
SCALE_RANGE = (0.5, 2.0)
"""Allowed speed scales; one outside says the units, the mapping or the distances are wrong."""
STRAIGHT = 0.85
"""A calibration walk is straight when its end is at least this share of its path from its start."""
_XZ = [0, 2]


def check_speed_scale(speed_scale: float) -> float:
    """``speed_scale`` as a float, or a ValueError that says what is allowed."""
    s = float(speed_scale)
    if not SCALE_RANGE[0] <= s <= SCALE_RANGE[1]:  # also refuses NaN
        raise ValueError(f"speed_scale must be between {SCALE_RANGE[0]} and {SCALE_RANGE[1]} (1 = as predicted), "
                         f"got {speed_scale!r}; a factor that far off says the units, the mapping or the distances "
                         "are wrong")
    return s


def scale_travel(traj, speed_scale: float):
    """A :class:`~stride.prediction.core.Trajectory` whose horizontal travel is ``speed_scale`` times
    ``traj``'s: pelvis and CM ``(frames, 3)`` scaled in X and Z about frame 0 (so every root step is
    scaled), heights kept; ``traj`` itself is left as it is."""
    s = check_speed_scale(speed_scale)
    if s == 1.0:
        return traj
    pelvis, com = traj.pelvis.copy(), traj.com.copy()
    origin = traj.pelvis[0, _XZ]
    pelvis[:, _XZ] = origin + s * (traj.pelvis[:, _XZ] - origin)
    com[:, _XZ] = pelvis[:, _XZ] + (traj.com[:, _XZ] - traj.pelvis[:, _XZ])
    return dataclasses.replace(traj, pelvis=pelvis, com=com, speed_scale=traj.speed_scale * s)


def displacement(track: np.ndarray) -> np.ndarray:
    """``(2,)`` horizontal (X, Z) displacement, cm, from the first to the last frame of ``(frames, 3)``."""
    track = np.asarray(track, dtype=np.float64)
    return track[-1, _XZ] - track[0, _XZ]


def fit_speed_scale(predicted: np.ndarray, true: np.ndarray) -> float:
    """The least-squares factor s with ``s · predicted ≈ true``, over all clips together.

    Args:
        predicted: ``(clips, 2)`` each clip's predicted horizontal displacement, cm.
        true: ``(clips, 2)`` its true displacement (cm), or ``(clips,)`` the true distances (cm) from
            start to end, when only those are known (then the predicted distances are fitted).
    """
    p, t = np.asarray(predicted, dtype=np.float64), np.asarray(true, dtype=np.float64)
    if t.ndim == 1:
        p = np.linalg.norm(p, axis=1)
        num, den = float(p @ t), float(p @ p)
    else:
        num, den = float((p * t).sum()), float((p * p).sum())
    if den <= 0.0:
        raise ValueError("the predicted paths do not travel: nothing to calibrate on")
    return num / den


@dataclasses.dataclass
class CalibrationClip:
    """One calibration clip: its predicted and true displacements ``(2,)`` (cm; ``true`` is the
    distance ``(,)`` alone when it was measured in the room), how straight the walk is (end over
    path, of the reference, else of the prediction) and the reference's path length (cm; ``None``
    with a measured distance)."""

    path: str
    predicted: np.ndarray
    true: np.ndarray
    straightness: float
    reference_path_cm: float | None


def calibration_clip(path, distance_m: float | None = None, **predict_kw) -> CalibrationClip:
    """Predict one clip (:func:`stride.prediction.core.predict` with ``predict_kw``) and pair it with
    its true travel: the file's own root, or ``distance_m`` (metres, start to end).  Both are taken
    over the longest stretch without a pose jump (:func:`stride.features.trim_jumps`: a T-pose before
    the take)."""
    from stride.evaluation.metrics import path_length
    from stride.features import trim_jumps
    from stride.prediction.core import predict

    traj = predict(path, **predict_kw)
    _, (first, end) = trim_jumps(traj.clip)
    com, reference = traj.com[first:end], traj.clip.com[first:end]
    pred = displacement(com)
    if distance_m is None:
        ref = displacement(reference)
        ref_path = float(path_length(reference)[-1])
        travel = float(np.linalg.norm(ref))
        straight = travel / max(ref_path, 1e-9)
    else:
        ref, ref_path = np.asarray(float(distance_m) * 100.0), None
        travel = float(ref)
        straight = float(np.linalg.norm(pred)) / max(float(path_length(com)[-1]), 1e-9)
    if travel < MIN_TRAVEL_CM:
        raise ValueError(f"{path}: its {'root' if distance_m is None else 'distance'} travels {travel:.0f} cm from "
                         f"start to end; a calibration walk must travel at least {MIN_TRAVEL_CM / 100:.0f} m"
                         + (" (a pose-only file has no root: pass --distance METRES, the distance walked)"
                            if distance_m is None else ""))
    return CalibrationClip(str(path), pred, ref, straight, ref_path)


def calibrate(clips: list[CalibrationClip]) -> dict:
    """The speed scale of ``clips`` and how well it carries over.

    Only straight walks are fitted on (:data:`STRAIGHT`; with a measured distance every clip is, as
    its walker says): on a curved path the end says little about the speed.  Returns a dict:
    ``used`` (per clip, whether it was fitted on), ``speed_scale`` (:func:`fit_speed_scale` over
    those), ``per_clip`` (each clip's own factor, ``None`` for the clips not used) and, with two used
    clips or more, ``left_out``: per used clip, the end error (cm; and % of the reference's path when
    it has one) as predicted and with the factor fitted on the *other* used clips, the honest
    estimate of what the calibration does to a clip it was not fitted on; and ``recommended``:
    ``speed_scale`` where that lowers the mean end error of the clips left out
    (:func:`left_out_means`), else 1 (the factor does not carry over from clip to clip: the speed is
    as good as they can tell); ``None`` with one used clip, which cannot tell.
    """
    if len({c.true.ndim for c in clips}) > 1:
        raise ValueError("some clips have a measured distance and some a root: give every clip a distance, or none")
    used = [c.true.ndim == 0 or c.straightness >= STRAIGHT for c in clips]
    fit = [c for c, u in zip(clips, used) if u]
    if not fit:
        raise ValueError(f"none of the {len(clips)} clip(s) is a straight walk (its end at least {STRAIGHT} of its "
                         "path from its start): calibrate on straight walks of 3 m or more")
    pred, true = np.stack([c.predicted for c in fit]), np.stack([c.true for c in fit])
    own = iter(fit_speed_scale(pred[i:i + 1], true[i:i + 1]) for i in range(len(fit)))
    out = {"used": used, "speed_scale": check_speed_scale(fit_speed_scale(pred, true)),
           "per_clip": [next(own) if u else None for u in used], "left_out": []}
    for i, c in enumerate(fit if len(fit) > 1 else []):
        rest = [j for j in range(len(fit)) if j != i]
        s = fit_speed_scale(pred[rest], true[rest])
        before, after = _end_error(c, 1.0), _end_error(c, s)
        row = {"path": c.path, "scale_from_others": s, "end_cm": before, "end_cm_scaled": after}
        if c.reference_path_cm:
            row.update(end_pct=100 * before / c.reference_path_cm, end_pct_scaled=100 * after / c.reference_path_cm)
        out["left_out"].append(row)
    if not out["left_out"]:
        return {**out, "recommended": None}
    before, after, _ = left_out_means(out["left_out"])
    return {**out, "recommended": out["speed_scale"] if after < before else 1.0}


def left_out_means(rows: list[dict]) -> tuple[float, float, str]:
    """``(before, after, unit)``: the mean end error of :func:`calibrate`'s ``left_out`` rows as predicted
    and scaled by the others' factor, in % of the path when every clip has a reference path, else in cm."""
    key, unit = ("end_pct", "% of the path") if all("end_pct" in r for r in rows) else ("end_cm", "cm")
    return float(np.mean([r[key] for r in rows])), float(np.mean([r[key + "_scaled"] for r in rows])), unit


def _end_error(c: CalibrationClip, s: float) -> float:
    """How far (cm) the predicted end, scaled by ``s``, is from the true one (or from the true distance)."""
    if c.true.ndim == 0:
        return abs(s * float(np.linalg.norm(c.predicted)) - float(c.true))
    return float(np.linalg.norm(s * c.predicted - c.true))


def describe(result: dict, clips: list[CalibrationClip], method: str, model: str | None) -> str:
    """The report ``stride calibrate`` prints."""
    lines = [f"{Path(c.path).name}: ends {np.linalg.norm(c.true) / 100:.2f} m from its start, the prediction "
             f"{np.linalg.norm(c.predicted) / 100:.2f} m"
             + (f" (factor {f:.3f})" if f is not None else
                f"; not a straight walk (end {c.straightness:.2f} of the path from the start): left out of the fit")
             + ("" if f is None or c.straightness >= STRAIGHT else
                f"; the prediction is not straight (end {c.straightness:.2f} of its path from its start)")
             for c, f in zip(clips, result["per_clip"])]
    s, factors = result["speed_scale"], [f for f in result["per_clip"] if f is not None]
    if max(factors) > 1.15 * min(factors):
        lines.append(f"warning: the clips' own factors disagree ({min(factors):.3f} to {max(factors):.3f}): check the "
                     "distances, and that every clip is the same rig and suit")
    where = f"--method {method}" + (f" --model {model}" if model else "")
    rows = result["left_out"]
    if not rows:
        lines.append(f"factor {s:.3f} from one walk, for {where}; give three or more walks: one cannot tell whether "
                     "the factor carries over to another")
        return "\n".join(lines)
    before, after, unit = left_out_means(rows)
    lines.append(f"each walk scaled by the factor of the others: mean end error {before:.2f} -> {after:.2f} {unit}")
    if result["recommended"] == 1.0:
        lines.append(f"factor {s:.3f} from {len(factors)} walks, for {where}, but it does not carry over from walk to "
                     "walk: stride's speed is as good as these walks can tell; keep --speed-scale 1")
    else:
        lines.append(f"speed scale {s:.3f} from {len(factors)} walks, for {where}: "
                     f"stride predict ... --speed-scale {s:.3f}")
    return "\n".join(lines)


def register_cli(sub) -> None:
    from stride import skeleton as sk

    p = sub.add_parser("calibrate", help="fit one speed factor for a rig or suit from walks of known travel")
    p.add_argument("inputs", nargs="+", help="straight walks (BVH, FBX or glTF) of 3 m or more (1 m at the least)")
    p.add_argument("--distance", type=float, nargs="+", metavar="METRES",
                   help="per input, the distance walked from start to end, measured in the room (default: "
                        "the files' own root, when they have a real one)")
    p.add_argument("--method", default="fusion", help="the method to calibrate (default: fusion, stride's default)")
    p.add_argument("--model", help="checkpoint or shipped model (default: the method's own)")
    p.add_argument("--mapping", help="joint mapping file (TOML/JSON) for unknown rigs")
    p.add_argument("--units", choices=list(sk.UNITS_CM), help="override the detected length unit")
    p.add_argument("--up", choices=["y", "z"], help="override the detected up axis")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    def run(args) -> int:
        import json

        from stride.prediction.core import expand_inputs

        files = expand_inputs(args.inputs)
        if args.distance is not None and len(args.distance) != len(files):
            raise ValueError(f"--distance: {len(args.distance)} distance(s) for {len(files)} input(s); "
                             "give one per input")
        distances = args.distance or [None] * len(files)
        clips = [calibration_clip(f, d, method=args.method, model=args.model, mapping=args.mapping,
                                  units=args.units, up=args.up) for f, d in zip(files, distances)]
        result = calibrate(clips)
        if args.json:
            print(json.dumps({**result, "method": args.method, "model": args.model}, default=float))
        else:
            print(describe(result, clips, args.method, args.model))
        return 0

    p.set_defaults(func=run)
