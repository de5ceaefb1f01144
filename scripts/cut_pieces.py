"""Cut BVH takes into pieces of a few seconds, for evaluating clips of the length users bring
(docs/results.md, "Clips on the ground": LAFAN1's 27 full takes in 10-s pieces).

    python scripts/cut_pieces.py TAKES_DIR OUT_DIR [--seconds 10] [--takes NAME,NAME...]

Each take's MOTION section is cut at whole frames, its hierarchy kept as it is: ``{take}_{k:03d}.bvh``
holds frames ``k·n … (k+1)·n − 1`` (n = the frames in ``--seconds``).  A last piece shorter than half
of that is dropped.  ``--takes`` cuts only the takes named (file stems, e.g. the takes a network never
trained on: "A network that has seen ground work" there).  The pieces are working files (the data's
licence travels with them), not for the repository.
"""
from __future__ import annotations

import argparse
from pathlib import Path


def cut(path: Path, out: Path, seconds: float) -> int:
    """Write ``path``'s pieces into ``out``; returns how many."""
    lines = path.read_text().splitlines()
    try:
        m = next(i for i, line in enumerate(lines) if line.strip().upper() == "MOTION")
        frame_time = float(lines[m + 2].split(":", 1)[1])
    except (StopIteration, IndexError, ValueError):
        raise SystemExit(f"{path}: no MOTION section with 'Frames:' and 'Frame Time:' lines") from None
    frames = [line for line in lines[m + 3:] if line.strip()]
    per = max(1, round(seconds / frame_time))
    n = 0
    for k, a in enumerate(range(0, len(frames), per)):
        piece = frames[a:a + per]
        if len(piece) < per / 2:
            break
        (out / f"{path.stem}_{k:03d}.bvh").write_text(
            "\n".join(lines[:m + 1] + [f"Frames: {len(piece)}", lines[m + 2]] + piece) + "\n")
        n += 1
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("takes", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--takes", dest="only", metavar="NAME,NAME...", help="cut only these takes (file stems)")
    args = ap.parse_args()
    takes = sorted(args.takes.glob("*.bvh"))
    if args.only:
        names = set(args.only.split(","))
        missing = sorted(names - {f.stem for f in takes})
        if missing:
            raise SystemExit(f"{args.takes}: no take named {', '.join(missing)} (--takes takes file stems)")
        takes = [f for f in takes if f.stem in names]
    if not takes:
        raise SystemExit(f"{args.takes}: no .bvh files")
    args.out.mkdir(parents=True, exist_ok=True)
    total = sum(cut(f, args.out, args.seconds) for f in takes)
    print(f"{len(takes)} takes -> {total} pieces of {args.seconds:g} s in {args.out}")


if __name__ == "__main__":
    main()
