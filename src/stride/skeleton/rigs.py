"""Synthetic rigs: the same motion replayed on a skeleton with other proportions.

Used to measure which rig differences move a prediction (``scripts/rig_diagnosis.py``) and to
test that they do not (tests/test_rigs.py).  Both functions return a new
:class:`~stride.io.Motion` whose joint *rotations* are unchanged: only bone offsets (and the
position channels that carry them) differ, which is exactly what differs between two rigs
capturing the same performance.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from stride import geometry
from stride.io import Motion


def _columns(m: Motion) -> np.ndarray:
    """Index of each joint's first channel in ``channel_values``: ``(J + 1,)``."""
    return np.cumsum([0] + [len(c) for c in m.channels])


def scale_bones(m: Motion, prefixes, s: float) -> Motion:
    """Scale the OFFSETs (and position channels) of every joint whose name starts with one of
    ``prefixes`` by ``s`` (``[""]``: every joint and End Site, a uniform scale).  A joint's OFFSET
    is the bone from its parent, so ``"UpperLeg_"`` widens the hips, ``"LowerLeg"`` lengthens the
    thighs."""
    offsets, v = m.offsets.copy(), m.channel_values.copy()
    col = _columns(m)
    for j, name in enumerate(m.joint_names):
        if any(name.startswith(p) for p in prefixes):
            offsets[j] *= s
            for k, ch in enumerate(m.channels[j]):
                if ch.endswith("position"):
                    v[:, col[j] + k] *= s
    uniform = "" in prefixes
    end_sites = {k: e * s for k, e in m.end_sites.items()} if uniform else m.end_sites
    return dataclasses.replace(m, offsets=offsets, channel_values=v, end_sites=end_sites)


def move_joint(m: Motion, name: str, delta) -> Motion:
    """Move joint ``name`` (which must have position channels, e.g. the translation joint) by
    ``delta`` (3,) file units in its own frame, its children compensated: the body's pose is
    unchanged, only where the rig puts that joint inside the body (a root at the hips, the
    belly, the lower back...)."""
    delta = np.asarray(delta, dtype=float)
    j = m.joint_names.index(name)
    col = _columns(m)
    pos = [k for k, ch in enumerate(m.channels[j]) if ch.endswith("position")]
    if len(pos) != 3:
        raise ValueError(f"joint {name} has no X/Y/Z position channels to move")
    v, offsets = m.channel_values.copy(), m.offsets.copy()
    q, parent = m.global_rotations(), m.parents[j]
    parent_q = q[:, parent] if parent >= 0 else geometry.identity(m.n_frames)
    world = geometry.quat_apply(q[:, j], delta)
    v[:, col[j] + np.array(pos)] += geometry.quat_apply(geometry.quat_inverse(parent_q), world)
    for c in np.flatnonzero(m.parents == j):
        offsets[c] -= delta
        cpos = [k for k, ch in enumerate(m.channels[c]) if ch.endswith("position")]
        if len(cpos) == 3:
            v[:, col[c] + np.array(cpos)] -= delta
    return dataclasses.replace(m, offsets=offsets, channel_values=v)
