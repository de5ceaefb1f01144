"""FBX input through `ufbx <https://github.com/ufbx/ufbx>`_ (PyPI ``ufbx``): binary and ASCII FBX.

:func:`read_fbx` gives the same :class:`~stride.io.Motion` the BVH reader gives (an
:class:`FBXMotion`, which adds what the file's settings state), so rig mapping, features,
prediction, evaluation and the BVH/glTF writers work unchanged:

* the skeleton is every bone (``LimbNode``) node and its ancestors below the scene root; bones
  without children whose transform never changes become End Sites of their parent;
* the animation is sampled at the file's own frame rate (``GlobalSettings/TimeMode``), from the
  start to the end of the default take, with ufbx's own evaluation (pivots, pre/post-rotations,
  inherit modes, unit and axis scale on the armature node all included): each joint's world
  transform is ufbx's ``node_to_world``; the Motion's local rotations and offsets are derived
  from those world transforms, so its forward kinematics gives back ufbx's world positions
  (tested on every frame of the shared FBX clips);
* axes: ufbx converts the scene to right-handed Y up (the FBX file states its own axes, which
  :attr:`FBXMotion.fbx_settings` keeps), so :attr:`FBXMotion.up_axis` is always ``"y"``;
* units: the unit the file states (``UnitScaleFactor``) is kept as the Motion's length unit
  and offered to :func:`stride.features.load_clip` through :meth:`FBXMotion.units_for`, which
  accepts it only when it makes the leg a human's (42–170 cm): exporters often state a unit the
  numbers do not follow (the shared CMU FBX files say centimetres for a skeleton 17 times
  human size), and then the unit is detected from the leg length as for BVH.

Joints get three rotation channels (``Zrotation Xrotation Yrotation``); the root, and any
joint whose translation in its parent changes over the clip, also get position channels (the
conversion from world transforms to a Motion is :func:`stride.io.world.motion_fields_from_world`,
which the glTF reader shares).

ufbx runs in a short-lived child process (:data:`_CHILD`). Its Python binding (0.0.5, the
current release) returns the element objects it caches without a new reference
(``Element_from`` in its ``prelude.h``): freeing a scene whose nodes were looked at crashes
the interpreter (a segfault in the garbage collector).  The child gives every element the
missing reference, never frees anything, disables the collector and leaves with
``os._exit``; a file that makes ufbx crash gives an :class:`FBXError` naming it instead of
taking stride down.  World transforms are composed from ufbx's evaluated local transforms
(``evaluate_transform``: pivots, pre/post-rotations and the axis conversion included; inherit
modes other than normal are compensated by ufbx at load time) and checked in the child against
ufbx's own ``evaluate_scene`` world matrices on the first and last frame.
"""
from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass, field

import numpy as np

from stride.io.bvh import BVHError, Motion, read_input_bytes
from stride.io.world import NAMED_UNITS_CM, compose_world, motion_fields_from_world, plausible_unit

_AXIS_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z", "unknown")


class FBXError(BVHError):
    """An FBX file that cannot be read: the message names the file and what is wrong.

    A :class:`~stride.io.BVHError` (and so a ``ValueError``), so that callers and the command
    line handle both formats alike.
    """


@dataclass(eq=False)
class FBXMotion(Motion):
    """A :class:`~stride.io.Motion` read from an FBX file, Y up, in the file's stated unit."""

    units: str | None = None
    """The length unit the file's settings state (a :data:`stride.skeleton.UNITS_CM` name)."""
    up_axis: str = "y"
    """Always ``"y"``: ufbx converted the file's own axes (kept in :attr:`fbx_settings`)."""
    fbx_settings: dict = field(default_factory=dict)
    """What the file states: ``unit_meters``, ``up``, ``front``, ``fps``, ``creator``, ``version``, ``format``."""
    end_site_names: dict = field(default_factory=dict)
    """Joint index -> name of the FBX node its End Site came from."""

    def units_for(self, leg_file_units: float) -> str | None:
        """The stated unit when it makes ``leg_file_units`` a human leg (else ``None``: detect it)."""
        return plausible_unit(self.units, leg_file_units)


# --------------------------------------------------------------------- the ufbx child
_CHILD = r"""
import gc, json, os, sys
gc.disable()
def fail(kind, message, code=3):
    sys.stderr.write(json.dumps({"kind": kind, "message": message}))
    sys.stderr.flush()
    os._exit(code)
try:
    import ctypes, io, math
    import numpy as np
    import ufbx
except ImportError as e:
    fail("ImportError", f"reading FBX needs the 'ufbx' package ({e}): pip install ufbx")
_inc = ctypes.pythonapi.Py_IncRef
_inc.argtypes = [ctypes.py_object]
def own(x):  # the reference ufbx 0.0.5's Element_from forgets
    if x is not None:
        _inc(x)
    return x
mode, path = sys.argv[1], sys.argv[2]
opts = dict(target_axes=ufbx.axes_right_handed_y_up, ignore_geometry=True, ignore_embedded=True,
            load_external_files=False, inherit_mode_handling=ufbx.InheritModeHandling.COMPENSATE)
NAMED_CM = (1.0, 100.0, 0.1, 2.54)
def load(extra):
    try:
        return ufbx.load_file(path, **opts, **extra)
    except ufbx.UfbxError as e:
        fail(type(e).__name__, str(e).strip() or type(e).__name__)
scene = load({})
st = scene.settings
unit_m = float(st.unit_meters)
if not any(math.isclose(unit_m * 100.0, u, rel_tol=1e-6) for u in NAMED_CM):
    scene = load({"target_unit_meters": 0.01})
    st = scene.settings
meta = scene.metadata
axes = st.axes
info = {"fps": float(st.frames_per_second), "unit_meters": unit_m,
        "loaded_unit_meters": float(st.unit_meters), "up": int(axes.up), "front": int(axes.front),
        "creator": str(meta.creator), "version": int(meta.version), "ascii": bool(meta.ascii)}
N = len(scene.nodes)
nodes = [own(scene.nodes[i]) for i in range(N)]
index = {n.typed_id: i for i, n in enumerate(nodes)}
parents = []
for n in nodes:
    p = own(n.parent)
    parents.append(-1 if p is None else index[p.typed_id])
children = []
for n in nodes:
    kids = n.children
    children.append([index[own(kids[k]).typed_id] for k in range(len(kids))])
info.update(names=[str(n.name) for n in nodes], parents=parents, children=children,
            bone=[int(n.attrib_type) == int(ufbx.ElementType.BONE) for n in nodes],
            root=[bool(n.is_root) for n in nodes])
fps = info["fps"]
if not (math.isfinite(fps) and fps > 0):
    fail("FrameRate", f"the file states no usable frame rate ({fps!r})")
anim = scene.anim
t0, t1 = float(anim.time_begin), float(anim.time_end)
F = int(math.floor(max(t1 - t0, 0.0) * fps + 1e-6)) + 1
info["t0"] = t0
out = io.BytesIO()
if mode == "world":  # ufbx's own world matrices, every node, every frame (tests)
    W = np.zeros((F, N, 3, 4))
    for k in range(F):
        ev = ufbx.evaluate_scene(scene, anim, t0 + k / fps)
        en = ev.nodes
        for i in range(N):
            W[k, i] = np.array(own(en[i]).node_to_world).T
    np.save(out, W)
else:  # local transforms (translation, rotation xyzw, scale) of every node, every frame
    trs = np.zeros((F, N, 10))
    for k in range(F):
        t = t0 + k / fps
        for i, n in enumerate(nodes):
            (tx, ty, tz), (qx, qy, qz, qw), (sx, sy, sz) = ufbx.evaluate_transform(anim, n, t)
            trs[k, i] = (tx, ty, tz, qx, qy, qz, qw, sx, sy, sz)
    checks = {}
    for k in sorted({0, F - 1}):
        ev = ufbx.evaluate_scene(scene, anim, t0 + k / fps)
        en = ev.nodes
        checks[k] = [np.array(own(en[i]).node_to_world).T.tolist() for i in range(N)]
    info["checks"] = checks
    np.save(out, trs)
head = json.dumps(info).encode()
sys.stdout.buffer.write(len(head).to_bytes(8, "little") + head + out.getvalue())
sys.stdout.flush()
os._exit(0)
"""

_HINTS = {"UnsupportedVersionError": "not an FBX file, or an FBX version ufbx does not read",
          "UnrecognizedFileFormatError": "not an FBX file", "EmptyFileError": "the file is empty",
          "TruncatedFileError": "the file is truncated"}


def _run_child(name: str, mode: str) -> tuple[dict, np.ndarray]:
    import io
    import json
    import subprocess
    import sys

    try:
        proc = subprocess.run([sys.executable, "-c", _CHILD, mode, os.path.abspath(name)],
                              capture_output=True, timeout=900)
    except subprocess.TimeoutExpired:
        raise FBXError(name, "ufbx took more than 15 minutes to read the file") from None
    if proc.returncode != 0:
        try:
            err = json.loads(proc.stderr.decode("utf-8", "replace"))
        except ValueError:
            err = None
        if err and err.get("kind") == "ImportError":
            raise ImportError(err["message"])
        if err:
            what = err["message"]
            hint = _HINTS.get(err["kind"], "the file is corrupt or truncated")
            if "not an fbx" in what.lower():
                hint = "expected a binary or ASCII FBX file"
            raise FBXError(name, f"cannot read FBX: {what} ({hint})")
        raise FBXError(name, f"cannot read FBX: ufbx stopped with exit status {proc.returncode} "
                             "(the file is probably corrupt or truncated)")
    raw = proc.stdout
    n = int.from_bytes(raw[:8], "little")
    info = json.loads(raw[8:8 + n])
    return info, np.load(io.BytesIO(raw[8 + n:]))


# --------------------------------------------------------------------- reading
def _check_binary(name: str, raw: bytes) -> None:
    """Clear errors for binary FBX files that are cut short (ufbx says only 'Failed to load')."""
    magic = b"Kaydara FBX Binary  \x00"
    if not raw.startswith(magic):
        if raw[:len(magic)] == magic[:len(raw)]:
            raise FBXError(name, f"truncated FBX file: it ends after {len(raw)} bytes, inside the header")
        return  # ASCII FBX or not FBX at all: ufbx says which
    if len(raw) < 27:
        raise FBXError(name, f"truncated FBX file: it ends after {len(raw)} bytes, inside the header")
    version = struct.unpack_from("<I", raw, 23)[0]
    wide = version >= 7500
    head = 25 if wide else 13
    pos = 27
    while True:
        if pos + head > len(raw):
            raise FBXError(name, f"truncated FBX file (version {version}): it ends at byte {len(raw)}, "
                                 f"inside the record that starts at byte {pos}")
        end = struct.unpack_from("<Q" if wide else "<I", raw, pos)[0]
        if end == 0:
            return
        if end > len(raw):
            name_len = raw[pos + head - 1]
            rec = raw[pos + head:pos + head + name_len].decode("latin-1", "replace")
            raise FBXError(name, f"truncated FBX file (version {version}): its {rec!r} section runs to byte "
                                 f"{end} but the file ends at byte {len(raw)}")
        if end <= pos:
            raise FBXError(name, f"corrupt FBX file: the record at byte {pos} ends before it starts")
        pos = end


def _precheck(path) -> str:
    name = os.fspath(path)
    raw = read_input_bytes(name, FBXError, "an FBX file")
    _check_binary(name, raw)
    return name


def _axis(a) -> str:
    return _AXIS_NAMES[int(a)] if 0 <= int(a) < len(_AXIS_NAMES) else "unknown"


def _check_world(name: str, world: np.ndarray, checks: dict) -> None:
    """Refuse a file whose world transforms (``world`` (F, N, 4, 4), composed from the local ones)
    differ from ufbx's own on the frames of ``checks`` (``{frame: (N, 3, 4)}``)."""
    for k, ref in checks.items():
        k = int(k)
        err = float(np.abs(world[k, :, :3, :] - np.array(ref)).max())
        scale = max(1.0, float(np.abs(world[k, :, :3, 3]).max()))
        if not err <= 1e-9 * scale:
            raise FBXError(name, f"stride cannot reproduce ufbx's world transforms of this file (frame {k}: "
                                 f"off by {err:g}); an inherit mode or constraint it does not model?")


def _skeleton_nodes(bones: list[int], parents: list[int], children: list[list[int]], is_root: list[bool]) -> list[int]:
    """The skeleton's nodes, each after its parent: the bones and their ancestors below the scene root
    (``is_root``), the tree holding most bones if there are several."""
    keep = set()
    for b in bones:
        j = b
        while j >= 0 and not is_root[j]:
            keep.add(j)
            j = parents[j]
    bone_set = set(bones)

    def subtree(j):
        out = [j]
        for c in children[j]:
            if c in keep:
                out += subtree(c)
        return out

    trees = [subtree(t) for t in sorted(keep) if parents[t] not in keep]
    return max(trees, key=lambda t: sum(j in bone_set for j in t))


def read_fbx(path: str | os.PathLike) -> FBXMotion:
    """Read the skeleton and its animation from a binary or ASCII FBX file.

    Raises:
        FBXError: the file cannot be read, is not FBX, is truncated or corrupt, or holds no
            skeleton; the message names the file.
    """
    name = _precheck(path)
    info, trs = _run_child(name, "motion")
    parents, children, names = info["parents"], info["children"], info["names"]
    if any(p >= i for i, p in enumerate(parents)):
        raise FBXError(name, "ufbx listed a node before its parent")  # pragma: no cover
    world = compose_world(trs, parents)
    _check_world(name, world, info["checks"])
    bones = [i for i, b in enumerate(info["bone"]) if b]
    if not bones:
        raise FBXError(name, "no skeleton: the file has no bone (LimbNode) nodes")
    order = _skeleton_nodes(bones, parents, children, info["root"])
    pos_in = {j: r for r, j in enumerate(order)}
    settings = {"fps": info["fps"], "unit_meters": info["unit_meters"], "up": _axis(info["up"]),
                "front": _axis(info["front"]), "creator": info["creator"], "version": info["version"],
                "format": "ascii" if info["ascii"] else "binary", "start_s": info["t0"]}
    loaded_cm = info["loaded_unit_meters"] * 100.0
    units = next(u for u, cm in NAMED_UNITS_CM.items() if math.isclose(loaded_cm, cm, rel_tol=1e-6))
    if not np.isfinite(world).all():
        raise FBXError(name, "non-finite node transforms after evaluating the animation")
    fields = motion_fields_from_world([names[j] for j in order], [pos_in.get(parents[j], -1) for j in order],
                                      world[:, order])
    del fields["joint_nodes"]  # which ufbx node each joint is: FBX is not written back
    return FBXMotion(**fields, frame_time=1.0 / info["fps"], path=name, units=units, up_axis="y",
                     fbx_settings=settings)


def world_positions(path: str | os.PathLike) -> tuple[list[str], np.ndarray]:
    """ufbx's own evaluated world positions (``evaluate_scene`` → ``node_to_world``) of every
    node below the scene root, Y up, in the unit :func:`read_fbx` uses, at the file's frame rate:
    ``(names, (frames, nodes, 3))``.  The reference :func:`read_fbx` is tested against.
    """
    name = _precheck(path)
    info, world = _run_child(name, "world")
    keep = [i for i, r in enumerate(info["root"]) if not r]
    return [info["names"][i] for i in keep], world[:, keep][..., 3]


def settings_report(motion: FBXMotion, clip, units_given: str | None) -> tuple[dict, str | None]:
    """What an FBX file states (unit, axes, rate, creator) and where ``clip``'s unit came from,
    plus a warning when the stated unit was not believed (``stride inspect``)."""
    st = motion.fbx_settings
    stated_leg_cm = clip.leg / clip.scale_cm * NAMED_UNITS_CM[motion.units] if motion.units else None
    if units_given:
        source, warning = "--units", None
    elif clip.units == motion.units:
        source, warning = "the file's settings", None
    else:
        source = "detected from the leg length"
        warning = (f"the file states {motion.units} (UnitScaleFactor {st.get('unit_meters', 0) * 100:g} cm), "
                   f"which would make the leg {stated_leg_cm:.0f} cm; stride detected {clip.units} from the leg "
                   f"length instead (pass --units to choose)")
    report = {"format": f"FBX {st.get('version')} {st.get('format')}", "creator": st.get("creator"),
              "stated_unit": motion.units, "stated_unit_meters": st.get("unit_meters"),
              "stated_up_axis": st.get("up"), "stated_front_axis": st.get("front"),
              "stated_fps": st.get("fps"), "units_from": source}
    return report, warning
