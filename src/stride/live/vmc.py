"""The VMC protocol: addresses, building messages, parsing and validating packets.

The VMC protocol (https://protocol.vmc.info) is OSC over UDP.  A sender (a *Performer*: Virtual
Motion Capture, VSeeFace, Warudo, mocopi's VMC output, ...) sends one OSC bundle per frame with

* ``/VMC/Ext/Root/Pos`` ``name px py pz qx qy qz qw [sx sy sz ox oy oz]`` — the avatar root;
* ``/VMC/Ext/Bone/Pos`` ``name px py pz qx qy qz qw`` per bone — Unity ``HumanBodyBones`` name
  and the bone's *local* position and rotation relative to its parent transform;
* optionally ``/VMC/Ext/T`` ``time`` (sender's clock, s), ``/VMC/Ext/OK``, blend shapes, ...

in Unity's convention (left-handed, Y up, metres; see :mod:`stride.live.humanoid`).

python-osc does the OSC parsing and building; this module guards it against what it does not
catch (:func:`parse_packet`: element sizes that do not tile a bundle, which make python-osc loop
forever; bundles nested too deep; truncated last messages, which python-osc pads with zeros;
non-finite or out-of-range numbers) and rewrites a frame's root position in place
(:func:`with_root_position`), leaving every other byte as it was.
"""
from __future__ import annotations

import ipaddress
import math
import socket
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle import ParseError as BundleParseError
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message import ParseError as MessageParseError
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.parsing import osc_types

from stride.live.humanoid import HUMANOID_PARENTS

__all__ = ["BONE_ADDRESS", "DEFAULT_FORWARD", "DEFAULT_LISTEN", "MAX_BUNDLE_DEPTH", "MAX_POSITION_M", "MAX_TIME_S",
           "OK_ADDRESS", "ROOT_ADDRESS", "TIME_ADDRESS", "VMC_PORT", "DroppedPacket", "MalformedPacket", "VMCFrame",
           "build_message", "bundle_messages", "is_loopback", "parse_address", "parse_packet", "with_bone_rotations",
           "with_root_position"]

VMC_PORT = 39539
"""The VMC protocol's default port (where a Marionette — the receiving app — listens)."""
DEFAULT_LISTEN = "127.0.0.1:39540"
DEFAULT_FORWARD = f"127.0.0.1:{VMC_PORT}"
ROOT_ADDRESS = "/VMC/Ext/Root/Pos"
BONE_ADDRESS = "/VMC/Ext/Bone/Pos"
TIME_ADDRESS = "/VMC/Ext/T"
OK_ADDRESS = "/VMC/Ext/OK"

MAX_POSITION_M = 1e6
"""Largest bone or root position coordinate accepted (m); beyond it a packet is malformed (float32's
3e38 m would overflow the model's float32 inputs and the forwarded root)."""
MAX_TIME_S = 1e9
"""Largest ``/VMC/Ext/T`` magnitude accepted (s, ~30 years); a larger one is malformed (near 1e17 s
and beyond, a model frame's 10 ms vanishes in float rounding and the resampling would never end)."""
MAX_BUNDLE_DEPTH = 16
"""Bundles nested deeper are malformed (python-osc parses nested bundles recursively)."""


# ----------------------------------------------------------------------------------------
# Addresses.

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
    """Whether every address ``host`` resolves to is a loopback address (ValueError: unresolvable)."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except socket.gaierror as e:
        raise ValueError(f"cannot resolve {host!r}: {e}") from None
    return all(ipaddress.ip_address(info[4][0]).is_loopback for info in infos)


# ----------------------------------------------------------------------------------------
# Building.

def build_message(address: str, args, types: str | None = None) -> OscMessage:
    """An OSC message; ``types``: OSC type tags per argument (default: s for str, f otherwise)."""
    b = OscMessageBuilder(address)
    for k, a in enumerate(args):
        t = types[k] if types else ("s" if isinstance(a, str) else "f")
        b.add_arg(a if t in "sb" else (float(a) if t in "fd" else int(a)), t)
    return b.build()


def with_root_position(data: bytes, bundle: OscBundle, root_msg: OscMessage | None, position) -> bytes:
    """The frame ``data`` (parsed as ``bundle``) with its ``/VMC/Ext/Root/Pos`` position replaced by
    ``position`` (3 floats, Unity metres); every other byte is kept.  The root message keeps its
    name, rotation and further arguments (their types too; the position goes out as floats unless
    it was sent as doubles); a frame without one (``root_msg`` None) gets ``root`` at ``position``
    with the identity rotation, first in the bundle."""
    if root_msg is None:
        new = build_message(ROOT_ADDRESS, ["root", *position, 0.0, 0.0, 0.0, 1.0])
        return _rebuild(bundle, None, None, insert_first=new)
    p = root_msg.params
    tags = _type_tags(root_msg)
    if len(tags) == len(p):
        tags = tags[0] + "".join(t if t in "fd" else "f" for t in tags[1:4]) + tags[4:]
    else:  # flags or arrays in the root message: type its arguments afresh
        tags = None
    new = build_message(ROOT_ADDRESS, [p[0], *position, *p[4:]], tags)
    if new.size == root_msg.size:
        i = data.find(root_msg.dgram)
        return data[:i] + new.dgram + data[i + root_msg.size:]
    return _rebuild(bundle, root_msg, new)


def with_bone_rotations(data: bytes, messages: dict[str, OscMessage], rotations: dict) -> bytes:
    """The frame ``data`` with the rotations of some ``Bone/Pos`` messages replaced.

    ``messages``: bone name → its message in ``data``; ``rotations``: bone name → the new quaternion
    (4 floats x y z w, Unity, local).  Each message keeps its name, position and argument types (the
    rotation is its last four arguments, so its last bytes); every other byte is kept.  A frame whose
    rotations were not sent as floats or doubles is returned unchanged."""
    swaps = []
    for bone, q in rotations.items():
        old = messages[bone].dgram
        tags = _type_tags(messages[bone])
        if len(tags) != 8 or any(t not in "fd" for t in tags[4:]):
            return data
        fmt = ">" + tags[4:]
        swaps.append((old, old[:len(old) - struct.calcsize(fmt)] + struct.pack(fmt, *map(float, q))))
    for old, new in swaps:
        i = data.find(old)
        data = data[:i] + new + data[i + len(old):]
    return data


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


def _contains(bundle: OscBundle, msg) -> bool:
    return any(c is msg or (isinstance(c, OscBundle) and _contains(c, msg)) for c in bundle)


# ----------------------------------------------------------------------------------------
# Parsing and validation.

class MalformedPacket(Exception):
    """A packet that is not valid OSC or not a valid VMC frame (counted as ``malformed``)."""


class DroppedPacket(Exception):
    """A well-formed packet that cannot be used; ``kind`` names the counter (``nan``, ``incomplete``)."""

    def __init__(self, kind: str, detail: str):
        super().__init__(detail)
        self.kind = kind


@dataclass
class VMCFrame:
    """The fields of one VMC frame bundle that stride uses (see :func:`parse_packet`)."""

    bundle: OscBundle
    root_msg: OscMessage | None      # the first /VMC/Ext/Root/Pos message, if any
    root_pos: tuple                  # its position (3,), Unity m; zeros without one
    root_quat: tuple                 # its rotation (4,) x y z w; identity without one
    time: float | None               # the first /VMC/Ext/T time (s), if any
    rows: dict[str, int]             # humanoid bone name -> row of ``vals``
    vals: np.ndarray                 # (m, 7) px py pz qx qy qz qw per humanoid bone (Unity, local)
    messages: list[OscMessage]       # the Bone/Pos message of each row of ``vals``


def parse_packet(data: bytes, on_unknown: Callable[[str], None] | None = None) -> VMCFrame | None:
    """One datagram → its :class:`VMCFrame`, or None if it is valid OSC but not a frame (a single
    message, or a bundle without ``/VMC/Ext/Bone/Pos``).

    ``on_unknown`` is called with the name of each ``Bone/Pos`` message that is not a Unity humanoid
    bone (such bones are left out of the frame), in order, until a problem is found.

    Raises:
        MalformedPacket: not OSC, inconsistent sizes, truncated, nested too deep, bad arguments
            (types, counts), positions beyond :data:`MAX_POSITION_M`, times beyond :data:`MAX_TIME_S`.
        DroppedPacket: ``kind="nan"``, a non-finite bone, root or time value.
    """
    bundle, msgs = _parse_osc(data)
    if bundle is None or not any(m.address == BONE_ADDRESS for m in msgs):
        return None
    bone_params, bone_msgs, root_msg, root_p, root_q, t = [], [], None, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), None
    for m in msgs:
        a = m.address
        if a == BONE_ADDRESS:
            if _bone_params(m, on_unknown):
                bone_params.append(m.params)
                bone_msgs.append(m)
        elif a == ROOT_ADDRESS and root_msg is None:
            root_msg, root_p, root_q = m, *_root_params(m)
        elif a == TIME_ADDRESS and t is None:
            t = _time_param(m)
    try:
        vals = np.array([p[1:] for p in bone_params], dtype=np.float64).reshape(len(bone_params), 7)
    except (TypeError, ValueError):
        raise MalformedPacket(f"non-numeric {BONE_ADDRESS} arguments") from None
    if not np.isfinite(vals).all():
        bad = sorted({bone_params[i][0] for i in np.flatnonzero(~np.isfinite(vals).all(axis=1))})
        raise DroppedPacket("nan", f"non-finite values in bones {bad}")
    if np.abs(vals[:, :3]).max(initial=0.0) > MAX_POSITION_M or max(map(abs, root_p)) > MAX_POSITION_M:
        raise MalformedPacket(f"bone or root position beyond {MAX_POSITION_M:g} m")
    return VMCFrame(bundle=bundle, root_msg=root_msg, root_pos=root_p, root_quat=root_q, time=t,
                    rows={p[0]: i for i, p in enumerate(bone_params)}, vals=vals, messages=bone_msgs)


def _parse_osc(data: bytes) -> tuple[OscBundle | None, list[OscMessage]]:
    """``(bundle or None for a single message, its messages depth first)``; raises
    :class:`MalformedPacket` for anything python-osc would mis-parse."""
    try:
        if OscBundle.dgram_is_bundle(data):
            if not _bundle_framed(data):
                raise MalformedPacket("bundle element sizes do not tile the packet (or bundles nested too deep)")
            bundle = OscBundle(data)
            if not _bundle_consistent(bundle):
                raise MalformedPacket("bundle with unparseable elements")
            last = _last_message(bundle)
            msgs = list(bundle_messages(bundle))
        elif OscMessage.dgram_is_message(data):
            bundle = None
            last = OscMessage(data)
            msgs = [last]
        else:
            raise MalformedPacket("neither an OSC message nor a bundle")
    except (BundleParseError, MessageParseError, IndexError, ValueError, TypeError, UnicodeDecodeError) as e:
        raise MalformedPacket(f"unparseable OSC ({e})") from None
    if len(data) % 4 or (last is not None and not _message_complete(last)):
        raise MalformedPacket("truncated packet")
    return bundle, msgs


def _bone_params(m: OscMessage, on_unknown) -> bool:
    """Checks a ``Bone/Pos`` message's arguments; whether it is a humanoid bone."""
    p = m.params
    if len(p) != 8 or type(p[0]) is not str:
        raise MalformedPacket(f"bad {BONE_ADDRESS} arguments {p!r:.80}")
    if p[0] in HUMANOID_PARENTS:
        return True
    if on_unknown is not None:
        on_unknown(p[0])
    return False


def _root_params(m: OscMessage) -> tuple[tuple, tuple]:
    """A ``Root/Pos`` message's ``(position (3,), rotation (4,))``, checked."""
    p = m.params
    if len(p) < 8 or type(p[0]) is not str or not all(_is_number(v) for v in p[1:8]):
        raise MalformedPacket(f"bad {ROOT_ADDRESS} arguments {p!r:.80}")
    if not all(_is_number(v) or type(v) is str for v in p[8:]):  # VMC 2.1 adds 6 floats (scale, offset)
        raise MalformedPacket(f"{ROOT_ADDRESS} arguments after the rotation must be numbers or strings, "
                              f"got {p[8:]!r:.80}")
    if not all(math.isfinite(v) for v in p[1:8]):
        raise DroppedPacket("nan", "non-finite root transform")
    return p[1:4], p[4:8]


def _time_param(m: OscMessage) -> float:
    """A ``/VMC/Ext/T`` message's time (s), checked."""
    p = m.params
    if len(p) < 1 or not _is_number(p[0]):
        raise MalformedPacket(f"bad {TIME_ADDRESS} arguments {p!r:.80}")
    if not math.isfinite(p[0]):
        raise DroppedPacket("nan", "non-finite time")
    if abs(p[0]) > MAX_TIME_S:
        raise MalformedPacket(f"{TIME_ADDRESS} time {p[0]:.6g} s out of range (|t| > {MAX_TIME_S:g} s)")
    return float(p[0])


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


_ARG_SIZE = {"i": 4, "f": 4, "r": 4, "m": 4, "h": 8, "d": 8, "t": 8, "T": 0, "F": 0, "N": 0}
"""Bytes per argument of the fixed-size types python-osc parses (each gives one parameter)."""


def _type_tags(msg: OscMessage) -> str:
    """The type tags of a parsed message (after the leading ``,``; ``""`` without a tag string), read
    from its bytes directly (the relay's hot path: six leg bones per frame)."""
    d = msg.dgram
    start = (d.index(b"\0") + 4) & ~3  # the address string, null-terminated, padded to 4 bytes
    return d[start + 1:d.index(b"\0", start)].decode("utf-8") if start < len(d) else ""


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


def bundle_messages(bundle: OscBundle):
    """The messages of a (nested) bundle, depth first."""
    for c in bundle:
        if isinstance(c, OscBundle):
            yield from bundle_messages(c)
        else:
            yield c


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
