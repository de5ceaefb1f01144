"""Reading and writing motion files: BVH (:mod:`stride.io.bvh`), FBX input
(:mod:`stride.io.fbx`, through ufbx) and glTF 2.0 output (:mod:`stride.io.gltf`).

Everything is returned as a :class:`Motion` in the file's own units, axes and frame rate;
conversion to stride's canonical frame (cm, Y up) happens in :mod:`stride.features`.
"""
from __future__ import annotations

import os
from pathlib import Path

from stride.io.bvh import *  # noqa: F401,F403  (Motion, read_bvh, write_bvh, BVHError, ...)
from stride.io.bvh import Motion, read_bvh

MOTION_SUFFIXES = (".bvh", ".fbx")
"""File suffixes :func:`read_motion` reads (case-insensitive)."""


def read_motion(path: str | os.PathLike) -> Motion:
    """Read a motion file by its suffix: ``.fbx`` with :func:`stride.io.fbx.read_fbx` (ufbx), any
    other with :func:`~stride.io.bvh.read_bvh`.  Raises :class:`~stride.io.bvh.BVHError`
    (``FBXError`` for FBX, a subclass)."""
    if Path(path).suffix.lower() == ".fbx":
        from stride.io.fbx import read_fbx

        return read_fbx(path)
    return read_bvh(path)
