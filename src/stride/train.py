"""Training (paper sections 3.1, 3.3 and 4): windows drawn on the fly from a prepared cache.

``stride train --cache CACHE --out DIR`` (or :func:`train`) fits a :class:`~stride.model.Network`:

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
  :func:`augment_pose`;
* **files** in ``out_dir`` (rank 0 only): ``last.pt`` (resumable: model, optimizer, epoch,
  history, RNG state) after every epoch and every ~5 minutes inside an epoch, ``best.pt``
  (lowest validation loss), ``history.json`` and ``loss.png`` (log-scale losses per epoch,
  like the paper's Figure 4).  A run restarted on the same ``out_dir`` resumes from
  ``last.pt``, mid-epoch if it was saved there;
* **DDP**: under ``torchrun`` (``WORLD_SIZE`` > 1) each process trains on its shard of every
  epoch's windows in a ``DistributedDataParallel`` (gloo on CPU, NCCL on CUDA)::

      torchrun --standalone --nproc_per_node=2 -m stride.train --cache CACHE --out DIR

Randomness is seeded: the initial weights from ``seed``, the permutation of epoch ``e`` from
``(seed, e)`` and the augmentation of batch ``b`` from ``(seed, e, b, rank)``, so a resumed run
draws exactly the windows and augmentations the uninterrupted run would have drawn.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from . import skeleton as sk
from .dataset import SUBSETS, Cache
from .skeleton import BONES_OF_JOINTS, JOINTS_OF_BONES, PARENTS
from .features import N_FEATURES, TARGETS, VERTICALS, WINDOW, window_batch
from .model import ARCH_ARGS, N_CONTACTS, Network, load_matching, save_checkpoint
from .train_config import ARCHS, CONTACT_WEIGHT, DEFAULT_AUGMENT, DROP_JOINTS, add_arguments

RIG_RANGES = {"hips": (0.75, 1.5), "shoulders": (0.8, 1.9), "head": (0.8, 2.2)}
"""Synthetic-rig factors (``rig`` = 1): log-uniform per window.  What the rigs we know differ in,
relative to Bandai's (bone / leg length, canonical skeleton): shoulder girdle (upper chest →
shoulder) 0.179 vs CMU-type 0.247 (1.38×) and Perception Neuron 0.228 (1.28×); neck → head 0.124
vs 0.132 / 0.156 (1.26×); hip width 0.162 vs 0.14 (0.86×) / 0.22 (1.36×).  The ranges are wider
than that, for rigs not seen yet.  Spine, arms and legs vary with ``proportions``."""
ANNEAL_TO = 0.05  # the learning rate at the end of an annealed run, as a fraction of lr
STATS_WINDOWS = 50_000
CHECKPOINT_EVERY_S = 300.0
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
    cos, sin = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    K = np.zeros((*shape, 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K -= K.swapaxes(-1, -2)
    R = cos * np.eye(3) + sin * K + (1.0 - cos) * k[..., :, None] * k[..., None, :]
    return R.astype(np.float32)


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
               contacts: np.ndarray | None = None):
    """Inputs ``(B, T, 57)`` and targets ``(B, T, 3)`` of windows, augmented when ``augment`` is given.

    With ``contacts`` (``(frames, 2)`` bool, :attr:`stride.dataset.Cache.contacts`) a third
    array ``(B, T, 2)`` float32 holds the windows' (left, right) foot contact labels, swapped
    where a window is mirrored.
    """
    yaw = mirror = None
    B = len(starts)
    if augment:
        if augment.get("mirror"):
            mirror = rng.random(B) < 0.5
        if augment.get("yaw_deg"):
            yaw = np.deg2rad(augment["yaw_deg"]) * rng.uniform(-1.0, 1.0, B)
    x, y = window_batch(arrays["pose"], arrays["heading"], arrays[track], starts, window, vertical,
                        yaw=yaw, mirror=mirror)
    if augment:
        x = augment_pose(x, rng, augment.get("proportions", 0.0), augment.get("rotation_noise_deg", 0.0),
                         augment.get("rig", 0.0))
    if contacts is None:
        return x, y
    c = contacts[starts[:, None] + np.arange(window)[None, :]].astype(np.float32)  # (B, T, 2)
    if mirror is not None:
        c = np.where(mirror[:, None, None], c[..., ::-1], c)
    return x, y, np.ascontiguousarray(c)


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
    tmp = out_dir / "history.json.tmp"
    tmp.write_text(json.dumps(history, indent=1))
    os.replace(tmp, out_dir / "history.json")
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
# Training.

def train(cache_dir, out_dir, arch: str = "unet", width: int = 16, kernel: int = 5, window: int = WINDOW,
          subset: str = "ALL", target: str = "cm", vertical: str = "absolute", batch_size: int = 256,
          lr: float = 1e-3, weight_decay: float = 1e-5, epochs: int = 100, windows_per_epoch: int | None = None,
          val_windows: int = 20_000, augment: dict | None = None, seed: int = 0, resume: bool = True,
          restart_optimizer_every: int | None = None, device: str = "auto", time_limit_s: float | None = None,
          progress: bool = True, checkpoint_every_s: float = CHECKPOINT_EVERY_S, workers: int = 2,
          contacts: bool = False, contact_weight: float = CONTACT_WEIGHT, init: str | os.PathLike | None = None,
          drop_joints: str | None = None, anneal_s: float | None = None, clock=time.time) -> Path:
    """Train a network on a prepared cache; returns the path of the best checkpoint.

    Args:
        cache_dir: folder made by ``stride prepare``.
        out_dir: run folder (``last.pt``, ``best.pt``, ``history.json``, ``loss.png``).
        arch: ``"unet"`` or ``"cnn"``.
        width: u-net channels at the first scale; kernel: temporal kernel (5 or 3).
        window: T, frames per window (a multiple of 8 for the u-net).
        subset: ``"ALL"`` clips or the run/walk/idle subset ``"RWI"``.
        target: ``"cm"`` (centre of mass) or ``"root"`` (pelvis point).
        vertical: ``"absolute"`` height or per-frame vertical ``"displacement"``.
        batch_size, lr, weight_decay: Adam settings (per process under DDP).
        epochs: total epochs (a resumed run continues up to this number).
        windows_per_epoch: windows per epoch (``None``: all training windows, stride 1).
        val_windows: size of the fixed, seeded validation subset (no augmentation).
        augment: ``{"mirror": bool, "yaw_deg": float, "proportions": float,
            "rotation_noise_deg": float}``; missing keys take :data:`DEFAULT_AUGMENT`.
        seed: seeds weights, window order and augmentation.
        resume: continue from ``out_dir/last.pt`` when present.
        restart_optimizer_every: K: fresh Adam state at the start of every K-th epoch.
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...
        time_limit_s: stop cleanly (saving ``last.pt``) once this much wall time has passed.
        progress: show a tqdm bar (rank 0).
        checkpoint_every_s: save ``last.pt`` this often inside an epoch.
        workers: threads preparing batches ahead of the training step.
        contacts: also learn per-foot contact probabilities (two more outputs, binary
            cross-entropy on the reference contacts of :attr:`stride.dataset.Cache.contacts`,
            weighted by ``contact_weight`` against the displacement MSE); the fusion uses them.
        init: start from this checkpoint's weights and normalisation (a fine-tune; its
            architecture must match, a head with other outputs keeps its matching rows).
        anneal_s: with ``time_limit_s``, lower the learning rate over the last ``anneal_s``
            seconds of the run on a cosine from ``lr`` to ``lr`` × :data:`ANNEAL_TO` (a constant
            rate leaves the validation loss bouncing; the annealed end settles it).  Set per step
            from the wall time, so a resumed run continues the schedule of its own time limit.
        drop_joints: an input subset, :data:`DROP_JOINTS` key (``"arms"``, ``"upper-body"``):
            those joints' features are zeroed, in training and in every later use of the model.
        clock: seconds, for ``time_limit_s`` and ``anneal_s`` (default the wall clock; tests inject one).
    Returns:
        ``out_dir/best.pt`` (``out_dir/last.pt`` if no epoch has finished yet).
    Raises:
        ValueError: bad settings, no training windows, or a ``last.pt`` from different settings.
    """
    t_start = clock()
    if arch not in ARCHS:
        raise ValueError(f"arch must be one of {ARCHS}, got {arch!r}")
    if target not in TARGETS or vertical not in VERTICALS or subset not in SUBSETS:
        raise ValueError(f"target must be one of {TARGETS}, vertical one of {VERTICALS}, subset one of "
                         f"{SUBSETS}; got {target!r}, {vertical!r}, {subset!r}")
    if arch == "unet" and window % 8:
        raise ValueError(f"the u-net needs a window that is a multiple of 8, got {window}")
    augment = {**DEFAULT_AUGMENT, **(augment or {})}
    unknown = set(augment) - set(DEFAULT_AUGMENT)
    if unknown:
        raise ValueError(f"unknown augmentation(s) {sorted(unknown)}; valid: {sorted(DEFAULT_AUGMENT)}")

    dev = _pick_device(device)
    dist = _Dist(dev)
    if dist.enabled and dev.type == "cuda":
        dev = torch.device("cuda", dist.local_rank)
        torch.cuda.set_device(dev)
    torch.set_num_threads(int(os.environ.get("STRIDE_THREADS", 0)) or max(1, (os.cpu_count() or 1) // dist.world))
    if dev.type == "cuda":
        torch.backends.cudnn.benchmark = True
    is_main = dist.rank == 0
    out_dir = Path(out_dir)
    if is_main:
        out_dir.mkdir(parents=True, exist_ok=True)

    cache = Cache.load(cache_dir)
    arrays = cache.arrays
    train_clips, val_clips = cache.clips("train", subset), cache.clips("val", subset)
    train_starts = cache.window_starts(train_clips, window)
    if len(train_starts) == 0:
        raise ValueError(f"{cache_dir}: no training windows of {window} frames in subset {subset} "
                         f"({len(train_clips)} training clips)")
    val_starts = cache.window_starts(val_clips, window)
    if len(val_starts) == 0:
        if is_main:
            print(f"stride train: warning: no validation windows in {cache_dir}; validating on training windows",
                  file=sys.stderr)
        val_starts = train_starts
    val_starts = np.sort(np.random.default_rng([seed, 0xA1]).choice(
        val_starts, size=min(val_windows, len(val_starts)), replace=False))

    if drop_joints is not None and drop_joints not in DROP_JOINTS:
        raise ValueError(f"drop_joints must be one of {sorted(DROP_JOINTS)}, got {drop_joints!r}")
    arch_config = {"n_features": N_FEATURES, "out": 3 + (N_CONTACTS if contacts else 0), "kernel": kernel,
                   "contacts": bool(contacts)}
    if drop_joints:
        arch_config["drop_joints"] = list(DROP_JOINTS[drop_joints])
    if arch == "unet":
        arch_config.update(width=width, depth=3)
    config = {**arch_config, "window": window, "target": target, "vertical": vertical, "subset": subset,
              "fps": cache.fps,
              "train": {"batch_size": batch_size, "lr": lr, "weight_decay": weight_decay,
                        "windows_per_epoch": windows_per_epoch, "val_windows": len(val_starts),
                        "augment": augment, "seed": seed, "restart_optimizer_every": restart_optimizer_every,
                        "world_size": dist.world, "cache": str(Path(cache_dir).resolve()),
                        "train_clips": len(train_clips), "train_windows": int(len(train_starts)),
                        "features_signature": cache.manifest.get("features_signature"),
                        "contact_weight": contact_weight if contacts else None,
                        "init": str(init) if init else None}}
    labels = cache.contacts if contacts else None

    torch.manual_seed(seed)
    np.random.seed(seed)
    network = Network(arch, config).to(dev)
    make_optimizer = lambda: torch.optim.Adam(network.net.parameters(), lr=lr, weight_decay=weight_decay)  # noqa: E731
    optimizer = make_optimizer()

    # Resume or start afresh.
    last_path, best_path = out_dir / "last.pt", out_dir / "best.pt"
    history: list[dict] = []
    start_epoch, start_step = 0, 0
    partial = {"loss_sum": 0.0, "steps": 0, "seconds": 0.0}
    if resume and last_path.exists():
        ckpt = torch.load(last_path, map_location=dev, weights_only=True)
        keys = ("window", "target", "vertical", "subset", "contacts", "drop_joints", *ARCH_ARGS[arch])
        old = {k: ckpt["config"].get(k) for k in keys}
        new = {k: config.get(k) for k in keys}
        if ckpt["arch"] != arch or old != new:
            raise ValueError(f"{last_path} is a run with other settings ({ckpt['arch']}, {old}) than asked "
                             f"({arch}, {new}); use another --out folder or resume=False")
        network.load_state_dict(ckpt["state_dict"])
        if "optimizer" in ckpt:
            optimizer.load_state_dict(ckpt["optimizer"])
        history = list(ckpt.get("history", []))
        start_epoch, start_step = int(ckpt["epoch"]), int(ckpt.get("step", 0))
        partial = dict(ckpt.get("partial", partial))
        if "rng" in ckpt and "torch" in ckpt["rng"]:
            torch.set_rng_state(ckpt["rng"]["torch"].cpu())
        if is_main:
            print(f"stride train: resuming {last_path} at epoch {start_epoch + 1}"
                  + (f", batch {start_step + 1}" if start_step else ""), file=sys.stderr)
    elif init:
        load_matching(network, init)
        if is_main:
            print(f"stride train: starting from the weights of {init}", file=sys.stderr)
    else:
        stats = normalisation_stats(arrays, target, train_starts, window, vertical, seed=seed)
        network.set_normalisation(*stats)
    best_val = min((h["val_loss"] for h in history), default=math.inf)

    model = network.net
    if dist.enabled:
        model = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[dev.index] if dev.type == "cuda" else None)
    pin = dev.type == "cuda"

    def rng_state() -> dict:
        return {"torch": torch.get_rng_state(), "seed": seed}

    def save_last(epoch_done: int, step: int, part: dict) -> None:
        if is_main:
            save_checkpoint(last_path, network, epoch_done, history, optimizer=optimizer, rng=rng_state(),
                            step=step, partial=part)

    def losses(out: torch.Tensor, y: torch.Tensor, c: torch.Tensor | None):
        """(displacement MSE on normalised targets, contact BCE or None)."""
        mse = F.mse_loss(out[..., :3], network.normalise_y(y))
        if c is None:
            return mse, None
        return mse, F.binary_cross_entropy_with_logits(out[..., 3:], c)

    def evaluate() -> dict:
        """Validation losses over this rank's share of the fixed windows: ``val_loss`` (the
        displacement MSE on normalised targets) and, with contacts, ``val_contact_bce`` and
        ``val_contact_acc`` (fraction of frames/feet whose p > 0.5 matches the label)."""
        model.eval()
        net = model.module if dist.enabled else model
        sums = [0.0, 0.0, 0.0, 0.0]  # squared error, its count, contact BCE sum, correct
        mine = val_starts[dist.rank::dist.world]
        with torch.no_grad():
            for i in range(0, len(mine), max(batch_size, 1024)):
                x, y, *c = make_batch(arrays, target, mine[i:i + max(batch_size, 1024)], window, vertical,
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
        model.train()
        se, count, bce, correct = dist.sum(sums, dev)
        n = max(count, 1.0)
        out = {"val_loss": se / n}
        if labels is not None:
            out.update(val_contact_bce=bce / (n / 3 * 2), val_contact_acc=correct / (n / 3 * 2))
        return out

    def batches(epoch: int, shard: np.ndarray, first: int):
        """Yields ``(step, x, y)`` tensors, prepared ``workers`` batches ahead in threads."""
        n_steps = math.ceil(len(shard) / batch_size)

        def prepare(step: int):
            rng = np.random.default_rng([seed, epoch, step, dist.rank])
            arrs = make_batch(arrays, target, shard[step * batch_size:(step + 1) * batch_size], window,
                              vertical, augment, rng, contacts=labels)
            arrs = [torch.from_numpy(a) for a in arrs]
            return [a.pin_memory() for a in arrs] if pin else arrs

        with ThreadPoolExecutor(max(1, workers)) as pool:
            queue = deque()
            nxt = first
            while nxt < n_steps and len(queue) < 2 * max(1, workers):
                queue.append((nxt, pool.submit(prepare, nxt)))
                nxt += 1
            while queue:
                step, fut = queue.popleft()
                if nxt < n_steps:
                    queue.append((nxt, pool.submit(prepare, nxt)))
                    nxt += 1
                arrs = [a.to(dev, non_blocking=True) for a in fut.result()]
                yield step, arrs[0], arrs[1], (arrs[2] if len(arrs) > 2 else None)

    stop = False
    last_save = clock()
    for epoch in range(start_epoch, epochs):
        restart = bool(restart_optimizer_every and epoch > 0 and epoch % restart_optimizer_every == 0)
        if restart and start_step == 0:
            optimizer = make_optimizer()
        perm = np.random.default_rng([seed, epoch]).permutation(train_starts)
        if windows_per_epoch:
            perm = perm[:windows_per_epoch]
        perm = perm[:len(perm) // dist.world * dist.world]  # equal shards: DDP steps in lockstep
        if len(perm) == 0:
            raise ValueError(f"fewer training windows ({len(train_starts)}) than processes ({dist.world})")
        shard = perm[dist.rank::dist.world]
        n_steps = math.ceil(len(shard) / batch_size)
        t_epoch = clock() - partial["seconds"]
        loss_sum = torch.tensor(partial["loss_sum"], dtype=torch.float64, device=dev)
        steps_done = int(partial["steps"])
        bar = tqdm(total=n_steps, initial=start_step, desc=f"epoch {epoch + 1}/{epochs}", unit="batch",
                   disable=not (progress and is_main), dynamic_ncols=True, leave=False)
        step = start_step - 1
        for step, x, y, c in batches(epoch, shard, start_step):
            if anneal_s and time_limit_s:
                left = max(0.0, time_limit_s - (clock() - t_start))
                frac = min(1.0, max(0.0, 1.0 - left / anneal_s))  # 0 before the anneal, 1 at the end
                for group in optimizer.param_groups:
                    group["lr"] = lr * (ANNEAL_TO + (1 - ANNEAL_TO) * 0.5 * (1 + math.cos(math.pi * frac)))
            mse, bce = losses(model(network.normalise_x(x)), y, c)
            loss = mse if bce is None else mse + contact_weight * bce
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            loss_sum += loss.detach().double()
            steps_done += 1
            bar.update(1)
            if step % 10 == 0 or step == n_steps - 1:
                bar.set_postfix(loss=f"{loss_sum.item() / steps_done:.4f}",
                                val=f"{history[-1]['val_loss']:.4f}" if history else "-")
            part = lambda: {"loss_sum": float(loss_sum), "steps": steps_done, "seconds": clock() - t_epoch}  # noqa: E731
            if time_limit_s is not None and dist.any(clock() - t_start > time_limit_s, dev):
                stop = True
                if step + 1 < n_steps:
                    save_last(epoch, step + 1, part())
                break
            if is_main and clock() - last_save > checkpoint_every_s and step + 1 < n_steps:
                save_last(epoch, step + 1, part())
                last_save = clock()
        bar.close()
        if stop and step + 1 < n_steps:
            break

        train_loss = dist.sum([float(loss_sum), float(steps_done)], dev)
        train_loss = train_loss[0] / max(train_loss[1], 1.0)
        val = evaluate()
        val_loss = val["val_loss"]
        history.append({"epoch": epoch + 1, "train_loss": train_loss, **val,
                        "lr": optimizer.param_groups[0]["lr"], "seconds": clock() - t_epoch,
                        "windows": int(len(perm)), "optimizer_restart": restart})
        start_step, partial = 0, {"loss_sum": 0.0, "steps": 0, "seconds": 0.0}
        if is_main:
            save_last(epoch + 1, 0, partial)
            last_save = clock()
            if val_loss < best_val:
                best_val = val_loss
                save_checkpoint(best_path, network, epoch + 1, history, rng=rng_state())
            write_history(out_dir, history)
            if progress:
                extra = (f"  contact acc {val['val_contact_acc']:.4f}" if "val_contact_acc" in val else "")
                print(f"epoch {epoch + 1}/{epochs}: train {train_loss:.5f}  val {val_loss:.5f}{extra}  "
                      f"({history[-1]['seconds']:.0f} s)", file=sys.stderr)
        if stop:
            break
    if dist.enabled:
        torch.distributed.barrier()
    dist.close()
    return best_path if best_path.exists() else last_path


def run_from_args(args: argparse.Namespace) -> int:
    path = train(args.cache, args.out, arch=args.arch, width=args.width, kernel=args.kernel, window=args.window,
                 subset=args.subset, target=args.target, vertical=args.vertical, batch_size=args.batch_size,
                 lr=args.lr, weight_decay=args.weight_decay, epochs=args.epochs,
                 windows_per_epoch=args.windows_per_epoch, val_windows=args.val_windows,
                 augment={"mirror": args.mirror, "yaw_deg": args.yaw_deg, "proportions": args.proportions,
                          "rotation_noise_deg": args.rotation_noise_deg, "rig": args.rig},
                 seed=args.seed, resume=args.resume, restart_optimizer_every=args.restart_optimizer_every,
                 device=args.device, time_limit_s=None if args.time_limit is None else 60.0 * args.time_limit,
                 progress=args.progress, workers=args.workers, contacts=args.contacts,
                 contact_weight=args.contact_weight, init=args.init, drop_joints=args.drop_joints,
                 anneal_s=None if args.anneal is None else 60.0 * args.anneal)
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"best checkpoint: {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m stride.train ...`` (the entry point for ``torchrun -m stride.train``)."""
    p = argparse.ArgumentParser(prog="python -m stride.train", description="Train a stride network.")
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run_from_args(args)
    except (FileNotFoundError, ValueError) as e:
        print(f"stride train: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
