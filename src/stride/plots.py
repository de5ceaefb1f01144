"""Figures (matplotlib, Agg backend; files only, never a window)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _heading_components(track: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (forward, lateral) displacement of ``(frames, 3)`` in each frame's heading frame."""
    d = np.diff(track, axis=0, prepend=track[:1])
    c, s = np.cos(heading), np.sin(heading)
    return d[:, 0] * s + d[:, 2] * c, d[:, 0] * c - d[:, 2] * s


def trajectory_figure(path, fps: float, heading: np.ndarray, tracks: dict[str, np.ndarray],
                      reference: np.ndarray | None = None, title: str = "") -> Path:
    """Top view of the CM path and forward / lateral (cm/frame) / height (cm) over time.

    Args:
        path: PNG file to write.
        heading: ``(frames,)`` heading angles (radians) of the clip.
        tracks: label → ``(frames, 3)`` CM trajectories (cm, Y up) to draw.
        reference: ``(frames, 3)`` the reference CM trajectory, drawn in black when given.
    """
    fig = plt.figure(figsize=(12, 6.5))
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.4))
    top = fig.add_subplot(grid[:, 0])
    axes = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    series = ([("reference", reference, dict(color="k", lw=2.0, alpha=0.7))] if reference is not None else [])
    series += [(label, tr, dict(lw=1.2)) for label, tr in tracks.items()]
    for label, tr, style in series:
        t = np.arange(len(tr)) / fps
        top.plot(tr[:, 0], tr[:, 2], label=label, **style)
        fwd, lat = _heading_components(tr, heading)
        axes[0].plot(t[1:], fwd[1:], **style)
        axes[1].plot(t[1:], lat[1:], **style)
        axes[2].plot(t, tr[:, 1], **style)
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x (cm)")
    top.set_ylabel("z (cm)")
    top.set_title("top view (CM)")
    top.legend(loc="best", fontsize=8)
    for ax, lab in zip(axes, ("forward (cm/frame)", "lateral (cm/frame)", "height (cm)")):
        ax.set_ylabel(lab, fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
