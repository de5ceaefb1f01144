"""Unity's humanoid and stride's canonical skeleton: axes, the bone set, forward kinematics.

Unity's convention is **left-handed, Y up, metres** (a character facing +Z has its right at +X).
stride's canonical frame is right-handed, Y up, cm, left at +X, so the conversion is a mirror of
the X axis plus a scale: ``p_c = 100 · (−px, py, pz)``; a rotation ``R`` becomes ``M R M`` with
``M = diag(−1, 1, 1)``, i.e. the quaternion ``(qx, qy, qz, qw)`` becomes ``(qx, −qy, −qz, qw)``
(see :func:`unity_to_canonical_quat`).

Forward kinematics (:func:`vmc_to_canonical`, :func:`forward_kinematics`) runs over Unity's
humanoid hierarchy (:data:`HUMANOID_PARENTS`) from the bones' local transforms; a missing
optional bone — ``Chest``, ``UpperChest``, ``Neck``, ``Shoulder``, ``Toes`` — is skipped: a
bone's parent is its nearest *present* humanoid ancestor.  Quaternions → matrices is
:func:`stride.geometry.quat_to_matrix`; the spine points are placed on the spine curve by
:func:`stride.skeleton.points_on_curve`, as for an offline clip.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stride import skeleton as sk
from stride.feet.streaming import SOFT_CM, leg_deltas_one
from stride.geometry import matrix_to_quat, quat_to_matrix
from stride.skeleton import LUMBAR_FRACTION, points_on_curve

__all__ = ["BODY_BONES", "CANONICAL_BONE", "HUMANOID_BONES", "HUMANOID_PARENTS", "LEG_BONES", "MIN_LEG_CM",
           "REQUIRED_BONES", "SPINE_SLOTS", "TOE_DOWN", "TOE_FORWARD", "IncompleteFrame", "canonical_to_unity",
           "canonical_to_unity_quat", "forward_kinematics", "moved_leg_rotations", "nearest_present", "quat_matrices",
           "unity_to_canonical", "unity_to_canonical_quat", "vmc_to_canonical"]

MIN_LEG_CM = 0.1
"""A frame whose legs are shorter (e.g. every bone at 0) is incomplete: it has no body size."""
TOE_FORWARD, TOE_DOWN = 0.16, 0.06
"""Toe placed ahead of (and below) the ankle, in leg lengths, when a stream has no Toes bones."""

# ----------------------------------------------------------------------------------------
# Unity's humanoid (HumanBodyBones): name -> parent, in topological order.

HUMANOID_PARENTS: dict[str, str | None] = {
    "Hips": None, "Spine": "Hips", "Chest": "Spine", "UpperChest": "Chest", "Neck": "UpperChest",
    "Head": "Neck", "LeftEye": "Head", "RightEye": "Head", "Jaw": "Head",
}
for _side in ("Left", "Right"):
    HUMANOID_PARENTS.update({
        f"{_side}UpperLeg": "Hips", f"{_side}LowerLeg": f"{_side}UpperLeg",
        f"{_side}Foot": f"{_side}LowerLeg", f"{_side}Toes": f"{_side}Foot",
        f"{_side}Shoulder": "UpperChest", f"{_side}UpperArm": f"{_side}Shoulder",
        f"{_side}LowerArm": f"{_side}UpperArm", f"{_side}Hand": f"{_side}LowerArm",
    })
for _side in ("Left", "Right"):
    for _finger in ("Thumb", "Index", "Middle", "Ring", "Little"):
        _prev = f"{_side}Hand"
        for _part in ("Proximal", "Intermediate", "Distal"):
            HUMANOID_PARENTS[f"{_side}{_finger}{_part}"] = _prev
            _prev = f"{_side}{_finger}{_part}"

HUMANOID_BONES = tuple(HUMANOID_PARENTS)
"""The 55 Unity humanoid bone names; any other ``Bone/Pos`` name counts as unknown."""
BODY_BONES = tuple(b for b in HUMANOID_BONES if not any(k in b for k in ("Eye", "Jaw", "Proximal",
                                                                         "Intermediate", "Distal")))
"""The 22 bones stride's forward kinematics uses (fingers, eyes and jaw are passed through)."""
SPINE_SLOTS = ("Spine", "Chest", "UpperChest", "Neck")
REQUIRED_BONES = ("Hips", "Head") + tuple(f"{s}{b}" for s in ("Left", "Right")
                                          for b in ("UpperLeg", "LowerLeg", "Foot", "UpperArm", "LowerArm", "Hand"))
"""Bones a frame must have to be mapped to the canonical skeleton."""

CANONICAL_BONE = {
    "head": "Head",
    **{f"{s.lower()}_{c}": f"{s}{u}" for s in ("Left", "Right") for c, u in
       (("hip", "UpperLeg"), ("knee", "LowerLeg"), ("ankle", "Foot"), ("toe", "Toes"),
        ("shoulder", "UpperArm"), ("elbow", "LowerArm"), ("wrist", "Hand"))},
}
"""Canonical joint -> the Unity bone at its position (the pelvis and spine points are derived)."""

_BODY_SET = frozenset(BODY_BONES)
_CURVE_FRACTIONS = (*sk.SPINE_FRACTIONS, LUMBAR_FRACTION)
assert sk.SPINE_POINTS == (1, 2, 3, 4)


def nearest_present(present: set[str], bone: str) -> str | None:
    """The nearest ancestor of humanoid ``bone`` that is in ``present`` (None: ``bone`` is the root)."""
    p = HUMANOID_PARENTS[bone]
    while p is not None and p not in present:
        p = HUMANOID_PARENTS[p]
    return p


# ----------------------------------------------------------------------------------------
# Conventions: Unity (left-handed, Y up, m) <-> canonical (right-handed, Y up, cm).

_MIRROR = np.array([-1.0, 1.0, 1.0])
_QMIRROR = np.array([1.0, -1.0, -1.0, 1.0])


def unity_to_canonical(p) -> np.ndarray:
    """Unity position(s) ``(..., 3)`` in metres → canonical cm (mirror X)."""
    return np.asarray(p, dtype=np.float64) * (_MIRROR * 100.0)


def canonical_to_unity(p) -> np.ndarray:
    """Canonical position(s) ``(..., 3)`` in cm → Unity metres (inverse of :func:`unity_to_canonical`)."""
    return np.asarray(p, dtype=np.float64) * (_MIRROR / 100.0)


def unity_to_canonical_quat(q) -> np.ndarray:
    """A Unity rotation ``(..., 4)`` (x, y, z, w) → the same rotation in the canonical frame.

    Mirroring X maps a rotation matrix ``R`` to ``M R M``, ``M = diag(−1, 1, 1)``; for a
    quaternion that is ``(qx, −qy, −qz, qw)``.  The map is its own inverse.
    """
    return np.asarray(q, dtype=np.float64) * _QMIRROR


canonical_to_unity_quat = unity_to_canonical_quat

quat_matrices = quat_to_matrix
"""``(..., 4)`` quaternions (x, y, z, w) → ``(..., 3, 3)`` rotation matrices: an alias of
:func:`stride.geometry.quat_to_matrix`, kept for the relay's earlier API."""


# ----------------------------------------------------------------------------------------
# Forward kinematics.

class IncompleteFrame(ValueError):
    """A frame lacks bones needed for the canonical skeleton."""


@dataclass(frozen=True)
class _Plan:
    order: tuple[str, ...]          # bones used, topological order
    levels: tuple                   # per depth: (bone indices, parent indices or None for the root)
    joint_rows: np.ndarray          # canonical joint indices taken directly from bones ...
    joint_bones: np.ndarray         # ... and the bone index of each
    spine: tuple[int, ...]          # bone indices of the spine slots present, bottom to top
    toes: tuple[bool, bool]         # whether LeftToes / RightToes are present


_FK_PLANS: dict[frozenset, _Plan] = {}


def _fk_plan(present: frozenset) -> _Plan:
    """How to run forward kinematics on a set of bones (cached: a stream keeps its bone set)."""
    plan = _FK_PLANS.get(present)
    if plan is None:
        order = tuple(b for b in BODY_BONES if b in present)
        index = {b: i for i, b in enumerate(order)}
        parent = [index[p] if (p := nearest_present(present, b)) is not None else -1 for b in order]
        depth = []
        for i, p in enumerate(parent):
            depth.append(0 if p < 0 else depth[p] + 1)
        levels = []
        for d in range(max(depth) + 1):
            idx = np.array([i for i in range(len(order)) if depth[i] == d])
            levels.append((idx, None if d == 0 else np.array([parent[i] for i in idx])))
        pairs = [(sk.JOINT_INDEX[name], index[bone]) for name, bone in CANONICAL_BONE.items() if bone in index]
        plan = _Plan(order, tuple(levels), np.array([r for r, _ in pairs]), np.array([c for _, c in pairs]),
                     tuple(index[b] for b in SPINE_SLOTS if b in index),
                     ("LeftToes" in index, "RightToes" in index))
        if len(_FK_PLANS) < 256:
            _FK_PLANS[present] = plan
    return plan


def vmc_to_canonical(bones: dict, root_pos=(0.0, 0.0, 0.0), root_quat=(0.0, 0.0, 0.0, 1.0)
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Canonical joints of one VMC frame by forward kinematics.

    Args:
        bones: Unity bone name → ``(local position (3,), local rotation (4,))``, Unity
            convention (m, left-handed, quaternion x y z w), relative to the parent transform.
            Names outside :data:`BODY_BONES` (fingers, eyes, jaw, unknown) are ignored.
        root_pos, root_quat: the ``/VMC/Ext/Root/Pos`` transform (the parent of ``Hips``).
    Returns:
        ``(joints, lumbar, root)``: ``(20, 3)`` canonical joints (cm, right-handed, world),
        ``(3,)`` the lumbar point of the spine curve and ``(3,)`` the root position, canonical.
    Raises:
        IncompleteFrame: a bone of :data:`REQUIRED_BONES` is missing.
        ValueError: a zero quaternion.
    """
    names = list(bones)
    vals = np.array([[*bones[b][0], *bones[b][1]] for b in names], dtype=np.float64).reshape(len(names), 7)
    return forward_kinematics({b: i for i, b in enumerate(names)}, vals, root_pos, root_quat)


def forward_kinematics(rows: dict[str, int], vals: np.ndarray, root_pos, root_quat, *, rotations: bool = False
                       ) -> tuple:
    """:func:`vmc_to_canonical` on an array: ``vals`` ``(m, 7)`` (px py pz qx qy qz qw per bone,
    Unity: m, left-handed, local to the parent), ``rows``: bone name → row of ``vals``.

    Returns ``(joints (20, 3), lumbar (3,), root (3,))``, canonical cm; with ``rotations`` a fourth
    element, bone name → its ``(3, 3)`` world rotation in the canonical frame, for the bones used;
    raises as :func:`vmc_to_canonical`.
    """
    present = frozenset(b for b in rows if b in _BODY_SET)
    if not present.issuperset(REQUIRED_BONES):
        raise IncompleteFrame(f"missing bones {[b for b in REQUIRED_BONES if b not in present]}")
    plan = _fk_plan(present)
    wp, wr = _world_transforms(plan, vals[[rows[b] for b in plan.order]], root_pos, root_quat)
    j = np.empty((20, 3))
    j[plan.joint_rows] = wp[plan.joint_bones]
    j[sk.PELVIS] = 0.5 * (j[sk.LEFT_HIP] + j[sk.RIGHT_HIP])
    for has, toe, ankle, knee, hip in ((plan.toes[0], sk.LEFT_TOE, sk.LEFT_ANKLE, sk.LEFT_KNEE, sk.LEFT_HIP),
                                       (plan.toes[1], sk.RIGHT_TOE, sk.RIGHT_ANKLE, sk.RIGHT_KNEE, sk.RIGHT_HIP)):
        if not has:  # a point ahead of the ankle (along the body's heading) and a little lower
            lat = j[sk.LEFT_HIP] - j[sk.RIGHT_HIP]
            fwd = np.array([-lat[2], 0.0, lat[0]])
            fwd /= max(float(np.linalg.norm(fwd)), 1e-9)
            leg = np.linalg.norm(j[hip] - j[knee]) + np.linalg.norm(j[knee] - j[ankle])
            j[toe] = j[ankle] + leg * (TOE_FORWARD * fwd - TOE_DOWN * np.array([0.0, 1.0, 0.0]))
    curve = np.concatenate([j[sk.PELVIS][None], wp[list(plan.spine)], j[sk.HEAD][None]])
    pts = points_on_curve(curve[None], _CURVE_FRACTIONS)[0]
    j[1:5] = pts[:4]
    root = np.asarray(root_pos, dtype=np.float64) * (_MIRROR * 100.0)
    if rotations:
        return j, pts[4], root, dict(zip(plan.order, wr))
    return j, pts[4], root


def _world_transforms(plan: _Plan, v: np.ndarray, root_pos, root_quat) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 3)`` canonical world positions (cm) and ``(n, 3, 3)`` world rotations (canonical frame)
    of the plan's bones from their Unity local transforms ``v`` ``(n, 7)`` (in ``plan.order``) under
    the root transform."""
    n = len(plan.order)
    pos = v[:, :3] * (_MIRROR * 100.0)
    q = np.concatenate([v[:, 3:], np.asarray(root_quat, dtype=np.float64)[None]]) * _QMIRROR
    norm = np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
    if not np.all(norm > 1e-6):
        raise ValueError("zero quaternion")
    rot = quat_to_matrix(q)  # normalises
    root = np.asarray(root_pos, dtype=np.float64) * (_MIRROR * 100.0)
    wp = np.empty((n, 3))
    wr = np.empty((n, 3, 3))
    for idx, par in plan.levels:
        if par is None:
            wp[idx] = root + pos[idx] @ rot[n].T
            wr[idx] = rot[n] @ rot[idx]
        else:
            wp[idx] = wp[par] + (wr[par] @ pos[idx][:, :, None])[:, :, 0]
            wr[idx] = wr[par] @ rot[idx]
    return wp, wr


# ----------------------------------------------------------------------------------------
# Legs moved by IK (the relay's --plant-feet).

_LEGS = (("Left", sk.LEFT_HIP, sk.LEFT_KNEE, sk.LEFT_ANKLE), ("Right", sk.RIGHT_HIP, sk.RIGHT_KNEE, sk.RIGHT_ANKLE))
LEG_BONES = tuple(f"{side}{b}" for side, *_ in _LEGS for b in ("UpperLeg", "LowerLeg", "Foot"))
"""The bones :func:`moved_leg_rotations` may turn: each side's UpperLeg, LowerLeg and Foot."""


def moved_leg_rotations(joints: np.ndarray, world_rot: dict[str, np.ndarray], corrections: np.ndarray,
                        soft_cm: float = SOFT_CM) -> dict[str, np.ndarray]:
    """New Unity local rotations of the leg bones that move each ankle by its correction.

    Args:
        joints: ``(20, 3)`` canonical joints of the frame (cm), as :func:`forward_kinematics` gives them.
        world_rot: bone name → ``(3, 3)`` world rotation (canonical frame), :func:`forward_kinematics`
            with ``rotations=True``.
        corrections: ``(2, 3)`` cm, canonical: how far to move the left and right ankle; a zero row
            leaves that leg alone.
        soft_cm: the soft-IK zone below full extension, cm (:func:`stride.feet.cleanup.two_bone_ik`;
            default :data:`stride.feet.streaming.SOFT_CM`, 4 cm).
    Returns:
        ``{bone: quaternion (x, y, z, w)}`` (floats), Unity convention, local to the bone's parent, for
        ``{Side}UpperLeg``, ``{Side}LowerLeg`` and ``{Side}Foot`` of each leg moved: two-bone IK in
        the leg's bending plane (:func:`stride.feet.streaming.leg_deltas_one`; for a straight leg the plane
        holding the body's forward direction), the foot keeps its world rotation.  A leg whose IK
        has no answer (a bone of zero length) is left out.
    """
    j = joints.tolist()  # plain floats for the one-frame IK
    lat = [a - b for a, b in zip(j[sk.LEFT_HIP], j[sk.RIGHT_HIP])]
    forward = (-lat[2], 0.0, lat[0])
    hips = world_rot["Hips"]  # every UpperLeg's parent in Unity's humanoid (Hips is required)
    out: dict[str, np.ndarray] = {}
    for side, (name, hip, knee, ankle) in enumerate(_LEGS):
        c = corrections[side].tolist()
        if not any(c):
            continue
        target = [p + d for p, d in zip(j[ankle], c)]
        d_hip, d_knee = leg_deltas_one(j[hip], j[knee], j[ankle], target, forward, soft_cm)
        thigh, shin, foot = (name + b for b in ("UpperLeg", "LowerLeg", "Foot"))
        new_thigh = d_hip @ world_rot[thigh]
        new_shin = d_knee @ d_hip @ world_rot[shin]
        quats = {thigh: hips.T @ new_thigh, shin: new_thigh.T @ new_shin, foot: new_shin.T @ world_rot[foot]}
        for bone, m in quats.items():
            q = matrix_to_quat(m)
            quats[bone] = (q[0], -q[1], -q[2], q[3])  # canonical -> Unity (unity_to_canonical_quat)
        if all(math.isfinite(x) for q in quats.values() for x in q):  # a zero-length bone: left as sent
            out.update(quats)
    return out
