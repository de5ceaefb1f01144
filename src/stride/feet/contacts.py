"""Foot-ground contact labels after Lee et al. (2002), cleaned as in Schreiner et al. (2021).

A foot joint (ankle or toe) is in contact when it is close to its resting height above the
floor AND slow.  Labels are then cleaned: gaps shorter than 15 frames between two contacts
are filled, and contacts shorter than 5 frames are removed (counts at 100 Hz, scaled by
fps/100 otherwise).

Default thresholds, chosen on Bandai-Namco dataset 2 clips (walk, run, wave; resampled from
30 fps to 100 Hz).  There the ankle joint rests 11.7 cm and the toe (ball of the foot) joint
4.3 cm above the floor.  During stance both stay within 0.7 cm of that resting height and
move at under 10 cm/s; at lift-off and touch-down they pass 4 cm and 30-100 cm/s within a
few frames, and the swing foot moves at 100-400 cm/s (walk) or 300-850 cm/s (run):

* height: joint height minus its resting height below ``height_threshold_cm = 4`` cm
  (3, 4 and 5 cm gave identical labels, so speed is what decides);
* speed: 3D speed (central differences) below ``speed_threshold_cm_s = 50`` cm/s.  This is
  the lowest value for which walking clips keep a foot on the ground in (almost, >= 99 %)
  every frame, as walking must (20 and 30 cm/s left 5-10 % of walking frames with no
  contact), while
  running keeps its flight phases (about 17 % contact per foot, 6-12 frame stances).

Resting heights depend on the rig (where its ankle/toe joints sit), so by default they are
estimated per joint *type* from the clip: the 2nd percentile of the height of each joint,
minimum over the joints of the same type (left/right ankle share one value, so a clip that
keeps one foot raised throughout still works).
"""
from __future__ import annotations

import numpy as np

from stride.skeleton import FEET, LEFT_ANKLE, LEFT_TOE, RIGHT_ANKLE, RIGHT_TOE

HEIGHT_THRESHOLD_CM = 4.0
SPEED_THRESHOLD_CM_S = 50.0
REST_PERCENTILE = 2.0
MIN_CONTACT, MAX_GAP = 5, 15  # frames at 100 Hz


def foot_rest_heights(y: np.ndarray, types: np.ndarray) -> np.ndarray:
    """Resting height per joint (K,) from heights y (F, K): low percentile, min per type."""
    low = np.percentile(y, REST_PERCENTILE, axis=0)
    return np.array([low[types == t].min() for t in types])


def detect_contacts(feet, fps, height_threshold_cm=HEIGHT_THRESHOLD_CM,
                    speed_threshold_cm_s=SPEED_THRESHOLD_CM_S, floor=0.0,
                    rest_heights=None, joint_types=None) -> np.ndarray:
    """Raw contact labels (F, K) bool for foot joints ``feet`` (F, K, 3) cm, Y up, at ``fps``.

    Contact when ``height - rest < height_threshold_cm`` and ``speed < speed_threshold_cm_s``.
    rest_heights: (K,) cm above ``floor`` (cm) for each joint; None estimates them from the
    clip (see the module doc), which makes ``floor`` irrelevant.  joint_types: (K,) ints that
    say which joints share a resting height; default for K = 4 is FEET order (ankle, toe,
    ankle, toe), otherwise every joint is its own type.
    """
    p = np.asarray(feet, dtype=float)
    k = p.shape[1]
    y = p[..., 1] - floor
    if rest_heights is None:
        types = np.asarray(joint_types if joint_types is not None
                           else ([0, 1, 0, 1] if k == 4 else np.arange(k)))
        rest = foot_rest_heights(y, types)
    else:
        rest = np.broadcast_to(np.asarray(rest_heights, float), (k,))
    speed = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * fps if len(p) > 1 else np.zeros(y.shape)
    return (y - rest < height_threshold_cm) & (speed < speed_threshold_cm_s)


def bool_runs(x: np.ndarray):
    """Run-length encoding of a 1D bool array: (starts, lengths, values)."""
    starts = np.r_[0, np.flatnonzero(x[1:] != x[:-1]) + 1]
    return starts, np.diff(np.r_[starts, len(x)]), x[starts]


def long_runs(x: np.ndarray, min_len: int) -> np.ndarray:
    """``x`` (F,) bool with the True runs shorter than ``min_len`` removed (also at the ends)."""
    if len(x) == 0:
        return x
    _, lens, vals = bool_runs(x)
    return np.repeat(vals & (lens >= min_len), lens)


def both_feet_down(support: np.ndarray, contacts: np.ndarray, min_len: int, where: np.ndarray | None = None) -> np.ndarray:
    """``(F,)`` bool: the runs of at least ``min_len`` frames with both feet in contact (``contacts``
    ``(F, 2)``) with a support joint (``support`` ``(F,)``, -1 in flight: a lock's outputs) and, if
    given, ``where`` ``(F,)`` True: a standing body, as each standing lock finds it."""
    both = np.asarray(contacts, dtype=bool).all(axis=1) & (np.asarray(support) >= 0)
    return long_runs(both if where is None else both & where, min_len)


def _flip_short_runs(x: np.ndarray, value: bool, max_len: int) -> np.ndarray:
    """Flip interior runs of ``value`` shorter than ``max_len`` (runs touching an end kept)."""
    if len(x) == 0:
        return x
    starts, lens, vals = bool_runs(x)
    flip = (vals == value) & (lens < max_len)
    flip[[0, -1]] = False
    return np.repeat(np.where(flip, ~vals, vals), lens)


def frames_at(n_at_100hz: float, fps: float) -> int:
    """A duration given in frames at 100 Hz as frames at ``fps``, rounded, at least 1."""
    return max(1, int(round(n_at_100hz * fps / 100)))


def clean_contacts(contacts, min_contact=MIN_CONTACT, max_gap=MAX_GAP, fps=100) -> np.ndarray:
    """Clean contact labels (F,) or (F, K) bool, each column separately.

    Order: first fill gaps shorter than ``max_gap`` frames between two contacts, then remove
    contacts shorter than ``min_contact`` frames (filling first keeps a contact broken by
    noise instead of deleting its pieces).  Frame counts are at 100 Hz, scaled by fps/100.
    Runs that touch the first or last frame are cut by the clip and left alone.
    """
    c = np.asarray(contacts, dtype=bool)
    col = c.reshape(len(c), -1)
    s = fps / 100.0
    gap, short = max(1, round(max_gap * s)), max(1, round(min_contact * s))
    out = np.stack([_flip_short_runs(_flip_short_runs(col[:, j], False, gap), True, short)
                    for j in range(col.shape[1])], axis=1) if col.size else col
    return out.reshape(c.shape)


def foot_contacts(joints, fps, **kwargs) -> np.ndarray:
    """Cleaned per-foot contacts (F, 2) bool (left, right) from canonical joints (F, 20, 3) cm.

    A foot is in contact when its ankle or its toe is (:func:`detect_contacts`, keyword
    arguments passed on); the per-foot labels are then cleaned (:func:`clean_contacts`).
    """
    j = np.asarray(joints, dtype=float)
    raw = detect_contacts(j[:, list(FEET)], fps, **kwargs)
    idx = {f: i for i, f in enumerate(FEET)}
    per_foot = np.stack([raw[:, idx[LEFT_ANKLE]] | raw[:, idx[LEFT_TOE]],
                         raw[:, idx[RIGHT_ANKLE]] | raw[:, idx[RIGHT_TOE]]], axis=1)
    return clean_contacts(per_foot, fps=fps)
