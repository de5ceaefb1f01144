"""``stride train``: registered without PyTorch; the training itself loads it when it runs."""
from __future__ import annotations

import argparse

from stride.extras import require
from stride.nn.config import DESCRIPTION, add_arguments


def register_cli(sub) -> None:
    p = sub.add_parser("train", help="train a u-net or CNN on a prepared cache (resumes; DDP under torchrun)",
                       description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    require("torch", "stride train")
    from stride.nn.train import run_from_args

    return run_from_args(args)
