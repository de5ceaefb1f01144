"""Canonical clips, rig-independent pose features and training targets (paper sections 3.3–3.4).

Pipeline: a :class:`~stride.io.Motion` (any rig, units, up axis, frame rate) →
:func:`load_clip` → a :class:`Clip` (canonical joints at 100 Hz, cm, Y up) →
:func:`frame_arrays` (per-frame arrays, what the dataset cache stores) →
:func:`window_batch` (network inputs and targets of windows, made on the fly).

Rig independence (by design, see docs/design.md):

* the body's origin is the **pelvis point** — the midpoint of the two hip (femur-head)
  joints — never the rig's root joint, whose placement differs between rigs;
* the spine is resampled at fixed fractions of its arc length, so rigs with 2, 3 or 4 spine
  joints give the same three spine points;
* every length (pose and targets) is divided by the clip's **leg length** (hip→knee→ankle),
  so body size and units drop out; predictions are scaled back by the clip's own leg length;
* the heading comes from the hip line and the up axis, never from a rig's local bone axes.

Heading frame of a window: origin at each frame's pelvis point, vertical axis = global up,
forward = the body's forward at the window's first frame, projected on the ground
(forward = lateral × up, lateral = left hip − right hip).  Feature components per joint are
(lateral, up, forward); target components per frame are (forward, lateral, height).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from stride import skeleton as sk
from stride.geometry import from_heading_frame, to_heading_frame
from stride.skeleton.body import centre_of_mass, leg_length, pose_jumps

DEFAULT_FPS = 100.0
WINDOW = 64
N_FEATURES = 3 * (len(sk.CANONICAL_JOINTS) - 1)


@dataclass
class Clip:
    """One clip on the canonical skeleton.

    Attributes:
        joints: ``(frames, 20, 3)`` canonical joints, cm, Y up, at ``fps``.
        lumbar: ``(frames, 3)`` lumbar point of the spine curve, cm (used by the CM model).
        fps: frame rate of ``joints`` (100 Hz unless asked otherwise).
        name: file name or label.
        scale_cm: centimetres per file unit of the source; ``units``: its name.
        up: the source's up axis (``"y"`` or ``"z"``); ``up_from``: where it came from (``"given"``,
            ``"stated by the file"`` or, in words, the cue of
            :func:`stride.skeleton.mapping.up_axis_and_cue` that decided it).
        floor: height of the floor in the canonical frame, cm (0 unless given).
        mapping: how the rig was mapped (``None`` for clips rebuilt from a cache).
    """

    joints: np.ndarray
    lumbar: np.ndarray
    fps: float
    name: str = ""
    scale_cm: float = 1.0
    units: str = "cm"
    up: str = "y"
    up_from: str = "given"
    floor: float = 0.0
    mapping: sk.RigMapping | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return len(self.joints)

    @cached_property
    def leg(self) -> float:
        """Leg length in cm (hip→knee→ankle, mean of both legs)."""
        return leg_length(self.joints)

    @cached_property
    def com(self) -> np.ndarray:
        """``(frames, 3)`` centre of mass, cm, with heights above the floor."""
        c = centre_of_mass(self.joints, self.lumbar, self.leg)
        c[:, 1] -= self.floor
        return c

    @cached_property
    def com_offset(self) -> np.ndarray:
        """``(frames, 3)`` CM minus pelvis point: where the CM sits in the pose alone, cm."""
        return self.com - self.joints[:, sk.PELVIS]

    @cached_property
    def jumps(self) -> np.ndarray:
        """``(frames,)`` bool: where the pose jumps (:func:`stride.skeleton.body.pose_jumps`: a bind
        pose, a cut); no method takes a root step there."""
        return pose_jumps(self.joints, self.fps, self.leg)

    @cached_property
    def heading(self) -> np.ndarray:
        """``(frames,)`` heading angle θ in radians: forward = (sin θ, 0, cos θ)."""
        return heading_angles(self.joints)


def heading_angles(joints: np.ndarray) -> np.ndarray:
    """Heading per frame from the hip line: forward = lateral × up, lateral = left − right hip.

    Args:
        joints: ``(frames, 20, 3)`` canonical joints (Y up).
    Returns:
        ``(frames,)`` θ in radians with forward = (sin θ, 0, cos θ).
    """
    lat = joints[:, sk.LEFT_HIP] - joints[:, sk.RIGHT_HIP]
    # forward = cross(lat, up) = (-lat_z, 0, lat_x)
    return np.arctan2(-lat[:, 2], lat[:, 0])


def load_clip(source, fps: float | None = DEFAULT_FPS, mapping=None, units: str | None = None,
              up: str | None = None, floor: float = 0.0) -> Clip:
    """Read a clip from any supported rig onto the canonical skeleton.

    Args:
        source: a path to a BVH file or a :class:`~stride.io.Motion`.
        fps: resample to this rate (``None`` keeps the file's rate).
        mapping: user joint mapping (dict or TOML/JSON path) for rigs stride does not know.
        units: the file's length unit (``cm``, ``m``, ``mm``, ``inch``, ``cmu``); detected
            from the leg length when omitted.
        up: ``"y"`` or ``"z"``; detected from the floor and the spine when
            omitted (:func:`stride.skeleton.mapping.detect_up_axis`).
        floor: the floor's height in the file's units (along its up axis).
    Raises:
        stride.io.BVHError, stride.skeleton.MappingError, ValueError: with the file named.
    """
    from stride.io import Motion, read_motion

    motion = source if isinstance(source, Motion) else read_motion(source)
    name = Path(motion.path).name if motion.path else "motion"
    if motion.n_frames == 0:
        raise ValueError(f"{motion.path or name}: the clip has no frames")
    rig = sk.map_rig(motion, mapping)
    if fps is not None and abs(motion.fps - fps) > 1e-6:
        motion = motion.resampled(fps)
    raw, lumbar = sk.canonical_joints(motion, rig)
    leg = leg_length(raw)
    try:
        if not np.isfinite(leg) or leg <= 0:
            raise ValueError("the legs have no length (the joints mapped to hip, knee and ankle coincide): check "
                             "the file's OFFSETs, or map the legs with a mapping file (docs/design.md)")
        # FBX states its up axis and unit (stride.io.fbx.FBXMotion); a stated unit is used when plausible
        if up:
            up_from = "given"
        elif getattr(motion, "up_axis", None):
            up, up_from = motion.up_axis, "stated by the file"
        else:
            up, up_from = sk.up_axis_and_cue(raw, leg)
        units = units or (motion.units_for(leg) if hasattr(motion, "units_for") else None) or sk.detect_units(leg)
    except ValueError as e:
        raise ValueError(f"{motion.path or name}: {e}") from None
    if up not in ("y", "z") or units not in sk.UNITS_CM:
        raise ValueError(f"{motion.path or name}: up must be 'y' or 'z' and units one of "
                         f"{list(sk.UNITS_CM)} (got up={up!r}, units={units!r})")
    scale = sk.UNITS_CM[units]
    if not np.all(np.isfinite(raw)):
        raise ValueError(f"{motion.path or name}: non-finite joint positions after forward kinematics")
    return Clip(joints=sk.to_canonical(raw, scale, up), lumbar=sk.to_canonical(lumbar, scale, up),
                fps=motion.fps, name=name, scale_cm=scale, units=units, up=up, up_from=up_from,
                floor=floor * scale, mapping=rig)


# ----------------------------------------------------------------------------------------
# Per-frame arrays (what the cache stores) and windows (made on the fly).

TARGETS = ("cm", "root")
VERTICALS = ("absolute", "displacement")
N_CONTACTS = 2
"""Extra outputs of a network trained with contacts: (left, right) foot contact probability."""


JUMP_LEG = 0.3
"""A pelvis step longer than this many leg lengths in 1/100 s (about 30 m/s) is a jump in the
data, not motion: a bind pose prepended at another place, a cut between takes."""


def trim_jumps(clip: Clip, max_step_leg: float = JUMP_LEG) -> tuple[Clip, tuple[int, int]]:
    """The longest stretch of ``clip`` without a pelvis jump (:data:`JUMP_LEG`), and its
    ``(first, end)`` frames in the clip (``(0, n_frames)`` when there is none).

    The CMU clips of more-rigs start with a T-pose somewhere else: frames 0–1 jump by ~1.5 m.
    A network trained on that jump would learn teleports; a reference with it scores every
    method by it."""
    step = np.linalg.norm(np.diff(clip.joints[:, sk.PELVIS], axis=0), axis=1) * (clip.fps / 100.0)
    cuts = np.flatnonzero(step > max_step_leg * clip.leg) + 1
    if len(cuts) == 0:
        return clip, (0, clip.n_frames)
    edges = np.concatenate([[0], cuts, [clip.n_frames]])
    k = int(np.argmax(np.diff(edges)))
    a, b = int(edges[k]), int(edges[k + 1])
    return crop_clip(clip, a, b), (a, b)


def crop_clip(clip: Clip, first: int, end: int) -> Clip:
    """Frames ``first:end`` of a clip (a new :class:`Clip`; cached properties recomputed)."""
    return replace(clip, joints=clip.joints[first:end], lumbar=clip.lumbar[first:end])


def frame_arrays(clip: Clip) -> dict[str, np.ndarray]:
    """Per-frame arrays of one clip, normalised by its leg length (dimensionless).

    Returns a dict of float32 arrays:
        ``pose``: ``(frames, 19, 3)`` joints minus the pelvis point, world orientation, / leg;
        ``heading``: ``(frames,)`` radians;
        ``cm``, ``root``: ``(frames, 3)`` CM and pelvis point positions / leg, Y = height above
        the floor.
    """
    leg = clip.leg
    j = clip.joints
    root = j[:, sk.PELVIS].copy()
    root[:, 1] -= clip.floor
    return {
        "pose": ((j[:, 1:] - j[:, :1]) / leg).astype(np.float32),
        "heading": clip.heading.astype(np.float32),
        "cm": (clip.com / leg).astype(np.float32),
        "root": (root / leg).astype(np.float32),
    }


def window_batch(pose: np.ndarray, heading: np.ndarray, track: np.ndarray, starts: np.ndarray,
                 window: int = WINDOW, vertical: str = "absolute",
                 yaw: np.ndarray | None = None, mirror: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Network inputs and targets for windows starting at ``starts``.

    Args:
        pose: ``(frames, 19, 3)`` from :func:`frame_arrays` (may concatenate many clips;
            windows must not cross clip borders — the caller picks valid starts).
        heading: ``(frames,)``.
        track: ``(frames, 3)`` the target point (``cm`` or ``root`` of :func:`frame_arrays`).
        starts: ``(B,)`` first frame of each window.
        window: T.
        vertical: ``"absolute"`` height or per-frame vertical ``"displacement"``.
        yaw: optional ``(B,)`` radians added to each window's heading (augmentation).
        mirror: optional ``(B,)`` bool, mirror left/right (augmentation).
    Returns:
        ``x``: ``(B, T, 57)`` float32 — (lateral, up, forward) of the 19 joints per frame;
        ``y``: ``(B, T, 3)`` float32 — per-frame (forward, lateral) displacement of the track
        point in the window's heading frame (frame 0: displacement from the frame before, or
        0 at a clip's first frame is avoided by the caller) and its absolute height (or
        vertical displacement).  All / leg length, per frame at the clip's rate.
    """
    idx = starts[:, None] + np.arange(window)[None, :]  # (B, T)
    d = track[idx] - track[np.maximum(idx - 1, 0)]  # (B, T, 3) per-frame displacement
    return heading_frame_windows(pose[idx], d, track[idx, 1], heading[starts], vertical, yaw, mirror)


def heading_frame_windows(pose: np.ndarray, step: np.ndarray, height: np.ndarray, theta: np.ndarray,
                          vertical: str = "absolute", yaw: np.ndarray | None = None,
                          mirror: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`window_batch` on windows already gathered: ``pose`` ``(B, T, 19, 3)``, the track
    point's ``step`` ``(B, T, 3)`` into each frame and ``height`` ``(B, T)``, ``theta`` ``(B,)`` the
    heading of each window's first frame (radians).  Returns ``(x, y)`` as there."""
    if vertical not in VERTICALS:
        raise ValueError(f"vertical must be one of {VERTICALS}, got {vertical!r}")
    theta = np.asarray(theta, dtype=np.float64)
    if yaw is not None:
        theta = theta + yaw
    B, T = pose.shape[:2]
    px, py, pz = pose[..., 0], pose[..., 1], pose[..., 2]
    fwd, lat = to_heading_frame(px, pz, theta[:, None, None])
    if mirror is not None:
        m = mirror[:, None, None]
        perm = np.asarray(sk.MIRROR[1:]) - 1
        lat = np.where(m, -lat[..., perm], lat)
        py = np.where(m, py[..., perm], py)
        fwd = np.where(m, fwd[..., perm], fwd)
    x = np.stack([lat, py, fwd], axis=-1).reshape(B, T, -1)
    y_fwd, y_lat = to_heading_frame(step[..., 0], step[..., 2], theta[:, None])
    if mirror is not None:
        y_lat = np.where(mirror[:, None], -y_lat, y_lat)
    y_v = height if vertical == "absolute" else step[..., 1]
    y = np.stack([y_fwd, y_lat, y_v], axis=-1)
    return x.astype(np.float32), y.astype(np.float32)


def targets_to_world(y: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Window targets from the heading frame back to the world (inverse of :func:`window_batch`).

    Args:
        y: ``(..., T, 3)`` per-frame (forward, lateral, height).
        theta: ``(...)`` heading of each window's first frame, radians.
    Returns:
        ``(..., T, 3)`` world (x, z) displacement and the height, float64.
    """
    y = np.asarray(y, dtype=np.float64)
    th = np.asarray(theta, dtype=np.float64)[..., None]
    x, z = from_heading_frame(y[..., 0], y[..., 1], th)
    return np.stack([x, z, y[..., 2]], axis=-1)


def window_inputs(pose: np.ndarray, heading: np.ndarray, starts: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Inputs only (inference): ``(B, T, 57)`` float32; see :func:`window_batch`."""
    dummy = np.zeros((len(pose), 3), dtype=np.float32)
    return window_batch(pose, heading, dummy, starts, window)[0]


def retarget_pose(pose: np.ndarray, lengths: np.ndarray = sk.CANONICAL_BONES) -> np.ndarray:
    """The same pose on the canonical proportions: bone directions kept, bone lengths replaced.

    Args:
        pose: ``(..., 19, 3)`` joints minus the pelvis point, in leg lengths (:func:`frame_arrays`).
        lengths: ``(19,)`` length of the bone ending at each joint, leg lengths (default the
            Bandai rig's, :data:`stride.skeleton.CANONICAL_BONES`).
    Returns:
        ``(..., 19, 3)`` float32; legs keep unit length when ``lengths`` does (thigh + shin = 1).
    """
    bones = np.einsum("ij,...jk->...ik", sk.BONES_OF_JOINTS, np.asarray(pose, dtype=np.float32))
    norm = np.linalg.norm(bones, axis=-1, keepdims=True)
    dirs = bones / np.maximum(norm, 1e-9)
    return np.einsum("ij,...jk->...ik", sk.JOINTS_OF_BONES, dirs * lengths[:, None]).astype(np.float32)
