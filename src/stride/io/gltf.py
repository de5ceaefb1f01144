"""glTF 2.0 output (``stride predict --formats glb``) and input (``.glb``, ``.gltf``, ``.vrma``), with pygltflib.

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

:func:`read_gltf` reads any glTF 2.0 animation as a :class:`GLTFMotion` (binary ``.glb`` or
``.vrma``, VRM Animation, recognised by its header whatever the suffix; JSON ``.gltf`` with data
URIs or buffer files beside it):

* the animation: the first one in the file;
* the skeleton: the joints of the skin the animation moves most (the first skin on ties) and
  their ancestors; without a skin (VRMA), the animated nodes and their ancestors; both with the
  descendants that are not meshes or cameras (stride's own ``<joint>_end`` nodes, finger tips).
  Several top nodes: the tree holding most of the animated joints.  Depth-first, parents first;
* sampling: at :func:`keyframe_rate` of the first channel's key times, from the earliest to the
  latest key of all channels; LINEAR (slerp for rotations), STEP and CUBICSPLINE as glTF says
  (:func:`sample`); nodes without a channel keep their rest TRS or ``matrix``; sparse accessors
  and normalised integer outputs are read, morph weight channels ignored;
* world = parent @ T @ R @ S, then :func:`stride.io.world.motion_fields_from_world`, shared with
  the FBX reader: leaves that never move become End Sites (a skin's joints stay joints),
  ``Zrotation Xrotation Yrotation`` on every joint, positions on the root and on every joint whose
  translation moves; node names made BVH-safe and distinct, unnamed nodes ``node<i>``;
* units and axes: glTF's metres and Y up (:attr:`GLTFMotion.units`, :attr:`GLTFMotion.up_axis`),
  metres believed only when they make the leg 42–170 cm (:meth:`GLTFMotion.units_for`);
* errors: a :class:`GLTFError` whose message starts with the file's path, never a traceback.

:func:`write_into_source` writes a :class:`GLTFMotion` with a new root (and, cleaned, new legs)
back into a copy of the user's own file: everything else in it is kept (``stride predict
take.glb --formats glb``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stride.geometry import quat_continuous, quat_multiply, quat_to_matrix
from stride.io.atomic import atomic_write
from stride.io.bvh import MAX_ABS_VALUE, BVHError, Motion, read_input_bytes
from stride.io.world import (chain_world, compose_world, motion_fields_from_world, orthonormal, plausible_unit,
                             trs_matrices)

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
    q = quat_continuous(q / np.linalg.norm(q, axis=-1, keepdims=True))
    ends = sorted(motion.end_sites)
    return {"translation": t, "rotation": q,
            "end_sites": np.array([motion.end_sites[j] * m for j in ends]).reshape(-1, 3),
            "end_parents": np.array(ends, dtype=np.int64)}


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

    def view(self, raw: bytes, target: int | None = None) -> int:
        """Append ``raw`` (4-byte aligned) as a new bufferView of buffer 0; its index."""
        while len(self.data) % 4:
            self.data.append(0)
        self.gltf.bufferViews.append(self.pg.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw),
                                                        target=target))
        self.data += raw
        return len(self.gltf.bufferViews) - 1

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None = None,
            minmax: bool = False) -> int:
        view = self.view(np.ascontiguousarray(array).tobytes(), target)
        count = int(array.shape[0])
        acc = self.pg.Accessor(bufferView=view, componentType=component, count=count, type=kind)
        if minmax:
            flat = array.reshape(count, -1).astype(np.float64)
            acc.min = [float(v) for v in flat.min(axis=0)]
            acc.max = [float(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def _add_nodes(gltf, pg, motion, tr: dict) -> None:
    """One node per joint (its first frame's local translation and rotation) and per end site."""
    J, t, q = motion.n_joints, tr["translation"], tr["rotation"]
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(int(p) for p in motion.parents):
        if p >= 0:
            children[p].append(j)
    for e, p in enumerate(tr["end_parents"]):
        children[p].append(J + e)
    for j in range(J):
        gltf.nodes.append(pg.Node(name=motion.joint_names[j], translation=[float(v) for v in t[0, j]],
                                  rotation=[float(v) for v in q[0, j]], children=children[j] or None))
    for p, end in zip(tr["end_parents"], tr["end_sites"]):
        gltf.nodes.append(pg.Node(name=f"{motion.joint_names[p]}_end", translation=[float(v) for v in end]))


def _add_skin_and_mesh(gltf, pg, blob, motion, tr: dict, name: str) -> list[int]:
    """The skin and the stick-figure mesh, bound in the first frame's pose; returns the scene's root nodes."""
    J, parents = motion.n_joints, [int(p) for p in motion.parents]
    t, q = tr["translation"], tr["rotation"]
    world = compose_world(np.concatenate([t[:1], q[:1], np.ones_like(t[:1])], axis=-1), parents)[0]
    inverse_bind = np.linalg.inv(world).transpose(0, 2, 1).astype(np.float32)  # column-major
    ibm = blob.add(inverse_bind.reshape(J, 16), "MAT4", _FLOAT)
    gltf.skins.append(pg.Skin(name=f"{name}_skeleton", joints=list(range(J)), skeleton=0, inverseBindMatrices=ibm))
    verts, tris, vjoints = _bone_mesh(world, parents, tr["end_sites"], tr["end_parents"])
    if not len(tris):
        return [0]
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
    return [0, len(gltf.nodes) - 1]


def _add_animation(gltf, pg, blob, motion, tr: dict, name: str) -> None:
    """Every joint's rotation track and, for the root and the joints with position channels, its
    translation track (linear, one key per frame); nothing for a single frame."""
    F = motion.n_frames
    if F < 2:
        return
    time_acc = blob.add((np.arange(F) * motion.frame_time).astype(np.float32), "SCALAR", _FLOAT, minmax=True)
    anim = pg.Animation(name=name)
    moving = {0} | {j for j, c in enumerate(motion.channels) if any(x.endswith("position") for x in c)}
    for j in range(motion.n_joints):
        tracks = [("rotation", tr["rotation"][:, j].astype(np.float32), "VEC4")]
        if j in moving:
            tracks.append(("translation", tr["translation"][:, j].astype(np.float32), "VEC3"))
        for path, values, kind in tracks:
            out = blob.add(values, kind, _FLOAT)
            anim.samplers.append(pg.AnimationSampler(input=time_acc, output=out, interpolation="LINEAR"))
            anim.channels.append(pg.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                     target=pg.AnimationChannelTarget(node=j, path=path)))
    gltf.animations.append(anim)


def build_gltf(motion, scale_cm: float = 1.0, up: str = "y", name: str = "stride"):
    """The :class:`pygltflib.GLTF2` document of :func:`write_glb` (its binary blob set)."""
    import pygltflib as pg

    if motion.n_frames == 0:
        raise ValueError(f"{motion.path or 'motion'}: no frames to write")
    tr = motion_tracks(motion, scale_cm, up)
    gltf = pg.GLTF2(asset=pg.Asset(generator="stride (pygltflib)", version="2.0"))
    blob = _Blob(gltf, pg)
    _add_nodes(gltf, pg, motion, tr)
    scene_nodes = _add_skin_and_mesh(gltf, pg, blob, motion, tr, name)
    gltf.scenes.append(pg.Scene(name=name, nodes=scene_nodes))
    gltf.scene = 0
    _add_animation(gltf, pg, blob, motion, tr, name)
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
    "rotation" (F, N, 4)}`` (nodes without a channel keep their rest values), its accessors
    decoded by the reader's :meth:`_Document.accessor`; for tests."""
    doc = _load(os.fspath(path))
    gltf, data = doc.gltf, doc.accessor
    parents = _parents_of(doc)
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


# ===================================================================== reading glTF
class GLTFError(BVHError):
    """A glTF file that cannot be read as a motion: the message names the file and what is wrong.

    A :class:`~stride.io.BVHError` (and so a ``ValueError``), so that callers and the command
    line handle every format alike.
    """


@dataclass(eq=False)
class GLTFMotion(Motion):
    """A :class:`~stride.io.Motion` read from a glTF 2.0 file: metres, Y up (glTF's own)."""

    units: str | None = "m"
    """glTF's length unit: metres."""
    up_axis: str = "y"
    """glTF's up axis: always ``"y"``."""
    gltf_info: dict = field(default_factory=dict)
    """What was read: ``generator``, ``animation`` (its name or index), ``animations`` (how many),
    ``skin`` (index or ``None``), ``fps``, ``fps_from``, ``start_s``, ``interpolations``,
    ``ignored_channels``."""
    end_site_names: dict = field(default_factory=dict)
    """Joint index -> name of the glTF node its End Site came from."""
    gltf_nodes: list = field(default_factory=list)
    """The glTF node index of each joint (:func:`write_into_source` writes back there)."""

    def units_for(self, leg_file_units: float) -> str | None:
        """Metres when they make ``leg_file_units`` a human leg (42–170 cm), else ``None``: the
        unit is then detected from the leg length (a rig exported at 100 times its size)."""
        return plausible_unit(self.units, leg_file_units)


COMMON_RATES = (24.0, 25.0, 30.0, 50.0, 60.0, 100.0, 120.0)
"""Frame rates a keyframe spacing within 1 % of is rounded to (:func:`keyframe_rate`)."""
SPARSE_KEYS_FPS = 30.0
"""The rate keys sparser than 24 per second (keyed by hand, not sampled) are sampled at."""
_COMPONENT_DTYPES = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_NORMALISED = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TRS_PATHS = {"translation": (slice(0, 3), 3), "rotation": (slice(3, 7), 4), "scale": (slice(7, 10), 3)}
"""Animated property -> its columns in a ``(..., 10)`` TRS row and its width."""


class _Document:
    """A parsed glTF file: the pygltflib document and its buffers, read when first needed."""

    def __init__(self, name: str, gltf):
        self.name, self.gltf, self._buffers = name, gltf, {}

    def fail(self, problem: str) -> GLTFError:
        """The error to raise: ``problem`` in this file."""
        return GLTFError(self.name, problem)

    def buffer(self, i: int) -> bytes:
        """The bytes of buffer ``i``: the GLB's BIN chunk, a data URI or a file beside the .gltf."""
        if i not in self._buffers:
            self._buffers[i] = self._read_buffer(i)
        return self._buffers[i]

    def _read_buffer(self, i: int) -> bytes:
        import base64
        from urllib.parse import unquote

        buf = self.gltf.buffers[i]
        uri = buf.uri
        if uri is None:
            data = self.gltf.binary_blob() if i == 0 else None
            if data is None:
                raise self.fail(f"buffer {i} has no data (a .glb without its BIN chunk, or a .gltf buffer "
                                "without a uri)")
        elif uri.startswith("data:"):
            head, _, body = uri.partition(",")
            if not head.endswith(";base64"):
                raise self.fail(f"buffer {i}: a data URI that is not base64 ({head[:40]!r})")
            data = base64.b64decode(body)
        else:
            file = Path(self.name).parent / unquote(uri)
            try:
                data = file.read_bytes()
            except OSError as e:
                raise self.fail(f"buffer {i}: cannot read {file} ({e.strerror or e})") from None
        if len(data) < (buf.byteLength or 0):
            raise self.fail(f"buffer {i} is truncated: it holds {len(data)} bytes, the file says {buf.byteLength}")
        return bytes(data)

    def accessor(self, i: int) -> np.ndarray:
        """Accessor ``i`` as float64 ``(count, width)``: strides, normalised integers and sparse
        substitution applied; an accessor without a bufferView is zeros (glTF 2.0, 3.6.2)."""
        acc = self.gltf.accessors[i]
        dtype = np.dtype(_COMPONENT_DTYPES[acc.componentType])
        width, count = _WIDTHS[acc.type], int(acc.count)
        if acc.bufferView is None:
            if count * width > MAX_EMPTY_VALUES:
                raise self.fail(f"accessor {i}: {count:,} elements without data: a corrupt file?")
            out = np.zeros((count, width))
        else:
            out = self._view(acc.bufferView, acc.byteOffset or 0, dtype, count, width, f"accessor {i}")
        if acc.sparse is not None and acc.sparse.count:
            sp = acc.sparse
            idx_dtype = np.dtype(_COMPONENT_DTYPES[sp.indices.componentType])
            idx = self._view(sp.indices.bufferView, sp.indices.byteOffset or 0, idx_dtype, sp.count, 1,
                             f"accessor {i} (sparse indices)")[:, 0].astype(np.int64)
            values = self._view(sp.values.bufferView, sp.values.byteOffset or 0, dtype, sp.count, width,
                                f"accessor {i} (sparse values)")
            if idx.size and (idx.min() < 0 or idx.max() >= count):
                raise self.fail(f"accessor {i}: sparse indices outside its {count} elements")
            out[idx] = values
        if acc.normalized and acc.componentType in _NORMALISED:
            out = np.maximum(out / _NORMALISED[acc.componentType], -1.0)
        return out

    def _view(self, view_index: int, offset: int, dtype: np.dtype, count: int, width: int, what: str) -> np.ndarray:
        view = self.gltf.bufferViews[view_index]
        data = self.buffer(view.buffer)
        item = dtype.itemsize * width
        stride = view.byteStride or item
        start = (view.byteOffset or 0) + offset
        end = start + (stride * (count - 1) + item if count else 0)
        if end > (view.byteOffset or 0) + view.byteLength or end > len(data):
            raise self.fail(f"{what} runs past the end of its data (byte {end} of {len(data)}): a truncated file?")
        arr = np.ndarray((count, width), dtype=dtype, buffer=data, offset=start, strides=(stride, dtype.itemsize))
        return arr.astype(np.float64)


def _load(name: str) -> _Document:
    """Parse ``name`` (binary GLB, whatever its suffix, or JSON glTF) with pygltflib."""
    import json
    import warnings

    import pygltflib as pg

    raw = read_input_bytes(name, GLTFError, "glTF 2.0 (.glb, .gltf or .vrma)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pygltflib warns of unknown chunks and buffer layouts
        if raw[:4] == b"glTF":
            _check_glb(name, raw)
            gltf = pg.GLTF2.load_from_bytes(raw)
        else:
            try:
                doc = json.loads(raw.decode("utf-8-sig"))
            except (UnicodeDecodeError, ValueError) as e:
                raise GLTFError(name, "not a glTF file: neither binary glTF (it would start with 'glTF') "
                                      f"nor JSON ({type(e).__name__}: {str(e)[:80]})") from None
            if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
                raise GLTFError(name, "not a glTF file: JSON without a glTF 'asset'")
            gltf = pg.GLTF2.from_json(json.dumps(doc), infer_missing=True)
    version = str(getattr(gltf.asset, "version", "") or "")
    if not version.startswith("2"):
        raise GLTFError(name, f"glTF version {version or '?'}: stride reads glTF 2.0")
    return _Document(name, gltf)


def _check_glb(name: str, raw: bytes) -> None:
    """Clear errors for a binary glTF that is cut short or not version 2."""
    import struct

    if len(raw) < 20:
        raise GLTFError(name, f"truncated binary glTF: it ends after {len(raw)} bytes, inside the header")
    version, length = struct.unpack_from("<II", raw, 4)
    if version != 2:
        raise GLTFError(name, f"binary glTF version {version}: stride reads glTF 2.0")
    if length > len(raw):
        raise GLTFError(name, f"truncated binary glTF: its header says {length} bytes, the file has {len(raw)}")
    pos = 12
    while pos < length:
        if pos + 8 > length:
            raise GLTFError(name, f"corrupt binary glTF: a chunk header at byte {pos} runs past the end")
        size, kind = struct.unpack_from("<I4s", raw, pos)
        if pos == 12 and kind != b"JSON":
            raise GLTFError(name, "corrupt binary glTF: the first chunk is not JSON")
        if pos + 8 + size > length:
            raise GLTFError(name, f"truncated binary glTF: the {kind.decode('latin-1')!r} chunk at byte {pos} "
                                  f"runs to byte {pos + 8 + size}, the file ends at byte {length}")
        pos += 8 + size


# --------------------------------------------------------------------- skeleton
def _parents_of(doc: _Document) -> list[int]:
    """``(N,)`` parent of every node (-1: a top node), checking the hierarchy is a forest."""
    nodes = doc.gltf.nodes
    N = len(nodes)
    parents = [-1] * N
    for i, n in enumerate(nodes):
        for c in n.children or []:
            if not 0 <= c < N:
                raise doc.fail(f"node {i} lists child {c}, which does not exist")
            if parents[c] != -1 or c == i:
                raise doc.fail(f"node {c} has two parents (or is its own child): not a node hierarchy")
            parents[c] = i
    for i in range(N):  # a cycle would never reach a top node
        j, steps = i, 0
        while j >= 0:
            j, steps = parents[j], steps + 1
            if steps > N:
                raise doc.fail(f"node {i}: its ancestors form a cycle")
    return parents


def _is_joint_node(node) -> bool:
    """Mesh and camera nodes are not joints."""
    return node.mesh is None and node.camera is None


def _skeleton(doc: _Document, animated: set[int]) -> tuple[list[int], list[int], int | None]:
    """The nodes that form the skeleton, in depth-first order from its one root.

    The core is the joints of the skin the animation moves most (the first skin on ties), or,
    without a skin, the animated nodes that are not meshes or cameras; the skeleton is the core,
    its ancestors (needed for the world transforms) and its descendants that are not meshes or
    cameras.  Several top nodes: the tree holding most animated core nodes (then most core nodes).

    Returns:
        ``order`` (glTF node indices), ``parents`` (``(len(order),)`` positions in ``order``,
        -1 for the root) and the index of the skin used (``None`` without a skin).
    """
    gltf = doc.gltf
    parents = _parents_of(doc)
    skins = [k for k, s in enumerate(gltf.skins) if s.joints]
    skin = max(skins, key=lambda k: len(animated & set(gltf.skins[k].joints))) if skins else None  # first of ties
    if skin is not None:
        core = {j for j in gltf.skins[skin].joints if 0 <= j < len(gltf.nodes)}
    else:
        core = {j for j in animated if _is_joint_node(gltf.nodes[j])}
    if not core:
        raise doc.fail("no skeleton: the animation moves only meshes or cameras and the file has no skin")
    keep: set[int] = set()
    for j in core:
        while j >= 0 and j not in keep:
            keep.add(j)
            j = parents[j]
    stack = list(core)
    while stack:
        for c in gltf.nodes[stack.pop()].children or []:
            if c not in keep and _is_joint_node(gltf.nodes[c]):
                keep.add(c)
                stack.append(c)
    tops = [t for t in sorted(keep) if parents[t] < 0]
    trees = [_depth_first(gltf, t, keep) for t in tops]
    order = max(trees, key=lambda t: (len(core & animated & set(t)), len(core & set(t))))
    pos = {j: k for k, j in enumerate(order)}
    return order, [pos.get(parents[j], -1) for j in order], skin


def _depth_first(gltf, top: int, keep: set[int]) -> list[int]:
    out, stack = [], [top]
    while stack:
        j = stack.pop()
        out.append(j)
        stack += [c for c in reversed(gltf.nodes[j].children or []) if c in keep]
    return out


def _rest(doc: _Document, order: list[int]) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Rest transforms of the skeleton's nodes: TRS rows ``(N, 10)`` (translation, quaternion
    x y z w, scale) and, for nodes given by a ``matrix``, that matrix ``(4, 4)`` by position."""
    trs = np.zeros((len(order), 10))
    matrices = {}
    for k, j in enumerate(order):
        n = doc.gltf.nodes[j]
        if n.matrix is not None:
            m = np.array(n.matrix, dtype=np.float64).reshape(4, 4).T  # glTF: column-major
            matrices[k] = m
            trs[k] = _decompose(m)
        else:
            trs[k, :3] = n.translation if n.translation is not None else (0.0, 0.0, 0.0)
            trs[k, 3:7] = n.rotation if n.rotation is not None else (0.0, 0.0, 0.0, 1.0)
            trs[k, 7:] = n.scale if n.scale is not None else (1.0, 1.0, 1.0)
    return trs, matrices


def _decompose(m: np.ndarray) -> np.ndarray:
    """A TRS row ``(10,)`` of an affine matrix ``(4, 4)`` without shear (for an animated node
    whose rest transform is a matrix: glTF forbids it, exporters do it)."""
    from stride.geometry import matrix_to_quat

    s = np.linalg.norm(m[:3, :3], axis=0)
    if np.linalg.det(m[:3, :3]) < 0:
        s[0] = -s[0]
    r = m[:3, :3] / np.where(s == 0, 1.0, s)
    return np.concatenate([m[:3, 3], matrix_to_quat(orthonormal(r)), s])


# --------------------------------------------------------------------- sampling
def keyframe_rate(key_times: np.ndarray) -> float | None:
    """The frame rate of keyframe times ``(K,)`` seconds: the most common spacing (the one most
    spacings are within 0.5 % of), rounded to a :data:`COMMON_RATES` rate when within 1 %, else
    1 / the median spacing; :data:`SPARSE_KEYS_FPS` for keys sparser than 24 per second; ``None``
    for fewer than two distinct times."""
    d = np.sort(np.diff(np.asarray(key_times, dtype=np.float64)))
    d = d[d > 1e-9]
    if not len(d):
        return None
    lo = np.searchsorted(d, d / 1.005, side="left")
    hi = np.searchsorted(d, d * 1.005, side="right")
    k = int(np.argmax(hi - lo))
    rate = 1.0 / float(np.median(d[lo[k]:hi[k]]))
    near = [c for c in COMMON_RATES if abs(rate - c) <= 0.01 * c]
    rate = near[0] if near else 1.0 / float(np.median(d))
    return rate if rate >= COMMON_RATES[0] * 0.99 else SPARSE_KEYS_FPS


def sample(times: np.ndarray, key_times: np.ndarray, values: np.ndarray, interpolation: str,
           rotation: bool = False) -> np.ndarray:
    """Values ``(F, C)`` of a glTF sampler at ``times`` ``(F,)`` seconds.

    ``key_times`` ``(K,)`` ascending; ``values`` ``(K, C)``, or ``(3K, C)`` in-tangent, value,
    out-tangent triples for ``CUBICSPLINE``.  ``LINEAR`` lerps (rotations: slerp, shortest
    path), ``STEP`` holds each key until the next, ``CUBICSPLINE`` is the cubic Hermite spline
    of glTF 2.0 (appendix C) with tangents scaled by the key spacing.  ``rotation``: the
    values are quaternions (x, y, z, w), normalised.  Before the first key and after the last
    the first and last values hold.  A time within 1e-4 s of a key counts as that key's (float32
    key times).
    """
    from stride.geometry import slerp

    cubic = interpolation == "CUBICSPLINE"
    v = values[1::3] if cubic else values
    if rotation:
        v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    K = len(key_times)
    if K == 1:
        return np.repeat(v[:1], len(times), axis=0)
    i = np.clip(np.searchsorted(key_times, times + 1e-4, side="right") - 1, 0, K - 2)
    t0, t1 = key_times[i], key_times[i + 1]
    dt = t1 - t0
    s = np.clip((times - t0) / np.where(dt > 0, dt, 1.0), 0.0, 1.0)
    if interpolation == "STEP":
        return np.where((times + 1e-4 >= t1)[:, None], v[i + 1], v[i])
    if not cubic:
        return slerp(v[i], v[i + 1], s) if rotation else v[i] + (v[i + 1] - v[i]) * s[:, None]
    a, b = values[0::3], values[2::3]
    s2, s3 = s * s, s * s * s
    h = [2 * s3 - 3 * s2 + 1, (s3 - 2 * s2 + s) * dt, -2 * s3 + 3 * s2, (s3 - s2) * dt]
    out = h[0][:, None] * v[i] + h[1][:, None] * b[i] + h[2][:, None] * v[i + 1] + h[3][:, None] * a[i + 1]
    return out / np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-12) if rotation else out


def _targets(anim, n_nodes: int) -> set[int]:
    """The nodes whose translation, rotation or scale ``anim`` moves."""
    return {ch.target.node for ch in anim.channels if ch.target is not None and ch.target.path in _TRS_PATHS
            and isinstance(ch.target.node, int) and 0 <= ch.target.node < n_nodes}


def _tracks(doc: _Document, anim, nodes: set[int]) -> tuple[list[tuple], int]:
    """``(node, path, key_times (K,), values, interpolation)`` of every channel of ``anim`` that
    moves a node of ``nodes`` (translation, rotation, scale), checked, and how many were ignored
    (morph weights, other nodes, pointers of extensions)."""
    tracks, ignored = [], 0
    for c, ch in enumerate(anim.channels):
        target = ch.target
        if target is None or target.node not in nodes or target.path not in _TRS_PATHS:
            ignored += 1
            continue
        sampler = anim.samplers[ch.sampler]
        interp = sampler.interpolation or "LINEAR"
        if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise doc.fail(f"animation channel {c}: unknown interpolation {interp!r}")
        key_t = doc.accessor(sampler.input)[:, 0]
        values = doc.accessor(sampler.output)
        width = _TRS_PATHS[target.path][1]
        per_key = 3 if interp == "CUBICSPLINE" else 1
        if len(key_t) == 0 or values.shape != (per_key * len(key_t), width):
            raise doc.fail(f"animation channel {c} ({target.path} of node {target.node}): {len(key_t)} key "
                           f"times but {values.shape[0]} values of width {values.shape[1]}")
        if not (np.isfinite(key_t).all() and np.isfinite(values).all()):
            raise doc.fail(f"animation channel {c} ({target.path} of node {target.node}): NaN or infinite values")
        if np.any(np.diff(key_t) < 0):
            raise doc.fail(f"animation channel {c}: key times are not in increasing order")
        tracks.append((target.node, target.path, key_t, values, interp))
    return tracks, ignored


MAX_SAMPLES = 15_000_000
"""Frames × skeleton nodes read at most (the world matrices take 128 bytes each: about 2 GB; 70
minutes at 60 fps of a 60-node rig); more is a corrupt file or a take to split."""
MAX_EMPTY_VALUES = 1 << 24
"""Values an accessor without data (all zeros) may hold at most; more is a corrupt file."""


def _frame_times(doc: _Document, tracks: list[tuple], nodes: int) -> tuple[np.ndarray, float, str]:
    """Sample times ``(F,)`` s from the earliest to the latest key (the span rounded to whole
    frames; a last sample just past the last key holds its value), the rate
    (:func:`keyframe_rate` of the first channel, or of the first with two keys), and where it
    came from; at most :data:`MAX_SAMPLES` frames × ``nodes`` (the skeleton's)."""
    start = min(float(t[2][0]) for t in tracks)
    end = max(float(t[2][-1]) for t in tracks)
    rates = [(k, r) for k, r in enumerate(keyframe_rate(t[2]) for t in tracks) if r is not None]
    if not rates:
        rate, source = SPARSE_KEYS_FPS, "no channel has two keys"
    else:
        k, rate = rates[0]
        source = f"keyframe spacing of channel {k}"
    span = (end - start) * rate
    if (span + 1) * nodes > MAX_SAMPLES:
        raise doc.fail(f"the animation's keys span {end - start:g} s ({span + 1:.0f} frames at {rate:g} fps of "
                       f"{nodes} nodes): more than stride reads at once ({MAX_SAMPLES:,} frames × nodes); "
                       "split the take")
    F = int(np.floor(span + 0.5)) + 1
    return start + np.arange(F) / rate, rate, source


def _evaluate(doc: _Document, order: list[int], parents: list[int], tracks: list[tuple],
              times: np.ndarray) -> np.ndarray:
    """World matrices ``(F, N, 4, 4)`` (metres) of the skeleton's nodes ``order`` at ``times``
    ``(F,)``: the rest transforms with the animated properties sampled in, parent @ T @ R @ S."""
    pos = {j: k for k, j in enumerate(order)}
    rest, matrices = _rest(doc, order)
    if not np.isfinite(rest).all():
        raise doc.fail("NaN or infinite rest transforms in the skeleton's nodes")
    trs = np.repeat(rest[None], len(times), axis=0)
    for node, prop, key_t, values, interp in tracks:
        trs[:, pos[node], _TRS_PATHS[prop][0]] = sample(times, key_t, values, interp, rotation=prop == "rotation")
    local = trs_matrices(trs)
    animated = {pos[t[0]] for t in tracks}
    for k, m in matrices.items():
        if k not in animated:  # a matrix node that is not animated: its matrix as it is (shear too)
            local[:, k] = m
    world = chain_world(local, parents)
    if not np.isfinite(world).all():
        raise doc.fail("NaN or infinite node transforms after evaluating the animation (a zero quaternion?)")
    if np.abs(world).max() > MAX_ABS_VALUE:
        raise doc.fail(f"node transforms of magnitude {np.abs(world).max():.3g}: expected magnitudes up to "
                       f"{MAX_ABS_VALUE:g} (metres, scales)")
    return world


def read_gltf(path: str | os.PathLike) -> GLTFMotion:
    """Read the skeleton and its animation from a glTF 2.0 file (``.glb``, ``.gltf``, ``.vrma``).

    * the animation: the first one in the file (others are counted in :attr:`GLTFMotion.gltf_info`);
    * the skeleton: :func:`_skeleton` (a skin's joints and their ancestors, or the animated nodes,
      plus descendants that are not meshes or cameras), parents before children, one root;
    * sampled at :func:`keyframe_rate` of the first channel, from the earliest to the latest key,
      with each sampler's interpolation (:func:`sample`); nodes without a channel keep their rest
      transform (TRS or ``matrix``); world = parent @ T @ R @ S;
    * then :func:`stride.io.world.motion_fields_from_world`: leaves that never move become End
      Sites (a skin's joints stay joints), ``Zrotation Xrotation Yrotation`` everywhere, positions
      on the root and every joint whose translation moves; metres, Y up.

    Raises:
        GLTFError: the file cannot be read, is not glTF 2.0, is truncated or corrupt, has no
            animation, no nodes or NaN values; the message starts with the file's path.
    """
    name = os.fspath(path)
    try:
        with np.errstate(all="ignore"):  # a malformed file's NaN are caught by name below, not warned of
            return _read_gltf(name)
    except GLTFError:
        raise
    except (ImportError, MemoryError):
        raise
    except Exception as e:  # noqa: BLE001  (a malformed document: wrong types, indices out of range, ...)
        raise GLTFError(name, f"corrupt glTF: {type(e).__name__}: {e}") from None


@dataclass
class _Scene:
    """A glTF file's skeleton and first animation as :func:`read_gltf` evaluates them: the nodes
    ``order`` (glTF indices, parents first) with ``parents`` (positions in ``order``), the sample
    ``times`` ``(F,)`` s and the nodes' ``world`` matrices ``(F, N, 4, 4)`` there (metres)."""

    doc: _Document
    order: list[int]
    parents: list[int]
    skin: int | None
    tracks: list[tuple]
    ignored: int
    times: np.ndarray
    rate: float
    rate_from: str
    world: np.ndarray


def _scene(name: str) -> _Scene:
    """Load and evaluate ``name`` (see :func:`read_gltf`)."""
    doc = _load(name)
    gltf = doc.gltf
    if not gltf.nodes:
        raise doc.fail("no nodes: the file holds no node hierarchy to animate")
    if not gltf.animations:
        raise doc.fail("no animation: stride needs a motion, not a still model")
    anim = gltf.animations[0]  # the first; gltf_info counts the others
    targets = _targets(anim, len(gltf.nodes))
    if not targets:
        raise doc.fail("the animation moves no node (only morph weights or extension targets): "
                       "stride needs a skeleton's motion")
    order, parents, skin = _skeleton(doc, targets)
    tracks, ignored = _tracks(doc, anim, set(order))
    if not tracks:
        raise doc.fail("the animation moves none of the skin's joints or their ancestors")
    times, rate, rate_from = _frame_times(doc, tracks, len(order))
    world = _evaluate(doc, order, parents, tracks, times)
    return _Scene(doc, order, parents, skin, tracks, ignored, times, rate, rate_from, world)


def _read_gltf(name: str) -> GLTFMotion:
    return _motion_of(_scene(name))


def _motion_of(sc: _Scene) -> GLTFMotion:
    """The :class:`GLTFMotion` of an evaluated scene (:func:`read_gltf`)."""
    name = sc.doc.name
    gltf = sc.doc.gltf
    pos = {j: k for k, j in enumerate(sc.order)}
    names = [gltf.nodes[j].name or f"node{j}" for j in sc.order]
    skin_joints = set(gltf.skins[sc.skin].joints) & set(sc.order) if sc.skin is not None else set()
    fields = motion_fields_from_world(names, sc.parents, sc.world, keep_joints={pos[j] for j in skin_joints})
    anim = gltf.animations[0]
    info = {"generator": getattr(gltf.asset, "generator", None), "animation": anim.name or 0,
            "animations": len(gltf.animations), "skin": sc.skin, "fps": sc.rate,
            "fps_from": sc.rate_from, "start_s": float(sc.times[0]),
            "interpolations": sorted({t[4] for t in sc.tracks}), "ignored_channels": sc.ignored}
    nodes = [sc.order[k] for k in fields.pop("joint_nodes")]
    return GLTFMotion(**fields, frame_time=1.0 / sc.rate, path=name, gltf_info=info, gltf_nodes=nodes)


# ===================================================================== writing back into the source
_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".webp": "image/webp",
         ".ktx2": "image/ktx2"}


def write_into_source(motion: GLTFMotion, path: str | os.PathLike) -> Path:
    """The glTF file ``motion`` was read from, written to ``path`` (binary ``.glb``) with the motion of
    every joint whose channels ``motion`` changed (the predicted root; with ``--clean-feet`` also the
    legs): meshes, skins, materials, textures and every other animation channel are the file's own.

    The changed joints get LINEAR translation and rotation samplers at the times the file was read at
    (``gltf_info["start_s"]`` + frame / fps), in place of their channels in the first animation; the
    local transforms are taken through the parents' world transforms, so a scaled armature node
    keeps its scale.  External buffers and images are packed into the one binary chunk.

    Raises:
        GLTFError: the source cannot be read again, or ``motion`` no longer matches it.
    """
    import pygltflib as pg

    path = Path(path)
    if Path(motion.path).resolve() == path.resolve():
        raise FileExistsError(f"{path}: refusing to overwrite the file this motion was read from")
    sc = _scene(motion.path)
    changed = _changed_nodes(motion, _motion_of(sc), sc)
    local = _new_local_transforms(motion, sc, changed)
    gltf = sc.doc.gltf
    blob = _Blob(gltf, pg)
    _pack_buffers(sc.doc, blob)
    times = blob.add(sc.times.astype(np.float32), "SCALAR", _FLOAT, minmax=True)
    anim = gltf.animations[0]
    for k, (t, q) in local.items():
        for prop, values, kind in (("translation", t, "VEC3"), ("rotation", q, "VEC4")):
            out = blob.add(values.astype(np.float32), kind, _FLOAT)
            anim.samplers.append(pg.AnimationSampler(input=times, output=out, interpolation="LINEAR"))
            anim.channels = [c for c in anim.channels if not (c.target and c.target.node == sc.order[k]
                                                               and c.target.path == prop)]
            anim.channels.append(pg.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                     target=pg.AnimationChannelTarget(node=sc.order[k], path=prop)))
    gltf.buffers = [pg.Buffer(byteLength=len(blob.data))]
    gltf.set_binary_blob(bytes(blob.data))
    return atomic_write(path, lambda tmp: gltf.save_binary(str(tmp)))


def _changed_nodes(motion: GLTFMotion, original: GLTFMotion, sc: _Scene) -> list[int]:
    """Positions in ``sc.order`` of the joints whose channel values ``motion`` changed."""
    if (motion.joint_names != original.joint_names or motion.channels != original.channels
            or motion.channel_values.shape != original.channel_values.shape):
        raise GLTFError(motion.path, "the motion no longer has the file's joints and frames: cannot write it back")
    pos = {j: k for k, j in enumerate(sc.order)}
    col = np.cumsum([0] + [len(c) for c in motion.channels])
    diff = np.abs(motion.channel_values - original.channel_values) > 1e-9
    return [pos[motion.gltf_nodes[j]] for j in range(motion.n_joints) if diff[:, col[j]:col[j + 1]].any()]


def _new_local_transforms(motion: GLTFMotion, sc: _Scene, changed: list[int]) -> dict:
    """Per changed node (position in ``sc.order``): its new local translation ``(F, 3)`` and rotation
    ``(F, 4)`` (x, y, z, w; sign-continuous) under its parent's new world transform, its own world
    scale kept; the nodes below a changed one follow it with their own local transforms."""
    from stride.geometry import matrix_to_quat

    joint_of = {n: j for j, n in enumerate(motion.gltf_nodes)}
    g_pos, g_rot = motion.global_positions(), quat_to_matrix(motion.global_rotations())
    world, moved = sc.world.copy(), set()
    for k, p in enumerate(sc.parents):  # parents first
        if k in changed:
            j = joint_of[sc.order[k]]
            scale = np.linalg.norm(sc.world[:, k, :3, :3], axis=-2)  # (F, 3) the node's world scale
            world[:, k, :3, :3] = g_rot[:, j] * scale[:, None, :]
            world[:, k, :3, 3] = g_pos[:, j]
            moved.add(k)
        elif p in moved:
            world[:, k] = world[:, p] @ np.linalg.solve(sc.world[:, p], sc.world[:, k])
            moved.add(k)
    out = {}
    for k in changed:
        p = sc.parents[k]
        local = np.linalg.solve(world[:, p], world[:, k]) if p >= 0 else world[:, k]
        out[k] = (local[:, :3, 3], quat_continuous(matrix_to_quat(orthonormal(local[:, :3, :3]))))
    return out


def _pack_buffers(doc: _Document, blob: _Blob) -> None:
    """Every buffer of ``doc`` into ``blob`` (4-byte aligned), the buffer views pointed at it, and
    images given by a file or data URI moved into buffer views (the output may go elsewhere)."""
    import base64
    from urllib.parse import unquote

    gltf = doc.gltf
    start = []
    for i in range(len(gltf.buffers)):
        while len(blob.data) % 4:
            blob.data.append(0)
        start.append(len(blob.data))
        blob.data += doc.buffer(i)
    for view in gltf.bufferViews:
        view.byteOffset, view.buffer = (view.byteOffset or 0) + start[view.buffer], 0
    for image in gltf.images or []:
        if image.uri is None:
            continue
        if image.uri.startswith("data:"):
            head, _, body = image.uri.partition(",")
            data, mime = base64.b64decode(body), head[5:].split(";")[0]
        else:
            file = Path(doc.name).parent / unquote(image.uri)
            try:
                data = file.read_bytes()
            except OSError as e:
                raise doc.fail(f"image {image.uri!r}: cannot read {file} ({e.strerror or e})") from None
            mime = _MIME.get(file.suffix.lower(), "application/octet-stream")
        image.bufferView = blob.view(data)
        image.uri, image.mimeType = None, image.mimeType or mime
