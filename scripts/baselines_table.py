"""Issue 13's "Baselines on every source" table from `stride evaluate` reports.

    python scripts/baselines_table.py REPORTS_DIR

REPORTS_DIR holds one report folder per source and method group, named ``{source}-{group}``
(e.g. ``lafan1-net``, ``lafan1-feet``, ``lafan1-fusionrel``; docs/results.md gives the
commands).  Per source and method: mean and median end-of-clip drift (% of the reference path)
over the clips that travel at least 1 m, and the mean end offset (cm) over the shorter clips.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

SOURCES = ("other-rigs", "cmu-iclone", "lafan1", "xsens", "bandai60")
COLUMNS = (("fusion", "net", "fusion"), ("fusion, rig-relative lock*", "fusionrel", "fusion"), ("unet", "net", "unet"),
           ("foot-locking v1 (old)", "feet", "foot-locking-v1"), ("foot-locking (new)", "feet", "foot-locking"),
           ("lowest-joint", "feet", "lowest-joint"))


def rows(reports: Path, source: str, group: str, method: str):
    f = reports / f"{source}-{group}" / "metrics.json"
    if not f.exists():
        return None
    return json.loads(f.read_text())["methods"][method]["per_clip"]


def main(reports: str) -> None:
    reports = Path(reports)
    print("| source (clips ≥ 1 m / < 1 m) | " + " | ".join(c[0] for c in COLUMNS) + " |")
    print("|---|" + "---|" * len(COLUMNS))
    for source in SOURCES:
        cells, counts = [], None
        for _, group, method in COLUMNS:
            r = rows(reports, source, group, method)
            if r is None:
                cells.append("–")
                continue
            long = [x["end_drift_pct"] for x in r if x["path_cm"] >= 100]
            short = [x["end_drift_cm"] for x in r if x["path_cm"] < 100]
            counts = counts or (len(long), len(short))
            s = f"{np.mean(long):.1f} / {np.median(long):.1f}" if long else "–"
            cells.append(s + (f" · {np.mean(short):.1f} cm" if short else ""))
        print(f"| {source} ({counts[0] if counts else '?'} / {counts[1] if counts else '?'}) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1])
