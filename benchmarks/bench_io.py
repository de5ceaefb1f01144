"""Benchmark stride.io: parse every BVH file of a folder or archive, then run forward kinematics.

Usage::

    python benchmarks/bench_io.py [ARCHIVE_OR_FOLDER]

Default: ``/tmp/bandai/dataset`` if it exists, else ``../shared/data/bandai-namco-research-motion.tar.xz``
unpacked to a temporary folder.  Prints the number of files and frames, the seconds spent parsing
(:func:`stride.io.read_bvh`) and in forward kinematics (:meth:`stride.io.Motion.global_positions`),
and frames per second for each and for both together.
"""
from __future__ import annotations

import argparse
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from stride.io import read_bvh

DEFAULT_FOLDER = Path("/tmp/bandai/dataset")
DEFAULT_ARCHIVE = Path(__file__).resolve().parents[2] / "shared" / "data" / "bandai-namco-research-motion.tar.xz"


def bench(folder: Path) -> None:
    files = sorted(folder.rglob("*.bvh"))
    if not files:
        sys.exit(f"no .bvh files under {folder}")
    parse_s = fk_s = 0.0
    frames = size = 0
    for path in tqdm(files, unit="file", desc="parse + FK"):
        t0 = time.perf_counter()
        motion = read_bvh(path)
        t1 = time.perf_counter()
        motion.global_positions()
        fk_s += time.perf_counter() - t1
        parse_s += t1 - t0
        frames += motion.n_frames
        size += path.stat().st_size
    print(f"files:  {len(files)}  ({size / 1e6:.0f} MB)\nframes: {frames}")
    for what, seconds in (("parse", parse_s), ("FK", fk_s), ("parse + FK", parse_s + fk_s)):
        print(f"{what:>10}: {seconds:7.2f} s  {frames / seconds:10.0f} frames/s")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("source", nargs="?", type=Path, help="folder of .bvh files, or a tar archive of them")
    source = parser.parse_args(argv).source or (DEFAULT_FOLDER if DEFAULT_FOLDER.is_dir() else DEFAULT_ARCHIVE)
    if source.is_dir():
        bench(source)
        return
    with tempfile.TemporaryDirectory() as tmp:
        print(f"unpacking {source} to {tmp} ...")
        with tarfile.open(source) as tar:
            tar.extractall(tmp, filter="data")
        bench(Path(tmp))


if __name__ == "__main__":
    main()
