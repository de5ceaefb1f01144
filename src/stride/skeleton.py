"""Canonical skeleton: 19 joints plus the pelvis, and automatic mapping from common rigs.

Canonical frame used everywhere inside stride: **centimetres, Y up, right-handed**.
A body facing +Z has its left side towards +X.  Conversions to and from a file's own
units and up axis happen only in :mod:`stride.io` readers/writers' callers at the edges
(see :func:`to_canonical` and :func:`from_canonical`).

Canonical joints (index: name)::

    0 pelvis        midpoint of the two hip (femur-head) joints, never the rig's root joint
    1 spine         spine curve, 1/4 of the arc length from pelvis to neck
    2 chest         spine curve, 1/2 of the arc length
    3 upper_chest   spine curve, 3/4 of the arc length
    4 neck          base of the neck (first neck joint of the rig)
    5 head          head joint
    6 left_hip      7 left_knee    8 left_ankle    9 left_toe (ball of the foot)
   10 right_hip    11 right_knee  12 right_ankle  13 right_toe
   14 left_shoulder (gleno-humeral joint, not the clavicle)  15 left_elbow  16 left_wrist
   17 right_shoulder 18 right_elbow 19 right_wrist

The pelvis and the three spine points are *derived* from the rig rather than picked
from it: rigs disagree on where their root joint sits and on how many spine joints
they have, but they agree on where the hips, the neck and the spine curve are.
"""
from __future__ import annotations

CANONICAL_JOINTS: tuple[str, ...] = (
    "pelvis", "spine", "chest", "upper_chest", "neck", "head",
    "left_hip", "left_knee", "left_ankle", "left_toe",
    "right_hip", "right_knee", "right_ankle", "right_toe",
    "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)
"""Names of the 20 canonical points; index 0 (pelvis) is the root, 1..19 are the 19 joints."""

JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(CANONICAL_JOINTS)}
PELVIS = 0
SPINE_POINTS = (1, 2, 3)
NECK, HEAD = 4, 5
LEFT_HIP, LEFT_KNEE, LEFT_ANKLE, LEFT_TOE = 6, 7, 8, 9
RIGHT_HIP, RIGHT_KNEE, RIGHT_ANKLE, RIGHT_TOE = 10, 11, 12, 13
LEFT_SHOULDER, LEFT_ELBOW, LEFT_WRIST = 14, 15, 16
RIGHT_SHOULDER, RIGHT_ELBOW, RIGHT_WRIST = 17, 18, 19
FEET = (LEFT_ANKLE, LEFT_TOE, RIGHT_ANKLE, RIGHT_TOE)

MIRROR: tuple[int, ...] = tuple(
    JOINT_INDEX[n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")]
    for n in CANONICAL_JOINTS
)
"""Index permutation that swaps left and right joints (for mirroring)."""
