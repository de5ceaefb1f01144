"""Live prediction: push one pose frame at a time, get the trajectory back with a chosen delay.

Schedule with window T, delay D (0 ≤ D ≤ T) and window stride k (1 ≤ k ≤ D + 1):

* a window runs every k frames: it ends on frames T−1, T−1+k, T−1+2k, … (window starts 0, k,
  2k, …, as the offline windows of :func:`stride.prediction.core.predict` with ``step`` k);
* no estimate until the first window has run (frame T−1 has arrived); then each push of frame
  t finalises frame t − D (the first window finalises frames 0 … T−1−D at once);
* frame f's estimate averages the predictions of the windows that contain it and have run by
  frame f + D (k ≤ D + 1 guarantees at least one); with D = T these are all the windows that
  will ever contain it, and the result equals the offline prediction with ``step`` k; with
  k = 1 that holds from D = T − 1 on.  Smaller D trades accuracy for latency;
* :meth:`StreamingPredictor.flush` ends a take: it runs a last window ending on the last frame
  (as the offline windows do) and finalises every pending frame; a take shorter than one
  window is padded with its first and last pose, as offline.

Work per push is constant: the frame is stored in a ring buffer; every k-th push processes the
k new frames at once (pose features, heading, centre of mass) and runs the network on one
window, so the network's cost is spread over k frames.  Memory is a few rings of 2T + k frames.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stride import skeleton as sk
from stride.skeleton import LUMBAR_FRACTION
from stride.skeleton.body import centre_of_mass, leg_length, pose_jumps
from stride.features import heading_angles, window_inputs
from stride.nn.files import DEFAULT_MODEL
from stride.prediction.core import Runner, integrate_track
from stride.prediction.ensemble import WindowSums

DEFAULT_DELAY = 16
"""Default delay D in frames at 100 Hz: the smallest D whose cumulative error (2 m and 5 m) is within
25 % of the full-delay estimate on 60 test clips (docs/results.md, scripts/latency_curves.py)."""
FUSION_HISTORY = 128
"""Frames of past pose and network output the live fusion sees (1.28 s at 100 Hz)."""
DEFAULT_STRIDE = 16
"""Default window stride k (frames at 100 Hz), capped at D + 1: one network call per k frames.  On 60
Bandai test clips at D = 16 the cumulative error at 5 m is 9.87 cm with a window every frame, 9.73
with k = 8 and 9.55 with k = 16 (docs/results.md, scripts/latency_curves.py): the ensemble of
every frame's windows buys nothing live, the network's cost drops 16-fold."""
EMIT_SIGMA = 2.0
"""σ in frames at 100 Hz of the Gaussian (half-width 2σ) that smooths the live fusion's emitted heights
over the frames around: the emitted past as fused and the newest run's pending frames, the look-ahead
the stream has anyway, so it adds no delay.  Each frame has only one or two windows live (the offline
ensemble 64), whose raw heights spike; σ = 2 takes the live height's roughness down by 60-70 % on every
source (docs/results.md, "The default method live").  The horizontal steps are left as fused: smoothed,
they blur the lock's steps and the feet slide more."""


STREAM_DECIDED = ("disagreement", "feet_speed", "pose_lock")
"""The :func:`stride.prediction.fusion.fuse` arguments the stream sets itself (R and log k so far, the
pose lock of the fused frames): not ``fusion_settings``."""


def _checked_fusion_settings(settings: dict | None) -> dict:
    """``settings`` as a dict of :func:`stride.prediction.fusion.fuse`'s keyword arguments, or a
    ValueError naming the unknown ones and listing the valid ones."""
    from stride.prediction.fusion import FUSE_DEFAULTS

    settings = dict(settings or {})
    valid = [n for n in FUSE_DEFAULTS if n not in STREAM_DECIDED]
    unknown = [k for k in settings if k not in valid]
    if unknown:
        raise ValueError(f"fusion_settings: unknown {', '.join(map(repr, unknown))}; the live fusion's settings are "
                         f"{', '.join(valid)}")
    return settings


@dataclass
class Estimate:
    """The trajectory estimate of one frame (canonical frame, cm, Y up)."""

    frame: int
    com: np.ndarray        # (3,)
    pelvis: np.ndarray    # (3,)
    uncertainty: np.ndarray  # (3,) std over windows: forward, lateral (cm/frame), height (cm)
    windows: int          # how many windows contributed


class StreamingPredictor:
    """Incremental trajectory prediction for a live pose stream at the model's rate.

    Args:
        model: shipped model name, checkpoint path, or a :class:`~stride.prediction.core.Runner`;
            default :data:`~stride.nn.files.DEFAULT_MODEL`.
        delay: D, frames between a frame's arrival and its estimate (0 … T).
        leg: leg length in cm; taken from the first frame when omitted.
        start: ``(3,)`` start position of the tracked point (cm); default: the first frame's own.
        floor: floor height (cm, canonical frame).
        stride: k, frames between windows (default :data:`DEFAULT_STRIDE`); capped at D + 1.
        method: ``"fusion"`` (the default method, and the default here for a network with a
            contact head, as the shipped u-nets have; otherwise ``"unet"``) or ``"unet"`` (the
            network alone).  The live fusion is the offline fusion
            (:func:`stride.prediction.fusion.fuse`) run, each time a window runs, on the last
            ``history`` frames up to the newest; a frame takes the fused step and height of the
            last run before it is emitted, i.e. with D − k + 1 … D frames of look-ahead, the height
            smoothed over its neighbours (:data:`EMIT_SIGMA`).  Its per-clip
            switch (:data:`stride.prediction.fusion.SWITCH`) decides on the disagreement of the
            whole stream so far, not of the window alone, and its feet handover
            (:data:`stride.prediction.fusion.FEET_HANDOVER`) on the stream's log k so far.
        history: frames the live fusion sees (default :data:`FUSION_HISTORY`).
        fusion_settings: keyword arguments of :func:`stride.prediction.fusion.fuse` for the live
            fusion (default: its defaults), e.g. ``{"feet_handover": None}``; R, log k and the pose
            lock are the stream's (:data:`STREAM_DECIDED`).
        speed_scale: every horizontal step of the estimate is multiplied by this, the factor
            ``stride calibrate`` fits for a rig or suit (:mod:`stride.prediction.calibration`; 1: as
            predicted), as ``predict(..., speed_scale=...)`` does offline.
        height_sigma: σ in frames of the live fusion's height smoothing (default :data:`EMIT_SIGMA`;
            0: each frame its own fused height).
    """

    def __init__(self, model=DEFAULT_MODEL, delay: int = DEFAULT_DELAY, leg: float | None = None,
                 start: np.ndarray | None = None, floor: float = 0.0, stride: int | None = None,
                 method: str | None = None, history: int = FUSION_HISTORY, fusion_settings: dict | None = None,
                 speed_scale: float = 1.0, height_sigma: float = EMIT_SIGMA):
        self.runner = model if isinstance(model, Runner) else Runner(model, threads=1)
        self.T = self.runner.window
        if not 0 <= delay <= self.T:
            raise ValueError(f"delay must be between 0 and the window length {self.T}, got {delay}")
        stride = DEFAULT_STRIDE if stride is None else int(stride)
        if stride < 1:
            raise ValueError(f"stride must be at least 1 frame, got {stride}")
        if method is None:
            method = "fusion" if self.runner.n_contacts else "unet"
        if method not in ("unet", "fusion"):
            raise ValueError(f"method must be 'unet' or 'fusion', got {method!r}")
        if method == "fusion" and not self.runner.n_contacts:
            raise ValueError(f"{self.runner.path}: the live fusion needs a network with a contact head "
                             "(stride train --contacts), as the shipped u-nets have")
        if history < self.T:
            raise ValueError(f"history must be at least the window length {self.T}, got {history}")
        self.method, self.history = method, int(history)
        self.fusion_settings = _checked_fusion_settings(fusion_settings)
        self.delay = int(delay)
        self.stride = min(stride, self.delay + 1)
        self.fixed_leg = leg
        self.start = None if start is None else np.asarray(start, dtype=np.float64)
        self.floor = float(floor)
        from stride.prediction.calibration import check_speed_scale

        self.speed_scale = check_speed_scale(speed_scale)
        if not height_sigma >= 0:
            raise ValueError(f"height_sigma must be >= 0 frames, got {height_sigma}")
        m = int(round(2 * height_sigma))  # the height's Gaussian, half-width 2σ (one weight at σ = 0)
        self._height_w = np.exp(-0.5 * (np.arange(-m, m + 1) / max(height_sigma, 1e-9)) ** 2)
        self.reset()

    @property
    def fps(self) -> float:
        return self.runner.fps

    @property
    def disagreement(self) -> float:
        """R of the stream so far, on which the live fusion's per-clip switch decides
        (:func:`stride.prediction.fusion.clip_disagreement` of the frames fused up to now)."""
        return self._off_sum / max(self._path_sum, 1e-6)

    @property
    def feet_speed(self) -> float:
        """log k of the stream so far, on which the live fusion's feet handover decides
        (:func:`stride.prediction.fusion.clip_speed_ratio` of the frames fused up to now)."""
        from stride.prediction.fusion import speed_ratio

        return speed_ratio(self._feet_sum, self._net_sum)

    def reset(self) -> None:
        """Forget the stream (e.g. after a gap or a sender restart)."""
        L = self._ring = max(2 * self.T, self.history + self.T) + self.stride + 1
        self.t = -1            # last frame pushed
        self.emitted = -1      # last frame finalised
        self._processed = -1   # last frame whose features are computed
        self._last_window = -1  # end frame of the last window run
        self.leg = self.fixed_leg
        self._joints = np.zeros((L, 20, 3))
        self._lumbar = np.zeros((L, 3))
        self._pose = np.zeros((L, 19, 3), dtype=np.float32)
        self._heading = np.zeros(L, dtype=np.float32)
        self._offset = np.zeros((L, 3))  # CM minus pelvis (from the pose), per frame
        self._jump = np.zeros(L, dtype=bool)  # the pose jumps into the frame (a bind pose, a cut): no root step
        self._sums = WindowSums(L, self.runner.n_contacts)  # the ensemble; frozen once a frame is emitted
        # live fusion: pelvis (x step, height, z step) per frame, the newest run's while pending, then as emitted
        self._fused = np.zeros((L, 3))
        self._pos = None  # integrated horizontal position of the last emitted frame
        self._pelvis_xz = None  # the same for the fused pelvis
        self._pelvis0 = None  # the network's first emitted pelvis (X, Z), about which speed_scale scales
        self._off_sum = self._path_sum = 0.0  # the per-clip switch's disagreement sums so far
        self._feet_sum = self._net_sum = 0.0  # the feet handover's speed sums so far
        self._counted = 0  # the last frame whose step they hold

    def push(self, joints: np.ndarray, lumbar: np.ndarray | None = None) -> list[Estimate]:
        """Add one frame; returns the estimates finalised by it (usually one, or none).

        Args:
            joints: ``(20, 3)`` canonical joints of the frame, cm, Y up (global position
                arbitrary: it is not used, except the first frame's as the default start).
            lumbar: ``(3,)`` lumbar point (see :func:`stride.skeleton.canonical_joints`);
                default: on the pelvis–spine line at the lumbar fraction.
        """
        j = np.asarray(joints, dtype=np.float64).reshape(20, 3)
        if not np.isfinite(j).all():
            raise ValueError("joint positions must be finite")
        if lumbar is None:
            lumbar = j[sk.PELVIS] + (LUMBAR_FRACTION / sk.SPINE_FRACTIONS[0]) * (j[sk.SPINE_POINTS[0]] - j[sk.PELVIS])
        self.t += 1
        t, T = self.t, self.T
        self._sums.clear(t % self._ring)  # the slot's previous frame left the ring long ago
        self._joints[t % self._ring] = j
        self._lumbar[t % self._ring] = lumbar
        if t < T - 1:
            return []
        if (t - (T - 1)) % self.stride == 0:
            self._process(t)
            self._add_window(t - T + 1)
        return self._emit(t - self.delay)

    def push_all(self, joints: np.ndarray, lumbar: np.ndarray | None = None) -> list[Estimate]:
        """A whole take streamed frame by frame: every frame :meth:`push`-ed, then :meth:`flush`; the
        estimates of every frame, in order.  ``joints`` ``(frames, 20, 3)`` cm, ``lumbar``
        ``(frames, 3)`` (default: each frame's own, as :meth:`push`)."""
        lumbar = [None] * len(joints) if lumbar is None else lumbar
        return [e for j, lum in zip(joints, lumbar) for e in self.push(j, lum)] + self.flush()

    def flush(self) -> list[Estimate]:
        """End of the take: a last window on the last frame, then every pending frame."""
        if self.t < 0:
            return []
        self._process(self.t)
        if self.t < self.T - 1:
            self._add_padded_window()
        elif self._last_window < self.t:
            self._add_window(self.t - self.T + 1)
        return self._emit(self.t)

    # ------------------------------------------------------------------ internals
    def _process(self, upto: int) -> None:
        """Features of frames ``_processed + 1 … upto``, all at once."""
        frames = np.arange(self._processed + 1, upto + 1)
        if len(frames) == 0:
            return
        idx = frames % self._ring
        j = self._joints[idx]
        if self.leg is None:
            self.leg = leg_length(j[:1])
        cm = centre_of_mass(j, self._lumbar[idx], self.leg)
        self._offset[idx] = cm - j[:, sk.PELVIS]
        self._pose[idx] = (j[:, 1:] - j[:, :1]) / self.leg
        self._heading[idx] = heading_angles(j)
        prev = self._joints[(frames[0] - 1) % self._ring] if frames[0] > 0 else j[0]
        self._jump[idx] = pose_jumps(np.concatenate([prev[None], j]), self.fps, self.leg)[1:]
        if self._pos is None:
            track = cm[0] if self.runner.target == "cm" else j[0, sk.PELVIS]
            self._pos = (track if self.start is None else self.start)[[0, 2]].copy()
        self._processed = upto

    def _add_window(self, s: int) -> None:
        idx = np.arange(s, s + self.T) % self._ring
        self._accumulate(s, self._pose[idx], self._heading[idx])
        self._last_window = s + self.T - 1
        if self.method == "fusion":
            self._fuse_recent()

    def _add_padded_window(self) -> None:
        """A take shorter than one window: its frames centred, the ends repeated (as offline)."""
        n, T = self.t + 1, self.T
        before = (T - n) // 2
        src = np.clip(np.arange(T) - before, 0, n - 1) % self._ring
        self._accumulate(-before, self._pose[src], self._heading[src])
        self._last_window = self.t
        if self.method == "fusion":
            self._fuse_recent()

    def _accumulate(self, s: int, pose: np.ndarray, heading: np.ndarray) -> None:
        """Run the network on one window starting at frame ``s`` and add its predictions."""
        out = self.runner(window_inputs(pose, heading, np.zeros(1, dtype=np.int64), self.T))[0]
        frames = s + np.arange(self.T)
        keep = (frames > self.emitted) & (frames >= 0) & (frames <= self.t)
        self._sums.add_window(frames % self._ring, out, heading[0], keep)

    def _emit(self, upto: int) -> list[Estimate]:
        out = []
        target_cm = self.runner.target == "cm"
        for f in range(self.emitted + 1, upto + 1):
            k = f % self._ring
            n = self._sums.count[k]
            mean, std, _ = self._sums.mean(k)
            std = std * self.leg
            if f > 0 and not self._jump[k]:
                self._pos = self._pos + mean[:2] * self.leg
            track = np.array([self._pos[0], mean[2] * self.leg + self.floor, self._pos[1]])
            pelvis = track - self._offset[k] if target_cm else track
            pelvis = self._fused_pelvis(f, k, pelvis) if self.method == "fusion" else self._scaled(pelvis)
            out.append(Estimate(frame=f, com=pelvis + self._offset[k], pelvis=pelvis, uncertainty=std, windows=int(n)))
        self.emitted = max(self.emitted, upto)
        return out

    # ------------------------------------------------------------------ live fusion
    def _fuse_recent(self) -> None:
        """Run the fusion on the last ``history`` frames up to the newest window's end and keep,
        for every frame not emitted yet, its fused pelvis step and height."""
        from stride.features import Clip
        from stride.prediction.core import Trajectory
        from stride.prediction.fusion import foot_support, fuse

        t = self._last_window
        frames = np.arange(max(0, t - self.history + 1), t + 1)
        idx = frames % self._ring
        pending = frames > self.emitted
        mean, _, contact = self._sums.mean(idx)  # emitted frames: their ensemble as emitted
        track = integrate_track(mean, self.leg, np.zeros(3), self.floor, no_step=self._jump[idx])
        offset = self._offset[idx]
        pelvis = track - offset if self.runner.target == "cm" else track
        clip = Clip(joints=self._joints[idx], lumbar=self._lumbar[idx], fps=self.fps, floor=self.floor)
        traj = Trajectory(com=pelvis + offset, pelvis=pelvis, uncertainty=np.zeros((len(frames), 3)), fps=self.fps,
                          clip=clip, method="unet", contact_prob=contact)
        pose_lock = foot_support(traj, learned=False)  # serves both R and, when λ > 0, the pose-contact fusion
        self._count_stream(traj, frames, pose_lock)
        fused = fuse(traj, disagreement=self.disagreement, feet_speed=self.feet_speed, pose_lock=pose_lock,
                     **self.fusion_settings).pelvis
        step = np.diff(fused[:, [0, 2]], axis=0, prepend=fused[:1, [0, 2]])
        self._fused[idx[pending]] = np.stack([step[pending, 0], fused[pending, 1], step[pending, 1]], axis=1)

    def _count_stream(self, traj, frames: np.ndarray, pose_lock) -> None:
        """Add the steps into frames not counted before to the stream's running sums: those of R
        (:func:`stride.prediction.fusion.disagreement_steps`) and of log k
        (:func:`stride.prediction.fusion.speed_steps`)."""
        from stride.prediction.fusion import disagreement_steps, speed_steps

        new = frames[1:] > self._counted
        off, path = disagreement_steps(traj, pose_lock)
        feet, net = speed_steps(traj, pose_lock)
        self._off_sum += float(off[new].sum())
        self._path_sum += float(path[new].sum())
        self._feet_sum += float(feet[1:][new].sum())
        self._net_sum += float(net[1:][new].sum())
        self._counted = int(frames[-1])

    def _scaled(self, pelvis: np.ndarray) -> np.ndarray:
        """The network's pelvis ``(3,)`` with its horizontal travel since the stream's first frame
        multiplied by ``speed_scale``, as :func:`stride.prediction.calibration.scale_travel` does offline."""
        if self._pelvis0 is None:
            self._pelvis0 = pelvis[[0, 2]].copy()
        out = pelvis.copy()
        out[[0, 2]] = self._pelvis0 + self.speed_scale * (pelvis[[0, 2]] - self._pelvis0)
        return out

    def _fused_pelvis(self, f: int, k: int, net_pelvis: np.ndarray) -> np.ndarray:
        """The fused pelvis of frame ``f`` (ring slot ``k``), integrated from the previous one."""
        if self._pelvis_xz is None or f == 0:
            self._pelvis_xz = net_pelvis[[0, 2]].copy()
        else:
            self._pelvis_xz = self._pelvis_xz + self.speed_scale * self._fused[k, [0, 2]]
        return np.array([self._pelvis_xz[0], self._smoothed_height(f), self._pelvis_xz[1]])

    def _smoothed_height(self, f: int) -> float:
        """Frame ``f``'s fused height (cm): the Gaussian of ``height_sigma`` over frames ``f − 2σ … f + 2σ``
        that have been fused (the emitted ones as they were emitted, the pending ones as the newest run
        has them), its weights renormalised where the stream has fewer."""
        m = len(self._height_w) // 2
        lo, hi = max(0, f - m), min(self._last_window, f + m)
        w = self._height_w[lo - f + m:hi - f + m + 1]
        return float(w @ self._fused[np.arange(lo, hi + 1) % self._ring, 1] / w.sum())
