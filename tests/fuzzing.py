"""Seeded mutation fuzzing of stride's readers of untrusted input: BVH files (``read_bvh`` +
forward kinematics), glTF files (``read_gltf`` + forward kinematics) and VMC packets
(``VMCRelay.handle_packet``).

Shared by ``tests/test_fuzz.py`` (a bounded run in the suite) and ``scripts/fuzz_campaign.py``
(long campaigns).  Everything is deterministic: input ``i`` of seed ``s`` is a function of
``(s, i)`` only (its own :class:`random.Random`), so any input can be regenerated from its index,
whatever the number of workers.  No dependency beyond the standard library, numpy and stride.

Properties checked (:func:`check_bvh`, :class:`VMCHarness`):

* BVH: ``read_bvh`` then ``global_positions(include_end_sites=True)`` either gives finite
  positions or raises :class:`~stride.io.BVHError` whose message starts with the file's path;
  anything else (another exception, non-finite positions, a BVHError not naming the file) is a
  failure.
* glTF (:func:`check_gltf`): the same, with :class:`~stride.io.gltf.GLTFError`; binary files
  mutated byte by byte, JSON files field by field (wrong types, indices, huge counts).
* VMC: ``handle_packet`` / ``poll`` never raise and never reach the relay's safety net (the
  ``errors`` counter stays 0; ``send_errors`` too); a packet is relayed, passed through or counted
  (malformed, nan, incomplete, duplicates, late, ...); every forwarded root position is finite, and
  a frame whose legs the relay turned (its feet planted) keeps its size, every leg value finite.

A per-input time limit (:func:`time_limit`, SIGALRM) turns a hang into a :class:`FuzzTimeout`
(a ``BaseException``, so that the relay's ``except Exception`` safety net cannot swallow it).
"""
from __future__ import annotations

import contextlib
import copy
import logging
import math
import os
import random
import re
import signal
import struct
import threading
from pathlib import Path

import numpy as np
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage

from stride import live
from stride.io import BVHError, read_bvh, sample_names, sample_path
from stride.live import build_message
from stride.live.humanoid import LEG_BONES
from stride.live.vmc import bundle_messages

# ----------------------------------------------------------------------------------------
# Shared machinery.


class FuzzFailure(AssertionError):
    """An input broke a property without raising (wrong error message, non-finite output, ...);
    :attr:`kind` names which (without the details of the input)."""

    def __init__(self, kind: str, detail: str = ""):
        super().__init__(f"{kind}: {detail}" if detail else kind)
        self.kind = kind


class FuzzTimeout(BaseException):
    """An input took longer than the per-input time limit (a hang)."""


@contextlib.contextmanager
def time_limit(seconds: float | None):
    """Raise :class:`FuzzTimeout` in the block after ``seconds`` (main thread, POSIX; else no limit)."""
    if not seconds or not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expired(signum, frame):
        raise FuzzTimeout(f"input took longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def input_rng(seed: int, index: int, target: str) -> random.Random:
    """The random generator of input ``index`` of campaign ``seed`` (independent of any other input)."""
    return random.Random(f"stride-fuzz:{target}:{seed}:{index}")


def _count(rng) -> int:
    """How many mutations to stack: 1 most often, rarely up to 8."""
    n = 1
    while n < 8 and rng.random() < 0.4:
        n += 1
    return n


def _repeat_count(rng) -> int:
    """Heavy-tailed repeat count: usually 2-4, sometimes hundreds or a few thousands."""
    r = rng.random()
    return rng.randint(2, 4) if r < 0.8 else rng.randint(5, 100) if r < 0.97 else rng.randint(100, 3000)


INTERESTING_BYTES = b"\x00\x01\x7f\x80\xff\t\n\r \x0b\x0c{}-+.eE0123456789:#"


def _byte_flip(data: bytearray, rng) -> None:
    if data:
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)


def _byte_set(data: bytearray, rng) -> None:
    if data:
        i = rng.randrange(len(data))
        data[i] = rng.choice(INTERESTING_BYTES) if rng.random() < 0.5 else rng.randrange(256)


def _truncate(data: bytearray, rng) -> None:
    del data[rng.randrange(len(data) + 1):]


def _delete_range(data: bytearray, rng) -> None:
    if data:
        i = rng.randrange(len(data))
        del data[i:i + rng.randint(1, 32)]


def _insert_bytes(data: bytearray, rng) -> None:
    i = rng.randrange(len(data) + 1)
    data[i:i] = bytes(rng.randrange(256) if rng.random() < 0.5 else rng.choice(INTERESTING_BYTES)
                      for _ in range(rng.randint(1, 8)))


def _duplicate_range(data: bytearray, rng) -> None:
    if data:
        i = rng.randrange(len(data))
        chunk = data[i:i + rng.randint(1, 64)]
        data[i:i] = chunk * min(_repeat_count(rng), 50)


BYTE_MUTATIONS = (_byte_flip, _byte_set, _truncate, _delete_range, _insert_bytes, _duplicate_range)

# ----------------------------------------------------------------------------------------
# BVH.

BVH_FRAMES = 2
"""Frames kept in each crop of a bundled clip (every parse stays around a millisecond)."""

NUMBERS = ("0", "-0", "1", "-1", "0.5", "-5", "7", "100", "-100", "1e3", "2.5e-3", ".5", "5.", "1e-320",
           "4.9e-324", "1e308", "-1e308", "1.7976931348623157e308", "-1.7976931348623157e308", "1e309",
           "-1e309", "3.4028235e38", "1e100", "123456789012345678901234567890", "4294967296", "2147483648",
           "-2147483649", "18446744073709551617", "9" * 30, "9" * 5000, "0" * 200 + "1", "0x10", "1_000",
           "1,5", "++1", "--1", "1e", "e5", ".", "-", "nan", "NaN", "-nan", "inf", "-inf", "Infinity",
           "-Infinity", "infinity", "1e-5000", "\u0663", "\u00b2", "\uff11")
"""Number-like tokens: edge values, overflow, NaN/inf spellings, counts, non-ASCII digits."""
KEYWORDS = ("HIERARCHY", "ROOT", "JOINT", "End", "Site", "End Site", "OFFSET", "CHANNELS", "MOTION", "Frames:",
            "Frame", "Time:", "Frame Time:", "{", "}", "{}", "}}", "{ }", "Xposition", "Yposition", "Zposition",
            "Xrotation", "Yrotation", "Zrotation", "Wrotation", "xrotation", "CHANNELS 0", "CHANNELS 3",
            "CHANNELS -1", "CHANNELS 99999", "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
            "Yrotation", "OFFSET 0 0 0", "OFFSET nan 0 0", "JOINT j\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation "
            "Xrotation Yrotation", "End Site\n{\nOFFSET 1 2 3\n}", "Frames: 0", "Frames: -1",
            "Frames: 99999999999999999999", "Frame Time: 0", "Frame Time: -0.01", "Frame Time: nan",
            "Frame Time: 1e-320", "ROOT r\n{\nOFFSET 0 0 0\n}", "\ufeff", "\x00", "\t", "\r", "\r\n", "\n\n",
            "\x0c", "\x85", "\u2028", "\u00e9", "#", "//", "")
"""Structure tokens: keywords, braces, whole clauses, odd whitespace and characters."""
TOKENS = NUMBERS + KEYWORDS

_SPLIT_TOKENS = re.compile(rb"(\s+)")
_NUMBER = re.compile(rb"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def _token_text(rng) -> bytes:
    return rng.choice(TOKENS).encode("utf-8")


def _tokens(data: bytearray) -> list[bytes]:
    return _SPLIT_TOKENS.split(bytes(data))  # even indices: tokens (maybe empty), odd: whitespace


def _set_tokens(data: bytearray, parts: list[bytes]) -> None:
    data[:] = b"".join(parts)


def _token_indices(parts: list[bytes]) -> list[int]:
    return [i for i in range(0, len(parts), 2) if parts[i]]


def _token_delete(data: bytearray, rng) -> None:
    parts = _tokens(data)
    idx = _token_indices(parts)
    if idx:
        parts[rng.choice(idx)] = b""
        _set_tokens(data, parts)


def _token_duplicate(data: bytearray, rng) -> None:
    parts = _tokens(data)
    idx = _token_indices(parts)
    if idx:
        i = rng.choice(idx)
        parts[i] = b" ".join([parts[i]] * _repeat_count(rng))
        _set_tokens(data, parts)


def _token_insert(data: bytearray, rng) -> None:
    parts = _tokens(data)
    i = rng.randrange(0, len(parts), 2)
    sep = rng.choice((b" ", b"\n", b"\t", b""))
    parts[i] = (parts[i] + sep + _token_text(rng)) if rng.random() < 0.5 else (_token_text(rng) + sep + parts[i])
    _set_tokens(data, parts)


def _token_replace(data: bytearray, rng) -> None:
    parts = _tokens(data)
    idx = _token_indices(parts)
    if idx:
        parts[rng.choice(idx)] = _token_text(rng)
        _set_tokens(data, parts)


def _number_replace(data: bytearray, rng) -> None:
    parts = _tokens(data)
    idx = [i for i in _token_indices(parts) if _NUMBER.fullmatch(parts[i])]
    if idx:
        for _ in range(_count(rng)):
            parts[rng.choice(idx)] = rng.choice(NUMBERS).encode("utf-8")
        _set_tokens(data, parts)


def _numbers_extreme(data: bytearray, rng) -> None:
    """Many numbers at once set to huge values of one sign (overflow along a joint chain)."""
    parts = _tokens(data)
    idx = [i for i in _token_indices(parts) if _NUMBER.fullmatch(parts[i])]
    if idx:
        value = rng.choice((b"1e308", b"1.7976931348623157e308", b"1e200", b"3e12", b"1e12"))
        sign = rng.choice((b"", b"-"))
        for i in rng.sample(idx, max(1, int(len(idx) * rng.choice((0.05, 0.3, 1.0))))):
            parts[i] = sign + value
        _set_tokens(data, parts)


def _lines(data: bytearray) -> list[bytes]:
    return bytes(data).split(b"\n")


def _line_swap(data: bytearray, rng) -> None:
    lines = _lines(data)
    if len(lines) > 1:
        i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
        data[:] = b"\n".join(lines)


def _line_delete(data: bytearray, rng) -> None:
    lines = _lines(data)
    i = rng.randrange(len(lines))
    del lines[i:i + (1 if rng.random() < 0.7 else rng.randint(2, 8))]
    data[:] = b"\n".join(lines)


def _line_repeat(data: bytearray, rng) -> None:
    """Repeat a line or a block of lines (a JOINT header repeated: deep nesting)."""
    lines = _lines(data)
    i = rng.randrange(len(lines))
    block = lines[i:i + (1 if rng.random() < 0.5 else rng.randint(2, 4))]
    lines[i:i] = block * (_repeat_count(rng) - 1)
    data[:] = b"\n".join(lines)


def _line_move(data: bytearray, rng) -> None:
    lines = _lines(data)
    if len(lines) > 1:
        line = lines.pop(rng.randrange(len(lines)))
        lines.insert(rng.randrange(len(lines) + 1), line)
        data[:] = b"\n".join(lines)


BVH_MUTATIONS = BYTE_MUTATIONS + (
    _token_delete, _token_duplicate, _token_insert, _token_insert, _token_replace, _number_replace,
    _number_replace, _numbers_extreme, _line_swap, _line_delete, _line_repeat, _line_move)

SMALL_BVH = """HIERARCHY
ROOT Hips
{
\tOFFSET 0.0 90.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
\tJOINT Spine
\t{
\t\tOFFSET 0.0 10.0 0.0
\t\tCHANNELS 3 Xrotation Zrotation Yrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0.0 30.0 1.0e-1
\t\t\tCHANNELS 1 Zrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 10 0
\t\t\t}
\t\t}
\t}
\tJOINT LeftLeg
\t{
\t\tOFFSET 10.0 -5.0 0.0
\t\tCHANNELS 2 Yposition Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -40 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.01
1.0 90.0 -2.0 10.0 -5.0 3.0 1.0 2.0 3.0 45.0 -5.0 30.0
1.5 91.0 -2.5 12.0 -6.0 4.0 2.0 3.0 4.0 -45.0 -4.0 -30.0
"""
"""A small hand-written clip: several rotation orders, channel subsets, End Sites."""


def crop_bvh(text: str, frames: int = BVH_FRAMES) -> str:
    """The clip ``text`` cut to its first ``frames`` frames (the file's own formatting kept)."""
    lines = text.split("\n")
    i = next(k for k, line in enumerate(lines) if line.strip() == "MOTION")
    data = [line for line in lines[i + 3:] if line.strip()][:frames]
    return "\n".join(lines[:i + 1] + [f"Frames:\t{len(data)}", lines[i + 2]] + data) + "\n"


def bvh_seeds() -> list[bytes]:
    """Valid small BVH files: crops of the bundled clips (2 frames; the walk also at 0 and 1
    frames and with CRLF line ends) and :data:`SMALL_BVH`."""
    seeds = []
    for name in sample_names():
        text = sample_path(name).read_text(encoding="utf-8")
        seeds.append(crop_bvh(text).encode())
        if name == "bandai_walk":
            seeds += [crop_bvh(text, 0).encode(), crop_bvh(text, 1).replace("\n", "\r\n").encode()]
    seeds += [SMALL_BVH.encode(), SMALL_BVH.replace("\n", "\r\n").encode()]
    return seeds


def mutate_bvh(seeds: list[bytes], rng) -> bytes:
    """One mutated BVH file: a seed with 1-8 stacked mutations (sometimes spliced with another seed)."""
    data = bytearray(rng.choice(seeds))
    if rng.random() < 0.03:  # splice: the head of one seed, the tail of another
        other = rng.choice(seeds)
        data = data[:rng.randrange(len(data) + 1)] + other[rng.randrange(len(other) + 1):]
    for _ in range(_count(rng)):
        rng.choice(BVH_MUTATIONS)(data, rng)
    return bytes(data)


def _write(path: Path, data: bytes) -> None:
    """``path.write_bytes(data)`` without truncating to 0 first (on ext4 that forces a disk flush:
    ~0.7 ms per file instead of ~20 µs)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)
        os.ftruncate(fd, len(data))
    finally:
        os.close(fd)


def check_file(data: bytes, path: Path, read) -> str:
    """Write ``data`` to ``path``, read it with ``read`` (``read_bvh``, ``read_gltf``) and run forward
    kinematics.

    Returns ``"accepted"`` or ``"rejected"`` (a BVHError, or a subclass, naming the file); raises
    :class:`FuzzFailure` for a broken property and lets any other exception through.
    """
    _write(path, data)
    try:
        motion = read(path)
        pos = motion.global_positions(include_end_sites=True)
    except BVHError as e:
        if not str(e).startswith(str(path)):
            raise FuzzFailure(f"{type(e).__name__} message does not name the file", str(e)) from e
        return "rejected"
    if not np.isfinite(pos).all():
        raise FuzzFailure(f"{read.__name__} accepted the file but forward kinematics gives non-finite positions",
                          f"{motion.n_frames} frames, {motion.n_joints} joints")
    return "accepted"


def check_bvh(data: bytes, path: Path) -> str:
    """:func:`check_file` with ``read_bvh``."""
    return check_file(data, path, read_bvh)


# ----------------------------------------------------------------------------------------
# glTF.

GLTF_VALUES = (-1, 0, 1, 2, 3, 10**9, 10**15, -10**9, None, "", [], {}, 1e308, -1e308, 0.5, "LINEAR", "STEP",
               "CUBICSPLINE", "rotation", "translation", "scale", "weights", [0], [0, 0, 0, 1], [1e308, 0, 0],
               True, "xxxxx")
"""Values a glTF JSON field is set to: wrong types, indices out of range, huge counts, enum words."""


def gltf_seeds() -> list[tuple[str, bytes]]:
    """Valid small glTF files ``(suffix, bytes)``: 3-frame crops of the bundled clips as stride writes
    them (``.glb``) and the same documents as JSON with a data-URI buffer (``.gltf``)."""
    import base64

    from stride.io.gltf import build_gltf

    seeds = []
    for name in sample_names():
        gltf = build_gltf(read_bvh(sample_path(name)).crop(0, 3))
        seeds.append((".glb", b"".join(gltf.save_to_bytes())))
        blob = gltf.binary_blob()
        gltf.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
        seeds.append((".gltf", gltf.to_json().encode()))
    return seeds


def _json_mutation(doc, rng) -> None:
    """Set, delete or duplicate one field found by a random walk of up to 5 steps into ``doc``."""
    node, path = doc, []
    for _ in range(rng.randint(1, 5)):
        if not isinstance(node, (dict, list)) or not node:
            break
        key = rng.choice(list(node)) if isinstance(node, dict) else rng.randrange(len(node))
        path.append((node, key))
        node = node[key]
    if not path:
        return
    parent, key = path[-1]
    r = rng.random()
    if r < 0.7:  # copies: the values are shared, and a later mutation may walk into one
        parent[key] = copy.deepcopy(rng.choice(GLTF_VALUES))
    elif isinstance(parent, dict):
        del parent[key]
    else:
        parent.append(copy.deepcopy(parent[key]))


def mutate_gltf(seeds: list[tuple[str, bytes]], rng) -> tuple[str, bytes]:
    """One mutated glTF file ``(suffix, bytes)``: a binary seed with 1-6 byte mutations, or a JSON
    seed with 1-4 field mutations (:func:`_json_mutation`)."""
    import json

    suffix, data = rng.choice(seeds)
    if suffix == ".glb":
        data = bytearray(data)
        for _ in range(rng.randint(1, 6)):
            rng.choice(BYTE_MUTATIONS)(data, rng)
        return suffix, bytes(data)
    doc = json.loads(data)
    for _ in range(rng.randint(1, 4)):
        _json_mutation(doc, rng)
    return suffix, json.dumps(doc).encode()


def check_gltf(data: bytes, path: Path) -> str:
    """:func:`check_file` with ``read_gltf`` (its refusal, :class:`~stride.io.gltf.GLTFError`, is a BVHError)."""
    from stride.io.gltf import read_gltf

    return check_file(data, path, read_gltf)


# ----------------------------------------------------------------------------------------
# VMC.

MAX_DATAGRAM = 65507
"""Largest UDP payload (IPv4): a mutated packet is cut to it."""
FLOAT32_VALUES = (0.0, -0.0, 1.0, -1.0, 0.5, 1e-45, 1.17549435e-38, 1e-10, 1e3, 1e6, 1e9, 1e12, 1e17, 1e20,
                  1e30, 3.4028235e38, -3.4028235e38, -1e9, -1e20, math.inf, -math.inf, math.nan)
"""Edge float32 values: denormals, huge magnitudes (positions, times), infinities, NaN."""
INT32_VALUES = (0, 1, -1, 2, 3, 4, 7, 8, 16, 20, 64, 255, 1 << 15, 1 << 16, 0x7FFFFFFF, -0x80000000, 65536 * 4)
"""Edge int32 values: element sizes, string lengths, counts."""
TYPE_TAGS = b"ifsbhdtcrmTFNI[]S x,\x00"
"""OSC type tag characters (valid, array brackets, unknown ones)."""
ADDRESSES = ("/VMC/Ext/Bone/Pos", "/VMC/Ext/Root/Pos", "/VMC/Ext/T", "/VMC/Ext/OK", "/VMC/Ext/Blend/Val",
             "/VMC/Ext/Blend/Apply", "/VMC/Ext/Bone/Po", "/VMC/Ext/Root/Pos/", "/", "", "#bundle",
             "/VMC/Ext/Bone/Pos\x00x")
BONE_NAMES = ("Hips", "Spine", "Chest", "Head", "LeftFoot", "RightHand", "LeftToes", "LeftIndexProximal",
              "TailBone", "", "hips", "Hips\x00", "\u00e9", "x" * 300)


def _elements(data: bytes, start: int = 16, depth: int = 0) -> list[tuple[int, int, int]]:
    """``(offset of the size field, size, depth)`` of the elements of the bundle at ``start - 16``,
    recursively for nested bundles; tolerant of garbage (stops at the first impossible size)."""
    out = []
    i = start
    while i + 4 <= len(data):
        size = struct.unpack_from(">i", data, i)[0]
        if size < 0 or i + 4 + size > len(data):
            break
        out.append((i, size, depth))
        if depth < 4 and data[i + 4:i + 12] == b"#bundle\x00":
            out += _elements(data, i + 4 + 16, depth + 1)
        i += 4 + size
    return out


def _message_at(data: bytes) -> tuple[bytes, list[tuple[int, str]]]:
    """The OSC type tags of the message ``data`` and ``(offset, tag)`` of its fixed-size arguments."""
    end = data.find(b"\x00")
    if end < 0:
        return b"", []
    i = (end + 4) & ~3
    if i >= len(data) or data[i:i + 1] != b",":
        return b"", []
    tend = data.find(b"\x00", i)
    if tend < 0:
        return b"", []
    tags = data[i + 1:tend]
    j = (tend + 4) & ~3
    args = []
    for t in tags.decode("latin-1"):
        if t in "ifrmc":
            args.append((j, t))
            j += 4
        elif t in "hdt":
            args.append((j, t))
            j += 8
        elif t == "s":
            e = data.find(b"\x00", j)
            if e < 0:
                break
            args.append((j, t))
            j = (e + 4) & ~3
        elif t == "b" and j + 4 <= len(data):
            n = struct.unpack_from(">i", data, j)[0]
            j += 4 + ((max(n, 0) + 3) & ~3)
        elif t not in "TFNI[]":
            break
    return tags, args


def _vmc_value(data: bytearray, rng) -> None:
    """Overwrite a float/int argument (or a 4-byte word) with an edge value."""
    elements = [e for e in _elements(bytes(data)) if e[1] > 0] or [(-4, len(data), 0)]
    off, size, _ = rng.choice(elements)
    body = bytes(data[off + 4:off + 4 + size])
    _, args = _message_at(body)
    args = [(o, t) for o, t in args if t in "fid" and o + (8 if t == "d" else 4) <= len(body)]
    if args:
        o, t = rng.choice(args)
        at = off + 4 + o
        if t == "f":
            data[at:at + 4] = struct.pack(">f", rng.choice(FLOAT32_VALUES))
        elif t == "d":
            data[at:at + 8] = struct.pack(">d", rng.choice(FLOAT32_VALUES + (1e300, -1e300, 5e-324)))
        else:
            data[at:at + 4] = struct.pack(">i", rng.choice(INT32_VALUES))
    elif len(data) >= 4:
        at = rng.randrange(len(data) // 4) * 4
        data[at:at + 4] = struct.pack(">f", rng.choice(FLOAT32_VALUES))


def _vmc_word(data: bytearray, rng) -> None:
    """An aligned 32-bit word set to an edge int (sizes, string lengths) or float."""
    if len(data) >= 4:
        at = rng.randrange(len(data) // 4) * 4
        data[at:at + 4] = (struct.pack(">i", rng.choice(INT32_VALUES)) if rng.random() < 0.5
                           else struct.pack(">f", rng.choice(FLOAT32_VALUES)))


def _vmc_size(data: bytearray, rng) -> None:
    """A bundle element's size field off by a little or set to an edge value."""
    elements = _elements(bytes(data))
    if elements:
        off, size, _ = rng.choice(elements)
        new = (size + rng.choice((-8, -4, -1, 1, 4, 8)) if rng.random() < 0.5
               else rng.choice((-4, -8, -size - 4)) if rng.random() < 0.2 else rng.choice(INT32_VALUES))
        data[off:off + 4] = struct.pack(">i", max(min(new, 0x7FFFFFFF), -0x80000000))


def _vmc_type_tag(data: bytearray, rng) -> None:
    """A type tag of some message replaced, inserted or deleted (the arguments left as they are)."""
    elements = _elements(bytes(data)) or [(-4, len(data), 0)]
    off, size, _ = rng.choice(elements)
    body = bytes(data[off + 4:off + 4 + size])
    end = body.find(b"\x00")
    start = (end + 4) & ~3 if end >= 0 else -1
    if start < 0 or body[start:start + 1] != b",":
        return
    tend = body.find(b"\x00", start)
    if tend <= start + 1:
        return
    k = off + 4 + rng.randrange(start + 1, tend)
    r = rng.random()
    if r < 0.6:
        data[k] = rng.choice(TYPE_TAGS)
    elif r < 0.8:
        data[k:k] = bytes([rng.choice(TYPE_TAGS)])
    else:
        del data[k]


def _vmc_element_op(data: bytearray, rng) -> None:
    """Delete, duplicate, swap or truncate whole bundle elements (the bundle stays well framed)."""
    elements = [e for e in _elements(bytes(data)) if e[2] == 0]
    if not elements:
        return
    off, size, _ = rng.choice(elements)
    chunk = bytes(data[off:off + 4 + size])
    r = rng.random()
    if r < 0.3:
        del data[off:off + 4 + size]
    elif r < 0.6:
        data[off:off] = chunk * (min(_repeat_count(rng), 60) - 1 if rng.random() < 0.2 else 1)
    elif r < 0.85 and len(elements) > 1:
        off2, size2, _ = rng.choice(elements)
        a, b = sorted([(off, size), (off2, size2)])
        if a[0] + 4 + a[1] <= b[0]:
            ca, cb = bytes(data[a[0]:a[0] + 4 + a[1]]), bytes(data[b[0]:b[0] + 4 + b[1]])
            data[b[0]:b[0] + 4 + b[1]] = ca
            data[a[0]:a[0] + 4 + a[1]] = cb
    else:  # keep the element framed but cut its content (a truncated last argument)
        cut = rng.randrange(size + 1) & ~3 if rng.random() < 0.7 else rng.randrange(size + 1)
        data[off:off + 4 + size] = struct.pack(">i", cut) + chunk[4:4 + cut]


def _vmc_string(data: bytearray, rng) -> None:
    """An address or bone name replaced by another (the message re-framed)."""
    elements = [e for e in _elements(bytes(data)) if e[1] > 0]
    if not elements:
        return
    off, size, _ = rng.choice(elements)
    body = bytes(data[off + 4:off + 4 + size])
    if body.startswith(b"#bundle"):
        return
    tags, _ = _message_at(body)
    try:
        params = OscMessage(body).params
    except Exception:
        return
    address = body[:body.find(b"\x00")].decode("latin-1")
    types = tags.decode("latin-1")
    if rng.random() < 0.5 or not params or not isinstance(params[0], str):
        address = rng.choice(ADDRESSES)
    else:
        params = [rng.choice(BONE_NAMES), *params[1:]]
    if len(types) != len(params) or set(types) - set("ifsdh"):
        return
    try:
        new = build_message(address, params, types).dgram
    except Exception:
        return
    data[off:off + 4 + size] = struct.pack(">i", len(new)) + new


def _vmc_args(data: bytearray, rng) -> None:
    """A message rebuilt with arguments dropped, added or retyped (well-formed OSC, wrong VMC)."""
    elements = [e for e in _elements(bytes(data)) if e[1] > 0]
    if not elements:
        return
    off, size, _ = rng.choice(elements)
    body = bytes(data[off + 4:off + 4 + size])
    try:
        msg = OscMessage(body)
    except Exception:
        return
    tags, _ = _message_at(body)
    types, params = list(tags.decode("latin-1")), list(msg.params)
    if len(types) != len(params) or set(types) - set("ifsdh"):
        return
    r = rng.random()
    if r < 0.3 and params:
        k = rng.randrange(len(params))
        del types[k], params[k]
    elif r < 0.55:
        k = rng.randrange(len(params) + 1)
        t = rng.choice("ifsd")
        types.insert(k, t)
        params.insert(k, rng.choice(BONE_NAMES) if t == "s" else rng.choice(FLOAT32_VALUES[:-3]))
    elif params:
        k = rng.randrange(len(params))
        t = rng.choice("ifsdh")
        types[k] = t
        params[k] = (rng.choice(BONE_NAMES) if t == "s" else rng.choice(INT32_VALUES) if t in "ih"
                     else rng.choice(FLOAT32_VALUES))
    try:
        new = build_message(msg.address, params, "".join(types)).dgram
    except Exception:
        return
    data[off:off + 4 + size] = struct.pack(">i", len(new)) + new


def _vmc_nest(data: bytearray, rng) -> None:
    """The packet wrapped in bundles, 1 to thousands deep (cut to a datagram later)."""
    depth = min(_repeat_count(rng), 3000)
    body = bytes(data)
    head = b"#bundle\x00" + struct.pack(">q", 1)
    for _ in range(depth):
        body = head + struct.pack(">i", len(body)) + body
        if len(body) > MAX_DATAGRAM:
            break
    data[:] = body


def _vmc_truncate(data: bytearray, rng) -> None:
    cut = rng.randrange(len(data) + 1)
    del data[(cut & ~3) if rng.random() < 0.7 else cut:]


VMC_MUTATIONS = BYTE_MUTATIONS + (
    _vmc_value, _vmc_value, _vmc_value, _vmc_word, _vmc_size, _vmc_type_tag, _vmc_element_op, _vmc_element_op,
    _vmc_string, _vmc_args, _vmc_args, _vmc_nest, _vmc_truncate)


class VMCSeeds:
    """Valid VMC packets, built like the relay's own test sender (:class:`~stride.live.VMCReplayer`)
    from the bundled walk: full frames (Root, 22 bones, OK, T), frames with rotated bones, without
    time or root, with extra messages, a nested bundle, and lone messages."""

    FRAMES = 32

    def __init__(self):
        rep = live.VMCReplayer(sample_path("bandai_walk"))
        self.replayer = rep
        self.frames = [rep.bundle(i, 0.0) for i in range(self.FRAMES)]  # time set by with_time()
        extra = [live.build_message("/VMC/Ext/Blend/Val", ["Joy", 0.5]), live.build_message("/VMC/Ext/Blend/Apply", []),
                 live.build_message("/VMC/Ext/Bone/Pos", ["LeftIndexProximal", 0.01, 0.0, 0.02, 0.0, 0.0, 0.0, 1.0])]
        others = []
        msgs = rep._messages(5)
        quats = np.random.default_rng(1).normal(size=(len(msgs), 4))
        quats /= np.linalg.norm(quats, axis=1, keepdims=True)  # random unit quaternions

        def bundle(contents) -> bytes:
            b = OscBundleBuilder(IMMEDIATELY)
            for c in contents:
                b.add_content(c)
            return b.build().dgram

        root = live.build_message(live.ROOT_ADDRESS, ["root", 0.1, 0.0, -0.2, 0.0, 0.0, 0.0, 1.0])
        root_scaled = live.build_message(live.ROOT_ADDRESS, ["root", 0.1, 0.0, -0.2, 0.0, 0.38, 0.0, 0.92,
                                                             1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
        time_msg = live.build_message(live.TIME_ADDRESS, [0.0])
        rotated = [build_message(live.BONE_ADDRESS, [m.params[0], *m.params[1:4], *q]) for m, q in zip(msgs, quats)]
        others.append(bundle([root_scaled, *rotated, rep._ok, time_msg]))                 # rotations, scaled root
        others.append(bundle([root, *msgs, *extra, rep._ok, time_msg]))                    # extra messages
        others.append(bundle([*msgs, time_msg]))                                           # no root
        others.append(bundle([root, *msgs[:len(msgs) // 2], rep._ok, time_msg]))           # incomplete frame
        inner = OscBundleBuilder(IMMEDIATELY)
        for m in msgs:
            inner.add_content(m)
        others.append(bundle([root, inner.build(), rep._ok, time_msg]))                    # nested bundle
        self.timed = self.frames + others  # all end with the /VMC/Ext/T message: time patchable
        self.untimed = [bundle([root, *msgs, rep._ok]), msgs[0].dgram, root.dgram, time_msg.dgram, rep._ok.dgram,
                        extra[0].dgram, bundle([]), bundle([extra[0]])]

    @staticmethod
    def with_time(packet: bytes, t: float) -> bytes:
        """A timed seed with its /VMC/Ext/T value (the packet's last 4 bytes) set to ``t``."""
        return packet[:-4] + struct.pack(">f", t)


class VMCHarness:
    """A relay fed packets with injected receive times (no network I/O: forwarding is counted,
    not sent; the sockets the relay opens are closed by :meth:`close`).

    A stream of inputs is grouped in *chunks* (fresh relay, stream time from 0): input ``i`` of a
    campaign depends only on the seed and the inputs of its chunk, so a failure is reproduced by
    re-running that chunk.
    """

    CHUNK = 100

    def __init__(self, runner=None, seeds: VMCSeeds | None = None, delay: int = 8):
        from stride.prediction.core import Runner

        self.runner = runner if runner is not None else Runner("unet", threads=1)
        self.seeds = seeds or VMCSeeds()
        self.delay = delay
        self.relay = None
        self.problem = None
        self.last_packet = b""
        self.forwarded = 0

    def new_relay(self, reorder: int = 0):
        self.close()
        r = live.VMCRelay("127.0.0.1:0", "127.0.0.1:9", self.runner, self.delay, reorder=reorder,
                          status_every=None, sink=self._sent)
        forward = r._forward

        def checked_forward(f, pelvis, trigger):
            if not np.all(np.isfinite(pelvis)) and self.problem is None:
                self.problem = FuzzFailure("relay forwards a non-finite root position", f"{pelvis} at t={f.time}")
            forward(f, pelvis, trigger)

        event = r._event

        def recorded_event(kind, detail, exc=False):
            if kind in ("errors", "send_errors") and self.problem is None:
                # detail: "internal error on a packet: TypeError: ...": the failure is "TypeError"
                what = detail.split(": ")[1] if detail.count(": ") else detail
                self.problem = FuzzFailure(f"packet reached the relay's safety net ({kind}): {what}", detail)
            event(kind, detail, exc)

        planted = r._planted

        def checked_planted(f, pelvis, data):
            out = planted(f, pelvis, data)
            if out is not data and self.problem is None:  # legs turned: the same size, finite legs
                bad = len(out) != len(data) or not all(
                    math.isfinite(x) for m in bundle_messages(OscBundle(out)) if m.address == live.BONE_ADDRESS
                    and m.params[0] in LEG_BONES for x in m.params[1:])
                if bad:
                    self.problem = FuzzFailure("relay forwards planted legs of another size or not finite",
                                               f"at t={f.time}")
            return out

        r._forward = checked_forward
        r._planted = checked_planted
        r._event = recorded_event
        self.relay = r
        self.problem = None
        self.clock = 0.0   # receive time (s), injected
        self.stream = 0.0  # sender time of the next clean frame (s)
        self.frame = 0
        return r

    def _sent(self, data: bytes) -> None:
        self.forwarded += 1

    def close(self) -> None:
        if self.relay is not None:
            self.relay.close()
            self.relay = None

    def feed(self, data: bytes, dt: float = 0.01) -> None:
        """One packet at the next receive time; raises :class:`FuzzFailure` if it reached the safety net."""
        r = self.relay
        before = r.stats["errors"], r.stats["send_errors"]
        r.poll(self.clock + dt)  # the timers run while waiting for the packet (idle flush after a pause)
        self.clock += dt
        r.handle_packet(data, self.clock)
        r.poll(self.clock)
        if self.problem is not None:
            raise self.problem
        if (r.stats["errors"], r.stats["send_errors"]) != before:
            raise FuzzFailure("packet reached the relay's safety net", str(r.stats))

    def clean_packet(self) -> bytes:
        """The next frame of the walk, continuing the stream's time."""
        s = self.seeds
        self.frame += 1
        self.stream += 0.01
        return s.with_time(s.frames[self.frame % len(s.frames)], self.stream)

    def mutated_packet(self, rng) -> bytes:
        s = self.seeds
        r = rng.random()
        if r < 0.85:  # mostly the stream's own time; sometimes a step back (late frame) or a restart
            shift = rng.choice((0.0, 0.0, 0.005, 0.01)) if rng.random() < 0.9 else rng.choice((-0.01, -0.02, -2.0))
            base = s.with_time(rng.choice(s.timed), self.stream + shift)
        else:
            base = rng.choice(s.untimed)
        data = bytearray(base)
        for _ in range(_count(rng)):
            rng.choice(VMC_MUTATIONS)(data, rng)
        return bytes(data[:MAX_DATAGRAM])  # what one UDP datagram can carry

    def run_input(self, rng) -> bytes:
        """One fuzz input: maybe a few clean frames (keeps a stream going), then a mutated packet;
        sometimes an idle pause (the relay flushes).  Returns the mutated packet."""
        for _ in range(rng.choice((0, 0, 1))):
            self.feed(self.clean_packet())
        packet = self.last_packet = self.mutated_packet(rng)
        self.feed(packet)
        if rng.random() < 0.02:
            self.feed(self.clean_packet(), dt=0.5)  # after an idle flush: a new stream
        return packet

    def start_chunk(self, seed: int, chunk: int):
        """A fresh relay for chunk ``chunk`` (reorder buffer on for every third chunk)."""
        return self.new_relay(reorder=1 if chunk % 3 == 2 else 0)

    @staticmethod
    @contextlib.contextmanager
    def quiet():
        """Context: logging off (each fresh relay logs its first three events of a kind, python-osc
        a warning per unparseable bundle element)."""
        logging.disable(logging.CRITICAL)
        try:
            yield
        finally:
            logging.disable(logging.NOTSET)


def _run_files(target: str, seed: int, start: int, count: int, make_input, timeout, on_failure) -> dict[str, int]:
    """Inputs ``start .. start + count - 1`` of file campaign ``target``/``seed``: ``make_input(rng)``
    gives ``(data, check)``, ``check(data)`` its outcome; returns outcome counts.  A failure (any
    exception but BVHError, a broken property, a timeout) calls ``on_failure(index, data, exc)`` if
    given (then the run goes on), else propagates."""
    counts = {"accepted": 0, "rejected": 0, "failures": 0}
    with np.errstate(all="ignore"):
        for i in range(start, start + count):
            data, check = make_input(input_rng(seed, i, target))
            try:
                with time_limit(timeout):
                    counts[check(data)] += 1
            except (Exception, FuzzTimeout) as e:
                if on_failure is None:
                    raise
                counts["failures"] += 1
                on_failure(i, data, e)
    return counts


def run_bvh(seed: int, start: int, count: int, path: Path, seeds: list[bytes] | None = None,
            timeout: float | None = None, on_failure=None) -> dict[str, int]:
    """Inputs ``start .. start + count - 1`` of BVH campaign ``seed`` (:func:`_run_files`)."""
    seeds = seeds or bvh_seeds()
    return _run_files("bvh", seed, start, count, lambda rng: (mutate_bvh(seeds, rng), lambda d: check_bvh(d, path)),
                      timeout, on_failure)


def run_gltf(seed: int, start: int, count: int, folder: Path, timeout: float | None = None,
             on_failure=None) -> dict[str, int]:
    """Inputs ``start .. start + count - 1`` of glTF campaign ``seed``, files in ``folder`` (:func:`_run_files`)."""
    seeds = gltf_seeds()

    def make_input(rng):
        suffix, data = mutate_gltf(seeds, rng)
        return data, lambda d: check_gltf(d, folder / f"fuzz{suffix}")

    return _run_files("gltf", seed, start, count, make_input, timeout, on_failure)


def run_vmc(harness: VMCHarness, seed: int, start: int, count: int, timeout: float | None = None,
            on_failure=None) -> dict[str, int]:
    """Inputs ``start .. start + count - 1`` of VMC campaign ``seed`` (a fresh relay at every chunk
    boundary, :attr:`VMCHarness.CHUNK`); returns the relay's summed counters plus ``failures``."""
    totals: dict[str, int] = {"failures": 0}

    def collect():
        if harness.relay is not None:
            for k, v in harness.relay.stats.items():
                totals[k] = totals.get(k, 0) + v

    with harness.quiet(), np.errstate(all="ignore"):
        i = start
        while i < start + count:
            chunk = i // harness.CHUNK
            collect()
            harness.start_chunk(seed, chunk)
            first = chunk * harness.CHUNK
            for k in range(first, min((chunk + 1) * harness.CHUNK, start + count)):
                rng = input_rng(seed, k, "vmc")
                if k < i:  # inputs of the chunk before `start`: replayed for the relay's state
                    with contextlib.suppress(Exception, FuzzTimeout):
                        harness.run_input(rng)
                    continue
                harness.last_packet = b""
                try:
                    with time_limit(timeout):
                        harness.run_input(rng)
                except (Exception, FuzzTimeout) as e:
                    if on_failure is None:
                        raise
                    totals["failures"] += 1
                    on_failure(k, harness.last_packet, e)
                    harness.start_chunk(seed, chunk)  # the relay may be in a broken state: a fresh one
            i = (chunk + 1) * harness.CHUNK
        collect()
        harness.close()
    totals["forwarded"] = harness.forwarded
    return totals
