"""Training (paper sections 3.1, 3.3 and 4): windows drawn on the fly from a prepared cache.

``stride train --cache CACHE --out DIR`` (or :func:`train`; every setting, with its default, is a
field of :class:`~stride.nn.config.TrainConfig`) fits a :class:`~stride.nn.model.Network`:

* **windows** of T = 64 frames start at every frame of every training clip (stride 1, the
  paper's online windowing); each epoch shuffles them with a seeded permutation
  (``windows_per_epoch`` caps how many an epoch uses); inputs and targets come from
  :func:`stride.features.window_batch`;
* **loss**: MSE on *normalised* targets; the input and target means and standard deviations
  are computed once on ~50k training windows and stored in the network's buffers, so the
  saved network maps raw features to raw targets;
* **optimiser**: Adam with weight decay 1e-5 (the paper's only non-default setting);
  optionally restarted (fresh state) every K epochs, which gives the discontinuities of the
  paper's Figure 4;
* **augmentation** (training windows only): left/right mirroring and heading (yaw) noise
  through ``window_batch``; random body proportions and per-bone rotation noise in
  :func:`augment_pose`; optionally speed (``time_warp``, :func:`warped_windows`);
* **files** in ``out_dir`` (rank 0 only): ``last.pt`` (resumable: model, optimizer, epoch,
  history, RNG state) after every epoch and every ~5 minutes inside an epoch, ``best.pt``
  (lowest validation loss), ``history.json`` and ``loss.png`` (log-scale losses per epoch,
  like the paper's Figure 4).  A run restarted on the same ``out_dir`` resumes from
  ``last.pt``, mid-epoch if it was saved there;
* **DDP**: under ``torchrun`` (``WORLD_SIZE`` > 1) each process trains on its shard of every
  epoch's windows in a ``DistributedDataParallel`` (gloo on CPU, NCCL on CUDA)::

      torchrun --standalone --nproc_per_node=2 -m stride.nn.train --cache CACHE --out DIR

Randomness is seeded: the initial weights from ``seed``, the permutation of epoch ``e`` from
``(seed, e)`` and the augmentation of batch ``b`` from ``(seed, e, b, rank)``, so a resumed run
draws exactly the windows and augmentations the uninterrupted run would have drawn.

Reading order: :func:`train` sets up the process (:func:`setup_process`), the windows
(:func:`load_data`), the network (:func:`build_network`) and its start (:func:`restore`:
resume, fine-tune or fresh statistics) in a :class:`Run`, then calls :func:`run_epoch` per epoch
(:func:`train_steps`, :func:`evaluate`, :func:`end_epoch_files`).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from stride import skeleton as sk
from stride.geometry import axis_angle_to_matrix
from stride.io.atomic import atomic_write
from stride.nn.dataset import RAISED_CM, RAISED_SHARE, Cache
from stride.skeleton import BONES_OF_JOINTS, JOINTS_OF_BONES
from stride.features import N_FEATURES, heading_frame_windows, window_batch
from stride.nn.model import ARCH_ARGS, N_CONTACTS, Network, load_checkpoint, load_matching, save_checkpoint
from stride.nn.config import (CHECKPOINT_EVERY_S, DESCRIPTION, DROP_JOINTS, TrainConfig, add_arguments,  # noqa: F401
                              config_from_args, init_options)

RIG_RANGES = {"hips": (0.75, 1.5), "shoulders": (0.8, 1.9), "head": (0.8, 2.2)}
"""Synthetic-rig factors (``rig`` = 1): log-uniform per window.  What the rigs we know differ in,
relative to Bandai's (bone / leg length, canonical skeleton): shoulder girdle (upper chest →
shoulder) 0.179 vs CMU-type 0.247 (1.38×) and Perception Neuron 0.228 (1.28×); neck → head 0.124
vs 0.132 / 0.156 (1.26×); hip width 0.162 vs 0.14 (0.86×) / 0.22 (1.36×).  The ranges are wider
than that, for rigs not seen yet.  Spine, arms and legs vary with ``proportions``."""
ANNEAL_TO = 0.05  # the learning rate at the end of an annealed run, as a fraction of lr
STATS_WINDOWS = 50_000
MIN_STD = 1e-3  # leg lengths: floor on normalisation std (features that barely vary)

# Body part of the bone ending at each joint 1..19 for ``proportions``: 0 spine/neck/head (incl.
# the shoulder girdle), 1 arms (shoulder→elbow→wrist), 2 legs (pelvis→hip→knee→ankle→toe).
_SPINE, _ARM, _LEG = 0, 1, 2
BONE_GROUP = np.array([_SPINE, _SPINE, _SPINE, _SPINE, _SPINE,        # joints 1-5
                       _LEG, _LEG, _LEG, _LEG, _LEG, _LEG, _LEG, _LEG,  # joints 6-13
                       _SPINE, _ARM, _ARM, _SPINE, _ARM, _ARM])        # joints 14-19
# Bones (by end joint, 0-based over joints 1..19) that ``rig`` rescales on top: hip width
# (pelvis→hips), shoulder girdle (upper chest→shoulders), neck→head.
RIG_BONES = {"hips": (sk.LEFT_HIP - 1, sk.RIGHT_HIP - 1),
             "shoulders": (sk.LEFT_SHOULDER - 1, sk.RIGHT_SHOULDER - 1), "head": (sk.HEAD - 1,)}
HIP_BONES = (sk.LEFT_HIP - 1, sk.RIGHT_HIP - 1)  # pelvis→hip: define the pelvis point and heading


# ----------------------------------------------------------------------------------------
# Augmentation of pose features.



def random_rotations(rng: np.random.Generator, shape: tuple[int, ...], sigma_deg: float,
                     keep: tuple[int, ...] = ()) -> np.ndarray:
    """``(*shape, 3, 3)`` float32 rotations about uniformly random axes by N(0, σ²) degrees
    (Rodrigues: R = cos·I + sin·K + (1 − cos)·k kᵀ); entries ``keep`` of the first axis stay I."""
    k = rng.normal(size=(*shape, 3))
    k /= np.linalg.norm(k, axis=-1, keepdims=True)
    angle = np.deg2rad(sigma_deg) * rng.normal(size=shape)
    angle[list(keep)] = 0.0
    return axis_angle_to_matrix(k, angle).astype(np.float32)


def augment_pose(x: np.ndarray, rng: np.random.Generator, proportions: float = 0.0,
                 rotation_noise_deg: float = 0.0, rig: float = 0.0) -> np.ndarray:
    """Random body proportions and bone rotation noise on a batch of windows.

    Works on bone vectors (joint minus its parent along :data:`PARENTS`), in the window's
    heading frame, and rebuilds the joints from the pelvis outwards.  Both perturbations are
    constant over a window (a body, or an IMU suit's calibration, does not change within 0.64 s).

    * ``proportions`` = p: the spine/neck/head chain (with the shoulder girdle), the arms and
      the legs are scaled by separate factors drawn uniformly from [1 - p, 1 + p]; the pose is
      then divided by the leg factor so that the legs keep unit length, as the targets
      (normalised by leg length) require.  Net effect: torso and arms change relative to the legs.
    * ``rotation_noise_deg`` = σ: every bone except pelvis→hip is turned about a random axis by
      an angle drawn from N(0, σ²) (degrees), like IMU sensor-to-segment misalignment.
    * ``rig`` = r: synthetic rigs — hip width, shoulder girdle and neck→head are further scaled
      by factors drawn log-uniformly from :data:`RIG_RANGES` (each range's ends raised to the
      power r), the same on both sides.  None of these bones is in the leg length, and the
      pelvis point (hip midpoint) and the hip-line heading stay where they are.

    Args:
        x: ``(B, T, 57)`` features from :func:`~stride.features.window_batch`.
        rng: the batch's generator.
    Returns:
        ``(B, T, 57)`` float32 (``x`` itself when both amounts are 0).
    """
    if not proportions and not rotation_noise_deg and not rig:
        return x
    B, T = x.shape[:2]
    # Joints as one (19, B*T*3) matrix, so that bones and their rebuild are single products.
    joints = np.ascontiguousarray(x.reshape(B, T, 19, 3).transpose(2, 0, 1, 3)).reshape(19, -1)
    bones = (BONES_OF_JOINTS @ joints).reshape(19, B, T, 3)
    if rotation_noise_deg:
        bones = bones @ random_rotations(rng, (19, B), rotation_noise_deg, keep=HIP_BONES).swapaxes(-1, -2)
    if proportions:
        factor = rng.uniform(1.0 - proportions, 1.0 + proportions, size=(B, 3)).astype(np.float32)
        scale = factor[:, BONE_GROUP] / factor[:, _LEG:_LEG + 1]  # (B, 19); legs stay 1
        bones = bones * scale.T[:, :, None, None]
    if rig:
        scale = np.ones((19, B), dtype=np.float32)
        for part, (lo, hi) in RIG_RANGES.items():
            f = np.exp(rng.uniform(rig * np.log(lo), rig * np.log(hi), size=B)).astype(np.float32)
            scale[list(RIG_BONES[part])] = f
        bones = bones * scale[:, :, None, None]
    out = (JOINTS_OF_BONES @ bones.reshape(19, -1)).reshape(19, B, T, 3)
    return np.ascontiguousarray(out.transpose(1, 2, 0, 3), dtype=np.float32).reshape(B, T, 57)


def make_batch(arrays: dict, track: str, starts: np.ndarray, window: int, vertical: str,
               augment: dict | None = None, rng: np.random.Generator | None = None,
               contacts: np.ndarray | None = None, bounds: np.ndarray | None = None):
    """Inputs ``(B, T, 57)`` and targets ``(B, T, 3)`` of windows, augmented when ``augment`` is given.

    With ``contacts`` (``(frames, 2)`` bool, :attr:`stride.nn.dataset.Cache.contacts`) a third
    array ``(B, T, 2)`` float32 holds the windows' (left, right) foot contact labels, swapped
    where a window is mirrored.  ``augment["time_warp"]`` needs ``bounds``
    (:attr:`stride.nn.dataset.Cache.clip_bounds`): see :func:`warped_windows`.
    """
    yaw = mirror = None
    B = len(starts)
    if augment:
        if augment.get("mirror"):
            mirror = rng.random(B) < 0.5
        if augment.get("yaw_deg"):
            yaw = np.deg2rad(augment["yaw_deg"]) * rng.uniform(-1.0, 1.0, B)
    if augment and augment.get("time_warp"):
        a = np.log1p(augment["time_warp"])
        pose, step, height, frames = warped_windows(arrays, track, starts, window, np.exp(rng.uniform(-a, a, B)),
                                                    bounds)
        x, y = heading_frame_windows(pose, step, height, arrays["heading"][starts], vertical, yaw=yaw, mirror=mirror)
    else:
        frames = starts[:, None] + np.arange(window)[None, :]
        x, y = window_batch(arrays["pose"], arrays["heading"], arrays[track], starts, window, vertical,
                            yaw=yaw, mirror=mirror)
    if augment:
        x = augment_pose(x, rng, augment.get("proportions", 0.0), augment.get("rotation_noise_deg", 0.0),
                         augment.get("rig", 0.0))
    if contacts is None:
        return x, y
    c = contacts[frames].astype(np.float32)  # (B, T, 2)
    if mirror is not None:
        c = np.where(mirror[:, None, None], c[..., ::-1], c)
    return x, y, np.ascontiguousarray(c)


def warped_windows(arrays: dict, track: str, starts: np.ndarray, window: int, speed: np.ndarray,
                   bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Windows played ``speed`` ``(B,)`` times as fast: frame k of window b is the clip at the
    fractional frame ``starts[b] + speed[b] · k`` (pose and track linearly interpolated), and its
    step is the track's motion over the ``speed[b]`` frames before, so planted feet stay planted and
    every per-frame displacement scales by the speed.  A speed is lowered where the window would
    leave its clip (``bounds`` ``(frames, 2)``: first and last frame of each frame's clip).

    Returns ``pose`` ``(B, T, 19, 3)``, ``step`` ``(B, T, 3)``, ``height`` ``(B, T)`` for
    :func:`~stride.features.heading_frame_windows`, and ``(B, T)`` the nearest cached frames (for
    the contact labels).
    """
    first, last = bounds[starts, 0], bounds[starts, 1]
    room = np.minimum((last - starts) / max(window - 1, 1), starts - first)  # speeds that stay inside the clip
    speed = np.minimum(speed, np.maximum(room, 1.0))
    t = starts[:, None] + speed[:, None] * np.arange(window)[None, :]  # (B, T) fractional frames

    def index(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # the frame before t and the fraction past it
        i = np.minimum(np.floor(t).astype(np.int64), last[:, None] - 1)
        return i, (t - i).astype(np.float32)

    def at(a: np.ndarray, i: np.ndarray, f: np.ndarray) -> np.ndarray:
        f = f.reshape(f.shape + (1,) * (a.ndim - 1))
        return a[i] * (1.0 - f) + a[i + 1] * f

    now = index(t)
    here = at(arrays[track], *now)
    step = here - at(arrays[track], *index(t - speed[:, None]))
    return at(arrays["pose"], *now), step, here[..., 1], np.rint(t).astype(np.int64)


def normalisation_stats(arrays: dict, track: str, starts: np.ndarray, window: int, vertical: str,
                        n: int = STATS_WINDOWS, seed: int = 0, chunk: int = 2048):
    """Per-channel mean and std of inputs ``(N,)`` and targets ``(3,)`` over up to ``n`` random
    (un-augmented) windows; stds are floored at :data:`MIN_STD`."""
    rng = np.random.default_rng([seed, 0x5747])
    pick = np.sort(rng.choice(starts, size=min(n, len(starts)), replace=False))
    sx = sxx = sy = syy = 0.0
    count = 0
    for i in range(0, len(pick), chunk):
        x, y = make_batch(arrays, track, pick[i:i + chunk], window, vertical)
        x, y = x.astype(np.float64), y.astype(np.float64)
        sx, sxx = sx + x.sum((0, 1)), sxx + (x * x).sum((0, 1))
        sy, syy = sy + y.sum((0, 1)), syy + (y * y).sum((0, 1))
        count += x.shape[0] * x.shape[1]
    std = lambda s, ss: np.maximum(np.sqrt(np.maximum(ss / count - (s / count) ** 2, 0.0)), MIN_STD)  # noqa: E731
    return sx / count, std(sx, sxx), sy / count, std(sy, syy)


# ----------------------------------------------------------------------------------------
# Distributed helpers (no-ops in a single process).

class _Dist:
    """Rank/world of this process; initialises the process group under torchrun."""

    def __init__(self, device: torch.device | None = None):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.owns_group = False
        if self.world > 1 and not torch.distributed.is_initialized():
            backend = "nccl" if device is not None and device.type == "cuda" else "gloo"
            torch.distributed.init_process_group(backend)
            self.owns_group = True

    @property
    def enabled(self) -> bool:
        return self.world > 1

    def sum(self, values: list[float], device) -> list[float]:
        if not self.enabled:
            return values
        t = torch.tensor(values, dtype=torch.float64, device=device)
        torch.distributed.all_reduce(t)
        return t.tolist()

    def any(self, flag: bool, device) -> bool:
        return self.sum([float(flag)], device)[0] > 0 if self.enabled else flag

    def close(self) -> None:
        if self.owns_group:
            torch.distributed.destroy_process_group()


def _pick_device(device: str) -> torch.device:
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but CUDA is not available")
    return dev


# ----------------------------------------------------------------------------------------
# Output files.

def write_history(out_dir: Path, history: list[dict]) -> None:
    """``history.json`` and ``loss.png`` (train and validation loss per epoch, log scale)."""
    atomic_write(out_dir / "history.json", lambda tmp: tmp.write_text(json.dumps(history, indent=1)))
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ep = [h["epoch"] for h in history]
    ax.plot(ep, [h["train_loss"] for h in history], label="train")
    ax.plot(ep, [h["val_loss"] for h in history], label="validation")
    for h in history:
        if h.get("optimizer_restart"):
            ax.axvline(h["epoch"] - 0.5, color="0.8", lw=0.8, ls="--")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised targets)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / "loss.png")


# ----------------------------------------------------------------------------------------
# A run's data, network and state.

def _partial(loss_sum=0.0, steps: int = 0, seconds: float = 0.0) -> dict:
    """An epoch's progress so far (``partial`` in a mid-epoch ``last.pt``)."""
    return {"loss_sum": float(loss_sum), "steps": steps, "seconds": seconds}


@dataclass
class Data:
    """The windows a run trains and validates on (starts of ``window`` frames in the cache's arrays)."""

    cache: Cache
    train_clips: list
    train_starts: np.ndarray
    val_starts: np.ndarray  # the fixed, seeded validation subset
    labels: np.ndarray | None  # per-frame foot contacts (contacts=True)
    weights: np.ndarray | None = None  # per-window draw probability (source_balance < 1)

    @property
    def arrays(self) -> dict:
        return self.cache.arrays


@dataclass
class Run:
    """What the steps of a run share (one per process): settings, data, network and progress."""

    cfg: TrainConfig
    out_dir: Path
    dev: torch.device
    dist: _Dist
    data: Data
    network: Network
    optimizer: torch.optim.Optimizer
    clock: Callable[[], float]
    t_start: float
    model: torch.nn.Module | None = None  # network.net, in a DistributedDataParallel under torchrun
    history: list[dict] = field(default_factory=list)
    epoch: int = 0  # epochs done
    step: int = 0  # batches done of the next epoch (a mid-epoch last.pt)
    partial: dict = field(default_factory=_partial)  # that epoch's loss sum, steps and seconds so far
    best_val: float = math.inf
    last_save: float = 0.0

    @property
    def is_main(self) -> bool:
        return self.dist.rank == 0

    @property
    def last_path(self) -> Path:
        return self.out_dir / "last.pt"

    @property
    def best_path(self) -> Path:
        return self.out_dir / "best.pt"


def setup_process(cfg: TrainConfig) -> tuple[torch.device, _Dist]:
    """This process's device and rank (joining the process group under torchrun) and threads."""
    dev = _pick_device(cfg.device)
    dist = _Dist(dev)
    if dist.enabled and dev.type == "cuda":
        dev = torch.device("cuda", dist.local_rank)
        torch.cuda.set_device(dev)
    torch.set_num_threads(int(os.environ.get("STRIDE_THREADS", 0)) or max(1, (os.cpu_count() or 1) // dist.world))
    if dev.type == "cuda":
        torch.backends.cudnn.benchmark = True
    return dev, dist


def load_data(cache_dir, cfg: TrainConfig, dist: _Dist) -> Data:
    """The cache (refusing a stale one: :class:`~stride.nn.dataset.StaleCacheError`) and its windows;
    the training clips without the takes that stand on something (:meth:`Cache.raised_share` above
    :data:`~stride.nn.dataset.RAISED_SHARE`) unless ``cfg.keep_raised``."""
    cache = Cache.load(cache_dir)
    train_clips = cache.clips("train", cfg.subset, cfg.holdout)
    raised = [] if cfg.keep_raised else [c["name"] for c in train_clips if cache.raised_share(c) > RAISED_SHARE]
    if raised:
        if dist.rank == 0:
            print(f"stride train: left out of training, standing on something (the lowest foot more than "
                  f"{RAISED_CM:g} cm up on more than {100 * RAISED_SHARE:g} % of the frames; --keep-raised trains "
                  f"on them): {', '.join(raised)}", file=sys.stderr)
        train_clips = [c for c in train_clips if c["name"] not in raised]
    val_clips = cache.clips("val", cfg.subset, cfg.holdout)
    train_starts = cache.window_starts(train_clips, cfg.window)
    if len(train_starts) == 0:
        left_out = f"; {len(raised)} left out as standing on something (--keep-raised trains on them)" if raised else ""
        raise ValueError(f"{cache_dir}: no training windows of {cfg.window} frames in subset {cfg.subset} "
                         f"({len(train_clips)} training clips{left_out})")
    val_starts = cache.window_starts(val_clips, cfg.window)
    if len(val_starts) == 0:
        if dist.rank == 0:
            print(f"stride train: warning: no validation windows in {cache_dir}; validating on training windows",
                  file=sys.stderr)
        val_starts = train_starts
    val_starts = np.sort(np.random.default_rng([cfg.seed, 0xA1]).choice(
        val_starts, size=min(cfg.val_windows, len(val_starts)), replace=False))
    return Data(cache, train_clips, train_starts, val_starts, cache.contacts if cfg.contacts else None,
                source_weights(cache, train_clips, cfg.window, cfg.source_balance))


def source_weights(cache: Cache, clips: list[dict], window: int, balance: float) -> np.ndarray | None:
    """Per training window (in :meth:`Cache.window_starts` order), the probability of drawing it when
    each source's share is proportional to its window count to the power ``balance``;
    ``None`` for ``balance == 1`` (every window alike: a plain permutation)."""
    if balance == 1.0:
        return None
    counts = [max(c["frames"] - window, 0) for c in clips]
    per_source: dict[str, int] = {}
    for c, n in zip(clips, counts):
        per_source[c.get("source", "")] = per_source.get(c.get("source", ""), 0) + n
    w = np.concatenate([np.full(n, float(per_source[c.get("source", "")]) ** (balance - 1.0))
                        for c, n in zip(clips, counts) if n > 0])
    return w / w.sum()


def network_config(cfg: TrainConfig, data: Data, cache_dir, world: int) -> dict:
    """The checkpoints' ``config``: the architecture's arguments, what it predicts and, under
    ``"train"``, how it was trained (read by ``scripts/model_cards.py`` and ``scripts/ship_model.py``)."""
    arch_config = {"n_features": N_FEATURES, "out": 3 + (N_CONTACTS if cfg.contacts else 0), "kernel": cfg.kernel,
                   "contacts": bool(cfg.contacts)}
    if cfg.drop_joints:
        arch_config["drop_joints"] = list(DROP_JOINTS[cfg.drop_joints])
    if cfg.arch == "unet":
        arch_config.update(width=cfg.width, depth=3)
    return {**arch_config, "window": cfg.window, "target": cfg.target, "vertical": cfg.vertical,
            "subset": cfg.subset, "fps": data.cache.fps,
            "train": {"batch_size": cfg.batch_size, "lr": cfg.lr, "weight_decay": cfg.weight_decay,
                      "windows_per_epoch": cfg.windows_per_epoch, "val_windows": len(data.val_starts),
                      "augment": cfg.augment, "seed": cfg.seed,
                      "restart_optimizer_every": cfg.restart_optimizer_every,
                      "world_size": world, "cache": str(Path(cache_dir).resolve()),
                      "train_clips": len(data.train_clips), "train_windows": int(len(data.train_starts)),
                      "holdout": list(cfg.holdout), "source_balance": cfg.source_balance,
                      "keep_raised": cfg.keep_raised,
                      "sources": {s: sum(c.get("source", "") == s for c in data.train_clips)
                                  for s in sorted({c.get("source", "") for c in data.train_clips})},
                      "features_signature": data.cache.manifest.get("features_signature"),
                      "contact_weight": cfg.contact_weight if cfg.contacts else None,
                      "init": str(cfg.init) if cfg.init else None}}


def make_optimizer(network: Network, cfg: TrainConfig) -> torch.optim.Optimizer:
    return torch.optim.Adam(network.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


def restore(run: Run) -> None:
    """Resume from ``last.pt``, or start from ``init``'s weights, or from the training windows'
    normalisation statistics (a fresh run)."""
    cfg = run.cfg
    if cfg.resume and run.last_path.exists():
        resume(run)
    elif cfg.init:
        load_matching(run.network, cfg.init)
        if run.is_main:
            print(f"stride train: starting from the weights of {cfg.init}", file=sys.stderr)
    else:
        stats = normalisation_stats(run.data.arrays, cfg.target, run.data.train_starts, cfg.window, cfg.vertical,
                                    seed=cfg.seed)
        run.network.set_normalisation(*stats)
    run.best_val = min((h["val_loss"] for h in run.history), default=math.inf)


def resume(run: Run) -> None:
    """Weights, optimizer, history, progress and RNG of ``last.pt``; refuses a run with other settings."""
    cfg, path = run.cfg, run.last_path
    ckpt = torch.load(path, map_location=run.dev, weights_only=True)
    keys = ("window", "target", "vertical", "subset", "contacts", "drop_joints", *ARCH_ARGS[cfg.arch])
    old = {k: ckpt["config"].get(k) for k in keys}
    new = {k: run.network.config.get(k) for k in keys}
    if ckpt["arch"] != cfg.arch or old != new:
        raise ValueError(f"{path} is a run with other settings ({ckpt['arch']}, {old}) than asked "
                         f"({cfg.arch}, {new}); use another --out folder or resume=False")
    run.network.load_state_dict(ckpt["state_dict"])
    if "optimizer" in ckpt:
        run.optimizer.load_state_dict(ckpt["optimizer"])
    run.history = list(ckpt.get("history", []))
    run.epoch, run.step = int(ckpt["epoch"]), int(ckpt.get("step", 0))
    run.partial = dict(ckpt.get("partial", run.partial))
    if "rng" in ckpt and "torch" in ckpt["rng"]:
        torch.set_rng_state(ckpt["rng"]["torch"].cpu())
    if run.is_main:
        print(f"stride train: resuming {path} at epoch {run.epoch + 1}"
              + (f", batch {run.step + 1}" if run.step else ""), file=sys.stderr)


def save_last(run: Run, epochs_done: int, step: int, partial: dict) -> None:
    """``last.pt`` (rank 0): resumable after ``epochs_done`` epochs and ``step`` batches of the next."""
    if run.is_main:
        save_checkpoint(run.last_path, run.network, epochs_done, run.history, optimizer=run.optimizer,
                        rng=_rng_state(run), step=step, partial=partial)


def _rng_state(run: Run) -> dict:
    return {"torch": torch.get_rng_state(), "seed": run.cfg.seed}


# ----------------------------------------------------------------------------------------
# Batches, steps, validation.

def _prepare_batch(run: Run, epoch: int, shard: np.ndarray, step: int) -> list[torch.Tensor]:
    """Batch ``step`` of this rank's ``shard``, augmented from its own seed ``(seed, epoch, step, rank)``."""
    cfg = run.cfg
    rng = np.random.default_rng([cfg.seed, epoch, step, run.dist.rank])
    arrs = make_batch(run.data.arrays, cfg.target, shard[step * cfg.batch_size:(step + 1) * cfg.batch_size],
                      cfg.window, cfg.vertical, cfg.augment, rng, contacts=run.data.labels,
                      bounds=run.data.cache.clip_bounds if cfg.time_warp else None)
    arrs = [torch.from_numpy(a) for a in arrs]
    return [a.pin_memory() for a in arrs] if run.dev.type == "cuda" else arrs


def batches(run: Run, epoch: int, shard: np.ndarray, first: int):
    """Yields ``(step, x, y, contacts or None)`` tensors from batch ``first`` on, prepared
    ``workers`` batches ahead in threads."""
    n_steps = math.ceil(len(shard) / run.cfg.batch_size)
    workers = max(1, run.cfg.workers)
    with ThreadPoolExecutor(workers) as pool:
        queue = deque()
        nxt = first
        while nxt < n_steps and len(queue) < 2 * workers:
            queue.append((nxt, pool.submit(_prepare_batch, run, epoch, shard, nxt)))
            nxt += 1
        while queue:
            step, fut = queue.popleft()
            if nxt < n_steps:
                queue.append((nxt, pool.submit(_prepare_batch, run, epoch, shard, nxt)))
                nxt += 1
            arrs = [a.to(run.dev, non_blocking=True) for a in fut.result()]
            yield step, arrs[0], arrs[1], (arrs[2] if len(arrs) > 2 else None)


def epoch_windows(run: Run, epoch: int) -> np.ndarray:
    """The seeded permutation of epoch ``epoch``'s training windows (all processes: equal shards)."""
    cfg, world = run.cfg, run.dist.world
    rng = np.random.default_rng([cfg.seed, epoch])
    starts, weights = run.data.train_starts, run.data.weights
    if weights is None:
        perm = rng.permutation(starts)
    else:  # drawn with replacement, each source at its share
        perm = starts[rng.choice(len(starts), size=cfg.windows_per_epoch or len(starts), p=weights)]
    if cfg.windows_per_epoch:
        perm = perm[:cfg.windows_per_epoch]
    perm = perm[:len(perm) // world * world]  # equal shards: DDP steps in lockstep
    if len(perm) == 0:
        raise ValueError(f"fewer training windows ({len(run.data.train_starts)}) than processes ({world})")
    return perm


def anneal_lr(run: Run, epoch: int, progress: float) -> None:
    """The cosine from ``lr`` to ``lr`` × ANNEAL_TO: over the last ``anneal_s`` seconds of the time
    limit, from the clock, or over the last ``anneal_epochs`` epochs, from ``epoch`` and the share
    ``progress`` of it done; nothing without either."""
    cfg = run.cfg
    if cfg.anneal_epochs:
        frac = (epoch + progress - (cfg.epochs - cfg.anneal_epochs)) / cfg.anneal_epochs
    elif cfg.anneal_s and cfg.time_limit_s:
        frac = 1.0 - max(0.0, cfg.time_limit_s - (run.clock() - run.t_start)) / cfg.anneal_s
    else:
        return
    frac = min(1.0, max(0.0, frac))  # 0 before the anneal, 1 at the end
    for group in run.optimizer.param_groups:
        group["lr"] = cfg.lr * (ANNEAL_TO + (1 - ANNEAL_TO) * 0.5 * (1 + math.cos(math.pi * frac)))


def losses(network: Network, out: torch.Tensor, y: torch.Tensor, c: torch.Tensor | None):
    """(displacement MSE on normalised targets, contact BCE or None)."""
    mse = F.mse_loss(out[..., :3], network.normalise_y(y))
    if c is None:
        return mse, None
    return mse, F.binary_cross_entropy_with_logits(out[..., 3:], c)


def train_steps(run: Run, epoch: int, shard: np.ndarray, t_epoch: float) -> tuple[float, int, bool, bool]:
    """The batches of ``shard`` from ``run.step`` on; saves ``last.pt`` every ``checkpoint_every_s``
    and when the time limit ends the run mid-epoch.
    Returns ``(loss sum, steps done, epoch finished, time limit reached)``."""
    cfg, clock = run.cfg, run.clock
    n_steps = math.ceil(len(shard) / cfg.batch_size)
    loss_sum = torch.tensor(run.partial["loss_sum"], dtype=torch.float64, device=run.dev)
    steps_done = int(run.partial["steps"])
    bar = tqdm(total=n_steps, initial=run.step, desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch",
               disable=not (cfg.progress and run.is_main), dynamic_ncols=True, leave=False)
    step, stop = run.step - 1, False
    for step, x, y, c in batches(run, epoch, shard, run.step):
        anneal_lr(run, epoch, step / n_steps)
        mse, bce = losses(run.network, run.model(run.network.normalise_x(x)), y, c)
        loss = mse if bce is None else mse + cfg.contact_weight * bce
        run.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        run.optimizer.step()
        loss_sum += loss.detach().double()
        steps_done += 1
        bar.update(1)
        if step % 10 == 0 or step == n_steps - 1:
            bar.set_postfix(loss=f"{loss_sum.item() / steps_done:.4f}",
                            val=f"{run.history[-1]['val_loss']:.4f}" if run.history else "-")
        if cfg.time_limit_s is not None and run.dist.any(clock() - run.t_start > cfg.time_limit_s, run.dev):
            stop = True
            if step + 1 < n_steps:
                save_last(run, epoch, step + 1, _partial(loss_sum, steps_done, clock() - t_epoch))
            break
        if run.is_main and clock() - run.last_save > cfg.checkpoint_every_s and step + 1 < n_steps:
            save_last(run, epoch, step + 1, _partial(loss_sum, steps_done, clock() - t_epoch))
            run.last_save = clock()
    bar.close()
    return float(loss_sum), steps_done, step + 1 >= n_steps, stop


def evaluate(run: Run) -> dict:
    """Validation losses over this rank's share of the fixed windows: ``val_loss`` (the
    displacement MSE on normalised targets) and, with contacts, ``val_contact_bce`` and
    ``val_contact_acc`` (fraction of frames/feet whose p > 0.5 matches the label)."""
    cfg, dev, network, labels = run.cfg, run.dev, run.network, run.data.labels
    run.model.eval()
    net = run.model.module if run.dist.enabled else run.model
    sums = [0.0, 0.0, 0.0, 0.0]  # squared error, its count, contact BCE sum, correct
    mine = run.data.val_starts[run.dist.rank::run.dist.world]
    chunk = max(cfg.batch_size, 1024)
    with torch.no_grad():
        for i in range(0, len(mine), chunk):
            x, y, *c = make_batch(run.data.arrays, cfg.target, mine[i:i + chunk], cfg.window, cfg.vertical,
                                  contacts=labels)
            x, y = torch.from_numpy(x).to(dev), torch.from_numpy(y).to(dev)
            out = net(network.normalise_x(x))
            err = out[..., :3] - network.normalise_y(y)
            sums[0] += float((err * err).sum())
            sums[1] += err.numel()
            if c:
                c = torch.from_numpy(c[0]).to(dev)
                logit = out[..., 3:]
                sums[2] += float(F.binary_cross_entropy_with_logits(logit, c, reduction="sum"))
                sums[3] += float(((logit > 0) == (c > 0.5)).sum())
    run.model.train()
    se, count, bce, correct = run.dist.sum(sums, dev)
    n = max(count, 1.0)
    out = {"val_loss": se / n}
    if labels is not None:
        out.update(val_contact_bce=bce / (n / 3 * 2), val_contact_acc=correct / (n / 3 * 2))
    return out


# ----------------------------------------------------------------------------------------
# Epochs and the run.

def run_epoch(run: Run, epoch: int) -> bool:
    """Epoch ``epoch`` (from ``run.step`` if ``last.pt`` was saved inside it), then validation and
    the files; returns whether the time limit ends the run."""
    cfg = run.cfg
    every = cfg.restart_optimizer_every
    restart = bool(every and epoch > 0 and epoch % every == 0)
    if restart and run.step == 0:
        run.optimizer = make_optimizer(run.network, cfg)
    perm = epoch_windows(run, epoch)
    t_epoch = run.clock() - run.partial["seconds"]
    loss_sum, steps, finished, stop = train_steps(run, epoch, perm[run.dist.rank::run.dist.world], t_epoch)
    if not finished:  # stopped mid-epoch (last.pt saved there)
        return True
    loss_sum, steps = run.dist.sum([loss_sum, float(steps)], run.dev)
    val = evaluate(run)
    run.history.append({"epoch": epoch + 1, "train_loss": loss_sum / max(steps, 1.0), **val,
                        "lr": run.optimizer.param_groups[0]["lr"], "seconds": run.clock() - t_epoch,
                        "windows": int(len(perm)), "optimizer_restart": restart})
    run.step, run.partial = 0, _partial()
    if run.is_main:
        end_epoch_files(run, epoch)
    return stop


def end_epoch_files(run: Run, epoch: int) -> None:
    """Rank 0 after epoch ``epoch``: ``last.pt``, ``best.pt`` if validation improved, history, a line."""
    h = run.history[-1]
    save_last(run, epoch + 1, 0, run.partial)
    run.last_save = run.clock()
    if h["val_loss"] < run.best_val:
        run.best_val = h["val_loss"]
        save_checkpoint(run.best_path, run.network, epoch + 1, run.history, rng=_rng_state(run))
    write_history(run.out_dir, run.history)
    if run.cfg.progress:
        extra = f"  contact acc {h['val_contact_acc']:.4f}" if "val_contact_acc" in h else ""
        print(f"epoch {epoch + 1}/{run.cfg.epochs}: train {h['train_loss']:.5f}  val {h['val_loss']:.5f}{extra}  "
              f"({h['seconds']:.0f} s)", file=sys.stderr)


def build_network(cfg: TrainConfig, config: dict, dev: torch.device) -> Network:
    """The network with its seeded initial weights (``seed`` also seeds NumPy's global generator)."""
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    return Network(cfg.arch, config).to(dev)


def train(cache_dir, out_dir, config: TrainConfig | None = None, *, clock: Callable[[], float] = time.time,
          **overrides) -> Path:
    """Train a network on a prepared cache; returns the path of the best checkpoint.

    Args:
        cache_dir: folder made by ``stride prepare``.
        out_dir: run folder (``last.pt``, ``best.pt``, ``history.json``, ``loss.png``).
        config: the settings (:class:`~stride.nn.config.TrainConfig`, default ``TrainConfig()``:
            the defaults of ``stride train`` too).
        clock: seconds, for ``time_limit_s``, ``anneal_s`` and ``checkpoint_every_s`` (default
            the wall clock; tests inject one).
        **overrides: :class:`~stride.nn.config.TrainConfig` fields replacing ``config``'s
            (``train(cache, out, epochs=2, width=8)``); ``augment={...}`` sets the augmentation
            fields it names (``mirror``, ``yaw_deg``, ``proportions``, ``rotation_noise_deg``, ``rig``).
    Returns:
        ``out_dir/best.pt`` (``out_dir/last.pt`` if no epoch has finished yet).
    Raises:
        ValueError: bad settings, a stale cache, no training windows, or a ``last.pt`` from other settings.
        TypeError: an override that is not a :class:`~stride.nn.config.TrainConfig` field.
    """
    t_start = clock()
    cfg = (config or TrainConfig()).replace(**overrides)
    dev, dist = setup_process(cfg)
    out_dir = Path(out_dir)
    if dist.rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    data = load_data(cache_dir, cfg, dist)
    network = build_network(cfg, network_config(cfg, data, cache_dir, dist.world), dev)
    run = Run(cfg, out_dir, dev, dist, data, network, make_optimizer(network, cfg), clock, t_start)
    restore(run)
    run.model = network.net
    if dist.enabled:
        run.model = torch.nn.parallel.DistributedDataParallel(
            network.net, device_ids=[dev.index] if dev.type == "cuda" else None)
    run.last_save = clock()
    for epoch in range(run.epoch, cfg.epochs):
        if run_epoch(run, epoch):
            break
    if dist.enabled:
        torch.distributed.barrier()
    dist.close()
    return run.best_path if run.best_path.exists() else run.last_path


def run_from_args(args: argparse.Namespace) -> int:
    """``stride train`` / ``python -m stride.nn.train``: train with the parsed options."""
    init = None
    if args.init:
        ckpt = load_checkpoint(args.init)
        init = init_options(ckpt["arch"], ckpt["config"])
    path = train(args.cache, args.out, config_from_args(args, init))
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"best checkpoint: {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m stride.nn.train ...`` (the entry point for ``torchrun -m stride.nn.train``)."""
    p = argparse.ArgumentParser(prog="python -m stride.nn.train", description=DESCRIPTION)
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run_from_args(args)
    except (FileNotFoundError, ValueError) as e:
        print(f"stride train: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
