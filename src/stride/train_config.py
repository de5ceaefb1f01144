"""The options of ``stride train``: defaults, the command line, and nothing that needs PyTorch.

``stride train --help`` and ``stride --help`` work on the core install; running the training
itself needs the ``train`` extra (:mod:`stride.train`).
"""
from __future__ import annotations

import argparse

from . import skeleton as sk
from .dataset import SUBSETS
from .extras import require
from .features import TARGETS, VERTICALS, WINDOW

ARCHS = ("unet", "cnn")
DEFAULT_AUGMENT = {"mirror": True, "yaw_deg": 5.0, "proportions": 0.15, "rotation_noise_deg": 0.0, "rig": 0.0}
DROP_JOINTS = {
    "arms": (sk.LEFT_SHOULDER, sk.LEFT_ELBOW, sk.LEFT_WRIST, sk.RIGHT_SHOULDER, sk.RIGHT_ELBOW, sk.RIGHT_WRIST),
    "upper-body": (*sk.SPINE_POINTS, sk.LEFT_SHOULDER, sk.LEFT_ELBOW, sk.LEFT_WRIST, sk.RIGHT_SHOULDER,
                   sk.RIGHT_ELBOW, sk.RIGHT_WRIST),
}
"""Input subsets that hide the joints rigs disagree on most; ``upper-body`` keeps legs and head."""
CONTACT_WEIGHT = 0.2  # contact BCE against the normalised displacement MSE (contacts=True)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cache", required=True, help="cache folder made by `stride prepare`")
    p.add_argument("--out", required=True, help="run folder (checkpoints, history, loss plot); resumes if it holds last.pt")
    p.add_argument("--arch", choices=ARCHS, default="unet")
    p.add_argument("--width", type=int, default=16, help="u-net channels at the first scale (default 16: as accurate as 32 per training window, 3.9x fewer FLOPs; docs/results.md)")
    p.add_argument("--kernel", type=int, default=5, choices=(3, 5), help="temporal kernel size (default 5)")
    p.add_argument("--window", type=int, default=WINDOW, help="frames per window (default 64)")
    p.add_argument("--subset", choices=SUBSETS, default="ALL")
    p.add_argument("--target", choices=TARGETS, default="cm")
    p.add_argument("--vertical", choices=VERTICALS, default="absolute")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-5)
    p.add_argument("--epochs", type=int, default=100, help="total epochs (default 100)")
    p.add_argument("--windows-per-epoch", type=int, default=None, help="default: every training window")
    p.add_argument("--val-windows", type=int, default=20_000)
    p.add_argument("--mirror", action=argparse.BooleanOptionalAction, default=DEFAULT_AUGMENT["mirror"],
                   help="mirror half the windows left/right (default on)")
    p.add_argument("--yaw-deg", type=float, default=0.0, help="uniform heading noise ± this many degrees")
    p.add_argument("--proportions", type=float, default=0.0, help="random torso/arm/leg scale ± this fraction (e.g. 0.15)")
    p.add_argument("--rotation-noise-deg", type=float, default=0.0, help="per-bone rotation noise, std in degrees")
    p.add_argument("--rig", type=float, default=0.0, help="synthetic rigs: hip width, shoulder girdle and neck scaled "
                   "within RIG_RANGES (1 = the full ranges, 0 = off)")
    p.add_argument("--contacts", action="store_true", help="also learn per-foot contact probabilities (for the fusion)")
    p.add_argument("--contact-weight", type=float, default=CONTACT_WEIGHT, help="contact loss weight (default 0.2)")
    p.add_argument("--init", default=None, metavar="CHECKPOINT", help="start from this checkpoint's weights (fine-tune)")
    p.add_argument("--drop-joints", choices=sorted(DROP_JOINTS), default=None,
                   help="input subset: hide the arms, or the arms and spine (legs and head only)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restart-optimizer-every", type=int, default=None, metavar="K", help="fresh Adam state every K epochs")
    p.add_argument("--time-limit", type=float, default=None, metavar="MINUTES", help="stop cleanly after this long")
    p.add_argument("--anneal", type=float, default=None, metavar="MINUTES",
                   help="with --time-limit: cosine-anneal the learning rate to 5 %% over the last MINUTES")
    p.add_argument("--device", default="auto", help="auto (CUDA when available), cpu, cuda, cuda:N")
    p.add_argument("--workers", type=int, default=2, help="threads preparing batches ahead (default 2; more on a GPU)")
    p.add_argument("--no-resume", dest="resume", action="store_false", help="ignore an existing last.pt")
    p.add_argument("--no-progress", dest="progress", action="store_false")


def register_cli(sub) -> None:
    p = sub.add_parser("train", help="train a u-net or CNN on a prepared cache (resumes; DDP under torchrun)")
    add_arguments(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    require("torch", "stride train")
    from .train import run_from_args

    return run_from_args(args)
