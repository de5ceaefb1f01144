"""One object for offline and live prediction.

>>> p = stride.Predictor(method="fusion")          # the default method and network
>>> traj = p.predict("take.bvh")                   # offline: a Trajectory (cm, Y up, 100 Hz)
>>> live = p.stream(delay=16)                      # live: a StreamingPredictor, one frame at a time

Both run the same network (one :class:`~stride.prediction.core.Runner`), the same window
ensemble (:class:`~stride.prediction.ensemble.WindowSums`) and the same fusion
(:func:`~stride.prediction.fusion.fuse`); offline sees the whole clip, live the frames that have
arrived plus ``delay`` frames of look-ahead.
"""
from __future__ import annotations

import numpy as np

from stride.prediction.core import DEFAULT_METHOD, DEFAULT_STEP, Runner, Trajectory, method_model, predict
from stride.prediction.streaming import DEFAULT_DELAY, StreamingPredictor


class Predictor:
    """Offline and live prediction with one method and model.

    Args:
        method: ``"fusion"`` (default), ``"unet"``, ``"cnn"``, ``"unet-rwi"``, or a network-free
            baseline (``"foot-locking"``, ``"lowest-joint"``, ``"foot-locking-v2"``, ``"foot-locking-v1"``; offline only).
        model: shipped model name, checkpoint or ``.onnx`` path, or a :class:`Runner`; default:
            the method's own network (:data:`~stride.nn.files.DEFAULT_MODEL` for the fusion).
        step: offline window step (frames at 100 Hz).
        backend: ``"auto"``, ``"onnx"`` or ``"torch"``.
        speed_scale: the factor on every horizontal root step, offline and live (``stride calibrate``
            fits it for a rig or suit, :mod:`stride.prediction.calibration`; 1: as predicted).
    """

    def __init__(self, *, method: str = DEFAULT_METHOD, model=None, step: int = DEFAULT_STEP,
                 backend: str = "auto", speed_scale: float = 1.0):
        from stride.prediction.calibration import check_speed_scale

        if step < 1:
            raise ValueError(f"step must be at least 1 frame, got {step}")
        self.method, self.step, self.speed_scale = method, int(step), check_speed_scale(speed_scale)
        model = method_model(method, model)
        self.runner = None if model is None else (model if isinstance(model, Runner) else Runner(model, backend=backend))

    def predict(self, source, *, start: np.ndarray | None = None, mapping=None, units: str | None = None,
                up: str | None = None, floor: float = 0.0) -> Trajectory:
        """The trajectory of a whole clip; see :func:`stride.prediction.core.predict`."""
        return predict(source, model=self.runner, method=self.method, step=self.step, start=start,
                       mapping=mapping, units=units, up=up, floor=floor, speed_scale=self.speed_scale)

    def stream(self, *, delay: int = DEFAULT_DELAY, stride: int | None = None, leg: float | None = None,
               start: np.ndarray | None = None, floor: float = 0.0) -> StreamingPredictor:
        """A live predictor of this method (the fusion or a network alone); see
        :class:`~stride.prediction.streaming.StreamingPredictor`."""
        if self.runner is None:
            raise ValueError(f"method {self.method!r} has no live version; live methods: fusion, unet, cnn, unet-rwi")
        return StreamingPredictor(self.runner, delay=delay, stride=stride, leg=leg, start=start, floor=floor,
                                  method="fusion" if self.method == "fusion" else "unet", speed_scale=self.speed_scale)
