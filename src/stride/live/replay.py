"""The replayer: sends a BVH clip as a live VMC stream (``stride replay``; a real client for tests
and demos).

The stream is a *position-only* humanoid whose bones all have identity local rotations and local
positions equal to the world-space offset from their parent, which forward kinematics
(:mod:`stride.live.humanoid`) turns back into the exact joint positions.
"""
from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage

from stride import skeleton as sk
from stride.live.humanoid import (BODY_BONES, CANONICAL_BONE, SPINE_SLOTS, canonical_to_unity, nearest_present,
                                  unity_to_canonical)
from stride.live.vmc import (BONE_ADDRESS, DEFAULT_LISTEN, OK_ADDRESS, ROOT_ADDRESS, TIME_ADDRESS, build_message,
                             parse_address)

__all__ = ["VMCReplayer"]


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
        clip: a motion file's path (BVH, FBX, glTF: :func:`stride.io.read_motion`) or a
            :class:`~stride.io.Motion`.
        to: destination ``"host:port"``.
        rate: frames per second sent (the clip is resampled to it).
        strip_root: send the root position as zeros (what a pose-only suit sends).
        loop: :meth:`run` starts again at the end (the time keeps increasing).
    """

    def __init__(self, clip, to=DEFAULT_LISTEN, rate: float = 100.0, strip_root: bool = False, loop: bool = False,
                 *, mapping=None, units: str | None = None, up: str | None = None):
        from stride.features import load_clip
        from stride.io import Motion, read_motion

        motion = clip if isinstance(clip, Motion) else read_motion(clip)
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"--rate must be positive, got {rate}")
        self.rate = float(rate)
        self.to = parse_address(to)
        self.strip_root, self.loop = bool(strip_root), bool(loop)
        self.clip = load_clip(motion, fps=rate, mapping=mapping, units=units, up=up)
        c = self.clip
        m = motion.resampled(rate) if abs(motion.fps - rate) > 1e-6 else motion
        world = _humanoid_world(c, m)
        present = set(world)
        self.bones = [b for b in BODY_BONES if b in present]
        root = c.joints[:, sk.PELVIS] * [1.0, 0.0, 1.0]  # the pelvis's ground projection
        local = []
        for b in self.bones:
            par = nearest_present(present, b)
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


def _humanoid_world(c, m) -> dict[str, np.ndarray]:
    """Unity humanoid bone → ``(F, 3)`` canonical world positions (cm) of clip ``c`` (a
    :class:`~stride.features.Clip`) whose motion, at the clip's rate, is ``m``: the pelvis, the
    spine slots, the head, the limbs and, when the rig has them, the clavicles."""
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
    return world
