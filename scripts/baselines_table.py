"""Issue 13's "Baselines on every source" tables from `stride evaluate` reports.

    python scripts/baselines_table.py REPORTS_DIR [--clips]

REPORTS_DIR holds one report folder per source and method group, named ``{source}-{group}``
(``lafan1-net``: fusion, unet; ``lafan1-feet``: the three locks; ``lafan1-fusionv1``: the fusion
with each lock, from ``scripts/baseline_fusion_locks.py``; or ``{source}-all`` with every method in
one report, as for ``bandai-test``, all 310 test clips; docs/results.md gives the commands).

1. Per source and method: mean and median end-of-clip drift (% of the reference path) over the
   clips that travel at least 1 m, and the mean end offset (cm) over the shorter clips.
2. Per clip, the bar of the default against its own parts: on how many clips ≥ 1 m the fusion
   ends more than ``PCT_MARGIN`` points of % of path worse than the better of the u-net and foot
   locking, and on how many clips < 1 m it ends more than ``CM_MARGIN`` cm further off than
   lowest-joint locking; for the fusion (default lock) and the fusion with ``lock="v1"``.
   ``--clips`` lists the clips that miss.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

SOURCES = ("other-rigs", "cmu-iclone", "lafan1", "xsens", "bandai60", "bandai-test")
COLUMNS = (("fusion", "net", "fusion"), ('fusion, lock="v1" (before)', "fusionv1", "fusion-v1"),
           ("unet", "net", "unet"), ("foot-locking v1 (old)", "feet", "foot-locking-v1"),
           ("foot-locking (new)", "feet", "foot-locking"), ("lowest-joint", "feet", "lowest-joint"))
TOTAL = SOURCES[:5]  # the per-clip totals: the five sources (bandai-test contains bandai60)
FUSIONS = (("fusion", "net", "fusion"), ('fusion, lock="v1"', "fusionv1", "fusion-v1"))
LONG_CM = 100.0
PCT_MARGIN = 1.0  # points of % of path
CM_MARGIN = 2.0


def rows(reports: Path, source: str, group: str, method: str):
    """``{file: per-clip row}`` of one method from ``{source}-{group}`` (or, failing that, from
    ``{source}-all``, one report of every method); None when neither has it."""
    for g in (group, "all"):
        f = reports / f"{source}-{g}" / "metrics.json"
        m = json.loads(f.read_text())["methods"].get(method) if f.exists() else None
        if m is not None:
            return {x["file"]: x for x in m["per_clip"]}
    return None


def drift_table(reports: Path) -> list[str]:
    out = ["| source (clips ≥ 1 m / < 1 m) | " + " | ".join(c[0] for c in COLUMNS) + " |",
           "|---|" + "---|" * len(COLUMNS)]
    for source in SOURCES:
        cells, counts = [], None
        for _, group, method in COLUMNS:
            r = rows(reports, source, group, method)
            if r is None:
                cells.append("–")
                continue
            long = [x["end_drift_pct"] for x in r.values() if x["path_cm"] >= LONG_CM]
            short = [x["end_drift_cm"] for x in r.values() if x["path_cm"] < LONG_CM]
            counts = counts or (len(long), len(short))
            s = f"{np.mean(long):.1f} / {np.median(long):.1f}" if long else "–"
            cells.append(s + (f" · {np.mean(short):.1f} cm" if short else ""))
        out.append(f"| {source} ({counts[0] if counts else '?'} / {counts[1] if counts else '?'}) | "
                   + " | ".join(cells) + " |")
    return out


def misses(reports: Path, source: str, group: str, method: str):
    """(long misses, long clips, short misses, short clips) of one fusion on one source, each miss
    ``(file, fusion value, bar)``; None when a report is missing."""
    fus, net, lock, low = (rows(reports, source, group, method), rows(reports, source, "net", "unet"),
                           rows(reports, source, "feet", "foot-locking"), rows(reports, source, "feet", "lowest-joint"))
    if None in (fus, net, lock, low):
        return None
    long_miss, short_miss, n_long, n_short = [], [], 0, 0
    for f, x in fus.items():
        if x["path_cm"] >= LONG_CM:
            n_long += 1
            bar = min(net[f]["end_drift_pct"], lock[f]["end_drift_pct"])
            if x["end_drift_pct"] > bar + PCT_MARGIN:
                long_miss.append((f, x["end_drift_pct"], bar))
        else:
            n_short += 1
            bar = low[f]["end_drift_cm"]
            if x["end_drift_cm"] > bar + CM_MARGIN:
                short_miss.append((f, x["end_drift_cm"], bar))
    return long_miss, n_long, short_miss, n_short


def per_clip_table(reports: Path, list_clips: bool = False) -> list[str]:
    head = [f"{label}: ≥ 1 m clips > best(unet, foot-locking) + {PCT_MARGIN:g} pt" for label, _, _ in FUSIONS]
    head += [f"{label}: < 1 m clips > lowest-joint + {CM_MARGIN:g} cm" for label, _, _ in FUSIONS]
    out = ["| source | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    listed = []
    total = np.zeros((len(FUSIONS), 4), int)
    for source in SOURCES:
        res = [misses(reports, source, g, m) for _, g, m in FUSIONS]
        in_total = source in TOTAL
        cells_long, cells_short = [], []
        for i, r in enumerate(res):
            if r is None:
                cells_long.append("–")
                cells_short.append("–")
                continue
            lm, nl, sm, ns = r
            total[i] += (len(lm), nl, len(sm), ns) if in_total else 0
            cells_long.append(f"{len(lm)} of {nl}")
            cells_short.append(f"{len(sm)} of {ns}")
            for f, v, bar in lm:
                listed.append(f"- {source} {FUSIONS[i][0]} {f}: {v:.1f} % vs {bar:.1f} %")
            for f, v, bar in sm:
                listed.append(f"- {source} {FUSIONS[i][0]} {f}: {v:.1f} cm vs {bar:.1f} cm")
        out.append(f"| {source} | " + " | ".join(cells_long + cells_short) + " |")
    out.append("| **the five sources** | " + " | ".join([f"**{t[0]} of {t[1]}**" for t in total]
                                            + [f"**{t[2]} of {t[3]}**" for t in total]) + " |")
    return out + ([""] + listed if list_clips else [])


def main(reports: str, list_clips: bool = False) -> None:
    reports = Path(reports)
    print("\n".join(drift_table(reports) + [""] + per_clip_table(reports, list_clips)))


if __name__ == "__main__":
    main(sys.argv[1], "--clips" in sys.argv[2:])
