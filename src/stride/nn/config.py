"""The options of ``stride train``: :class:`TrainConfig` and its command-line arguments, nothing that needs PyTorch.

:class:`TrainConfig` is the single source of the training defaults: :func:`stride.nn.train.train`
takes one (or its field names as keyword arguments) and :func:`add_arguments` builds the options of
``stride train`` from its fields, so the command line and the API train the same model by default.
``stride train --help`` and ``stride --help`` work on the core install (:mod:`stride.nn.commands`);
running the training itself needs the ``train`` extra (:mod:`stride.nn.train`).
"""
from __future__ import annotations

import argparse
import dataclasses
import numbers
import os
from dataclasses import dataclass, field

from stride import skeleton as sk
from stride.checks import is_real
from stride.nn.dataset import RAISED_CM, RAISED_SHARE, SUBSETS
from stride.features import TARGETS, VERTICALS, WINDOW

ARCHS = ("unet", "cnn")
DEFAULT_AUGMENT = {"mirror": True, "yaw_deg": 5.0, "proportions": 0.15, "rotation_noise_deg": 0.0, "rig": 0.0,
                   "time_warp": 0.0}
"""The augmentation every shipped model was trained with (the defaults of :class:`TrainConfig`)."""
DROP_JOINTS = {
    "arms": (sk.LEFT_SHOULDER, sk.LEFT_ELBOW, sk.LEFT_WRIST, sk.RIGHT_SHOULDER, sk.RIGHT_ELBOW, sk.RIGHT_WRIST),
    "upper-body": (*sk.SPINE_POINTS, sk.LEFT_SHOULDER, sk.LEFT_ELBOW, sk.LEFT_WRIST, sk.RIGHT_SHOULDER,
                   sk.RIGHT_ELBOW, sk.RIGHT_WRIST),
}
"""Input subsets that hide the joints rigs disagree on most; ``upper-body`` keeps legs and head."""
INIT_FOLLOWS = ("arch", "width", "kernel", "window", "target", "vertical", "contacts", "drop_joints")
"""The options that make the network and what it predicts: on the command line, with ``--init``, each
one not given is the checkpoint's (:func:`init_options`), so a fine-tune needs no architecture flags."""
CONTACT_WEIGHT = 0.2  # contact BCE against the normalised displacement MSE (contacts=True)
CHECKPOINT_EVERY_S = 300.0

DESCRIPTION = (
    "Train a u-net or CNN on a cache made by `stride prepare`. The defaults are those of "
    "stride.nn.train.train (stride.nn.config.TrainConfig), including the augmentation every shipped "
    "model was trained with: mirroring, --yaw-deg 5 and --proportions 0.15 (earlier versions of "
    "stride train defaulted to --yaw-deg 0 --proportions 0: pass those to train as they did). "
    "A run resumes from --out/last.pt; under torchrun it trains data-parallel.")


def _option(default, help: str, **cli):
    """A :class:`TrainConfig` field: its default, a help text and how the command line spells it
    (``flag`` and its ``flag_help``, ``choices``, ``metavar``, ``type``, a ``note`` after the default,
    ``negatable``: ``--X/--no-X``, ``minutes``: seconds here, minutes on the command line;
    ``cli=False``: API only)."""
    return field(default=default, metadata={"help": help, **cli})


@dataclass(frozen=True)
class TrainConfig:
    """Every option of a training run, with its default (see :func:`stride.nn.train.train`).

    ``TrainConfig(width=32)`` validates its values (:class:`ValueError` naming the option and what
    it expects); :meth:`replace` makes a changed copy, :attr:`augment` is the augmentation as the
    batches (and the checkpoints' ``config["train"]["augment"]``) take it.
    """

    arch: str = _option("unet", "network: the u-net or the paper's CNN baseline", choices=ARCHS)
    width: int = _option(16, "u-net channels at the first scale; 16 is as accurate as 32 per training window "
                         "with 3.9x fewer FLOPs, docs/results.md")
    kernel: int = _option(5, "temporal kernel size", choices=(3, 5))
    window: int = _option(WINDOW, "frames per window (a multiple of 8 for the u-net)")
    subset: str = _option("ALL", "training clips: all, or the run/walk/idle subset", choices=SUBSETS)
    target: str = _option("cm", "trajectory of the centre of mass or of the pelvis point", choices=TARGETS)
    vertical: str = _option("absolute", "absolute height or per-frame vertical displacement", choices=VERTICALS)
    holdout: tuple[str, ...] = _option((), "leave these sources of the cache out of training and validation "
                                       "(comma-separated names, `stride prepare NAME=SOURCE`)", metavar="NAMES",
                                       type=lambda v: tuple(x for x in v.split(",") if x))
    keep_raised: bool = _option(False, f"also train on the takes that stand on something (the lowest foot more "
                                f"than {RAISED_CM:g} cm up on more than {100 * RAISED_SHARE:g} % of their frames, "
                                "stride.nn.dataset.RAISED_CM), which are otherwise left out of training; the "
                                "shipped networks until session 22 were trained with them", negatable=True)
    source_balance: float = _option(1.0, "each source's share of the training windows is proportional to its "
                                    "window count to this power: 1 = every window alike, 0.5 = square root, "
                                    "0 = every source alike")
    batch_size: int = _option(256, "windows per batch (per process under DDP)")
    lr: float = _option(1e-3, "Adam learning rate")
    weight_decay: float = _option(1e-5, "Adam weight decay")
    epochs: int = _option(100, "total epochs (a resumed run continues up to this number)")
    windows_per_epoch: int | None = _option(None, "windows per epoch (default: every training window)")
    val_windows: int = _option(20_000, "size of the fixed, seeded validation subset (not augmented)")
    # Augmentation of the training windows (DEFAULT_AUGMENT).
    mirror: bool = _option(DEFAULT_AUGMENT["mirror"], "mirror half the windows left/right", negatable=True)
    yaw_deg: float = _option(DEFAULT_AUGMENT["yaw_deg"], "uniform heading noise ± this many degrees, 0: off",
                             note="earlier versions of stride train defaulted to 0")
    proportions: float = _option(DEFAULT_AUGMENT["proportions"], "random torso/arm/leg scale ± this fraction, 0: off",
                                 note="earlier versions of stride train defaulted to 0")
    rotation_noise_deg: float = _option(DEFAULT_AUGMENT["rotation_noise_deg"],
                                        "per-bone rotation noise, std in degrees")
    rig: float = _option(DEFAULT_AUGMENT["rig"], "synthetic rigs: hip width, shoulder girdle and neck scaled "
                         "within RIG_RANGES (1 = the full ranges, 0 = off)")
    time_warp: float = _option(DEFAULT_AUGMENT["time_warp"], "speed augmentation: each window resampled at a speed "
                               "drawn log-uniformly from 1/(1+A) .. 1+A times the clip's (0 = off)", metavar="A")
    # Contact head, fine-tuning, input subsets.
    contacts: bool = _option(False, "also learn per-foot contact probabilities (for the fusion)")
    contact_weight: float = _option(CONTACT_WEIGHT, "contact loss weight against the displacement MSE")
    init: str | os.PathLike | None = _option(None, "start from this checkpoint's weights (fine-tune)",
                                             metavar="CHECKPOINT", type=str)
    drop_joints: str | None = _option(None, "input subset: hide the arms, or the arms and spine (legs and head only)",
                                      choices=tuple(sorted(DROP_JOINTS)))
    # The run.
    seed: int = _option(0, "seeds the weights, the window order and the augmentation")
    restart_optimizer_every: int | None = _option(None, "fresh Adam state every K epochs", metavar="K")
    time_limit_s: float | None = _option(None, "stop cleanly (saving last.pt) after this long", flag="--time-limit",
                                         metavar="MINUTES", minutes=True)
    anneal_s: float | None = _option(None, "with --time-limit: cosine-anneal the learning rate to 5 % over the "
                                     "last MINUTES", flag="--anneal", metavar="MINUTES", minutes=True)
    anneal_epochs: int | None = _option(None, "cosine-anneal the learning rate to 5 % over the last K of --epochs "
                                        "(by the windows done, not the clock: a run of fixed length)", metavar="K")
    checkpoint_every_s: float = _option(CHECKPOINT_EVERY_S, "save last.pt this often (seconds) inside an epoch",
                                        cli=False)
    device: str = _option("auto", "auto (CUDA when available), cpu, cuda, cuda:N")
    workers: int = _option(2, "threads preparing batches ahead (more on a GPU)")
    resume: bool = _option(True, "continue from the run folder's last.pt when it has one",
                           flag="--no-resume", flag_help="ignore an existing last.pt")
    progress: bool = _option(True, "a progress bar and a line per epoch (rank 0)",
                             flag="--no-progress", flag_help="no progress bar and no line per epoch")

    def __post_init__(self):
        _validate(self)

    @property
    def augment(self) -> dict:
        """``{"mirror", "yaw_deg", "proportions", "rotation_noise_deg", "rig", "time_warp"}``, as
        :data:`DEFAULT_AUGMENT`."""
        return {k: getattr(self, k) for k in DEFAULT_AUGMENT}

    def replace(self, **changes) -> "TrainConfig":
        """A copy with ``changes`` (field names; ``augment={...}`` sets the augmentation fields it names)."""
        changes = dict(changes)
        augment = changes.pop("augment", None) or {}
        unknown = set(augment) - set(DEFAULT_AUGMENT)
        if unknown:
            raise ValueError(f"unknown augmentation(s) {sorted(unknown)}; valid: {sorted(DEFAULT_AUGMENT)}")
        unknown = set(changes) - set(self.fields())
        if unknown:
            raise TypeError(f"unknown training option(s) {sorted(unknown)}; valid: {sorted(self.fields())}")
        return dataclasses.replace(self, **{**augment, **changes})

    @classmethod
    def fields(cls) -> dict[str, dataclasses.Field]:
        return {f.name: f for f in dataclasses.fields(cls)}


# ----------------------------------------------------------------------------------------
# Validation.

def _is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


_INT_MIN = {"width": (1, "a positive integer"), "batch_size": (1, "a positive integer"),
            "epochs": (1, "a positive integer"), "val_windows": (1, "a positive integer"),
            "seed": (0, "a non-negative integer"), "workers": (0, "a non-negative integer")}
_OPTIONAL_INT_MIN = {"windows_per_epoch": (1, "None (every training window) or a positive integer"),
                     "restart_optimizer_every": (0, "None or 0 (never) or a positive integer"),
                     "anneal_epochs": (1, "None (no annealing) or a positive integer")}
_REAL_RANGE = {"lr": (0.0, False, "a positive number"), "weight_decay": (0.0, True, "a non-negative number"),
               "contact_weight": (0.0, True, "a non-negative number"),
               "yaw_deg": (0.0, True, "a non-negative number of degrees"),
               "rotation_noise_deg": (0.0, True, "a non-negative number of degrees"),
               "rig": (0.0, True, "a non-negative number (1 = the full RIG_RANGES)"),
               "time_warp": (0.0, True, "a non-negative fraction (speeds 1/(1+A) .. 1+A)"),
               "checkpoint_every_s": (0.0, False, "a positive number of seconds"),
               "source_balance": (0.0, True, "a number in [0, 1]")}
_OPTIONAL_REAL = {"time_limit_s": "None (no limit) or a positive number of seconds",
                  "anneal_s": "None (no annealing) or a positive number of seconds"}
_CHOICES = {"arch": ARCHS, "subset": SUBSETS, "target": TARGETS, "vertical": VERTICALS}


def _validate(c: TrainConfig) -> None:
    """Raise :class:`ValueError` ``"<option> must be <expected>, got <value>"`` for the first bad value."""
    def bad(name: str, expected: str):
        raise ValueError(f"{name} must be {expected}, got {getattr(c, name)!r}")

    for name, choices in _CHOICES.items():
        if getattr(c, name) not in choices:
            bad(name, f"one of {choices}")
    if c.drop_joints is not None and c.drop_joints not in DROP_JOINTS:
        bad("drop_joints", f"one of {sorted(DROP_JOINTS)} or None")
    for name in ("contacts", "mirror", "resume", "progress"):
        if not isinstance(getattr(c, name), bool):
            bad(name, "True or False")
    for name, (lo, expected) in _INT_MIN.items():
        if not _is_int(getattr(c, name)) or getattr(c, name) < lo:
            bad(name, expected)
    for name, (lo, expected) in _OPTIONAL_INT_MIN.items():
        v = getattr(c, name)
        if v is not None and (not _is_int(v) or v < lo):
            bad(name, expected)
    if not _is_int(c.kernel) or c.kernel < 1 or c.kernel % 2 == 0:
        bad("kernel", "a positive odd integer (3 or 5)")
    if not _is_int(c.window) or c.window < 1 or (c.arch == "unet" and c.window % 8):
        bad("window", "a positive integer" + (", a multiple of 8 for the u-net" if c.arch == "unet" else ""))
    for name, (lo, closed, expected) in _REAL_RANGE.items():
        v = getattr(c, name)
        if not is_real(v) or not (v >= lo if closed else v > lo):
            bad(name, expected)
    if not is_real(c.proportions) or not 0.0 <= c.proportions < 1.0:
        bad("proportions", "a fraction in [0, 1)")
    for name, expected in _OPTIONAL_REAL.items():
        v = getattr(c, name)
        if v is not None and (not is_real(v) or not v > 0):
            bad(name, expected)
    if c.anneal_epochs is not None and c.anneal_epochs > c.epochs:
        bad("anneal_epochs", f"None or at most epochs ({c.epochs})")
    if c.anneal_epochs is not None and c.anneal_s is not None:
        bad("anneal_epochs", "None with anneal_s (one schedule: by the clock or by the epochs)")
    if c.anneal_s is not None and c.time_limit_s is None:
        bad("anneal_s", "None without a time_limit_s (the annealing ends at the time limit)")
    if not isinstance(c.device, str) or not c.device:
        bad("device", "'auto', 'cpu', 'cuda' or 'cuda:N'")
    if c.source_balance > 1:
        bad("source_balance", "a number in [0, 1]")
    if not isinstance(c.holdout, tuple) or not all(isinstance(x, str) and x for x in c.holdout):
        bad("holdout", "a tuple of source names")
    if c.init is not None and not isinstance(c.init, (str, os.PathLike)):
        bad("init", "None or the path of a checkpoint")


# ----------------------------------------------------------------------------------------
# The command line, built from the fields.

def _flag(f: dataclasses.Field) -> str:
    return f.metadata.get("flag", "--" + f.name.replace("_", "-"))


def _dest(f: dataclasses.Field) -> str:
    """The argparse name: the field's, but ``time_limit``/``anneal`` for the options in minutes."""
    return _flag(f)[2:].replace("-", "_") if f.metadata.get("minutes") else f.name


def _arg_type(f: dataclasses.Field):
    if "type" in f.metadata:
        return f.metadata["type"]
    if "choices" in f.metadata:
        return type(f.metadata["choices"][0])
    if f.metadata.get("minutes"):
        return float
    if f.default is not None:
        return type(f.default)
    return int  # windows_per_epoch, restart_optimizer_every


def init_options(arch: str, config: dict) -> dict:
    """The :data:`INIT_FOLLOWS` options of a checkpoint's ``arch`` and ``config`` (its ``"config"``
    entry): ``{"arch": "unet", "width": 16, ..., "drop_joints": None}``; ``width`` only for a u-net."""
    options = {"arch": arch, **{k: config[k] for k in ("kernel", "window", "target", "vertical")},
               "contacts": bool(config.get("contacts", False)), "drop_joints": None}
    if "width" in config:
        options["width"] = config["width"]
    dropped = config.get("drop_joints")
    if dropped:
        names = [k for k, v in DROP_JOINTS.items() if list(v) == list(dropped)]
        if not names:
            raise ValueError(f"the checkpoint hides the joints {dropped}, which no --drop-joints choice "
                             f"({', '.join(DROP_JOINTS)}) hides")
        options["drop_joints"] = names[0]
    return options


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--cache``, ``--out`` and one option per :class:`TrainConfig` field (defaults from the fields;
    the :data:`INIT_FOLLOWS` options default to ``None``: the field's default, or ``--init``'s)."""
    p.add_argument("--cache", required=True, help="cache folder made by `stride prepare`")
    p.add_argument("--out", required=True, help="run folder (checkpoints, history, loss plot); resumes if it holds last.pt")
    for f in dataclasses.fields(TrainConfig):
        meta = f.metadata
        if not meta.get("cli", True):
            continue
        help = meta.get("flag_help", meta["help"]).replace("%", "%%")
        if f.name in INIT_FOLLOWS:
            _add_init_follower(p, f, help)
        elif meta.get("negatable"):  # --mirror / --no-mirror
            p.add_argument(_flag(f), action=argparse.BooleanOptionalAction, default=f.default,
                           help=f"{help} (default {'on' if f.default else 'off'})")
        elif f.default is True:  # --no-resume, --no-progress
            p.add_argument(_flag(f), dest=f.name, action="store_false", help=help)
        elif f.default is False:  # --contacts
            p.add_argument(_flag(f), dest=f.name, action="store_true", help=help)
        else:
            default = f.default / 60.0 if meta.get("minutes") and f.default is not None else f.default
            shown = "" if default is None else f" (default {default}" + (f"; {meta['note']}" if "note" in meta else "") + ")"
            p.add_argument(_flag(f), dest=_dest(f), type=_arg_type(f), default=default, choices=meta.get("choices"),
                           metavar=meta.get("metavar"), help=help + shown)


def _add_init_follower(p: argparse.ArgumentParser, f: dataclasses.Field, help: str) -> None:
    """An :data:`INIT_FOLLOWS` option: ``None`` when not given (see :func:`config_from_args`)."""
    shown = "off" if f.default in (False, None) else f.default
    help = f"{help} (default {shown}, or the --init checkpoint's)"
    if f.default is False:  # --contacts
        p.add_argument(_flag(f), dest=f.name, action="store_true", default=None, help=help)
    else:
        p.add_argument(_flag(f), dest=f.name, type=_arg_type(f), default=None, choices=f.metadata.get("choices"),
                       metavar=f.metadata.get("metavar"), help=help)


def config_from_args(args: argparse.Namespace, init: dict | None = None) -> TrainConfig:
    """The :class:`TrainConfig` of parsed :func:`add_arguments` options (minutes become seconds);
    an :data:`INIT_FOLLOWS` option not given is ``init``'s (:func:`init_options` of ``--init``'s
    checkpoint), else the field's default."""
    values = {}
    for f in dataclasses.fields(TrainConfig):
        if not f.metadata.get("cli", True):
            continue
        v = getattr(args, _dest(f))
        if f.name in INIT_FOLLOWS and v is None:
            v = (init or {}).get(f.name, f.default)
        values[f.name] = 60.0 * v if f.metadata.get("minutes") and v is not None else v
    try:
        return TrainConfig(**values)
    except ValueError as e:  # name the flag too: "--time-limit: time_limit_s must be ..."
        name = str(e).split(" ", 1)[0]
        f = TrainConfig.fields().get(name)
        raise ValueError(f"{_flag(f)}: {e}" if f is not None else str(e)) from None
