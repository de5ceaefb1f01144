"""Reading and writing motion files: BVH (:mod:`stride.io.bvh`), FBX input
(:mod:`stride.io.fbx`, through ufbx) and glTF 2.0 input and output (:mod:`stride.io.gltf`:
``.glb``, ``.gltf`` and VRM Animation ``.vrma`` in, ``.glb`` out).  The scene formats share the
conversion of evaluated node transforms to a Motion (:mod:`stride.io.world`).

Everything is returned as a :class:`Motion` in the file's own units, axes and frame rate
(glTF: metres, Y up, the rate its keyframes are spaced at); conversion to stride's canonical
frame (cm, Y up) happens in :mod:`stride.features`.
"""
from __future__ import annotations

import os
from pathlib import Path

from stride.io.bvh import *  # noqa: F401,F403  (Motion, read_bvh, write_bvh, BVHError, ...)
from stride.io.bvh import Motion, read_bvh

GLTF_SUFFIXES = (".glb", ".gltf", ".vrma")
"""File suffixes :func:`read_motion` reads as glTF 2.0 (case-insensitive)."""
MOTION_SUFFIXES = (".bvh", ".fbx", *GLTF_SUFFIXES)
"""File suffixes :func:`read_motion` reads (case-insensitive)."""


def motion_files_in(folder: str | os.PathLike) -> list[Path]:
    """The motion files (:data:`MOTION_SUFFIXES`) under ``folder``, searched recursively, sorted."""
    return sorted(f for f in Path(folder).rglob("*") if f.suffix.lower() in MOTION_SUFFIXES and f.is_file())


def read_motion(path: str | os.PathLike) -> Motion:
    """Read a motion file by its suffix: ``.fbx`` with :func:`stride.io.fbx.read_fbx` (ufbx),
    ``.glb``, ``.gltf`` and ``.vrma`` with :func:`stride.io.gltf.read_gltf` (pygltflib), any other
    with :func:`~stride.io.bvh.read_bvh`.  Raises :class:`~stride.io.bvh.BVHError` (``FBXError``
    and ``GLTFError`` are subclasses)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".fbx":
        from stride.io.fbx import read_fbx

        return read_fbx(path)
    if suffix in GLTF_SUFFIXES:
        from stride.io.gltf import read_gltf

        return read_gltf(path)
    return read_bvh(path)
