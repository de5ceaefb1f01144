"""The paper's window ensemble, shared by offline and live prediction.

Every frame's prediction is the mean over the windows that contain it; :class:`WindowSums` keeps
the running per-frame sums from which the mean, the spread (uncertainty) and the mean contact
probability follow.  Offline (:func:`stride.prediction.core.ensemble`) the slots are the clip's
frames; live (:class:`stride.prediction.streaming.StreamingPredictor`) they are a ring buffer.
"""
from __future__ import annotations

import numpy as np

from stride.features import targets_to_world


class WindowSums:
    """Per-slot sums of window predictions.

    Args:
        size: number of frame slots.
        n_contacts: contact outputs of the network (0 or 2).
    """

    def __init__(self, size: int, n_contacts: int = 0):
        self.n_contacts = int(n_contacts)
        self.world = np.zeros((size, 3))    # world (x, z) displacement and height, leg lengths
        self.head = np.zeros((size, 3))     # the same in each window's heading frame (for the spread)
        self.head2 = np.zeros((size, 3))
        self.count = np.zeros(size)
        self.contact = np.zeros((size, max(self.n_contacts, 1)))

    def add_windows(self, slots: np.ndarray, out: np.ndarray, heading: np.ndarray) -> None:
        """Add a batch of windows.

        Args:
            slots: ``(B, T)`` frame slot of each window frame; unique within each column.
            out: ``(B, T, 3 [+ 2])`` raw network outputs (leg lengths [, contact probabilities]).
            heading: ``(B,)`` heading of each window's first frame, radians.
        """
        out = np.asarray(out, dtype=np.float64)
        world = targets_to_world(out[..., :3], heading)
        for k in range(slots.shape[1]):  # slots are unique along the batch, so fancy-index += is exact
            self._add(slots[:, k], world[:, k], out[:, k])

    def add_window(self, slots: np.ndarray, out: np.ndarray, heading: float, keep: np.ndarray | None = None) -> None:
        """Add one window: ``slots`` ``(T,)`` distinct, ``out`` ``(T, 3 [+ 2])``; only the frames
        where ``keep`` (``(T,)`` bool) is true."""
        out = np.asarray(out, dtype=np.float64)
        world = targets_to_world(out[:, :3], heading)
        if keep is not None:
            slots, world, out = slots[keep], world[keep], out[keep]
        self._add(slots, world, out)

    def _add(self, slots, world, out) -> None:
        y = out[..., :3]
        self.world[slots] += world
        self.head[slots] += y
        self.head2[slots] += y ** 2
        self.count[slots] += 1.0
        if self.n_contacts:
            self.contact[slots] += out[..., 3:]

    def mean(self, slots=slice(None)) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(mean, std, contact)`` of the given slots: ``(n, 3)`` world displacement per frame and
        height; ``(n, 3)`` spread in the heading frame (forward, lateral, height); ``(n, 2)`` mean
        contact probability or ``None``; all in the network's units (leg lengths)."""
        n = self.count[slots][..., None]
        mean_h = self.head[slots] / n
        std = np.sqrt(np.maximum(self.head2[slots] / n - mean_h ** 2, 0.0))
        contact = self.contact[slots] / n if self.n_contacts else None
        return self.world[slots] / n, std, contact

    def clear(self, slots) -> None:
        for a in (self.world, self.head, self.head2, self.count, self.contact):
            a[slots] = 0.0
