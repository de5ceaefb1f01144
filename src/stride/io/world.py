"""From a scene's evaluated node transforms to a :class:`~stride.io.Motion`: shared by the FBX
(:mod:`stride.io.fbx`) and glTF (:mod:`stride.io.gltf`) readers.

Both formats describe a skeleton as a node hierarchy with a local transform (translation,
rotation, scale, or a matrix) per node and frame.  The readers evaluate those, compose the
nodes' WORLD matrices ``(F, N, 4, 4)`` (:func:`compose_world`, :func:`chain_world`) and give
them to :func:`motion_fields_from_world`, which derives what a BVH-style Motion holds:

* each joint's local rotation and translation from the world transforms (scale and shear
  removed from the rotation, :func:`orthonormal`; positions keep the scale's effect), so the
  Motion's forward kinematics gives back the nodes' world positions;
* leaves that never move in their parent become End Sites (one per parent);
* rotation channels ``Zrotation Xrotation Yrotation`` on every joint (:func:`euler_zxy`,
  unwrapped along the frames); position channels on the root and on every joint whose
  translation in its parent changes over the clip.

Units are the file's own; :func:`plausible_unit` is the check both readers use before they
offer the unit a file states to :func:`stride.features.load_clip`.
"""
from __future__ import annotations

import numpy as np

from stride.geometry import quat_to_matrix

TYPICAL_LEG_CM = 85.0
PLAUSIBLE_LEG_CM = (0.5 * TYPICAL_LEG_CM, 2.0 * TYPICAL_LEG_CM)
"""Leg lengths (hip→knee→ankle) for which the unit a file states is believed."""
NAMED_UNITS_CM = {"cm": 1.0, "m": 100.0, "mm": 0.1, "inch": 2.54}
"""Centimetres per unit of the units a scene file can state."""


def plausible_unit(units: str | None, leg_file_units: float) -> str | None:
    """``units`` (a :data:`NAMED_UNITS_CM` name) when it makes a leg of ``leg_file_units``
    file units a human's (:data:`PLAUSIBLE_LEG_CM`), else ``None`` (detect the unit instead)."""
    if units is None or not np.isfinite(leg_file_units):
        return None
    leg_cm = leg_file_units * NAMED_UNITS_CM[units]
    return units if PLAUSIBLE_LEG_CM[0] <= leg_cm <= PLAUSIBLE_LEG_CM[1] else None


# --------------------------------------------------------------------- world transforms
def trs_matrices(trs: np.ndarray) -> np.ndarray:
    """Local matrices ``(..., 4, 4)`` ``T @ R @ S`` of ``(..., 10)`` translation (3), rotation
    quaternion (x, y, z, w) and scale (3)."""
    local = np.zeros(trs.shape[:-1] + (4, 4))
    local[..., :3, :3] = quat_to_matrix(trs[..., 3:7]) * trs[..., None, 7:10]
    local[..., :3, 3] = trs[..., :3]
    local[..., 3, 3] = 1.0
    return local


def chain_world(local: np.ndarray, parents) -> np.ndarray:
    """World matrices ``(F, N, 4, 4)`` of local matrices ``(F, N, 4, 4)``:
    ``world = parent_world @ local``; ``parents`` ``(N,)`` (-1: a top node) lists parents first."""
    world = local.copy()
    for i, p in enumerate(parents):
        if p >= 0:
            world[:, i] = world[:, p] @ local[:, i]
    return world


def compose_world(trs: np.ndarray, parents: list[int]) -> np.ndarray:
    """World matrices ``(F, N, 4, 4)`` from local ``(F, N, 10)`` translation, rotation, scale
    (ufbx ``Transform``s, glTF TRS), with normal inheritance: ``world = parent_world @ T @ R @ S``."""
    return chain_world(trs_matrices(trs), parents)


# --------------------------------------------------------------------- rotations
def orthonormal(m: np.ndarray) -> np.ndarray:
    """The rotation nearest to each ``(..., 3, 3)`` matrix (scale and shear removed)."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    flip = np.linalg.det(r) < 0
    if flip.any():
        u[flip, :, -1] *= -1
        r = u @ vt
    return r


def euler_zxy(r: np.ndarray) -> np.ndarray:
    """``(..., 3)`` intrinsic Z-X-Y angles in degrees with ``R = Rz(a) @ Rx(b) @ Ry(c)`` (BVH's
    ``Zrotation Xrotation Yrotation``) of rotation matrices ``(..., 3, 3)``."""
    b = np.arctan2(r[..., 2, 1], np.hypot(r[..., 0, 1], r[..., 1, 1]))
    a = np.arctan2(-r[..., 0, 1], r[..., 1, 1])
    c = np.arctan2(-r[..., 2, 0], r[..., 2, 2])
    lock = np.hypot(r[..., 0, 1], r[..., 1, 1]) < 1e-9  # gimbal lock: put the whole turn in a
    if lock.any():
        a = np.where(lock, np.arctan2(r[..., 1, 0], r[..., 0, 0]), a)
        c = np.where(lock, 0.0, c)
    return np.degrees(np.stack([a, b, c], axis=-1))


# --------------------------------------------------------------------- to a Motion
def bvh_names(names: list[str], ids=None) -> list[str]:
    """Distinct BVH-safe names: braces and white space become ``_``, repeats get ``.1``, ``.2``, ...;
    an empty name becomes ``node<i>``, ``i`` its entry in ``ids`` (default: its index in ``names``)."""
    seen: dict[str, int] = {}
    out = []
    for j, n in zip(range(len(names)) if ids is None else ids, names):
        n = (n or "").replace("{", "_").replace("}", "_")
        n = "_".join(n.split()) or f"node{j}"
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}.{seen[n] - 1}")
    return out


def _local_transforms(world: np.ndarray, par: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local rotation matrices ``(F, N, 3, 3)`` and translations ``(F, N, 3)`` (file units) of
    every node in its parent, from world matrices ``(F, N, 4, 4)``; a top node's are its world ones."""
    rot = orthonormal(world[..., :3, :3])
    pos = world[..., :3, 3]
    local_r = rot.copy()
    local_t = pos.copy()
    nz = par >= 0
    pr = rot[:, par[nz]]
    local_r[:, nz] = np.swapaxes(pr, -1, -2) @ rot[:, nz]
    local_t[:, nz] = (np.swapaxes(pr, -1, -2) @ (pos[:, nz] - pos[:, par[nz]])[..., None])[..., 0]
    return local_r, local_t


def _moving_translations(local_t: np.ndarray, par: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: whose translation in its parent changes over the clip.

    Exporters key every channel: bone translations that "never move" still carry float32 noise
    (Blender: ~1e-6 of a bone); a change under 1e-5 of the longest bone is not a motion."""
    F, N = local_t.shape[:2]
    nz = par >= 0
    bone = float(np.linalg.norm(local_t[:, nz], axis=-1).max()) if F and nz.any() else 1.0
    tol = 1e-5 * max(bone, 1e-12)
    return np.ptp(local_t, axis=0).max(axis=-1) > tol if F else np.zeros(N, bool)


def motion_fields_from_world(names: list[str], parents: list[int], world: np.ndarray,
                             keep_joints=()) -> dict:
    """What a :class:`~stride.io.Motion` holds, from the world matrices of a skeleton's nodes.

    Args:
        names: ``N`` node names (made BVH-safe and distinct here, :func:`bvh_names`).
        parents: ``(N,)`` parent of each node, -1 for node 0, the one root; depth-first order
            (each parent an ancestor of the node before).
        world: ``(F, N, 4, 4)`` world matrix of every node on every frame, file units.
        keep_joints: nodes that stay joints even when they are leaves that never move.
    Returns:
        The Motion's ``joint_names``, ``parents``, ``offsets`` (the mean local translation, file
        units), ``channels``, ``channel_values`` ``(F, C)`` (file units and degrees) and
        ``end_sites``; plus ``end_site_names`` (joint index -> name of the node its End Site came
        from) and ``joint_nodes`` (each joint's position among the nodes given).  Give ``frame_time`` and ``path`` to make the Motion (``cls(**fields, ...)``).
    """
    F, N = world.shape[:2]
    par = np.array(parents)
    local_r, local_t = _local_transforms(world, par)
    moving_t = _moving_translations(local_t, par)
    nz = par >= 0
    has_kids = np.zeros(N, bool)
    has_kids[par[nz]] = True
    keep = set(keep_joints)
    # Leaves that never move in their parent become End Sites (one per parent).
    end_of: dict[int, int] = {}
    for j in range(1, N):
        if (not has_kids[j] and not moving_t[j] and par[j] >= 0 and par[j] not in end_of
                and j not in keep):
            end_of[par[j]] = j
    ends = set(end_of.values())
    joints = [j for j in range(N) if j not in ends]
    new = {j: i for i, j in enumerate(joints)}
    names = [n or f"node{j}" for j, n in enumerate(names)]
    channels, cols, offsets = [], [], []
    for j in joints:
        c = ()
        if j == 0 or moving_t[j]:
            c += ("Xposition", "Yposition", "Zposition")
            cols.append(local_t[:, j])
        c += ("Zrotation", "Xrotation", "Yrotation")
        cols.append(np.unwrap(euler_zxy(local_r[:, j]), period=360.0, axis=0) if F else np.zeros((0, 3)))
        channels.append(c)
        offsets.append(local_t[:, j].mean(axis=0) if F else np.zeros(3))
    return {"joint_names": bvh_names([names[j] for j in joints], joints),
            "parents": np.array([-1] + [new[par[j]] for j in joints[1:]]),
            "offsets": np.array(offsets), "channels": channels,
            "channel_values": np.concatenate(cols, axis=1) if cols else np.zeros((F, 0)),
            "end_sites": {new[p]: local_t[:, e].mean(axis=0) for p, e in end_of.items()},
            "end_site_names": {new[p]: names[e] for p, e in end_of.items()}, "joint_nodes": joints}
