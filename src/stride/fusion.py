"""Contact + velocity fusion in the manner of TransPose (Yi et al. 2021), with pose-based contacts.

The network's velocity is reliable when the body is in distribution and during flight; a
planted foot is reliable on every rig (stance is rig-independent by nature).  Fusion blends
the two per frame:

    d_t = w_t · d_lock,t + (1 − w_t) · d_net,t,

    w_t = 1 while standing (both feet down for ≥ 0.3 s), w_stance while one foot joint is
    locked, 0 in flight,

where ``d_lock`` is the root step that keeps the supporting foot joint still (the foot-locking
state machine of :mod:`stride.footlock`), ``d_net`` the u-net's ensemble displacement, and
``w_stance`` is at most 0.9 (TransPose clamps to [0.5, 0.9]; our default is 0, see
:data:`STANCE_WEIGHT`).  Heights come from the network with a
floor clamp: the lowest foot joint may not go below the floor.

Difference from TransPose: the contact confidence is not a learned per-foot probability but
the foot-locking support detection (height above the lowest foot, speed, cleaning), smoothed
over ``smooth_frames``; a learned contact head is future work (issue 5).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .contacts import _runs
from .footlock import CONTACT_HEIGHT_CM, HYSTERESIS_CM, LANDING_SPEED_CM_S, SPEED_THRESHOLD_CM_S, _lock

STANCE_WEIGHT = 0.0
"""Default w during single stance.  Measured on 40 Bandai test clips and the 10 other-rig clips
(docs/results.md): w = 0 / 0.3 / 0.5 / 0.9 gave cumulative error at 5 m 28.7 / 34.0 / 38.1 /
46.5 cm on Bandai and end drift 22.3 / 20.1 / 19.0 / 17.6 % on the other rigs: in distribution
the network beats the feet, so by default only standing is locked (``--stance-weight`` to trade)."""
SMOOTH_FRAMES = 5  # at 100 Hz
STANDING_FRAMES = 30  # both feet down this long (at 100 Hz): standing, the feet alone decide


def _long_runs(x: np.ndarray, min_len: int) -> np.ndarray:
    """``x`` (F,) bool with the True runs shorter than ``min_len`` removed (also at the ends)."""
    if len(x) == 0:
        return x
    _, lens, vals = _runs(x)
    return np.repeat(vals & (lens >= min_len), lens)


def fuse(traj, stance_weight: float = STANCE_WEIGHT, smooth_frames: int = SMOOTH_FRAMES,
         standing_frames: int = STANDING_FRAMES):
    """Blend a network :class:`~stride.reconstruction.Trajectory` with foot locking.

    Args:
        stance_weight: w while one foot joint is locked (clamped to [0, 0.9]).
        standing_frames: where both feet have been down at least this long (100 Hz frames),
            the body is standing and w = 1: a body standing still cannot creep.
    Returns a new Trajectory (pelvis and CM replaced; uncertainty kept).
    """
    w_stance = float(np.clip(stance_weight, 0.0, 0.9))
    clip = traj.clip
    rel = clip.joints - clip.joints[:, :1]
    support, lock_step, lowest, contacts = _lock(rel, clip.fps, None, CONTACT_HEIGHT_CM, HYSTERESIS_CM,
                                                 SPEED_THRESHOLD_CM_S, LANDING_SPEED_CM_S)
    standing = _long_runs(contacts.all(axis=1) & (support >= 0), max(1, round(standing_frames * clip.fps / 100)))
    w = np.where(standing, 1.0, np.where(support >= 0, w_stance, 0.0))
    k = max(1, round(smooth_frames * clip.fps / 100))
    if k > 1:
        w = np.convolve(np.pad(w, (k // 2, k - 1 - k // 2), mode="edge"), np.ones(k) / k, mode="valid")
    net_step = np.diff(traj.pelvis[:, [0, 2]], axis=0, prepend=traj.pelvis[:1, [0, 2]])
    step = w[:, None] * lock_step + (1.0 - w[:, None]) * net_step
    step[0] = 0.0
    pelvis = traj.pelvis.copy()
    pelvis[:, [0, 2]] = traj.pelvis[0, [0, 2]] + np.cumsum(step, axis=0)
    pelvis[:, 1] = np.maximum(traj.pelvis[:, 1], clip.floor - lowest)  # floor clamp
    return dataclasses.replace(traj, pelvis=pelvis, cm=pelvis + clip.cm_offset, method=f"{traj.method}+fusion")
