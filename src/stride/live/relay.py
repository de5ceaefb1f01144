"""The relay: adds stride's global position to a pose-only VMC stream (``stride relay``).

Per received frame (:class:`RelayCore`): the packet is parsed and checked
(:func:`stride.live.vmc.parse_packet`) → forward kinematics over Unity's humanoid hierarchy from
the received local transforms → the 20 canonical joints
(:func:`stride.live.humanoid.forward_kinematics`) → resampled to the model's 100 Hz by the
sender's timestamps → :class:`~stride.prediction.streaming.StreamingPredictor` → every received
frame is forwarded with its ``/VMC/Ext/Root/Pos`` position replaced so that the avatar's pelvis
lands on stride's estimate (:func:`stride.live.vmc.with_root_position`) and, with ``plant_feet``
(the default), the rotations of the legs whose foot supports turned so that the foot stays where it
touched down (:class:`~stride.feet.streaming.StreamingFootPlanter`,
:func:`stride.live.humanoid.moved_leg_rotations`, :func:`stride.live.vmc.with_bone_rotations`);
everything else (the other bones, blend shapes, the root's rotation and scale/offset arguments,
unknown messages) is passed through byte for byte.

Delay: with delay D (model frames), frame t's bundle is **held back until stride's estimate of
frame t exists** (D frames later, plus the first window's T−1 frames at the start of a stream or
after a reset), so pose and root stay in sync; the price is D/100 s of added latency.  See
``docs/live.md`` for the robustness rules (gaps, restarts, duplicates, reordering, NaNs).

:class:`RelayCore` has no sockets: it takes packets with their receive times
(:meth:`~RelayCore.handle_packet`, :meth:`~RelayCore.poll`, on any clock) and emits datagrams to a
``sink`` callable.  :class:`VMCRelay` adds the UDP sockets and the receive loop
(:meth:`~VMCRelay.serve_forever`).
"""
from __future__ import annotations

import gc
import heapq
import logging
import math
import socket
import sys
import threading
import time
from array import array
from collections import deque
from dataclasses import dataclass

import numpy as np
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage

from stride import skeleton as sk
from stride.feet.streaming import StreamingFootPlanter
from stride.live.humanoid import (LEG_BONES, MIN_LEG_CM, IncompleteFrame, canonical_to_unity,
                                  forward_kinematics, moved_leg_rotations)
from stride.live.vmc import (DEFAULT_FORWARD, DEFAULT_LISTEN, TIME_ADDRESS, DroppedPacket, MalformedPacket,
                             is_loopback, parse_address, parse_packet, with_bone_rotations, with_root_position)
from stride.nn.files import DEFAULT_MODEL
from stride.prediction.streaming import DEFAULT_DELAY, StreamingPredictor
from stride.skeleton.body import leg_length

__all__ = ["DEFAULT_IDLE_FLUSH", "DEFAULT_MAX_GAP", "RESTART_AFTER_S", "SNAP", "RelayCore", "VMCRelay"]

log = logging.getLogger("stride.live")

DEFAULT_MAX_GAP = 25
"""Frames (at the model's rate) of missing stream after which the predictor is reset."""
DEFAULT_IDLE_FLUSH = 0.25
"""Seconds without any packet after which held frames are flushed and the stream ends."""
RESTART_AFTER_S = 1.0
"""A frame whose time is this much before the newest one means the sender restarted."""
SNAP = 0.05
"""An input frame within this fraction of a model frame of a model frame's time *is* that frame."""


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
    world_rot: dict | None = None  # bone -> (3, 3) world rotation, canonical (only with plant_feet)
    bone_msgs: dict | None = None  # bone -> its Bone/Pos message (only with plant_feet)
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


class RelayCore:
    """The relay without a network: VMC packets in, with their receive times; datagrams out to ``sink``.

    Args:
        model: shipped model name, checkpoint path or :class:`~stride.prediction.core.Runner`.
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
        sink: where forwarded datagrams go, a callable taking ``bytes`` (required here;
            :class:`VMCRelay` sends over UDP without one).
        method: ``"fusion"`` or ``"unet"`` (default: see :class:`~stride.prediction.streaming.StreamingPredictor`:
            the fusion for a network with a contact head, as the shipped u-nets).
        stride: frames between network windows (default and cap: see
            :class:`~stride.prediction.streaming.StreamingPredictor`).
        speed_scale: the factor on every horizontal root step (``stride calibrate``; 1: as predicted).
        plant_feet: hold each supporting foot still by rewriting the leg bones' rotations
            (:class:`~stride.feet.streaming.StreamingFootPlanter`, two-bone IK,
            :func:`~stride.live.humanoid.moved_leg_rotations`); False: only the root is changed.

    Times (``recv``, ``now``) are seconds on the caller's clock (:func:`time.perf_counter` when
    not given); with explicit times the relay runs on an injected clock (tests).  Counters are in
    :attr:`stats`; latencies (s) in :attr:`latency`, :attr:`latency_steady` and :attr:`hold`.
    """

    def __init__(self, model=DEFAULT_MODEL, delay: int = DEFAULT_DELAY, *, max_gap: int = DEFAULT_MAX_GAP,
                 reorder: int = 0, idle_flush: float = DEFAULT_IDLE_FLUSH, leg: float | None = None,
                 status_every: float | None = 1.0, status_stream=None, sink=None, stride: int | None = None,
                 method: str | None = None, speed_scale: float = 1.0, plant_feet: bool = True):
        if reorder < 0 or max_gap < 1 or idle_flush <= 0:
            raise ValueError("reorder must be >= 0, max_gap >= 1 and idle_flush > 0")
        from stride.prediction.core import Runner

        runner = model if isinstance(model, Runner) else Runner(model, threads=1)
        self.predictor = StreamingPredictor(runner, delay=delay, leg=leg, stride=stride, method=method,
                                            speed_scale=speed_scale)
        from stride.features import N_FEATURES

        runner(np.zeros((1, runner.window, N_FEATURES), dtype=np.float32))  # first call is slow: not on a frame
        self.fps = float(self.predictor.fps)
        self.delay = self.predictor.delay
        self.window = self.predictor.T
        self.max_gap, self.reorder, self.idle_flush = int(max_gap), int(reorder), float(idle_flush)
        self.user_leg = leg
        self.status_every = status_every
        self.status_stream = status_stream
        self._target_cm = runner.target == "cm"
        self.sink = sink
        self.planter = StreamingFootPlanter() if plant_feet else None
        self._init_counters()
        self._init_stream()

    def _init_counters(self) -> None:
        self.stats: dict[str, int] = dict.fromkeys((
            "packets", "frames_in", "frames_out", "passthrough", "held", "malformed", "nan", "incomplete",
            "unknown_bones", "duplicates", "late", "reordered", "missing", "gaps", "restarts", "idle_flushes",
            "sessions", "model_frames", "errors", "send_errors", "legs_turned"), 0)
        self.latency = array("d")   # s, per forwarded frame: receive of the triggering packet -> sent
        self.latency_steady = array("d")  # the same, first frame released by each packet only (no
        #                                   batches such as the first window of a stream releasing T-D frames)
        self.hold = array("d")      # s, per forwarded frame: its own receive -> sent (includes the delay)
        self._batch = 0
        self._recent = array("d")   # latencies since the last status line
        self._unknown_names: set[str] = set()

    def _init_stream(self) -> None:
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
                f"{lat} + hold {self.delay / self.fps * 1e3:.0f} ms{self._feet_status()}")

    def _feet_status(self) -> str:
        """`` | legs turned on N % of frames out`` (feet planted; nothing with ``plant_feet=False``)."""
        if self.planter is None:
            return ""
        share = 100.0 * self.stats["legs_turned"] / max(self.stats["frames_out"], 1)
        return f" | legs turned on {share:.0f} % of frames out"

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
        except MalformedPacket as e:
            self._event("malformed", f"{e} ({len(data)} bytes)")
            return
        except DroppedPacket as d:
            self._event(d.kind, str(d))
            return
        if parsed is None:  # not a frame: pass through, in order
            self._pending.append(_Raw(data, recv))
            self._drain(recv)
            return
        self._accept(parsed, recv)

    def _parse(self, data: bytes, recv: float) -> _Frame | None:
        """The frame in ``data`` (None: not a frame, or one stride cannot map at a stream's start:
        passed through); raises :class:`MalformedPacket` / :class:`DroppedPacket`."""
        v = parse_packet(data, self._unknown_bone)
        if v is None:
            return None
        if self._stream_time is None:
            self._stream_time = v.time is not None
        if self._stream_time and v.time is None:
            raise DroppedPacket("incomplete", f"frame without {TIME_ADDRESS} in a stream that has it")
        try:
            joints, lumbar, root, *rot = forward_kinematics(v.rows, v.vals, v.root_pos, v.root_quat,
                                                            rotations=self.planter is not None)
            if not leg_length(joints[None]) >= MIN_LEG_CM:
                raise IncompleteFrame(f"legs shorter than {MIN_LEG_CM} cm (no body size)")
        except IncompleteFrame as e:
            if self._session is None and not self._heap and not self._pending:
                self.stats["incomplete"] += 1
                log.debug("incomplete frame passed through unchanged: %s", e)
                return None  # nothing to add to a stream stride cannot map: stay transparent
            raise DroppedPacket("incomplete", str(e)) from None
        except ValueError as e:
            raise MalformedPacket(str(e)) from None
        f = _Frame(time=v.time if v.time is not None else recv, recv=recv, data=data, bundle=v.bundle,
                   root_msg=v.root_msg, joints=joints, lumbar=lumbar, pelvis_off=joints[sk.PELVIS] - root)
        if rot:
            f.world_rot, f.bone_msgs = rot[0], {b: v.messages[v.rows[b]] for b in LEG_BONES}  # legs are required
        return f

    def _unknown_bone(self, name: str) -> None:
        if name not in self._unknown_names and len(self._unknown_names) < 1000:
            self._unknown_names.add(name)
            log.warning("unknown bone name %r (ignored for the skeleton, passed through)", name)
        self.stats["unknown_bones"] += 1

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
        self._recent_times.append(f.time)
        s = self._session_after_gap(f)
        self._processed_time = f.time
        if s is None:
            s = self._start_session(f.time)
        self._push_model_frames(s, f)
        s.prev = f
        x = (f.time - s.t0) * self.fps
        f.session, f.x = s, x
        f.need = int(round(x)) if abs(x - round(x)) <= SNAP else int(math.floor(x)) + 1
        self._pending.append(f)
        self.stats["held"] += 1
        self._drain(recv)

    def _session_after_gap(self, f: _Frame) -> _Session | None:
        """The session frame ``f`` continues, or ``None`` after a gap too long to bridge (which ends
        the session); counts the frames lost upstream from the typical frame interval."""
        s = self._session
        if s is None or s.prev is None:
            return s
        dt = f.time - s.prev.time
        gap = dt > self.max_gap / self.fps  # a hole too long to bridge: counted as one gap
        if len(self._dts) >= 4 and not gap:  # frames lost upstream, from the typical frame interval
            missed = round(dt / float(np.median(self._dts))) - 1
            if missed > 0:
                self.stats["missing"] += int(missed)
        if 0 < dt and not gap:
            self._dts.append(dt)
        if not gap:
            return s
        self._event("gaps", f"{dt * 1e3:.0f} ms without frames: predictor reset")
        self._end_session()
        return None

    def _push_model_frames(self, s: _Session, f: _Frame) -> None:
        """Push every model frame (at the model's rate) up to frame ``f``'s time into the predictor,
        the pose linearly interpolated between the session's previous frame and ``f``."""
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
            self._store(s, self.predictor.push(j, lum))
            s.next_k += 1
            self.stats["model_frames"] += 1

    def _start_session(self, t0: float) -> _Session:
        p = self.predictor
        p.start = None if self._carry is None else self._carry.copy()
        p.fixed_leg = self.user_leg if self._carry_leg is None else self._carry_leg
        p.reset()
        if self.planter is not None:
            self.planter.reset()
        self._session = _Session(t0)
        self.stats["sessions"] += 1
        return self._session

    def _store(self, s: _Session, estimates) -> None:
        for e in estimates:
            s.est[e.frame] = (e.pelvis, e.com if self._target_cm else e.pelvis)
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
        data = with_root_position(f.data, f.bundle, f.root_msg, root.tolist())
        if self.planter is not None:
            data = self._planted(f, pelvis, data)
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

    def _planted(self, f: _Frame, pelvis: np.ndarray, data: bytes) -> bytes:
        """``data`` (frame ``f`` with its new root) with the supporting legs turned; on an internal
        error, ``data`` as it is (counted and logged: the frame still goes out)."""
        try:
            corrections = self.planter.step(f.joints + (pelvis - f.joints[sk.PELVIS]), f.time)
            if not corrections.any():
                return data
            out = with_bone_rotations(data, f.bone_msgs, moved_leg_rotations(f.joints, f.world_rot, corrections))
            self.stats["legs_turned"] += out is not data
            return out
        except Exception as e:  # a bug in the feet must not cost the frame
            self._event("errors", f"internal error while planting the feet: {type(e).__name__}: {e}", exc=True)
            return data

    def _send(self, data: bytes) -> None:
        """Emit one datagram (:class:`VMCRelay` overrides this to send over UDP without a sink)."""
        self.sink(data)


class VMCRelay(RelayCore):
    """Receives a VMC stream, adds stride's global position, forwards it (:class:`RelayCore` on UDP).

    Args:
        listen: ``"host:port"`` or ``(host, port)`` to receive on (port 0: any free port, see
            :attr:`listen_address`); must be a loopback address unless ``allow_remote``.
        forward: where to send the result (the receiving app, default port 39539).
        model, delay, max_gap, reorder, idle_flush, leg, status_every, status_stream, stride, method,
        speed_scale, plant_feet: as :class:`RelayCore`.
        allow_remote: allow a non-loopback ``listen`` address.
        recv_buffer: the receive socket's buffer size (bytes).
        sink: where forwarded datagrams go, a callable taking ``bytes``; default: sent over UDP
            to ``forward``.  With a sink and :meth:`handle_packet` / :meth:`poll` called with
            explicit times, the relay runs without a network and on an injected clock (tests).
    """

    def __init__(self, listen=DEFAULT_LISTEN, forward=DEFAULT_FORWARD, model=DEFAULT_MODEL, delay: int = DEFAULT_DELAY,
                 *, max_gap: int = DEFAULT_MAX_GAP, reorder: int = 0, idle_flush: float = DEFAULT_IDLE_FLUSH,
                 leg: float | None = None, status_every: float | None = 1.0, status_stream=None,
                 allow_remote: bool = False, recv_buffer: int = 4 << 20, sink=None, stride: int | None = None,
                 method: str | None = None, speed_scale: float = 1.0, plant_feet: bool = True):
        host, port = parse_address(listen)
        if not allow_remote and not is_loopback(host):
            raise ValueError(f"--listen {host}:{port} is not a loopback address; stride relay only listens "
                             "on this machine unless you pass --allow-remote (anyone who can reach the port "
                             "can then drive the avatar)")
        self.forward_address = parse_address(forward)
        super().__init__(model, delay, max_gap=max_gap, reorder=reorder, idle_flush=idle_flush, leg=leg,
                         status_every=status_every, status_stream=status_stream, sink=sink, stride=stride,
                         method=method, speed_scale=speed_scale, plant_feet=plant_feet)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer)
        except OSError:  # pragma: no cover
            pass
        self.sock.bind((host, port))
        self.listen_address = self.sock.getsockname()[:2]
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._stop = threading.Event()
        self._closed = False

    # ------------------------------------------------------------------ network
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

    def _send(self, data: bytes) -> None:
        if self.sink is not None:
            self.sink(data)
            return
        try:
            self.out.sendto(data, self.forward_address)
        except OSError as e:
            self._event("send_errors", f"cannot send to {self.forward_address}: {e}")
