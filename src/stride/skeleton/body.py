"""Body model on the canonical skeleton: centre of mass and body size.

All inputs are canonical joints ``(frames, 20, 3)`` in cm, Y up (see :mod:`stride.skeleton`).

Centre of mass (CM)
-------------------
Segment masses and CM locations follow the adult male table of Dumas & Wojtusik 2017
("Estimation of the body segment inertial parameters for the rigid body biomechanical models
used in motion analysis", Handbook of Human Motion, Springer; values from Dumas, Chèze &
Verriest 2007, J. Biomech. 40(3), Table 2).  Each segment's CM lies on the line from its
proximal to its distal joint at the tabulated fraction of the segment length; the small
antero-posterior and medio-lateral components of the table are dropped because canonical
joints carry no segment frames.  Retargeting to the canonical skeleton:

========== ====== ================================ =====================================
segment    mass % proximal → distal                CM at % of length from proximal
========== ====== ================================ =====================================
head+neck   6.7   neck (C7/T1) → head vertex       53.4  (vertex: 0.30 leg lengths along neck→head)
torso      33.3   neck (C7/T1) → lumbar (L5/S1)    42.0  (lumbar: 15 % of the spine curve)
pelvis     14.2   lumbar (L5/S1) → pelvis point    28.0
upper arm   2.4   shoulder → elbow                 45.2
forearm     1.7   elbow → wrist                    41.7
hand        0.6   wrist → knuckles                 35.7  (knuckles: 0.11 leg lengths past the wrist)
thigh      12.3   hip → knee                       42.9
shank       4.8   knee → ankle                     41.0
foot        1.2   ankle → toe (ball)               38.2
========== ====== ================================ =====================================

The masses sum to 100.2 % and are renormalised.  Lengths come from each clip's own joints,
so the CM scales with the body; the head vertex and the knuckles, which rigs do not share,
are placed by leg length instead of by the rig's own (very variable) head and hand bones.
"""
from __future__ import annotations

import numpy as np

from stride.geometry import unit
from stride.skeleton.mapping import (HEAD, LEFT_ANKLE, LEFT_ELBOW, LEFT_HIP, LEFT_KNEE, LEFT_SHOULDER, LEFT_TOE,
                                     LEFT_WRIST, NECK, PELVIS, RIGHT_ANKLE, RIGHT_ELBOW,
                                     RIGHT_HIP, RIGHT_KNEE, RIGHT_SHOULDER, RIGHT_TOE, RIGHT_WRIST)
HEAD_LENGTH_PER_LEG = 0.30
HAND_LENGTH_PER_LEG = 0.11

# (mass %, proximal, distal, CM fraction) for segments between two canonical joints.
_LIMB_SEGMENTS = (
    (2.4, LEFT_SHOULDER, LEFT_ELBOW, 0.452), (2.4, RIGHT_SHOULDER, RIGHT_ELBOW, 0.452),
    (1.7, LEFT_ELBOW, LEFT_WRIST, 0.417), (1.7, RIGHT_ELBOW, RIGHT_WRIST, 0.417),
    (12.3, LEFT_HIP, LEFT_KNEE, 0.429), (12.3, RIGHT_HIP, RIGHT_KNEE, 0.429),
    (4.8, LEFT_KNEE, LEFT_ANKLE, 0.410), (4.8, RIGHT_KNEE, RIGHT_ANKLE, 0.410),
    (1.2, LEFT_ANKLE, LEFT_TOE, 0.382), (1.2, RIGHT_ANKLE, RIGHT_TOE, 0.382),
)
HEAD_NECK_MASS, TORSO_MASS, PELVIS_MASS, HAND_MASS = 6.7, 33.3, 14.2, 0.6
TOTAL_MASS = HEAD_NECK_MASS + TORSO_MASS + PELVIS_MASS + 2 * HAND_MASS + sum(s[0] for s in _LIMB_SEGMENTS)


def leg_length(joints: np.ndarray) -> float:
    """Body size: mean over both legs of hip→knee + knee→ankle, median over frames.

    Args:
        joints: ``(frames, 20, 3)`` canonical joints (any unit; the result is in that unit).
    Returns:
        The leg length (a float, same unit as ``joints``).
    """
    j = np.asarray(joints, dtype=np.float64)
    seg = lambda a, b: np.linalg.norm(j[:, a] - j[:, b], axis=-1)  # noqa: E731
    legs = 0.5 * (seg(LEFT_HIP, LEFT_KNEE) + seg(LEFT_KNEE, LEFT_ANKLE)
                  + seg(RIGHT_HIP, RIGHT_KNEE) + seg(RIGHT_KNEE, RIGHT_ANKLE))
    return float(np.median(legs)) if len(legs) else float("nan")


POSE_JUMP_LEG = 0.1
POSE_JUMP_JOINTS = 6
"""The pose jumps where at least :data:`POSE_JUMP_JOINTS` of the 20 joints each move more than
:data:`POSE_JUMP_LEG` leg lengths in 1/100 s relative to the pelvis (8.5 m/s on an 85 cm leg, a fast
hand's speed): a third of the body at once is a jump in the data, not motion — a bind pose keyed at
frame 0 of an export (the shared CMU FBX files: 8–17 joints), a T-pose (the CMU-on-CC clips that
start with one: 6–10), a cut between takes.  In the training and validation data (Bandai, LAFAN1,
CMU-on-CC, the Xsens take, the other rigs) no other frame has more than 5 (a glitch of the Xsens
take; a kick moves 2, a LAFAN1 foot glitch 3).  A jump missed costs metres (the lock reads it as a
step), one found where there is none costs a frame's step: the bound sits low."""


def pose_jumps(joints_rel: np.ndarray, fps: float, leg: float | None = None) -> np.ndarray:
    """Where the pose jumps: ``(frames,)`` bool, True at frame t when at least :data:`POSE_JUMP_JOINTS`
    joints moved, relative to the pelvis, more than :data:`POSE_JUMP_LEG` · ``leg`` per 1/100 s between
    frames t − 1 and t (frame 0: False).  The locks start again there and no method takes a root step.

    Args:
        joints_rel: ``(frames, 20, 3)`` canonical joints (global ones work too: the pelvis is
            subtracted), any unit.
        fps: their frame rate.
        leg: the leg length in that unit (default :func:`leg_length` of ``joints_rel``).
    """
    j = np.asarray(joints_rel, dtype=np.float64)
    out = np.zeros(len(j), dtype=bool)
    if len(j) > 1:
        leg = leg_length(j) if leg is None else float(leg)
        d = np.diff(j, axis=0)
        d -= d[:, PELVIS:PELVIS + 1]  # relative to the pelvis
        move2 = np.einsum("fjk,fjk->fj", d, d)  # (F - 1, 20) squared cm per frame
        limit = (POSE_JUMP_LEG * leg * 100.0 / fps) ** 2
        out[1:] = np.count_nonzero(move2 > limit, axis=1) >= POSE_JUMP_JOINTS
    return out


def centre_of_mass(joints: np.ndarray, lumbar: np.ndarray, leg: float | None = None) -> np.ndarray:
    """Whole-body centre of mass after Dumas & Wojtusik 2017 (see module docstring).

    Args:
        joints: ``(frames, 20, 3)`` canonical joints, cm.
        lumbar: ``(frames, 3)`` the lumbar (L5/S1) point on the spine curve, cm
            (:func:`stride.skeleton.canonical_joints` returns it).
        leg: leg length in cm; computed from ``joints`` when omitted.
    Returns:
        ``(frames, 3)`` CM position, cm.
    """
    j = np.asarray(joints, dtype=np.float64)
    leg = leg_length(j) if leg is None else leg
    cm = np.zeros(j.shape[:1] + (3,))
    for mass, a, b, frac in _LIMB_SEGMENTS:
        cm += mass * (j[:, a] + frac * (j[:, b] - j[:, a]))
    head = j[:, NECK] + 0.534 * HEAD_LENGTH_PER_LEG * leg * unit(j[:, HEAD] - j[:, NECK])
    cm += HEAD_NECK_MASS * head
    cm += TORSO_MASS * (j[:, NECK] + 0.420 * (lumbar - j[:, NECK]))
    cm += PELVIS_MASS * (lumbar + 0.280 * (j[:, PELVIS] - lumbar))
    for elbow, wrist in ((LEFT_ELBOW, LEFT_WRIST), (RIGHT_ELBOW, RIGHT_WRIST)):
        cm += HAND_MASS * (j[:, wrist] + 0.357 * HAND_LENGTH_PER_LEG * leg * unit(j[:, wrist] - j[:, elbow]))
    return cm / TOTAL_MASS
