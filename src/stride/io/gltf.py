"""glTF 2.0 output (``stride predict --formats glb``), written with pygltflib.

:func:`write_glb` writes any :class:`~stride.io.Motion` (from BVH or FBX, typically with the
predicted root from :func:`stride.prediction.core.apply_to_motion`) as one binary ``.glb``:

* one node per joint, named as in the file, plus one ``<joint>_end`` node per End Site; the
  joints form a skin, so Blender imports them as an armature and three.js as a ``Skeleton``;
* a small skinned stick-figure mesh (one thin double pyramid per bone, rigid to the bone's
  parent joint) so the skeleton is visible in any viewer;
* one animation, ``stride``, sampled at the file's own frame times: every joint's rotation
  and, for the joints with position channels (the root, the joint carrying the translation),
  its translation; LINEAR interpolation (slerp for rotations), quaternions sign-continuous;
* glTF's conventions: metres, Y up, right-handed, +Z the front; the Motion's units
  (``scale_cm`` cm per file unit) and up axis (``"y"`` or ``"z"``) are converted at the root
  joint only, so all other local rotations are the file's own.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from stride.geometry import quat_multiply, quat_to_matrix
from stride.io.atomic import atomic_write

_FLOAT, _USHORT, _UBYTE, _UINT = 5126, 5123, 5121, 5125
_ARRAY, _ELEMENTS = 34962, 34963


_UP_QUAT = {"y": np.array([0.0, 0.0, 0.0, 1.0]),
            "z": np.array([-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])}  # Z up -> Y up: -90 degrees about X
"""File axes -> glTF axes (the rotation of :func:`stride.skeleton.to_canonical`)."""


def motion_tracks(motion, scale_cm: float = 1.0, up: str = "y") -> dict[str, np.ndarray]:
    """The motion in glTF's frame: ``translation`` ``(F, J, 3)`` metres and ``rotation``
    ``(F, J, 4)`` (x, y, z, w) local to each parent, the root's including the axis change;
    ``end_sites`` ``(E, 3)`` metres and ``end_parents`` ``(E,)``."""
    if up not in _UP_QUAT:
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    m = scale_cm / 100.0
    t = motion.local_positions * m
    q = np.array(motion.local_rotations, dtype=np.float64)
    c = _UP_QUAT[up]
    t[:, 0] = (quat_to_matrix(c) @ t[:, 0, :, None])[..., 0]
    q[:, 0] = quat_multiply(c, q[:, 0])
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0  # sign-continuous along frames
    sign = np.where(np.cumsum(np.concatenate([np.zeros((1,) + flip.shape[1:], bool), flip]), axis=0) % 2, -1.0, 1.0)
    q *= sign[..., None]
    ends = sorted(motion.end_sites)
    return {"translation": t, "rotation": q,
            "end_sites": np.array([motion.end_sites[j] * m for j in ends]).reshape(-1, 3),
            "end_parents": np.array(ends, dtype=np.int64)}


def _world(parents, t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``(J, 4, 4)`` world matrices of one frame of local translations and rotations."""
    J = len(parents)
    local = np.zeros((J, 4, 4))
    local[:, :3, :3] = quat_to_matrix(q)
    local[:, :3, 3] = t
    local[:, 3, 3] = 1.0
    world = local.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            world[j] = world[p] @ local[j]
    return world


def _bone_mesh(world: np.ndarray, parents, ends: np.ndarray, end_parents: np.ndarray):
    """Vertices ``(V, 3)``, triangle indices ``(T, 3)`` and joints ``(V,)`` of one thin double
    pyramid per bone (parent joint → child joint or End Site), in the bind (first-frame) pose."""
    heads = world[:, :3, 3]
    segs = [(p, heads[p], heads[j]) for j, p in enumerate(parents) if p >= 0]
    segs += [(p, heads[p], world[p, :3, :3] @ e + heads[p]) for p, e in zip(end_parents, ends)]
    verts, tris, joints = [], [], []
    for joint, a, b in segs:
        axis = b - a
        length = float(np.linalg.norm(axis))
        if length < 1e-6:
            continue
        d = axis / length
        helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(d, helper)
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        w = min(0.08 * length, 0.03)
        mid = a + 0.2 * axis
        ring = [mid + w * (np.cos(k * np.pi / 2) * u + np.sin(k * np.pi / 2) * v) for k in range(4)]
        base = len(verts)
        verts += [a, b] + ring
        joints += [joint] * 6
        for k in range(4):
            r0, r1 = base + 2 + k, base + 2 + (k + 1) % 4
            tris += [(base, r1, r0), (base + 1, r0, r1)]
    return (np.array(verts, dtype=np.float32).reshape(-1, 3), np.array(tris, dtype=np.uint32).reshape(-1, 3),
            np.array(joints, dtype=np.int64))


class _Blob:
    """The binary buffer: aligned chunks, one bufferView and accessor each."""

    def __init__(self, gltf, pg):
        self.gltf, self.pg, self.data = gltf, pg, bytearray()

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None = None,
            minmax: bool = False) -> int:
        pg = self.pg
        raw = np.ascontiguousarray(array).tobytes()
        while len(self.data) % 4:
            self.data.append(0)
        view = pg.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw), target=target)
        self.data += raw
        self.gltf.bufferViews.append(view)
        count = int(array.shape[0])
        acc = pg.Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=component, count=count,
                          type=kind)
        if minmax:
            flat = array.reshape(count, -1).astype(np.float64)
            acc.min = [float(v) for v in flat.min(axis=0)]
            acc.max = [float(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def build_gltf(motion, scale_cm: float = 1.0, up: str = "y", name: str = "stride"):
    """The :class:`pygltflib.GLTF2` document of :func:`write_glb` (its binary blob set)."""
    import pygltflib as pg

    if motion.n_frames == 0:
        raise ValueError(f"{motion.path or 'motion'}: no frames to write")
    tr = motion_tracks(motion, scale_cm, up)
    t, q = tr["translation"], tr["rotation"]
    J = motion.n_joints
    parents = [int(p) for p in motion.parents]
    ends, end_parents = tr["end_sites"], tr["end_parents"]
    gltf = pg.GLTF2(asset=pg.Asset(generator="stride (pygltflib)", version="2.0"))
    blob = _Blob(gltf, pg)
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    for e, p in enumerate(end_parents):
        children[p].append(J + e)
    for j in range(J):
        gltf.nodes.append(pg.Node(name=motion.joint_names[j], translation=[float(v) for v in t[0, j]],
                                  rotation=[float(v) for v in q[0, j]], children=children[j] or None))
    for e, p in enumerate(end_parents):
        gltf.nodes.append(pg.Node(name=f"{motion.joint_names[p]}_end", translation=[float(v) for v in ends[e]]))
    # skin and stick-figure mesh in the first frame's pose
    world = _world(parents, t[0], q[0])
    inverse_bind = np.linalg.inv(world).transpose(0, 2, 1).astype(np.float32)  # column-major
    ibm = blob.add(inverse_bind.reshape(J, 16), "MAT4", _FLOAT)
    gltf.skins.append(pg.Skin(name=f"{name}_skeleton", joints=list(range(J)), skeleton=0, inverseBindMatrices=ibm))
    verts, tris, vjoints = _bone_mesh(world, parents, ends, end_parents)
    scene_nodes = [0]
    if len(tris):
        jtype, jdtype = (_UBYTE, np.uint8) if J <= 256 else (_USHORT, np.uint16)
        joints4 = np.zeros((len(verts), 4), dtype=jdtype)
        joints4[:, 0] = vjoints
        weights4 = np.zeros((len(verts), 4), dtype=np.float32)
        weights4[:, 0] = 1.0
        attrs = pg.Attributes(POSITION=blob.add(verts, "VEC3", _FLOAT, _ARRAY, minmax=True),
                              JOINTS_0=blob.add(joints4, "VEC4", jtype, _ARRAY),
                              WEIGHTS_0=blob.add(weights4, "VEC4", _FLOAT, _ARRAY))
        indices = blob.add(tris.reshape(-1), "SCALAR", _UINT, _ELEMENTS)
        gltf.materials.append(pg.Material(name="bone", pbrMetallicRoughness=pg.PbrMetallicRoughness(
            baseColorFactor=[0.85, 0.55, 0.2, 1.0], metallicFactor=0.0, roughnessFactor=0.8), doubleSided=True))
        gltf.meshes.append(pg.Mesh(name=f"{name}_bones", primitives=[
            pg.Primitive(attributes=attrs, indices=indices, material=0)]))
        gltf.nodes.append(pg.Node(name=f"{name}_bones", mesh=0, skin=0))
        scene_nodes.append(len(gltf.nodes) - 1)
    gltf.scenes.append(pg.Scene(name=name, nodes=scene_nodes))
    gltf.scene = 0
    # the animation
    F = motion.n_frames
    times = (np.arange(F) * motion.frame_time).astype(np.float32)
    if F > 1:
        time_acc = blob.add(times, "SCALAR", _FLOAT, minmax=True)
        anim = pg.Animation(name=name)
        moving = {0} | {j for j, c in enumerate(motion.channels) if any(x.endswith("position") for x in c)}
        for j in range(J):
            tracks = [("rotation", q[:, j].astype(np.float32), "VEC4")]
            if j in moving:
                tracks.append(("translation", t[:, j].astype(np.float32), "VEC3"))
            for path, values, kind in tracks:
                out = blob.add(values, kind, _FLOAT)
                anim.samplers.append(pg.AnimationSampler(input=time_acc, output=out, interpolation="LINEAR"))
                anim.channels.append(pg.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                         target=pg.AnimationChannelTarget(node=j, path=path)))
        gltf.animations.append(anim)
    gltf.buffers.append(pg.Buffer(byteLength=len(blob.data)))
    gltf.set_binary_blob(bytes(blob.data))
    return gltf


def write_glb(motion, path: str | os.PathLike, scale_cm: float = 1.0, up: str = "y") -> Path:
    """Write ``motion`` as a binary glTF 2.0 file (see the module doc), atomically.

    Args:
        scale_cm: centimetres per file unit (:attr:`stride.features.Clip.scale_cm`).
        up: the motion's up axis, ``"y"`` or ``"z"`` (:attr:`stride.features.Clip.up`).
    Raises:
        ValueError: the motion has no frames or non-finite values, or ``path`` is its own file.
    """
    path = Path(path)
    if motion.path is not None and path.resolve() == Path(motion.path).resolve():
        raise FileExistsError(f"{path}: refusing to overwrite the file this motion was read from")
    if not np.isfinite(motion.channel_values).all():
        raise ValueError(f"{path}: cannot write non-finite channel values")
    gltf = build_gltf(motion, scale_cm, up, name=path.stem or "stride")
    return atomic_write(path, lambda tmp: gltf.save_binary(str(tmp)))


def read_glb_animation(path: str | os.PathLike) -> dict:
    """Node names, parents and the sampled animation of a ``.glb`` written by :func:`write_glb`,
    read back with pygltflib: ``{"names", "parents", "times", "translation" (F, N, 3),
    "rotation" (F, N, 4)}`` (nodes without a channel keep their rest values); for tests."""
    import pygltflib as pg

    gltf = pg.GLTF2().load(str(path))
    blob = gltf.binary_blob()

    def data(i):
        acc = gltf.accessors[i]
        view = gltf.bufferViews[acc.bufferView]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
        dtype = {_FLOAT: np.float32, _UBYTE: np.uint8, _USHORT: np.uint16, _UINT: np.uint32}[acc.componentType]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        return np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start).reshape(acc.count, width)

    N = len(gltf.nodes)
    parents = [-1] * N
    for i, n in enumerate(gltf.nodes):
        for c in n.children or []:
            parents[c] = i
    anim = gltf.animations[0]
    times = data(anim.samplers[0].input)[:, 0]
    F = len(times)
    t = np.array([n.translation or [0.0, 0.0, 0.0] for n in gltf.nodes], dtype=np.float64)[None].repeat(F, 0)
    r = np.array([n.rotation or [0.0, 0.0, 0.0, 1.0] for n in gltf.nodes], dtype=np.float64)[None].repeat(F, 0)
    for ch in anim.channels:
        values = data(anim.samplers[ch.sampler].output)
        (t if ch.target.path == "translation" else r)[:, ch.target.node] = values
    return {"names": [n.name for n in gltf.nodes], "parents": parents, "times": times, "translation": t,
            "rotation": r, "gltf": gltf}
