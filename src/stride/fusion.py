"""Contact + velocity fusion in the manner of TransPose (Yi et al. 2021).

The network's velocity is reliable when the body is in distribution and during flight; a
planted foot is reliable on every rig (stance is rig-independent by nature).  Fusion blends
the two per frame:

    d_t = w_t · d_lock,t + (1 − w_t) · d_net,t,

    w_t = 1 while standing (both feet down for ≥ 0.3 s),
          w_stance · c_t while one foot joint is locked,
          0 in flight,

where ``d_lock`` is the root step that keeps the supporting foot joint still (the foot-locking
state machine of :mod:`stride.footlock`), ``d_net`` the network's ensemble displacement and
``c_t`` the confidence of the supporting foot's contact.  Heights come from the network with a
floor clamp: the lowest foot joint may not go below the floor.

Contacts come from the network's **learned per-foot contact probability** when it has a
contact head (``stride train --contacts``: trained on the reference contacts of the same
split, :attr:`stride.dataset.Cache.contacts`): a foot is down where p > 0.5 (cleaned like every
contact label) and c_t = clip((p − 0.5) / 0.4, 0, 1), so w reaches ``w_stance`` at p ≥ 0.9 as in
TransPose.  A network without one falls back to the pose-based support detection of foot
locking (height above the lowest foot, speed) with c_t = 1.  ``w`` is smoothed over
``smooth_frames``.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .contacts import _runs, clean_contacts
from .footlock import CONTACT_HEIGHT_CM, HYSTERESIS_CM, LANDING_SPEED_CM_S, SPEED_THRESHOLD_CM_S, _lock
from .skeleton import LEFT_ANKLE, LEFT_TOE

STANCE_WEIGHT = 0.0
"""Default w during single stance.  Measured on 40 Bandai test clips and the 10 other-rig clips
(docs/results.md): w = 0 / 0.3 / 0.5 / 0.9 gave cumulative error at 5 m 28.7 / 34.0 / 38.1 /
46.5 cm on Bandai and end drift 22.3 / 20.1 / 19.0 / 17.6 % on the other rigs: in distribution
the network beats the feet, so by default only standing is locked (``--stance-weight`` to trade)."""
SMOOTH_FRAMES = 5  # at 100 Hz
STANDING_FRAMES = 30  # both feet down this long (at 100 Hz): standing, the feet alone decide
CONFIDENT = (0.5, 0.9)  # contact probability giving confidence 0 and 1


def _long_runs(x: np.ndarray, min_len: int) -> np.ndarray:
    """``x`` (F,) bool with the True runs shorter than ``min_len`` removed (also at the ends)."""
    if len(x) == 0:
        return x
    _, lens, vals = _runs(x)
    return np.repeat(vals & (lens >= min_len), lens)


def fuse(traj, stance_weight: float = STANCE_WEIGHT, smooth_frames: int = SMOOTH_FRAMES,
         standing_frames: int = STANDING_FRAMES, learned: bool = True):
    """Blend a network :class:`~stride.reconstruction.Trajectory` with foot locking.

    Args:
        stance_weight: w while one foot joint is locked (clamped to [0, 0.9]).
        standing_frames: where both feet have been down at least this long (100 Hz frames),
            the body is standing and w = 1: a body standing still cannot creep.
        learned: use the trajectory's learned contact probabilities when it has them
            (``traj.contact_prob``); ``False`` forces the pose-based contacts.
    Returns a new Trajectory (pelvis and CM replaced; uncertainty and contacts kept).
    """
    w_stance = float(np.clip(stance_weight, 0.0, 0.9))
    clip = traj.clip
    rel = clip.joints - clip.joints[:, :1]
    prob = traj.contact_prob if learned else None
    contacts = None if prob is None else clean_contacts(prob > 0.5, fps=clip.fps)
    support, lock_step, lowest, contacts = _lock(rel, clip.fps, None, CONTACT_HEIGHT_CM, HYSTERESIS_CM,
                                                 SPEED_THRESHOLD_CM_S, LANDING_SPEED_CM_S, contacts=contacts)
    standing = _long_runs(contacts.all(axis=1) & (support >= 0), max(1, round(standing_frames * clip.fps / 100)))
    if prob is None:
        confidence = np.ones(clip.n_frames)
    else:
        foot = np.where(np.isin(support, (LEFT_ANKLE, LEFT_TOE)), 0, 1)
        p = prob[np.arange(clip.n_frames), foot]
        confidence = np.clip((p - CONFIDENT[0]) / (CONFIDENT[1] - CONFIDENT[0]), 0.0, 1.0)
    w = np.where(standing, 1.0, np.where(support >= 0, w_stance * confidence, 0.0))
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
