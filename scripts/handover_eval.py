"""The stance handover and the per-clip switch, chosen together by leave one source out
(docs/results.md, "The stance handover").

    python scripts/handover_eval.py LOSO_DIR INDIST_METRICS [--json OUT] [--prune SRC DST ...]

LOSO_DIR is a ``scripts/loso_eval.py`` output (one folder per source, each predicted by the model
trained without it), INDIST_METRICS the ``metrics.json`` of the default network's run on the Bandai
test split.  The candidates are the grid of ``loso_eval.GRID``: every switch of ``SWITCHES`` with
every stance handover of ``HANDOVERS``.  A candidate's score on a set of sources is the mean of its
source means (end drift, % of path, clips ≥ 1 m), as in ``scripts/choose_fusion.py``; only
candidates within 7 cm after 5 m on the Bandai test split are chosen; candidates within
``switch_eval.TIE_PT`` of the best are tied, and of those the widest handover ramp, then the widest
switch ramp, wins (live, R changes as the stream goes on).  For each source the candidate chosen the
same way without it is reported on it.  ``--prune SRC DST`` (repeatable) copies a ``loso_eval``
``metrics.json`` (SRC a file, DST a file) or every one of a run folder (SRC and DST folders) without
the grid's candidates other than the chosen one and the default's (the grid triples their size).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from choose_fusion import IN_DISTRIBUTION_CM, in_distribution
from loso_eval import GRID, HANDOVERS, SWITCHES
import switch_eval
from loso_table import beyond_lowest_joint, mean_pct, sources

from stride.prediction.fusion import STANCE_HANDOVER, SWITCH


def choose(names: list[str], mean) -> str:
    """:func:`switch_eval.choose`: among the tied, the widest handover ramp, then the widest switch ramp."""
    def widths(n: str) -> tuple[float, float]:
        switch, handover = GRID[n]
        return switch_eval.ramp_width(HANDOVERS[handover]), switch_eval.ramp_width(SWITCHES[switch])

    return switch_eval.choose(names, mean, widths)


def measure(loso: Path, indist: Path) -> dict:
    """Per candidate: its mean drift per source, its clips beyond lowest-joint + 1 point, and its
    cumulative error at 5 m on the Bandai test split."""
    rows = {s: long for s, _, long, _ in sources(loso) if long}
    bandai = in_distribution(indist)
    missing = [c for c in GRID if c not in bandai or any(c not in r["methods"] for long in rows.values() for r in long)]
    if missing:
        raise SystemExit(f"{loso} or {indist} lacks {len(missing)} of the grid's {len(GRID)} candidates (e.g. "
                         f"{missing[0]!r}): run scripts/loso_eval.py into a fresh folder (docs/results/loso is pruned)")
    return {c: {"drift": {s: mean_pct(long, c) for s, long in rows.items()},
                "beyond_lowest_joint": sum(len(beyond_lowest_joint(long, c)) for long in rows.values()),
                "bandai_test_cum_err_5m": bandai[c]} for c in GRID}


def held_out(cands: dict) -> tuple[dict, str]:
    """The choice without each source, reported on it, and the choice on every source."""
    ok = [c for c, v in cands.items() if v["bandai_test_cum_err_5m"] <= IN_DISTRIBUTION_CM]
    srcs = list(next(iter(cands.values()))["drift"])
    mean = lambda c, skip=None: float(np.mean([v for s, v in cands[c]["drift"].items() if s != skip]))  # noqa: E731
    held = {}
    for s in srcs:
        c = choose(ok, lambda c: mean(c, skip=s))
        held[s] = {"chosen": c, "drift": cands[c]["drift"][s], "before": cands[BEFORE]["drift"][s]}
    return held, choose(ok, mean)


BEFORE = next(c for c, (s, h) in GRID.items() if s == "0.8-1.2" and h == "off")
"""The default before the stance handover: switch (0.8, 1.2), no handover."""
DEFAULT = next(c for c, (s, h) in GRID.items() if SWITCHES[s] == SWITCH and HANDOVERS[h] == STANCE_HANDOVER)
"""The grid's candidate of today's defaults (:data:`stride.prediction.fusion.SWITCH` and
:data:`~stride.prediction.fusion.STANCE_HANDOVER`)."""


def prune(src: Path, dst: Path, keep: str) -> None:
    """Copy the ``metrics.json`` ``src`` to the file ``dst``, or every ``*/metrics.json`` of the folder
    ``src`` into the folder ``dst``, without the grid's candidates but ``keep`` and :data:`DEFAULT`,
    which the tables of docs/results.md read (:data:`BEFORE` is also there as
    ``loso_table.NO_HANDOVER``)."""
    drop = set(GRID) - {keep, DEFAULT}
    pairs = [(src, dst)] if src.is_file() else [(f, dst / f.parent.name / f.name)
                                                for f in sorted(src.glob("*/metrics.json"))]
    for f, out in pairs:
        d = json.loads(f.read_text())
        for r in d["clips"]:
            if "methods" in r:
                r["methods"] = {m: v for m, v in r["methods"].items() if m not in drop}
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(d, default=float))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("loso", type=Path)
    ap.add_argument("indist", type=Path, help="loso_eval metrics.json of the default network on the Bandai test split")
    ap.add_argument("--json", type=Path, help="also write the candidates and the choice as JSON")
    ap.add_argument("--prune", nargs=2, type=Path, action="append", default=[], metavar=("SRC", "DST"),
                    help="copy a metrics.json (or a run folder's) without the grid's other candidates; repeatable")
    args = ap.parse_args(argv)
    cands = measure(args.loso, args.indist)
    held, best = held_out(cands)
    print("| switch | handover | " + " | ".join(next(iter(cands.values()))["drift"]) + " | mean | > lowest-joint "
          "+ 1 pt | Bandai test, cm at 5 m |")
    for c, v in sorted(cands.items(), key=lambda cv: np.mean(list(cv[1]["drift"].values()))):
        print(f"| {GRID[c][0]} | {GRID[c][1]} | " + " | ".join(f"{x:.2f}" for x in v["drift"].values())
              + f" | {np.mean(list(v['drift'].values())):.2f} | {v['beyond_lowest_joint']} | "
              f"{v['bandai_test_cum_err_5m']:.2f} |")
    for s, h in held.items():
        print(f"held out {s}: {GRID[h['chosen']]} {h['drift']:.2f} % (before {h['before']:.2f} %)")
    print(f"Chosen on every source: switch {GRID[best][0]}, handover {GRID[best][1]}")
    if args.json:
        args.json.write_text(json.dumps({"candidates": cands, "held_out": held, "chosen": best, "before": BEFORE},
                                        indent=1))
    for src, dst in args.prune:
        prune(src, dst, best)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
