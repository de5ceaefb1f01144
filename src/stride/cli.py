"""The ``stride`` command line: a thin layer over the Python API.

Each pipeline module contributes its sub-commands through a ``register_cli(subparsers)``
function; errors a user can fix (bad files, bad options) are printed as one line naming
the problem, never as a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

COMMAND_MODULES = ("nn.dataset", "inspect_clip", "nn.commands", "nn.export", "prediction.core",
                   "prediction.calibration", "evaluation.report", "bench", "live.commands", "viewer")
"""Modules contributing sub-commands; none of them needs PyTorch to be imported (``--help`` works
on the core install), and the commands that need it say which extra to install."""


def build_parser() -> argparse.ArgumentParser:
    from stride import __version__

    parser = argparse.ArgumentParser(prog="stride", description="Global position for pose-only motion capture.")
    parser.add_argument("--version", action="version", version=f"stride {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"stride.{name}").register_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from stride.extras import MissingDependencyError
    from stride.io import BVHError
    from stride.skeleton import MappingError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (BVHError, MappingError, MissingDependencyError, FileNotFoundError, FileExistsError, ValueError) as e:
        print(f"stride {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stride {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (``stride inspect clip.bvh | head``): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that Python's flush at exit does not fail again
        return 141  # 128 + SIGPIPE, as a shell reports it


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
