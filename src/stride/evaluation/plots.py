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


def error_density_figure(path, per_frame: dict[str, list[dict]]) -> Path:
    """Probability densities of per-frame errors per axis and method (paper Figure 6).

    Args:
        per_frame: method → list of :func:`stride.evaluation.metrics.per_frame_errors` dicts (one per clip).
    """
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, key, unit, lim in zip(axes, ("forward", "lateral", "vertical"), ("cm/frame", "cm/frame", "cm"),
                                  (1.0, 1.0, 20.0)):
        bins = np.linspace(-lim, lim, 161)
        for method, clips in per_frame.items():
            if clips:
                e = np.concatenate([c[key] for c in clips])
                ax.hist(e, bins=bins, density=True, histtype="step", lw=1.3, label=method)
        ax.set_xlabel(f"{key} error ({unit})")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("density")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def cumulative_error_figure(path, clip_means: dict[str, dict]) -> Path:
    """Cumulative error (cm) vs travelled distance (m) for each method (TransPose protocol)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for method, c in clip_means.items():
        d = [k for k in range(1, 8) if f"cum_err_{k}m" in c]
        ax.plot(d, [c[f"cum_err_{k}m"] for k in d], marker="o", label=method)
    ax.set_xlabel("travelled distance (m)")
    ax.set_ylabel("cumulative error (cm)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
