"""Live prediction: push one pose frame at a time, get the trajectory back with a chosen delay.

Schedule with window T and delay D (0 ≤ D ≤ T):

* no estimate until the first window is complete (frame T−1 has arrived);
* then each push of frame t finalises frame t − D (the first push that completes a window
  finalises frames 0 … T−1−D at once);
* frame f's estimate averages the predictions of all windows seen so far that contain it:
  with D ≥ T−1 these are all the windows that will ever contain it, and the result equals
  the offline :func:`stride.reconstruction.predict` (step 1) exactly; smaller D trades
  accuracy for latency (windows that end later are not waited for);
* :meth:`StreamingPredictor.flush` finalises the frames still pending at the end of a take.

Memory and time per frame are constant: ring buffers of 2T frames, one network call per push.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import skeleton as sk
from .body import centre_of_mass, leg_length
from .features import heading_angles, targets_to_world, window_inputs
from .reconstruction import Runner

DEFAULT_DELAY = 16
"""Default delay D in frames at 100 Hz: the smallest D whose cumulative error (2 m and 5 m) is within
25 % of the full-delay estimate on 60 test clips (docs/results.md, scripts/latency_curves.py)."""


@dataclass
class Estimate:
    """The trajectory estimate of one frame (canonical frame, cm, Y up)."""

    frame: int
    cm: np.ndarray        # (3,)
    pelvis: np.ndarray    # (3,)
    uncertainty: np.ndarray  # (3,) std over windows: forward, lateral (cm/frame), height (cm)
    windows: int          # how many windows contributed


class StreamingPredictor:
    """Incremental trajectory prediction for a live pose stream at the model's rate.

    Args:
        model: shipped model name, checkpoint path, or a :class:`~stride.reconstruction.Runner`.
        delay: D, frames between a frame's arrival and its estimate (0 … T).
        leg: leg length in cm; taken from the first frame when omitted.
        start: ``(3,)`` start position of the CM (cm); default: the first frame's own CM.
        floor: floor height (cm, canonical frame).
    """

    def __init__(self, model="unet", delay: int = DEFAULT_DELAY, leg: float | None = None,
                 start: np.ndarray | None = None, floor: float = 0.0):
        self.runner = model if isinstance(model, Runner) else Runner(model, threads=1)
        self.T = self.runner.window
        if not 0 <= delay <= self.T:
            raise ValueError(f"delay must be between 0 and the window length {self.T}, got {delay}")
        self.delay = int(delay)
        self.fixed_leg = leg
        self.start = None if start is None else np.asarray(start, dtype=np.float64)
        self.floor = float(floor)
        self.reset()

    @property
    def fps(self) -> float:
        return self.runner.fps

    def reset(self) -> None:
        """Forget the stream (e.g. after a gap or a sender restart)."""
        T, R = self.T, 2 * self.T + 1
        self.t = -1
        self.emitted = -1
        self.leg = self.fixed_leg
        self._pose = np.zeros((2 * T, 19, 3), dtype=np.float32)
        self._heading = np.zeros(2 * T, dtype=np.float32)
        self._offset = np.zeros((R, 3))  # CM minus pelvis (from the pose), per pending frame
        self._acc = np.zeros((R, 3))
        self._acc_h = np.zeros((R, 3))
        self._acc2 = np.zeros((R, 3))
        self._cnt = np.zeros(R)
        self._pos = None  # integrated horizontal position of the last emitted frame

    def push(self, joints: np.ndarray, lumbar: np.ndarray | None = None) -> list[Estimate]:
        """Add one frame; returns the estimates finalised by it (usually one, or none).

        Args:
            joints: ``(20, 3)`` canonical joints of the frame, cm, Y up (global position
                arbitrary: it is not used, except the first frame's as the default start).
            lumbar: ``(3,)`` lumbar point (see :func:`stride.skeleton.canonical_joints`);
                default: on the pelvis–spine line at the lumbar fraction.
        """
        j = np.asarray(joints, dtype=np.float64).reshape(1, 20, 3)
        if not np.all(np.isfinite(j)):
            raise ValueError("joint positions must be finite")
        if lumbar is None:
            from .body import LUMBAR_FRACTION

            lumbar = j[0, sk.PELVIS] + (LUMBAR_FRACTION / sk.SPINE_FRACTIONS[0]) * (j[0, sk.SPINE_POINTS[0]] - j[0, sk.PELVIS])
        if self.leg is None:
            self.leg = leg_length(j)
        self.t += 1
        t, T, R = self.t, self.T, 2 * self.T + 1
        cm = centre_of_mass(j, np.asarray(lumbar, dtype=np.float64).reshape(1, 3), self.leg)[0]
        self._offset[t % R] = cm - j[0, sk.PELVIS]
        track = cm if self.runner.target == "cm" else j[0, sk.PELVIS]
        if t == 0:
            self._pos = (track if self.start is None else self.start)[[0, 2]].copy()
        i = t % T
        self._pose[i] = self._pose[i + T] = (j[0, 1:] - j[0, :1]) / self.leg
        self._heading[i] = self._heading[i + T] = heading_angles(j)[0]
        if t >= T - 1:
            self._add_window(t - T + 1, i + 1)
        return self._emit(t - self.delay) if t >= T - 1 else []

    def flush(self) -> list[Estimate]:
        """Finalise every pending frame (end of the stream)."""
        return self._emit(self.t)

    def _add_window(self, s: int, ring_start: int) -> None:
        T, R = self.T, 2 * self.T + 1
        pose, heading = self._pose[ring_start:ring_start + T], self._heading[ring_start:ring_start + T]
        y = self.runner(window_inputs(pose, heading, np.zeros(1, dtype=np.int64), T))[0, :, :3].astype(np.float64)
        world = targets_to_world(y, heading[0])
        frames = s + np.arange(T)
        keep = frames > self.emitted
        idx = frames[keep] % R
        self._acc[idx] += world[keep]
        self._acc_h[idx] += y[keep]
        self._acc2[idx] += y[keep] ** 2
        self._cnt[idx] += 1

    def _emit(self, upto: int) -> list[Estimate]:
        out = []
        R = 2 * self.T + 1
        for f in range(self.emitted + 1, upto + 1):
            k = f % R
            n = self._cnt[k]
            mean = self._acc[k] / n
            mean_h = self._acc_h[k] / n
            std = np.sqrt(np.maximum(self._acc2[k] / n - mean_h ** 2, 0.0)) * self.leg
            if f > 0:
                self._pos = self._pos + mean[:2] * self.leg
            track = np.array([self._pos[0], mean[2] * self.leg + self.floor, self._pos[1]])
            pelvis = track - (self._offset[k] if self.runner.target == "cm" else 0.0)
            cm = pelvis + self._offset[k]
            out.append(Estimate(frame=f, cm=cm, pelvis=pelvis, uncertainty=std, windows=int(n)))
            self._acc[k] = self._acc_h[k] = self._acc2[k] = 0.0
            self._cnt[k] = 0
        self.emitted = max(self.emitted, upto)
        return out
