"""Live use over the VMC protocol: ``stride relay`` and ``stride replay``.

The VMC protocol (https://protocol.vmc.info) is OSC over UDP.  A sender (a *Performer*: Virtual
Motion Capture, VSeeFace, Warudo, mocopi's VMC output, ...) sends one OSC bundle per frame with

* ``/VMC/Ext/Root/Pos`` ``name px py pz qx qy qz qw [sx sy sz ox oy oz]`` — the avatar root;
* ``/VMC/Ext/Bone/Pos`` ``name px py pz qx qy qz qw`` per bone — Unity ``HumanBodyBones`` name
  and the bone's *local* position and rotation relative to its parent transform;
* optionally ``/VMC/Ext/T`` ``time`` (sender's clock, s), ``/VMC/Ext/OK``, blend shapes, ...

in Unity's convention: **left-handed, Y up, metres** (a character facing +Z has its right at
+X).  stride's canonical frame is right-handed, Y up, cm, left at +X, so the conversion is a
mirror of the X axis plus a scale: ``p_c = 100 · (−px, py, pz)``; a rotation ``R`` becomes
``M R M`` with ``M = diag(−1, 1, 1)``, i.e. the quaternion ``(qx, qy, qz, qw)`` becomes
``(qx, −qy, −qz, qw)`` (see :func:`unity_to_canonical_quat`).

**Relay** (:class:`VMCRelay`).  Per received frame: forward kinematics over Unity's humanoid
hierarchy from the received local transforms (a missing optional bone — ``Chest``,
``UpperChest``, ``Neck``, ``Shoulder``, ``Toes`` — is skipped: a bone's parent is its nearest
*present* humanoid ancestor) → the 20 canonical joints (:func:`vmc_to_canonical`) → resampled
to the model's 100 Hz by the sender's timestamps → :class:`~stride.streaming.StreamingPredictor`
→ every received frame is forwarded with its ``/VMC/Ext/Root/Pos`` position replaced so that the
avatar's pelvis lands on stride's estimate; everything else (bones, blend shapes, the root's
rotation and scale/offset arguments, unknown messages) is passed through byte for byte.

Delay: with delay D (model frames), frame t's bundle is **held back until stride's estimate of
frame t exists** (D frames later, plus the first window's T−1 frames at the start of a stream or
after a reset), so pose and root stay in sync; the price is D/100 s of added latency.  See
``docs/live.md`` for the robustness rules (gaps, restarts, duplicates, reordering, NaNs).

**Replay** (:class:`VMCReplayer`).  Sends a BVH clip as a live VMC stream: a *position-only*
humanoid whose bones all have identity local rotations and local positions equal to the
world-space offset from their parent, which forward kinematics turns back into the exact joint
positions.
"""
from __future__ import annotations

import gc
import heapq
import ipaddress
import logging
import math
import socket
import sys
import threading
import time
from array import array
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle import ParseError as BundleParseError
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message import ParseError as MessageParseError
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.parsing import osc_types

from . import skeleton as sk
from .body import LUMBAR_FRACTION, leg_length
from .skeleton import _points_on_curve
from .streaming import DEFAULT_DELAY, DEFAULT_STRIDE, StreamingPredictor

log = logging.getLogger("stride.live")

VMC_PORT = 39539
"""The VMC protocol's default port (where a Marionette — the receiving app — listens)."""
DEFAULT_LISTEN = "127.0.0.1:39540"
DEFAULT_FORWARD = f"127.0.0.1:{VMC_PORT}"
ROOT_ADDRESS = "/VMC/Ext/Root/Pos"
BONE_ADDRESS = "/VMC/Ext/Bone/Pos"
TIME_ADDRESS = "/VMC/Ext/T"
OK_ADDRESS = "/VMC/Ext/OK"

DEFAULT_MAX_GAP = 25
"""Frames (at the model's rate) of missing stream after which the predictor is reset."""
DEFAULT_IDLE_FLUSH = 0.25
"""Seconds without any packet after which held frames are flushed and the stream ends."""
RESTART_AFTER_S = 1.0
"""A frame whose time is this much before the newest one means the sender restarted."""
MAX_POSITION_M = 1e6
"""Largest bone or root position coordinate accepted (m); beyond it a packet is malformed (float32's
3e38 m would overflow the model's float32 inputs and the forwarded root)."""
MIN_LEG_CM = 0.1
"""A frame whose legs are shorter (e.g. every bone at 0) is incomplete: it has no body size."""
MAX_TIME_S = 1e9
"""Largest ``/VMC/Ext/T`` magnitude accepted (s, ~30 years); a larger one is malformed (near 1e17 s
and beyond, a model frame's 10 ms vanishes in float rounding and the resampling would never end)."""
SNAP = 0.05
"""An input frame within this fraction of a model frame of a model frame's time *is* that frame."""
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


def _nearest_present(present: set[str], bone: str) -> str | None:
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


def quat_matrices(q: np.ndarray) -> np.ndarray:
    """``(..., 4)`` unit quaternions (x, y, z, w) → ``(..., 3, 3)`` rotation matrices."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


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
        parent = [index[p] if (p := _nearest_present(present, b)) is not None else -1 for b in order]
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
    return _fk({b: i for i, b in enumerate(names)}, vals, root_pos, root_quat)


def _fk(rows: dict[str, int], vals: np.ndarray, root_pos, root_quat) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`vmc_to_canonical` on ``vals`` ``(m, 7)`` (px py pz qx qy qz qw per bone, Unity),
    ``rows``: bone name → row."""
    present = frozenset(b for b in rows if b in _BODY_SET)
    if not present.issuperset(REQUIRED_BONES):
        raise IncompleteFrame(f"missing bones {[b for b in REQUIRED_BONES if b not in present]}")
    plan = _fk_plan(present)
    n = len(plan.order)
    v = vals[[rows[b] for b in plan.order]]
    pos = v[:, :3] * (_MIRROR * 100.0)
    q = np.concatenate([v[:, 3:], np.asarray(root_quat, dtype=np.float64)[None]]) * _QMIRROR
    norm = np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
    if not np.all(norm > 1e-6):
        raise ValueError("zero quaternion")
    rot = quat_matrices(q / norm)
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
    pts = _points_on_curve(curve[None], _CURVE_FRACTIONS)[0]
    j[1:5] = pts[:4]
    return j, pts[4], root


_CURVE_FRACTIONS = (*sk.SPINE_FRACTIONS, LUMBAR_FRACTION)
assert sk.SPINE_POINTS == (1, 2, 3, 4)


_BODY_SET = frozenset(BODY_BONES)


# ----------------------------------------------------------------------------------------
# Addresses and OSC helpers (python-osc does the parsing and building).

def parse_address(addr, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``"host:port"``, ``":port"``, ``"port"`` or ``(host, port)`` → ``(host, port)``."""
    if isinstance(addr, (tuple, list)):
        host, port = addr
    else:
        text = str(addr).strip()
        host, sep, port = text.rpartition(":")
        if not sep:
            host, port = "", text
        host = host.strip("[]") or default_host
    try:
        port = int(port)
    except ValueError:
        raise ValueError(f"{addr!r}: expected HOST:PORT") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"{addr!r}: port must be between 0 and 65535")
    return str(host), port


def is_loopback(host: str) -> bool:
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except socket.gaierror as e:
        raise ValueError(f"cannot resolve {host!r}: {e}") from None
    return all(ipaddress.ip_address(info[4][0]).is_loopback for info in infos)


def build_message(address: str, args, types: str | None = None) -> OscMessage:
    """An OSC message; ``types``: OSC type tags per argument (default: s for str, f otherwise)."""
    b = OscMessageBuilder(address)
    for k, a in enumerate(args):
        t = types[k] if types else ("s" if isinstance(a, str) else "f")
        b.add_arg(a if t in "sb" else (float(a) if t in "fd" else int(a)), t)
    return b.build()


_ARG_SIZE = {"i": 4, "f": 4, "r": 4, "m": 4, "h": 8, "d": 8, "t": 8, "T": 0, "F": 0, "N": 0}
"""Bytes per argument of the fixed-size types python-osc parses (each gives one parameter)."""


def _type_tags(msg: OscMessage) -> str:
    _, i = osc_types.get_string(msg.dgram, 0)
    return osc_types.get_string(msg.dgram, i)[0][1:] if i < msg.size else ""


def _message_complete(msg: OscMessage) -> bool:
    """Whether the message's size matches its type tags (python-osc pads a cut-off float
    with zeros instead of failing, so a truncated last message must be caught here)."""
    try:
        _, i = osc_types.get_string(msg.dgram, 0)
        if i >= msg.size:
            return i == msg.size
        tags, i = osc_types.get_string(msg.dgram, i)
        params = list(_flat(msg.params))
        k = 0
        for t in tags[1:]:
            if t in "[]":
                continue
            if t == "s":
                i += len(osc_types.write_string(params[k]))
            elif t == "b":
                i += len(osc_types.write_blob(params[k]))
            elif t in _ARG_SIZE:
                i += _ARG_SIZE[t]
            else:
                return True  # a type python-osc skips: its size cannot be checked
            k += 1
        return i == msg.size
    except Exception:
        return False


def _flat(params):
    for p in params:
        if isinstance(p, list):
            yield from _flat(p)
        else:
            yield p


def _messages(bundle: OscBundle):
    for c in bundle:
        if isinstance(c, OscBundle):
            yield from _messages(c)
        else:
            yield c


MAX_BUNDLE_DEPTH = 16
"""Bundles nested deeper are malformed (python-osc parses nested bundles recursively)."""


def _bundle_framed(dgram: bytes, depth: int = 0) -> bool:
    """Whether the element sizes of the bundle ``dgram`` (and of the bundles in it) are non-negative
    and tile it exactly, at most :data:`MAX_BUNDLE_DEPTH` deep.  Checked before python-osc parses
    it: a negative size makes python-osc loop forever, deep nesting exhausts the recursion limit."""
    if depth > MAX_BUNDLE_DEPTH:
        return False
    i = 16
    while i < len(dgram):
        size = int.from_bytes(dgram[i:i + 4], "big", signed=True)
        end = i + 4 + size
        if i + 4 > len(dgram) or size < 0 or end > len(dgram):
            return False
        if dgram.startswith(b"#bundle\x00", i + 4) and not _bundle_framed(dgram[i + 4:end], depth + 1):
            return False
        i = end
    return True


def _bundle_consistent(bundle: OscBundle) -> bool:
    """Every byte accounted for (python-osc skips unidentifiable elements with a warning)."""
    total = 16
    for c in bundle:
        if isinstance(c, OscBundle) and not _bundle_consistent(c):
            return False
        total += 4 + c.size
    return total == bundle.size


def _last_message(bundle: OscBundle) -> OscMessage | None:
    last = None
    for c in bundle:
        last = c
    if isinstance(last, OscBundle):
        return _last_message(last)
    return last


def _contains(bundle: OscBundle, msg) -> bool:
    return any(c is msg or (isinstance(c, OscBundle) and _contains(c, msg)) for c in bundle)


def _rebuild(bundle: OscBundle, old, new, insert_first=None) -> bytes:
    """The bundle's bytes with message ``old`` replaced by ``new`` (and/or ``insert_first``
    prepended); the original time tag bytes are kept."""
    b = OscBundleBuilder(IMMEDIATELY)
    if insert_first is not None:
        b.add_content(insert_first)
    for c in bundle:
        if c is old:
            b.add_content(new)
        elif isinstance(c, OscBundle) and old is not None and _contains(c, old):
            b.add_content(OscBundle(_rebuild(c, old, new)))
        else:
            b.add_content(c)
    return bundle.dgram[:16] + b.build().dgram[16:]


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# ----------------------------------------------------------------------------------------
# The relay.

class _Malformed(Exception):
    pass


class _Drop(Exception):
    def __init__(self, kind: str, detail: str):
        super().__init__(detail)
        self.kind = kind


@dataclass
class _Frame:
    time: float
    recv: float
    data: bytes
    bundle: OscBundle
    root_msg: OscMessage | None
    joints: np.ndarray
    lumbar: np.ndarray
    pelvis_off: np.ndarray  # canonical pelvis minus root position (cm)
    session: "_Session | None" = None
    x: float = 0.0  # position on the session's model-frame grid
    need: int = 0   # model frame whose estimate must exist before forwarding


class _Session:
    """One continuous stretch of stream: a fresh predictor state and a 100 Hz grid from ``t0``."""

    def __init__(self, t0: float):
        self.t0 = t0
        self.next_k = 0  # next model frame to push
        self.prev: _Frame | None = None
        self.est: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # model frame -> (pelvis, track)
        self.low = 0
        self.emitted = -1
        self.ended = False


@dataclass
class _Raw:
    data: bytes
    recv: float


class VMCRelay:
    """Receives a VMC stream, adds stride's global position, forwards it.

    Args:
        listen: ``"host:port"`` or ``(host, port)`` to receive on (port 0: any free port, see
            :attr:`listen_address`); must be a loopback address unless ``allow_remote``.
        forward: where to send the result (the receiving app, default port 39539).
        model: shipped model name, checkpoint path or :class:`~stride.reconstruction.Runner`.
        delay: D, model frames (at 100 Hz) between a frame's arrival and its estimate; frames
            are held back by D frames (0 … the window length T).
        max_gap: a hole in the stream longer than this many model frames resets the predictor
            (the trajectory then continues from the last estimate); shorter holes are bridged by
            the resampling's linear interpolation.
        reorder: frames kept in a reordering buffer before processing (adds reorder/rate s of
            latency); frames arriving later than that are dropped and counted as ``late``.
        idle_flush: seconds without packets after which the stream is considered ended: held
            frames are forwarded and the next frame starts afresh.
        leg: leg length in cm (default: measured on each stream's first frame).
        status_every: seconds between status lines (None or 0: none); ``status_stream``: where.
        allow_remote: allow a non-loopback ``listen`` address.
        stride: frames between network windows (default and cap: see
            :class:`~stride.streaming.StreamingPredictor`).
        sink: where forwarded datagrams go, a callable taking ``bytes``; default: sent over UDP
            to ``forward``.  With a sink and :meth:`handle_packet` / :meth:`poll` called with
            explicit times, the relay runs without a network and on an injected clock (tests).
    """

    def __init__(self, listen=DEFAULT_LISTEN, forward=DEFAULT_FORWARD, model="unet", delay: int = DEFAULT_DELAY,
                 *, max_gap: int = DEFAULT_MAX_GAP, reorder: int = 0, idle_flush: float = DEFAULT_IDLE_FLUSH,
                 leg: float | None = None, status_every: float | None = 1.0, status_stream=None,
                 allow_remote: bool = False, recv_buffer: int = 4 << 20, sink=None, stride: int | None = None):
        host, port = parse_address(listen)
        if not allow_remote and not is_loopback(host):
            raise ValueError(f"--listen {host}:{port} is not a loopback address; stride relay only listens "
                             "on this machine unless you pass --allow-remote (anyone who can reach the port "
                             "can then drive the avatar)")
        self.forward_address = parse_address(forward)
        if reorder < 0 or max_gap < 1 or idle_flush <= 0:
            raise ValueError("reorder must be >= 0, max_gap >= 1 and idle_flush > 0")
        from .reconstruction import Runner

        runner = model if isinstance(model, Runner) else Runner(model, threads=1)
        self.predictor = StreamingPredictor(runner, delay=delay, leg=leg, stride=stride)
        from .features import N_FEATURES

        runner(np.zeros((1, runner.window, N_FEATURES), dtype=np.float32))  # first call is slow: not on a frame
        self.fps = float(self.predictor.fps)
        self.delay = self.predictor.delay
        self.window = self.predictor.T
        self.max_gap, self.reorder, self.idle_flush = int(max_gap), int(reorder), float(idle_flush)
        self.user_leg = leg
        self.status_every = status_every
        self.status_stream = status_stream
        self._target_cm = runner.target == "cm"

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer)
        except OSError:  # pragma: no cover
            pass
        self.sock.bind((host, port))
        self.listen_address = self.sock.getsockname()[:2]
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sink = sink
        self._stop = threading.Event()
        self._closed = False

        self.stats: dict[str, int] = dict.fromkeys((
            "packets", "frames_in", "frames_out", "passthrough", "held", "malformed", "nan", "incomplete",
            "unknown_bones", "duplicates", "late", "reordered", "missing", "gaps", "restarts", "idle_flushes",
            "sessions", "model_frames", "errors", "send_errors"), 0)
        self.latency = array("d")   # s, per forwarded frame: receive of the triggering packet -> sent
        self.latency_steady = array("d")  # the same, first frame released by each packet only (no
        #                                   batches such as the first window of a stream releasing T-D frames)
        self.hold = array("d")      # s, per forwarded frame: its own receive -> sent (includes the delay)
        self._batch = 0
        self._recent = array("d")   # latencies since the last status line
        self._unknown_names: set[str] = set()

        self._pending: deque = deque()      # frames and raw packets waiting to be forwarded, in order
        self._heap: list = []               # reordering buffer: (time, seq, frame)
        self._seq = 0
        self._session: _Session | None = None
        self._carry: np.ndarray | None = None  # last estimated track point, start of the next session
        self._carry_leg: float | None = None
        self._stream_time: bool | None = None  # frames carry /VMC/Ext/T
        self._max_time: float | None = None
        self._processed_time: float | None = None
        self._recent_times: deque = deque(maxlen=64)
        self._late_run = 0
        self._dts: deque = deque(maxlen=16)
        self._last_data: bytes | None = None
        self._last_packet = time.perf_counter()
        self._next_status: float | None = None  # set by the first poll, on the caller's clock
        self._status_prev = (0, 0, self._last_packet)

    # ------------------------------------------------------------------ running
    def serve_forever(self) -> None:
        """Receive and relay until :meth:`stop`; then forward what is still held and close.

        Before serving, the objects alive so far (the model, numpy, torch, ...) are moved out of
        the garbage collector's reach (:func:`gc.freeze`): a full collection over them takes
        ~0.1 s, which would otherwise stall a frame every few seconds.
        """
        gc.collect()
        gc.freeze()
        self.sock.settimeout(0.02)
        try:
            while not self._stop.is_set():
                try:
                    data, _ = self.sock.recvfrom(65536)
                except socket.timeout:
                    data = None
                except OSError as e:
                    if self._stop.is_set():
                        break
                    self._event("errors", f"receive failed: {e}")
                    continue
                now = time.perf_counter()
                if data is not None:
                    self.handle_packet(data, now)
                self.poll(now)
        finally:
            self.flush()
            self.close()

    def stop(self) -> None:
        """Ask :meth:`serve_forever` to finish (it returns within ~20 ms)."""
        self._stop.set()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.sock.close()
            self.out.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        self.close()

    def handle_packet(self, data: bytes, recv: float | None = None) -> None:
        """Process one received datagram (never raises: every problem is counted and logged)."""
        recv = time.perf_counter() if recv is None else recv
        self._last_packet = recv
        self.stats["packets"] += 1
        try:
            self._handle(data, recv)
        except Exception as e:  # the safety net: a bug must not stop the stream
            self._event("errors", f"internal error on a packet: {type(e).__name__}: {e}", exc=True)

    def poll(self, now: float | None = None) -> None:
        """Timers: end an idle stream (forwarding what it holds) and print the status line."""
        now = time.perf_counter() if now is None else now
        try:
            if now - self._last_packet > self.idle_flush and (self._heap or self._session or self._pending):
                self.stats["idle_flushes"] += 1
                log.debug("no packets for %.2f s: flushing the stream", now - self._last_packet)
                self.flush()
        except Exception as e:
            self._event("errors", f"internal error while flushing: {type(e).__name__}: {e}", exc=True)
        if self.status_every and self._next_status is None:
            self._next_status = now + self.status_every
            self._status_prev = (self.stats["frames_in"], self.stats["frames_out"], now)
        elif self.status_every and now >= self._next_status:
            self._next_status = now + self.status_every
            self._print_status(now)

    def flush(self) -> None:
        """End the current stream: process the reordering buffer, finalise and forward every held frame."""
        while self._heap:
            self._process(heapq.heappop(self._heap)[2], None)
        if self._session is not None:
            self._end_session()
        self._drain(None)
        self._max_time = self._processed_time = None
        self._recent_times.clear()

    # -------------------------------------------------------------- reporting
    def _event(self, kind: str, detail: str, exc: bool = False) -> None:
        self.stats[kind] += 1
        n = self.stats[kind]
        level = logging.WARNING if n <= 3 or exc else logging.DEBUG
        log.log(level, "%s #%d: %s%s", kind, n, detail, " (further ones logged at debug level)" if n == 3 else "",
                exc_info=exc)

    def latency_summary(self) -> dict[str, float]:
        """p50 / p99 / max (ms) of the per-frame added latency (receive of the packet that made a
        frame's estimate available → frame sent; ``latency_steady``: the first frame each packet
        releases, i.e. without the batch a stream's first window releases) and of the hold time
        (a frame's own receive → sent, which includes the deliberate delay)."""
        out = {}
        for name, arr in (("latency", self.latency), ("latency_steady", self.latency_steady), ("hold", self.hold)):
            a = np.frombuffer(arr, dtype=np.float64) * 1e3 if len(arr) else np.zeros(1)
            out.update({f"{name}_p50_ms": float(np.percentile(a, 50)), f"{name}_p99_ms": float(np.percentile(a, 99)),
                        f"{name}_max_ms": float(a.max())})
        return out

    def status_line(self, now: float | None = None) -> str:
        now = time.perf_counter() if now is None else now
        s = self.stats
        fin, fout, t0 = self._status_prev
        dt = max(now - t0, 1e-9)
        rec = np.frombuffer(self._recent, dtype=np.float64) * 1e3
        lat = (f"p50 {np.percentile(rec, 50):.2f} ms p99 {np.percentile(rec, 99):.2f} ms" if len(rec) else "n/a")
        dropped = s["malformed"] + s["nan"] + s["incomplete"] + s["duplicates"] + s["late"]
        return (f"stride relay: in {s['frames_in']} ({(s['frames_in'] - fin) / dt:.0f}/s) out {s['frames_out']} "
                f"({(s['frames_out'] - fout) / dt:.0f}/s) held {s['held']} | dropped {dropped} (malformed "
                f"{s['malformed']} nan {s['nan']} incomplete {s['incomplete']} dup {s['duplicates']} late "
                f"{s['late']}) missing upstream {s['missing']} gaps {s['gaps']} restarts {s['restarts']} | latency "
                f"{lat} + hold {self.delay / self.fps * 1e3:.0f} ms")

    def _print_status(self, now: float) -> None:
        line = self.status_line(now)
        self._status_prev = (self.stats["frames_in"], self.stats["frames_out"], now)
        self._recent = array("d")
        stream = self.status_stream or sys.stderr
        try:
            print(line, file=stream, flush=True)
        except Exception:  # pragma: no cover - a closed stream must not stop the relay
            pass

    # ------------------------------------------------------------ parsing
    def _handle(self, data: bytes, recv: float) -> None:
        try:
            parsed = self._parse(data, recv)
        except _Malformed as e:
            self._event("malformed", f"{e} ({len(data)} bytes)")
            return
        except _Drop as d:
            self._event(d.kind, str(d))
            return
        if parsed is None:  # not a frame: pass through, in order
            self._pending.append(_Raw(data, recv))
            self._drain(recv)
            return
        self._accept(parsed, recv)

    def _parse(self, data: bytes, recv: float) -> _Frame | None:
        try:
            if OscBundle.dgram_is_bundle(data):
                if not _bundle_framed(data):
                    raise _Malformed("bundle element sizes do not tile the packet (or bundles nested too deep)")
                bundle = OscBundle(data)
                if not _bundle_consistent(bundle):
                    raise _Malformed("bundle with unparseable elements")
                last = _last_message(bundle)
                msgs = list(_messages(bundle))
            elif OscMessage.dgram_is_message(data):
                bundle = None
                last = OscMessage(data)
                msgs = [last]
            else:
                raise _Malformed("neither an OSC message nor a bundle")
        except (BundleParseError, MessageParseError, IndexError, ValueError, TypeError, UnicodeDecodeError) as e:
            raise _Malformed(f"unparseable OSC ({e})") from None
        if len(data) % 4 or (last is not None and not _message_complete(last)):
            raise _Malformed("truncated packet")
        if bundle is None or not any(m.address == BONE_ADDRESS for m in msgs):
            return None
        bone_params, root_msg, root_p, root_q, t = [], None, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), None
        for m in msgs:
            a = m.address
            if a == BONE_ADDRESS:
                p = m.params
                if len(p) != 8 or type(p[0]) is not str:
                    raise _Malformed(f"bad {BONE_ADDRESS} arguments {p!r:.80}")
                if p[0] in HUMANOID_PARENTS:
                    bone_params.append(p)
                    continue
                if p[0] not in self._unknown_names and len(self._unknown_names) < 1000:
                    self._unknown_names.add(p[0])
                    log.warning("unknown bone name %r (ignored for the skeleton, passed through)", p[0])
                self.stats["unknown_bones"] += 1
            elif a == ROOT_ADDRESS and root_msg is None:
                p = m.params
                if len(p) < 8 or type(p[0]) is not str or not all(_is_number(v) for v in p[1:8]):
                    raise _Malformed(f"bad {ROOT_ADDRESS} arguments {p!r:.80}")
                if not all(math.isfinite(v) for v in p[1:8]):
                    raise _Drop("nan", "non-finite root transform")
                root_msg, root_p, root_q = m, p[1:4], p[4:8]
            elif a == TIME_ADDRESS and t is None:
                p = m.params
                if len(p) < 1 or not _is_number(p[0]):
                    raise _Malformed(f"bad {TIME_ADDRESS} arguments {p!r:.80}")
                if not math.isfinite(p[0]):
                    raise _Drop("nan", "non-finite time")
                if abs(p[0]) > MAX_TIME_S:
                    raise _Malformed(f"{TIME_ADDRESS} time {p[0]:.6g} s out of range (|t| > {MAX_TIME_S:g} s)")
                t = float(p[0])
        try:
            vals = np.array([p[1:] for p in bone_params], dtype=np.float64).reshape(len(bone_params), 7)
        except (TypeError, ValueError):
            raise _Malformed(f"non-numeric {BONE_ADDRESS} arguments") from None
        if not np.isfinite(vals).all():
            bad = sorted({bone_params[i][0] for i in np.flatnonzero(~np.isfinite(vals).all(axis=1))})
            raise _Drop("nan", f"non-finite values in bones {bad}")
        if np.abs(vals[:, :3]).max(initial=0.0) > MAX_POSITION_M or max(map(abs, root_p)) > MAX_POSITION_M:
            raise _Malformed(f"bone or root position beyond {MAX_POSITION_M:g} m")
        if self._stream_time is None:
            self._stream_time = t is not None
        if self._stream_time and t is None:
            raise _Drop("incomplete", f"frame without {TIME_ADDRESS} in a stream that has it")
        try:
            joints, lumbar, root = _fk({p[0]: i for i, p in enumerate(bone_params)}, vals, root_p, root_q)
            if not leg_length(joints[None]) >= MIN_LEG_CM:
                raise IncompleteFrame(f"legs shorter than {MIN_LEG_CM} cm (no body size)")
        except IncompleteFrame as e:
            if self._session is None and not self._heap and not self._pending:
                self.stats["incomplete"] += 1
                log.debug("incomplete frame passed through unchanged: %s", e)
                return None  # nothing to add to a stream stride cannot map: stay transparent
            raise _Drop("incomplete", str(e)) from None
        except ValueError as e:
            raise _Malformed(str(e)) from None
        return _Frame(time=t if t is not None else recv, recv=recv, data=data, bundle=bundle, root_msg=root_msg,
                      joints=joints, lumbar=lumbar, pelvis_off=joints[sk.PELVIS] - root)

    # ---------------------------------------------------- ordering and time
    def _accept(self, f: _Frame, recv: float) -> None:
        if not self._stream_time:  # arrival times: no order to check; byte-identical = duplicate
            if f.data == self._last_data:
                self._event("duplicates", "identical packet")
                return
            self._last_data = f.data
        elif self._max_time is not None:
            t = f.time
            if t in self._recent_times or any(t == h[0] for h in self._heap):
                self._event("duplicates", f"frame at t={t:.4f} s again")
                return
            if t < self._max_time:
                back = self._max_time - t
                if back > RESTART_AFTER_S or self._late_run >= 2:
                    self._event("restarts", f"sender time went back {back:.3f} s: new stream")
                    self.flush()
                    self._late_run = 0
                    self._carry_leg = None  # maybe another performer: measure the leg again
                elif self._processed_time is not None and t < self._processed_time:
                    self._late_run += 1
                    self._event("late", f"frame at t={t:.4f} s arrived after t={self._max_time:.4f} s")
                    return
                else:
                    self.stats["reordered"] += 1
        if self._stream_time and self._max_time is not None and f.time >= self._max_time:
            self._late_run = 0
        self.stats["frames_in"] += 1
        self._max_time = f.time if self._max_time is None else max(self._max_time, f.time)
        heapq.heappush(self._heap, (f.time, self._seq, f))
        self._seq += 1
        while len(self._heap) > self.reorder:
            self._process(heapq.heappop(self._heap)[2], recv)

    def _process(self, f: _Frame, recv: float | None) -> None:
        s = self._session
        self._recent_times.append(f.time)
        if s is not None and s.prev is not None:
            dt = f.time - s.prev.time
            if len(self._dts) >= 4:  # frames lost upstream, from the typical frame interval
                missed = round(dt / float(np.median(self._dts))) - 1
                if missed > 0:
                    self.stats["missing"] += int(missed)
            if dt > 0:
                self._dts.append(dt)
            if dt > self.max_gap / self.fps:
                self._event("gaps", f"{dt * 1e3:.0f} ms without frames: predictor reset")
                self._end_session()
                s = None
        self._processed_time = f.time
        if s is None:
            s = self._start_session(f.time)
        # push every model frame up to this frame's time (linear interpolation of the pose)
        p = self.predictor
        snap_s = SNAP / self.fps
        while True:
            tk = s.t0 + s.next_k / self.fps
            if tk > f.time + snap_s:
                break
            if s.prev is None or f.time - tk <= snap_s or f.time <= s.prev.time:
                j, lum = f.joints, f.lumbar
            else:
                w = (tk - s.prev.time) / (f.time - s.prev.time)
                j = s.prev.joints + w * (f.joints - s.prev.joints)
                lum = s.prev.lumbar + w * (f.lumbar - s.prev.lumbar)
            self._store(s, p.push(j, lum))
            s.next_k += 1
            self.stats["model_frames"] += 1
        s.prev = f
        x = (f.time - s.t0) * self.fps
        f.session, f.x = s, x
        f.need = int(round(x)) if abs(x - round(x)) <= SNAP else int(math.floor(x)) + 1
        self._pending.append(f)
        self.stats["held"] += 1
        self._drain(recv)

    def _start_session(self, t0: float) -> _Session:
        p = self.predictor
        p.start = None if self._carry is None else self._carry.copy()
        p.fixed_leg = self.user_leg if self._carry_leg is None else self._carry_leg
        p.reset()
        self._session = _Session(t0)
        self.stats["sessions"] += 1
        return self._session

    def _store(self, s: _Session, estimates) -> None:
        for e in estimates:
            s.est[e.frame] = (e.pelvis, e.cm if self._target_cm else e.pelvis)
            s.emitted = e.frame

    def _end_session(self) -> None:
        s, p = self._session, self.predictor
        if s.next_k > 0:
            if p.t < p.T - 1 and s.prev is not None:  # shorter than one window: pad with the last pose
                while p.t < p.T - 1:
                    self._store(s, p.push(s.prev.joints, s.prev.lumbar))
            self._store(s, p.flush())
            last = s.est.get(s.next_k - 1)
            if last is not None:
                self._carry = last[1].copy()
            self._carry_leg = p.leg
        s.ended = True
        self._drain(None)
        self._session = None

    # --------------------------------------------------------------- output
    def _estimate(self, f: _Frame) -> np.ndarray:
        s = f.session
        x = f.x
        if abs(x - round(x)) <= SNAP and int(round(x)) in s.est:
            return s.est[int(round(x))][0]
        k0 = int(math.floor(x))
        a = s.est.get(k0)
        b = s.est.get(k0 + 1)
        if a is None:  # cannot happen for frames of a live session; be safe
            a = b if b is not None else s.est[max(s.est)]
        if b is None:  # the stream ended between model frames: extrapolate by at most one frame
            prev = s.est.get(k0 - 1)
            return a[0] if prev is None else a[0] + (x - k0) * (a[0] - prev[0])
        w = x - k0
        return a[0] + w * (b[0] - a[0])

    def _drain(self, trigger: float | None) -> None:
        q = self._pending
        self._batch = 0
        while q:
            item = q[0]
            if isinstance(item, _Raw):
                self._send(item.data)
                self.stats["passthrough"] += 1
                q.popleft()
                continue
            s = item.session
            if not s.ended and s.emitted < item.need:
                break
            q.popleft()
            self.stats["held"] -= 1
            self._forward(item, self._estimate(item), trigger)
            k = int(math.floor(item.x)) - 1
            while s.low < k:
                s.est.pop(s.low, None)
                s.low += 1

    def _forward(self, f: _Frame, pelvis: np.ndarray, trigger: float | None) -> None:
        root = canonical_to_unity(pelvis - f.pelvis_off)
        old = f.root_msg
        if old is not None:
            p = old.params
            tags = _type_tags(old)
            if len(tags) == len(p):
                tags = tags[0] + "".join(t if t in "fd" else "f" for t in tags[1:4]) + tags[4:]
            else:  # flags or arrays in the root message: type its arguments afresh
                tags = None
            new = build_message(ROOT_ADDRESS, [p[0], *root.tolist(), *p[4:]], tags)
            if new.size == old.size:
                i = f.data.find(old.dgram)
                data = f.data[:i] + new.dgram + f.data[i + old.size:]
            else:
                data = _rebuild(f.bundle, old, new)
        else:
            new = build_message(ROOT_ADDRESS, ["root", *root.tolist(), 0.0, 0.0, 0.0, 1.0])
            data = _rebuild(f.bundle, None, None, insert_first=new)
        self._send(data)
        now = time.perf_counter()
        self.stats["frames_out"] += 1
        self.hold.append(now - f.recv)
        if trigger is not None:
            self.latency.append(now - trigger)
            self._recent.append(now - trigger)
            if self._batch == 0:
                self.latency_steady.append(now - trigger)
            self._batch += 1

    def _send(self, data: bytes) -> None:
        if self.sink is not None:
            self.sink(data)
            return
        try:
            self.out.sendto(data, self.forward_address)
        except OSError as e:
            self._event("send_errors", f"cannot send to {self.forward_address}: {e}")


# ----------------------------------------------------------------------------------------
# The replayer.

class VMCReplayer:
    """Sends a BVH clip as a live VMC stream (a real client for tests and demos).

    The humanoid is *position-only*: every bone's local rotation is the identity and its local
    position is its world-space offset from its parent bone, so forward kinematics gives back
    the exact joint positions.  Bones: ``Hips`` at the pelvis point (its local position carries
    the height; the root carries the horizontal position, zero with ``strip_root``), the legs,
    ``Toes``, the arms (``UpperArm`` at the gleno-humeral joint) and, when the rig has them, the
    clavicles as ``Shoulder``; the spine slots ``Spine``/``Chest``/``UpperChest``/``Neck`` get the
    rig's own spine-chain joints (up to four), so that the relay's spine curve is the rig's and
    the canonical spine points come out identical.

    Args:
        clip: a BVH path or :class:`~stride.io.Motion`.
        to: destination ``"host:port"``.
        rate: frames per second sent (the clip is resampled to it).
        strip_root: send the root position as zeros (what a pose-only suit sends).
        loop: :meth:`run` starts again at the end (the time keeps increasing).
    """

    def __init__(self, clip, to=DEFAULT_LISTEN, rate: float = 100.0, strip_root: bool = False, loop: bool = False,
                 *, mapping=None, units: str | None = None, up: str | None = None):
        from .features import load_clip
        from .io import Motion, read_bvh

        motion = clip if isinstance(clip, Motion) else read_bvh(clip)
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"--rate must be positive, got {rate}")
        self.rate = float(rate)
        self.to = parse_address(to)
        self.strip_root, self.loop = bool(strip_root), bool(loop)
        self.clip = load_clip(motion, fps=rate, mapping=mapping, units=units, up=up)
        c = self.clip
        m = motion.resampled(rate) if abs(motion.fps - rate) > 1e-6 else motion
        g = sk.to_canonical(m.global_positions(), c.scale_cm, c.up)
        chain = list(c.mapping.spine_chain)
        world: dict[str, np.ndarray] = {"Hips": c.joints[:, sk.PELVIS]}
        if 1 <= len(chain) <= 4:
            slots = {1: ["Spine"], 2: ["Spine", "Chest"], 3: ["Spine", "Chest", "Neck"], 4: list(SPINE_SLOTS)}[len(chain)]
            world.update({slot: g[:, j] for slot, j in zip(slots, chain)})
        else:  # no chain or a long one: the canonical spine points (exact on a straight spine)
            world.update({slot: c.joints[:, j] for slot, j in zip(SPINE_SLOTS, sk.SPINE_POINTS)})
        world["Head"] = c.joints[:, sk.HEAD]
        for name, bone in CANONICAL_BONE.items():
            if name != "head":
                world[bone] = c.joints[:, sk.JOINT_INDEX[name]]
        parents = np.asarray(m.parents)
        below_hips, i = set(), c.mapping.joints["left_hip"]
        while i >= 0:  # the left hip and its ancestors (the hips' common ancestor among them)
            below_hips.add(i)
            i = int(parents[i])
        for side in ("left", "right"):  # a clavicle: the upper arm's parent, if not a spine joint
            clav = int(parents[c.mapping.joints[f"{side}_shoulder"]])
            if clav >= 0 and clav not in chain and clav not in below_hips:
                world[f"{side.title()}Shoulder"] = g[:, clav]
        present = set(world)
        self.bones = [b for b in BODY_BONES if b in present]
        root = c.joints[:, sk.PELVIS] * [1.0, 0.0, 1.0]  # the pelvis's ground projection
        local = []
        for b in self.bones:
            par = _nearest_present(present, b)
            local.append(world[b] - (root if par is None else world[par]))
        self.local = canonical_to_unity(np.stack(local, axis=1))  # (F, B, 3) Unity metres
        self.root = canonical_to_unity(np.zeros_like(root) if self.strip_root else root)  # (F, 3)
        self._cache: dict[int, list[OscMessage]] = {}
        self._ok = build_message(OK_ADDRESS, [1], "i")
        self._stop = threading.Event()
        self.sent = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    @property
    def n_frames(self) -> int:
        return self.clip.n_frames

    def canonical_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """``(F, 20, 3)`` joints and ``(F, 3)`` lumbar points as the relay reconstructs them: the
        clip's canonical joints moved by the difference between the root sent and the clip's own
        root (the pelvis's ground projection), i.e. unchanged unless the root is stripped."""
        c = self.clip
        shift = unity_to_canonical(self.root) - c.joints[:, sk.PELVIS] * [1.0, 0.0, 1.0]
        return c.joints + shift[:, None], c.lumbar + shift

    def _messages(self, i: int) -> list[OscMessage]:
        msgs = self._cache.get(i)
        if msgs is None:
            msgs = [build_message(BONE_ADDRESS, [b, *self.local[i, k].tolist(), 0.0, 0.0, 0.0, 1.0])
                    for k, b in enumerate(self.bones)]
            if len(self._cache) < 100_000:
                self._cache[i] = msgs
        return msgs

    def bundle(self, i: int, time: float | None = None, extra=()) -> bytes:
        """The VMC bundle of clip frame ``i`` (Root, Bones, ``extra`` messages, OK, T)."""
        i = int(i) % self.n_frames
        t = i / self.rate if time is None else time
        b = OscBundleBuilder(IMMEDIATELY)
        b.add_content(build_message(ROOT_ADDRESS, ["root", *self.root[i].tolist(), 0.0, 0.0, 0.0, 1.0]))
        for msg in self._messages(i):
            b.add_content(msg)
        for msg in extra:
            b.add_content(msg)
        b.add_content(self._ok)
        b.add_content(build_message(TIME_ADDRESS, [t]))
        return b.build().dgram

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.to)

    def send_frame(self, i: int, time: float | None = None, extra=()) -> bytes:
        """Send clip frame ``i`` now (time tag ``i / rate`` unless given); returns the datagram."""
        data = self.bundle(i, time, extra)
        self.send(data)
        self.sent += 1
        return data

    def run(self, frames: int | None = None, duration: float | None = None, *,
            clock=time.perf_counter, sleep=time.sleep) -> int:
        """Send in real time at :attr:`rate` until the clip ends (or, with ``loop``, until
        ``frames``/``duration``/:meth:`stop`); the time tag is ``n / rate`` for the n-th frame.
        ``clock`` (seconds) and ``sleep`` can be replaced, e.g. by a simulated clock in tests."""
        total = frames if frames is not None else (None if self.loop else self.n_frames)
        if duration is not None:
            total = min(total, int(duration * self.rate)) if total is not None else int(duration * self.rate)
        start = clock()
        n = 0
        while (total is None or n < total) and not self._stop.is_set():
            wait = start + n / self.rate - clock()
            if wait > 0:
                sleep(wait)
            self.send_frame(n % self.n_frames, n / self.rate)
            n += 1
        return n

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.sock.close()


# ----------------------------------------------------------------------------------------
# Command line.

def register_cli(sub) -> None:
    p = sub.add_parser("relay", help="add stride's global position to a live VMC (OSC) stream")
    p.add_argument("--listen", default=DEFAULT_LISTEN, help=f"HOST:PORT to receive on (default {DEFAULT_LISTEN})")
    p.add_argument("--forward", default=DEFAULT_FORWARD, help=f"HOST:PORT to send to (default {DEFAULT_FORWARD})")
    p.add_argument("--model", default="unet", help="shipped model (unet, cnn, unet-rwi) or checkpoint path")
    p.add_argument("--delay", type=int, default=DEFAULT_DELAY,
                   help=f"frames (100 Hz) each frame is held back for a better estimate (default {DEFAULT_DELAY})")
    p.add_argument("--stride", type=int, default=None,
                   help=f"frames between network windows (default {DEFAULT_STRIDE}, at most delay + 1)")
    p.add_argument("--status-every", type=float, default=1.0, help="seconds between status lines (0: none)")
    p.add_argument("--max-gap", type=int, default=DEFAULT_MAX_GAP,
                   help=f"reset after a hole longer than this many frames (default {DEFAULT_MAX_GAP})")
    p.add_argument("--reorder", type=int, default=0, help="frames of reordering buffer (default 0)")
    p.add_argument("--idle-flush", type=float, default=DEFAULT_IDLE_FLUSH,
                   help=f"seconds of silence that end a stream (default {DEFAULT_IDLE_FLUSH})")
    p.add_argument("--leg", type=float, help="leg length in cm (default: measured on the first frame)")
    p.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --listen address")
    p.add_argument("-v", "--verbose", action="store_true", help="log every event")

    def run_relay(args) -> int:
        logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                            format="%(asctime)s %(name)s %(levelname)s %(message)s")
        relay = VMCRelay(args.listen, args.forward, args.model, args.delay, max_gap=args.max_gap,
                         reorder=args.reorder, idle_flush=args.idle_flush, leg=args.leg,
                         status_every=args.status_every or None, allow_remote=args.allow_remote,
                         stride=args.stride)
        h, port = relay.listen_address
        print(f"stride relay: listening on {h}:{port}, forwarding to {args.forward}, delay {relay.delay} frames "
              f"({relay.delay / relay.fps * 1e3:.0f} ms held back); Ctrl-C to stop", file=sys.stderr)
        import signal

        try:  # `kill` / a service manager: stop cleanly, forwarding what is held
            signal.signal(signal.SIGTERM, lambda *_: relay.stop())
        except ValueError:  # pragma: no cover - not the main thread
            pass
        try:
            relay.serve_forever()  # forwards what it holds and closes on the way out
        except KeyboardInterrupt:
            pass
        print(relay.status_line(), file=sys.stderr)
        return 0

    p.set_defaults(func=run_relay)

    r = sub.add_parser("replay", help="send a BVH clip as a live VMC stream")
    r.add_argument("clip", help="BVH file")
    r.add_argument("--to", default=DEFAULT_LISTEN, help=f"HOST:PORT to send to (default {DEFAULT_LISTEN})")
    r.add_argument("--rate", type=float, default=100.0, help="frames per second (default 100)")
    r.add_argument("--strip-root", action="store_true", help="send the root position as zeros (pose only)")
    r.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    r.add_argument("--mapping", help="joint mapping file (TOML/JSON) for unknown rigs")

    def run_replay(args) -> int:
        if not Path(args.clip).is_file():
            raise FileNotFoundError(f"{args.clip}: no such file")
        rep = VMCReplayer(args.clip, args.to, rate=args.rate, strip_root=args.strip_root, loop=args.loop,
                          mapping=args.mapping)
        print(f"stride replay: {rep.clip.name}, {rep.n_frames} frames at {rep.rate:g} Hz to "
              f"{rep.to[0]}:{rep.to[1]}{' (root stripped)' if rep.strip_root else ''}", file=sys.stderr)
        try:
            n = rep.run()
        except KeyboardInterrupt:
            n = rep.sent
        print(f"stride replay: sent {n} frames", file=sys.stderr)
        rep.close()
        return 0

    r.set_defaults(func=run_replay)
