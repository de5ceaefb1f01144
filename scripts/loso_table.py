"""The leave-one-source-out tables of docs/results.md from ``scripts/loso_eval.py`` folders.

    python scripts/loso_table.py DIR [--clips] [--kinds] [--slim DST]

DIR holds one folder per source (``bandai60``, ``lafan1``, ``cmu-iclone``, ``xsens``,
``other-rigs``; ``lafan1-takes``, the 10-s pieces of LAFAN1's full takes, is kept in a folder of its
own, docs/results/ground), each written by ``scripts/loso_eval.py`` with the model trained without that
source (other-rigs: never trained on; the model trained on every source).

1. Per source and method: mean / median end drift (% of the reference path) over the clips that
   travel at least 1 m, and after "·" the mean end offset (cm) of the shorter clips.
2. Per clip, issue 13's bars for the default: clips ≥ 1 m more than 1 point worse than the better
   of the u-net and foot locking ("its own parts"), and more than 1 point worse than lowest-joint
   locking; clips < 1 m ending more than 5 cm off, and further off than lowest-joint locking.
3. With ``--kinds``, per kind of motion where the clips' names say it (LAFAN1 takes, Bandai
   contents): the default against its rivals.

The tables have the methods that every source's clips hold.  ``--slim DST`` copies each source's
``metrics.json`` into ``DST/SOURCE/`` with only the methods of the per-kind table and ``fusion``
(a run kept for its own table, not for choosing settings).
"""
from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

SOURCES = ("bandai60", "lafan1", "cmu-iclone", "xsens", "other-rigs", "lafan1-takes")
NO_FEET_HANDOVER = "fusion, standing lowest, lock_bias 1.05, switch 0.8-1.2, handover 0.25-0.65, calibrated still point 0.02"
"""The default without the feet handover (chosen in session 7 of issue 13)."""
DEFAULT_FEET = f"{NO_FEET_HANDOVER}, feet handover 0.15-0.35 at log k -0.05-0"
"""The default with the feet handover (session 9), before the still standing."""
NO_FEET_CONFIDENCE = f"{DEFAULT_FEET}, still standing 40 cm/s"
"""The default with the still standing (session 9), before the feet confidence."""
NO_DIRECTION_CHECK = f"{NO_FEET_CONFIDENCE}, feet confidence 0.25-0.45 at log k 0-0.2"
"""The default with the feet confidence (session 10), before the direction check."""
DEFAULT = f"{NO_DIRECTION_CHECK}, direction check ±0.5 s at 20-40 deg, straight 0.5-0.8"
"""The fusion's default settings (stride.prediction.fusion), by their explicit name in loso_eval's
VARIANTS: the ``fusion`` entry of a run is whatever the default was when it ran."""
NETWORK_STILL_POINT = "fusion, standing lowest, lock_bias 1.05, switch 0.8-1.2, handover 0.25-0.65"
"""The default with the still point placed by the network's own velocity (session 7 of issue 13)."""
NO_HANDOVER = "fusion, standing lowest, lock_bias 1.05, switch 0.8-1.2"
"""The default before the stance handover (session 7 of issue 13), and the one the runs made before
it know: the comparisons of networks (``results_tables.recipe_table``, ``compare_table``) use it."""
NO_SWITCH = "fusion, standing lowest, lock_bias 1.05"
"""The default before the per-clip switch (session 4 of issue 13)."""
METHODS = (("default (fusion)", DEFAULT), ("without the direction check", NO_DIRECTION_CHECK),
           ("without the feet confidence", NO_FEET_CONFIDENCE),
           ("without the feet handover", NO_FEET_HANDOVER),
           ("still point by the network's velocity", NETWORK_STILL_POINT),
           ("without the stance handover", NO_HANDOVER),
           ("fusion without the switch", NO_SWITCH),
           ("fusion before issue 13", "fusion, before issue 13"), ("unet", "unet"),
           ("foot-locking", "foot-locking"), ("foot-locking-v2", "foot-locking-v2"), ("lowest-joint", "lowest-joint"))
LONG_CM = 100.0
PCT_MARGIN = 1.0
SHORT_CM = 5.0
LJ_MARGIN_CM = 0.5


def clips(folder: Path) -> list[dict]:
    rows = json.loads((folder / "metrics.json").read_text())["clips"]
    return [r for r in rows if "methods" in r]


def pct(r: dict, method: str) -> float:
    return r["methods"][method]["end_drift_pct"]


def cm(r: dict, method: str) -> float:
    return r["methods"][method]["end_drift_cm"]


def mean_pct(rows: list[dict], method: str) -> float:
    """Mean end drift, % of path, of ``method`` over ``rows`` (clips)."""
    return sum(pct(r, method) for r in rows) / len(rows)


def beyond_lowest_joint(rows: list[dict], method: str = DEFAULT) -> list[dict]:
    """The clips where ``method`` ends more than :data:`PCT_MARGIN` points beyond lowest-joint locking."""
    return [r for r in rows if pct(r, method) > pct(r, "lowest-joint") + PCT_MARGIN]


def beyond_parts(rows: list[dict], method: str = DEFAULT) -> list[dict]:
    """The clips where ``method`` ends more than :data:`PCT_MARGIN` points beyond the better of its parts,
    the network alone (``unet``) and ``foot-locking``."""
    return [r for r in rows if pct(r, method) > min(pct(r, "unet"), pct(r, "foot-locking")) + PCT_MARGIN]


def sources(d: Path):
    """``(source, model, long clips, short clips)`` of every source folder present in ``d``."""
    for s in SOURCES:
        if (d / s / "metrics.json").exists():
            rows = clips(d / s)
            yield (s, json.loads((d / s / "metrics.json").read_text())["model"],
                   [r for r in rows if r["path_cm"] >= LONG_CM], [r for r in rows if r["path_cm"] < LONG_CM])


def available(d: Path, methods=METHODS) -> tuple:
    """The entries of ``methods`` (``(label, name)``) that every clip of every source in ``d`` holds."""
    held = [set(r["methods"]) for _, _, long, short in sources(d) for r in long + short]
    return tuple(m for m in methods if all(m[1] in h for h in held))


def slim(d: Path, dst: Path) -> None:
    """Copy every ``SOURCE/metrics.json`` of ``d`` into ``dst/SOURCE/``, each clip with only the methods
    of :data:`KIND_METHODS` and ``fusion``."""
    keep = {m for _, m in KIND_METHODS} | {"fusion"}
    for s in SOURCES:
        if (d / s / "metrics.json").exists():
            meta = json.loads((d / s / "metrics.json").read_text())
            for r in meta["clips"]:
                if "methods" in r:
                    r["methods"] = {m: v for m, v in r["methods"].items() if m in keep}
            (dst / s).mkdir(parents=True, exist_ok=True)
            (dst / s / "metrics.json").write_text(json.dumps(meta, default=float))


def drift_rows(d: Path, methods=METHODS) -> list[str]:
    out = ["| source (clips ≥ 1 m / < 1 m), model | " + " | ".join(m[0] for m in methods) + " |",
           "|---|" + "---|" * len(methods)]
    pooled = {m: [] for _, m in methods}
    for s, model, long, short in sources(d):
        cells = []
        for _, m in methods:
            v = [pct(r, m) for r in long]
            pooled[m] += v
            cell = f"{np.mean(v):.1f} / {np.median(v):.1f}" if v else "–"
            cells.append(cell + (f" · {np.mean([cm(r, m) for r in short]):.1f} cm" if short else ""))
        out.append(f"| {s} ({len(long)} / {len(short)}), `{model}` | " + " | ".join(cells) + " |")
    n = len(pooled[methods[0][1]])
    out.append(f"| **all {n} clips ≥ 1 m** | " + " | ".join(
        f"**{np.mean(pooled[m]):.1f}** / {np.median(pooled[m]):.1f}" for _, m in methods) + " |")
    return out


def bars(d: Path, method: str = DEFAULT, listing: bool = False) -> tuple[list[str], list[str]]:
    out = ["| source | ≥ 1 m: > best(unet, foot-locking) + 1 pt | ≥ 1 m: > lowest-joint + 1 pt | "
           "< 1 m: > 5 cm | < 1 m: beyond lowest-joint + 0.5 cm |", "|---|---|---|---|---|"]
    missed, total = [], np.zeros(6, int)
    for s, _, long, short in sources(d):
        parts = beyond_parts(long, method)
        lj = beyond_lowest_joint(long, method)
        far = [r for r in short if cm(r, method) > SHORT_CM]
        beyond = [r for r in short if cm(r, method) > cm(r, "lowest-joint") + LJ_MARGIN_CM]
        counts = np.array([len(parts), len(long), len(lj), len(far), len(short), len(beyond)])
        total += counts
        out.append(f"| {s} | {len(parts)} of {len(long)} | {len(lj)} of {len(long)} | "
                   f"{len(far)} of {len(short)} | {len(beyond)} of {len(short)} |")
        if listing:
            missed += [f"{s} {r['file']}: {pct(r, method):.1f} % vs unet {pct(r, 'unet'):.1f}, foot-locking "
                       f"{pct(r, 'foot-locking'):.1f}, lowest-joint {pct(r, 'lowest-joint'):.1f}" for r in parts + lj]
            missed += [f"{s} {r['file']}: {cm(r, method):.1f} cm vs lowest-joint {cm(r, 'lowest-joint'):.1f}"
                       for r in far]
    out.append(f"| **every source** | **{total[0]} of {total[1]}** | **{total[2]} of {total[1]}** | "
               f"**{total[3]} of {total[4]}** | **{total[5]} of {total[4]}** |")
    return out, missed


KIND_METHODS = (("default", DEFAULT), ("unet", "unet"), ("foot-locking", "foot-locking"),
                ("lowest-joint", "lowest-joint"))


def kind_of(source: str, file: str) -> str | None:
    """The kind of motion a clip's name says: a LAFAN1 take without its number (``fightAndSports1_subject1_…``
    → ``fightAndSports``), a Bandai content label (``dataset-2_walk-turn-left_…`` → ``walk-turn-left``);
    ``None`` for the sources whose names say nothing."""
    stem = Path(file).stem
    if source.startswith("lafan1"):  # the segments and the 10-s pieces of the full takes
        return re.sub(r"\d+$", "", stem.split("_")[0])
    if source.startswith("bandai"):
        parts = stem.split("_")
        return parts[1] if len(parts) > 2 else None
    return None


def kind_rows(d: Path, method: str = DEFAULT) -> list[str]:
    """Per source whose names say the motion (LAFAN1, Bandai) and per kind, over the clips ≥ 1 m: the
    mean end drift (% of path) of the default and of its rivals, and the clips more than 1 point beyond
    lowest-joint locking."""
    out = ["| source: motion (clips ≥ 1 m) | " + " | ".join(m[0] for m in KIND_METHODS) + " | > lowest-joint + 1 pt |",
           "|---|" + "---|" * (len(KIND_METHODS) + 1)]
    for s, _, long, _ in sources(d):
        kinds: dict[str, list[dict]] = {}
        for r in long:
            if (k := kind_of(s, r["file"])) is not None:
                kinds.setdefault(k, []).append(r)
        for k, rows in sorted(kinds.items()):
            cells = [f"{mean_pct(rows, m):.1f}" for _, m in KIND_METHODS]
            out.append(f"| {s}: {k} ({len(rows)}) | " + " | ".join(cells) +
                       f" | {len(beyond_lowest_joint(rows, method))} |")
    return out


BOOTSTRAP_DRAWS = 5000


def intervals(d: Path, method: str = DEFAULT, rivals=("foot-locking", "lowest-joint"), seed: int = 0) -> list[str]:
    """Per source, 95 % bootstrap intervals (clips ≥ 1 m resampled, :data:`BOOTSTRAP_DRAWS` draws, fixed
    seed) of ``method``'s mean end drift (% of path) and of its mean difference to each rival on the
    same clips (negative: ``method`` is better)."""
    rng = np.random.default_rng(seed)
    out = ["| source (clips ≥ 1 m) | mean drift, % [95 % interval] | "
           + " | ".join(f"minus {r}, points" for r in rivals) + " |", "|---|---|" + "---|" * len(rivals)]

    def cell(x: np.ndarray, idx: np.ndarray) -> str:
        lo, hi = np.percentile(x[idx].mean(axis=1), [2.5, 97.5])
        return f"{x.mean():.2f} [{lo:.2f}, {hi:.2f}]"

    for s, _, long, _ in sources(d):
        if not long:
            continue
        own = np.array([pct(r, method) for r in long])
        idx = rng.integers(0, len(own), (BOOTSTRAP_DRAWS, len(own)))
        diffs = [cell(own - np.array([pct(r, m) for r in long]), idx) for m in rivals]
        out.append(f"| {s} ({len(long)}) | {cell(own, idx)} | " + " | ".join(diffs) + " |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--clips", action="store_true", help="list the clips that miss a bar")
    ap.add_argument("--kinds", action="store_true", help="also the table per kind of motion (LAFAN1, Bandai)")
    ap.add_argument("--slim", type=Path, metavar="DST", help="copy the runs with only the per-kind table's methods")
    args = ap.parse_args(argv)
    if args.slim:
        slim(args.dir, args.slim)
        return 0
    print("\n".join(drift_rows(args.dir, available(args.dir))))
    print()
    table, missed = bars(args.dir, listing=args.clips)
    print("\n".join(table))
    print()
    print("\n".join(intervals(args.dir)))
    if args.kinds:
        print()
        print("\n".join(kind_rows(args.dir)))
    if args.clips:
        print("\n".join(sorted(set(missed))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
