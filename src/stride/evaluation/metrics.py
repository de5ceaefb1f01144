"""Evaluation metrics for global translation, exactly as fixed in ``reference/peers.md``.

Conventions: positions in **cm**, canonical frame (Y up, right-handed, ground plane X-Z),
trajectories of ONE clip as ``(F, 3)`` arrays (centre of mass or root), joints as
``(F, 20, 3)``.  Prediction and reference are aligned at the first frame inside every
metric: the prediction is shifted **horizontally** so that its frame-0 X-Z position equals
the reference's.  Heights are absolute (referenced to the floor), so they are not shifted:
a constant height bias is exactly what the vertical Table-1 error reports.  No rotation or
scale is fitted.

Metrics (numbers as in peers.md):

1. :func:`per_frame_errors` / :func:`table1` - per-frame displacement error (paper Table 1).
2. :func:`cumulative_error_vs_distance` - error vs travelled distance (TransPose protocol).
3. :func:`displacement_error_after` - 3D displacement error after t seconds (TIP protocol).
4. :func:`end_drift` - end-of-clip horizontal drift, cm and % of the reference path.
5. :func:`foot_sliding` - prediction's foot speed where the reference foot is planted.
6. :func:`jitter` - mean norm of the third derivative of the predicted root, m/s^3.

:func:`evaluate_clip` computes all of them for one clip and :func:`summarise` averages a
list of clips overall and per motion class (per-clip means for 2-6, frames pooled for 1).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from stride.geometry import to_heading_frame
from stride.skeleton import FEET, PELVIS

DISTANCES_M = (1, 2, 3, 4, 5, 6, 7)
SECONDS = (2, 5, 10)
_XZ = [0, 2]


def _traj(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"expected an (F, 3) trajectory in cm, got shape {a.shape}")
    return a


def align_start(pred, ref) -> np.ndarray:
    """Shift ``pred`` (F, 3) cm horizontally so that its frame 0 X-Z equals ``ref``'s; Y kept."""
    pred, ref = _traj(pred), _traj(ref)
    out = pred.copy()
    out[:, _XZ] += ref[0, _XZ] - pred[0, _XZ]
    return out


def heading(joints) -> np.ndarray:
    """Heading angle per frame, radians, (F,) from canonical joints (F, 20, 3): the same
    hip-line heading as the features (:func:`stride.features.heading_angles`; 0 when facing +Z,
    pi/2 when facing +X)."""
    from stride.features import heading_angles

    return heading_angles(np.asarray(joints, dtype=float))


def per_frame_errors(pred_com, ref_com, heading, fps=100) -> dict[str, np.ndarray]:
    """Per-frame displacement errors of one clip (metric 1, paper Table 1).

    pred_com, ref_com: (F, 3) cm at 100 Hz.  heading: (F,) heading angle theta, radians
    (see :func:`heading`); forward f = (sin theta, 0, cos theta), lateral l = (cos theta,
    0, -sin theta).  fps must be 100: the metric is defined in cm per 1/100 s, so the caller
    resamples (a ValueError otherwise).

    Returns ``forward``, ``lateral``: (F-1,) cm/frame, the predicted minus reference
    horizontal displacement d_t = p_t - p_{t-1} (t = 1..F-1) projected on frame t's f and l;
    ``vertical``: (F,) cm, the signed height error pred_y - ref_y.
    """
    if fps != 100:
        raise ValueError(f"per_frame_errors needs 100 Hz trajectories (got fps={fps}); resample first")
    pred, ref = align_start(pred_com, ref_com), _traj(ref_com)
    th = np.asarray(heading, dtype=float)[1:]
    dd = np.diff(pred, axis=0) - np.diff(ref, axis=0)
    forward, lateral = to_heading_frame(dd[:, 0], dd[:, 2], th)
    return {"forward": forward, "lateral": lateral, "vertical": pred[:, 1] - ref[:, 1]}


def table1(errors_list: Sequence[Mapping[str, np.ndarray]]) -> dict[str, float]:
    """Table-1 statistics, **per-frame pooled**: the frames of all clips are concatenated
    and then mean (mu) and standard deviation (sigma, ddof=0) are taken per component.

    errors_list: outputs of :func:`per_frame_errors`.  Returns mu_f, mu_l, mu_v (cm/frame,
    cm/frame, cm) and sigma_f, sigma_l, sigma_v; NaN when there are no frames.
    """
    out = {}
    for key, s in (("forward", "f"), ("lateral", "l"), ("vertical", "v")):
        x = np.concatenate([np.asarray(e[key], float).ravel() for e in errors_list] or [np.empty(0)])
        out[f"mu_{s}"] = float(x.mean()) if x.size else np.nan
        out[f"sigma_{s}"] = float(x.std()) if x.size else np.nan
    return out


def path_length(traj) -> np.ndarray:
    """Cumulative horizontal path length L(t), cm, (F,), with L(0) = 0."""
    step = np.linalg.norm(np.diff(_traj(traj)[:, _XZ], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(step)])


def cumulative_error_vs_distance(pred, ref, distances_m=DISTANCES_M) -> dict[float, float]:
    """Error vs travelled distance (metric 2, TransPose protocol), one clip.

    pred, ref: (F, 3) cm.  For each d (metres) and start frame s, e is the first frame with
    L(e) - L(s) >= 100 d (L: reference horizontal path length); the error is the horizontal
    ||(p^_e - p^_s) - (p_e - p_s)|| in cm, averaged over the start frames that have such an e.
    Returns {d: mean error cm}, NaN where the clip never travels d.
    """
    L = path_length(ref)
    pred, ref = align_start(pred, ref)[:, _XZ], _traj(ref)[:, _XZ]
    s = np.arange(len(L))
    out = {}
    for d in distances_m:
        e = np.searchsorted(L, L + 100.0 * d, side="left")
        ok = e < len(L)
        err = np.linalg.norm((pred[e[ok]] - pred[s[ok]]) - (ref[e[ok]] - ref[s[ok]]), axis=1)
        out[d] = float(err.mean()) if err.size else np.nan
    return out


def aggregate_over_clips(per_clip: Sequence[Mapping]) -> dict:
    """Mean over clips, key by key, of per-clip dicts {key: value}; clips whose value is NaN
    (e.g. never travelled d) contribute nothing; NaN if no clip contributes."""
    keys = list(dict.fromkeys(k for c in per_clip for k in c))
    out = {}
    for k in keys:
        v = np.array([c.get(k, np.nan) for c in per_clip], float)
        out[k] = float(np.nanmean(v)) if np.isfinite(v).any() else np.nan
    return out


def displacement_error_after(pred, ref, fps, seconds=SECONDS) -> dict[float, float]:
    """3D displacement error after t seconds (metric 3, TIP protocol), one clip.

    pred, ref: (F, 3) cm at ``fps``.  With n = round(t fps): mean over start frames
    s = 0..F-1-n of ||(p^_{s+n} - p^_s) - (p_{s+n} - p_s)|| in cm.  {t: cm}, NaN if n >= F.
    """
    pred, ref = _traj(pred), _traj(ref)
    out = {}
    for t in seconds:
        n = int(round(t * fps))
        if n >= len(ref) or n <= 0:
            out[t] = np.nan
            continue
        err = np.linalg.norm((pred[n:] - pred[:-n]) - (ref[n:] - ref[:-n]), axis=1)
        out[t] = float(err.mean())
    return out


def end_drift(pred, ref) -> tuple[float, float]:
    """End-of-clip horizontal drift (metric 4): (cm, percent of the reference horizontal path
    length) after alignment at frame 0; the percentage is NaN when the path length is 0."""
    p, r = align_start(pred, ref), _traj(ref)
    cm = float(np.linalg.norm(p[-1, _XZ] - r[-1, _XZ]))
    length = path_length(r)[-1]
    return cm, (100.0 * cm / length if length > 0 else np.nan)


def foot_sliding(pred_feet, ref_feet, fps=100, threshold_cm=1.0) -> float:
    """Foot sliding (metric 5): mean horizontal speed of the predicted foot joints, in cm per
    1/100 s, over the (frame, joint) pairs where the REFERENCE joint moves less than
    ``threshold_cm`` per 1/100 s horizontally.

    pred_feet, ref_feet: (F, K, 3) cm (ankles and toes) at ``fps`` (100 Hz normally; other
    rates are rescaled to per-1/100 s).  NaN when no pair is planted.
    """
    scale = fps / 100.0
    v_ref = np.linalg.norm(np.diff(np.asarray(ref_feet, float)[..., _XZ], axis=0), axis=-1) * scale
    v_pred = np.linalg.norm(np.diff(np.asarray(pred_feet, float)[..., _XZ], axis=0), axis=-1) * scale
    planted = v_ref < threshold_cm
    return float(v_pred[planted].mean()) if planted.any() else np.nan


def planted_sliding(feet, fps=100, within_cm=3.0) -> float:
    """Foot sliding of one motion on its own, without a reference: mean horizontal speed of the
    foot joints, cm per 1/100 s, over the (frame step, joint) pairs where the joint is planted,
    i.e. within ``within_cm`` of its lowest height in the clip at both ends of the step.

    Scores a suit's own root and a prediction alike (issue 13: on IMU-suit clips stride's output
    should slide the feet no more than the suit's root does).  feet: (F, K, 3) cm, Y up, at
    ``fps``.  NaN when no joint is ever planted.
    """
    feet = np.asarray(feet, float)
    low = feet[..., 1].min(axis=0)
    planted = feet[..., 1] <= low + within_cm
    planted = planted[1:] & planted[:-1]
    v = np.linalg.norm(np.diff(feet[..., _XZ], axis=0), axis=-1) * (fps / 100.0)
    return float(v[planted].mean()) if planted.any() else np.nan


def jitter(pred_root, fps) -> float:
    """Jitter (metric 6): mean norm of the third finite difference of the predicted root
    (F, 3) cm times fps^3, in m/s^3 (cm -> m).  NaN for fewer than 4 frames."""
    root = _traj(pred_root)
    if len(root) < 4:
        return np.nan
    return float(np.linalg.norm(np.diff(root, n=3, axis=0), axis=1).mean() * fps**3 / 100.0)


def evaluate_clip(pred_joints, ref_joints, pred_com=None, ref_com=None, fps=100) -> dict:
    """All metrics for one clip.

    pred_joints, ref_joints: canonical joints (F, 20, 3) cm, global.  pred_com, ref_com: CM
    trajectories (F, 3) cm used for metrics 1-4 (default: the pelvis, joint 0).  Metric 1
    needs fps = 100 (it is skipped, ``per_frame`` = None, otherwise); heading comes from the
    reference joints.  Foot sliding uses the FEET joints, jitter the predicted pelvis.

    Returns a flat dict: ``per_frame`` (dict of arrays, see :func:`per_frame_errors`),
    ``cum_err_{d}m`` (cm, d = 1..7), ``disp_err_{t}s`` (cm, t = 2, 5, 10), ``end_drift_cm``,
    ``end_drift_pct``, ``foot_sliding`` (cm per 1/100 s), ``jitter`` (m/s^3), ``n_frames``.
    """
    pj, rj = np.asarray(pred_joints, float), np.asarray(ref_joints, float)
    pc = pj[:, PELVIS] if pred_com is None else _traj(pred_com)
    rc = rj[:, PELVIS] if ref_com is None else _traj(ref_com)
    out: dict = {"n_frames": len(rc)}
    out["per_frame"] = per_frame_errors(pc, rc, heading(rj), fps) if fps == 100 else None
    out.update({f"cum_err_{d}m": v for d, v in cumulative_error_vs_distance(pc, rc).items()})
    out.update({f"disp_err_{t}s": v for t, v in displacement_error_after(pc, rc, fps).items()})
    out["end_drift_cm"], out["end_drift_pct"] = end_drift(pc, rc)
    out["foot_sliding"] = foot_sliding(pj[:, list(FEET)], rj[:, list(FEET)], fps)
    out["jitter"] = jitter(pj[:, PELVIS], fps)
    return out


def _summary(clips: Sequence[Mapping]) -> dict:
    scalars = [{k: v for k, v in c.items() if k not in ("per_frame", "n_frames")} for c in clips]
    frames = [c["per_frame"] for c in clips if c.get("per_frame") is not None]
    return {
        "n_clips": len(clips),
        "n_frames": int(sum(c.get("n_frames", 0) for c in clips)),
        "clip_mean": aggregate_over_clips(scalars),
        "table1_pooled_frames": table1(frames),
    }


def summarise(clips: Sequence[Mapping], labels: Sequence[str] | None = None) -> dict:
    """Summarise :func:`evaluate_clip` outputs overall and per motion class.

    Each summary has ``clip_mean`` (metrics 2-6 averaged **per clip**: mean over the clips
    that have a finite value), ``table1_pooled_frames`` (metric 1, frames of all clips
    **pooled**, see :func:`table1`), ``n_clips`` and ``n_frames``.  labels: one content
    label per clip (e.g. "walk"); returns {"overall": summary, "by_class": {label: summary}}.
    """
    out = {"overall": _summary(clips), "by_class": {}}
    if labels is not None:
        if len(labels) != len(clips):
            raise ValueError("need one label per clip")
        for lab in dict.fromkeys(labels):
            out["by_class"][lab] = _summary([c for c, l in zip(clips, labels) if l == lab])
    return out
