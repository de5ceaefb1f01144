"""Reconstruction: the global trajectory of a clip (offline) or a pose stream (live).

Offline (:func:`predict`), as in the paper's section 3.4:

1. the clip is mapped to the canonical skeleton and resampled to the model's rate (100 Hz);
2. windows of T frames start every ``step`` frames (the last window always ends on the
   last frame); each window's per-frame predictions (forward, lateral displacement, height,
   all in leg lengths) are rotated back to the world from the window's heading frame;
3. every frame's predictions from all windows that contain it are averaged (the paper's
   ensemble); their standard deviation is kept as a per-frame uncertainty;
4. displacements are scaled by the clip's leg length and integrated from the clip's first
   frame (or a given start); the height is used directly;
5. the centre-of-mass (CM) trajectory becomes the pelvis and rig-root trajectory through the
   pose's own CM-to-pelvis offset, and is resampled back to the input's frame times.

Clips shorter than one window are padded by repeating their first and last pose (centred);
the padded frames' predictions are discarded.  Frame 0 has no displacement of its own: the
trajectory starts there.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stride import skeleton as sk
from stride.io.atomic import atomic_write
from stride.extras import require
from stride.features import N_CONTACTS, WINDOW, Clip, frame_arrays, load_clip, retarget_pose, window_inputs
from stride.nn.files import DEFAULT_MODEL, resolve_model_path
from stride.prediction.ensemble import WindowSums

DEFAULT_STEP = 8
"""Offline window step: accuracy is flat from step 1 to 32 on 60 test clips (docs/results.md);
8 keeps an ensemble of 8 windows per frame for the uncertainty at 1/8 of the cost."""


# ----------------------------------------------------------------------------------------
# Models: a shipped name or a checkpoint, run by ONNX Runtime when an .onnx is available.

class Runner:
    """Runs a trained network on raw windows ``(B, T, 57)`` → ``(B, T, 3)`` (leg lengths), or
    ``(B, T, 5)`` with the (left, right) foot contact probabilities of a network trained with
    contacts (``n_contacts`` = 2).

    Uses ONNX Runtime when the model is an ``.onnx`` file or has one beside its checkpoint
    (the shipped models do); PyTorch (the ``train`` extra) otherwise or when
    ``backend="torch"``.  ``config`` is the model's configuration (window, fps, target,
    vertical, ...), read from the ONNX metadata or the checkpoint.
    """

    def __init__(self, model: str | os.PathLike = "unet", backend: str = "auto", threads: int | None = None):
        if backend not in ("auto", "onnx", "torch"):
            raise ValueError(f"backend {backend!r}: expected 'auto', 'onnx' or 'torch'")
        self.path = resolve_model_path(model)
        onnx_path = self.path.with_suffix(".onnx")
        self.backend = "onnx" if backend in ("auto", "onnx") and onnx_path.exists() else "torch"
        if backend == "onnx" and self.backend != "onnx":
            raise FileNotFoundError(f"{onnx_path}: no ONNX export; run `stride export {model} -o {onnx_path}`")
        if self.backend == "onnx":
            self._init_onnx(onnx_path, threads)
        else:
            self._init_torch(threads)
        self.window = int(self.config.get("window", WINDOW))
        self.fps = float(self.config.get("fps", 100.0))
        self.vertical = self.config.get("vertical", "absolute")
        self.target = self.config.get("target", "cm")
        self.n_contacts = N_CONTACTS if self.config.get("contacts") else 0

    def _init_onnx(self, onnx_path: Path, threads: int | None) -> None:
        """One single-threaded ONNX Runtime session per thread (default: one per core); a batch is
        split between them and run in parallel.  For this small network that is twice as fast as
        one session with intra-op threads (37 vs 18 ms for 165 windows on 2 cores)."""
        import onnxruntime as ort

        def session():
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = opts.inter_op_num_threads = 1
            return ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])

        n = max(1, int(threads or os.cpu_count() or 1))
        self._sessions = [session() for _ in range(n)]
        self.session = self._sessions[0]
        self._pool = None  # created on the first batch large enough to split
        self._input = self.session.get_inputs()[0].name
        meta = self.session.get_modelmeta().custom_metadata_map
        if "stride_config" not in meta:
            raise ValueError(f"{onnx_path}: not a stride model (no 'stride_config' metadata); "
                             f"export it with `stride export CHECKPOINT -o {onnx_path.name}`")
        self.config = json.loads(meta["stride_config"])
        self.network = None

    def _init_torch(self, threads: int | None) -> None:
        require("torch", "the PyTorch backend (a model without an .onnx export, or --backend torch)")
        import torch

        from stride.nn.model import load_network

        self.network, self.config = load_network(self.path)
        if threads:
            torch.set_num_threads(threads)
        self.network.eval()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float32)
        if self.backend == "onnx":
            n = len(self._sessions)
            if n == 1 or len(x) < 2 * n:
                return self.session.run(None, {self._input: x})[0]
            if self._pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._pool = ThreadPoolExecutor(n, thread_name_prefix="stride-onnx")
            parts = self._pool.map(lambda sx: sx[0].run(None, {self._input: sx[1]})[0],
                                   zip(self._sessions, np.array_split(x, n)))
            return np.concatenate(list(parts))
        import torch

        with torch.inference_mode():
            return self.network(torch.from_numpy(x)).numpy()


def _runner(model) -> Runner:
    return model if isinstance(model, Runner) else Runner(model)


# ----------------------------------------------------------------------------------------
# Offline prediction.

@dataclass
class Trajectory:
    """A predicted global trajectory, canonical frame (cm, Y up), at ``fps``.

    Attributes:
        com: ``(frames, 3)`` centre of mass.
        pelvis: ``(frames, 3)`` pelvis point (midpoint of the hips).
        uncertainty: ``(frames, 3)`` spread (std) over the ensemble of windows of the
            forward, lateral (cm/frame) and height (cm) predictions.
        fps: frame rate.
        clip: the canonical clip predicted on (pose and its source conventions).
        contact_prob: ``(frames, 2)`` learned (left, right) foot contact probability, mean over
            the windows, when the network has a contact head; else ``None``.
        fusion: what the default method decided on this clip (R, log k, λ, μ, ν by name:
            :func:`stride.prediction.fusion.fuse`); ``None`` for every other method.
        speed_scale: the factor the horizontal travel was scaled by
            (:func:`stride.prediction.calibration.scale_travel`; 1: as predicted).
    """

    com: np.ndarray
    pelvis: np.ndarray
    uncertainty: np.ndarray
    fps: float
    clip: Clip = field(repr=False)
    method: str = "unet"
    contact_prob: np.ndarray | None = None
    fusion: dict | None = None
    speed_scale: float = 1.0

    @property
    def n_frames(self) -> int:
        return len(self.com)

    @property
    def reference_com(self) -> np.ndarray:
        """``(frames, 3)`` the input's own CM trajectory (meaningful when it has a real root)."""
        return self.clip.com

    @property
    def reference_pelvis(self) -> np.ndarray:
        """``(frames, 3)`` the input's own pelvis trajectory."""
        return self.clip.joints[:, sk.PELVIS]

    @property
    def joints(self) -> np.ndarray:
        """``(frames, 20, 3)`` canonical joints moved onto the predicted pelvis, cm."""
        j = self.clip.joints
        return j - j[:, :1] + self.pelvis[:, None]


def window_starts(n_frames: int, window: int, step: int) -> np.ndarray:
    """Starts of windows every ``step`` frames; the last window ends on the last frame."""
    last = n_frames - window
    starts = np.arange(0, last + 1, step)
    return starts if starts[-1] == last else np.append(starts, last)


def ensemble(runner: Runner, pose: np.ndarray, heading: np.ndarray, step: int = DEFAULT_STEP,
             batch: int = 512) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Per-frame mean and std of all window predictions, rotated to the world.

    Args:
        pose, heading: per-frame arrays of :func:`stride.features.frame_arrays`
            (``(frames, 19, 3)``, ``(frames,)``), at least one window long.
    Returns:
        ``(mean, std, contact)``: ``mean`` and ``std`` each ``(frames, 3)``, world (x, z)
        displacement per frame and height, in leg lengths; ``std`` is the spread in the heading
        frame (forward, lateral, height); ``contact`` ``(frames, 2)`` the mean (left, right)
        foot contact probability, or ``None`` for a network without a contact head.
    """
    n, t = len(pose), runner.window
    starts = window_starts(n, t, step)
    sums = WindowSums(n, runner.n_contacts)
    for b in range(0, len(starts), batch):
        s = starts[b:b + batch]
        sums.add_windows(s[:, None] + np.arange(t), runner(window_inputs(pose, heading, s, t)), heading[s])
    return sums.mean()


def _pad(arrays: dict[str, np.ndarray], window: int) -> tuple[dict[str, np.ndarray], int]:
    n = len(arrays["pose"])
    if n >= window:
        return arrays, 0
    before = (window - n) // 2
    after = window - n - before
    return {k: np.concatenate([v[:1].repeat(before, 0), v, v[-1:].repeat(after, 0)]) for k, v in arrays.items()}, before


def integrate_track(mean: np.ndarray, leg: float, origin: np.ndarray, floor: float = 0.0,
                    vertical: str = "absolute", no_step: np.ndarray | None = None) -> np.ndarray:
    """The tracked point's trajectory ``(frames, 3)`` cm from per-frame ensemble means ``(frames, 3)``
    (world x, z displacement and height or vertical displacement, leg lengths): the displacements
    integrated from ``origin`` ``(3,)`` (frame 0 has none, nor the frames ``no_step`` ``(frames,)``
    bool marks: where the pose jumps, :func:`stride.skeleton.body.pose_jumps`), the absolute height
    above ``floor``."""
    track = np.zeros((len(mean), 3))
    still = np.zeros(len(mean), dtype=bool) if no_step is None else np.asarray(no_step, dtype=bool).copy()
    still[:1] = True
    d = np.where(still[:, None], 0.0, mean[:, :2] * leg)
    track[:, [0, 2]] = origin[[0, 2]] + np.cumsum(d, axis=0)
    if vertical == "absolute":
        track[:, 1] = mean[:, 2] * leg + floor
    else:
        dv = np.where(still, 0.0, mean[:, 2] * leg)
        track[:, 1] = origin[1] + np.cumsum(dv)
    return track


def predict_clip(clip: Clip, model="unet", step: int = DEFAULT_STEP, start: np.ndarray | None = None,
                 retarget: bool = False) -> Trajectory:
    """Predict the trajectory of a canonical clip (already at the model's rate).

    ``retarget``: feed the network the pose on the canonical proportions
    (:func:`stride.features.retarget_pose`) instead of the clip's own (an experiment,
    measured by ``scripts/retarget_experiment.py``; off by default, see docs/results.md)."""
    runner = _runner(model)
    if abs(clip.fps - runner.fps) > 1e-6:
        raise ValueError(f"{clip.name}: clip is at {clip.fps:g} Hz but the model expects {runner.fps:g} Hz; "
                         "load it with load_clip(..., fps=model rate)")
    arrays = frame_arrays(clip)
    if retarget:
        arrays["pose"] = retarget_pose(arrays["pose"])
    padded, before = _pad(arrays, runner.window)
    mean, std, contact = ensemble(runner, padded["pose"], padded["heading"], step)
    keep = slice(before, before + clip.n_frames)
    mean, std = mean[keep], std[keep]
    leg = clip.leg
    offset = clip.com_offset if runner.target == "cm" else np.zeros((clip.n_frames, 3))  # pelvis → tracked point
    origin = clip.joints[0, sk.PELVIS] + offset[0] if start is None else np.asarray(start, dtype=np.float64)
    pelvis = integrate_track(mean, leg, origin, clip.floor, runner.vertical, no_step=clip.jumps) - offset
    return Trajectory(com=pelvis + clip.com_offset, pelvis=pelvis, uncertainty=std * leg, fps=clip.fps, clip=clip,
                      method=Path(str(runner.path)).stem, contact_prob=None if contact is None else contact[keep])


METHODS = ("fusion", "unet", "cnn", "unet-rwi", "foot-locking", "lowest-joint", "foot-locking-v2", "foot-locking-v1")
FOOT_METHODS = ("foot-locking", "lowest-joint", "foot-locking-v2", "foot-locking-v1")
"""Methods without a network: foot locking (:func:`stride.feet.footlock.foot_locking`: lowest-joint
locking whose flights end), lowest-joint locking (:func:`stride.feet.footlock.lowest_joint_locking`,
the simplest dead reckoning), the rig-relative lock (:func:`stride.feet.footlock.foot_locking_v2`, the
fusion's lock and the baseline of sessions 9–16) and the cm-threshold state machine
(:func:`stride.feet.footlock.foot_locking_v1`, the earlier baseline; the fusion's lock with
``fuse(..., lock="v1")``)."""
DEFAULT_METHOD = "fusion"
"""The default: the velocity of a u-net (:data:`~stride.nn.files.DEFAULT_MODEL`) calibrated by and
blended with the planted feet (stride.prediction.fusion)."""


def method_model(method: str, model=None):
    """The model a method runs: ``model`` if given, else the method's own shipped network
    (:data:`~stride.nn.files.DEFAULT_MODEL` for fusion); ``None`` for foot locking.  Raises
    ValueError for unknown methods."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    if method in FOOT_METHODS:
        return None
    return model or (DEFAULT_MODEL if method == "fusion" else method)


@functools.lru_cache(maxsize=None)
def shared_runner(model: str) -> Runner:
    """One single-threaded :class:`Runner` per model and process (evaluation workers)."""
    return Runner(model, threads=1)


def predict_method(clip: Clip, method: str = DEFAULT_METHOD, model=None, step: int = DEFAULT_STEP,
                   start: np.ndarray | None = None) -> Trajectory:
    """Trajectory of a canonical clip (at 100 Hz) by one method.

    Methods: ``unet``, ``cnn``, ``unet-rwi`` (a network alone; ``model`` overrides which
    checkpoint), ``fusion`` (the network — ``model``, default
    :data:`~stride.nn.files.DEFAULT_MODEL` — blended with the feet,
    :func:`stride.prediction.fusion.fuse`) and the methods without a network (:data:`FOOT_METHODS`,
    :mod:`stride.feet.footlock`): ``foot-locking``, ``lowest-joint``, ``foot-locking-v1``.
    """
    model = method_model(method, model)
    if method in FOOT_METHODS:
        from stride.feet import footlock

        lock = {"foot-locking": footlock.foot_locking, "lowest-joint": footlock.lowest_joint_locking,
                "foot-locking-v2": footlock.foot_locking_v2, "foot-locking-v1": footlock.foot_locking_v1}[method]
        origin = clip.joints[0, sk.PELVIS] if start is None else np.asarray(start, dtype=np.float64)
        pelvis = lock(clip.joints - clip.joints[:, :1], clip.fps, floor=clip.floor, start=origin)
        return Trajectory(com=pelvis + clip.com_offset, pelvis=pelvis, uncertainty=np.zeros((clip.n_frames, 3)),
                          fps=clip.fps, clip=clip, method=method)
    traj = predict_clip(clip, model, step=step, start=start)
    if method == "fusion":
        from stride.prediction.fusion import fuse

        return fuse(traj)
    return traj


def predict(source, model=None, method: str = DEFAULT_METHOD, step: int = DEFAULT_STEP, start=None,
            mapping=None, units: str | None = None, up: str | None = None, floor: float = 0.0,
            speed_scale: float = 1.0) -> Trajectory:
    """Predict the global trajectory of a clip from its pose alone.

    Args:
        source: BVH path, :class:`~stride.io.Motion`, or :class:`~stride.features.Clip`
            (at 100 Hz).
        model: shipped model name (``"unet"``, ``"cnn"``, ``"unet-rwi"``, ``"unet-sources"``), a
            checkpoint path, or a :class:`Runner`; default: the one the method names
            (:data:`~stride.nn.files.DEFAULT_MODEL` for fusion).
        method: see :func:`predict_method`; default ``"fusion"``.
        step: frames between window starts (1 = the paper's full ensemble).
        start: ``(3,)`` start position in cm (canonical frame); default: the input's own CM at
            its first frame.
        mapping, units, up, floor: see :func:`stride.features.load_clip`.
        speed_scale: multiply every horizontal root step by this, the factor ``stride calibrate``
            fits for a rig or suit (:mod:`stride.prediction.calibration`; 1: as predicted).
    Returns:
        A :class:`Trajectory` at 100 Hz.
    """
    from stride.prediction.calibration import check_speed_scale, scale_travel

    check_speed_scale(speed_scale)  # before the work
    model = method_model(method, model)
    if model is not None:
        model = _runner(model)
    fps = model.fps if isinstance(model, Runner) else 100.0
    clip = source if isinstance(source, Clip) else load_clip(source, fps=fps, mapping=mapping,
                                                              units=units, up=up, floor=floor)
    return scale_travel(predict_method(clip, method, model, step=step, start=start), speed_scale)


# ----------------------------------------------------------------------------------------
# Writing the result back into the user's file.

def translation_joint(motion, mapping: sk.RigMapping) -> int:
    """The rig joint that carries the global translation.

    Among the joints with position channels on the path from the root to the hips' common
    ancestor, the one whose positions vary most over the clip (Bandai: ``Hips``, since its
    ``joint_Root`` stays at the origin); the deepest one when none varies (pose-only input).
    """
    path = sk.ancestors_of(motion.parents, mapping.joints["left_hip"])
    right = set(sk.ancestors_of(motion.parents, mapping.joints["right_hip"]))
    base = next(j for j in path if j in right)
    chain = [j for j in path[path.index(base):] if any(c.endswith("position") for c in motion.channels[j])]
    if not chain:
        raise ValueError(f"{motion.path}: no joint above the hips has position channels; cannot write a "
                         "global trajectory into this file")
    spread = [float(np.ptp(motion.local_positions[:, j], axis=0).max()) if motion.n_frames else 0.0 for j in chain]
    best = int(np.argmax(spread))
    return chain[best] if spread[best] > 1e-9 else chain[0]


def _resample_track(track: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``(frames, 3)`` samples at ``k / fps`` onto ``times`` (s),
    extrapolating linearly past the last sample (at most one 1/fps step)."""
    t = np.arange(len(track)) / fps
    if len(track) == 1:
        return np.repeat(track, len(times), axis=0)
    out = np.stack([np.interp(times, t, track[:, a]) for a in range(3)], axis=1)
    late = times > t[-1]
    if late.any():
        v = (track[-1] - track[-2]) * fps
        out[late] = track[-1] + (times[late] - t[-1])[:, None] * v
    return out


def apply_to_motion(traj: Trajectory, motion):
    """The input motion with only its global translation replaced by the prediction.

    The pelvis trajectory is converted to the file's units and axes, resampled to the
    file's frame times, and written into the position channels of
    :func:`translation_joint`; every other channel value is kept bit-identical.

    Returns:
        A new :class:`~stride.io.Motion`.
    """
    from stride import geometry

    clip = traj.clip
    mapping = clip.mapping or sk.map_rig(motion)
    g = motion.global_positions()
    pelvis_in, _ = sk.canonical_joints(motion, mapping, g)
    pelvis_in = pelvis_in[:, sk.PELVIS]
    times = np.arange(motion.n_frames) * motion.frame_time
    pelvis_new = _resample_track(sk.from_canonical(traj.pelvis, clip.scale_cm, clip.up), traj.fps, times)
    tj = translation_joint(motion, mapping)
    target = pelvis_new + (g[:, tj] - pelvis_in)
    parent = int(motion.parents[tj])
    if parent >= 0:
        inv = geometry.quat_inverse(motion.global_rotations()[:, parent])
        target = geometry.quat_apply(inv, target - g[:, parent])
    values = motion.channel_values.copy()
    col = int(sum(len(c) for c in motion.channels[:tj]))
    for k, name in enumerate(motion.channels[tj]):
        if name.endswith("position"):
            values[:, col + k] = target[:, "XYZ".index(name[0].upper())]
    return dataclasses.replace(motion, channel_values=values)


def trajectory_table(traj: Trajectory) -> dict[str, np.ndarray]:
    """Columns of the trajectory files: time (s), pelvis, CM (cm, canonical Y up), uncertainty and,
    from a network with a contact head, the (left, right) foot contact probabilities."""
    t = np.arange(traj.n_frames) / traj.fps
    cols = {"time_s": t}
    for name, arr in (("pelvis", traj.pelvis), ("com", traj.com)):
        for a, axis in enumerate("xyz"):
            cols[f"{name}_{axis}_cm"] = arr[:, a]
    for a, axis in enumerate(("forward_cm_per_frame", "lateral_cm_per_frame", "height_cm")):
        cols[f"uncertainty_{axis}"] = traj.uncertainty[:, a]
    if traj.contact_prob is not None:
        cols["contact_left"], cols["contact_right"] = traj.contact_prob[:, 0], traj.contact_prob[:, 1]
    return cols


def save_trajectory(traj: Trajectory, path: str | os.PathLike) -> Path:
    """Write the trajectory as ``.csv``, ``.npz`` or ``.json`` (by suffix), atomically."""
    path = Path(path)
    cols = trajectory_table(traj)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        data = np.stack(list(cols.values()), axis=1)
        atomic_write(path, lambda tmp: np.savetxt(tmp, data, delimiter=",", header=",".join(cols),
                                                   comments="", fmt="%.6f"))
    elif suffix == ".npz":
        atomic_write(path, lambda tmp: np.savez(open(tmp, "wb"), fps=traj.fps, **cols))
    elif suffix == ".json":
        doc = {"fps": traj.fps, "frame": "canonical: cm, Y up", "method": traj.method,
               **({"fusion": traj.fusion} if traj.fusion else {}),
               **({"speed_scale": traj.speed_scale} if traj.speed_scale != 1.0 else {}),
               **{k: np.round(v, 6).tolist() for k, v in cols.items()}}
        atomic_write(path, lambda tmp: Path(tmp).write_text(json.dumps(doc)))
    else:
        raise ValueError(f"{path}: unknown trajectory format {suffix!r}; use .csv, .npz or .json")
    return path


# ----------------------------------------------------------------------------------------
# Many files: `stride predict`.

FORMATS = ("bvh", "csv", "npz", "json", "png", "glb")


def output_file_format(out: Path) -> str | None:
    """The format ``-o`` names when it is a file (``take_global.glb`` → ``"glb"``: one input, its
    outputs ``take_global.<format>``), ``None`` for a folder (also an existing one named so).  A
    ValueError for ``.fbx``, which stride reads but does not write, and for ``.gltf`` (stride writes
    binary glTF, ``.glb``)."""
    if out.is_dir():
        return None
    suffix = out.suffix.lower().lstrip(".")
    if suffix == "gltf":
        raise ValueError(f"-o {out}: stride writes glTF as one binary file (.glb): -o {out.with_suffix('.glb')}")
    if suffix == "fbx":
        raise ValueError(f"-o {out}: stride reads FBX but does not write it; write glTF (-o {out.with_suffix('.glb')}, "
                         "which Blender, Unity and Unreal import, with the whole skeleton and animation) or BVH "
                         f"(-o {out.with_suffix('.bvh')}), or give an output folder")
    return suffix if suffix in FORMATS else None


_WORKER: dict = {}


def expand_inputs(inputs: list[str], skip: Path | None = None) -> list[Path]:
    """The motion files of ``inputs``: files as given, folders searched recursively for
    :data:`stride.io.MOTION_SUFFIXES`, globs expanded.  A folder search leaves out what lies in the
    folder ``skip`` (``stride predict``'s output folder: its results are not new inputs)."""
    import glob

    from stride.io import MOTION_SUFFIXES, motion_files_in

    skip = None if skip is None else skip.resolve()
    files: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            files += [f for f in motion_files_in(p) if not (skip is not None and f.resolve().is_relative_to(skip))]
        elif any(ch in item for ch in "*?["):
            files += sorted(Path(f) for f in glob.glob(item, recursive=True))
        else:
            files.append(p)
    if not files:
        raise FileNotFoundError(f"no {'/'.join(MOTION_SUFFIXES)} files found in {' '.join(inputs)}")
    return files


def predict_file(path: Path, out: Path, formats: tuple[str, ...], model=None, step: int = DEFAULT_STEP,
                 clean_feet: bool = True, method: str = DEFAULT_METHOD, flight: bool = False,
                 notes: dict | None = None, **load) -> list[Path]:
    """Predict one file and write the requested outputs ``out/<stem>.<format>`` (or ``out.<format>``
    when ``out`` names a file, :func:`output_file_format`).  ``clean_feet`` (the default): plant the feet
    of the output BVH and glb with :func:`stride.feet.cleanup.clean_feet` (the rotations of the hips,
    knees and ankles only; where a rig's legs cannot take it, the root alone, and a line in
    ``notes`` says why); ``flight``: ballistic
    flight phases (:func:`stride.feet.cleanup.apply_flight`); ``notes``: a dict that gets, by the
    file's path, what the default method decided, in words
    (:func:`stride.prediction.fusion.describe_decisions`; nothing for the other methods), a line
    naming the speed scale when there is one (``load["speed_scale"]``, passed on to :func:`predict`),
    and a line per sign that the rig's mapping is wrong (:func:`stride.skeleton.mapping_warnings`,
    the checks that do not read the pose)."""
    from stride.io import read_motion
    from stride.evaluation.plots import trajectory_figure

    motion = read_motion(path)
    traj = predict(motion, model=model, method=method, step=step, **load)
    if notes is not None:
        notes[str(path)] = _decision_notes(traj)
    if flight:
        from stride.feet.cleanup import apply_flight

        traj = apply_flight(traj)
    stem_path = out if output_file_format(out) else out / path.stem
    targets = [stem_path.with_suffix(f".{fmt}") for fmt in formats]
    for target in targets:  # before anything is written
        if target.resolve() == Path(path).resolve():
            raise FileExistsError(f"{target}: refusing to overwrite the input file; choose another -o")
    stem_path.parent.mkdir(parents=True, exist_ok=True)
    result = None  # the motion with the new root (and planted feet), made once for BVH and glb alike
    for fmt, target in zip(formats, targets):
        if fmt in ("bvh", "glb"):  # glb: stride.io.gltf, the whole skeleton and animation with the new root
            if result is None:
                result, unplanted = _result_motion(traj, motion, clean_feet, load)
                if unplanted and notes is not None:
                    notes[str(path)] = "\n".join(filter(None, (notes.get(str(path)), unplanted)))
            _write_motion(result, target, fmt, traj.clip)
        elif fmt == "png":
            trajectory_figure(target, traj.fps, traj.clip.heading, {traj.method: traj.com},
                              reference=traj.reference_com, title=f"{path.name} — {traj.method}")
        else:
            save_trajectory(traj, target)
    return targets


def _decision_notes(traj: Trajectory) -> str:
    """:func:`predict_file`'s lines for one file: what the default decided
    (:func:`stride.prediction.fusion.describe_decisions`), the speed scale if any, and each sign that
    the rig's mapping is wrong (:func:`stride.skeleton.mapping_warnings` without the pose checks)."""
    from stride.evaluation.metrics import path_length
    from stride.prediction.fusion import describe_decisions

    lines = [describe_decisions(traj.fusion, float(path_length(traj.com)[-1]))]
    if traj.speed_scale != 1.0:
        lines.append(f"every horizontal root step × {traj.speed_scale:.3f} (--speed-scale)")
    warnings = sk.mapping_warnings(traj.clip.joints, pose=False)
    lines += [f"warning: {w} (`stride inspect` shows the mapping)" for w in warnings]
    return "\n".join(line for line in lines if line)


def _result_motion(traj: Trajectory, motion, clean_feet: bool, load: dict) -> tuple:
    """``(result, unplanted)``: ``motion`` with ``traj``'s root (:func:`apply_to_motion`) and, with
    ``clean_feet``, its feet planted (:func:`stride.feet.cleanup.clean_feet`, with the file's ``load``
    options); ``unplanted`` is ``""``, or where the rig's legs cannot be planted (a leg joint without
    rotation channels, legs that are not a chain) the line that says so, and the root alone is kept."""
    result = apply_to_motion(traj, motion)
    if not clean_feet:
        return result, ""
    from stride.feet.cleanup import clean_feet as plant

    try:
        return plant(result, floor=load.get("floor", 0.0), mapping=load.get("mapping"),
                     units=load.get("units"), up=load.get("up")), ""
    except ValueError as e:
        return result, f"feet not planted, only the root written: {e}"


def _write_motion(result, target: Path, fmt: str, clip) -> None:
    """Write ``result`` (:func:`_result_motion`) as BVH or glb (``fmt``) to ``target``, the glb in
    ``clip``'s units and up axis; a glTF input is written back into its own document
    (:func:`stride.io.gltf.write_into_source`)."""
    if fmt == "bvh":
        from stride.io import write_bvh

        write_bvh(result, target)
        return
    from stride.io.gltf import GLTFMotion, write_glb, write_into_source

    if isinstance(result, GLTFMotion):  # the user's own glTF, its root (and feet) replaced
        write_into_source(result, target)
    else:
        write_glb(result, target, scale_cm=clip.scale_cm, up=clip.up)


def _worker_init(model, backend):
    _WORKER["runner"] = Runner(model, backend=backend, threads=1) if model else None


def _worker_run(job):
    path, out, formats, step, clean, method, flight, load = job
    notes: dict = {}
    try:
        written = predict_file(path, out, formats, _WORKER["runner"], step, clean, method, flight, notes, **load)
        return str(path), [str(p) for p in written], None, notes.get(str(path), "")
    except Exception as e:  # one bad file must not stop the others
        return str(path), [], f"{type(e).__name__}: {e}", ""


def predict_files(inputs: list[str], out: str | os.PathLike, formats=("bvh", "csv", "png"), model=None,
                  step: int = DEFAULT_STEP, workers: int | None = None, backend: str = "auto",
                  progress: bool = True, clean_feet: bool = True, method: str = DEFAULT_METHOD,
                  flight: bool = False, notes: dict | None = None,
                  **load) -> tuple[dict[str, list[str]], dict[str, str]]:
    """Predict many files in parallel; returns ``(written, failed)`` keyed by input path.  ``notes``:
    a dict that gets, by input path, what the default method decided on each file, in words
    (:func:`stride.prediction.fusion.describe_decisions`; the other methods leave it empty), and a
    line where the feet could not be planted (``clean_feet``, as :func:`predict_file`).  An
    ``out`` that names a file (``take_global.glb``, :func:`output_file_format`) takes one input, and
    its format is written whether or not ``formats`` has it."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    from stride.prediction.calibration import check_speed_scale

    check_speed_scale(load.get("speed_scale", 1.0))  # before any file
    out = Path(out)
    named = output_file_format(out)
    files = expand_inputs(list(inputs), skip=None if named else out)
    if named and len(files) > 1:
        raise ValueError(f"-o {out}: several inputs need an output folder, not a .{named} file")
    if named and named not in formats:
        formats = (named, *formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ValueError(f"unknown output format(s) {bad}; choose from {list(FORMATS)}")
    model = method_model(method, model)
    runner = None if model is None else Runner(model, backend=backend, threads=1)  # fail fast on a bad --model
    jobs = [(f, out, tuple(formats), step, clean_feet, method, flight, load) for f in files]
    workers = max(1, min(workers or os.cpu_count() or 1, len(files)))
    written, failed = {}, {}
    if workers == 1:  # in this process, with the runner just made
        _WORKER["runner"] = runner
        results = map(_worker_run, jobs)
    else:  # spawn, not fork: a forked child of a process that has used torch can deadlock in OpenMP
        ex = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_worker_init, initargs=(model, backend))
        results = ex.map(_worker_run, jobs)
    for path, paths, err, note in tqdm(results, total=len(jobs), desc="predict", unit="file", disable=not progress):
        if err:
            failed[path] = err
        else:
            written[path] = paths
        if note and notes is not None:
            notes[path] = note
    if workers > 1:
        ex.shutdown()
    return written, failed


def register_cli(sub) -> None:
    p = sub.add_parser("predict", help="predict the global trajectory of clips and write it into them")
    p.add_argument("inputs", nargs="+", help="BVH, FBX or glTF (.glb, .gltf, .vrma) files, folders or globs")
    p.add_argument("-o", "--out", required=True,
                   help="output folder, or for one input a file (take_global.bvh, .glb, ...) naming the outputs")
    p.add_argument("--method", default=DEFAULT_METHOD, choices=METHODS,
                   help="fusion (default: u-net + feet), unet, cnn, unet-rwi, foot-locking, lowest-joint, "
                        "foot-locking-v1 (the pre-issue-13 state machine)")
    p.add_argument("--model", default=None, help="checkpoint (or shipped name) for the learned method")
    p.add_argument("--formats", default="bvh,csv,png", help=f"comma-separated, from {','.join(FORMATS)}")
    p.add_argument("--step", type=int, default=DEFAULT_STEP, help="frames between window starts")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default: all cores)")
    p.add_argument("--backend", choices=["auto", "onnx", "torch"], default="auto")
    p.add_argument("--mapping", help="joint mapping file (TOML/JSON) for unknown rigs")
    p.add_argument("--units", choices=list(sk.UNITS_CM), help="override the detected length unit")
    p.add_argument("--up", choices=["y", "z"], help="override the detected up axis")
    p.add_argument("--floor", type=float, default=0.0, help="floor height in file units (default 0)")
    p.add_argument("--clean-feet", action=argparse.BooleanOptionalAction, default=True,
                   help="plant the feet in the written BVH and glb: leg IK on the hips, knees and ankles where a foot "
                        "is down (default; --no-clean-feet writes the input with only its root replaced)")
    p.add_argument("--speed-scale", type=float, default=1.0,
                   help="multiply every horizontal root step by this: the factor `stride calibrate` fits for a rig")
    p.add_argument("--flight", action="store_true",
                   help="ballistic flight phases (off by default: 1.56 -> 1.50 cm airborne height error on runs)")

    def run(args) -> int:
        notes: dict = {}
        written, failed = predict_files(args.inputs, args.out, tuple(args.formats.split(",")), args.model,
                                        args.step, args.workers, args.backend, clean_feet=args.clean_feet,
                                        method=args.method, flight=args.flight, notes=notes,
                                        mapping=args.mapping,
                                        units=args.units, up=args.up, floor=args.floor,
                                        speed_scale=args.speed_scale)
        for path, paths in written.items():
            print(f"{path} -> {', '.join(paths)}")
            for line in notes.get(path, "").splitlines():
                print(f"  {line}")
        for path, err in failed.items():
            print(f"FAILED {path}: {err}")
        print(f"{len(written)} done, {len(failed)} failed")
        return 1 if failed else 0

    p.set_defaults(func=run)
