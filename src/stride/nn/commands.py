"""``stride train`` and ``stride finetune``: registered without PyTorch; the training loads it when it runs."""
from __future__ import annotations

import argparse
import sys

from stride.extras import require
from stride.nn.config import DESCRIPTION, add_arguments


def register_cli(sub) -> None:
    p = sub.add_parser("train", help="train a u-net or CNN on a prepared cache (resumes; DDP under torchrun)",
                       description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=run)
    register_finetune(sub)


def run(args: argparse.Namespace) -> int:
    require("torch", "stride train")
    from stride.nn.train import run_from_args

    return run_from_args(args)


def register_finetune(sub) -> None:
    from stride.nn.files import DEFAULT_MODEL

    p = sub.add_parser("finetune", help="fit the default's network to your rig or suit from takes with a real "
                       "root, checked on takes it did not train on",
                       description="Fine-tune the default's network on takes of one rig or suit whose root is "
                       "real (optical), export it to ONNX, and compare the default method with it and with the "
                       "base network on check takes it never trained on (docs/rigs.md).")
    p.add_argument("inputs", nargs="+", metavar="TAKE", help="motion files (BVH, FBX, glTF) or folders of them")
    p.add_argument("-o", "--out", required=True, metavar="MODEL.onnx",
                   help="the fine-tuned model (never overwritten); its check report goes beside it as .json, "
                        "its training cache and run as .cache/ and .run/")
    p.add_argument("--check", nargs="+", metavar="TAKE", default=None,
                   help="takes to check it on, never trained on (default: a fifth of the takes, whole takes "
                        "and subjects at a time)")
    p.add_argument("--base", default=DEFAULT_MODEL, help=f"the network to start from (default {DEFAULT_MODEL}, "
                   "the default method's); a .pt or .onnx file")
    p.add_argument("--windows", type=int, default=None, metavar="N",
                   help="training windows (default 800000: about 14 minutes on one core)")
    p.add_argument("--seed", type=int, default=0, help="seeds the augmentation and the window order")
    p.add_argument("--workers", type=int, default=None, help="processes for reading and checking (default: all cores)")
    p.set_defaults(func=run_finetune)


def run_finetune(args: argparse.Namespace) -> int:
    require("torch", "stride finetune")
    from stride.nn.finetune import WINDOWS, finetune, report

    try:
        summary = finetune(args.inputs, args.out, check=args.check, base=args.base, windows=args.windows or WINDOWS,
                           seed=args.seed, workers=args.workers)
    except (FileNotFoundError, ValueError) as e:
        print(f"stride finetune: error: {e}", file=sys.stderr)
        return 2
    print(report(summary))
    return 0
