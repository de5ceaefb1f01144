"""BVH motion files: reading, writing, forward kinematics and resampling.

Conventions (those of the BVH format; nothing here converts units or up axes):

- Lengths are in the file's own units ("file units": cm for Bandai Namco, about 5.6 cm for
  CMU), angles in the file are degrees.
- Joints are kept in file order, which is depth-first: every joint's parent comes before it.
  End Sites are not joints; their offsets are kept in :attr:`Motion.end_sites`.
- A joint's rotation is the product of its rotation channels in the order listed, each about
  the joint's own (rotated) axes: ``CHANNELS 3 Zrotation Xrotation Yrotation`` means
  ``R = Rz @ Rx @ Ry``, i.e. scipy ``Rotation.from_euler("ZXY", ...)`` (intrinsic).
- A joint's translation in its parent frame is its OFFSET, except on the axes it has
  position channels for: those *replace* the offset (they do not add to it).
- Quaternions are scalar-last ``(x, y, z, w)``, as in :mod:`scipy.spatial.transform`.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from itertools import chain
from pathlib import Path

import numpy as np

from stride import geometry

from stride.io.atomic import atomic_write

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "data"
CHANNEL_NAMES = tuple(axis + kind for kind in ("position", "rotation") for axis in "XYZ")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


class BVHError(ValueError):
    """A BVH file that cannot be read or written.

    The message names the file, the line (when known) and what was expected there;
    the parts are also kept as :attr:`path`, :attr:`line` (1-based or None) and :attr:`problem`.
    """

    def __init__(self, path: str | os.PathLike | None, problem: str, line: int | None = None):
        super().__init__(path, problem, line)
        self.path = os.fspath(path) if path is not None else None
        self.problem, self.line = problem, None if line is None else int(line)

    def __str__(self) -> str:
        where = self.path or "<motion>"
        return f"{where}: line {self.line}: {self.problem}" if self.line else f"{where}: {self.problem}"


def read_input_bytes(path: str, error: type = BVHError, expected: str | None = None) -> bytes:
    """The bytes of an input file, or ``error(path, ...)`` (a :class:`BVHError` subclass) saying
    why it cannot be read; with ``expected`` (what the file should be, e.g. ``"an FBX file"``), an
    empty file is refused too."""
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise error(path, f"cannot read the file: {e.strerror or e}") from None
    if expected and not raw:
        raise error(path, f"the file is empty: expected {expected}")
    return raw


@dataclass(eq=False)
class Motion:
    """A BVH clip: skeleton (hierarchy) plus the raw channel values of every frame.

    Shapes: ``F`` frames, ``J`` joints, ``C`` channels in all (``sum(len(c) for c in channels)``).
    Derived motions (:meth:`crop`, :meth:`resampled`, ``with_*``) keep :attr:`path`, so that
    :func:`write_bvh` also refuses to write them over the file they came from.
    """

    joint_names: list[str]
    """``J`` joint names in file order (End Sites are not joints)."""
    parents: np.ndarray
    """``(J,)`` int64 parent index of each joint, -1 for the root (joint 0)."""
    offsets: np.ndarray
    """``(J, 3)`` float64 OFFSET of each joint, file units."""
    channels: list[tuple[str, ...]]
    """Per joint, its channel names exactly as in the file, e.g. ``("Zrotation", "Xrotation", "Yrotation")``."""
    channel_values: np.ndarray
    """``(F, C)`` float64 MOTION block: positions in file units, rotations in degrees."""
    frame_time: float
    """Seconds per frame, as in the file."""
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    """Joint index -> End Site OFFSET ``(3,)`` in file units, for the joints that have one."""
    path: str | None = None
    """The file the motion came from, if any."""

    def __post_init__(self) -> None:
        self.joint_names = list(self.joint_names)
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        self.channels = [tuple(c) for c in self.channels]
        self.channel_values = np.asarray(self.channel_values, dtype=np.float64)
        self.frame_time = float(self.frame_time)
        self.end_sites = {int(j): np.asarray(o, dtype=np.float64) for j, o in self.end_sites.items()}
        self.path = os.fspath(self.path) if self.path is not None else None
        J = len(self.joint_names)
        n_channels = sum(map(len, self.channels))
        if J == 0 or self.parents.shape != (J,) or self.offsets.shape != (J, 3) or len(self.channels) != J:
            raise ValueError(f"a motion needs J >= 1 joints with parents (J,), offsets (J, 3) and J channel "
                             f"tuples; got {J} names, parents {self.parents.shape}, offsets "
                             f"{self.offsets.shape}, {len(self.channels)} channel tuples")
        if self.channel_values.ndim != 2 or self.channel_values.shape[1] != n_channels:
            raise ValueError(f"channel_values has shape {self.channel_values.shape}, "
                             f"expected (frames, {n_channels})")
        if not (math.isfinite(self.frame_time) and self.frame_time > 0):
            raise ValueError(f"frame_time must be a positive number of seconds, got {self.frame_time}")
        if self.parents[0] != -1:
            raise ValueError("joint 0 must be the root (parent -1)")
        for j in range(1, J):  # depth-first order: the parent is an ancestor-or-self of joint j-1
            p, a = self.parents[j], j - 1
            while a > p:
                a = self.parents[a]
            if p < 0 or a != p:
                raise ValueError(f"joint {j} ({self.joint_names[j]!r}): joints must be in depth-first "
                                 f"order (each parent an ancestor of the joint before)")
        for j, chans in enumerate(self.channels):
            if set(chans) - set(CHANNEL_NAMES) or len(set(chans)) != len(chans):
                raise ValueError(f"joint {self.joint_names[j]!r}: bad channels {chans}")
        if set(self.end_sites) - set(range(J)) or any(o.shape != (3,) for o in self.end_sites.values()):
            raise ValueError("end_sites must map joint indices to (3,) offsets")

        # Column layout of channel_values.
        starts = np.cumsum([0] + [len(c) for c in self.channels])
        pos = np.array([(starts[j] + k, j, _AXIS[c[0]]) for j, chans in enumerate(self.channels)
                        for k, c in enumerate(chans) if c.endswith("position")], dtype=np.int64).reshape(-1, 3)
        self._pos_cols, self._pos_joints, self._pos_axes = pos.T
        # Euler order (e.g. "ZXY") -> (joint indices (Jg,), their rotation columns (Jg, len(order))).
        groups: dict[str, tuple[list[int], list[list[int]]]] = {}
        for j, chans in enumerate(self.channels):
            rot = [(starts[j] + k, c[0]) for k, c in enumerate(chans) if c.endswith("rotation")]
            if rot:
                joints, cols = groups.setdefault("".join(a for _, a in rot), ([], []))
                joints.append(j)
                cols.append([col for col, _ in rot])
        self._rot_groups = {order: (np.array(joints), np.array(cols)) for order, (joints, cols) in groups.items()}

    # ----------------------------------------------------------------- sizes
    @property
    def fps(self) -> float:
        """Frames per second, ``1 / frame_time``."""
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        return self.channel_values.shape[0]

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    # ----------------------------------------------------------- local pose
    @property
    def local_positions(self) -> np.ndarray:
        """``(F, J, 3)`` translation of each joint in its parent's frame, file units.

        The position channels where a joint has them, its OFFSET on the other axes.
        """
        pos = np.broadcast_to(self.offsets, (self.n_frames, self.n_joints, 3)).copy()
        pos[:, self._pos_joints, self._pos_axes] = self.channel_values[:, self._pos_cols]
        return pos

    @property
    def root_positions(self) -> np.ndarray:
        """``(F, 3)`` translation of the root joint, file units."""
        return self.local_positions[:, 0]

    @property
    def local_rotations(self) -> np.ndarray:
        """``(F, J, 4)`` rotation of each joint relative to its parent, quaternions (x, y, z, w).

        Identity for joints without rotation channels.
        """
        q = np.zeros((self.n_frames, self.n_joints, 4))
        q[..., 3] = 1.0
        for order, (joints, cols) in self._rot_groups.items():
            q[:, joints] = geometry.euler_to_quat(self.channel_values[:, cols], order)
        return q

    def _local_matrices(self) -> np.ndarray:
        """``(F, J, 3, 3)`` local rotation matrices (products of the per-axis rotations)."""
        out = np.broadcast_to(np.eye(3), (self.n_frames, self.n_joints, 3, 3)).copy()
        for order, (joints, cols) in self._rot_groups.items():
            out[:, joints] = geometry.euler_to_matrix(self.channel_values[:, cols], order)
        return out

    # ---------------------------------------------------- forward kinematics
    def _forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """Global rotation matrices ``(F, J, 3, 3)`` and positions ``(F, J, 3)`` (file units)."""
        rot = self._local_matrices()
        pos = self.local_positions
        for j, p in enumerate(self.parents):
            if p >= 0:
                pos[:, j] = pos[:, p] + (rot[:, p] @ pos[:, j, :, None])[..., 0]
                rot[:, j] = rot[:, p] @ rot[:, j]
        return rot, pos

    def _end_sites_from(self, rot: np.ndarray, pos: np.ndarray) -> dict[int, np.ndarray]:
        return {j: pos[:, j] + rot[:, j] @ o for j, o in sorted(self.end_sites.items())}

    def global_positions(self, include_end_sites: bool = False) -> np.ndarray:
        """``(F, J, 3)`` world position of every joint, file units.

        With ``include_end_sites``, ``(F, J + E, 3)``: the E End Sites follow the joints, in the
        order of the joint they belong to.
        """
        rot, pos = self._forward_kinematics()
        if not include_end_sites:
            return pos
        ends = self._end_sites_from(rot, pos)
        return np.concatenate([pos] + [e[:, None] for e in ends.values()], axis=1)

    def end_site_positions(self) -> dict[int, np.ndarray]:
        """Joint index -> ``(F, 3)`` world position of that joint's End Site, file units."""
        return self._end_sites_from(*self._forward_kinematics())

    def global_rotations(self) -> np.ndarray:
        """``(F, J, 4)`` world rotation of every joint, quaternions (x, y, z, w)."""
        rot, _ = self._forward_kinematics()
        return geometry.matrix_to_quat(rot)

    # ----------------------------------------------------------- new motions
    def with_root_positions(self, root_positions: np.ndarray) -> Motion:
        """A copy whose root position channels are ``root_positions`` ``(F, 3)``, file units.

        Every other channel value is left bit-identical.  The root needs all three position channels.
        """
        rp = np.asarray(root_positions, dtype=np.float64)
        if rp.shape != (self.n_frames, 3):
            raise ValueError(f"root_positions has shape {rp.shape}, expected ({self.n_frames}, 3)")
        root = self._pos_joints == 0
        if root.sum() != 3:
            raise ValueError(f"root joint {self.joint_names[0]!r} has channels {self.channels[0]}; "
                             f"replacing its position needs Xposition, Yposition and Zposition")
        values = self.channel_values.copy()
        values[:, self._pos_cols[root]] = rp[:, self._pos_axes[root]]
        return replace(self, channel_values=values)

    def with_local_rotations(self, quats: np.ndarray) -> Motion:
        """A copy whose rotation channels encode ``quats`` ``(F, J, 4)`` (x, y, z, w).

        Angles are Euler angles in each joint's own channel order, unwrapped along frames so that
        they are continuous.  Position channels are unchanged; the rotations of joints without
        rotation channels are ignored.  A joint with fewer than three rotation channels can only
        take rotations those channels express (ValueError otherwise).
        """
        q = np.asarray(quats, dtype=np.float64)
        if q.shape != (self.n_frames, self.n_joints, 4):
            raise ValueError(f"quats has shape {q.shape}, expected ({self.n_frames}, {self.n_joints}, 4)")
        return replace(self, channel_values=self._euler_values(q, self.channel_values, full_only=False))

    def _euler_values(self, quats: np.ndarray, values: np.ndarray, full_only: bool) -> np.ndarray:
        """``values`` (F, C) with the rotation columns recomputed from ``quats`` (F, J, 4).

        ``full_only``: only joints with all three rotation channels.
        """
        values = values.copy()
        for order, (joints, cols) in self._rot_groups.items():
            if full_only and len(order) < 3:
                continue
            full = order + "".join(a for a in "XYZ" if a not in order)
            angles = geometry.quat_to_euler(quats[:, joints], full)  # (F, Jg, 3)
            if len(order) < 3 and angles.size and np.abs(angles[..., len(order):]).max() > 1e-6:
                names = [self.joint_names[j] for j in joints]
                raise ValueError(f"joints {names} have only {order} rotation channels, which cannot "
                                 f"express the given rotations")
            values[:, cols] = np.unwrap(angles[..., :len(order)], period=360.0, axis=0)
        return values

    def resampled(self, fps: float = 100.0) -> Motion:
        """The motion sampled uniformly at ``fps`` frames per second.

        New frames are at ``t = k / fps`` s for ``k = 0 .. floor(duration * fps)``, with
        ``duration = (F - 1) * frame_time``.  Rotations of joints with three rotation channels
        are slerped (then written back as unwrapped Euler angles); position channels and the
        (unwrapped) angles of joints with fewer rotation channels are interpolated linearly.  Motions of 0 or 1 frames keep
        their frames and only change ``frame_time``.
        """
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be positive, got {fps}")
        F = self.n_frames
        if F < 2:
            return replace(self, channel_values=self.channel_values.copy(), frame_time=1.0 / fps)
        duration = (F - 1) * self.frame_time
        t = np.minimum(np.arange(math.floor(duration * fps + 1e-9) + 1) / fps, duration)
        x = t / self.frame_time
        i = np.minimum(x.astype(np.int64), F - 2)
        w = np.clip(x - i, 0.0, 1.0)
        v = self.channel_values.copy()
        for order, (_, cols) in self._rot_groups.items():
            if len(order) < 3:
                v[:, cols] = np.unwrap(v[:, cols], period=360.0, axis=0)
        values = v[i] + w[:, None] * (v[i + 1] - v[i])
        q = self.local_rotations
        values = self._euler_values(geometry.slerp(q[i], q[i + 1], w[:, None]), values, full_only=True)
        return replace(self, channel_values=values, frame_time=1.0 / fps)

    def crop(self, start: int, stop: int | None = None) -> Motion:
        """A copy holding frames ``[start, stop)`` (Python slice semantics)."""
        return replace(self, channel_values=self.channel_values[start:stop].copy())


# ----------------------------------------------------------------- reading
MAX_ABS_VALUE = 1e12
"""Largest magnitude read for an OFFSET or channel value (file units or degrees); larger ones are
refused as implausible (near 1e308 they would overflow forward kinematics to inf)."""
MAX_DEPTH = 256
"""Deepest joint nesting read (real rigs: under 40); deeper is refused before Python's recursion limit."""


class _Tokens:
    """Whitespace tokens of the HIERARCHY text with their 1-based line numbers."""

    def __init__(self, path: str, text: str, end: str):
        self.path, self.end = path, end
        self.items = [(tok, n) for n, line in enumerate(text.split("\n"), 1) for tok in line.split()]
        self.end_line = text.count("\n") + 1
        self.i = 0

    def peek(self) -> tuple[str | None, int]:
        return self.items[self.i] if self.i < len(self.items) else (None, self.end_line)

    def next(self, expected: str) -> tuple[str, int]:
        tok, line = self.peek()
        if tok is None:
            raise self.error(line, f"expected {expected}, found {self.end}")
        self.i += 1
        return tok, line

    def rest_of_line(self, line: int, stop_at_brace: bool = False) -> list[str]:
        out = []
        while self.i < len(self.items) and self.items[self.i][1] == line:
            if stop_at_brace and self.items[self.i][0] == "{":
                break
            out.append(self.items[self.i][0])
            self.i += 1
        return out

    def error(self, line: int, problem: str) -> BVHError:
        return BVHError(self.path, problem, line)

    def numbers(self, line: int, what: str) -> np.ndarray:
        toks = self.rest_of_line(line)
        if len(toks) != 3:
            raise self.error(line, f"expected 3 numbers after OFFSET of {what}, found {len(toks)}")
        try:
            xyz = np.array([float(t) for t in toks])
        except ValueError:
            raise self.error(line, f"OFFSET of {what}: expected 3 numbers, found {' '.join(toks)!r}") from None
        if not np.isfinite(xyz).all():
            raise self.error(line, f"OFFSET of {what} is not finite: {' '.join(toks)!r}")
        if np.abs(xyz).max() > MAX_ABS_VALUE:
            raise self.error(line, f"OFFSET of {what} is out of range: {' '.join(toks)!r} "
                                   f"(expected magnitudes up to {MAX_ABS_VALUE:g})")
        return xyz


@dataclass
class _Skeleton:
    names: list[str] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)
    offsets: list[np.ndarray] = field(default_factory=list)
    channels: list[tuple[str, ...]] = field(default_factory=list)
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)


def _parse_channels(toks: _Tokens, name: str) -> tuple[str, ...]:
    """The channel names of joint ``name``'s ``CHANNELS <count> <names...>`` line (the next token)."""
    _, line = toks.next("CHANNELS")
    words = toks.rest_of_line(line)
    if not words or not words[0].isdecimal():
        raise toks.error(line, f"expected 'CHANNELS <count> <names...>' in joint {name!r}, "
                               f"found {' '.join(['CHANNELS'] + words)!r}")
    # a count of over 18 digits (int() refuses over 4300) cannot match the names listed
    count, chans = int(words[0]) if len(words[0]) <= 18 else _quote(words[0], 20), tuple(words[1:])
    if count != len(chans):
        raise toks.error(line, f"CHANNELS of joint {name!r} declares {count} channels but lists "
                               f"{len(chans)} ({' '.join(chans) or 'none'})")
    for c in chans:
        if c not in CHANNEL_NAMES:
            raise toks.error(line, f"unknown channel {c!r} in joint {name!r}; expected one of "
                                   f"{', '.join(CHANNEL_NAMES)}")
    if len(set(chans)) != len(chans):
        raise toks.error(line, f"joint {name!r} lists a channel twice: {' '.join(chans)}")
    return chans


def _parse_end_site(toks: _Tokens, name: str) -> np.ndarray:
    """The offset of joint ``name``'s End Site, whose ``End Site`` words were just read: ``{ OFFSET x y z }``."""
    tok, line = toks.next(f"'{{' to open the End Site of {name!r}")
    if tok != "{":
        raise toks.error(line, f"expected '{{' to open the End Site of {name!r}, found {tok!r}")
    tok, line = toks.next(f"'OFFSET x y z' in the End Site of {name!r}")
    if tok != "OFFSET":
        raise toks.error(line, f"expected 'OFFSET x y z' in the End Site of {name!r}, found {tok!r}")
    offset = toks.numbers(line, f"the End Site of {name!r}")
    tok, line = toks.next(f"'}}' to close the End Site of {name!r}")
    if tok != "}":
        raise toks.error(line, f"expected '}}' to close the End Site of {name!r}, found {tok!r}")
    return offset


def _parse_joint(toks: _Tokens, sk: _Skeleton, parent: int, keyword: str, line: int, depth: int = 0) -> None:
    name = " ".join(toks.rest_of_line(line, stop_at_brace=True))
    if not name:
        raise toks.error(line, f"expected a joint name after {keyword}")
    if depth > MAX_DEPTH:
        raise toks.error(line, f"joint {_quote(name)} is nested more than {MAX_DEPTH} joints deep: "
                               f"expected '}}' to close the joints above it")
    j = len(sk.names)
    sk.names.append(name)
    sk.parents.append(parent)
    tok, line = toks.next(f"'{{' to open joint {name!r}")
    if tok != "{":
        raise toks.error(line, f"expected '{{' to open joint {name!r}, found {tok!r}")
    opened = line
    tok, line = toks.next(f"'OFFSET x y z' in joint {name!r}")
    if tok != "OFFSET":
        raise toks.error(line, f"expected 'OFFSET x y z' in joint {name!r}, found {tok!r}")
    sk.offsets.append(toks.numbers(line, f"joint {name!r}"))
    sk.channels.append(_parse_channels(toks, name) if toks.peek()[0] == "CHANNELS" else ())
    while True:
        tok, line = toks.next(f"'}}' to close joint {name!r} (opened at line {opened})")
        if tok == "JOINT":
            _parse_joint(toks, sk, j, "JOINT", line, depth + 1)
        elif tok == "End" and toks.rest_of_line(line, stop_at_brace=True) == ["Site"]:
            if j in sk.end_sites:
                raise toks.error(line, f"joint {name!r} has a second End Site")
            sk.end_sites[j] = _parse_end_site(toks, name)
        elif tok == "}":
            return
        else:
            raise toks.error(line, f"expected 'JOINT', 'End Site' or '}}' in joint {name!r} "
                                   f"(opened at line {opened}), found {tok!r}")


def _quote(line: str, width: int = 40) -> str:
    return repr(line if len(line) <= width else line[:width] + "...")


def _next_line(text: str, pos: int, line_no: int) -> tuple[str | None, int, int]:
    """The next non-blank line at or after ``pos``: (stripped line or None at EOF, its number, next pos)."""
    while pos < len(text):
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        if text[pos:end].strip():
            return text[pos:end].strip(), line_no, end + 1
        pos, line_no = end + 1, line_no + 1
    return None, line_no, pos


def read_bvh(path: str | os.PathLike) -> Motion:
    """Read a BVH file into a :class:`Motion`.

    Accepts any rotation order and channel subset per joint, End Sites, CRLF line endings, tabs,
    scientific notation and 0-frame files.  Each frame must be on a line of its own.

    Raises:
        BVHError: the file cannot be read or is malformed; the message names the file, the line
            and what was expected there.
    """
    name = os.fspath(path)
    raw = read_input_bytes(name)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    text = text.replace("\r\n", "\n").replace("\r", "\n")

    motion = re.search(r"^[ \t]*MOTION[ \t]*$", text, re.MULTILINE)
    sk, line_no = _parse_hierarchy(name, text, motion)
    n_frames, frames_at, frame_time, line_no, pos = _parse_motion_header(name, text, motion.end() + 1, line_no)
    n_channels = sum(map(len, sk.channels))
    values = _parse_frames(name, text[pos:], line_no + 1, n_frames, n_channels, frames_at)
    return Motion(joint_names=sk.names, parents=np.array(sk.parents, dtype=np.int64),
                  offsets=np.array(sk.offsets, dtype=np.float64).reshape(-1, 3), channels=sk.channels,
                  channel_values=values, frame_time=frame_time, end_sites=sk.end_sites, path=name)


def _parse_hierarchy(name: str, text: str, motion) -> tuple[_Skeleton, int]:
    """The skeleton of ``text`` (the whole file, ``motion`` the match of its MOTION line or ``None``)
    and the line number of the MOTION line."""
    head = text[:motion.start()] if motion else text
    toks = _Tokens(name, head, "'MOTION'" if motion else "end of file")
    tok, line = toks.next("'HIERARCHY'" if head.strip() else "'HIERARCHY' (the file is empty)")
    if tok != "HIERARCHY":
        raise toks.error(line, f"missing HIERARCHY: expected 'HIERARCHY' at the start of the file, found {tok!r}")
    tok, line = toks.next("'ROOT <name>'")
    if tok != "ROOT":
        raise toks.error(line, f"expected 'ROOT <name>' after HIERARCHY, found {tok!r}")
    sk = _Skeleton()
    _parse_joint(toks, sk, -1, "ROOT", line)
    tok, line = toks.peek()
    if tok is not None:
        raise toks.error(line, f"expected 'MOTION' after the root joint closed, found {tok!r} "
                               f"(a missing MOTION line, an extra '}}' or a second ROOT?)")
    if not motion:
        raise toks.error(toks.end_line, "missing MOTION section: expected a 'MOTION' line after the hierarchy")
    return sk, toks.end_line


def _parse_motion_header(name: str, text: str, pos: int, line_no: int) -> tuple[int, int, float, int, int]:
    """The ``Frames:`` and ``Frame Time:`` lines after the MOTION line (line ``line_no``, ``text[pos:]``
    the rest of the file): ``(frames, the Frames line's number, frame time s, the Frame Time line's
    number, where the data starts)``."""
    frames_line, line_no, pos = _next_line(text, pos, line_no + 1)
    m = re.fullmatch(r"Frames\s*:\s*(\S+)", frames_line or "")
    if not m:
        raise BVHError(name, "expected 'Frames: <count>' after MOTION, found "
                             + (_quote(frames_line) if frames_line else "end of file"), line_no)
    if not m[1].isdecimal():
        raise BVHError(name, f"Frames must be a non-negative integer, found {m[1]!r}", line_no)
    if len(m[1]) > 18:  # int() refuses over 4300 digits; no file holds 10**18 frames
        raise BVHError(name, f"Frames count {_quote(m[1], 20)} is too large", line_no)
    n_frames, frames_at = int(m[1]), line_no
    time_line, line_no, pos = _next_line(text, pos, line_no + 1)
    m = re.fullmatch(r"Frame\s+Time\s*:\s*(\S+)", time_line or "")
    if not m:
        raise BVHError(name, "expected 'Frame Time: <seconds>' after Frames, found "
                             + (_quote(time_line) if time_line else "end of file"), line_no)
    try:
        frame_time = float(m[1])
    except ValueError:
        frame_time = math.nan
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise BVHError(name, f"Frame Time must be a positive number of seconds, found {m[1]!r}", line_no)
    return n_frames, frames_at, frame_time, line_no, pos


def _parse_frames(name: str, block: str, first_line: int, n_frames: int, n_channels: int,
                  frames_at: int) -> np.ndarray:
    """The MOTION data lines ``block`` (first one is line ``first_line``) as ``(n_frames, n_channels)``."""
    rows = [line.split() for line in block.split("\n")]
    counts = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    data = np.flatnonzero(counts)  # indices of the non-blank lines, one frame each
    wrong = np.flatnonzero(counts[data[:n_frames]] != n_channels)
    if wrong.size:
        f = int(wrong[0])
        r = data[f]
        truncated = f == len(data) - 1 and counts[r] < n_channels
        raise BVHError(name, f"frame {f} (counting from 0) has {counts[r]} values, expected {n_channels}"
                             + (": the MOTION block is truncated" if truncated else ""), first_line + r)
    if len(data) < n_frames:
        end = first_line + (data[-1] + 1 if len(data) else 0)
        raise BVHError(name, f"the MOTION block is truncated: it ends after {len(data)} frames, frame "
                             f"{len(data)} of the {n_frames} declared at line {frames_at} is missing", end)
    if len(data) > n_frames:
        raise BVHError(name, f"more frames than the {n_frames} declared at line {frames_at}: expected the "
                             f"file to end", first_line + data[n_frames])
    flat = list(chain.from_iterable(rows))
    try:
        values = np.fromiter(map(float, flat), dtype=np.float64, count=len(flat))
    except ValueError:
        for f, r in enumerate(data):
            for tok in rows[r]:
                try:
                    float(tok)
                except ValueError:
                    raise BVHError(name, f"expected a number in frame {f} "
                                         f"(counting from 0), found {tok!r}", first_line + r) from None
        raise
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        f, c = divmod(int(bad[0]), n_channels)
        raise BVHError(name, f"non-finite value {flat[bad[0]]!r} in frame {f} (counting from 0), value "
                             f"{c + 1} of {n_channels}: expected a finite number", first_line + data[f])
    big = np.flatnonzero(np.abs(values) > MAX_ABS_VALUE)
    if big.size:
        f, c = divmod(int(big[0]), n_channels)
        raise BVHError(name, f"value {flat[big[0]]!r} in frame {f} (counting from 0), value {c + 1} of "
                             f"{n_channels} is out of range: expected magnitudes up to {MAX_ABS_VALUE:g}",
                       first_line + data[f])
    return values.reshape(n_frames, n_channels)


# ----------------------------------------------------------------- writing
def _format_bvh(m: Motion) -> str:
    children: list[list[int]] = [[] for _ in range(m.n_joints)]
    for j, p in enumerate(m.parents[1:], 1):
        children[p].append(j)
    lines = ["HIERARCHY"]

    def xyz(v: np.ndarray) -> str:
        return " ".join(map(repr, v.tolist()))

    def joint(j: int, depth: int) -> None:
        ind = "\t" * depth
        lines.extend([f"{ind}{'ROOT' if j == 0 else 'JOINT'} {m.joint_names[j]}", ind + "{",
                      f"{ind}\tOFFSET {xyz(m.offsets[j])}",
                      f"{ind}\tCHANNELS {len(m.channels[j])} {' '.join(m.channels[j])}".rstrip()])
        for c in children[j]:
            joint(c, depth + 1)
        if j in m.end_sites:
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {xyz(m.end_sites[j])}", f"{ind}\t}}"])
        lines.append(ind + "}")

    joint(0, 0)
    lines += ["MOTION", f"Frames: {m.n_frames}", f"Frame Time: {m.frame_time!r}"]
    lines += [" ".join(map(repr, row)) for row in m.channel_values.tolist()]
    return "\n".join(lines) + "\n"


def _same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(a).resolve() == Path(b).resolve()


def write_bvh(motion: Motion, path: str | os.PathLike) -> None:
    """Write ``motion`` as a BVH file at ``path``.

    Tab-indented HIERARCHY with the motion's joint names, offsets, channel orders and End Sites,
    then MOTION with every value in Python's shortest exact repr, so that reading the file back
    gives bit-identical ``channel_values``.  The file is written to a temporary file in the same
    folder and moved into place, so ``path`` never holds a partial file.

    Raises:
        BVHError: ``path`` is ``motion.path`` (the input file is never overwritten), the motion
            holds NaN or infinite values, or the file cannot be written.
    """
    name = os.fspath(path)
    if motion.path is not None and _same_file(name, motion.path):
        raise BVHError(name, "refusing to overwrite the file this motion was read from; "
                             "expected a different output path")
    bad = np.argwhere(~np.isfinite(motion.channel_values))
    if bad.size:
        raise BVHError(name, f"cannot write non-finite channel values (first at frame {bad[0][0]}, "
                             f"column {bad[0][1]}): expected finite numbers")
    text = _format_bvh(motion)
    try:
        atomic_write(name, lambda tmp: tmp.write_text(text, encoding="utf-8", newline="\n"))
    except OSError as e:
        raise BVHError(name, f"cannot write the file: {e.strerror or e}") from e


# ----------------------------------------------------------------- samples
def sample_names() -> list[str]:
    """Names of the bundled sample clips (see ``stride/data/ATTRIBUTION.md``)."""
    return sorted(p.stem for p in SAMPLE_DIR.glob("*.bvh"))


def sample_path(name: str) -> Path:
    """Path of the bundled sample clip ``name`` (e.g. ``"bandai_walk"``, with or without ``.bvh``)."""
    p = SAMPLE_DIR / f"{name.removesuffix('.bvh')}.bvh"
    if not p.is_file():
        raise FileNotFoundError(f"no bundled sample named {name!r}; available: {', '.join(sample_names())}")
    return p
